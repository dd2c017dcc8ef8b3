"""Which declared effect is missing: refit each candidate in the simulator and score it against a null.

The physics probe: every recorded push is replayed in the material's simulator from its recorded
start state (sim/replay.py) and compared with the recording as shapes (`sim.outline`). First the
object's properties φ are fitted per object with every effect at its default (the base). Then each
candidate effect, one at a time, is fitted as one value shared by all objects, with φ refitted per
object at every value tried (effects and properties trade off), on the first pushes of each object,
and scored by the share of the base's error it removes on the other pushes (held out). The same procedure on data with no hidden effect (the null)
gives the gain that fitting freedom alone buys; a candidate counts only when its gain clears the
null's 99th percentile, and only at a value the null's own data reject (a null recorded on the same rig,
a control, shares the rig's mismatch: a value that fits it too is the rig's, not a change). Signatures (how the outcome moves when a knob moves) tell which candidates,
or which candidate and property, the data cannot tell apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adaptigraph.discovery.fit import PhysicsFit, searched_range
from adaptigraph.discovery.replay_errors import ReplayErrors
from adaptigraph.episodes import Episode
from registry import Material

MIN_GAIN = 0.03  # a candidate must remove at least this share of the base error, whatever the null says
RANGE_END = 0.02  # of its declared range: a value fitted this close to an end is the search running out of
# range (a knob soaking up mismatch), never a confident answer (bench/bench_discovery.py, unlisted mismatch);
# one this close to its default changes nothing the simulator does, so its gain is the properties' refit
MISMATCH = 2.0  # base replay error above this multiple of the null's: the simulator cannot reproduce the data
SHARED_LEVEL = 0.95  # a candidate's value is a change from the null only where the null's held-out gain
# there is below 0 in this share of the bootstrap resamples (the upper end of its 5-95% interval)
LOO_LEVEL = 0.05  # a candidate is consistent across objects when its leave-one-object-out gain's bootstrap
# bound at this level is above 0: the value fitted on the other objects improves the left-out ones' pushes
STRATUM_RATIO = 1.5  # pushes whose speeds lie within this factor of the next slower one's share a bootstrap stratum
PROFILED = 3  # candidates given the profile search (those whose coarse grid lowers the fit cost most): a small
# effect may lower no coarse cost at the base's φ, so the best one alone is not enough (bench_discovery.py)


@dataclass(frozen=True)
class ProbeConfig:
    property_grid: int = 10  # normalized φ values tried per object, over [-extension, 1 + extension]
    effect_grid: int = 7  # values tried per candidate over its declared range (its default is added)
    extension: float = 0.2  # as in estimation: objects beyond the training range are found
    effect_extension: float = 0.2  # an effect's profile search goes this far beyond its declared range (share of
    # its width, within its bounds: `searched_range`)
    bootstrap: int = 400  # resamples of the held-out pushes for intervals and the null's percentile
    stratify: bool = False  # resample the pushes within each speed class (`speed_strata`), keeping each class's
    # count, as the protocol fixes it; unstratified, 1 in 16 resamples of 2 slow and 2 fast held-out pushes
    # holds no fast push, where a table friction shows (bench/README.md)
    null_quantile: float = 0.99  # a candidate must clear this percentile of its null gain
    confusable: float = 0.9  # |cos| of two signatures above which the data cannot tell them apart
    workers: int = 1
    seed: int = 0


@dataclass
class Candidate:
    effect: str
    value: float  # fitted value, registry units
    default: float
    gain: float  # share of the base's held-out error removed (0..1; < 0: worse)
    interval: tuple[float, float]  # bootstrap 5-95% over held-out pushes
    null_gain: float = float("nan")  # the same statistic on data without a hidden effect
    null_threshold: float = float("nan")  # the null's `null_quantile` percentile
    curve: list[tuple[float, float]] = field(default_factory=list)  # (value, mean fit error) over the grid
    refitted: bool = False  # φ refitted along the value (the profile search): the gain is beyond what φ absorbs
    samples: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # bootstrap gains
    range: tuple[float, float] = (float("nan"), float("nan"))  # the range searched, registry units (`searched_range`)
    declared: tuple[float, float] = (float("nan"), float("nan"))  # the registry's range (nan: the one searched)
    reference: list = field(default_factory=list)  # a null's: [(value, [held-out pushes] errors, m)] at every
    # value it tried (φ refitted where the profile search tried it), for `null_gain_at`
    null_at_value: float = float("nan")  # the null's held-out gain at this candidate's value
    null_at_value_interval: tuple[float, float] = (float("nan"), float("nan"))  # its bootstrap 5-95%
    loo_gain: float = float("nan")  # leave-one-object-out: the share of each object's fit-push error removed at
    # the value fitted on the other objects alone (`leave_one_out`); nan with one object
    loo_interval: tuple[float, float] = (float("nan"), float("nan"))  # its bootstrap 5-95% over fit pushes
    loo_values: list = field(default_factory=list)  # per object the value the others fitted, registry units
    bracket: tuple[float, float] = (float("nan"), float("nan"))  # the nearest values tried either side of the
    # fitted one (`value_bracket`): where the fit cost's minimum lies, the search's resolution included

    @property
    def declared_range(self) -> tuple[float, float]:
        """The registry's range (the one searched, for files written before searches went beyond it)."""
        return self.declared if all(np.isfinite(self.declared)) else self.range

    def _near(self, *points: float) -> bool:
        """The fitted value within `RANGE_END` of the declared range's width from any of `points`."""
        low, high = self.declared_range
        if not (np.isfinite(low) and np.isfinite(high)) or high <= low:
            return False
        return bool(min(abs(self.value - x) for x in points) <= RANGE_END * (high - low))

    @property
    def at_range_end(self) -> bool:
        """Fitted at an end of the range searched."""
        return self._near(*self.range)

    @property
    def searched_wider(self) -> bool:
        """The range searched is wider than the registry's (the search went beyond the declared range)."""
        return tuple(self.declared_range) != tuple(self.range)

    @property
    def beyond_declared(self) -> bool:
        """Fitted outside the registry's range (inside the wider range searched)."""
        low, high = self.declared_range
        return bool(self.value < low or self.value > high)

    @property
    def at_default(self) -> bool:
        """Fitted at its default: no effect, whatever it gains."""
        return self._near(self.default)

    @property
    def shared(self) -> bool:
        """The null's own data do not reject this value (their held-out gain there is not below 0 in
        `SHARED_LEVEL` of the resamples): a setting the null shares, not a change from it."""
        return bool(np.isfinite(self.null_at_value_interval[1]) and self.null_at_value_interval[1] >= 0)

    @property
    def consistent(self) -> bool:
        """The value the other objects fit improves each left-out object's pushes (the leave-one-object-out
        gain's 5% bootstrap bound above 0), or there is one object only: one effect all objects share, not a
        knob soaking up what differs between them."""
        return not np.isfinite(self.loo_interval[0]) or self.loo_interval[0] > 0  # (the `LOO_LEVEL` bound)

    @property
    def score(self) -> float:
        """Gain beyond the null."""
        return self.gain - (self.null_gain if np.isfinite(self.null_gain) else 0.0)

    @property
    def clears_null(self) -> bool:
        threshold = self.null_threshold if np.isfinite(self.null_threshold) else 0.0
        floor = self.null_gain if np.isfinite(self.null_gain) else 0.0
        return bool(self.gain > max(floor, MIN_GAIN) and self.interval[0] > threshold)

    def as_dict(self) -> dict:
        return {"effect": self.effect, "score": self.score, "gain": self.gain, "interval": list(self.interval),
                "value": self.value, "default": self.default, "null_gain": self.null_gain,
                "null_threshold": self.null_threshold, "clears_null": self.clears_null,
                "curve": [list(c) for c in self.curve], "refitted": self.refitted, "range": list(self.range),
                "declared": list(self.declared_range), "beyond_declared": self.beyond_declared,
                "at_range_end": self.at_range_end, "at_default": self.at_default,
                "null_at_value": self.null_at_value, "null_at_value_interval": list(self.null_at_value_interval),
                "shared": self.shared, "loo_gain": self.loo_gain, "loo_interval": list(self.loo_interval),
                "loo_values": list(self.loo_values), "consistent": self.consistent, "bracket": list(self.bracket)}


