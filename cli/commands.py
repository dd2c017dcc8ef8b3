"""One function per subcommand: check the arguments, run the flow, print a summary on stderr, return a dict.

Flows are imported inside each function, after the embedded defaults are set (cli.main does that first).
"""

from __future__ import annotations

import argparse
import os
import sys

from cli.servers import start_flows
from cli.values import UsageError, parse_effects, parse_number, parse_pair, parse_ranges

def cmd_registry(args: argparse.Namespace) -> dict:
    from registry import load_registry

    registry = load_registry(args.registry)
    out = {"materials": {name: m.model_dump(mode="json") for name, m in registry.materials.items()}}
    if not args.json:
        for name, m in registry.materials.items():
            print(f"{name}: {m.description}  [simulator {m.simulator}, tool {m.tool.kind}]", file=sys.stderr)
            for label, table in (("property", m.properties), ("geometry", m.geometry)):
                for pname, q in table.items():
                    print(f"  {label:9s} {pname:15s} {q.unit:8s} range {list(q.range)} ({q.sampling}), "
                          f"bounds {list(q.bounds)}  {q.description}", file=sys.stderr)
            for ename, e in m.effects.items():
                print(f"  effect    {ename:15s} {e.unit:8s} default {e.default}, range {list(e.range)}  "
                      f"{e.description}", file=sys.stderr)
            print("  profiles  " + ", ".join(f"{p} ({v.episodes}x{v.pushes})" for p, v in m.profiles.items()),
                  file=sys.stderr)
    return out


def cmd_validate(args: argparse.Namespace) -> dict:
    from adaptigraph.episodes import validate_file
    from registry import load_registry

    from sim import check_file

    summary = validate_file(args.file)
    check_file(args.file)  # what the material's simulator records: e.g. a box's corners
    summary["registered_material"] = summary["material"] in load_registry().materials
    if not args.json:
        print(f"{args.file}: valid ({summary['material']}, {summary['episodes']} episodes, "
              f"{summary['pushes']} pushes, {summary['frames']} frames)", file=sys.stderr)
        if not summary["registered_material"]:
            print(f"note: material {summary['material']!r} is not declared in the registry", file=sys.stderr)
    return summary


def cmd_generate(args: argparse.Namespace) -> dict:
    from registry import resolve

    ranges, effects = parse_ranges(args.range) or None, parse_effects(args.effect) or None
    resolve(args.material, args.profile, ranges, effects)  # fail fast, before Prefect starts
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    start_flows()
    from flows.generate import generate

    ref = generate(material=args.material, profile=args.profile, seed=args.seed, out=args.out,
                   ranges=ranges, effects=effects, workers=args.workers, progress=not args.no_progress)
    out = {"dataset": ref["path"], "sha256": ref["sha256"], "size": ref["size"], "episodes": ref["episodes"],
           "cache_hit": ref["cache_hit"]}
    if not args.json:
        print(f"dataset: {out['dataset']} ({out['episodes']} episodes, "
              f"{'cache hit' if out['cache_hit'] else 'generated'})", file=sys.stderr)
    return out


def cmd_train(args: argparse.Namespace) -> dict:
    from adaptigraph.dynamics.config import VARIANTS, joint_training_settings
    from registry import get_material, material_list, resolve

    materials = material_list(args.material)  # fail fast, before Prefect starts
    for m in materials:
        resolve(m, args.profile)
    joint_training_settings([get_material(m) for m in materials], args.profile, args.epochs, args.seed)
    if args.variant not in VARIANTS:
        raise UsageError(f"--variant {args.variant!r}: choose one of {', '.join(VARIANTS)}")
    if args.epochs is not None and args.epochs < 1:
        raise UsageError(f"--epochs {args.epochs}: must be at least 1")
    if args.init_from:
        _check_model(args.init_from)
    start_flows()
    from flows.models import train

    ref = train(material=args.material, profile=args.profile, variant=args.variant, seed=args.seed,
                epochs=args.epochs, progress=not args.no_progress, init_model=args.init_from)
    out = {"model_uri": ref["model_uri"], "run_id": ref["run_id"], "cache_hit": ref["cache_hit"],
           "model_file": ref["path"], "dataset": ref["dataset"]["path"]}
    if not args.json:
        print(f"model: {out['model_uri']} (run {out['run_id']}, {'cache hit' if out['cache_hit'] else 'trained'})",
              file=sys.stderr)
    return out


