"""Model predictive path integral control (MPPI; Williams et al., ICRA 2017, "Information theoretic MPC").

A plan is a mean action sequence U [T, d]. Each iteration samples K sequences V_k = clip(U + eps_k) with
temporally correlated Gaussian noise eps_k (an AR(1) process per action dimension, stationary std
`noise`), scores them with a batched cost S(V) -> [K], and moves U to the average of the samples weighted
by exp(-S_k / lambda) on costs normalized to [0, 1] within the batch, so `temperature` means the same
for any cost scale. The current mean is always one of the samples: an iteration never loses the best
plan it had. `shifted` warm-starts the next control step from the plan just executed.

Pure NumPy: the cost function decides how rollouts are batched (through the learned model, in chunks).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MPPIConfig:
    samples: int = 256  # K sequences per iteration (the current mean is one of them)
    iterations: int = 3  # updates of the mean per call
    temperature: float = 0.05  # lambda on costs normalized to [0, 1]: small -> nearly the best sample
    correlation: float = 0.5  # AR(1) coefficient of the noise from one action step to the next (0: white)

    def __post_init__(self):
        if self.samples < 2:
            raise ValueError(f"MPPI samples: {self.samples}; at least 2 (the mean and one perturbation)")
        if self.iterations < 1:
            raise ValueError(f"MPPI iterations: {self.iterations}; at least 1")
        if not self.temperature > 0:
            raise ValueError(f"MPPI temperature: {self.temperature}; must be > 0")
        if not 0 <= self.correlation < 1:
            raise ValueError(f"MPPI correlation: {self.correlation}; must be in [0, 1)")


@dataclass(frozen=True)
class MPPIResult:
    mean: np.ndarray  # [T, d] the plan after the last update (warm start for the next call)
    best: np.ndarray  # [T, d] the lowest-cost sequence evaluated
    best_cost: float
    costs: np.ndarray  # [iterations] the lowest cost seen after each iteration (non-increasing)


def correlated_noise(rng: np.random.Generator, samples: int, horizon: int, std: np.ndarray,
                     correlation: float) -> np.ndarray:
    """[samples, horizon, d] AR(1) noise: eps_0 ~ N(0, std^2), eps_t = c eps_{t-1} + sqrt(1 - c^2) N(0, std^2),
    so every step has std `std` and neighbouring steps correlate by `correlation`."""
    std = np.asarray(std, np.float64)
    white = rng.standard_normal((samples, horizon, std.size)) * std
    out = np.empty_like(white)
    out[:, 0] = white[:, 0]
    keep = np.sqrt(1.0 - correlation ** 2)
    for t in range(1, horizon):
        out[:, t] = correlation * out[:, t - 1] + keep * white[:, t]
    return out


def weights(costs: np.ndarray, temperature: float) -> np.ndarray:
    """[K] MPPI weights summing to 1: exp(-(S - min S) / (lambda (max S - min S))); equal costs weigh alike.
    Infinite or NaN costs (an infeasible sample) get weight 0 unless every cost is such."""
    costs = np.asarray(costs, np.float64)
    finite = np.isfinite(costs)
    if not finite.any():
        return np.full(len(costs), 1.0 / len(costs))
    low, high = costs[finite].min(), costs[finite].max()
    spread = high - low if high > low else 1.0
    w = np.where(finite, np.exp(-(np.where(finite, costs, high) - low) / (temperature * spread)), 0.0)
    return w / w.sum()


def mppi(cost: Callable[[np.ndarray], np.ndarray], mean: np.ndarray, low: np.ndarray, high: np.ndarray,
         noise: np.ndarray, config: MPPIConfig, rng: np.random.Generator) -> MPPIResult:
    """Improve the plan `mean` [T, d] against `cost` ([K, T, d] -> [K], lower is better).

    low, high [d]: action bounds (samples are clipped to them); noise [d]: the sampling std per action
    dimension, in action units.
    """
    mean = np.clip(np.asarray(mean, np.float64), low, high)
    if mean.ndim != 2:
        raise ValueError(f"MPPI mean: shape {mean.shape}; expected [horizon, action dimensions]")
    best, best_cost, history = mean.copy(), np.inf, []
    for _ in range(config.iterations):
        eps = correlated_noise(rng, config.samples - 1, *mean.shape[:1], noise, config.correlation)
        candidates = np.concatenate([mean[None], np.clip(mean[None] + eps, low, high)])
        costs = np.asarray(cost(candidates), np.float64)
        if costs.shape != (len(candidates),):
            raise ValueError(f"MPPI cost: returned shape {costs.shape} for {len(candidates)} sequences")
        i = int(np.argmin(np.where(np.isfinite(costs), costs, np.inf)))
        if costs[i] < best_cost:
            best, best_cost = candidates[i].copy(), float(costs[i])
        mean = np.tensordot(weights(costs, config.temperature), candidates, axes=1)
        history.append(best_cost)
    return MPPIResult(mean=mean, best=best, best_cost=best_cost, costs=np.asarray(history))


def random_shooting(cost: Callable[[np.ndarray], np.ndarray], horizon: int, low: np.ndarray, high: np.ndarray,
                    samples: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The baseline (what the paper's released code calls MPPI): the best of `samples` uniform sequences."""
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    candidates = rng.uniform(low, high, size=(samples, horizon, low.size))
    costs = np.asarray(cost(candidates), np.float64)
    i = int(np.argmin(costs))
    return candidates[i], float(costs[i])


def shifted(plan: np.ndarray) -> np.ndarray:
    """The warm start after executing plan[0]: the rest moved forward, the last action repeated."""
    plan = np.asarray(plan)
    return np.concatenate([plan[1:], plan[-1:]]) if len(plan) > 1 else plan.copy()
