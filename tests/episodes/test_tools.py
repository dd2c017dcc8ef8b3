"""A tool's pose is what its particles show: one particle or several, its centre and its yaw; the replay
refuses a push it cannot follow (a curved track, a turning tool) in one line naming it."""

import numpy as np
import pytest

from adaptigraph.episodes import Push
from adaptigraph.episodes.tools import straightness, tool_pose
from sim.replay import UnsupportedPush, tool_motion


def board(centres: np.ndarray, yaws: np.ndarray, width: float = 0.1, particles: int = 5) -> np.ndarray:
    """[T, M, 3] particles along a board's face of `width`, centred at `centres` [T, 2], at `yaws` [T]."""
    along = np.linspace(-width / 2, width / 2, particles)
    face = np.stack([np.cos(yaws), np.sin(yaws)], axis=1)
    xy = centres[:, None, :] + along[None, :, None] * face[:, None, :]
    return np.concatenate([xy, np.full(xy.shape[:2] + (1,), 0.02)], axis=2)


def push_of(tool: np.ndarray) -> Push:
    frames = len(tool)
    return Push(object=np.zeros((frames, 4, 3)), tool=tool, time=np.arange(frames) / 30.0,
                action=np.concatenate([tool[0, :, :2].mean(axis=0), tool[-1, :, :2].mean(axis=0)]), correspondence=True)


def test_the_pose_of_a_board_is_its_centre_and_the_yaw_of_its_face_and_a_stick_has_no_yaw():
    centres = np.stack([np.linspace(0.0, 0.1, 11), np.zeros(11)], axis=1)
    yaws = np.linspace(3.0, 3.5, 11)  # across +-pi: unwrapped
    centre, yaw = tool_pose(board(centres, yaws))
    np.testing.assert_allclose(centre, centres, atol=1e-12)
    np.testing.assert_allclose(yaw, yaws, atol=1e-12)
    centre, yaw = tool_pose(board(centres, yaws, particles=1, width=0.0))
    assert yaw is None and np.allclose(centre, centres)


def test_a_straight_push_of_a_board_keeping_its_yaw_replays_at_its_speed():
    t = np.arange(31) / 30.0
    centres = np.stack([0.05 + 0.1 * np.minimum(t, 0.8), np.full_like(t, 0.02)], axis=1)
    push = push_of(board(centres, np.full_like(t, 0.7)))
    assert straightness(push.tool) == pytest.approx((0.0, 0.0), abs=1e-12)
    start, end, speed = tool_motion(push)
    np.testing.assert_allclose([start, end], [[0.05, 0.02], [0.13, 0.02]], atol=1e-12)
    assert speed == pytest.approx(0.1, rel=1e-9)


@pytest.mark.parametrize("bend, turn, words", [(0.0, 0.3, "turns by 17.2 deg"),
                                               (0.01, 0.0, "leaves its straight track by 10.0 mm")])
def test_a_push_the_scenes_cannot_follow_is_refused_in_one_line(bend, turn, words):
    t = np.linspace(0.0, 1.0, 31)
    centres = np.stack([0.1 * t, bend * np.sin(np.pi * t)], axis=1)
    push = push_of(board(centres, 0.2 + turn * t))
    with pytest.raises(UnsupportedPush, match=rf"^episode 'e', push 2: the tool {words}; the simulators replay"):
        tool_motion(push, "episode 'e', push 2")