def _check_model(model_ref: str):
    """Fail fast on a bad model reference or file, before Prefect starts; returns the model."""
    from adaptigraph.dynamics.io import load_model
    from tasks.tracking import resolve_model

    return load_model(resolve_model(model_ref))[0]


def _check_seeds(seeds: int) -> None:
    if seeds < 1:
        raise UsageError(f"--seeds: {seeds} is not a positive number of training seeds")


def cmd_evaluate(args: argparse.Namespace) -> dict:
    _check_seeds(args.seeds)
    _check_model(args.model)
    start_flows()
    from flows.models import evaluate

    result = evaluate(model=args.model, seeds=args.seeds, progress=not args.no_progress)
    print(result["table"], file=sys.stderr)
    keys = ("methods", "gaps", "seeds", "models", "run_id", "plot", "results", "per_seed_runs")
    if "materials" in result:  # a model of several materials: one comparison per material
        for material, r in result["materials"].items():
            print(f"plot ({material}): {r['plot']}", file=sys.stderr)
        return {"materials": {m: {k: r[k] for k in keys} for m, r in result["materials"].items()},
                "seeds": result["seeds"], "models": result["models"]}
    print(f"plot: {result['plot']}", file=sys.stderr)
    return {k: result[k] for k in keys}


def _check_model_and_file(model_ref: str, measurements: str):
    """Fail fast, before Prefect starts: the model resolves, the file follows the spec, materials match."""
    from adaptigraph.episodes import validate_file

    from sim import check_file

    model = _check_model(model_ref)
    material = validate_file(measurements)["material"]
    check_file(measurements)
    model.config.material(material)
    return model, material


def cmd_estimate(args: argparse.Namespace) -> dict:
    if args.pushes is not None and args.pushes < 1:
        raise UsageError(f"--pushes {args.pushes}: must be at least 1")
    if args.trials is not None and args.trials < 2:
        raise UsageError(f"--trials {args.trials}: must be at least 2")
    _check_model_and_file(args.model, args.measurements)
    start_flows()
    from flows.estimation import estimate

    result = estimate(model=args.model, measurements=args.measurements, pushes=args.pushes, trials=args.trials,
                      seed=args.seed)
    keys = ("phi", "phi_normalized", "std", "error_before", "error_after", "outside_training_range",
            "at_domain_edge", "truth")
    estimates = {name: {k: e[k] for k in keys} for name, e in result["estimates"].items()}
    for name, e in estimates.items():
        flag = "  OUTSIDE what the model was trained on" if e["outside_training_range"] else ""
        edge = " (at the edge of the searched domain)" if e["at_domain_edge"] else ""
        truth = f"  true {e['truth']}" if e["truth"] else ""
        print(f"{name}: {e['phi']} ± {e['std']} (normalized){truth}; error {e['error_before'] * 1e3:.1f} -> "
              f"{e['error_after'] * 1e3:.1f} mm{flag}{edge}", file=sys.stderr)
    print(f"results: {result['results']} (MLflow run {result['run_id']})", file=sys.stderr)
    return {"estimates": estimates, "run_id": result["run_id"], "results": result["results"],
            "model_uri": result["model_uri"]}


def cmd_plan(args: argparse.Namespace) -> dict:
    from adaptigraph.planning.tasks import task_of
    from registry import get_material

    for name, value, least in (("--episodes", args.episodes, 1), ("--samples", args.samples, 2),
                               ("--steps", args.steps, 1), ("--interactions", args.interactions, 0)):
        if value is not None and value < least:
            raise UsageError(f"{name} {value}: must be at least {least}")
    model = _check_model(args.model)
    trained = [m.name for m in model.config.materials]
    material = args.material or (trained[0] if len(trained) == 1 else None)
    if material is None:
        raise UsageError(f"--material: the model knows {', '.join(trained)}; name one")
    if material not in trained:
        raise UsageError(f"--material {material}: the model was trained on {', '.join(trained)}, not {material}")
    task_of(get_material(material), args.task)  # an unknown task: the material's tasks, in one line
    start_flows()
    from flows.planning import plan

    result = plan(model=args.model, material=material, task=args.task, episodes=args.episodes, seed=args.seed,
                  samples=args.samples, steps=args.steps, interactions=args.interactions)
    methods = {m: {k: s[k] for k in ("success_rate", "median_final_error", "errors_by_step")}
               for m, s in result["summary"].items()}
    for m, s in methods.items():
        print(f"{m}: success {s['success_rate']:.0%} at {result['threshold']:g}, median final error "
              f"{s['median_final_error']:.3g}", file=sys.stderr)
    print(f"results: {result['results']} (MLflow run {result['run_id']})", file=sys.stderr)
    return {"task": args.task, "material": material, "threshold": result["threshold"], "methods": methods,
            "episodes": args.episodes, "run_id": result["run_id"], "results": result["results"],
            "model_uri": result["model_uri"], "cache_hit": result["cache_hit"]}


