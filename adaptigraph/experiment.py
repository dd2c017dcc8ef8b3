"""The experiment spec: one validated YAML file that fully determines a sweep.

    name, materials, profile, seeds, stages, training, evaluation, estimation, discovery, cluster

A spec is checked before anything runs; a bad one is rejected in one line naming the offending
key's path (`training.epochs`, `materials.1`). Stages form a small graph: refreshing one reruns it
and every stage that depends on it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

Stage = Literal["generate", "train", "evaluate", "estimate", "discover", "plan"]
STAGES: tuple[str, ...] = ("generate", "train", "evaluate", "estimate", "discover", "plan")
UPSTREAM: dict[str, tuple[str, ...]] = {"generate": (), "train": ("generate",), "evaluate": ("train",),
                                        "estimate": ("train",), "discover": ("train",), "plan": ("train",)}


class SpecError(ValueError):
    """A spec that cannot run; the message is one line and names the file and key."""


def upstream_of(stage: str) -> list[str]:
    """`stage` and every stage it needs, in run order."""
    needed, todo = set(), [stage]
    while todo:
        s = todo.pop()
        if s not in needed:
            needed.add(s)
            todo += UPSTREAM[s]
    return [s for s in STAGES if s in needed]


def downstream_of(stages: list[str]) -> set[str]:
    """The stages and every stage that depends on any of them (what a refresh reruns)."""
    out = set(stages)
    changed = True
    while changed:
        changed = False
        for s, needs in UPSTREAM.items():
            if s not in out and out & set(needs):
                out.add(s)
                changed = True
    return out


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ModelSize(_Strict):
    """Overrides of the profile's model size (None: the profile's)."""

    hidden: int | None = Field(None, ge=4, le=1024, description="latent width")
    propagation_steps: int | None = Field(None, ge=1, le=20, description="message-passing steps L")
    mlp_layers: int | None = Field(None, ge=1, le=6, description="hidden layers per MLP")


class Training(_Strict):
    variants: list[Literal["ours", "separate_gnn", "unified_gnn"]] = Field(
        default=["ours", "separate_gnn"], min_length=1,
        description="model variants trained per material (the evaluation trains its baselines anyway)")
    epochs: int | None = Field(None, ge=1, le=10_000, description="None: the profile's budget")
    seeds: int = Field(3, ge=1, le=20, description="training seeds per data set the evaluation pools (ours and "
                       "the baselines are trained at each; one seed's ordering is within what a seed changes)")
    batch_size: int | None = Field(None, ge=1, le=4096)
    learning_rate: float | None = Field(None, gt=0.0, le=1.0)
    model: ModelSize = ModelSize()
    joint: bool = Field(True, description="with several materials: ONE model over all of them (the paper's), "
                        "evaluated per material against Separate GNN, Unified GNN and ours trained on each "
                        "material alone; false: one model per material")

    @field_validator("variants")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("a variant is listed twice")
        if "ours" not in v:
            raise ValueError("must include 'ours' (the model the later stages evaluate and adapt)")
        return v


class Estimation(_Strict):
    objects: int = Field(12, ge=1, le=10_000, description="held-out test objects estimated per material")
    pushes: int = Field(3, ge=1, le=100, description="estimate from each object's first K pushes")
    trials: int = Field(50, ge=2, le=10_000, description="objective evaluations per object")


class Planning(_Strict):
    tasks: dict[str, str] = Field(default={}, description="the task planned per material (default: the first "
                                  "the registry declares for it)")
    episodes: int = Field(20, ge=1, le=10_000, description="objects per material, each with its own target")
    steps: int = Field(10, ge=1, le=100, description="pushes at most per episode")
    samples: int = Field(128, ge=2, le=100_000, description="pushes per MPPI iteration")
    interactions: int = Field(3, ge=0, le=100, description="curiosity pushes φ is estimated from")


class Measurement(_Strict):
    path: str = Field(description="an episode file (relative paths are taken from the spec's folder)")
    control: str | None = Field(None, description="a control recording of the same rig, nothing changed: the "
                                "diagnosis's null (default: simulated objects)")


class Discovery(_Strict):
    measurements: list[Measurement] = Field(default=[], description="files the model is compared with")
    mode: Literal["compare", "diagnose", "loop"] = Field(
        "diagnose", description="compare only; compare and rank the declared effects; or the whole discover loop")
    pushes: int = Field(2, ge=1, le=100)
    trials: int = Field(30, ge=2, le=10_000)
    null_objects: int = Field(6, ge=2, le=1000)


class Cluster(_Strict):
    scheduler: str | None = Field(None, description="Dask scheduler address (tcp://HOST:PORT); None: this machine")
    workers: int | None = Field(None, ge=1, le=1024, description="simulation processes per data set (None: cores)")

    @field_validator("scheduler")
    @classmethod
    def _address(cls, v):
        if v is not None and not re.fullmatch(r"(tcp|tls|inproc|ucx)://[^\s/]+(:\d+)?", v):
            raise ValueError(f"{v!r} is not a scheduler address like tcp://127.0.0.1:8786")
        return v


class ExperimentSpec(_Strict):
    name: str = Field(description="names the MLflow experiment (adaptigraph/NAME)", pattern=r"^[A-Za-z0-9][\w.-]*$",
                      max_length=100)
    description: str = ""
    materials: list[str] = Field(min_length=1, description="registry materials")
    profile: str = Field("quick", description="data profile of every material (tiny | small | quick | ...)")
    seeds: list[int] = Field(default=[0], min_length=1, description="one data set and model per seed")
    stages: list[Stage] = Field(default=["generate", "train", "evaluate", "estimate"], min_length=1,
                                description="what a sweep runs (discover needs discovery.measurements)")
    training: Training = Training()
    estimation: Estimation = Estimation()
    discovery: Discovery = Discovery()
    planning: Planning = Planning()
    cluster: Cluster = Cluster()

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v):
        if any(s < 0 for s in v) or len(set(v)) != len(v):
            raise ValueError("seeds must be distinct non-negative integers")
        return v

    @field_validator("materials")
    @classmethod
    def _materials(cls, v):
        from registry import load_registry

        declared = load_registry().materials
        for i, name in enumerate(v):
            if name not in declared:
                raise ValueError(f"materials.{i}: unknown material {name!r} (declared: {', '.join(sorted(declared))})")
        if len(set(v)) != len(v):
            raise ValueError("a material is listed twice")
        return v

    @model_validator(mode="after")
    def _profiles_and_stages(self):
        from registry import load_registry

        declared = load_registry().materials
        for name in self.materials:
            if self.profile not in declared[name].profiles:
                raise ValueError(f"profile: material {name!r} has no profile {self.profile!r} "
                                 f"(declared: {', '.join(declared[name].profiles)})")
        for stage in self.stages:
            missing = [s for s in upstream_of(stage) if s not in self.stages]
            if missing:
                raise ValueError(f"stages: {stage!r} needs {', '.join(missing)}")
        if "discover" in self.stages and not self.discovery.measurements:
            raise ValueError("stages: 'discover' needs discovery.measurements")
        for name, task in self.planning.tasks.items():
            if name not in self.materials:
                raise ValueError(f"planning.tasks.{name}: not one of the spec's materials ({', '.join(self.materials)})")
            if task not in declared[name].tasks:
                raise ValueError(f"planning.tasks.{name}: material {name!r} declares no task {task!r} "
                                 f"(its tasks: {', '.join(declared[name].tasks) or 'none'})")
        if "plan" in self.stages:
            bare = [m for m in self.materials if not declared[m].tasks]
            if bare:
                raise ValueError(f"stages: 'plan' needs a task for every material; {', '.join(bare)} declares none")
        return self

    def task_of(self, material: str) -> str:
        """The planning task of `material`: the spec's, else the first its registry entry declares."""
        from registry import get_material

        return self.planning.tasks.get(material) or next(iter(get_material(material).tasks))


