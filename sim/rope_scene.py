"""The rope scene: a randomly curved rope laid on the table and settled, pushed by the stick."""

from __future__ import annotations

import numpy as np

from adaptigraph.pointcloud import order_chain, resample_polyline, smooth_curve
from registry import Material
from sim.rope import RopeSimulator
from sim.rope_layout import laid_rope

SETTLE_DAMPING = 20.0  # 1/s, only while laying the rope down, so set-up ends at rest
SETTLE_TIME = 0.5  # s of set-up before the first push (not recorded)
OUTLINE_SPACING = 0.001  # m between the points of a rope's outline: far below the 7-9 mm between particles


def centreline(points: np.ndarray, count: int, ordered: bool = False) -> np.ndarray:
    """[count, 3] points equally spaced along the rope through `points` (`ordered`: already in order along
    it), on a smooth curve that keeps clean samples and smooths out a sensor's noise (`smooth_curve`).

    Replays start from it and are compared along it. 2 mm of noise on a start frame, or corners at
    the samples of a polyline, had made ropes at rest move by themselves by up to 28 mm in 0.5 s
    (bending the table's friction could not hold; measured), which damping then "explained".
    """
    points = np.asarray(points, np.float64)
    return smooth_curve(points if ordered else points[order_chain(points)], count)


class RopeScene:
    """Builds each episode's rope from sampled geometry and drives the stick (a `sim.scene.Scene`)."""

    parameters = RopeSimulator.parameters

    def __init__(self, material: Material):
        self.material = material
        self.sim = RopeSimulator(max_particles=material.particles.simulated)
        self.radius = 0.0

    def reset(self, geometry: dict[str, float], params: dict[str, float], rng: np.random.Generator) -> None:
        """Lay a new rope down at a random pose and let it settle at rest."""
        count = self.material.particles.simulated
        xy = laid_rope(self.material, geometry, count, rng)
        self.radius = geometry["radius"]
        positions = np.concatenate([xy, np.full((count, 1), self.radius)], axis=1)
        self.sim.reset(positions, self.radius, {**params, "damping": SETTLE_DAMPING})
        self.sim.advance(SETTLE_TIME)
        self.sim.set_parameters(params)
        self.sim.v.from_numpy(np.zeros((self.sim.capacity, 3)))

    def place(self, points: np.ndarray, params: dict[str, float]) -> None:
        """Rebuild the rope at rest from an observed point set (any count, any order), e.g. a measured frame.

        The points are ordered along the rope and resampled to the simulated particle count along a
        smooth curve through them (`centreline`); the rope radius is the points' median height (the centreline of a rope lying on the table).
        """
        points = np.asarray(points, np.float64)
        self.radius = float(np.clip(np.median(points[:, 2]), 1e-3, None))
        chain = centreline(points, self.material.particles.simulated)[:, :2]
        positions = np.concatenate([chain, np.full((len(chain), 1), self.radius)], axis=1)
        self.sim.reset(positions, self.radius, params)

    @staticmethod
    def outline(points: np.ndarray, ordered: bool = False) -> np.ndarray:
        """[K, 3] the centreline through `points` (`centreline`) resampled every `OUTLINE_SPACING`: the
        rope's shape, whichever points along it were sampled.

        Chamfer between two sets of particles also counts how differently they fall along the same rope:
        40 simulated against 30 recorded particles of one rope state are ~2.7 mm apart (median over
        replays with the true parameters), their outlines 1.1 mm (measured).

        Args:
            points: [N, 3] m, any order (`ordered`: already in order along the rope, e.g. simulated).
        """
        points = np.asarray(points, np.float64)
        curve = centreline(points, 4 * len(points), ordered)
        length = float(np.linalg.norm(np.diff(curve, axis=0), axis=1).sum())
        return resample_polyline(curve, max(2, int(np.ceil(length / OUTLINE_SPACING)) + 1))

    def positions(self) -> np.ndarray:
        """[N, 3] simulated particle centres, m."""
        return self.sim.positions()

    def start_push(self, start: np.ndarray, end: np.ndarray, speed: float | None = None,
                   radius: float | None = None) -> None:
        """The stick goes down at `start` and moves to `end` (the registry's first speed and its radius unless given)."""
        self.sim.set_tool(start, end, speed or self.material.interaction.push_speed(0), radius or self.material.tool.radius)

    def advance(self, duration: float) -> None:
        self.sim.advance(duration)

    def end_push(self) -> None:
        self.sim.lift_tool()

    def tool_particles(self, t: float) -> np.ndarray:
        """[1, 3] the stick's axis at the height of the rope's centreline, m."""
        xy = self.sim.tool_position(t)
        return np.array([[xy[0], xy[1], self.radius]])
