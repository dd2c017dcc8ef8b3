"""Prefect tasks of discovery: compare a model with measurements, diagnose the missing effect; MLflow runs.

Each task is cached on the content of what it reads (model file, measurement file, data set), its
settings and a hash of the code; the nulls (the model's own test data, the simulator on in-distribution
data) are tasks of their own, so a new measurement file reuses them.
"""

from __future__ import annotations

import json
from pathlib import Path

import mlflow
from prefect import task
from prefect.cache_policies import NO_CACHE

from adaptigraph.hashing import file_sha256, value_sha256
from tasks.caching import code_digest, code_policy, file_material_policy, simulation_digest, simulation_policy
from tasks.tracking import (
    flat,
    log_json,
    resolve_model,
    results_file,
    run_place,
    write_json,
)

COMPARE_CODE = ("adaptigraph.discovery", "adaptigraph.estimation", "adaptigraph.dynamics", "adaptigraph.episodes",
                "adaptigraph.metrics")
PROBE_CODE = ("adaptigraph.discovery", "registry", "adaptigraph.episodes", "adaptigraph.metrics",
              "adaptigraph.pointcloud")  # + the material's own sim code (PROBE_SIM)
PROBE_SIM = ("sim.replay", "sim.dataset")  # replays, and null objects simulated
NULL_PROBE_OBJECTS = 6  # simulated objects without a hidden effect the physics null is measured on
NULL_PROBE_SEED = 1_000_003  # their seed: far from the seeds of data sets and measurements


def _episodes(path: str, names: set[str] | None = None, limit: int | None = None):
    from adaptigraph.episodes import EpisodeReader

    out = []
    with EpisodeReader(path) as reader:
        material = reader.material
        for episode in reader:
            if names is None or episode.name in names:
                out.append(episode)
            if limit and len(out) >= limit:
                break
    return material, out


def _check_tool(material, episodes, path: str) -> None:
    """Measurements made with another tool than the material's (what the model and the simulator know)."""
    from adaptigraph.dynamics.config import ModelInputError

    for e in episodes:
        if e.tool != material.tool.kind:
            raise ModelInputError(f"{path}: episode {e.name!r} was recorded with a {e.tool!r}; {material.name} is "
                                  f"declared with a {material.tool.kind!r} (registry), so it cannot be compared")


def _test_objects(dataset: dict, train_config: dict, count: int) -> list[str]:
    from adaptigraph.dynamics.pipeline import splits, train_config_from

    return splits(dataset["path"], train_config_from(train_config))["test"][:count]


@task(name="null_comparison", cache_policy=code_policy(*COMPARE_CODE) + file_material_policy("dataset"),
      persist_result=True, result_serializer="json")
def null_comparison(model_uri: str, model_sha256: str, dataset: dict, train_config: dict, count: int,
                    pushes: int, search: dict) -> dict:
    """The model compared with its own in-distribution test objects, by the same procedure: the null."""
    from adaptigraph.discovery.compare import compare_episodes, save_comparison
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.estimation.search import SearchConfig
    from registry import get_material

    model, _ = load_model(resolve_model(model_uri))
    material, episodes = _episodes(dataset["path"], set(_test_objects(dataset, train_config, count)))
    comparison = compare_episodes(model, episodes, material, pushes, SearchConfig(**search))
    objective = get_material(material).estimation.objective()
    key = value_sha256([model_sha256, dataset["sha256"], count, pushes, search, objective,
                        code_digest(*COMPARE_CODE)])[:16]
    path = results_file(f"null-comparison-{key}.npz")
    save_comparison(comparison, path)
    return {"path": str(path), "sha256": file_sha256(path), "summary": comparison.summary(None)}


CORRESPONDENCE_NOTE = ("These measurements have no particle correspondence: rollout errors are Chamfer and EMD only "
                       "(MSE needs correspondence), and one-step residuals are vectors to the nearest measured "
                       "particle, so the atlas's biases are approximate.")


@task(name="compare_measurements", cache_policy=code_policy(*COMPARE_CODE, ignore=("parent_run_id", "tracking"))
      + file_material_policy("measurements"), persist_result=True, result_serializer="json")
