"""The estimation objective: how far the model's predicted push outcomes land from the observed ones.

Every candidate φ of a batch and every recorded push is one graph of a single batched rollout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from adaptigraph.dynamics.config import ModelInputError
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import PushSteps, cut_push
from adaptigraph.dynamics.windows import start_state
from adaptigraph.episodes import Episode
from adaptigraph.metrics import chamfer, mse


@dataclass(frozen=True)
class Observations:
    """One object's recorded interactions, cut into model steps."""

    episode: str
    material: str
    pushes: tuple[PushSteps, ...]


def observations(model: LearnedSimulator, episode: Episode, material: str, first: int | None = None) -> Observations:
    """The first `first` pushes of an episode (all when None), checked against what the model needs."""
    info = model.config.material(material)
    pushes = episode.pushes[:first] if first else episode.pushes
    if not pushes:
        raise ModelInputError(f"episode {episode.name!r} has no pushes to estimate from")
    for k, push in enumerate(pushes):
        if len(push.time) < model.config.history:
            raise ModelInputError(f"episode {episode.name!r}, push {k:02d}: {len(push.time)} frames, fewer than the "
                                  f"model's history of {model.config.history}")
    return Observations(episode.name, material, tuple(cut_push(p, info.tool_travel) for p in pushes))


class Objective:
    """cost(φ) = mean over pushes of the distance between predicted and observed final states.

    The distance is Chamfer (m) for point sets, or the MSE of corresponding points (m²) when the
    registry asks for it (e.g. box corners) and the data have correspondence.
    """

    def __init__(self, model: LearnedSimulator, obs: Observations, cost: str = "chamfer"):
        if cost not in ("chamfer", "corner_mse"):
            raise ModelInputError(f"unknown estimation cost {cost!r} (chamfer | corner_mse)")
        if cost == "corner_mse" and not all(p.correspondence for p in obs.pushes):
            raise ModelInputError("corner_mse needs particle correspondence; these observations have none")
        self.model, self.obs, self.cost = model, obs, cost
        # pushes of different lengths roll out together: tool paths are padded to one length (a batch
        # needs one tensor) and each push leaves the batch at its own last step
        longest = max(p.steps for p in obs.pushes)
        self.padded = [PushSteps(p.object, np.concatenate([p.tool, np.repeat(p.tool[-1:], longest - p.steps, 0)]),
                                 p.correspondence) for p in obs.pushes]
        self.evaluations = 0

    def per_push(self, candidates: np.ndarray) -> np.ndarray:
        """[B, J] cost of each candidate (normalized φ, [B, P]) on each push."""
        candidates = np.atleast_2d(np.asarray(candidates, np.float64))
        out = np.zeros((len(candidates), len(self.obs.pushes)))
        pairs = [(b, j) for b in range(len(candidates)) for j in range(len(self.obs.pushes))]
        pairs.sort(key=lambda pair: -self.obs.pushes[pair[1]].steps)  # longest first: finished pushes leave
        with torch.no_grad():
            state, tools = start_state(self.model, [self.padded[j] for _, j in pairs], [self.obs.material] * len(pairs),
                                       [candidates[b] for b, _ in pairs])
            finals = self.model.final_states(state, tools, [self.obs.pushes[j].steps for _, j in pairs])
        for pred, (b, j) in zip(finals, pairs):
            push = self.obs.pushes[j]
            truth = torch.from_numpy(push.object[-1].astype(np.float64))
            out[b, j] = float(chamfer(pred, truth) if self.cost == "chamfer" else mse(pred, truth))
        self.evaluations += len(candidates)
        return out

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        """[B] mean cost over pushes."""
        return self.per_push(candidates).mean(axis=1)
