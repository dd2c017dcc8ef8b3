"""Episodes of the rope scene: contacts hold, pushes follow the registry, same seed same data."""

import json

import numpy as np
import pytest

from registry import get_material
from sim.episode import episode_seed, simulate_episode
from sim.pushes import sample_push_through

ROPE = get_material("rope")


@pytest.fixture(scope="module")
def episode():
    return simulate_episode(ROPE, pushes=3, seed=episode_seed(0, 1), name="000001")


def test_episode_matches_registry(episode):
    assert set(episode.properties) == set(ROPE.properties)
    assert set(episode.effects) == set(ROPE.effects)
    assert episode.effects == {k: e.default for k, e in ROPE.effects.items()}
    lo, hi = ROPE.properties["stiffness"].range
    assert lo <= episode.properties["stiffness"] <= hi
    assert episode.tool == ROPE.tool.kind and episode.tool_radius == ROPE.tool.radius
    for push in episode.pushes:
        assert push.object.shape[1:] == (ROPE.particles.recorded, 3)
        assert push.tool.shape[1:] == (ROPE.tool.particles, 3)
        assert np.allclose(np.diff(push.time), 1 / ROPE.interaction.frame_rate, rtol=1e-4)
        start, end = push.action[:2], push.action[2:]
        lo, hi = ROPE.interaction.push_length
        assert lo - 1e-6 <= np.linalg.norm(end - start) <= hi + 1e-6
        assert np.allclose(push.tool[0, 0, :2], start, atol=1e-6)
        assert np.allclose(push.tool[-1, 0, :2], end, atol=1e-6)


def test_pushes_continue_from_the_last_frame(episode):
    for before, after in zip(episode.pushes, episode.pushes[1:]):
        assert np.array_equal(before.object[-1], after.object[0])


def test_push_starts_clear_of_the_rope_and_moves_it(episode):
    clear = ROPE.interaction.start_clearance + ROPE.tool.radius
    for push in episode.pushes:
        gaps = np.linalg.norm(push.object[0, :, :2] - push.action[None, :2], axis=1)
        assert gaps.min() >= clear - 1e-3  # recorded particles are a subset of those checked
        assert np.linalg.norm(push.object[-1] - push.object[0], axis=1).max() > 0.005


def test_no_penetration_of_table_or_pusher(episode):
    radius = json.loads(episode.extra["geometry"])["radius"]
    reach = ROPE.tool.radius + radius
    for push in episode.pushes:
        assert push.object[..., 2].min() >= radius - 1e-5
        gaps = np.linalg.norm(push.object[..., :2] - push.tool[:, :1, :2], axis=2)
        assert gaps.min() >= reach - 2e-4  # frames are float32; the solver holds contacts to ~1e-6 m


def test_settled_at_the_end_of_each_push(episode):
    for push in episode.pushes:
        last_step = np.abs(push.object[-1] - push.object[-2]).max()
        assert last_step < 1e-3


def test_same_seed_same_episode_other_seed_other_episode(episode):
    again = simulate_episode(ROPE, pushes=3, seed=episode_seed(0, 1), name="000001")
    for a, b in zip(episode.pushes, again.pushes):
        assert a.object.tobytes() == b.object.tobytes() and a.action.tobytes() == b.action.tobytes()
    other = simulate_episode(ROPE, pushes=1, seed=episode_seed(0, 2), name="000002")
    assert not np.allclose(other.pushes[0].object[0], episode.pushes[0].object[0])


def _push_response(stiffness, mass=0.02):
    """Push a straight rope across its middle; return the [N, 3] displacement."""
    from sim import build_scene

    scene = build_scene(ROPE)
    rng = np.random.default_rng(0)
    geometry = {"length": 0.28, "radius": 0.005, "curvature": 0.0}
    scene.reset(geometry, ROPE.physical_parameters({"stiffness": stiffness}, {"mass": mass}), rng)
    before = scene.positions()
    middle = before.mean(axis=0)[:2]
    along = before[-1, :2] - before[0, :2]
    across = np.array([-along[1], along[0]]) / np.linalg.norm(along)
    scene.start_push(middle - 0.04 * across, middle + 0.06 * across)
    scene.advance(0.1 / ROPE.interaction.tool_speed + 0.3)
    scene.end_push()
    return scene.positions() - before


