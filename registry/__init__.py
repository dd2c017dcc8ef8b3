"""The material registry: load, validate and look up material declarations.

`load_registry()` reads `registry/materials.yaml`, or the file named by $ADAPTIGRAPH_REGISTRY.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import yaml
from pydantic import ValidationError

from adaptigraph.hashing import value_sha256
from registry.schema import Effect, Material, Profile, Quantity, Registry, RegistryError, Task

__all__ = ["Effect", "Material", "Profile", "Quantity", "Registry", "RegistryError", "Task",
           "default_registry_path", "load_registry", "get_material", "get_profile", "material_digest", "material_list", "resolve"]

DEFAULT_PATH = Path(__file__).with_name("materials.yaml")


def default_registry_path() -> Path:
    """$ADAPTIGRAPH_REGISTRY, else the project's own registry (written by add-effect) when it has one,
    else the shipped registry/materials.yaml."""
    if os.environ.get("ADAPTIGRAPH_REGISTRY"):
        return Path(os.environ["ADAPTIGRAPH_REGISTRY"])
    from adaptigraph.settings import project_home
    from registry.edit import project_registry

    local = project_registry(project_home())
    return local if local.is_file() else DEFAULT_PATH


def _one_line(err: ValidationError) -> str:
    first = err.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    first["msg"] = first["msg"].removeprefix("Value error, ")
    more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{where}: {first['msg']}{more}"


def read_yaml(path: Path, label: str, error: type[Exception]):
    """`yaml.safe_load` of a file; an unreadable file or bad YAML raises `error` in one line."""
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise error(f"{label} {path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise error(f"{label} {path}: not valid YAML ({str(exc).splitlines()[0]})") from None


@functools.lru_cache(maxsize=8)
def _load(path: Path, mtime_ns: int) -> Registry:
    data = read_yaml(path, "registry", RegistryError)
    try:
        return Registry.model_validate(data)
    except ValidationError as exc:
        raise RegistryError(f"registry {path}: {_one_line(exc)}") from None


def load_registry(path: str | Path | None = None) -> Registry:
    """The validated registry; cached per file and modification time."""
    path = Path(path) if path else default_registry_path()
    try:
        mtime = path.stat().st_mtime_ns
    except OSError:
        raise RegistryError(f"registry {path}: file not found") from None
    return _load(path.resolve(), mtime)


def get_material(name: str, registry: Registry | None = None) -> Material:
    registry = registry or load_registry()
    if name not in registry.materials:
        known = ", ".join(sorted(registry.materials))
        raise RegistryError(f"unknown material {name!r} (declared: {known})")
    return registry.materials[name]


def material_list(text: str, registry: Registry | None = None) -> list[str]:
    """The materials of "rope" or "rope,box" (sorted, as a model over several names them), each declared."""
    names = sorted({m.strip() for m in text.split(",")} - {""})
    if not names:
        raise RegistryError(f"material {text!r}: name one material, or several separated by commas")
    for name in names:
        get_material(name, registry)
    return names


def get_profile(material: Material, name: str) -> Profile:
    if name not in material.profiles:
        known = ", ".join(material.profiles)
        raise RegistryError(f"material {material.name!r} has no profile {name!r} (declared: {known})")
    return material.profiles[name]


def resolve(material: str, profile: str, ranges: dict | None = None, effects: dict | None = None,
            registry: Registry | None = None) -> tuple[Material, dict[str, float] | None]:
    """Look up a material and profile and apply sampling-range and effect overrides, validated.

    Returns:
        the (possibly re-ranged) material and the checked effect overrides (None when there are none).
    """
    spec = get_material(material, registry)
    get_profile(spec, profile)
    if ranges:
        spec = spec.with_ranges(ranges)
    return spec, (spec.check_effects(effects) if effects else None)


def material_digest(material: Material) -> str:
    """sha256 of the material's canonical JSON: changes whenever any declared value changes."""
    return value_sha256(material.model_dump(mode="json"))
