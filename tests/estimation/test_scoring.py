"""Scoring estimates on objects with known properties: rank correlation, and errors per property bin."""

import numpy as np
import pytest
from scipy import stats

from adaptigraph.estimation.adapt import Adaptation
from adaptigraph.estimation.evaluate import score
from adaptigraph.estimation.search import Estimate


def adaptation(true: float, estimated: float, before: float, after: float, at_truth: float = 1.0) -> Adaptation:
    estimate = Estimate(phi=np.array([estimated]), cost=0.0, mean=np.array([estimated]), std=np.array([0.1]),
                        outside_training_range=False, at_domain_edge=False)
    return Adaptation("e", {"stiffness": 0.0}, estimate, {"stiffness": 0.0}, np.array([true]), before, after,
                      "held-out pushes", error_truth=at_truth)


def test_score_ranks_and_bins_the_errors_before_and_after_by_true_property():
    cases = [adaptation(0.1, 0.2, 4.0, 2.0), adaptation(0.2, 0.1, 6.0, 4.0), adaptation(0.6, 0.5, 3.0, 3.5),
             adaptation(0.9, 0.95, 5.0, 1.0, 2.0), adaptation(1.05, 0.9, 7.0, 9.0, 4.0)]  # the last lies past the range
    s = score(cases)
    assert s["spearman"][0] == pytest.approx(0.8)  # one swapped pair among five: 1 - 6 * 2 / (5 * 24)
    assert s["error_before"] == pytest.approx(5.0) and s["error_after"] == pytest.approx(3.9)
    bins = s["bins"]
    assert [b["objects"] for b in bins] == [2, 0, 1, 2]
    assert (bins[0]["error_before"], bins[0]["error_after"]) == pytest.approx((5.0, 3.0))
    assert np.isnan(bins[1]["error_after"])
    assert (bins[3]["error_before"], bins[3]["error_after"]) == pytest.approx((6.0, 5.0))
    assert bins[3]["error_truth"] == pytest.approx(3.0) and s["error_truth"] == pytest.approx(1.8)
    # the paired change after - before: -4 and +2 in the last bin; Student's t with 1 degree of freedom
    half = stats.t.ppf(0.975, 1) * np.std([-4.0, 2.0], ddof=1) / np.sqrt(2)
    assert bins[3]["change_interval"] == pytest.approx([-1.0 - half, -1.0 + half])
    assert bins[0]["change_interval"] == pytest.approx([-2.0, -2.0])
    assert all(np.isnan(bins[2]["change_interval"]))  # one object: no interval
