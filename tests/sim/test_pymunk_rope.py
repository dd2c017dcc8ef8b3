"""The pymunk rope (a second engine, for mismatched measurements) against closed-form mechanics."""

import math

import numpy as np
import pymunk
import pytest

from registry import get_material
from sim.pymunk_rope import GRAVITY, MM, PymunkRopeScene

RADIUS = 0.005


def params(**overrides):
    base = dict(stiffness=1e-3, table_friction=0.5, mass=0.02, damping=0.0, table_tilt=0.0)
    return {**base, **overrides}


def scene_with(points, **overrides):
    scene = PymunkRopeScene(get_material("rope"), segments=len(points) - 1)
    scene.radius = RADIUS
    scene.lay(points, params(**overrides))
    return scene


def straight(n, length, axis=0):
    x = np.zeros((n, 2))
    x[:, axis] = np.linspace(0.0, length, n)
    return x + 0.3


@pytest.mark.parametrize("ei", [2e-3, 5e-3])
def test_in_plane_cantilever_tip_deflection_matches_euler_bernoulli(ei):
    """A rope along y, its first segment clamped, loaded by the tilt's in-plane weight along x."""
    n, length, mass, tilt = 31, 0.2, 0.02, 0.05
    scene = scene_with(straight(n, length, axis=1), stiffness=ei, mass=mass, table_friction=0.0, table_tilt=tilt,
                       damping=30.0)
    first = scene.bodies[0]
    for joint in (pymunk.PivotJoint(scene.space.static_body, first, tuple(first.position), (0, 0)),
                  pymunk.GearJoint(scene.space.static_body, first, first.angle, 1.0)):
        scene.space.add(joint)
    scene.advance(2.0)
    w = mass * 9.81 * math.sin(tilt) / length  # N/m
    span = length - length / (n - 1) / 2  # from the clamp (the first segment's centre) to the tip
    expected = w * span ** 4 / (8 * ei)
    assert expected < 0.05 * length, "test must stay in the small-deflection regime"
    deflection = scene.positions()[-1, 0] - 0.3
    assert deflection == pytest.approx(expected, rel=0.08)


@pytest.mark.parametrize("tilt, mu", [(0.3, 0.1), (0.25, 0.05)])
def test_sliding_down_incline_accelerates_at_coulomb_rate(tilt, mu):
    scene = scene_with(straight(26, 0.25, axis=1), table_friction=mu, table_tilt=tilt)
    before = scene.positions()[:, 0].mean()
    t = 0.4
    scene.advance(t)
    a = 9.81 * (math.sin(tilt) - mu * math.cos(tilt))
    assert scene.positions()[:, 0].mean() - before == pytest.approx(0.5 * a * t ** 2, rel=0.03)


def test_a_segments_friction_brakes_a_spin_at_coulombs_rate_and_hardly_while_it_slides_along_itself():
    """Friction at each contact point opposes that point's velocity. Spinning in place, a segment of length
    l stops at the rate of a uniform rod's friction torque mu m g l / 4; sliding along itself at 1 m/s, its
    points' velocities lie within 7 deg of its axis, so the same friction slows the slide at mu g and
    barely brakes the spin (caps on the force and on the torque apart would brake it as fast as in place)."""
    mu, t, spin = 0.5, 0.05, 10.0

    def after(speed):
        scene = scene_with(np.array([[0.3, 0.3], [0.35, 0.3]]), table_friction=mu)
        (body,) = scene.bodies
        body.velocity, body.angular_velocity = (speed * MM, 0.0), spin
        scene.advance(t)
        return body, scene.length

    body, length = after(0.0)
    braking = mu * 0.02 * GRAVITY * length / 4 / body.moment  # rad/s^2
    assert spin - braking * t > 0.0, "the test must end before the spin stops"
    assert body.angular_velocity == pytest.approx(spin - braking * t, rel=0.02, abs=1e-3)
    body, _ = after(1.0)
    assert spin - body.angular_velocity < 0.15 * braking * t
    assert body.velocity.x / MM == pytest.approx(1.0 - mu * 9.81 * t, rel=0.01)


def test_nothing_slides_when_friction_holds():
    scene = scene_with(straight(26, 0.25), table_friction=0.5, table_tilt=0.3)  # tan 0.3 = 0.31 < 0.5
    before = scene.positions()
    scene.advance(0.5)
    assert np.abs(scene.positions() - before).max() < 1e-4


def test_a_push_at_the_middle_folds_a_soft_rope_and_carries_a_stiff_one_straight_without_entering_it():
    rope = get_material("rope")
    sags, carried = [], []
    for ei in (2e-5, 2e-3):
        scene = scene_with(straight(36, 0.28), stiffness=ei)
        start = scene.positions()
        mid = (start[17, :2] + start[18, :2]) / 2
        scene.start_push(mid + [0.0, -0.03], mid + [0.0, 0.07], 0.1, rope.tool.radius)
        gaps = []
        for _ in range(20):
            scene.advance(0.05)
            gaps.append(np.min(np.linalg.norm(scene.positions()[:, :2] - scene.tool_position(scene.time), axis=1)))
        scene.end_push()
        end = scene.positions()
        assert min(gaps) > rope.tool.radius + RADIUS - 1e-3  # contact, not penetration (points are joints)
        chord = (end[-1, :2] - end[0, :2]) / np.linalg.norm(end[-1, :2] - end[0, :2])
        sags.append(np.abs((end[:, :2] - end[0, :2]) @ np.array([-chord[1], chord[0]])).max())
        moved = np.linalg.norm(end - start, axis=1)
        carried.append(min(moved[0], moved[-1]) / moved[17])
    assert sags[0] > 0.05 and sags[1] < 0.015, sags  # folds round the stick / stays straight
    assert carried[0] < 0.5 < 0.8 < carried[1], carried  # its ends left behind / moved with it


