"""What a diagnosis answers when the data carry mismatch: a value at the end of its range is never a
confident answer, two candidates the data move alike are inseparable, and what no effect explains is
reported as such, distinct from nothing missing."""

import numpy as np
import pytest

from adaptigraph.discovery.probe import (Candidate, Diagnosis, Probe, _verdict, answer, probe_from_dict, probe_to_dict,
                                         unexplained, value_bracket)

X, Y, Z = np.eye(3)


def candidate(effect, value, gain, low=0.0, high=20.0, clears=True):
    return Candidate(effect, value, 1.0, gain, (gain - 0.05, gain + 0.05) if clears else (-0.02, 0.02),
                     null_gain=0.0, null_threshold=0.02 if clears else 0.5, range=(low, high))


def probe(candidates, signatures, base=0.01):
    return Probe("rope", {}, base, candidates, {"stiffness": Z, **signatures}, (2, 2))


@pytest.mark.parametrize("value, at_end", [(0.0, True), (0.3, True), (0.5, False), (19.7, True), (10.0, False)])
def test_a_value_within_two_percent_of_a_range_end_is_at_the_end(value, at_end):
    assert candidate("damping", value, 0.2).at_range_end is at_end


def test_a_value_at_the_end_of_its_range_is_never_the_answer_and_the_reason_is_given():
    damping = candidate("damping", 20.0, 0.3)  # clears its null, fitted at the top of [0, 20]
    friction = candidate("table_friction", 0.7, 0.01, 0.05, 1.5, clears=False)
    result = probe([damping, friction], {"damping": X, "table_friction": Y})
    found, verdict, reasons = _verdict(result, ["stiffness"])
    assert found == "none" and "end of the range searched" in reasons[0] and "damping" in reasons[0]
    tilt = candidate("table_tilt", 0.2, 0.35, -0.35, 0.35)  # a second, inside its range, explaining more: the answer
    assert answer(probe([damping, tilt], {"damping": X, "table_tilt": Y}), ["stiffness"]) == "table_tilt"


def test_a_value_beyond_the_declared_range_but_inside_the_searched_one_is_named_and_said_to_be_beyond():
    """A rig's friction of 1.4 slides like 1.6 in the simulator: the search goes 20% of the range beyond its
    declared end, and a value fitted there is the answer, with the verdict saying where it lies; one at the
    end of the wider range searched is still the search running out."""
    def friction(value):
        return Candidate("table_friction", value, 0.5, 0.4, (0.3, 0.5), null_gain=0.0, null_threshold=0.05,
                         range=(0.0, 1.79), declared=(0.05, 1.5))
    beyond = friction(1.62)
    assert beyond.beyond_declared and not beyond.at_range_end
    found, verdict, _ = _verdict(probe([beyond], {"table_friction": X}), ["stiffness"])
    assert found == "table_friction" and "beyond its declared range [0.05, 1.5]" in verdict
    inside = friction(1.2)
    assert not inside.beyond_declared and _verdict(probe([inside], {"table_friction": X}), ["stiffness"])[1] == \
        "missing effect: table_friction"
    end = friction(1.78)  # within 2% of the declared width (0.029) of the searched end
    found, _, reasons = _verdict(probe([end], {"table_friction": X}), ["stiffness"])
    assert end.at_range_end and found == "none" and "[0, 1.79] (declared [0.05, 1.5])" in reasons[0]
    assert probe_from_dict(probe_to_dict(probe([beyond], {"table_friction": X}))).candidates[0].declared == (0.05, 1.5)


def test_a_value_at_its_default_is_never_the_answer_its_gain_is_the_properties_refit():
    tilt = Candidate("table_tilt", 0.0057, 0.0, 0.17, (0.12, 0.22), null_gain=0.0, null_threshold=0.05,
                     range=(-0.35, 0.35))  # 0.0057 rad: within 2% of the range (0.014) from the default
    assert tilt.at_default and not tilt.at_range_end
    found, verdict, reasons = _verdict(probe([tilt], {"table_tilt": X}), ["stiffness"])
    assert found == "none" and "at its default" in reasons[0]
    moved = Candidate("table_tilt", 0.105, 0.0, 0.17, (0.12, 0.22), null_gain=0.0, null_threshold=0.05,
                      range=(-0.35, 0.35))  # the protocol's small amplitude: named
    assert answer(probe([moved], {"table_tilt": X}), ["stiffness"]) == "table_tilt"


