"""The registry: validated at load, one-line errors, normalization, overrides checked against bounds."""

import numpy as np
import pytest
import yaml

from registry import (DEFAULT_PATH, RegistryError, get_material, get_profile, load_registry, material_digest,
                      resolve)
from sim import SCENES, build_scene


def write_registry(tmp_path, edit):
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    edit(data["materials"]["rope"])
    path = tmp_path / "materials.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_packaged_registry_declares_rope_with_paper_profile():
    rope = get_material("rope")
    assert rope.properties["stiffness"].sampling == "log_uniform"
    paper = get_profile(rope, "paper")
    assert (paper.episodes, paper.pushes) == (1000, 5)
    assert {"tiny", "quick", "paper"} <= set(rope.profiles)


def test_every_material_names_a_registered_simulator_with_all_its_parameters():
    for material in load_registry().materials.values():
        assert material.simulator in SCENES
        scene_parameters = build_scene(material).parameters
        assert set(material.properties) | set(material.effects) <= scene_parameters


def test_normalization_round_trips_and_is_log_scaled():
    q = get_material("rope").properties["stiffness"]
    lo, hi = q.range
    assert q.normalize(lo) == pytest.approx(0.0) and q.normalize(hi) == pytest.approx(1.0)
    assert q.normalize(np.sqrt(lo * hi)) == pytest.approx(0.5)  # geometric mean is the middle in log scale
    u = np.array([-0.2, 0.3, 1.2])
    assert np.allclose(q.normalize(q.denormalize(u)), u)


def test_sampling_follows_the_declared_law():
    q = get_material("rope").properties["stiffness"]
    rng = np.random.default_rng(0)
    u = np.array([q.normalize(q.sample(rng)) for _ in range(4000)])
    assert u.min() >= 0 and u.max() <= 1
    assert np.histogram(u, bins=4, range=(0, 1))[0].min() > 850  # uniform in log scale


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["properties"]["stiffness"].update(range=[1e-7, 1e-3]), "outside the declared bounds"),
    (lambda m: m["effects"]["mass"].update(default=5.0), "default 5.0 lies outside range"),
    (lambda m: m.update(colour="red"), "colour"),
    (lambda m: m["tool"].update(kind="spoon"), "tool.kind"),
    (lambda m: m["effects"].update(stiffness={"unit": "1", "default": 0, "range": [0, 1]}), "both as property"),
    (lambda m: m["particles"].update(recorded=500), "exceeds simulated"),
    (lambda m: m["effects"]["mass"].update(absorbed_by="length"), "absorbed_by 'length' is not a property"),
    (lambda m: m["effects"]["mass"].update(invisible=True), "invisible or absorbed by a property, not both"),
    (lambda m: m.update(point=["length", "stiffness"]), "point: 'length' is not a property"),
    (lambda m: m.update(point=["stiffness", "stiffness"]), "must be sampled uniform"),
    (lambda m: m.update(estimation={"cost": "chamfer", "stride": 0}), "estimation.stride"),
])
def test_invalid_registry_gives_one_line_naming_file_and_key(tmp_path, edit, message):
    path = write_registry(tmp_path, edit)
    with pytest.raises(RegistryError) as err:
        load_registry(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text and message in text


def test_the_estimation_declaration_gives_the_objectives_settings(tmp_path):
    assert get_material("rope").estimation.objective() == {"cost": "chamfer", "stride": 1}  # horizon: the objective's

    def declare(m):
        m["estimation"] = {"cost": "corner_mse", "horizon": 1, "stride": 3}
    rope = load_registry(write_registry(tmp_path, declare)).materials["rope"]
    assert rope.estimation.objective() == {"cost": "corner_mse", "stride": 3, "horizon": 1}


def test_adding_an_effect_as_property_is_a_registry_edit(tmp_path):
    def promote(m):
        effect = m["effects"].pop("table_friction")
        m["properties"]["table_friction"] = {"unit": effect["unit"], "bounds": effect["range"],
                                             "range": [0.2, 1.0]}
    rope = load_registry(write_registry(tmp_path, promote)).materials["rope"]
    assert set(rope.properties) == {"stiffness", "table_friction"}
    params = rope.physical_parameters({"stiffness": 1e-3, "table_friction": 0.7})
    assert params["table_friction"] == 0.7 and params["mass"] == 0.02


def test_unknown_material_profile_range_and_effect_are_one_line_errors():
    with pytest.raises(RegistryError, match="unknown material 'clay'.*declared: box, cloth, rope"):
        resolve("clay", "tiny")
    with pytest.raises(RegistryError, match="no profile 'huge'"):
        resolve("rope", "huge")
    with pytest.raises(RegistryError, match="outside the declared bounds"):
        resolve("rope", "tiny", ranges={"stiffness": (1e-3, 1.0)})
    with pytest.raises(RegistryError, match="no property or geometry 'colour'"):
        resolve("rope", "tiny", ranges={"colour": (0, 1)})
    with pytest.raises(RegistryError, match="table_friction=9.0 lies outside"):
        resolve("rope", "tiny", effects={"table_friction": 9.0})
    with pytest.raises(RegistryError, match="no effect 'wind'"):
        resolve("rope", "tiny", effects={"wind": 1.0})


def test_digest_changes_with_any_declared_value():
    rope = get_material("rope")
    narrowed, _ = resolve("rope", "tiny", ranges={"stiffness": (1e-4, 1e-3)})
    assert material_digest(rope) == material_digest(get_material("rope"))
    assert material_digest(narrowed) != material_digest(rope)


def test_pushed_at_cycles_the_pushes_through_the_speeds_and_rejects_a_non_positive_one():
    rope = get_material("rope")
    assert rope.pushed_at(rope.interaction.tool_speed) is rope
    assert rope.pushed_at([0.3]).interaction.tool_speed == 0.3
    two = rope.pushed_at(np.array([0.1, 0.5])).interaction
    assert two.tool_speed == (0.1, 0.5) and [two.push_speed(k) for k in range(3)] == [0.1, 0.5, 0.1]
    assert material_digest(rope.pushed_at([0.1, 0.5])) != material_digest(rope)
    for bad in ([0.1, -0.5], [], 0.0):
        with pytest.raises(RegistryError, match="tool_speed .*must be > 0 m/s"):
            rope.pushed_at(bad)
