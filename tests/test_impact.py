"""Flat-foot impact: Pinocchio against an own KKT solve, momentum balance, rest, energy, swap, admissibility."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers_gait import ik_gait

from zmp_pathfollow.impact import impact
from zmp_pathfollow.model import swap_roles


def _random_pre_impact(gait, rng):
    q, dq, _ = gait.path(1.0)
    return q + rng.normal(size=6) * 0.02, dq * 1.5 + rng.normal(size=6) * 0.3


@pytest.mark.parametrize("side", ["left", "right"])
def test_impulse_and_jump_match_an_independent_kkt_solve(biped, rng, side):
    """[M_f  -J_2ᵀ; J_2  0] [q̇⁺; Λ] = [M_f q̇⁻; 0], solved densely, against `impulseDynamics`."""
    gait = ik_gait()
    q, dq = _random_pre_impact(gait, rng)
    r = impact(biped, side, q, dq, stance_x=0.37)
    M = pin.crba(biped.model, biped.model.createData(), r.q_f)
    J = biped.sole_jacobian("right" if side == "left" else "left", r.q_f)
    kkt = np.block([[M, -J.T], [J, np.zeros((3, 3))]])
    sol = np.linalg.solve(kkt, np.concatenate((M @ r.v_f_before, np.zeros(3))))
    np.testing.assert_allclose(r.v_f_after, sol[:9], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(r.impulse, sol[9:], rtol=1e-10, atol=1e-10)


def test_momentum_balance_rest_and_energy_loss_are_exact(biped, rng):
    gait = ik_gait()
    for _ in range(5):
        q, dq = _random_pre_impact(gait, rng)
        r = impact(biped, "left", q, dq)
        M = pin.crba(biped.model, biped.model.createData(), r.q_f)
        J2 = biped.sole_jacobian("right", r.q_f)
        dv = r.v_f_after - r.v_f_before
        scale = np.abs(M @ r.v_f_before).max()
        np.testing.assert_allclose(M @ dv, J2.T @ r.impulse, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(J2 @ r.v_f_after, 0.0, atol=1e-13 * np.abs(r.v_f_before).max())
        # before the impact the stance sole is at rest (q̇_f = T q̇)
        np.testing.assert_allclose(biped.sole_jacobian("left", r.q_f) @ r.v_f_before, 0.0, atol=1e-13)
        # plastic impact (Carnot): the energy lost is the kinetic energy of the velocity jump
        assert r.kinetic_energy_after <= r.kinetic_energy_before
        loss = 0.5 * dv @ M @ dv
        assert r.kinetic_energy_before - r.kinetic_energy_after == pytest.approx(loss, rel=1e-10)
        assert r.kinetic_energy_before == pytest.approx(0.5 * r.v_f_before @ M @ r.v_f_before, rel=1e-13)


def test_roles_swap_and_the_new_stance_state_is_consistent(biped):
    """On the gait's landing posture (flat, at z = 0): the new stance model reproduces q_f and q̇_f⁺."""
    gait = ik_gait()
    q, dq, _ = gait.path(1.0)
    r = impact(biped, "left", q, dq * 1.4, stance_x=1.0, gait=gait)
    assert r.side == "left" and r.new_side == "right"
    np.testing.assert_allclose(r.landing_pose[1:], 0.0, atol=1e-12)  # the test gait lands flat
    np.testing.assert_array_equal(r.q, swap_roles(q))
    assert r.stance_x == pytest.approx(1.0 + 0.2, abs=1e-12)  # one step length ahead
    q_f_new = biped.configuration("right", r.q, r.stance_x)
    np.testing.assert_allclose(q_f_new, r.q_f, atol=1e-12)
    # the new stance sole is at rest, so the whole floating velocity follows from the joint rates
    np.testing.assert_allclose(biped.velocity_map("right", q_f_new) @ r.dq, r.v_f_after, atol=1e-12)
    assert r.sdot == pytest.approx(gait.path_sdot(r.dq), rel=1e-14)
    # the test gait is impact-compatible: q_d'(0) ∥ q̇⁺, so the fit is exact
    np.testing.assert_allclose(gait.path(0.0)[1] * r.sdot, r.dq, atol=1e-8)


def test_gait_landing_is_admissible_and_each_violation_is_reported_with_its_value(biped):
    gait = ik_gait()
    q, dq, _ = gait.path(1.0)
    good = impact(biped, "left", q, dq * 1.5, gait=gait)
    assert good.admissible and good.violations() == ()
    assert good.normal_impulse > 0 and good.friction_ratio <= 0.7
    assert -0.06 <= good.impulse_cop <= 0.2 and np.all(good.lift_velocity > 0)

    # a foot moving up at "landing" would need the floor to pull: negative normal impulse
    pulled = impact(biped, "left", q, -dq * 1.5)
    assert not pulled.normal_ok and not pulled.admissible
    assert any("normal impulse" in v for v in pulled.violations())

    # the same landing with a tiny friction coefficient slips
    slippery = impact(biped, "left", q, dq * 1.5, mu=0.01)
    assert slippery.normal_ok and not slippery.friction_ok
    assert any(f"{slippery.friction_ratio:.4g} > mu = 0.01" in v for v in slippery.violations())

    # a landing foot spinning about its ankle (toe down, heel up) needs a moment the sole cannot give
    spin = dq * 1.5
    spin[5] -= 10.0
    tipped = impact(biped, "left", q, spin)
    assert tipped.normal_ok and tipped.friction_ok and not tipped.cop_ok
    assert tipped.impulse_cop < -0.06
    assert any("centre of pressure" in v for v in tipped.violations())


def test_trailing_foot_that_does_not_lift_is_flagged(biped):
    """A gait landing with bent knees drives the trailing toe down (ż < 0): not admissible."""
    gait = ik_gait(step_length=0.25, hip_height=0.84, hip_lead=0.0)
    q, dq, _ = gait.path(1.0)
    r = impact(biped, "left", q, dq)
    assert r.normal_ok and r.friction_ok and r.cop_ok
    assert not r.lift_ok and r.lift_velocity[1] < 0 < r.lift_velocity[0]
    assert any("does not lift" in v for v in r.violations())