def test_two_candidates_that_clear_their_nulls_and_move_the_data_alike_are_inseparable():
    friction = candidate("table_friction", 0.9, 0.3, 0.05, 1.5)
    damping = candidate("damping", 8.0, 0.25)
    found, verdict, reasons = _verdict(probe([friction, damping], {"table_friction": X, "damping": X}), ["stiffness"])
    assert found == "none" and verdict == "inseparable: table_friction or damping" and "interaction" in reasons[-1]
    # told apart by the data (orthogonal signatures): the better one is named
    assert answer(probe([friction, damping], {"table_friction": X, "damping": Y}), ["stiffness"]) == "table_friction"
    # alike, but one explains clearly more (its bootstrap gains above the other's): named too
    damping = candidate("damping", 8.0, 0.1)
    assert answer(probe([friction, damping], {"table_friction": X, "damping": X}), ["stiffness"]) == "table_friction"


def test_drag_and_friction_recorded_at_one_speed_are_inseparable_whatever_the_signatures_say():
    """The registry declares that only pushes at speeds spanning x3 tell damping from table friction:
    below that span the best of the pair is not named, even where these data move the two apart."""
    from adaptigraph.discovery.probe import judge
    from registry import get_material

    rope = get_material("rope")
    assert rope.effects["damping"].separated_by_speeds == rope.effects["table_friction"].separated_by_speeds == 3.0
    friction = candidate("table_friction", 0.9, 0.3, *rope.effects["table_friction"].range)
    damping = candidate("damping", 8.0, 0.0, *rope.effects["damping"].range, clears=False)
    tilt = candidate("table_tilt", 0.2, 0.0, *rope.effects["table_tilt"].range, clears=False)

    def judged(speeds, candidates=(friction, damping, tilt)):
        measured = probe(list(candidates), {"table_friction": X, "damping": Y, "table_tilt": (X + Y) / np.sqrt(2)})
        measured.speeds = speeds
        return judge(rope, measured, probe([], {}, base=0.005))

    one = judged((0.1, 0.1, 0.1, 0.1))
    assert one.answer == "none" and one.verdict == "inseparable: table_friction or damping"
    assert "x3" in one.reasons[-1] and "x1" in one.reasons[-1] and "0.1-0.1 m/s" in one.reasons[-1]
    assert judged((0.1, 0.2, 0.1, 0.2)).answer == "none"  # x2: still too narrow
    assert judged((0.1, 0.5, 0.1, 0.5)).answer == "table_friction"  # the protocol's x5
    assert judged(()).answer == "table_friction"  # speeds unknown (a probe cached before they were kept)
    # an effect that declares no speed span is named at one speed
    tilted = candidate("table_tilt", 0.2, 0.3, *rope.effects["table_tilt"].range)
    weak = candidate("table_friction", 0.9, 0.0, *rope.effects["table_friction"].range, clears=False)
    assert judged((0.1,) * 4, (tilted, damping, weak)).answer == "table_tilt"


def test_the_recorded_speeds_survive_the_null_file():
    import json

    measured = probe([candidate("damping", 8.0, 0.3)], {"damping": X})
    measured.speeds = (0.1, 0.5)
    back = probe_from_dict(json.loads(json.dumps(probe_to_dict(measured))))
    assert back.speeds == (0.1, 0.5) and back.speed_span() == pytest.approx(5.0)
    assert probe_from_dict({**probe_to_dict(measured), "speeds": []}).speeds == ()


def test_unexplained_error_is_what_the_answer_leaves_against_the_null():
    tilt = candidate("table_tilt", 0.2, 0.6, -0.35, 0.35)
    measured, null = probe([tilt], {"table_tilt": X}, base=0.010), probe([], {}, base=0.0005)
    left = unexplained(measured, null, "table_tilt")
    assert left["mm"] == pytest.approx(4.0) and left["share"] == pytest.approx(0.4)
    assert left["null_mm"] == pytest.approx(0.5) and left["ratio_to_null"] == pytest.approx(8.0)
    assert unexplained(measured, null, "none")["mm"] == pytest.approx(10.0)


