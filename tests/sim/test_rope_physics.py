"""The rope simulator against closed-form mechanics: Euler-Bernoulli cantilever, Coulomb incline."""

import math

import numpy as np
import pytest

from sim.rope import CONTACT_MARGIN, GRAVITY, RopeSimulator

RADIUS = 0.005


@pytest.fixture(scope="module")
def sim():
    return RopeSimulator(max_particles=64)


def params(**overrides):
    base = dict(stiffness=1e-3, table_friction=0.5, mass=0.02, damping=0.0, table_tilt=0.0)
    return {**base, **overrides}


def straight(n, length, axis=0, height=RADIUS):
    x = np.zeros((n, 3))
    x[:, axis] = np.linspace(0.0, length, n)
    x[:, 2] = height
    return x


@pytest.mark.parametrize("ei", [0.03, 0.1])
def test_cantilever_tip_deflection_matches_euler_bernoulli(sim, ei):
    n, length, mass = 40, 0.2, 0.02
    clamped = np.zeros(n, bool)
    clamped[:2] = True  # clamped end: the first segment is held horizontal
    sim.reset(straight(n, length, height=0.5), RADIUS, params(stiffness=ei, mass=mass, damping=60.0),
              clamped=clamped, table=False)
    sim.advance(0.6)
    assert np.abs(sim.velocities()).max() < 1e-6, "beam must be at rest before comparing with statics"
    w = mass * GRAVITY / length  # weight per unit length, N/m
    expected = w * length**4 / (8 * ei)  # δ = wL⁴/(8EI)
    assert expected < 0.05 * length, "test must stay in the small-deflection regime"
    deflection = 0.5 - sim.positions()[-1, 2]
    assert deflection == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("tilt, mu", [(0.3, 0.1), (0.25, 0.05)])
def test_sliding_down_incline_accelerates_at_coulomb_rate(sim, tilt, mu, axis):
    x = straight(30, 0.25, axis=axis)
    sim.reset(x, RADIUS, params(table_friction=mu, table_tilt=tilt))
    duration = 0.5
    sim.advance(duration)
    moved = sim.positions()[:, 0].mean() - x[:, 0].mean()
    a = GRAVITY * (math.sin(tilt) - mu * math.cos(tilt))  # a = g(sinθ − μ_k cosθ)
    assert moved == pytest.approx(0.5 * a * duration**2, rel=0.05)
    assert np.allclose(sim.positions()[:, 1], x[:, 1], atol=1e-9), "no motion across the slope"


@pytest.mark.parametrize("tilt, mu", [(0.3, 0.4), (0.2, 0.25)])
def test_no_sliding_when_tan_theta_below_mu(sim, tilt, mu):
    assert math.tan(tilt) < mu
    x = straight(30, 0.25)
    sim.reset(x, RADIUS, params(table_friction=mu, table_tilt=tilt))
    sim.advance(0.5)
    assert np.abs(sim.positions() - x).max() < 1e-9


def test_changing_parameters_needs_no_recompile(sim):
    sim.reset(straight(30, 0.25), RADIUS, params())
    sim.advance(0.05)
    compiled = sim._run._primal.compiled_kernels  # taichi's cache of compiled instances of this kernel
    before = len(compiled)
    assert before >= 1
    for ei in (1e-5, 1e-3):
        sim.reset(straight(20, 0.2), 0.004, params(stiffness=ei, table_friction=0.9, table_tilt=0.1, mass=0.05))
        sim.advance(0.05)
    assert len(compiled) == before


@pytest.mark.parametrize("offset", [0.003, 0.006, 0.01])  # m off the centreline: overlaps of 12, 9 and 5 mm
def test_a_stick_lowered_onto_the_rope_moves_it_aside_without_launching_it(sim, offset):
    """Coming down where rope lies, the stick moves it aside by centimetres at a few cm/s; as a correction of
    one substep the same move sent the rope flying at 3-5 m/s, 0.4-1.6 m in 0.3 s."""
    x = straight(30, 0.25)
    sim.reset(x, RADIUS, params())
    stick = 0.01
    at = np.array([0.125, offset])
    sim.set_tool(at, at, 0.1, stick)  # down on the rope, no travel
    sim.advance(0.3)
    moved = sim.positions()
    assert np.linalg.norm(moved[:, :2] - at, axis=1).min() >= stick + RADIUS - 1e-6  # out of the stick
    assert np.abs(moved - x).max() < 0.08
    assert np.abs(sim.velocities()).max() < 0.5  # m/s
    assert np.allclose(np.linalg.norm(np.diff(moved, axis=0), axis=1), 0.25 / 29, rtol=0.01)  # lengths kept


def test_a_finely_discretized_rope_lies_still_and_its_folds_still_collide(sim):
    """At 64 particles on 25 cm the spacing (4 mm) is below the radius, so particles two and three apart
    lie within the contact distance 2r of a straight rope at rest; as self-contacts they pushed it apart
    (a push launched such a rope a metre). Folded back onto itself, its arms must still keep 2r apart."""
    radius, n = 0.006, 64
    x = straight(n, 0.25, height=radius)
    sim.reset(x, radius, params())
    sim.advance(0.3)
    assert np.abs(sim.positions() - x).max() < 1e-6 and np.abs(sim.velocities()).max() < 1e-5

    spacing = 0.25 / (n - 1)
    arc = int(round(np.pi * 0.004 / spacing))  # a hairpin of 4 mm radius: arms 8 mm apart, inside 2r = 12 mm
    arm = (n - arc) // 2
    path = np.concatenate([np.c_[np.arange(arm)[::-1] * spacing, np.full(arm, -0.004)],
                           np.c_[-0.004 * np.sin(np.linspace(0, np.pi, arc)), -0.004 * np.cos(np.linspace(0, np.pi, arc))],
                           np.c_[np.arange(n - arm - arc) * spacing, np.full(n - arm - arc, 0.004)]])
    folded = np.c_[path, np.full(n, radius)]
    sim.reset(folded, radius, params(stiffness=1e-7))
    sim.advance(0.2)
    moved = sim.positions()
    far = np.abs(np.subtract.outer(np.arange(n), np.arange(n))) >= arc + 4  # the arms' particles, not the bend's
    gaps = np.linalg.norm(moved[:, None] - moved[None], axis=2)[far]
    assert gaps.min() > 2 * radius * 0.95


