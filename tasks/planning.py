"""Prefect task: closed-loop planning episodes with an adapted model, each logged to MLflow."""

from __future__ import annotations

import dataclasses
import os
import tempfile

import mlflow
from prefect import task

from adaptigraph.hashing import value_sha256
from tasks import figures  # the module, not its lock: tasks are pickled for Dask workers
from tasks.caching import code_digest, code_policy, simulation_policy
from tasks.progress import stage_logger
from tasks.tracking import flat, log_json, resolve_model, results_file, run_place, write_json

PLANNING_CODE = ("adaptigraph.planning", "adaptigraph.estimation", "adaptigraph.dynamics", "adaptigraph.episodes",
                 "adaptigraph.metrics", "adaptigraph.pointcloud", "adaptigraph.discovery")
PLANNING_SIM = ("sim.episode", "sim.replay")  # the world: the material's own scene and what records a push


def plan_settings(samples: int | None = None, steps: int | None = None, interactions: int | None = None,
                  seed: int = 0) -> dict:
    """PlanConfig as a plain dict (the task's cache key), defaults where None."""
    from adaptigraph.planning.control import PlanConfig

    config = PlanConfig()
    changes = {k: v for k, v in (("samples", samples), ("steps", steps), ("interactions", interactions)) if v}
    config = dataclasses.replace(config, **changes)
    config = dataclasses.replace(config, search=dataclasses.replace(config.search, seed=seed),
                                 curiosity=dataclasses.replace(config.curiosity, seed=seed))
    return dataclasses.asdict(config)


def _config_from(settings: dict):
    from adaptigraph.estimation.curiosity import CuriosityConfig
    from adaptigraph.estimation.search import SearchConfig
    from adaptigraph.planning.control import PlanConfig

    settings = dict(settings)
    return PlanConfig(search=SearchConfig(**settings.pop("search")), curiosity=CuriosityConfig(**settings.pop("curiosity")),
                      **settings)


def _log_episode(episode, task, workspace, parent: str, experiment: str) -> None:
    from adaptigraph.planning.plots import animate_episode

    with mlflow.start_run(experiment_id=experiment, run_name=f"plan seed {episode.seed}", nested=True,
                          tags={"mlflow.parentRunId": parent, "stage": "plan", "seed": str(episode.seed)}):
        for method, errors in episode.errors.items():
            for step, error in enumerate(errors):
                mlflow.log_metric(f"error.{method}", error, step=step)
            mlflow.log_metrics({f"final_error.{method}": errors[-1],
                                f"success.{method}": float(errors[-1] <= task.threshold),
                                f"pushes.{method}": len(errors) - 1})
        mlflow.log_metrics({**{f"true.{k}": v for k, v in episode.truth.items()},
                            **{f"seconds.{k}": v for k, v in episode.seconds.items()},
                            **{f"estimate.{k}": v for k, v in episode.estimate.items()}})
        log_json({"actions": episode.actions, "errors": episode.errors, "target": episode.target.tolist()},
                 "episode.json")
        with tempfile.TemporaryDirectory() as tmp:
            for method in episode.errors:
                path = os.path.join(tmp, f"{method}.gif")
                with figures.DRAWING:
                    animate_episode(episode, method, workspace, path)
                mlflow.log_artifact(path)


@task(name="plan_episodes", cache_policy=code_policy(*PLANNING_CODE, ignore=("tracking",))
      + simulation_policy(PLANNING_SIM), persist_result=True, result_serializer="json")
def plan_episodes(model_uri: str, model_sha256: str, material_json: str, task_name: str, episodes: int, seed: int,
                  plan_config: dict, tracking: dict | None = None) -> dict:
    """`episodes` closed loops (objects of seeds seed, seed + 1, ...); returns {run_id, results, summary}."""
    from adaptigraph.dynamics.device import pick_device
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.planning.control import plan_episode, summarize
    from adaptigraph.planning.plots import plot_summary
    from adaptigraph.planning.tasks import task_of
    from registry import Material

    material = Material.model_validate_json(material_json)
    task_decl = task_of(material, task_name)
    model, _ = load_model(resolve_model(model_uri), pick_device())
    config = _config_from(plan_config)
    experiment, parent = run_place(tracking)
    logger = stage_logger()
    done = []
    with mlflow.start_run(experiment_id=experiment, run_name=f"plan {material.name} {task_name}",
                          tags={**parent, "stage": "plan"}) as run:
        mlflow.log_params({"model": model_uri, "material": material.name, "task": task_name, "episodes": episodes,
                           "seed": seed, "threshold": task_decl.threshold, **flat("plan", plan_config)})
        for i in range(episodes):
            episode = plan_episode(model, material, task_name, seed + i, config)
            done.append(episode)
            _log_episode(episode, task_decl, material.interaction.workspace, run.info.run_id, experiment)
            logger.info("plan %s %s: episode %d/%d (seed %d): %s", material.name, task_name, i + 1, episodes, seed + i,
                        ", ".join(f"{m} {e[0]:.3g} -> {e[-1]:.3g}" for m, e in episode.errors.items()))
        summary = summarize(done, task_decl, config.steps)
        for method, s in summary.items():
            mlflow.log_metrics({f"success_rate.{method}": s["success_rate"],
                                f"median_final_error.{method}": s["median_final_error"]})
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "plan.png")
            with figures.DRAWING:
                plot_summary(done, task_decl, config.steps, path, f"{material.name} {task_name}, {episodes} episodes")
            mlflow.log_artifact(path)
        log_json(summary, "summary.json")
    key = value_sha256([model_uri, model_sha256, material_json, task_name, episodes, seed, plan_config,
                        code_digest(*PLANNING_CODE)])
    out = write_json({"task": task_name, "threshold": task_decl.threshold, "methods": summary, "episodes": episodes},
                     results_file(f"plan-{key[:16]}.json"))
    return {"run_id": run.info.run_id, "results": str(out), "summary": summary, "threshold": task_decl.threshold}
