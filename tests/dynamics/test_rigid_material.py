"""A material the registry declares rigid (the box) is predicted as a rigid motion: its particles keep
their distances through a rollout, while a deformable object in the same batch deforms."""

import dataclasses

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.config import MaterialInfo, ModelConfig, ModelInputError
from adaptigraph.dynamics.learned import LearnedSimulator, State
from registry import get_material
from tests.fixtures.dynamics import ROPE

BOX = MaterialInfo.from_registry(get_material("box"))


def test_the_registry_declares_the_box_rigid_and_the_rope_not():
    assert BOX.rigid and not ROPE.rigid
    assert "rigid" not in get_material("box").simulation_view()  # the model's business, not the data's


def _state(rng):
    box = np.concatenate([rng.uniform(-0.1, 0.1, (77, 2)), np.full((77, 1), 0.05)], axis=1)
    rope = np.concatenate([np.linspace(-0.12, 0.12, 30)[:, None], rng.normal(scale=0.01, size=(30, 1)),
                           np.full((30, 1), 0.005)], axis=1)
    objects = np.concatenate([box, rope])
    history = np.stack([objects - 0.002 * k * np.array([1.0, 0.5, 0.0]) for k in (2, 1, 0)])  # moving
    tools = np.array([[[0.0, -0.12, 0.05]], [[0.0, -0.12, 0.005]]]).transpose(1, 0, 2)  # [1, 2, 3] per step
    tools = np.repeat(tools, 3, axis=0)
    return State(torch.tensor(history), torch.tensor(tools), [77, 30], [1, 1], ["box", "rope"],
                 torch.tensor([[0.3, 0.7, 0.0], [0.0, 0.0, 0.5]]))  # slots: box.cop_x, box.cop_y, rope.stiffness


def test_a_rigid_objects_rollout_keeps_every_distance_and_a_rope_beside_it_deforms():
    torch.manual_seed(0)
    model = LearnedSimulator(ModelConfig(materials=(BOX, ROPE), hidden=16, propagation_steps=2, mlp_layers=1)).eval()
    state = _state(np.random.default_rng(0))
    future = state.tools[-1] + torch.tensor([[0.0, 0.01, 0.0]]) * torch.arange(1, 9)[:, None, None]
    with torch.no_grad():
        out = model.rollout(state, future)
    start, end = state.objects[-1], out[-1]
    box0, box1 = start[:77].numpy(), end[:77].numpy()
    d0 = np.linalg.norm(box0[:, None] - box0[None], axis=2)
    d1 = np.linalg.norm(box1[:, None] - box1[None], axis=2)
    assert np.abs(d1 - d0).max() < 1e-9 and np.abs(box1 - box0).max() > 1e-4  # moved, rigidly
    assert np.allclose(box1[:, 2], box0[:, 2])  # in the table plane
    r0, r1 = start[77:].numpy(), end[77:].numpy()
    e0 = np.linalg.norm(r0[:, None] - r0[None], axis=2)
    e1 = np.linalg.norm(r1[:, None] - r1[None], axis=2)
    assert np.abs(e1 - e0).max() > 1e-5  # the rope deforms


def test_a_rigid_material_needs_the_rigid_head():
    config = ModelConfig(materials=(BOX,), hidden=16, propagation_steps=1, mlp_layers=1, rigid_motion=False)
    with pytest.raises(ModelInputError, match="box move rigidly: the model needs rigid_motion"):
        LearnedSimulator(config)


def test_model_files_written_before_the_flag_read_as_deformable():
    data = dataclasses.asdict(ModelConfig(materials=(ROPE,)))
    del data["materials"][0]["rigid"]
    assert ModelConfig.from_dict(data).materials[0].rigid is False


