"""The probe's searches in the simulator: each object's properties φ, and an effect's value with φ refitted.

Normalized φ (0..1 over each property's training range) is searched per object; an effect is one value
shared by every object. Costs are each object's mean replay error on its fit pushes (`ReplayErrors`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from adaptigraph.discovery.replay_errors import ReplayErrors
from registry import Material
from registry.schema import from_unit

PROPERTY_HALVINGS = 4  # after the grid, each object's property value is refined to 1/16 of a grid step
REFIT_HALVINGS = 3  # a refit from a nearby φ: steps of 1, 1/2 and 1/4 of a grid step either side
REFIT_POLISH = 1  # then a step of 1/8 towards the better neighbour: a rope's replay cost is a narrow notch in
# its stiffness, finer than the quarter step (bench_discovery.py)
JOINT_GRID = 100  # several properties whose product grid has at most this many points are searched on it jointly
BRACKET_MOVES = 6  # times a candidate's bracket may move towards a better end, one new value a move: a large
# effect can lie several grid steps from the coarse best (bench_discovery.py)
VALUE_STEPS = 3  # then golden-section steps into the wider gap beside the best value tried: the cost can be
# sharper than a parabola and lopsided near the truth (a slippery table of 0.185: 0.6 mm there, 3.9 at 0.258,
# 6.6 at 0.319, 17.7 at 0.05; the vertex and steps towards the better neighbour never went below 0.258)
GOLDEN = (3.0 - 5.0 ** 0.5) / 2.0  # 0.382: a golden-section step's share of the gap it falls into


class LocalFit(NamedTuple):
    """One effect value's refit: the mean fit cost, the [pushes] replay errors at each object's φ, [E, P] φ."""

    cost: float
    errors: np.ndarray
    phi: np.ndarray


def parabola_vertex(values: np.ndarray, costs: np.ndarray) -> float:
    """The vertex of the parabola through the best grid point and its neighbours (the point at an edge)."""
    i = int(np.argmin(costs))
    if i == 0 or i == len(values) - 1:
        return float(values[i])
    x, y = values[i - 1:i + 2], costs[i - 1:i + 2]
    denom = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
    a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / denom
    b = (x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])) / denom
    return float(np.clip(-b / (2 * a), x[0], x[2])) if a > 0 else float(values[i])


def towards_better(points: dict[float, float], step: float) -> float:
    """One object's next trial of one property (`points`: value -> cost, tried): from its best by `step`
    towards the better of its nearest tried neighbours (the best where none), at most half-way to it."""
    xs = sorted(points)
    i = min(range(len(xs)), key=lambda j: points[xs[j]])
    near = [x for x in (xs[i - 1] if i > 0 else None, xs[i + 1] if i < len(xs) - 1 else None) if x is not None]
    if not near:
        return xs[i]
    to = min(near, key=lambda x: points[x])
    return xs[i] + float(np.sign(to - xs[i])) * min(step, 0.5 * abs(to - xs[i]))


def searched_range(effect, extension: float) -> tuple[float, float]:
    """The values of an effect the profile search may reach: its declared range widened by `extension` of
    its width on either side, within its physical bounds (the range where none are declared). A rig's
    friction of 1.4 looks like more than the declared 1.5 to a simulator that slides a little more easily
    (bench_discovery.py, the mismatched sources), as a property's value beyond its training range does."""
    lo, hi = effect.range
    bounds = effect.bounds if effect.bounds is not None else effect.range
    return float(max(lo - extension * (hi - lo), bounds[0])), float(min(hi + extension * (hi - lo), bounds[1]))


def simulator_parameters(material: Material, phi_unit: np.ndarray,
                         effects: dict[str, float] | None = None) -> dict[str, float]:
    """The simulator's parameters of one object: normalized φ (the registry's property order) in registry
    units, within the properties' bounds, and `effects`."""
    values = {name: float(np.clip(from_unit(u, q.range[0], q.range[1], q.sampling == "log_uniform"), *q.bounds))
              for (name, q), u in zip(material.properties.items(), phi_unit)}
    return material.physical_parameters(values, effects)


