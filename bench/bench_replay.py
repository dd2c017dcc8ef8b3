"""The rope simulator's throughput with ropes side by side (lanes), and replays one at a time against in lanes.

    python bench/bench_replay.py [--lanes 1,2,4,8] [--replays 16]

Part 1: CPU time per rope-substep of the taichi rope (40 particles, pushed by the stick) with 1, 2, 4
and 8 ropes stepped side by side in one simulator (best of 5 runs of 0.5 s of simulated time).
Part 2: `--replays` recorded pushes (the project's simulator, data seed 0, soft and stiff ropes),
replayed with their true parameters one at a time (`sim.replay.replay`) and in the lanes of one scene
(`sim.replay.Replays` in this process): CPU time of each, and whether the states are the same bits.
One process, one thread; CPU time, so other work on the machine changes it little.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PARTICLES = 40
SPACING = 0.007  # m
RADIUS = 0.005  # m


def substep_cost(lanes: int) -> float:
    """µs of CPU time per rope-substep with `lanes` ropes side by side."""
    from sim.rope import RopeSimulator

    sim = RopeSimulator(PARTICLES, lanes=lanes)
    x = np.stack([np.arange(PARTICLES) * SPACING, np.zeros(PARTICLES), np.full(PARTICLES, RADIUS)], 1)
    params = {"stiffness": 3e-4, "table_friction": 0.5, "mass": 0.02, "damping": 1.0, "table_tilt": 0.0}
    for q in range(lanes):
        sim.reset(x, RADIUS, params, lane=q)
        sim.set_tool(np.array([0.1, -0.05]), np.array([0.1, 0.05]), 0.1, 0.01, lane=q)
    sim.advance_lanes([0.01] * lanes)  # compiled
    best = np.inf
    for _ in range(5):
        start = time.process_time()
        sim.advance_lanes([0.5] * lanes)
        best = min(best, time.process_time() - start)
    substeps = np.ceil(0.5 / sim.stable_dt() - 1e-9)
    return best / substeps / lanes * 1e6


def replays(count: int) -> tuple[float, float, bool]:
    """CPU seconds of `count` replays one at a time and side by side, and whether they agree bit for bit."""
    import json

    from adaptigraph.discovery.measurements import write_measurements
    from adaptigraph.discovery.replay_errors import check_frames
    from adaptigraph.episodes import EpisodeReader
    from registry import get_material
    from sim import scene_lanes
    from sim.replay import Replays, replay

    rope = get_material("rope")
    with tempfile.TemporaryDirectory() as folder:
        path, truth_path = write_measurements(rope, {}, -(-count // 4), 4, 0, Path(folder) / "m.h5", workers=1,
                                              tool_speed=(0.1, 0.5), progress=False)
        truth = json.loads(Path(truth_path).read_text())
        with EpisodeReader(str(path)) as reader:
            episodes = list(reader)
    jobs = []
    for episode in episodes:
        known = truth["episodes"][episode.name]
        params = {**known["effects"], **known["properties"]}
        for push in episode.pushes:
            jobs.append((push, params, episode.tool_radius, check_frames(push)))
    jobs = jobs[:count]
    replay(rope, *jobs[0][:2], jobs[0][3], jobs[0][2])  # compiled
    with Replays(rope) as pool:  # in this process, in groups of the scene's lanes
        pool.run(jobs[:scene_lanes(rope)])  # compiled: every lane taking substeps, and some
        start = time.process_time()
        one = [replay(rope, push, params, frames, radius) for push, params, radius, frames in jobs]
        alone = time.process_time() - start
        start = time.process_time()
        side = pool.run(jobs)
        together = time.process_time() - start
    same = all(np.array_equal(a, b) for a, b in zip(one, side))
    return alone, together, same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lanes", default="1,2,4,8", help="comma-separated lane counts of part 1")
    parser.add_argument("--replays", type=int, default=16, help="recorded pushes of part 2")
    args = parser.parse_args()

    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    costs = {int(n): substep_cost(int(n)) for n in args.lanes.split(",")}
    base = costs.get(1)
    for n, cost in costs.items():
        ratio = f" ({base / cost:.2f}x one rope's throughput)" if base and n > 1 else ""
        print(f"{n} lane(s): {cost:.2f} us of CPU per rope-substep{ratio}")
    alone, together, same = replays(args.replays)
    print(f"{args.replays} replays of recorded pushes: {alone:.2f} s one at a time, {together:.2f} s side by side "
          f"({alone / together:.2f}x); the same bits: {same}")


if __name__ == "__main__":
    main()