@dataclass
class Probe:
    """What the probe found on one set of episodes."""

    material: str
    properties: dict[str, dict[str, float]]  # per episode the base fit of φ, registry units
    base_error: float  # mean held-out final-state Chamfer of the base, m
    candidates: list[Candidate]  # ranked, best first
    signatures: dict[str, np.ndarray]  # knob -> unit signature vector (for the |cos| matrix)
    pushes: tuple[int, int]  # (fit, held-out) pushes
    confusable: float = 0.9
    speeds: tuple[float, ...] = ()  # m/s of every recorded push, from the tool's frames; () when not known
    held_base: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [held-out pushes] the base's errors, m
    held_strata: tuple[int, ...] = ()  # [held-out pushes] the bootstrap's speed class of each; () unstratified

    def speed_span(self) -> float:
        """Fastest over slowest recorded push speed (1 for one speed; nan when not known)."""
        moving = [v for v in self.speeds if v > 0]
        return max(moving) / min(moving) if moving else float("nan")

    def cosines(self) -> tuple[list[str], np.ndarray]:
        names = list(self.signatures)
        mat = np.array([[abs(float(self.signatures[a] @ self.signatures[b])) for b in names] for a in names])
        return names, mat

    def confused_pairs(self) -> list[tuple[str, str, float]]:
        names, mat = self.cosines()
        return [(names[i], names[j], float(mat[i, j])) for i in range(len(names)) for j in range(i + 1, len(names))
                if mat[i, j] > self.confusable]


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def candidate_effects(material: Material) -> list[str]:
    """The effects a diagnosis tries: every one the material declares but those declared invisible."""
    return [n for n, e in material.effects.items() if not e.invisible]


