"""Held-out evaluation: one-step and full-push rollout errors (MSE, Chamfer, EMD) per push and object."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import torch

from adaptigraph.dynamics.learned import LearnedSimulator, normalize_phi
from adaptigraph.dynamics.windows import StepPush, Windows, start_state
from adaptigraph.metrics import chamfer, emd, mse

BATCH = 256  # graphs per forward pass in evaluation


def unit_phi(model: LearnedSimulator, push: StepPush) -> np.ndarray:
    info = model.config.material(push.material)
    return normalize_phi(info.scales, [push.properties[p] for p in info.properties])


def rollout_pushes(model: LearnedSimulator, pushes: list[StepPush], phis: list[np.ndarray]) -> list[np.ndarray]:
    """Roll every push out from its first state along its tool path; phis are normalized per push.

    Returns:
        per push [S + 1, N, 3] predicted object positions (the first is the observed start), m.
    """
    out: list[np.ndarray | None] = [None] * len(pushes)
    by_length = defaultdict(list)
    for i, p in enumerate(pushes):
        by_length[p.steps.steps].append(i)
    with torch.no_grad():
        for length, members in sorted(by_length.items()):
            for start in range(0, len(members), BATCH):
                group = members[start:start + BATCH]
                state, tools = start_state(model, [pushes[i].steps for i in group], [pushes[i].material for i in group],
                                           [phis[i] for i in group])
                pred = model.rollout(state, tools).numpy()
                bounds = np.cumsum([0] + state.object_counts)
                for k, i in enumerate(group):
                    out[i] = np.concatenate([pushes[i].steps.object[:1], pred[:, bounds[k]:bounds[k + 1]]])
    return out


def one_step_errors(model: LearnedSimulator, pushes: list[StepPush], phis: list[np.ndarray]) -> np.ndarray:
    """[P] mean one-step MSE per push (model fed the observed history), m²; NaN without correspondence."""
    windows = Windows(pushes, model, ahead=1)
    by_episode = {p.episode: phi for p, phi in zip(pushes, phis)}  # one object, one φ
    sums, counts = np.zeros(len(pushes)), np.zeros(len(pushes))
    push_of = np.array([p for p, _ in windows.index])
    with torch.no_grad():
        for start in range(0, len(windows), BATCH):
            chosen = list(range(start, min(start + BATCH, len(windows))))
            state, futures, targets = windows.batch(chosen, phi_override=by_episode)
            pred = model.step(state, futures[0]).cpu()
            bounds = np.cumsum([0] + state.object_counts)
            for k, w in enumerate(chosen):
                p = push_of[w]
                err = float(mse(pred[bounds[k]:bounds[k + 1]], targets[0, bounds[k]:bounds[k + 1]]))
                sums[p] += err
                counts[p] += 1
    out = sums / np.maximum(counts, 1)
    out[[not p.steps.correspondence for p in pushes]] = np.nan
    return out


def evaluate_pushes(model: LearnedSimulator, pushes: list[StepPush], phis: list[np.ndarray]) -> list[dict]:
    """Per push: one-step MSE and the rollout's final-state MSE, Chamfer and EMD (m², m, m), and the
    rollout's Chamfer after each of its steps (`chamfer_by_step`, m: how its error grows)."""
    rolled = rollout_pushes(model, pushes, phis)
    one_step = one_step_errors(model, pushes, phis)
    rows = []
    for p, pred, step_err in zip(pushes, rolled, one_step):
        predicted, recorded = torch.from_numpy(pred), torch.from_numpy(p.steps.object.astype(np.float64))
        steps = chamfer(predicted[1:], recorded[1:]).tolist()  # [S]: after each step, the last the final state's
        rows.append({"episode": p.episode, "push": p.index, "material": p.material,
                     "one_step_mse": float(step_err),
                     "rollout_mse": float(mse(predicted[-1], recorded[-1])) if p.steps.correspondence else float("nan"),
                     "rollout_chamfer": steps[-1],
                     "rollout_emd": emd(pred[-1], p.steps.object[-1]),
                     "chamfer_by_step": steps})
    return rows


def by_step(rows: list[dict]) -> list[dict]:
    """Mean rollout Chamfer after each step over the pushes that reach it: [{step, pushes, chamfer}]."""
    curves = [r["chamfer_by_step"] for r in rows]
    longest = max((len(c) for c in curves), default=0)
    out = []
    for k in range(longest):
        values = [c[k] for c in curves if len(c) > k]
        out.append({"step": k + 1, "pushes": len(values), "chamfer": float(np.mean(values))})
    return out


METRICS = ("one_step_mse", "rollout_mse", "rollout_chamfer", "rollout_emd")


def per_object(rows: list[dict], metric: str) -> dict[str, float]:
    """Mean of `metric` over each object's pushes (objects are the unit of spread)."""
    groups = defaultdict(list)
    for r in rows:
        groups[r["episode"]].append(r[metric])
    return {k: float(np.mean(v)) for k, v in sorted(groups.items())}


def summarize(rows: list[dict]) -> dict:
    """Mean of every metric over pushes, and its standard deviation over objects."""
    out = {}
    for metric in METRICS:
        values = np.array([r[metric] for r in rows], float)
        objects = np.array(list(per_object(rows, metric).values()))
        out[metric] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
        out[f"{metric}_object_std"] = float(np.nanstd(objects)) if np.isfinite(objects).any() else float("nan")
    out["pushes"], out["objects"] = len(rows), len({r["episode"] for r in rows})
    return out
