"""A second rope engine: a top-down pymunk chain of rigid segments, for measurements no taichi rope made.

Each segment is a rigid capsule; neighbours share a pivot and a rotary spring of stiffness EI / l
(a discrete rod's bending), and every segment rests on the table at two points, a quarter of its length
either side of its centre, each a light foot held by the table with Coulomb's mu * m * g / 2
(`sim.pymunk_stick.support_foot`, as the box's support points): friction at each point opposes that
point's own velocity, so a segment sliding feels mu m g whatever its heading, one spinning about its
centre mu m g l / 4 (a uniform rod's), and one doing both the coupled friction of a rod (sliding along
itself, its spin is hardly braked). Caps on a segment's force and torque apart would brake both at
once, more than any Coulomb contact does. The table
tilt is gravity's in-plane component; damping is pymunk's global velocity damping. The structure
differs from `sim/rope.py` in ways no parameter there can express (rigid segments, another spacing,
rotary springs against an explicit rod force, a solver with its own contact model), so a model trained
on the taichi rope meets model mismatch here, as on a rig.

Two variants change the structure further (registered as their own simulators): a stick with Coulomb
friction against the rope (`pymunk_rope_sticky`), and a bending law that stiffens with curvature
(`pymunk_rope_stiffening`).

Internally in millimetres (pymunk's slop and thresholds suit lengths of order 1-100); the scene's
positions are in metres.
"""

from __future__ import annotations

import math

import numpy as np

from registry import Material
from sim.pymunk_stick import FOOT, MM, KinematicStick, support_foot
from sim.rope_layout import laid_rope

GRAVITY = 9.81 * MM  # mm/s^2
MAX_DT = 1.0 / 600.0  # s
STABILITY = 0.25  # of the explicit step's limit 2/omega: pymunk integrates a rotary spring's torque explicitly
ITERATIONS = 20
SETTLE_DAMPING = 20.0  # 1/s while laying the rope down, so set-up ends at rest
SETTLE_TIME = 0.5  # s of set-up before the first push (not recorded)


STIFFENED = 4.0  # the stiffening law's slope at and beyond its knee, in units of the linear law's


def stiffening(k: float, knee: float):
    """A rotary spring's torque for a bending law that stiffens with the bend: k θ (1 + (θ/θ0)²) up to the
    knee θ0 (rad between neighbours: the knee curvature times the segment length), where it is 2 k θ0 with
    slope 4 k, and on at that slope (so the explicit step stays stable)."""

    def torque(spring, relative_angle: float) -> float:
        bend = relative_angle - spring.rest_angle  # Chipmunk's sign: its default is k (relative - rest)
        a = abs(bend)
        moment = k * a * (1.0 + (a / knee) ** 2) if a <= knee else k * (2.0 * knee + STIFFENED * (a - knee))
        return math.copysign(moment, bend)

    return torque


