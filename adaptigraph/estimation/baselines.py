"""The adaptation baselines of the paper's appendix, against which the learned model's few-shot estimation is
measured: both adapt to one object from the same interactions, and are judged on its other pushes.

- Simulator-based property adaptation: φ searched with the estimation's own Optuna search (`search.search`),
  each candidate scored by replaying the interactions in the material's simulator from their recorded
  start states (the discovery probe's replays, `sim.replay`, and errors, `discovery.replay_errors`); the
  simulator with that φ is then the model.
- Fine-tuning: a model without φ (the *Separate GNN*) trained further on the interactions themselves,
  starting from its weights (`dynamics.train.train` with `init`).

`replay_final_errors` (the simulator) and `model_final_errors` (a learned model) score them the same way: the
final-state Chamfer of the object after each held-out push, the evaluation's rollout metric.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from adaptigraph.discovery.fit import simulator_parameters
from adaptigraph.discovery.replay_errors import ReplayErrors
from adaptigraph.metrics import shape_distance
from adaptigraph.dynamics.config import TrainConfig
from adaptigraph.dynamics.learned import LearnedSimulator, denormalize_phi
from adaptigraph.dynamics.steps import contact_radius, cut_push
from adaptigraph.dynamics.train import train
from adaptigraph.dynamics.windows import StepPush
from adaptigraph.episodes import Episode, Push
from adaptigraph.estimation.objective import Objective, observations
from adaptigraph.estimation.search import Estimate, SearchConfig, search
from registry import Material

FINE_TUNE = TrainConfig(epochs=5, learning_rate=5e-5, lr_decay=0.5, batch_size=8, validation_fraction=0.0,
                        test_fraction=0.0)  # the best of 2-20 epochs at 5e-5-2e-4 on ropes of seed 650000 (3 pushes
# fitted, 2 checked): 20 epochs at 2e-4 overfit the 3 pushes (held-out 37.1 mm before, 44.5 after), 5 at 5e-5 37.0


@dataclass
class SimulatorAdaptation:
    properties: dict[str, float]  # the fitted φ, registry units
    estimate: Estimate  # normalized φ (the registry's property order), trials, cost (m: outline Chamfer)
    seconds: float


def adapt_in_simulator(material: Material, episode: Episode, pushes: int, config: SearchConfig,
                       replays) -> SimulatorAdaptation:
    """φ of one object from its first `pushes` pushes, each candidate scored by replaying them in the
    material's simulator (`replays`: an open `sim.replay.Replays` of the material)."""
    started = time.perf_counter()
    errors = ReplayErrors(replays, [replace(episode, pushes=episode.pushes[:pushes])], material)

    def per_push(candidates: np.ndarray) -> np.ndarray:  # [B, P] normalized -> [B, J] m
        _, out = errors.run([[simulator_parameters(material, c)] for c in np.atleast_2d(candidates)])
        return np.stack(out)

    names = list(material.properties)
    estimate = search(per_push, names, config)
    params = simulator_parameters(material, estimate.phi)
    return SimulatorAdaptation({k: float(params[k]) for k in names}, estimate, time.perf_counter() - started)


def replay_final_errors(material: Material, pushes: tuple[Push, ...], params: dict[str, float], tool_radius: float,
                        replays) -> np.ndarray:
    """[J] m: final-state Chamfer of each push replayed in the simulator with `params` against its recording."""
    finals = replays.run([(p, params, tool_radius, None) for p in pushes])
    return np.array([shape_distance(f[-1], p.object[-1]) for f, p in zip(finals, pushes)])


def model_final_errors(model: LearnedSimulator, episode: Episode, material: str, unit_phi: np.ndarray) -> np.ndarray:
    """[J] m: final-state Chamfer of the model's rollout of each push of `episode` with normalized φ."""
    return Objective(model, observations(model, episode, material), "chamfer", outcome="final").per_push(
        np.asarray(unit_phi, np.float64)[None])[0]


def fine_tune(model: LearnedSimulator, episode: Episode, material: str, pushes: int,
              config: TrainConfig = FINE_TUNE) -> tuple[LearnedSimulator, float]:
    """`model` trained further on the first `pushes` pushes of `episode`, and the seconds it took.

    The object's properties are not given to the training (a real object has none): its pushes carry the
    model's training-mean φ, so a model that uses φ sees the value it would be used with."""
    info = model.config.material(material)
    mean = dict(zip(info.properties, map(float, denormalize_phi(info.scales, info.mean_phi()))))
    contact = contact_radius(episode.tool, episode.tool_radius)
    steps = [StepPush(episode.name, k, material, cut_push(p, info.tool_travel, contact), mean)
             for k, p in enumerate(episode.pushes[:pushes])]
    started = time.perf_counter()
    result = train(model.config, replace(config, threads=torch.get_num_threads()), steps, [], progress=False,
                   init=model)
    return result.model.eval(), time.perf_counter() - started
