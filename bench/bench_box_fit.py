"""Benchmark (a diagnostic): does the box model fit its training pushes, and does it carry to new boxes?

    python bench/bench_box_fit.py [--boxes 200] [--pushes 3] [--epochs 20] [--seed 424242] [--noise M] [--keep DIR]

Simulates BOXES boxes x PUSHES pushes (data seed SEED: the box model's design is chosen on the default,
so its figures are diagnostics, not results) into a temporary folder or DIR, trains the default *Ours* on the box alone (70/10/20 split by box, the checkpoint kept by
validation rollout error), then rolls out every training and every held-out push from its first state
along the recorded tool path, with the true CoP and with the training mean (*w/o adaptation*), and
prints per split: the box's mean displacement over a push, the distance of the predicted final centre
from the true one (doing nothing scores the displacement itself), how well predicted and true turns
agree (correlation, mean absolute error), the final state's MSE over the particles (the paper's box
metric), and the one-step MSE against predicting no motion.
"""
from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch


def pose(x: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and yaw of a box frame (corners first, the spec's box rule)."""
    from adaptigraph.episodes.boxes import box_axes
    centre, along, _ = box_axes(x[:4, :2])
    return centre, float(np.arctan2(along[1], along[0]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boxes", type=int, default=200)
    parser.add_argument("--pushes", type=int, default=3)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=424242, help="data seed")
    parser.add_argument("--noise", type=float, help="m, the input-history walk (a box's is rigid; default: TrainConfig's)")
    parser.add_argument("--keep", help="write the data set and the model here (bench_estimate.py --model DIR/box-ours.pt)")
    args = parser.parse_args()
    torch.set_num_threads(2)
    from pathlib import Path

    from dataclasses import asdict

    from adaptigraph.dynamics.config import TrainConfig
    from adaptigraph.dynamics.io import save_model
    from adaptigraph.dynamics.evaluate import one_step_errors, rollout_pushes, unit_phi
    from adaptigraph.dynamics.pipeline import fit, load_split
    from registry import Profile, get_material
    from sim.dataset import generate_dataset

    box = get_material("box")
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp())
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "boxes.h5"
    generate_dataset(box, Profile(episodes=args.boxes, pushes=args.pushes), args.seed, path, workers=2)
    cfg = TrainConfig(epochs=args.epochs, validation_fraction=0.1, test_fraction=0.2, threads=2,
                      **({} if args.noise is None else {"noise": args.noise}))
    started = time.time()
    res = fit([str(path)], "ours", cfg, {}, progress=False)
    print(f"{args.boxes} boxes x {args.pushes} pushes, data seed {args.seed}, noise {cfg.noise * 1e3:.1f} mm; trained {args.epochs} epochs in "
          f"{time.time() - started:.0f} s, kept epoch {res.best_epoch}; validation rollout (mm):",
          [round(h["validation_rollout"] * 1e3, 1) for h in res.history])
    model = res.model
    if args.keep:
        save_model(model, folder / "box-ours.pt", {"datasets": [{"material": "box", "path": str(path.resolve())}],
                                                  "train_config": asdict(cfg), "variant": "ours"})
    mean = np.asarray(model.config.material("box").mean_phi())
    for split in ("train", "test"):
        pushes = load_split([str(path)], cfg, split, {"box": box.steps.tool_travel})
        for label, phis in (("true CoP", [unit_phi(model, p) for p in pushes]), ("w/o adaptation", [mean] * len(pushes))):
            pred = rollout_pushes(model, pushes, phis)
            true_turn, pred_turn, centre, moved, mse = [], [], [], [], []
            for p, q in zip(pushes, pred):
                mse.append(np.mean(np.sum((q[-1] - p.steps.object[-1]) ** 2, axis=1)))
                c0, a0 = pose(p.steps.object[0])
                c1, a1 = pose(p.steps.object[-1])
                cq, aq = pose(q[-1])
                true_turn.append(np.degrees(np.angle(np.exp(1j * (a1 - a0)))))
                pred_turn.append(np.degrees(np.angle(np.exp(1j * (aq - a0)))))
                centre.append(np.linalg.norm(cq - c1))
                moved.append(np.linalg.norm(c1 - c0))
            one_step = np.nanmean(one_step_errors(model, pushes, phis))
            still = np.mean([np.mean(np.sum(np.diff(p.steps.object, axis=0) ** 2, axis=2)) for p in pushes])
            true_turn, pred_turn = np.array(true_turn), np.array(pred_turn)
            print(f"{split:5s} {label:14s} {len(pushes):4d} pushes: moved {np.mean(moved) * 1e3:5.1f} mm, final centre "
                  f"off by {np.mean(centre) * 1e3:5.1f} mm, final MSE {np.mean(mse) * 1e6:6.0f} mm2 | turn corr {np.corrcoef(true_turn, pred_turn)[0, 1]:5.2f}, "
                  f"error {np.mean(np.abs(true_turn - pred_turn)):4.1f} deg (true |turn| {np.mean(np.abs(true_turn)):4.1f}) | "
                  f"one-step MSE {one_step * 1e6:6.1f} mm2 vs no motion {still * 1e6:6.1f}")


if __name__ == "__main__":
    main()
