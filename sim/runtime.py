"""The per-process taichi runtime: initialized once, lazily, never at import time."""

from __future__ import annotations

import os

_INITIALIZED = False


def ensure_taichi() -> None:
    """Initialize taichi for deterministic CPU simulation (f64, one thread) in this process.

    taichi allows one program per process, so simulators run in worker processes, never threads;
    one CPU thread keeps a seed's results bit-identical.
    """
    global _INITIALIZED
    if _INITIALIZED:
        return
    os.environ.setdefault("TI_LOG_LEVEL", "warn")
    import taichi as ti

    ti.init(arch=ti.cpu, default_fp=ti.f64, default_ip=ti.i32, cpu_max_num_threads=1,
            offline_cache=True, random_seed=0, log_level=ti.WARN)
    _INITIALIZED = True
