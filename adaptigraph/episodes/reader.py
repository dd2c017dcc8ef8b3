"""Streaming, validating reading of episode files: one Episode at a time, read from
disk only when asked for, each checked against the format rules."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import h5py

from .format import (EPISODE_ATTRS, PUSH_DATASETS, ROOT_ATTRS, BrokenRule, Episode,
                     EpisodeFormatError, MissingEpisodeError, Push, located, parse_episode_attrs,
                     parse_push, parse_push_names, parse_root)

# What h5py raises for missing, truncated or corrupt files, or damaged chunks while reading.
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError)


def _read_attrs(attrs: h5py.AttributeManager, known: tuple[str, ...], unknown: bool = False) -> dict:
    """The attributes named in `known`, plus (when `unknown`) every other readable one."""
    values = {}
    for key in attrs.keys():
        if key in known:
            values[key] = attrs[key]
        elif unknown:
            try:
                values[key] = attrs[key]
            except (OSError, TypeError, ValueError):
                pass  # a type h5py cannot decode; the format does not need it
    return values


class EpisodeReader:
    """Reads one episode file lazily. Use as a context manager.

    Opening checks the root attributes and that /episodes exists; each episode is read
    and validated only when `read` is called or the iteration reaches it.

    Args:
        path: the .h5 file; it is opened read-only, nothing on disk changes.
    Raises:
        EpisodeFormatError: the file is unreadable or its root breaks the format.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.file = str(path)
        with self._reading():
            if not self.path.is_file():
                raise BrokenRule("not a readable HDF5 file (no such file)")
            self._h5 = h5py.File(self.path, "r")
        try:
            with self._reading():
                self.material, self.source = parse_root(_read_attrs(self._h5.attrs, ROOT_ATTRS))
                episodes = self._h5.get("episodes")
                if not isinstance(episodes, h5py.Group):
                    raise BrokenRule("group '/episodes' is missing")
                self.names: list[str] = list(episodes.keys())
                self._known = set(self.names)
        except BaseException:
            self._h5.close()
            raise
        self._episodes = episodes

    def __enter__(self) -> EpisodeReader:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close()
        return False

    def close(self) -> None:
        self._h5.close()

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[Episode]:
        """Yields the episodes in file order, each read and validated when reached."""
        for name in self.names:
            yield self.read(name)

    def read(self, name: str) -> Episode:
        """Reads and validates one episode.

        Raises:
            EpisodeFormatError: the episode breaks the format (MissingEpisodeError, also a
                KeyError, when the file holds no episode of that name).
        """
        if not self._h5:
            raise ValueError(f"{self.file}: the EpisodeReader is closed")
        if name not in self._known:
            raise MissingEpisodeError(self.file, f"no such episode (the file holds {len(self.names)})",
                                      name)
        with self._reading(name):
            group = self._episodes[name]
            if not isinstance(group, h5py.Group):
                raise BrokenRule("an episode must be a group")
            fields = parse_episode_attrs(_read_attrs(group.attrs, EPISODE_ATTRS, unknown=True))
            pushes = group.get("pushes")
            if not isinstance(pushes, h5py.Group):
                raise BrokenRule("group 'pushes' is missing")
            order = parse_push_names(list(pushes.keys()))
        return Episode(name=name, pushes=tuple(self._read_push(name, pushes, k) for k in order),
                       **fields)

    def _read_push(self, episode: str, pushes: h5py.Group, key: str) -> Push:
        with self._reading(episode, key):
            group = pushes[key]
            if not isinstance(group, h5py.Group):
                raise BrokenRule("a push must be a group")
            datasets = {name: group.get(name) for name in PUSH_DATASETS}
            return parse_push(datasets, _read_attrs(group.attrs, ("correspondence",)))

    @contextmanager
    def _reading(self, episode: str | None = None, push: str | None = None) -> Iterator[None]:
        """Reports broken rules and h5py failures as one-line EpisodeFormatErrors."""
        with located(self.file, episode, push):
            try:
                yield
            except EpisodeFormatError:
                raise
            except _H5_ERRORS as err:
                detail = " ".join(str(err).split()) or type(err).__name__
                raise BrokenRule(f"not a readable HDF5 file ({detail})") from err


def validate_file(path) -> dict:
    """Reads and checks every episode of a file.

    Returns:
        {"file", "material", "source", "episodes", "pushes", "frames"}: counts of
        episodes, pushes and frames (sum of T over all pushes).
    Raises:
        EpisodeFormatError: at the first broken rule.
    """
    with EpisodeReader(path) as reader:
        pushes = frames = 0
        for episode in reader:
            pushes += len(episode.pushes)
            frames += sum(int(push.time.shape[0]) for push in episode.pushes)
        return {"file": str(path), "material": reader.material, "source": reader.source,
                "episodes": len(reader), "pushes": pushes, "frames": frames}
