"""compare and diagnose end to end on the tiny profile: CLI, Prefect tasks, MLflow runs, reports, caching."""

import json
from pathlib import Path

import mlflow
import pytest

from cli.main import main
from flows.models import train
from tasks.tracking import experiment_id


def model_extra(ref):
    from adaptigraph.dynamics.io import load_model
    from tasks.tracking import resolve_model

    return load_model(resolve_model(ref["model_uri"]))[1]


def run_json(capfd, argv):
    code = main([*argv, "--json"])
    out = capfd.readouterr().out.strip().splitlines()
    return code, json.loads(out[-1]) if out else None


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    model = train(material="rope", profile="tiny", seed=5, progress=False)
    folder = tmp_path_factory.mktemp("discovery")
    files = {}
    for name, effect, episodes in (("tilted", "table_tilt=0.3", "2"), ("control", "none", "1")):
        files[name] = folder / f"{name}.h5"
        assert main(["measure", "--material", "rope", "--effect", effect, "--episodes", episodes, "--pushes", "3",
                     "--seed", "21", "--workers", "1", "--out", str(files[name]), "--no-progress",
                     ]) == 0
    return model, files


def test_compare_reports_errors_against_the_null_and_logs_a_run(setup, capfd):
    model, files = setup
    code, out = run_json(capfd, ["compare", "--model", model["model_uri"], "--measurements", str(files["tilted"]),
                                  "--pushes", "1", "--trials", "4"])
    assert code == 0, out
    assert out["summary"]["pushes"] == 4 and out["summary"]["objects"] == 2  # 2 pushes predicted per object
    assert out["summary"]["rollout_chamfer"] > 0 and out["null_summary"]["rollout_chamfer"] > 0
    assert set(out["estimates"]) == {"000000", "000001"}
    html = Path(out["report"]).read_text()
    assert html.startswith("<!doctype html>") and html.count("data:image/png;base64") == 4
    assert "residual atlas" in html
    run = mlflow.get_run(out["run_id"])
    assert run.data.tags["stage"] == "compare" and "measured.rollout_chamfer" in run.data.metrics
    artifacts = {a.path for a in mlflow.MlflowClient().list_artifacts(out["run_id"])}
    assert Path(out["report"]).name in artifacts and "comparison.json" in artifacts
    code, again = run_json(capfd, ["compare", "--model", model["model_uri"], "--measurements", str(files["tilted"]),
                                    "--pushes", "1", "--trials", "4"])
    assert again["run_id"] == out["run_id"]  # cached


def test_compare_without_correspondence_uses_set_distances_and_says_so(setup, tmp_path, capfd):
    import numpy as np

    from adaptigraph.episodes import EpisodeReader, EpisodeWriter, Push

    model, files = setup
    shuffled = tmp_path / "cloud.h5"
    rng = np.random.default_rng(0)
    with EpisodeReader(files["tilted"]) as reader, EpisodeWriter(shuffled, "rope", "measured/camera") as writer:
        for episode in reader:
            pushes = tuple(Push(object=np.stack([f[rng.permutation(len(f))] for f in p.object]), tool=p.tool,
                                time=p.time, action=p.action, correspondence=False) for p in episode.pushes)
            writer.write(type(episode)(name=episode.name, tool=episode.tool, tool_radius=episode.tool_radius,
                                       pushes=pushes))
    code, out = run_json(capfd, ["compare", "--model", model["model_uri"], "--measurements", str(shuffled),
                                  "--pushes", "1", "--trials", "4"])
    assert code == 0 and out["correspondence"] is False
    assert np.isnan(out["summary"]["rollout_mse"]) if out["summary"]["rollout_mse"] is not None else True
    assert "no particle correspondence" in Path(out["report"]).read_text()


def test_compare_rejects_a_file_of_another_material(setup, tmp_path, capfd):
    from adaptigraph.episodes import EpisodeReader, EpisodeWriter

    model, files = setup
    other = tmp_path / "clay.h5"
    with EpisodeReader(files["control"]) as reader, EpisodeWriter(other, "clay", "measured/x") as writer:
        writer.write(next(iter(reader)))
    code = main(["compare", "--model", model["model_uri"], "--measurements", str(other)])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and "clay" in err[-1] and "rope" in err[-1]


