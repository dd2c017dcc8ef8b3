"""Property search with Optuna over the extended normalized domain, in batches of candidates.

A regular grid first (the belief's, so the error landscape costs no extra evaluations), then GP-based
Bayesian optimization for one or two properties, CMA-ES for more; each batch of trials is asked
together, evaluated in one batched model rollout, and told together.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

EDGE = 0.02  # an estimate within this (normalized) distance of the domain's edge is flagged


@dataclass(frozen=True)
class SearchConfig:
    trials: int = 50  # objective evaluations (the original: 50 calls)
    batch: int = 10  # candidates asked, evaluated in one rollout, then told together (CMA-ES, TPE, random)
    gp_batch: int = 1  # ... for the GP after its startup grid: with trials pending its q-batch acquisition
    # costs ~3x a sequential ask (10 asks: 1.2 s in batches of 10, 0.38 s one at a time, measured), while
    # the model evaluates a few candidates at a time anyway (see objective.CHUNK_VERTICES)
    startup: int = 40  # space-filling trials before the GP (the original: 20 of 50); for one property the belief
    # grid itself, so its evaluations serve both the search and the belief. On a CPU one batched rollout of
    # the grid costs less than the GP's asks (~65 ms each), so most of the budget goes to the grid
    extension: float = 0.2  # search [-e, 1 + e] in normalized units: objects beyond the training range
    sampler: str = "auto"  # auto (GP for one or two properties, CMA-ES beyond) | gp | cmaes | tpe | random.
    # Two: after the 6 x 6 grid the GP's 14 trials land within 0.01 of a smooth bowl's minimum, CMA-ES's
    # within 0.01-0.09 (14 trials are two of its generations); the GP's asks cost ~50 ms each (measured)
    seed: int = 0
    temperature: float = 0.4  # τ of the belief π(φ) ∝ exp(-(C(φ) - C*) / (τ C*)), C the mean cost over pushes.
    # Chosen on the tuning base (quick, data seed 0, training seeds 0 and 1, 40 held-out ropes, 3 pushes):
    # Spearman of the belief mean 0.869 / 0.839 at 0.05, 0.914 / 0.870 at 0.2, 0.923 / 0.877 at 0.4, with
    # the held-out error after adaptation 19.4 / 19.4, 18.9 / 19.3, 18.7 / 19.4 mm (bench/README.md)
    estimate: str = "auto"  # mean (the belief's mean) | best (the best trial's φ) | auto: mean for one property,
    # whose 40-point grid resolves the belief, best for several (a 6-per-dimension grid is 0.28 apart; the
    # sampler's trials close in between its points). A best trial on a noisy landscape lands on one of its
    # dips: on the tuning base the grid's best ranked stiffness at Spearman 0.865 / 0.811 (held-out error
    # after adaptation 19.0 / 19.8 mm)
    grid: int = 40  # belief grid points for one property: 0.036 apart
    grid_many: int = 6  # ... per dimension for several (6 x 6 for two, 0.28 apart): the startup itself when it
    # fits, so the belief and the landscape cost no evaluations beyond the trials (a 15 x 15 grid was 225 more)


@dataclass
class Estimate:
    phi: np.ndarray  # [P] normalized estimate: the belief's mean or the best trial (SearchConfig.estimate)
    cost: float  # the least mean cost over pushes any trial reached (at `best`)
    mean: np.ndarray  # [P] belief mean, normalized
    std: np.ndarray  # [P] belief standard deviation, normalized
    outside_training_range: bool  # the estimate lies outside [0, 1] in some property
    at_domain_edge: bool  # the best trial lies at the edge of the searched domain: the model cannot tell
    trials: list[tuple[list[float], float]] = field(default_factory=list)  # (φ, cost) in trial order
    grid: np.ndarray | None = None  # [G, P] belief grid, normalized
    grid_costs: np.ndarray | None = None  # [G] mean cost on the grid: the error landscape
    seconds: float = 0.0
    best: np.ndarray | None = None  # [P] normalized φ of the best trial


def make_sampler(config: SearchConfig, dims: int, startup: int | None = None):
    """`startup`: trials before the GP models the costs (default config.startup; the grid's size)."""
    import optuna

    kind = config.sampler if config.sampler != "auto" else ("gp" if dims <= 2 else "cmaes")
    if kind == "gp":
        with warnings.catch_warnings():  # deterministic_objective is experimental in Optuna 5: said once, here
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.GPSampler(seed=config.seed, deterministic_objective=True,
                                             n_startup_trials=config.startup if startup is None else startup)
    if kind == "cmaes":  # its initial step: Optuna's default, a sixth of the domain (sigma0 is deprecated)
        return optuna.samplers.CmaEsSampler(seed=config.seed, n_startup_trials=0, warn_independent_sampling=False)
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=config.seed, n_startup_trials=config.startup)
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=config.seed)
    raise ValueError(f"unknown sampler {config.sampler!r} (auto | gp | cmaes | tpe | random)")


def grid_points(dims: int, config: SearchConfig) -> np.ndarray:
    """[G, dims] the regular belief grid over the searched domain, first dimension slowest."""
    axis = np.linspace(-config.extension, 1 + config.extension, config.grid if dims == 1 else config.grid_many)
    return np.stack(np.meshgrid(*[axis] * dims, indexing="ij"), axis=-1).reshape(-1, dims)