def probe(material: Material, episodes: list[Episode], config: ProbeConfig = ProbeConfig(),
          candidates: list[str] | None = None, progress=None, reference: bool = False) -> Probe:
    """Fit the base and every candidate effect on `episodes`; rank candidates by held-out gain (no null yet).

    Args:
        candidates: effect names to try (default: every effect the material declares, but those it
            declares invisible: no interaction brings them out).
        progress: optional callable(str) told what is being simulated.
        reference: a probe meant as a null: each candidate that can be the answer also keeps its held-out
            errors at every value tried (`Candidate.reference`; ~20% more replays), so that a diagnosis can
            ask whether the null's data accept a measured value (`Candidate.shared`).
    """
    names = candidate_effects(material) if candidates is None else candidates
    for n in names:
        material.check_effects({n: material.effects[n].default})
    from sim.replay import Replays, tool_motion

    for e in episodes:  # every push one the scenes can replay (UnsupportedPush, naming it), before any replay
        for k, p in enumerate(e.pushes):
            tool_motion(p, f"episode {e.name!r}, push {k}")

    from threadpoolctl import threadpool_limits

    # one BLAS thread: the outlines' small eigenproblems ran 6x slower with threads spinning beside the replays
    with threadpool_limits(limits=1, user_api="blas"), Replays(material, config.workers) as replays:
        return _probe(material, episodes, config, names, ReplayErrors(replays, episodes, material), progress,
                      reference)


