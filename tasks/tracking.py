"""MLflow plumbing: the project's experiment, flat params, model versions and `models:/` references."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mlflow
from mlflow.tracking import MlflowClient

from adaptigraph.files import atomic_path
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
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, default=float))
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


class ParentRun:
    """An MLflow run that groups a flow's stage runs, created through the client rather than the active-run
    stack, so that stages in threads or on a cluster log their own runs under it by id. Used as a context
    manager: it ends FINISHED, or FAILED when the block raises."""

    def __init__(self, experiment: str | None, name: str, tags: dict[str, str]):
        self.client = MlflowClient()
        self.run_id = self.client.create_run(experiment_id(experiment), run_name=name, tags=tags).info.run_id

    def __enter__(self) -> ParentRun:
        return self

    def __exit__(self, kind, value, trace) -> None:
        self.client.set_terminated(self.run_id, "FAILED" if kind else "FINISHED")

    def log_params(self, params: dict) -> None:
        """Params as strings, keys and values cut to MLflow's limits."""
        from mlflow.entities import Param

        self.client.log_batch(self.run_id, params=[Param(k[:250], str(v)[:6000]) for k, v in params.items()])

    def set_tag(self, key: str, value: str) -> None:
        """`key` as MLflow allows it: a model of several materials, 'box+rope', is tagged 'box-rope'."""
        self.client.set_tag(self.run_id, key.replace("+", "-"), value)

    def log_metric(self, key: str, value: float) -> None:
        self.client.log_metric(self.run_id, key, value)

    def log_artifact(self, path: str | Path) -> None:
        self.client.log_artifact(self.run_id, str(path))


class Lineage:
    """Lineage tags on a parent run: which run (or file) produced each stage, and whether it was cached."""

    def __init__(self, parent: ParentRun, prefix: str = "", executed=None, cached=None):
        self.parent, self.prefix = parent, prefix
        self.executed = executed if executed is not None else []
        self.cached = cached if cached is not None else []

    def under(self, prefix: str) -> Lineage:
        return Lineage(self.parent, prefix, self.executed, self.cached)

    def record(self, stage: str, produced: str, cache_hit: bool) -> None:
        key = f"{self.prefix}.{stage}" if self.prefix else stage
        self.parent.set_tag(f"lineage.{key}", produced)
        self.parent.set_tag(f"cached.{key}", str(cache_hit).lower())
        (self.cached if cache_hit else self.executed).append(key)


class ModelReferenceError(ValueError):
    """A model reference that resolves to nothing; one line."""


@dataclass(frozen=True)
class RegistryRef:
    """`models:/NAME/VERSION` or `models:/NAME@ALIAS`, parsed: exactly one of version and alias is set."""

    name: str
    version: str | None = None
    alias: str | None = None


def parse_registry_ref(ref: str) -> RegistryRef | None:
    """The parts of a `models:/` reference; None for anything else (a path, `runs:/...`).

    Raises:
        ModelReferenceError: a `models:/` reference without a name and a version or alias.
    """
    if not ref.startswith("models:/"):
        return None
    body = ref.removeprefix("models:/")
    if "@" in body:
        name, alias = body.split("@", 1)
        parsed = RegistryRef(name, alias=alias)
    else:
        name, _, number = body.rpartition("/")
        parsed = RegistryRef(name, version=number)
    if not parsed.name or not (parsed.version or parsed.alias):
        raise ModelReferenceError(f"model {ref!r}: expected models:/NAME/VERSION or models:/NAME@ALIAS")
    return parsed


def resolve_model(ref: str) -> Path:
    """A local model file for `ref`: a path, `models:/NAME/VERSION`, `models:/NAME@ALIAS` or `runs:/ID/PATH`."""
    if not ref.startswith(("models:/", "runs:/")):
        if not Path(ref).is_file():
            raise ModelReferenceError(f"model {ref!r}: no such file (give a path or a models:/ URI)")
        return Path(ref)
    parsed = parse_registry_ref(ref)
    mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])
    client = MlflowClient()
    try:
        if parsed is None:
            source = ref
        elif parsed.alias:
            source = client.get_model_version_by_alias(parsed.name, parsed.alias).source
        else:
            source = client.get_model_version(parsed.name, parsed.version).source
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
    parsed = parse_registry_ref(uri)
    if ref.get("path") and Path(ref["path"]).is_file() and parsed is not None and parsed.version:
        mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])
        try:
            MlflowClient().get_model_version(parsed.name, parsed.version)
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
    parsed = parse_registry_ref(ref)
    if parsed is None or not parsed.alias:
        return ref
    try:
        version = MlflowClient().get_model_version_by_alias(parsed.name, parsed.alias).version
    except Exception as exc:  # noqa: BLE001
        raise ModelReferenceError(f"model {ref!r}: cannot be resolved ({str(exc).splitlines()[0][:200]})") from None
    return f"models:/{parsed.name}/{version}"
