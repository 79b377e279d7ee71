"""The single-support model: every quantity the controller uses, checked against an independent route."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares

from zmp_pathfollow.description import SIDES, other_side
from zmp_pathfollow.model import Biped, centroidal_zmp, contact_wrench, swap_roles, zmp_from_wrench

ROUND_OFF = 1e-12


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return rng.uniform(-0.6, 0.6, 6), rng.uniform(-3.0, 3.0, 6), rng.uniform(-20.0, 20.0, 6)


@pytest.mark.parametrize("side", SIDES)
def test_zmp_from_ground_wrench_equals_zmp_from_com_and_angular_momentum(biped, rng, side):
    for _ in range(20):
        q, dq, ddq = random_state(rng)
        support = biped.support(side, q, dq, stance_x=rng.uniform(-1, 1))
        cen = biped.centroidal(support)
        assert support.zmp(ddq) == pytest.approx(cen.zmp(ddq), abs=ROUND_OFF)
        # eq. 10 coefficients (N_0 + l N_L, h_0 + l h_l) equal the wrench route's M_y + l F_z row
        for l in (-0.06, 0.0, 0.13):
            a_w, b_w = support.zmp_row(l)
            a_c, b_c = cen.zmp_equation(l)
            np.testing.assert_allclose(a_w, a_c, rtol=0, atol=ROUND_OFF * 1e3)
            assert b_w == pytest.approx(b_c, abs=ROUND_OFF * 1e3)


@pytest.mark.parametrize("side", SIDES)
def test_ground_reaction_force_equals_mass_times_com_acceleration_plus_weight(biped, rng, side):
    for _ in range(20):
        q, dq, ddq = random_state(rng)
        support = biped.support(side, q, dq)
        reaction = biped.centroidal(support).reaction(ddq)
        np.testing.assert_allclose(support.wrench(ddq)[:2], reaction, rtol=0, atol=1e-10)


@pytest.mark.parametrize("side", SIDES)
def test_wrench_route_agrees_with_rnea_subtree_force_and_centroidal_routine(biped, rng, side):
    """The generic routines (also used on Talos below) give the same ZMP as the controller's row."""
    for _ in range(10):
        q, dq, ddq = random_state(rng)
        stance_x = rng.uniform(-1, 1)
        support = biped.support(side, q, dq, stance_x=stance_x)
        a_f = support.T @ ddq + support.a0
        force, moment = contact_wrench(biped.model, biped.data, support.q_f, support.v_f, a_f)
        lam = support.wrench(ddq)
        np.testing.assert_allclose([force[0], force[2]], lam[:2], atol=1e-10)
        zmp_rnea = zmp_from_wrench(force, moment)[0] - stance_x
        zmp_cen = centroidal_zmp(biped.model, biped.data, support.q_f, support.v_f, a_f)[0][0] - stance_x
        assert zmp_rnea == pytest.approx(support.zmp(ddq), abs=ROUND_OFF)
        assert zmp_cen == pytest.approx(support.zmp(ddq), abs=ROUND_OFF)


@pytest.mark.parametrize("side", SIDES)
def test_static_posture_zmp_is_com_projection_and_normal_force_is_weight(biped, rng, side):
    for _ in range(10):
        q = rng.uniform(-0.6, 0.6, 6)
        support = biped.support(side, q, np.zeros(6))
        zero = np.zeros(6)
        cen = biped.centroidal(support)
        assert support.zmp(zero) == pytest.approx(cen.com[0], abs=ROUND_OFF)
        lam = support.wrench(zero)
        assert lam[1] == pytest.approx(39.0 * 9.81, rel=1e-14)
        assert lam[0] == pytest.approx(0.0, abs=1e-11)


