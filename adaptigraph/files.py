"""Atomic writes: a file is written beside its target under a temporary name, then renamed onto it."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """A temporary path beside `path` to write to, renamed onto `path` when the block ends.

    A reader sees the old file or the whole new one, never half of it; on an error the temporary file
    is removed and `path` is left as it was. `suffix`: for writers that choose a format by the name's
    ending (numpy's .npz, matplotlib's .png).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
