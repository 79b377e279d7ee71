"""The ZMP path-following law: finite-time feedback, s̈ from the ZMP row, torques, singular denominator."""
from __future__ import annotations

import numpy as np
import pytest
from helpers_gait import ik_gait

from zmp_pathfollow.controller import DEFAULT_EPSILON, DEFAULT_NU, Controller, ControllerParams, finite_time_feedback
from zmp_pathfollow.errors import ControlError
from zmp_pathfollow.gait import Gait


def _error_trajectory(e0: float, nu: float, epsilon: float, dt: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """e(t_k), ė(t_k) of ë = -ψ(e, ė) from (e0, 0) by RK4 with step dt."""
    e, de = np.array([e0]), np.array([0.0])

    def f(e, de):
        return de, -finite_time_feedback(e, de, nu, epsilon)

    es, des = [], []
    for _ in range(int(round(t_end / dt))):
        k1 = f(e, de)
        k2 = f(e + 0.5 * dt * k1[0], de + 0.5 * dt * k1[1])
        k3 = f(e + 0.5 * dt * k2[0], de + 0.5 * dt * k2[1])
        k4 = f(e + dt * k3[0], de + dt * k3[1])
        e = e + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        de = de + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        es.append(e[0])
        des.append(de[0])
    return np.array(es), np.array(des)


def test_feedback_vanishes_exactly_at_zero_and_is_odd():
    z = np.zeros(6)
    assert np.array_equal(finite_time_feedback(z, z, 0.7, 0.1), z)
    rng = np.random.default_rng(3)
    e, de = rng.normal(size=6) * 0.05, rng.normal(size=6) * 0.5
    psi = finite_time_feedback(e, de, 0.7, 0.1)
    assert np.all(np.isfinite(psi))
    np.testing.assert_array_equal(finite_time_feedback(-e, -de, 0.7, 0.1), -psi)
    # e = 0 with ė != 0 and ė = 0 with e != 0 exercise sign(0) in each term separately
    assert np.all(np.isfinite(finite_time_feedback(z, de, 0.7, 0.1)))
    assert np.all(np.isfinite(finite_time_feedback(e, z, 0.7, 0.1)))


def test_feedback_equals_textbook_bhat_bernstein_law_in_the_tracking_error():
    """ψ(e, ė) = u(y, ε ẏ)/ε² with y = q - q_d = -e: the closed loop ÿ = q̈ - q̈_d = ψ is the textbook
    time-scaled double integrator ÿ = u(y, ε ẏ)/ε² of Bhat & Bernstein (1998)."""
    rng = np.random.default_rng(5)
    nu, eps = 0.6, 0.08
    for _ in range(20):
        e, de = rng.normal(size=6) * 0.1, rng.normal(size=6)
        y, yd = -e, -eps * de
        phi = y + np.sign(yd) * np.abs(yd) ** (2 - nu) / (2 - nu)
        u = -np.sign(yd) * np.abs(yd) ** nu - np.sign(phi) * np.abs(phi) ** (nu / (2 - nu))
        np.testing.assert_allclose(finite_time_feedback(e, de, nu, eps), u / eps ** 2, rtol=1e-13, atol=1e-13)


def test_default_gains_settle_a_5cm_rad_error_in_finite_time_proportional_to_epsilon():
    dt = 4e-5
    e, de = _error_trajectory(0.05, DEFAULT_NU, DEFAULT_EPSILON, dt, 0.5)
    settled = (np.abs(e) < 1e-9) & (np.abs(DEFAULT_EPSILON * de) < 1e-9)
    first = int(np.argmax(settled))
    assert settled[first] and np.all(settled[first:])  # reaches zero and stays there
    assert (first + 1) * dt < 0.3  # well within a step (0.3-0.9 s for the gaits of this package)
    # Time scaling: e(t) = E(t/ε) solves ë = -ψ_ε, so halving ε (and dt) replays the same sequence twice as fast.
    e_half, de_half = _error_trajectory(0.05, DEFAULT_NU, DEFAULT_EPSILON / 2, dt / 2, 0.25)
    np.testing.assert_allclose(e_half, e, rtol=0, atol=1e-13)
    np.testing.assert_allclose(de_half, 2 * de, rtol=1e-12, atol=1e-12)


def test_params_reject_gains_outside_their_range():
    for kwargs in ({"nu": 0.0}, {"nu": 1.0}, {"epsilon": 0.0}, {"epsilon": -1.0}):
        with pytest.raises(ControlError):
            ControllerParams(**kwargs)


def _perturbed_state(gait: Gait, rng: np.random.Generator, s: float = 0.4, sdot: float = 1.3):
    qd, dqd, _ = gait.path(s)
    return qd + rng.normal(size=6) * 0.03, dqd * sdot + rng.normal(size=6) * 0.2, s, sdot


def test_commanded_acceleration_puts_zmp_on_ld_by_both_routes(biped, rng):
    """With q̈ = q_d' s̈ + v the ZMP is l_d(s): wrench route and the paper's centroidal route (eq. 10)."""
    gait = ik_gait()
    ctrl = Controller(biped, gait)
    for side in ("left", "right"):
        q, dq, s, ds = _perturbed_state(gait, rng)
        out = ctrl.compute(side, q, dq, s, ds)
        support = biped.support(side, q, dq)
        l_d = gait.zmp(s)
        assert support.zmp(out.ddq) == pytest.approx(l_d, abs=1e-12)
        assert biped.centroidal(support).zmp(out.ddq) == pytest.approx(l_d, abs=1e-12)
        # τ by inverse dynamics: the constrained forward dynamics return the commanded q̈
        np.testing.assert_allclose(support.forward_dynamics(out.tau), out.ddq, rtol=1e-10, atol=1e-9)
        # structure of eqs. 23-24: q̈ - q_d' s̈ = q_d'' ṡ² + ψ(e, ė)
        qd, dqd, ddqd = gait.path(s)
        v = ddqd * ds ** 2 + finite_time_feedback(qd - q, dqd * ds - dq, ctrl.params.nu, ctrl.params.epsilon)
        np.testing.assert_allclose(out.ddq - dqd * out.sddot, v, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.error, qd - q)


def test_lean_command_puts_the_zmp_on_its_path_through_the_floating_model(biped, rng):
    """(τ, s̈) of `command` (the reference route's loop) drive the projected floating model, an independent
    route to the dynamics, with the ZMP at l_d(s) and q̈ - q_d' s̈ = q_d'' ṡ² + ψ(e, ė) (eqs. 23-28)."""
    gait = ik_gait()
    ctrl = Controller(biped, gait)
    p = ctrl.params
    for side in ("left", "right"):
        q, dq, s, ds = _perturbed_state(gait, rng)
        tau, sddot = ctrl.command(side, q, dq, s, ds)
        floating = biped.support_floating(side, q, dq)
        ddq = np.linalg.solve(floating.M, tau - floating.h)
        assert floating.zmp(ddq) == pytest.approx(gait.zmp(s), abs=1e-12)
        qd, dqd, ddqd = gait.path(s)
        v = ddqd * ds ** 2 + finite_time_feedback(qd - q, dqd * ds - dq, p.nu, p.epsilon)
        np.testing.assert_allclose(ddq - dqd * sddot, v, rtol=1e-9, atol=1e-9)


def test_on_the_path_the_joints_accelerate_along_the_path(biped):
    gait = ik_gait()
    ctrl = Controller(biped, gait)
    s, ds = 0.6, 1.7
    qd, dqd, ddqd = gait.path(s)
    out = ctrl.compute("left", qd, dqd * ds, s, ds)
    np.testing.assert_allclose(out.ddq, dqd * out.sddot + ddqd * ds ** 2, rtol=1e-13, atol=1e-12)


def test_vanishing_denominator_raises_with_s_and_value(biped):
    """A path tangent orthogonal to the ZMP row makes eq. 28 singular: ControlError names s and value."""
    base = ik_gait()
    s = 0.0
    q, _, _ = base.path(s)
    a, _ = biped.support("left", q, np.zeros(6)).zmp_row(base.zmp(s))
    tangent = np.ones(6) - a * (a @ np.ones(6)) / (a @ a)  # ⟂ a at this state
    gait = Gait(coefficients=np.column_stack((tangent, q)), zmp_start=base.zmp_start, zmp_end=base.zmp_end)
    with pytest.raises(ControlError) as info:
        Controller(biped, gait).compute("left", q, np.zeros(6), s, 1.0)
    assert info.value.s == s
    assert abs(info.value.value) < 1e-9
    assert "s = 0.000000" in str(info.value)
    # a still path (q_d' = 0) is singular too
    still = Gait(coefficients=np.column_stack((np.zeros(6), q)), zmp_start=0.0, zmp_end=0.0)
    with pytest.raises(ControlError):
        Controller(biped, still).compute("left", q, np.zeros(6), 0.3, 1.0)


def test_sdot_after_impact_is_the_least_squares_fit_of_eq_32(rng):
    gait = ik_gait()
    dq = rng.normal(size=6)
    sd = gait.path_sdot(dq)
    tangent = gait.path(0.0)[1]
    # the residual of the fit is orthogonal to the tangent, and no other ṡ does better
    assert abs(tangent @ (dq - tangent * sd)) < 1e-12
    for delta in (-1e-3, 1e-3):
        assert np.linalg.norm(dq - tangent * (sd + delta)) > np.linalg.norm(dq - tangent * sd)