class PymunkRopeScene(KinematicStick):
    """Builds each episode's rope from sampled geometry and drives the stick (a `sim.scene.Scene` without
    `place`: it records, it does not replay)."""

    parameters = frozenset({"stiffness", "table_friction", "mass", "damping", "table_tilt"})
    stick_friction = 0.0  # Coulomb coefficient between stick and rope: smooth, as in sim/rope.py
    stiffening_curvature: float | None = None  # 1/m; None: a linear bending law (moment EI * curvature)

    def __init__(self, material: Material, segments: int | None = None):
        # the registry's simulated particles are the chain's joints and ends, as in the taichi rope
        self.material, self.segments = material, segments or material.particles.simulated - 1
        self.space = None
        self.radius = 0.0

    # ---- set-up -------------------------------------------------------------------------
    def reset(self, geometry: dict[str, float], params: dict[str, float], rng: np.random.Generator) -> None:
        """Lay a new rope down at a random pose and let it settle at rest."""
        points = laid_rope(self.material, geometry, self.segments + 1, rng)
        self.radius = geometry["radius"]
        self.lay(points, params)
        self._set_damping(SETTLE_DAMPING)  # laying down only
        self.advance(SETTLE_TIME)
        self._set_damping(params["damping"])
        for body in self.bodies:
            body.velocity, body.angular_velocity = (0.0, 0.0), 0.0

    def lay(self, points: np.ndarray, params: dict[str, float]) -> None:
        """A new rope at rest through `points` ([S + 1, 2] m, equally spaced along it) with `params`."""
        import pymunk

        space = pymunk.Space()
        space.iterations = ITERATIONS
        space.collision_slop = 0.05  # mm
        tilt = params["table_tilt"]
        space.gravity = (GRAVITY * math.sin(tilt), 0.0)
        xy = np.asarray(points, np.float64) * MM
        seg = np.diff(xy, axis=0)
        length = float(np.linalg.norm(seg, axis=1).mean())
        share = params["mass"] / self.segments  # a segment's, its two feet included
        mass = share * (1 - FOOT)
        r = self.radius * MM
        normal = share * GRAVITY * math.cos(tilt)
        mu = params["table_friction"]
        bodies, rope = [], pymunk.ShapeFilter(group=1)  # segments of one rope do not collide
        for a, d in zip(xy[:-1], seg):
            body = pymunk.Body(mass, pymunk.moment_for_segment(mass, (-length / 2, 0), (length / 2, 0), r))
            body.position = tuple(a + d / 2)
            body.angle = math.atan2(d[1], d[0])
            shape = pymunk.Segment(body, (-length / 2, 0), (length / 2, 0), r)
            shape.friction, shape.filter = self.stick_friction, rope  # times the stick's 1: the pair's
            space.add(body, shape)
            for at in (-length / 4, length / 4):  # the two contact points
                support_foot(space, body, (at, 0.0), FOOT * share / 2, mu * normal / 2)
            bodies.append(body)
        stiffness = params["stiffness"] * MM ** 3 / length  # N m^2 -> kg mm^3 / s^2, over the segment
        law = None if self.stiffening_curvature is None else stiffening(stiffness, self.stiffening_curvature * length / MM)
        for a, b in zip(bodies[:-1], bodies[1:]):
            spring = pymunk.DampedRotarySpring(a, b, 0.0, stiffness, 0.0)
            if law is not None:
                spring.torque_func = law
            space.add(pymunk.PivotJoint(a, b, (length / 2, 0), (-length / 2, 0)), spring)
        tool = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        tool.position = (-1e6, -1e6)  # away until a push
        stick = pymunk.Circle(tool, self.material.tool.radius * MM)
        stick.friction = 1.0  # the pair's coefficient is the rope's `stick_friction`
        space.add(tool, stick)
        # the chain's stiffest bending mode: neighbours turning opposite ways, 4 k' / I, k' the law's
        # steepest slope (k for the linear law, STIFFENED k for the stiffening one)
        omega = math.sqrt(4.0 * stiffness * (1.0 if law is None else STIFFENED) / bodies[0].moment)
        self.dt = min(MAX_DT, STABILITY * 2.0 / omega)
        self.space, self.bodies, self.tool, self.length = space, bodies, tool, length
        self.tool_height = self.radius  # the stick's particle at the rope's centreline
        self.push = None
        self._set_damping(params["damping"])

    def _set_damping(self, gamma: float) -> None:
        self.space.damping = math.exp(-gamma)  # the share of velocity kept after one second

    # ---- the episode's view -------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """[S + 1, 3] m: the chain's joints and both ends, at the height of its centreline."""
        half = self.length / 2
        ends = [b.local_to_world((-half, 0)) for b in self.bodies] + [self.bodies[-1].local_to_world((half, 0))]
        xy = np.array([(p.x, p.y) for p in ends]) / MM
        return np.concatenate([xy, np.full((len(xy), 1), self.radius)], axis=1)


class StickyStickRopeScene(PymunkRopeScene):
    """The pymunk rope pushed by a stick with Coulomb friction 0.5 against it: the stick drags the rope along
    its surface, where the smooth stick of `sim/rope.py` only presses on it."""

    stick_friction = 0.5


class StiffeningRopeScene(PymunkRopeScene):
    """The pymunk rope with a bending moment EI κ (1 + (κ/κ0)²) that stiffens with curvature κ (κ0 = 15 /m, a
    bend of radius 6.7 cm; as a cable's jacket does), where `sim/rope.py` bends linearly."""

    stiffening_curvature = 15.0
