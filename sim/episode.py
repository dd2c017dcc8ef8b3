"""One simulated episode: sample an object's properties and geometry, then record random pushes."""

from __future__ import annotations

import json

import numpy as np

from adaptigraph.episodes import Episode, Push
from adaptigraph.pointcloud import farthest_point_indices
from registry import Material
from sim import build_scene, push_sampler


def episode_seed(seed: int, index: int) -> int:
    """The seed of episode `index` of a data set made with `seed`: independent of worker order."""
    state = np.random.SeedSequence(entropy=seed, spawn_key=(index,)).generate_state(2, np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1]))  # < 2**63, fits the file's int64 attribute


def record_push(scene, action: np.ndarray, material: Material, keep: np.ndarray, speed: float | None = None) -> Push:
    """Run one interaction at `speed` (m/s; default the registry's first) and the settling after it,
    recording frames at the registry's frame rate: a push (x0, y0, x1, y1), or for a gripper a grasp
    (x0, y0, x1, y1, lift: `sim.scene.Gripping.start_grasp`), recorded with its `grasp` flags.

    Returns:
        Push with object [T, len(keep), 3] and tool [T, M, 3] in m, time [T] in s.
    """
    interaction = material.interaction
    start, end = action[:2], action[2:4]
    speed = speed or interaction.push_speed(0)
    gripper = material.tool.kind == "gripper"
    if gripper and len(action) != 5:
        raise ValueError(f"material {material.name!r} is moved by a gripper: an action is x0, y0, x1, y1, lift "
                         f"(5 numbers), not {len(action)}")
    travel = np.linalg.norm(end - start) + (float(action[4]) if gripper else 0.0)
    duration = travel / speed + interaction.settle_time
    frames = int(np.ceil(duration * interaction.frame_rate - 1e-9)) + 1
    frame_dt = 1.0 / interaction.frame_rate
    if gripper:
        scene.start_grasp(start, end, float(action[4]), speed)
    else:
        scene.start_push(start, end, speed)
    objects, tools = [scene.positions()[keep]], [scene.tool_particles(0.0)]
    for k in range(1, frames):
        scene.advance(frame_dt)
        objects.append(scene.positions()[keep])
        tools.append(scene.tool_particles(k * frame_dt))
    scene.end_push()
    grasp = np.array([scene.grasping(k * frame_dt) for k in range(frames)], np.uint8) if gripper else None
    return Push(object=np.asarray(objects, np.float32), tool=np.asarray(tools, np.float32),
                time=(np.arange(frames) * frame_dt).astype(np.float32),
                action=np.asarray(action, np.float32), correspondence=True, grasp=grasp)


def simulate_episode(material: Material, pushes: int, seed: int, name: str,
                     effects: dict[str, float] | None = None) -> Episode:
    """Simulate one object with freshly sampled properties through `pushes` random pushes.

    Args:
        seed: the episode's own seed (see `episode_seed`); same seed, same episode.
        effects: overrides of effect defaults (validated against the registry by the caller).
    """
    rng = np.random.default_rng(seed)
    properties = {k: q.sample(rng) for k, q in material.properties.items()}
    geometry = {k: q.sample(rng) for k, q in material.geometry.items()}
    params = material.physical_parameters(properties, effects)
    scene = build_scene(material)
    scene.reset(geometry, params, rng)
    keep = np.sort(farthest_point_indices(scene.positions(), material.particles.recorded))
    sample = push_sampler(material.interaction.sampler)
    recorded = []
    for k in range(pushes):
        action = sample(scene.positions(), material, rng)
        recorded.append(record_push(scene, action, material, keep, material.interaction.push_speed(k)))
    in_force = {k: v for k, v in params.items() if k not in properties}
    return Episode(name=name, tool=material.tool.kind, tool_radius=material.tool.radius,
                   pushes=tuple(recorded), properties=properties, effects=in_force, seed=seed,
                   extra={"geometry": json.dumps(geometry, sort_keys=True)})