def _box(yaw, start=0, long=0.2, short=0.1, centre=(0.05, -0.02)):
    """[77, 3] a box's particles (corners first, counter-clockwise from corner `start`) at `yaw`."""
    from sim.box import grid_points
    local = grid_points() * [long, short]
    order = list(np.roll(np.arange(4), -start)) + list(range(4, len(local)))
    local = local[order]
    c, s = np.cos(yaw), np.sin(yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + centre
    return np.concatenate([xy, np.full((len(xy), 1), 0.05)], axis=1)


def _point_state(model, box, unit_phi):
    objects = torch.tensor(np.repeat(box[None], 3, axis=0))
    tools = torch.tensor([[[0.0, -0.2, 0.05]]] * 3)
    return State(objects, tools, [len(box)], [1], ["box"], torch.tensor(model.phi_slots("box", unit_phi)[None]))


def test_the_cop_enters_as_each_particles_offset_to_it_found_from_the_corners():
    """The registry's point (cop_x, cop_y) becomes, on every box particle, the vector to the CoP in the
    world: centre + cop_x x (corner 0 -> 1 side) + cop_y x (corner 1 -> 2 side); it turns with the box."""
    assert get_material("box").point == ("cop_x", "cop_y") and BOX.point == (0, 1)
    model = LearnedSimulator(ModelConfig(materials=(BOX, ROPE), hidden=8, propagation_steps=1, mlp_layers=1))
    names = model.node_feature_names()
    cols = [names.index("point:box:x"), names.index("point:box:y")]
    pos = model.config.normalization.position
    for yaw in (0.0, 0.7, 2.5):
        box = _box(yaw)
        state = _point_state(model, box, [0.75, 0.25])  # unit phi over [-0.4, 0.4]: cop (0.2, -0.2)
        nodes, _ = model.node_inputs(state, state.tools[-1])
        u = np.array([np.cos(yaw), np.sin(yaw)])
        n = np.array([-u[1], u[0]])
        cop = np.array([0.05, -0.02]) + 0.2 * 0.2 * u - 0.2 * 0.1 * n
        assert np.allclose(nodes[:77, cols].numpy(), (cop - box[:, :2]) / pos, atol=1e-4)
        assert np.all(nodes[77:, cols].numpy() == 0)  # not on the tool


def test_the_same_box_labelled_from_its_opposite_corner_is_predicted_the_same():
    """Corner 0 at the other end and the CoP's coordinates negated name the same physical box: the
    model's prediction must not change (the bare numbers alone would say the CoP moved)."""
    torch.manual_seed(0)
    model = LearnedSimulator(ModelConfig(materials=(BOX,), hidden=16, propagation_steps=2, mlp_layers=1)).eval()
    a = _point_state(model, _box(0.4), [0.8, 0.3])
    b = _point_state(model, _box(0.4, start=2), [0.2, 0.7])
    other = _point_state(model, _box(0.4), [0.2, 0.7])
    tools = a.tools[-1] + torch.tensor([[0.0, 0.01, 0.0]])
    with torch.no_grad():
        pa, pb, po = model.step(a, tools), model.step(b, tools), model.step(other, tools)
    order = [2, 3, 0, 1] + list(range(4, 77))
    motion = float((pa - a.objects[-1]).abs().max())
    # the same up to float32 sums in another order (a regular grid's equidistant neighbours may tie)
    assert float((pa[order] - pb).abs().max()) < 1e-2 * motion
    assert float((pa - po).abs().max()) > 0.2 * motion  # a CoP elsewhere does change it


def test_the_fitted_rigid_motion_is_the_least_squares_rigid_fit_of_the_particles_displacements():
    """`fitted_rigid` returns an exact rigid motion unchanged, and otherwise the planar rigid motion
    whose squared distance to the particles' displacements is least (checked against a brute-force
    search over the angle, with the translation that is optimal for each)."""
    model = LearnedSimulator(ModelConfig(materials=(BOX,), hidden=8, propagation_steps=1, mlp_layers=1))
    vel = model.config.normalization.velocity
    rng = np.random.default_rng(3)
    box = _box(0.3)
    state = _point_state(model, box, [0.5, 0.5])
    graph_of = torch.zeros(77, dtype=torch.long)
    x = box[:, :2]
    c = x.mean(axis=0)
    angle, shift = 0.05, np.array([0.004, -0.002])
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    exact = np.concatenate([(x - c) @ rot.T + c + shift - x, np.zeros((77, 1))], axis=1)
    out = model.fitted_rigid(state, torch.tensor(exact / vel), graph_of).numpy() * vel
    assert np.allclose(out, exact, atol=1e-12)
    noisy = exact + np.concatenate([rng.normal(scale=0.003, size=(77, 2)), rng.normal(scale=0.01, size=(77, 1))], axis=1)
    out = model.fitted_rigid(state, torch.tensor(noisy / vel), graph_of).numpy() * vel
    assert np.all(out[:, 2] == 0)  # in the table plane

    def cost(a):
        r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        moved = (x - c) @ r.T + c
        t = (x + noisy[:, :2] - moved).mean(axis=0)
        return ((moved + t - x - noisy[:, :2]) ** 2).sum(), moved + t - x

    angles = np.linspace(angle - 0.05, angle + 0.05, 20001)
    best = angles[np.argmin([cost(a)[0] for a in angles])]
    assert np.allclose(out[:, :2], cost(best)[1], atol=2e-6)  # the search's step: 5e-6 rad on arms <= 11 cm


def test_input_noise_moves_a_box_as_a_whole_and_scatters_a_ropes_particles():
    """The training noise on input histories: a rigid walk for a rigid object (its rollout keeps it
    rigid), a per-particle walk for a deformable one; `noise` at the newest position (RMS displacement
    of the box, std per axis of a rope's particle)."""
    from adaptigraph.dynamics.steps import PushSteps
    from adaptigraph.dynamics.windows import StepPush, Windows
    model = LearnedSimulator(ModelConfig(materials=(BOX, ROPE), hidden=8, propagation_steps=1, mlp_layers=1))
    rng = np.random.default_rng(0)
    frames = np.repeat(_box(0.2)[None], 6, axis=0) + np.linspace(0, 0.01, 6)[:, None, None] * [1, 0, 0]
    tool = np.repeat([[[0.0, -0.2, 0.05]]], 6, axis=0)
    rope = np.concatenate([np.linspace(-0.12, 0.12, 30)[:, None], rng.normal(scale=0.01, size=(30, 1)),
                           np.full((30, 1), 0.005)], axis=1)
    box_push = StepPush("b", 0, "box", PushSteps(frames, tool, True), {"cop_x": 0.1, "cop_y": -0.2})
    rope_push = StepPush("r", 0, "rope", PushSteps(np.repeat(rope[None], 6, axis=0), tool, True), {"stiffness": 1e-4})
    windows = Windows([box_push, rope_push] * 200, model, ahead=1)
    chosen = [w for w in range(len(windows)) if windows.index[w][1] == 3]
    clean, _, _ = windows.batch(chosen)
    noisy, _, _ = windows.batch(chosen, noise=2e-3, generator=torch.Generator().manual_seed(0))
    delta = (noisy.objects - clean.objects).numpy()
    starts = np.concatenate([[0], np.cumsum(clean.object_counts)])
    box_rms, rope_rms = [], []
    for g, m in enumerate(clean.materials):
        block = slice(starts[g], starts[g + 1])
        a, b = clean.objects[-1, block].numpy(), noisy.objects[-1, block].numpy()
        kept = np.allclose(np.linalg.norm(a[:, None] - a[None], axis=2), np.linalg.norm(b[:, None] - b[None], axis=2), atol=1e-12)
        assert kept == (m == "box")
        (box_rms if m == "box" else rope_rms).append((delta[-1, block, :2] ** 2).sum(axis=1).mean())
    assert np.sqrt(np.mean(box_rms)) == pytest.approx(2e-3, rel=0.1)
    assert np.sqrt(np.mean(rope_rms)) == pytest.approx(2e-3 * np.sqrt(2), rel=0.1)  # `noise` per axis, x and y


def test_a_boxs_targets_move_with_its_noisy_input_and_a_ropes_stay_true():
    """GNS's adjusted target for a rigid object: the walk's newest rigid motion also moves the box's
    targets, so (newest input, target) is the true pair moved as one rigid body and the model is asked
    for the true step from where the box is; a rope's targets stay the true positions."""
    from adaptigraph.dynamics.steps import PushSteps
    from adaptigraph.dynamics.windows import StepPush, Windows
    model = LearnedSimulator(ModelConfig(materials=(BOX, ROPE), hidden=8, propagation_steps=1, mlp_layers=1))
    frames = np.repeat(_box(0.2)[None], 6, axis=0) + np.linspace(0, 0.03, 6)[:, None, None] * [1, 0.5, 0]
    tool = np.repeat([[[0.0, -0.2, 0.05]]], 6, axis=0)
    rope = np.concatenate([np.linspace(-0.12, 0.12, 30)[:, None], np.zeros((30, 1)), np.full((30, 1), 0.005)], axis=1)
    rope_frames = np.repeat(rope[None], 6, axis=0) + np.linspace(0, 0.02, 6)[:, None, None] * [0, 1, 0]
    box_push = StepPush("b", 0, "box", PushSteps(frames, tool, True), {"cop_x": 0.1, "cop_y": -0.2})
    rope_push = StepPush("r", 0, "rope", PushSteps(rope_frames, tool, True), {"stiffness": 1e-4})
    windows = Windows([box_push, rope_push] * 20, model, ahead=2)
    chosen = [w for w in range(len(windows)) if windows.index[w][1] == 2]
    clean, _, true = windows.batch(chosen)
    noisy, _, moved = windows.batch(chosen, noise=5e-3, generator=torch.Generator().manual_seed(1))
    starts = np.concatenate([[0], np.cumsum(clean.object_counts)])
    boxes = 0
    for g, m in enumerate(clean.materials):
        block = slice(starts[g], starts[g + 1])
        before = torch.cat([clean.objects[-1, block], *true[:, block]])[:, :2].numpy()
        after = torch.cat([noisy.objects[-1, block], *moved[:, block]])[:, :2].numpy()
        if m == "rope":
            assert torch.equal(moved[:, block], true[:, block])
            continue
        boxes += 1
        assert np.abs(after - before).max() > 1e-3  # the walk moved it
        # one rigid motion maps the true (input, targets) onto the noisy ones: the 2-D Kabsch residual is 0
        a, b = before - before.mean(axis=0), after - after.mean(axis=0)
        u, _, vt = np.linalg.svd(a.T @ b)
        rot = (u @ vt).T
        assert np.allclose(a @ rot.T, b, atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        assert torch.equal(moved[:, block, 2], true[:, block, 2])
    assert boxes == 20


def test_the_deformation_gate_moves_a_closed_rope_rigidly_and_an_open_one_as_without_the_gate():
    """A deformable object's step is its fitted rigid motion plus g times the rest: at g = 0 the rope keeps
    every distance (in the table plane), at g = 1 the step is the ungated model's; a box beside it stays rigid."""
    torch.manual_seed(0)
    config = ModelConfig(materials=(BOX, ROPE), hidden=16, propagation_steps=2, mlp_layers=1, deformation_gate=False)
    plain = LearnedSimulator(config).eval()
    gated = LearnedSimulator(dataclasses.replace(config, deformation_gate=True)).eval()
    assert gated.gated and not plain.gated
    state = _state(np.random.default_rng(0))
    future = state.tools[-1] + torch.tensor([[0.0, 0.01, 0.0]])
    with torch.no_grad():
        gated.load_state_dict({k: v if v.shape == gated.state_dict()[k].shape else gated.state_dict()[k]
                               for k, v in plain.state_dict().items()}, strict=False)
        last = gated.network.graph_decoder[-1]
        last.weight[:3], last.bias[:3] = plain.network.graph_decoder[-1].weight, plain.network.graph_decoder[-1].bias
        last.weight[3] = 0.0
        reference = plain.step(state, future)
        rope = slice(77, None)
        for bias, check in ((-1e4, "rigid"), (1e4, "plain")):
            last.bias[3] = bias
            out = gated.step(state, future)
            start, end = state.objects[-1][rope].numpy(), out[rope].numpy()
            d0 = np.linalg.norm(start[:, None] - start[None], axis=2)
            d1 = np.linalg.norm(end[:, None] - end[None], axis=2)
            if check == "rigid":
                assert np.abs(d1 - d0).max() < 1e-9 and np.abs(end - start).max() > 1e-4
                assert np.allclose(end[:, 2], start[:, 2])
            else:
                assert torch.allclose(out[rope], reference[rope], atol=1e-12)
                assert np.abs(d1 - d0).max() > 1e-6
            box0, box1 = state.objects[-1][:77].numpy(), out[:77].numpy()
            b0 = np.linalg.norm(box0[:, None] - box0[None], axis=2)
            assert np.abs(np.linalg.norm(box1[:, None] - box1[None], axis=2) - b0).max() < 1e-9
