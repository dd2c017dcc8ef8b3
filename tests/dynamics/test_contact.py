"""The contact rule: a deformable object's predicted particles are kept out of the stick (`kept_out`)."""

import dataclasses

import numpy as np
import torch

from adaptigraph.dynamics.config import ModelConfig
from adaptigraph.dynamics.learned import LearnedSimulator, State
from adaptigraph.dynamics.steps import contact_radius, cut_episode
from adaptigraph.episodes import Episode, Push
from tests.fixtures.dynamics import tiny_config

R = 0.01  # m, the stick's radius


def _model(rigid: bool = False) -> LearnedSimulator:
    config = tiny_config()
    materials = tuple(dataclasses.replace(m, rigid=rigid) for m in config.materials)
    return LearnedSimulator(dataclasses.replace(config, materials=materials, rigid_motion=True))


def _state(model, objects: np.ndarray, tool: tuple[float, float], contact: float = R) -> State:
    h = model.config.history
    q = torch.tensor(objects, dtype=torch.float64)
    tools = torch.tensor([[[tool[0], tool[1], 0.01]]], dtype=torch.float64).repeat(h, 1, 1)
    material = model.config.materials[0].name
    return State(q[None].repeat(h, 1, 1), tools, [len(objects)], [1], [material],
                 torch.zeros(1, len(model.config.property_slots), dtype=torch.float64),
                 torch.tensor([contact], dtype=torch.float64))


def test_a_particle_the_network_leaves_in_the_sticks_way_is_pushed_ahead_and_the_rest_are_untouched():
    model = _model()
    objects = np.array([[0.015, 0.0, 0.005],  # straight ahead of a stick moving +x
                        [0.015, 0.005, 0.005],  # ahead, off the path's axis: met, then slides
                        [0.015, 0.012, 0.005],  # beside the path, farther than R: never met
                        [-0.02, 0.0, 0.005]])  # behind the stick
    state = _state(model, objects, (0.0, 0.0))
    end = torch.tensor([[0.03, 0.0, 0.01]], dtype=torch.float64)  # 3 cm in one step: further than 2 R
    kept = model.kept_out(state, end, state.objects[-1].clone())
    assert torch.allclose(kept[0], torch.tensor([0.03 + R, 0.0, 0.005], dtype=torch.float64), atol=1e-12)
    gap = (kept[:, :2] - end[0, :2]).norm(dim=1)
    assert abs(float(gap[1]) - R) < 1e-12 and float(kept[1, 0]) > 0.015  # on the circle, carried forward
    assert torch.equal(kept[2:], state.objects[-1][2:])  # bit for bit
    assert torch.equal(kept[:, 2], state.objects[-1][:, 2])  # the table plane only


def test_a_particle_the_rule_left_on_the_circle_is_carried_on_and_never_flips_behind_the_stick():
    """Where the rule put a particle last step it sits on the circle up to rounding; a start that rounds
    to just inside must not be moved radially (the stick has moved on: radially is behind it)."""
    model = _model()
    end = torch.tensor([[0.015, 0.0, 0.01]], dtype=torch.float64)
    for depth in (0.0, 1e-12, 1e-9, -1e-9):  # on the circle, a rounding inside it, just outside
        state = _state(model, np.array([[R - depth, 0.0, 0.005]]), (0.0, 0.0))
        kept = model.kept_out(state, end, state.objects[-1].clone())  # the network left it where it was
        assert torch.allclose(kept[0], torch.tensor([0.015 + R, 0.0, 0.005], dtype=torch.float64), atol=2e-9), depth
    x, tool = torch.tensor([[0.02, 0.0, 0.005]], dtype=torch.float64), np.array([0.0, 0.0])
    for step in range(8):  # carried along, step after step
        state = _state(model, x.numpy(), tuple(tool))
        tool = tool + [0.015, 0.0]
        x = model.kept_out(state, torch.tensor([[*tool, 0.01]], dtype=torch.float64), x.clone())
        assert abs(float(x[0, 0]) - (tool[0] + R)) < 1e-9 and float(x[0, 1]) == 0.0, step


