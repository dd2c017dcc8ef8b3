"""The cloth scene: a square cloth laid on the table flat, folded or crumpled and settled, then grasped at a
point by a gripper, lifted, dragged and released (`sim/cloth.py`)."""

from __future__ import annotations

import math

import numpy as np

from registry import Material
from sim import GRASP_REACH
from sim.cloth import CONTACT, THICKNESS, ClothSimulator

SETTLE_DAMPING = 20.0  # 1/s, only while laying the cloth down, so set-up ends at rest
SETTLE_TIME = 0.6  # s of set-up before the first interaction (not recorded) ...
SETTLE_MORE = (0.2, 4.0)  # ... then with its own parameters this long at a time, at most this long in all,
AT_REST = 0.001  # m/s, until every particle is slower than this (a stiff crumpled cloth springs open for seconds,
# and held by the set-up's damping alone it creeps on: its speed was low, its forces not balanced)
WORKSPACE_FILL = 0.3  # a new cloth's centre lies in the central 30% of the workspace (as a rope's does)
LAYOUTS = ("flat", "folded", "crumpled")  # drawn with equal chance
LAYER = 1.2 * CONTACT  # rest spacings between a fold's two layers: clear of their self-collision distance
GRASP_RADIUS = 1.2  # rest spacings: the gripper holds the particles this close to its point, in the table plane
FINGER_GAP = 0.01  # m between the two fingertips, across the drag


def _arc_profile(length: float, spacing: float, count: int, kind: str, amount: float,
                 rng: np.random.Generator) -> np.ndarray:
    """[count, 2] (u, z) of `count` points `spacing` apart along one grid direction: the cloth's profile.

    flat: a straight line. folded: the last `amount` share folded back over the rest around a half
    circle whose layers lie `LAYER` spacings apart. crumpled: a sine wave whose length along the table is
    1 - `amount` of the cloth's.
    """
    s = np.arange(count) * spacing
    if kind == "flat":
        return np.stack([s, np.zeros(count)], 1)
    if kind == "folded":
        radius = 0.5 * LAYER * spacing
        crease = length * (1.0 - amount)
        arc = math.pi * radius
        u = np.where(s <= crease, s, 0.0)
        z = np.zeros(count)
        bend = (s > crease) & (s <= crease + arc)
        angle = (s[bend] - crease) / radius
        u[bend] = crease + radius * np.sin(angle)
        z[bend] = radius * (1.0 - np.cos(angle))
        back = s > crease + arc
        u[back] = crease - (s[back] - crease - arc)
        z[back] = 2.0 * radius
        return np.stack([u, z], 1)
    # crumpled: z = a sin(k u + phase) with the arc length of the wave over the span it covers
    span = length * (1.0 - amount)
    waves = rng.uniform(1.0, 2.5)
    k = 2.0 * math.pi * waves / span
    phase = rng.uniform(0.0, 2.0 * math.pi)
    u_fine = np.linspace(0.0, span, 4001)
    lo, hi = 0.0, length  # amplitude with arc length `length` over `span`, by bisection
    for _ in range(60):
        a = 0.5 * (lo + hi)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(u_fine), np.diff(a * np.sin(k * u_fine + phase))))])
        lo, hi = (a, hi) if arc[-1] < length else (lo, a)
    u = np.interp(s, arc, u_fine)
    z = a * np.sin(k * u + phase)
    return np.stack([u, z - z.min()], 1)


def laid_cloth(material: Material, geometry: dict[str, float], rows: int, rng: np.random.Generator
               ) -> tuple[np.ndarray, float]:
    """[rows * rows, 3] particle positions (row-major) of a new cloth at a random pose, and its spacing h.

    The layout is drawn from `LAYOUTS`: flat, folded (`geometry['fold']`: the share of one side folded
    over, along a grid line) or crumpled (`geometry['crumple']`: the share one side is compressed by, in
    waves); the cloth's side is `geometry['size']`, its centre in the central `WORKSPACE_FILL` of the
    workspace, its turn uniform.
    """
    size = geometry["size"]
    h = size / (rows - 1)
    kind = LAYOUTS[int(rng.integers(len(LAYOUTS)))]
    amount = {"flat": 0.0, "folded": geometry["fold"], "crumpled": geometry["crumple"]}[kind]
    profile = _arc_profile(size, h, rows, kind, amount, rng)
    r, c = np.divmod(np.arange(rows * rows), rows)
    local = np.stack([profile[c, 0], r * h, profile[c, 1]], 1)
    local[:, :2] -= 0.5 * (local[:, :2].min(0) + local[:, :2].max(0))
    yaw = rng.uniform(0.0, 2.0 * math.pi)
    turn = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    x0, x1, y0, y1 = material.interaction.workspace
    centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    centre += rng.uniform(-0.5, 0.5, 2) * WORKSPACE_FILL * np.array([x1 - x0, y1 - y0])
    xy = local[:, :2] @ turn.T + centre
    return np.concatenate([xy, local[:, 2:] + 0.5 * THICKNESS], 1), h