def test_ropes_side_by_side_are_the_same_bits_as_one_at_a_time(sim):
    """Lanes of one simulator, each with its own parameters, time step, stick (one lowered onto its rope)
    and durations (one lane left standing for a while), end exactly where the one-rope simulator puts
    each rope; a lane of another particle count is refused."""
    lanes = RopeSimulator(max_particles=64, lanes=3)
    n = 40
    ropes = [(straight(n, 0.27), params(stiffness=3e-4, damping=1.0), ([0.1, -0.05], [0.1, 0.05])),
             (straight(n, 0.27), params(stiffness=2e-3, table_tilt=0.1), ([0.1, 0.002], [0.1, 0.08])),  # lowered on it
             (straight(n, 0.27, axis=1), params(stiffness=1e-3, table_friction=0.9), ([-0.05, 0.12], [0.05, 0.12]))]
    durations = [(0.13, 0.21, 0.3), (0.2, 0.0, 0.4), (0.05, 0.3, 0.1)]  # per rope: one advance after another

    expected = []
    for (x, p, (a, b)), steps in zip(ropes, durations):
        sim.reset(x, RADIUS, p)
        sim.set_tool(np.array(a), np.array(b), 0.1, 0.01)
        frames = []
        for d in steps:
            if d:
                sim.advance(d)
            frames.append(sim.positions())
        expected.append(frames)

    for q, (x, p, (a, b)) in enumerate(ropes):
        lanes.reset(x, RADIUS, p, lane=q)
        lanes.set_tool(np.array(a), np.array(b), 0.1, 0.01, lane=q)
    for k in range(3):
        lanes.advance_lanes([steps[k] for steps in durations])
        for q in range(3):
            assert np.array_equal(lanes.positions(q), expected[q][k]), (q, k)
    assert np.abs(expected[1][-1] - ropes[1][0]).max() > 0.01  # the pushes moved the ropes
    with pytest.raises(ValueError, match="one particle count"):
        lanes.reset(straight(30, 0.2), RADIUS, params(), lane=1)


def test_self_contacts_from_the_candidate_list_are_the_same_bits_as_every_pair():
    """The substep's self-contact sweep visits listed candidates only; the list is rebuilt as the ropes
    move, and a sweep in which a particle strays past the list's slack is redone over every pair. Either
    way each rope ends exactly where the sweep over every pair puts it: a hairpin pressed shut by the
    stick (its arms in contact) and a straight rope carried fast."""
    radius, n, spacing = 0.005, 40, 0.007
    arc = int(round(np.pi * 0.005 / spacing))
    arm = (n - arc) // 2
    path = np.concatenate([np.c_[np.arange(arm)[::-1] * spacing, np.full(arm, -0.0052)],
                           np.c_[-0.0052 * np.sin(np.linspace(0, np.pi, arc)), -0.0052 * np.cos(np.linspace(0, np.pi, arc))],
                           np.c_[np.arange(n - arm - arc) * spacing, np.full(n - arm - arc, 0.0052)]])
    hairpin = np.c_[path, np.full(n, radius)]
    ropes = [(hairpin, params(stiffness=1e-7), ([0.06, 0.04], [0.06, -0.01]), 0.1),
             (straight(n, 0.27), params(stiffness=3e-4, damping=1.0), ([0.12, -0.03], [0.12, 0.12]), 0.5)]
    sims = {m: RopeSimulator(max_particles=n, lanes=2, margin=m) for m in (None, CONTACT_MARGIN, 1e-4)}
    for s in sims.values():
        for q, (x, p, (a, b), speed) in enumerate(ropes):
            s.reset(x, radius, p, lane=q)
            s.set_tool(np.array(a), np.array(b), speed, 0.01, lane=q)
    far = np.abs(np.subtract.outer(np.arange(n), np.arange(n))) >= arc + 4  # the arms' particles, not the bend's
    closest = []
    for duration in (0.15, 0.2, 0.1, 0.25):
        for s in sims.values():
            s.advance_lanes([duration, duration])
        for m in (CONTACT_MARGIN, 1e-4):
            assert np.array_equal(sims[m].lane_positions(), sims[None].lane_positions()), (m, duration)
        pressed = sims[None].positions(0)
        closest.append(np.linalg.norm(pressed[:, None] - pressed[None], axis=2)[far].min())
    assert min(closest) < 2 * radius * 1.02  # the stick pressed the arms together: self-contacts acted
    assert np.abs(sims[None].positions(1) - ropes[1][0]).max() > 0.05  # the fast push carried the rope
    assert (sims[CONTACT_MARGIN].builds.to_numpy() > 4).all()  # the list followed the ropes
    assert sims[1e-4].fallbacks[0] > 0  # a hairpin contact moved a particle past a tiny slack: redone over every pair
    with pytest.raises(ValueError, match="margin"):
        RopeSimulator(max_particles=n, margin=-1.0)  # a list that could miss touching pairs
