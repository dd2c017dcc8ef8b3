"""Point-set operations shared by simulators and models: farthest-point sampling."""

from __future__ import annotations

import numpy as np


def farthest_point_indices(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of `count` points chosen by farthest-point sampling, deterministic.

    Starts from the point farthest from the centroid, then repeatedly adds the point
    farthest from those chosen so far (ties: lowest index).

    Args:
        points: [N, D] coordinates.
        count: how many to keep, 1 <= count; all N are returned (in FPS order) if count >= N.
    Returns:
        [min(count, N)] int64 indices, in the order they were chosen.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0 or count < 1:
        raise ValueError(f"farthest-point sampling needs points and count >= 1, got N={n}, count={count}")
    count = min(count, n)
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    nearest = np.linalg.norm(points - points[chosen[0]], axis=1)
    for k in range(1, count):
        chosen[k] = int(np.argmax(nearest))
        nearest = np.minimum(nearest, np.linalg.norm(points - points[chosen[k]], axis=1))
    return chosen
