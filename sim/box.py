"""The rigid box: a top-down pymunk box on the table, pushed by a stick; its property is its centre of
pressure (CoP), where the table's support acts.

Support friction acts at a grid of `SUPPORT` x `SUPPORT` points of the base with pressure weights w_k,
proportional to exp(beta . p_k) over the points p_k (normalized box coordinates), beta solved so that
sum_k w_k p_k is the CoP (any CoP inside the grid). Each point is a light foot pinned to the box and
held by the table through a velocity-only pivot at the foot's centre, capped at mu * m * g * w_k:
there the clamped impulse opposes the foot's velocity, as Coulomb friction does. (Held at offset
anchors on the box itself, the clamp is skewed by the box's rotation, a spurious torque: a box pushed
through its CoP turned 20 degrees. One pivot and one gear joint, pymunk's tank example, put all
friction at the centre: a box pushed 2 cm off its CoP then turned 0.04-0.1 degrees where it should
turn 14-29; ../shared/notes/simulation.md.) At rest on a flat table the support balances the weight,
so the CoP lies under the centre of mass (a box loaded off-centre): the mass sits there. Pushed
quasi-statically through its CoP a box slides straight; off it, it turns.

Particles (the registry's simulated = recorded): a `ALONG` x `ACROSS` grid over the top face in box
coordinates, the four top corners first, counter-clockwise, corner 0 -> 1 along the long side (the
spec's box rules), then the rest of the grid row by row. Internally in millimetres, as
`sim/pymunk_rope.py`; the scene's positions are in metres.
"""

from __future__ import annotations

import math

import numpy as np

from adaptigraph.episodes.boxes import box_axes
from registry import Material
from sim.pymunk_stick import FOOT, MM, KinematicStick, support_foot

GRAVITY = 9.81 * MM  # mm/s^2
DT = 1.0 / 600.0  # s
ITERATIONS = 10  # a push through the CoP turns the box 0.10 deg (0.05 at 20), an incline within 1.5%; 27% faster than 20
SUPPORT = 7  # support points per side: the CoP may lie inside +-(1/2 - 1/(2 SUPPORT)) = +-0.43
ALONG, ACROSS = 11, 7  # particles along the long and the short side: at most 3 cm apart on a 30 x 20 cm box
SLOP = 0.05  # mm
WORKSPACE_FILL = 0.3  # a new box's centre lies in the central 30% of the workspace (as a rope's does)
RECTANGLE = 0.005  # m: how far recorded corners may be from a rectangle (sensor noise and calibration)
CORNERS = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])  # normalized, counter-clockwise


