"""Benchmark: which estimation objective ranks held-out ropes' stiffness best, and how well could any.

    python bench/bench_objective.py --model MODEL [--pushes 3] [--grid 57] [--objects N] [--out FILE]

For every held-out rope of the model's own data set (its test split, never trained on), evaluates
on one grid of normalized stiffness (the search's extended domain) the cost of each objective on
the first PUSHES pushes (`steps` at horizons 1, 2, 4, 8; whole `trajectory`; `final` state) and the
held-out final-state error on the other pushes (the evaluation's metric). Prints per objective the
Spearman of its grid minimum against the true stiffness, the held-out error at that minimum per
stiffness quartile (before: at the training-mean φ), and, for reference, the φ that predicts the
held-out pushes best: the held-out error there and at the true φ, and how that φ ranks against the
truth (when it ranks poorly the model's rollouts reward a φ other than the true one, and a better
estimate of the truth need not lower the held-out error). Report on a model whose data seed did not
choose the objective (data seeds 0 and 1 did).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from adaptigraph.dynamics.compare import BINS
from adaptigraph.dynamics.io import load_model
from adaptigraph.dynamics.learned import normalize_phi
from adaptigraph.dynamics.pipeline import splits, train_config_from
from adaptigraph.episodes import Episode, EpisodeReader
from adaptigraph.estimation.objective import Objective, Observations, observations
from adaptigraph.estimation.search import SearchConfig

OBJECTIVES = {"steps, horizon 1": ("steps", 1), "steps, horizon 2": ("steps", 2), "steps, horizon 4": ("steps", 4),
              "steps, horizon 8": ("steps", 8), "trajectory": ("trajectory", 2), "final": ("final", 2)}


def landscapes(model, path: str, names: set[str], pushes: int, grid: np.ndarray) -> list[dict]:
    out = []
    with EpisodeReader(path) as reader:
        info = model.config.material(reader.material)
        for episode in reader:
            if episode.name not in names:
                continue
            fit = observations(model, episode, reader.material, pushes)
            rest = Observations(episode.name, reader.material, observations(
                model, Episode(episode.name, episode.tool, episode.tool_radius, episode.pushes[pushes:]),
                reader.material).pushes)
            check = Objective(model, rest, outcome="final")
            row = {"truth": float(normalize_phi(info.scales, [episode.properties[info.properties[0]]])[0]),
                   "check": check(grid), "before": float(check(np.array([info.mean_phi()]))[0])}
            for name, (outcome, horizon) in OBJECTIVES.items():
                row[name] = Objective(model, fit, outcome=outcome, horizon=horizon)(grid)
            out.append(row)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model file")
    parser.add_argument("--pushes", type=int, default=3, help="estimation pushes per rope (the rest check it)")
    parser.add_argument("--grid", type=int, default=57, help="grid points over the search's extended domain")
    parser.add_argument("--objects", type=int, help="the first N held-out ropes only (default: all)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", help="write the figures as JSON here")
    parser.add_argument("--landscapes", help="write every rope's costs on the grid here (.npz: grid, truth, before, "
                        "check and one array per objective, [ropes, grid points]) to try other estimators offline")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    model, extra = load_model(args.model)
    path = extra["datasets"][0]["path"]
    names = set(splits(path, train_config_from(extra["train_config"]))["test"][:args.objects])
    e = SearchConfig().extension
    grid = np.linspace(-e, 1 + e, args.grid)[:, None]
    rows = landscapes(model, path, names, args.pushes, grid)
    truth = np.array([r["truth"] for r in rows])
    check = np.array([r["check"] for r in rows])  # [O, G]
    before = np.array([r["before"] for r in rows])
    quartile = np.clip((truth * BINS).astype(int), 0, BINS - 1)
    at_truth = check[np.arange(len(rows)), np.abs(grid[:, 0][None] - truth[:, None]).argmin(1)]
    best_rank = spearmanr(grid[check.argmin(1), 0], truth).statistic
    print(f"{args.model}: {len(rows)} held-out ropes (data {path}), {args.pushes} estimation pushes each")
    print(f"held-out final Chamfer: {before.mean() * 1e3:.2f} mm at the training-mean φ, {at_truth.mean() * 1e3:.2f} at "
          f"the true φ, {check.min(1).mean() * 1e3:.2f} at the φ on the grid that predicts them best, whose "
          f"Spearman against the truth is {best_rank:.3f}")
    report = {"model": args.model, "objects": len(rows), "best_predicting_spearman": best_rank, "before": before.mean(),
              "at_truth": at_truth.mean(), "best_on_grid": check.min(1).mean(), "objectives": {}}
    print(f"{'objective':18s} {'Spearman':>8s} {'|Δφ|':>6s} {'at edge':>7s} {'held-out mm':>11s}  by quartile (before -> after)")
    for name in OBJECTIVES:
        chosen = np.array([r[name] for r in rows]).argmin(1)
        estimate, after = grid[chosen, 0], check[np.arange(len(rows)), chosen]
        bins = [(before[quartile == b].mean(), after[quartile == b].mean()) for b in range(BINS)]
        rho = spearmanr(estimate, truth).statistic
        edge = float(np.mean((estimate <= -e + 1e-9) | (estimate >= 1 + e - 1e-9)))
        report["objectives"][name] = {"spearman": rho, "abs_error": float(np.abs(estimate - truth).mean()),
                                      "at_edge": edge, "after": float(after.mean()), "bins": bins}
        print(f"{name:18s} {rho:8.3f} {np.abs(estimate - truth).mean():6.3f} {edge:7.2f} {after.mean() * 1e3:11.2f}  "
              + "  ".join(f"{b * 1e3:.1f}->{a * 1e3:.1f}" for b, a in bins))
    print("held-out mm by quartile at the true φ: " + "  ".join(
        f"{before[quartile == b].mean() * 1e3:.1f}->{at_truth[quartile == b].mean() * 1e3:.1f}" for b in range(BINS)))
    if args.landscapes:
        np.savez(args.landscapes, grid=grid[:, 0], truth=truth, before=before, check=check,
                 **{name: np.array([r[name] for r in rows]) for name in OBJECTIVES})
    print(f"{(time.perf_counter() - started) / 60:.1f} min")
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
