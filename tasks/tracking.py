"""MLflow plumbing: the project's experiment, flat params, model versions and `models:/` references."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import mlflow
from mlflow.tracking import MlflowClient

from adaptigraph.settings import project_home

EXPERIMENT = "adaptigraph"


def experiment_id(name: str | None = EXPERIMENT) -> str:
    """The experiment, created with its artifacts in the project folder (not ./mlruns)."""
    name = name or EXPERIMENT
    mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])
    found = mlflow.get_experiment_by_name(name)
    if found is not None:
        return found.experiment_id
    if os.environ["MLFLOW_TRACKING_URI"].startswith(("http://", "https://")):
        return mlflow.create_experiment(name)  # a tracking server keeps artifacts where it is configured to
    return mlflow.create_experiment(name, artifact_location=(project_home() / "mlartifacts").as_uri())


def run_place(tracking: dict | None, parent_run_id: str | None = None) -> tuple[str, dict[str, str]]:
    """Where a stage logs its run: (experiment id, tags). `tracking` = {experiment, parent_run_id} from a
    sweep, passed explicitly (an active run does not cross threads or processes); else the project's
    experiment, under `parent_run_id` when given."""
    tracking = tracking or {}
    parent = tracking.get("parent_run_id") or parent_run_id
    return experiment_id(tracking.get("experiment")), ({"mlflow.parentRunId": parent} if parent else {})


def flat(prefix: str, value) -> dict[str, str]:
    """Nested dicts/lists -> {"prefix.key.sub": "value"} for mlflow.log_params."""
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(flat(f"{prefix}.{k}" if prefix else str(k), v))
        return out
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], dict):
        out = {}
        for i, v in enumerate(value):
            out.update(flat(f"{prefix}.{i}", v))
        return out
    return {prefix: json.dumps(value) if isinstance(value, (list, tuple)) else str(value)}


def log_json(obj, name: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_text(json.dumps(obj, indent=1, sort_keys=True, default=float))
        mlflow.log_artifact(str(path))


def results_file(name: str) -> Path:
    """A path in the project's results folder (created)."""
    folder = project_home() / "results"
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name


def write_json(obj, path: Path) -> Path:
    """Write `obj` as JSON atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, default=float))
    os.replace(tmp, path)
    return path


def register(run_id: str, artifact_path: str, name: str, tags: dict[str, str], alias: str = "newest") -> str:
    """Register the run's artifact folder as a new version of `name`; returns `models:/NAME/VERSION`."""
    client = MlflowClient()
    try:
        client.get_registered_model(name)
    except mlflow.exceptions.MlflowException:
        client.create_registered_model(name, tags={"project": "adaptigraph"})
    source = f"{client.get_run(run_id).info.artifact_uri}/{artifact_path}"
    version = client.create_model_version(name, source=source, run_id=run_id, tags=tags)
    client.set_registered_model_alias(name, alias, version.version)
    return f"models:/{name}/{version.version}"


class ModelReferenceError(ValueError):
    """A model reference that resolves to nothing; one line."""


def resolve_model(ref: str) -> Path:
    """A local model file for `ref`: a path, `models:/NAME/VERSION`, `models:/NAME@ALIAS` or `runs:/ID/PATH`."""
    if not ref.startswith(("models:/", "runs:/")):
        if not Path(ref).is_file():
            raise ModelReferenceError(f"model {ref!r}: no such file (give a path or a models:/ URI)")
        return Path(ref)
    mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])
    client = MlflowClient()
    try:
        if ref.startswith("models:/"):
            body = ref.removeprefix("models:/")
            if "@" in body:
                name, alias = body.split("@", 1)
                version = client.get_model_version_by_alias(name, alias)
            else:
                name, _, number = body.rpartition("/")
                version = client.get_model_version(name, number)
            source = version.source
        else:
            source = ref
        folder = Path(mlflow.artifacts.download_artifacts(artifact_uri=source))
    except Exception as exc:  # noqa: BLE001 - MLflow raises many types for "not there"
        raise ModelReferenceError(f"model {ref!r}: cannot be resolved ({str(exc).splitlines()[0][:200]})") from None
    path = folder / "model.pt" if folder.is_dir() else folder
    if not path.is_file():
        raise ModelReferenceError(f"model {ref!r}: its artifacts hold no model.pt")
    return path


def model_ok(ref: dict) -> bool:
    """True when a cached training result's model still resolves (its MLflow records were not deleted).

    When the model file the training wrote is still here, asking the registry for the version is enough
    (no artifact download); otherwise the model must resolve through MLflow.
    """
    uri = ref["model_uri"]
    if ref.get("path") and Path(ref["path"]).is_file() and uri.startswith("models:/") and "@" not in uri:
        name, _, number = uri.removeprefix("models:/").rpartition("/")
        mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])
        try:
            MlflowClient().get_model_version(name, number)
        except Exception:  # noqa: BLE001 - gone (deleted) or unreachable: a fresh training is the safe answer
            return False
        return True
    try:
        resolve_model(uri)
    except ModelReferenceError:
        return False
    return True


def pinned_model(ref: str) -> str:
    """`models:/NAME@ALIAS` -> `models:/NAME/VERSION` (what the alias points at now); others unchanged."""
    if not ref.startswith("models:/") or "@" not in ref:
        return ref
    name, alias = ref.removeprefix("models:/").split("@", 1)
    try:
        version = MlflowClient().get_model_version_by_alias(name, alias).version
    except Exception as exc:  # noqa: BLE001
        raise ModelReferenceError(f"model {ref!r}: cannot be resolved ({str(exc).splitlines()[0][:200]})") from None
    return f"models:/{name}/{version}"
