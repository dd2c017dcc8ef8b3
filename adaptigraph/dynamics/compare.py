"""The paper's ablation on held-out objects: ours with true φ, ours without adaptation, GNN baselines."""

from __future__ import annotations

import numpy as np

from adaptigraph.dynamics.evaluate import by_step, evaluate_pushes, per_object, summarize, unit_phi
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.windows import StepPush

BINS = 4  # property bins over the normalized training range
METRIC = "rollout_chamfer"  # the headline: Chamfer between the predicted and recorded states a push ends in


def methods_for(ours: LearnedSimulator, baselines: dict[str, LearnedSimulator],
                test: list[StepPush]) -> dict[str, tuple[LearnedSimulator, list[np.ndarray]]]:
    """Each method's model and the normalized φ it is given for each test push: a baseline conditioned on
    φ (ours trained on one material alone, say) gets the true φ, the others φ's slot left at zero."""
    methods = {"ours_true_phi": (ours, [unit_phi(ours, p) for p in test]),
               "ours_without_adaptation": (ours, [np.asarray(ours.config.material(p.material).mean_phi()) for p in test])}
    for name, model in baselines.items():
        methods[name] = (model, [unit_phi(model, p) if model.config.use_properties
                                 else np.zeros(len(model.config.material(p.material).properties)) for p in test])
    return methods


def paired_gap(rows_a: list[dict], rows_b: list[dict], metric: str = METRIC) -> dict:
    """b − a per object: mean, std over objects, and the fraction of objects where a is better."""
    a, b = per_object(rows_a, metric), per_object(rows_b, metric)
    d = np.array([b[k] - a[k] for k in a])
    return {"mean": float(d.mean()), "std": float(d.std()), "stderr": float(d.std() / np.sqrt(len(d))),
            "objects": len(d), "fraction_better": float((d > 0).mean())}


def property_bins(rows: list[dict], test: list[StepPush], model: LearnedSimulator, metric: str) -> list[dict]:
    """Mean `metric` per bin of the first property's normalized value."""
    u = np.array([unit_phi(model, p)[0] for p in test])
    edges = np.linspace(0.0, 1.0, BINS + 1)
    out = []
    for lo, hi in zip(edges, edges[1:]):
        inside = [r[metric] for r, x in zip(rows, u) if lo <= x < hi or (hi == 1.0 and x == 1.0)]
        out.append({"low": float(lo), "high": float(hi), "pushes": len(inside),
                    metric: float(np.mean(inside)) if inside else float("nan")})
    return out


def compare(ours: LearnedSimulator, baselines: dict[str, LearnedSimulator], test: list[StepPush]) -> dict:
    """Every method's summary, per-push rows, per-bin errors and the gaps of ours with true φ."""
    results = {}
    for name, (model, phis) in methods_for(ours, baselines, test).items():
        rows = evaluate_pushes(model, test, phis)
        results[name] = {"summary": summarize(rows), "rows": rows,
                         "bins": property_bins(rows, test, ours, METRIC), "by_step": by_step(rows)}
    best = results["ours_true_phi"]["rows"]
    gaps = {name: paired_gap(best, r["rows"]) for name, r in results.items() if name != "ours_true_phi"}
    return {"methods": results, "gaps_vs_ours_true_phi": gaps,
            "property": f"{test[0].material}.{ours.config.material(test[0].material).properties[0]}"}


def table(result: dict) -> str:
    """A plain-text comparison table (errors in mm and mm²)."""
    lines = [f"{'method':26s} {'one-step MSE':>13s} {'rollout MSE':>12s} {'Chamfer':>16s} {'EMD':>9s}",
             f"{'':26s} {'(mm^2)':>13s} {'(mm^2)':>12s} {'(mm, ± obj std)':>16s} {'(mm)':>9s}"]
    for name, r in result["methods"].items():
        s = r["summary"]
        lines.append(f"{name:26s} {s['one_step_mse'] * 1e6:13.4f} {s['rollout_mse'] * 1e6:12.3f} "
                     f"{s['rollout_chamfer'] * 1e3:8.2f} ± {s['rollout_chamfer_object_std'] * 1e3:5.2f} "
                     f"{s['rollout_emd'] * 1e3:9.2f}")
    for name, g in result["gaps_vs_ours_true_phi"].items():
        lines.append(f"gap {name} − ours_true_phi (Chamfer): {g['mean'] * 1e3:+.2f} ± {g['stderr'] * 1e3:.2f} mm "
                     f"(std {g['std'] * 1e3:.2f} over {g['objects']} objects; ours better on {g['fraction_better']:.0%})")
    return "\n".join(lines)


def plot(result: dict, path: str) -> None:
    """Bars of rollout Chamfer per method (object std as error bars), per property bin and against the
    rollout's step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right, steps) = plt.subplots(1, 3, figsize=(16, 4))
    names = list(result["methods"])
    means = [result["methods"][n]["summary"]["rollout_chamfer"] * 1e3 for n in names]
    stds = [result["methods"][n]["summary"]["rollout_chamfer_object_std"] * 1e3 for n in names]
    left.bar(range(len(names)), means, yerr=stds, capsize=4, color="tab:blue")
    left.set_xticks(range(len(names)), [n.replace("_", "\n") for n in names], fontsize=8)
    left.set_ylabel("rollout Chamfer at push end (mm)")
    left.set_title("held-out objects")
    plot_bins(right, {n: r["bins"] for n, r in result["methods"].items()}, result["property"], "by property bin")
    plot_steps(steps, {n: r["by_step"] for n, r in result["methods"].items()}, "against the rollout's step")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_bins(ax, bins: dict[str, list[dict]], prop: str, title: str) -> None:
    """Rollout Chamfer per property bin, a line per method (`bins`: per method its `property_bins`)."""
    for name, rows in bins.items():
        ax.plot([(b["low"] + b["high"]) / 2 for b in rows], [b[METRIC] * 1e3 for b in rows], marker="o", label=name)
    ax.set_xlabel(f"normalized {prop}")
    ax.set_ylabel("rollout Chamfer (mm)")
    ax.legend(fontsize=8)
    ax.set_title(title)


def plot_steps(ax, curves: dict[str, list[dict]], title: str) -> None:
    """Rollout Chamfer after each step, a line per method (`curves`: per method its `by_step`); steps
    that fewer than a tenth of the pushes reach are left out (a few long pushes' mean is noise)."""
    for name, rows in curves.items():
        rows = [r for r in rows if r["pushes"] >= 0.1 * rows[0]["pushes"]]
        ax.plot([r["step"] for r in rows], [r["chamfer"] * 1e3 for r in rows], marker=".", label=name)
    ax.set_xlabel("rollout step")
    ax.set_ylabel("rollout Chamfer (mm)")
    ax.legend(fontsize=8)
    ax.set_title(title)
