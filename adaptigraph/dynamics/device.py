"""Which torch device the model runs on: a GPU when torch sees one, else the CPU (the tested path)."""

from __future__ import annotations

import os

import torch

VARIABLE = "ADAPTIGRAPH_DEVICE"  # overrides "auto" everywhere: cpu, cuda, cuda:1, ...


def pick_device(name: str = "auto") -> torch.device:
    """`name` as torch spells it, or "auto": $ADAPTIGRAPH_DEVICE if set, else CUDA when available, else the CPU.

    Raises:
        ValueError: a device torch does not know or cannot use here (one line, naming it).
    """
    if name == "auto":
        name = os.environ.get(VARIABLE) or ("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"device {name!r}: not a torch device (cpu, cuda, cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: torch sees no CUDA GPU on this machine")
    return device
