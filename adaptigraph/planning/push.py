"""A push as an action, and the learned model's prediction of where candidate pushes leave the object.

An action is [x0, y0, x1, y1] (m): the tool's centre moves in a straight line at the table height of the
object's top from (x0, y0) to (x1, y1). Curiosity and planning score candidates through `predict_pushes` and
search for the best one with `search_push` (MPPI over the push's start and end); `simulate_pushes` predicts
them with the material's simulator instead (the simulator-based baseline).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import PushSteps
from adaptigraph.dynamics.windows import start_state
from adaptigraph.planning.mppi import MPPIConfig, mppi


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


def contact_travel(actions: np.ndarray, obj: np.ndarray, reach: float, samples: int = 64) -> np.ndarray:
    """[C] m: how far each push's centre travels after it first comes within `reach` of an object particle
    (table plane; the path sampled at `samples` points); 0 for a push that never does."""
    actions = np.asarray(actions, np.float64)
    t = np.linspace(0.0, 1.0, samples)
    path = actions[:, None, :2] + t[None, :, None] * (actions[:, None, 2:] - actions[:, None, :2])  # [C, S, 2]
    xy = np.asarray(obj, np.float64)[:, :2]
    near = np.min(np.linalg.norm(path[:, :, None, :] - xy[None, None], axis=3), axis=2) <= reach  # [C, S]
    length = np.linalg.norm(actions[:, 2:] - actions[:, :2], axis=1)
    return np.where(near.any(axis=1), length * (1.0 - t[np.argmax(near, axis=1)]), 0.0)


def touches(actions: np.ndarray, obj: np.ndarray, tool_radius: float, travel: float) -> np.ndarray:
    """[C] bool: the push's path reaches the object (`contact_reach`) with at least `travel` m of its travel
    left: the pushes a model learns from pass through the object; one that grazes it at its end is not one."""
    return contact_travel(actions, obj, contact_reach(obj, tool_radius)) >= travel


def contact_reach(obj: np.ndarray, tool_radius: float) -> float:
    """m: a push whose path stays farther than this from every particle never touches the object: the tool's
    radius plus half the particles' median nearest-neighbour spacing (a path between two particles of the
    surface is still on it)."""
    from scipy.spatial import cKDTree

    xy = np.asarray(obj, np.float64)[:, :2]
    spacing = float(np.median(cKDTree(xy).query(xy, k=2)[0][:, 1])) if len(xy) > 1 else 0.0
    return tool_radius + 0.5 * spacing


def predict_pushes(model: LearnedSimulator, material: str, obj: np.ndarray, actions: np.ndarray,
                   unit_phi: np.ndarray, shape: np.ndarray | None = None, chunk: int = 512,
                   tool_radius: float | None = None, contact: float = 0.0) -> torch.Tensor:
    """[C, N, 3] float64: the object `obj` [N, 3] (m) after each of the C pushes `actions` [C, 4], as the model
    predicts it with the normalized property vector `unit_phi`.

    With `tool_radius` (m), a push that does not reach the object with at least one model step of travel
    left (`touches`) leaves it where it is, without a rollout: the model learned from pushes that pass
    through objects and predicts motion for one that misses or grazes it (a planner exploits exactly that).
    Pushes with the same number of model steps roll out together, `chunk` at a time (one graph batch).
    `contact` (m): the tool's contact radius (`dynamics.steps.contact_radius`; 0: none).
    """
    info = model.config.material(material)
    height = float(obj[:, 2].mean())
    actions = np.asarray(actions, np.float64)
    out = torch.from_numpy(np.asarray(obj, np.float64)).repeat(len(actions), 1, 1)
    touching = (np.ones(len(actions), bool) if tool_radius is None
                else touches(actions, obj, tool_radius, info.tool_travel))
    paths = {i: tool_path(actions[i], info.tool_travel, height, shape) for i in np.flatnonzero(touching)}
    by_length: dict[int, list[int]] = {}
    for i, p in paths.items():
        by_length.setdefault(len(p), []).append(i)
    with torch.no_grad():
        for length, members in by_length.items():
            for at in range(0, len(members), chunk):
                part = members[at:at + chunk]
                pushes = [PushSteps(np.repeat(obj[None], length, axis=0), paths[i], True, contact) for i in part]
                state, tools = start_state(model, pushes, [material] * len(part), [unit_phi] * len(part))
                final = model.rollout(state, tools)[-1].reshape(len(part), len(obj), 3)
                out[part] = final.to("cpu", torch.float64)
    return out


def simulate_pushes(material, params: dict[str, float], replays, obj: np.ndarray, actions: np.ndarray,
                    keep: np.ndarray | None = None) -> torch.Tensor:
    """[C, N', 3] float64: the object `obj` [N, 3] (m) after each push of `actions` [C, 4] as the material's
    simulator plays it with `params` (`replays`: an open `sim.replay.Replays`): the object placed at rest through
    `obj`, the tool at the registry's first push speed, then the settling time. N' is the simulator's particle
    count, or the particles `keep` of it (those a world of the same simulator records)."""
    from adaptigraph.episodes import Push

    interaction = material.interaction
    speed, height = interaction.push_speed(0), float(np.mean(obj[:, 2]))
    jobs = []
    for action in np.asarray(actions, np.float64):
        travel = float(np.linalg.norm(action[2:] - action[:2]))
        moving = max(travel / speed, 1e-6)
        tool = np.array([[[*action[:2], height]], [[*action[2:], height]], [[*action[2:], height]]], np.float32)
        push = Push(object=np.repeat(np.asarray(obj, np.float32)[None], 3, axis=0), tool=tool,
                    time=np.array([0.0, moving, moving + interaction.settle_time], np.float32),
                    action=action.astype(np.float32), correspondence=True)
        jobs.append((push, params, material.tool.radius, None))
    finals = np.stack([f[-1] for f in replays.run(jobs)])
    return torch.from_numpy(finals if keep is None else finals[:, keep]).to(torch.float64)


def start_gaps(actions: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """[C] m: the distance from each push's start to the nearest object particle, in the table plane."""
    return np.min(np.linalg.norm(np.asarray(actions)[:, None, :2] - obj[None, :, :2], axis=2), axis=1)


def within(points: np.ndarray, workspace: tuple[float, float, float, float], margin: float = 0.0) -> bool:
    """Every point [N, >=2] lies `margin` m or more inside the workspace (x_min, x_max, y_min, y_max)."""
    x0, x1, y0, y1 = workspace
    p = np.asarray(points)
    return bool(p[:, 0].min() >= x0 + margin and p[:, 0].max() <= x1 - margin
                and p[:, 1].min() >= y0 + margin and p[:, 1].max() <= y1 - margin)


def outside(states: torch.Tensor, workspace: tuple[float, float, float, float]) -> np.ndarray:
    """[C] bool: some particle of the state [C, N, 3] lies outside the workspace (x0, x1, y0, y1)."""
    x0, x1, y0, y1 = workspace
    off = (states[..., 0] < x0) | (states[..., 0] > x1) | (states[..., 1] < y0) | (states[..., 1] > y1)
    return off.any(dim=1).numpy()


def limit_length(actions: np.ndarray, push_length: tuple[float, float]) -> np.ndarray:
    """[C, 4] pushes whose length is clipped into `push_length` (m), start and direction kept."""
    actions = np.array(actions, np.float64)
    delta = actions[:, 2:] - actions[:, :2]
    length = np.linalg.norm(delta, axis=1, keepdims=True)
    direction = np.where(length > 1e-9, delta / np.maximum(length, 1e-9), [[1.0, 0.0]])
    actions[:, 2:] = actions[:, :2] + direction * np.clip(length, *push_length)
    return actions


def search_push(cost: Callable[[np.ndarray], np.ndarray], seeds: np.ndarray,
                workspace: tuple[float, float, float, float], push_length: tuple[float, float], noise: float,
                config: MPPIConfig, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The push [x0, y0, x1, y1] (m) of lowest `cost` ([C, 4] pushes -> [C]) and that cost: the best of the
    candidate pushes `seeds` [C, 4] starts MPPI (a horizon of one push) over its start and end, with `noise`
    m of perturbation, both ends kept in the workspace and every length in `push_length`."""
    seeds = limit_length(seeds, push_length)
    first = np.asarray(cost(seeds), np.float64)
    start = seeds[int(np.argmin(np.where(np.isfinite(first), first, np.inf)))]
    x0, x1, y0, y1 = workspace
    low, high = np.array([x0, y0, x0, y0]), np.array([x1, y1, x1, y1])
    result = mppi(lambda seqs: cost(limit_length(seqs[:, 0], push_length)), start[None], low, high,
                  np.full(4, noise), config, rng)
    return limit_length(result.best, push_length)[0], result.best_cost  # the start is MPPI's first sample
