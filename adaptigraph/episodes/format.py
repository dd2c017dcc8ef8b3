"""Episode file format v1 (shared/spec/episode-format.md): the in-memory dataclasses,
the error type, and the rules that the reader and the writer both enforce."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field

import numpy as np

FORMAT = "adaptigraph-episodes"
VERSION = 1
TOOLS = ("stick", "board", "gripper")
EPISODE_ATTRS = ("tool", "tool_radius", "properties", "effects", "seed")
PUSH_DATASETS = ("object", "tool", "time", "action", "grasp")
ROOT_ATTRS = ("format", "version", "material", "source")

_SHAPES = {"object": "[T, N, 3]", "tool": "[T, M, 3]", "time": "[T]", "action": "[A]", "grasp": "[T]"}


@dataclass(frozen=True)
class Push:
    """One interaction: every frame of the object and the tool, and the command.

    object: [T, N, 3] float32, m. tool: [T, M, 3] float32, m.
    time: [T] float32, s since the push started, strictly increasing.
    action: [A] float32, material-specific (pushes: x0, y0, x1, y1 in m).
    correspondence: True when particle i is the same material point in every frame.
    grasp: [T] uint8, 1 while a gripper holds the object; None when not recorded.
    """

    object: np.ndarray
    tool: np.ndarray
    time: np.ndarray
    action: np.ndarray
    correspondence: bool
    grasp: np.ndarray | None = None


@dataclass(frozen=True)
class Episode:
    """One object interacting with one tool over consecutive pushes.

    tool_radius is in m (stick radius, or board half-width). properties and effects
    are None when unknown (real measurements); extra holds further str attributes.
    """

    name: str
    tool: str
    tool_radius: float
    pushes: tuple[Push, ...]
    properties: dict[str, float] | None = None
    effects: dict[str, float] | None = None
    seed: int | None = None
    extra: dict[str, str] = field(default_factory=dict)


class EpisodeFormatError(ValueError):
    """A file, or an episode about to be written, breaks a rule of the format."""

    def __init__(self, file, rule: str, episode: str | None = None, push: str | None = None):
        super().__init__(file, rule, episode, push)
        self.file = str(file)
        self.rule = " ".join(str(rule).splitlines())  # the message must stay one line
        self.episode = episode
        self.push = push

    def __str__(self) -> str:
        where = [f"episode '{self.episode}'"] if self.episode is not None else []
        where += [f"push '{self.push}'"] if self.push is not None else []
        return f"{self.file}: {', '.join(where) + ': ' if where else ''}{self.rule}"


class MissingEpisodeError(EpisodeFormatError, KeyError):
    """The file holds no episode of the requested name (catchable as KeyError too)."""


class BrokenRule(Exception):
    """One rule is broken; `located` turns it into an EpisodeFormatError with context."""


@contextmanager
def located(file, episode: str | None = None, push: str | None = None) -> Iterator[None]:
    """Turns a BrokenRule raised in the block into an EpisodeFormatError naming the place."""
    try:
        yield
    except BrokenRule as err:
        raise EpisodeFormatError(file, str(err), episode, push) from err


def _scalar(value):
    """Plain Python value of an attribute (numpy scalars, 1-element arrays, utf-8 bytes)."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(())[()]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bytes):  # fixed-length strings written by other programs
        with suppress(UnicodeDecodeError):
            value = value.decode("utf-8")
    return value