def test_same_seed_same_episode_bytes():
    from sim.episode import simulate_episode

    rope = get_material("rope").model_copy(update={"simulator": "pymunk_rope"})
    a, b = (simulate_episode(rope, 2, 11, "000000") for _ in range(2))
    assert a.pushes[0].object.shape[1] == rope.particles.recorded
    for p, q in zip(a.pushes, b.pushes):
        assert p.object.tobytes() == q.object.tobytes() and p.tool.tobytes() == q.tool.tobytes()


def test_the_stiffening_law_is_linear_for_small_bends_and_steeper_beyond_with_a_bounded_slope():
    from sim.pymunk_rope import STIFFENED, stiffening

    law, spring = stiffening(2.0, 0.1), pymunk.DampedRotarySpring(pymunk.Body(1, 1), pymunk.Body(1, 1), 0.0, 2.0, 0.0)
    assert law(spring, 1e-4) == pytest.approx(2.0 * 1e-4, rel=1e-5)  # k θ for θ << θ0 (Chipmunk's sign)
    assert law(spring, 0.05) == pytest.approx(2.0 * 0.05 * 1.25) and law(spring, -0.05) == -law(spring, 0.05)
    assert law(spring, 0.1) == pytest.approx(2.0 * 0.2)  # 2 k θ0 at the knee
    angles = np.linspace(-0.5, 0.5, 2001)
    slope = np.diff([law(spring, a) for a in angles]) / np.diff(angles)
    assert slope.min() > 2.0 * 0.99 and slope.max() <= 2.0 * STIFFENED * 1.001  # k to 4 k: continuous, stable


def test_a_stiffening_cantilever_deflects_as_its_moment_curvature_law_integrates():
    """Clamped as in the linear test, loaded so that the linear law's root curvature is twice the knee: the
    tip deflection is the small-slope integral of the curvature that solves EI κ (1 + (κ/κ0)²) = M(s)."""
    from scipy.optimize import brentq

    from sim.pymunk_rope import StiffeningRopeScene

    n, length, mass, tilt, ei, knee = 31, 0.2, 0.02, 0.05, 2e-3, 0.2
    scene = StiffeningRopeScene(get_material("rope"), segments=n - 1)
    scene.stiffening_curvature, scene.radius = knee, RADIUS
    scene.lay(straight(n, length, axis=1), params(stiffness=ei, mass=mass, table_friction=0.0, table_tilt=tilt,
                                                  damping=30.0))
    first = scene.bodies[0]
    for joint in (pymunk.PivotJoint(scene.space.static_body, first, tuple(first.position), (0, 0)),
                  pymunk.GearJoint(scene.space.static_body, first, first.angle, 1.0)):
        scene.space.add(joint)
    scene.advance(2.0)
    w = mass * 9.81 * math.sin(tilt) / length
    span = length - length / (n - 1) / 2
    s = np.linspace(0.0, span, 2001)
    moment = w * (span - s) ** 2 / 2
    assert moment[0] / ei > 1.9 * knee  # well past the knee at the root
    kappa = np.array([brentq(lambda k: ei * k * (1 + (k / knee) ** 2) - m, 0.0, m / ei + 1e-12) if m > 0 else 0.0
                      for m in moment])
    expected = np.trapezoid(kappa * (span - s), s)
    linear = w * span ** 4 / (8 * ei)
    deflection = scene.positions()[-1, 0] - 0.3
    assert expected < 0.75 * linear  # the law matters here
    assert deflection == pytest.approx(expected, rel=0.08), (deflection, expected, linear)


def test_a_sticky_stick_drags_a_rope_along_itself_where_a_smooth_one_only_presses():
    """A stiff straight rope along x, pushed at its middle by a stick moving at 45 degrees: a smooth stick's
    force is normal to the rope, so the rope moves across itself only; a stick with friction drags it along."""
    from sim.pymunk_rope import StickyStickRopeScene

    rope = get_material("rope")
    along = []
    for kind in (PymunkRopeScene, StickyStickRopeScene):
        scene = kind(rope, segments=35)
        scene.radius = RADIUS
        scene.lay(straight(36, 0.28), params(stiffness=2e-3))
        start = scene.positions()
        mid = (start[17, :2] + start[18, :2]) / 2
        scene.start_push(mid + [-0.02, -0.02], mid + [0.06, 0.06], 0.1, rope.tool.radius)
        scene.advance(1.0)
        scene.end_push()
        moved = scene.positions()[:, :2].mean(axis=0) - start[:, :2].mean(axis=0)
        assert moved[1] > 0.02  # pushed across itself either way
        along.append(moved[0])
    assert abs(along[0]) < 0.005 and along[1] > 0.02, along  # smooth: a few mm as the rope turns


@pytest.mark.parametrize("simulator", ["pymunk_rope_sticky", "pymunk_rope_stiffening"])
def test_the_variants_are_registered_simulators_that_record_episodes_deterministically(simulator):
    from sim.episode import simulate_episode

    rope = get_material("rope").recorded_by(simulator)
    a, b = (simulate_episode(rope, 1, 11, "000000") for _ in range(2))
    assert a.pushes[0].object.shape[1] == rope.particles.recorded
    assert a.pushes[0].object.tobytes() == b.pushes[0].object.tobytes()
