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


def two_point_coulomb(v, spin, mu, mass, moment, half, t, steps=20000):
    """A rigid segment's planar motion under Coulomb friction at two points `half` either side of its
    centre, each bearing half the weight: each point's friction opposes that point's velocity."""
    v, theta, dt = np.array(v, float), 0.0, t / steps
    for _ in range(steps):
        force, torque = np.zeros(2), 0.0
        for sign in (-1.0, 1.0):
            r = sign * half * np.array([math.cos(theta), math.sin(theta)])
            u = v + spin * np.array([-r[1], r[0]])
            f = -0.5 * mu * mass * GRAVITY * u / max(np.linalg.norm(u), 1e-9)
            force, torque = force + f, torque + r[0] * f[1] - r[1] * f[0]
        v, spin, theta = v + dt * force / mass, spin + dt * torque / moment, theta + dt * spin
    return v, spin


@pytest.mark.parametrize("speed, heading, spin", [(1.0, 0.0, 10.0), (1.0, 45.0, 0.0), (0.0, 0.0, 10.0)])
def test_a_segments_friction_opposes_each_contact_points_velocity(speed, heading, spin):
    """A segment of the rope set sliding and spinning on its own follows Coulomb friction at its two
    contact points (a quarter of its length either side of its centre): sliding at 45 deg to its axis it
    keeps its heading and slows at mu g; spinning in place it stops at mu m g l / 4 over its moment (a
    uniform rod's); sliding along itself its spin is hardly braked. (Caps on a segment's force and torque
    apart braked that spin as fast as in place; pivots at offset anchors of the segment itself turned
    the 45 deg slide to 53 deg in 0.1 s.)"""
    mu, t = 0.5, 0.05
    scene = scene_with(np.array([[0.3, 0.3], [0.35, 0.3]]), table_friction=mu)
    (body,) = scene.bodies
    direction = np.array([math.cos(math.radians(heading)), math.sin(math.radians(heading))])
    body.velocity, body.angular_velocity = tuple(speed * MM * direction), spin
    feet = [b for b in scene.space.bodies if b is not body and b.body_type == pymunk.Body.DYNAMIC]
    for foot in feet:  # the segment moves as one rigid body from the start
        foot.velocity = body.velocity_at_world_point(foot.position)
    mass = body.mass + sum(f.mass for f in feet)
    moment = body.moment + sum(f.moment + f.mass * (f.position - body.position).get_length_sqrd() for f in feet)
    v, w = two_point_coulomb(speed * MM * direction, spin, mu, mass, moment, scene.length / 4, t)
    scene.advance(t)
    assert np.array(body.velocity) / MM == pytest.approx(v / MM, abs=2e-3)  # m/s
    assert body.angular_velocity == pytest.approx(w, abs=0.05)  # rad/s
    if speed and not spin:
        assert np.linalg.norm(v) / MM == pytest.approx(speed - mu * 9.81 * t, rel=1e-3)
        assert math.degrees(math.atan2(body.velocity.y, body.velocity.x)) == pytest.approx(heading, abs=0.1)
    if spin and not speed:
        braking = mu * mass * GRAVITY * scene.length / 4 / moment  # rad/s^2
        assert spin - braking * t > 0.0 and w == pytest.approx(spin - braking * t, abs=0.01)
    if spin and speed:
        assert spin - w < 0.2 * spin  # in place it loses all but 0.01 rad/s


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