def _probe(material: Material, episodes: list[Episode], config: ProbeConfig, names: list[str],
           errors: ReplayErrors, progress, reference: bool = False) -> Probe:
    fit = PhysicsFit(material, errors, np.linspace(-config.extension, 1 + config.extension, config.property_grid),
                     progress, effect_extension=config.effect_extension)
    props, grid, step, fit_mask, held_mask = fit.props, fit.grid, fit.step, fit.fit_mask, fit.held_mask

    # base: φ per object, every effect at its default
    fit.say(f"base: {', '.join(p for p, _ in props)} on {len(episodes)} object(s)")
    phi, grid_replays = fit.fit_properties(np.full((len(episodes), len(props)), 0.5))
    push_start = np.concatenate([[0], np.cumsum([len(e.pushes) for e in episodes])])
    signatures = {}
    for d, (prop, _) in enumerate(props):
        finals_grid = grid_replays[d]
        # the property's signature: the outcome's change per unit φ around each object's fit
        upper = np.clip(np.searchsorted(grid, phi[:, d]), 1, len(grid) - 1)
        sig = [(finals_grid[upper[e]][k] - finals_grid[upper[e] - 1][k]).ravel() / step
               for e in range(len(episodes)) for k in range(push_start[e], push_start[e + 1]) if fit_mask[k]]
        signatures[prop] = _unit(np.concatenate(sig))

    # the base refined by the same search the candidates' refits use, so that a candidate's gain is its
    # effect's and not a better φ search's
    phi = fit.local_fits(phi, None, [None])[0].phi
    _, (base,) = fit.run([[fit.params(p) for p in phi]], every=True)

    results = []
    from sim.replay import tool_motion

    speeds = tuple(round(tool_motion(p)[2], 4) for e in episodes for p in e.pushes)
    rng = np.random.default_rng(config.seed)
    held, fitted = np.flatnonzero(held_mask), np.flatnonzero(fit_mask)
    strata = speed_strata(speeds) if config.stratify else None  # every recorded push's speed class
    held_strata = None if strata is None else strata[held]
    draws = resamples(rng, len(held), config.bootstrap, held_strata)
    fit_draws = resamples(rng, len(fitted), config.bootstrap, None if strata is None else strata[fitted])
    coarse = {}
    for name in names:
        effect = material.effects[name]
        values = np.unique(np.concatenate([np.linspace(*effect.range, config.effect_grid), [effect.default]]))
        fit.say(f"candidate {name}: {len(values)} values")
        finals, errors_ = fit.run([[fit.params(p, {name: v}) for p in phi] for v in values])
        coarse[name] = (values, finals, errors_, np.array([err[fit_mask].mean() for err in errors_]))
    # the candidates whose coarse grid lowers the fit cost most get the profile search (φ refitted along the
    # value), the others their coarse best: the search costs ~3 coarse grids a candidate
    drop = {n: c[3][int(np.flatnonzero(c[0] == material.effects[n].default)[0])] - c[3].min() for n, c in coarse.items()}
    # ... among the effects that can be the answer: one declared absorbed by a property never is, and took
    # the slot of the true effect, left at its default with a gain of 0 (3 of the protocol's 4 misses)
    answerable = [n for n in drop if not material.effects[n].absorbed_by]
    profiled = set(sorted(answerable, key=lambda n: -drop[n])[:PROFILED])
    for name in names:
        effect = material.effects[name]
        values, finals, errors_, fit_cost = coarse[name]
        trials = {}
        if name in profiled:
            best, at_best = fit.profile_search(name, values, fit_cost, phi, errors_, trials)
        else:
            best = float(values[int(np.argmin(fit_cost))])
            at_best = fit.complete(phi, {name: best}, errors_[int(np.argmin(fit_cost))])
        gains = base[held] - at_best[held]
        total = base[held].sum()
        boot = (gains[draws].sum(axis=1) / base[held][draws].sum(axis=1))
        tried = {v: err for v, (_, err) in _tried(values, phi, errors_, trials).items()}
        tried[float(effect.default)] = base  # (φ refitted at the default as at every value searched)
        loo = leave_one_out(base, tried, fit_mask, fit.owner, fit_draws)
        searched = searched_range(effect, config.effect_extension if name in profiled else 0.0)
        results.append(Candidate(name, best, effect.default, float(gains.sum() / total),
                                 (float(np.quantile(boot, 0.05)), float(np.quantile(boot, 0.95))),
                                 curve=[(float(v), float(c)) for v, c in zip(values, fit_cost)], samples=boot,
                                 refitted=name in profiled,
                                 range=searched, bracket=value_bracket(best, tried, *searched),
                                 declared=tuple(map(float, effect.range)),
                                 reference=_reference(fit, name, values, phi, errors_, trials)
                                 if reference and name in answerable else [],
                                 loo_gain=loo[0], loo_interval=loo[1], loo_values=loo[2]))
        # signature: change of the outcome per unit of the effect's range around its default
        i = int(np.searchsorted(values, effect.default))
        a, b = (i - 1, i) if i > 0 else (0, 1)
        width = (values[b] - values[a]) / max(effect.range[1] - effect.range[0], 1e-12)
        signatures[name] = _unit(np.concatenate([(finals[b][k] - finals[a][k]).ravel() / width
                                                 for k in np.flatnonzero(fit_mask)]))
    results.sort(key=lambda c: -c.gain)
    properties = dict(zip((e.name for e in episodes), fit.properties(phi)))
    return Probe(material.name, properties, float(base[held].mean()), results, signatures,
                 (int(fit_mask.sum()), int(held_mask.sum())), config.confusable, speeds, base[held],
                 () if held_strata is None else tuple(int(k) for k in held_strata))


def speed_strata(speeds) -> np.ndarray:
    """[pushes] the speed class of each push: in order of speed, a push more than `STRATUM_RATIO` times faster
    than the next slower one starts a new class (0.1 and 0.5 m/s: two; 0.10 and 0.12: one)."""
    v = np.asarray(speeds, float)
    order = np.argsort(v, kind="stable")
    strata = np.zeros(len(v), int)
    k = 0
    for a, b in zip(order[:-1], order[1:]):
        k += int(v[b] > STRATUM_RATIO * max(v[a], 1e-12))
        strata[b] = k
    return strata


def resamples(rng: np.random.Generator, n: int, bootstrap: int, strata: np.ndarray | None = None) -> np.ndarray:
    """[bootstrap, n] indices of n items drawn with replacement: from all of them (`strata` None), or each
    stratum's positions from that stratum's items, so every resample holds each stratum's count."""
    if strata is None:
        return rng.integers(0, n, size=(bootstrap, n))
    out = np.empty((bootstrap, n), dtype=np.int64)
    for k in np.unique(strata):
        members = np.flatnonzero(strata == k)
        out[:, members] = members[rng.integers(0, len(members), size=(bootstrap, len(members)))]
    return out


