"""Benchmark: the paper's ordering over training seeds, and adaptation per stiffness bin.

    python bench/bench_ordering.py [--seed-base 1] [--seeds 3] [--profile quick] [--pushes 3] [--out FILE]

Runs the main job (unless --results names its pooled comparison from before) (`adaptigraph demo --seed DATA_SEED --seeds SEEDS --json`: data, ours and Separate
GNN at SEEDS training seeds, two at a time, the held-out comparison pooled over seeds), then estimates
the stiffness of every held-out rope of that data set (never trained on) from its first PUSHES pushes
with each seed's model and checks the estimate on its other pushes. Prints the pooled table, per
seed the Spearman of estimated against true stiffness, and the held-out error before (training-mean
φ) and after adaptation per bin of the normalized stiffness.

Targets (quick profile, 3 seeds): ours with true φ below Separate GNN and below Ours w/o adaptation,
each pooled gap's 95% interval above zero and ours better on >= 60% of objects; adaptation lowers
the error in every bin; Spearman >= 0.9. Data seed 0 was used to choose the training recipe: report
figures from another.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed-base", "--data-seed", dest="data_seed", type=int, default=1,
                        help="data seed, also the first training seed (0 is the tuning base: report another)")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--pushes", type=int, default=3, help="estimation pushes per object (the rest check it)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", help="write every figure as JSON here")
    parser.add_argument("--results", metavar="FILE",
                        help="the pooled comparison (results/comparison-seeds-*.json) of a demo run before: "
                             "estimate with its models instead of running the demo")
    args = parser.parse_args()
    started = time.perf_counter()
    if args.results:
        pooled, trained = json.loads(Path(args.results).read_text()), None
    else:
        demo = subprocess.run([sys.executable, "-m", "cli", "demo", "--profile", args.profile, "--seed",
                               str(args.data_seed), "--seeds", str(args.seeds), "--json"],
                              stdout=subprocess.PIPE, check=True, text=True)
        result = json.loads(demo.stdout)
        trained = time.perf_counter() - started
        pooled = json.loads(Path(result["evaluate"]["results"]).read_text())

    from adaptigraph.dynamics import seeds as pooling
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.dynamics.pipeline import splits, train_config_from
    from adaptigraph.estimation.evaluate import adapt_file, score
    from adaptigraph.estimation.search import SearchConfig
    from adaptigraph.settings import configure_environment

    configure_environment()
    from tasks.tracking import resolve_model

    torch.set_num_threads(args.threads)
    print(pooling.table(pooled))
    report = {"data_seed": args.data_seed, "profile": args.profile, "pooled": pooled, "estimation": [],
              "train_and_evaluate_seconds": trained}
    for seed, uri in zip(pooled["seeds"], pooled["models"]):
        model, extra = load_model(resolve_model(uri))
        path = extra["datasets"][0]["path"]
        names = set(splits(path, train_config_from(extra["train_config"]))["test"])
        t = time.perf_counter()
        s = score(adapt_file(model, path, names, args.pushes, SearchConfig()))
        s["seconds_per_object"] = (time.perf_counter() - t) / s["objects"]
        s["seed"], s["model"] = seed, uri
        report["estimation"].append(s)
        bins = "  ".join(f"[{b['low']:.2f},{b['high']:.2f}) n={b['objects']}: {b['error_before'] * 1e3:.1f} -> "
                         f"{b['error_after'] * 1e3:.1f} (true φ {b['error_truth'] * 1e3:.1f}; change "
                         f"[{b['change_interval'][0] * 1e3:+.1f}, {b['change_interval'][1] * 1e3:+.1f}])"
                         for b in s["bins"])
        print(f"seed {seed}: {s['objects']} held-out ropes from {args.pushes} pushes: Spearman "
              f"{s['spearman'][0]:.3f}, mean |Δφ| {s['abs_error_normalized'][0]:.3f}; held-out Chamfer "
              f"{s['error_before'] * 1e3:.1f} -> {s['error_after'] * 1e3:.1f} mm; by stiffness bin {bins}; "
              f"{s['seconds_per_object']:.2f} s per object")
    rhos = [s["spearman"][0] for s in report["estimation"]]
    cells = [b for s in report["estimation"] for b in s["bins"] if b["objects"]]
    worse = sum(b["error_after"] > b["error_before"] for b in cells)
    surely = sum(b["change_interval"][0] > 0 for b in cells)  # raised, the paired interval above zero
    print(f"Spearman over seeds: {np.mean(rhos):.3f} (min {np.min(rhos):.3f}); bins where adaptation raised the "
          f"error: {worse} of {len(cells)}, with the interval above zero: {surely}; "
          f"{(time.perf_counter() - started) / 60:.1f} min in all")
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
