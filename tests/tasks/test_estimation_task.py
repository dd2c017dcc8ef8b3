"""The estimate flow on a file without properties: per-episode estimates, MLflow runs, a results file."""

import json

import mlflow
import pytest

from adaptigraph.episodes import EpisodeReader, EpisodeWriter
from flows.estimation import estimate
from flows.models import train
from tasks.tracking import experiment_id


@pytest.fixture(scope="module")
def model_and_measurements(tmp_path_factory):
    ref = train(material="rope", profile="tiny", seed=5, progress=False)
    measured = tmp_path_factory.mktemp("measured") / "rope-measured.h5"
    with EpisodeReader(ref["dataset"]["path"]) as reader, EpisodeWriter(measured, "rope", "measured/test-rig") as out:
        for episode in list(reader)[:2]:
            out.write(type(episode)(name=f"obj-{episode.name}", tool=episode.tool, tool_radius=episode.tool_radius,
                                    pushes=episode.pushes))  # no properties, no effects: unknown, as measured
    return ref, measured


def test_estimate_every_object_of_a_measurement_file(model_and_measurements):
    ref, measured = model_and_measurements
    result = estimate(model=ref["model_uri"], measurements=str(measured), pushes=1, trials=6)
    assert set(result["estimates"]) == {"obj-000000", "obj-000001"}
    for e in result["estimates"].values():
        assert set(e["phi"]) == {"stiffness"} and e["truth"] is None
        assert len(e["std"]) == 1 and e["checked_on"] == "held-out pushes"
    with open(result["results"]) as fh:
        assert json.load(fh) == result["estimates"]
    children = mlflow.search_runs(experiment_ids=[experiment_id()], output_format="list",
                                  filter_string=f"tags.mlflow.parentRunId = '{result['run_id']}'")
    assert len(children) == 2
    history = mlflow.tracking.MlflowClient().get_metric_history(children[0].info.run_id, "trial_cost")
    assert len(history) == 6


def test_a_second_estimate_is_a_cache_hit_and_aliases_are_pinned(model_and_measurements):
    ref, measured = model_and_measurements
    name = ref["model_uri"].removeprefix("models:/").rsplit("/", 1)[0]
    first = estimate(model=f"models:/{name}@newest", measurements=str(measured), pushes=1, trials=6)
    again = estimate(model=f"models:/{name}@newest", measurements=str(measured), pushes=1, trials=6)
    assert first["model_uri"].startswith(f"models:/{name}/")
    assert again["run_id"] == first["run_id"]  # cached: no new MLflow run


def test_the_registrys_estimation_section_keys_the_estimate_and_not_the_model(model_and_measurements, tmp_path,
                                                                               monkeypatch):
    """How φ is searched for is the registry's `estimation` section: a change there re-runs the estimate
    (with the new objective) while the model, which it does not touch, stays a cache hit."""
    import yaml

    from registry import DEFAULT_PATH

    ref, measured = model_and_measurements
    first = estimate(model=ref["model_uri"], measurements=str(measured), pushes=1, trials=6)
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    data["materials"]["rope"]["estimation"] = {"cost": "chamfer", "stride": 2}
    registry = tmp_path / "materials.yaml"
    registry.write_text(yaml.safe_dump(data, sort_keys=False))
    monkeypatch.setenv("ADAPTIGRAPH_REGISTRY", str(registry))
    assert train(material="rope", profile="tiny", seed=5, progress=False)["cache_hit"] is True
    strided = estimate(model=ref["model_uri"], measurements=str(measured), pushes=1, trials=6)
    assert strided["run_id"] != first["run_id"] and strided["results"] != first["results"]
    assert mlflow.get_run(strided["run_id"]).data.params["objective.stride"] == "2"
    assert mlflow.get_run(first["run_id"]).data.params["objective.stride"] == "1"
