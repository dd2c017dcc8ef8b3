"""Few-shot adaptation of one object: estimate φ from its first pushes, check it on the others."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptigraph.dynamics.config import ModelInputError
from adaptigraph.dynamics.learned import (
    LearnedSimulator,
    denormalize_phi,
    normalize_phi,
)
from adaptigraph.episodes import Episode
from adaptigraph.estimation.objective import Objective, Observations, observations
from adaptigraph.estimation.search import Estimate, SearchConfig, search
from registry import get_material


@dataclass
class Adaptation:
    episode: str
    properties: dict[str, float]  # estimated φ in registry units
    estimate: Estimate
    truth: dict[str, float] | None  # the file's properties, when it has them
    truth_normalized: np.ndarray | None
    error_before: float  # mean final-state cost on the check pushes with the training-mean φ (the
    # evaluation's rollout metric, whatever outcome the search fits)
    error_after: float  # ... with the estimated φ
    checked_on: str  # "held-out pushes" or "estimation pushes" (when the episode has no others)
    cost: str = "chamfer"  # the distance the costs are in: chamfer (m) or corner_mse (m²)
    error_truth: float | None = None  # ... with the true φ, when the file has it: what a perfect estimate gains

    def as_dict(self) -> dict:
        e = self.estimate
        return {"phi": self.properties, "phi_normalized": e.phi.tolist(), "std": e.std.tolist(),
                "belief_mean": e.mean.tolist(), "best_trial": None if e.best is None else e.best.tolist(),
                "cost": e.cost, "error_before": self.error_before, "error_after": self.error_after,
                "error_truth": self.error_truth, "checked_on": self.checked_on,
                "outside_training_range": e.outside_training_range, "at_domain_edge": e.at_domain_edge,
                "truth": self.truth, "seconds": e.seconds,
                "truth_normalized": None if self.truth_normalized is None else self.truth_normalized.tolist()}


def known_units(info, known: dict[str, float] | None) -> dict[int, float]:
    """{property index: normalized value} of the properties whose values are known (registry units)."""
    out = {}
    for name, value in (known or {}).items():
        if name not in info.properties:
            raise ModelInputError(f"known property {name!r}: not a property of {info.name} "
                                  f"(properties: {', '.join(info.properties)})")
        i = info.properties.index(name)
        out[i] = float(normalize_phi([info.scales[i]], [value])[0])
    return out


def _with_known(per_push, dims: int, known: dict[int, float]):
    """An objective over the free properties only: the known ones are filled in at their values."""
    free = [i for i in range(dims) if i not in known]

    def full(candidates: np.ndarray) -> np.ndarray:
        candidates = np.atleast_2d(candidates)
        out = np.empty((len(candidates), dims))
        out[:, free] = candidates
        for i, v in known.items():
            out[:, i] = v
        return out

    return (lambda c: per_push(full(c))), full, free


def adapt(model: LearnedSimulator, episode: Episode, material: str, pushes: int | None, config: SearchConfig,
          objective: dict | None = None, storage: str | None = None, known: dict[str, float] | None = None) -> Adaptation:
    """Estimate φ on the first `pushes` pushes (all when None); errors before/after on the rest.

    `objective`: keyword arguments of `Objective` (cost, horizon, stride); by default the registry's
    `estimation` declaration of the material.

    `known` holds properties whose values are known (registry units), e.g. a property of the rig shared
    by every object, fitted once on all of them: they are held there and only the others are searched.
    """
    info = model.config.material(material)
    fixed = known_units(info, known)
    fit = observations(model, episode, material, pushes)
    rest = episode.pushes[len(fit.pushes):]
    check = Observations(episode.name, material, tuple(observations(
        model, Episode(episode.name, episode.tool, episode.tool_radius, rest), material).pushes)) if rest else fit
    settings = get_material(material).estimation.objective() if objective is None else dict(objective)
    cost = settings.get("cost", "chamfer")
    per_push, full, free = _with_known(Objective(model, fit, **settings).per_push, len(info.properties), fixed)
    if free:
        estimate = search(per_push, [info.properties[i] for i in free], config, storage=storage,
                          study_name=f"{episode.name}" if storage else None)
    else:  # every property known: nothing to search, the estimate is the known values
        costs = per_push(np.zeros((1, 0)))
        estimate = Estimate(phi=np.zeros(0), cost=float(costs.mean()), mean=np.zeros(0), std=np.zeros(0),
                            outside_training_range=False, at_domain_edge=False)
    estimate.phi, estimate.mean = full(estimate.phi)[0], full(estimate.mean)[0]
    estimate.std = full(estimate.std)[0]
    if estimate.best is not None:
        estimate.best = full(estimate.best)[0]
    for i in fixed:
        estimate.std[i] = 0.0
    estimate.trials = [(full(np.asarray(x))[0].tolist(), c) for x, c in estimate.trials]
    if estimate.grid is not None:
        estimate.grid = full(estimate.grid)
    values = denormalize_phi(info.scales, estimate.phi)
    truth = ({k: episode.properties[k] for k in info.properties}
             if episode.properties and set(info.properties) <= set(episode.properties) else None)
    unit_truth = normalize_phi(info.scales, [truth[k] for k in info.properties]) if truth else None
    checker = Objective(model, check, cost, outcome="final")  # the evaluation's rollout metric
    before, after, *at_truth = checker(np.array([info.mean_phi(), estimate.phi]
                                                + ([] if unit_truth is None else [unit_truth])))
    return Adaptation(episode.name, dict(zip(info.properties, map(float, values))), estimate, truth, unit_truth,
                      float(before), float(after), "held-out pushes" if rest else "estimation pushes", cost,
                      float(at_truth[0]) if at_truth else None)
