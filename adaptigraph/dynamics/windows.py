"""Training windows: model-step states read by streaming episode files, split by object, batched.

Frames are streamed one episode at a time and cut to model steps; only those compact states are
kept (about 18 MB for the paper's 1000 rope episodes), never the recorded frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from adaptigraph.dynamics.config import ModelInputError
from adaptigraph.dynamics.learned import LearnedSimulator, State, normalize_phi
from adaptigraph.dynamics.steps import PushSteps, cut_episode
from adaptigraph.episodes import EpisodeReader


@dataclass(frozen=True)
class StepPush:
    episode: str
    index: int  # push index within the episode
    material: str
    steps: PushSteps
    properties: dict[str, float] | None


def split_episodes(names: list[str], validation: float, test: float, seed: int) -> dict[str, list[str]]:
    """Split episode names (objects) into train/validation/test by a seeded permutation."""
    order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
    n_test = int(round(test * len(names)))
    n_val = int(round(validation * len(names)))
    if len(names) - n_test - n_val < 1:
        raise ModelInputError(f"{len(names)} episodes are too few for a {validation:.0%}/{test:.0%} validation/test split")
    return {"test": sorted(order[:n_test]), "validation": sorted(order[n_test:n_test + n_val]),
            "train": sorted(order[n_test + n_val:])}


def load_steps(path: str, travel: float, names: set[str] | None = None) -> list[StepPush]:
    """Stream `path` and cut every push (of the named episodes) into model steps."""
    out = []
    with EpisodeReader(path) as reader:
        for episode in reader:
            if names is not None and episode.name not in names:
                continue
            for k, steps in enumerate(cut_episode(episode, travel)):
                out.append(StepPush(episode.name, k, reader.material, steps, episode.properties))
    return out


def history(seq: np.ndarray, t: int, h: int) -> np.ndarray:
    """[h, ...] states t-h+1..t, the first state repeated before the push starts (it starts at rest)."""
    idx = np.clip(np.arange(t - h + 1, t + 1), 0, None)
    return seq[idx]


class Windows:
    """All (push, start step) windows of up to `prefix` + `ahead` steps, and their batching into States.

    `prefix`: steps the model first rolls out on its own (without gradient) from the window's recorded
    start, before the `ahead` steps that carry the loss (the pushforward trick): it learns from the
    states its own rollouts reach. With `truncate`, a window starts at every step and ends with its
    push, its prefix shortened to leave at least one loss step: the push's end, the settling step
    after the tool stops, is trained on too. A batch of windows of several lengths is padded to the
    longest with the last state (`lengths` and `prefixes` say which steps are real and which carry loss).
    """

    def __init__(self, pushes: list[StepPush], model: LearnedSimulator, ahead: int, truncate: bool = False,
                 prefix: int = 0):
        self.pushes, self.model, self.ahead, self.prefix = pushes, model, ahead, prefix
        last = (lambda s: s) if truncate else (lambda s: s - prefix - ahead + 1)  # noqa: E731
        self.index = [(p, t) for p, push in enumerate(pushes) for t in range(last(push.steps.steps))]
        if not self.index:
            raise ModelInputError(f"no push has {prefix + ahead} model steps; pushes are too short for the model")

    def __len__(self) -> int:
        return len(self.index)

    def _left(self, w: int) -> int:
        p, t = self.index[w]
        return self.pushes[p].steps.steps - t

    def length(self, w: int) -> int:
        """Model steps of window `w`, its prefix included (`prefix + ahead` unless its push ends first)."""
        return min(self.prefix + self.ahead, self._left(w))

    def lengths(self, chosen) -> list[int]:
        return [self.length(w) for w in chosen]

    def prefixes(self, chosen) -> list[int]:
        """Steps without loss at the start of each chosen window (at least one loss step is left)."""
        return [min(self.prefix, self._left(w) - 1) for w in chosen]

    def phi(self, push: StepPush, override: np.ndarray | None = None) -> np.ndarray:
        info = self.model.config.material(push.material)
        if override is not None:
            unit = override
        elif push.properties is None or not set(info.properties) <= set(push.properties):
            raise ModelInputError(f"episode {push.episode!r} has no true properties {list(info.properties)}")
        else:
            unit = normalize_phi(info.scales, [push.properties[p] for p in info.properties])
        return self.model.phi_slots(push.material, unit)

    def batch(self, chosen, noise: float = 0.0, generator: torch.Generator | None = None,
              phi_override: dict[str, np.ndarray] | None = None, rigid_noise: float = 0.0,
              noise_low: float = 0.0):
        """State at each window's start, the tool's next `ahead` positions and the true objects.

        `noise`: std (m) of a random walk added to each particle's history of a deformable object (GNS):
        zero at the oldest position, growing to `noise` at the newest, so velocities are perturbed as a
        rollout's own errors perturb them. A rigid object's rollout keeps it rigid, so its errors are
        rigid too: it gets a rigid walk of the same `noise` instead (a few mm of scatter per particle hid
        where the tool touched a box, and the box learned no motion; the rigid walk also shows it states
        where the tool has gone into it, as its own rollouts reach, and the true step out).
        A rigid object's targets are moved with its newest input position (GNS's adjusted target): its
        shape says nothing about where the walk put it, so a target that undid the walk asked for a
        correction no input reveals (the walk is as large as a box's step); the moved target asks for the
        true step from where the object is, and corrects only the walk's perturbed velocity.
        `rigid_noise`: a random walk of each deformable object as a whole (a planar translation and a
        turn about its centroid, each of RMS displacement `rigid_noise` m at the newest position);
        per-particle noise averages out over an object, a rollout's own errors do not. A deformable
        object's targets stay the true positions: its shape shows the noise, and it learns to steer back.
        `noise_low` (0 < noise_low < noise): each deformable object's `noise` is drawn log-uniformly between
        the two instead, so the model meets both the clean histories of observations and the rough ones of
        its own rollouts (a rigid object keeps `noise`: the box's walk was chosen at 4.8 mm, bench_box_fit).

        Returns:
            state, tools_future [K, Mt, 3], targets [K, No, 3] (m, float64 tensors); K is the longest
            chosen window, shorter ones padded with their last state.
        """
        h = self.model.config.history
        ahead = max(self.lengths(chosen))
        objs, tools, futures, targets, phis, pushes = [], [], [], [], [], []
        for w in chosen:
            p, t = self.index[w]
            push = self.pushes[p]
            s = push.steps
            steps = np.minimum(np.arange(t + 1, t + 1 + ahead), s.steps)  # past the push's end: its last state
            objs.append(history(s.object, t, h)), tools.append(history(s.tool, t, h))
            futures.append(s.tool[steps]), targets.append(s.object[steps])
            phis.append(self.phi(push, None if phi_override is None else phi_override.get(push.episode)))
            pushes.append(push)
        cat = lambda arrays: torch.from_numpy(np.concatenate(arrays, axis=1).astype(np.float64))  # noqa: E731
        objects = cat(objs)
        scales = [noise] * len(pushes)
        if noise > 0 and 0 < noise_low < noise:
            u = torch.rand(len(pushes), generator=generator, dtype=torch.float64).numpy()
            scales = list(np.exp(np.log(noise_low) + u * np.log(noise / noise_low)))
        if noise > 0:  # deformable objects only: a rigid one's rollout never deforms it, so it never sees such states
            deformable = torch.from_numpy(np.concatenate([np.full(o.shape[1], not self.model.rigid[p.material])
                                                          for o, p in zip(objs, pushes)])).to(objects.dtype)[:, None]
            size = torch.from_numpy(np.concatenate([np.full(o.shape[1], w) for o, w in zip(objs, scales)]))[:, None]
        if noise > 0 and h > 1:
            steps = size / np.sqrt(h - 1) * torch.randn((h - 1, *objects.shape[1:]), generator=generator,
                                                        dtype=objects.dtype)
            objects = objects + torch.cat([torch.zeros_like(objects[:1]), steps.cumsum(dim=0)]) * deformable
        elif noise > 0:
            objects = objects + size * torch.randn(objects.shape, generator=generator, dtype=objects.dtype) * deformable
        walk = [noise if self.model.rigid[p.material] else rigid_noise for p in pushes]
        targets = cat(targets)
        if h > 1 and any(w > 0 for w in walk):
            rigid = [self.model.rigid[p.material] for p in pushes]
            objects, targets = rigid_walk(objects, [o.shape[1] for o in objs], walk, generator,
                                          carry=targets, carried=rigid)
        state = State(objects, cat(tools), [o.shape[1] for o in objs], [t.shape[1] for t in tools],
                      [p.material for p in pushes], torch.from_numpy(np.stack(phis)),
                      torch.tensor([p.steps.contact for p in pushes], dtype=torch.float64),
                      holding([p.steps for p in pushes], [self.index[w][1] for w in chosen]))
        return state, cat(futures), targets


def rigid_walk(objects: torch.Tensor, counts: list[int], scale: float | list[float],
               generator: torch.Generator | None = None, carry: torch.Tensor | None = None,
               carried: list[bool] | None = None):
    """Histories [h, No, 3] of objects (`counts` particles each) moved as rigid bodies along a random
    walk: each older-to-newer step adds a planar translation of std scale/(2√(h-1)) per axis and a
    turn about the object's centroid whose arc at the radius of gyration has std scale/√(2(h-1)), so
    the newest position is displaced by `scale` m RMS, half the variance from each; the oldest is
    unchanged. Distances within an object are preserved exactly. `scale`: one for all objects or one each.

    `carry` [K, No, 3] (e.g. the targets): also returned, each object in `carried` (all by default)
    moved by the same rigid motion as its newest position (the turn about that position's centroid,
    then the shift); returns (moved histories, moved carry) when given."""
    h, graphs = objects.shape[0], len(counts)
    scale = torch.as_tensor(np.broadcast_to(np.asarray(scale, np.float64), (graphs,)).copy(), dtype=objects.dtype)
    per_step = torch.tensor([0.5, 0.5, 0.5 ** 0.5], dtype=objects.dtype) * scale[:, None] / np.sqrt(h - 1)  # [G, 3]
    draws = torch.randn((h - 1, graphs, 3), generator=generator, dtype=objects.dtype).cumsum(dim=0) * per_step
    draws = torch.cat([torch.zeros_like(draws[:1]), draws])  # [h, G, 3]: dx, dy and the turn's arc length
    graph_of = torch.repeat_interleave(torch.arange(graphs), torch.tensor(counts))
    sizes = torch.tensor(counts, dtype=objects.dtype).clamp_min(1.0)
    centroid = torch.zeros(h, graphs, 3, dtype=objects.dtype).index_add_(1, graph_of, objects) / sizes[:, None]
    arm = objects - centroid[:, graph_of]
    gyration = torch.zeros(graphs, dtype=objects.dtype).index_add_(0, graph_of, arm[-1, :, :2].pow(2).sum(-1))
    gyration = (gyration / sizes).sqrt().clamp_min(1e-6)
    angle = (draws[..., 2] / gyration)[:, graph_of]  # [h, No]
    cos, sin = angle.cos(), angle.sin()
    moved = objects.clone()
    moved[..., 0] = centroid[:, graph_of, 0] + cos * arm[..., 0] - sin * arm[..., 1] + draws[:, graph_of, 0]
    moved[..., 1] = centroid[:, graph_of, 1] + sin * arm[..., 0] + cos * arm[..., 1] + draws[:, graph_of, 1]
    walked = (scale > 0)[graph_of][None, :, None]
    moved = torch.where(walked, moved, objects)  # a scale of 0: untouched, bit for bit
    if carry is None:
        return moved
    arm = carry - centroid[-1, graph_of]
    cos, sin = angle[-1].cos(), angle[-1].sin()
    shifted = carry.clone()
    shifted[..., 0] = centroid[-1, graph_of, 0] + cos * arm[..., 0] - sin * arm[..., 1] + draws[-1, graph_of, 0]
    shifted[..., 1] = centroid[-1, graph_of, 1] + sin * arm[..., 0] + cos * arm[..., 1] + draws[-1, graph_of, 1]
    chosen = walked if carried is None else walked & torch.tensor(carried)[graph_of][None, :, None]
    return moved, torch.where(chosen, shifted, carry)


def holding(pushes: list[PushSteps], starts: list[int]) -> torch.Tensor | None:
    """[G] the steps each push's gripper still holds its object after its start step; None when no push has
    a gripper (`State.holding`)."""
    if all(p.grasp is None for p in pushes):
        return None
    return torch.tensor([p.holding(t) for p, t in zip(pushes, starts)], dtype=torch.int64)


def start_state(model: LearnedSimulator, pushes: list[PushSteps], materials: list[str],
                unit_phis: list[np.ndarray], starts: list[int] | None = None,
                ahead: int | None = None) -> tuple[State, torch.Tensor]:
    """The batch of pushes at a step (their first by default), and the tool path ahead [S, Mt, 3].

    Args:
        unit_phis: per push the normalized properties of its material.
        starts: per push the step the window starts from (its observed history up to there).
        ahead: tool steps returned (default: the rest of each push, which must then be equally long).
    """
    h = model.config.history
    starts = starts or [0] * len(pushes)
    cat = lambda arrays: torch.from_numpy(np.concatenate(arrays, axis=-2).astype(np.float64))  # noqa: E731
    phi = np.stack([model.phi_slots(m, u) for m, u in zip(materials, unit_phis)])
    state = State(cat([history(p.object, t, h) for p, t in zip(pushes, starts)]),
                  cat([history(p.tool, t, h) for p, t in zip(pushes, starts)]),
                  [p.object.shape[1] for p in pushes], [p.tool.shape[1] for p in pushes], list(materials),
                  torch.from_numpy(phi), torch.tensor([p.contact for p in pushes], dtype=torch.float64),
                  holding(pushes, starts))
    end = lambda t: None if ahead is None else t + 1 + ahead  # noqa: E731
    return state, cat([p.tool[t + 1:end(t)] for p, t in zip(pushes, starts)])