def _show(value) -> str:
    return "nothing (attribute missing)" if value is None else repr(value)[:80]


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _finite_number(value, what: str) -> float:
    value = _scalar(value)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise BrokenRule(f"{what} must be a number, got {_show(value)}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int too large for a float
        finite = False
    if not finite:
        raise BrokenRule(f"{what} must be finite, got {_show(value)}")
    return float(value)


def check_number_map(value, attr: str) -> dict[str, float]:
    """Checks a {name: finite number} mapping (properties, effects); returns it with float values."""
    if not isinstance(value, Mapping):
        raise BrokenRule(f"'{attr}' must be a JSON object of name -> number, got {_show(value)}")
    for key in value:
        if not isinstance(key, str):
            raise BrokenRule(f"'{attr}' keys must be str, got {key!r}")
    return {key: _finite_number(v, f"'{attr}'[{key!r}]") for key, v in value.items()}


def _json_map(text, attr: str) -> dict[str, float] | None:
    text = _scalar(text)
    if text is None:
        return None
    if not isinstance(text, str):
        raise BrokenRule(f"attribute '{attr}' must be JSON object text, got {_show(text)}")
    try:
        value = json.loads(text)
    except ValueError as err:
        raise BrokenRule(f"attribute '{attr}' is not valid JSON ({err})") from err
    return check_number_map(value, attr)


def check_extra(extra) -> dict[str, str]:
    """Checks Episode.extra: str -> str, no key shadowing a format attribute."""
    if not isinstance(extra, Mapping):
        raise BrokenRule(f"'extra' must be a dict of str -> str, got {_show(extra)}")
    for key, value in extra.items():
        if not isinstance(key, str) or key in EPISODE_ATTRS or not key:
            raise BrokenRule(f"'extra' key {key!r} must be a non-empty str other than {EPISODE_ATTRS}")
        if not isinstance(value, str):
            raise BrokenRule(f"'extra'[{key!r}] must be str, got {_show(value)}")
    return dict(extra)


def parse_root(attrs: Mapping) -> tuple[str, str]:
    """Checks the root attributes; returns (material, source). Unknown attributes are ignored."""
    fmt = _scalar(attrs.get("format"))
    if fmt != FORMAT:
        raise BrokenRule(f"root attribute 'format' must be {FORMAT!r}, got {_show(fmt)}")
    version = _scalar(attrs.get("version"))
    if not _is_int(version) or version != VERSION:
        raise BrokenRule(f"root attribute 'version' must be {VERSION}, got {_show(version)}")
    material = _scalar(attrs.get("material"))
    if not isinstance(material, str) or not material:
        raise BrokenRule(f"root attribute 'material' must be a non-empty str, got {_show(material)}")
    source = _scalar(attrs.get("source"))
    if not isinstance(source, str):
        raise BrokenRule(f"root attribute 'source' must be a str, got {_show(source)}")
    return material, source


def parse_episode_name(name) -> str:
    """Checks an episode name: a non-empty str without '/' (it is an HDF5 group name)."""
    if not isinstance(name, str) or not name or "/" in name or name == ".":
        raise BrokenRule(f"episode name must be a non-empty str without '/', got {name!r}")
    return name


def parse_episode_attrs(attrs: Mapping) -> dict:
    """Checks an episode's attributes; returns the Episode fields other than name and pushes.

    Unknown attributes holding a str go into "extra"; other unknown ones are ignored.
    """
    tool = _scalar(attrs.get("tool"))
    if tool not in TOOLS:
        raise BrokenRule(f"episode attribute 'tool' must be one of {TOOLS}, got {_show(tool)}")
    radius = _finite_number(attrs.get("tool_radius"), "episode attribute 'tool_radius' (m)")
    if radius < 0:
        raise BrokenRule(f"episode attribute 'tool_radius' must be >= 0 m, got {radius}")
    seed = _scalar(attrs.get("seed"))
    if seed is not None and not (_is_int(seed) and -(2**63) <= seed < 2**63):
        raise BrokenRule(f"episode attribute 'seed' must be an int64 integer, got {_show(seed)}")
    extra = {k: _scalar(v) for k, v in attrs.items() if k not in EPISODE_ATTRS}
    return {
        "tool": tool,
        "tool_radius": radius,
        "properties": _json_map(attrs.get("properties"), "properties"),
        "effects": _json_map(attrs.get("effects"), "effects"),
        "seed": seed,
        "extra": {k: v for k, v in extra.items() if isinstance(v, str)},
    }


def parse_push_names(names: Sequence[str]) -> list[str]:
    """Checks the members of 'pushes' are named 0..K-1 (any zero-padding); returns them in order."""
    for name in names:
        if not (name.isascii() and name.isdigit()):
            raise BrokenRule(f"push names must be decimal digit strings like '00', got {name!r}")
    if not names:
        raise BrokenRule("group 'pushes' holds no push; an episode needs at least one")
    ordered = sorted(names, key=int)
    indices = [int(name) for name in ordered]
    if indices != list(range(len(indices))):
        missing = sorted(set(range(len(indices))) - set(indices))
        repeated = sorted({i for i in indices if indices.count(i) > 1})
        detail = f"index {repeated[0]} is named twice" if repeated else f"push {missing[0]} is missing"
        raise BrokenRule(f"pushes must be numbered 0..{len(indices) - 1} without gaps: {detail} "
                         f"(highest is '{ordered[-1]}')")
    return ordered


def _dataset(source, name: str):
    """Returns source when it looks like an array of the right rank (checked before reading)."""
    if source is None:
        raise BrokenRule(f"dataset '{name}' {_SHAPES[name]} is missing")
    if not hasattr(source, "shape") or not hasattr(source, "dtype"):
        raise BrokenRule(f"'{name}' must be a dataset of shape {_SHAPES[name]}")
    shape = tuple(source.shape)
    if name in ("object", "tool"):
        ok = len(shape) == 3 and shape[1] >= 1 and shape[2] == 3
    else:
        ok = len(shape) == 1
    if not ok:
        raise BrokenRule(f"dataset '{name}' must have shape {_SHAPES[name]} (N, M >= 1), got {list(shape)}")
    return source


def _read_floats(source, name: str) -> np.ndarray:
    """Reads a floating-point dataset (float16/32/64), checks it is finite; returns float32."""
    source = _dataset(source, name)
    if source.dtype.kind != "f":
        raise BrokenRule(f"dataset '{name}' has dtype {source.dtype}; it must be floating point "
                         "(float16/32/64)")
    values = np.asarray(source[()])
    if not np.isfinite(values).all():
        raise BrokenRule(f"dataset '{name}' holds non-finite values (NaN or inf)")
    values32 = values.astype(np.float32)
    if not np.isfinite(values32).all():
        raise BrokenRule(f"dataset '{name}' holds values beyond the float32 range")
    return values32


def _read_grasp(source, frames: int) -> np.ndarray | None:
    """Reads the optional grasp flags [T] (integer or bool, values 0/1); returns uint8."""
    if source is None:
        return None
    source = _dataset(source, "grasp")
    if source.dtype.kind not in "biu":
        raise BrokenRule(f"dataset 'grasp' has dtype {source.dtype}; it must be integer or bool")
    if source.shape[0] != frames:
        raise BrokenRule(f"dataset 'grasp' has {source.shape[0]} frames, 'time' has T = {frames}")
    values = np.asarray(source[()])
    if not np.isin(values, (0, 1)).all():
        raise BrokenRule("dataset 'grasp' must hold only 0 and 1")
    return values.astype(np.uint8)


def _correspondence(value) -> bool:
    value = _scalar(value)
    if value is None:
        raise BrokenRule("push attribute 'correspondence' is missing (true: same particles in every "
                         "frame, as in simulation; false: point clouds)")
    if isinstance(value, bool) or (_is_int(value) and value in (0, 1)):
        return bool(value)
    raise BrokenRule(f"push attribute 'correspondence' must be a bool (or 0/1), got {_show(value)}")


def parse_push(datasets: Mapping, attrs: Mapping) -> Push:
    """Checks one push and returns it as float32 arrays (grasp uint8).

    Args:
        datasets: name -> array or h5py dataset (or None when absent) for PUSH_DATASETS.
        attrs: the push attributes; only 'correspondence' is read.
    """
    shapes = {name: _dataset(datasets.get(name), name).shape for name in ("object", "tool", "time", "action")}
    frames = shapes["time"][0]
    if frames < 2:
        raise BrokenRule(f"a push needs T >= 2 frames, got T = {frames}")
    for name in ("object", "tool"):
        if shapes[name][0] != frames:
            raise BrokenRule(f"dataset '{name}' has {shapes[name][0]} frames, 'time' has T = {frames}")
    if shapes["action"][0] < 1:
        raise BrokenRule("dataset 'action' must hold at least one value (A >= 1)")
    correspondence = _correspondence(attrs.get("correspondence"))
    arrays = {name: _read_floats(datasets[name], name) for name in shapes}
    steps = np.diff(arrays["time"])
    if not (steps > 0).all():
        i = int(np.argmax(steps <= 0))
        raise BrokenRule(f"dataset 'time' must be strictly increasing, but time[{i + 1}] = "
                         f"{arrays['time'][i + 1]} <= time[{i}] = {arrays['time'][i]} s")
    grasp = _read_grasp(datasets.get("grasp"), frames)
    return Push(correspondence=correspondence, grasp=grasp, **arrays)
