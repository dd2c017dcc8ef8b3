"""The held-out comparison over several training seeds: each method's spread across seeds and the
paired per-object gaps pooled over seeds, with their 95% intervals.

One training seed proves nothing about an ordering whose gap is as large as what a seed changes,
so the evaluation trains every method at several seeds on the same data and test objects.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from adaptigraph.dynamics.compare import BINS, METRIC, plot_bins, plot_steps
from adaptigraph.dynamics.evaluate import METRICS, per_object

LEVEL = 0.95  # of every interval reported


def t_interval(values: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    """Student-t interval of the mean of `values` (NaN when fewer than two)."""
    values = np.asarray(values, float)
    if len(values) < 2:
        return float("nan"), float("nan")
    half = stats.t.ppf(0.5 + level / 2, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values))
    return float(values.mean() - half), float(values.mean() + half)


def pooled_gap(rows_a: list[list[dict]], rows_b: list[list[dict]], metric: str = METRIC) -> dict:
    """b − a per object, pooled over seeds: each object's gap averaged over the seeds (the same test
    objects at every seed), then its mean over objects with a t interval over objects.

    Args:
        rows_a, rows_b: per seed the per-push rows of methods a and b (`evaluate_pushes`).
    Returns:
        mean, low, high (the interval), objects, seeds, fraction_better (objects where a is better on
        average over seeds), per_seed (each seed's mean gap and interval), seeds_better (seeds whose
        mean gap favours a).
    """
    if len(rows_a) != len(rows_b) or not rows_a:
        raise ValueError("pooled_gap needs the same number (≥ 1) of seeds for both methods")
    gaps = []  # [S, O]
    per_seed = []
    for a, b in zip(rows_a, rows_b):
        pa, pb = per_object(a, metric), per_object(b, metric)
        if set(pa) != set(pb) or (gaps and list(pa) != objects):
            raise ValueError("pooled_gap needs the same test objects for both methods at every seed")
        objects = list(pa)
        d = np.array([pb[k] - pa[k] for k in objects])
        gaps.append(d)
        low, high = t_interval(d)
        per_seed.append({"mean": float(d.mean()), "low": low, "high": high})
    by_object = np.mean(gaps, axis=0)
    low, high = t_interval(by_object)
    return {"mean": float(by_object.mean()), "low": low, "high": high, "objects": len(by_object),
            "seeds": len(gaps), "fraction_better": float((by_object > 0).mean()), "per_seed": per_seed,
            "seeds_better": int(sum(s["mean"] > 0 for s in per_seed))}


def aggregate(results: list[dict], seeds: list[int]) -> dict:
    """Pool `compare` results of the same test objects at several training seeds.

    Returns:
        {seeds, property, methods: {name: {metric: mean over seeds, metric_seed_std (None for one seed), per_seed: [...],
        bins: per property bin the mean over seeds, by_step: the rollout's Chamfer after each step, the mean
        over seeds}}, gaps_vs_ours_true_phi: {name: pooled_gap}}
    """
    if len(results) != len(seeds) or not results:
        raise ValueError("aggregate needs one comparison per seed")
    names = list(results[0]["methods"])
    methods = {}
    for name in names:
        summaries = [r["methods"][name]["summary"] for r in results]
        out = {}
        for metric in METRICS:
            values = np.array([s[metric] for s in summaries], float)
            out[metric] = float(np.mean(values))
            out[f"{metric}_seed_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else None  # one seed: none
        out["per_seed"] = [float(s[METRIC]) for s in summaries]
        bins = [r["methods"][name]["bins"] for r in results]
        out["bins"] = [{"low": bins[0][i]["low"], "high": bins[0][i]["high"], "pushes": bins[0][i]["pushes"],
                        METRIC: float(np.mean([b[i][METRIC] for b in bins]))} for i in range(BINS)]
        curves = [r["methods"][name].get("by_step", []) for r in results]  # files from before: none
        out["by_step"] = [{"step": c[0]["step"], "pushes": c[0]["pushes"],
                           "chamfer": float(np.mean([x["chamfer"] for x in c]))} for c in zip(*curves)]
        methods[name] = out
    reference = [r["methods"]["ours_true_phi"]["rows"] for r in results]
    gaps = {name: pooled_gap(reference, [r["methods"][name]["rows"] for r in results])
            for name in names if name != "ours_true_phi"}
    return {"seeds": list(seeds), "property": results[0]["property"], "methods": methods,
            "gaps_vs_ours_true_phi": gaps}


def table(pooled: dict) -> str:
    """Plain text: each method's errors (mean ± std over seeds) and the pooled paired gaps (mm, mm²)."""
    n = len(pooled["seeds"])
    lines = [f"held-out comparison over {n} training seed{'s' * (n > 1)} ({', '.join(map(str, pooled['seeds']))}); "
             f"± is the std over seeds",
             f"{'method':26s} {'one-step MSE':>16s} {'rollout MSE':>16s} {'Chamfer':>16s} {'EMD':>14s}",
             f"{'':26s} {'(mm^2)':>16s} {'(mm^2)':>16s} {'(mm)':>16s} {'(mm)':>14s}"]
    for name, m in pooled["methods"].items():
        spread = lambda k, s: "     —" if m[f"{k}_seed_std"] is None else f"{m[f'{k}_seed_std'] * s:6.3f}"  # noqa: E731
        cell = lambda k, s: f"{m[k] * s:7.3f} ± {spread(k, s)}"  # noqa: E731
        lines.append(f"{name:26s} {cell('one_step_mse', 1e6):>16s} {cell('rollout_mse', 1e6):>16s} "
                     f"{cell('rollout_chamfer', 1e3):>16s} {cell('rollout_emd', 1e3):>14s}")
    for name, g in pooled["gaps_vs_ours_true_phi"].items():
        seeds = ", ".join(f"{s['mean'] * 1e3:+.2f}" for s in g["per_seed"])
        lines.append(f"gap {name} − ours_true_phi (Chamfer, per object, pooled over seeds): {g['mean'] * 1e3:+.2f} mm, "
                     f"{LEVEL:.0%} interval [{g['low'] * 1e3:+.2f}, {g['high'] * 1e3:+.2f}] over {g['objects']} objects; "
                     f"ours better on {g['fraction_better']:.0%} of objects and {g['seeds_better']}/{g['seeds']} seeds "
                     f"(per seed {seeds})")
    return "\n".join(lines)


def plot(pooled: dict, path: str) -> None:
    """Rollout Chamfer per method (bars: mean over seeds, error bars: std over seeds; dots: each seed),
    per property bin and against the rollout's step (means over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right, steps) = plt.subplots(1, 3, figsize=(16, 4))
    names = list(pooled["methods"])
    for i, n in enumerate(names):
        m = pooled["methods"][n]
        left.bar(i, m[METRIC] * 1e3, yerr=(m[f"{METRIC}_seed_std"] or 0.0) * 1e3, capsize=4, color="tab:blue")
        left.plot([i] * len(m["per_seed"]), np.array(m["per_seed"]) * 1e3, "k.", zorder=3)
    left.set_xticks(range(len(names)), [n.replace("_", "\n") for n in names], fontsize=8)
    left.set_ylabel("rollout Chamfer at push end (mm)")
    left.set_title(f"held-out objects, {len(pooled['seeds'])} training seeds")
    plot_bins(right, {n: m["bins"] for n, m in pooled["methods"].items()}, pooled["property"],
              "by property bin (mean over seeds)")
    plot_steps(steps, {n: m["by_step"] for n, m in pooled["methods"].items()},
               "against the rollout's step (mean over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
