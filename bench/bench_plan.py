"""Benchmark: closed-loop MPPI planning with the adapted model, against the unadapted model and the true φ.

    python bench/bench_plan.py --model MODEL --material M --task T [--episodes 20] [--seed-base 610000]
                               [--steps 10] [--interactions 3] [--samples 128] [--iterations 3] [--simulator]
                               [--out DIR]

Each episode draws an object from the registry's ranges (seed = seed base + episode), estimates φ from
`--interactions` curiosity-chosen pushes, draws a target from the task's ranges, then runs the closed loop
(plan one push with MPPI through the model, execute it in the simulator, observe, replan; at most
`--steps` pushes) with the estimate (*adapted*), the training mean (*without adaptation*) and the true φ.
Prints per method the success rate at the task's threshold with its exact (Clopper-Pearson) 95% interval,
the median final error, and the median error after each push with its 25-75% band; then the
success-rate gap *adapted* − *without adaptation* at the threshold where *without adaptation* succeeds
half the time, with a paired bootstrap 95% interval (the issue's target: >= 20 points, the interval
above zero; adapted within 10 points of the true φ). Seconds per planned push and per episode, per method.
`--speed N` only times N planning steps instead (one push planned from each of N objects' start, with
`--samples` and `--iterations`: samples x (iterations + 1) push rollouts a step; the target: >= 1000
rollouts in <= 10 s for rope; with `--simulator`, the same step planned with the simulator too).
`--simulator` adds the paper's simulator-based baseline: φ fitted by replaying the interactions in the
simulator (the same Optuna search), then every push planned with the simulator as the model (the same
MPPI budget). `--out DIR`: results.json and plan.png (the layout of the paper's planning figure: error
against step, success rate against threshold) and episodes.pkl; `--first K` starts at episode K, so that
processes can share one bench, and `--merge DIR [DIR ...]` summarizes their episodes together.
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np
import torch


def paired_gap(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
               draws: int = 10000) -> tuple[float, float, float]:
    """Mean of a - b (0/1 successes of the same episodes) with a bootstrap 95% interval over episodes."""
    diff = a.astype(float) - b.astype(float)
    boots = diff[rng.integers(len(diff), size=(draws, len(diff)))].mean(axis=1)
    return float(diff.mean()), float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def time_steps(model, material, task, config, args) -> None:
    """Seconds of one planning step (plan_push with the model at its training-mean φ) on `--speed` objects."""
    from adaptigraph.estimation.interactive import simulated_object
    from adaptigraph.planning.control import learned, plan_push
    from adaptigraph.planning.tasks import sample_target

    from functools import partial

    from adaptigraph.planning.push import simulate_pushes
    from sim.replay import Replays

    info = model.config.material(material.name)
    rollouts = config.samples * (config.iterations + 1)
    times: dict[str, list[float]] = {"model": [], "simulator": []}
    with Replays(material, workers=args.workers) as replays:
        for i in range(args.speed):
            scene, keep, truth, rng = simulated_object(material, args.seed_base + i)
            obj = scene.positions()[keep].astype(np.float64)
            target = sample_target(task, obj, material.interaction.workspace, rng)
            predictors = {"model": learned(model, material, np.asarray(info.mean_phi()))}
            if args.simulator:
                predictors["simulator"] = partial(simulate_pushes, material, material.physical_parameters(truth),
                                                  replays, keep=keep)
            for name, predict in predictors.items():
                t = time.perf_counter()
                plan_push(predict, material, task, obj, target, config, np.random.default_rng(i))
                times[name].append(time.perf_counter() - t)
                print(f"step {i + 1}/{args.speed}, {name}: {times[name][-1]:.2f} s", flush=True)
    for name, values in times.items():
        if values:
            print(f"{material.name} {args.task}, planning with the {name}: one step of {rollouts} push rollouts "
                  f"({config.samples} samples x ({config.iterations} MPPI iterations + the seeds)), "
                  f"{args.threads} threads, {args.workers} simulator workers: median {np.median(values):.2f} s, "
                  f"max {max(values):.2f} s over {len(values)} objects")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--material", required=True)
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed-base", type=int, default=610000)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--interactions", type=int, default=3)
    parser.add_argument("--samples", type=int, default=128)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--speed", type=int, default=0, help="only time this many planning steps")
    parser.add_argument("--simulator", action="store_true", help="add the simulator-based baseline")
    parser.add_argument("--workers", type=int, default=2, help="simulator processes of the simulator baseline")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--first", type=int, default=0, help="the first episode (seed base + first)")
    parser.add_argument("--merge", nargs="+", help="no planning: the episodes of these earlier --out folders")
    parser.add_argument("--out", help="folder for results.json, plan.png and episodes.pkl (for --merge)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from adaptigraph.dynamics.io import load_model
    from adaptigraph.metrics import rate_interval
    from adaptigraph.planning.control import BASELINES, METHODS, PlanConfig, plan_episode, summarize
    from adaptigraph.planning.plots import plot_summary
    from adaptigraph.planning.tasks import task_of
    from registry import get_material

    model, _ = load_model(args.model)
    material = get_material(args.material)
    task = task_of(material, args.task)
    config = PlanConfig(samples=args.samples, iterations=args.iterations, steps=args.steps,
                        interactions=args.interactions, workers=args.workers)
    methods = METHODS + (BASELINES if args.simulator else ())
    if args.speed:
        time_steps(model, material, task, config, args)
        return
    episodes = []
    for folder in args.merge or ():  # the episodes of earlier runs (--first splits one bench across processes)
        with open(Path(folder) / "episodes.pkl", "rb") as f:
            episodes += pickle.load(f)
    for i in range(args.first, args.first + args.episodes) if not args.merge else ():
        t = time.perf_counter()
        e = plan_episode(model, material, args.task, args.seed_base + i, config, methods)
        e.seconds["episode"] = time.perf_counter() - t
        episodes.append(e)
        pushes = sum(len(a) for a in e.actions.values())
        print(f"episode {i + 1}/{args.first + args.episodes} (seed {args.seed_base + i}): "
              + ", ".join(f"{m} {e.errors[m][0]:.3g} -> {e.errors[m][-1]:.3g} in {len(e.actions[m])}" for m in methods)
              + f" | {e.seconds['episode']:.0f} s, {pushes} planned pushes", flush=True)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        with open(Path(args.out) / "episodes.pkl", "wb") as f:
            pickle.dump(episodes, f)
    methods = tuple(episodes[0].errors)
    seconds = sum(e.seconds["episode"] for e in episodes)
    planned = sum(len(a) for e in episodes for a in e.actions.values())
    final = {m: np.array([e.errors[m][-1] for e in episodes]) for m in methods}
    summary = summarize(episodes, task, args.steps)
    unit = "m" if task.cost == "chamfer" else "m^2"
    seeds = sorted(e.seed for e in episodes)
    print(f"\n{args.material} {args.task}: {len(episodes)} episodes, seeds {seeds[0]}-{seeds[-1]}; threshold "
          f"{task.threshold:g} {unit}; {seconds / len(episodes):.0f} s per episode, "
          f"{seconds / max(planned, 1):.2f} s per planned push (simulation included)")
    for m in methods:
        s = summary[m]
        lo, hi = rate_interval(s["successes"], len(episodes))
        s["interval"] = [lo, hi]
        s["seconds_per_push"] = (sum(e.seconds[m] for e in episodes)
                                 / max(1, sum(len(e.actions[m]) for e in episodes)))
        print(f"  {m:19s} success {s['successes']}/{len(episodes)} = {s['success_rate']:.0%} [{lo:.0%}, {hi:.0%}], "
              f"median final {s['median_final_error']:.3g} {unit}, {s['seconds_per_push']:.1f} s per push; "
              "median by step "
              + " ".join(f"{v:.3g}" for v in s["errors_by_step"]["median"]))
    for key, label in (("estimation", "learned-model adaptation"),
                       ("simulator_estimation", "simulator-based adaptation")):
        if all(key in e.seconds for e in episodes):
            summary[key + "_seconds"] = float(np.mean([e.seconds[key] for e in episodes]))
            print(f"  {label}: {summary[key + '_seconds']:.1f} s per object ({args.interactions} interactions)")
    half = float(np.median(final["without_adaptation"]))  # w/o adaptation succeeds on half the episodes here
    rng = np.random.default_rng(0)
    gap = paired_gap(final["adapted"] <= half, final["without_adaptation"] <= half, rng)
    ref = paired_gap(final["true_phi"] <= half, final["adapted"] <= half, rng)
    print(f"  at {half:.3g} {unit} (w/o adaptation's median final error): adapted − w/o adaptation "
          f"{gap[0] * 100:+.0f} points [{gap[1] * 100:+.0f}, {gap[2] * 100:+.0f}] (target >= +20, interval above 0); "
          f"true φ − adapted {ref[0] * 100:+.0f} points [{ref[1] * 100:+.0f}, {ref[2] * 100:+.0f}] (target <= 10)")
    results = {"task": args.task, "material": args.material, "threshold": task.threshold, "episodes": len(episodes),
               "seeds": seeds, "seconds_per_episode": seconds / len(episodes), "methods": summary,
               "half_threshold": half, "gap_adapted_minus_without": gap, "gap_true_minus_adapted": ref}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(results, indent=1))
        plot_summary(episodes, task, args.steps, str(out / "plan.png"),
                     f"{args.material} {args.task}, {len(episodes)} episodes (seeds {seeds[0]}-{seeds[-1]})")
        print(f"wrote {out / 'results.json'} and {out / 'plan.png'}")


if __name__ == "__main__":
    main()