def _one_line(err: ValidationError) -> str:
    first = err.errors()[0]
    where = ".".join(str(p) for p in first["loc"])
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "unknown key"
    elif first["type"] == "literal_error":
        message = f"{first['input']!r} is not allowed ({first['msg'].removeprefix('Input should be ')})"
    if ": " in message and not where:  # model-level checks name their own key
        where, message = message.split(": ", 1)
    more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{where or '(top level)'}: {message}{more}"


def parse_spec(data, source: str = "spec") -> ExperimentSpec:
    """A validated spec from parsed YAML (or a dict from the Prefect UI)."""
    if not isinstance(data, dict):
        raise SpecError(f"{source}: expected a mapping of keys (name, materials, ...), got {type(data).__name__}")
    try:
        return ExperimentSpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(f"{source}: {_one_line(exc)}") from None


def load_spec(path: str | Path) -> ExperimentSpec:
    """Read and validate a spec file; relative measurement paths are resolved against its folder."""
    from registry import read_yaml

    path = Path(path)
    spec = parse_spec(read_yaml(path, "spec", SpecError), f"spec {path}")
    return resolve_paths(spec, path.resolve().parent)


def resolve_paths(spec: ExperimentSpec, folder: Path) -> ExperimentSpec:
    """The spec with measurement paths made absolute against `folder`; each must exist."""
    found = []
    for i, m in enumerate(spec.discovery.measurements):
        paths = {}
        for key in ("path", "control"):
            value = getattr(m, key)
            if value is None:
                continue
            p = Path(value) if Path(value).is_absolute() else folder / value
            if not p.is_file():
                raise SpecError(f"spec: discovery.measurements.{i}.{key}: no such file {str(p)!r}")
            paths[key] = str(p)
        found.append(Measurement(**paths))
    return spec.model_copy(update={"discovery": spec.discovery.model_copy(update={"measurements": found})})


def training_settings_of(spec: ExperimentSpec, materials: str | list[str], seed: int) -> tuple[dict, dict]:
    """The spec's training settings for a model of `materials` (one or several) at `seed`: the budget and
    model size the registry declares for its profile (`joint_training_settings`), with the values the spec's
    `training` section sets (epochs, batch size, learning rate, model size) in their place."""
    from adaptigraph.dynamics.config import joint_training_settings
    from registry import get_material

    t = spec.training
    names = [materials] if isinstance(materials, str) else list(materials)
    train_config, overrides = joint_training_settings([get_material(m) for m in names], spec.profile, t.epochs, seed)
    train_config.update({k: v for k, v in (("batch_size", t.batch_size), ("learning_rate", t.learning_rate))
                         if v is not None})
    overrides.update({k: v for k, v in t.model.model_dump().items() if v is not None})
    return train_config, overrides


def model_groups(spec: ExperimentSpec) -> list[list[str]]:
    """The materials of each model the sweep trains: all of them together (`training.joint`), else one each."""
    if spec.training.joint and len(spec.materials) > 1:
        return [sorted(spec.materials)]
    return [[m] for m in spec.materials]


def measurements_of(spec: ExperimentSpec, material: str) -> list[Measurement]:
    """The spec's measurement files of `material` (the material each file declares)."""
    from adaptigraph.episodes import EpisodeReader

    out = []
    for m in spec.discovery.measurements:
        with EpisodeReader(m.path) as reader:
            if reader.material == material:
                out.append(m)
    return out
