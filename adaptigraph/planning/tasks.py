"""Planning tasks as the registry declares them (`Material.tasks`): targets, the task term and penalties.

The cost of a candidate push is the paper's (appendix "Model-Based Planning"): the task term between the
predicted state and the target, plus a penalty when a particle would leave the workspace or the push
starts closer than d_min to the object. Nothing here knows a material's name: the task says how its
target is made and which distance it uses.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial.distance import pdist, squareform

from adaptigraph.metrics import chamfer, mse
from adaptigraph.planning.push import outside, start_gaps, within
from registry import RegistryError, Task

PENALTY = 1.0  # added per violated rule: more than any task term a push can change (m, m^2)
MARGIN = 0.03  # m: a target keeps this far inside the workspace


class PlanningInputError(ValueError):
    """A task that cannot be planned as asked (its target, its cost, its material); the message names it."""


def chain_length(points: np.ndarray) -> float:
    """m: total edge length of the minimum spanning tree of the points in the table plane (a rope's length
    for points along it, whatever their order)."""
    return float(minimum_spanning_tree(squareform(pdist(np.asarray(points)[:, :2]))).sum())


def principal_angle(points: np.ndarray) -> float:
    """rad: direction of the points' largest spread in the table plane."""
    xy = np.asarray(points)[:, :2] - np.asarray(points)[:, :2].mean(axis=0)
    _, vectors = np.linalg.eigh(xy.T @ xy)
    return float(np.arctan2(vectors[1, -1], vectors[0, -1]))


def _turned(points: np.ndarray, angle: float, centre: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(points, np.float64)
    out[:, :2] = (out[:, :2] - centre) @ np.array([[c, s], [-s, c]]) + centre
    return out


def target_state(task: Task, obj: np.ndarray, move: np.ndarray, turn: float) -> np.ndarray:
    """[N, 3] m: the task's target for the object `obj` [N, 3], its centre moved by `move` [2] m and turned by
    `turn` rad (from the object's principal axis for a straight line, from its pose for a rigid one)."""
    obj = np.asarray(obj, np.float64)
    centre = obj[:, :2].mean(axis=0)
    if task.target == "rigid_pose":
        out = _turned(obj, turn, centre)
        out[:, :2] += move
        return out
    length, angle = chain_length(obj), principal_angle(obj) + turn
    along = np.linspace(-length / 2, length / 2, len(obj))
    out = np.empty_like(obj)
    out[:, 0] = centre[0] + move[0] + along * np.cos(angle)
    out[:, 1] = centre[1] + move[1] + along * np.sin(angle)
    out[:, 2] = obj[:, 2].mean()
    return out


def sample_target(task: Task, obj: np.ndarray, workspace: tuple[float, float, float, float],
                  rng: np.random.Generator, tries: int = 200) -> np.ndarray:
    """A target drawn from the task's `move` and `turn` ranges that lies `MARGIN` inside the workspace."""
    for _ in range(tries):
        heading = rng.uniform(0, 2 * np.pi)
        move = rng.uniform(*task.move) * np.array([np.cos(heading), np.sin(heading)])
        target = target_state(task, obj, move, rng.uniform(*task.turn))
        if within(target, workspace, MARGIN):
            return target
    raise PlanningInputError(f"no target of the task within {MARGIN * 100:.0f} cm of the workspace {list(workspace)} "
                             f"after {tries} draws (move {list(task.move)} m, turn {list(task.turn)} rad)")


def check_target(target: np.ndarray, workspace: tuple[float, float, float, float], where: str = "target") -> None:
    """A user's target must lie inside the workspace (x_min, x_max, y_min, y_max)."""
    t = np.asarray(target)
    if not within(t, workspace):
        raise PlanningInputError(f"{where}: spans x [{t[:, 0].min():.3f}, {t[:, 0].max():.3f}] y [{t[:, 1].min():.3f}, "
                                 f"{t[:, 1].max():.3f}] m, outside the workspace {list(workspace)}")


def task_of(material, name: str) -> Task:
    """The material's task `name`, or a RegistryError listing the tasks it declares."""
    if name not in material.tasks:
        known = ", ".join(sorted(material.tasks)) or "none"
        raise RegistryError(f"material {material.name!r} has no task {name!r} (its tasks: {known})")
    return material.tasks[name]


def task_term(task: Task, states: torch.Tensor, target: np.ndarray) -> np.ndarray:
    """[C] the task's distance from each state [C, N, 3] to the target [N, 3] (m for chamfer, m^2 for mse)."""
    goal = torch.as_tensor(np.asarray(target, np.float64)).expand(len(states), -1, -1)
    if task.cost == "mse":
        if states.shape[1] != goal.shape[1]:
            raise PlanningInputError(f"task cost mse: {states.shape[1]} particles against a target of {goal.shape[1]}")
        return mse(states, goal).numpy()
    return chamfer(states, goal).numpy()


def penalties(task: Task, states: torch.Tensor, actions: np.ndarray, obj: np.ndarray,
              workspace: tuple[float, float, float, float]) -> np.ndarray:
    """[C] PENALTY per violated rule: a particle leaves the workspace; the push starts within d_min."""
    starts_close = start_gaps(actions, obj) < task.min_distance  # never with d_min 0: a gap is >= 0
    return PENALTY * (outside(states, workspace).astype(float) + starts_close)


def final_error(task: Task, state: np.ndarray, target: np.ndarray) -> float:
    """The task term of one observed state (what success is judged on)."""
    return float(task_term(task, torch.as_tensor(np.asarray(state, np.float64))[None], target)[0])
