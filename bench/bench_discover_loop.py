"""Benchmark: the whole discover loop at a profile, against an oracle trained with the hidden effect known.

    python bench/bench_discover_loop.py --model REF --effect NAME=VALUE [--profile quick] [--episodes 8] [--seed-base 424242]
                                        [--oracle MODEL] [--simulator NAME [--control-episodes 8]]

Simulates measurements with the hidden effect, runs `discover` (compare -> diagnose -> add -> regenerate,
retrain -> compare) with the registry edit going to a temporary copy, trains the oracle (warm-started
from the same base model for the same epochs as the model after adding, on data with the effect fixed
at its true value: the same total training budget) and compares it with the same
measurements. Prints the answer, the measurement rollout Chamfer before / after / oracle, the share of
the gap to the oracle that adding the effect closed (target >= 50%), and the loop's wall time (target
<= 20 min at quick).

A mismatched source (`--simulator pymunk_rope`): the measurements are recorded by another engine than the
one the model was trained on, as a rig's are, and so is a control recording of the same source with no
hidden effect (data seed SEED + 1), which `discover --control` takes as the null. The oracle is trained
on the model's own simulator with the effect at its true value: what the loop can reach at best.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--effect", required=True, help="the hidden effect, NAME=VALUE (a declared effect)")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--pushes", type=int, default=5)
    parser.add_argument("--estimate-pushes", type=int, default=2)
    parser.add_argument("--seed-base", "--seed", dest="seed", type=int, default=424242,
                        help="the measurements' data seed")
    parser.add_argument("--oracle", help="an oracle model trained before (same profile, effect fixed at its value)")
    parser.add_argument("--simulator", help="record the measurements (and a control recording) with this engine")
    parser.add_argument("--control-episodes", type=int, default=8, help="objects of the control recording")
    args = parser.parse_args()
    from adaptigraph.settings import configure_environment

    configure_environment()
    from adaptigraph.discovery.measurements import parse_effect, write_measurements
    from flows.discovery import compare, discover
    from flows.generate import generate
    from adaptigraph.dynamics.config import training_settings
    from flows.models import dataset_ref, warm_start_ref
    from registry import DEFAULT_PATH, get_material
    from tasks.models import describe_model, train_model

    material = get_material(describe_model(args.model)["datasets"][0]["material"])
    effects = parse_effect(args.effect, material)
    tmp = tempfile.mkdtemp(prefix="bench-discover-")
    measurements = os.path.join(tmp, "hidden.h5")
    source = material.recorded_by(args.simulator)
    workers = os.cpu_count() or 1
    write_measurements(source, effects, args.episodes, args.pushes, args.seed, measurements, workers=workers)
    control = None
    if args.simulator:
        control = os.path.join(tmp, "control.h5")
        write_measurements(source, {}, args.control_episodes, args.pushes, args.seed + 1, control, workers=workers)
    started = time.perf_counter()
    registry = os.path.join(tmp, "registry.yaml")
    shutil.copyfile(DEFAULT_PATH, registry)
    os.environ["ADAPTIGRAPH_REGISTRY"] = registry
    loop = discover(model=args.model, measurements=measurements, profile=args.profile, pushes=args.estimate_pushes,
                    control=control)
    loop_seconds = time.perf_counter() - started
    os.environ.pop("ADAPTIGRAPH_REGISTRY")
    oracle = {"model_uri": args.oracle} if args.oracle else None
    if oracle is None:
        data = generate(material=material.name, profile=args.profile, effects=effects)
        info = describe_model(args.model)
        config, overrides = training_settings(material, args.profile, None, 0, warm=True)  # the loop's retraining budget
        config["threads"] = os.cpu_count() or 1
        oracle = train_model(datasets=[dataset_ref(data)], variant=info["variant"], profile=args.profile,
                             train_config=config, overrides=info.get("overrides", overrides),
                             init=warm_start_ref(args.model))
    oracle_error = compare(model=oracle["model_uri"], measurements=measurements,
                           pushes=args.estimate_pushes)["summary"]["rollout_chamfer"]
    before = loop["before"]["rollout_chamfer"]
    after = loop["after"]["rollout_chamfer"] if loop["after"] else float("nan")
    print(f"hidden {effects} (measurements: data seed {args.seed}, recorded by {source.simulator}"
          f"{', control recording: data seed ' + str(args.seed + 1) if control else ''}); answer {loop['answer']}; ranking "
          + ", ".join(f"{r['effect']} {r['score']:+.3f}" for r in loop["ranking"]))
    print(f"measurement rollout Chamfer: before {before * 1e3:.1f} mm, after adding {after * 1e3:.1f} mm, "
          f"oracle {oracle_error * 1e3:.1f} mm; gap closed {(before - after) / (before - oracle_error):.0%} "
          f"(target >= 50%)")
    print(f"discover loop: {loop_seconds / 60:.1f} min (target <= 20 min at quick); MLflow parent run {loop['run_id']}")


if __name__ == "__main__":
    main()
