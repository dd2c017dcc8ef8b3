"""The rope scene: a randomly curved rope laid on the table and settled, pushed by the stick."""

from __future__ import annotations

import functools

import numpy as np

from adaptigraph.pointcloud import order_chain, resample_polyline, smooth_curve, smooth_curves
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


@functools.lru_cache(maxsize=256)
def _placed_chain(data: bytes, shape: tuple[int, ...], count: int) -> np.ndarray:
    """[count, 2] the particles `place` lays along the rope through the points (their bytes and shape):
    a search replays each recorded start frame hundreds of times, and its centreline is the same each time."""
    chain = centreline(np.frombuffer(data, np.float64).reshape(shape), count)[:, :2]
    chain.flags.writeable = False
    return chain


class RopeScene:
    """Builds each episode's rope from sampled geometry and drives the stick (a `sim.scene.Scene`), for
    `lanes` ropes side by side (`sim.scene.Laned`: every member takes the lane, 0 by default)."""

    parameters = RopeSimulator.parameters
    LANES = 4  # ropes a replay runs side by side: 2.0x one rope's throughput (2 lanes 1.5x, 8 lanes 2.1x; bench_replay)

    def __init__(self, material: Material, lanes: int = 1):
        self.material, self.lanes = material, lanes
        self.sim = RopeSimulator(max_particles=material.particles.simulated, lanes=lanes)
        self.radii = [0.0] * lanes

    @property
    def radius(self) -> float:
        """Lane 0's rope radius, m."""
        return self.radii[0]

    @staticmethod
    def lane_key(params: dict[str, float]) -> float:
        """Substeps a second with `params`, up to a factor that is nearly the same for every rope: the
        explicit bending's ω ∝ sqrt(stiffness / mass). Replays with close keys share lanes."""
        return float(np.sqrt(params["stiffness"] / params["mass"]))

    def reset(self, geometry: dict[str, float], params: dict[str, float], rng: np.random.Generator,
              lane: int = 0) -> None:
        """Lay a new rope down at a random pose and let it settle at rest."""
        count = self.material.particles.simulated
        xy = laid_rope(self.material, geometry, count, rng)
        self.radii[lane] = geometry["radius"]
        positions = np.concatenate([xy, np.full((count, 1), self.radii[lane])], axis=1)
        self.sim.reset(positions, self.radii[lane], {**params, "damping": SETTLE_DAMPING}, lane=lane)
        self.sim.advance(SETTLE_TIME, lane=lane)
        self.sim.set_parameters(params, lane)
        self.sim.stop(lane)

    def place(self, points: np.ndarray, params: dict[str, float], lane: int = 0) -> None:
        """Rebuild the rope at rest from an observed point set (any count, any order), e.g. a measured frame.

        The points are ordered along the rope and resampled to the simulated particle count along a
        smooth curve through them (`centreline`); the rope radius is the points' median height (the centreline of a rope lying on the table).
        """
        points = np.asarray(points, np.float64)
        self.radii[lane] = float(np.clip(np.median(points[:, 2]), 1e-3, None))
        chain = _placed_chain(points.tobytes(), points.shape, self.material.particles.simulated)
        positions = np.concatenate([chain, np.full((len(chain), 1), self.radii[lane])], axis=1)
        self.sim.reset(positions, self.radii[lane], params, lane=lane)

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
        return RopeScene.outlines(np.asarray(points, np.float64)[None], ordered)[0]

    @staticmethod
    def outlines(points: np.ndarray, ordered: bool = False) -> list[np.ndarray]:
        """`outline` of each of B ropes of N points ([B, N, 3] m): the same arrays, the centrelines
        smoothed together (a replay group's lanes and check frames)."""
        points = np.asarray(points, np.float64)
        if not ordered:  # (`centreline`'s order, so that the ropes are smoothed together either way)
            points = np.stack([p[order_chain(p)] for p in points])
        curves = smooth_curves(points, 4 * points.shape[1])
        out = []
        for curve in curves:
            length = float(np.linalg.norm(np.diff(curve, axis=0), axis=1).sum())
            out.append(resample_polyline(curve, max(2, int(np.ceil(length / OUTLINE_SPACING)) + 1)))
        return out

    def positions(self, lane: int = 0) -> np.ndarray:
        """[N, 3] simulated particle centres, m."""
        return self.sim.positions(lane)

    def lane_positions(self) -> np.ndarray:
        """[lanes, N, 3] every lane's particle centres, m (one read for all)."""
        return self.sim.lane_positions()

    def start_push(self, start: np.ndarray, end: np.ndarray, speed: float | None = None,
                   radius: float | None = None, lane: int = 0) -> None:
        """The stick goes down at `start` and moves to `end` (the registry's first speed and its radius unless given)."""
        self.sim.set_tool(start, end, speed or self.material.interaction.push_speed(0),
                          radius or self.material.tool.radius, lane=lane)

    def advance(self, duration: float, lane: int = 0) -> None:
        self.sim.advance(duration, lane=lane)

    def advance_lanes(self, durations) -> None:
        """Each lane `durations[lane]` s further (0: left as it is), the lanes side by side."""
        self.sim.advance_lanes(durations)

    def end_push(self, lane: int = 0) -> None:
        self.sim.lift_tool(lane)

    def tool_particles(self, t: float, lane: int = 0) -> np.ndarray:
        """[1, 3] the stick's axis at the height of the rope's centreline, m."""
        xy = self.sim.tool_position(t, lane)
        return np.array([[xy[0], xy[1], self.radii[lane]]])