class PhysicsFit:
    """Searches over φ per object and effect values, on one set of episodes.

    Args:
        grid: normalized φ values of the first, coarse search (equally spaced).
        effect_extension: how far beyond an effect's declared range its profile search may go, a share of
            the range's width (`searched_range`).
    """

    effect_extension = 0.0  # of an effect's declared width, searched beyond either end (`searched_range`)

    def __init__(self, material: Material, errors: ReplayErrors, grid: np.ndarray, say=None,
                 effect_extension: float = 0.0):
        self.material, self.errors, self.grid = material, errors, grid
        self.effect_extension = effect_extension
        self.step = grid[1] - grid[0]
        self.props = list(material.properties.items())
        self.fit_mask, self.held_mask = errors.masks()
        self.owner = errors.episode_of()
        self.objects = len(errors.episodes)
        self.say = say or (lambda _msg: None)
        self.joint = 1 < len(self.props) and len(grid) ** len(self.props) <= JOINT_GRID  # the product grid is searched

    def params(self, phi_unit: np.ndarray, effects: dict[str, float] | None = None) -> dict[str, float]:
        """The simulator's parameters of one object (`simulator_parameters`)."""
        return simulator_parameters(self.material, phi_unit, effects)

    def properties(self, phi: np.ndarray) -> list[dict[str, float]]:
        """Per object its φ in registry units."""
        return [{name: float(from_unit(u, q.range[0], q.range[1], q.sampling == "log_uniform"))
                 for (name, q), u in zip(self.props, row)} for row in phi]

    def run(self, settings, every: bool = False):
        """Replays of `settings` on the fit pushes (the searches' costs), or `every` push."""
        return self.errors.run(settings, None if every else self.fit_mask)

    def complete(self, phi: np.ndarray, effects: dict[str, float] | None, err: np.ndarray) -> np.ndarray:
        """[pushes] errors `err` (of the fit pushes, at each object's φ in `phi` with `effects`) with the
        pushes not replayed yet (held out) replayed at the same φ: the same errors a replay of every push gives."""
        missing = np.isnan(err)
        if not missing.any():
            return err
        _, (held,) = self.errors.run([[self.params(row, effects) for row in phi]], missing)
        return np.where(missing, held, err)

    def per_object(self, err: np.ndarray) -> np.ndarray:
        """[E] each object's mean error on its fit pushes."""
        return np.array([err[(self.owner == e) & self.fit_mask].mean() for e in range(self.objects)])

    def pattern_search(self, phis, effects, costs, errs, first: float, halvings: int, polish: int = 0) -> None:
        """Move each lane's per-object φ by ± first / 2^r (r < `halvings`) wherever its fit cost falls,
        then by first / 2^r (r < `halvings` + `polish`) one side (`towards_better`), property by property;
        every lane and side runs in one batch of replays. A lane is one effect setting (`effects[lane]`);
        phis [E, P], costs [E] and errs [pushes] are updated in place."""
        lo, hi = self.grid[0], self.grid[-1]
        for d in range(len(self.props)):
            points = [[{float(phi_l[e, d]): float(cost[e])} for e in range(self.objects)]
                      for phi_l, cost in zip(phis, costs)]  # per lane and object φ_d tried -> cost
            for r in range(halvings + polish):
                trials, settings = [], []
                for lane, phi_l in enumerate(phis):
                    for side in ((-1.0, 1.0) if r < halvings else (0.0,)):
                        t = phi_l.copy()
                        t[:, d] = np.clip(phi_l[:, d] + side * first / 2 ** r if side else
                                          [towards_better(points[lane][e], first / 2 ** r) for e in range(self.objects)], lo, hi)
                        trials.append((lane, t))
                        settings.append([self.params(row, effects[lane]) for row in t])
                _, errors = self.run(settings)
                for (lane, t), err in zip(trials, errors):
                    c = self.per_object(err)
                    for e in range(self.objects):
                        points[lane][e].setdefault(float(t[e, d]), float(c[e]))
                    for e in np.flatnonzero(c < costs[lane]):
                        phis[lane][e, d], costs[lane][e] = t[e, d], c[e]
                        errs[lane][self.owner == e] = err[self.owner == e]

    def fit_properties(self, start: np.ndarray, effects: dict[str, float] | None = None):
        """[E, P] φ per object on the grid, then refined, with `effects`; and per property the replays of
        its grid through each object's grid best (for the signatures).

        Several properties whose product grid has at most `JOINT_GRID` points (a box's 2-D CoP) start
        from its best point; one property, or more, from each one's grid in turn, the others held (a
        box's CoP searched so stopped in another valley of the coupled landscape: 6.1 mm in-sample on 6
        boxes, 0.2 at the truth)."""
        phi, replays, n = start.copy(), [], len(self.grid)
        if self.joint:
            shape = (n,) * len(self.props)
            cells = list(np.ndindex(*shape))
            finals, errors_grid = self.run([[self.params(self.grid[list(c)], effects)] * self.objects for c in cells])
            costs = np.array([self.per_object(err) for err in errors_grid])  # [cells, E]
            at, best = [cells[i] for i in np.argmin(costs, axis=0)], costs.min(axis=0)
            phi = self.grid[np.array(at)]
            for d in range(len(self.props)):  # each axis through each object's best, from the same replays
                line = [[np.ravel_multi_index(at[e][:d] + (g,) + at[e][d + 1:], shape) for e in self.owner]
                        for g in range(n)]
                replays.append([[finals[s][i] for i, s in enumerate(row)] for row in line])
        else:
            for d in range(len(self.props)):
                settings = []
                for g in self.grid:
                    trial = phi.copy()
                    trial[:, d] = g
                    settings.append([self.params(row, effects) for row in trial])
                finals_grid, errors_grid = self.run(settings)
                costs = np.array([self.per_object(err) for err in errors_grid])  # [grid, E]
                phi[:, d], best = self.grid[np.argmin(costs, axis=0)], costs.min(axis=0)
                replays.append(finals_grid)
        errs = np.zeros(len(self.owner))
        # the landscape is sharp (one grid step moved a replay by 5 mm): halve the step around each
        # object's best, `PROPERTY_HALVINGS` times (best is each object's cost at its grid value)
        if len(self.props) > 1 and not self.joint:  # (each property's best was found with the others elsewhere)
            best = self.per_object(self.run([[self.params(row, effects) for row in phi]])[1][0])
        self.pattern_search([phi], [effects], [best], [errs], self.step / 2, PROPERTY_HALVINGS)
        return phi, replays

    def local_fits(self, start: np.ndarray, name: str | None, values: list,
                   known: list | None = None) -> list[LocalFit]:
        """Per value of effect `name` (None: every effect at its default): φ per object from `start` by
        pattern search (a grid step either side, halved `REFIT_HALVINGS` - 1 times, then `REFIT_POLISH`
        halvings one side), all values in the same batches.

        Args:
            known: per value its [pushes] errors at `start` when already replayed (None where not).
        """
        effects = [{name: v} if name is not None else None for v in values]
        known = list(known) if known is not None else [None] * len(values)
        todo = [i for i, k in enumerate(known) if k is None]
        if todo:
            _, errors = self.run([[self.params(row, effects[i]) for row in start] for i in todo])
            for i, err in zip(todo, errors):
                known[i] = err
        phis, errs = [start.copy() for _ in values], [err.copy() for err in known]
        costs = [self.per_object(err) for err in errs]
        self.pattern_search(phis, effects, costs, errs, self.step, REFIT_HALVINGS, REFIT_POLISH)
        return [LocalFit(float(err[self.fit_mask].mean()), err, phi_v) for err, phi_v in zip(errs, phis)]

    def profile_search(self, name: str, values: np.ndarray, coarse: np.ndarray, phi: np.ndarray,
                       coarse_errors: list[np.ndarray] | None = None, trials: dict | None = None):
        """The effect's value minimizing the fit cost with each object's φ refitted at every value tried
        (properties and effects trade off: a hidden tilt is partly fitted as stiffness by the base).
        Starts from the best three of the coarse grid (at the base's φ), moves the bracket while its end
        is best, then tries the parabola's vertex and `VALUE_STEPS` golden-section steps: from the best into
        the wider gap to its nearest tried neighbours (a bracket that holds the minimum of a unimodal cost
        whatever its shape). Each refit starts from the φ of the best value tried near it, so that φ follows the
        trade-off: for a hidden tilt of 0.315 the base put a rope of stiffness 0.70 (normalized) at the
        grid's end, 1.2, and refits from there alone stopped at 0.93. `coarse_errors`:
        the coarse grid's [pushes] errors at `phi`, replayed already (the first bracket's starts); `trials`:
        a dict filled with every value tried -> its `LocalFit`. Returns (value, [pushes] errors)."""
        self.say(f"candidate {name}: {', '.join(p for p, _ in self.props)} refitted along the value")
        lo, hi = searched_range(self.material.effects[name], self.effect_extension)
        # the coarse grid's step: the default inserted into it splits one interval (damping's default 1 in
        # steps of 3.3 made the step 1, and a bracket moving 2 steps stopped short of a large damping)
        spacing = float(np.diff(values).max())
        tried: dict[float, LocalFit] = {} if trials is None else trials

        def same(a: float, b: float) -> bool:  # (17.7 - 3.3 is not 14.3 in floats)
            return abs(a - b) <= 1e-9 * spacing

        def fit(vs, start: np.ndarray, known=None) -> None:
            new = sorted(v for v in {float(np.clip(v, lo, hi)) for v in vs} if not any(same(v, t) for t in tried))
            if not new:
                return
            pre = [next((e for g, e in known if same(g, v)), None) for v in new] if known else None
            for v, result in zip(new, self.local_fits(start, name, new, pre)):
                tried[v] = result

        centre = float(values[int(np.argmin(coarse))])
        for moves in range(1 + BRACKET_MOVES):
            if centre in tried:
                fit((centre - spacing, centre, centre + spacing), tried[centre].phi)
            else:  # the first bracket, from the base's φ: the coarse grid replayed it there
                fit((centre - spacing, centre, centre + spacing), phi,
                    list(zip(map(float, values), coarse_errors)) if coarse_errors is not None else None)
            near = sorted(v for v in tried if abs(v - centre) <= spacing + 1e-12)
            best = min(near, key=lambda v: tried[v].cost)
            if best == centre or best in (lo, hi) or moves == BRACKET_MOVES:
                break  # (the last centre keeps its whole bracket, for the parabola)
            centre = best
        near = sorted(v for v in tried if abs(v - centre) <= spacing + 1e-12)
        if len(near) == 3:
            fit([parabola_vertex(np.array(near), np.array([tried[v].cost for v in near]))], tried[centre].phi)
        for _ in range(VALUE_STEPS):
            best = min(tried, key=lambda v: tried[v].cost)
            below = best - max((v for v in tried if v < best), default=best)
            above = min((v for v in tried if v > best), default=best) - best
            if max(below, above) <= 1e-9 * spacing:
                break
            fit([best - GOLDEN * below if below > above else best + GOLDEN * above], tried[best].phi)  # from its φ
        best = min(tried, key=lambda v: tried[v].cost)
        return best, self.complete(tried[best].phi, {name: best}, tried[best].errors)