def belief(per_push: Callable[[np.ndarray], np.ndarray], dims: int, config: SearchConfig):
    """Mean and std of π(φ) ∝ exp(-(C(φ) - C*) / (τ C*)) on a grid over the searched domain, C the mean
    cost over pushes and C* its least value on the grid.

    Every push's evidence counts (a product over pushes, as for independent observations); scaled by
    C*, τ is relative, so the belief's width depends neither on the object's size nor on the cost's
    unit. (A mixture over pushes, the mean of each push's exp(-c / (τ C*)), let one push that fits
    any φ decide: on the tuning base its mean ranked held-out ropes' stiffness at Spearman 0.75 / 0.73 at
    τ = 0.05 and 0.870 / 0.874 at τ = 0.4, against the product's 0.869 / 0.839 and 0.923 / 0.877.)
    """
    grid = grid_points(dims, config)
    costs = per_push(grid).mean(axis=1)  # [G]
    scale = max(costs.min(), 1e-12) * config.temperature
    weights = np.exp(-(costs - costs.min()) / scale)
    weights /= weights.sum()
    mean = weights @ grid
    std = np.sqrt(np.maximum(weights @ (grid - mean) ** 2, 0.0))
    return mean, std, grid, costs


def search(per_push: Callable[[np.ndarray], np.ndarray], names: list[str], config: SearchConfig,
           storage: str | None = None, study_name: str | None = None) -> Estimate:
    """Minimize the mean over pushes of `per_push` ([B, P] normalized candidates -> [B, J] costs)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    kind = estimate_kind(config, len(names))  # an unknown kind fails before any evaluation
    started = time.perf_counter()
    # The GP's small NumPy/SciPy linear algebra runs on a single BLAS thread: threaded, the idle OpenBLAS
    # workers keep spinning after each ask and take the cores from the model's next evaluation. A
    # single-candidate rollout took ~130 ms after an ask and 61 ms alone (2 cores, measured); Optuna's
    # own OPENBLAS_NUM_THREADS switch comes too late once NumPy has loaded its BLAS.
    with threadpool_limits(limits=1, user_api="blas"):
        return _search(per_push, names, config, storage, study_name, started, kind)


def _search(per_push, names, config, storage, study_name, started, kind: str) -> Estimate:
    import optuna

    low, high = -config.extension, 1.0 + config.extension
    dims = len(names)
    many = grid_points(dims, config) if dims > 1 else None
    gridded = dims > 1 and config.startup and len(many) <= min(config.startup, config.trials)
    sampler = make_sampler(config, dims, len(many) if gridded else None)
    batch = config.gp_batch if isinstance(sampler, optuna.samplers.GPSampler) else config.batch
    study = optuna.create_study(direction="minimize", sampler=sampler, storage=storage,
                                study_name=study_name, load_if_exists=False)
    first, points = batch, np.zeros((0, dims))  # the first batch's size and the points enqueued
    if dims == 1 and config.startup:  # a regular grid covers one property better than random draws
        points = np.linspace(low, high, min(config.startup, config.trials))[:, None]
        first = len(points)
    elif gridded:  # several properties: the belief grid first (it is the landscape's heat map), then the sampler
        points, first = many, len(many)
    elif config.startup and 3 ** dims <= min(config.startup, config.trials):  # corners, edges and centre
        points = np.stack(np.meshgrid(*[[0.0, 0.5, 1.0]] * dims, indexing="ij"), -1).reshape(-1, dims)
    for point in points:
        study.enqueue_trial({n: float(v) for n, v in zip(names, point)})
    trials: list[tuple[list[float], float]] = []
    seen: dict[tuple, np.ndarray] = {}  # per-push costs of every evaluated candidate: the belief grid reuses them

    def remembered(candidates: np.ndarray) -> np.ndarray:
        keys = [tuple(np.round(c, 12)) for c in candidates]
        todo = [i for i, k in enumerate(keys) if k not in seen]
        if todo:
            for i, row in zip(todo, per_push(candidates[todo])):
                seen[keys[i]] = row
        return np.stack([seen[k] for k in keys])

    while len(trials) < config.trials:
        # the first batch is the whole startup grid: one batched rollout evaluates it
        size = first if not trials else batch
        asked = [study.ask() for _ in range(min(size, config.trials - len(trials)))]
        candidates = np.array([[t.suggest_float(n, low, high) for n in names] for t in asked])
        costs = remembered(candidates).mean(axis=1)
        for trial, x, c in zip(asked, candidates, costs):
            study.tell(trial, float(c))
            trials.append((x.tolist(), float(c)))
    best = min(trials, key=lambda t: t[1])
    mean, std, grid, landscape = belief(remembered, len(names), config)
    top = np.asarray(best[0])
    phi = mean.copy() if kind == "mean" else top
    return Estimate(phi=phi, cost=best[1], mean=mean, std=std,
                    outside_training_range=bool(np.any((phi < 0) | (phi > 1))),
                    at_domain_edge=bool(np.any((top < low + EDGE) | (top > high - EDGE))),
                    trials=trials, grid=grid, grid_costs=landscape, seconds=time.perf_counter() - started, best=top)


def estimate_kind(config: SearchConfig, dims: int) -> str:
    """What the estimate is: the belief's mean or the best trial (`SearchConfig.estimate`)."""
    if config.estimate not in ("auto", "mean", "best"):
        raise ValueError(f"unknown estimate {config.estimate!r} (auto | mean | best)")
    return ("mean" if dims == 1 else "best") if config.estimate == "auto" else config.estimate
