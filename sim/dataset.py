"""Data sets of simulated episodes, made in parallel worker processes and written atomically."""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from adaptigraph import interruption
from adaptigraph.episodes import Episode, EpisodeWriter
from registry import Material, Profile
from sim.episode import episode_seed, simulate_episode


def _work(job: tuple[str, int, int, int, dict | None]) -> Episode:
    material_json, pushes, seed, index, effects = job
    material = Material.model_validate_json(material_json)
    return simulate_episode(material, pushes, episode_seed(seed, index), f"{index:06d}", effects)


def _init_worker() -> None:
    # one taichi program per process, one thread each: deterministic and no oversubscription. NumPy's
    # BLAS has loaded by now (this module imports it), so its threads are limited by threadpoolctl.
    from threadpoolctl import threadpool_limits

    os.environ["OMP_NUM_THREADS"] = "1"
    threadpool_limits(limits=1)


def simulate_episodes(material: Material, profile: Profile, seed: int, workers: int = 1,
                      effects: dict[str, float] | None = None) -> Iterator[Episode]:
    """Yield the profile's episodes in index order; the bytes do not depend on `workers`."""
    jobs = [(material.model_dump_json(), profile.pushes, seed, i, effects) for i in range(profile.episodes)]
    if workers <= 1:
        yield from map(_work, jobs)
        return
    ctx = mp.get_context("spawn")  # taichi allows one program per process; never fork a live runtime
    pool = ctx.Pool(min(workers, len(jobs)), initializer=_init_worker)
    try:
        yield from pool.imap(_work, jobs, chunksize=1)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def generate_dataset(material: Material, profile: Profile, seed: int, path: str | Path,
                     workers: int = 1, effects: dict[str, float] | None = None,
                     progress: bool = True, on_episode: Callable[[int, int], None] | None = None) -> Path:
    """Simulate `profile.episodes` episodes and write them to `path` (temporary file, then rename).

    `on_episode(done, total)` is called after each episode is written (progress for a log).
    An interruption (Ctrl-C, kill, an error in a worker, a stop asked through `adaptigraph.interruption`)
    leaves no file at `path`.
    """
    from tqdm import tqdm

    bar = tqdm(total=profile.episodes, desc=f"simulating {material.name}", unit="episode",
               file=sys.stderr, disable=not progress, dynamic_ncols=True)
    with bar, EpisodeWriter(path, material.name, source=f"sim/{material.simulator}") as writer:
        for done, episode in enumerate(simulate_episodes(material, profile, seed, workers, effects), 1):
            writer.write(episode)
            bar.update()
            if on_episode:  # counted here: a disabled bar counts nothing
                on_episode(done, profile.episodes)
            interruption.check()  # a kill whose exception a destructor swallowed still stops here
    return Path(path)
