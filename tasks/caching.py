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


def material_declarations(names, exclude: tuple[str, ...] = (), only: tuple[str, ...] | None = None) -> str:
    """sha256 over the registry's declarations of the materials `names` (the registry in effect now:
    $ADAPTIGRAPH_REGISTRY or the packaged one), less the sections in `exclude` or of those in `only`;
    other materials' entries do not enter it."""
    from registry import get_material

    digest = hashlib.sha256()
    for name in sorted(set(names)):
        digest.update(get_material(name).model_dump_json(include=set(only) if only else None,
                                                         exclude=set(exclude) or None).encode())
    return digest.hexdigest()


def datasets_materials_policy(parameter: str = "datasets") -> CachePolicy:
    """A key part over the registry declarations of the materials of the data sets in `parameter`, less
    their `estimation` and `tasks` sections (how φ is searched for and what is planned do not change the model)."""
    return CacheKeyFnPolicy(cache_key_fn=lambda _ctx, params: material_declarations(
        (d["material"] for d in params[parameter]), exclude=("estimation", "tasks")))


def file_material_policy(*parameters: str) -> CachePolicy:
    """A key part over the `estimation` declaration (the objective) of the material of each episode file
    in `parameters` ({path, ...} references; its `material` when it names one, else the file's own):
    what an estimate depends on beyond the file, the model and the search settings."""

    def material_of(ref: dict) -> str:
        if ref.get("material"):
            return ref["material"]
        from adaptigraph.episodes import EpisodeReader

        try:
            with EpisodeReader(ref["path"]) as reader:
                return reader.material
        except Exception:  # noqa: BLE001 - the task itself reports an unreadable file, in one line
            return "(unreadable)"

    def key(_ctx, params) -> str:
        names = [material_of(params[p]) for p in parameters]
        known = [n for n in names if n != "(unreadable)"]
        try:
            return material_declarations(known, only=("estimation",)) + str(len(names) - len(known))
        except Exception:  # noqa: BLE001 - a material the registry lacks: the task says so
            return "(undeclared)"

    return CacheKeyFnPolicy(cache_key_fn=key)