def cmd_demo(args: argparse.Namespace) -> dict:
    _check_seeds(args.seeds)
    start_flows()
    from flows.models import demo

    result = demo(material=args.material, profile=args.profile, seed=args.seed, seeds=args.seeds, progress=True)
    data, model, evaluation = result["generate"], result["train"], result["evaluate"]
    print(f"dataset: {data['path']}", file=sys.stderr)
    print(f"model: {model['model_uri']} (run {model['run_id']})", file=sys.stderr)
    print(evaluation["table"], file=sys.stderr)
    print(f"plot: {evaluation['plot']}", file=sys.stderr)
    estimates = result["estimate"]["estimates"]
    print(f"properties of {len(estimates)} held-out objects, estimated from their first pushes:", file=sys.stderr)
    for name, e in estimates.items():
        for prop, value in e["phi"].items():
            print(f"  {name} {prop}: true {e['truth'][prop]:.3g}, estimated {value:.3g}; rollout Chamfer on the "
                  f"other pushes {e['error_before'] * 1e3:.1f} -> {e['error_after'] * 1e3:.1f} mm", file=sys.stderr)
    return {"generate": {"dataset": data["path"], "sha256": data["sha256"], "episodes": data["episodes"],
                         "cache_hit": data["cache_hit"]},
            "train": {"model_uri": model["model_uri"], "run_id": model["run_id"], "cache_hit": model["cache_hit"]},
            "evaluate": {k: evaluation[k] for k in ("methods", "gaps", "seeds", "models", "run_id", "plot", "results")},
            "estimate": {"estimates": estimates, "run_id": result["estimate"]["run_id"]}}


def _spec_and_refresh(args: argparse.Namespace):
    from adaptigraph.experiment import load_spec

    spec = load_spec(args.spec)  # rejected before Prefect starts, naming the key
    return spec, list(dict.fromkeys(args.refresh or []))


def _print_sweep(result: dict) -> None:
    for key, r in result["results"].items():
        if "evaluate" in r:  # one result, or one per material (a model over several)
            per = r["evaluate"] if "methods" not in r["evaluate"] else {"": r["evaluate"]}
            for material, e in per.items():
                print(f"{key}{' ' + material if material else ''}: held-out rollout Chamfer " + ", ".join(
                    f"{name} {m['rollout_chamfer'] * 1e3:.1f} mm" for name, m in e["methods"].items()), file=sys.stderr)
        if "estimate" in r:
            per = r["estimate"] if "results" not in r["estimate"] else {"": r["estimate"]}
            for material, e in per.items():
                print(f"{key}{' ' + material if material else ''}: estimates in {e['results']}", file=sys.stderr)
    print(f"executed: {', '.join(result['executed']) or 'nothing'}; cached: {', '.join(result['cached']) or 'nothing'}",
          file=sys.stderr)
    print(f"MLflow experiment {result['experiment']}, parent run {result['run_id']}", file=sys.stderr)


def _sweep_payload(result: dict) -> dict:
    keep = ("experiment", "run_id", "stages", "refresh", "executed", "cached", "champions", "results")
    return {k: result[k] for k in keep if k in result}


def cmd_sweep(args: argparse.Namespace) -> dict:
    """`sweep` runs the spec's stages; `run STAGE` that stage and what it needs (from the cache)."""
    from adaptigraph.experiment import upstream_of

    spec, refresh = _spec_and_refresh(args)
    start_flows()
    from flows.sweep import run_spec

    stages = upstream_of(args.stage) if args.command == "run" else list(spec.stages)
    result = run_spec(spec, stages, refresh)
    _print_sweep(result)
    return _sweep_payload(result)


