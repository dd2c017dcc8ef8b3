"""Benchmark: estimation error after 1, 3, 5, 10 interactions, curiosity-driven vs random pushes.

    python bench/bench_curiosity.py --model FILE [--seed-base 10000] [--objects 6] [--interactions 10] [--trials 30]

The simulator plays the world: each object is a fresh simulated rope with sampled properties.
"""

from __future__ import annotations

import argparse
import time

import torch

from adaptigraph.dynamics.io import load_model
from adaptigraph.estimation.curiosity import CuriosityConfig
from adaptigraph.estimation.interactive import compare_strategies
from adaptigraph.estimation.search import SearchConfig
from registry import get_material


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--material", default="rope")
    parser.add_argument("--objects", type=int, default=6)
    parser.add_argument("--interactions", type=int, default=10)
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed-base", "--first-seed", dest="first_seed", type=int, default=10_000,
                        help="the first object's seed (objects unseen in training data)")
    args = parser.parse_args()
    torch.set_num_threads(2)
    model, _ = load_model(args.model)
    start = time.perf_counter()
    result = compare_strategies(model, get_material(args.material),
                                list(range(args.first_seed, args.first_seed + args.objects)), args.interactions,
                                SearchConfig(trials=args.trials), CuriosityConfig())
    print(f"seed base {args.first_seed}: {args.objects} objects, {args.interactions} interactions, {args.trials} trials per estimate, "
          f"{time.perf_counter() - start:.0f} s")
    for strategy, r in result.items():
        picks = [k for k in (1, 3, 5, 10) if k <= args.interactions]
        cells = ", ".join(f"after {k}: {r['mean_abs_error'][k - 1]:.3f} ± {r['std'][k - 1]:.3f}" for k in picks)
        print(f"{strategy:9s} |normalized φ error| {cells}")


if __name__ == "__main__":
    main()
