"""Sweeps from a spec: every stage once, a rerun that executes nothing, refreshes that rerun a stage and its
dependents only, lineage on the MLflow parent run, the champion alias, and `runs compare`."""

import json
from pathlib import Path

import pytest
import yaml
from mlflow.tracking import MlflowClient

from cli.main import main
from adaptigraph.experiment import load_spec, upstream_of
from adaptigraph.hashing import file_sha256
from flows.sweep import run_spec

SEED = 11  # no other test uses it: the first sweep really generates and trains
KEY = f"rope.s{SEED}"


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "sweep.yaml"
    path.write_text(yaml.safe_dump({
        "name": "sweep-test", "materials": ["rope"], "profile": "tiny", "seeds": [SEED],
        "training": {"variants": ["ours"], "seeds": 1},  # one seed; test_servers_e2e pools two
        "estimation": {"objects": 1, "pushes": 1, "trials": 4}}))
    return path


@pytest.fixture(scope="module")
def first(spec):
    return run_spec(load_spec(spec), ["generate", "train", "evaluate", "estimate"])


def stage_runs(experiment: str, stage: str) -> list:
    client = MlflowClient()
    exp = client.get_experiment_by_name(experiment)
    return client.search_runs([exp.experiment_id], f"tags.stage = '{stage}'")


def test_first_sweep_runs_every_stage_under_one_parent_run(first):
    assert first["experiment"] == "adaptigraph/sweep-test"
    assert set(first["executed"]) == {f"{KEY}.generate", f"{KEY}.train.ours", f"{KEY}.train.separate_gnn",
                                      f"{KEY}.evaluate", f"{KEY}.estimate"}
    parent = MlflowClient().get_run(first["run_id"])
    assert parent.info.status == "FINISHED" and parent.data.params["spec.profile"] == "tiny"
    result = first["results"][KEY]
    assert parent.data.tags[f"lineage.{KEY}.train.ours"] == result["train"]["ours"]["run_id"]
    assert parent.data.tags[f"lineage.{KEY}.generate"] == result["generate"]["path"]
    for stage in ("train", "evaluate", "estimate"):  # the stage runs are the parent's children
        children = [r for r in stage_runs(first["experiment"], stage)
                    if r.data.tags.get("mlflow.parentRunId") == first["run_id"]]
        assert children, stage
    assert set(result["evaluate"]["methods"]) == {"ours_true_phi", "ours_without_adaptation", "separate_gnn"}
    assert len(result["estimate"]["estimates"]) == 1


def test_the_champion_alias_points_at_an_evaluated_model(first):
    client = MlflowClient()
    champion = client.get_model_version_by_alias("adaptigraph-rope-ours", "champion")
    assert first["champions"]["rope"] == f"models:/adaptigraph-rope-ours/{champion.version}"
    assert "heldout.rollout_chamfer" in client.get_run(champion.run_id).data.metrics


def test_a_rerun_with_nothing_changed_executes_nothing_and_keeps_lineage(first, spec):
    trainings = len(stage_runs(first["experiment"], "train"))
    again = run_spec(load_spec(spec), ["generate", "train", "evaluate", "estimate"])
    assert again["executed"] == [] and len(again["cached"]) == 5
    assert len(stage_runs(first["experiment"], "train")) == trainings  # no training ran
    tags = MlflowClient().get_run(again["run_id"]).data.tags
    assert tags[f"cached.{KEY}.train.ours"] == "true"
    assert tags[f"lineage.{KEY}.train.ours"] == first["results"][KEY]["train"]["ours"]["run_id"]


def test_running_one_stage_with_refresh_reruns_only_that_stage(first, spec):
    result = run_spec(load_spec(spec), upstream_of("estimate"), ["estimate"])
    assert result["executed"] == [f"{KEY}.estimate"]
    assert set(result["cached"]) == {f"{KEY}.generate", f"{KEY}.train.ours"}


def test_refreshing_train_reruns_train_and_what_depends_on_it(first, spec):
    result = run_spec(load_spec(spec), ["generate", "train", "evaluate", "estimate"], ["train"])
    assert set(result["executed"]) == {f"{KEY}.train.ours", f"{KEY}.train.separate_gnn", f"{KEY}.evaluate",
                                       f"{KEY}.estimate"}
    assert result["cached"] == [f"{KEY}.generate"]
    # deterministic: the retrained model gives the same held-out figures
    assert result["results"][KEY]["evaluate"]["methods"] == first["results"][KEY]["evaluate"]["methods"]


@pytest.mark.parametrize("damage", ["delete", "corrupt"])
def test_a_deleted_or_corrupt_data_set_is_regenerated_with_the_same_bytes(first, spec, damage):
    path = Path(first["results"][KEY]["generate"]["path"])
    sha = file_sha256(path)
    if damage == "delete":
        path.unlink()
    else:
        with open(path, "r+b") as fh:
            fh.seek(2048)
            fh.write(b"\0" * 64)
    result = run_spec(load_spec(spec), ["generate"])
    assert result["executed"] == [f"{KEY}.generate"] and file_sha256(path) == sha


