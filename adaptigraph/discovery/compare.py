"""Compare a model with measurements: adapt φ on the first pushes, predict the rest, measure every error.

Rollout errors (the user's view) per episode, push and model step; one-step residuals (the model fed
the measured states, so errors do not compound) per particle with what the atlas stratifies them by.
Without correspondence only set distances are defined: rollout errors are Chamfer and EMD, and a
one-step residual is the vector from a predicted particle to the nearest measured one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial import cKDTree

from adaptigraph.dynamics.evaluate import rollout_pushes
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.steps import cut_episode
from adaptigraph.dynamics.windows import StepPush, Windows
from adaptigraph.episodes import Episode
from adaptigraph.estimation.adapt import adapt
from adaptigraph.estimation.search import SearchConfig
from adaptigraph.files import atomic_path
from adaptigraph.metrics import chamfer, emd, mse

BATCH = 256


@dataclass
class Residuals:
    """One-step residuals of every object particle at every model step (rows), with their strata.

    residual [R, 3] m (measured − predicted); tool_distance [R] m; pushing [R] bool (the tool moved in
    this step); speed [R] m per step (measured displacement); radial [R] distance from the object's
    centroid over its largest such distance; direction [R] push heading, rad; x [R] m; push [R] int
    (index into Comparison.pushes); exact [R] bool (correspondence: residuals are exact).
    """

    residual: np.ndarray
    tool_distance: np.ndarray
    pushing: np.ndarray
    speed: np.ndarray
    radial: np.ndarray
    direction: np.ndarray
    x: np.ndarray
    push: np.ndarray
    exact: np.ndarray

    @staticmethod
    def concat(parts: list[Residuals]) -> Residuals:
        names = Residuals.__dataclass_fields__
        return Residuals(**{n: np.concatenate([getattr(p, n) for p in parts]) for n in names})


@dataclass
class PushError:
    episode: str
    push: int
    role: str  # "estimation" (φ fitted on it) or "prediction" (held out)
    chamfer: list[float]  # per model step of the rollout, m (index 0 is step 1)
    emd: float  # final state, m
    mse: float  # final state, m²; NaN without correspondence
    one_step_rms: float  # m

    @property
    def final_chamfer(self) -> float:
        return self.chamfer[-1]


@dataclass
class Comparison:
    material: str
    estimates: dict[str, dict]  # episode -> adaptation summary (φ, std, errors before/after)
    pushes: list[PushError]
    residuals: Residuals
    rollouts: list[np.ndarray] = field(repr=False)  # per push [S + 1, N, 3] predicted (for overlays)
    measured: list[np.ndarray] = field(repr=False)  # per push [S + 1, N, 3] measured at the model steps
    tools: list[np.ndarray] = field(repr=False)  # per push [S + 1, M, 3]
    correspondence: bool = True

    def summary(self, role: str | None = "prediction") -> dict:
        rows = [p for p in self.pushes if role is None or p.role == role] or self.pushes
        return {"pushes": len(rows), "objects": len({p.episode for p in rows}),
                "rollout_chamfer": float(np.mean([p.final_chamfer for p in rows])),
                "rollout_chamfer_object_std": float(np.std([np.mean([p.final_chamfer for p in rows if p.episode == e])
                                                             for e in {p.episode for p in rows}])),
                "rollout_emd": float(np.mean([p.emd for p in rows])),
                "rollout_mse": float(np.nanmean([p.mse for p in rows])) if self.correspondence else float("nan"),
                "one_step_rms": float(np.sqrt(np.mean(np.square([p.one_step_rms for p in rows]))))}


def _strata(state_objects: np.ndarray, tools: np.ndarray, tools_next: np.ndarray, measured_next: np.ndarray,
            action: np.ndarray, travel: float) -> dict[str, np.ndarray]:
    obj = state_objects
    tool_distance = np.linalg.norm(obj[:, None, :2] - tools[None, :, :2], axis=-1).min(axis=1)
    # a step in which the tool travels less than half a step's travel is (mostly) settling after the push
    pushing = np.full(len(obj), float(np.linalg.norm(tools_next.mean(0) - tools.mean(0))) >= 0.5 * travel)
    radial = np.linalg.norm(obj[:, :2] - obj[:, :2].mean(0), axis=1)
    radial = radial / max(radial.max(), 1e-9)
    heading = np.full(len(obj), float(np.arctan2(action[3] - action[1], action[2] - action[0])) if len(action) >= 4 else 0.0)
    nearest = cKDTree(measured_next).query(obj)[1] if len(measured_next) != len(obj) else np.arange(len(obj))
    speed = np.linalg.norm(measured_next[nearest] - obj, axis=1)
    return {"tool_distance": tool_distance, "pushing": pushing, "radial": radial, "direction": heading,
            "x": obj[:, 0], "speed": speed}


def one_step_residuals(model: LearnedSimulator, pushes: list[StepPush], phis: dict[str, np.ndarray],
                       actions: list[np.ndarray]) -> tuple[Residuals, np.ndarray]:
    """Residuals of one model step from every measured state; also [P] the one-step RMS per push (m)."""
    windows = Windows(pushes, model, ahead=1)
    parts, sq, count = [], np.zeros(len(pushes)), np.zeros(len(pushes))
    with torch.no_grad():
        for start in range(0, len(windows), BATCH):
            chosen = list(range(start, min(start + BATCH, len(windows))))
            state, futures, targets = windows.batch(chosen, phi_override=phis)
            pred = model.step(state, futures[0]).cpu().numpy()
            ob = np.cumsum([0] + state.object_counts)
            tb = np.cumsum([0] + state.tool_counts)
            objects, tools, nxt, truth = (state.objects[-1].numpy(), state.tools[-1].numpy(), futures[0].numpy(),
                                          targets[0].numpy())
            for g, w in enumerate(chosen):
                p, _ = windows.index[w]
                o, t = slice(ob[g], ob[g + 1]), slice(tb[g], tb[g + 1])
                exact = pushes[p].steps.correspondence
                if exact:
                    res = truth[o] - pred[o]
                else:  # the nearest measured particle stands in for the unknown same particle
                    res = truth[o][cKDTree(truth[o]).query(pred[o])[1]] - pred[o]
                travel = model.config.material(pushes[p].material).tool_travel
                strata = _strata(objects[o], tools[t], nxt[t], truth[o], actions[p], travel)
                parts.append(Residuals(residual=res, push=np.full(len(res), p), exact=np.full(len(res), exact),
                                       **strata))
                sq[p] += float((res ** 2).sum(axis=1).mean())
                count[p] += 1
    return Residuals.concat(parts), np.sqrt(sq / np.maximum(count, 1))


def compare_episodes(model: LearnedSimulator, episodes: list[Episode], material: str, estimate_pushes: int,
                     search: SearchConfig, objective: dict | None = None,
                     known: dict[str, float] | None = None) -> Comparison:
    """Adapt φ on each episode's first `estimate_pushes` pushes and predict every push with it.

    `objective`: the estimation objective's settings (`adapt`'s; by default the registry's).

    `known`: properties held at given values (registry units) rather than estimated per object.
    """
    info = model.config.material(material)
    estimates, step_pushes, phis, roles, actions = {}, [], {}, [], []
    for episode in episodes:
        adaptation = adapt(model, episode, material, estimate_pushes, search, objective, known=known)
        estimates[episode.name] = adaptation.as_dict()
        phis[episode.name] = adaptation.estimate.phi
        for k, steps in enumerate(cut_episode(episode, info.tool_travel)):
            step_pushes.append(StepPush(episode.name, k, material, steps, None))
            roles.append("estimation" if k < estimate_pushes < len(episode.pushes) else "prediction")
            actions.append(np.asarray(episode.pushes[k].action, np.float64))
    rolled = rollout_pushes(model, step_pushes, [phis[p.episode] for p in step_pushes])
    residuals, one_step = one_step_residuals(model, step_pushes, phis, actions)
    rows = []
    for p, pred, role, rms in zip(step_pushes, rolled, roles, one_step):
        measured = p.steps.object.astype(np.float64)
        cd = [float(chamfer(torch.from_numpy(pred[s]), torch.from_numpy(measured[s]))) for s in range(1, len(pred))]
        final_mse = float(mse(torch.from_numpy(pred[-1]), torch.from_numpy(measured[-1]))) if p.steps.correspondence \
            else float("nan")
        rows.append(PushError(p.episode, p.index, role, cd, emd(pred[-1], measured[-1]), final_mse, float(rms)))
    return Comparison(material, estimates, rows, residuals, rolled, [p.steps.object for p in step_pushes],
                      [p.steps.tool for p in step_pushes], all(p.steps.correspondence for p in step_pushes))


def save_comparison(comparison: Comparison, path) -> None:
    """One .npz (no pickles): residual arrays, the per-push states stacked, the rest as JSON; atomic."""
    import json
    import os
    from dataclasses import asdict
    from pathlib import Path

    path = Path(path)
    meta = {"material": comparison.material, "estimates": comparison.estimates, "correspondence": comparison.correspondence,
            "pushes": [asdict(p) for p in comparison.pushes],
            "shapes": [[list(a.shape) for a in (r, m, t)] for r, m, t in
                       zip(comparison.rollouts, comparison.measured, comparison.tools)]}
    arrays = {f"residuals.{k}": getattr(comparison.residuals, k) for k in Residuals.__dataclass_fields__}
    for name, parts in (("rollouts", comparison.rollouts), ("measured", comparison.measured), ("tools", comparison.tools)):
        arrays[name] = np.concatenate([np.asarray(a, np.float64).reshape(-1) for a in parts])
    with atomic_path(path, ".npz") as tmp:
        np.savez_compressed(tmp, meta=np.array(json.dumps(meta, default=float)), **arrays)


def load_comparison(path) -> Comparison:
    import json

    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        residuals = Residuals(**{k: data[f"residuals.{k}"] for k in Residuals.__dataclass_fields__})
        stacks = {}
        for i, name in enumerate(("rollouts", "measured", "tools")):
            flat, out, at = data[name], [], 0
            for shapes in meta["shapes"]:
                size = int(np.prod(shapes[i]))
                out.append(flat[at:at + size].reshape(shapes[i]))
                at += size
            stacks[name] = out
    pushes = [PushError(**p) for p in meta["pushes"]]
    return Comparison(meta["material"], meta["estimates"], pushes, residuals, stacks["rollouts"], stacks["measured"],
                      stacks["tools"], meta["correspondence"])
