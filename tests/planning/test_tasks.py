"""Planning tasks from the registry: targets against closed forms, the task term, the penalties, bad input."""

import numpy as np
import pytest
import torch
from scipy.spatial.distance import pdist

from adaptigraph.planning.tasks import (PENALTY, PlanningInputError, chain_length, check_target, penalties,
                                        principal_angle, sample_target, target_state, task_of, task_term)
from registry import RegistryError, get_material

ROPE, BOX = get_material("rope"), get_material("box")


def bent_rope(n=20):
    t = np.linspace(0, np.pi / 2, n)  # a quarter circle of radius 0.1 m: length pi / 20
    return np.stack([0.1 * np.cos(t), 0.1 * np.sin(t), np.full(n, 0.005)], axis=1)


def test_a_straight_line_target_is_as_long_as_the_rope_and_turned_from_its_axis():
    obj = bent_rope()
    task = task_of(ROPE, "straighten")
    target = target_state(task, obj, np.array([0.02, -0.01]), 0.3)
    chord = 19 * 2 * 0.1 * np.sin(np.pi / 76)  # 19 chords of the arc (each 2 r sin(delta / 2)), not the arc
    assert chain_length(obj) == pytest.approx(chord, rel=1e-9)
    assert np.linalg.norm(target[-1, :2] - target[0, :2]) == pytest.approx(chain_length(obj), rel=1e-9)
    assert np.allclose(target[:, :2].mean(axis=0), obj[:, :2].mean(axis=0) + [0.02, -0.01])
    assert np.angle(np.exp(1j * (principal_angle(target) - principal_angle(obj) - 0.3)) ** 2) == pytest.approx(0, abs=1e-9)


def test_a_rigid_pose_target_keeps_every_distance_and_moves_the_centre():
    rng = np.random.default_rng(0)
    obj = np.concatenate([rng.uniform(-0.1, 0.1, (12, 2)), np.full((12, 1), 0.05)], axis=1)
    target = target_state(task_of(BOX, "push_to_pose"), obj, np.array([0.1, 0.05]), -0.7)
    assert np.allclose(pdist(target), pdist(obj))
    assert np.allclose(target[:, :2].mean(axis=0), obj[:, :2].mean(axis=0) + [0.1, 0.05])


def test_sampled_targets_lie_inside_the_workspace_within_the_task_ranges():
    task = task_of(BOX, "push_to_pose")
    workspace = BOX.interaction.workspace
    rng = np.random.default_rng(1)
    obj = np.array([[-0.1, -0.05, 0.05], [0.1, -0.05, 0.05], [0.1, 0.05, 0.05], [-0.1, 0.05, 0.05]])
    for _ in range(20):
        target = sample_target(task, obj, workspace, rng)
        check_target(target, workspace)
        moved = np.linalg.norm(target.mean(axis=0)[:2] - obj.mean(axis=0)[:2])
        assert task.move[0] - 1e-9 <= moved <= task.move[1] + 1e-9
    with pytest.raises(PlanningInputError, match="workspace"):
        sample_target(task, obj * 10, workspace, rng, tries=5)  # a box larger than the table


def test_the_task_terms_are_chamfer_and_mse_and_mse_needs_as_many_particles():
    obj = torch.zeros(2, 3, 3, dtype=torch.float64)
    target = np.zeros((3, 3))
    target[:, 0] = 0.01
    chamfer_task, mse_task = task_of(ROPE, "straighten"), task_of(BOX, "push_to_pose")
    assert np.allclose(task_term(chamfer_task, obj, target), 0.02)  # 1 cm each way
    assert np.allclose(task_term(mse_task, obj, target), 1e-4)
    with pytest.raises(PlanningInputError, match="particles"):
        task_term(mse_task, obj, target[:2])


def test_penalties_refuse_a_start_inside_the_object_and_a_state_off_the_table():
    task = task_of(BOX, "push_to_pose")
    obj = np.array([[-0.1, -0.05, 0.05], [0.1, -0.05, 0.05], [0.1, 0.05, 0.05], [-0.1, 0.05, 0.05], [0, 0, 0.05]])
    actions = np.array([[0.0, 0.0, 0.1, 0.0],  # starts inside the box, on its centre particle
                        [-0.2, 0.0, 0.0, 0.0]])  # starts 10 cm clear
    states = torch.as_tensor(np.stack([obj, obj + [2.0, 0.0, 0.0]]))  # the second leaves the table
    p = penalties(task, states, actions, obj, BOX.interaction.workspace)
    assert p[0] == PENALTY and p[1] == PENALTY  # one rule each
    assert penalties(task, states[:1].expand(2, -1, -1), actions[1:].repeat(2, 0), obj,
                     BOX.interaction.workspace).tolist() == [0.0, 0.0]


def test_an_unknown_task_and_a_target_off_the_table_are_one_line_errors():
    with pytest.raises(RegistryError, match="no task 'fold'.*straighten"):
        task_of(ROPE, "fold")
    with pytest.raises(PlanningInputError, match="outside the workspace"):
        check_target(np.array([[5.0, 0.0, 0.0]]), ROPE.interaction.workspace)


def test_a_push_touches_only_with_travel_left_after_it_reaches_the_object():
    from adaptigraph.planning.push import contact_reach, contact_travel, touches

    obj = np.array([[x, 0.0, 0.05] for x in np.linspace(-0.1, 0.1, 11)])  # a row of particles 2 cm apart
    assert contact_reach(obj, 0.01) == pytest.approx(0.02)  # the stick's radius plus half the spacing
    actions = np.array([[0.0, -0.10, 0.0, 0.05],    # through the row: reaches y = -0.02 after 8 cm, 7 cm left
                        [0.0, -0.10, 0.0, -0.03],   # stops 3 cm short: never within reach
                        [0.0, -0.10, 0.0, -0.015],  # grazes it: reaches it 0.5 cm before its end
                        [0.0, -0.03, 0.0, -0.15]])  # starts 3 cm away and moves off
    travel = contact_travel(actions, obj, 0.02, samples=301)
    assert travel == pytest.approx([0.07, 0.0, 0.005, 0.0], abs=1e-3)
    assert touches(actions, obj, 0.01, 0.015).tolist() == [True, False, False, False]
