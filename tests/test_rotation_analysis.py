"""The analysis of a rotation gait's two phases, each piece against an independent route: the rotation
phase's zero dynamics against the law's s̈ on the path; the two-phase return map and the orbit's timing
against DOP853 integrations of both laws; the toe reaction and torques against Newton's law for the
centre of mass and the inverse dynamics of the floating model hinged at the toe; the landing pose and
the swing foot against the floating model's kinematics; the impact on the toe against Pinocchio's
impulse dynamics; the heel-up margin and the largest pitch against closed forms; and `zmp-analyse` on
a rotation gait."""
from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from zmp_pathfollow import Controller
from zmp_pathfollow.analysis import (
    QUADRATURE_RTOL,
    analyse,
    heel_lift_margin,
    max_foot_pitch,
    path_dynamics,
    return_map,
    rotation_dynamics,
    rotation_return_map,
    toe_impact_map,
)
from zmp_pathfollow.cli.analyse import main as analyse_main
from zmp_pathfollow.errors import GaitError
from zmp_pathfollow.gait import FootRotation, save_gait

S_R = 0.8
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def rotating(biped, gait):
    """The shipped joint path with a rotation from s_r = 0.8 (θ_d = 1.5 σ³ + 0.4 σ²): not a walkable
    gait (its swing foot would not land flat, and with l_d at the toe it has no periodic orbit), a path
    on which every piece of the analysis is defined."""
    return dataclasses.replace(gait, foot_rotation=FootRotation(S_R, (1.5, 0.4)), zmp_end=biped.description.toe_x)


@pytest.fixture(scope="module")
def leaning(biped, gait):
    """A rotation gait with a stable periodic orbit (not walkable either: its swing foot does not land
    flat, and its flat phase pulls on the ground): the shipped joint path with the torso 0.6 rad forward
    (both hips -0.6 rad, which keeps the legs, the periodicity and the landing), l_d from the heel, a
    rotation from s_r = 0.9 (θ_d = 2 σ³ + σ²), and q_d'(0) made parallel to the toe impact's Δ Q_d'(1)
    (the multiple of it nearest the old q_d'(0)), the degree-4 polynomials refitted through the same
    q_d(0), q_d(½), q_d(1), q_d'(1)."""
    coefficients = gait.coefficients.copy()
    coefficients[[0, 3], -1] -= 0.6
    base = dataclasses.replace(gait, coefficients=coefficients, zmp_start=biped.description.heel_x,
                               zmp_end=biped.description.toe_x, foot_rotation=FootRotation(0.9, (2.0, 1.0)))
    q1, dq1, _ = base.path(1.0)
    th1, dth1, _ = (float(v) for v in base.foot_rotation.pitch(1.0))
    post = toe_impact_map(biped, "left", th1, q1).Delta @ np.r_[dth1, dq1]
    dq0 = base.path(0.0)[1]
    dq0 = (dq0 @ post) / (post @ post) * post
    ends = np.array([[0.0, 0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0, 0.0], [0.5 ** 4, 0.5 ** 3, 0.25, 0.5, 1.0],
                     [1.0, 1.0, 1.0, 1.0, 1.0], [4.0, 3.0, 2.0, 1.0, 0.0]])  # p(0), p'(0), p(½), p(1), p'(1)
    values = np.vstack((base.path(0.0)[0], dq0, base.path(0.5)[0], q1, dq1))
    return dataclasses.replace(base, coefficients=np.linalg.solve(ends, values).T)


@pytest.fixture(scope="module")
def leaning_orbit(biped, leaning):
    return analyse(biped, leaning)


def _sddot(law: Controller, gait, s: float, sdot: float) -> float:
    """s̈ of the controller on the path at (s, ṡ): the flat phase's law before s_r, the rotation's after."""
    qd, dqd, _ = gait.path(s)
    if s < gait.foot_rotation.start:
        return law.compute("left", qd, dqd * sdot, s, sdot).sddot
    th, dth, _ = (float(v) for v in gait.foot_rotation.pitch(s))
    return law.compute_rotation("left", th, qd, dth * sdot, dqd * sdot, s, sdot).sddot


