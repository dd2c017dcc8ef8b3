"""Simulators and interaction samplers, registered by name (the registry refers to these names).

Entries are import paths so that importing `sim` does not start taichi or pymunk. A scene class is a
`sim.scene.Scene` (its members, shapes and units are documented there).
"""

from __future__ import annotations

import ast
import functools
import importlib
from pathlib import Path

import numpy as np

from adaptigraph.episodes.tools import GRASP_REACH
from registry import Material, RegistryError

SCENES = {"taichi_rope": "sim.rope_scene:RopeScene", "pymunk_rope": "sim.pymunk_rope:PymunkRopeScene",
          "pymunk_rope_sticky": "sim.pymunk_rope:StickyStickRopeScene",
          "pymunk_rope_stiffening": "sim.pymunk_rope:StiffeningRopeScene", "pymunk_box": "sim.box:BoxScene",
          "taichi_cloth": "sim.cloth_scene:ClothScene"}
PUSH_SAMPLERS = {"push_through": "sim.pushes:sample_push_through", "grasp_drag": "sim.grasps:sample_grasp_drag"}
TABLES = ("SCENES", "PUSH_SAMPLERS")  # the registration tables: one entry per simulator or sampler
PACKAGE = Path(__file__).parent


def _resolve(table: dict[str, str], kind: str, name: str):
    if name not in table:
        raise RegistryError(f"unknown {kind} {name!r} (registered: {', '.join(sorted(table))})")
    module, attr = table[name].split(":")
    return getattr(importlib.import_module(module), attr)


@functools.lru_cache(maxsize=4)
def _scene_for(material_json: str, lanes: int):
    material = Material.model_validate_json(material_json)
    cls = _resolve(SCENES, "simulator", material.simulator)
    scene = cls(material, lanes=lanes) if lanes > 1 else cls(material)
    unknown = (set(material.properties) | set(material.effects)) - set(scene.parameters)
    if unknown:
        raise RegistryError(
            f"material {material.name!r}: simulator {material.simulator!r} has no parameter(s) "
            f"{sorted(unknown)} (it simulates: {', '.join(sorted(scene.parameters))})")
    return scene


def scene_class(material: Material):
    """The class of `material`'s scene, without building one (nothing simulated, no taichi started)."""
    return _resolve(SCENES, "simulator", material.simulator)


def scene_lanes(material: Material) -> int:
    """How many objects `material`'s scene simulates side by side for replays: a `sim.scene.Laned`
    scene's `LANES`, else 1."""
    cls = scene_class(material)
    return cls.LANES if hasattr(cls, "advance_lanes") else 1


def build_scene(material: Material, lanes: int = 1):
    """The scene for `material`, built once per process (taichi fields are allocated once); `lanes` > 1:
    one that simulates that many objects side by side (a `sim.scene.Laned` scene's `LANES`)."""
    if lanes > 1 and scene_lanes(material) == 1:
        raise ValueError(f"simulator {material.simulator!r} simulates one object at a time, not {lanes} side by side")
    return _scene_for(material.model_dump_json(), lanes)


def outline(material: Material, points, ordered: bool = False):
    """The object's shape as points that do not depend on how it was sampled: the scene's `outline`
    (a rope's resampled centreline), or the points themselves when the scene has none. `ordered`: the
    points come in the simulator's own particle order."""
    shape = getattr(scene_class(material), "outline", None)
    return shape(points, ordered) if shape is not None else points


def outlines(material: Material, points, ordered: bool = False) -> list:
    """`outline` of each of B point sets ([B, N, 3] m) of one count: the same arrays, faster together."""
    shapes = getattr(scene_class(material), "outlines", None)
    return shapes(points, ordered) if shapes is not None else list(points)