def cmd_runs(args: argparse.Namespace) -> dict:
    from tasks.runs import compare_runs, format_comparison, plot_comparison
    from tasks.tracking import results_file

    result = compare_runs(args.run_a, args.run_b)
    plot = plot_comparison(result, results_file(f"runs-{args.run_a[:8]}-{args.run_b[:8]}.png"))
    print(format_comparison(result), file=sys.stderr if args.json else sys.stdout)
    print(f"plot: {plot}", file=sys.stderr)
    return {**result, "plot": str(plot)}


def _check_measured(args: argparse.Namespace):
    """The arguments of compare/diagnose/discover, checked before Prefect starts -> (model, material)."""
    if args.pushes < 1:
        raise UsageError(f"--pushes {args.pushes}: must be at least 1")
    if args.trials < 2:
        raise UsageError(f"--trials {args.trials}: must be at least 2")
    if getattr(args, "null_objects", 2) < 2:
        raise UsageError(f"--null-objects {args.null_objects}: must be at least 2")
    model, material = _check_model_and_file(args.model, args.measurements)
    if getattr(args, "control", None):
        from adaptigraph.episodes import validate_file

        from sim import check_file

        other = validate_file(args.control)["material"]
        if other != material:
            raise UsageError(f"--control {args.control}: a recording of {other!r}, the measurements are of {material!r}")
        check_file(args.control)
    return model, material


def cmd_measure(args: argparse.Namespace) -> dict:
    from adaptigraph.discovery.measurements import parse_effect, write_measurements
    from registry import RegistryError, get_material

    material = get_material(args.material)
    effects = {}
    for item in args.effect:
        effects.update(parse_effect(item, material))
    if args.episodes < 1 or args.pushes < 1:
        raise UsageError("--episodes and --pushes must be at least 1")
    speeds = None if args.tool_speed is None else [parse_number(v, "--tool-speed") for v in args.tool_speed.split(",")]
    if speeds is not None:
        try:
            material = material.pushed_at(speeds)
        except RegistryError as exc:  # the rule is the registry's; the flag is named here
            raise UsageError(f"--tool-speed: {exc}") from None
    from sim import SCENES

    if args.simulator is not None and args.simulator not in SCENES:
        raise UsageError(f"--simulator {args.simulator!r}: not a registered simulator ({', '.join(sorted(SCENES))})")
    try:
        material = material.recorded_by(args.simulator, args.frame_rate, args.particles)
    except RegistryError as exc:
        raise UsageError(f"--frame-rate/--particles: {exc}") from None
    path, truth = write_measurements(material, effects, args.episodes, args.pushes, args.seed, args.out,
                                     workers=args.workers or os.cpu_count() or 1,
                                     progress=not args.no_progress)
    if not args.json:
        print(f"measurements: {path} ({args.episodes} episodes x {args.pushes} pushes, hidden: "
              f"{effects or 'none'}); truth: {truth}", file=sys.stderr)
    return {"measurements": str(path), "truth": str(truth), "hidden": effects}


def cmd_compare(args: argparse.Namespace) -> dict:
    model, material = _check_measured(args)
    known = {name: parse_number(value, f"--known {name}") for name, value in (parse_pair(k, "--known") for k in args.known or [])}
    if known:
        from adaptigraph.estimation.adapt import known_units

        known_units(model.config.material(material), known)
    start_flows()
    from flows.discovery import compare

    r = compare(model=args.model, measurements=args.measurements, pushes=args.pushes, trials=args.trials,
                seed=args.seed, known=known or None)
    s, n = r["summary"], r["null_summary"]
    print(f"rollout Chamfer on the predicted pushes: {s['rollout_chamfer'] * 1e3:.1f} mm (null, the model's own test "
          f"data: {n['rollout_chamfer'] * 1e3:.1f} mm); one-step RMS {s['one_step_rms'] * 1e3:.2f} mm "
          f"(null {n['one_step_rms'] * 1e3:.2f} mm)", file=sys.stderr)
    print("where it fails: " + ("; ".join(r["flagged"]) or "no atlas group stands out from the null"), file=sys.stderr)
    print(f"report: {r['report']} (MLflow run {r['run_id']})", file=sys.stderr)
    return {k: r[k] for k in ("summary", "null_summary", "flagged", "estimates", "report", "results", "run_id",
                              "model_uri", "correspondence")}