def value_bracket(value: float, tried, low: float, high: float) -> tuple[float, float]:
    """The nearest values `tried` below and above the fitted `value` (the searched range's end where none
    was): if the fit cost has one minimum there, it lies between them. This is the value's resolution,
    the search's own bias included (a slippery table fitted at a coarse grid point, a damping between
    the golden-section steps), not a sampling interval: a bootstrap of the pushes moves the fitted value
    only among the values tried (docs/discovery.md)."""
    below = [v for v in tried if v < value]
    above = [v for v in tried if v > value]
    return (float(max(below)) if below else float(low), float(min(above)) if above else float(high))


def leave_one_out(base: np.ndarray, tried: dict[float, np.ndarray], fit_mask: np.ndarray, owner: np.ndarray,
                  draws: np.ndarray) -> tuple[float, tuple[float, float], list[float]]:
    """Whether one value of an effect serves every object: per object, the value among those `tried`
    (value -> [pushes] errors, each object's φ fitted at it on its fit pushes) with the lowest fit cost on
    the other objects, and the share of that object's fit-push error (`base`: every effect at its default)
    removed there. A missing effect all objects share gains on each left-out object about as it does
    in-sample; a knob soaking up what differs between objects (one rope's mismatch looking like drag, the
    other's not) loses on the objects that did not choose it.

    Returns the pooled gain, its bootstrap 5-95% interval over fit pushes (`draws`: [resamples, fit
    pushes] indices into the fit pushes) and per object the value chosen; nan with one object."""
    objects = int(owner.max()) + 1 if len(owner) else 0
    if objects < 2 or not tried:
        return float("nan"), (float("nan"), float("nan")), []
    values = sorted(tried)
    errors = np.array([tried[v] for v in values])  # [values, pushes]
    gains, chosen = np.zeros(len(base)), []
    for o in range(objects):
        others, mine = fit_mask & (owner != o), fit_mask & (owner == o)
        at = int(np.argmin(errors[:, others].mean(axis=1)))
        chosen.append(float(values[at]))
        gains[mine] = base[mine] - errors[at, mine]
    k = np.flatnonzero(fit_mask)
    g, b = gains[k], base[k]
    boot = g[draws].sum(axis=1) / b[draws].sum(axis=1)
    return (float(g.sum() / b.sum()), (float(np.quantile(boot, LOO_LEVEL)), float(np.quantile(boot, 1 - LOO_LEVEL))),
            chosen)


def _tried(values: np.ndarray, phi: np.ndarray, coarse_errors: list[np.ndarray], trials: dict) -> dict:
    """Every value of an effect tried -> (φ [E, P], [pushes] errors on the fit pushes): the profile search's
    (φ refitted) over the span it searched, the coarse grid's (the base's φ) beyond it: a coarse value
    between refitted ones, at the base's φ, would put a spike into the curve."""
    spacing = float(np.diff(values).max())
    lo, hi = (min(trials) - 1e-9 * spacing, max(trials) + 1e-9 * spacing) if trials else (np.inf, -np.inf)
    points = {float(v): (phi, err) for v, err in zip(values, coarse_errors) if not lo <= v <= hi}
    points.update({float(v): (f.phi, f.errors) for v, f in trials.items()})
    return points


def _reference(fit: PhysicsFit, name: str, values: np.ndarray, phi: np.ndarray, coarse_errors: list[np.ndarray],
               trials: dict) -> list:
    """[(value, [held-out pushes] errors)] of effect `name` at every value tried (`_tried`)."""
    points = _tried(values, phi, coarse_errors, trials)
    order = sorted(points)
    _, held = fit.errors.run([[fit.params(row, {name: v}) for row in points[v][0]] for v in order], fit.held_mask)
    return [(v, err[fit.held_mask].tolist()) for v, err in zip(order, held)]


def null_gain_at(null: Probe, reference: list, value: float, draws: np.ndarray) -> tuple[float, np.ndarray]:
    """The null's held-out gain (share of its base error removed) at `value` of an effect, its errors
    interpolated per push between the values it tried (`reference`; beyond them the nearest one's, a
    bound in the null's favour: a value further from the null's best only raises its error), and the same on each resample of its
    held-out pushes (`draws`: [resamples, held-out pushes] indices)."""
    tried = np.array([v for v, _ in reference])
    errors = np.array([e for _, e in reference])  # [values, held-out pushes]
    at = np.array([np.interp(value, tried, errors[:, h]) for h in range(errors.shape[1])])
    base = np.asarray(null.held_base)
    gains = base - at
    return float(gains.sum() / base.sum()), gains[draws].sum(axis=1) / base[draws].sum(axis=1)