def test_the_rotation_phases_zero_dynamics_are_the_laws_sddot_on_the_path(biped, rotating):
    """On the path (no error) the rotation law's s̈ is α ṡ² + β with `rotation_dynamics`' α, β, and
    `path_dynamics` over the whole step takes each s in its phase (s_r itself in the flat one)."""
    s = np.linspace(S_R, 1.0, 6)
    rd = rotation_dynamics(biped, rotating, "left", s)
    law = Controller(biped, rotating)
    for i, si in enumerate(s):
        for sdot in (0.7, 1.9):
            assert _sddot(law, rotating, si, sdot) == pytest.approx(rd.alpha[i] * sdot ** 2 + rd.beta[i],
                                                                   rel=1e-11, abs=1e-11)
    mixed = np.array([0.3, S_R, 0.9, 1.0])
    both = path_dynamics(biped, rotating, "left", mixed)
    np.testing.assert_array_equal(both.rotating, [False, False, True, True])
    np.testing.assert_array_equal(both.alpha[2:], rotation_dynamics(biped, rotating, "left", mixed[2:]).alpha)
    assert both.alpha[0] == pytest.approx(path_dynamics(biped, rotating, "left", mixed[:1]).alpha[0], rel=1e-13)
    with pytest.raises(GaitError, match="rotation phase starts at s_r = 0.8"):
        rotation_dynamics(biped, rotating, "left", np.array([0.5]))
    with pytest.raises(GaitError, match="which the one-phase return map"):
        return_map(biped, rotating)


@pytest.mark.parametrize("w0", [2.0, 4.0, 8.0])  # w > 0 all along (from 1.0 it falls back)
def test_the_two_phase_return_map_is_the_integrated_zero_dynamics_of_both_laws(biped, rotating, w0):
    """w(1) = Φ₂ (Φ₁ (w0 + I₁) + I₂) and w(s) inside both phases (`w_at`, the phases' interpolants)
    against DOP853 at 1e-12 on dw/ds = 2 s̈(s, √w), s̈ from the flat law up to s_r and the rotation law
    after it, at the path's states (measured 3e-12 relative, inside the phases and at s = 1)."""
    law = Controller(biped, rotating)
    rmap = rotation_return_map(biped, rotating)

    def rate(s, w):
        return [2.0 * _sddot(law, rotating, s, float(np.sqrt(w[0])))]

    inside = (np.array([0.1, 0.45, 0.77]), np.array([0.83, 0.95]))
    flat = solve_ivp(rate, (0.0, S_R), [w0], method="DOP853", rtol=1e-12, atol=1e-12, t_eval=np.r_[inside[0], S_R])
    turn = solve_ivp(rate, (S_R, 1.0), [flat.y[0, -1]], method="DOP853", rtol=1e-12, atol=1e-12,
                     t_eval=np.r_[inside[1], 1.0])
    assert rmap.w_end(w0) == pytest.approx(turn.y[0, -1], rel=1e-9)
    np.testing.assert_allclose(rmap.w_at(w0, np.r_[inside[0], S_R, inside[1], 1.0]), np.r_[flat.y[0], turn.y[0]],
                               rtol=QUADRATURE_RTOL)
    assert rmap.eigenvalue == pytest.approx(rmap.delta ** 2 * rmap.Phi1 * rmap.Phi2, rel=1e-15)


