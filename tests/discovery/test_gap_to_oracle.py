"""Adding the true effect closes at least half of the gap to an oracle trained with the effect known.

On data with a hidden effect, at the small profile and on the library (no Prefect, no MLflow): a base
model trained without the table's tilt, measurements of tilted-table ropes, the model after adding
the tilt as a property (data with the tilt randomized, warm-started from the base; the tilt held at
the value the physics probe fits on the measurements, as the discover loop holds it), and the oracle
(warm-started from the same base for the same epochs, on data with the tilt fixed at its true value:
the same training budget). The error is the measurement rollout Chamfer on the pushes not used to
estimate stiffness.
"""

import dataclasses

import pytest

from adaptigraph.discovery.compare import compare_episodes
from adaptigraph.discovery.measurements import write_measurements
from adaptigraph.discovery.probe import ProbeConfig, probe
from adaptigraph.dynamics.config import profile_budget, warm_epochs
from adaptigraph.dynamics.pipeline import fit
from adaptigraph.episodes import EpisodeReader
from adaptigraph.estimation.search import SearchConfig
from registry import DEFAULT_PATH, get_material
from registry.edit import promote_effect
from sim.dataset import generate_dataset

TILT = 0.35  # rad, a large amplitude (the declared range ends at 0.35)
SEED = 5


def measurement_error(model, path, known=None) -> float:
    with EpisodeReader(path) as reader:
        episodes = list(reader)
    comparison = compare_episodes(model, episodes, "rope", 1, SearchConfig(trials=8, startup=6, grid=12), known=known)
    return comparison.summary()["rollout_chamfer"]


@pytest.mark.slow  # three small trainings, a minute: bench/bench_discover_loop.py measures the gap at the quick profile
def test_adding_the_true_effect_closes_at_least_half_of_the_gap_to_the_oracle(tmp_path, monkeypatch):
    rope = get_material("rope")
    small = rope.profiles["small"]
    config, overrides = profile_budget(rope, "small")
    config = dataclasses.replace(config, seed=SEED, threads=2)
    measured, _ = write_measurements(rope, {"table_tilt": TILT}, 4, 3, 21, tmp_path / "tilted.h5", workers=2,
                                     progress=False)
    base_data = generate_dataset(rope, small, SEED, tmp_path / "base.h5", workers=2, progress=False)
    oracle_data = generate_dataset(rope, small, SEED, tmp_path / "oracle.h5", workers=2,
                                   effects={"table_tilt": TILT}, progress=False)
    base = fit([str(base_data)], "ours", config, overrides, progress=False).model.eval()
    warm = dataclasses.replace(config, epochs=warm_epochs(config.epochs))
    oracle = fit([str(oracle_data)], "ours", warm, overrides, progress=False, init=base).model.eval()
    with EpisodeReader(measured) as reader:
        found = probe(rope, list(reader), ProbeConfig(workers=2), candidates=["table_tilt"]).candidates[0]
    assert abs(found.value - TILT) <= 0.25 * TILT, found  # what the loop would hold, not the truth

    monkeypatch.setenv("ADAPTIGRAPH_REGISTRY", str(promote_effect(DEFAULT_PATH, tmp_path / "registry.yaml", "rope",
                                                                  "table_tilt")))
    tilted = get_material("rope")
    assert "table_tilt" in tilted.properties
    added_data = generate_dataset(tilted, small, SEED, tmp_path / "added.h5", workers=2, progress=False)
    added = fit([str(added_data)], "ours", warm, overrides, progress=False, init=base).model.eval()

    before = measurement_error(base, measured)
    after = measurement_error(added, measured, known={"table_tilt": found.value})
    best = measurement_error(oracle, measured)
    assert best < before, (before, best)  # the hidden tilt is a gap the oracle closes
    assert before - after >= 0.5 * (before - best), (before, after, best)
