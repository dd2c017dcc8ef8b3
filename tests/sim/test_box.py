"""The rigid box (pymunk) against quasi-static pushing mechanics and the spec's box rules."""

import math

import numpy as np
import pytest

from registry import Profile, get_material
from sim.box import BoxScene, grid_points, pressure_weights, support_grid

BOX = get_material("box")
LONG, SHORT, HEIGHT = 0.2, 0.1, 0.05


def params(**overrides):
    return BOX.physical_parameters({"cop_x": 0.0, "cop_y": 0.0}, None) | overrides


def scene_at(**overrides) -> BoxScene:
    scene = BoxScene(BOX)
    scene.build(np.zeros(2), 0.0, (LONG, SHORT, HEIGHT), params(**overrides))
    return scene


def pushed(scene, start, end, speed=0.05):
    scene.start_push(np.asarray(start), np.asarray(end), speed)
    gaps = []
    duration = np.linalg.norm(np.subtract(end, start)) / speed
    for _ in range(int(duration / 0.02)):
        scene.advance(0.02)
        gaps.append(_gap(scene, scene.tool_position(scene.time)))
    scene.end_push()
    return min(gaps)


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _gap(scene, xy):
    """Distance from the stick's surface to the box's sides (negative: inside), m."""
    local = np.asarray(scene.body.world_to_local(tuple(np.asarray(xy) * 1000.0))) / 1000.0
    half = np.array([LONG, SHORT]) / 2
    outside = np.maximum(np.abs(local) - half, 0.0)
    inside = min(half - np.abs(local)) if np.all(np.abs(local) <= half) else 0.0
    return (np.linalg.norm(outside) if outside.any() else -inside) - BOX.tool.radius


def test_the_pressure_weights_put_the_support_at_the_centre_of_pressure():
    for cop in [(0.0, 0.0), (0.3, -0.2), (-0.4, 0.4)]:
        w = pressure_weights(cop)
        assert w.sum() == pytest.approx(1.0) and (w > 0).all()
        assert w @ support_grid() == pytest.approx(np.array(cop), abs=1e-9)
    with pytest.raises(ValueError, match="outside the support grid"):
        pressure_weights((0.45, 0.0))


def test_the_particles_start_with_the_four_top_corners_counter_clockwise():
    scene = BoxScene(BOX)
    scene.build(np.array([0.05, -0.02]), 0.7, (LONG, SHORT, HEIGHT), params())
    p = scene.positions()
    assert p.shape == (BOX.particles.simulated, 3) and np.allclose(p[:, 2], HEIGHT)
    c = p[:4, :2]
    assert np.linalg.norm(c[1] - c[0]) == pytest.approx(LONG) and np.linalg.norm(c[2] - c[1]) == pytest.approx(SHORT)
    edges = np.roll(c, -1, axis=0) - c
    assert all(_cross(edges[k], edges[(k + 1) % 4]) > 0 for k in range(4))  # counter-clockwise
    assert np.abs(grid_points()[4:]).max() <= 0.5 and len(np.unique(grid_points(), axis=0)) == len(grid_points())


@pytest.mark.parametrize("cop_x", [-0.25, 0.25])
def test_a_push_through_the_centre_of_pressure_slides_the_box_without_turning_it(cop_x):
    scene = scene_at(cop_x=cop_x)
    x = cop_x * LONG
    before = scene.positions()[:4].mean(axis=0)
    gap = pushed(scene, (x, -SHORT / 2 - 0.03), (x, SHORT / 2))
    assert abs(math.degrees(scene.body.angle)) < 0.5
    assert scene.positions()[:4].mean(axis=0)[1] - before[1] > 0.03 and gap > -0.001


