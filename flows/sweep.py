"""Flows: a sweep fully determined by an experiment spec, and any one stage of it on cached upstream results.

Every stage is a cached task keyed by its inputs' content, so a rerun executes only what changed;
`refresh` reruns the named stages and every stage that depends on them. One MLflow experiment per
spec (`adaptigraph/NAME`) and one parent run per sweep; the stages' runs are its children, and each
stage (cached or not) is recorded on the parent as a lineage tag naming the run that produced it.
"""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow
from prefect.context import FlowRunContext

from adaptigraph.experiment import (
    STAGES,
    ExperimentSpec,
    SpecError,
    Stage,
    downstream_of,
    load_spec,
    parse_spec,
    measurements_of,
    model_groups,
    resolve_paths,
    training_settings_of,
    upstream_of,
)
from flows.common import cached_call, refreshing
from flows.generate import generation_args
from flows.models import SIDE_BY_SIDE, baseline_methods, dataset_ref, evaluate_over_seeds, per_material, train_variants
from tasks.data import generate_data, reference_ok
from tasks.tracking import Lineage, ParentRun

# The tasks each stage owns: what a refresh of the stage reruns.
STAGE_TASKS = {
    "generate": {"generate_data"},
    "train": {"train_model"},
    "evaluate": {"evaluate_models", "pool_evaluations"},
    "estimate": {"held_out_objects", "estimate_properties"},
    "discover": {"null_comparison", "compare_measurements", "null_probe", "control_probe", "probe_measurements",
                 "diagnose_measurements"},
    "plan": {"plan_episodes"},
}


def experiment_name(spec: ExperimentSpec) -> str:
    return f"adaptigraph/{spec.name}"


def spec_from(spec_file: str | None, spec: ExperimentSpec | dict | None) -> ExperimentSpec:
    """The spec given inline (the UI's form) or by file (relative to the working directory)."""
    if spec is not None:
        parsed = spec if isinstance(spec, ExperimentSpec) else parse_spec(spec)
        return resolve_paths(parsed, Path.cwd())
    if not spec_file:
        raise SpecError("no spec: give spec_file (a YAML file) or spec")
    return load_spec(spec_file)


def task_runner(spec: ExperimentSpec):
    """A Dask cluster when the spec names a scheduler; else threads on this machine (simulation runs in
    its own worker processes, trainings side by side a core each)."""
    if spec.cluster.scheduler:
        from prefect_dask import DaskTaskRunner

        return DaskTaskRunner(address=spec.cluster.scheduler)
    from prefect.task_runners import ThreadPoolTaskRunner

    return ThreadPoolTaskRunner(max_workers=max(2, len(spec.training.variants)))


def run_spec(spec: ExperimentSpec, stages: list[str], refresh: list[str] | None = None) -> dict:
    """Run `stages` of the spec on its task runner; `refresh` must be among them."""
    refresh = list(refresh or [])
    for s in refresh:
        if s not in STAGES:
            raise SpecError(f"refresh: unknown stage {s!r} (stages: {', '.join(STAGES)})")
        if s not in stages:
            raise SpecError(f"refresh: stage {s!r} is not run here (running: {', '.join(stages)})")
    runner = task_runner(spec)
    return sweep_stages.with_options(task_runner=runner)(spec=spec.model_dump(mode="json"), stages=stages,
                                                         refresh=refresh)


@flow(name="sweep")
def sweep(spec_file: str | None = None, spec: ExperimentSpec | None = None,
          refresh: list[Stage] | None = None) -> dict:
    """Every stage the spec names, for every material and seed (cached stages are reused)."""
    spec = spec_from(spec_file, spec)
    return run_spec(spec, list(spec.stages), refresh)


@flow(name="stage")
def stage(stage: Stage, spec_file: str | None = None, spec: ExperimentSpec | None = None,
          refresh: list[Stage] | None = None) -> dict:
    """One stage alone: its upstream stages come from the cache (run only when missing or changed)."""
    spec = spec_from(spec_file, spec)
    return run_spec(spec, upstream_of(stage), refresh)


@flow(name="sweep-stages")
def sweep_stages(spec: dict, stages: list[str], refresh: list[str]) -> dict:
    """The stages of a validated spec, under one MLflow parent run."""
    from tasks.models import crown_champion
    from tasks.tracking import flat, results_file, write_json

    start = time.perf_counter()
    spec = ExperimentSpec.model_validate(spec)
    experiment = experiment_name(spec)
    tags = {"stage": "sweep", "spec": spec.name, "stages": ",".join(stages), "refresh": ",".join(refresh) or "none"}
    refreshed = set().union(*[STAGE_TASKS[s] for s in downstream_of(refresh) if s in stages])
    with ParentRun(experiment, f"sweep {spec.name} ({'+'.join(stages)})", tags) as parent:
        tracking = {"experiment": experiment, "parent_run_id": parent.run_id}
        lineage = Lineage(parent)
        parent.log_params(flat("spec", spec.model_dump(mode="json")))
        out: dict = {"experiment": experiment, "run_id": parent.run_id, "stages": stages, "refresh": refresh,
                     "results": {}}
        with refreshing(refreshed):
            for materials in model_groups(spec):
                for seed in spec.seeds:
                    key = f"{'+'.join(materials)}.s{seed}"
                    out["results"][key] = _group_seed(spec, materials, seed, stages, tracking, lineage.under(key))
            if "evaluate" in stages:
                out["champions"] = {"+".join(g): crown_champion(parent, g) for g in model_groups(spec)}
        out["executed"] = lineage.executed
        out["cached"] = lineage.cached
        parent.log_artifact(write_json(out, results_file(f"sweep-{parent.run_id[:12]}.json")))
    return {**out, "seconds": round(time.perf_counter() - start, 3)}


