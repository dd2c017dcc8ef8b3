"""The stick of the pymunk scenes: a kinematic circle driven exactly along a straight push."""

from __future__ import annotations

import math

import numpy as np

MM = 1000.0  # mm per m: the pymunk scenes work in millimetres
FOOT = 0.01  # the support feet of a body together weigh this share of its mass
FOOT_RADIUS = 1.0  # mm, of a support foot's moment (a disc): negligible


def support_foot(space, body, anchor: tuple[float, float], mass: float, cap: float) -> None:
    """Coulomb friction of the table at `anchor` (body coordinates, mm) of `body`, at most `cap` (kg mm/s^2):
    a light foot of `mass` pinned there and held by a velocity-only pivot at its own centre, where the
    clamped impulse opposes the foot's velocity. (A pivot held at an offset anchor of the body itself
    clamps an impulse skewed by the body's rotation: a box pushed through its centre of pressure turned
    20 degrees, and a rope segment sliding at 45 degrees to its axis veered to 53 in 0.1 s.)"""
    import pymunk

    foot = pymunk.Body(mass, mass * FOOT_RADIUS ** 2 / 2)
    foot.position = body.local_to_world(anchor)
    pin = pymunk.PivotJoint(body, foot, anchor, (0, 0))
    pin.collide_bodies = False
    hold = pymunk.PivotJoint(space.static_body, foot, tuple(foot.position), (0, 0))
    hold.max_bias, hold.max_force = 0.0, cap  # velocity-only: friction, not a position hold
    space.add(foot, pin, hold)


class KinematicStick:
    """`start_push`, `advance`, `end_push` and `tool_particles` of a `sim.scene.Scene` in pymunk. The scene
    sets `space`, `tool` (a kinematic body with one circle), `dt` (s, the longest step), `tool_height` (m)
    and `material`."""

    push = None
    time = 0.0

    def start_push(self, start: np.ndarray, end: np.ndarray, speed: float | None = None,
                   radius: float | None = None) -> None:
        """The stick goes down at `start` and moves to `end` at `speed` (the registry's first unless given),
        of `radius` (the registry's unless given)."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        travel = float(np.linalg.norm(end - start))
        self.push = (start, (end - start) / travel if travel > 0 else np.array([1.0, 0.0]), travel,
                     speed or self.material.interaction.push_speed(0))
        self.time = 0.0
        (stick,) = self.tool.shapes
        stick.unsafe_set_radius((radius or self.material.tool.radius) * MM)
        self.tool.position = tuple(start * MM)
        self.tool.velocity = (0.0, 0.0)
        self.space.reindex_shapes_for_body(self.tool)

    def tool_position(self, t: float) -> np.ndarray:
        """[2] m: the stick's axis `t` s after the push started (at the push's end once there)."""
        start, direction, travel, speed = self.push
        return start + direction * min(max(speed * t, 0.0), travel)

    def advance(self, duration: float) -> None:
        steps = max(1, int(math.ceil(duration / self.dt - 1e-9)))
        dt = duration / steps
        for _ in range(steps):
            if self.push is not None:  # the stick moves exactly along its path, ending at its end
                target = self.tool_position(self.time + dt) * MM
                self.tool.velocity = tuple((target - np.array(self.tool.position)) / dt)
            self.space.step(dt)
            self.time += dt

    def end_push(self) -> None:
        self.push = None
        self.tool.velocity = (0.0, 0.0)
        self.tool.position = (-1e6, -1e6)
        self.space.reindex_shapes_for_body(self.tool)

    def tool_particles(self, t: float) -> np.ndarray:
        """[1, 3] the stick's axis at `tool_height` (the object's top or centreline), m."""
        xy = self.tool_position(t)
        return np.array([[xy[0], xy[1], self.tool_height]])