def compare_measurements(model_uri: str, model_sha256: str, measurements: dict, null: dict, pushes: int,
                         search: dict, parent_run_id: str | None = None, tracking: dict | None = None,
                         known: dict[str, float] | None = None) -> dict:
    """Estimate φ on each episode's first pushes, predict all, stratify the residuals against the null.

    `known` properties (registry units) are held at their values, the others estimated per object.

    Returns {run_id, report, results, summary, null_summary, flagged, estimates}.
    """
    from adaptigraph.discovery.atlas import atlas
    from adaptigraph.discovery.compare import compare_episodes, load_comparison
    from adaptigraph.discovery.report import compare_report
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.estimation.search import SearchConfig
    from registry import get_material

    model, _ = load_model(resolve_model(model_uri))
    material, episodes = _episodes(measurements["path"])
    model.config.material(material)  # another material than the model knows: a clear error
    _check_tool(get_material(material), episodes, measurements["path"])
    comparison = compare_episodes(model, episodes, material, pushes, SearchConfig(**search), known=known)
    null_comparison_ = load_comparison(null["path"])
    groups = atlas(comparison.residuals, null_comparison_.residuals)
    notes = [] if comparison.correspondence else [CORRESPONDENCE_NOTE]
    name = Path(measurements["path"]).name
    experiment, parent = run_place(tracking, parent_run_id)
    with mlflow.start_run(experiment_id=experiment, run_name=f"compare {name}",
                          tags={"stage": "compare", "measurements": name, **parent}) as run:
        summary, null_summary = comparison.summary(), null_comparison_.summary(None)
        mlflow.log_params({"model": model_uri, "measurements": measurements["path"],
                           "measurements.sha256": measurements["sha256"], "pushes": pushes, **flat("search", search),
                           **flat("known", known or {})})
        mlflow.log_metrics({**{f"measured.{k}": v for k, v in summary.items() if isinstance(v, float)},
                            **{f"null.{k}": v for k, v in null_summary.items() if isinstance(v, float)},
                            "rollout_chamfer_ratio": summary["rollout_chamfer"] / null_summary["rollout_chamfer"],
                            "flagged_groups": sum(g.flagged for g in groups)})
        for i, p in enumerate(comparison.pushes):
            mlflow.log_metric("push_rollout_chamfer", p.final_chamfer, step=i)
        report = compare_report(results_file(f"compare-{run.info.run_id[:12]}.html"),
                                f"{material}: model vs {name}", comparison, null_comparison_, groups, notes)
        result = {"summary": summary, "null_summary": null_summary, "estimates": comparison.estimates,
                  "pushes": [p.__dict__ for p in comparison.pushes], "atlas": [g.as_dict() for g in groups],
                  "correspondence": comparison.correspondence, "notes": notes}
        results = write_json(result, results_file(f"compare-{run.info.run_id[:12]}.json"))
        mlflow.log_artifact(str(report))
        log_json(result, "comparison.json")
    flagged = [f"{g.stratum}: {g.label}" for g in groups if g.flagged]
    return {"run_id": run.info.run_id, "report": str(report), "results": str(results), "summary": summary,
            "null_summary": null_summary, "flagged": flagged, "correspondence": comparison.correspondence,
            "estimates": {k: {"phi": v["phi"]} for k, v in comparison.estimates.items()}}


@task(name="null_probe", cache_policy=code_policy(*PROBE_CODE, ignore=("workers",)) + simulation_policy(PROBE_SIM),
      persist_result=True, result_serializer="json")
def null_probe(material_json: str, objects: int, pushes: int, seed: int, probe_config: dict, workers: int = 1) -> dict:
    """The physics probe on freshly simulated objects with every effect at its default (no hidden effect):
    what fitting freedom alone buys. Independent of any model or measurement, so one serves them all."""
    from adaptigraph.discovery.probe import ProbeConfig, probe, probe_to_dict
    from registry import Material, Profile
    from sim.dataset import simulate_episodes

    material = Material.model_validate_json(material_json)
    profile = Profile(description="null", episodes=objects, pushes=pushes)
    episodes = list(simulate_episodes(material, profile, seed, workers))
    result = probe(material, episodes, ProbeConfig(**probe_config, workers=workers), reference=True)
    key = value_sha256([material_json, objects, pushes, seed, probe_config, code_digest(*PROBE_CODE),
                      simulation_digest(material_json, PROBE_SIM)])[:16]
    path = write_json(probe_to_dict(result), results_file(f"null-probe-{key}.json"))
    return {"path": str(path), "sha256": file_sha256(path),
            "kind": f"{objects} objects simulated without a hidden effect, pushed as the measurements were"}


def _probe_file(material_json: str, ref: dict, probe_config: dict, workers: int, what: str, prefix: str,
                reference: bool = False):
    """The physics probe of one episode file (checked against the material and its tool) -> (ref, objects);
    `reference`: a null's probe (`probe(..., reference=True)`)."""
    from adaptigraph.discovery.probe import ProbeConfig, probe, probe_to_dict
    from registry import Material, RegistryError

    material = Material.model_validate_json(material_json)
    file_material, episodes = _episodes(ref["path"])
    if file_material != material.name:
        raise RegistryError(f"{ref['path']}: {what} of {file_material!r}, not {material.name!r}")
    _check_tool(material, episodes, ref["path"])
    result = probe(material, episodes, ProbeConfig(**probe_config, workers=workers), reference=reference)
    key = value_sha256([material_json, ref["sha256"], reference, probe_config, code_digest(*PROBE_CODE),
                      simulation_digest(material_json, PROBE_SIM)])[:16]
    path = write_json(probe_to_dict(result), results_file(f"{prefix}-{key}.json"))
    return {"path": str(path), "sha256": file_sha256(path)}, len(episodes)


