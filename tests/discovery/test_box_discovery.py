"""Discovery on the box: a hidden table tilt is named with its value, by the same probe as the rope's,
against a simulated null (the box's mass, declared invisible, is never tried:
tests/discovery/test_geometry_atlas_registry.py). The protocol (controls,
stick friction, both amplitudes, fresh seeds) is bench/bench_discovery.py --material box's."""

import pytest

from adaptigraph.discovery.measurements import write_measurements
from adaptigraph.discovery.probe import ProbeConfig, diagnose, probe
from adaptigraph.episodes import EpisodeReader
from registry import Profile, get_material
from sim.dataset import simulate_episodes

SPEEDS = (0.1, 0.5)  # the rope protocol's: fast pushes show the slide after the stick stops
CONFIG = ProbeConfig(workers=2)
CANDIDATES = ["table_tilt"]  # the one hidden: the ranking among all four is the benchmark's (table friction also
# cleared its null there; stick friction and damping were fitted at their defaults)


def test_a_hidden_table_tilt_under_a_box_is_named_and_its_value_is_found(tmp_path):
    box = get_material("box").pushed_at(SPEEDS)
    null = probe(box, list(simulate_episodes(box, Profile(episodes=1, pushes=4), 1_000_003, 1)), CONFIG, CANDIDATES)
    path, _ = write_measurements(get_material("box"), {"table_tilt": -0.2}, 2, 4, 7, tmp_path / "m.h5", workers=2,
                                 tool_speed=SPEEDS, progress=False)
    with EpisodeReader(path) as reader:
        result = diagnose(box, list(reader), null, CONFIG, CANDIDATES)
    assert result.answer == "table_tilt", result.ranking()
    tilt = next(c for c in result.probe.candidates if c.effect == "table_tilt")
    assert tilt.clears_null and abs(tilt.value + 0.2) <= 0.25 * 0.2, tilt.value