def calibrate(result: Probe, null: Probe, quantile: float = 0.99, bootstrap: int = ProbeConfig.bootstrap,
              seed: int = 0) -> Probe:
    """Attach each candidate's null gain and threshold (the `quantile` of its bootstrap distribution on
    `null`, a probe of data without a hidden effect) and, where the null kept its held-out errors along the
    effect's values (`probe(..., reference=True)`), the null's gain at the candidate's value with its
    bootstrap interval; then rank by gain beyond the null."""
    by_name = {c.effect: c for c in null.candidates}
    held = len(null.held_base)
    strata = np.array(null.held_strata) if len(null.held_strata) == held and held else None  # as the null's own
    draws = resamples(np.random.default_rng(seed), held, bootstrap, strata) if held else None
    for c in result.candidates:
        n = by_name.get(c.effect)
        if n is not None:
            c.null_gain = n.gain
            c.null_threshold = float(np.quantile(n.samples, quantile)) if len(n.samples) else n.gain
            if n.reference and draws is not None:
                c.null_at_value, samples = null_gain_at(null, n.reference, c.value, draws)
                c.null_at_value_interval = (float(np.quantile(samples, 1 - SHARED_LEVEL)),
                                            float(np.quantile(samples, SHARED_LEVEL)))
    result.candidates.sort(key=lambda c: -c.score)
    return result


def absorbed(result: Probe, properties) -> set[str]:
    """Candidates these data cannot tell from a fitted property (|cos| of signatures above the limit) and
    scored at the base's φ: the property's fit would take up whatever they explain, so a gain of theirs
    is noise. A candidate scored with φ refitted along its value (the profile search) keeps its gain:
    that is what the property could not absorb (the signatures are local, at the default)."""
    refitted = {c.effect for c in result.candidates if c.refitted}
    return {b if a in properties else a for a, b, _ in result.confused_pairs()
            if (a in properties) != (b in properties)} - refitted


def answer(result: Probe, properties=(), declared_absorbed=(), speed_needs=None) -> str:
    """The best candidate clearing its null, not confounded with a property (in these data, or declared
    so in the registry: `declared_absorbed`), not fitted at an end of its range or at its default, not
    indistinguishable in these data from another candidate that clears its null too, and not one of a
    pair that only pushes at more different speeds than these data hold would separate (`speed_needs`:
    {effect: the registry's `separated_by_speeds`}); or "none"."""
    return _verdict(result, properties, declared_absorbed, speed_needs)[0]


