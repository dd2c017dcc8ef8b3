"""The argument parser: every subcommand, its options and their help."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from cli.commands import (cmd_add_effect, cmd_compare, cmd_demo, cmd_diagnose, cmd_discover, cmd_estimate,
                          cmd_evaluate, cmd_generate, cmd_measure, cmd_plan, cmd_registry, cmd_runs, cmd_sweep,
                          cmd_train, cmd_validate)

DESCRIPTION = "the AdaptiGraph experiment orchestrator: one subcommand per flow; --json prints one JSON object"

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="adaptigraph", description=DESCRIPTION)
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
    p.add_argument("--material", required=True, help="a material, or several (rope,box): one model over all")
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
    p = add("plan", cmd_plan, "closed-loop MPPI planning: estimate each object's φ from a few pushes, then push it "
            "to a target with the adapted model, the unadapted one and the true φ")
    p.add_argument("--model", required=True, help="models:/NAME/VERSION, models:/NAME@ALIAS, or a model file")
    p.add_argument("--material", help="the object's material (default: the model's, when it knows one)")
    p.add_argument("--task", required=True, help="a task the registry declares for the material (adaptigraph registry)")
    p.add_argument("--episodes", type=int, default=20, help="objects, each with its own target (default 20)")
    p.add_argument("--seed", type=int, default=0, help="episode i's object and target come from seed + i")
    p.add_argument("--samples", type=int, help="pushes per MPPI iteration (default 128)")
    p.add_argument("--steps", type=int, help="pushes at most per episode (default 10)")
    p.add_argument("--interactions", type=int, help="curiosity pushes φ is estimated from (default 3)")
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
    p.add_argument("--simulator", help="the engine that records (default: the material's own); another, e.g. "
                   "pymunk_rope, makes measurements with model mismatch, as from a rig")
    p.add_argument("--frame-rate", type=float, metavar="HZ", help="frames per second (default: the registry's)")
    p.add_argument("--particles", type=int, metavar="N",
                   help="particles simulated (default: the registry's; another spacing is another discretization)")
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
    p.add_argument("--control", metavar="FILE",
                   help="a control recording (objects on the same rig, nothing changed): the null is its probe, "
                        "which carries the rig's mismatch, instead of simulated objects")
    p = add("add-effect", cmd_add_effect, "promote a declared effect to a property (edits the project registry)")
    p.add_argument("--material", required=True)
    p.add_argument("--effect", required=True)
    p = add("discover", cmd_discover, "compare, diagnose, add the effect, retrain, compare again (one MLflow run)")
    measured(p)
    p.add_argument("--profile", default="quick", help="data profile for the retrained model")
    p.add_argument("--epochs", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--null-objects", type=int, default=6)
    p.add_argument("--control", metavar="FILE", help="a control recording for the null (see diagnose)")
    p = add("sweep", cmd_sweep, "every stage of an experiment spec, for every material and seed (cached stages reused)")
    p.add_argument("--spec", required=True, help="an experiment spec (YAML), e.g. experiments/quick.yaml")
    p.add_argument("--refresh", action="append", metavar="STAGE", help="rerun STAGE and what depends on it")
    p = add("run", cmd_sweep, "one stage of an experiment spec; its upstream stages come from the cache")
    p.add_argument("stage", choices=["generate", "train", "evaluate", "estimate", "discover", "plan"])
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
