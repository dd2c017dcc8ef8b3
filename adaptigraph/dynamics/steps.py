"""Model steps cut from recorded frames by tool travel (one step per ~1-2 cm), whatever the frame rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptigraph.episodes import Episode, Push


def step_frames(tool: np.ndarray, travel: float, grasp: np.ndarray | None = None) -> np.ndarray:
    """Frame indices of the model steps of one push.

    A new step starts whenever the tool's centre has travelled `travel` metres along its path since
    the last one; the last frame (the settled state) always closes the push, and with `grasp` flags the
    last frame the gripper holds the object closes a step too (the release: what follows it, the object
    falling and settling, is a step of its own).

    Args:
        tool: [T, M, 3] tool particle positions, m.
        travel: m of tool travel per step.
        grasp: [T] optional, 1 while a gripper holds the object.
    Returns:
        [S + 1] increasing frame indices, starting at 0 and ending at T - 1 (S >= 1).
    """
    centre = np.asarray(tool, np.float64).mean(axis=1)
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centre, axis=0), axis=1))])
    chosen, last = [0], 0.0
    for i in range(1, len(path)):
        if path[i] - last >= travel - 1e-9:
            chosen.append(i)
            last = path[i]
    if chosen[-1] != len(path) - 1:
        chosen.append(len(path) - 1)
    held = np.flatnonzero(np.asarray(grasp)) if grasp is not None else []
    if len(held) and 0 < held[-1] < len(path) - 1 and held[-1] not in chosen:
        chosen = sorted([*chosen, int(held[-1])])
    return np.asarray(chosen, np.int64)


@dataclass(frozen=True)
class PushSteps:
    """The states of one push at its model steps.

    object: [S + 1, N, 3] m; tool: [S + 1, M, 3] m; correspondence as in the file.
    contact: m, the radius about each tool particle that keeps the object's particles out (`contact_radius`;
    0: no such rule).
    grasp: [S + 1] uint8, 1 at the steps where a gripper holds the object; None: no gripper.
    """

    object: np.ndarray
    tool: np.ndarray
    correspondence: bool
    contact: float = 0.0
    grasp: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.object) - 1

    def holding(self, t: int) -> int:
        """Model steps after step `t` during which the gripper holds the object: the steps t -> t+1, ...
        that end with it held (0 without a gripper, or once it has let go)."""
        if self.grasp is None:
            return 0
        ahead = np.asarray(self.grasp[t + 1:], bool)
        return int(np.argmin(ahead)) if not ahead.all() else len(ahead)


def contact_radius(tool: str, tool_radius: float) -> float:
    """m: how far from a tool particle's vertical axis the object's particles must stay, for a tool of the
    spec's kind `tool` and radius `tool_radius`: a stick is a vertical cylinder, so its radius (the object's
    own thickness is not in the files: the rule never pushes a particle further than the truth has it);
    0 for a board or a gripper (no rule)."""
    return float(tool_radius) if tool == "stick" else 0.0


def cut_push(push: Push, travel: float, contact: float = 0.0) -> PushSteps:
    idx = step_frames(push.tool, travel, push.grasp)
    return PushSteps(object=push.object[idx], tool=push.tool[idx], correspondence=push.correspondence,
                     contact=contact, grasp=None if push.grasp is None else np.asarray(push.grasp)[idx])


def cut_episode(episode: Episode, travel: float) -> list[PushSteps]:
    contact = contact_radius(episode.tool, episode.tool_radius)
    return [cut_push(p, travel, contact) for p in episode.pushes]
