"""The estimation objective: how far the model's predicted push outcomes land from the observed ones.

Every candidate φ of a batch and every recorded push is one graph of a single batched rollout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from adaptigraph.dynamics.config import ModelInputError
from adaptigraph.dynamics.learned import LearnedSimulator, State
from adaptigraph.dynamics.steps import PushSteps, contact_radius, cut_push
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
    contact = contact_radius(episode.tool, episode.tool_radius)
    return Observations(episode.name, material, tuple(cut_push(p, info.tool_travel, contact) for p in pushes))


OUTCOMES = ("steps", "trajectory", "final")
HORIZON = 2  # model steps predicted from each observed step by the "steps" outcome
CHUNK_VERTICES = 4096  # vertices per batched rollout: candidates are evaluated a few at a time, so the
# network's [edges, hidden] buffers stay in cache. On 2 cores a 40-candidate grid of 5 rope pushes
# took 4.1 s as one batch of 46k vertices and 3.0 s in chunks of ~2.3k (measured)


class Objective:
    """cost(φ) = mean over pushes of the distance between predicted and observed outcomes.

    The distance is Chamfer (m) for point sets, or the MSE of corresponding points (m²) when the
    registry asks for it (e.g. box corners) and the data have correspondence. The outcome of a push is
    - `steps` (the default): from every `stride`-th observed step of the push, the next `horizon` steps
      predicted from the observed history and compared with what was observed, averaged;
    - `trajectory`: the whole push rolled out from its start, the distance averaged over its steps;
    - `final`: the whole push rolled out, only its final state compared (the paper's).
    A long rollout's accumulated error hides the physics the property changes; short horizons keep
    it: steps at horizon 2 rank held-out ropes' stiffness best, whole trajectories and final states
    worst (bench/bench_objective.py).
    """

    def __init__(self, model: LearnedSimulator, obs: Observations, cost: str = "chamfer", outcome: str = "steps",
                 horizon: int = HORIZON, stride: int = 1):
        if cost not in ("chamfer", "corner_mse"):
            raise ModelInputError(f"unknown estimation cost {cost!r} (chamfer | corner_mse)")
        if outcome not in OUTCOMES:
            raise ModelInputError(f"unknown push outcome {outcome!r} ({' | '.join(OUTCOMES)})")
        if int(stride) != stride or stride < 1:
            raise ModelInputError(f"estimation stride {stride!r}: must be a whole number of steps >= 1")
        if cost == "corner_mse" and not all(p.correspondence for p in obs.pushes):
            raise ModelInputError("corner_mse needs particle correspondence; these observations have none")
        self.model, self.obs, self.cost, self.outcome = model, obs, cost, outcome
        self.horizon = max(1, min(horizon, min(p.steps for p in obs.pushes)))
        self.stride = int(stride)
        # pushes of different lengths roll out together: tool paths are padded to one length (a batch
        # needs one tensor) and each push leaves the batch at its own last step
        longest = max(p.steps for p in obs.pushes)
        self.padded = [PushSteps(p.object, np.concatenate([p.tool, np.repeat(p.tool[-1:], longest - p.steps, 0)]),
                                 p.correspondence, p.contact,
                                 None if p.grasp is None else np.pad(p.grasp, (0, longest - p.steps)))
                       for p in obs.pushes]
        windows = (sum(len(self._starts(p)) for p in obs.pushes) if outcome == "steps" else len(obs.pushes))
        # vertices one candidate adds to a batched rollout
        self.vertices = sum(p.object.shape[1] + p.tool.shape[1] for p in obs.pushes) / len(obs.pushes) * windows
        self.evaluations = 0
        if outcome == "steps":
            self._windows()

    def _starts(self, push: PushSteps) -> range:
        """The observed steps a push's windows start from: every `stride`-th, from its first."""
        return range(0, push.steps - self.horizon + 1, self.stride)

    def _windows(self) -> None:
        """Every (push, start step) window of one candidate, push by push: its observed start, the tool's
        next `horizon` steps, what was observed there, and its first step's edges. Each candidate's copy
        differs only in φ, so the first step's edges and edge latents are built once, here."""
        k = self.horizon
        self.starts = [(j, t) for j, p in enumerate(self.obs.pushes) for t in self._starts(p)]
        pushes = [self.obs.pushes[j] for j, _ in self.starts]
        unit = np.zeros(len(self.model.config.material(self.obs.material).properties))
        self.state, self.tools = start_state(self.model, pushes, [self.obs.material] * len(pushes), [unit] * len(pushes),
                                             [t for _, t in self.starts], k)
        self.truth = torch.from_numpy(np.concatenate([p.object[t + 1:t + 1 + k] for p, (_, t) in zip(pushes, self.starts)],
                                                     axis=1).astype(np.float64))  # [k, No, 3]
        with torch.no_grad():
            self.first = self.model.shared_edges(self.state, self.tools[0])

    def distance(self, pred: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
        return chamfer(pred, truth) if self.cost == "chamfer" else mse(pred, truth)

    def per_push(self, candidates: np.ndarray) -> np.ndarray:
        """[B, J] cost of each candidate (normalized φ, [B, P]) on each push."""
        candidates = np.atleast_2d(np.asarray(candidates, np.float64))
        evaluate = self._steps if self.outcome == "steps" else self._rollouts
        size = max(1, int(CHUNK_VERTICES // self.vertices))  # candidates per rollout
        out = np.concatenate([evaluate(candidates[i:i + size]) for i in range(0, len(candidates), size)]
                             or [np.zeros((0, len(self.obs.pushes)))])
        self.evaluations += len(candidates)
        return out

    def _rollouts(self, candidates: np.ndarray) -> np.ndarray:
        out = np.zeros((len(candidates), len(self.obs.pushes)))
        pairs = [(b, j) for b in range(len(candidates)) for j in range(len(self.obs.pushes))]
        pairs.sort(key=lambda pair: -self.obs.pushes[pair[1]].steps)  # longest first: finished pushes leave
        with torch.no_grad():
            state, tools = start_state(self.model, [self.padded[j] for _, j in pairs], [self.obs.material] * len(pairs),
                                       [candidates[b] for b, _ in pairs])
            paths = self.model.trajectories(state, tools, [self.obs.pushes[j].steps for _, j in pairs])
        for pred, (b, j) in zip(paths, pairs):
            truth = torch.from_numpy(self.obs.pushes[j].object[1:].astype(np.float64))  # [S, N, 3]
            if self.outcome == "final":
                pred, truth = pred[-1:], truth[-1:]
            out[b, j] = float(self.distance(pred, truth).mean())
        return out

    def _steps(self, candidates: np.ndarray) -> np.ndarray:
        """Every (candidate, push, start step) is one graph of a single batched `horizon`-step rollout."""
        k, nb, base = self.horizon, len(candidates), self.state
        phi = torch.from_numpy(np.stack([self.model.phi_slots(self.obs.material, c) for c in candidates]))
        state = State(base.objects.repeat(1, nb, 1), base.tools.repeat(1, nb, 1), base.object_counts * nb,
                      base.tool_counts * nb, base.materials * nb, phi.repeat_interleave(len(self.starts), dim=0),
                      None if base.contact is None else base.contact.repeat(nb))
        with torch.no_grad():
            pred = self.model.rollout(state, self.tools.repeat(1, nb, 1), self.first.tiled(nb))  # [k, nb * No, 3]
        pred = pred.reshape(k, nb, -1, 3)
        out, at = np.zeros((nb, len(self.obs.pushes))), 0
        for j, p in enumerate(self.obs.pushes):  # windows come push by push within each candidate's copy
            nt, n = len(self._starts(p)), p.object.shape[1]
            truth = self.truth[:, None, at:at + nt * n].reshape(k, 1, nt, n, 3).expand(k, nb, nt, n, 3)
            d = self.distance(pred[:, :, at:at + nt * n].reshape(k, nb, nt, n, 3), truth)
            out[:, j] = d.mean(dim=(0, 2)).numpy()
            at += nt * n
        return out

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        """[B] mean cost over pushes."""
        return self.per_push(candidates).mean(axis=1)
