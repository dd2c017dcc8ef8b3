"""What a scene is: the members that recording (`sim/episode.py`), replay (`sim/replay.py`), interactive
estimation (`adaptigraph/estimation/interactive.py`) and outlines (`sim.outline`) call on one.

A simulator is registered by name in `sim.SCENES` as the import path of a class satisfying `Scene`;
`tests/sim/test_scene_protocol.py` checks every registered class against it. Positions are in metres
in the table frame (z up, the table at z = 0); times in seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from registry import Material


@runtime_checkable
class Scene(Protocol):
    """Required: one object on the table and one tool, built once per process for a material."""

    parameters: ClassVar[frozenset[str]]  # the physical parameters it simulates: every property and effect
    # the registry declares for a material it records must be among them (checked by `sim.build_scene`)

    def __init__(self, material: Material) -> None: ...

    def reset(self, geometry: dict[str, float], params: dict[str, float], rng: np.random.Generator) -> None:
        """A new object from sampled `geometry` (the registry's geometry names) with `params` (every name
        in `parameters`, registry units), at a random pose drawn from `rng`, settled at rest."""

    def positions(self) -> np.ndarray:
        """[N, 3] the simulated particles now, N = the registry's `particles.simulated`, in a fixed order."""

    def start_push(self, start: np.ndarray, end: np.ndarray, speed: float | None = None,
                   radius: float | None = None) -> None:
        """The tool goes down at `start` ([2] m) and moves straight to `end` ([2] m) at `speed` (m/s; the
        registry's first push speed when None); `radius` (m) replaces the registry's tool radius."""

    def advance(self, duration: float) -> None:
        """Simulate `duration` s (the tool moving along its push, then at rest at its end)."""

    def end_push(self) -> None:
        """Lift the tool off: the object no longer touches it."""

    def tool_particles(self, t: float) -> np.ndarray:
        """[M, 3] the tool's particles `t` s after the push started, M = the registry's `tool.particles`."""


@runtime_checkable
class Replayable(Protocol):
    """Optional: rebuild the object from an observed frame, so a recorded push can be replayed (the
    physics probe of `diagnose` and `sim.replay` need it; a scene without it only records)."""

    def place(self, points: np.ndarray, params: dict[str, float]) -> None:
        """The object at rest through the observed `points` ([K, 3] m, any count, any order) with `params`."""


@runtime_checkable
class Outlined(Protocol):
    """Optional: the object's shape independent of how its points were sampled (a rope's centreline), for
    comparing point sets of different counts; without it the points themselves are the shape."""

    @staticmethod
    def outline(points: np.ndarray, ordered: bool = False) -> np.ndarray:
        """[K, 3] m the shape through `points` ([N, 3] m; `ordered`: in the simulator's particle order)."""

    @staticmethod
    def outlines(points: np.ndarray, ordered: bool = False) -> list[np.ndarray]:
        """`outline` of each of B point sets ([B, N, 3] m), the same arrays, faster together."""


@runtime_checkable
class Checked(Protocol):
    """Optional: what a recorded frame must be for this simulator's object (`sim.check_file`, run before
    estimation, comparison and diagnosis read a file)."""

    @staticmethod
    def check(frames: np.ndarray) -> str | None:
        """Why `frames` ([T, N, 3] m, one push) cannot be this object, in one line; None when they can."""


@runtime_checkable
class Laned(Protocol):
    """Optional: several objects simulated side by side, for throughput (replays fill `LANES` of them,
    `sim.replay`). Built with `cls(material, lanes=L)`, every member above takes `lane` (0 by default)
    and drives that object alone; a lane's results are those of the same calls on a scene of one lane."""

    LANES: ClassVar[int]  # the lanes a replay fills

    def advance_lanes(self, durations: Sequence[float]) -> None:
        """Each lane `durations[lane]` s further (0: left as it is), all in one pass."""

    def lane_positions(self) -> np.ndarray:
        """[lanes, N, 3] every lane's `positions`, read at once."""

    @staticmethod
    def lane_key(params: dict[str, float]) -> float:
        """How fast simulated time costs with `params`, up to a common factor: work with close keys (times
        the time simulated) is put side by side, so that no lane waits long for the others."""


@runtime_checkable
class Gripping(Protocol):
    """Optional: a gripper's scene (the registry's tool kind "gripper"): its interactions are grasps, and
    its `start_push` refuses a push. `sim.episode.record_push` calls these for such a material."""

    def start_grasp(self, start: np.ndarray, end: np.ndarray, lift: float, speed: float | None = None) -> None:
        """The gripper closes on the object at `start` ([2] m), lifts what it holds by `lift` (m), drags it
        straight to `end` ([2] m) at `speed` (m/s; the registry's first when None) and opens there."""

    def grasping(self, t: float) -> bool:
        """Whether the gripper holds the object `t` s after the grasp started (the file's `grasp` flag)."""


REQUIRED = ("reset", "positions", "start_push", "advance", "end_push", "tool_particles")
OPTIONAL = {"place": Replayable, "outline": Outlined, "check": Checked, "advance_lanes": Laned,
            "start_grasp": Gripping}
