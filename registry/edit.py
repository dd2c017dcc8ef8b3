"""Edits of a registry file that keep its comments and layout: promoting an effect to a property."""

from __future__ import annotations

import shutil
from pathlib import Path

from adaptigraph.files import atomic_path
from registry.schema import Registry, RegistryError


def project_registry(home: Path) -> Path:
    """The project's own registry file (a copy of the shipped one, edited by add-effect)."""
    return home / "registry.yaml"


def promote_effect(source: str | Path, target: str | Path, material: str, effect: str,
                   sampling: str = "uniform") -> Path:
    """Write `target`: `source` with `effect` of `material` moved from `effects` to `properties`.

    The property keeps the effect's unit, description and range (its sampling range from now on); its
    bounds are the effect's declared physical bounds (or its range). The result is validated before
    it replaces `target`, atomically.
    """
    from io import StringIO

    from ruamel.yaml import YAML

    yaml = YAML()  # round-trip: comments and order survive
    yaml.width, yaml.preserve_quotes = 110, True
    source, target = Path(source), Path(target)
    data = yaml.load(source.read_text())  # ruamel's round-trip loader builds no Python objects from tags
    materials = data.get("materials") or {}
    if material not in materials:
        raise RegistryError(f"registry {source}: unknown material {material!r} (declared: {', '.join(materials)})")
    entry = materials[material]
    effects = entry.get("effects") or {}
    if effect not in effects:
        if effect in (entry.get("properties") or {}):
            raise RegistryError(f"registry {source}: {effect!r} is already a property of {material!r}")
        raise RegistryError(f"material {material!r} has no effect {effect!r} (declared: {', '.join(effects)})")
    if (effects[effect] or {}).get("absorbed_by"):
        raise RegistryError(f"effect {effect!r} of {material!r} is absorbed exactly by the property "
                            f"{effects[effect]['absorbed_by']!r}: as a property it could not be estimated apart "
                            f"from it, and adding it cannot lower the error")
    if (effects[effect] or {}).get("invisible"):
        raise RegistryError(f"effect {effect!r} of {material!r} is declared invisible: no interaction brings it out, "
                            f"so as a property it could not be estimated")
    declared = effects.pop(effect)
    prop = {"unit": declared["unit"], "description": declared.get("description", ""),
            "bounds": list(declared.get("bounds") or declared["range"]), "range": list(declared["range"]),
            "sampling": sampling}
    entry["properties"][effect] = prop
    out = StringIO()
    yaml.dump(data, out)
    text = out.getvalue()
    import yaml as pyyaml

    Registry.model_validate(pyyaml.safe_load(text))  # never write a registry that does not load
    with atomic_path(target) as tmp:
        tmp.write_text(text)
    return target


def ensure_project_copy(shipped: Path, home: Path) -> Path:
    """The project registry, copied from the shipped one the first time it is needed."""
    path = project_registry(home)
    if not path.exists():
        with atomic_path(path) as tmp:
            shutil.copyfile(shipped, tmp)
    return path