def test_refresh_of_a_stage_not_run_is_rejected(spec):
    from adaptigraph.experiment import SpecError

    with pytest.raises(SpecError, match="refresh: stage 'evaluate' is not run here"):
        run_spec(load_spec(spec), ["generate"], ["evaluate"])


def test_cli_sweep_and_runs_compare(first, spec, capfd):
    capfd.readouterr()
    assert main(["sweep", "--spec", str(spec), "--json"]) == 0
    out = json.loads(capfd.readouterr().out)
    assert out["executed"] == [] and out["experiment"] == "adaptigraph/sweep-test"
    trained = first["results"][KEY]["train"]
    assert main(["runs", "compare", trained["ours"]["run_id"], trained["separate_gnn"]["run_id"], "--json"]) == 0
    diff = json.loads(capfd.readouterr().out)
    assert diff["params"]["variant"] == ["ours", "separate_gnn"]
    assert "train_loss" in diff["metrics"] and Path(diff["plot"]).is_file()
    assert main(["runs", "compare", trained["ours"]["run_id"], "0" * 32]) == 2
    assert "run '" + "0" * 32 + "': not found" in capfd.readouterr().err


def test_cli_rejects_a_bad_spec_before_anything_runs(tmp_path, capfd):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nmaterials: [rope]\nprofile: tiny\ntraining: {epoch: 2}\n")
    capfd.readouterr()
    assert main(["sweep", "--spec", str(bad)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err == [f"adaptigraph sweep: error: spec {bad}: training.epoch: unknown key"]


def test_a_server_that_is_down_is_named_in_one_line(tmp_path):
    import os
    import socket
    import subprocess
    import sys

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # closed again: nothing listens there
    spec = tmp_path / "s.yaml"
    spec.write_text("name: down\nmaterials: [rope]\nprofile: tiny\n")
    for variable, value, what in (("PREFECT_API_URL", f"http://127.0.0.1:{port}/api", "Prefect API"),
                                  ("MLFLOW_TRACKING_URI", f"http://127.0.0.1:{port}", "MLflow tracking server")):
        env = {**os.environ, variable: value, "ADAPTIGRAPH_HOME": str(tmp_path / "home")}
        proc = subprocess.run([sys.executable, "-m", "cli", "sweep", "--spec", str(spec)], env=env,
                              capture_output=True, text=True, timeout=120)
        lines = [line for line in proc.stderr.splitlines() if "error" in line]
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        assert f"{what} at {value} could not be reached" in lines[0]


def test_the_discover_stage_compares_each_measurement_file_under_the_sweep(first, spec, tmp_path):
    from adaptigraph.discovery.measurements import write_measurements
    from registry import get_material

    measured, _ = write_measurements(get_material("rope"), {}, episodes=2, pushes=2, seed=5,
                                     out=tmp_path / "control.h5", workers=1, progress=False)
    data = yaml.safe_load(Path(spec).read_text())
    data.update({"stages": ["generate", "train", "discover"],
                 "discovery": {"measurements": [{"path": str(measured)}], "mode": "compare", "pushes": 1,
                               "trials": 4}})
    path = tmp_path / "discover.yaml"
    path.write_text(yaml.safe_dump(data))
    result = run_spec(load_spec(path), ["generate", "train", "discover"])
    compared = result["results"][KEY]["discover"]["control.h5"]
    assert f"{KEY}.discover.control.h5" in result["executed"]
    run = MlflowClient().get_run(compared["run_id"])
    assert run.data.tags["mlflow.parentRunId"] == result["run_id"] and run.data.tags["stage"] == "compare"
    assert compared["summary"]["rollout_chamfer"] > 0


def test_the_plan_stage_plans_with_the_swept_model_under_the_sweep_and_reruns_from_the_cache(first, spec, tmp_path):
    data = yaml.safe_load(Path(spec).read_text())
    data.update({"stages": ["generate", "train", "plan"],
                 "planning": {"episodes": 1, "steps": 1, "samples": 8, "interactions": 1}})
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(data))
    result = run_spec(load_spec(path), ["generate", "train", "plan"])
    planned = result["results"][KEY]["plan"]
    assert planned["task"] == "straighten" and set(planned["methods"]) == {"adapted", "without_adaptation", "true_phi"}
    assert f"{KEY}.plan" in result["executed"] and f"{KEY}.train.ours" not in result["executed"]  # the model: cached
    run = MlflowClient().get_run(planned["run_id"])
    assert run.data.tags["mlflow.parentRunId"] == result["run_id"] and run.data.tags["stage"] == "plan"
    again = run_spec(load_spec(path), ["generate", "train", "plan"])
    assert again["executed"] == [] and again["results"][KEY]["plan"]["methods"] == planned["methods"]
