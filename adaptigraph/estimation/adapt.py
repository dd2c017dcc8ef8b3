"""Few-shot adaptation of one object: estimate φ from its first pushes, check it on the others."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptigraph.dynamics.learned import LearnedSimulator, denormalize_phi, normalize_phi
from adaptigraph.episodes import Episode
from adaptigraph.estimation.objective import Objective, Observations, observations
from adaptigraph.estimation.search import Estimate, SearchConfig, search


@dataclass
class Adaptation:
    episode: str
    properties: dict[str, float]  # estimated φ in registry units
    estimate: Estimate
    truth: dict[str, float] | None  # the file's properties, when it has them
    truth_normalized: np.ndarray | None
    error_before: float  # mean final-state cost on the check pushes with the training-mean φ
    error_after: float  # ... with the estimated φ
    checked_on: str  # "held-out pushes" or "estimation pushes" (when the episode has no others)

    def as_dict(self) -> dict:
        e = self.estimate
        return {"phi": self.properties, "phi_normalized": e.phi.tolist(), "std": e.std.tolist(),
                "belief_mean": e.mean.tolist(), "cost": e.cost, "error_before": self.error_before,
                "error_after": self.error_after, "checked_on": self.checked_on,
                "outside_training_range": e.outside_training_range, "at_domain_edge": e.at_domain_edge,
                "truth": self.truth, "seconds": e.seconds,
                "truth_normalized": None if self.truth_normalized is None else self.truth_normalized.tolist()}


def adapt(model: LearnedSimulator, episode: Episode, material: str, pushes: int | None, config: SearchConfig,
          cost: str = "chamfer", storage: str | None = None) -> Adaptation:
    """Estimate φ on the first `pushes` pushes (all when None); errors before/after on the rest."""
    info = model.config.material(material)
    fit = observations(model, episode, material, pushes)
    rest = episode.pushes[len(fit.pushes):]
    check = Observations(episode.name, material, tuple(observations(
        model, Episode(episode.name, episode.tool, episode.tool_radius, rest), material).pushes)) if rest else fit
    objective = Objective(model, fit, cost)
    estimate = search(objective.per_push, list(info.properties), config, storage=storage,
                      study_name=f"{episode.name}" if storage else None)
    checker = Objective(model, check, cost)
    before, after = checker(np.array([info.mean_phi(), estimate.phi]))
    values = denormalize_phi(info.scales, estimate.phi)
    truth = ({k: episode.properties[k] for k in info.properties}
             if episode.properties and set(info.properties) <= set(episode.properties) else None)
    unit_truth = normalize_phi(info.scales, [truth[k] for k in info.properties]) if truth else None
    return Adaptation(episode.name, dict(zip(info.properties, map(float, values))), estimate, truth, unit_truth,
                      float(before), float(after), "held-out pushes" if rest else "estimation pushes")
