"""Benchmark: the learned model's adaptation against the paper's baselines, by prediction error and wall time.

    python bench/bench_adaptation.py --model OURS --baseline SEPARATE_GNN --data FILE [--truth FILE.truth.json]
                                     [--objects 12] [--pushes 3] [--trials 50] [--fine-tune-epochs E] [--workers 2]
                                     [--out FILE]

Each object (the first `--objects` of the episode file with more than `--pushes` pushes) adapts from its first
`--pushes` pushes and is checked on the others, by the final-state Chamfer of each held-out push:
- *learned* (ours): φ estimated through the model (`estimation.adapt`, the registry's objective, `--trials`
  trials), the model rolled out with it; *w/o adaptation*: the same model at its training-mean φ;
- *simulator-based*: φ searched with the same Optuna search by replaying the pushes in the material's
  simulator (`estimation.baselines.adapt_in_simulator`, `--trials` trials), the held-out pushes replayed with
  it; and the simulator at the centre of the training range;
- *fine-tuned*: the *Separate GNN* (`--baseline`, no φ) trained further on the pushes
  (`estimation.baselines.fine_tune`), before and after.
Prints per method the mean held-out error with its standard error over objects and the seconds of the
adaptation per object (the paper: 7 s learned against ~900 s simulator-based), then the paired differences.
On data the project's own simulator recorded, the simulator-based baseline replays its own physics (an
inverse crime: its best case); `adaptigraph measure --simulator pymunk_rope` records ropes by another engine.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="the property-conditioned model file (Ours)")
    parser.add_argument("--baseline", required=True, help="the Separate GNN model file (no φ), to fine-tune")
    parser.add_argument("--data", required=True, help="an episode file")
    parser.add_argument("--truth", help="the truth file of a measure file (its true properties)")
    parser.add_argument("--objects", type=int, default=12)
    parser.add_argument("--pushes", type=int, default=3)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--fine-tune-epochs", type=int, help="default: estimation.baselines.FINE_TUNE's")
    parser.add_argument("--fine-tune-lr", type=float, help="default: estimation.baselines.FINE_TUNE's")
    parser.add_argument("--workers", type=int, default=2, help="simulator processes for the replays")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", help="a JSON file of every object's figures")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from adaptigraph.dynamics.io import load_model
    from adaptigraph.dynamics.learned import normalize_phi
    from adaptigraph.episodes import EpisodeReader
    from adaptigraph.estimation.adapt import adapt
    from adaptigraph.estimation.baselines import (FINE_TUNE, adapt_in_simulator, fine_tune, model_final_errors,
                                                  replay_final_errors)
    from adaptigraph.estimation.search import SearchConfig
    from registry import get_material
    from sim.replay import Replays

    ours, _ = load_model(args.model)
    separate, _ = load_model(args.baseline)
    with EpisodeReader(args.data) as reader:
        material = get_material(reader.material)
        episodes = [e for e in (reader.read(n) for n in reader.names) if len(e.pushes) > args.pushes][:args.objects]
    if args.truth:
        with open(args.truth) as f:
            truth = json.load(f)["episodes"]
        episodes = [replace(e, properties=truth[e.name]["properties"]) for e in episodes]
    info = ours.config.material(material.name)
    mean_phi = np.asarray(info.mean_phi())
    search = SearchConfig(trials=args.trials)
    tune = replace(FINE_TUNE, epochs=args.fine_tune_epochs or FINE_TUNE.epochs,
                   learning_rate=args.fine_tune_lr or FINE_TUNE.learning_rate)
    centre = {k: 0.5 * sum(q.range) for k, q in material.properties.items()}
    rows = []
    with Replays(material, workers=args.workers) as replays:
        for i, episode in enumerate(episodes):
            check = replace(episode, pushes=episode.pushes[args.pushes:])
            row = {"object": episode.name, "truth": episode.properties or None}
            row["without_adaptation"] = model_final_errors(ours, check, material.name, mean_phi).mean()
            t = time.perf_counter()
            learned = adapt(ours, episode, material.name, args.pushes, search)
            row["learned_seconds"] = time.perf_counter() - t
            row["learned"] = model_final_errors(ours, check, material.name, learned.estimate.phi).mean()
            simulated = adapt_in_simulator(material, episode, args.pushes, search, replays)
            row["simulator_seconds"] = simulated.seconds
            fitted = material.physical_parameters(simulated.properties)
            row["simulator"] = replay_final_errors(material, check.pushes, fitted, episode.tool_radius, replays).mean()
            row["simulator_centre"] = replay_final_errors(material, check.pushes, material.physical_parameters(centre),
                                                          episode.tool_radius, replays).mean()
            row["separate_gnn"] = model_final_errors(separate, check, material.name, mean_phi).mean()
            tuned, row["fine_tune_seconds"] = fine_tune(separate, episode, material.name, args.pushes, tune)
            row["fine_tuned"] = model_final_errors(tuned, check, material.name, mean_phi).mean()
            if episode.properties and set(info.properties) <= set(episode.properties):
                truth = normalize_phi(info.scales, [episode.properties[k] for k in info.properties])
                row["true_phi"] = model_final_errors(ours, check, material.name, truth).mean()
                row["learned_phi_error"] = float(np.abs(learned.estimate.phi - truth).mean())
                row["simulator_phi_error"] = float(np.abs(simulated.estimate.phi - truth).mean())
            rows.append({k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in row.items()})
            print(f"object {i + 1}/{len(episodes)} {episode.name}: held-out mm learned {row['learned'] * 1e3:.1f} "
                  f"({row['learned_seconds']:.1f} s), simulator {row['simulator'] * 1e3:.1f} "
                  f"({row['simulator_seconds']:.0f} s), fine-tuned {row['fine_tuned'] * 1e3:.1f} "
                  f"({row['fine_tune_seconds']:.1f} s)", flush=True)

    def stat(key: str) -> tuple[float, float]:
        v = np.array([r[key] for r in rows]) * 1e3
        return float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0

    print(f"\n{material.name}, {len(rows)} objects of {args.data}: adapted on {args.pushes} pushes, checked on the "
          f"others (final-state Chamfer, mm, mean ± s.e. over objects)")
    table = [("learned (ours)", "learned", "learned_seconds"), ("ours w/o adaptation", "without_adaptation", None),
             ("ours with true φ", "true_phi", None), ("simulator-based", "simulator", "simulator_seconds"),
             ("simulator at the range centre", "simulator_centre", None),
             ("fine-tuned Separate GNN", "fine_tuned", "fine_tune_seconds"), ("Separate GNN", "separate_gnn", None)]
    for label, key, seconds in table:
        if not all(key in r for r in rows):
            continue
        m, se = stat(key)
        s = f"{np.mean([r[seconds] for r in rows]):.1f} s per object" if seconds else ""
        print(f"  {label:31s} {m:7.2f} ± {se:.2f}   {s}")
    for a, b in (("simulator", "learned"), ("fine_tuned", "learned")):
        d = (np.array([r[a] for r in rows]) - np.array([r[b] for r in rows])) * 1e3
        half = 1.96 * d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
        print(f"  {a} − {b}: {d.mean():+.2f} mm [{d.mean() - half:+.2f}, {d.mean() + half:+.2f}] (95%), "
              f"learned better on {np.mean(d > 0):.0%} of objects")
    if all("learned_phi_error" in r for r in rows):
        print(f"  mean |normalized φ error|: learned {np.mean([r['learned_phi_error'] for r in rows]):.3f}, "
              f"simulator-based {np.mean([r['simulator_phi_error'] for r in rows]):.3f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"data": args.data, "pushes": args.pushes, "trials": args.trials,
                       "fine_tune": [tune.epochs, tune.learning_rate], "objects": rows}, f, indent=1)


if __name__ == "__main__":
    main()
