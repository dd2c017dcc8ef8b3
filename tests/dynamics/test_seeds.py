"""Pooling the held-out comparison over training seeds: intervals of known synthetic cases."""

import numpy as np
import pytest

from adaptigraph.dynamics.seeds import aggregate, pooled_gap, t_interval, table

T_975_2 = 4.302652729911275  # Student t, 97.5% quantile, 2 degrees of freedom (tables)


def rows(values: dict[str, list[float]]) -> list[dict]:
    """Per-push rows: each object's pushes with these rollout Chamfer values."""
    return [{"episode": k, "push": i, "rollout_chamfer": v, "one_step_mse": v / 10, "rollout_mse": v / 5,
             "rollout_emd": v / 2} for k, vs in values.items() for i, v in enumerate(vs)]


def test_the_pooled_gap_averages_each_object_over_seeds_then_takes_a_t_interval_over_objects():
    a = [rows({"o1": [1.0, 1.0], "o2": [1.0], "o3": [1.0]}), rows({"o1": [2.0], "o2": [2.0], "o3": [2.0]})]
    # gaps b − a per seed: seed 0 (1, 2, 6), seed 1 (1, 4, 6); o1's pushes are averaged first
    b = [rows({"o1": [1.5, 2.5], "o2": [3.0], "o3": [7.0]}), rows({"o1": [3.0], "o2": [6.0], "o3": [8.0]})]
    g = pooled_gap(a, b)
    by_object = np.array([1.0, 3.0, 6.0])
    half = T_975_2 * by_object.std(ddof=1) / np.sqrt(3)
    assert g["mean"] == pytest.approx(10 / 3)
    assert (g["low"], g["high"]) == pytest.approx((10 / 3 - half, 10 / 3 + half))
    assert half == pytest.approx(6.2516, abs=1e-4)
    assert g["objects"] == 3 and g["seeds"] == 2 and g["fraction_better"] == 1.0 and g["seeds_better"] == 2
    assert [s["mean"] for s in g["per_seed"]] == pytest.approx([3.0, 11 / 3])


def test_a_gap_that_favours_the_other_method_is_negative_and_objects_must_match():
    a = [rows({"o1": [2.0], "o2": [3.0]})]
    b = [rows({"o1": [1.0], "o2": [3.5]})]
    g = pooled_gap(a, b)
    assert g["mean"] == pytest.approx(-0.25) and g["fraction_better"] == 0.5
    with pytest.raises(ValueError, match="same test objects"):
        pooled_gap(a, [rows({"o1": [1.0], "o9": [3.5]})])


def test_t_interval_against_a_hand_computation():
    x = np.array([1.0, 2.0, 4.0])
    low, high = t_interval(x)
    assert (low + high) / 2 == pytest.approx(7 / 3)
    assert (high - low) / 2 == pytest.approx(T_975_2 * np.std(x, ddof=1) / np.sqrt(3))
    assert np.isnan(t_interval(np.array([1.0]))[0])


def test_aggregate_reports_the_spread_of_each_method_over_seeds():
    def result(scale):
        ours, sep = rows({"o1": [1.0 * scale], "o2": [2.0 * scale]}), rows({"o1": [2.0 * scale], "o2": [3.0 * scale]})
        summary = lambda r: {m: float(np.mean([x[m] for x in r])) for m in  # noqa: E731
                             ("one_step_mse", "rollout_mse", "rollout_chamfer", "rollout_emd")}
        bins = lambda v: [{"low": i / 4, "high": (i + 1) / 4, "pushes": 1, "rollout_chamfer": v} for i in range(4)]  # noqa: E731
        steps = lambda v: [{"step": k + 1, "pushes": 2, "chamfer": v * (k + 1)} for k in range(3)]  # noqa: E731
        return {"property": "rope.stiffness", "methods": {
            "ours_true_phi": {"summary": summary(ours), "rows": ours, "bins": bins(scale), "by_step": steps(scale)},
            "separate_gnn": {"summary": summary(sep), "rows": sep, "bins": bins(2 * scale), "by_step": steps(2 * scale)}}}

    pooled = aggregate([result(1.0), result(2.0), result(3.0)], [0, 1, 2])
    ours = pooled["methods"]["ours_true_phi"]
    assert ours["rollout_chamfer"] == pytest.approx(3.0) and ours["rollout_chamfer_seed_std"] == pytest.approx(1.5)
    assert ours["per_seed"] == pytest.approx([1.5, 3.0, 4.5])
    assert pooled["methods"]["separate_gnn"]["bins"][0]["rollout_chamfer"] == pytest.approx(4.0)
    assert [x["chamfer"] for x in ours["by_step"]] == pytest.approx([2.0, 4.0, 6.0])  # each step's mean over seeds
    gap = pooled["gaps_vs_ours_true_phi"]["separate_gnn"]
    assert gap["mean"] == pytest.approx(2.0) and gap["seeds"] == 3 and gap["low"] == pytest.approx(2.0)

    one = aggregate([result(1.0)], [0])  # one seed has no spread: None, not NaN (NaN != NaN breaks reruns' equality)
    assert one["methods"]["ours_true_phi"]["rollout_chamfer_seed_std"] is None
    assert "—" in table(one) and one == aggregate([result(1.0)], [0])
