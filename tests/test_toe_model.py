"""The rotation phase's model, the biped pivoting on its stance toe (`model.ToeModel`), against an
independent route: the floating model rooted at the torso with the stance toe edge held by a hinge
(KKT, two constraints), its foot pitch and joint accelerations and toe reaction to round-off; the
pivot row as the angular momentum balance about the toe and the reaction as Newton's law for the
centre of mass; at zero pitch, the flat-foot model's joints and the ZMP-at-the-toe row; the rotation
phase's law, whose torques make the plant move as commanded with the pivot free of moment."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest
from helpers_native import needs_native

from zmp_pathfollow import Biped, Controller
from zmp_pathfollow.errors import ControlError
from zmp_pathfollow.gait import FootRotation

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _state(gait, rng):
    s = rng.uniform(0.2, 0.8)
    qd, dqd, _ = gait.path(s)
    return (rng.uniform(0.0, 0.3), qd + rng.normal(size=6) * 0.05, rng.normal() * 0.5,
            dqd * 1.3 + rng.normal(size=6) * 0.3, rng.normal(size=6) * 20.0)


def _tilted(biped: Biped, side: str, q: np.ndarray, theta: float) -> np.ndarray:
    """The floating configuration with the `side` sole pitched by θ about its toe edge at (toe_x, 0)."""
    q_f = biped.configuration(side, q).copy()
    toe = biped.description.toe_x
    px, pz = q_f[0] - toe, q_f[1]
    c, s = math.cos(theta), math.sin(theta)
    q_f[0], q_f[1], q_f[2] = toe + c * px + s * pz, -s * px + c * pz, q_f[2] + theta
    return q_f


def _hinged(biped: Biped, side: str, theta, q, dtheta, dq, tau):
    """(θ̈_f, q̈, toe reaction, q_f, v_f, a_f) of the floating model with the toe edge held (KKT)."""
    model, data = biped.model, biped.data
    q_f = _tilted(biped, side, q, theta)
    sole, idx, base = biped.sole_frame_id(side), biped.joint_indices(side), [0, 1, 2]
    pin.computeJointJacobians(model, data, q_f)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, sole, _LWA)
    off = data.oMf[sole].rotation @ np.array([biped.description.toe_x, 0.0, 0.0])  # sole origin to toe
    # the toe point's velocity v_sole + ω × off, x and z rows
    J_toe = np.vstack((J[0] + off[2] * J[4] - off[1] * J[5], J[2] + off[1] * J[3] - off[0] * J[4]))
    v = np.zeros(model.nv)
    v[idx] = dq
    A = np.vstack((J_toe, J[4]))  # toe still, sole pitch rate θ̇
    v[base] = np.linalg.solve(A[:, base], np.array([0.0, 0.0, dtheta]) - A @ v)
    M = pin.crba(model, data, q_f)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(model, data, q_f, v)
    pin.forwardKinematics(model, data, q_f, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    acc = pin.getFrameClassicalAcceleration(model, data, sole, _LWA)
    omega = pin.getFrameVelocity(model, data, sole, _LWA).angular
    drift = acc.linear + np.cross(acc.angular, off) + np.cross(omega, np.cross(omega, off))
    S = np.zeros((6, model.nv))
    S[np.arange(6), idx] = 1.0
    K = np.block([[M, -J_toe.T], [J_toe, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.concatenate((S.T @ tau - h, -drift[[0, 2]])))
    a = sol[:model.nv]
    return float(J[4] @ a), a[idx], sol[model.nv:], q_f, v, a


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_toe_model_is_the_floating_model_hinged_at_the_toe(biped, gait, rng, side):
    toe = biped.toe_model(side)
    for _ in range(4):
        theta, q, dtheta, dq, tau = _state(gait, rng)
        M7, h7, W, w = toe.terms(theta, q, dtheta, dq)
        np.testing.assert_array_equal(M7, M7.T)
        Q_dd = np.linalg.solve(M7, np.concatenate(([0.0], tau)) - h7)  # the pivot takes no torque
        theta_dd, q_dd, reaction, *_ = _hinged(biped, side, theta, q, dtheta, dq, tau)
        assert Q_dd[0] == pytest.approx(theta_dd, abs=1e-11)
        np.testing.assert_allclose(Q_dd[1:], q_dd, rtol=0, atol=1e-10)
        np.testing.assert_allclose(W @ Q_dd + w, reaction, rtol=0, atol=1e-10)


def test_the_pivot_row_is_the_angular_momentum_balance_and_the_reaction_newtons(biped, gait, rng):
    """On the hinged motion: m c̈ = R + m g, and about the toe dL/dt = (c - p_toe) × m g (the pivot
    transmits no moment), from Pinocchio's centroidal momentum rate; R is the toe model's."""
    model, data = biped.model, biped.data
    mass, g = pin.computeTotalMass(model), -model.gravity.linear[2]
    for side in ("left", "right"):
        theta, q, dtheta, dq, tau = _state(gait, rng)
        M7, h7, W, w = biped.toe_model(side).terms(theta, q, dtheta, dq)
        Q_dd = np.linalg.solve(M7, np.concatenate(([0.0], tau)) - h7)
        _, _, _, q_f, v, a = _hinged(biped, side, theta, q, dtheta, dq, tau)
        pin.computeCentroidalMomentumTimeVariation(model, data, q_f, v, a)
        dh_lin, dh_ang, com = data.dhg.linear, data.dhg.angular, data.com[0]
        np.testing.assert_allclose(W @ Q_dd + w, (dh_lin[0], dh_lin[2] + mass * g), rtol=0, atol=1e-9)
        r = com - np.array([biped.description.toe_x, 0.0, 0.0])  # from the toe edge on the ground
        dL_toe = dh_ang[1] + (r[2] * dh_lin[0] - r[0] * dh_lin[2])
        assert dL_toe == pytest.approx(mass * g * r[0], abs=1e-9)


@pytest.mark.parametrize("side", ["left", "right"])
def test_at_zero_pitch_the_joints_move_as_on_the_flat_foot_and_the_pivot_row_is_the_zmp_at_the_toe(
        biped, gait, rng, side):
    """θ_f = θ̇_f = 0: the joints' block of M₇ and h₇ is the flat-foot model's M, h (the same tree,
    rooted at another point of the same body); the toe reaction is its (F_x, F_z); the pivot row is
    the moment about the toe, M_y + toe_x F_z at any q̈, which vanishes iff the ZMP is at the toe."""
    _, q, _, dq, _ = _state(gait, rng)
    M7, h7, W, w = biped.toe_model(side).terms(0.0, q, 0.0, dq)
    M, h, W_flat, w_flat = biped.stance_model(side).terms(q, dq)
    np.testing.assert_allclose(M7[1:, 1:], M, rtol=0, atol=1e-12)
    np.testing.assert_allclose(h7[1:], h, rtol=0, atol=1e-10)
    ddq = rng.normal(size=6)
    f_x, f_z, m_y = W_flat @ ddq + w_flat
    Q_dd = np.concatenate(([0.0], ddq))
    np.testing.assert_allclose(W @ Q_dd + w, (f_x, f_z), rtol=0, atol=1e-10)
    assert M7[0] @ Q_dd + h7[0] == pytest.approx(m_y + biped.description.toe_x * f_z, abs=1e-10)


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_rotation_law_moves_the_plant_as_commanded_with_the_pivot_free_of_moment(biped, gait, rng, side):
    """`Controller.compute_rotation` on the 7-D path (θ_d, q_d) with the pivot row for eq. 28: the
    floating model hinged at the toe (KKT, not the law's own `ToeModel`) driven by its τ accelerates
    exactly as commanded (Q̈ = Q_d' s̈ + v), with the law's toe reaction and the pivot row zero (the
    ZMP stays at the toe), each to round-off."""
    rotating = dataclasses.replace(gait, foot_rotation=FootRotation(0.8, (1.5, 0.4)), zmp_end=biped.description.toe_x)
    law = Controller(biped, rotating)
    for _ in range(3):
        s, ds = rng.uniform(0.8, 1.0), rng.uniform(0.8, 2.0)
        theta, q, dtheta, dq, _ = _state(gait, rng)
        out = law.compute_rotation(side, theta, q, dtheta, dq, s, ds)
        # the plant: the floating model hinged at the toe (KKT), driven by the law's τ
        theta_dd, q_dd, reaction, *_ = _hinged(biped, side, theta, q, dtheta, dq, out.tau)
        assert theta_dd == pytest.approx(out.ddQ[0], abs=1e-10)
        np.testing.assert_allclose(q_dd, out.ddQ[1:], rtol=0, atol=1e-10)
        np.testing.assert_allclose(reaction, out.reaction, rtol=0, atol=1e-9)
        M7, h7, _, _ = biped.toe_model(side).terms(theta, q, dtheta, dq)
        assert M7[0] @ out.ddQ + h7[0] == pytest.approx(0.0, abs=1e-10)
        th, dth, _ = rotating.foot_rotation.pitch(s)
        qd, dqd, _ = rotating.path(s)
        np.testing.assert_allclose(out.error, np.concatenate(([th], qd)) - np.concatenate(([theta], q)), atol=1e-15)
    with pytest.raises(ControlError, match="no foot-rotation phase"):
        Controller(biped, gait).compute_rotation(side, 0.0, q, 0.0, dq, 0.9, 1.0)


@needs_native
@pytest.mark.parametrize("side", ["left", "right"])
def test_the_native_rotation_law_equals_the_reference_one(biped, gait, rng, side):
    """The extension's `RotationLaw` on its copy of the toe model against `Controller.compute_rotation`:
    τ and s̈ at random states of both phases' sides of s_r, to round-off."""
    from zmp_pathfollow import native
    from zmp_pathfollow.model import StanceModel
    rotating = dataclasses.replace(gait, foot_rotation=FootRotation(0.8, (1.5, 0.4)), zmp_end=biped.description.toe_x)
    law = Controller(biped, rotating)
    p = law.params
    fast = native.rotation_law(biped.toe_model(side).model, rotating, p.nu, p.epsilon, p.singular_tol)
    for s in (0.8, 0.85, 0.97):
        theta, q, dtheta, dq, _ = _state(gait, rng)
        ds = rng.uniform(0.8, 2.0)
        ref = law.compute_rotation(side, theta, q, dtheta, dq, s, ds)
        tau_y, sddot = fast.command(native.rotation_state(theta, q, dtheta, dq, s, ds))
        assert sddot == pytest.approx(ref.sddot, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(StanceModel.from_native(tau_y), ref.tau, rtol=0, atol=1e-9)
