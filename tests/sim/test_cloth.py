"""The cloth (taichi) against Peirce's cantilever, Coulomb friction and the gripper's rules; its episodes
against the spec (grasp flags, a five-number action) and the same bytes with one or two workers."""

import math

import numpy as np
import pytest

from registry import Profile, get_material
from sim.cloth import GRAVITY, THICKNESS, ClothSimulator

CLOTH = get_material("cloth")
DENSITY = 0.48  # kg/m^2: 30 g over 25 x 25 cm


@pytest.fixture(scope="module")
def sim():
    return ClothSimulator(max_particles=400)


def params(**overrides):
    return CLOTH.physical_parameters({"stiffness": 3e-5}, None) | overrides


def flat(rows, cols, spacing, height=0.5 * THICKNESS):
    r, c = np.divmod(np.arange(rows * cols), cols)
    return np.stack([c * spacing, r * spacing, np.full(rows * cols, height)], 1)


@pytest.mark.parametrize("stiffness, overhang", [(1e-6, 1.5), (1.7e-5, 2.0), (3e-4, 2.5), (3e-4, 3.0)])
def test_a_cantilevered_strip_bends_to_peirces_bending_length(sim, stiffness, overhang):
    """Peirce (1930): a strip held level at one end whose free length L hangs to a tip angle theta has the
    bending length c = L (cos(theta/2) / (8 tan theta))^(1/3), and c^3 = B / (w g), w its mass per area."""
    c = (stiffness / (DENSITY * GRAVITY)) ** (1 / 3)
    spacing = c / 8
    rows, cols = 3, int(round(overhang * c / spacing)) + 2
    x = flat(rows, cols, spacing, height=0.5)
    column = np.arange(rows * cols) % cols
    mass = DENSITY * spacing ** 2 * rows * cols  # each particle stands for a spacing x spacing patch
    sim.reset(x, rows, cols, spacing, params(stiffness=stiffness, mass=mass, damping=40.0), clamped=column < 2,
              table=False)
    sim.advance(3.0)
    assert np.abs(sim.velocities()).max() < 1e-4, "the strip must be at rest before it is compared with statics"
    p = sim.positions()
    edge, tip = p[column == 1].mean(0), p[column == cols - 1].mean(0)
    theta = math.atan2(edge[2] - tip[2], tip[0] - edge[0])
    assert math.radians(20) < theta < math.radians(80)
    free = (cols - 2) * spacing + 0.5 * spacing  # the last particle's patch reaches half a spacing beyond it
    peirce = free * (math.cos(theta / 2) / (8 * math.tan(theta))) ** (1 / 3)
    assert peirce == pytest.approx(c, rel=0.05)


def test_a_cloth_sliding_on_the_table_stops_where_coulomb_friction_says(sim):
    spacing, v0, mu = 0.0125, 0.3, 0.4
    sim.reset(flat(20, 20, spacing), 20, 20, spacing, params(table_friction=mu, damping=0.0))
    velocity = np.zeros((sim.capacity, 3))
    velocity[:400, 0] = v0
    sim.v.from_numpy(velocity)
    start = sim.positions()
    sim.advance(v0 / (mu * GRAVITY) + 0.2)
    slid = float((sim.positions() - start)[:, 0].mean())
    assert slid == pytest.approx(v0 ** 2 / (2 * mu * GRAVITY), rel=0.03)  # d = v0^2 / (2 mu g)
    assert np.abs(sim.velocities()).max() < 1e-9


def test_a_cloth_at_rest_stays_at_rest_and_never_goes_under_the_table(sim):
    spacing = 0.0125
    sim.reset(flat(20, 20, spacing), 20, 20, spacing, params())
    start = sim.positions()
    sim.advance(1.0)
    assert np.abs(sim.positions() - start).max() < 1e-9
    from sim.cloth_scene import ClothScene

    scene = ClothScene(CLOTH)
    rng = np.random.default_rng(4)
    scene.reset({"size": 0.25, "fold": 0.3, "crumple": 0.2}, params(stiffness=1e-4), rng)
    scene.start_grasp(scene.positions()[0, :2], scene.positions()[0, :2] + [0.1, 0.05], 0.03, 0.1)
    scene.advance(2.0)  # the drag takes 1.4 s, the rest is its settling
    scene.end_push()
    before = scene.positions()
    assert before[:, 2].min() >= 0.5 * THICKNESS - 1e-12
    scene.advance(1.0)
    assert np.abs(scene.positions() - before).max() < 0.002


