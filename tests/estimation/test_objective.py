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


@pytest.mark.parametrize("outcome", ["trajectory", "final"])
def test_pushes_of_different_lengths_cost_what_each_push_alone_costs(model, outcome):
    """Finished pushes leave the batch; each cost equals a single-push rollout scored along its own steps
    (trajectory: the Chamfer of every step, averaged) or at its own last step (final)."""
    from adaptigraph.dynamics.windows import start_state
    from adaptigraph.metrics import chamfer

    ep = episode_from([synthetic_push(1, steps=3), synthetic_push(2, steps=6), synthetic_push(3, steps=4)])
    obs = observations(model, ep, "rope")
    candidates = np.array([[0.1], [0.8]])
    costs = Objective(model, obs, outcome=outcome).per_push(candidates)
    for b, unit_phi in enumerate(candidates):
        for j, push in enumerate(obs.pushes):
            state, tools = start_state(model, [push], ["rope"], [unit_phi])
            with torch.no_grad():
                path = model.rollout(state, tools)
            per_step = [float(chamfer(path[k], torch.from_numpy(push.object[k + 1].astype(np.float64))))
                        for k in range(push.steps)]
            alone = per_step[-1] if outcome == "final" else np.mean(per_step)
            assert costs[b, j] == pytest.approx(alone, rel=1e-6)
    assert len({p.steps for p in obs.pushes}) == 3


@pytest.mark.parametrize("stride", [1, 2])
def test_the_steps_outcome_averages_short_rollouts_from_every_observed_step(model, stride):
    """Each push costs the mean, over its start steps t (every `stride`-th from the first), of the distance
    after each of the next `horizon` steps predicted from the observed history at t: the same as one
    window rolled out alone."""
    from adaptigraph.dynamics.learned import State
    from adaptigraph.dynamics.windows import history
    from adaptigraph.metrics import chamfer

    ep = episode_from([synthetic_push(1, steps=3), synthetic_push(2, steps=5)])
    obs = observations(model, ep, "rope")
    objective = Objective(model, obs, outcome="steps", horizon=2, stride=stride)
    candidates = np.array([[0.1], [0.8]])
    costs = objective.per_push(candidates)
    assert [t for _, t in objective.starts] == ([0, 1] + [0, 1, 2, 3] if stride == 1 else [0] + [0, 2])
    h = model.config.history
    for b, unit_phi in enumerate(candidates):
        for j, push in enumerate(obs.pushes):
            per_window = []
            for t in range(0, push.steps - 1, stride):
                state = State(torch.from_numpy(history(push.object, t, h)), torch.from_numpy(history(push.tool, t, h)),
                              [push.object.shape[1]], [push.tool.shape[1]], ["rope"],
                              torch.from_numpy(model.phi_slots("rope", unit_phi)[None]),
                              torch.tensor([push.contact], dtype=torch.float64))
                with torch.no_grad():
                    pred = model.rollout(state, torch.from_numpy(push.tool[t + 1:t + 3]))
                per_window.append(np.mean([float(chamfer(pred[k], torch.from_numpy(push.object[t + 1 + k])))
                                           for k in range(2)]))
            assert costs[b, j] == pytest.approx(np.mean(per_window), rel=1e-6)
    assert not np.allclose(costs[0], costs[1])
    assert Objective(model, obs, outcome="steps", horizon=9).horizon == 3  # no longer than the shortest push


@pytest.mark.parametrize("outcome", ["steps", "trajectory"])
def test_candidates_evaluated_a_few_at_a_time_cost_what_one_batch_costs(model, outcome, monkeypatch):
    import adaptigraph.estimation.objective as objective_module

    ep = episode_from([synthetic_push(1, steps=3), synthetic_push(2, steps=5)])
    obs = observations(model, ep, "rope")
    candidates = np.linspace(-0.2, 1.2, 7)[:, None]
    monkeypatch.setattr(objective_module, "CHUNK_VERTICES", 10**9)
    together = Objective(model, obs, outcome=outcome).per_push(candidates)
    monkeypatch.setattr(objective_module, "CHUNK_VERTICES", 1)  # one candidate per rollout
    one_by_one = Objective(model, obs, outcome=outcome)
    assert one_by_one.per_push(candidates) == pytest.approx(together, rel=1e-6)
    assert one_by_one.evaluations == 7 and together.shape == (7, 2)
    assert one_by_one.per_push(np.zeros((0, 1))).shape == (0, 2)


def test_an_unknown_outcome_is_rejected(model):
    obs = observations(model, episode_from([synthetic_push(0)]), "rope")
    with pytest.raises(ModelInputError, match="unknown push outcome 'middle'"):
        Objective(model, obs, outcome="middle")
    with pytest.raises(ModelInputError, match="estimation stride 0: must be a whole number of steps >= 1"):
        Objective(model, obs, stride=0)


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
