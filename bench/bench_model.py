"""Benchmark: training throughput and inference latency of the default model on this machine.

    python bench/bench_model.py [--particles 30] [--batch 500]

Prints graph-steps per second in training (K-step BPTT, batch 32), the latency of one model step
for one graph and for a batch of graphs (the batch MPPI and estimation need), and the per-step
share spent building edges.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from adaptigraph.dynamics.config import MaterialInfo, ModelConfig, TrainConfig
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import PushSteps
from adaptigraph.dynamics.train import k_step_loss
from adaptigraph.dynamics.windows import StepPush, Windows
from registry import get_material


def rope_like(n: int, steps: int, rng: np.random.Generator) -> StepPush:
    """A rope-like chain with 1 cm spacing swept by the stick (only the graph sizes matter here)."""
    x = np.zeros((steps + 1, n, 3))
    x[:, :, 0] = np.linspace(-0.005 * n, 0.005 * n, n)
    x[:, :, 2] = 0.005
    x += rng.normal(scale=0.002, size=x.shape)
    tool = np.zeros((steps + 1, 1, 3))
    tool[:, 0, 1] = np.linspace(-0.03, 0.09, steps + 1)
    return StepPush("b", 0, "rope", PushSteps(x.astype(np.float32), tool.astype(np.float32), True), {"stiffness": 1e-4})


def timed(fn, repeats: int) -> float:
    """Median seconds per call over `repeats` calls after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--batch", type=int, default=500)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    model = LearnedSimulator(ModelConfig(materials=(MaterialInfo.from_registry(get_material("rope")),)))
    pushes = [rope_like(args.particles, 8, rng) for _ in range(64)]
    train_cfg = TrainConfig()
    windows = Windows(pushes, model, ahead=train_cfg.steps_ahead)
    optimizer = torch.optim.Adam(model.parameters(), 1e-3)

    def train_step():
        loss = k_step_loss(model, windows, rng.choice(len(windows), train_cfg.batch_size), train_cfg.noise)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    seconds = timed(train_step, 10)
    print(f"model: hidden {model.config.hidden}, L {model.config.propagation_steps}, "
          f"{sum(p.numel() for p in model.parameters())} parameters; {args.particles} particles per graph; "
          f"{args.threads} threads")
    print(f"training: {train_cfg.batch_size * train_cfg.steps_ahead / seconds:.0f} graph-steps/s "
          f"({seconds * 1e3:.0f} ms per batch of {train_cfg.batch_size} x K={train_cfg.steps_ahead})")
    one = Windows(pushes, model, ahead=1)
    model.eval()
    for size in (1, args.batch):
        state, futures, _ = one.batch(rng.choice(len(one), size))
        with torch.no_grad():
            latency = timed(lambda: model.step(state, futures[0]), 11 if size > 1 else 50)
            edges = timed(lambda: model.edges(state), 11 if size > 1 else 50)
        print(f"inference, {size} graph(s): {latency * 1e3:.1f} ms per step, median (edges {edges * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
