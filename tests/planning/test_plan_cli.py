"""`adaptigraph plan` as a user runs it: the JSON the issue names, a cached rerun, GIFs in MLflow, bad input."""

import os

import mlflow
import torch

from adaptigraph.dynamics.io import save_model
from adaptigraph.dynamics.learned import LearnedSimulator
from tests.fixtures.dynamics import tiny_config
from tests.test_cli import one_json, run


def test_plan_prints_each_methods_figures_logs_an_animation_and_reruns_from_the_cache(tmp_path):
    torch.manual_seed(0)
    model = save_model(LearnedSimulator(tiny_config()).eval(), tmp_path / "rope.pt")
    args = ("plan", "--model", str(model), "--task", "straighten", "--episodes", "1", "--steps", "1",
            "--samples", "8", "--interactions", "1", "--json")
    code, out, err = run(*args, home=tmp_path / "home")
    assert code == 0, err
    result = one_json(out)
    assert set(result) >= {"task", "threshold", "methods", "episodes", "run_id", "seconds"}
    assert set(result["methods"]) == {"adapted", "without_adaptation", "true_phi"}
    for figures in result["methods"].values():
        assert set(figures) == {"success_rate", "median_final_error", "errors_by_step"}
        assert len(figures["errors_by_step"]["median"]) == 2  # the start and after the one push
    assert result["threshold"] == 0.01 and result["cache_hit"] is False
    # the command's MLflow: the one exported to it (a test session's), else its home's SQLite file
    client = mlflow.MlflowClient(os.environ.get("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'home' / 'mlflow.db'}"))
    parent = client.get_run(result["run_id"])
    assert "plan.png" in {a.path for a in client.list_artifacts(result["run_id"])}
    children = client.search_runs([parent.info.experiment_id], f"tags.mlflow.parentRunId = '{result['run_id']}'")
    assert len(children) == 1 and {a.path for a in client.list_artifacts(children[0].info.run_id)} >= {
        "adapted.gif", "without_adaptation.gif", "true_phi.gif", "episode.json"}
    code, out, err = run(*args, home=tmp_path / "home")
    assert code == 0, err
    again = one_json(out)
    assert again["cache_hit"] is True and again["methods"] == result["methods"]


def test_an_unknown_task_or_another_materials_model_is_one_line_and_nothing_is_written(tmp_path):
    torch.manual_seed(0)
    model = save_model(LearnedSimulator(tiny_config()).eval(), tmp_path / "rope.pt")
    code, out, err = run("plan", "--model", str(model), "--task", "fold", "--json", home=tmp_path / "home")
    assert code == 2 and "no task 'fold'" in one_json(out)["error"] and "straighten" in err
    code, out, err = run("plan", "--model", str(model), "--material", "box", "--task", "push_to_pose", "--json",
                         home=tmp_path / "home")
    assert code == 2 and "trained on rope, not box" in one_json(out)["error"]
    assert not (tmp_path / "home" / "results").exists()
