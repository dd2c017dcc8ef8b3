"""Command-line values: parsed with one-line errors that name the option and the rule broken."""

from __future__ import annotations

import math


class UsageError(ValueError):
    """A bad command-line value; the message is one line."""


def parse_pair(text: str, what: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise UsageError(f"{what} {text!r}: expected NAME=VALUE")
    return name, value


def parse_number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise UsageError(f"{what}: {text!r} is not finite")
    return value


def parse_ranges(items: list[str] | None) -> dict[str, tuple[float, float]]:
    """`NAME=LOW:HIGH` items -> {name: (low, high)}."""
    out = {}
    for item in items or []:
        name, value = parse_pair(item, "--range")
        low, sep, high = value.partition(":")
        if not sep:
            raise UsageError(f"--range {item!r}: expected NAME=LOW:HIGH")
        out[name] = (parse_number(low, f"--range {name} low"), parse_number(high, f"--range {name} high"))
    return out


def parse_effects(items: list[str] | None) -> dict[str, float]:
    """`NAME=VALUE` items -> {name: value}."""
    return {name: parse_number(value, f"--effect {name}") for name, value in map(lambda i: parse_pair(i, "--effect"), items or [])}
