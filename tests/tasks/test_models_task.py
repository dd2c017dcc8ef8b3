"""Training and evaluation flows: MLflow runs, registered versions that rebuild, caching."""

import math

import mlflow
import pytest
import torch
from mlflow.tracking import MlflowClient

from adaptigraph.dynamics.io import load_model
from flows.models import evaluate, train
from tasks.tracking import ModelReferenceError, resolve_model


@pytest.fixture(scope="module")
def trained():
    return train(material="rope", profile="tiny", seed=5, progress=False)


def test_training_is_a_registered_mlflow_run(trained):
    assert trained["model_uri"].startswith("models:/adaptigraph-rope-ours/")
    client = MlflowClient()
    run = client.get_run(trained["run_id"])
    assert run.data.params["variant"] == "ours" and run.data.params["dataset.0.sha256"] == trained["dataset"]["sha256"]
    assert len(client.get_metric_history(trained["run_id"], "train_loss")) == 1  # tiny profile: one epoch
    version = client.get_model_version("adaptigraph-rope-ours", trained["model_uri"].rsplit("/", 1)[1])
    assert version.tags["material"] == "rope" and version.tags["profile"] == "tiny"


def test_registered_model_rebuilds_by_version_and_alias(trained):
    by_version, _ = load_model(resolve_model(trained["model_uri"]))
    by_alias, extra = load_model(resolve_model("models:/adaptigraph-rope-ours@newest"))
    local, _ = load_model(trained["path"])
    for a, b in zip(by_version.state_dict().values(), local.state_dict().values()):
        assert torch.equal(a, b)
    newest = MlflowClient().get_model_version_by_alias("adaptigraph-rope-ours", "newest").version  # other tests
    pointed, _ = load_model(resolve_model(f"models:/adaptigraph-rope-ours/{newest}"))  # may register newer ones
    assert extra["run_id"] == mlflow.get_run(extra["run_id"]).info.run_id and by_alias.config == pointed.config
    with pytest.raises(ModelReferenceError, match="cannot be resolved"):
        resolve_model("models:/adaptigraph-rope-ours/999")


def test_second_training_is_a_cache_hit(trained):
    again = train(material="rope", profile="tiny", seed=5, progress=False)
    assert again["cache_hit"] is True and again["model_uri"] == trained["model_uri"]


def test_evaluation_compares_the_paper_methods_over_training_seeds_in_child_runs(trained):
    result = evaluate(model=trained["model_uri"], seeds=2, progress=False)
    assert set(result["methods"]) == {"ours_true_phi", "ours_without_adaptation", "separate_gnn"}
    assert result["seeds"] == [5, 6]
    for metrics in result["methods"].values():
        assert {"one_step_mse", "rollout_mse", "rollout_chamfer", "rollout_emd"} <= set(metrics)
        assert len(metrics["per_seed"]) == 2 and all(v >= 0 for v in metrics["per_seed"])
        assert metrics["rollout_chamfer"] == pytest.approx(sum(metrics["per_seed"]) / 2)
    gap = result["gaps"]["separate_gnn"]
    assert gap["seeds"] == 2 and gap["objects"] == 1  # the tiny data set holds out one object:
    assert math.isnan(gap["low"]) and math.isnan(gap["high"])  # no interval over objects
    run = mlflow.get_run(result["run_id"])
    assert run.data.tags["mlflow.parentRunId"] == trained["run_id"]
    assert run.data.params["seeds"] == "5,6"
    per_seed = [mlflow.get_run(r) for r in result["per_seed_runs"]]
    assert per_seed[0].data.tags["mlflow.parentRunId"] == trained["run_id"]
    assert per_seed[1].data.params["model"] != trained["model_uri"]  # ours retrained at the second seed
    artifacts = {a.path for a in MlflowClient().list_artifacts(result["run_id"])}
    assert {"comparison.txt", "comparison.json"} <= artifacts
    assert any(a.startswith("comparison-seeds-") and a.endswith(".png") for a in artifacts)
    with open(result["plot"], "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_change_to_the_materials_graph_in_the_registry_retrains(trained, tmp_path, monkeypatch):
    """The registry's graph and steps sections build the model: a change there is a new model, while the
    data (whose simulation they do not touch) stay cached."""
    import yaml

    from registry import DEFAULT_PATH

    data = yaml.safe_load(DEFAULT_PATH.read_text())
    data["materials"]["rope"]["graph"]["object_neighbours"] += 1
    registry = tmp_path / "materials.yaml"
    registry.write_text(yaml.safe_dump(data))
    monkeypatch.setenv("ADAPTIGRAPH_REGISTRY", str(registry))
    changed = train(material="rope", profile="tiny", seed=5, progress=False)
    assert changed["cache_hit"] is False and changed["model_uri"] != trained["model_uri"]
    assert changed["dataset"]["sha256"] == trained["dataset"]["sha256"]
    model, _ = load_model(changed["path"])
    assert model.config.material("rope").object_neighbours == data["materials"]["rope"]["graph"]["object_neighbours"]