def test_diagnose_names_the_hidden_tilt_against_the_simulated_null_and_against_a_control_recording(setup, capfd):
    model, files = setup
    code, tilted = run_json(capfd, ["diagnose", "--model", model["model_uri"], "--measurements", str(files["tilted"]),
                                     "--pushes", "1", "--trials", "4", "--workers", "2",
                                     "--null-objects", "2"])
    assert code == 0, tilted
    assert tilted["answer"] == "table_tilt", tilted["ranking"]
    assert tilted["verdict"] == "missing effect: table_tilt" and "simulated" in tilted["null"]
    assert tilted["ranking"][0]["effect"] == "table_tilt"
    # one fit push per rope: the protocol's ±25% is measured by bench/bench_discovery.py on more data
    assert 0.3 * 0.7 <= tilted["ranking"][0]["value"] <= 0.3 * 1.3
    assert {r["effect"] for r in tilted["ranking"]} == {"table_friction", "mass", "damping", "table_tilt"}
    # one tilt under both ropes: the value each rope's partner fits carries over to it
    top = tilted["ranking"][0]
    assert top["consistent"] and top["loo_interval"][0] > 0 and len(top["loo_values"]) == 2
    assert all(abs(v - top["value"]) <= 0.3 * 0.3 for v in top["loo_values"]), top["loo_values"]
    # the value's bracket: the nearest values the search tried either side, inside the range searched
    for row in tilted["ranking"]:
        low, high = row["bracket"]
        assert row["range"][0] <= low < row["value"] < high <= row["range"][1] or row["at_range_end"], row
    assert top["bracket"][1] - top["bracket"][0] < 0.2, top["bracket"]  # the profile search closed in on it
    left = tilted["unexplained"]
    assert 0 < left["mm"] < left["base_mm"] and left["share"] == pytest.approx(left["mm"] / left["base_mm"])
    # the registry declares rope mass absorbed by stiffness (only EI/m moves a rope): always reported
    assert any({c["a"], c["b"]} == {"stiffness", "mass"} for c in tilted["confusions"])
    html = Path(tilted["report"]).read_text()
    assert "missing effect: table_tilt" in html and "Left unexplained" in html and "N*m^2" in html
    assert "null&#x27;s gain at the value" in html and "leaving each object out" in html  # (headers are escaped)
    assert f"(between {top['bracket'][0]:.3g} and {top['bracket'][1]:.3g})" in html
    # the null from a control recording of the same rig instead of simulated objects
    code, controlled = run_json(capfd, ["diagnose", "--model", model["model_uri"], "--measurements",
                                         str(files["tilted"]), "--pushes", "1", "--trials", "4", "--workers", "2",
                                         "--control", str(files["control"])])
    assert code == 0 and controlled["answer"] == "table_tilt", controlled["ranking"]
    assert "control.h5" in controlled["null"] and controlled["unexplained"]["null_mm"] > 0
    for result in (tilted, controlled):  # the null's own pushes, replayed tilted as much, do clearly worse
        top = result["ranking"][0]
        assert not top["shared"] and top["null_at_value"] <= top["null_at_value_interval"][1] < 0, top
    runs = mlflow.search_runs(experiment_ids=[experiment_id()], output_format="list",
                              filter_string="tags.stage = 'diagnose'")
    assert {r.data.tags["verdict"] for r in runs} == {"missing effect: table_tilt"}


def test_diagnose_rejects_a_control_of_another_material_in_one_line(setup, tmp_path, capfd):
    from adaptigraph.episodes import EpisodeReader, EpisodeWriter

    model, files = setup
    other = tmp_path / "clay.h5"
    with EpisodeReader(files["control"]) as reader, EpisodeWriter(other, "clay", "measured/x") as writer:
        writer.write(next(iter(reader)))
    code = main(["diagnose", "--model", model["model_uri"], "--measurements", str(files["tilted"]),
                 "--control", str(other)])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and "--control" in err[-1] and "clay" in err[-1]


