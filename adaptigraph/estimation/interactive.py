"""Interactive estimation in simulation: the simulator plays the world, the model chooses each push.

Compares curiosity-driven pushes with random ones by the estimation error after each interaction.
"""

from __future__ import annotations

import numpy as np

from adaptigraph.dynamics.learned import LearnedSimulator, normalize_phi
from adaptigraph.dynamics.steps import contact_radius
from adaptigraph.episodes import Episode
from adaptigraph.episodes.tools import tool_shape
from adaptigraph.estimation.adapt import adapt
from adaptigraph.estimation.curiosity import CuriosityConfig, choose_push
from adaptigraph.estimation.search import SearchConfig
from adaptigraph.pointcloud import farthest_point_indices
from registry import Material
from sim import build_scene, push_sampler
from sim.episode import record_push


def simulated_object(material: Material, seed: int):
    """The world for one object: a scene holding the object of `seed` (properties and geometry drawn from
    the registry's ranges), the indices of its recorded particles, its properties and the generator the
    draws came from (for what follows). The same seed gives the same object and pose."""
    rng = np.random.default_rng(seed)
    properties = {k: q.sample(rng) for k, q in material.properties.items()}
    geometry = {k: q.sample(rng) for k, q in material.geometry.items()}
    scene = build_scene(material)
    scene.reset(geometry, material.physical_parameters(properties), rng)
    keep = np.sort(farthest_point_indices(scene.positions(), material.particles.recorded))
    return scene, keep, properties, rng


def interact(model: LearnedSimulator, material: Material, seed: int, strategy: str, interactions: int,
             search: SearchConfig, curiosity: CuriosityConfig) -> list[float]:
    """Mean |normalized φ error| over the properties after each of `interactions` pushes on one object.

    strategy: "curiosity" (the model chooses) or "random" (the registry's push sampler). A tool of several
    particles keeps the shape its last recorded push shows (`tool_shape`).
    """
    if strategy not in ("curiosity", "random"):
        raise ValueError(f"unknown strategy {strategy!r} (curiosity | random)")
    info = model.config.material(material.name)
    scene, keep, properties, rng = simulated_object(material, seed)
    truth = normalize_phi(info.scales, [properties[k] for k in info.properties])
    belief = np.asarray(info.mean_phi())
    pushes, errors = [], []
    shape = np.zeros((1, 2)) if material.tool.particles == 1 else None  # a stick: one particle at its axis
    for _ in range(interactions):
        obj = scene.positions()[keep]
        if shape is None and pushes:  # a tool of several particles: its shape as the last push recorded it
            shape = tool_shape(pushes[-1].tool)
        if strategy == "curiosity":
            if shape is None:
                raise ValueError(f"curiosity with a tool of {material.tool.particles} particles needs one recorded "
                                 "push to read its shape: start with a random push")
            action = choose_push(model, material.name, obj, belief, material.interaction.workspace,
                                 material.interaction.push_length, curiosity, rng, shape,
                                 contact_radius(material.tool.kind, material.tool.radius))
        else:
            action = push_sampler(material.interaction.sampler)(scene.positions(), material, rng)
        pushes.append(record_push(scene, action, material, keep))
        episode = Episode(name=f"seed{seed}", tool=material.tool.kind, tool_radius=material.tool.radius,
                          pushes=tuple(pushes))
        result = adapt(model, episode, material.name, None, search)
        belief = result.estimate.mean
        errors.append(float(np.abs(result.estimate.phi - truth).mean()))
    return errors


def compare_strategies(model: LearnedSimulator, material: Material, seeds: list[int], interactions: int,
                       search: SearchConfig, curiosity: CuriosityConfig) -> dict:
    """Mean |φ error| after each interaction, per strategy, over the objects `seeds` make."""
    out = {}
    for strategy in ("curiosity", "random"):
        errors = np.array([interact(model, material, s, strategy, interactions, search, curiosity) for s in seeds])
        out[strategy] = {"mean_abs_error": errors.mean(axis=0).tolist(), "std": errors.std(axis=0).tolist()}
    return out
