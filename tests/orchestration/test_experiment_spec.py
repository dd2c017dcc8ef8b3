"""The experiment spec: the shipped examples validate; bad specs are rejected in one line naming the key."""

from pathlib import Path

import pytest
import yaml

from adaptigraph.experiment import (
    SpecError,
    downstream_of,
    load_spec,
    parse_spec,
    upstream_of,
)

EXAMPLES = sorted((Path(__file__).parents[2] / "experiments").glob("*.yaml"))
BASE = {"name": "t", "materials": ["rope"], "profile": "tiny"}


def test_the_shipped_examples_validate():
    names = {p.stem for p in EXAMPLES}
    assert {"quick", "quick-two", "paper", "tiny"} <= names
    for path in EXAMPLES:
        spec = load_spec(path)
        assert spec.materials == (["rope", "box"] if path.stem == "quick-two" else ["rope"])
        assert spec.stages[0] == "generate"


@pytest.mark.parametrize("change, where, words", [
    ({"materials": ["rope", "ropes"]}, "materials", "unknown material 'ropes' (declared: box, cloth, rope)"),
    ({"profile": "huge"}, "profile", "has no profile 'huge'"),
    ({"training": {"epoch": 3}}, "training.epoch", "unknown key"),
    ({"planning": {"episode": 3}}, "planning.episode", "unknown key"),
    ({"planning": {"tasks": {"rope": "fold"}}}, "planning.tasks.rope", "declares no task 'fold' (its tasks: straighten)"),
    ({"planning": {"tasks": {"box": "push_to_pose"}}}, "planning.tasks.box", "not one of the spec's materials"),
    ({"training": {"epochs": 0}}, "training.epochs", "greater than or equal to 1"),
    ({"estimation": {"trials": 1}}, "estimation.trials", "greater than or equal to 2"),
    ({"training": {"variants": ["separate_gnn"]}}, "training.variants", "must include 'ours'"),
    ({"training": {"variants": ["ours", "gnn"]}}, "training.variants.1", "'gnn' is not allowed"),
    ({"stages": ["generate", "planning"]}, "stages.1", "'planning' is not allowed"),
    ({"stages": ["generate", "evaluate"]}, "stages", "'evaluate' needs train"),
    ({"stages": ["generate", "train", "discover"]}, "stages", "needs discovery.measurements"),
    ({"seeds": [0, 0]}, "seeds", "distinct"),
    ({"cluster": {"scheduler": "localhost"}}, "cluster.scheduler", "not a scheduler address"),
    ({"name": "a b"}, "name", "pattern"),
])
def test_a_bad_spec_names_the_key_and_the_rule(tmp_path, change, where, words):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({**BASE, **change}))
    with pytest.raises(SpecError) as err:
        load_spec(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"spec {path}: {where}:"), message
    assert words in message, message


def test_unreadable_or_non_mapping_files_are_one_line_errors(tmp_path):
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- rope\n")
    with pytest.raises(SpecError, match="expected a mapping"):
        load_spec(tmp_path / "list.yaml")
    (tmp_path / "bad.yaml").write_text("name: [unclosed\n")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(tmp_path / "bad.yaml")


def test_measurement_paths_resolve_against_the_spec_folder_and_must_exist(tmp_path):
    (tmp_path / "m.h5").write_bytes(b"")
    data = {**BASE, "stages": ["generate", "train", "discover"], "discovery": {"measurements": [{"path": "m.h5"}]}}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    assert load_spec(tmp_path / "s.yaml").discovery.measurements[0].path == str(tmp_path / "m.h5")
    data["discovery"]["measurements"].append({"path": "gone.h5"})
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError, match=r"discovery\.measurements\.1\.path: no such file"):
        load_spec(tmp_path / "s.yaml")
    (tmp_path / "c.h5").write_bytes(b"")
    data["discovery"]["measurements"] = [{"path": "m.h5", "control": "c.h5"}]
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    assert load_spec(tmp_path / "s.yaml").discovery.measurements[0].control == str(tmp_path / "c.h5")
    data["discovery"]["measurements"] = [{"path": "m.h5", "control": "nope.h5"}]
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError, match=r"discovery\.measurements\.0\.control: no such file"):
        load_spec(tmp_path / "s.yaml")


def test_stage_graph_upstream_and_what_a_refresh_reruns():
    assert upstream_of("estimate") == ["generate", "train", "estimate"]
    assert upstream_of("generate") == ["generate"]
    assert downstream_of(["train"]) == {"train", "evaluate", "estimate", "discover", "plan"}
    assert upstream_of("plan") == ["generate", "train", "plan"]
    assert downstream_of(["estimate"]) == {"estimate"}
    assert downstream_of(["generate"]) == {"generate", "train", "evaluate", "estimate", "discover", "plan"}


def test_defaults_fill_a_minimal_spec():
    spec = parse_spec(dict(BASE))
    assert spec.seeds == [0] and spec.training.variants == ["ours", "separate_gnn"]
    assert spec.stages == ["generate", "train", "evaluate", "estimate"] and spec.estimation.trials == 50


def test_training_settings_take_the_profile_budget_with_the_spec_values_in_place():
    from adaptigraph.experiment import training_settings_of
    from registry import get_material

    config, overrides = training_settings_of(parse_spec(dict(BASE)), "rope", seed=7)
    profile = get_material("rope").profiles["tiny"]
    sizes = profile.model
    assert config["epochs"] == profile.training["epochs"] == 1 and config["seed"] == 7 and overrides == dict(sizes)
    spec = parse_spec({**BASE, "training": {"epochs": 3, "batch_size": 5, "learning_rate": 0.01,
                                            "model": {"hidden": 24}}})
    config, overrides = training_settings_of(spec, "rope", seed=0)
    assert (config["epochs"], config["batch_size"], config["learning_rate"]) == (3, 5, 0.01)
    assert overrides == {**dict(sizes), "hidden": 24}


def test_measurements_of_a_material_are_the_files_that_declare_it(tmp_path):
    import numpy as np

    from adaptigraph.episodes import Episode, EpisodeWriter, Push
    from adaptigraph.experiment import measurements_of

    line = np.stack([np.linspace(0.0, 0.3, 20), np.zeros(20), np.full(20, 0.005)], axis=1)
    push = Push(object=np.stack([line, line]).astype(np.float32), tool=np.zeros((2, 1, 3), np.float32),
                time=np.array([0.0, 0.1], np.float32), action=np.zeros(4, np.float32), correspondence=True)
    paths = {}
    for material in ("rope", "cloth"):
        paths[material] = str(tmp_path / f"{material}.h5")
        with EpisodeWriter(paths[material], material, "measured/x") as writer:
            writer.write(Episode(name="000000", tool="stick", tool_radius=0.01, pushes=(push,)))
    spec = parse_spec({**BASE, "stages": ["generate", "train", "discover"],
                       "discovery": {"measurements": [{"path": paths["cloth"]}, {"path": paths["rope"]}]}})
    assert [m.path for m in measurements_of(spec, "rope")] == [paths["rope"]]
    assert [m.path for m in measurements_of(spec, "cloth")] == [paths["cloth"]]
