"""The closed loop: a tiny model plans pushes that the simulator executes, from one start for every method."""

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.estimation.curiosity import CuriosityConfig
from adaptigraph.estimation.search import SearchConfig
from adaptigraph.planning.control import METHODS, PlanConfig, errors_by_step, plan_episode, plan_push, success_rates
from adaptigraph.planning.mppi import MPPIConfig
from adaptigraph.planning.push import limit_length, search_push
from adaptigraph.planning.tasks import PlanningInputError, task_of
from registry import get_material
from tests.fixtures.dynamics import tiny_config

ROPE = get_material("rope")
SMALL = PlanConfig(samples=16, iterations=1, steps=2, interactions=1,
                   search=SearchConfig(trials=8, startup=6), curiosity=CuriosityConfig(samples=8, iterations=1))


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return LearnedSimulator(tiny_config()).eval()


def test_push_lengths_are_clipped_into_the_registry_range():
    actions = limit_length(np.array([[0, 0, 0.5, 0], [0, 0, 0, 0.01], [0, 0, 0.1, 0]]), (0.08, 0.15))
    assert np.allclose(np.linalg.norm(actions[:, 2:] - actions[:, :2], axis=1), [0.15, 0.08, 0.1])
    assert np.allclose(actions[1, 2:], [0, 0.08])  # direction kept


def test_the_push_search_improves_on_its_seeds_within_the_workspace_and_the_length_range():
    """A push whose end should land on a point the seeds miss: MPPI moves there, ends inside the table."""
    workspace, lengths, goal = (-0.35, 0.35, -0.225, 0.225), (0.08, 0.15), np.array([0.2, 0.1])
    cost = lambda a: np.linalg.norm(a[:, 2:] - goal, axis=1)  # noqa: E731
    seeds = np.array([[-0.3, -0.2, -0.3, 0.0], [-0.2, -0.2, -0.1, -0.2]])
    action, best = search_push(cost, seeds, workspace, lengths, 0.05, MPPIConfig(samples=64, iterations=6),
                               np.random.default_rng(0))
    assert best == pytest.approx(cost(action[None])[0]) and best < 0.5 * cost(seeds).min()
    assert lengths[0] - 1e-9 <= np.linalg.norm(action[2:] - action[:2]) <= lengths[1] + 1e-9
    assert -0.35 <= action[[0, 2]].min() and action[[0, 2]].max() <= 0.35 and -0.225 <= action[[1, 3]].min()


def test_a_planned_push_starts_clear_of_the_object_and_lowers_the_planning_cost(model):
    obj = np.zeros((12, 3))
    obj[:, 0], obj[:, 2] = np.linspace(-0.1, 0.1, 12), 0.005
    target = obj.copy()
    target[:, 1] += 0.05
    task = task_of(ROPE, "straighten")
    action, cost = plan_push(model, ROPE, task, obj, target, np.array([0.5]), SMALL, np.random.default_rng(0))
    assert np.min(np.linalg.norm(obj[:, :2] - action[:2], axis=1)) >= task.min_distance
    assert cost < 1.0  # no penalty: inside the workspace and clear of the rope


@pytest.fixture(scope="module")
def episode(model):
    return plan_episode(model, ROPE, "straighten", seed=4, config=SMALL)


def test_every_method_starts_from_the_same_state_and_runs_at_most_its_steps(episode):
    assert set(episode.errors) == set(METHODS)
    for method in METHODS:
        assert np.allclose(episode.frames[method][0], episode.start, atol=1e-6)
        assert 1 <= len(episode.errors[method]) <= SMALL.steps + 1
        assert len(episode.actions[method]) == len(episode.errors[method]) - 1
    assert np.allclose(episode.errors["adapted"][0], episode.errors["true_phi"][0])
    assert set(episode.estimate) == {"stiffness"} and set(episode.truth) >= {"stiffness"}


def test_the_summaries_pad_finished_episodes_and_count_successes(episode):
    steps = errors_by_step([episode, episode], SMALL.steps)
    assert all(v.shape == (2, SMALL.steps + 1) for v in steps.values())
    rates = success_rates([episode], np.array([0.0, 10.0]))
    assert all(r.tolist() == [0.0, 1.0] for r in rates.values())


def test_a_model_without_the_material_or_a_tool_of_several_particles_is_refused(model):
    with pytest.raises(Exception, match="box"):
        plan_episode(model, get_material("box"), "push_to_pose", seed=0, config=SMALL)
    with pytest.raises(PlanningInputError, match="unknown planning method"):
        plan_episode(model, ROPE, "straighten", seed=0, config=SMALL, methods=("oracle",))
