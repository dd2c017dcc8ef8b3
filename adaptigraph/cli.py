"""The `adaptigraph` command line: one subcommand per flow; `--json` prints one JSON object on stdout.

Logs and progress go to stderr. Prefect and MLflow are imported only after the embedded defaults are set.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

from adaptigraph.settings import ServerUnreachable, check_servers, configure_environment


class UsageError(ValueError):
    """A bad command-line value; the message is one line."""


def _pair(text: str, what: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise UsageError(f"{what} {text!r}: expected NAME=VALUE")
    return name, value


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise UsageError(f"{what}: {text!r} is not finite")
    return value


def parse_ranges(items: list[str] | None) -> dict[str, tuple[float, float]]:
    """`NAME=LOW:HIGH` items -> {name: (low, high)}."""
    out = {}
    for item in items or []:
        name, value = _pair(item, "--range")
        low, sep, high = value.partition(":")
        if not sep:
            raise UsageError(f"--range {item!r}: expected NAME=LOW:HIGH")
        out[name] = (_number(low, f"--range {name} low"), _number(high, f"--range {name} high"))
    return out


def parse_effects(items: list[str] | None) -> dict[str, float]:
    """`NAME=VALUE` items -> {name: value}."""
    return {name: _number(value, f"--effect {name}") for name, value in map(lambda i: _pair(i, "--effect"), items or [])}



# ---- the embedded Prefect server ---------------------------------------------------------
_SERVER: dict = {"process": None}


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _die_with_parent() -> None:  # in the child, before exec: a SIGKILLed parent takes its server with it
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _start_flows() -> None:
    """Ready the flows: with no Prefect server configured, start this run's own one (the project's
    PREFECT_HOME database, API only, like Prefect's ephemeral mode) as a subprocess and import the flow
    modules while it comes up, instead of one after the other (on 2 cores this takes ~7 s off every
    command). In a process that has already imported Prefect (tests, scripts) its own ephemeral mode
    is left to work as it does."""
    if os.environ.get("PREFECT_API_URL") or "prefect" in sys.modules:
        import flows.sweep
        return
    import subprocess
    import urllib.request

    url = f"http://127.0.0.1:{_free_port()}"
    os.makedirs(os.environ["PREFECT_HOME"], exist_ok=True)
    log = open(os.path.join(os.environ["PREFECT_HOME"], "embedded-server.log"), "ab")
    _SERVER["process"] = subprocess.Popen(
        [sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1", "--port", url.rsplit(":", 1)[1],
         "--no-services", "--no-ui"], stdout=log, stderr=log, stdin=subprocess.DEVNULL,
        env={**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}, preexec_fn=_die_with_parent)
    log.close()
    import atexit

    atexit.register(_stop_server)  # registered before Prefect's own exit handlers, so it runs after them
    os.environ["PREFECT_API_URL"] = f"{url}/api"  # before Prefect is imported: its settings read it then
    import flows.sweep  # noqa: F401 - prefect, mlflow and the tasks, while the server starts
    deadline = time.monotonic() + float(os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90"))
    while True:
        try:
            with urllib.request.urlopen(f"{url}/api/health", timeout=2) as response:
                response.read()
            return
        except OSError:
            if _SERVER["process"].poll() is not None or time.monotonic() > deadline:
                raise ServerUnreachable(f"the embedded Prefect server did not start (log: "
                                        f"{os.environ['PREFECT_HOME']}/embedded-server.log)") from None
            time.sleep(0.2)


def _stop_server() -> None:
    process, _SERVER["process"] = _SERVER["process"], None
    if process is not None and process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10)
        except Exception:  # noqa: BLE001 - TimeoutExpired, or interrupted while waiting
            process.kill()
            process.wait()


# ---- subcommands --------------------------------------------------------------------------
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

    summary = validate_file(args.file)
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
    _start_flows()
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
    from adaptigraph.dynamics.config import VARIANTS
    from registry import resolve

    resolve(args.material, args.profile)  # fail fast, before Prefect starts
    if args.variant not in VARIANTS:
        raise UsageError(f"--variant {args.variant!r}: choose one of {', '.join(VARIANTS)}")
    if args.epochs is not None and args.epochs < 1:
        raise UsageError(f"--epochs {args.epochs}: must be at least 1")
    _start_flows()
    from flows.models import train

    ref = train(material=args.material, profile=args.profile, variant=args.variant, seed=args.seed,
                epochs=args.epochs, progress=not args.no_progress, init_model=args.init_from)
    out = {"model_uri": ref["model_uri"], "run_id": ref["run_id"], "cache_hit": ref["cache_hit"],
           "model_file": ref["path"], "dataset": ref["dataset"]["path"]}
    if not args.json:
        print(f"model: {out['model_uri']} (run {out['run_id']}, {'cache hit' if out['cache_hit'] else 'trained'})",
              file=sys.stderr)
    return out


def _check_seeds(seeds: int) -> None:
    if seeds < 1:
        raise UsageError(f"--seeds: {seeds} is not a positive number of training seeds")


def cmd_evaluate(args: argparse.Namespace) -> dict:
    from adaptigraph.dynamics.io import load_model
    from tasks.tracking import resolve_model

    _check_seeds(args.seeds)
    load_model(resolve_model(args.model))  # fail fast on a bad reference or file, before Prefect starts
    _start_flows()
    from flows.models import evaluate

    result = evaluate(model=args.model, seeds=args.seeds, progress=not args.no_progress)
    print(result["table"], file=sys.stderr)
    print(f"plot: {result['plot']}", file=sys.stderr)
    return {k: result[k] for k in ("methods", "gaps", "seeds", "models", "run_id", "plot", "results", "per_seed_runs")}


def _check_model_and_file(model_ref: str, measurements: str):
    """Fail fast, before Prefect starts: the model resolves, the file follows the spec, materials match."""
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.episodes import validate_file
    from tasks.tracking import resolve_model

    model, _ = load_model(resolve_model(model_ref))
    material = validate_file(measurements)["material"]
    model.config.material(material)
    return model, material


def cmd_estimate(args: argparse.Namespace) -> dict:
    if args.pushes is not None and args.pushes < 1:
        raise UsageError(f"--pushes {args.pushes}: must be at least 1")
    if args.trials is not None and args.trials < 2:
        raise UsageError(f"--trials {args.trials}: must be at least 2")
    _check_model_and_file(args.model, args.measurements)
    _start_flows()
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


def cmd_demo(args: argparse.Namespace) -> dict:
    _check_seeds(args.seeds)
    _start_flows()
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
        if "evaluate" in r:
            methods = r["evaluate"]["methods"]
            print(f"{key}: held-out rollout Chamfer " + ", ".join(
                f"{name} {m['rollout_chamfer'] * 1e3:.1f} mm" for name, m in methods.items()), file=sys.stderr)
        if "estimate" in r:
            print(f"{key}: estimates in {r['estimate']['results']}", file=sys.stderr)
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
    _start_flows()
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
    return _check_model_and_file(args.model, args.measurements)


def cmd_measure(args: argparse.Namespace) -> dict:
    from adaptigraph.discovery.measurements import parse_effect, write_measurements
    from registry import RegistryError, get_material

    material = get_material(args.material)
    effects = {}
    for item in args.effect:
        effects.update(parse_effect(item, material))
    if args.episodes < 1 or args.pushes < 1:
        raise UsageError("--episodes and --pushes must be at least 1")
    speeds = None if args.tool_speed is None else [_number(v, "--tool-speed") for v in args.tool_speed.split(",")]
    if speeds is not None:
        try:
            material = material.pushed_at(speeds)
        except RegistryError as exc:  # the rule is the registry's; the flag is named here
            raise UsageError(f"--tool-speed: {exc}") from None
    path, truth = write_measurements(material, effects, args.episodes, args.pushes, args.seed, args.out,
                                     workers=args.workers or os.cpu_count() or 1,
                                     progress=not args.no_progress)
    if not args.json:
        print(f"measurements: {path} ({args.episodes} episodes x {args.pushes} pushes, hidden: "
              f"{effects or 'none'}); truth: {truth}", file=sys.stderr)
    return {"measurements": str(path), "truth": str(truth), "hidden": effects}


def cmd_compare(args: argparse.Namespace) -> dict:
    model, material = _check_measured(args)
    known = {name: _number(value, f"--known {name}") for name, value in (_pair(k, "--known") for k in args.known or [])}
    if known:
        from adaptigraph.estimation.adapt import known_units

        known_units(model.config.material(material), known)
    _start_flows()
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


def cmd_diagnose(args: argparse.Namespace) -> dict:
    _check_measured(args)
    _start_flows()
    from flows.discovery import diagnose

    r = diagnose(model=args.model, measurements=args.measurements, pushes=args.pushes, trials=args.trials,
                 seed=args.seed, workers=args.workers, null_objects=args.null_objects)
    print("missing effect: " + (r["answer"] if r["answer"] != "none" else "none of the declared effects explains it"),
          file=sys.stderr)
    for row in r["ranking"]:
        print(f"  {row['effect']:15s} score {row['score']:+.3f}  interval [{row['interval'][0]:+.3f}, "
              f"{row['interval'][1]:+.3f}]  fitted value {row['value']:.4g}"
              f"{'  (clears the null)' if row['clears_null'] else ''}", file=sys.stderr)
    for c in r["confusions"]:
        print(f"  cannot tell {c['a']} from {c['b']} (|cos| {c['cos']:.2f}); {c['separate_by']}", file=sys.stderr)
    print(f"report: {r['report']} (MLflow run {r['run_id']})", file=sys.stderr)
    return {"answer": r["answer"], "ranking": r["ranking"], "confusions": r["confusions"], "report": r["report"],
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
    _check_measured(args)
    _start_flows()
    from flows.discovery import discover

    r = discover(model=args.model, measurements=args.measurements, profile=args.profile, pushes=args.pushes,
                 trials=args.trials, seed=args.seed, epochs=args.epochs, workers=args.workers,
                 null_objects=args.null_objects)
    print(f"missing effect: {r['answer']}", file=sys.stderr)
    if r["after"]:
        print(f"measurement rollout Chamfer: {r['before']['rollout_chamfer'] * 1e3:.1f} mm before, "
              f"{r['after']['rollout_chamfer'] * 1e3:.1f} mm after adding {r['answer']} "
              f"({r['error_fall']:+.0%} fall); plot: {r['plot']}", file=sys.stderr)
    print(f"MLflow parent run {r['run_id']}", file=sys.stderr)
    return r


# ---- parser -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="adaptigraph", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, fn: Callable, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
        p.set_defaults(fn=fn)
        return p

    p = add("registry", cmd_registry, "list materials with their properties, effects and profiles")
    p.add_argument("--registry", help="registry YAML file (default: $ADAPTIGRAPH_REGISTRY or the packaged one)")
    p = add("validate", cmd_validate, "check an episode file against the format spec")
    p.add_argument("file")
    p = add("generate", cmd_generate, "simulate a data set (cached: reruns with the same inputs are free)")
    p.add_argument("--material", required=True)
    p.add_argument("--profile", default="quick", help="data profile from the registry (tiny|quick|paper)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="folder for the data set (default: $ADAPTIGRAPH_HOME/data/datasets)")
    p.add_argument("--range", action="append", metavar="NAME=LOW:HIGH", help="override a sampling range")
    p.add_argument("--effect", action="append", metavar="NAME=VALUE", help="set an effect away from its default")
    p.add_argument("--workers", type=int, help="simulation processes (default: one per core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p = add("train", cmd_train, "train a model variant on a material's data (cached; registered in MLflow)")
    p.add_argument("--material", required=True)
    p.add_argument("--profile", default="quick", help="data profile, also choosing the training budget")
    p.add_argument("--variant", default="ours", help="ours | separate_gnn | unified_gnn")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int, help="override the profile's training epochs")
    p.add_argument("--init-from", metavar="MODEL",
                   help="warm-start from this model (after add-effect: the model before; fewer epochs)")
    p.add_argument("--no-progress", action="store_true")
    p = add("evaluate", cmd_evaluate, "compare a model with the baselines on held-out objects, over training seeds")
    p.add_argument("--model", required=True, help="models:/NAME/VERSION, models:/NAME@ALIAS, or a model file")
    p.add_argument("--seeds", type=int, default=3,
                   help="training seeds (the model's and the next ones; ours is retrained at those; default 3)")
    p.add_argument("--no-progress", action="store_true")
    p = add("estimate", cmd_estimate, "estimate each object's physical properties from its recorded pushes")
    p.add_argument("--model", required=True, help="models:/NAME/VERSION, models:/NAME@ALIAS, or a model file")
    p.add_argument("--measurements", required=True, help="an episode file (properties may be absent)")
    p.add_argument("--pushes", type=int, help="estimate from the first K pushes of each episode (default: all)")
    p.add_argument("--trials", type=int, help="objective evaluations per object (default 50)")
    p.add_argument("--seed", type=int, default=0)
    p = add("measure", cmd_measure, "simulate measurements with a hidden effect (truth in FILE.truth.json)")
    p.add_argument("--material", required=True)
    p.add_argument("--effect", action="append", required=True, metavar="NAME=VALUE|none",
                   help="the hidden effect (repeatable), or none for a control")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--pushes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tool-speed", metavar="V[,V...]",
                   help="m/s of the pushes (default: the registry's); several, comma-separated: each episode's "
                        "pushes cycle through them (e.g. 0.1,0.3: slow and fast pushes tell drag from friction)")
    p.add_argument("--workers", type=int)
    p.add_argument("--out", required=True)
    p.add_argument("--no-progress", action="store_true")

    def measured(p):
        p.add_argument("--model", required=True, help="models:/NAME/VERSION, models:/NAME@ALIAS, or a model file")
        p.add_argument("--measurements", required=True, help="an episode file (properties may be absent)")
        p.add_argument("--pushes", type=int, default=2, help="estimate φ from each episode's first K pushes")
        p.add_argument("--trials", type=int, default=30, help="estimation trials per object")
        p.add_argument("--seed", type=int, default=0)

    p = add("compare", cmd_compare, "compare a model with measurements: errors vs the null, residual atlas, report")
    measured(p)
    p.add_argument("--known", action="append", metavar="NAME=VALUE",
                   help="hold a property at a known value (registry units) instead of estimating it per object")
    p = add("diagnose", cmd_diagnose, "rank the material's declared effects by how much of the mismatch each explains")
    measured(p)
    p.add_argument("--workers", type=int, help="simulation processes (default: one per core)")
    p.add_argument("--null-objects", type=int, default=6,
                   help="simulated objects without a hidden effect for the physics null (cached)")
    p = add("add-effect", cmd_add_effect, "promote a declared effect to a property (edits the project registry)")
    p.add_argument("--material", required=True)
    p.add_argument("--effect", required=True)
    p = add("discover", cmd_discover, "compare, diagnose, add the effect, retrain, compare again (one MLflow run)")
    measured(p)
    p.add_argument("--profile", default="quick", help="data profile for the retrained model")
    p.add_argument("--epochs", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--null-objects", type=int, default=6)
    p = add("sweep", cmd_sweep, "every stage of an experiment spec, for every material and seed (cached stages reused)")
    p.add_argument("--spec", required=True, help="an experiment spec (YAML), e.g. experiments/quick.yaml")
    p.add_argument("--refresh", action="append", metavar="STAGE", help="rerun STAGE and what depends on it")
    p = add("run", cmd_sweep, "one stage of an experiment spec; its upstream stages come from the cache")
    p.add_argument("stage", choices=["generate", "train", "evaluate", "estimate", "discover"])
    p.add_argument("--spec", required=True, help="an experiment spec (YAML)")
    p.add_argument("--refresh", action="append", metavar="STAGE", help="rerun STAGE and what depends on it")
    p = add("runs", cmd_runs, "MLflow runs: compare two runs' settings and metrics (printed and plotted)")
    p.add_argument("action", choices=["compare"])
    p.add_argument("run_a", metavar="RUN_A")
    p.add_argument("run_b", metavar="RUN_B")
    p = add("demo", cmd_demo, "the main job on embedded defaults: quick rope data, model, comparison table")
    p.add_argument("--material", default="rope")
    p.add_argument("--profile", default="quick")
    p.add_argument("--seed", type=int, default=0, help="data seed, also the first training seed")
    p.add_argument("--seeds", type=int, default=3, help="training seeds of the comparison (default 3)")
    return parser


def _known_errors() -> tuple[type[BaseException], ...]:
    from adaptigraph.dynamics.config import ModelInputError
    from adaptigraph.dynamics.io import ModelFileError
    from adaptigraph.dynamics.train import TrainingDiverged
    from adaptigraph.episodes import EpisodeFormatError
    from adaptigraph.experiment import SpecError
    from adaptigraph.settings import ServerUnreachable
    from registry import RegistryError

    known = [UsageError, RegistryError, EpisodeFormatError, FileNotFoundError, ModelFileError, TrainingDiverged,
             ModelInputError, SpecError, ServerUnreachable]
    if "tasks.runs" in sys.modules:
        known.append(sys.modules["tasks.runs"].RunLookupError)
    if "tasks.tracking" in sys.modules:
        known.append(sys.modules["tasks.tracking"].ModelReferenceError)
    return tuple(known)


GRACE = 30.0  # s after Ctrl-C or kill before worker threads (a training, say) are cut off
_RESULT = {"fd": None, "lock": threading.Lock(), "interrupted": False}  # where --json writes its object, once


def _emit(payload: dict) -> None:
    with _RESULT["lock"]:
        if _RESULT["fd"] is not None:
            os.write(_RESULT["fd"], (json.dumps(payload, sort_keys=True) + "\n").encode())
            os.close(_RESULT["fd"])
            _RESULT["fd"] = None


def _hard_exit(code: int) -> None:
    _emit({"error": "interrupted"})
    os._exit(code)


def _terminate(signum, frame):
    """Unwind like Ctrl-C (temporary files are removed); then end the process even if threads still run.

    Nothing is lost by the hard exit: every file is written atomically and training checkpoints each epoch.
    """
    if _RESULT["interrupted"]:  # Prefect re-sends SIGTERM to us after its own handler: unwind only once
        return
    _RESULT["interrupted"] = True
    timer = threading.Timer(GRACE, _hard_exit, args=(128 + signum,))
    timer.daemon = True
    timer.start()
    raise KeyboardInterrupt


def _interruptions() -> tuple[type[BaseException], ...]:
    """Ctrl-C, and Prefect's TerminationSignal (what SIGTERM becomes inside a flow run)."""
    found: list[type[BaseException]] = [KeyboardInterrupt]
    exceptions = sys.modules.get("prefect.exceptions")
    if exceptions is not None and hasattr(exceptions, "TerminationSignal"):
        found.append(exceptions.TerminationSignal)
    return tuple(found)


