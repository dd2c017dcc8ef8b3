"""Which declared effect is missing: refit each candidate in the simulator and score it against a null.

The physics probe: every recorded push is replayed in the material's simulator from its recorded
start state (sim/replay.py) and compared with the recording as shapes (`sim.outline`). First the
object's properties φ are fitted per object with every effect at its default (the base). Then each
candidate effect, one at a time, is fitted as one value shared by all objects, with φ refitted per
object at every value tried (effects and properties trade off), on the first pushes of each object,
and scored by the share of the base's error it removes on the other pushes (held out). The same procedure on data with no hidden effect (the null)
gives the gain that fitting freedom alone buys; a candidate counts only when its gain clears the
null's 99th percentile. Signatures (how the outcome moves when a knob moves) tell which candidates,
or which candidate and property, the data cannot tell apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from adaptigraph.episodes import Episode
from adaptigraph.metrics import chamfer
from registry import Material
from registry.schema import from_unit

MIN_GAIN = 0.03  # a candidate must remove at least this share of the base error, whatever the null says
PROPERTY_HALVINGS = 4  # after the grid, each object's property value is refined to 1/16 of a grid step
REFIT_HALVINGS = 3  # a refit from a nearby φ: steps of 1, 1/2 and 1/4 of a grid step either side
PROFILED = 2  # candidates given the profile search, those whose coarse grid lowers the fit cost most
BRACKET_MOVES = 2  # times a candidate's bracket of three values may move towards a better end
FRAMES = 6  # recorded frames per push a replay is compared at (the pushing phase too, not only the end)


@dataclass(frozen=True)
class ProbeConfig:
    property_grid: int = 10  # normalized φ values tried per object, over [-extension, 1 + extension]
    effect_grid: int = 7  # values tried per candidate over its declared range (its default is added)
    extension: float = 0.2  # as in estimation: objects beyond the training range are found
    bootstrap: int = 400  # resamples of the held-out pushes for intervals and the null's percentile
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
    samples: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # bootstrap gains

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
                "curve": [list(c) for c in self.curve]}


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

    def cosines(self) -> tuple[list[str], np.ndarray]:
        names = list(self.signatures)
        mat = np.array([[abs(float(self.signatures[a] @ self.signatures[b])) for b in names] for a in names])
        return names, mat

    def confused_pairs(self) -> list[tuple[str, str, float]]:
        names, mat = self.cosines()
        return [(names[i], names[j], float(mat[i, j])) for i in range(len(names)) for j in range(i + 1, len(names))
                if mat[i, j] > self.confusable]


def _cd(pred: np.ndarray, truth: np.ndarray) -> float:
    return float(chamfer(torch.from_numpy(np.asarray(pred, np.float64)), torch.from_numpy(np.asarray(truth, np.float64))))


def check_frames(push) -> np.ndarray:
    """The frames a replay is compared at: `FRAMES` evenly spaced through the push, the last included."""
    t = len(push.time)
    return np.unique(np.linspace(0, t - 1, FRAMES + 1).round().astype(np.int64)[1:])


class _Replayer:
    """Errors of parameter settings on every push: the mean over the check frames of the Chamfer between
    the simulated and the recorded object's outlines (shapes, whatever points sampled them), in batches."""

    def __init__(self, replays, episodes: list[Episode], material: Material):
        from sim import outline

        self.replays, self.episodes, self.material = replays, episodes, material
        self.split = [max(1, len(e.pushes) // 2) for e in episodes]
        self.frames = [[check_frames(p) for p in e.pushes] for e in episodes]
        self.recorded = [[[outline(material, p.object[f]) for f in frames] for p, frames in zip(e.pushes, per_push)]
                         for e, per_push in zip(episodes, self.frames)]

    def run(self, settings: list[list[dict[str, float]]]) -> tuple[list[list[np.ndarray]], list[np.ndarray]]:
        """settings[s][e]: the parameters of object e in setting s -> per setting: per push the simulated
        states at the check frames, and [pushes] errors (m)."""
        jobs, index = [], []
        for s, per_episode in enumerate(settings):
            for e, (episode, params) in enumerate(zip(self.episodes, per_episode)):
                for k, push in enumerate(episode.pushes):
                    jobs.append((push, params, episode.tool_radius, self.frames[e][k]))
                    index.append((s, e, k))
        results = self.replays.run(jobs, shapes=True)
        out_states = [[] for _ in settings]
        out_errors = [[] for _ in settings]
        for (s, e, k), (sim, shapes) in zip(index, results):
            out_states[s].append(sim)
            out_errors[s].append(np.mean([_cd(a, b) for a, b in zip(shapes, self.recorded[e][k])]))
        return out_states, [np.asarray(x) for x in out_errors]

    def masks(self) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks over the flattened pushes: fit and held-out (in-sample when an object has one push)."""
        fit, held = [], []
        for episode, n_fit in zip(self.episodes, self.split):
            for k in range(len(episode.pushes)):
                fit.append(k < n_fit)
                held.append(k >= n_fit or len(episode.pushes) == 1)
        return np.array(fit), np.array(held)

    def episode_of(self) -> np.ndarray:
        return np.concatenate([np.full(len(e.pushes), i) for i, e in enumerate(self.episodes)])


def _refine(values: np.ndarray, costs: np.ndarray) -> float:
    """The vertex of the parabola through the best grid point and its neighbours (the point at an edge)."""
    i = int(np.argmin(costs))
    if i == 0 or i == len(values) - 1:
        return float(values[i])
    x, y = values[i - 1:i + 2], costs[i - 1:i + 2]
    denom = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
    a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / denom
    b = (x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])) / denom
    return float(np.clip(-b / (2 * a), x[0], x[2])) if a > 0 else float(values[i])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def probe(material: Material, episodes: list[Episode], config: ProbeConfig = ProbeConfig(),
          candidates: list[str] | None = None, progress=None) -> Probe:
    """Fit the base and every candidate effect on `episodes`; rank candidates by held-out gain (no null yet).

    Args:
        candidates: effect names to try (default: every effect the material declares).
        progress: optional callable(str) told what is being simulated.
    """
    names = list(material.effects) if candidates is None else candidates
    for n in names:
        material.check_effects({n: material.effects[n].default})
    from sim.replay import Replays

    from threadpoolctl import threadpool_limits

    # one BLAS thread: the outlines' small eigenproblems ran 6x slower with threads spinning beside the replays
    with threadpool_limits(limits=1, user_api="blas"), Replays(material, config.workers) as replays:
        return _probe(material, episodes, config, names, _Replayer(replays, episodes, material), progress)


def _probe(material, episodes, config, names, rep, progress) -> Probe:
    props = list(material.properties.items())
    fit_mask, held_mask = rep.masks()
    owner = rep.episode_of()
    say = progress or (lambda _msg: None)

    def params(phi_unit: np.ndarray, effects: dict[str, float] | None = None) -> dict[str, float]:
        values = {name: float(np.clip(from_unit(u, q.range[0], q.range[1], q.sampling == "log_uniform"), *q.bounds))
                  for (name, q), u in zip(props, phi_unit)}
        return material.physical_parameters(values, effects)

    grid = np.linspace(-config.extension, 1 + config.extension, config.property_grid)
    step = grid[1] - grid[0]

    def per_object(err: np.ndarray) -> np.ndarray:
        """[E] each object's mean error on its fit pushes."""
        return np.array([err[(owner == e) & fit_mask].mean() for e in range(len(episodes))])

    def pattern_search(phis, effects, costs, errs, first: float, halvings: int) -> None:
        """Move each lane's per-object φ by ± first / 2^r (r < `halvings`) wherever its fit cost falls,
        property by property; every lane and both sides run in one batch of replays. A lane is one effect
        setting (`effects[lane]`); phis [E, P], costs [E] and errs [pushes] are updated in place."""
        for d in range(len(props)):
            for r in range(halvings):
                trials, settings = [], []
                for lane, phi_l in enumerate(phis):
                    for side in (-1.0, 1.0):
                        t = phi_l.copy()
                        t[:, d] = np.clip(phi_l[:, d] + side * first / 2 ** r, grid[0], grid[-1])
                        trials.append((lane, t))
                        settings.append([params(row, effects[lane]) for row in t])
                _, errors = rep.run(settings)
                for (lane, t), err in zip(trials, errors):
                    c = per_object(err)
                    for e in np.flatnonzero(c < costs[lane]):
                        phis[lane][e, d], costs[lane][e] = t[e, d], c[e]
                        errs[lane][owner == e] = err[owner == e]

    def fit_properties(start: np.ndarray, effects: dict[str, float] | None = None):
        """[E, P] φ per object, one property after the other (the others held) on the grid, then refined,
        with `effects`; and per property the grid's replays."""
        phi, replays = start.copy(), []
        for d in range(len(props)):
            settings = []
            for g in grid:
                trial = phi.copy()
                trial[:, d] = g
                settings.append([params(row, effects) for row in trial])
            finals_grid, errors_grid = rep.run(settings)
            costs = np.array([per_object(err) for err in errors_grid])  # [grid, E]
            phi[:, d], best = grid[np.argmin(costs, axis=0)], costs.min(axis=0)
            replays.append(finals_grid)
        errs = np.zeros(len(owner))
        # the landscape is sharp (one grid step moved a replay by 5 mm): halve the step around each
        # object's best, `PROPERTY_HALVINGS` times (best is each object's cost at its grid value)
        best = per_object(rep.run([[params(row, effects) for row in phi]])[1][0]) if len(props) > 1 else best
        pattern_search([phi], [effects], [best], [errs], step / 2, PROPERTY_HALVINGS)
        return phi, replays

    # base: φ per object, every effect at its default
    say(f"base: {', '.join(p for p, _ in props)} on {len(episodes)} object(s)")
    phi, grid_replays = fit_properties(np.full((len(episodes), len(props)), 0.5))
    offsets_ = np.concatenate([[0], np.cumsum([len(e.pushes) for e in episodes])])
    signatures = {}
    for d, (prop, _) in enumerate(props):
        finals_grid = grid_replays[d]
        # the property's signature: the outcome's change per unit φ around each object's fit
        upper = np.clip(np.searchsorted(grid, phi[:, d]), 1, len(grid) - 1)
        sig = [(finals_grid[upper[e]][k] - finals_grid[upper[e] - 1][k]).ravel() / step
               for e in range(len(episodes)) for k in range(offsets_[e], offsets_[e + 1]) if fit_mask[k]]
        signatures[prop] = _unit(np.concatenate(sig))

    def local_fits(start: np.ndarray, name: str, values: list[float]) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Per value of effect `name`: φ per object from `start` by pattern search (a grid step either side,
        halved `REFIT_HALVINGS` - 1 times), all values in the same batches: (mean fit cost, [pushes]
        errors at each object's φ, [E, P] φ)."""
        effects = [{name: v} if name is not None else None for v in values]
        _, errors = rep.run([[params(row, eff) for row in start] for eff in effects])
        phis, errs = [start.copy() for _ in values], [err.copy() for err in errors]
        costs = [per_object(err) for err in errs]
        pattern_search(phis, effects, costs, errs, step, REFIT_HALVINGS)
        return [(float(err[fit_mask].mean()), err, phi_v) for err, phi_v in zip(errs, phis)]

    def profile_search(name: str, values: np.ndarray, coarse: np.ndarray):
        """The effect's value minimizing the fit cost with each object's φ refitted at every value tried
        (properties and effects trade off: a hidden tilt is partly fitted as stiffness by the base).
        Starts from the best three of the coarse grid (at the base's φ), moves the bracket while its end
        is best, then tries the parabola's vertex. Returns (value, [pushes] errors)."""
        say(f"candidate {name}: {', '.join(p for p, _ in props)} refitted along the value")
        lo, hi = material.effects[name].range
        spacing = values[1] - values[0]
        tried: dict[float, tuple[float, np.ndarray, np.ndarray]] = {}

        def fit(vs, start: np.ndarray) -> None:
            new = sorted({float(np.clip(v, lo, hi)) for v in vs} - set(tried))
            for v, result in zip(new, local_fits(start, name, new) if new else []):
                tried[v] = result

        centre = float(values[int(np.argmin(coarse))])
        for _ in range(1 + BRACKET_MOVES):
            fit((centre - spacing, centre, centre + spacing), phi)
            near = sorted(v for v in tried if abs(v - centre) <= spacing + 1e-12)
            best = min(near, key=lambda v: tried[v][0])
            if best == centre or best in (lo, hi):
                break
            centre = best
        near = sorted(v for v in tried if abs(v - centre) <= spacing + 1e-12)
        if len(near) == 3:
            fit([_refine(np.array(near), np.array([tried[v][0] for v in near]))], tried[centre][2])
        best = min(tried, key=lambda v: tried[v][0])
        return best, tried[best][1]

    # the base refined by the same search the candidates' refits use, so that a candidate's gain is its
    # effect's and not a better φ search's
    (_, _, phi), = local_fits(phi, None, [None])
    _, (base,) = rep.run([[params(p) for p in phi]])

    results = []
    rng = np.random.default_rng(config.seed)
    held = np.flatnonzero(held_mask)
    draws = rng.integers(0, len(held), size=(config.bootstrap, len(held)))
    coarse = {}
    for name in names:
        effect = material.effects[name]
        values = np.unique(np.concatenate([np.linspace(*effect.range, config.effect_grid), [effect.default]]))
        say(f"candidate {name}: {len(values)} values")
        finals, errors = rep.run([[params(p, {name: v}) for p in phi] for v in values])
        coarse[name] = (values, finals, errors, np.array([err[fit_mask].mean() for err in errors]))
    # the candidates whose coarse grid lowers the fit cost most get the profile search (φ refitted along the
    # value), the others their coarse best: the search costs ~3 coarse grids a candidate
    drop = {n: c[3][int(np.flatnonzero(c[0] == material.effects[n].default)[0])] - c[3].min() for n, c in coarse.items()}
    profiled = set(sorted(drop, key=lambda n: -drop[n])[:PROFILED])
    for name in names:
        effect = material.effects[name]
        values, finals, errors, fit_cost = coarse[name]
        if name in profiled:
            best, at_best = profile_search(name, values, fit_cost)
        else:
            best, at_best = float(values[int(np.argmin(fit_cost))]), errors[int(np.argmin(fit_cost))]
        gains = base[held] - at_best[held]
        total = base[held].sum()
        boot = (gains[draws].sum(axis=1) / base[held][draws].sum(axis=1))
        results.append(Candidate(name, best, effect.default, float(gains.sum() / total),
                                 (float(np.quantile(boot, 0.05)), float(np.quantile(boot, 0.95))),
                                 curve=[(float(v), float(c)) for v, c in zip(values, fit_cost)], samples=boot))
        # signature: change of the outcome per unit of the effect's range around its default
        i = int(np.searchsorted(values, effect.default))
        a, b = (i - 1, i) if i > 0 else (0, 1)
        width = (values[b] - values[a]) / max(effect.range[1] - effect.range[0], 1e-12)
        signatures[name] = _unit(np.concatenate([(finals[b][k] - finals[a][k]).ravel() / width
                                                 for k in np.flatnonzero(fit_mask)]))
    results.sort(key=lambda c: -c.gain)
    properties = {e.name: {name: float(from_unit(u, q.range[0], q.range[1], q.sampling == "log_uniform"))
                           for (name, q), u in zip(props, row)} for e, row in zip(episodes, phi)}
    return Probe(material.name, properties, float(base[held].mean()), results, signatures,
                 (int(fit_mask.sum()), int(held_mask.sum())), config.confusable)


def calibrate(result: Probe, null: Probe, quantile: float = 0.99) -> Probe:
    """Attach each candidate's null gain and threshold (the `quantile` of its bootstrap distribution on
    `null`, a probe of data without a hidden effect), then rank by gain beyond the null."""
    by_name = {c.effect: c for c in null.candidates}
    for c in result.candidates:
        n = by_name.get(c.effect)
        if n is not None:
            c.null_gain = n.gain
            c.null_threshold = float(np.quantile(n.samples, quantile)) if len(n.samples) else n.gain
    result.candidates.sort(key=lambda c: -c.score)
    return result


def absorbed(result: Probe, properties) -> set[str]:
    """Candidates these data cannot tell from a fitted property (|cos| of signatures above the limit):
    the property's fit already takes up whatever they would explain, so a gain of theirs is noise."""
    return {b if a in properties else a for a, b, _ in result.confused_pairs()
            if (a in properties) != (b in properties)}


def answer(result: Probe, properties=(), declared_absorbed=()) -> str:
    """The best candidate clearing its null and not confounded with a property (in these data, or
    declared so in the registry: `declared_absorbed`), or "none"."""
    skip = absorbed(result, set(properties)) | set(declared_absorbed)
    for c in result.candidates:
        if c.clears_null and c.effect not in skip:
            return c.effect
    return "none"


@dataclass
class Diagnosis:
    answer: str  # effect name or "none"
    probe: Probe
    confusions: list[dict]  # {a, b, cos, separate_by}

    def ranking(self) -> list[dict]:
        return [{"effect": c.effect, "score": c.score, "interval": list(c.interval), "value": c.value,
                 "gain": c.gain, "null_gain": c.null_gain, "null_threshold": c.null_threshold,
                 "clears_null": c.clears_null, "default": c.default} for c in self.probe.candidates]


def diagnose(material: Material, episodes: list[Episode], null: Probe, config: ProbeConfig = ProbeConfig(),
             candidates: list[str] | None = None, progress=None) -> Diagnosis:
    """Probe `episodes`, calibrate against `null` (a probe of in-distribution data), answer, and say
    which knobs these data cannot tell apart and what interaction would."""
    result = calibrate(probe(material, episodes, config, candidates, progress), null, config.null_quantile)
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
    return Diagnosis(answer(result, material.properties, declared), result, confusions)


def probe_to_dict(p: Probe) -> dict:
    return {"material": p.material, "properties": p.properties, "base_error": p.base_error, "pushes": list(p.pushes),
            "confusable": p.confusable, "signatures": {k: v.tolist() for k, v in p.signatures.items()},
            "candidates": [{**{k: v for k, v in c.__dict__.items() if k != "samples"}, "samples": c.samples.tolist()}
                           for c in p.candidates]}


def probe_from_dict(d: dict) -> Probe:
    candidates = [Candidate(**{**c, "interval": tuple(c["interval"]), "curve": [tuple(x) for x in c["curve"]],
                               "samples": np.asarray(c["samples"])}) for c in d["candidates"]]
    return Probe(d["material"], d["properties"], d["base_error"], candidates,
                 {k: np.asarray(v) for k, v in d["signatures"].items()}, tuple(d["pushes"]), d["confusable"])
