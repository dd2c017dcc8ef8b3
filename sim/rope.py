"""Rope on a table pushed by a vertical stick: PBD stretch, contacts and Coulomb friction,
plus an explicit discrete-rod bending force (plain XPBD bending sags 3-22x too much).

Physical parameters live in taichi fields, so a new episode's values never recompile a kernel.
"""


import math

import numpy as np
import taichi as ti

from sim.runtime import ensure_taichi

GRAVITY = 9.81  # m/s^2
LOWERING_SWEEPS = 200  # constraint sweeps that move the rope out of a stick lowered onto it
MAX_DT = 1.0 / 600.0  # s; PBD contacts and friction are accurate below this
ITERATIONS = 4  # Gauss-Seidel sweeps per substep; motion per substep is tiny, so 4 hold lengths to <0.1%


@ti.data_oriented
class RopeSimulator:
    """A chain of particles of radius r, segment rest length l0, on the table plane z = 0.

    Args:
        max_particles: capacity of the fields; episodes may use fewer.
    """

    parameters = frozenset({"stiffness", "table_friction", "mass", "damping", "table_tilt"})

    def __init__(self, max_particles: int = 256):
        ensure_taichi()
        self.capacity = max_particles
        self.x = ti.Vector.field(3, ti.f64, max_particles)  # positions, m
        self.v = ti.Vector.field(3, ti.f64, max_particles)  # velocities, m/s
        self.p = ti.Vector.field(3, ti.f64, max_particles)  # predicted positions within a substep
        self.f = ti.Vector.field(3, ti.f64, max_particles)  # bending force, N
        self.b = ti.Vector.field(3, ti.f64, max_particles)  # second difference x[i-1] - 2x[i] + x[i+1]
        self.w = ti.field(ti.f64, max_particles)  # inverse-mass flag: 1 free, 0 clamped
        self.depth = ti.field(ti.f64, max_particles)  # table correction this substep, m (friction's normal)
        self.n = ti.field(ti.i32, ())
        self.l0 = ti.field(ti.f64, ())  # segment rest length, m
        self.r = ti.field(ti.f64, ())  # rope radius, m
        self.skip = ti.field(ti.i32, ())  # self-contact pairs are at least this many segments apart along the rope
        self.m = ti.field(ti.f64, ())  # particle mass, kg
        self.EI = ti.field(ti.f64, ())  # bending stiffness, N m^2
        self.mu = ti.field(ti.f64, ())  # table friction coefficient
        self.gamma = ti.field(ti.f64, ())  # linear damping, 1/s
        self.g = ti.Vector.field(3, ti.f64, ())  # gravity in the table frame, m/s^2
        self.table = ti.field(ti.i32, ())  # 1 when the table plane is present
        self.tool_on = ti.field(ti.i32, ())  # 1 while the stick is down
        self.tool_r = ti.field(ti.f64, ())  # stick radius, m
        self.tool_a = ti.Vector.field(2, ti.f64, ())  # push start (x, y), m
        self.tool_d = ti.Vector.field(2, ti.f64, ())  # unit push direction
        self.tool_len = ti.field(ti.f64, ())  # push length, m
        self.tool_speed = ti.field(ti.f64, ())  # m/s
        self.time = 0.0  # s since the current push started

    # ---- set-up -------------------------------------------------------------------------
    def reset(self, positions: np.ndarray, radius: float, params: dict[str, float],
              clamped: "np.ndarray | None" = None, table: bool = True) -> None:
        """Place the rope at rest.

        Args:
            positions: [N, 3] particle centres in m, consecutive particles equally spaced.
            radius: rope radius in m.
            params: every name in `parameters`, registry units.
            clamped: optional [N] bool, particles held fixed (cantilever tests).
        """
        n = len(positions)
        if not 2 <= n <= self.capacity:
            raise ValueError(f"rope needs 2..{self.capacity} particles, got {n}")
        missing = self.parameters - set(params)
        if missing:
            raise ValueError(f"rope simulator needs parameters {sorted(missing)}")
        full = np.zeros((self.capacity, 3))
        full[:n] = positions
        self.x.from_numpy(full)
        self.v.from_numpy(np.zeros((self.capacity, 3)))
        w = np.zeros(self.capacity)
        w[:n] = 1.0
        if clamped is not None:
            w[:n][np.asarray(clamped, bool)] = 0.0
        self.w.from_numpy(w)
        self.n[None] = n
        self.l0[None] = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).mean())
        self.r[None] = radius
        # particles closer along the rope than the contact distance 2r touch at rest: as self-contacts they
        # would push a straight rope apart (at 64 particles a push launched a rope a metre); at the registry's
        # 40 particles (l0 > r) only neighbours are such pairs
        self.skip[None] = max(2, math.floor(2.0 * radius / self.l0[None]) + 1)
        self.table[None] = int(table)
        self.tool_on[None] = 0
        self.set_parameters(params)

    def set_parameters(self, params: dict[str, float]) -> None:
        n, l0 = self.n[None], self.l0[None]
        length = l0 * (n - 1)
        self.m[None] = params["mass"] / n
        self.EI[None] = params["stiffness"]
        self.mu[None] = params["table_friction"]
        self.gamma[None] = params["damping"]
        tilt = params["table_tilt"]
        self.g[None] = [GRAVITY * math.sin(tilt), 0.0, -GRAVITY * math.cos(tilt)]
        self.mass_per_length = params["mass"] / length

    def stable_dt(self) -> float:
        """Largest substep: explicit bending is stable for dt < 2/ω_max, ω_max² = 16 EI / (m l0³)."""
        omega = math.sqrt(16.0 * self.EI[None] / (self.m[None] * self.l0[None] ** 3))
        return min(MAX_DT, 1.0 / omega)

    def set_tool(self, start: np.ndarray, end: np.ndarray, speed: float, radius: float) -> None:
        """Put the stick down at `start` (x, y); it moves to `end` at `speed`, then rests there."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        length = float(np.linalg.norm(end - start))
        self.tool_a[None] = start.tolist()
        self.tool_d[None] = ((end - start) / length if length > 0 else np.array([1.0, 0.0])).tolist()
        self.tool_len[None] = length
        self.tool_speed[None] = speed
        self.tool_r[None] = radius
        self.tool_on[None] = 1
        self.time = 0.0
        x = self.positions()
        if np.min(np.linalg.norm(x[:, :2] - start, axis=1)) < radius + self.r[None]:
            self._lower_tool(LOWERING_SWEEPS)

    @ti.kernel
    def _lower_tool(self, sweeps: ti.i32):
        """The stick comes down where the rope lies: the rope is moved out of it at rest. The constraints are
        solved on the positions alone; as a substep's correction, the same move would become a velocity of
        (move / dt), metres per second for a centimetre, and send the rope flying."""
        n = self.n[None]
        c = self._tool_xy(0.0)
        for i in range(n):
            self.p[i] = self.x[i]
        ti.loop_config(serialize=True)
        for _ in range(sweeps):
            self._stretch(n)
            self._self_collision(n)
            self._table(n)
            self._pusher(n, c)
        for i in range(n):
            self.x[i] = self.p[i]

    def lift_tool(self) -> None:
        self.tool_on[None] = 0

    def positions(self) -> np.ndarray:
        """[N, 3] particle centres in m."""
        return self.x.to_numpy()[: self.n[None]].copy()

    def velocities(self) -> np.ndarray:
        return self.v.to_numpy()[: self.n[None]].copy()

    def tool_position(self, t: float) -> np.ndarray:
        """(x, y) of the stick axis at push time t."""
        a, d = np.array(self.tool_a[None]), np.array(self.tool_d[None])
        return a + d * min(max(self.tool_speed[None] * t, 0.0), self.tool_len[None])

    # ---- time stepping ------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Integrate `duration` seconds in equal substeps no longer than `stable_dt()`."""
        steps = max(1, math.ceil(duration / self.stable_dt() - 1e-9))
        self._run(steps, duration / steps, self.time)
        self.time += duration

    @ti.kernel
    def _run(self, steps: ti.i32, dt: ti.f64, t0: ti.f64):
        ti.loop_config(serialize=True)
        for s in range(steps):
            self._substep(t0 + (s + 1) * dt, dt)

    @ti.func
    def _tool_xy(self, t):
        travel = ti.min(ti.max(self.tool_speed[None] * t, 0.0), self.tool_len[None])
        return self.tool_a[None] + self.tool_d[None] * travel

    @ti.func
    def _substep(self, t, dt):
        n = self.n[None]
        self._bending_forces(n)
        for i in range(n):  # predict: gravity, bending, damping
            self.depth[i] = 0.0
            if self.w[i] > 0:
                self.v[i] += dt * (self.g[None] + self.f[i] / self.m[None])
                self.v[i] *= 1.0 / (1.0 + self.gamma[None] * dt)
            self.p[i] = self.x[i] + self.w[i] * self.v[i] * dt
        c = self._tool_xy(t)
        for it in range(ITERATIONS):
            self._stretch(n)
            if it == 0:
                self._self_collision(n)
            self._table(n)
            self._pusher(n, c)
        self._friction(n)
        self._pusher(n, c)
        for i in range(n):
            self.v[i] = (self.p[i] - self.x[i]) / dt
            self.x[i] = self.p[i]

    @ti.func
    def _bending_forces(self, n):
        # E = EI/(2 l0^3) Σ |b_i|^2, b_i = x[i-1] - 2 x[i] + x[i+1]  =>  F_j = -EI/l0^3 (b[j-1] - 2 b[j] + b[j+1])
        for i in range(n):
            self.b[i] = ti.Vector([0.0, 0.0, 0.0])
            if 0 < i < n - 1:
                self.b[i] = self.x[i - 1] - 2.0 * self.x[i] + self.x[i + 1]
        k = self.EI[None] / self.l0[None] ** 3
        for j in range(n):
            acc = -2.0 * self.b[j]
            if j > 0:
                acc += self.b[j - 1]
            if j < n - 1:
                acc += self.b[j + 1]
            self.f[j] = -k * acc

    @ti.func
    def _stretch(self, n):
        for s in range(n - 1):
            wa, wb = self.w[s], self.w[s + 1]
            if wa + wb > 0:
                d = self.p[s + 1] - self.p[s]
                length = d.norm()
                if length > 1e-12:
                    corr = (length - self.l0[None]) / (length * (wa + wb)) * d
                    self.p[s] += wa * corr
                    self.p[s + 1] -= wb * corr

    @ti.func
    def _self_collision(self, n):
        # the squared distance first: most pairs are far apart, and a square root for each of the n²/2
        # pairs was a fifth of a substep (6.8 -> 5.5 us at 40 particles, measured)
        contact = 2.0 * self.r[None]
        for i in range(n):
            for j in range(i + self.skip[None], n):
                d = self.p[j] - self.p[i]
                if d.dot(d) < contact * contact:
                    dist = d.norm()
                    wi, wj = self.w[i], self.w[j]
                    if dist < contact and dist > 1e-12 and wi + wj > 0:
                        corr = (contact - dist) / (dist * (wi + wj)) * d
                        self.p[i] -= wi * corr
                        self.p[j] += wj * corr

    @ti.func
    def _table(self, n):
        if self.table[None] == 1:
            for i in range(n):
                pen = self.r[None] - self.p[i][2]
                if pen > 0 and self.w[i] > 0:
                    self.p[i][2] = self.r[None]
                    self.depth[i] += pen

    @ti.func
    def _pusher(self, n, c):
        if self.tool_on[None] == 1:
            reach = self.tool_r[None] + self.r[None]
            for i in range(n):
                dxy = ti.Vector([self.p[i][0] - c[0], self.p[i][1] - c[1]])
                dist = dxy.norm()
                if dist < reach and self.w[i] > 0:
                    normal = self.tool_d[None]
                    if dist > 1e-12:
                        normal = dxy / dist
                    self.p[i][0] = c[0] + normal[0] * reach
                    self.p[i][1] = c[1] + normal[1] * reach

    @ti.func
    def _friction(self, n):
        # Coulomb friction as a position correction: the tangential slip this substep is cut by
        # mu times the normal correction (static when the slip is smaller).
        for i in range(n):
            if self.depth[i] > 0:
                slip = ti.Vector([self.p[i][0] - self.x[i][0], self.p[i][1] - self.x[i][1]])
                size = slip.norm()
                limit = self.mu[None] * self.depth[i]
                scale = 1.0
                if size > limit:
                    scale = limit / size
                self.p[i][0] -= slip[0] * scale
                self.p[i][1] -= slip[1] * scale
