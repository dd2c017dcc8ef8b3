"""Model steps cut from recorded frames by tool travel (one step per ~1-2 cm), whatever the frame rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptigraph.episodes import Episode, Push


def step_frames(tool: np.ndarray, travel: float) -> np.ndarray:
    """Frame indices of the model steps of one push.

    A new step starts whenever the tool's centre has travelled `travel` metres along its path since
    the last one; the last frame (the settled state) always closes the push.

    Args:
        tool: [T, M, 3] tool particle positions, m.
        travel: m of tool travel per step.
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
    return np.asarray(chosen, np.int64)


@dataclass(frozen=True)
class PushSteps:
    """The states of one push at its model steps.

    object: [S + 1, N, 3] m; tool: [S + 1, M, 3] m; correspondence as in the file.
    contact: m, the radius about each tool particle that keeps the object's particles out (`contact_radius`;
    0: no such rule).
    """

    object: np.ndarray
    tool: np.ndarray
    correspondence: bool
    contact: float = 0.0

    @property
    def steps(self) -> int:
        return len(self.object) - 1


def contact_radius(tool: str, tool_radius: float) -> float:
    """m: how far from a tool particle's vertical axis the object's particles must stay, for a tool of the
    spec's kind `tool` and radius `tool_radius`: a stick is a vertical cylinder, so its radius (the object's
    own thickness is not in the files: the rule never pushes a particle further than the truth has it);
    0 for a board or a gripper (no rule)."""
    return float(tool_radius) if tool == "stick" else 0.0


def cut_push(push: Push, travel: float, contact: float = 0.0) -> PushSteps:
    idx = step_frames(push.tool, travel)
    return PushSteps(object=push.object[idx], tool=push.tool[idx], correspondence=push.correspondence,
                     contact=contact)


def cut_episode(episode: Episode, travel: float) -> list[PushSteps]:
    contact = contact_radius(episode.tool, episode.tool_radius)
    return [cut_push(p, travel, contact) for p in episode.pushes]
