"""Self-contained HTML reports of a comparison and a diagnosis: tables and plots (PNG embedded)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from adaptigraph.discovery.atlas import Group
from adaptigraph.discovery.compare import Comparison
from adaptigraph.files import atomic_path

STYLE = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}tr.flag td{background:#fde2e2}
.answer{font-size:1.4em;padding:.5em;background:#eef6ee;border-left:6px solid #4a4}.note{color:#666}"""


def _png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return f'<img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def _table(header: list[str], rows: list[list], flags: list[bool] | None = None) -> str:
    def cell(v):
        if isinstance(v, float):
            return "nan" if not np.isfinite(v) else f"{v:.4g}"
        return html.escape(str(v))
    body = "".join(f"<tr{' class=flag' if flags and flags[i] else ''}>" + "".join(f"<td>{cell(v)}</td>" for v in r)
                   + "</tr>" for i, r in enumerate(rows))
    return "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>" + body + "</table>"


def _write(path: str | Path, title: str, body: str) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(f"<!doctype html><html><head><meta charset=utf-8><title>{html.escape(title)}</title>"
                       f"<style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1>{body}</body></html>")
    return path


def _mm(v: float) -> float:
    return 1e3 * v


def error_over_time(comparison: Comparison, null: Comparison):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.8))
    longest = max(len(p.chamfer) for p in null.pushes)
    curves = np.full((len(null.pushes), longest), np.nan)
    for i, p in enumerate(null.pushes):
        curves[i, :len(p.chamfer)] = p.chamfer
    steps = np.arange(1, longest + 1)
    ax.fill_between(steps, _mm(np.nanpercentile(curves, 10, axis=0)), _mm(np.nanpercentile(curves, 90, axis=0)),
                    color="0.85", label="null (in-distribution), 10-90%")
    for p in comparison.pushes:
        ax.plot(np.arange(1, len(p.chamfer) + 1), _mm(np.array(p.chamfer)), lw=1,
                color="tab:red" if p.role == "prediction" else "tab:blue", alpha=0.7)
    ax.plot([], [], color="tab:red", label="measured, predicted pushes")
    ax.plot([], [], color="tab:blue", label="measured, estimation pushes")
    ax.set_xlabel("model step of the push")
    ax.set_ylabel("rollout Chamfer (mm)")
    ax.legend(fontsize=8)
    return fig


def overlays(comparison: Comparison, count: int = 3):
    import matplotlib.pyplot as plt

    worst = sorted(range(len(comparison.pushes)), key=lambda i: -comparison.pushes[i].final_chamfer)[:count]
    fig, axes = plt.subplots(1, len(worst), figsize=(4.2 * len(worst), 4), squeeze=False)
    for ax, i in zip(axes[0], worst):
        p, pred, meas, tool = comparison.pushes[i], comparison.rollouts[i], comparison.measured[i], comparison.tools[i]
        ax.scatter(meas[0, :, 0], meas[0, :, 1], s=6, c="0.7", label="start")
        ax.scatter(meas[-1, :, 0], meas[-1, :, 1], s=10, c="tab:blue", label="measured")
        ax.scatter(pred[-1, :, 0], pred[-1, :, 1], s=10, c="tab:red", marker="x", label="predicted")
        ax.plot(tool[:, :, 0].mean(1), tool[:, :, 1].mean(1), "k-", lw=1, label="tool")
        ax.set_title(f"{p.episode} push {p.push:02d}: {_mm(p.final_chamfer):.1f} mm", fontsize=9)
        ax.set_aspect("equal")
    axes[0][0].legend(fontsize=7)
    return fig


def particle_errors(comparison: Comparison):
    """Mean one-step residual per particle of the worst push, drawn on the object."""
    import matplotlib.pyplot as plt

    i = max(range(len(comparison.pushes)), key=lambda k: comparison.pushes[k].one_step_rms)
    res = comparison.residuals
    rows = res.push == i
    meas = comparison.measured[i]
    steps = meas.shape[0] - 1
    err = np.linalg.norm(res.residual[rows], axis=1).reshape(steps, -1).mean(axis=0)
    fig, ax = plt.subplots(figsize=(5, 4))
    sc = ax.scatter(meas[0, :, 0], meas[0, :, 1], c=_mm(err), cmap="magma_r", s=30)
    fig.colorbar(sc, ax=ax, label="mean one-step residual (mm)")
    ax.set_aspect("equal")
    p = comparison.pushes[i]
    ax.set_title(f"{p.episode} push {p.push:02d}, at its start" + ("" if comparison.correspondence
                                                                    else " (nearest-point residuals)"), fontsize=9)
    return fig


