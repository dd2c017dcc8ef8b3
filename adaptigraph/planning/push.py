"""A push as an action, and the learned model's prediction of where candidate pushes leave the object.

An action is [x0, y0, x1, y1] (m): the tool's centre moves in a straight line at the table height of the
object's top from (x0, y0) to (x1, y1). Curiosity and planning score candidates through `predict_pushes`.
"""

from __future__ import annotations

import numpy as np
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import PushSteps
from adaptigraph.dynamics.windows import start_state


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


def predict_pushes(model: LearnedSimulator, material: str, obj: np.ndarray, actions: np.ndarray,
                   unit_phi: np.ndarray, shape: np.ndarray | None = None, chunk: int = 512) -> torch.Tensor:
    """[C, N, 3] float64: the object `obj` [N, 3] (m) after each of the C pushes `actions` [C, 4], as the model
    predicts it with the normalized property vector `unit_phi`.

    Pushes with the same number of model steps roll out together, `chunk` at a time (memory: a chunk of
    pushes is one graph batch).
    """
    info = model.config.material(material)
    height = float(obj[:, 2].mean())
    paths = [tool_path(a, info.tool_travel, height, shape) for a in np.asarray(actions, np.float64)]
    out = torch.empty(len(paths), len(obj), 3, dtype=torch.float64)
    by_length: dict[int, list[int]] = {}
    for i, p in enumerate(paths):
        by_length.setdefault(len(p), []).append(i)
    with torch.no_grad():
        for length, members in by_length.items():
            for at in range(0, len(members), chunk):
                part = members[at:at + chunk]
                pushes = [PushSteps(np.repeat(obj[None], length, axis=0), paths[i], True) for i in part]
                state, tools = start_state(model, pushes, [material] * len(part), [unit_phi] * len(part))
                final = model.rollout(state, tools)[-1].reshape(len(part), len(obj), 3)
                out[part] = final.to("cpu", torch.float64)
    return out


def start_gaps(actions: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """[C] m: the distance from each push's start to the nearest object particle, in the table plane."""
    return np.min(np.linalg.norm(np.asarray(actions)[:, None, :2] - obj[None, :, :2], axis=2), axis=1)


def outside(states: torch.Tensor, workspace: tuple[float, float, float, float]) -> np.ndarray:
    """[C] bool: some particle of the state [C, N, 3] lies outside the workspace (x0, x1, y0, y1)."""
    x0, x1, y0, y1 = workspace
    off = (states[..., 0] < x0) | (states[..., 0] > x1) | (states[..., 1] < y0) | (states[..., 1] > y1)
    return off.any(dim=1).numpy()
