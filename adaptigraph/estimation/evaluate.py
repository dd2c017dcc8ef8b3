"""How well estimation works on held-out simulated objects: φ error, rank correlation, error reduction."""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from adaptigraph.dynamics.compare import BINS
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.seeds import t_interval
from adaptigraph.episodes import EpisodeReader
from adaptigraph.estimation.adapt import Adaptation, adapt
from adaptigraph.estimation.search import SearchConfig


def adapt_file(model: LearnedSimulator, path: str, names: set[str] | None, pushes: int | None,
               config: SearchConfig, objective: dict | None = None) -> list[Adaptation]:
    """Adapt to each (named) episode of a file, streaming it (`objective`: as `adapt`'s)."""
    out = []
    with EpisodeReader(path) as reader:
        for episode in reader:
            if names is None or episode.name in names:
                out.append(adapt(model, episode, reader.material, pushes, config, objective))
    return out


def score(adaptations: list[Adaptation]) -> dict:
    """Absolute error of normalized φ, Spearman of estimated vs true φ, relative error reduction.

    Only episodes with known true properties count.
    """
    known = [a for a in adaptations if a.truth_normalized is not None]
    if not known:
        raise ValueError("no episode has true properties to score against")
    est = np.array([a.estimate.phi for a in known])
    true = np.array([a.truth_normalized for a in known])
    before = np.array([a.error_before for a in known])
    after = np.array([a.error_after for a in known])
    truth = np.array([np.nan if a.error_truth is None else a.error_truth for a in known])
    rho = [float(spearmanr(est[:, d], true[:, d]).statistic) if len(known) > 2 else float("nan")
           for d in range(est.shape[1])]
    return {"objects": len(known), "abs_error_normalized": np.abs(est - true).mean(axis=0).tolist(),
            "spearman": rho, "error_before": float(before.mean()), "error_after": float(after.mean()),
            "error_reduction": float(1.0 - after.mean() / before.mean()),
            "checked_on": sorted({a.checked_on for a in known}),
            "error_truth": float(truth.mean()), "bins": _bins(true[:, 0], before, after, truth)}


def _bins(unit: np.ndarray, before: np.ndarray, after: np.ndarray, truth: np.ndarray) -> list[dict]:
    """Per bin of the first property's true normalized value: the errors before and after adaptation and
    with the true φ (what a perfect estimate would reach: near the training mean, about the error before),
    and the paired change after − before with its 95% t-interval (NaN for fewer than 2 objects)."""
    edges = np.linspace(0.0, 1.0, BINS + 1)
    index = np.clip(np.searchsorted(edges, unit, side="right") - 1, 0, BINS - 1)  # outside [0, 1]: the end bins
    out = []
    for b in range(BINS):
        mine = index == b
        mean = (lambda x: float(x[mine].mean())) if mine.any() else (lambda x: float("nan"))  # noqa: E731
        change = after[mine] - before[mine]
        out.append({"low": float(edges[b]), "high": float(edges[b + 1]), "objects": int(mine.sum()),
                    "error_before": mean(before), "error_after": mean(after), "error_truth": mean(truth),
                    "change_interval": list(t_interval(change))})
    return out