def _verdict(result: Probe, properties=(), declared_absorbed=(), speed_needs=None) -> tuple[str, str, list[str]]:
    """(answer, verdict, reasons): the answer and, in words, why no confident answer when there is none."""
    skip = absorbed(result, set(properties)) | set(declared_absorbed)
    clearing = [c for c in result.candidates if c.clears_null and c.effect not in skip]
    reasons = [f"{c.effect} fitted at {c.value:.3g}, the end of the range searched [{c.range[0]:.3g}, {c.range[1]:.3g}]"
               f"{_declared_note(c)}: the search ran out of range, as a knob soaking up mismatch does"
               for c in clearing if c.at_range_end]
    reasons += [f"{c.effect} fitted at {c.value:.3g}, at its default {c.default:g}: it changes nothing, so its gain "
                f"is the refit of the properties" for c in clearing if c.at_default and not c.at_range_end]
    reasons += [f"{c.effect} fitted at {c.value:.3g}, a value the null's data accept too (their held-out gain there "
                f"{c.null_at_value:+.1%}, 5-95% [{c.null_at_value_interval[0]:+.1%}, {c.null_at_value_interval[1]:+.1%}]): "
                f"shared with the null (a control on the same rig: the rig's), not a change from it"
                for c in clearing if c.shared and not (c.at_range_end or c.at_default)]
    reasons += [f"{c.effect} fitted at {c.value:.3g}, but the value the other objects fit does not improve each "
                f"left-out object's pushes (leave-one-object-out gain {c.loo_gain:+.1%}, 5-95% "
                f"[{c.loo_interval[0]:+.1%}, {c.loo_interval[1]:+.1%}]; values {', '.join(f'{v:.3g}' for v in c.loo_values)}): "
                f"a knob soaking up what differs between the objects, not one effect they share"
                for c in clearing if not c.consistent and not (c.at_range_end or c.at_default or c.shared)]
    clearing = [c for c in clearing if not (c.at_range_end or c.at_default or c.shared or not c.consistent)]
    if clearing:
        best = clearing[0]
        confused = {b if a == best.effect else a for a, b, _ in result.confused_pairs() if best.effect in (a, b)}
        rivals = [c.effect for c in clearing[1:] if c.effect in confused and not _clearly_better(best, c)]
        if rivals:
            return "none", f"inseparable: {' or '.join([best.effect, *rivals])}", reasons + [
                f"{best.effect} and {', '.join(rivals)} both clear their nulls, move these recordings alike "
                f"(|cos| of signatures > {result.confusable:g}) and neither explains clearly more: an interaction "
                f"these data lack would separate them"]
        above = [c for c in result.candidates if c.gain > best.gain and c.effect not in skip
                 and all(c is not x for x in clearing)]
        if above:
            return "none", "", reasons + [
                f"{c.effect} explains more of the error than {best.effect} ({c.gain:.0%} against {best.gain:.0%}) "
                f"but is no confident answer ({_why_not(c)}): {best.effect} may be taking up part of the same "
                f"mismatch" for c in above]
        slow = _speed_rivals(result, best.effect, speed_needs or {})
        if slow:
            need = max((speed_needs or {})[n] for n in [best.effect, *slow])
            return "none", f"inseparable: {' or '.join([best.effect, *slow])}", reasons + [
                f"{best.effect} and {', '.join(slow)} are told apart by pushes at speeds spanning x{need:g} "
                f"(the registry's separated_by_speeds); these recordings span x{result.speed_span():.2g} "
                f"({min(result.speeds):.3g}-{max(result.speeds):.3g} m/s): push faster and slower"]
        beyond = (f", fitted at {best.value:.3g}, beyond its declared range [{best.declared_range[0]:g}, "
                  f"{best.declared_range[1]:g}]"
                  if best.beyond_declared else "")
        return best.effect, f"missing effect: {best.effect}{beyond}", reasons
    return "none", "", reasons


def _declared_note(c: Candidate) -> str:
    """", declared [lo, hi]" where the range searched is wider than the registry's."""
    low, high = c.declared_range
    return f" (declared [{low:g}, {high:g}])" if c.searched_wider else ""


def _why_not(c: Candidate) -> str:
    """Why a candidate is no confident answer, in words."""
    if c.at_range_end:
        return f"fitted at {c.value:.3g}, the end of its range"
    if c.at_default:
        return f"fitted at {c.value:.3g}, at its default"
    if c.clears_null and c.shared:
        return f"fitted at {c.value:.3g}, a value the null's data accept too"
    if c.clears_null and not c.consistent:
        return f"fitted at {c.value:.3g}, a value the other objects' pushes do not share"
    return "its gain does not clear its null"


def _speed_rivals(result: Probe, effect: str, speed_needs: dict[str, float]) -> list[str]:
    """The other probed effects that only pushes at more different speeds than these recordings hold
    would tell from `effect` (both declare `separated_by_speeds`); [] when the speeds are not known."""
    if effect not in speed_needs or not np.isfinite(result.speed_span()):
        return []
    return [c.effect for c in result.candidates if c.effect != effect and c.effect in speed_needs
            and result.speed_span() < max(speed_needs[effect], speed_needs[c.effect])]


def _clearly_better(a: Candidate, b: Candidate) -> bool:
    """`a` removes more of the held-out error than `b` in 95% of the bootstrap resamples (the same
    resamples for every candidate of a probe: paired), or, without resamples, their intervals are apart."""
    if len(a.samples) and len(a.samples) == len(b.samples):
        return bool(np.quantile(a.samples - b.samples, 0.05) > 0)
    return a.interval[0] > b.interval[1]


def unexplained(result: Probe, null: Probe | None, effect: str) -> dict:
    """How much of the base replay error the answer leaves (all of it when "none"): mm, share of the base
    error, and the null's base error (what replays of data the simulator reproduces leave)."""
    gain = next((c.gain for c in result.candidates if c.effect == effect), 0.0) if effect != "none" else 0.0
    left = result.base_error * (1.0 - max(gain, 0.0))
    null_error = null.base_error if null is not None else float("nan")
    return {"mm": 1e3 * left, "share": 1.0 - max(gain, 0.0), "base_mm": 1e3 * result.base_error,
            "null_mm": 1e3 * null_error, "ratio_to_null": left / null_error if null_error > 0 else float("nan")}


