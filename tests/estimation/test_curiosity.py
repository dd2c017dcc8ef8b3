"""Curiosity-driven pushes: paths follow the model's steps, penalties bite, the loop runs in simulation."""

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.estimation.curiosity import PENALTY, CuriosityConfig, choose_push, score
from adaptigraph.estimation.interactive import interact
from adaptigraph.estimation.search import SearchConfig
from adaptigraph.planning.push import tool_path
from registry import get_material
from tests.fixtures.dynamics import tiny_config

WORKSPACE = (-0.35, 0.35, -0.225, 0.225)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return LearnedSimulator(tiny_config()).eval()


def rope(n=12):
    x = np.zeros((n, 3))
    x[:, 0] = np.linspace(-0.1, 0.1, n)
    x[:, 2] = 0.005
    return x


def test_tool_path_steps_by_travel_and_ends_settled():
    path = tool_path(np.array([0.0, 0.0, 0.1, 0.0]), 0.015, 0.005)
    assert path.shape == (9, 1, 3)  # 0, 1.5, ..., 9 cm, then the end twice (last step, settling)
    assert np.allclose(path[-1, 0], [0.1, 0.0, 0.005]) and np.allclose(path[-2], path[-1])
    assert np.allclose(np.diff(path[:7, 0, 0]), 0.015)


def test_penalties_for_a_close_start_and_for_leaving_the_workspace(model):
    obj = rope()
    config = CuriosityConfig()
    actions = np.array([[0.0, -0.05, 0.0, 0.05],  # clear start, through the rope
                        [0.0, -0.01, 0.0, 0.09],  # starts 1 cm from the rope: too close
                        [0.0, -0.05, 0.0, 0.05]])
    s = score(model, "rope", obj, actions, np.array([0.5]), WORKSPACE, config)
    assert s[1] < s[0] - 0.5 * PENALTY and s[0] == pytest.approx(s[2], abs=1e-8)
    tiny_workspace = (-0.05, 0.05, -0.05, 0.05)  # the rope already sticks out
    assert score(model, "rope", obj, actions[:1], np.array([0.5]), tiny_workspace, config)[0] < -0.5 * PENALTY


def test_chosen_push_starts_clear_of_the_object(model):
    obj = rope()
    action = choose_push(model, "rope", obj, np.array([0.5]), WORKSPACE, get_material("rope").interaction.push_length,
                         CuriosityConfig(samples=16, iterations=1), np.random.default_rng(0))
    assert action.shape == (4,)
    assert np.min(np.linalg.norm(obj[:, :2] - action[:2], axis=1)) >= 0.02


@pytest.mark.parametrize("strategy", ["curiosity", "random"])
def test_interactive_estimation_runs_against_the_simulator(model, strategy):
    errors = interact(model, get_material("rope"), seed=3, strategy=strategy, interactions=2,
                      search=SearchConfig(trials=4, batch=4, startup=4, grid=9),
                      curiosity=CuriosityConfig(samples=8, iterations=1))
    assert len(errors) == 2 and all(0 <= e <= 1.4 for e in errors)


def test_a_tool_of_several_particles_keeps_its_shape_across_the_push_direction():
    """A board's face, 3 particles 5 cm apart across the push: carried along whatever the direction."""
    from adaptigraph.episodes.tools import tool_shape

    shape = np.array([[0.0, -0.05], [0.0, 0.0], [0.0, 0.05]])
    path = tool_path(np.array([0.0, 0.0, 0.0, 0.1]), 0.015, 0.02, shape)  # pushing along +y
    assert path.shape == (9, 3, 3)
    np.testing.assert_allclose(path[0, :, :2], [[0.05, 0.0], [0.0, 0.0], [-0.05, 0.0]], atol=1e-12)
    np.testing.assert_allclose(path[:, 1, :2], tool_path(np.array([0.0, 0.0, 0.0, 0.1]), 0.015, 0.02)[:, 0, :2])
    np.testing.assert_allclose(tool_shape(path), shape, atol=1e-12)  # read back from the particles


def test_curiosity_runs_for_the_box_and_scores_both_of_its_properties():
    from adaptigraph.dynamics.config import MaterialInfo, ModelConfig

    box = get_material("box")
    torch.manual_seed(0)
    model = LearnedSimulator(ModelConfig(materials=(MaterialInfo.from_registry(box),), hidden=16,
                                         propagation_steps=1, mlp_layers=1)).eval()
    errors = interact(model, box, seed=3, strategy="curiosity", interactions=1,
                      search=SearchConfig(trials=4, batch=4, startup=4, grid=9),
                      curiosity=CuriosityConfig(samples=8, iterations=1))
    assert len(errors) == 1 and 0 <= errors[0] <= 1.0
