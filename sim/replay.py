"""Replay a recorded push in the simulator from the recorded start state, with chosen physical parameters.

The physics probe of discovery: the start frame (any particle count, any order) is rebuilt as a
simulator state, the tool follows the recorded track (its measured speed, not the registry's), and
the simulated object is read back at the recorded times.
"""

from __future__ import annotations

import functools
from typing import Self

import numpy as np

from adaptigraph.episodes import Push
from adaptigraph.episodes.tools import STEADY, STRAIGHT, straightness, tool_pose
from registry import Material
from sim import build_scene, scene_class, scene_lanes


class UnsupportedPush(ValueError):
    """A recorded push the scenes cannot replay (a curved track, a turning tool); one line."""


def tool_motion(push: Push, where: str = "a push") -> tuple[np.ndarray, np.ndarray, float]:
    """Start and end (x, y) of the tool's straight track and its speed (m/s), from the recorded frames:
    the slope of distance over time while it moves (the time it stops is known only to a frame, 3% of
    a 1 s push at 30 FPS). The pose is the tool particles' (`tool_pose`), one particle or several.

    Raises:
        UnsupportedPush: the track is not straight or the tool turns (the scenes replay straight pushes
            of a tool that keeps its yaw); the message starts with `where`.
    """
    stray, turn = straightness(push.tool)
    wrong = ([f"turns by {np.degrees(turn):.1f} deg"] if turn > STEADY else []) + \
        ([f"leaves its straight track by {stray * 1e3:.1f} mm"] if stray > STRAIGHT else [])
    if wrong:
        raise UnsupportedPush(f"{where}: the tool {' and '.join(wrong)}; the simulators replay straight pushes of a "
                              f"tool that keeps its yaw (within {STRAIGHT * 1e3:.0f} mm and {np.degrees(STEADY):.0f} deg)")
    centre = tool_pose(push.tool)[0]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centre, axis=0), axis=1))])
    time = np.asarray(push.time, np.float64)
    inside = (path > 1e-6) & (path < path[-1] - 1e-6)  # frames while the tool moves: distance linear in time
    if inside.sum() >= 2 and np.ptp(time[inside]) > 0:
        return centre[0], centre[-1], float(np.polyfit(time[inside], path[inside], 1)[0])
    moving = np.flatnonzero(path >= path[-1] - 1e-6)  # too few frames in motion: distance over time to stop
    stop = float(time[moving[0]]) if len(moving) else float(time[-1])
    speed = path[-1] / stop if stop > 0 and path[-1] > 0 else 0.0
    return centre[0], centre[-1], speed


def _frames(push: Push, frames: np.ndarray | None) -> np.ndarray:
    return np.asarray([len(push.time) - 1] if frames is None else frames, np.int64)


def replay(material: Material, push: Push, params: dict[str, float], frames: np.ndarray | None = None,
           tool_radius: float | None = None) -> np.ndarray:
    """Simulated object particles at the recorded `frames` (default: the last one).

    Returns:
        [len(frames), N_sim, 3] m, N_sim = the material's simulated particle count.
    """
    frames = _frames(push, frames)
    scene = build_scene(material)
    scene.place(push.object[0], params)
    start, end, speed = tool_motion(push)
    scene.start_push(start, end, speed or None, tool_radius)
    out, now = [], 0.0
    for f in frames:
        t = float(push.time[f])
        if t > now:
            scene.advance(t - now)
            now = t
        out.append(scene.positions())
    scene.end_push()
    return np.asarray(out)


def replay_side_by_side(material: Material, jobs: list[tuple[Push, dict[str, float], float | None, np.ndarray | None]]
                        ) -> list[np.ndarray]:
    """`replay` of each (push, parameters, tool radius, frames), the jobs in the lanes of one scene
    (`sim.scene.Laned`, at most its `LANES`): the same arrays, in less time."""
    lanes = scene_lanes(material)
    if len(jobs) > lanes:
        raise ValueError(f"{len(jobs)} replays for {lanes} lanes")
    scene = build_scene(material, lanes=lanes)
    frames = [_frames(push, f) for push, _, _, f in jobs]
    for lane, (push, params, tool_radius, _) in enumerate(jobs):
        scene.place(push.object[0], params, lane=lane)
        start, end, speed = tool_motion(push)
        scene.start_push(start, end, speed or None, tool_radius, lane=lane)
    out, now = [[] for _ in jobs], [0.0] * len(jobs)
    for k in range(max(len(f) for f in frames)):
        durations = [0.0] * lanes
        for lane, (push, *_) in enumerate(jobs):
            if k < len(frames[lane]) and (t := float(push.time[frames[lane][k]])) > now[lane]:
                durations[lane], now[lane] = t - now[lane], t
        scene.advance_lanes(durations)
        now_all = scene.lane_positions()
        for lane in range(len(jobs)):
            if k < len(frames[lane]):
                out[lane].append(now_all[lane])
    for lane in range(len(jobs)):
        scene.end_push(lane=lane)
    return [np.asarray(o) for o in out]