def test_stiffer_rope_moves_its_ends_more():
    ratios = []
    for ei in (2e-5, 5e-4, 5e-3):
        d = np.linalg.norm(_push_response(ei), axis=1)
        ratios.append((d[0] + d[-1]) / 2 / d[len(d) // 2])
    assert ratios[0] < 0.5 and ratios[2] > 0.9, ratios  # soft ropes fold round the stick, stiff ones translate
    assert ratios[0] < ratios[1] < ratios[2], ratios


def test_doubling_stiffness_and_mass_together_leaves_the_motion_unchanged():
    a = _push_response(5e-4, mass=0.02)
    b = _push_response(1e-3, mass=0.04)
    assert np.abs(a).max() > 0.02
    assert np.abs(a - b).max() < 1e-6


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_a_rope_rebuilt_from_a_sparse_noisy_frame_lies_still(noise):
    """A settled rope rebuilt from 30 of its 40 particles (with and without 2 mm of sensor noise) stays at
    rest: `place` lays it along a smooth curve. Rebuilt along the polyline through the samples it moved
    9 mm (clean) and 28 mm (noisy) in 0.5 s at this stiffness, its bending stored in the corners."""
    from adaptigraph.pointcloud import farthest_point_indices
    from sim import build_scene

    params = ROPE.physical_parameters({"stiffness": 3e-4}, {})
    scene = build_scene(ROPE)
    scene.reset({"length": 0.28, "radius": 0.005, "curvature": 10.0}, params, np.random.default_rng(0))
    settled = scene.positions()
    frame = settled[farthest_point_indices(settled, 30)] + np.random.default_rng(1).normal(scale=noise, size=(30, 3))
    scene.place(frame, params)
    before = scene.positions()
    scene.advance(0.5)
    assert np.linalg.norm(scene.positions() - before, axis=1).max() < (1e-4 if noise == 0 else 3e-3)
    assert np.abs(np.linalg.norm(np.diff(before, axis=0), axis=1).sum() / 0.28 - 1) < 0.03  # its length kept


def test_push_sampler_rejects_an_object_outside_the_workspace():
    far = np.full((10, 3), 5.0)
    with pytest.raises(RuntimeError, match="no valid push"):
        sample_push_through(far, ROPE, np.random.default_rng(0))


def test_outlines_of_many_ropes_together_are_each_ropes_outline_bit_for_bit(episode):
    """A replay group outlines its lanes' check frames together; the errors may not depend on the group."""
    import sim

    frames = np.asarray(episode.pushes[0].object[::7], np.float64)  # [F, N, 3] simulated, in particle order
    rng = np.random.default_rng(3)
    noisy = frames + rng.normal(scale=0.001, size=frames.shape)  # smoothed, not interpolated
    doubled = frames.copy()
    doubled[1, 5] = doubled[1, 4]  # a repeated point: dropped, so that frame's curve has one point fewer
    for batch in (frames, noisy, doubled):
        together = sim.outlines(ROPE, batch, ordered=True)
        assert len(together) == len(batch)
        for points, shape in zip(batch, together):
            assert np.array_equal(shape, sim.outline(ROPE, points, ordered=True))
    shuffled = frames[:, rng.permutation(frames.shape[1])]  # a recording's points in no order
    for points, shape in zip(shuffled, sim.outlines(ROPE, shuffled)):
        assert np.array_equal(shape, sim.outline(ROPE, points))
        assert 0.2 < np.linalg.norm(np.diff(shape, axis=0), axis=1).sum() < 0.32  # about the rope's length
