"""Benchmark: the wall time of one `diagnose` of 12 objects x 5 pushes (target <= 5 min on 2 cores).

    python bench/bench_diagnose_time.py --model REF [--simulator pymunk_rope] [--episodes 12] [--pushes 5]
                                        [--control-episodes 8] [--seed-base 640000]

In a fresh project folder (nothing cached): records measurements (data seed SEED) and a control
recording of the same source (SEED + 1, the null: `diagnose --control`), then times the diagnosis as a
user meets it first (compare, the control's probe, the measurements' probe, the verdict), and again on
a second measurement file (SEED + 2) of the same rig, when the control's probe is cached. Prints both
times and the answers (the measurements carry no hidden effect: the right answer is "none").
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model file or models:/ URI of the material")
    parser.add_argument("--simulator", default="pymunk_rope", help="the engine that records the measurements")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--pushes", type=int, default=5)
    parser.add_argument("--control-episodes", type=int, default=8)
    parser.add_argument("--seed-base", type=int, default=640000)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    os.environ["ADAPTIGRAPH_HOME"] = tempfile.mkdtemp(prefix="bench-diagnose-")  # nothing cached
    from adaptigraph.settings import configure_environment

    configure_environment()
    from adaptigraph.discovery.measurements import write_measurements
    from flows.discovery import diagnose
    from tasks.models import describe_model
    from registry import get_material

    material = get_material(describe_model(args.model)["datasets"][0]["material"])
    source = material.recorded_by(args.simulator)
    folder = os.environ["ADAPTIGRAPH_HOME"]
    files = {}
    for name, seed, objects in (("first", args.seed_base, args.episodes), ("control", args.seed_base + 1, args.control_episodes),
                                ("second", args.seed_base + 2, args.episodes)):
        files[name], _ = write_measurements(source, {}, objects, args.pushes, seed, os.path.join(folder, f"{name}.h5"),
                                            workers=args.workers, progress=False)
    for name in ("first", "second"):
        started = time.perf_counter()
        result = diagnose(model=args.model, measurements=str(files[name]), pushes=2, trials=30, seed=0,
                          workers=args.workers, control=str(files["control"]))
        seconds = time.perf_counter() - started
        print(f"diagnose of {args.episodes} objects x {args.pushes} pushes recorded by {source.simulator} "
              f"({'nothing cached' if name == 'first' else 'the control probe cached'}): {seconds / 60:.1f} min "
              f"(target <= 5 min; compare {result['compare']['seconds'] / 60:.1f} min of it); answer {result['answer']} "
              f"({result['verdict']})", flush=True)


if __name__ == "__main__":
    main()
