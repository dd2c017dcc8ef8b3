"""Typed, validated declarations of materials: properties φ, candidate effects, tools, data profiles.

Data only; behaviour that varies by material (simulator, push sampler) is registered by name in `sim/`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

Name = str  # registry keys are plain strings everywhere; no magic integers


class RegistryError(ValueError):
    """A registry file or look-up that breaks a rule; the message is one line."""


def to_unit(value, low: float, high: float, log: bool):
    """[low, high] -> [0, 1], linearly in log(value) when `log`; the one normalization of properties."""
    lo, hi, v = (np.log(x) for x in (low, high, value)) if log else (low, high, value)
    return (v - lo) / (hi - lo) if hi > lo else v * 0.0


def from_unit(unit_value, low: float, high: float, log: bool):
    """Inverse of `to_unit`; values outside [0, 1] extrapolate in the same scale."""
    lo, hi = (np.log(low), np.log(high)) if log else (low, high)
    value = lo + unit_value * (hi - lo)
    return np.exp(value) if log else value


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Quantity(_Frozen):
    """A sampled physical quantity: a property φ or a geometry parameter of the object."""

    unit: str
    description: str = ""
    bounds: tuple[float, float] = Field(description="physically admissible values; ranges must lie inside")
    range: tuple[float, float] = Field(description="values sampled for training data")
    sampling: Literal["uniform", "log_uniform"] = "uniform"

    @model_validator(mode="after")
    def _check(self) -> Quantity:
        lo, hi = self.bounds
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds {list(self.bounds)} must be finite with low < high")
        r_lo, r_hi = self.range
        if not (r_lo <= r_hi):
            raise ValueError(f"range {list(self.range)} must have low <= high")
        if r_lo < lo or r_hi > hi:
            raise ValueError(f"range {list(self.range)} lies outside the declared bounds {list(self.bounds)}")
        if self.sampling == "log_uniform" and lo <= 0:
            raise ValueError(f"log_uniform sampling needs positive bounds, got {list(self.bounds)}")
        return self

    def sample(self, rng: np.random.Generator) -> float:
        """One value drawn by the declared sampling law over `range`."""
        return float(from_unit(rng.uniform(0.0, 1.0), *self.range, self.sampling == "log_uniform"))

    def normalize(self, value: np.ndarray | float) -> np.ndarray | float:
        """Map registry units to [0, 1] over `range`, in the sampling law's scale (log for log_uniform)."""
        return to_unit(value, *self.range, self.sampling == "log_uniform")

    def denormalize(self, unit_value: np.ndarray | float) -> np.ndarray | float:
        """Inverse of `normalize`; values outside [0, 1] extrapolate in the same scale."""
        return from_unit(unit_value, *self.range, self.sampling == "log_uniform")


class Effect(_Frozen):
    """A physical setting the model treats as fixed at `default` (a candidate missing effect)."""

    unit: str
    description: str = ""
    default: float
    range: tuple[float, float] = Field(description="admissible values, e.g. for hidden-effect data")
    bounds: tuple[float, float] | None = Field(None, description="physical limits, when promoted to a property")
    separated_by: str = Field("", description="an interaction that brings this effect out apart from the others")
    separated_by_speeds: float | None = Field(
        None, gt=1, description="the ratio of fastest to slowest recorded push speed that tells this effect from "
        "the others declaring one (drag grows with speed, Coulomb friction does not): in recordings spanning less, "
        "such a pair is reported inseparable, never one of them named")
    absorbed_by: Name | None = Field(None, description="a property whose fit takes this effect up exactly, "
                                     "at every interaction: no data tell them apart")
    invisible: bool = Field(False, description="no interaction brings this effect out (the motion does not depend "
                            "on it at all): never a diagnosis candidate, and add-effect refuses it")

    @model_validator(mode="after")
    def _check(self) -> Effect:
        lo, hi = self.range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"range {list(self.range)} must be finite with low <= high")
        if not lo <= self.default <= hi:
            raise ValueError(f"default {self.default} lies outside range {list(self.range)}")
        if self.bounds is not None and not self.bounds[0] <= lo <= hi <= self.bounds[1]:
            raise ValueError(f"bounds {list(self.bounds)} must contain range {list(self.range)}")
        if self.invisible and self.absorbed_by:
            raise ValueError("an effect is invisible or absorbed by a property, not both")
        return self


class Tool(_Frozen):
    kind: Literal["stick", "board", "gripper"]
    radius: float = Field(gt=0, description="m; stick radius, or board half-width")
    particles: int = Field(ge=1, description="tool nodes in the graph (stick 1, board 5, gripper 1-2)")


