"""Curiosity-driven interaction: choose the push the model predicts will move the object most.

Candidates are scored by Chamfer(current, predicted) with the paper's penalties (object leaving the
workspace, tool starting closer than d_min to the object), and refined by MPPI iterations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.metrics import chamfer
from adaptigraph.planning.mppi import MPPIConfig
from adaptigraph.planning.push import outside, predict_pushes, search_push, start_gaps

PENALTY = 1.0  # m of Chamfer: outweighs any displacement a push can cause


@dataclass(frozen=True)
class CuriosityConfig:
    samples: int = 64  # candidate pushes per MPPI iteration (hundreds, not 20 000, on a CPU)
    iterations: int = 2  # MPPI updates after the first sampling of pushes aimed at the object
    temperature: float = 0.05  # MPPI lambda on the batch-normalized scores (planning.mppi.weights)
    noise: float = 0.03  # m, std of MPPI perturbations of a push's start and end
    min_distance: float = 0.02  # m, d_min: the tool may not start closer than this to the object
    seed: int = 0


def score(model: LearnedSimulator, material: str, obj: np.ndarray, actions: np.ndarray, unit_phi: np.ndarray,
          workspace: tuple[float, float, float, float], config: CuriosityConfig,
          shape: np.ndarray | None = None, contact: float = 0.0) -> np.ndarray:
    """[C] predicted Chamfer displacement of each candidate push (of a tool of `shape`, see `planning.push.tool_path`,
    and contact radius `contact`, `dynamics.steps.contact_radius`) minus the penalties."""
    final = predict_pushes(model, material, obj, actions, unit_phi, shape, contact=contact)
    gain = chamfer(final, torch.from_numpy(obj.astype(np.float64)).expand(len(final), -1, -1)).numpy()
    return gain - PENALTY * outside(final, workspace) - PENALTY * (start_gaps(actions, obj) < config.min_distance)


def sample_actions(obj: np.ndarray, count: int, push_length: tuple[float, float],
                   rng: np.random.Generator) -> np.ndarray:
    """Pushes aimed near the object from random directions, of a length in `push_length` (m)."""
    centre = obj[rng.integers(len(obj), size=count), :2] + rng.normal(scale=0.02, size=(count, 2))
    angle = rng.uniform(0, 2 * np.pi, count)
    direction = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    length = rng.uniform(*push_length, size=count)
    back = rng.uniform(0.03, 0.06, size=count)
    start = centre - back[:, None] * direction
    return np.concatenate([start, start + length[:, None] * direction], axis=1)


def choose_push(model: LearnedSimulator, material: str, obj: np.ndarray, unit_phi: np.ndarray,
                workspace: tuple[float, float, float, float], push_length: tuple[float, float],
                config: CuriosityConfig, rng: np.random.Generator, shape: np.ndarray | None = None,
                contact: float = 0.0) -> np.ndarray:
    """The push [x0, y0, x1, y1] (m) of the tool's centre maximizing the penalized predicted displacement,
    by MPPI.

    workspace and push_length come from the material's registry entry (`interaction`); `shape` is the
    tool's (`planning.push.tool_path`; default a stick), `contact` its contact radius (`score`).
    """
    cost = lambda actions: -score(model, material, obj, actions, unit_phi, workspace, config, shape, contact)  # noqa: E731
    action, _ = search_push(cost, sample_actions(obj, config.samples, push_length, rng), workspace, push_length,
                            config.noise, MPPIConfig(samples=config.samples, iterations=config.iterations,
                                                     temperature=config.temperature), rng)
    return action
