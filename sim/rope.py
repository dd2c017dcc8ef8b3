"""Rope on a table pushed by a vertical stick: PBD stretch, contacts and Coulomb friction,
plus an explicit discrete-rod bending force (plain XPBD bending sags 3-22x too much).

Physical parameters live in taichi fields, so a new episode's values never recompile a kernel.

A simulator holds `lanes` ropes that are stepped side by side in one serial loop, each with its own
parameters, time step and tool: their independent constraint chains fill the CPU's pipeline that one
rope's Gauss-Seidel chain leaves idle (4 lanes: 2.9 us of CPU a rope-substep against 6.4 for one rope,
at 40 particles; bench/bench_replay.py). A lane's arithmetic is the one-rope simulator's, in the same order: the same bits.

Self-contacts are swept over a candidate list, not all n²/2 pairs (`_self_contacts`): the same
corrections in the same order, so the same bits as the sweep over every pair (3.8 -> 2.9 us a
rope-substep at 4 lanes).
"""


import math

import numpy as np
import taichi as ti

from sim.runtime import ensure_taichi

GRAVITY = 9.81  # m/s^2
LOWERING_SWEEPS = 200  # constraint sweeps that move the rope out of a stick lowered onto it
MAX_DT = 1.0 / 600.0  # s; PBD contacts and friction are accurate below this
SELF_SKIP = 2  # pairs closer along the rope than this never self-collide (neighbours share a segment)
ITERATIONS = 4  # Gauss-Seidel sweeps per substep; motion per substep is tiny, so 4 hold lengths to <0.1%
CONTACT_MARGIN = 2.0  # self-contact candidates: pairs closer than 2r + this many radii when the list was built
SLACK = 0.45  # ... valid while every particle is within this share of the margin from where it was then (< 1/2:
# two particles that close in on each other from an unlisted distance still end > 2r apart, rounding aside)


