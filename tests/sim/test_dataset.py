"""Data sets: valid files, byte-identical for a seed whatever the worker count, nothing left on interrupt."""

import pytest

import sim.dataset
from adaptigraph.episodes import EpisodeReader, validate_file
from adaptigraph.hashing import file_sha256
from registry import get_material, get_profile

ROPE = get_material("rope")
TINY = get_profile(ROPE, "tiny")


@pytest.fixture(scope="module")
def serial_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "serial.h5"
    return sim.dataset.generate_dataset(ROPE, TINY, seed=7, path=path, workers=1, progress=False)


def test_generated_file_validates_and_carries_truth(serial_file):
    summary = validate_file(serial_file)
    assert summary["material"] == "rope" and summary["episodes"] == TINY.episodes
    assert summary["pushes"] == TINY.episodes * TINY.pushes
    with EpisodeReader(serial_file) as reader:
        assert reader.source == "sim/taichi_rope"
        stiffness = [ep.properties["stiffness"] for ep in reader]
    assert len(set(stiffness)) == TINY.episodes


def test_same_seed_same_bytes_with_two_workers(serial_file, tmp_path):
    parallel = sim.dataset.generate_dataset(ROPE, TINY, seed=7, path=tmp_path / "p.h5", workers=2, progress=False)
    assert file_sha256(parallel) == file_sha256(serial_file)


def test_other_seed_other_bytes(serial_file, tmp_path):
    other = sim.dataset.generate_dataset(ROPE, TINY, seed=8, path=tmp_path / "o.h5", workers=1, progress=False)
    assert file_sha256(other) != file_sha256(serial_file)


def test_interrupt_leaves_nothing_behind(tmp_path, monkeypatch):
    real = sim.dataset.simulate_episode
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sim.dataset, "simulate_episode", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sim.dataset.generate_dataset(ROPE, TINY, seed=1, path=tmp_path / "x.h5", workers=1, progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowing is the point
def test_a_stop_whose_exception_a_destructor_swallowed_still_stops_after_the_episode(tmp_path):
    """A signal landing in a destructor (h5py frees its objects in Cython) loses its KeyboardInterrupt; the
    request it recorded stops the loop after the episode being written, and nothing is left."""
    from adaptigraph import interruption

    class Swallowing:
        def __del__(self):
            interruption.request()
            raise KeyboardInterrupt  # what a signal handler raising here amounts to: printed and dropped

    seen = []

    def on_episode(done, total):
        seen.append(done)
        Swallowing()  # freed at once; its exception is "ignored"

    try:
        with pytest.raises(KeyboardInterrupt, match="stop requested"):
            sim.dataset.generate_dataset(ROPE, TINY, seed=1, path=tmp_path / "x.h5", workers=1, progress=False,
                                         on_episode=on_episode)
    finally:
        interruption.clear()
    assert seen == [1], "the loop ran on past the stop"
    assert list(tmp_path.iterdir()) == []


def test_effect_overrides_are_recorded(tmp_path):
    one = get_profile(ROPE, "tiny").model_copy(update={"episodes": 1, "pushes": 1})
    path = sim.dataset.generate_dataset(ROPE, one, seed=3, path=tmp_path / "e.h5", workers=1,
                                        effects={"table_friction": 0.2}, progress=False)
    with EpisodeReader(path) as reader:
        episode = next(iter(reader))
    assert episode.effects["table_friction"] == 0.2 and episode.effects["mass"] == ROPE.effects["mass"].default
