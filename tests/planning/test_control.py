"""The closed loop: a tiny model plans pushes that the simulator executes, from one start for every method."""

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.estimation.curiosity import CuriosityConfig
from adaptigraph.estimation.search import SearchConfig
from adaptigraph.planning.control import (METHODS, PlanConfig, errors_by_step, learned, plan_episode, plan_push,
                                          success_rates)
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
    action, cost = plan_push(learned(model, ROPE, np.array([0.5])), ROPE, task, obj, target, SMALL,
                             np.random.default_rng(0))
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


def box_model():
    from adaptigraph.dynamics.config import MaterialInfo, ModelConfig

    torch.manual_seed(0)
    return LearnedSimulator(ModelConfig(materials=(MaterialInfo.from_registry(get_material("box")),), hidden=16,
                                        propagation_steps=1, mlp_layers=1)).eval()


def test_the_simulator_predicts_what_the_world_then_does_with_the_same_properties():
    """A box pushed by the world and the same push predicted by its simulator from the observed particles."""
    from adaptigraph.estimation.interactive import simulated_object
    from adaptigraph.planning.push import simulate_pushes
    from sim.episode import record_push
    from sim.replay import Replays

    box = get_material("box")
    scene, keep, truth, _ = simulated_object(box, 7)
    obj = scene.positions()[keep].astype(np.float64)
    centre = obj[:, :2].mean(axis=0)
    through = np.array([*(centre - [0.12, 0.0]), *(centre + [0.02, 0.0])])  # 14 cm along +x through the centre
    miss = np.array([*(centre + [0.0, 0.3]), *(centre + [0.1, 0.3])])  # 30 cm to the side
    with Replays(box) as replays:
        predicted = simulate_pushes(box, box.physical_parameters(truth), replays, obj, np.stack([through, miss]),
                                    keep).numpy()
    moved = record_push(scene, through, box, keep).object[-1]
    assert predicted.shape == (2,) + obj.shape
    assert np.abs(predicted[1] - obj).max() < 1e-3  # a push that misses leaves the box where it is
    assert np.linalg.norm(moved[:, :2].mean(0) - centre) > 0.01  # the world's box moved ...
    assert np.abs(predicted[0] - moved).max() < 2e-3  # ... where the simulator said it would


def test_the_simulator_baseline_fits_its_properties_then_plans_with_the_simulator():
    config = PlanConfig(samples=6, iterations=1, steps=1, interactions=1, workers=1,
                        search=SearchConfig(trials=6, startup=0, sampler="random", grid_many=2),
                        curiosity=CuriosityConfig(samples=6, iterations=1))
    episode = plan_episode(box_model(), get_material("box"), "push_to_pose", seed=3, config=config,
                           methods=("adapted", "simulator"))
    assert set(episode.errors) == {"adapted", "simulator"}
    assert np.allclose(episode.frames["simulator"][0], episode.frames["adapted"][0])
    assert len(episode.actions["simulator"]) == len(episode.errors["simulator"]) - 1 <= 1
    assert {"estimation", "simulator_estimation", "adapted", "simulator"} <= set(episode.seconds)