def test_the_impact_on_the_toe_is_pinocchios_impulse_dynamics(biped, gait, rng):
    """The landing sole stopped, the old stance foot on its toe released: `toe_impact_map` against
    `pin.impulseDynamics` on the tilted configuration, with q̇_f⁻ from the toe still and the foot
    turning at θ̇ (solved here from the sole's frame Jacobian), to round-off."""
    model, data = biped.model, biped.data
    idx, landing = biped.joint_indices("left"), biped.joint_indices("right")
    for _ in range(3):
        theta, dtheta = rng.uniform(0.0, 0.2), rng.normal() * 0.5
        q = gait.path(rng.uniform(0.9, 1.0))[0] + rng.normal(size=6) * 0.02
        dq = rng.normal(size=6)
        imp = toe_impact_map(biped, "left", theta, q)
        q_f = biped.toe_configuration("left", theta, q)
        sole = biped.sole_frame_id("left")
        pin.computeJointJacobians(model, data, q_f)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, sole, _LWA)
        off = data.oMf[sole].rotation @ np.array([biped.description.toe_x, 0.0, 0.0])
        A = np.vstack((J[0] + off[2] * J[4], J[2] - off[0] * J[4], J[4]))  # toe x, z velocity; pitch rate
        v = np.zeros(model.nv)
        v[idx] = dq
        v[:3] = np.linalg.solve(A[:, :3], np.array([0.0, 0.0, dtheta]) - A @ v)
        J2 = biped.sole_jacobian("right", q_f)
        v_after = pin.impulseDynamics(model, data, q_f, v, J2, 0.0, 0.0)
        np.testing.assert_allclose(imp.Delta @ np.r_[dtheta, dq], v_after[landing], rtol=0, atol=1e-11)
        np.testing.assert_allclose(imp.impulse @ np.r_[dtheta, dq], data.impulse_c, rtol=0, atol=1e-10)


