"""Cloth on a table held by a gripper: a square grid of particles with XPBD stretch and shear, an explicit
discrete bending force along the grid lines, table contact with Coulomb friction and hashed self-collision.

One scalar drives the cloth's stiffness: its bending rigidity B (N m, per unit width); the stretch and
shear compliances follow it on a log scale (`compliances`), so a stiff cloth is also hard to stretch and
shear, and a soft one drapes, stretches a little and shears. Friction is not coupled to it: coupling
the two (as the original FleX scene did) confounds the property (../shared/notes/simulation.md).

Bending: each grid line (row and column) is a discrete rod of bending stiffness B h (the strip of width h
it stands for), energy B h / (2 h^3) sum |x[i-1] - 2 x[i] + x[i+1]|^2 over its interior particles, as
`sim/rope.py`'s rope (whose cantilever matches Euler-Bernoulli); the explicit force is stable for
dt < 2/omega, omega^2 = 32 B / (m h^2) with both directions' modes on one particle.

Mass similarity: the compliance law is declared at a reference cloth mass `MASS_REFERENCE`: a cloth of mass
m and rigidity B gets the compliances of rigidity B M_ref / m there, times M_ref / m, so that every force on the cloth but bending acts per unit mass (gravity, table friction, air
damping; the gripper is a moving constraint) and only B / mass enters its motion: doubling both changes
nothing (tested), as the rope's stiffness absorbs its mass.

Physical parameters live in taichi fields, so a new episode's values never recompile a kernel. f64 and
one thread (`sim.runtime`): the same seed gives the same bits.
"""

import math

import numpy as np
import taichi as ti

from sim.runtime import ensure_taichi

GRAVITY = 9.81  # m/s^2
MAX_DT = 1.0 / 600.0  # s; PBD contacts and friction are accurate below this
ITERATIONS = 4  # XPBD sweeps per substep
CONTACT = 0.8  # self-collision distance, in rest spacings (../shared/notes/simulation.md)
THICKNESS = 0.002  # m: the particles' centres lie half of it above the table
MASS_REFERENCE = 0.03  # kg, the cloth mass at which the compliances below are declared
# bending rigidity (N m) at the ends of the compliance law, with the stretch and shear compliance there (m/N)
SOFT = (1.0e-6, 1.0e-4, 1.0e-1)
STIFF = (3.0e-4, 1.0e-7, 1.0e-4)
RAYLEIGH = 1.0  # substeps: the bending modes' damping time (stiffness-proportional). Undamped, a stiff cloth's
# sharp bends (a fold sprung open into a tent) rang at ~100 Hz with a growing amplitude at any substep (halved or
# quartered, it grew slower); damped so, the fastest mode has a damping ratio of 1/2, a 5 Hz one 1/100 of that
SELF_FRICTION = 0.5  # Coulomb coefficient of cloth on cloth: frictionless, a layer resting on another rocked on
# the particles under it and its rocking grew (a stiff folded cloth never came to rest)
HASH_CELLS = 4096  # buckets of the self-collision hash (a power of two)


def compliances(stiffness: float) -> tuple[float, float]:
    """(stretch, shear) XPBD compliance in m/N at `MASS_REFERENCE` for bending rigidity `stiffness` (N m):
    log-linear in log B between `SOFT` and `STIFF`, extended beyond them on the same line."""
    s = (math.log(stiffness) - math.log(SOFT[0])) / (math.log(STIFF[0]) - math.log(SOFT[0]))
    stretch = math.exp(math.log(SOFT[1]) + s * (math.log(STIFF[1]) - math.log(SOFT[1])))
    shear = math.exp(math.log(SOFT[2]) + s * (math.log(STIFF[2]) - math.log(SOFT[2])))
    return stretch, shear


