"""Model files: the state_dict plus the config that rebuilds the module, loaded with weights_only=True."""

from __future__ import annotations

from pathlib import Path

import torch

from adaptigraph.dynamics.config import ModelConfig
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.files import atomic_path

FORMAT = "adaptigraph-model"
VERSION = 1


class ModelFileError(ValueError):
    """A model file that cannot be used; the message is one line naming the file."""


def save_model(model: LearnedSimulator, path: str | Path, extra: dict | None = None) -> Path:
    """Write atomically (temporary file, then rename). `extra` holds JSON-able provenance."""
    path = Path(path)
    payload = {"format": FORMAT, "version": VERSION, "config": model.config.to_dict(),
               "state_dict": model.state_dict(), "extra": extra or {}}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[LearnedSimulator, dict]:
    """Rebuild a model from its file; returns (model in eval mode on `device`, extra)."""
    try:
        payload = torch.load(path, weights_only=True, map_location="cpu")
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such model file") from None
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means "not a model file of ours"
        raise ModelFileError(f"{path}: not a readable model file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not an adaptigraph model file (format attribute missing)")
    if payload.get("version") != VERSION:
        raise ModelFileError(f"{path}: model file version {payload.get('version')} is not {VERSION}")
    try:
        config = ModelConfig.from_dict(payload["config"])
    except (TypeError, KeyError, ValueError) as exc:
        raise ModelFileError(f"{path}: its config does not match this version of the code ({exc})") from None
    model = LearnedSimulator(config)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[1].strip() if len(str(exc).splitlines()) > 1 else str(exc)
        raise ModelFileError(f"{path}: weights do not fit the model its config builds ({first})") from None
    model.to(device).eval()
    return model, payload.get("extra", {})
