"""Prefect tasks: train a model variant and evaluate it, each an MLflow run; cached on data + config + code."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import mlflow
from prefect import task

from adaptigraph.hashing import value_sha256
from adaptigraph.settings import project_home
from tasks.caching import code_digest, code_policy, datasets_materials_policy
from tasks import figures  # the module, not its lock: tasks are pickled for Dask workers
from tasks.progress import stage_logger
from tasks.tracking import flat, log_json, register, results_file, run_place, write_json

MODEL_CODE = ("adaptigraph.dynamics", "adaptigraph.episodes", "adaptigraph.metrics", "registry")


def model_name(material: str, variant: str) -> str:
    return f"adaptigraph-{material}-{variant}"


def _loss_plot(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    epochs = [r["epoch"] for r in history]
    ax.plot(epochs, [r["train_loss"] for r in history], marker="o", label="train")
    ax.plot(epochs, [r["validation_loss"] for r in history], marker="o", label="validation (K = 3)")
    ax.set_xlabel("epoch"), ax.set_ylabel("K-step loss (normalized)"), ax.set_yscale("log"), ax.legend(loc="upper left")
    if history and "validation_rollout" in history[0]:
        rollout = ax.twinx()
        rollout.plot(epochs, [r["validation_rollout"] * 1e3 for r in history], color="tab:green", marker="s",
                     label="validation rollout (mm)")
        rollout.set_ylabel("whole-push rollout Chamfer (mm)"), rollout.legend(loc="upper right")
    fig.tight_layout(), fig.savefig(path, dpi=110), plt.close(fig)


@task(name="describe_model")
def describe_model(model: str) -> dict:
    """The provenance stored in a model file: data sets, training settings, variant, run."""
    from adaptigraph.dynamics.io import load_model
    from tasks.tracking import resolve_model

    _, extra = load_model(resolve_model(model))
    return extra


@task(name="train_model", cache_policy=code_policy(*MODEL_CODE, ignore=("progress", "tracking"))
      + datasets_materials_policy(), persist_result=True, result_serializer="json")
def train_model(datasets: list[dict], variant: str, profile: str, train_config: dict, overrides: dict,
                progress: bool = True, tracking: dict | None = None, init: dict | None = None) -> dict:
    """Train one variant on the data sets; returns {model_uri, run_id, path, variant, materials}.

    `init` ({model_uri, sha256}): warm-start from that model (e.g. the model before an effect was added);
    part of the cache key. `tracking` ({experiment, parent_run_id}) places the MLflow run; it is not.
    """
    from adaptigraph.dynamics.io import load_model, save_model
    from adaptigraph.dynamics.pipeline import fit, train_config_from
    from adaptigraph.hashing import file_sha256
    from tasks.tracking import ModelReferenceError, resolve_model

    config = train_config_from(train_config)
    base = None
    if init:
        base_path = resolve_model(init["model_uri"])
        if file_sha256(base_path) != init["sha256"]:
            raise ModelReferenceError(f"model {init['model_uri']!r}: changed since it was chosen to warm-start from "
                                      "(sha256 differs)")
        base = load_model(base_path)[0]
    key = value_sha256([datasets, variant, train_config, overrides, code_digest(*MODEL_CODE)] + ([init] if init else [])
                       )[:16]
    folder = project_home() / "models"
    folder.mkdir(parents=True, exist_ok=True)
    materials = sorted({d["material"] for d in datasets})
    experiment, parent = run_place(tracking)
    logger = stage_logger()
    with mlflow.start_run(experiment_id=experiment, run_name=f"train {'+'.join(materials)} {variant} {profile}",
                          tags=parent) as run:
        mlflow.set_tags({"stage": "train", "variant": variant, "profile": profile, "materials": ",".join(materials)})
        mlflow.log_params({**flat("train", train_config), **flat("model", overrides), "variant": variant,
                           **{f"dataset.{i}.sha256": d["sha256"] for i, d in enumerate(datasets)},
                           **{f"dataset.{i}.path": d["path"] for i, d in enumerate(datasets)},
                           **({"init.model_uri": init["model_uri"], "init.sha256": init["sha256"]} if init else {})})
        def log_epoch(row: dict) -> None:
            mlflow.log_metrics({k: row[k] for k in ("train_loss", "validation_loss", "validation_rollout",
                                                     "rollout_prefix")} | {"epoch_seconds": row["seconds"]},
                               step=row["epoch"])
            logger.info("train %s %s: epoch %d/%d (prefix %d), train loss %.4g, validation loss %.4g, validation "
                        "rollout %.2f mm (%.0f s)", variant, "+".join(materials), row["epoch"], config.epochs,
                        row["rollout_prefix"], row["train_loss"], row["validation_loss"],
                        row["validation_rollout"] * 1e3, row["seconds"])
        result = fit([d["path"] for d in datasets], variant, config, overrides,
                     checkpoint=str(folder / f".checkpoint-{key}.pt"), on_epoch=log_epoch, progress=progress, init=base)
        mlflow.log_params(flat("model", result.model.config.to_dict()))
        mlflow.log_param("best_epoch", result.best_epoch)  # the weights kept: lowest validation rollout error
        extra = {"datasets": datasets, "train_config": train_config, "overrides": overrides, "variant": variant,
                 "profile": profile, "run_id": run.info.run_id, **({"init": init} if init else {})}
        path = save_model(result.model, folder / f"{'+'.join(materials)}-{variant}-{key}.pt", extra)
        with tempfile.TemporaryDirectory() as tmp:
            with figures.DRAWING:
                _loss_plot(result.history, Path(tmp) / "loss.png")
            mlflow.log_artifact(str(Path(tmp) / "loss.png"))
            bundle = Path(tmp) / "model"
            bundle.mkdir()
            shutil.copyfile(path, bundle / "model.pt")  # the fixed name resolve_model() looks for
            (bundle / "config.json").write_text(json.dumps(result.model.config.to_dict(), indent=1))
            mlflow.log_artifacts(str(bundle), artifact_path="model")
        Path(folder / f".checkpoint-{key}.pt").unlink(missing_ok=True)
        uri = register(run.info.run_id, "model", model_name("+".join(materials), variant),
                       tags={"material": ",".join(materials), "profile": profile, "variant": variant})
    return {"model_uri": uri, "run_id": run.info.run_id, "path": str(path), "variant": variant,
            "materials": materials}


def _log_comparison(result: dict, text: str, stem: str, plot) -> tuple[Path, Path]:
    """The comparison's table and JSON on the active run, and its JSON and plot in the results folder."""
    mlflow.log_text(text, "comparison.txt")
    log_json(result, "comparison.json")
    rows_path = write_json(result, results_file(f"{stem}.json"))
    plot_path = results_file(f"{stem}.png")
    with figures.DRAWING:
        plot(result, str(plot_path))
    mlflow.log_artifact(str(plot_path))
    return rows_path, plot_path