class Particles(_Frozen):
    simulated: int = Field(ge=2, description="particles the simulator integrates")
    recorded: int = Field(ge=1, description="particles kept in the episode file by farthest-point sampling")

    @model_validator(mode="after")
    def _check(self) -> Particles:
        if self.recorded > self.simulated:
            raise ValueError(f"recorded {self.recorded} exceeds simulated {self.simulated}")
        return self


class Interaction(_Frozen):
    """How random interactions are drawn and recorded."""

    sampler: Name = Field(description="push sampler registered in sim/ by this name")
    push_length: tuple[float, float] = Field(description="m, tool travel of one push")
    start_clearance: float = Field(ge=0, description="m, tool axis to nearest object particle at push start")
    tool_speed: float | tuple[float, ...] = Field(
        description="m/s; a list: the pushes of an episode cycle through these speeds (a measurement protocol "
                    "with slow and fast pushes)")
    settle_time: float = Field(ge=0, description="s recorded after the tool stops")
    frame_rate: float = Field(gt=0, description="Hz of recorded frames")
    workspace: tuple[float, float, float, float] = Field(description="x_min, x_max, y_min, y_max in m")
    lift: tuple[float, float] | None = Field(None, description="m, how high a gripper lifts what it holds "
                                             "before the drag (a gripper's interactions only; push_length is "
                                             "then the drag's length)")

    @model_validator(mode="after")
    def _check(self) -> Interaction:
        lo, hi = self.push_length
        if not 0 < lo <= hi:
            raise ValueError(f"push_length {list(self.push_length)} must satisfy 0 < low <= high")
        if self.lift is not None and not 0 <= self.lift[0] <= self.lift[1]:
            raise ValueError(f"lift {list(self.lift)} must satisfy 0 <= low <= high")
        x0, x1, y0, y1 = self.workspace
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"workspace {list(self.workspace)} must have x_min < x_max and y_min < y_max")
        speeds = self.speeds()
        if not speeds or not all(v > 0 for v in speeds):
            raise ValueError(f"tool_speed {self.tool_speed}: must be > 0 m/s (one value, or a non-empty list)")
        return self

    def speeds(self) -> tuple[float, ...]:
        """The tool speeds the pushes cycle through, m/s."""
        return self.tool_speed if isinstance(self.tool_speed, tuple) else (self.tool_speed,)

    def push_speed(self, index: int) -> float:
        """m/s of an episode's push `index` (0-based)."""
        speeds = self.speeds()
        return speeds[index % len(speeds)]


class Steps(_Frozen):
    tool_travel: float = Field(gt=0, description="m of tool travel per model step (one step per ~1-2 cm)")


class Graph(_Frozen):
    """How the model's graph is built: radius test combined with top-k nearest, rebuilt every step."""

    object_radius: float = Field(gt=0, description="m, object-object edges")
    object_neighbours: int = Field(ge=1, description="at most this many nearest object senders per particle")
    tool_radius: float = Field(gt=0, description="m, tool-to-object edges (tool axis to particle centre)")
    tool_neighbours: int = Field(ge=1, description="at most this many object receivers per tool node")


class Estimation(_Frozen):
    cost: Literal["chamfer", "corner_mse"] = Field(
        "chamfer", description="distance of predicted to observed outcomes (corner_mse for boxes' corners)")
    horizon: int | None = Field(None, ge=1, description="model steps predicted from each observed step "
                                "(default: adaptigraph.estimation.objective.HORIZON)")
    stride: int = Field(1, ge=1, description="observed steps between the starts of the objective's windows "
                        "(1: every step; more: fewer windows, a cheaper objective)")

    def objective(self) -> dict:
        """Keyword arguments of adaptigraph.estimation.objective.Objective."""
        return {"cost": self.cost, "stride": self.stride, **({"horizon": self.horizon} if self.horizon else {})}


