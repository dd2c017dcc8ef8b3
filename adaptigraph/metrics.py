"""Distances between particle sets, defined once: MSE (corresponding points), Chamfer and EMD; and
the exact upper bound of a rate.

Chamfer follows the original work: unsquared nearest-neighbour distance, averaged over each set,
the two directions summed. Pairwise distances are computed by explicit differences, never by
torch.cdist's matrix-product formula (it cancels badly in float32); the nearest neighbour is found on
squared distances, and only the N + M nearest are square-rooted.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.stats import beta


def squared_distances(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances by explicit differences, one coordinate at a time (no [..., N, M, D]
    temporary: 3x faster than a norm over one). x: [..., N, D], y: [..., M, D] -> [..., N, M]."""
    d2 = (x[..., :, None, 0] - y[..., None, :, 0]).square_()
    for k in range(1, x.shape[-1]):
        d2 += (x[..., :, None, k] - y[..., None, :, k]).square_()
    return d2


def chamfer(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Chamfer distance, m. x: [..., N, D], y: [..., M, D] -> [...]."""
    d2 = squared_distances(x, y)
    return d2.amin(dim=-1).sqrt().mean(dim=-1) + d2.amin(dim=-2).sqrt().mean(dim=-1)


def shape_distance(pred, truth) -> float:
    """Chamfer between two point sets given as arrays (m), in float64: [N, D], [M, D]."""
    return float(chamfer(torch.from_numpy(np.asarray(pred, np.float64)), torch.from_numpy(np.asarray(truth, np.float64))))


def mse(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared distance of corresponding points, m². x, y: [..., N, D] -> [...]."""
    return ((x - y) ** 2).sum(dim=-1).mean(dim=-1)


def emd(x: np.ndarray, y: np.ndarray) -> float:
    """Earth mover's distance with uniform weights: mean distance of the optimal one-to-one matching, m.

    x: [N, D], y: [M, D]. With N != M the min(N, M) best-matched pairs are averaged.
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    cost = np.linalg.norm(x[:, None, :] - y[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def rate_upper_bound(events: int, trials: int, level: float = 0.95) -> float:
    """The exact (Clopper-Pearson) one-sided `level` upper confidence bound of a rate seen `events` times
    in `trials` (0 events in 20 trials: 13.9%)."""
    if trials < 1 or not 0 <= events <= trials:
        raise ValueError(f"rate bound: {events} events in {trials} trials")
    return 1.0 if events == trials else float(beta.ppf(level, events + 1, trials - events))


def rate_interval(events: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) two-sided `level` confidence interval of a rate seen `events` times in
    `trials` (the two-sided companion of `rate_upper_bound`)."""
    if trials < 1 or not 0 <= events <= trials:
        raise ValueError(f"rate interval: {events} events in {trials} trials")
    tail = (1.0 - level) / 2
    low = 0.0 if events == 0 else float(beta.ppf(tail, events, trials - events + 1))
    high = 1.0 if events == trials else float(beta.ppf(1.0 - tail, events + 1, trials - events))
    return low, high
