"""The estimation objective on a tiny model: batched costs, property sensitivity, bad input."""

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.config import ModelInputError
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.episodes import Episode, Push
from adaptigraph.estimation.adapt import adapt
from adaptigraph.estimation.objective import Objective, observations
from adaptigraph.estimation.search import SearchConfig
from tests.fixtures.dynamics import synthetic_push, tiny_config


def episode_from(pushes, name="obj", properties=None):
    out = []
    for p in pushes:
        s = p.steps
        t = np.arange(len(s.object), dtype=np.float32) * 0.15
        out.append(Push(object=s.object, tool=s.tool, time=t, action=np.zeros(4, np.float32), correspondence=True))
    return Episode(name=name, tool="stick", tool_radius=0.01, pushes=tuple(out), properties=properties)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return LearnedSimulator(tiny_config()).eval()


def test_costs_are_batched_per_candidate_and_push(model):
    ep = episode_from([synthetic_push(1), synthetic_push(2, steps=4)])
    objective = Objective(model, observations(model, ep, "rope"))
    costs = objective.per_push(np.array([[0.2], [0.2], [0.9]]))
    assert costs.shape == (3, 2) and np.all(costs > 0)
    assert np.array_equal(costs[0], costs[1])
    assert not np.allclose(costs[0], costs[2])  # φ changes the prediction, so the cost
    assert np.allclose(objective(np.array([[0.2]])), costs[0].mean())


def test_pushes_of_different_lengths_cost_what_each_push_alone_costs(model):
    """Finished pushes leave the batch; each cost equals a single-push rollout read at its own last step."""
    from adaptigraph.dynamics.windows import start_state
    from adaptigraph.metrics import chamfer

    ep = episode_from([synthetic_push(1, steps=3), synthetic_push(2, steps=6), synthetic_push(3, steps=4)])
    obs = observations(model, ep, "rope")
    candidates = np.array([[0.1], [0.8]])
    costs = Objective(model, obs).per_push(candidates)
    for b, unit_phi in enumerate(candidates):
        for j, push in enumerate(obs.pushes):
            state, tools = start_state(model, [push], ["rope"], [unit_phi])
            with torch.no_grad():
                final = model.rollout(state, tools)[push.steps - 1]
            alone = float(chamfer(final, torch.from_numpy(push.object[-1].astype(np.float64))))
            assert costs[b, j] == pytest.approx(alone, rel=1e-6)
    assert len({p.steps for p in obs.pushes}) == 3


def test_first_k_pushes_are_used_and_the_rest_checks(model):
    ep = episode_from([synthetic_push(s) for s in range(3)], properties={"stiffness": 1e-4})
    result = adapt(model, ep, "rope", 2, SearchConfig(trials=6, batch=3, seed=0))
    assert result.checked_on == "held-out pushes"
    assert result.truth == {"stiffness": 1e-4} and result.truth_normalized is not None
    assert set(result.as_dict()) >= {"phi", "phi_normalized", "std", "error_before", "error_after",
                                     "outside_training_range"}
    lo, hi = model.config.materials[0].scales[0].low, model.config.materials[0].scales[0].high
    assert lo * (hi / lo) ** -0.2 * 0.999 <= result.properties["stiffness"] <= hi * (hi / lo) ** 0.2 * 1.001


def test_a_push_shorter_than_the_history_is_rejected(model):
    short = synthetic_push(0, steps=1)  # 2 frames, history 3
    with pytest.raises(ModelInputError, match="fewer than the model's history of 3"):
        observations(model, episode_from([short]), "rope")


def test_measurements_of_another_material_are_rejected(model):
    with pytest.raises(ModelInputError, match="knows no material 'box'"):
        observations(model, episode_from([synthetic_push(0)]), "box")


def test_known_properties_are_held_and_only_the_others_searched(model):
    from adaptigraph.dynamics.learned import normalize_phi

    ep = episode_from([synthetic_push(s) for s in range(3)], properties={"stiffness": 1e-4})
    info = model.config.material("rope")
    held = adapt(model, ep, "rope", 2, SearchConfig(trials=6, batch=3, seed=0), known={"stiffness": 3e-4})
    assert held.estimate.phi[0] == pytest.approx(normalize_phi(info.scales, [3e-4])[0])
    assert held.properties["stiffness"] == pytest.approx(3e-4) and held.estimate.std[0] == 0.0
    assert held.estimate.trials == []  # nothing left to search
    with pytest.raises(ModelInputError, match="known property 'tilt': not a property of rope"):
        adapt(model, ep, "rope", 2, SearchConfig(trials=6, batch=3, seed=0), known={"tilt": 0.1})