def test_discover_adds_the_effect_retrains_and_compares_again_only_rerunning_what_changed(setup, tmp_path,
                                                                                          monkeypatch, capfd):
    import shutil

    from adaptigraph.dynamics.io import load_model
    from registry import DEFAULT_PATH, load_registry
    from tasks.tracking import resolve_model

    model, files = setup
    registry = tmp_path / "registry.yaml"
    shutil.copyfile(DEFAULT_PATH, registry)
    monkeypatch.setenv("ADAPTIGRAPH_REGISTRY", str(registry))  # the edit lands here, not in the shared test home
    argv = ["discover", "--model", model["model_uri"], "--measurements", str(files["tilted"]), "--pushes", "1",
            "--trials", "4", "--workers", "2", "--null-objects", "2", "--profile", "tiny"]
    code, out = run_json(capfd, argv)
    assert code == 0, out
    assert out["answer"] == "table_tilt"
    assert list(load_registry(registry).materials["rope"].properties) == ["stiffness", "table_tilt"]
    retrained, extra = load_model(resolve_model(out["after"]["model_uri"]))
    assert retrained.config.materials[0].properties == ("stiffness", "table_tilt")
    # warm-started from the model before, on its network, for a share of the profile's epochs
    assert extra["init"]["model_uri"] == model["model_uri"] and extra["overrides"] == model_extra(model)["overrides"]
    assert extra["train_config"]["epochs"] == 1
    assert out["after"]["pushes"] == out["before"]["pushes"] == 4
    client = mlflow.MlflowClient()
    parent = client.get_run(out["run_id"])
    assert parent.info.status == "FINISHED" and parent.data.params["added_effect"] == "table_tilt"
    lineage = {k: v for k, v in parent.data.tags.items() if k.startswith("lineage.")}
    assert set(lineage) == {"lineage.compare_before", "lineage.diagnose", "lineage.train_after",
                            "lineage.compare_after"}
    diagnosed = mlflow.search_runs(experiment_ids=[experiment_id()], output_format="list",
                                   filter_string="tags.stage = 'diagnose' and params.answer = 'table_tilt'")
    assert lineage["lineage.diagnose"] in {r.info.run_id for r in diagnosed}  # the earlier diagnosis, cached
    assert client.get_run(lineage["lineage.compare_after"]).data.tags["mlflow.parentRunId"] == out["run_id"]
    assert {"before.rollout_chamfer", "after.rollout_chamfer", "error_fall"} <= set(parent.data.metrics)
    # after adding, the tilt (a property of the table, shared by every object) is held at the diagnosed value
    value = next(r["value"] for r in out["ranking"] if r["effect"] == "table_tilt")
    assert out["known"] == {"table_tilt": value}
    after_run = client.get_run(lineage["lineage.compare_after"])
    assert float(after_run.data.params["known.table_tilt"]) == pytest.approx(value)
    assert all(e["phi"]["table_tilt"] == pytest.approx(value) for e in out["after"]["estimates"].values())
    # tilt is a property now, no longer a candidate of the next diagnosis
    assert "table_tilt" not in load_registry(registry).materials["rope"].effects


def test_compare_rejects_measurements_made_with_another_tool(setup, tmp_path, capfd):
    import dataclasses

    from adaptigraph.episodes import EpisodeReader, EpisodeWriter

    model, files = setup
    board = tmp_path / "board.h5"
    with EpisodeReader(files["tilted"]) as reader, EpisodeWriter(board, "rope", "measured/x") as writer:
        for episode in reader:
            writer.write(dataclasses.replace(episode, tool="board"))
    code = main(["compare", "--model", model["model_uri"], "--measurements", str(board), "--pushes", "1",
                 "--trials", "4"])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and "'board'" in err[-1] and "'stick'" in err[-1]


def test_a_warm_start_trains_a_share_of_the_profiles_epochs_unless_told():
    from adaptigraph.dynamics.config import WARM_START_EPOCHS, training_settings
    from registry import get_material

    rope = get_material("rope")
    full = rope.profiles["quick"].training["epochs"]
    assert training_settings(rope, "quick", None, 0)[0]["epochs"] == full
    assert training_settings(rope, "quick", None, 0, warm=True)[0]["epochs"] == int(-(-WARM_START_EPOCHS * full // 1)) < full
    assert training_settings(rope, "quick", 3, 0, warm=True)[0]["epochs"] == 3