def test_the_range_survives_the_null_file_and_older_files_without_it_read():
    d = probe_to_dict(probe([candidate("damping", 20.0, 0.3)], {"damping": X}))
    import json

    back = probe_from_dict(json.loads(json.dumps(d)))
    assert back.candidates[0].range == (0.0, 20.0) and back.candidates[0].at_range_end
    for c in d["candidates"]:
        del c["range"]
    assert probe_from_dict(d).candidates[0].at_range_end is False


def test_diagnosis_verdicts_from_the_probe(monkeypatch):
    """diagnose(): mismatch far above the null with nothing named is "model mismatch", near it "nothing"."""
    import adaptigraph.discovery.probe as module
    from registry import get_material

    rope = get_material("rope")
    weak = [candidate(n, rope.effects[n].default, 0.0, *rope.effects[n].range, clears=False) for n in rope.effects]
    for base, verdict in ((0.010, "model mismatch that no declared effect explains"), (0.0006, "nothing is missing")):
        measured = probe(weak, {n: v for n, v in zip(rope.effects, (X, Y, X + Y, Y + Z))}, base=base)
        monkeypatch.setattr(module, "probe", lambda *a, **k: measured)
        result = module.diagnose(rope, [], probe([], {}, base=0.0005))
        assert isinstance(result, Diagnosis) and result.answer == "none" and result.verdict == verdict


def test_an_effect_the_registry_declares_absorbed_is_never_named_and_the_pair_is_reported():
    """Rope mass: only EI/m moves a rope, so a fitted stiffness takes up a hidden mass whatever it gains
    (simulated end to end by test_probe_effects.py's slow test and bench/bench_discovery.py)."""
    from adaptigraph.discovery.probe import judge
    from registry import get_material

    rope = get_material("rope")
    mass = candidate("mass", 0.05, 0.4, *rope.effects["mass"].range)  # clears its null, inside its range
    others = [candidate(n, rope.effects[n].default, 0.0, *rope.effects[n].range, clears=False)
              for n in ("table_friction", "damping", "table_tilt")]
    measured = probe([mass, *others], {"mass": X, "table_friction": Y, "damping": X + Y, "table_tilt": Y + Z})
    result = judge(rope, measured, probe([], {}, base=0.005))
    assert result.answer == "none" and result.probe.candidates[0].effect == "mass"
    assert any({c["a"], c["b"]} == {"stiffness", "mass"} for c in result.confusions)