def rectangle_pose(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rectangle through [T, 4, 2] corners (counter-clockwise): centre [T, 2] (their mean), unit
    direction [T, 2] of its first side (the mean of sides 0->1 and 3->2), and its sides [T] along and
    across (their mean lengths)."""
    centre, along, across = box_axes(corners)
    length = np.linalg.norm(along, axis=1)
    u = along / np.maximum(length, 1e-12)[:, None]
    width = -across[:, 0] * u[:, 1] + across[:, 1] * u[:, 0]
    return centre, u, length, width


def fitted_rectangle(corners: np.ndarray) -> np.ndarray:
    """[T, 4, 2] the corners of `rectangle_pose(corners)`."""
    centre, u, length, width = rectangle_pose(corners)
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)
    return centre[:, None] + (CORNERS[None, :, :1] * length[:, None, None] * u[:, None]
                              + CORNERS[None, :, 1:] * width[:, None, None] * n[:, None])


def grid_points() -> np.ndarray:
    """[ALONG * ACROSS, 2] normalized box coordinates of the particles: the corners first, then the rest."""
    xs, ys = np.linspace(-0.5, 0.5, ALONG), np.linspace(-0.5, 0.5, ACROSS)
    grid = np.array([(x, y) for y in ys for x in xs])
    corner = np.array([np.argmin(np.linalg.norm(grid - c, axis=1)) for c in CORNERS])
    return np.concatenate([grid[corner], np.delete(grid, corner, axis=0)])


def support_points() -> np.ndarray:
    """[SUPPORT, 1-D] cell centres of the support grid along one side, normalized."""
    return (np.arange(SUPPORT) + 0.5) / SUPPORT - 0.5


def pressure_weights(cop: tuple[float, float]) -> np.ndarray:
    """[SUPPORT * SUPPORT] weights summing to 1 whose first moment over the support grid is `cop`
    (normalized box coordinates; row-major over y then x, as `support_grid`)."""
    p = support_points()
    limit = p[-1]
    per_axis = []
    for target in cop:
        if not abs(target) < limit:
            raise ValueError(f"centre of pressure {target:g}: outside the support grid's +-{limit:.3f}")
        lo, hi = -200.0, 200.0  # the mean of p under exp(beta p) rises monotonically with beta
        for _ in range(200):
            beta = 0.5 * (lo + hi)
            w = np.exp(beta * p - np.max(beta * p))
            if (w @ p) / w.sum() < target:
                lo = beta
            else:
                hi = beta
        per_axis.append(w / w.sum())
    wx, wy = per_axis
    return np.outer(wy, wx).ravel()


def support_grid() -> np.ndarray:
    """[SUPPORT * SUPPORT, 2] the support points, normalized, row-major over y then x."""
    p = support_points()
    return np.array([(x, y) for y in p for x in p])


class BoxScene(KinematicStick):
    """A box on the table and the stick that pushes it (a `sim.scene.Scene`, with `place`)."""

    parameters = frozenset({"cop_x", "cop_y", "table_friction", "stick_friction", "mass", "damping",
                            "table_tilt"})

    def __init__(self, material: Material):
        self.material = material
        self.space = None
        self.size = (0.0, 0.0, 0.0)  # long side, short side, height, m
        self.dt = DT

    # ---- set-up -------------------------------------------------------------------------
    def reset(self, geometry: dict[str, float], params: dict[str, float], rng: np.random.Generator) -> None:
        """A box of the sampled sides (the longer of `length` and `width` is its long side) and `height`,
        at a random yaw and centre in the central `WORKSPACE_FILL` of the workspace, at rest."""
        long, short = max(geometry["length"], geometry["width"]), min(geometry["length"], geometry["width"])
        x0, x1, y0, y1 = self.material.interaction.workspace
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2]) + rng.uniform(-0.5, 0.5, 2) * WORKSPACE_FILL * np.array(
            [x1 - x0, y1 - y0])
        self.build(centre, rng.uniform(-math.pi, math.pi), (long, short, geometry["height"]), params)

    def place(self, points: np.ndarray, params: dict[str, float]) -> None:
        """The box at rest through an observed frame: its first four points are the top corners (the
        spec's order), which give its pose and sides; the height is theirs."""
        corners = np.asarray(points, np.float64)[:4]
        centre, u, length, width = (v[0] for v in rectangle_pose(corners[None, :, :2]))
        self.build(centre, math.atan2(u[1], u[0]), (float(length), float(abs(width)), float(corners[:, 2].mean())),
                   params)

    def build(self, centre: np.ndarray, yaw: float, size: tuple[float, float, float], params: dict[str, float]) -> None:
        """A new space with the box at `centre` (m), turned by `yaw` (rad), of `size` (m), at rest."""
        import pymunk

        long, short, height = size
        space = pymunk.Space()
        space.iterations = ITERATIONS
        space.collision_slop = SLOP
        tilt = params["table_tilt"]
        space.gravity = (GRAVITY * math.sin(tilt), 0.0)
        space.damping = math.exp(-params["damping"])  # the share of velocity kept after one second
        mass = params["mass"]
        length, width = long * MM, short * MM
        body = pymunk.Body(mass * (1 - FOOT), pymunk.moment_for_box(mass * (1 - FOOT), (length, width)))  # + the feet
        body.center_of_gravity = (params["cop_x"] * length, params["cop_y"] * width)
        body.angle = float(yaw)
        body.position = tuple(np.asarray(centre, np.float64) * MM)
        body.position -= body.local_to_world((0.0, 0.0)) - body.position  # the top face's centre at `centre`
        shape = pymunk.Poly.create_box(body, (length, width))
        shape.friction = params["stick_friction"]  # times the stick's 1: the pair's coefficient
        space.add(body, shape)
        normal = mass * GRAVITY * math.cos(tilt)
        weights = pressure_weights((params["cop_x"], params["cop_y"]))
        foot_mass = FOOT * mass / len(weights)
        for w, (px, py) in zip(weights, support_grid()):  # a light foot pinned to the box at each (see above)
            support_foot(space, body, (px * length, py * width), foot_mass, params["table_friction"] * normal * w)
        tool = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        tool.position = (-1e6, -1e6)  # away until a push
        stick = pymunk.Circle(tool, self.material.tool.radius * MM)
        stick.friction = 1.0
        space.add(tool, stick)
        self.space, self.body, self.tool, self.size = space, body, tool, (long, short, height)
        self.tool_height = height  # the stick's particle at the top face
        self.push = None

    @staticmethod
    def check(frames: np.ndarray) -> str | None:
        """A box's frames start with its four top corners, counter-clockwise: each within `RECTANGLE` of
        the rectangle fitted through them (centre, long-side direction and sides from the corners'
        means), in every frame."""
        frames = np.asarray(frames, np.float64)
        if frames.shape[1] < 4:
            return f"{frames.shape[1]} particles: a box's frames start with its 4 top corners"
        c = frames[:, :4, :2]
        sides = np.roll(c, -1, axis=1) - c  # 0->1, 1->2, 2->3, 3->0
        fitted = fitted_rectangle(c)
        errors = np.linalg.norm(c - fitted, axis=2)  # [T, 4]
        frame, corner = np.unravel_index(np.argmax(errors), errors.shape)
        if errors[frame, corner] > RECTANGLE:
            return (f"frame {frame}: the first 4 particles are not a box's corners (corner {corner} lies "
                    f"{errors[frame, corner] * 1e3:.1f} mm from the rectangle fitted through them, more than "
                    f"{RECTANGLE * 1e3:g} mm)")
        turn = sides[:, 0, 0] * sides[:, 1, 1] - sides[:, 0, 1] * sides[:, 1, 0]
        if (turn <= 0).any():
            return f"frame {int(np.argmax(turn <= 0))}: the corners run clockwise (the spec: counter-clockwise from above)"
        short = np.linalg.norm(sides[:, 0], axis=1) + RECTANGLE < np.linalg.norm(sides[:, 1], axis=1)
        if short.any():
            return f"frame {int(np.argmax(short))}: corner 0 -> 1 runs along a short side (the spec: a long side)"
        return None

    # ---- the episode's view -------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """[ALONG * ACROSS, 3] m: the top face's grid, the four corners first."""
        long, short, height = self.size
        local = grid_points() * np.array([long, short]) * MM
        xy = np.array([tuple(self.body.local_to_world(tuple(p))) for p in local]) / MM
        return np.concatenate([xy, np.full((len(xy), 1), height)], axis=1)