@task(name="evaluate_models", cache_policy=code_policy(*MODEL_CODE, ignore=("tracking",)), persist_result=True,
      result_serializer="json")
def evaluate_models(ours: dict, baselines: dict[str, dict], datasets: list[dict], train_config: dict,
                    tracking: dict | None = None) -> dict:
    """Compare ours (true φ, mean φ) with the baselines on held-out objects, as a child run of ours' run
    (of the sweep's run when `tracking` names one). The held-out result is also logged on ours' run
    (`heldout.*`), where the champion alias looks for it.

    Returns {run_id, methods: {name: {one_step_mse, rollout_mse, rollout_chamfer, rollout_emd}}, gaps, table}.
    """
    from adaptigraph.dynamics import compare as comparison
    from adaptigraph.dynamics.device import pick_device
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.dynamics.pipeline import evaluate, train_config_from
    from tasks.tracking import resolve_model

    load = lambda ref: load_model(resolve_model(ref["model_uri"]), pick_device())[0]  # noqa: E731 - a GPU if any
    result = evaluate(load(ours), {k: load(v) for k, v in baselines.items()}, [d["path"] for d in datasets],
                      train_config_from(train_config))
    text = comparison.table(result)
    experiment, parent = run_place(tracking, ours["run_id"])
    with mlflow.start_run(experiment_id=experiment, run_name=f"evaluate {ours['model_uri']}",
                          tags={**parent, "stage": "evaluate", "model_run": ours["run_id"]}) as run:
        mlflow.log_params({"model": ours["model_uri"], **{f"baseline.{k}": v["model_uri"] for k, v in baselines.items()}})
        for name, r in result["methods"].items():
            mlflow.log_metrics({f"{name}.{k}": v for k, v in r["summary"].items() if isinstance(v, float)})
        for name, g in result["gaps_vs_ours_true_phi"].items():
            mlflow.log_metrics({f"gap.{name}.{k}": v for k, v in g.items()})
        rows_path, plot_path = _log_comparison(result, text, f"comparison-{run.info.run_id[:12]}", comparison.plot)
    methods = {name: {k: r["summary"][k] for k in ("one_step_mse", "rollout_mse", "rollout_chamfer", "rollout_emd")}
               for name, r in result["methods"].items()}
    client = mlflow.tracking.MlflowClient()
    evaluated = sorted({d["material"] for d in datasets})
    for key, value in methods.get("ours_true_phi", {}).items():
        if isinstance(value, float):
            for material in evaluated:  # a model of several materials is evaluated on one at a time
                client.log_metric(ours["run_id"], f"heldout.{material}.{key}", value)
            if len(evaluated) == 1:
                client.log_metric(ours["run_id"], f"heldout.{key}", value)
    return {"run_id": run.info.run_id, "methods": methods, "gaps": result["gaps_vs_ours_true_phi"], "table": text,
            "plot": str(plot_path), "results": str(rows_path)}