class ClothScene:
    """Builds each episode's cloth from sampled geometry and drives the gripper (a `sim.scene.Scene` and a
    `sim.scene.Gripping` scene: its interactions are grasps, `start_grasp`)."""

    parameters = ClothSimulator.parameters

    def __init__(self, material: Material):
        self.material = material
        self.rows = math.isqrt(material.particles.simulated)
        if self.rows ** 2 != material.particles.simulated:
            raise ValueError(f"material {material.name!r}: the cloth is a square grid, so particles.simulated "
                             f"must be a square, not {material.particles.simulated}")
        self.sim = ClothSimulator(max_particles=material.particles.simulated)
        self.release_time = 0.0  # s after the grasp when the gripper opens
        self.across = np.array([0.0, 1.0])  # the fingertips' axis in the table plane

    def reset(self, geometry: dict[str, float], params: dict[str, float], rng: np.random.Generator) -> None:
        """Lay a new cloth down at a random pose and let it settle at rest."""
        positions, h = laid_cloth(self.material, geometry, self.rows, rng)
        self.sim.reset(positions, self.rows, self.rows, h, {**params, "damping": SETTLE_DAMPING})
        self.sim.advance(SETTLE_TIME)
        self.sim.set_parameters(params)
        settled = 0.0
        while settled < SETTLE_MORE[1]:
            self.sim.advance(SETTLE_MORE[0])
            settled += SETTLE_MORE[0]
            if np.abs(self.sim.velocities()).max() < AT_REST:
                break
        self.sim.stop()

    def positions(self) -> np.ndarray:
        """[N, 3] simulated particle positions, m."""
        return self.sim.positions()

    def start_grasp(self, start: np.ndarray, end: np.ndarray, lift: float, speed: float | None = None) -> None:
        """The gripper closes at `start` ([2] m) on the particles near it, lifts them `lift` m, drags them
        to `end` ([2] m) at `speed` (m/s; the registry's first when None) and opens.

        Raises:
            ValueError: no particle lies within `GRASP_REACH` of `start` in the table plane.
        """
        start, end = np.asarray(start, float), np.asarray(end, float)
        gap = float(np.min(np.linalg.norm(self.positions()[:, :2] - start, axis=1)))
        if gap > GRASP_REACH:
            raise ValueError(f"grasp at ({start[0]:.3f}, {start[1]:.3f}) m is {gap * 100:.1f} cm from the "
                             f"cloth: a gripper holds what lies within {GRASP_REACH * 100:.0f} cm")
        speed = speed or self.material.interaction.push_speed(0)
        self.sim.grasp(start, GRASP_RADIUS * self.sim.h[None], lift, end, speed)
        self.release_time = self.sim.grip_end[None]
        drag = end - start
        norm = float(np.linalg.norm(drag))
        self.across = np.array([-drag[1], drag[0]]) / norm if norm > 0 else np.array([0.0, 1.0])

    def start_push(self, start: np.ndarray, end: np.ndarray, speed: float | None = None,
                   radius: float | None = None) -> None:
        """A cloth is grasped, not pushed: an action for it is x0, y0, x1, y1 and a lift (`start_grasp`)."""
        raise ValueError("the cloth is moved by a gripper: its action is x0, y0, x1, y1, lift (a grasp, "
                         "then a drag), not a push of 4 numbers")

    def advance(self, duration: float) -> None:
        self.sim.advance(duration)

    def end_push(self) -> None:
        """The gripper lets go (it opens by itself when its drag ends)."""
        if self.sim.grip_on[None]:
            self.sim.release()

    def grasping(self, t: float) -> bool:
        """Whether the gripper holds the cloth `t` s after the grasp started."""
        return t < self.release_time - 1e-9

    def tool_particles(self, t: float) -> np.ndarray:
        """[2, 3] the two fingertips `t` s after the grasp, `FINGER_GAP` apart across the drag, m."""
        tip = self.sim.fingertip(t)
        half = 0.5 * FINGER_GAP * np.array([self.across[0], self.across[1], 0.0])
        return np.stack([tip - half, tip + half])
