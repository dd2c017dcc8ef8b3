"""The adaptation baselines: simulator-based φ search through replays, and fine-tuning a model on the pushes."""

import dataclasses

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.episodes import Episode
from adaptigraph.estimation.baselines import (FINE_TUNE, adapt_in_simulator, fine_tune, model_final_errors,
                                              replay_final_errors)
from adaptigraph.estimation.interactive import simulated_object
from adaptigraph.estimation.search import SearchConfig
from registry import get_material
from sim import push_sampler
from sim.episode import record_push
from sim.replay import Replays
from tests.fixtures.dynamics import tiny_config

BOX = get_material("box")


@pytest.fixture(scope="module")
def box_episode():
    """One box of seed 5 pushed three times by the registry's sampler, recorded by its own simulator."""
    scene, keep, truth, rng = simulated_object(BOX, 5)
    pushes = [record_push(scene, push_sampler(BOX.interaction.sampler)(scene.positions(), BOX, rng), BOX, keep)
              for _ in range(3)]
    return Episode("box5", BOX.tool.kind, BOX.tool.radius, tuple(pushes), truth)


def test_replays_with_the_true_properties_land_on_their_own_recording(box_episode):
    with Replays(BOX) as replays:
        true = replay_final_errors(BOX, box_episode.pushes, BOX.physical_parameters(box_episode.properties),
                                   BOX.tool.radius, replays)
        truth = box_episode.properties
        off = dict(truth, cop_x=-truth["cop_x"], cop_y=-truth["cop_y"])
        wrong = replay_final_errors(BOX, box_episode.pushes, BOX.physical_parameters(off), BOX.tool.radius, replays)
    assert true.shape == (3,) and true.max() < 1e-3  # m: the simulator is deterministic
    assert wrong.mean() > 3 * true.mean()


def test_simulator_based_adaptation_fits_properties_that_replay_the_interactions(box_episode):
    """Fitted on the first 2 pushes, the estimate replays the held-out third closer than the range's centre."""
    with Replays(BOX) as replays:
        search = SearchConfig(trials=16, startup=0, sampler="random", grid_many=3)
        fitted = adapt_in_simulator(BOX, box_episode, 2, search, replays)
        held = box_episode.pushes[2:]
        after = replay_final_errors(BOX, held, BOX.physical_parameters(fitted.properties), BOX.tool.radius, replays)
        centre = {k: 0.5 * sum(q.range) for k, q in BOX.properties.items()}
        before = replay_final_errors(BOX, held, BOX.physical_parameters(centre), BOX.tool.radius, replays)
    assert set(fitted.properties) == set(BOX.properties) and fitted.seconds > 0
    assert len(fitted.estimate.trials) == 16
    assert after[0] < before[0]


def test_fine_tuning_lowers_the_error_on_the_pushes_and_leaves_the_base_model_alone():
    from adaptigraph.dynamics.config import VARIANTS

    rope = get_material("rope")
    scene, keep, truth, rng = simulated_object(rope, 2)
    pushes = [record_push(scene, push_sampler(rope.interaction.sampler)(scene.positions(), rope, rng), rope, keep)
              for _ in range(2)]
    episode = Episode("rope2", rope.tool.kind, rope.tool.radius, tuple(pushes), truth)
    torch.manual_seed(0)
    base = LearnedSimulator(tiny_config(**VARIANTS["separate_gnn"])).eval()
    weights = {k: v.clone() for k, v in base.state_dict().items()}
    phi = np.asarray(base.config.material("rope").mean_phi())
    before = model_final_errors(base, episode, "rope", phi).mean()
    tuned, seconds = fine_tune(base, episode, "rope", 2, dataclasses.replace(FINE_TUNE, epochs=8, learning_rate=2e-3))
    after = model_final_errors(tuned, episode, "rope", phi).mean()
    assert seconds > 0 and after < before
    assert all(torch.equal(v, base.state_dict()[k]) for k, v in weights.items())