@pytest.mark.parametrize("side", SIDES)
def test_stance_sole_is_flat_at_rest_and_dynamics_satisfy_the_constraint(biped, rng, side):
    for _ in range(10):
        q, dq, ddq = random_state(rng)
        stance_x = rng.uniform(-1, 1)
        support = biped.support(side, q, dq, stance_x=stance_x)
        np.testing.assert_allclose(biped.sole_pose(side, support.q_f), [stance_x, 0, 0], atol=1e-14)
        np.testing.assert_allclose(biped.sole_velocity(side, support.q_f, support.v_f), 0, atol=1e-13)
        # the sole's acceleration with q̈_f = T q̈ + a0 is zero for any q̈
        pin.forwardKinematics(biped.model, biped.data, support.q_f, support.v_f, support.T @ ddq + support.a0)
        acc = pin.getFrameClassicalAcceleration(biped.model, biped.data, biped.sole_frame_id(side),
                                                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose([acc.linear[0], acc.linear[2], acc.angular[1]], 0, atol=1e-11)


@pytest.mark.parametrize("side", SIDES)
def test_reduced_dynamics_match_the_floating_kkt_system(biped, rng, side):
    """M q̈ + h = τ against Pinocchio's constrained forward dynamics (KKT) on the floating model."""
    for _ in range(10):
        q, dq, _ = random_state(rng)
        tau = rng.uniform(-50, 50, 6)
        support = biped.support(side, q, dq)
        ddq = support.forward_dynamics(tau)
        idx = biped.joint_indices(side)
        tau_f = np.zeros(biped.model.nv)
        tau_f[idx] = tau
        J = biped.sole_jacobian(side, support.q_f)
        pin.forwardKinematics(biped.model, biped.data, support.q_f, support.v_f, np.zeros(biped.model.nv))
        acc = pin.getFrameClassicalAcceleration(biped.model, biped.data, biped.sole_frame_id(side),
                                                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        gamma = np.array([acc.linear[0], acc.linear[2], acc.angular[1]])
        Mf = pin.crba(biped.model, biped.data, support.q_f)
        hf = pin.nonLinearEffects(biped.model, biped.data, support.q_f, support.v_f)
        kkt = np.block([[Mf, J.T], [J, np.zeros((3, 3))]])
        sol = np.linalg.solve(kkt, np.concatenate((tau_f - hf, -gamma)))
        np.testing.assert_allclose(sol[idx], ddq, rtol=1e-10, atol=1e-9)
        # KKT multiplier is -λ (the ground's wrench on the foot)
        np.testing.assert_allclose(-sol[9:], support.wrench(ddq), rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(support.inverse_dynamics(ddq), tau, atol=1e-9)


@pytest.mark.parametrize("side", SIDES)
def test_swing_sole_pose_velocity_and_foot_points_match_finite_differences(biped, rng, side):
    q, dq, _ = random_state(rng)
    support = biped.support(side, q, dq)
    swing = other_side(side)
    np.testing.assert_allclose(support.swing_pose, biped.sole_pose(swing, support.q_f), atol=1e-14)
    dt = 1e-6
    qp = biped.configuration(side, q + dt * dq)
    qm = biped.configuration(side, q - dt * dq)
    fd = (biped.sole_pose(swing, qp) - biped.sole_pose(swing, qm)) / (2 * dt)
    np.testing.assert_allclose(support.swing_velocity, fd, atol=1e-7)
    pts = biped.foot_points(support.swing_pose, support.swing_velocity)
    pin.framesForwardKinematics(biped.model, biped.data, support.q_f)
    oMs = pin.SE3(biped.data.oMf[biped.sole_frame_id(swing)])
    for point, vel, d in ((pts.heel, pts.heel_velocity, -0.06), (pts.toe, pts.toe_velocity, 0.20)):
        world = oMs.act(np.array([d, 0.0, 0.0]))
        np.testing.assert_allclose(point, world[[0, 2]], atol=1e-14)
        fd_pt = []
        for qq in (qp, qm):
            pin.framesForwardKinematics(biped.model, biped.data, qq)
            fd_pt.append(biped.data.oMf[biped.sole_frame_id(swing)].act(np.array([d, 0.0, 0.0]))[[0, 2]])
        np.testing.assert_allclose(vel, (fd_pt[0] - fd_pt[1]) / (2 * dt), atol=1e-7)


def test_swap_is_an_involution(rng):
    x = rng.normal(size=6)
    np.testing.assert_array_equal(swap_roles(swap_roles(x)), x)
    np.testing.assert_array_equal(swap_roles(x)[:3], x[3:])


def double_support_posture(biped: Biped, side: str, stance: np.ndarray, x_target: float) -> np.ndarray:
    """Role-ordered q with the swing sole flat on the ground at x_target (solved numerically)."""
    def residual(sw: np.ndarray) -> np.ndarray:
        hip, knee = sw
        ankle = stance.sum() - hip - knee  # swing sole pitch = torso pitch + sum(swing) = 0
        q = np.concatenate((stance, [hip, knee, ankle]))
        pose = biped.sole_pose(other_side(side), biped.configuration(side, q))
        return pose[:2] - [x_target, 0.0]
    sol = least_squares(residual, x0=[-stance[0], 0.0], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    hip, knee = sol.x
    return np.concatenate((stance, [hip, knee, stance.sum() - hip - knee]))


@pytest.mark.parametrize("side", SIDES)
def test_swap_leaves_every_link_where_it_was(biped, rng, side):
    for _ in range(5):
        stance = np.array([rng.uniform(0.05, 0.3), rng.uniform(-0.3, 0.0), rng.uniform(-0.3, 0.0)])
        q = double_support_posture(biped, side, stance, x_target=rng.uniform(0.25, 0.45))
        q_f = biped.configuration(side, q)
        swing_x = biped.sole_pose(other_side(side), q_f)[0]
        assert biped.sole_pose(other_side(side), q_f) == pytest.approx([swing_x, 0, 0], abs=1e-12)
        q_f_swapped = biped.configuration(other_side(side), swap_roles(q), stance_x=swing_x)
        before = [pin.SE3(m) for m in _placements(biped, q_f)]
        after = _placements(biped, q_f_swapped)
        for b, a in zip(before, after, strict=True):
            np.testing.assert_allclose(a.homogeneous, b.homogeneous, atol=1e-12)


def _placements(biped: Biped, q_f: np.ndarray) -> list[pin.SE3]:
    pin.framesForwardKinematics(biped.model, biped.data, q_f)
    return [pin.SE3(m) for m in biped.data.oMf]


@pytest.mark.parametrize("side", SIDES)
def test_rerooted_stance_model_equals_projected_floating_model(biped, rng, side):
    """The fast route (model re-rooted at the stance sole) against the constraint projection."""
    for _ in range(20):
        q, dq, _ = random_state(rng)
        stance_x = rng.uniform(-1, 1)
        fast = biped.support(side, q, dq, stance_x=stance_x)
        ref = biped.support_floating(side, q, dq, stance_x=stance_x)
        scale = {"M": 1.0, "h": 100.0, "W": 10.0, "w": 1000.0, "swing_pose": 1.0, "swing_velocity": 10.0}
        for name, s in scale.items():
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0,
                                       atol=ROUND_OFF * s, err_msg=name)
        np.testing.assert_allclose(fast.M, fast.M.T, atol=1e-15)
        assert np.linalg.eigvalsh(fast.M).min() > 0
