"""Benchmark (a diagnostic): can the box model fit its own training pushes?

    python bench/bench_box_fit.py

Simulates 16 boxes x 3 pushes (data seed 424242) into a temporary folder, trains the default
*Ours* on them for 25 epochs, then rolls out every training push with the true and with a mid-range
phi and prints the final-state centre error, the correlation of predicted with true turns, and the
one-step MSE against predicting no motion. A model that fits its data beats "still" by far.
"""
from __future__ import annotations

import tempfile
import time

import numpy as np
import torch


def main():
    torch.set_num_threads(2)
    from pathlib import Path
    from registry import get_material, Profile
    from sim.dataset import generate_dataset
    from adaptigraph.dynamics.config import TrainConfig
    from adaptigraph.dynamics.pipeline import fit, load_split
    from adaptigraph.dynamics.evaluate import rollout_pushes, unit_phi, one_step_errors
    box = get_material("box")
    path = Path(tempfile.mkdtemp()) / "box16.h5"
    generate_dataset(box, Profile(episodes=16, pushes=3), 424242, path, workers=2)
    cfg = TrainConfig(epochs=25, validation_fraction=0.1, test_fraction=0.1, threads=2)
    t = time.time()
    res = fit([str(path)], "ours", cfg, {}, progress=False)
    print("trained", round(time.time() - t), "s; history", [round(h["validation_rollout"] * 1e3, 1) for h in res.history])
    model = res.model
    train = load_split([str(path)], cfg, "train", {"box": 0.015})
    def pose(x):
        c = x[:4, :2].mean(0); u = x[1, :2] - x[0, :2]; return c, np.arctan2(u[1], u[0])
    for label, phis in (("true", [unit_phi(model, p) for p in train]), ("mid", [np.array([0.5, 0.5])] * len(train))):
        pred = rollout_pushes(model, train, phis)
        at, ap, ec, dt = [], [], [], []
        for p, q in zip(train, pred):
            c0, a0 = pose(p.steps.object[0]); c1, a1 = pose(p.steps.object[-1]); cq, aq = pose(q[-1])
            at.append(np.degrees(np.angle(np.exp(1j * (a1 - a0))))); ap.append(np.degrees(np.angle(np.exp(1j * (aq - a0)))))
            ec.append(np.linalg.norm(cq - c1)); dt.append(np.linalg.norm(c1 - c0))
        os_ = one_step_errors(model, train, phis)
        still = np.mean([np.mean(np.sum((p.steps.object[1:] - p.steps.object[:-1]) ** 2, axis=2)) for p in train])
        print(label, "TRAIN pushes", len(train), "disp %.1f mm centre err %.1f mm | turn corr %.2f turn err %.1f deg (|true| %.1f) | one-step MSE %.2f mm2 vs still %.2f" % (
            np.mean(dt) * 1e3, np.mean(ec) * 1e3, np.corrcoef(at, ap)[0, 1], np.mean(np.abs(np.array(at) - ap)), np.mean(np.abs(at)), np.nanmean(os_) * 1e6, still * 1e6))


if __name__ == '__main__':
    main()