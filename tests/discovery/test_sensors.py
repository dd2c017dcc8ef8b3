"""Sensor models against hand-computed cases: noise, offset, scale, resampling, dropped points, shuffles."""

import dataclasses

import numpy as np
import pytest

from adaptigraph.discovery.sensors import (
    resampled_along,
    with_dropped_points,
    with_noise,
    with_offset,
    with_scale,
    without_correspondence,
)
from adaptigraph.episodes import Episode, Push


def episode(points: np.ndarray) -> Episode:
    frames = np.stack([points, points + [0.01, 0.0, 0.0]]).astype(np.float32)  # [2, N, 3]
    tool = np.zeros((2, 1, 3), np.float32)
    push = Push(object=frames, tool=tool, time=np.array([0.0, 0.1], np.float32),
                action=np.zeros(4, np.float32), correspondence=True)
    return Episode(name="000000", tool="stick", tool_radius=0.01, pushes=(push,))


def straight(n: int) -> np.ndarray:
    return np.stack([np.linspace(0.0, 0.3, n), np.zeros(n), np.full(n, 0.005)], axis=1)


def test_another_particle_count_samples_the_same_rope_in_every_frame():
    shuffled = straight(30)[np.random.default_rng(0).permutation(30)]  # recorded points come in no order
    source = [episode(shuffled)]
    out = resampled_along(source, 45)
    obj = out[0].pushes[0].object
    assert obj.shape == (2, 45, 3) and obj.dtype == np.float32
    np.testing.assert_allclose(obj[1] - obj[0], np.tile([0.01, 0.0, 0.0], (45, 1)), atol=1e-6)
    np.testing.assert_allclose(np.abs(np.diff(obj[0, :, 0])), 0.3 / 44, atol=1e-6)  # equal steps, end to end
    with pytest.raises(ValueError, match="at least 2"):
        resampled_along(source, 1)
    assert source[0].pushes[0].object.shape == (2, 30, 3)  # the input is left as it was


def test_offset_and_scale_move_object_points_only_and_noise_has_its_sigma():
    source = [episode(straight(30))]
    moved = with_offset(source, (0.003, -0.002, 0.0))[0].pushes[0]
    np.testing.assert_allclose(moved.object - source[0].pushes[0].object, np.broadcast_to([0.003, -0.002, 0.0],
                                                                                          (2, 30, 3)), atol=1e-7)
    np.testing.assert_array_equal(moved.tool, source[0].pushes[0].tool)
    scaled = with_scale(source, 1.03)[0].pushes[0].object
    np.testing.assert_allclose(scaled[..., :2], 1.03 * source[0].pushes[0].object[..., :2], rtol=1e-6)
    np.testing.assert_array_equal(scaled[..., 2], source[0].pushes[0].object[..., 2])
    big = [dataclasses.replace(source[0], pushes=(dataclasses.replace(source[0].pushes[0],
                                                                      object=np.zeros((50, 400, 3), np.float32)),))]
    noisy = with_noise(big, 0.002, seed=1)[0].pushes[0].object
    assert np.std(noisy) == pytest.approx(0.002, rel=0.02)
    np.testing.assert_array_equal(noisy, with_noise(big, 0.002, seed=1)[0].pushes[0].object)  # same seed, same bytes
    with pytest.raises(ValueError, match="positive"):
        with_scale(source, 0.0)


def test_dropped_points_are_the_same_in_every_frame_and_shuffled_clouds_lose_correspondence():
    source = [episode(straight(30))]
    kept = with_dropped_points(source, 0.3, seed=2)[0].pushes[0]
    assert kept.object.shape == (2, 21, 3)
    np.testing.assert_allclose(kept.object[1] - kept.object[0], np.tile([0.01, 0.0, 0.0], (21, 1)), atol=1e-6)
    assert {tuple(np.round(q, 6)) for q in kept.object[0]} <= {tuple(np.round(q, 6)) for q in source[0].pushes[0].object[0]}
    cloud = without_correspondence(source, seed=3)[0].pushes[0]
    assert cloud.correspondence is False and cloud.object.shape == (2, 30, 3)
    for f in range(2):  # the same points, in another order
        np.testing.assert_array_equal(np.sort(cloud.object[f], axis=0), np.sort(source[0].pushes[0].object[f], axis=0))
    assert not np.array_equal(cloud.object[0], source[0].pushes[0].object[0])
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        with_dropped_points(source, 1.0, seed=0)
