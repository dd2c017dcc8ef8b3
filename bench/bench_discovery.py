"""Benchmark: the discovery protocol (../shared/notes/discovery.md) on a material's declared effects.

    python bench/bench_discovery.py [--material rope] [--seed-base 5000] [--seeds 5] [--controls 20 [--first-control 0]]
                                    [--episodes 2] [--pushes 4] [--tool-speed V[,V...]] [--only CASES]
                                    [--simulator NAME] [--frame-rate HZ] [--particles N] [--noise MM]
                                    [--null control|simulated] [--effect-extension SHARE] [--stratify]

The measurement protocol (the default): 2 ropes x 4 pushes, the pushes alternately at 0.1 and 0.5 m/s,
so that each rope's fit and held-out pushes hold one slow and one fast push (the registry's
`separated_by`: at one slow speed friction trades off with bending; drag grows with speed, Coulomb
friction does not).

For every declared effect at two amplitudes (near the end of its range, and a small step from its
default), and on the other side of its default where its range is not symmetric (a slippery table;
these cases come last, so the others keep their seeds), for every seed, hidden-effect measurements are simulated and diagnosed against one simulated
null. Each control (no hidden effect) is diagnosed against a null of its own, simulated at its own
seed, as the null is part of the procedure. Mismatch that is on no effect list is diagnosed the same
way: 2 mm sensor noise, a 3 mm calibration offset, a 3% scale error, and ropes sampled by another
particle count (`adaptigraph/discovery/sensors.py`). Prints the confusion matrix, top-1/top-2
accuracy per amplitude (over the effects some interaction can find; one the registry declares
`absorbed_by` a property is scored apart: its right answer is "none" with the pair reported), the
false-alarm rate on the controls with its exact 95% upper bound, the recovered effect values against
the truth, and the wall time.

A mismatched source (`--simulator pymunk_rope`): the measurements are recorded by another engine than
the one the probe replays in, as a rig's are. The nulls are then control recordings of that source
(`--null control`, the default there: `diagnose --control`), the shared one and each control's own,
or simulated objects (`--null simulated`: a null that knows no mismatch, for comparison). The project's own
simulator with structural changes it cannot express is another such source: `--particles 64 --frame-rate 20
--noise 1` records ropes of 64 simulated particles (another spacing and bending discretization than the
probe's 40) at 20 frames a second with 1 mm of sensor noise on every point, measurements and control
recordings alike (the same rig).

Seeds: case k's seed s simulates data seed SEED_BASE + 37 k + s, the shared null SEED_BASE + 995 003,
control c's own null SEED_BASE + 995 004 + c. SEED_BASE 5000 is the base the probe was tuned on.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from adaptigraph.discovery.measurements import write_measurements
from adaptigraph.discovery.probe import ProbeConfig, diagnose, probe, probe_to_dict
from adaptigraph.discovery.sensors import resampled_along, with_noise, with_offset, with_scale
from adaptigraph.episodes import EpisodeReader
from adaptigraph.files import atomic_path
from adaptigraph.metrics import rate_upper_bound
from registry import Profile, get_material
from sim.dataset import simulate_episodes

TUNING_BASE = 5000  # the seed base the probe's settings were chosen on
AMPLITUDES = ("large", "small", "other side")  # the hidden-effect cases' amplitudes, in the order reported
NULL_OFFSET = 995_003  # the shared null is data seed SEED_BASE + NULL_OFFSET (1 000 003 at the tuning base)
UNLISTED = {  # mismatch on no effect list: the right answer is "none"
    "sensor noise 2 mm": lambda episodes, seed: with_noise(episodes, 0.002, seed),
    "sensor offset 3 mm": lambda episodes, seed: with_offset(episodes, (0.003, 0.0, 0.0)),
    "sensor scale +3%": lambda episodes, seed: with_scale(episodes, 1.03),
    "45 points along the rope": lambda episodes, seed: resampled_along(episodes, 45),
}


def amplitudes(effect) -> dict[str, float]:
    """large: 90% of the way from the default to the farther end of the range; small: 30% of that step."""
    lo, hi = effect.range
    far = hi if hi - effect.default >= effect.default - lo else lo
    return {"large": effect.default + 0.9 * (far - effect.default), "small": effect.default + 0.3 * (far - effect.default)}


def other_side(effect) -> float | None:
    """70% of the way from the default to the nearer end of the range (a slippery table: friction below its
    default), where the range is not symmetric about the default (a symmetric one's other side is the same
    case mirrored) and the nearer end is not the default."""
    lo, hi = effect.range
    below, above = effect.default - lo, hi - effect.default
    if min(below, above) <= 0 or np.isclose(below, above):
        return None
    near = lo if below < above else hi
    return effect.default + 0.7 * (near - effect.default)


def _within(row: dict) -> bool:
    """A named value within 25% of the truth."""
    return bool(abs(row["fitted"] - row["value"]) <= 0.25 * abs(row["value"]))


def _within_or_covered(row: dict) -> bool:
    """A named value within 25% of the truth, or its bracket (the nearest values tried) covering it."""
    low, high = row.get("bracket", (np.nan, np.nan))
    return _within(row) or bool(low <= row["value"] <= high)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--material", default="rope")
    parser.add_argument("--seed-base", type=int, default=TUNING_BASE,
                        help=f"first data seed (default {TUNING_BASE}, the tuning base: report figures from another)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per hidden-effect and unlisted case")
    parser.add_argument("--controls", type=int, default=20, help="controls, each diagnosed against its own null")
    parser.add_argument("--first-control", type=int, default=0,
                        help="skip the controls before this one (to go on with a stopped run: the seeds stay)")
    parser.add_argument("--episodes", type=int, default=2, help="objects per measurement file")
    parser.add_argument("--pushes", type=int, default=4)
    parser.add_argument("--null-objects", type=int, default=6)
    parser.add_argument("--tool-speed", default="0.1,0.5", help="m/s of the measured pushes (and the null's); comma-separated: "
                                             "each object's pushes cycle through them")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", help="comma-separated cases to run: effect names, 'control', 'unlisted' (default: all)")
    parser.add_argument("--amplitudes", help="comma-separated amplitudes of the hidden-effect cases kept among those "
                                             "--only chose: large, small, 'other side' (default: all)")
    parser.add_argument("--simulator", help="record the measurements with this engine (e.g. pymunk_rope: model "
                                             "mismatch); the probe replays in the material's own")
    parser.add_argument("--frame-rate", type=float, metavar="HZ",
                        help="record at this frame rate (default: the registry's)")
    parser.add_argument("--particles", type=int, metavar="N",
                        help="record ropes simulated with N particles (another spacing; default: the registry's)")
    parser.add_argument("--noise", type=float, default=0.0, metavar="MM",
                        help="sensor noise (mm, i.i.d. per coordinate) on every recording of the source")
    parser.add_argument("--null", choices=["control", "simulated"],
                        help="nulls from control recordings of the measurements' source, or simulated objects "
                             "(default: control when the source is not the material's own simulator as registered, else "
                             "simulated, the same thing)")
    parser.add_argument("--effect-extension", type=float, default=ProbeConfig.effect_extension, metavar="SHARE",
                        help="how far an effect's profile search goes beyond its declared range, a share of its width "
                             "(ProbeConfig.effect_extension)")
    parser.add_argument("--stratify", action="store_true",
                        help="bootstrap the pushes within each speed class (ProbeConfig.stratify)")
    parser.add_argument("--out", help="also write every case's row (truth, answer, ranking, fitted value, pairs, both "
                                          "probes) as JSON here, rewritten after every case")
    args = parser.parse_args()
    material = get_material(args.material)
    speeds = [float(v) for v in args.tool_speed.split(",")] if args.tool_speed else None
    if speeds:
        material = material.pushed_at(speeds)
    source = material.recorded_by(args.simulator, args.frame_rate, args.particles)  # what records the measurements
    # (and the control recordings); the rig's sensor on top
    if args.noise < 0:
        parser.error(f"--noise {args.noise:g}: must be >= 0 mm")
    sensor = (lambda episodes, seed: with_noise(episodes, args.noise / 1e3, seed)) if args.noise else (lambda e, s: e)
    mismatched = source is not material or args.noise > 0
    null_kind = args.null or ("control" if mismatched else "simulated")
    if args.effect_extension < 0:
        parser.error(f"--effect-extension {args.effect_extension:g}: must be >= 0")
    config = ProbeConfig(workers=args.workers, effect_extension=args.effect_extension, stratify=args.stratify)
    started = time.perf_counter()
    def null_recording(seed: int):
        recorder = source if null_kind == "control" else material
        episodes = list(simulate_episodes(recorder, Profile(episodes=args.null_objects, pushes=args.pushes), seed,
                                          args.workers))
        return sensor(episodes, seed) if null_kind == "control" else episodes

    def simulated_null(seed: int, episodes=None):
        episodes = null_recording(seed) if episodes is None else episodes
        return probe(material, episodes, config, reference=True)

    recording = (f"{source.simulator}, {source.particles.simulated} particles, {source.interaction.frame_rate:g} Hz, "
                 f"{args.noise:g} mm sensor noise")

    @functools.cache
    def shared_null():  # probed when a case first needs it (controls have their own)
        null = simulated_null(args.seed_base + NULL_OFFSET)
        print(f"measurements recorded by {recording}; nulls: {null_kind} ({args.null_objects} objects x "
              f"{args.pushes} pushes), the shared null's base replay error {null.base_error * 1e3:.2f} mm, "
              f"{time.perf_counter() - started:.0f} s", file=sys.stderr)
        return null
    cases = [("none", "control", None, s) for s in range(args.controls)]
    cases += [(name, amp, value, s) for name, e in material.effects.items()
              for amp, value in amplitudes(e).items() for s in range(args.seeds)]
    cases += [(f"unlisted: {name}", "unlisted", None, s) for name in UNLISTED for s in range(args.seeds)]
    cases += [(name, "other side", other_side(e), s) for name, e in material.effects.items()  # last: the
              if other_side(e) is not None for s in range(args.seeds)]  # earlier cases keep their seeds
    chosen = list(enumerate(cases))  # a case's index fixes its data seed, whichever cases run
    if args.only:
        keep = {x.strip() for x in args.only.split(",")}
        chosen = [(k, c) for k, c in chosen if c[0] in keep or c[1] in keep]
    if args.amplitudes:
        amps = {x.strip() for x in args.amplitudes.split(",")}
        unknown = amps - set(AMPLITUDES)
        if unknown:
            parser.error(f"--amplitudes: {', '.join(sorted(unknown))} is not large, small or 'other side'")
        chosen = [(k, c) for k, c in chosen if c[1] in amps or c[1] in ("control", "unlisted")]
    chosen = [(k, c) for k, c in chosen if c[1] != "control" or c[3] >= args.first_control]
    rows, unrecorded = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for n, (k, (truth, amp, value, seed)) in enumerate(chosen):
            effects = {truth: value} if value is not None else {}
            path = Path(tmp) / f"case{k}.h5"
            try:
                write_measurements(source, effects, args.episodes, args.pushes, args.seed_base + 37 * k + seed, path,
                                   workers=args.workers, tool_speed=speeds, progress=False)
                # a control's own null is recorded by the same source: it too may fail
                null_seed = args.seed_base + NULL_OFFSET + 1 + seed
                own_null = null_recording(null_seed) if amp == "control" else None
            except RuntimeError as error:  # the source could not record it (a rope slid off a tilted table or
                # out of the workspace)
                unrecorded.append(f"{truth} {amp} {'' if value is None else f'{value:.3g}'} seed {seed}: {error}")
                print(f"[{n + 1}/{len(chosen)}] {unrecorded[-1]} (not recorded; left out of every figure)", file=sys.stderr)
                continue
            with EpisodeReader(path) as reader:
                episodes = sensor(list(reader), args.seed_base + 37 * k + seed)
            if amp == "unlisted":
                episodes = UNLISTED[truth.removeprefix("unlisted: ")](episodes, seed)
            against = simulated_null(null_seed, own_null) if amp == "control" else shared_null()
            result = diagnose(material, episodes, against, config)
            ranked = [c.effect for c in result.probe.candidates]
            fitted = next((c.value for c in result.probe.candidates if c.effect == truth), float("nan"))
            bracket = next((list(c.bracket) for c in result.probe.candidates if c.effect == truth), [np.nan, np.nan])
            rows.append({"truth": truth, "amplitude": amp, "value": value, "answer": result.answer, "ranked": ranked,
                         "fitted": fitted, "bracket": bracket, "confusions": [(c["a"], c["b"]) for c in result.confusions],
                         "ranking": result.ranking(), "verdict": result.verdict, "unexplained": result.unexplained,
                         "reasons": result.reasons,
                         "probes": {"measured": probe_to_dict(result.probe), "null": probe_to_dict(against)}
                         if args.out else None})
            if args.out:  # after every case: a stopped run keeps what it measured
                with atomic_path(Path(args.out)) as tmp_out:
                    tmp_out.write_text(json.dumps({"args": vars(args), "rows": rows, "unrecorded": unrecorded},
                                                  indent=1, default=float))
            for reason in result.reasons:
                print(f"    {reason}", file=sys.stderr)
            best = result.probe.candidates[0]
            print(f"[{n + 1}/{len(chosen)}] {truth} {amp} {'' if value is None else f'{value:.3g}'}: answer "
                  f"{result.answer} ({result.verdict}); ranking {', '.join(ranked)}; fitted {fitted:.3g} (between "
                  f"{bracket[0]:.3g} and {bracket[1]:.3g}); best "
                  f"{best.effect} at {best.value:.3g}{' (range end)' if best.at_range_end else ' (beyond declared)' if best.beyond_declared else ''} gain {best.gain:.1%}"
                  f"{' (clears its null)' if best.clears_null else ''}, the null's gain there {best.null_at_value:+.1%} "
                  f"[{best.null_at_value_interval[0]:+.1%}, {best.null_at_value_interval[1]:+.1%}], leaving each "
                  f"object out {best.loo_gain:+.1%} [{best.loo_interval[0]:+.1%}, {best.loo_interval[1]:+.1%}] at "
                  f"{', '.join(f'{v:.3g}' for v in best.loo_values)}; "
                  f"base {result.unexplained['base_mm']:.2f} mm vs null {result.unexplained['null_mm']:.2f} mm "
                  f"({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    names = list(material.effects)
    print(f"\n{material.name} recorded by {recording}, nulls {null_kind}: seed base {args.seed_base}"
          f"{' (the tuning base)' if args.seed_base == TUNING_BASE else ''}; "
          f"{args.episodes} objects x {args.pushes} pushes per file, {args.seeds} seeds, {args.controls} controls, tool speed "
          f"{material.interaction.tool_speed} m/s; {time.perf_counter() - started:.0f} s in all")
    for line in unrecorded:
        print(f"not recorded by the source, left out: {line}")
    print("\nconfusion (rows: hidden effect and amplitude; columns: answer)")
    print(f"{'':28s}" + "".join(f"{n[:12]:>13s}" for n in [*names, "none"]))
    for (truth, amp), group in _groups(rows).items():
        count = Counter(r["answer"] for r in group)
        print(f"{truth[:18] + ' ' + amp:28s}" + "".join(f"{count.get(n, 0):13d}" for n in [*names, "none"]))
    absorbed = {n: e.absorbed_by for n, e in material.effects.items() if e.absorbed_by}
    print("\nper amplitude: top-1 (answer right), top-2 (truth ranked in the first two), value within 25%; over the "
          "effects some interaction can find" + (f" (not {', '.join(absorbed)}: see below)" if absorbed else ""))
    for amp in AMPLITUDES:
        group = [r for r in rows if r["amplitude"] == amp and r["truth"] not in absorbed]
        if not group:
            continue
        top1 = np.mean([r["answer"] == r["truth"] for r in group])
        top2 = np.mean([r["truth"] in r["ranked"][:2] for r in group])
        within = np.mean([_within(r) for r in group if r["answer"] == r["truth"]]
                         or [np.nan])
        covered = np.mean([_within_or_covered(r) for r in group if r["answer"] == r["truth"]] or [np.nan])
        print(f"  {amp}: top-1 {top1:.0%}, top-2 {top2:.0%}, value within 25% (when named) {within:.0%}, within 25% "
              f"or its bracket covering the truth {covered:.0%}")
        for name in names:
            sub = [r for r in rows if r["amplitude"] == amp and r["truth"] == name]
            if not sub:
                continue
            props = set(material.properties)
            said = [r for r in sub if r["answer"] == "none" and any(name in p and set(p) & props for p in r["confusions"])]
            print(f"    {name:15s} top-1 {np.mean([r['answer'] == name for r in sub]):.0%}, named values "
                  f"{[(round(r['fitted'], 3), [round(b, 3) for b in r.get('bracket', [np.nan] * 2)]) for r in sub if r['answer'] == name]}"
                  f" (truth {sub[0]['value']:.3g})"
                  + (f"; answered none and reported inseparable from a property in {len(said)} of {len(sub)}" if said else ""))
    for name, prop in absorbed.items():  # the right answer: none, with the pair reported
        sub = [r for r in rows if r["truth"] == name]
        if not sub:
            continue
        told = np.mean([any({a, b} == {name, prop} for a, b in r["confusions"]) for r in sub])
        print(f"  {name} (absorbed exactly by {prop}, declared): answered none in "
              f"{np.mean([r['answer'] == 'none' for r in sub]):.0%} of {len(sub)}, the pair reported in {told:.0%}")
    controls = [r for r in rows if r["amplitude"] == "control"]
    unlisted = [r for r in rows if r["amplitude"] == "unlisted"]
    if controls:
        alarms = sum(r["answer"] != "none" for r in controls)
        print(f"\nfalse alarms on controls (each against its own null): {alarms} of {len(controls)} "
              f"({alarms / len(controls):.0%}; exact 95% upper bound {rate_upper_bound(alarms, len(controls)):.1%})")
    for name in UNLISTED:
        sub = [r for r in unlisted if r["truth"] == f"unlisted: {name}"]
        if sub:
            wrong = Counter(r["answer"] for r in sub if r["answer"] != "none")
            print(f"unlisted {name}: answered none in {sum(r['answer'] == 'none' for r in sub)} of {len(sub)}"
                  + (f"; named {dict(wrong)}" if wrong else ""))
    verdicts = Counter(r["verdict"] for r in rows if r["answer"] == "none")
    if verdicts:
        print("verdicts when the answer was none: " + ", ".join(f"{v} ({n})" for v, n in verdicts.most_common()))
    pairs = Counter(p for r in rows for p in r["confusions"])
    print("pairs these data cannot tell apart (|cos| > 0.9, cases): "
          + ", ".join(f"{a}~{b} ({n})" for (a, b), n in pairs.most_common()))


def _groups(rows):
    out = defaultdict(list)
    for r in rows:
        out[(r["truth"], r["amplitude"])].append(r)
    return out


if __name__ == "__main__":
    main()
