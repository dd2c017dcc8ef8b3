"""A gripper's interactions in the model: the release closes a model step, the state says how long the gripper
still holds, and while it holds the particles at its fingertips move with it, out of the table plane too;
after the release they are the network's again."""

import numpy as np
import torch

from adaptigraph.dynamics.config import MaterialInfo, ModelConfig
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import PushSteps, cut_push, step_frames
from adaptigraph.dynamics.windows import start_state
from adaptigraph.episodes import Push
from registry import get_material

CLOTH = MaterialInfo.from_registry(get_material("cloth"))


def test_the_registry_declares_the_cloth_lifted_and_the_rope_planar():
    assert not CLOTH.planar and MaterialInfo.from_registry(get_material("rope")).planar
    assert "planar" not in get_material("cloth").simulation_view()  # the model's business, not the data's


def test_the_last_frame_the_gripper_holds_closes_a_step():
    tool = np.zeros((40, 2, 3))
    tool[:20, :, 0] = np.linspace(0.0, 0.1, 20)[:, None]  # 10 cm in 19 frames, then at rest
    tool[20:, :, 0] = 0.1
    grasp = (np.arange(40) < 22).astype(np.uint8)  # let go two frames after the tool stopped
    frames = step_frames(tool, 0.015, grasp)
    assert 21 in frames and frames[-1] == 39 and 21 not in step_frames(tool, 0.015)
    push = Push(object=np.zeros((40, 5, 3), np.float32), tool=tool.astype(np.float32),
                time=np.arange(40, dtype=np.float32) / 30, action=np.zeros(5, np.float32), correspondence=True,
                grasp=grasp)
    steps = cut_push(push, 0.015)
    release = int(np.flatnonzero(steps.grasp)[-1])  # the step that ends at frame 21
    assert steps.holding(0) == release and steps.holding(release) == 0 and steps.holding(release - 1) == 1


def _lifted_push(steps=6, count=30):
    rng = np.random.default_rng(0)
    cloth = np.concatenate([rng.uniform(-0.1, 0.1, (count, 2)), np.full((count, 1), 0.001)], axis=1)
    cloth[0] = [0.1, 0.1, 0.001]  # the corner the gripper closes on
    tip = np.array([[0.1, 0.095, 0.004], [0.1, 0.105, 0.004]])
    path = np.array([[0.0, 0.0, 0.01 * min(k, 3)] for k in range(steps + 1)])  # up 3 cm in 3 steps, then still
    path[4:, 0] = -0.015 * np.arange(1, steps - 2)  # and dragged
    tools = tip[None] + path[:, None]
    grasp = (np.arange(steps + 1) <= 4).astype(np.uint8)  # held through step 4, let go after it
    return PushSteps(np.repeat(cloth[None], steps + 1, axis=0), tools, True, 0.0, grasp)


def test_while_the_gripper_holds_what_it_holds_follows_it_and_then_is_let_go():
    torch.manual_seed(0)
    model = LearnedSimulator(ModelConfig(materials=(CLOTH,), hidden=16, propagation_steps=1, mlp_layers=1)).eval()
    push = _lifted_push()
    state, tools = start_state(model, [push], ["cloth"], [np.array([0.5])])
    assert state.holding.tolist() == [4]
    with torch.no_grad():
        out = model.rollout(state, tools).numpy()
    corner, start = out[:, 0], push.object[0, 0]
    tip_centre = push.tool.mean(axis=1)
    for k in range(4):  # steps 1..4 end held: the corner moves exactly as the fingertips' centre
        assert np.allclose(corner[k] - start, tip_centre[k + 1] - tip_centre[0], atol=1e-12)
    assert corner[3, 2] > 0.03  # lifted 3 cm: no planar rule
    far = np.linalg.norm(push.object[0] - tip_centre[0], axis=1) > 0.02
    assert not np.allclose(out[0, far] - push.object[0, far], tip_centre[1] - tip_centre[0])  # the rest: the network's
    after = out[4:, 0]  # released: the network moves the corner, the gripper does not
    assert not np.allclose(after - after[0], tip_centre[5:] - tip_centre[4])