def test_a_value_the_nulls_own_data_accept_is_shared_with_it_and_not_named():
    """A control recorded on the same rig carries the rig's mismatch (pymunk ropes slide as the simulator's
    do at a table friction of ~0.55): measurements that fit friction there, against a null whose own search
    stopped at the default (a zero-width threshold), are answered "none" with the reason, because the
    null's held-out pushes do as well at that value; a value the null's pushes reject is named."""
    import json

    from adaptigraph.discovery.probe import judge, null_gain_at
    from registry import get_material

    rope = get_material("rope")
    span = rope.effects["table_friction"].range
    held = np.array([4e-3, 5e-3, 3e-3, 6e-3])  # the null's base errors on its 4 held-out pushes
    along = {0.05: 3.0 * held, 0.5: held, 0.6: held * [0.97, 1.04, 0.98, 1.02], 0.9: 1.5 * held, 1.5: 3.0 * held}
    stopped = Candidate("table_friction", 0.5, 0.5, 0.0, (0.0, 0.0), samples=np.zeros(400), range=span,
                        reference=[(v, e.tolist()) for v, e in along.items()])
    null = Probe("rope", {}, float(held.mean()), [stopped], {"stiffness": Z, "table_friction": Y}, (4, 4),
                 held_base=held)
    null = probe_from_dict(json.loads(json.dumps(probe_to_dict(null))))  # the reference survives the null's file

    draws = np.random.default_rng(0).integers(0, 4, size=(400, 4))
    gain, samples = null_gain_at(null, null.candidates[0].reference, 0.58, draws)
    at = 0.2 * held + 0.8 * held * np.array([0.97, 1.04, 0.98, 1.02])  # linear between 0.5 and 0.6
    assert gain == pytest.approx((held - at).sum() / held.sum()) and samples.shape == (400,)
    assert null_gain_at(null, null.candidates[0].reference, 0.9, draws)[0] == pytest.approx(-0.5)

    def judged(value):
        found = Candidate("table_friction", value, 0.5, 0.3, (0.2, 0.4), range=span)
        return judge(rope, probe([found], {"table_friction": Y}), null)

    shared = judged(0.58)
    c = shared.probe.candidates[0]
    assert c.clears_null and c.shared and c.null_at_value_interval[0] < 0 <= c.null_at_value_interval[1]
    assert shared.answer == "none" and shared.verdict == "model mismatch that no declared effect explains"
    assert "accept" in shared.reasons[0] and "0.58" in shared.reasons[0]
    changed = judged(0.9)
    assert changed.answer == "table_friction" and not changed.probe.candidates[0].shared
    assert changed.probe.candidates[0].null_at_value_interval[1] == pytest.approx(-0.5)
    assert changed.ranking()[0]["null_at_value"] == pytest.approx(-0.5)
    # a null without the reference (simulated before it was kept, or not a null's probe): no such test
    plain = probe_from_dict({**probe_to_dict(null), "held_base": []})
    assert judge(rope, probe([Candidate("table_friction", 0.58, 0.5, 0.3, (0.2, 0.4), range=span)],
                             {"table_friction": Y}), plain).answer == "table_friction"


def test_an_effect_explaining_less_than_one_that_is_no_confident_answer_is_not_named():
    """A table friction of 1.4 recorded by another engine was fitted at the end of its range (never an
    answer) explaining 87% of the error; damping cleared its null with 36% and was named: a confident
    wrong name. A control whose damping, at its default, gained 37% (the properties' refit) had a tilt
    named with 10%. Whatever explains more but is no answer leaves the lesser one unconfident."""
    friction = candidate("table_friction", 1.5, 0.87, 0.05, 1.5)  # at its range end
    damping = candidate("damping", 10.0, 0.36)
    for signatures in ({"table_friction": X, "damping": X}, {"table_friction": X, "damping": Y}):
        found, verdict, reasons = _verdict(probe([friction, damping], signatures), ["stiffness"])
        assert found == "none" and verdict == "", reasons
        assert "table_friction explains more of the error than damping (87% against 36%)" in reasons[-1]
        assert "the end of its range" in reasons[-1]
    refit = Candidate("damping", 1.17, 1.0, 0.37, (0.21, 0.53), null_gain=0.0, null_threshold=0.0, range=(0.0, 20.0))
    tilt = Candidate("table_tilt", -0.021, 0.0, 0.10, (0.06, 0.13), null_gain=0.0, null_threshold=0.0,
                     range=(-0.35, 0.35))
    found, _, reasons = _verdict(probe([refit, tilt], {"damping": X, "table_tilt": Y}), ["stiffness"])
    assert found == "none" and "at its default" in reasons[-1]
    # what explains more only below its null blocks too; what explains less does not
    loose = candidate("table_friction", 0.85, 0.75, 0.05, 1.5, clears=False)
    assert answer(probe([loose, damping], {"table_friction": X, "damping": Y}), ["stiffness"]) == "none"
    loose.gain = 0.2
    assert answer(probe([loose, damping], {"table_friction": X, "damping": Y}), ["stiffness"]) == "damping"