def test_doubling_stiffness_and_mass_together_changes_nothing(sim):
    """The registry declares mass absorbed by stiffness: only B / m enters the cloth's motion."""
    from sim.cloth_scene import ClothScene

    scene = ClothScene(CLOTH)
    finals = []
    for scale in (1.0, 2.0):
        scene.reset({"size": 0.25, "fold": 0.3, "crumple": 0.2}, params(stiffness=2e-5 * scale, mass=0.03 * scale),
                    np.random.default_rng(11))
        grasp = scene.positions()[19, :2]
        scene.start_grasp(grasp, grasp + [-0.08, 0.06], 0.02, 0.1)
        scene.advance(1.5)
        finals.append(scene.positions())
    assert np.abs(finals[0] - finals[1]).max() < 1e-9


def test_the_gripper_carries_what_it_holds_and_lets_go_where_the_drag_ends():
    from sim.cloth_scene import ClothScene

    scene = ClothScene(CLOTH)
    scene.reset({"size": 0.25, "fold": 0.3, "crumple": 0.2}, params(), np.random.default_rng(3))
    x = scene.positions()
    start, end, lift, speed = x[0, :2], x[0, :2] + np.array([0.12, 0.0]), 0.03, 0.1
    scene.start_grasp(start, end, lift, speed)
    offset = x[0] - scene.tool_particles(0.0).mean(0)
    scene.advance(0.2)  # lifting (0.3 s)
    assert scene.positions()[0] - scene.tool_particles(0.2).mean(0) == pytest.approx(offset, abs=1e-9)
    assert scene.tool_particles(0.2).mean(0)[2] - scene.tool_particles(0.0).mean(0)[2] == pytest.approx(0.02)
    assert scene.grasping(1.49) and not scene.grasping(1.51)  # (0.03 + 0.12) / 0.1 s
    scene.advance(1.3)  # the drag ends at 1.5 s
    held = scene.positions()[0]
    assert held - scene.tool_particles(1.5).mean(0) == pytest.approx(offset, abs=1e-9)
    scene.advance(0.5)
    assert scene.positions()[0, 2] < held[2] - 0.01, "released, the corner falls back to the table"
    with pytest.raises(ValueError, match=r"grasp at .* cm from the cloth"):
        scene.start_grasp(x[:, :2].max(0) + 0.05, x[:, :2].max(0) + 0.1, lift, speed)
    with pytest.raises(ValueError, match="moved by a gripper"):
        scene.start_push(start, end, speed)


def test_a_stiffer_cloth_dragged_the_same_way_keeps_more_of_its_area():
    from scipy.spatial import ConvexHull

    from sim.cloth_scene import ClothScene

    scene = ClothScene(CLOTH)
    areas = []
    for stiffness in (1e-6, 3e-4):
        scene.reset({"size": 0.25, "fold": 0.3, "crumple": 0.2}, params(stiffness=stiffness), np.random.default_rng(0))
        x = scene.positions()
        corner = x[np.argmax(x[:, 0] + x[:, 1])]
        centre = x.mean(0)
        scene.start_grasp(corner[:2], corner[:2] + 0.15 * (centre - corner)[:2] / np.linalg.norm((centre - corner)[:2]),
                          0.04, 0.1)
        scene.advance(2.5)
        areas.append(ConvexHull(scene.positions()[:, :2]).volume)
    assert areas[1] > 1.15 * areas[0], areas  # pushed into itself, a soft cloth crumples, a stiff one slides


