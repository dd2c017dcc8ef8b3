"""Two MLflow runs side by side: the settings that differ and every metric's change, printed and plotted."""

from __future__ import annotations

import math
import os
from pathlib import Path

from adaptigraph.files import atomic_path


class RunLookupError(ValueError):
    """A run id that the tracking server does not know; one line."""


def _run(client, run_id: str):
    try:
        return client.get_run(run_id)
    except Exception as exc:  # noqa: BLE001 - MLflow raises several types for "no such run"
        raise RunLookupError(f"run {run_id!r}: not found at {os.environ.get('MLFLOW_TRACKING_URI')} "
                             f"({str(exc).splitlines()[0][:160]})") from None


def compare_runs(run_a: str, run_b: str) -> dict:
    """{runs: [{id, name, experiment}], params: {key: [a, b]} (differing only), same_params: count,
    metrics: {key: {a, b, change}} (relative change where a != 0), tags_differing: {key: [a, b]}}."""
    import mlflow
    from mlflow.tracking import MlflowClient

    mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])
    client = MlflowClient()
    a, b = _run(client, run_a), _run(client, run_b)
    pa, pb = a.data.params, b.data.params
    params = {k: [pa.get(k), pb.get(k)] for k in sorted(set(pa) | set(pb)) if pa.get(k) != pb.get(k)}
    metrics = {}
    for key in sorted(set(a.data.metrics) | set(b.data.metrics)):
        va, vb = a.data.metrics.get(key), b.data.metrics.get(key)
        change = (vb - va) / abs(va) if va not in (None, 0.0) and vb is not None else None
        metrics[key] = {"a": va, "b": vb, "change": change}
    shown = lambda t: {k: v for k, v in t.items() if not k.startswith("mlflow.")}
    ta, tb = shown(a.data.tags), shown(b.data.tags)
    tags = {k: [ta.get(k), tb.get(k)] for k in sorted(set(ta) | set(tb)) if ta.get(k) != tb.get(k)}
    return {"runs": [{"id": r.info.run_id, "name": r.info.run_name, "experiment": r.info.experiment_id,
                      "status": r.info.status} for r in (a, b)],
            "params": params, "same_params": len(set(pa) & set(pb)) - sum(k in pa and k in pb for k in params),
            "metrics": metrics, "tags_differing": tags}


def format_comparison(result: dict) -> str:
    a, b = result["runs"]
    lines = [f"A: {a['id']} {a['name']}", f"B: {b['id']} {b['name']}", "",
             f"settings that differ ({len(result['params'])}; {result['same_params']} equal):"]
    width = max([len(k) for k in result["params"]] + [10])
    lines += [f"  {k:<{width}}  {va!s:>24}  ->  {vb!s}" for k, (va, vb) in result["params"].items()] or ["  none"]
    lines += ["", "metrics (A -> B, relative change):"]
    width = max([len(k) for k in result["metrics"]] + [10])
    for k, m in result["metrics"].items():
        fmt = lambda v: "-" if v is None else f"{v:.6g}"
        change = "" if m["change"] is None else f"  ({m['change']:+.1%})"
        lines.append(f"  {k:<{width}}  {fmt(m['a']):>12}  ->  {fmt(m['b']):<12}{change}")
    if not result["metrics"]:
        lines.append("  none")
    return "\n".join(lines)


def plot_comparison(result: dict, path: Path) -> Path:
    """Bars of each shared metric's relative change from A to B (green: lower, red: higher)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [(k, m["change"]) for k, m in result["metrics"].items()
            if m["change"] is not None and math.isfinite(m["change"])]
    fig, ax = plt.subplots(figsize=(7, 0.35 * max(len(rows), 3) + 1.2))
    if rows:
        names, changes = zip(*rows)
        ax.barh(range(len(rows)), [100 * c for c in changes],
                color=["tab:green" if c < 0 else "tab:red" for c in changes])
        ax.set_yticks(range(len(rows)), names, fontsize=7)
        ax.invert_yaxis()
    else:
        ax.text(0.5, 0.5, "no metric in both runs", ha="center", va="center", transform=ax.transAxes)
    ax.axvline(0, color="0.3", lw=0.8)
    ax.set_xlabel("change from A to B (%)")
    a, b = result["runs"]
    ax.set_title(f"A {a['id'][:8]} ({a['name']})  vs  B {b['id'][:8]} ({b['name']})", fontsize=8)
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return path