@pytest.mark.parametrize("cop_x, contact_x", [(0.25, -0.02), (-0.25, 0.02), (0.0, 0.06), (0.0, -0.06)])
def test_off_the_centre_of_pressure_the_box_turns_with_the_sign_of_the_lever_cross_the_push(cop_x, contact_x):
    scene = scene_at(cop_x=cop_x)
    direction = np.array([0.0, 1.0])
    lever = np.array([contact_x - cop_x * LONG, 0.0])
    gap = pushed(scene, (contact_x, -SHORT / 2 - 0.03), (contact_x, SHORT / 2))
    turned = math.degrees(scene.body.angle)
    assert np.sign(turned) == np.sign(_cross(lever, direction)) and abs(turned) > 2.0, turned
    assert gap > -0.001  # nothing inside the pusher (1 mm of contact slop)


def test_moving_the_centre_of_pressure_changes_the_turn_a_push_makes():
    turns = []
    for cop_x in (-0.3, 0.0, 0.3):
        scene = scene_at(cop_x=cop_x)
        pushed(scene, (0.0, -SHORT / 2 - 0.03), (0.0, SHORT / 2 + 0.02))
        turns.append(math.degrees(scene.body.angle))
    assert turns[0] > 2.0 and abs(turns[1]) < 0.5 and turns[2] < -2.0, turns


@pytest.mark.parametrize("tilt, mu", [(0.3, 0.15), (0.25, 0.1)])
def test_a_box_on_an_incline_slides_at_the_coulomb_rate(tilt, mu):
    scene = scene_at(table_tilt=tilt, table_friction=mu, damping=0.0)
    t = 0.4
    scene.advance(t)
    a = 9.81 * (math.sin(tilt) - mu * math.cos(tilt))
    assert scene.positions()[:4, 0].mean() == pytest.approx(0.5 * a * t ** 2, rel=0.07)
    assert abs(math.degrees(scene.body.angle)) < 0.1


def test_nothing_slides_while_friction_holds():
    scene = scene_at(table_tilt=0.2, table_friction=0.3)  # tan 0.2 = 0.20 < 0.3
    before = scene.positions()
    scene.advance(0.5)
    assert np.abs(scene.positions() - before).max() < 1e-4


@pytest.mark.parametrize("cop", [(0.0, 0.0), (0.3, -0.35)])
def test_place_rebuilds_the_box_from_its_recorded_corners(cop):
    scene = BoxScene(BOX)
    centre = np.array([0.05, -0.02])
    scene.build(centre, 2.5, (0.25, 0.12, 0.04), params(cop_x=cop[0], cop_y=cop[1]))
    frame = scene.positions()
    assert np.allclose(frame[:4, :2].mean(axis=0), centre, atol=1e-12)  # the top face's centre where asked
    other = BoxScene(BOX)
    other.place(frame, params(cop_x=cop[0], cop_y=cop[1]))
    assert np.allclose(other.positions(), frame, atol=1e-9)


def test_a_replay_with_the_true_parameters_reproduces_the_recording():
    from sim.episode import simulate_episode
    from sim.replay import replay

    episode = simulate_episode(BOX, 2, 7, "000000")
    truth = BOX.physical_parameters(episode.properties, episode.effects)
    for push in episode.pushes:
        moved = np.abs(push.object[-1] - push.object[0]).max()
        assert moved > 0.01 and np.abs(replay(BOX, push, truth)[-1] - push.object[-1]).max() < 0.002


def test_random_pushes_start_two_centimetres_clear_of_the_box_and_reach_into_it():
    from sim import push_sampler

    sample = push_sampler(BOX.interaction.sampler)
    rng = np.random.default_rng(3)
    for _ in range(40):
        scene = BoxScene(BOX)
        geometry = {k: q.sample(rng) for k, q in BOX.geometry.items()}
        scene.reset(geometry, params(), rng)
        global LONG, SHORT
        LONG, SHORT = scene.size[:2]
        for _ in range(5):
            action = sample(scene.positions(), BOX, rng)
            assert _gap(scene, action[:2]) >= 0.02 - 1e-9
            path = action[:2] + np.linspace(0.0, 1.0, 200)[:, None] * (action[2:] - action[:2])
            assert min(_gap(scene, p) for p in path) < -BOX.tool.radius + 1e-3  # aimed at a box point: its axis reaches it
    LONG, SHORT = 0.2, 0.1