@dataclass
class Diagnosis:
    answer: str  # effect name or "none"
    probe: Probe
    confusions: list[dict]  # {a, b, cos, separate_by}
    verdict: str = ""  # in words: the missing effect, "nothing is missing", model mismatch, inseparable
    unexplained: dict = field(default_factory=dict)  # see `unexplained`
    reasons: list[str] = field(default_factory=list)  # why a candidate that cleared its null is not the answer

    def ranking(self) -> list[dict]:
        """Every candidate as JSON, best first (`Candidate.as_dict` without the coarse curve)."""
        return [{k: v for k, v in c.as_dict().items() if k != "curve"} for c in self.probe.candidates]


def diagnose(material: Material, episodes: list[Episode], null: Probe, config: ProbeConfig = ProbeConfig(),
             candidates: list[str] | None = None, progress=None) -> Diagnosis:
    """Probe `episodes`, calibrate against `null` (a probe of data without a missing effect), answer, and
    say which knobs these data cannot tell apart and what interaction would."""
    return judge(material, probe(material, episodes, config, candidates, progress), null, config.null_quantile)


def judge(material: Material, measured: Probe, null: Probe, quantile: float = ProbeConfig.null_quantile) -> Diagnosis:
    """The diagnosis of a probe of the measurements against a null: the probe does not depend on the null,
    so one probe serves every null (simulated objects, a control recording)."""
    result = calibrate(measured, null, quantile)
    confusions = []
    for a, b, cos in result.confused_pairs():
        hints = [f"{n}: {material.effects[n].separated_by}" for n in (a, b)
                 if n in material.effects and material.effects[n].separated_by]
        confusions.append({"a": a, "b": b, "cos": cos, "separate_by": "; ".join(hints) or "no declared interaction"})
    # effects the registry declares absorbed by a property: reported whatever these data show
    declared = {n: e.absorbed_by for n, e in material.effects.items()
                if e.absorbed_by and n in {c.effect for c in result.candidates}}
    for name, prop in declared.items():
        if not any({c["a"], c["b"]} == {name, prop} for c in confusions):
            sig = result.signatures
            cos = abs(float(sig[name] @ sig[prop])) if name in sig and prop in sig else float("nan")
            confusions.append({"a": prop, "b": name, "cos": cos, "separate_by": f"{name}: {material.effects[name].separated_by}"
                               if material.effects[name].separated_by else "no interaction (declared absorbed)"})
    speed_needs = {n: e.separated_by_speeds for n, e in material.effects.items() if e.separated_by_speeds}
    found, verdict, reasons = _verdict(result, material.properties, declared, speed_needs)
    left = unexplained(result, null, found)
    if not verdict:
        mismatch = left["ratio_to_null"] > MISMATCH
        verdict = "model mismatch that no declared effect explains" if mismatch or reasons else "nothing is missing"
    return Diagnosis(found, result, confusions, verdict, left, reasons)


def probe_to_dict(p: Probe) -> dict:
    return {"material": p.material, "properties": p.properties, "base_error": p.base_error, "pushes": list(p.pushes),
            "confusable": p.confusable, "speeds": list(p.speeds), "held_base": np.asarray(p.held_base).tolist(),
            "held_strata": list(p.held_strata),
            "signatures": {k: v.tolist() for k, v in p.signatures.items()},
            "candidates": [{**{k: v for k, v in c.__dict__.items() if k != "samples"}, "samples": c.samples.tolist()}
                           for c in p.candidates]}


def probe_from_dict(d: dict) -> Probe:
    candidates = [Candidate(**{**c, "interval": tuple(c["interval"]), "curve": [tuple(x) for x in c["curve"]],
                               "samples": np.asarray(c["samples"]),
                               "range": tuple(c.get("range", (float("nan"), float("nan")))),
                               "declared": tuple(c.get("declared", (float("nan"), float("nan")))),
                               "reference": [(v, list(e)) for v, e in c.get("reference", [])],
                               "null_at_value_interval": tuple(c.get("null_at_value_interval", (float("nan"),) * 2)),
                               "loo_interval": tuple(c.get("loo_interval", (float("nan"),) * 2)),
                               "bracket": tuple(c.get("bracket", (float("nan"),) * 2))})
                  for c in d["candidates"]]
    return Probe(d["material"], d["properties"], d["base_error"], candidates,
                 {k: np.asarray(v) for k, v in d["signatures"].items()}, tuple(d["pushes"]), d["confusable"],
                 tuple(d.get("speeds", ())), np.asarray(d.get("held_base", []), dtype=float),
                 tuple(int(k) for k in d.get("held_strata", ())))
