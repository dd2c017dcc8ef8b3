"""Sensor models: what a rig's measurement does to the object's points that no simulator effect does.

Each takes episodes and returns new ones (the input is left as it was); the tool's track is left
exact, as a rig's tool pose comes from the robot, not the camera. They give the discovery benchmark
its mismatch cases that are on no effect list: i.i.d. noise, a calibration offset or scale error,
another sampling of the object (a different particle count along a rope), points the sensor misses,
and point clouds without correspondence.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from adaptigraph.episodes import Episode, Push
from adaptigraph.pointcloud import order_chain, resample_polyline


def _each_push(episodes: Sequence[Episode], change: Callable[[Push], np.ndarray]) -> list[Episode]:
    return [dataclasses.replace(e, pushes=tuple(dataclasses.replace(p, object=change(p).astype(np.float32))
                                                for p in e.pushes)) for e in episodes]


def with_noise(episodes: Sequence[Episode], sigma: float, seed: int) -> list[Episode]:
    """Independent Gaussian noise of `sigma` m on every coordinate of every point and frame."""
    rng = np.random.default_rng(seed)
    return _each_push(episodes, lambda p: p.object + rng.normal(scale=sigma, size=p.object.shape))


def with_offset(episodes: Sequence[Episode], offset: Sequence[float]) -> list[Episode]:
    """Every object point moved by `offset` (m, [3]): a camera-to-robot calibration off by a translation."""
    shift = np.asarray(offset, np.float64)
    if shift.shape != (3,):
        raise ValueError(f"offset {offset!r}: expected 3 numbers (m)")
    return _each_push(episodes, lambda p: p.object + shift)


def with_scale(episodes: Sequence[Episode], factor: float) -> list[Episode]:
    """Object points' table-plane coordinates scaled by `factor` about the world origin (a camera's scale
    error); heights are kept, so the object stays on the table."""
    if not np.isfinite(factor) or factor <= 0:
        raise ValueError(f"scale factor {factor!r}: must be a positive number")
    scale = np.array([factor, factor, 1.0])
    return _each_push(episodes, lambda p: p.object * scale)


def resampled_along(episodes: Sequence[Episode], count: int) -> list[Episode]:
    """Ropes sampled by `count` points at equal arc-length steps along the polyline through their points,
    ordered along the rope in each push's first frame (`order_chain`) and kept in that order in its later
    frames: another particle count and spacing than the simulator's. With correspondence, point i is the
    same fraction of the rope's length in every frame."""
    if count < 2:
        raise ValueError(f"count {count}: a curve needs at least 2 points")

    def resample(p: Push) -> np.ndarray:
        order = order_chain(np.asarray(p.object[0], np.float64))
        return np.stack([resample_polyline(np.asarray(f, np.float64)[order], count) for f in p.object])

    return _each_push(episodes, resample)


def with_dropped_points(episodes: Sequence[Episode], share: float, seed: int) -> list[Episode]:
    """Each push keeps a random (1 - `share`) of its points, the same ones in every frame (an occluded
    or out-of-view part of the object); at least one point stays."""
    if not 0 <= share < 1:
        raise ValueError(f"dropped share {share!r}: must be in [0, 1)")
    rng = np.random.default_rng(seed)

    def drop(p: Push) -> np.ndarray:
        n = p.object.shape[1]
        keep = np.sort(rng.permutation(n)[:max(1, round(n * (1 - share)))])
        return p.object[:, keep]

    return _each_push(episodes, drop)


def without_correspondence(episodes: Sequence[Episode], seed: int) -> list[Episode]:
    """Every frame's points in a random order of its own (a point cloud from a depth camera): the
    pushes are marked `correspondence=False`."""
    rng = np.random.default_rng(seed)
    out = []
    for e in episodes:
        pushes = tuple(dataclasses.replace(p, object=np.stack([f[rng.permutation(len(f))] for f in p.object]),
                                           correspondence=False) for p in e.pushes)
        out.append(dataclasses.replace(e, pushes=pushes))
    return out