def test_episodes_carry_grasp_flags_a_five_number_action_and_pass_the_file_check(tmp_path):
    from adaptigraph.episodes import EpisodeReader
    from sim import check_file
    from sim.dataset import generate_dataset

    path = generate_dataset(CLOTH, Profile(episodes=2, pushes=2), 5, tmp_path / "cloth.h5", progress=False)
    check_file(path)
    with EpisodeReader(path) as reader:
        for episode in reader:
            assert episode.tool == "gripper" and set(episode.properties) == {"stiffness"}
            for push in episode.pushes:
                assert push.object.shape[1:] == (100, 3) and push.tool.shape[1:] == (2, 3)
                assert len(push.action) == 5 and CLOTH.interaction.lift[0] <= push.action[4] <= CLOTH.interaction.lift[1]
                held = int(push.grasp.sum())
                lift_and_drag = (push.action[4] + np.linalg.norm(push.action[2:4] - push.action[:2])) / 0.1
                assert push.grasp[:held].all() and held == math.ceil(lift_and_drag * 30 - 1e-4)
                assert push.object[..., 2].min() >= 0.5 * THICKNESS - 1e-6


def test_same_seed_same_bytes_with_one_or_two_workers():
    from sim.dataset import simulate_episodes

    one, two = (list(simulate_episodes(CLOTH, Profile(episodes=2, pushes=1), 9, w)) for w in (1, 2))
    for a, b in zip(one, two):
        assert a.properties == b.properties
        for p, q in zip(a.pushes, b.pushes):
            assert p.object.tobytes() == q.object.tobytes() and p.grasp.tobytes() == q.grasp.tobytes()


def _cloth_file(path, push: dict):
    """An episode file of cloth written by raw h5py, as another program would write it (the spec)."""
    import h5py

    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "adaptigraph-episodes", "version": 1, "material": "cloth", "source": "a rig"})
        group = f.create_group("episodes/000000/pushes/00")
        f["episodes/000000"].attrs.update({"tool": "gripper", "tool_radius": 0.005})
        for name, value in push.items():
            group[name] = value
        group.attrs["correspondence"] = False
    return path


def test_a_cloth_file_that_is_no_grasp_is_refused_in_one_line(tmp_path, capsys):
    from cli.main import main

    t = 4
    cloth = np.tile(flat(3, 3, 0.1).astype(np.float32), (t, 1, 1))
    tips = np.tile(np.array([[[0.0, -0.005, 0.01], [0.0, 0.005, 0.01]]], np.float32), (t, 1, 1))
    good = {"object": cloth, "tool": tips, "time": (np.arange(t) / 30).astype(np.float32),
            "action": np.array([0, 0, 0.1, 0, 0.02], np.float32), "grasp": np.array([1, 1, 0, 0], np.uint8)}
    assert main(["validate", str(_cloth_file(tmp_path / "good.h5", good))]) == 0
    far = dict(good, tool=tips + np.float32([0.05, -0.05, 0.0]))  # 6.8 cm from the corner particle
    for name, push, rule in (
            ("nograsp.h5", {k: v for k, v in good.items() if k != "grasp"}, "needs its 'grasp' flags"),
            ("push.h5", dict(good, action=good["action"][:4]), "push-only action"),
            ("far.h5", far, r"frame 0: 'grasp' is 1 while the fingertips are 6\.8 cm from every particle")):
        capsys.readouterr()
        assert main(["validate", str(_cloth_file(tmp_path / name, push))]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and name in err[0] and "cloth:" in err[0] and "episode '000000'" in err[0], err
        import re

        assert re.search(rule, err[0]), err[0]


def test_diagnose_and_discover_say_in_one_line_that_a_cloth_cannot_be_replayed_yet(tmp_path, capsys):
    from cli.main import main

    t = 4
    cloth = np.tile(flat(3, 3, 0.1).astype(np.float32), (t, 1, 1))
    tips = np.tile(np.array([[[0.0, -0.005, 0.01], [0.0, 0.005, 0.01]]], np.float32), (t, 1, 1))
    path = _cloth_file(tmp_path / "cloth.h5", {
        "object": cloth, "tool": tips, "time": (np.arange(t) / 30).astype(np.float32),
        "action": np.array([0, 0, 0.1, 0, 0.02], np.float32), "grasp": np.array([1, 1, 0, 0], np.uint8)})
    for command in ("diagnose", "discover"):
        capsys.readouterr()
        assert main([command, "--model", str(tmp_path / "none.pt"), "--measurements", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "cannot rebuild an object from a recorded frame" in err[0] and "compare" in err[0], err
