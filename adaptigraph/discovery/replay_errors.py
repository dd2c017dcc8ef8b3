"""How far replays with chosen parameters land from the recording: outline Chamfer at check frames, in batches."""

from __future__ import annotations

import numpy as np

from adaptigraph.episodes import Episode
from registry import Material

FRAMES = 6  # recorded frames per push a replay is compared at (the pushing phase too, not only the end)


def check_frames(push) -> np.ndarray:
    """The frames a replay is compared at: `FRAMES` evenly spaced through the push, the last included."""
    t = len(push.time)
    return np.unique(np.linspace(0, t - 1, FRAMES + 1).round().astype(np.int64)[1:])


class ReplayErrors:
    """Errors of parameter settings on every push: the mean over the check frames of the Chamfer between
    the simulated and the recorded object's outlines (shapes, whatever points sampled them), in batches.

    The pushes are flattened object by object; the first half of each object's pushes are its fit pushes,
    the others held out (in-sample when an object has one push). Replays are deterministic: a push met
    again with the same parameters (a search's clipped step, an effect's default beside the base) is
    answered from the earlier replay (15% of a probe's, measured), not simulated again.
    """

    def __init__(self, replays, episodes: list[Episode], material: Material):
        from sim import outline

        self.replays, self.episodes, self.material = replays, episodes, material
        self.split = [max(1, len(e.pushes) // 2) for e in episodes]
        self.frames = [[check_frames(p) for p in e.pushes] for e in episodes]
        self.recorded = [[[outline(material, p.object[f]) for f in frames] for p, frames in zip(e.pushes, per_push)]
                         for e, per_push in zip(episodes, self.frames)]
        self.done: dict[tuple, tuple[np.ndarray, float]] = {}  # (push, parameters) -> (states, error)
        self.replayed = 0  # replays simulated (those answered from `done` not counted)

    def run(self, settings: list[list[dict[str, float]]], pushes: np.ndarray | None = None
            ) -> tuple[list[list[np.ndarray | None]], list[np.ndarray]]:
        """settings[s][e]: the parameters of object e in setting s -> per setting: per push the simulated
        states at the check frames, and [pushes] errors (m). `pushes`: a mask over the flattened pushes
        to replay (default all); the others' states are None and errors NaN."""
        flat = [(e, k) for e, episode in enumerate(self.episodes) for k in range(len(episode.pushes))]
        chosen = [i for i in range(len(flat)) if pushes is None or pushes[i]]
        jobs, references, keys, wanted = [], [], {}, []
        for s, per_episode in enumerate(settings):
            for i in chosen:
                e, k = flat[i]
                key = (i, tuple(sorted(per_episode[e].items())))
                wanted.append((s, i, key))
                if key not in self.done and key not in keys:
                    episode = self.episodes[e]
                    keys[key] = None
                    jobs.append((episode.pushes[k], per_episode[e], episode.tool_radius, self.frames[e][k]))
                    references.append(self.recorded[e][k])
        # the errors are computed beside the replays, in the workers
        self.done.update(zip(keys, self.replays.run(jobs, references=references)))
        self.replayed += len(jobs)
        out_states = [[None] * len(flat) for _ in settings]
        out_errors = [np.full(len(flat), np.nan) for _ in settings]
        for s, i, key in wanted:
            out_states[s][i], out_errors[s][i] = self.done[key]
        return out_states, out_errors

    def masks(self) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks over the flattened pushes: fit and held-out (in-sample when an object has one push)."""
        fit, held = [], []
        for episode, n_fit in zip(self.episodes, self.split):
            for k in range(len(episode.pushes)):
                fit.append(k < n_fit)
                held.append(k >= n_fit or len(episode.pushes) == 1)
        return np.array(fit), np.array(held)

    def episode_of(self) -> np.ndarray:
        """[pushes] the object each flattened push belongs to."""
        return np.concatenate([np.full(len(e.pushes), i) for i, e in enumerate(self.episodes)])
