"""Benchmark: simulated rope episodes per minute at a data profile on this machine.

    python bench/bench_generate.py [--profile quick] [--workers 2] [--material rope]

Prints episodes/minute and the projected time of the paper profile (goal: 1000 episodes in <= 10 min).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from registry import get_material, get_profile
from sim.dataset import generate_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--material", default="rope")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    material = get_material(args.material)
    profile = get_profile(material, args.profile)
    paper = get_profile(material, "paper")
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        path = generate_dataset(material, profile, args.seed, Path(tmp) / "bench.h5", workers=args.workers)
        seconds = time.perf_counter() - start
        size = path.stat().st_size
    per_minute = profile.episodes / seconds * 60 * (profile.pushes / paper.pushes)
    print(f"material {args.material}, profile {args.profile} ({profile.episodes} episodes x {profile.pushes} pushes), "
          f"{args.workers} workers")
    print(f"wall time {seconds:.1f} s (worker start-up and taichi compile included), file {size / 1e6:.1f} MB")
    print(f"episodes per minute (5-push equivalent): {per_minute:.0f}")
    print(f"projected paper profile ({paper.episodes} x {paper.pushes}): {paper.episodes / per_minute:.1f} min "
          f"(goal <= 10 min)")


if __name__ == "__main__":
    main()
