"""Flows of discovery: compare a model with measurements, diagnose the missing effect, add it, watch the error fall."""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

from prefect import flow

from adaptigraph.dynamics.config import training_settings
from adaptigraph.hashing import file_sha256
from flows.models import warm_start_ref
from registry import get_material
from tasks.discovery import (
    add_effect,
    NULL_PROBE_OBJECTS,
    NULL_PROBE_SEED,
    compare_measurements,
    control_probe,
    diagnose_measurements,
    null_comparison,
    null_probe,
    probe_measurements,
)
from tasks.estimation import search_settings
from tasks.models import describe_model
from tasks.tracking import pinned_model, resolve_model

NULL_OBJECTS = 8  # in-distribution test objects the model's null is measured on
ESTIMATION_PUSHES = 2  # φ is estimated on each object's first pushes; the others are predicted


def _measurements(path: str) -> dict:
    return {"path": str(Path(path).resolve()), "sha256": file_sha256(path)}


def _model_dataset(info: dict) -> dict:
    from flows.models import dataset_ref
    from tasks.data import reference_ok

    dataset = info["datasets"][0]
    if not reference_ok(dataset):  # deleted or changed since training: regenerate the same data
        from flows.generate import generate

        dataset = dataset_ref(generate(material=dataset["material"], profile=dataset["profile"], seed=dataset["seed"]))
    return dataset


def probe_settings() -> dict:
    """The probe's settings that decide its result (the number of worker processes does not)."""
    from adaptigraph.discovery.probe import ProbeConfig

    settings = dataclasses.asdict(ProbeConfig())
    settings.pop("workers")
    return settings


@flow(name="compare")
def compare(model: str, measurements: str, pushes: int = ESTIMATION_PUSHES, trials: int = 30, seed: int = 0,
            parent_run_id: str | None = None, tracking: dict | None = None,
            known: dict[str, float] | None = None) -> dict:
    """Model vs measurements against the model's own null; HTML report and MLflow run.

    `known`: properties held at given values (registry units), e.g. an added rig effect at the value the
    diagnosis fitted on all objects; the others are estimated per object.
    """
    start = time.perf_counter()
    model = pinned_model(model)
    model_sha = file_sha256(resolve_model(model))
    info = describe_model(model)
    search = search_settings(trials, seed)
    null = null_comparison(model, model_sha, _model_dataset(info), info["train_config"], NULL_OBJECTS, pushes, search)
    result = compare_measurements(model, model_sha, _measurements(measurements), null, pushes, search,
                                  parent_run_id=parent_run_id, tracking=tracking, known=known or None)
    return {**result, "model_uri": model, "seconds": round(time.perf_counter() - start, 3)}


@flow(name="diagnose")
def diagnose(model: str, measurements: str, pushes: int = ESTIMATION_PUSHES, trials: int = 30, seed: int = 0,
             workers: int | None = None, null_objects: int = NULL_PROBE_OBJECTS, control: str | None = None,
             parent_run_id: str | None = None, tracking: dict | None = None) -> dict:
    """Compare, then rank the material's declared effects by how much of the mismatch each explains.

    `control`: a recording of objects on the same rig with nothing changed; the null is the probe of
    it (the rig's own mismatch) instead of simulated objects (the simulator's own data).
    """
    from adaptigraph.discovery.measurements import null_material
    from adaptigraph.episodes import EpisodeReader

    start = time.perf_counter()
    compared = compare(model=model, measurements=measurements, pushes=pushes, trials=trials, seed=seed,
                       parent_run_id=parent_run_id, tracking=tracking)
    info = describe_model(compared["model_uri"])
    material = get_material(info["datasets"][0]["material"])
    settings, workers = probe_settings(), workers or os.cpu_count() or 1
    with EpisodeReader(measurements) as reader:
        episodes = list(reader)
    pushes_per_object = max(len(e.pushes) for e in episodes)
    if control:
        null = control_probe(material.model_dump_json(), _measurements(control), settings, workers)
    else:
        null = null_probe(null_material(material, episodes).model_dump_json(), null_objects, pushes_per_object,
                          NULL_PROBE_SEED, settings, workers)
    view = {"rollout Chamfer, measured (mm)": 1e3 * compared["summary"]["rollout_chamfer"],
            "rollout Chamfer, null (mm)": 1e3 * compared["null_summary"]["rollout_chamfer"],
            "flagged atlas groups": ", ".join(compared["flagged"]) or "none"}
    measured = probe_measurements(material.model_dump_json(), _measurements(measurements), settings, workers)
    result = diagnose_measurements(material.model_dump_json(), _measurements(measurements), measured, null, settings,
                                   view, parent_run_id=parent_run_id, tracking=tracking)
    return {**result, "compare": compared, "seconds": round(time.perf_counter() - start, 3)}