def atlas_plot(groups: list[Group]):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 0.28 * len(groups) + 1))
    y = np.arange(len(groups))
    ratio = np.array([g.ratio for g in groups])
    lo = np.array([g.interval[0] for g in groups])
    hi = np.array([g.interval[1] for g in groups])
    ax.barh(y, ratio, color=["tab:red" if g.flagged else "tab:gray" for g in groups])
    ax.errorbar(ratio, y, xerr=[np.clip(ratio - lo, 0, None), np.clip(hi - ratio, 0, None)], fmt="none", ecolor="k", lw=1)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_yticks(y, [f"{g.stratum}: {g.label}" for g in groups], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("one-step residual RMS / null")
    return fig


def compare_report(path, title: str, comparison: Comparison, null: Comparison, groups: list[Group],
                   notes: list[str]) -> Path:
    s, n = comparison.summary(), null.summary(None)
    body = ["<h2>Errors against the null</h2>",
            _table(["", "rollout Chamfer (mm)", "± object std", "rollout EMD (mm)", "one-step RMS (mm)", "pushes",
                    "objects"],
                   [["measurements (predicted pushes)", _mm(s["rollout_chamfer"]), _mm(s["rollout_chamfer_object_std"]),
                     _mm(s["rollout_emd"]), _mm(s["one_step_rms"]), s["pushes"], s["objects"]],
                    ["null: the model's own test data", _mm(n["rollout_chamfer"]), _mm(n["rollout_chamfer_object_std"]),
                     _mm(n["rollout_emd"]), _mm(n["one_step_rms"]), n["pushes"], n["objects"]]]),
            "<h2>Estimated properties</h2>",
            _table(["episode", "φ", "std (normalized)", "error before (mm)", "error after (mm)", "outside training"],
                   [[k, ", ".join(f"{a}={b:.4g}" for a, b in v["phi"].items()), str(np.round(v.get("std", []), 3)),
                     _mm(v.get("error_before", float("nan"))), _mm(v.get("error_after", float("nan"))),
                     v.get("outside_training_range", "")] for k, v in comparison.estimates.items()]),
            "<h2>Error over time</h2>", _png(error_over_time(comparison, null)),
            "<h2>Worst pushes: predicted vs measured</h2>", _png(overlays(comparison)),
            "<h2>Error on the object</h2>", _png(particle_errors(comparison)),
            "<h2>Where it fails: residual atlas</h2>", _png(atlas_plot(groups)),
            _table(["stratum", "group", "rows", "pushes", "bias x (mm)", "bias y (mm)", "RMS (mm)", "null RMS (mm)",
                    "ratio", "5%", "95%", "bias z"],
                   [[g.stratum, g.label, g.rows, g.pushes, _mm(g.bias[0]), _mm(g.bias[1]), _mm(g.rms), _mm(g.null_rms),
                     g.ratio, g.interval[0], g.interval[1], g.bias_z] for g in groups], [g.flagged for g in groups]),
            "".join(f"<p class=note>{html.escape(t)}</p>" for t in notes)]
    return _write(path, title, "".join(body))


def diagnosis_plots(probe):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for c in probe.candidates:
        values = np.array([v for v, _ in c.curve])
        lo, hi = values.min(), values.max()
        axes[0].plot((values - lo) / max(hi - lo, 1e-12), _mm(np.array([e for _, e in c.curve])), "o-", ms=3,
                     label=c.effect)
    axes[0].set_xlabel("candidate value, fraction of its declared range")
    axes[0].set_ylabel("replay error on the fit pushes (mm)")
    axes[0].legend(fontsize=8)
    names, mat = probe.cosines()
    im = axes[1].imshow(mat, vmin=0, vmax=1, cmap="viridis")
    axes[1].set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
    axes[1].set_yticks(range(len(names)), names, fontsize=8)
    for i in range(len(names)):
        for j in range(len(names)):
            axes[1].text(j, i, f"{mat[i, j]:.2f}", ha="center", va="center", fontsize=7,
                         color="w" if mat[i, j] < 0.6 else "k")
    fig.colorbar(im, ax=axes[1], label="|cos| of signatures")
    return fig


def _quantity(value: float, unit: str) -> str:
    return f"{value:.3g} {unit}" if unit and unit != "1" else f"{value:.3g}"


def _at_value(c) -> str:
    """The null's held-out gain at a candidate's value with its interval, for a person ('' when unknown)."""
    if not np.isfinite(c.null_at_value):
        return ""
    low, high = c.null_at_value_interval
    return f"{c.null_at_value:+.1%} [{low:+.1%}, {high:+.1%}]" + (" (shared)" if c.shared else "")


def _loo(c) -> str:
    """The leave-one-object-out gain with its interval and the values the other objects chose ('' with one
    object)."""
    if not np.isfinite(c.loo_gain):
        return ""
    low, high = c.loo_interval
    values = ", ".join(f"{v:.3g}" for v in c.loo_values)
    # (marked only where it decides: a value at the default removes nothing in-sample or out)
    return f"{c.loo_gain:+.1%} [{low:+.1%}, {high:+.1%}] at {values}" + (
        " (not shared)" if c.clears_null and not c.consistent else "")


def _bracket(c) -> str:
    """' (between a and b)': the nearest values tried either side of the fitted one ('' when unknown)."""
    low, high = c.bracket
    return f" (between {low:.3g} and {high:.3g})" if np.isfinite(low) and np.isfinite(high) else ""


def _searched(c) -> str:
    """The range a candidate's search covered, the registry's beside it where the search went beyond."""
    low, high = c.declared_range
    text = f"{c.range[0]:.3g} to {c.range[1]:.3g}" + (f" (declared {low:g} to {high:g})" if c.searched_wider else "")
    if c.at_range_end:
        return text + " (fitted at its end)"
    return text + (" (fitted beyond the declared range)" if c.beyond_declared else "")


def diagnosis_report(path, title: str, diagnosis, material, model_view: dict | None, notes: list[str]) -> Path:
    """The diagnosis for a person: the verdict, what is left unexplained, the ranking, what the data cannot
    tell apart, and each object's fitted properties with their units."""
    probe, answer, left = diagnosis.probe, diagnosis.answer, diagnosis.unexplained
    body = [f"<p class=answer>{html.escape(diagnosis.verdict)}</p>"]
    if left:
        body.append(f"<p>Left unexplained: {left['mm']:.2f} mm of the base replay error of {left['base_mm']:.2f} mm "
                    f"({100 * left['share']:.0f}%); the null's base replay error is {left['null_mm']:.2f} mm "
                    f"(ratio {left['ratio_to_null']:.1f}).</p>")
    body.extend(f"<p class=note>{html.escape(r)}</p>" for r in diagnosis.reasons)
    body += ["<h2>Ranking (gain beyond the null)</h2>",
             _table(["effect", "score", "gain", "5%", "95%", "null gain", "null 99%", "null's gain at the value",
                     "leaving each object out", "fitted value", "default", "range searched", "clears null", "φ refitted"],
                    [[c.effect, c.score, c.gain, c.interval[0], c.interval[1], c.null_gain, c.null_threshold,
                      _at_value(c), _loo(c),
                      _quantity(c.value, material.effects[c.effect].unit if c.effect in material.effects else "")
                      + _bracket(c),
                      c.default, _searched(c),
                      c.clears_null, c.refitted] for c in probe.candidates],
                    [c.effect == answer for c in probe.candidates]),
             (f"<p class=note>Gain: share of the base replay error (mean Chamfer {_mm(probe.base_error):.2f} mm on "
              f"{probe.pushes[1]} held-out pushes; {probe.pushes[0]} pushes fitted) removed by fitting the effect; "
              f"φ refitted: each object's properties refitted at every value tried (the profile search of the "
              f"most promising candidates), else held at the base's fit. The null's gain at the value: its own "
              f"held-out pushes replayed at the fitted value, with the 5-95% interval; a value they do not "
              f"reject is shared with the null (a control's rig), not a change from it. Leaving each object out: "
              f"per object the value the other objects fit, and the share of the left-out objects' fit-push error "
              f"it removes (5-95% over pushes); a value that does not carry over is not one effect the objects "
              f"share. Fitted value: between the nearest values tried either side of it, where the fit cost's "
              f"minimum lies if it has one there (the search's resolution, not a sampling interval).</p>"),
             _png(diagnosis_plots(probe))]
    if diagnosis.confusions:
        body.append("<h2>What these data cannot tell apart</h2>")
        body.append(_table(["knob", "knob", "|cos|", "what would separate them"],
                           [[c["a"], c["b"], c["cos"], c["separate_by"]] for c in diagnosis.confusions]))
    if model_view:
        body.append("<h2>The model on these measurements</h2>")
        body.append(_table(list(model_view), [list(model_view.values())]))
    names = list(material.properties)
    body.append("<h2>Each object's properties, fitted in the simulator</h2>")
    body.append(_table(["object", *names], [[obj, *(_quantity(values[n], material.properties[n].unit) for n in names)]
                                            for obj, values in probe.properties.items()]))
    body.append("".join(f"<p class=note>{html.escape(t)}</p>" for t in notes))
    return _write(path, title, "".join(body))


def before_after_plot(before: dict, after: dict, effect: str, path: Path) -> None:
    """The discover loop's figure: the measurements' rollout Chamfer by model step before and after adding
    `effect` (against the null before), and at push end. `before`, `after`: compare results (their JSON files)."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, ref, color in (("before", before, "tab:red"), (f"after adding {effect}", after, "tab:green")):
        rows = [p for p in json.loads(Path(ref["results"]).read_text())["pushes"] if p["role"] == "prediction"]
        longest = max(len(p["chamfer"]) for p in rows)
        curve = np.nanmean([np.pad(np.array(p["chamfer"]), (0, longest - len(p["chamfer"])), constant_values=np.nan)
                            for p in rows], axis=0)
        axes[0].plot(np.arange(1, longest + 1), 1e3 * curve, color=color, label=label)
        axes[1].bar(label, 1e3 * ref["summary"]["rollout_chamfer"], color=color)
    axes[0].axhline(1e3 * before["null_summary"]["rollout_chamfer"], color="0.5", ls="--", label="null (before)")
    axes[0].set_xlabel("model step of the push"), axes[0].set_ylabel("rollout Chamfer (mm)"), axes[0].legend(fontsize=8)
    axes[1].set_ylabel("measurement rollout Chamfer at push end (mm)")
    fig.tight_layout(), fig.savefig(path, dpi=100), plt.close(fig)
