"""Benchmark: a sweep from its spec, then the same sweep again with nothing changed.

    python bench/bench_sweep.py [--spec experiments/quick.yaml] [--home DIR]

Runs `adaptigraph sweep --spec SPEC --json` twice in fresh processes (as a user would) and prints
each wall time, what each executed, and for the rerun whether anything but cache lookups ran.
Goals: the quick sweep <= 30 min on this 2-core machine; a rerun in which nothing changed <= 15 s
of overhead, executing no simulation, training or estimation. With PREFECT_API_URL exported the
rerun talks to that server instead of starting an ephemeral one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def sweep(spec: str, env: dict) -> tuple[float, dict]:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cli", "sweep", "--spec", spec, "--json"], env=env,
                          capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"sweep failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return seconds, json.loads(proc.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", default="experiments/quick.yaml")
    parser.add_argument("--home", help="project folder (default: $ADAPTIGRAPH_HOME or ./adaptigraph_home)")
    args = parser.parse_args()
    env = dict(os.environ, **({"ADAPTIGRAPH_HOME": args.home} if args.home else {}))
    for label in ("first run", "rerun, nothing changed"):
        seconds, out = sweep(args.spec, env)
        print(f"{label}: {seconds:.1f} s wall ({seconds / 60:.1f} min); executed: "
              f"{', '.join(out['executed']) or 'nothing'}; cached: {', '.join(out['cached']) or 'nothing'}")
    print(f"rerun executed nothing: {not out['executed']}; MLflow parent run {out['run_id']} in {out['experiment']}")


if __name__ == "__main__":
    main()
