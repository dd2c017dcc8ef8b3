"""Hidden-effect data: simulated measurements with one effect away from its default, the truth kept apart.

The measurement file follows the episode spec with the `properties` and `effects` attributes (and
the generator's seed and geometry) removed, as from a real rig; the truth goes to a JSON file beside it.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from adaptigraph.episodes import EpisodeWriter
from adaptigraph.files import atomic_path
from registry import Material, Profile, RegistryError


def parse_effect(text: str, material: Material) -> dict[str, float]:
    """"NAME=VALUE" -> {NAME: VALUE} validated against the material; "none" -> {} (a control)."""
    if text.strip().lower() == "none":
        return {}
    name, sep, value = text.partition("=")
    if not sep:
        raise RegistryError(f"--effect {text!r}: expected NAME=VALUE or none")
    try:
        number = float(value)
    except ValueError:
        raise RegistryError(f"--effect {text!r}: value {value!r} is not a number") from None
    return material.check_effects({name.strip(): number})


def truth_path(measurements: str | Path) -> Path:
    """Where the truth of a measurement file lives: FILE.truth.json beside FILE."""
    path = Path(measurements)
    return path.with_name(path.name + ".truth.json")


def write_measurements(material: Material, effects: dict[str, float], episodes: int, pushes: int, seed: int,
                       out: str | Path, workers: int = 1, tool_speed: float | Sequence[float] | None = None,
                       progress: bool = True) -> tuple[Path, Path]:
    """Simulate `episodes` objects with `effects` in force and write measurements + truth atomically.

    Args:
        tool_speed: m/s of the pushes, when not the registry's (faster pushes bring out inertia and
            the slide after the tool stops); several: each object's pushes cycle through them (slow and
            fast pushes tell speed-dependent losses from Coulomb friction).
    Returns:
        (measurement file, truth file).
    """
    import sys

    from tqdm import tqdm

    from sim.dataset import simulate_episodes

    if tool_speed is not None:
        material = material.pushed_at(tool_speed)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    truth = {"material": material.name, "simulator": material.simulator, "frame_rate": material.interaction.frame_rate,
             "simulated_particles": material.particles.simulated, "hidden": sorted(effects) or "none", "effects": effects,
             "defaults": {k: e.default for k, e in material.effects.items()}, "seed": seed,
             "tool_speed": material.interaction.tool_speed, "episodes": {}}
    profile = Profile(description="measurements", episodes=episodes, pushes=pushes)
    bar = tqdm(total=episodes, desc=f"measuring {material.name}", unit="episode", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)
    with bar, EpisodeWriter(out, material.name, source=f"sim/{material.simulator} (hidden effect)") as writer:
        for episode in simulate_episodes(material, profile, seed, workers, effects or None):
            truth["episodes"][episode.name] = {"properties": episode.properties, "effects": episode.effects,
                                               "seed": episode.seed, **{k: json.loads(v) for k, v in episode.extra.items()}}
            writer.write(dataclasses.replace(episode, properties=None, effects=None, seed=None, extra={}))
            bar.update()
    target = truth_path(out)
    with atomic_path(target) as tmp:
        tmp.write_text(json.dumps(truth, indent=1, sort_keys=True))
    return out, target


def null_material(material: Material, episodes: Sequence) -> Material:
    """The material as the physics null simulates it: pushed as fast as the measurements, push by push
    (for each push index the median speed over the objects, to 1 mm/s), so that a protocol of slow and
    fast pushes is mirrored. Speed decides what the data can tell apart (a rope's slide after the stick
    stops shows friction only when fast; drag grows with speed and Coulomb friction does not)."""
    from sim.replay import tool_motion

    default = material.interaction.push_speed(0)
    per_index = [[tool_motion(e.pushes[k])[2] for e in episodes if k < len(e.pushes)]
                 for k in range(max(len(e.pushes) for e in episodes))]
    speeds = tuple(round(float(np.median([v for v in s if v > 0] or [default])), 3) for s in per_index)
    if len(set(speeds)) == 1:
        speeds = speeds[:1]  # one speed for every push: the registry's form, and `material` itself when equal
    return material.pushed_at(speeds)
