"""The generate flow's caching: hits cost nothing, and every input that matters invalidates."""

import importlib
import sys
import time

import pytest

import tasks.caching
import tasks.data
from flows.generate import generate


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return str(tmp_path_factory.mktemp("datasets"))


@pytest.fixture(scope="module")
def first(out):
    return generate(material="rope", profile="tiny", seed=11, out=out, workers=1, progress=False)


def test_second_run_is_a_cache_hit_that_simulates_nothing(first, out, monkeypatch):
    assert first["cache_hit"] is False
    monkeypatch.setattr("sim.dataset.generate_dataset", lambda *a, **k: pytest.fail("simulated on a cache hit"))
    start = time.perf_counter()
    again = generate(material="rope", profile="tiny", seed=11, out=out, workers=1, progress=False)
    assert again["cache_hit"] is True and again["sha256"] == first["sha256"] and again["path"] == first["path"]
    assert time.perf_counter() - start < 3.0


def test_worker_count_is_not_part_of_the_key(first, out):
    again = generate(material="rope", profile="tiny", seed=11, out=out, workers=2, progress=False)
    assert again["cache_hit"] is True


def test_changed_seed_or_range_regenerates(first, out):
    seed = generate(material="rope", profile="tiny", seed=12, out=out, workers=1, progress=False)
    ranged = generate(material="rope", profile="tiny", seed=11, out=out, workers=1, progress=False,
                      ranges={"stiffness": (1e-4, 1e-3)})
    for ref in (seed, ranged):
        assert ref["cache_hit"] is False and ref["path"] != first["path"] and ref["sha256"] != first["sha256"]


def test_deleted_file_regenerates(first, out):
    ref = generate(material="rope", profile="tiny", seed=13, out=out, workers=1, progress=False)
    import os
    os.remove(ref["path"])
    again = generate(material="rope", profile="tiny", seed=13, out=out, workers=1, progress=False)
    assert again["cache_hit"] is False and again["sha256"] == ref["sha256"]


def test_changed_simulator_source_regenerates(first, out, monkeypatch):
    real = tasks.caching.code_digest
    changed = lambda *modules: real(*modules) + "-edited"  # noqa: E731 - what an edit of sim/ does to the digest
    monkeypatch.setattr(tasks.caching, "code_digest", changed)
    monkeypatch.setattr(tasks.data, "code_digest", changed)
    again = generate(material="rope", profile="tiny", seed=11, out=out, workers=1, progress=False)
    assert again["cache_hit"] is False and again["path"] != first["path"]
    assert again["sha256"] == first["sha256"]  # same simulator really, so same bytes


def test_code_digest_covers_every_source_file_of_a_package(tmp_path, monkeypatch):
    pkg = tmp_path / "fakesim"
    (pkg / "inner").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "inner" / "kernel.py").write_text("K = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    before = tasks.caching.code_digest("fakesim")
    (pkg / "inner" / "kernel.py").write_text("K = 2\n")
    tasks.caching.code_digest.cache_clear()
    assert tasks.caching.code_digest("fakesim") != before
    sys.modules.pop("fakesim", None)
    tasks.caching.code_digest.cache_clear()


def test_model_only_registry_sections_do_not_change_the_data_key():
    from registry import get_material

    rope = get_material("rope")
    regraphed = rope.model_validate({**rope.model_dump(), "graph": {**rope.graph.model_dump(), "object_radius": 0.09},
                                     "steps": {"tool_travel": 0.02}})
    resampled = rope.with_ranges({"stiffness": (1e-4, 1e-3)})
    assert tasks.data.dataset_name(regraphed, "tiny", 0, None) == tasks.data.dataset_name(rope, "tiny", 0, None)
    assert tasks.data.dataset_name(resampled, "tiny", 0, None) != tasks.data.dataset_name(rope, "tiny", 0, None)