def _replay_group(group: tuple[str, list[tuple[list | None, Push, dict[str, float], float | None, np.ndarray | None]]]):
    """Replays of one group of jobs (side by side where the scene can), each with its error when it has
    references."""
    from adaptigraph.metrics import shape_distance
    from sim import outlines

    material_json, jobs = group
    material = _material(material_json)
    plain = [job[1:] for job in jobs]
    if scene_lanes(material) > 1:
        states = replay_side_by_side(material, plain)
    else:
        states = [replay(material, push, params, frames, radius) for push, params, radius, frames in plain]
    checked = [k for k, (references, *_) in enumerate(jobs) if references is not None]
    # the outlines of every checked job's frames at once: one particle count in a group
    shapes = outlines(material, np.concatenate([states[k] for k in checked]), ordered=True) if checked else []
    out, at = list(states), 0
    for k in checked:
        frames = len(states[k])
        out[k] = (states[k], float(np.mean([shape_distance(shape, ref)
                                            for shape, ref in zip(shapes[at:at + frames], jobs[k][0])])))
        at += frames
    return out


@functools.lru_cache(maxsize=4)
def _material(material_json: str) -> Material:
    return Material.model_validate_json(material_json)


class Replays:
    """Many replays of (push, parameters, tool radius, frames), in order, optionally in worker processes.

    Use as a context manager: with workers > 1 one pool of spawned processes (one taichi program each)
    serves every `run`. A scene that simulates objects side by side (`sim.scene.Laned`) gets the jobs in
    groups of close cost. Results depend on neither the workers nor the groups.
    """

    def __init__(self, material: Material, workers: int = 1):
        self.material_json, self.workers, self.pool = material.model_dump_json(), workers, None

    def __enter__(self) -> Self:
        if self.workers > 1:
            import multiprocessing as mp

            from sim.dataset import _init_worker

            self.pool = mp.get_context("spawn").Pool(self.workers, initializer=_init_worker)
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    def run(self, jobs: list[tuple[Push, dict[str, float], float | None, np.ndarray | None]],
            references: list | None = None) -> list:
        """Per job the simulated object at its frames, [F, N_sim, 3] m; with `references` (per job the
        recorded outlines at its frames), (that, the mean over the frames of the Chamfer between its
        `sim.outline` and them, m), computed in the workers too."""
        references = references if references is not None else [None] * len(jobs)
        material = _material(self.material_json)
        lanes = scene_lanes(material)
        # no more lanes than keep every worker busy: two jobs side by side on each of two workers beat four
        # side by side on one
        lanes = max(1, min(lanes, -(-len(jobs) // max(1, self.workers))))
        order = list(range(len(jobs)))
        if lanes > 1:
            # longest first: a group takes as long as its longest job, so jobs of close cost share a group;
            # handed out in this order, the groups also leave no worker idle long at the end of a batch
            key = scene_class(material).lane_key
            cost = [key(params) * float(push.time[_frames(push, frames)[-1]]) for push, params, _, frames in jobs]
            order.sort(key=lambda i: -cost[i])
        groups = [order[i:i + lanes] for i in range(0, len(order), lanes)]
        payload = [(self.material_json, [(references[i], *jobs[i]) for i in group]) for group in groups]
        if self.pool is None or len(payload) < 2:
            results = [_replay_group(p) for p in payload]
        else:
            # one group at a time: a stiff rope's replay takes ten times a soft one's, and chunks of them left a
            # worker idle at the end of a batch (a search waits for every batch)
            results = self.pool.map(_replay_group, payload, chunksize=1)
        out = [None] * len(jobs)
        for group, result in zip(groups, results):
            for i, r in zip(group, result):
                out[i] = r
        return out
