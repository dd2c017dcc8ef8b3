"""Curiosity-driven interaction: choose the push the model predicts will move the object most.

Candidates are scored by Chamfer(current, predicted) with the paper's penalties (object leaving the
workspace, tool starting closer than d_min to the object), and refined by MPPI iterations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import PushSteps
from adaptigraph.dynamics.windows import start_state
from adaptigraph.metrics import chamfer

PENALTY = 1.0  # m of Chamfer: outweighs any displacement a push can cause


@dataclass(frozen=True)
class CuriosityConfig:
    samples: int = 64  # candidate pushes per MPPI iteration (hundreds, not 20 000, on a CPU)
    iterations: int = 2  # MPPI refinements after the first uniform sampling
    temperature: float = 0.01  # m, MPPI softmax temperature on the score
    noise: float = 0.03  # m, std of MPPI perturbations of push end points
    min_distance: float = 0.02  # m, d_min: the tool may not start closer than this to the object
    seed: int = 0


def tool_path(action: np.ndarray, travel: float, height: float, shape: np.ndarray | None = None) -> np.ndarray:
    """[S + 1, M, 3] tool particles at the model steps of a straight push (start, every `travel`, end, end).

    `shape` [M, 2]: the tool's particles about its centre in the push's frame (x along the push; see
    `adaptigraph.episodes.tools.tool_shape`); default one particle, a stick."""
    start, end = action[:2], action[2:]
    length = float(np.linalg.norm(end - start))
    along = np.arange(0.0, length, travel)
    direction = (end - start) / max(length, 1e-9)
    xy = np.concatenate([start + along[:, None] * direction, end[None], end[None]])
    shape = np.zeros((1, 2)) if shape is None else np.asarray(shape, np.float64)
    left = np.array([-direction[1], direction[0]])
    offsets = shape[:, :1] * direction + shape[:, 1:] * left  # [M, 2] in the table plane
    points = xy[:, None, :] + offsets[None]
    return np.concatenate([points, np.full(points.shape[:2] + (1,), height)], axis=2)


def score(model: LearnedSimulator, material: str, obj: np.ndarray, actions: np.ndarray, unit_phi: np.ndarray,
          workspace: tuple[float, float, float, float], config: CuriosityConfig,
          shape: np.ndarray | None = None) -> np.ndarray:
    """[C] predicted Chamfer displacement of each candidate push (of a tool of `shape`, see `tool_path`)
    minus the penalties."""
    info = model.config.material(material)
    height = float(obj[:, 2].mean())
    paths = [tool_path(a, info.tool_travel, height, shape) for a in actions]
    out = np.full(len(actions), -PENALTY)
    x0, x1, y0, y1 = workspace
    current = torch.from_numpy(obj.astype(np.float64))
    by_length: dict[int, list[int]] = {}
    for i, p in enumerate(paths):
        by_length.setdefault(len(p), []).append(i)
    with torch.no_grad():
        for length, members in by_length.items():
            pushes = [PushSteps(np.repeat(obj[None], length, axis=0), paths[i], True) for i in members]
            state, tools = start_state(model, pushes, [material] * len(members), [unit_phi] * len(members))
            final = model.rollout(state, tools)[-1].reshape(len(members), len(obj), 3)
            gain = chamfer(final, current.expand(len(members), -1, -1)).numpy()
            outside = ((final[..., 0] < x0) | (final[..., 0] > x1) | (final[..., 1] < y0) | (final[..., 1] > y1))
            out[members] = gain - PENALTY * outside.any(dim=1).numpy()
    start_gap = np.min(np.linalg.norm(actions[:, None, :2] - obj[None, :, :2], axis=2), axis=1)
    return out - PENALTY * (start_gap < config.min_distance)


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
                config: CuriosityConfig, rng: np.random.Generator, shape: np.ndarray | None = None) -> np.ndarray:
    """The push [x0, y0, x1, y1] (m) of the tool's centre maximizing the penalized predicted displacement,
    by MPPI.

    workspace and push_length come from the material's registry entry (`interaction`); `shape` is the
    tool's (`tool_path`; default a stick).
    """
    actions = sample_actions(obj, config.samples, push_length, rng)
    scores = score(model, material, obj, actions, unit_phi, workspace, config, shape)
    best, best_score = actions[np.argmax(scores)], scores.max()
    for _ in range(config.iterations):
        weights = np.exp((scores - scores.max()) / config.temperature)
        mean = (weights / weights.sum()) @ actions
        actions = mean + rng.normal(scale=config.noise, size=(config.samples, 4))
        scores = score(model, material, obj, actions, unit_phi, workspace, config, shape)
        if scores.max() > best_score:
            best, best_score = actions[np.argmax(scores)], scores.max()
    return best