def test_same_seed_same_bytes_with_one_or_two_workers():
    from sim.dataset import simulate_episodes

    one, two = (list(simulate_episodes(BOX, Profile(episodes=2, pushes=2), 5, w)) for w in (1, 2))
    for a, b in zip(one, two):
        assert a.properties == b.properties
        for p, q in zip(a.pushes, b.pushes):
            assert p.object.tobytes() == q.object.tobytes() and p.correspondence


def _box_file(path, frames: np.ndarray):
    """An episode file of the box written by raw h5py, as another program would write it (the spec)."""
    import h5py

    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "adaptigraph-episodes", "version": 1, "material": "box", "source": "a rig"})
        push = f.create_group("episodes/000000/pushes/00")
        f["episodes/000000"].attrs.update({"tool": "stick", "tool_radius": 0.01})
        t = len(frames)
        push["object"] = frames.astype(np.float32)
        push["tool"] = np.tile(np.array([[[0.3, 0.0, 0.05]]], np.float32), (t, 1, 1))
        push["time"] = (np.arange(t) / 30.0).astype(np.float32)
        push["action"] = np.array([0.3, 0.0, 0.2, 0.0], np.float32)
        push.attrs["correspondence"] = True
    return path


def test_a_box_file_whose_first_particles_are_no_rectangle_is_refused_in_one_line(tmp_path, capsys):
    from cli.main import main

    scene = scene_at()
    frame = scene.positions()
    good = _box_file(tmp_path / "good.h5", np.stack([frame, frame]))
    assert main(["validate", str(good)]) == 0
    skewed = frame.copy()
    nearly = frame.copy()
    nearly[2, 0] += 0.008  # corner 2 moved 8 mm along x: 4 mm from the rectangle fitted through the corners
    assert main(["validate", str(_box_file(tmp_path / "nearly.h5", np.stack([frame, nearly])))]) == 0
    skewed[2, 0] += 0.012  # 12 mm: 6 mm from it
    few = frame[:3]
    clockwise = frame[[0, 3, 2, 1]]
    short = frame[[1, 2, 3, 0]]
    for name, frames, rule in (("skewed.h5", np.stack([frame, skewed]), r"frame 1: the first 4 particles are not a box's corners \(corner [12] lies 6\.0 mm from the rectangle"),
                               ("few.h5", np.stack([few, few]), r"3 particles: a box's frames start with its 4 top corners"),
                               ("clockwise.h5", np.stack([clockwise] * 2), r"frame 0: the corners run clockwise"),
                               ("short.h5", np.stack([short] * 2), r"frame 0: corner 0 -> 1 runs along a short side")):
        capsys.readouterr()
        assert main(["validate", str(_box_file(tmp_path / name, frames))]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and name in err[0] and "episode '000000'" in err[0] and "box:" in err[0], err
        import re

        assert re.search(rule, err[0]), err[0]


@pytest.mark.parametrize("speed", [0.05, 0.3])
def test_the_mass_the_registry_declares_invisible_changes_no_motion(speed):
    assert BOX.effects["mass"].invisible
    poses = []
    for mass in (0.2, 1.0):
        scene = scene_at(mass=mass, cop_x=0.25, cop_y=-0.1)
        pushed(scene, (0.05, -SHORT / 2 - 0.03), (0.08, SHORT / 2 + 0.04), speed=speed)
        for _ in range(25):  # the slide after the stick stops
            scene.advance(0.02)
        poses.append((*np.asarray(scene.body.position) / 1000.0, scene.body.angle))
    assert abs(poses[0][2]) > 0.3  # the push turned the box
    np.testing.assert_allclose(poses[0], poses[1], atol=1e-9)