def check_grasp(push) -> str | None:
    """Why a gripper's recorded interaction (`adaptigraph.episodes.Push`) cannot be a grasp, in one line:
    no `grasp` flags, an action that is not x0, y0, x1, y1, lift, or a frame flagged as held whose
    fingertips are all further than `GRASP_REACH` from every object particle; None when it can be."""
    if push.grasp is None:
        return "a gripper's interaction needs its 'grasp' flags (1 while it holds the object)"
    if len(push.action) != 5:
        return (f"a gripper's action is x0, y0, x1, y1, lift (5 numbers), not {len(push.action)} "
                f"(a push-only action)")
    for t in np.flatnonzero(push.grasp):
        gap = np.linalg.norm(push.tool[t][:, None].astype(np.float64) - push.object[t][None], axis=2).min()
        if gap > GRASP_REACH:
            return (f"frame {t}: 'grasp' is 1 while the fingertips are {gap * 100:.1f} cm from every particle "
                    f"(a gripper holds within {GRASP_REACH * 100:.0f} cm)")
    return None


def check_file(path) -> None:
    """Raise EpisodeFormatError naming the file, episode, push and rule when a push's frames cannot be its
    material's object as the material's simulator records it (the scene's optional `check`, e.g. a box's
    four corners first; a gripper's grasps, `check_grasp`); a file of a material the registry does not
    declare is checked by the format only."""
    from adaptigraph.episodes import EpisodeFormatError, EpisodeReader
    from registry import load_registry

    with EpisodeReader(path) as reader:
        material = load_registry().materials.get(reader.material)
        if material is None:
            return
        check = getattr(_resolve(SCENES, "simulator", material.simulator), "check", None)
        gripper = material.tool.kind == "gripper"
        if check is None and not gripper:
            return
        for episode in reader:
            for k, push in enumerate(episode.pushes):
                reason = check(np.asarray(push.object, np.float64)) if check is not None else None
                if reason is None and gripper:
                    reason = check_grasp(push)
                if reason:
                    raise EpisodeFormatError(path, f"{material.name}: {reason}", episode.name, str(k))


def push_sampler(name: str):
    return _resolve(PUSH_SAMPLERS, "push sampler", name)


def sources_for(simulator: str, sampler: str, roots: tuple[str, ...] = ("sim.dataset",),
                package: Path = PACKAGE) -> dict[str, str]:
    """{file: source} of the sim code a material's data depend on: `roots`, the modules of its simulator
    and push sampler (registered names), and every sim module those import (read statically,
    transitively). This file counts without its registration tables, plus the two entries resolved: a
    key over these changes with the material's own simulator, not when another material's scene is added."""
    init = ast.parse((package / "__init__.py").read_text())
    tables, rest = {}, []
    for node in init.body:
        names = [t.id for t in getattr(node, "targets", []) if isinstance(t, ast.Name)]
        if len(names) == 1 and names[0] in TABLES:
            tables[names[0]] = ast.literal_eval(node.value)
        else:
            rest.append(node)
    entries = []
    for table, kind, name in (("SCENES", "simulator", simulator), ("PUSH_SAMPLERS", "push sampler", sampler)):
        if name not in tables[table]:
            raise RegistryError(f"unknown {kind} {name!r} (registered: {', '.join(sorted(tables[table]))})")
        entries.append(f"{table}[{name!r}] = {tables[table][name]!r}")
    out = {"__init__.py": ast.unparse(ast.Module(rest, type_ignores=[])) + "\n" + "\n".join(entries)}
    todo = [*roots, *(entry.split(" = ")[1].strip("'").split(":")[0] for entry in entries)]
    while todo:
        module = todo.pop()
        path = _module_file(module, package)
        key = str(path.relative_to(package))
        if module == "sim" or key in out:
            continue
        text = path.read_text()
        out[key] = text
        todo += _sim_imports(ast.parse(text), package)
    return out


def _module_file(module: str, package: Path) -> Path:
    parts = module.split(".")[1:]
    if not parts:
        return package / "__init__.py"
    path = package.joinpath(*parts)
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def _sim_imports(tree: ast.Module, package: Path) -> list[str]:
    """The sim modules a module imports anywhere in it (`from sim import x` counts x when it is a module)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "sim":
                found += [f"sim.{a.name}" for a in node.names if _module_file(f"sim.{a.name}", package).exists()]
            elif node.module.startswith("sim."):
                found.append(node.module)
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith("sim.")]
    return found