# -- the orbit ---------------------------------------------------------------------------------------
def _hinged(biped, theta, q, dtheta, dq, ddtheta, ddq):
    """(q_f, v_f, a_f, J_toe) of the floating model with the left toe edge held still and the sole
    pitching at (θ, θ̇, θ̈), the joints at (q, q̇, q̈): base rates and accelerations from the toe point's
    velocity and classical acceleration (Pinocchio's frame Jacobian and drift of the sole, moved to the
    toe by the rigid-body formulas), not from the analysis' maps."""
    model, data = biped.model, biped.data
    q_f = biped.toe_configuration("left", theta, q)
    sole, idx = biped.sole_frame_id("left"), biped.joint_indices("left")
    pin.computeJointJacobians(model, data, q_f)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, sole, _LWA)
    off = data.oMf[sole].rotation @ np.array([biped.description.toe_x, 0.0, 0.0])
    A = np.vstack((J[0] + off[2] * J[4], J[2] - off[0] * J[4], J[4]))  # toe ẋ, ż (ω e_y × off), pitch rate
    v = np.zeros(model.nv)
    v[idx] = dq
    v[:3] = np.linalg.solve(A[:, :3], np.array([0.0, 0.0, dtheta]) - A @ v)
    pin.forwardKinematics(model, data, q_f, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    acc = pin.getFrameClassicalAcceleration(model, data, sole, _LWA)
    omega = pin.getFrameVelocity(model, data, sole, _LWA).angular
    drift = acc.linear + np.cross(acc.angular, off) + np.cross(omega, np.cross(omega, off))
    a = np.zeros(model.nv)
    a[idx] = ddq
    a[:3] = np.linalg.solve(A[:, :3], np.array([-drift[0], -drift[2], ddtheta]) - A @ a)
    return q_f, v, a, A[:2]


def test_the_orbits_period_and_rotation_start_are_the_time_integration_of_both_laws(biped, leaning,
                                                                                    leaning_orbit):
    """From ṡ⁺* = δ ṡ⁻*, s̈ of the controller on the path integrated in time by DOP853 at 1e-12 (the
    flat law to the event s = s_r, on its l_d continued linearly so that the step across the event is
    smooth; the rotation law from there to s = 1): t(s_r), T, ṡ(s_r) and ṡ⁻ are the analysis' to
    1e-8 relative (measured 2.5e-12)."""
    o, rotation = leaning_orbit, leaning.foot_rotation
    assert o.exists and o.stable and 0.0 < o.eigenvalue < 1.0
    flat_gait = dataclasses.replace(leaning, foot_rotation=None, zmp_end=leaning.zmp_start + leaning.zmp_slope)
    flat_law, turn_law = Controller(biped, flat_gait), Controller(biped, leaning)

    def flat(_t, y):
        qd, dqd, _ = flat_gait.path(y[0])
        return [y[1], flat_law.compute("left", qd, dqd * y[1], y[0], y[1]).sddot]

    def turn(_t, y):
        return [y[1], _sddot(turn_law, leaning, y[0], y[1])]

    def at(s_end):
        def event(_t, y):
            return y[0] - s_end
        event.terminal = True
        return event

    first = solve_ivp(flat, (0.0, 5.0), [0.0, o.sdot_after_impact], method="DOP853", rtol=1e-12, atol=1e-12,
                      events=at(rotation.start))
    t_r, y_r = first.t_events[0][0], first.y_events[0][0]
    second = solve_ivp(turn, (t_r, 5.0), y_r, method="DOP853", rtol=1e-12, atol=1e-12, events=at(1.0))
    t_1, y_1 = second.t_events[0][0], second.y_events[0][0]
    w_r = o.return_map.w_switch(o.delta ** 2 * o.w_star)
    assert t_r == pytest.approx(o.foot_rotation.start_time, rel=QUADRATURE_RTOL)
    assert t_1 == pytest.approx(o.step_duration, rel=QUADRATURE_RTOL)
    assert y_r[1] == pytest.approx(math.sqrt(w_r), rel=QUADRATURE_RTOL)
    assert y_1[1] == pytest.approx(o.sdot_before_impact, rel=QUADRATURE_RTOL)
    assert o.speed == pytest.approx(o.step_length / t_1, rel=QUADRATURE_RTOL)


def test_the_toe_reaction_and_torques_are_newton_and_the_inverse_dynamics_of_the_hinged_floating_model(
        biped, leaning, leaning_orbit):
    """At rotation-phase samples of the orbit (s_r⁺ included): the floating model moved as the orbit
    says (Q, Q̇ = Q_d' ṡ, Q̈ = Q_d' s̈ + Q_d'' ṡ²) with the toe held. Pinocchio's centre-of-mass
    acceleration gives the reaction m (G̈ + g e_z) = (R_x, R_z); its RNEA minus J_toeᵀ R leaves no force
    on the floating base (the pivot transmits no moment: the ZMP is at the toe) and the orbit's torques
    on the joints, each to round-off (measured 1.3e-12 N, 6e-13 N·m)."""
    o, rotation = leaning_orbit.orbit, leaning.foot_rotation
    model, data = biped.model, biped.data
    idx = biped.joint_indices("left")
    for i in np.flatnonzero(o.rotating)[::8]:
        qd, dqd, ddqd = leaning.path(o.s[i])
        th, dth, ddth = (float(v) for v in rotation.pitch(o.s[i]))
        w, sdd, sd = o.w[i], o.sddot[i], o.sdot[i]
        q_f, v, a, J_toe = _hinged(biped, th, qd, dth * sd, dqd * sd, dth * sdd + ddth * w, dqd * sdd + ddqd * w)
        pin.centerOfMass(model, data, q_f, v, a)
        newton = biped.mass * (data.acom[0] - model.gravity.linear)
        np.testing.assert_allclose((o.R_x[i], o.R_z[i]), newton[[0, 2]], rtol=0, atol=1e-9)
        residual = pin.rnea(model, data, q_f, v, a) - J_toe.T @ np.array([o.R_x[i], o.R_z[i]])
        np.testing.assert_allclose(residual[:3], 0.0, atol=1e-9)
        np.testing.assert_allclose(residual[idx], o.torques[i], rtol=0, atol=1e-9)
        assert o.zmp[i] == biped.description.toe_x and o.zmp_check[i] == pytest.approx(o.zmp[i], abs=1e-12)
        assert o.foot_pitch[i] == th


def test_the_landing_pose_and_the_swing_foot_are_the_floating_models_kinematics(biped, leaning, leaning_orbit):
    """`Biped.sole_pose` of the swing sole on `toe_configuration` (the floating model tilted about the
    toe) at s = 1 is the analysis' landing pose and gives the landing conditions' values; at rotation
    samples the swing heel and toe heights are its foot points, and the swing sole's rate per unit ṡ is
    `Biped.sole_velocity` at q̇_f = T₇ Q_d' (round-off)."""
    a, rotation = leaning_orbit, leaning.foot_rotation
    th1 = float(rotation.pitch(1.0)[0])
    pose = biped.sole_pose("right", biped.toe_configuration("left", th1, leaning.path(1.0)[0]))
    np.testing.assert_allclose(a.foot_rotation.landing_pose, pose, rtol=0, atol=1e-14)
    assert a.condition("landing_height").value == pytest.approx(abs(pose[1]), abs=1e-14)
    assert a.condition("landing_pitch").value == pytest.approx(abs(pose[2]), abs=1e-14)
    assert a.step_length == pytest.approx(pose[0], abs=1e-14) and a.foot_rotation.final_pitch == th1
    o = a.orbit
    rd = rotation_dynamics(biped, leaning, "left", o.s[o.rotating][::10])
    for k, i in enumerate(np.flatnonzero(o.rotating)[::10]):
        qd, dqd, _ = leaning.path(o.s[i])
        th, dth, _ = (float(v) for v in rotation.pitch(o.s[i]))
        q_f = biped.toe_configuration("left", th, qd)
        pose = biped.sole_pose("right", q_f)
        rate = biped.sole_velocity("right", q_f, biped.toe_velocity_map("left", q_f) @ np.r_[dth, dqd])
        points = biped.foot_points(pose, rate)
        assert (o.heel_clearance[i], o.toe_clearance[i]) == pytest.approx((points.heel[1], points.toe[1]), abs=1e-14)
        np.testing.assert_allclose(rd.swing_pose[k], pose, rtol=0, atol=1e-14)
        np.testing.assert_allclose(rd.swing_rate[k], rate, rtol=0, atol=1e-13)


def test_the_orbits_impact_on_the_toe_is_pinocchios_and_says_whether_the_old_foot_lifts(
        biped, leaning, leaning_orbit):
    """At the orbit's pre-impact state (θ_d(1), q_d(1), Q_d'(1) ṡ⁻*): Pinocchio's impulse dynamics gives
    the landing impulse, and the old stance sole's frame velocity after it the heel's and toe's rates
    the admissibility is read from; ṡ⁺* is eq. 32's fit of q_d'(0) to the joint rates after it."""
    a = leaning_orbit
    model, data = biped.model, biped.data
    th, dth, _ = (float(v) for v in leaning.foot_rotation.pitch(1.0))
    qd, dqd, _ = leaning.path(1.0)
    sd = a.sdot_before_impact
    q_f, v, _, _ = _hinged(biped, th, qd, dth * sd, dqd * sd, 0.0, np.zeros(6))
    v_after = pin.impulseDynamics(model, data, q_f, v, biped.sole_jacobian("right", q_f), 0.0, 0.0).copy()
    np.testing.assert_allclose(a.impact.impulse, data.impulse_c, rtol=0, atol=1e-10)
    old = biped.foot_points(biped.sole_pose("left", q_f), biped.sole_velocity("left", q_f, v_after))
    np.testing.assert_allclose(a.impact.liftoff_heel_velocity, old.heel_velocity, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.impact.liftoff_toe_velocity, old.toe_velocity, rtol=0, atol=1e-12)
    assert a.condition("old_stance_toe_lifts_off").value == pytest.approx(old.toe_velocity[1], abs=1e-12)
    assert a.condition("old_stance_heel_lifts_off").value == pytest.approx(old.heel_velocity[1], abs=1e-12)
    assert a.condition("impact_cop_behind_toe").value == pytest.approx(-data.impulse_c[2] / data.impulse_c[1],
                                                                        abs=1e-12)
    dq0 = leaning.path(0.0)[1]
    fitted = float(dq0 @ v_after[biped.joint_indices("right")] / (dq0 @ dq0))
    assert a.sdot_after_impact == pytest.approx(fitted, rel=1e-12)
    assert a.condition("impact_compatible").value < 1e-12, "the fixture made q_d'(0) parallel to Δ Q_d'(1)"


# -- the conditions -----------------------------------------------------------------------------------
ROTATION_CONDITIONS = (
    "position_periodic", "impact_compatible", "impact_factor_positive", "zmp_denominator_keeps_sign",
    "pivot_denominator_keeps_sign", "fixed_point_positive", "w_positive_along_step", "eigenvalue_in_unit_interval",
    "eigenvalue_nonnegative", "landing_height", "landing_pitch", "normal_force_positive", "friction",
    "zmp_ahead_of_heel", "zmp_behind_toe", "zmp_tracks_path", "toe_normal_force_positive", "toe_friction",
    "heel_up", "swing_heel_clearance", "swing_toe_clearance", "swing_foot_above_ground", "joint_limits",
    "torque_limits", "impact_normal_impulse_positive", "impact_friction", "impact_cop_behind_toe",
    "impact_cop_ahead_of_heel", "old_stance_heel_lifts_off", "old_stance_toe_lifts_off")


def test_every_condition_of_both_phases_is_reported_with_its_value_on_its_own_phase(biped, rotating, leaning_orbit):
    """The conditions of both phases, by name; each phase's force and friction from its own samples; a
    gait without a periodic orbit (w* < 0) fails existence with w* as the value, its landing with the
    swing sole's height and pitch in the world (θ_d(1), the stance foot's tilt, as the shipped path's
    swing sole lands parallel to the stance sole), and the impact cannot be judged."""
    a = leaning_orbit
    assert tuple(c.name for c in a.conditions) == ROTATION_CONDITIONS
    o = a.orbit
    flat, turn = ~o.rotating, o.rotating
    assert a.condition("normal_force_positive").value == np.min(o.R_z[flat])
    assert a.condition("toe_normal_force_positive").value == np.min(o.R_z[turn])
    assert a.condition("toe_friction").value == np.max(o.friction_ratio[turn])
    assert a.min_normal_force == min(np.min(o.R_z[flat]), np.min(o.R_z[turn]))
    assert np.count_nonzero(o.s == 0.9) == 2 and len(o.s) == 402, "s_r in both phases' samples"
    bad = analyse(biped, rotating, samples=81)
    assert tuple(c.name for c in bad.conditions) == ROTATION_CONDITIONS and not bad.exists
    assert bad.condition("fixed_point_positive").value == pytest.approx(bad.w_star) and bad.w_star < 0
    assert math.isnan(bad.sdot_before_impact) and not bad.impact.admissible
    assert not bad.condition("landing_pitch").holds
    assert bad.condition("landing_pitch").value == pytest.approx(rotating.foot_rotation.pitch(1.0)[0], abs=1e-12)


def test_the_heel_up_margin_and_the_largest_pitch_are_exact(biped, gait):
    """θ_d = σ² (0.4 - 3σ) from s_r = 0.8: p = θ_d / σ² falls to 0.4 - 3 · 0.2 = -0.2 at s = 1 (the heel
    would go through the floor), θ_d peaks at σ = 4/45 with 32/30375 rad; θ_d = 1.5 σ³ + 0.4 σ² keeps
    p >= 0.4 and peaks at s = 1 with 0.4 · 0.04 + 1.5 · 0.008."""
    dipping = FootRotation(S_R, (-3.0, 0.4))
    assert heel_lift_margin(dipping) == pytest.approx(-0.2, abs=1e-15)
    assert max_foot_pitch(dipping) == pytest.approx(32.0 / 30375.0, abs=1e-16)
    rising = FootRotation(S_R, (1.5, 0.4))
    assert heel_lift_margin(rising) == pytest.approx(0.4, abs=1e-15)
    assert max_foot_pitch(rising) == pytest.approx(0.028, abs=1e-15)
    a = analyse(biped, dataclasses.replace(gait, foot_rotation=dipping, zmp_end=biped.description.toe_x), samples=41)
    heel = a.condition("heel_up")
    assert not heel.holds and heel.value == pytest.approx(-0.2, abs=1e-15)
    assert a.foot_rotation.max_pitch == pytest.approx(32.0 / 30375.0, abs=1e-16)


def test_the_basin_and_the_prediction_follow_the_two_phase_map(leaning_orbit):
    """From the slowest start w reaches 0 (to round-off) and goes no lower on the points it is taken
    over (2001 of each phase), and a slower start falls back; the prediction is the affine map,
    converging to ṡ⁻*."""
    rmap = leaning_orbit.return_map
    w0 = rmap.slowest_start()
    x = np.linspace(0.0, 1.0, 2001)
    s = np.concatenate((rmap.start * x, rmap.start + (1.0 - rmap.start) * x))
    assert w0 > 0.0 and np.min(rmap.w_at(w0, s)) == pytest.approx(0.0, abs=1e-12)
    assert np.min(rmap.w_at(0.99 * w0, s)) < 0.0
    pred = leaning_orbit.predict_sdot_before_impact(1.2 * leaning_orbit.sdot_before_impact, 40)
    assert pred[1] ** 2 == pytest.approx(rmap.eigenvalue * pred[0] ** 2 + rmap.Psi, rel=1e-14)
    assert pred[-1] == pytest.approx(leaning_orbit.sdot_before_impact, rel=1e-2)


def _numbers(line: str) -> dict[str, float]:
    return {k: float(v) for k, v in re.findall(r"([A-Za-z0-9_*+()-]+)=([-+0-9.eE]+|nan|inf)", line)}


def test_zmp_analyse_prints_and_writes_the_two_phase_orbit_and_every_condition(tmp_path, capsys, leaning,
                                                                               leaning_orbit):
    path, out = tmp_path / "rotation.json", tmp_path / "analysis.json"
    save_gait(leaning, path)
    assert analyse_main(["--gait", str(path), "--json", str(out)]) == 1  # the landing fails
    lines = capsys.readouterr().out.splitlines()
    a, f = leaning_orbit, leaning_orbit.foot_rotation
    rot = _numbers(lines[2])
    assert lines[2].startswith("foot rotation: ")
    assert rot == pytest.approx({"s_r": 0.9, "Phi1": f.Phi1, "I1": f.I1, "Phi2": f.Phi2, "I2": f.I2,
                                 "theta_d(1)": f.final_pitch, "t": f.start_time, "pitch": f.max_pitch}, rel=1e-5)
    assert _numbers(lines[0])["lambda"] == pytest.approx(a.eigenvalue, rel=1e-5)
    assert "basin on the path" in lines[3]
    assert [line.split(": ")[0][7:] for line in lines[4:]] == list(ROTATION_CONDITIONS)
    record = json.loads(out.read_text())
    assert set(record) == {"gait", "urdf", "orbit", "foot_rotation"}
    fr = record["foot_rotation"]
    close = pytest.approx  # the file's gait on a new model: the same numbers to round-off
    assert fr["s_r"] == 0.9 and set(fr["phases"]) == {"flat", "rotation"}
    assert fr["phases"]["flat"] == close({"Phi": f.Phi1, "I": f.I1}, rel=1e-12)
    assert fr["phases"]["rotation"] == close({"Phi": f.Phi2, "I": f.I2}, rel=1e-12)
    assert (fr["eigenvalue"], fr["delta"], fr["w_star"], fr["step_duration"]) == close(
        (a.eigenvalue, a.delta, a.w_star, a.step_duration), rel=1e-12)
    assert (fr["rotation_start_time"], fr["max_foot_pitch"], fr["final_foot_pitch"]) == close(
        (f.start_time, f.max_pitch, f.final_pitch), rel=1e-12)
    assert [(c["name"], c["holds"]) for c in fr["conditions"]] == [(c.name, c.holds) for c in a.conditions]
    assert record["orbit"]["failed_conditions"] == [c.name for c in a.failed]


@pytest.mark.parametrize("option", ["--speed-range", "--poincare"])
def test_zmp_analyse_refuses_what_a_rotation_gait_cannot_take_naming_the_option(tmp_path, capsys, rotating, option):
    """`--speed-range` sweeps flat-foot ZMP paths; `--poincare` needs a simulated orbit (this gait has
    none; the simulator may not take rotation gaits either): one line, exit status 2, the option named
    (and the gait file, whose orbit `--poincare` lacks)."""
    path = tmp_path / "rotation.json"
    save_gait(rotating, path)
    assert analyse_main(["--gait", str(path), option]) == 2
    err = capsys.readouterr().err
    named = f"error: {path}: {option}: " if option == "--poincare" else f"error: {option}: "
    assert err.startswith(named) and err.count("\n") == 1
