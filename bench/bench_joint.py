"""Benchmark: ONE model over rope and box against the paper's baselines, one table per material.

    python bench/bench_joint.py [--seed-base 1] [--seeds 1] [--profile quick] [--epochs N] [--out FILE]

Runs the sweep of a spec with materials [rope, box] (`adaptigraph sweep`: data of each material at data
seed SEED_BASE, the joint model, Separate GNN per material, Unified GNN, ours on each material alone,
each at SEEDS training seeds; the held-out comparison per material pooled over seeds) and prints each
material's table and the targets:

- box: *Ours with true φ* at least 50% below *Ours w/o adaptation* in rollout Chamfer (the paper: 90.8%);
- rope: the joint model within 5% of *Ours* trained on rope alone.

The box's CoP estimation from the same run's model: `bench_estimate.py --model FILE --material box`.
The box model's design was chosen on data seed 424242 (bench_box_fit.py), rope's recipe on data seed 0:
report another.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed-base", type=int, default=1, help="data seed, also the first training seed")
    parser.add_argument("--seeds", type=int, default=1, help="training seeds the comparison pools")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--epochs", type=int, help="override the profile's training epochs (say so when reporting)")
    parser.add_argument("--out", help="write the sweep's JSON here")
    args = parser.parse_args()
    training = {"variants": ["ours"], "seeds": args.seeds, **({"epochs": args.epochs} if args.epochs else {})}
    spec = {"name": f"bench-joint-{args.profile}-s{args.seed_base}", "materials": ["rope", "box"],
            "profile": args.profile, "seeds": [args.seed_base], "stages": ["generate", "train", "evaluate"],
            "training": training}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "joint.yaml"
        path.write_text(yaml.safe_dump(spec))
        run = subprocess.run([sys.executable, "-m", "cli", "sweep", "--spec", str(path), "--json"],
                             stdout=subprocess.PIPE, check=True, text=True)
    result = json.loads(run.stdout)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
    key = f"box+rope.s{args.seed_base}"
    out = result["results"][key]
    print(f"sweep {time.perf_counter() - started:.0f} s; joint model {out['train']['ours']['model_uri']} "
          f"({out['train']['ours']['path']})")
    for material, e in out["evaluate"].items():
        print(f"\n{material}:\n{e['table']}")
    chamfer = {m: {name: r["rollout_chamfer"] for name, r in e["methods"].items()} for m, e in out["evaluate"].items()}
    box, rope = chamfer["box"], chamfer["rope"]
    drop = 1.0 - box["ours_true_phi"] / box["ours_without_adaptation"]
    excess = rope["ours_true_phi"] / rope["ours_single_material"] - 1.0
    print(f"\nbox: ours with true phi {box['ours_true_phi'] * 1e3:.2f} mm against w/o adaptation "
          f"{box['ours_without_adaptation'] * 1e3:.2f} mm: {drop:.1%} lower (target >= 50%; paper 90.8%): "
          f"{'met' if drop >= 0.5 else 'NOT met'}")
    print(f"rope: joint model {rope['ours_true_phi'] * 1e3:.2f} mm against rope alone "
          f"{rope['ours_single_material'] * 1e3:.2f} mm: {excess:+.1%} (target <= +5%): "
          f"{'met' if excess <= 0.05 else 'NOT met'}")


if __name__ == "__main__":
    main()
