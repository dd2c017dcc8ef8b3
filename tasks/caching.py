"""Cache policies whose keys cover the library code a task calls (TASK_SOURCE sees only the task) and
the registry declarations it reads (a material's graph or steps decide the model it trains)."""

from __future__ import annotations

import functools
import hashlib
import importlib.util
from pathlib import Path

from prefect.cache_policies import INPUTS, TASK_SOURCE, CacheKeyFnPolicy, CachePolicy


@functools.cache
def code_digest(*modules: str) -> str:
    """sha256 over the source of the named modules or packages (every .py file, in path order)."""
    digest = hashlib.sha256()
    for name in sorted(modules):
        origin = Path(importlib.util.find_spec(name).origin)  # located, not imported: a cache hit needs no torch
        files = sorted(origin.parent.rglob("*.py")) if origin.name == "__init__.py" else [origin]
        for path in files:
            digest.update(str(path.relative_to(origin.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


@functools.cache
def _simulation_digest(simulator: str, sampler: str, roots: tuple[str, ...]) -> str:
    from sim import sources_for

    digest = hashlib.sha256()
    for name, text in sorted(sources_for(simulator, sampler, roots).items()):
        digest.update(name.encode())
        digest.update(text.encode())
    return digest.hexdigest()


def simulation_digest(material, roots: tuple[str, ...] = ("sim.dataset",)) -> str:
    """sha256 over the sim code that makes `material`'s data (a Material or its JSON): its own simulator and
    push sampler and what they import, not other materials' scenes (`sim.sources_for`)."""
    from registry import Material

    if isinstance(material, str):
        material = Material.model_validate_json(material)
    return _simulation_digest(material.simulator, material.interaction.sampler, tuple(roots))


def code_policy(*modules: str, ignore: tuple[str, ...] = ()) -> CachePolicy:
    """INPUTS (less `ignore`) + TASK_SOURCE + a digest of `modules`' source."""
    inputs = INPUTS
    for name in ignore:
        inputs = inputs - name
    return inputs + TASK_SOURCE + CacheKeyFnPolicy(cache_key_fn=lambda *_: code_digest(*modules))


def simulation_policy(roots: tuple[str, ...] = ("sim.dataset",), parameter: str = "material_json") -> CachePolicy:
    """A key part over the sim code of the material in `parameter` (its JSON): `simulation_digest`."""
    return CacheKeyFnPolicy(cache_key_fn=lambda _ctx, params: simulation_digest(params[parameter], roots))


def material_declarations(names) -> str:
    """sha256 over the registry's declarations of the materials `names` (the registry in effect now:
    $ADAPTIGRAPH_REGISTRY or the packaged one); other materials' entries do not enter it."""
    from registry import get_material

    digest = hashlib.sha256()
    for name in sorted(set(names)):
        digest.update(get_material(name).model_dump_json().encode())
    return digest.hexdigest()


def datasets_materials_policy(parameter: str = "datasets") -> CachePolicy:
    """A key part over the registry declarations of the materials of the data sets in `parameter`."""
    return CacheKeyFnPolicy(cache_key_fn=lambda _ctx, params: material_declarations(
        d["material"] for d in params[parameter]))