def test_leaving_each_object_out_tells_one_shared_effect_from_a_knob_soaking_up_one_objects_mismatch():
    """Two ropes, two fit pushes each, an effect tried at 1 (its default), 1.8 and 3. Where both ropes'
    errors fall at 1.8, the value the other rope fits carries over and removes what it removes in-sample;
    where only one rope's fall (its mismatch looks like drag, the other's not), the other rope's value is
    the default for the first (nothing removed) and 1.8 costs the second: the pooled gain is below 0."""
    from adaptigraph.discovery.probe import leave_one_out

    fit_mask = np.array([True, True, False, True, True, False])
    owner = np.array([0, 0, 0, 1, 1, 1])
    base = np.array([2.0, 4.0, 3.0, 2.0, 2.0, 3.0])
    draws = np.random.default_rng(0).integers(0, 4, size=(400, 4))
    nan = np.nan
    shared = {1.0: base, 1.8: np.array([1.0, 2.0, nan, 1.0, 1.5, nan]), 3.0: np.array([1.5, 3.0, nan, 1.8, 1.9, nan])}
    gain, (low, high), values = leave_one_out(base, shared, fit_mask, owner, draws)
    assert values == [1.8, 1.8] and gain == pytest.approx((1 + 2 + 1 + 0.5) / 10) and 0 < low <= gain <= high
    alone = {1.0: base, 1.8: np.array([1.0, 2.0, nan, 2.4, 2.6, nan]), 3.0: np.array([1.5, 3.0, nan, 2.8, 3.0, nan])}
    gain, (low, high), values = leave_one_out(base, alone, fit_mask, owner, draws)
    assert values == [1.0, 1.8] and gain == pytest.approx((0 + 0 - 0.4 - 0.6) / 10) and high < 0
    # one object: nothing to leave out
    assert np.isnan(leave_one_out(base[:3], {v: e[:3] for v, e in shared.items()}, fit_mask[:3], owner[:3],
                                  draws)[0])


def test_a_value_that_does_not_carry_over_from_object_to_object_is_not_named_and_the_reason_is_given():
    """A control recorded at 64 particles, 20 Hz and 1 mm of noise had damping named at 1.79 /s (gain
    25.5%, clearing a null whose own search stopped at the default): a value one rope wanted."""
    damping = candidate("damping", 1.79, 0.255)
    damping.loo_gain, damping.loo_interval, damping.loo_values = -0.08, (-0.2, 0.03), [1.0, 1.79]
    assert not damping.consistent and damping.as_dict()["consistent"] is False
    found, verdict, reasons = _verdict(probe([damping], {"damping": X}), ["stiffness"])
    assert found == "none" and "leave-one-object-out gain -8.0%" in reasons[0] and "1, 1.79" in reasons[0]
    damping.loo_gain, damping.loo_interval, damping.loo_values = 0.2, (0.1, 0.3), [1.8, 1.78]
    assert damping.consistent and answer(probe([damping], {"damping": X}), ["stiffness"]) == "damping"
    restored = probe_from_dict(probe_to_dict(probe([damping], {"damping": X}))).candidates[0]
    assert restored.loo_interval == (0.1, 0.3) and restored.loo_values == [1.8, 1.78]
    # one object: consistent by default (nothing to leave out), as files written before the check read
    assert candidate("damping", 1.79, 0.255).consistent


def test_the_report_marks_a_value_that_does_not_carry_over_only_where_it_decides():
    from adaptigraph.discovery.report import _loo

    damping = candidate("damping", 1.79, 0.255)
    damping.loo_gain, damping.loo_interval, damping.loo_values = -1.71, (-3.17, 0.144), [1.79, 4.33]
    assert _loo(damping) == "-171.0% [-317.0%, +14.4%] at 1.79, 4.33 (not shared)"
    # at its default a candidate removes nothing in-sample or out (a bound of 0): no mark, it is no answer anyway
    idle = candidate("damping", 1.0, 0.0, clears=False)
    idle.loo_gain, idle.loo_interval, idle.loo_values = 0.0, (0.0, 0.0), [1.0, 1.0]
    assert not idle.consistent and _loo(idle) == "+0.0% [+0.0%, +0.0%] at 1, 1"
    assert _loo(candidate("damping", 1.79, 0.255)) == ""  # one object: nothing left out