@task(name="pool_evaluations", cache_policy=code_policy(*MODEL_CODE, ignore=("tracking",)), persist_result=True,
      result_serializer="json")
def pool_evaluations(evaluations: list[dict], seeds: list[int], models: list[str], ours_run_id: str,
                     tracking: dict | None = None) -> dict:
    """Pool the held-out comparisons of several training seeds (same data, same test objects) into one
    MLflow run, a child of ours' run (of the sweep's when `tracking` names one): each method's mean and
    std over seeds, the paired gaps pooled over seeds with 95% intervals.

    `models`: ours' model at each seed. Returns {run_id, seeds, models, methods: {name: {metric: mean over
    seeds, metric_seed_std, per_seed}}, gaps, table, plot, results, per_seed_runs}.
    """
    from adaptigraph.dynamics import seeds as pooling

    pooled = pooling.aggregate([json.loads(Path(e["results"]).read_text()) for e in evaluations], seeds)
    pooled["models"] = list(models)
    text = pooling.table(pooled)
    experiment, parent = run_place(tracking, ours_run_id)
    with mlflow.start_run(experiment_id=experiment, run_name=f"evaluate over seeds {','.join(map(str, seeds))}",
                          tags={**parent, "stage": "evaluate", "seeds": ",".join(map(str, seeds))}) as run:
        mlflow.log_params({"seeds": ",".join(map(str, seeds)),
                           **{f"seed.{s}.run_id": e["run_id"] for s, e in zip(seeds, evaluations)},
                           **{f"seed.{s}.model": m for s, m in zip(seeds, models)}})
        for name, m in pooled["methods"].items():
            mlflow.log_metrics({f"{name}.{k}": v for k, v in m.items() if isinstance(v, float)})
        for name, g in pooled["gaps_vs_ours_true_phi"].items():
            mlflow.log_metrics({f"gap.{name}.{k}": float(g[k]) for k in ("mean", "low", "high", "fraction_better",
                                                                          "seeds_better")})
        rows_path, plot_path = _log_comparison(pooled, text, f"comparison-seeds-{run.info.run_id[:12]}", pooling.plot)
    keys = ("one_step_mse", "rollout_mse", "rollout_chamfer", "rollout_emd")
    methods = {name: {**{k: m[k] for k in keys}, **{f"{k}_seed_std": m[f"{k}_seed_std"] for k in keys},
                      "per_seed": m["per_seed"]} for name, m in pooled["methods"].items()}
    return {"run_id": run.info.run_id, "seeds": seeds, "models": list(models), "methods": methods, "gaps": pooled["gaps_vs_ours_true_phi"],
            "table": text, "plot": str(plot_path), "results": str(rows_path),
            "per_seed_runs": [e["run_id"] for e in evaluations]}


def crown_champion(parent, materials: list[str]) -> str | None:
    """Alias `champion` on the best validated `ours` version of the model of `materials` (one or several):
    the largest data profile, then the lowest held-out rollout Chamfer with true φ (the mean over the
    materials); recorded on the sweep's parent run (a ParentRun)."""
    from mlflow.tracking import MlflowClient

    from registry import get_material

    client = MlflowClient()
    group = "+".join(materials)
    name = model_name(group, "ours")
    profiles = get_material(materials[0]).profiles
    best, best_key = None, None
    for version in client.search_model_versions(f"name = '{name}'"):
        metrics = client.get_run(version.run_id).data.metrics
        values = [metrics.get(f"heldout.{m}.rollout_chamfer", metrics.get("heldout.rollout_chamfer")
                              if len(materials) == 1 else None) for m in materials]
        profile = version.tags.get("profile")
        if None in values or profile not in profiles:
            continue
        key = (-profiles[profile].episodes, sum(values) / len(values))
        if best_key is None or key < best_key:
            best, best_key = version, key
    if best is None:
        return None
    client.set_registered_model_alias(name, "champion", best.version)
    uri = f"models:/{name}/{best.version}"
    parent.set_tag(f"champion.{group}", uri)
    return uri
