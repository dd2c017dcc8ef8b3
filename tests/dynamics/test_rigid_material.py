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
