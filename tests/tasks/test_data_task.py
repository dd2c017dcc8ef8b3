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
    real = tasks.caching.simulation_digest
    changed = lambda *a, **k: real(*a, **k) + "-edited"  # noqa: E731 - what an edit of sim/rope.py does to it
    monkeypatch.setattr(tasks.caching, "simulation_digest", changed)
    monkeypatch.setattr(tasks.data, "simulation_digest", changed)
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


@pytest.fixture
def sim_copy(tmp_path, monkeypatch):
    """A copy of the sim package that the data keys read their sources from."""
    import functools
    import shutil

    import sim

    copy = tmp_path / "sim"
    shutil.copytree(sim.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(sim, "sources_for", functools.partial(sim.sources_for, package=copy))
    tasks.caching._simulation_digest.cache_clear()
    yield copy
    tasks.caching._simulation_digest.cache_clear()


def test_a_scene_added_for_another_material_leaves_every_rope_data_key(sim_copy):
    """A new material is a registry entry, a scene module and a table entry in sim/__init__.py: none of
    it is rope code, so every cached rope data set stays a hit (and the models keyed on their contents)."""
    from registry import get_material

    rope, pymunk = get_material("rope"), get_material("rope").recorded_by("pymunk_rope")

    def keys():
        tasks.caching._simulation_digest.cache_clear()
        return (tasks.data.dataset_name(rope, "tiny", 0, None), tasks.data.dataset_name(pymunk, "tiny", 0, None),
                tasks.caching.simulation_digest(rope, ("sim.replay", "sim.dataset")))

    before = keys()
    (sim_copy / "box_scene.py").write_text("from sim.pymunk_rope import MM\n\nclass BoxScene:\n    pass\n")
    init = sim_copy / "__init__.py"
    init.write_text(init.read_text().replace('SCENES = {', 'SCENES = {"pymunk_box": "sim.box_scene:BoxScene", '))
    assert "pymunk_box" in init.read_text() and keys() == before
    (sim_copy / "pymunk_rope.py").write_text((sim_copy / "pymunk_rope.py").read_text() + "\n# edited\n")
    after = keys()
    assert after[0] == before[0] and after[2] == before[2] and after[1] != before[1]  # only pymunk's own
    (sim_copy / "rope.py").write_text((sim_copy / "rope.py").read_text() + "\n# edited\n")  # imported by rope_scene
    assert keys()[0] != before[0] and keys()[2] != before[2]
    assert "maxsize=4" in init.read_text()
    init.write_text(init.read_text().replace("maxsize=4", "maxsize=5"))  # the shared code counts
    assert keys()[1] != after[1]


def test_an_unregistered_simulator_has_no_sources():
    from registry import RegistryError
    from sim import sources_for

    with pytest.raises(RegistryError, match=r"unknown simulator 'mujoco_rope' \(registered: pymunk_box, pymunk_rope"):
        sources_for("mujoco_rope", "push_through")