def test_a_fitted_value_is_bracketed_by_the_nearest_values_tried_and_the_bracket_survives_the_file():
    tried = {0.0: None, 1.0: None, 3.3: None, 0.486: None, 0.62: None, 0.3: None}  # the keys: values tried
    assert value_bracket(0.486, tried, 0.0, 24.0) == (0.3, 0.62)
    assert value_bracket(0.0, tried, 0.0, 24.0) == (0.0, 0.3)  # at the range's end: the end itself
    assert value_bracket(3.3, tried, 0.0, 24.0) == (1.0, 24.0)  # nothing tried above: the range's end
    import json

    damping = candidate("damping", 8.0, 0.3)
    damping.bracket = (6.7, 9.1)
    d = probe_to_dict(probe([damping], {"damping": X}))
    assert probe_from_dict(json.loads(json.dumps(d))).candidates[0].bracket == (6.7, 9.1)
    for c in d["candidates"]:
        del c["bracket"]
    assert all(np.isnan(probe_from_dict(d).candidates[0].bracket))  # a file written before brackets reads


def test_speed_classes_split_where_a_push_is_more_than_half_again_faster_than_the_next_slower():
    from adaptigraph.discovery.probe import speed_strata

    assert speed_strata([0.5, 0.1, 0.5, 0.1]).tolist() == [1, 0, 1, 0]
    assert speed_strata([0.10, 0.12, 0.14, 0.5]).tolist() == [0, 0, 0, 1]  # a chain of near speeds is one class
    assert speed_strata([0.3, 0.3]).tolist() == [0, 0] and speed_strata([]).tolist() == []


def test_a_stratified_resample_keeps_each_speed_class_count_and_the_plain_one_is_unchanged():
    """2 slow and 2 fast held-out pushes: 1 in 16 plain resamples holds no fast push (a table friction shows
    in the fast ones), none of the stratified; without strata the draws are the generator's plain ones."""
    from adaptigraph.discovery.probe import resamples, speed_strata

    strata = speed_strata([0.1, 0.5, 0.1, 0.5])
    fast = np.flatnonzero(strata == 1)
    plain = resamples(np.random.default_rng(0), 4, 4000)
    assert np.array_equal(plain, np.random.default_rng(0).integers(0, 4, size=(4000, 4)))
    assert np.isin(plain, fast).sum(axis=1).min() == 0
    assert abs(np.mean(~np.isin(plain, fast).any(axis=1)) - 1 / 16) < 0.015
    drawn = resamples(np.random.default_rng(0), 4, 4000, strata)
    assert (strata[drawn] == strata).all()  # each position drawn from its own class
    assert len(np.unique(drawn[:, 1])) == 2 and set(np.unique(drawn[:, 1])) == set(fast)


def test_the_bootstrap_strata_survive_the_null_file_and_calibrate_resamples_the_null_within_them():
    from adaptigraph.discovery.probe import calibrate

    null = probe([Candidate("table_friction", 0.5, 0.5, 0.0, (0.0, 0.0), samples=np.zeros(3),
                            reference=[(0.5, [1.0, 1.0, 1.0, 1.0]), (1.5, [1.0, 0.0, 1.0, 0.0])])], {"table_friction": X})
    null.held_base, null.held_strata = np.ones(4), (0, 1, 0, 1)
    assert probe_from_dict(probe_to_dict(null)).held_strata == (0, 1, 0, 1)
    legacy = probe_to_dict(null)
    del legacy["held_strata"]
    assert probe_from_dict(legacy).held_strata == ()
    # at 1.5 the null's fast pushes (class 1) gain everything, its slow ones nothing: resampled within the
    # classes every resample gains half; unstratified, some resamples hold no fast push and gain nothing
    measured = probe([Candidate("table_friction", 1.5, 0.5, 0.8, (0.7, 0.9))], {"table_friction": X})
    low = calibrate(measured, null).candidates[0].null_at_value_interval
    assert low == pytest.approx((0.5, 0.5))
    null.held_strata = ()
    plain = calibrate(probe([Candidate("table_friction", 1.5, 0.5, 0.8, (0.7, 0.9))], {"table_friction": X}), null)
    assert plain.candidates[0].null_at_value_interval[0] < 0.5 - 1e-9
