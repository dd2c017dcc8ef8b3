"""Benchmark: wall time of one rope object's estimation (50 trials, 5 interactions) on this machine.

    python bench/bench_estimate.py --model MODEL [--data FILE [--truth FILE.truth.json]] [--material M] [--objects 5]
                                   [--pushes 5] [--horizon H] [--stride S]

Without --data, the objects are the test split of the model's own training data set (never trained
on; for a model of several materials, that of --material). Prints seconds per object (goal: <= 3 s), and |error| and Spearman of the estimates when the
file carries true properties, or --truth names the truth file that `adaptigraph measure` wrote beside
it (measurements carry none, as from a rig) (goal at the quick profile: Spearman >= 0.9 over >= 20 objects). The
seed base is the data's: the accuracy figures on fresh seeds come from bench_ordering.py.
--horizon and --stride override the registry's `estimation` declaration of the material (to choose it).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from adaptigraph.dynamics.io import load_model
from adaptigraph.dynamics.learned import normalize_phi
from adaptigraph.dynamics.pipeline import splits, train_config_from
from adaptigraph.episodes import EpisodeReader
from adaptigraph.estimation.evaluate import adapt_file, score
from adaptigraph.estimation.search import SearchConfig
from registry import get_material


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model file")
    parser.add_argument("--data", help="an episode file (default: the test split of the model's data set)")
    parser.add_argument("--truth", help="the truth file of a measure file (its true properties)")
    parser.add_argument("--objects", type=int, default=5)
    parser.add_argument("--pushes", type=int, default=5)
    parser.add_argument("--material", help="a model of several materials: whose data set (default: the first)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--horizon", type=int, help="model steps from each observed step (default: the registry's)")
    parser.add_argument("--stride", type=int, help="observed steps between windows (default: the registry's)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, extra = load_model(args.model)
    material = args.material or extra["datasets"][0]["material"]
    if args.data:
        with EpisodeReader(args.data) as reader:
            names = set(reader.names[: args.objects])
    else:
        datasets = [d for d in extra["datasets"] if d["material"] == material]
        if not datasets:
            parser.error(f"--material {args.material}: the model was trained on "
                         f"{', '.join(d['material'] for d in extra['datasets'])}")
        args.data = datasets[0]["path"]
        names = set(splits(args.data, train_config_from(extra["train_config"]))["test"][: args.objects])
    with EpisodeReader(args.data) as reader:
        material = reader.material
    objective = {**get_material(material).estimation.objective(),
                 **{k: v for k, v in (("horizon", args.horizon), ("stride", args.stride)) if v}}
    print(f"objective: {', '.join(f'{k} {v}' for k, v in objective.items())}")
    start = time.perf_counter()
    adaptations = adapt_file(model, args.data, names, args.pushes, SearchConfig(), objective)
    seconds = (time.perf_counter() - start) / len(adaptations)
    if args.truth:
        with open(args.truth) as f:
            truth = json.load(f)["episodes"]
        info = model.config.material(material)
        for a in adaptations:
            a.truth = truth[a.episode]["properties"]
            a.truth_normalized = np.asarray(normalize_phi(info.scales, [a.truth[p] for p in info.properties]))
    print(f"{len(adaptations)} objects, {args.pushes} pushes each, 50 trials: {seconds:.2f} s per object "
          f"(search {sum(a.estimate.seconds for a in adaptations) / len(adaptations):.2f} s; goal <= 3 s)")
    try:
        print(score(adaptations))
    except ValueError as exc:
        print(exc)
        return
    known = [a for a in adaptations if a.truth]
    names = list(known[0].properties)
    error = np.array([[a.properties[p] - a.truth[p] for p in names] for a in known])  # registry units
    print("mean |error| per property (registry units): " + ", ".join(
        f"{p} {v:.4g}" for p, v in zip(names, np.abs(error).mean(axis=0))))
    norm = np.linalg.norm(error, axis=1)
    print(f"mean |error vector| over {', '.join(names)}: {norm.mean():.4g} (median {np.median(norm):.4g}, "
          f"90th percentile {np.percentile(norm, 90):.4g}; box goal: mean |CoP error| <= 0.08)")


if __name__ == "__main__":
    main()