class Task(_Frozen):
    """A planning task: push the object until `cost` to a target state is at most `threshold`."""

    description: str = ""
    target: Literal["straight_line", "rigid_pose"] = Field(
        description="how a target is made from the object's particles: straight_line, as many points evenly "
                    "along a segment as long as the object's minimum spanning tree (a rope laid straight); "
                    "rigid_pose, the particles moved by a planar rigid motion (a box at another pose)")
    cost: Literal["chamfer", "mse"] = Field(
        description="distance to the target: chamfer (m; point sets without correspondence) or mse (m^2 over "
                    "corresponding particles: needs pushes recorded with correspondence)")
    threshold: float = Field(gt=0, description="success when the final cost is at most this (the cost's unit)")
    move: tuple[float, float] = Field(description="m, distance of the target's centre from the object's")
    turn: tuple[float, float] = Field(description="rad, the target's turn from the object's principal axis")
    min_distance: float = Field(0.02, ge=0, description="m, d_min: a push may not start closer than this to "
                                "the object (0 for a grasp)")

    @model_validator(mode="after")
    def _check(self) -> Task:
        for name, (lo, hi) in (("move", self.move), ("turn", self.turn)):
            if not lo <= hi:
                raise ValueError(f"{name} {[lo, hi]} must satisfy low <= high")
        if self.move[0] < 0:
            raise ValueError(f"move {list(self.move)}: a distance is >= 0")
        return self


class Profile(_Frozen):
    description: str = ""
    episodes: int = Field(ge=1)
    pushes: int = Field(ge=1, description="interactions per episode")
    training: dict[Name, float | int | str] = Field(
        default_factory=dict, description="the training budget of models trained on these data: fields of "
        "adaptigraph.dynamics.config.TrainConfig (epochs, batch_size, threads, ...); the rest keep its defaults")
    model: dict[Name, int] = Field(default_factory=dict, description="model size: fields of ModelConfig "
                                   "(hidden, propagation_steps, mlp_layers); the rest keep its defaults")

    def data_view(self) -> dict:
        """What decides the simulated data (not how a model trains on them)."""
        return self.model_dump(mode="json", exclude={"training", "model"})


MODEL_SECTIONS = {"steps", "graph", "estimation", "rigid", "planar", "point", "tasks"}  # read by the model only; editing them never regenerates data


