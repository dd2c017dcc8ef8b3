"""Atomic, deterministic writing of episode files: validate each episode with the
reader's rules, write to a temporary file, and rename it onto the target on success."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from contextlib import suppress
from pathlib import Path

import h5py
import numpy as np

from .format import (FORMAT, VERSION, BrokenRule, Episode, Push, check_extra, check_number_map,
                     located, parse_episode_attrs, parse_episode_name, parse_push, parse_push_names,
                     parse_root)

# Positions dominate the file size; shuffle + gzip 4 is a good ratio at a modest CPU cost.
_COMPRESSED = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def _dump(mapping, attr: str) -> str | None:
    """JSON text of a {name: number} mapping, keys sorted so the bytes are reproducible."""
    if mapping is None:
        return None
    return json.dumps(check_number_map(mapping, attr), sort_keys=True)


def _episode_attrs(episode: Episode) -> dict:
    """The attributes of an episode group as written (None-valued fields are left out)."""
    attrs = {
        "tool": episode.tool,
        "tool_radius": episode.tool_radius,
        "properties": _dump(episode.properties, "properties"),
        "effects": _dump(episode.effects, "effects"),
        "seed": episode.seed,
    }
    attrs = {key: value for key, value in attrs.items() if value is not None}
    return {**attrs, **check_extra(episode.extra)}


def _push_names(count: int) -> list[str]:
    """'00'..'99', padded wider when an episode has 100 pushes or more."""
    width = max(2, len(str(count - 1)))
    return [f"{k:0{width}d}" for k in range(count)]


def _clean_push(push) -> Push:
    """The push checked by the reader's rules and converted to float32 / uint8."""
    if not isinstance(push, Push):
        raise BrokenRule(f"expected a Push, got {type(push).__name__}")
    datasets = {name: np.asarray(getattr(push, name)) for name in ("object", "tool", "time", "action")}
    datasets["grasp"] = None if push.grasp is None else np.asarray(push.grasp)
    return parse_push(datasets, {"correspondence": push.correspondence})


def _write_push(group: h5py.Group, push: Push) -> None:
    for name in ("object", "tool"):
        group.create_dataset(name, data=getattr(push, name), track_times=False, **_COMPRESSED)
    for name in ("time", "action", "grasp"):
        if getattr(push, name) is not None:
            group.create_dataset(name, data=getattr(push, name), track_times=False)
    group.attrs["correspondence"] = np.bool_(push.correspondence)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temporaries(path: Path) -> None:
    """Delete temporary files of writers to `path` whose process died (e.g. killed with SIGKILL)."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            tmp.unlink(missing_ok=True)


class EpisodeWriter:
    """Writes one episode file. Use as a context manager; the file appears at `path`
    only when the block exits cleanly, otherwise nothing on disk changes.

    Args:
        path: the target .h5 file; its directory must exist.
        material: the material of every episode (e.g. "rope").
        source: free text, "sim/<name>" or "measured/<rig>".
    """

    def __init__(self, path, material: str, source: str):
        self.path = Path(path)
        with located(self.path):
            self.material, self.source = parse_root(
                {"format": FORMAT, "version": VERSION, "material": material, "source": source})
        self._tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        self._file: h5py.File | None = None
        self._names: set[str] = set()

    def __enter__(self) -> EpisodeWriter:
        _remove_stale_temporaries(self.path)
        self._file = h5py.File(self._tmp, "w")
        try:
            for key, value in (("format", FORMAT), ("version", VERSION),
                               ("material", self.material), ("source", self.source)):
                self._file.attrs[key] = value
            self._episodes = self._file.create_group("episodes")
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self._commit()
        else:
            self._discard()
        return False

    def write(self, episode: Episode) -> None:
        """Validates `episode` (raising EpisodeFormatError naming it) and appends it to the file."""
        if self._file is None:
            raise RuntimeError("EpisodeWriter.write needs an open writer: `with EpisodeWriter(...) as w:`")
        episode, attrs = self._validate(episode)
        group = self._episodes.create_group(episode.name)
        for key, value in attrs.items():
            group.attrs[key] = value
        pushes = group.create_group("pushes")
        for name, push in zip(_push_names(len(episode.pushes)), episode.pushes):
            _write_push(pushes.create_group(name), push)
        self._names.add(episode.name)

    def _validate(self, episode) -> tuple[Episode, dict]:
        """Returns the cleaned episode and the attributes to write, or raises EpisodeFormatError."""
        name = getattr(episode, "name", None)
        with located(self.path, name if isinstance(name, str) else repr(name)):
            if not isinstance(episode, Episode):
                raise BrokenRule(f"expected an Episode, got {type(episode).__name__}")
            parse_episode_name(name)
            if name in self._names:
                raise BrokenRule("an episode of this name was already written to this file")
            fields = parse_episode_attrs(_episode_attrs(episode))
            if not isinstance(episode.pushes, (tuple, list)):
                raise BrokenRule(f"'pushes' must be a tuple of Push, got {type(episode.pushes).__name__}")
            names = parse_push_names(_push_names(len(episode.pushes)))
        pushes = []
        for push_name, push in zip(names, episode.pushes):
            with located(self.path, name, push_name):
                pushes.append(_clean_push(push))
        clean = Episode(name=name, pushes=tuple(pushes), **fields)
        return clean, _episode_attrs(clean)

    def _commit(self) -> None:
        """Close, fsync, then rename onto the target: readers never see a partial file."""
        file, self._file = self._file, None
        try:
            file.close()
            _fsync(self._tmp)
            os.replace(self._tmp, self.path)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        try:  # make the rename itself durable; not every platform can open a directory
            _fsync(self.path.parent)
        except OSError:
            pass

    def _discard(self) -> None:
        file, self._file = self._file, None
        try:
            if file is not None:
                with suppress(Exception):  # the file is being thrown away; keep the original error
                    file.close()
        finally:
            self._tmp.unlink(missing_ok=True)


def write_episodes(path, material: str, source: str, episodes: Iterable[Episode]) -> Path:
    """Writes `episodes` in order to `path` atomically; returns the path.

    Raises:
        EpisodeFormatError: an episode breaks the format; then nothing is written.
    """
    with EpisodeWriter(path, material, source) as writer:
        for episode in episodes:
            writer.write(episode)
    return Path(path)
