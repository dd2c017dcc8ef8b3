"""Simulators and interaction samplers, registered by name (the registry refers to these names).

Entries are import paths so that importing `sim` does not start taichi or pymunk.
"""

from __future__ import annotations

import functools
import importlib

from registry import Material, RegistryError

SCENES = {"taichi_rope": "sim.rope_scene:RopeScene", "pymunk_rope": "sim.pymunk_rope:PymunkRopeScene",
          "pymunk_rope_sticky": "sim.pymunk_rope:StickyStickRopeScene",
          "pymunk_rope_stiffening": "sim.pymunk_rope:StiffeningRopeScene"}
PUSH_SAMPLERS = {"push_through": "sim.pushes:sample_push_through"}


def _resolve(table: dict[str, str], kind: str, name: str):
    if name not in table:
        raise RegistryError(f"unknown {kind} {name!r} (registered: {', '.join(sorted(table))})")
    module, attr = table[name].split(":")
    return getattr(importlib.import_module(module), attr)


@functools.lru_cache(maxsize=4)
def _scene_for(material_json: str):
    material = Material.model_validate_json(material_json)
    scene = _resolve(SCENES, "simulator", material.simulator)(material)
    unknown = (set(material.properties) | set(material.effects)) - set(scene.parameters)
    if unknown:
        raise RegistryError(
            f"material {material.name!r}: simulator {material.simulator!r} has no parameter(s) "
            f"{sorted(unknown)} (it simulates: {', '.join(sorted(scene.parameters))})")
    return scene


def build_scene(material: Material):
    """The scene for `material`, built once per process (taichi fields are allocated once)."""
    return _scene_for(material.model_dump_json())


def outline(material: Material, points, ordered: bool = False):
    """The object's shape as points that do not depend on how it was sampled: the scene's `outline`
    (a rope's resampled centreline), or the points themselves when the scene has none. `ordered`: the
    points come in the simulator's own particle order."""
    scene = _resolve(SCENES, "simulator", material.simulator)
    shape = getattr(scene, "outline", None)
    return shape(points, ordered) if shape is not None else points


def push_sampler(name: str):
    return _resolve(PUSH_SAMPLERS, "push sampler", name)