def test_no_particle_ends_inside_the_stick_whatever_the_network_predicts():
    model = _model()
    rng = np.random.default_rng(0)
    for case in range(20):
        objects = np.concatenate([rng.uniform(-0.05, 0.05, (40, 2)), np.full((40, 1), 0.005)], 1)
        start = rng.uniform(-0.03, 0.03, 2)
        outside = np.linalg.norm(objects[:, :2] - start, axis=1) > R
        state = _state(model, objects[outside], tuple(start))
        end = torch.tensor([[*(start + rng.uniform(-0.04, 0.04, 2)), 0.01]], dtype=torch.float64)
        predicted = state.objects[-1] + torch.from_numpy(np.concatenate([rng.normal(0, 0.01, (outside.sum(), 2)),
                                                                         np.zeros((outside.sum(), 1))], 1))
        kept = model.kept_out(state, end, predicted)
        assert float((kept[:, :2] - end[0, :2]).norm(dim=1).min()) >= R - 1e-12, case
        far = (predicted[:, :2] - end[0, :2]).norm(dim=1) > R + 0.1  # far from the whole sweep: untouched
        assert torch.equal(kept[far], predicted[far])


def test_a_rigid_object_a_graph_without_a_stick_and_an_old_model_file_get_no_rule():
    objects = np.array([[0.015, 0.0, 0.005]])
    end = torch.tensor([[0.03, 0.0, 0.01]], dtype=torch.float64)
    rigid = _model(rigid=True)
    state = _state(rigid, objects, (0.0, 0.0))
    assert torch.equal(rigid.kept_out(state, end, state.objects[-1]), state.objects[-1])
    model = _model()
    state = _state(model, objects, (0.0, 0.0), contact=0.0)
    assert torch.equal(model.kept_out(state, end, state.objects[-1]), state.objects[-1])
    old = model.config.to_dict()
    del old["tool_contact"]
    assert ModelConfig.from_dict(old).tool_contact is False  # files written before the rule roll out as before


def test_the_contact_radius_comes_from_the_file_for_a_stick_only():
    assert contact_radius("stick", 0.012) == 0.012
    assert contact_radius("board", 0.05) == 0.0 and contact_radius("gripper", 0.01) == 0.0
    frames = 6
    tool = np.zeros((frames, 1, 3), np.float32)
    tool[:, 0, 0] = np.linspace(0, 0.05, frames)
    push = Push(time=np.arange(frames, dtype=np.float64) * 0.1, object=np.zeros((frames, 2, 3), np.float32), tool=tool,
                action=np.array([0, 0, 0.05, 0], np.float64), correspondence=True)
    steps = cut_episode(Episode("e", "stick", 0.012, (push,)), 0.015)
    assert [s.contact for s in steps] == [0.012]
    assert cut_episode(Episode("e", "board", 0.05, (push,)), 0.015)[0].contact == 0.0


def test_the_rule_reaches_rollouts_from_the_files_but_not_the_training_loss():
    from adaptigraph.dynamics.train import k_step_loss
    from adaptigraph.dynamics.windows import StepPush, Windows, start_state
    from tests.fixtures.dynamics import synthetic_push

    torch.manual_seed(0)
    model = LearnedSimulator(tiny_config())
    plain = [synthetic_push(s, episode=f"e{s}") for s in range(3)]
    sticks = [StepPush(p.episode, p.index, p.material, dataclasses.replace(p.steps, contact=R), p.properties)
              for p in plain]
    state, _ = start_state(model, [p.steps for p in sticks], [p.material for p in sticks], [np.array([0.5])] * 3)
    assert state.contact.tolist() == [R] * 3
    losses = [float(k_step_loss(model, Windows(p, model, ahead=2), [0, 1, 2])) for p in (plain, sticks)]
    assert losses[0] == losses[1]
