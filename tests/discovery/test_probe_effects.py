"""The physics probe on data with a hidden effect, for the rope's declared effects at a large amplitude.

The measurement protocol of bench/bench_discovery.py, smaller: 2 ropes x 4 pushes alternately at 0.1
and 0.5 m/s (fast pushes show friction in the slide after the stick stops, and drag grows with speed
while Coulomb friction does not), diagnosed against a null of 2 ropes without a hidden effect pushed
the same way. The hidden table tilt is named by tests/discovery/test_discovery_flows.py (slow pushes,
through the command line); the full protocol (both amplitudes, 5 seeds, controls) is the benchmark's.
"""

import pytest

from adaptigraph.discovery.measurements import write_measurements
from adaptigraph.discovery.probe import ProbeConfig, diagnose, probe
from adaptigraph.episodes import EpisodeReader
from registry import Profile, get_material
from sim.dataset import simulate_episodes

SPEEDS = (0.1, 0.5)
CONFIG = ProbeConfig(workers=2)
CANDIDATES = ["table_friction", "damping", "mass"]  # the tilt is named by test_discovery_flows.py, on all four


def two_speed_rope():
    return get_material("rope").pushed_at(SPEEDS)


@pytest.fixture(scope="module")
def null():
    rope = two_speed_rope()
    return probe(rope, list(simulate_episodes(rope, Profile(episodes=2, pushes=4), 1_000_003, 2)), CONFIG, CANDIDATES)


def diagnosed(null, tmp_path, effect, value, seed):
    rope = get_material("rope")
    path, _ = write_measurements(rope, {effect: value}, 2, 4, seed, tmp_path / "m.h5", workers=2,
                                 tool_speed=SPEEDS, progress=False)
    with EpisodeReader(path) as reader:
        return diagnose(two_speed_rope(), list(reader), null, CONFIG, CANDIDATES)


@pytest.mark.slow  # 1.5 minutes with its null; bench/bench_discovery.py measures friction at both amplitudes
def test_a_hidden_table_friction_ranks_first_is_named_and_its_value_is_found(null, tmp_path):
    result = diagnosed(null, tmp_path, "table_friction", 1.4, seed=7)
    best = result.probe.candidates[0]
    assert result.answer == "table_friction" and best.effect == "table_friction", result.ranking()
    assert best.clears_null and best.interval[0] > best.null_threshold
    assert abs(best.value - 1.4) <= 0.25 * 1.4, best.value


@pytest.mark.slow  # a minute; bench/bench_discovery.py measures damping at both amplitudes over 5 seeds
def test_a_hidden_damping_ranks_first_is_named_and_its_value_is_found(null, tmp_path):
    """18.1 /s is five coarse steps from the default (1 /s) where the base's φ puts the coarse best; it
    was found at 12.5 until the refits' φ came within 1/8 of a grid step (the benchmark's 5 seeds: 16.7-19.2)."""
    result = diagnosed(null, tmp_path, "damping", 18.1, seed=7)
    best = result.probe.candidates[0]
    assert result.answer == "damping" and best.effect == "damping", result.ranking()
    assert abs(best.value - 18.1) <= 0.25 * 18.1, best.value


@pytest.mark.slow  # half a minute; the rule is tested on a constructed probe in test_verdicts.py
def test_a_hidden_mass_is_answered_none_with_the_stiffness_pair_reported(null, tmp_path):
    """Only EI/m moves a rope: the fitted stiffness absorbs a hidden mass (declared in the registry)."""
    result = diagnosed(null, tmp_path, "mass", 0.092, seed=7)
    assert result.answer == "none", result.ranking()
    assert any({c["a"], c["b"]} == {"stiffness", "mass"} for c in result.confusions)


def test_the_searches_replay_the_fit_pushes_only_and_score_held_out_pushes_as_replaying_every_push_would_and_keep_the_speeds():
    """Held-out pushes are replayed only at the value and φ each candidate ends with, and the base's: the
    same probe as replaying every push at every trial (replays are deterministic), at fewer replays."""
    from adaptigraph.discovery.probe import _probe
    from adaptigraph.discovery.replay_errors import ReplayErrors
    from sim.replay import Replays

    rope = two_speed_rope()
    episodes = list(simulate_episodes(rope, Profile(episodes=1, pushes=2), 1_000_033, 1))
    config = ProbeConfig(property_grid=4, effect_grid=3, workers=1)

    class EveryPush(ReplayErrors):  # the searches as they were: every push at every trial
        def run(self, settings, pushes=None):
            return super().run(settings)

    results, jobs = [], []
    for kind in (ReplayErrors, EveryPush):
        with Replays(rope, 1) as replays:
            count, run = [0], replays.run

            def counted(batch, references=None, run=run, count=count):
                count[0] += len(batch)
                return run(batch, references)

            replays.run = counted
            results.append(_probe(rope, episodes, config, ["damping"], kind(replays, episodes, rope), None))
            jobs.append(count[0])
    fit_only, every = results
    assert fit_only.base_error == every.base_error and fit_only.properties == every.properties
    fields = [[(c.effect, c.value, c.gain, c.interval, c.curve) for c in r.candidates] for r in results]
    assert fields[0] == fields[1]
    assert jobs[0] < 0.6 * jobs[1], jobs  # one of the two pushes is held out
    # what tells drag from friction (the registry's separated_by_speeds) is read off the recorded frames
    assert fit_only.speeds == pytest.approx(SPEEDS, rel=0.02) and fit_only.speed_span() == pytest.approx(5.0, rel=0.03)


def test_an_effects_search_goes_as_far_beyond_its_range_as_the_effect_extension_and_the_properties_grid_keeps_its_own():
    """`ProbeConfig.effect_extension` widens the profiled effects' searched range alone: the φ grid (and so the
    base's fit of the properties) follows `extension`, and the range each candidate reports is the one searched."""
    from adaptigraph.discovery.fit import searched_range

    rope = two_speed_rope()
    episodes = list(simulate_episodes(rope, Profile(episodes=1, pushes=2), 1_000_033, 1))
    results = {e: probe(rope, episodes, ProbeConfig(property_grid=4, effect_grid=3, workers=1, effect_extension=e),
                        ["damping"]) for e in (0.2, 0.5)}
    damping = rope.effects["damping"]
    for e, result in results.items():
        (candidate,) = result.candidates
        assert candidate.range == pytest.approx(searched_range(damping, e)) and candidate.declared == tuple(damping.range)
    assert results[0.5].candidates[0].range[1] == pytest.approx(30.0)  # 20 + 0.5 x 20, within the bound 100
    assert results[0.2].properties == results[0.5].properties and results[0.2].base_error == results[0.5].base_error
