"""Distances between particle sets, defined once: MSE (corresponding points), Chamfer and EMD.

Chamfer follows the original work: unsquared nearest-neighbour distance, averaged over each set,
the two directions summed. Pairwise distances are computed by explicit differences, never by
torch.cdist's matrix-product formula (it cancels badly in float32).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def pairwise_distances(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Euclidean distances. x: [..., N, D], y: [..., M, D] -> [..., N, M]."""
    return (x.unsqueeze(-2) - y.unsqueeze(-3)).norm(dim=-1)


def chamfer(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Chamfer distance, m. x: [..., N, D], y: [..., M, D] -> [...]."""
    d = pairwise_distances(x, y)
    return d.min(dim=-1).values.mean(dim=-1) + d.min(dim=-2).values.mean(dim=-1)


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