def _check_replayable(measurements: str) -> None:
    """diagnose and discover replay recorded pushes in the material's simulator: it must rebuild an object
    from a recorded frame (`sim.scene.Replayable`), checked before the model is loaded or Prefect starts."""
    from adaptigraph.episodes import validate_file
    from registry import load_registry
    from sim import scene_class

    name = validate_file(measurements)["material"]
    material = load_registry().materials.get(name)  # undeclared: _check_measured names the mismatch
    if material is not None and not hasattr(scene_class(material), "place"):
        raise UsageError(f"{measurements}: {name}'s simulator {material.simulator!r} cannot rebuild an object from a "
                         f"recorded frame (no place), so its pushes cannot be replayed for the physics probe; "
                         f"compare works without it")


def cmd_diagnose(args: argparse.Namespace) -> dict:
    _check_replayable(args.measurements)
    _check_measured(args)
    start_flows()
    from flows.discovery import diagnose

    r = diagnose(model=args.model, measurements=args.measurements, pushes=args.pushes, trials=args.trials,
                 seed=args.seed, workers=args.workers, null_objects=args.null_objects, control=args.control)
    left = r["unexplained"]
    print(f"{r['verdict']}; left unexplained {left['mm']:.2f} mm of {left['base_mm']:.2f} mm replay error "
          f"(null: {left['null_mm']:.2f} mm, {r['null']})", file=sys.stderr)
    for reason in r["reasons"]:
        print(f"  {reason}", file=sys.stderr)
    for row in r["ranking"]:
        print(f"  {row['effect']:15s} score {row['score']:+.3f}  interval [{row['interval'][0]:+.3f}, "
              f"{row['interval'][1]:+.3f}]  fitted value {row['value']:.4g} (between {row['bracket'][0]:.4g} and "
              f"{row['bracket'][1]:.4g})"
              f"{'  (at the end of the range searched)' if row['at_range_end'] else ''}"
              f"{'  (beyond its declared range)' if row['beyond_declared'] and not row['at_range_end'] else ''}"
              f"{'  (clears the null)' if row['clears_null'] else ''}"
              f"{'  (not carried over from object to object)' if row['clears_null'] and not row['consistent'] else ''}",
              file=sys.stderr)
    for c in r["confusions"]:
        print(f"  cannot tell {c['a']} from {c['b']} (|cos| {c['cos']:.2f}); {c['separate_by']}", file=sys.stderr)
    print(f"report: {r['report']} (MLflow run {r['run_id']})", file=sys.stderr)
    return {"answer": r["answer"], "verdict": r["verdict"], "unexplained": r["unexplained"], "reasons": r["reasons"],
            "null": r["null"], "ranking": r["ranking"], "confusions": r["confusions"], "report": r["report"],
            "run_id": r["run_id"], "compare_report": r["compare"]["report"]}


def cmd_add_effect(args: argparse.Namespace) -> dict:
    from tasks.discovery import add_effect

    out = add_effect.fn(args.material, args.effect)  # a file edit: no flow, no server needed
    if not args.json:
        print(f"{args.material}: {args.effect} is now a property ({', '.join(out['properties'])}); registry: "
              f"{out['registry']}. Rerun generate/train/compare: only stages whose inputs changed rerun.",
              file=sys.stderr)
    return out


def cmd_discover(args: argparse.Namespace) -> dict:
    _check_replayable(args.measurements)
    _check_measured(args)
    start_flows()
    from flows.discovery import discover

    r = discover(model=args.model, measurements=args.measurements, profile=args.profile, pushes=args.pushes,
                 trials=args.trials, seed=args.seed, epochs=args.epochs, workers=args.workers,
                 null_objects=args.null_objects, control=args.control)
    print(f"{r['verdict']}; left unexplained {r['unexplained']['mm']:.2f} mm", file=sys.stderr)
    if r["after"]:
        print(f"measurement rollout Chamfer: {r['before']['rollout_chamfer'] * 1e3:.1f} mm before, "
              f"{r['after']['rollout_chamfer'] * 1e3:.1f} mm after adding {r['answer']} "
              f"({r['error_fall']:+.0%} fall); plot: {r['plot']}", file=sys.stderr)
    print(f"MLflow parent run {r['run_id']}", file=sys.stderr)
    return r