def grid_edges(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid's structural edges [E, 2], shear edges (both diagonals of every cell) [S, 2] and bending
    triples [B, 3] (consecutive particles along every row and column), indices row-major."""
    index = np.arange(rows * cols).reshape(rows, cols)
    structural = np.concatenate([np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()], 1),
                                 np.stack([index[:-1, :].ravel(), index[1:, :].ravel()], 1)])
    shear = np.concatenate([np.stack([index[:-1, :-1].ravel(), index[1:, 1:].ravel()], 1),
                            np.stack([index[:-1, 1:].ravel(), index[1:, :-1].ravel()], 1)])
    bending = np.concatenate([np.stack([index[:, :-2].ravel(), index[:, 1:-1].ravel(), index[:, 2:].ravel()], 1),
                              np.stack([index[:-2, :].ravel(), index[1:-1, :].ravel(), index[2:, :].ravel()], 1)])
    return structural, shear, bending


@ti.data_oriented
class ClothSimulator:
    """A `rows` x `cols` grid of particles of rest spacing h (row-major: particle r * cols + c), on the
    table plane z = 0 (the particles' centres at THICKNESS / 2).

    Args:
        max_particles: capacity of the fields; a cloth may use fewer.
    """

    parameters = frozenset({"stiffness", "table_friction", "mass", "damping"})

    def __init__(self, max_particles: int = 400):
        ensure_taichi()
        self.capacity = max_particles
        n = max_particles
        edges = 2 * n  # a grid of n particles has fewer than 2n structural and 2n shear edges
        self.x = ti.Vector.field(3, ti.f64, n)  # positions, m
        self.v = ti.Vector.field(3, ti.f64, n)  # velocities, m/s
        self.p = ti.Vector.field(3, ti.f64, n)  # predicted positions within a substep
        self.f = ti.Vector.field(3, ti.f64, n)  # bending force, N
        self.w = ti.field(ti.f64, n)  # 1 free, 0 held (clamped or grasped)
        self.held = ti.field(ti.i32, n)  # 1 while the gripper holds the particle
        self.offset = ti.Vector.field(3, ti.f64, n)  # a held particle's position relative to the fingertip
        self.depth = ti.field(ti.f64, n)  # table correction this substep, m (friction's normal)
        self.row = ti.field(ti.i32, n)
        self.col = ti.field(ti.i32, n)
        self.ea = ti.field(ti.i32, edges)  # structural edges
        self.eb = ti.field(ti.i32, edges)
        self.sa = ti.field(ti.i32, edges)  # shear edges
        self.sb = ti.field(ti.i32, edges)
        self.lam_e = ti.field(ti.f64, edges)  # XPBD multipliers, reset every substep
        self.lam_s = ti.field(ti.f64, edges)
        self.ba = ti.field(ti.i32, edges)  # bending triples (a, b, c), b the middle particle
        self.bb = ti.field(ti.i32, edges)
        self.bc = ti.field(ti.i32, edges)
        self.n = ti.field(ti.i32, ())
        self.n_edges = ti.field(ti.i32, ())
        self.n_shear = ti.field(ti.i32, ())
        self.n_bend = ti.field(ti.i32, ())
        self.h = ti.field(ti.f64, ())  # rest spacing, m
        self.m = ti.field(ti.f64, ())  # particle mass, kg
        self.B = ti.field(ti.f64, ())  # bending rigidity, N m
        self.alpha_e = ti.field(ti.f64, ())  # stretch compliance, m/N
        self.alpha_s = ti.field(ti.f64, ())  # shear compliance, m/N
        self.mu = ti.field(ti.f64, ())  # table friction coefficient
        self.gamma = ti.field(ti.f64, ())  # air damping, 1/s
        self.table = ti.field(ti.i32, ())  # 1 when the table plane is present
        self.dt = ti.field(ti.f64, ())
        self.grip = ti.Vector.field(3, ti.f64, ())  # the fingertip this substep, m
        self.grip_a = ti.Vector.field(3, ti.f64, ())  # where it closed, m
        self.grip_top = ti.field(ti.f64, ())  # s: the lift ends, then the drag
        self.grip_end = ti.field(ti.f64, ())  # s: the drag ends and the gripper opens
        self.grip_d = ti.Vector.field(2, ti.f64, ())  # drag direction (unit)
        self.grip_speed = ti.field(ti.f64, ())
        self.grip_on = ti.field(ti.i32, ())
        self.t0 = ti.field(ti.f64, ())  # time since the grasp when the advance started, s
        # self-collision: particles bucketed by a hash of their cell (edge CONTACT * h), rebuilt every substep
        self.cell_count = ti.field(ti.i32, HASH_CELLS)
        self.cell_start = ti.field(ti.i32, HASH_CELLS + 1)
        self.cell_fill = ti.field(ti.i32, HASH_CELLS)
        self.sorted = ti.field(ti.i32, n)
        self.bucket = ti.field(ti.i32, n)
        self.cell = ti.Vector.field(3, ti.i32, n)
        self.shape = (0, 0)
        self.time = 0.0  # s since the current grasp started

    # ---- set-up -------------------------------------------------------------------------
    def reset(self, positions: np.ndarray, rows: int, cols: int, spacing: float, params: dict[str, float],
              clamped: "np.ndarray | None" = None, table: bool = True) -> None:
        """Place a cloth at rest.

        Args:
            positions: [rows * cols, 3] particle positions in m, row-major over the grid.
            spacing: the grid's rest spacing h in m (the edges' rest lengths are h and h sqrt 2).
            params: every name in `parameters`, registry units.
            clamped: optional [N] bool, particles held fixed (cantilever tests).
            table: False: no table plane (a cloth hanging in the air).
        """
        count = rows * cols
        if not (rows >= 3 and cols >= 3 and count <= self.capacity):
            raise ValueError(f"cloth needs a grid of at least 3 x 3 and at most {self.capacity} particles, "
                             f"got {rows} x {cols}")
        positions = np.asarray(positions, np.float64)
        if positions.shape != (count, 3):
            raise ValueError(f"cloth positions have shape {positions.shape}, expected ({count}, 3)")
        missing = self.parameters - set(params)
        if missing:
            raise ValueError(f"cloth simulator needs parameters {sorted(missing)}")
        structural, shear, bending = grid_edges(rows, cols)
        full = np.zeros((self.capacity, 3))
        full[:count] = positions
        w = np.zeros(self.capacity)
        w[:count] = 1.0
        if clamped is not None:
            w[:count][np.asarray(clamped, bool)] = 0.0
        rc = np.zeros((self.capacity, 2), np.int32)
        rc[:count] = np.stack(np.divmod(np.arange(count), cols), 1)
        self._load(full, w, rc)
        self._load_edges(self._pad(structural), self._pad(shear), self._pad(bending))
        self.n[None], self.n_edges[None], self.n_shear[None], self.n_bend[None] = (
            count, len(structural), len(shear), len(bending))
        self.shape = (rows, cols)
        self.h[None] = spacing
        self.table[None] = int(table)
        self.grip_on[None] = 0
        self.set_parameters(params)

    def _pad(self, index: np.ndarray) -> np.ndarray:
        out = np.zeros((2 * self.capacity, 3), np.int32)
        out[: len(index), : index.shape[1]] = index
        return out

    @ti.kernel
    def _load(self, x: ti.types.ndarray(dtype=ti.f64, ndim=2), w: ti.types.ndarray(dtype=ti.f64, ndim=1),
              rc: ti.types.ndarray(dtype=ti.i32, ndim=2)):
        for i in range(self.capacity):
            self.x[i] = ti.Vector([x[i, 0], x[i, 1], x[i, 2]])
            self.v[i] = ti.Vector([0.0, 0.0, 0.0])
            self.w[i] = w[i]
            self.held[i] = 0
            self.row[i] = rc[i, 0]
            self.col[i] = rc[i, 1]

    @ti.kernel
    def _load_edges(self, e: ti.types.ndarray(dtype=ti.i32, ndim=2), s: ti.types.ndarray(dtype=ti.i32, ndim=2),
                    b: ti.types.ndarray(dtype=ti.i32, ndim=2)):
        for k in range(2 * self.capacity):
            self.ea[k], self.eb[k] = e[k, 0], e[k, 1]
            self.sa[k], self.sb[k] = s[k, 0], s[k, 1]
            self.ba[k], self.bb[k], self.bc[k] = b[k, 0], b[k, 1], b[k, 2]

    def set_parameters(self, params: dict[str, float]) -> None:
        mass = params["mass"]
        self.m[None] = mass / self.n[None]
        self.B[None] = params["stiffness"]
        stretch, shear = compliances(params["stiffness"] * MASS_REFERENCE / mass)
        self.alpha_e[None] = stretch * MASS_REFERENCE / mass
        self.alpha_s[None] = shear * MASS_REFERENCE / mass
        self.mu[None] = params["table_friction"]
        self.gamma[None] = params["damping"]

    @ti.kernel
    def stop(self):
        """The cloth at rest where it is (its velocities zero)."""
        for i in range(self.capacity):
            self.v[i] = ti.Vector([0.0, 0.0, 0.0])

    def stable_dt(self) -> float:
        """Largest substep: explicit bending is stable for dt < 2/omega, omega^2 = 32 B / (m h^2)."""
        omega = math.sqrt(32.0 * self.B[None] / (self.m[None] * self.h[None] ** 2))
        return min(MAX_DT, 1.0 / omega)

    # ---- the gripper ---------------------------------------------------------------------
    def grasp(self, point: np.ndarray, radius: float, lift: float, end: np.ndarray, speed: float) -> np.ndarray:
        """Close the gripper on the particles within `radius` (m, in the table plane) of `point` ([2] m),
        then lift them by `lift` (m) and drag them to `end` ([2] m) at `speed` (m/s); the gripper opens when
        the drag ends (`grip_time`). Returns the held particles' indices (at least the nearest one)."""
        x = self.positions()
        d = np.linalg.norm(x[:, :2] - np.asarray(point, float), axis=1)
        held = np.flatnonzero(d <= radius)
        if len(held) == 0:
            held = np.array([int(np.argmin(d))])
        top = float(x[held, 2].max())
        start = np.array([point[0], point[1], top])
        mask = np.zeros(self.capacity, np.int32)
        mask[held] = 1
        self._hold(mask, start)
        drag = np.asarray(end, float) - np.asarray(point, float)
        length = float(np.linalg.norm(drag))
        self.grip_a[None] = start.tolist()
        self.grip_d[None] = (drag / length if length > 0 else np.array([1.0, 0.0])).tolist()
        self.grip_speed[None] = speed
        self.grip_top[None] = lift / speed
        self.grip_end[None] = (lift + length) / speed
        self.grip_on[None] = 1
        self.time = 0.0
        return held

    @ti.kernel
    def _hold(self, mask: ti.types.ndarray(dtype=ti.i32, ndim=1), start: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        tip = ti.Vector([start[0], start[1], start[2]])
        for i in range(self.capacity):
            if mask[i] == 1:
                self.held[i] = 1
                self.w[i] = 0.0
                self.offset[i] = self.x[i] - tip

    @ti.kernel
    def release(self):
        """The gripper opens: every held particle is free again, with the velocity it had."""
        for i in range(self.capacity):
            if self.held[i] == 1:
                self.held[i] = 0
                self.w[i] = 1.0
        self.grip_on[None] = 0

    def fingertip(self, t: float) -> np.ndarray:
        """[3] m the fingertip `t` s after the grasp: up by the lift, then along the drag, then at rest."""
        a, d = np.array(self.grip_a[None]), np.array(self.grip_d[None])
        speed, top, end = self.grip_speed[None], self.grip_top[None], self.grip_end[None]
        up = min(max(t, 0.0), top) * speed
        along = (min(max(t, top), end) - top) * speed
        return a + np.array([d[0] * along, d[1] * along, up])

    @ti.func
    def _fingertip(self, t):
        speed, top, end = self.grip_speed[None], self.grip_top[None], self.grip_end[None]
        up = ti.min(ti.max(t, 0.0), top) * speed
        along = (ti.min(ti.max(t, top), end) - top) * speed
        d = self.grip_d[None]
        return self.grip_a[None] + ti.Vector([d[0] * along, d[1] * along, up])

    def positions(self) -> np.ndarray:
        """[N, 3] particle positions in m."""
        return self.x.to_numpy()[: self.n[None]].copy()

    def velocities(self) -> np.ndarray:
        return self.v.to_numpy()[: self.n[None]].copy()

    # ---- time stepping ------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Integrate for `duration` s in equal substeps no longer than `stable_dt()`; the gripper opens
        when its drag ends (the advance stops there, opens it and goes on)."""
        while duration > 0:
            span = duration
            opens = self.grip_on[None] == 1 and self.time + duration >= self.grip_end[None] - 1e-12
            if opens:
                span = max(self.grip_end[None] - self.time, 0.0)
            if span > 0:
                steps = max(1, math.ceil(span / self.stable_dt() - 1e-9))
                self.dt[None] = span / steps
                self.t0[None] = self.time
                self._run(steps)
                self.time += span
            duration -= span
            if opens:
                self.release()

    @ti.kernel
    def _run(self, steps: ti.i32):
        ti.loop_config(serialize=True)
        for s in range(steps):
            self._substep(s)

    @ti.func
    def _substep(self, s):
        n = self.n[None]
        dt = self.dt[None]
        if self.grip_on[None] == 1:
            self.grip[None] = self._fingertip(self.t0[None] + (s + 1) * dt)
        self._bending_forces()
        for i in range(n):
            self.depth[i] = 0.0
            if self.held[i] == 1:
                self.p[i] = self.grip[None] + self.offset[i]
            elif self.w[i] > 0:
                self.v[i] += dt * (ti.Vector([0.0, 0.0, -GRAVITY]) + self.f[i] / self.m[None])
                self.v[i] *= 1.0 / (1.0 + self.gamma[None] * dt)
                self.p[i] = self.x[i] + self.v[i] * dt
            else:
                self.p[i] = self.x[i]
        for k in range(self.n_edges[None]):
            self.lam_e[k] = 0.0
        for k in range(self.n_shear[None]):
            self.lam_s[k] = 0.0
        self._bucket()
        for it in range(ITERATIONS):
            self._distances(dt)
            if it == 0:
                self._self_collision()
            self._table()
        self._friction()
        for i in range(n):
            self.v[i] = (self.p[i] - self.x[i]) / dt
            self.x[i] = self.p[i]

    @ti.func
    def _bending_forces(self):
        # E = B h / (2 h^3) sum |b|^2, b = x_a - 2 x_b + x_c  =>  F_a = -k b, F_b = 2 k b, F_c = -k b, k = B / h^2;
        # plus stiffness-proportional (Rayleigh) damping, the same force of b's rate times RAYLEIGH dt
        k = self.B[None] / self.h[None] ** 2
        beta = RAYLEIGH * self.dt[None]
        for i in range(self.n[None]):
            self.f[i] = ti.Vector([0.0, 0.0, 0.0])
        for t in range(self.n_bend[None]):
            a, b, c = self.ba[t], self.bb[t], self.bc[t]
            d = self.x[a] - 2.0 * self.x[b] + self.x[c] + beta * (self.v[a] - 2.0 * self.v[b] + self.v[c])
            self.f[a] -= k * d
            self.f[b] += 2.0 * k * d
            self.f[c] -= k * d

    @ti.func
    def _distances(self, dt):
        inv_m = 1.0 / self.m[None]
        h = self.h[None]
        at_e = self.alpha_e[None] / (dt * dt)
        at_s = self.alpha_s[None] / (dt * dt)
        for k in range(self.n_edges[None]):
            self._project(self.ea[k], self.eb[k], h, at_e, inv_m, k, 0)
        diagonal = h * ti.sqrt(2.0)
        for k in range(self.n_shear[None]):
            self._project(self.sa[k], self.sb[k], diagonal, at_s, inv_m, k, 1)

    @ti.func
    def _project(self, i, j, rest, alpha, inv_m, k, shear: ti.template()):
        wi, wj = self.w[i] * inv_m, self.w[j] * inv_m
        if wi + wj > 0:
            d = self.p[i] - self.p[j]
            length = d.norm()
            if length > 1e-12:
                lam = self.lam_e[k]
                if ti.static(shear):
                    lam = self.lam_s[k]
                dl = (-(length - rest) - alpha * lam) / (wi + wj + alpha)
                corr = dl / length * d
                self.p[i] += wi * corr
                self.p[j] -= wj * corr
                if ti.static(shear):
                    self.lam_s[k] += dl
                else:
                    self.lam_e[k] += dl

    @ti.func
    def _hash(self, c):
        return ((c[0] * 73856093) ^ (c[1] * 19349663) ^ (c[2] * 83492791)) & (HASH_CELLS - 1)

    @ti.func
    def _bucket(self):
        """Every particle's cell (edge CONTACT * h) at the substep's predicted positions, bucketed by its hash.
        Rebuilt from scratch: every count cleared, so nothing leaks between substeps."""
        n = self.n[None]
        reach = CONTACT * self.h[None]
        for b in range(HASH_CELLS):
            self.cell_count[b] = 0
        for i in range(n):
            c = ti.cast(ti.floor(self.p[i] / reach), ti.i32)
            self.cell[i] = c
            self.bucket[i] = self._hash(c)
            self.cell_count[self.bucket[i]] += 1
        self.cell_start[0] = 0
        for b in range(HASH_CELLS):
            self.cell_start[b + 1] = self.cell_start[b] + self.cell_count[b]
            self.cell_fill[b] = self.cell_start[b]
        for i in range(n):
            b = self.bucket[i]
            self.sorted[self.cell_fill[b]] = i
            self.cell_fill[b] += 1

    @ti.func
    def _self_collision(self):
        """Particles closer than CONTACT * h are pushed apart, unless they are grid neighbours (their own
        edges hold them); candidates from the cells of `_bucket`. Once a substep, in its first sweep (as the
        rope's self-contacts): in every sweep episodes took 1.5 times as long (1.74 against 1.16 s)."""
        n = self.n[None]
        reach = CONTACT * self.h[None]
        for i in range(n):
            for dz in range(-1, 2):
                for dy in range(-1, 2):
                    for dx in range(-1, 2):
                        c = self.cell[i] + ti.Vector([dx, dy, dz])
                        b = self._hash(c)
                        for k in range(self.cell_start[b], self.cell_start[b + 1]):
                            j = self.sorted[k]
                            if j > i and (self.cell[j] == c).all():
                                if ti.abs(self.row[i] - self.row[j]) > 1 or ti.abs(self.col[i] - self.col[j]) > 1:
                                    self._separate(i, j, reach)

    @ti.func
    def _separate(self, i, j, reach):
        """Push i and j `reach` apart, and cut their relative slip across the contact this substep by
        SELF_FRICTION times the push (Coulomb friction of cloth on cloth, static below it)."""
        d = self.p[j] - self.p[i]
        if d.dot(d) < reach * reach:
            dist = d.norm()
            wi, wj = self.w[i], self.w[j]
            if dist > 1e-12 and wi + wj > 0:
                normal = d / dist
                push = reach - dist
                self.p[i] -= wi / (wi + wj) * push * normal
                self.p[j] += wj / (wi + wj) * push * normal
                slip = (self.p[j] - self.x[j]) - (self.p[i] - self.x[i])
                slip -= slip.dot(normal) * normal
                size = slip.norm()
                if size > 1e-15:
                    scale = ti.min(1.0, SELF_FRICTION * push / size)
                    self.p[i] += wi / (wi + wj) * scale * slip
                    self.p[j] -= wj / (wi + wj) * scale * slip

    @ti.func
    def _table(self):
        if self.table[None] == 1:
            floor = 0.5 * THICKNESS
            for i in range(self.n[None]):
                pen = floor - self.p[i][2]
                if pen > 0 and self.w[i] > 0:
                    self.p[i][2] = floor
                    self.depth[i] += pen

    @ti.func
    def _friction(self):
        # Coulomb friction as a position correction: the tangential slip this substep is cut by mu times
        # the normal correction (static when the slip is smaller), as the rope's
        for i in range(self.n[None]):
            if self.depth[i] > 0:
                slip = ti.Vector([self.p[i][0] - self.x[i][0], self.p[i][1] - self.x[i][1]])
                size = slip.norm()
                limit = self.mu[None] * self.depth[i]
                scale = 1.0
                if size > limit:
                    scale = limit / size
                self.p[i][0] -= slip[0] * scale
                self.p[i][1] -= slip[1] * scale