@task(name="control_probe", cache_policy=code_policy(*PROBE_CODE, ignore=("workers",)) + simulation_policy(PROBE_SIM),
      persist_result=True, result_serializer="json")
def control_probe(material_json: str, control: dict, probe_config: dict, workers: int = 1) -> dict:
    """The physics probe on a control recording the user supplies (objects on the same rig, nothing
    changed): what fitting freedom buys on data that carry the rig's mismatch but no missing effect."""
    ref, objects = _probe_file(material_json, control, probe_config, workers, "a control", "control-probe", True)
    return {**ref, "kind": f"the control recording {Path(control['path']).name} ({objects} objects)"}


@task(name="probe_measurements", cache_policy=code_policy(*PROBE_CODE, ignore=("workers",)) + simulation_policy(PROBE_SIM),
      persist_result=True, result_serializer="json")
def probe_measurements(material_json: str, measurements: dict, probe_config: dict, workers: int = 1) -> dict:
    """The physics probe of the measurements: base fit and every candidate's fit and gain (no null yet).
    Cached on the file's content, so diagnosing it again against another null replays nothing."""
    return _probe_file(material_json, measurements, probe_config, workers, "measurements", "probe")[0]


@task(name="diagnose_measurements", cache_policy=code_policy(*PROBE_CODE, ignore=("parent_run_id", "model_view", "tracking"))
      + simulation_policy(PROBE_SIM),
      persist_result=True, result_serializer="json")
def diagnose_measurements(material_json: str, measurements: dict, measured: dict, null: dict, probe_config: dict,
                          model_view: dict | None = None, parent_run_id: str | None = None,
                          tracking: dict | None = None) -> dict:
    """Rank the material's declared effects by how much of the measurements' mismatch each explains: the
    probe of the measurements (`probe_measurements`) judged against the null's.

    Returns {answer, verdict, unexplained, reasons, ranking, confusions, report, results, run_id, ...}.
    """
    from adaptigraph.discovery.probe import judge, probe_from_dict
    from adaptigraph.discovery.report import diagnosis_report
    from registry import Material

    material = Material.model_validate_json(material_json)
    null_result = probe_from_dict(json.loads(Path(null["path"]).read_text()))
    measured_result = probe_from_dict(json.loads(Path(measured["path"]).read_text()))
    result = judge(material, measured_result, null_result, probe_config["null_quantile"])
    name = Path(measurements["path"]).name
    experiment, parent = run_place(tracking, parent_run_id)
    with mlflow.start_run(experiment_id=experiment, run_name=f"diagnose {name}",
                          tags={"stage": "diagnose", "measurements": name, **parent}) as run:
        mlflow.log_params({"measurements": measurements["path"], "answer": result.answer, **flat("probe", probe_config)})
        for c in result.probe.candidates:
            mlflow.log_metrics({f"score.{c.effect}": c.score, f"gain.{c.effect}": c.gain, f"value.{c.effect}": c.value})
        mlflow.log_metric("base_replay_error", result.probe.base_error)
        mlflow.log_metrics({f"unexplained.{k}": v for k, v in result.unexplained.items()})
        mlflow.set_tag("verdict", result.verdict)
        notes = [f"The null: {null.get('kind', 'simulated objects without a hidden effect')}."]
        report = diagnosis_report(results_file(f"diagnose-{run.info.run_id[:12]}.html"), f"{material.name}: which effect "
                                  f"is missing in {name}", result, material, model_view, notes)
        payload = {"answer": result.answer, "verdict": result.verdict, "unexplained": result.unexplained,
                   "reasons": result.reasons, "ranking": result.ranking(), "confusions": result.confusions,
                   "base_error": result.probe.base_error, "properties": result.probe.properties,
                   "null": null.get("kind", "simulated")}
        results = write_json(payload, results_file(f"diagnose-{run.info.run_id[:12]}.json"))
        mlflow.log_artifact(str(report))
        log_json(payload, "diagnosis.json")
    return {**payload, "report": str(report), "results": str(results), "run_id": run.info.run_id}


@task(name="add_effect", cache_policy=NO_CACHE)
def add_effect(material: str, effect: str) -> dict:
    """Promote `effect` to a property of `material` in the project's registry (copied from the shipped one).

    Never cached: it edits a file. `add_effect.fn` is the same edit without a Prefect task run."""
    import os

    from adaptigraph.settings import project_home
    from registry import default_registry_path, get_material, load_registry
    from registry.edit import ensure_project_copy, project_registry, promote_effect

    source = default_registry_path()
    target = project_registry(project_home())
    if source != target and "ADAPTIGRAPH_REGISTRY" not in os.environ:
        source = ensure_project_copy(source, project_home())
    elif source != target:
        target = source  # the user chose a registry file: edit that one
    promote_effect(source, target, material, effect)
    declared = get_material(material, load_registry(target))
    return {"registry": str(target), "material": material, "effect": effect,
            "properties": list(declared.properties), "effects": list(declared.effects)}