class Material(_Frozen):
    name: Name
    description: str = ""
    simulator: Name = Field(description="simulator registered in sim/ by this name")
    tool: Tool
    particles: Particles
    properties: dict[Name, Quantity] = Field(description="φ: what the model is conditioned on")
    effects: dict[Name, Effect] = Field(default_factory=dict)
    geometry: dict[Name, Quantity] = Field(default_factory=dict, description="object shape randomization")
    interaction: Interaction
    steps: Steps
    graph: Graph
    estimation: Estimation = Field(default_factory=Estimation)
    tasks: dict[Name, Task] = Field(default_factory=dict, description="planning tasks by name (adaptigraph plan)")
    rigid: bool = Field(False, description="the object moves as one rigid body (a box): the model predicts only "
                        "its rigid motion, a translation in the table plane and a turn")
    planar: bool = Field(True, description="the object's motion is mostly in the table plane (a pushed rope): "
                         "a deformable object's step may be gated towards a planar rigid motion "
                         "(ModelConfig.deformation_gate); false for an object that is lifted (a grasped cloth)")
    point: tuple[Name, Name] | None = Field(None, description="two properties that name a point in box "
                                            "coordinates (the spec: along corner 0 -> 1 and 1 -> 2, divided by "
                                            "the sides): the model gives every particle its offset to that point, "
                                            "found from the object's first 4 particles (its corners) at every step")
    profiles: dict[Name, Profile]

    @model_validator(mode="after")
    def _check(self) -> Material:
        if not self.properties:
            raise ValueError("at least one property must be declared")
        both = sorted(set(self.properties) & set(self.effects))
        if both:
            raise ValueError(f"{both} declared both as property and as effect; a name is one or the other")
        for name, effect in self.effects.items():
            if effect.absorbed_by is not None and effect.absorbed_by not in self.properties:
                raise ValueError(f"effect {name!r}: absorbed_by {effect.absorbed_by!r} is not a property "
                                 f"(properties: {', '.join(self.properties)})")
        if self.point is not None:
            for name in self.point:
                if name not in self.properties:
                    raise ValueError(f"point: {name!r} is not a property (properties: {', '.join(self.properties)})")
                if self.properties[name].sampling != "uniform":
                    raise ValueError(f"point: {name!r} must be sampled uniform (a coordinate, not a log-scale quantity)")
            if self.point[0] == self.point[1]:
                raise ValueError(f"point: names {self.point[0]!r} twice; it needs one property per box axis")
            if self.particles.recorded < 4:
                raise ValueError(f"point: needs the 4 corners as the first particles, but {self.particles.recorded} are recorded")
        if (self.tool.kind == "gripper") != (self.interaction.lift is not None):
            raise ValueError(f"interaction.lift: declared for a gripper's grasps and only for them (tool.kind "
                             f"is {self.tool.kind!r})")
        return self

    def simulation_view(self) -> dict:
        """The declarations that determine simulated data (not how a model reads them)."""
        view = self.model_dump(mode="json", exclude=MODEL_SECTIONS | {"profiles"})
        if view["interaction"]["lift"] is None:  # a pusher's: its data keep the keys they had before lifts existed
            del view["interaction"]["lift"]
        return {**view, "profiles": {name: p.data_view() for name, p in self.profiles.items()}}

    def physical_parameters(self, properties: dict[str, float], effects: dict[str, float] | None = None) -> dict[str, float]:
        """Every simulator parameter: effect defaults, overridden by `effects`, plus the properties."""
        merged = {name: e.default for name, e in self.effects.items()}
        merged.update(effects or {})
        merged.update(properties)
        return merged

    def pushed_at(self, speeds: float | Sequence[float]) -> Material:
        """A copy whose pushes cycle through `speeds` (m/s; one value: every push at it), e.g. a
        measurement protocol of slow and fast pushes."""
        values = (float(speeds),) if isinstance(speeds, (int, float)) else tuple(float(v) for v in speeds)
        if not values or not all(v > 0 for v in values):
            raise RegistryError(f"tool_speed {','.join(f'{v:g}' for v in values) or '(none)'}: every speed must be > 0 m/s")
        speed = values[0] if len(values) == 1 else values
        if speed == self.interaction.tool_speed:
            return self
        return self.model_copy(update={"interaction": self.interaction.model_copy(update={"tool_speed": speed})})

    def recorded_by(self, simulator: str | None = None, frame_rate: float | None = None,
                    simulated: int | None = None) -> Material:
        """A copy recorded another way: by another registered simulator (an engine the model never saw),
        at another frame rate (Hz), or with another number of simulated particles (another spacing):
        measurements that carry model mismatch, as a rig's do."""
        update = {}
        if simulator is not None and simulator != self.simulator:
            update["simulator"] = simulator
        if frame_rate is not None:
            if not frame_rate > 0:
                raise RegistryError(f"frame_rate {frame_rate:g}: must be > 0 Hz")
            update["interaction"] = self.interaction.model_copy(update={"frame_rate": float(frame_rate)})
        if simulated is not None:
            if simulated < max(2, self.particles.recorded):
                raise RegistryError(f"simulated particles {simulated}: fewer than the {self.particles.recorded} recorded")
            update["particles"] = self.particles.model_copy(update={"simulated": int(simulated)})
        return self.model_copy(update=update) if update else self

    def with_ranges(self, ranges: dict[str, tuple[float, float]]) -> Material:
        """A copy with property/geometry sampling ranges replaced; validated against the declared bounds."""
        props, geometry = dict(self.properties), dict(self.geometry)
        for name, new_range in ranges.items():
            table = props if name in props else geometry if name in geometry else None
            if table is None:
                known = sorted(props) + sorted(geometry)
                raise RegistryError(f"material {self.name!r} has no property or geometry {name!r} (known: {', '.join(known)})")
            try:
                table[name] = Quantity.model_validate({**table[name].model_dump(), "range": tuple(new_range)})
            except ValidationError as exc:
                raise RegistryError(f"material {self.name!r}, {name}: {exc.errors()[0]['msg'].removeprefix('Value error, ')}") from None
        return self.model_validate({**self.model_dump(), "properties": props, "geometry": geometry})

    def check_effects(self, effects: dict[str, float]) -> dict[str, float]:
        """Validate effect overrides (name known, value finite and within range); returns them as floats."""
        out = {}
        for name, value in effects.items():
            if name not in self.effects:
                raise RegistryError(f"material {self.name!r} has no effect {name!r} (known: {', '.join(sorted(self.effects))})")
            lo, hi = self.effects[name].range
            value = float(value)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise RegistryError(f"effect {name}={value} lies outside its range [{lo}, {hi}] {self.effects[name].unit}")
            out[name] = value
        return out


class Registry(_Frozen):
    version: Literal[1]
    materials: dict[Name, Material]

    @model_validator(mode="before")
    @classmethod
    def _name_materials(cls, data: dict) -> dict:
        if isinstance(data, dict) and isinstance(data.get("materials"), dict):
            data = dict(data)
            data["materials"] = {
                k: ({"name": k, **v} if isinstance(v, dict) else v) for k, v in data["materials"].items()
            }
        return data

    @model_validator(mode="after")
    def _check_names(self) -> Registry:
        for key, material in self.materials.items():
            if material.name != key:
                raise ValueError(f"material {key!r} declares name {material.name!r}; they must match")
        return self