def _on_cluster() -> bool:
    """True when the running flow's tasks go to a Dask cluster (so tasks are submitted, not called)."""
    ctx = FlowRunContext.get()
    return ctx is not None and type(ctx.task_runner).__name__ == "DaskTaskRunner"


def _group_seed(spec: ExperimentSpec, materials: list[str], seed: int, stages: list[str], tracking: dict,
                lineage: Lineage) -> dict:
    """Every stage for one model of `materials` (one, or several with `training.joint`) at data seed `seed`.
    Over several materials the per-material results (generate, evaluate, estimate) are keyed by material."""
    from flows.estimation import estimate_file
    from tasks.estimation import held_out_objects
    submit = _on_cluster()
    several = len(materials) > 1
    out: dict = {}
    datasets = {}
    for material in materials:
        args = generation_args(material, spec.profile, seed, workers=spec.cluster.workers)
        data, hit = cached_call(generate_data, reference_ok, submit=submit, **args)
        lineage.record(f"generate.{material}" if several else "generate", data["path"], hit)
        datasets[material] = dataset_ref(data)
        out.setdefault("generate", {})[material] = {**data, "cache_hit": hit}
    if not several:
        out["generate"] = out["generate"][materials[0]]
    if "train" not in stages:
        return out
    refs = list(datasets.values())
    train_config, overrides = training_settings_of(spec, materials, seed)
    wanted = list(spec.training.variants)
    if "evaluate" in stages:  # the evaluation's baselines at this seed, side by side with ours
        wanted += [name for name in baseline_methods(refs) if name not in wanted]
    trained = train_variants(refs, wanted, spec.profile, train_config, overrides, True, tracking,
                             side_by_side=None if submit else SIDE_BY_SIDE)
    for name, (ref, hit) in trained.items():
        lineage.record(f"train.{name}", ref["run_id"], hit)
    out["train"] = {v: {**ref, "cache_hit": hit} for v, (ref, hit) in trained.items()}
    ours = trained["ours"][0]
    if "evaluate" in stages:
        result, hit = evaluate_over_seeds({"model_uri": ours["model_uri"], "run_id": ours["run_id"]}, refs,
                                          spec.profile, train_config, overrides, spec.training.seeds, True, tracking,
                                          submit=submit, side_by_side=None if submit else SIDE_BY_SIDE)
        keep = ("run_id", "methods", "gaps", "seeds", "models", "plot", "table")
        pooled = {m: {**{k: r[k] for k in keep}, "cache_hit": hit} for m, r in per_material(result, materials).items()}
        for m, r in pooled.items():
            lineage.record(f"evaluate.{m}" if several else "evaluate", r["run_id"], hit)
        out["evaluate"] = pooled if several else pooled[materials[0]]
    if "estimate" in stages:
        e = spec.estimation
        estimates = {}
        for material, dataset in datasets.items():
            objects, hit_objects = cached_call(held_out_objects, reference_ok, dataset=dataset,
                                               train_config=train_config, count=e.objects)
            result, hit = estimate_file(ours["model_uri"], objects["path"], e.pushes, e.trials, seed, tracking)
            lineage.record(f"estimate.{material}" if several else "estimate", result["run_id"], hit and hit_objects)
            estimates[material] = {"run_id": result["run_id"], "results": result["results"], "cache_hit": hit,
                                   "estimates": result["estimates"]}
        out["estimate"] = estimates if several else estimates[materials[0]]
    if "discover" in stages:
        out["discover"] = {}
        for material in materials:
            out["discover"].update(_discover(spec, material, ours["model_uri"], seed, tracking, lineage))
    if "plan" in stages:
        from flows.planning import plan_with

        p, plans = spec.planning, {}
        for material in materials:
            task = spec.task_of(material)
            result, hit = plan_with(ours["model_uri"], material, task, p.episodes, seed, p.samples, p.steps,
                                    p.interactions, tracking)
            lineage.record(f"plan.{material}" if several else "plan", result["run_id"], hit)
            plans[material] = {"task": task, "threshold": result["threshold"], "run_id": result["run_id"],
                               "results": result["results"], "methods": result["summary"], "cache_hit": hit}
        out["plan"] = plans if several else plans[materials[0]]
    return out


def _discover(spec: ExperimentSpec, material: str, model_uri: str, seed: int, tracking: dict,
              lineage: Lineage) -> dict:
    """Compare / diagnose (or the whole discover loop) for each of the spec's measurement files of `material`."""
    from flows.discovery import compare, diagnose, discover

    d, out = spec.discovery, {}
    for m in measurements_of(spec, material):
        name = Path(m.path).name
        common = dict(model=model_uri, measurements=m.path, pushes=d.pushes, trials=d.trials, seed=seed)
        if d.mode == "compare":
            result = compare(**common, tracking=tracking)
        elif d.mode == "diagnose":
            result = diagnose(**common, null_objects=d.null_objects, control=m.control, workers=spec.cluster.workers,
                              tracking=tracking)
        else:
            result = discover(**common, profile=spec.profile, null_objects=d.null_objects, control=m.control,
                              workers=spec.cluster.workers)
        lineage.record(f"discover.{name}", result["run_id"], False)
        out[name] = {k: result[k] for k in ("run_id", "answer", "verdict", "unexplained", "ranking", "report", "summary")
                     if k in result}
    return out