@ti.data_oriented
class RopeSimulator:
    """Chains of particles of radius r, segment rest length l0, on the table plane z = 0: `lanes` ropes
    of one particle count, stepped side by side (`advance_lanes`) or one at a time (the `lane` argument).

    Args:
        max_particles: capacity of the fields; episodes may use fewer.
        lanes: ropes simulated side by side.
        margin: self-contact candidates are the pairs within 2r + margin rope radii (`_self_contacts`; any
            margin >= 0 gives the same bits, a larger one rebuilds the list less often); None sweeps
            every pair every substep (the reference the list is tested against).
    """

    parameters = frozenset({"stiffness", "table_friction", "mass", "damping", "table_tilt"})

    def __init__(self, max_particles: int = 256, lanes: int = 1, margin: float | None = CONTACT_MARGIN):
        if margin is not None and not margin >= 0:
            raise ValueError(f"self-contact margin {margin!r}: must be >= 0 rope radii (or None: every pair)")
        ensure_taichi()
        self.capacity, self.lanes = max_particles, lanes
        self.listed = margin is not None  # self-contacts from a candidate list (None: every pair, every substep)
        shape = (lanes, max_particles)
        self.x = ti.Vector.field(3, ti.f64, shape)  # positions, m
        self.v = ti.Vector.field(3, ti.f64, shape)  # velocities, m/s
        self.p = ti.Vector.field(3, ti.f64, shape)  # predicted positions within a substep
        self.f = ti.Vector.field(3, ti.f64, shape)  # bending force, N
        self.b = ti.Vector.field(3, ti.f64, shape)  # second difference x[i-1] - 2x[i] + x[i+1]
        self.w = ti.field(ti.f64, shape)  # inverse-mass flag: 1 free, 0 clamped
        self.depth = ti.field(ti.f64, shape)  # table correction this substep, m (friction's normal)
        self.n = ti.field(ti.i32, ())  # particles of every lane
        self.l0 = ti.field(ti.f64, lanes)  # segment rest length, m
        self.r = ti.field(ti.f64, lanes)  # rope radius, m
        self.skip = ti.field(ti.i32, lanes)  # self-contact pairs are at least this many segments apart along the rope
        self.m = ti.field(ti.f64, lanes)  # particle mass, kg
        self.EI = ti.field(ti.f64, lanes)  # bending stiffness, N m^2
        self.mu = ti.field(ti.f64, lanes)  # table friction coefficient
        self.gamma = ti.field(ti.f64, lanes)  # linear damping, 1/s
        self.g = ti.Vector.field(3, ti.f64, lanes)  # gravity in the table frame, m/s^2
        self.table = ti.field(ti.i32, lanes)  # 1 when the table plane is present
        self.tool_on = ti.field(ti.i32, lanes)  # 1 while the stick is down
        self.tool_r = ti.field(ti.f64, lanes)  # stick radius, m
        self.tool_a = ti.Vector.field(2, ti.f64, lanes)  # push start (x, y), m
        self.tool_d = ti.Vector.field(2, ti.f64, lanes)  # unit push direction
        self.tool_len = ti.field(ti.f64, lanes)  # push length, m
        self.tool_speed = ti.field(ti.f64, lanes)  # m/s
        self.steps = ti.field(ti.i32, lanes)  # substeps of the current advance
        self.dt = ti.field(ti.f64, lanes)  # their length, s
        self.t0 = ti.field(ti.f64, lanes)  # push time when the advance started, s
        self.c = ti.Vector.field(2, ti.f64, lanes)  # the stick's axis this substep, m
        # Self-contact candidates (`_self_contacts`): every pair closer than 2r + margin at `xb`, in the order
        # the full loop visits them; valid while no particle is more than SLACK of the margin from `xb`
        self.margin = ti.field(ti.f64, ())  # in rope radii
        self.margin[None] = 0.0 if margin is None else float(margin)
        pairs = max_particles * (max_particles - 1) // 2  # every pair: the list never overflows
        self.pair_i = ti.field(ti.i32, (lanes, pairs))
        self.pair_j = ti.field(ti.i32, (lanes, pairs))
        self.pairs = ti.field(ti.i32, lanes)  # candidates listed
        self.valid = ti.field(ti.i32, lanes)  # 1 while the list may be used (0 after a reset or a fallback)
        self.xb = ti.Vector.field(3, ti.f64, shape)  # positions the list was built at
        self.p0 = ti.Vector.field(3, ti.f64, shape)  # positions before the contact sweep (a fallback restores them)
        self.builds = ti.field(ti.i32, lanes)  # lists built (diagnostics and tests)
        self.fallbacks = ti.field(ti.i32, lanes)  # sweeps redone over every pair
        self.counts = [0] * lanes  # particles each lane was reset with
        self.times = [0.0] * lanes  # s since each lane's current push started

    # ---- set-up -------------------------------------------------------------------------
    def reset(self, positions: np.ndarray, radius: float, params: dict[str, float],
              clamped: "np.ndarray | None" = None, table: bool = True, lane: int = 0) -> None:
        """Place a rope at rest in `lane`.

        Args:
            positions: [N, 3] particle centres in m, consecutive particles equally spaced; with several
                lanes every lane holds the same N.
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
        others = {c for q, c in enumerate(self.counts) if q != lane and c}
        if others and others != {n}:
            raise ValueError(f"rope lanes hold one particle count: lane {lane} got {n}, the others {sorted(others)}")
        full = np.zeros((self.capacity, 3))
        full[:n] = positions
        w = np.zeros(self.capacity)
        w[:n] = 1.0
        if clamped is not None:
            w[:n][np.asarray(clamped, bool)] = 0.0
        self._load(lane, full, w)
        self.n[None] = n
        self.counts[lane] = n
        l0 = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).mean())
        self.l0[lane] = l0
        self.r[lane] = radius
        # particles closer along the rope than the contact distance 2r touch at rest: as self-contacts they
        # would push a straight rope apart (at 64 particles a push launched a rope a metre); at the registry's
        # 40 particles (l0 > r) only neighbours are such pairs
        self.skip[lane] = max(SELF_SKIP, math.floor(2.0 * radius / l0) + 1)
        self.table[lane] = int(table)
        self.tool_on[lane] = 0
        self.valid[lane] = 0  # another rope (radius, spacing, count): its candidates are listed anew
        self.set_parameters(params, lane)

    @ti.kernel
    def _load(self, lane: ti.i32, x: ti.types.ndarray(dtype=ti.f64, ndim=2), w: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        for i in range(self.capacity):
            self.x[lane, i] = ti.Vector([x[i, 0], x[i, 1], x[i, 2]])
            self.v[lane, i] = ti.Vector([0.0, 0.0, 0.0])
            self.w[lane, i] = w[i]

    @ti.kernel
    def stop(self, lane: ti.i32):
        """The lane's rope at rest where it is (its velocities zero)."""
        for i in range(self.capacity):
            self.v[lane, i] = ti.Vector([0.0, 0.0, 0.0])

    def set_parameters(self, params: dict[str, float], lane: int = 0) -> None:
        self.m[lane] = params["mass"] / self.counts[lane]
        self.EI[lane] = params["stiffness"]
        self.mu[lane] = params["table_friction"]
        self.gamma[lane] = params["damping"]
        tilt = params["table_tilt"]
        self.g[lane] = [GRAVITY * math.sin(tilt), 0.0, -GRAVITY * math.cos(tilt)]

    def stable_dt(self, lane: int = 0) -> float:
        """Largest substep: explicit bending is stable for dt < 2/ω_max, ω_max² = 16 EI / (m l0³)."""
        omega = math.sqrt(16.0 * self.EI[lane] / (self.m[lane] * self.l0[lane] ** 3))
        return min(MAX_DT, 1.0 / omega)

    def set_tool(self, start: np.ndarray, end: np.ndarray, speed: float, radius: float, lane: int = 0) -> None:
        """Put the stick down at `start` (x, y); it moves to `end` at `speed`, then rests there."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        length = float(np.linalg.norm(end - start))
        self.tool_a[lane] = start.tolist()
        self.tool_d[lane] = ((end - start) / length if length > 0 else np.array([1.0, 0.0])).tolist()
        self.tool_len[lane] = length
        self.tool_speed[lane] = speed
        self.tool_r[lane] = radius
        self.tool_on[lane] = 1
        self.times[lane] = 0.0
        x = self.positions(lane)
        if np.min(np.linalg.norm(x[:, :2] - start, axis=1)) < radius + self.r[lane]:
            self._lower_tool(lane, LOWERING_SWEEPS)

    @ti.kernel
    def _lower_tool(self, lane: ti.i32, sweeps: ti.i32):
        """The stick comes down where the rope lies: the rope is moved out of it at rest. The constraints are
        solved on the positions alone; as a substep's correction, the same move would become a velocity of
        (move / dt), metres per second for a centimetre, and send the rope flying."""
        n = self.n[None]
        act = ti.Vector([1 if q == lane else 0 for q in ti.static(range(self.lanes))])
        self.c[lane] = self._tool_xy(lane, 0.0)
        for i in range(n):
            self.p[lane, i] = self.x[lane, i]
        ti.loop_config(serialize=True)
        for _ in range(sweeps):
            self._stretch(n, act)
            self._self_collision(n, act)
            self._table(n, act)
            self._pusher(n, act)
        for i in range(n):
            self.x[lane, i] = self.p[lane, i]

    def lift_tool(self, lane: int = 0) -> None:
        self.tool_on[lane] = 0

    def positions(self, lane: int = 0) -> np.ndarray:
        """[N, 3] particle centres of `lane` in m."""
        return self.x.to_numpy()[lane, : self.n[None]].copy()

    def lane_positions(self) -> np.ndarray:
        """[lanes, N, 3] every lane's particle centres in m."""
        return self.x.to_numpy()[:, : self.n[None]].copy()

    def velocities(self, lane: int = 0) -> np.ndarray:
        return self.v.to_numpy()[lane, : self.n[None]].copy()

    def tool_position(self, t: float, lane: int = 0) -> np.ndarray:
        """(x, y) of the stick axis at push time t."""
        a, d = np.array(self.tool_a[lane]), np.array(self.tool_d[lane])
        return a + d * min(max(self.tool_speed[lane] * t, 0.0), self.tool_len[lane])

    # ---- time stepping ------------------------------------------------------------------
    def advance(self, duration: float, lane: int = 0) -> None:
        """Integrate `lane` for `duration` seconds in equal substeps no longer than `stable_dt()`."""
        self.advance_lanes([duration if q == lane else 0.0 for q in range(self.lanes)])

    def advance_lanes(self, durations) -> None:
        """Integrate each lane for its own duration (s; 0 leaves it as it is), side by side, each in equal
        substeps no longer than its `stable_dt()`."""
        if len(durations) != self.lanes:
            raise ValueError(f"{len(durations)} durations for {self.lanes} rope lanes")
        longest, common = 0, None
        for q, duration in enumerate(durations):
            steps = max(1, math.ceil(duration / self.stable_dt(q) - 1e-9)) if duration > 0 else 0
            self.steps[q] = steps
            if steps:
                self.dt[q] = duration / steps
                self.t0[q] = self.times[q]
                self.times[q] += duration
            longest, common = max(longest, steps), steps if common is None else min(common, steps)
        # while every lane takes a substep no lane needs its mask (10% of a substep, measured)
        if common:
            self._run(0, common, False)
        if longest > common:
            self._run(common, longest, True)

    @ti.kernel
    def _run(self, first: ti.i32, last: ti.i32, masked: ti.template()):
        ti.loop_config(serialize=True)
        for s in range(first, last):
            self._substep(s, masked)

    @ti.func
    def _tool_xy(self, q, t):
        travel = ti.min(ti.max(self.tool_speed[q] * t, 0.0), self.tool_len[q])
        return self.tool_a[q] + self.tool_d[q] * travel

    # Every function below runs the lanes side by side: for each particle (segment, pair) the lanes that
    # take this substep (`act`), unrolled, so the lanes' independent arithmetic interleaves.
    @ti.func
    def _substep(self, s, masked: ti.template()):
        n = self.n[None]
        act = ti.Vector([1] * self.lanes)  # every lane: the compiler drops the tests
        if ti.static(masked):
            act = ti.Vector([1 if s < self.steps[q] else 0 for q in ti.static(range(self.lanes))])
        for q in ti.static(range(self.lanes)):
            self.c[q] = self._tool_xy(q, self.t0[q] + (s + 1) * self.dt[q])
        self._bending_forces(n, act)
        for i in range(n):  # predict: gravity, bending, damping
            for q in ti.static(range(self.lanes)):
                if act[q] == 1:
                    dt = self.dt[q]
                    self.depth[q, i] = 0.0
                    if self.w[q, i] > 0:
                        self.v[q, i] += dt * (self.g[q] + self.f[q, i] / self.m[q])
                        self.v[q, i] *= 1.0 / (1.0 + self.gamma[q] * dt)
                    self.p[q, i] = self.x[q, i] + self.w[q, i] * self.v[q, i] * dt
        for it in range(ITERATIONS):
            self._stretch(n, act)
            if it == 0:
                if ti.static(self.listed):
                    self._self_contacts(n, act)
                else:
                    self._self_collision(n, act)
            self._table(n, act)
            self._pusher(n, act)
        self._friction(n, act)
        self._pusher(n, act)
        for i in range(n):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1:
                    self.v[q, i] = (self.p[q, i] - self.x[q, i]) / self.dt[q]
                    self.x[q, i] = self.p[q, i]

    @ti.func
    def _bending_forces(self, n, act):
        # E = EI/(2 l0^3) Σ |b_i|^2, b_i = x[i-1] - 2 x[i] + x[i+1]  =>  F_j = -EI/l0^3 (b[j-1] - 2 b[j] + b[j+1])
        for i in range(n):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1:
                    self.b[q, i] = ti.Vector([0.0, 0.0, 0.0])
                    if 0 < i < n - 1:
                        self.b[q, i] = self.x[q, i - 1] - 2.0 * self.x[q, i] + self.x[q, i + 1]
        for j in range(n):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1:
                    k = self.EI[q] / self.l0[q] ** 3
                    acc = -2.0 * self.b[q, j]
                    if j > 0:
                        acc += self.b[q, j - 1]
                    if j < n - 1:
                        acc += self.b[q, j + 1]
                    self.f[q, j] = -k * acc

    @ti.func
    def _stretch(self, n, act):
        for s in range(n - 1):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1:
                    wa, wb = self.w[q, s], self.w[q, s + 1]
                    if wa + wb > 0:
                        d = self.p[q, s + 1] - self.p[q, s]
                        length = d.norm()
                        if length > 1e-12:
                            corr = (length - self.l0[q]) / (length * (wa + wb)) * d
                            self.p[q, s] += wa * corr
                            self.p[q, s + 1] -= wb * corr

    @ti.func
    def _self_collision(self, n, act):
        """The self-contact sweep over every pair, lane by lane (the lanes are independent: the same bits)."""
        for q in ti.static(range(self.lanes)):
            if act[q] == 1:
                self._self_collision_lane(n, q)

    @ti.func
    def _self_contacts(self, n, act):
        """`_self_collision`'s sweep, the same bits, over a candidate list instead of all n²/2 pairs.

        The list holds every pair (in the full sweep's order) closer than 2r + margin when it was built, at
        `xb`. While no particle lies more than SLACK x margin from `xb` (checked before the sweep and after
        every correction in it), an unlisted pair stays more than 2r apart, so the full sweep would skip it:
        the listed pairs' corrections, applied in order, are the full sweep's. A particle that strays
        further undoes the sweep, redoes it over every pair and lists the candidates anew next time.
        """
        for q in ti.static(range(self.lanes)):
            if act[q] == 1:
                contact = 2.0 * self.r[q]
                reach = contact + self.margin[None] * self.r[q]
                slack = SLACK * self.margin[None] * self.r[q]
                slack2 = slack * slack
                near = self.valid[q]
                if near == 1:
                    for i in range(n):
                        e = self.p[q, i] - self.xb[q, i]
                        if e.dot(e) > slack2:
                            near = 0
                if near == 0:  # list the candidates at the current positions
                    count = 0
                    for i in range(n):
                        self.xb[q, i] = self.p[q, i]
                    for i in range(n):
                        for j in range(i + self.skip[q], n):
                            d = self.p[q, j] - self.p[q, i]
                            if d.dot(d) < reach * reach:
                                self.pair_i[q, count] = i
                                self.pair_j[q, count] = j
                                count += 1
                    self.pairs[q] = count
                    self.valid[q] = 1
                    self.builds[q] += 1
                for i in range(n):
                    self.p0[q, i] = self.p[q, i]
                strayed = 0
                for k in range(self.pairs[q]):
                    i, j = self.pair_i[q, k], self.pair_j[q, k]
                    if self._separate(q, i, j, contact) == 1:
                        ei, ej = self.p[q, i] - self.xb[q, i], self.p[q, j] - self.xb[q, j]
                        if ei.dot(ei) > slack2 or ej.dot(ej) > slack2:
                            strayed = 1
                if strayed == 1:  # an unlisted pair may have touched: the sweep over every pair instead
                    for i in range(n):
                        self.p[q, i] = self.p0[q, i]
                    self._self_collision_lane(n, q)
                    self.valid[q] = 0
                    self.fallbacks[q] += 1

    @ti.func
    def _self_collision_lane(self, n, q: ti.template()):
        # the squared distance first: most pairs are far apart, and a square root for each of the n²/2
        # pairs was a fifth of a substep (6.8 -> 5.5 us at 40 particles, measured)
        contact = 2.0 * self.r[q]
        for i in range(n):
            for j in range(i + self.skip[q], n):
                self._separate(q, i, j, contact)

    @ti.func
    def _separate(self, q: ti.template(), i, j, contact):
        """Particles i and j of lane q pushed 2r apart when closer; 1 when they were."""
        moved = 0
        d = self.p[q, j] - self.p[q, i]
        if d.dot(d) < contact * contact:
            dist = d.norm()
            wi, wj = self.w[q, i], self.w[q, j]
            if dist < contact and dist > 1e-12 and wi + wj > 0:
                corr = (contact - dist) / (dist * (wi + wj)) * d
                self.p[q, i] -= wi * corr
                self.p[q, j] += wj * corr
                moved = 1
        return moved

    @ti.func
    def _table(self, n, act):
        for i in range(n):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1 and self.table[q] == 1:
                    pen = self.r[q] - self.p[q, i][2]
                    if pen > 0 and self.w[q, i] > 0:
                        self.p[q, i][2] = self.r[q]
                        self.depth[q, i] += pen

    @ti.func
    def _pusher(self, n, act):
        for i in range(n):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1 and self.tool_on[q] == 1:
                    c = self.c[q]
                    reach = self.tool_r[q] + self.r[q]
                    dxy = ti.Vector([self.p[q, i][0] - c[0], self.p[q, i][1] - c[1]])
                    dist = dxy.norm()
                    if dist < reach and self.w[q, i] > 0:
                        normal = self.tool_d[q]
                        if dist > 1e-12:
                            normal = dxy / dist
                        self.p[q, i][0] = c[0] + normal[0] * reach
                        self.p[q, i][1] = c[1] + normal[1] * reach

    @ti.func
    def _friction(self, n, act):
        # Coulomb friction as a position correction: the tangential slip this substep is cut by
        # mu times the normal correction (static when the slip is smaller).
        for i in range(n):
            for q in ti.static(range(self.lanes)):
                if act[q] == 1 and self.depth[q, i] > 0:
                    slip = ti.Vector([self.p[q, i][0] - self.x[q, i][0], self.p[q, i][1] - self.x[q, i][1]])
                    size = slip.norm()
                    limit = self.mu[q] * self.depth[q, i]
                    scale = 1.0
                    if size > limit:
                        scale = limit / size
                    self.p[q, i][0] -= slip[0] * scale
                    self.p[q, i][1] -= slip[1] * scale
