"""A tool's pose over time, read from its recorded particles: the spec's tools (a stick, a board's face,
a gripper's fingertips) are what their particles show, one particle or several."""

from __future__ import annotations

import numpy as np

GRASP_REACH = 0.02  # m: a gripper that holds the object has its fingertips' centre at most this far from
# the particles it holds (the simulator's grasp and the file check use it; the model moves those with it)
STRAIGHT = 0.002  # m: how far a straight push's tool centre may stray from the line through its ends
STEADY = np.radians(2.0)  # rad: how far a push's tool may turn and still be one that keeps its yaw


def tool_pose(particles: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The tool's centre and yaw at every frame.

    Args:
        particles: [T, M, 3] the tool's particles, m.
    Returns:
        centre [T, 2] (the particles' mean in the table plane, m); yaw [T] (rad, of the line from the
        first particle to the last, unwrapped over time), or None for one particle (a round stick has
        no observable yaw).
    """
    p = np.asarray(particles, np.float64)
    centre = p[:, :, :2].mean(axis=1)
    if p.shape[1] < 2:
        return centre, None
    face = p[:, -1, :2] - p[:, 0, :2]
    return centre, np.unwrap(np.arctan2(face[:, 1], face[:, 0]))


def straightness(particles: np.ndarray) -> tuple[float, float]:
    """(m, rad) how far the tool's centre strays from the straight line through its first and last
    position, and how far the tool turns over the push (0 for one particle)."""
    centre, yaw = tool_pose(particles)
    chord = centre[-1] - centre[0]
    length = float(np.linalg.norm(chord))
    offsets = centre - centre[0]
    if length > 1e-9:
        stray = np.abs(offsets[:, 0] * chord[1] - offsets[:, 1] * chord[0]) / length
    else:
        stray = np.linalg.norm(offsets, axis=1)
    turn = 0.0 if yaw is None else float(np.ptp(yaw))
    return float(stray.max()), turn


def tool_shape(particles: np.ndarray) -> np.ndarray:
    """[M, 2] the tool's particles at its first frame relative to its centre, in the push's frame (x along
    the direction from the first centre to the last, y to its left), m: what a new push of the same tool,
    in another direction, carries along (`[[0, 0]]` for a stick)."""
    p = np.asarray(particles, np.float64)
    centre = tool_pose(p)[0]
    chord = centre[-1] - centre[0]
    angle = float(np.arctan2(chord[1], chord[0])) if np.linalg.norm(chord) > 1e-9 else 0.0
    c, s = np.cos(angle), np.sin(angle)
    offsets = p[0, :, :2] - centre[0]
    return np.stack([c * offsets[:, 0] + s * offsets[:, 1], -s * offsets[:, 0] + c * offsets[:, 1]], axis=1)