def main(argv: list[str] | None = None) -> int:
    started = time.perf_counter()
    args = build_parser().parse_args(argv)
    configure_environment()
    signal.signal(signal.SIGTERM, _terminate)  # `kill` unwinds like Ctrl-C: temporary files are removed
    signal.signal(signal.SIGINT, _terminate)
    # In --json mode everything but the result (Prefect and taichi logs, subprocess output) goes to stderr.
    saved_stdout = None
    if args.json:
        sys.stdout.flush()
        _RESULT["fd"], saved_stdout = os.dup(1), os.dup(1)
        os.dup2(2, 1)
    code, payload = 0, None
    try:
        with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
            if args.command not in ("registry", "validate"):
                check_servers()
            payload = args.fn(args)
        payload["seconds"] = round(time.perf_counter() - started, 3)
    except _known_errors() as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"adaptigraph {args.command}: error: {message}", file=sys.stderr)
        code, payload = 2, {"error": message}
    except BaseException as exc:
        # a library may turn the KeyboardInterrupt our signal handler raised into its own error (taichi's
        # import says "initialization failed"): after a signal, whatever unwinds is the interruption
        if not isinstance(exc, _interruptions()) and not _RESULT["interrupted"]:
            raise
        _RESULT["interrupted"] = True
        print(f"adaptigraph {args.command}: interrupted; nothing partial was kept", file=sys.stderr)
        code, payload = 130, {"error": "interrupted"}
    _emit(payload)
    if saved_stdout is not None:  # called in-process (tests, scripts): give the caller its stdout back
        sys.stdout.flush()
        os.dup2(saved_stdout, 1)
        os.close(saved_stdout)
    return code


if __name__ == "__main__":
    sys.exit(main())