@flow(name="discover")
def discover(model: str, measurements: str, profile: str = "quick", pushes: int = ESTIMATION_PUSHES, trials: int = 30,
             seed: int = 0, epochs: int | None = None, workers: int | None = None,
             null_objects: int = NULL_PROBE_OBJECTS, control: str | None = None, progress: bool = True) -> dict:
    """compare -> diagnose -> add the effect -> regenerate, retrain -> compare again, as one MLflow parent run.

    The parent run is created through the client and its id passed explicitly to the stages, which log
    their own (child) runs; cached stages appear on the parent as lineage tags naming the runs that made them.
    """
    from adaptigraph.discovery.report import before_after_plot
    from flows.common import cached_call
    from flows.generate import generate
    from flows.models import dataset_ref
    from tasks.models import train_model
    from tasks.tracking import ParentRun, model_ok, results_file, write_json

    start = time.perf_counter()
    name = Path(measurements).name
    with ParentRun(None, f"discover {name}", {"stage": "discover", "measurements": name}) as parent:
        parent_id = parent.run_id
        parent.log_params({"model": model, "measurements": measurements, "profile": profile, "pushes": pushes})
        found = diagnose(model=model, measurements=measurements, pushes=pushes, trials=trials, seed=seed,
                         workers=workers, null_objects=null_objects, control=control, parent_run_id=parent_id)
        before = found["compare"]
        parent.set_tag("lineage.compare_before", before["run_id"])
        parent.set_tag("lineage.diagnose", found["run_id"])
        parent.log_metric("before.rollout_chamfer", before["summary"]["rollout_chamfer"])
        out = {"answer": found["answer"], "verdict": found["verdict"], "unexplained": found["unexplained"],
               "ranking": found["ranking"], "diagnose_report": found["report"],
               "before": {"model_uri": before["model_uri"], **before["summary"], "report": before["report"]},
               "after": None}
        if found["answer"] != "none":
            info = describe_model(before["model_uri"])
            material = info["datasets"][0]["material"]
            added = add_effect(material, found["answer"])
            parent.log_params({"added_effect": found["answer"], "registry": added["registry"]})
            data = generate(material=material, profile=profile, seed=seed, progress=progress)
            # warm-started from the model before: it keeps what that model learned and learns the new input
            train_config, overrides = training_settings(get_material(material), profile, epochs, seed, warm=True)
            overrides = info.get("overrides", overrides)  # the base model's network, so its weights fit
            train_config["threads"] = os.cpu_count() or 1  # one model trains here, not two side by side
            trained, hit = cached_call(train_model, model_ok, datasets=[dataset_ref(data)], variant=info["variant"],
                                       profile=profile, train_config=train_config, overrides=overrides,
                                       progress=progress, init=warm_start_ref(before["model_uri"]))
            parent.set_tag("lineage.train_after", trained["run_id"])
            # the added effect is a property of the rig, shared by every measured object: hold it at the value
            # the diagnosis fitted on all of them; each object's own properties are estimated as before
            known = {found["answer"]: next(r["value"] for r in found["ranking"] if r["effect"] == found["answer"])}
            parent.log_params({f"known.{found['answer']}": known[found["answer"]]})
            after = compare(model=trained["model_uri"], measurements=measurements, pushes=pushes, trials=trials,
                            seed=seed, parent_run_id=parent_id, known=known)
            parent.set_tag("lineage.compare_after", after["run_id"])
            fall = 1.0 - after["summary"]["rollout_chamfer"] / before["summary"]["rollout_chamfer"]
            parent.log_metric("after.rollout_chamfer", after["summary"]["rollout_chamfer"])
            parent.log_metric("error_fall", fall)
            plot = results_file(f"discover-{parent_id[:12]}.png")
            before_after_plot(before, after, found["answer"], plot)
            parent.log_artifact(plot)
            out.update({"added": added, "known": known, "dataset": data["path"], "train": {**trained, "cache_hit": hit},
                        "after": {"model_uri": after["model_uri"], **after["summary"], "report": after["report"],
                                  "estimates": after["estimates"]},
                        "error_fall": fall, "plot": str(plot)})
        else:
            parent.set_tag("outcome", "no declared effect explains the mismatch")
        parent.log_artifact(write_json(out, results_file(f"discover-{parent_id[:12]}.json")))
    return {**out, "run_id": parent_id, "seconds": round(time.perf_counter() - start, 3)}
