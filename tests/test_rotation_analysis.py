"""The analysis of a rotation gait's two phases: the rotation phase's zero dynamics against the law's
s̈ on the path, the two-phase return map against an integration of the controller's own zero dynamics
over both phases, and the impact on the toe against Pinocchio's impulse dynamics."""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from zmp_pathfollow import Controller
from zmp_pathfollow.analysis import rotation_dynamics, rotation_return_map, toe_impact_map
from zmp_pathfollow.errors import GaitError
from zmp_pathfollow.gait import FootRotation

S_R = 0.8


@pytest.fixture(scope="module")
def rotating(biped, gait):
    """The shipped joint path with a rotation from s_r = 0.8 (θ_d = 1.5 σ³ + 0.4 σ²): not a walkable
    gait (its swing foot would not land flat), a path on which every piece of the analysis is defined."""
    return dataclasses.replace(gait, foot_rotation=FootRotation(S_R, (1.5, 0.4)), zmp_end=biped.description.toe_x)


def _sddot(law: Controller, gait, s: float, sdot: float) -> float:
    """s̈ of the controller on the path at (s, ṡ): the flat phase's law before s_r, the rotation's after."""
    qd, dqd, _ = gait.path(s)
    if s < gait.foot_rotation.start:
        return law.compute("left", qd, dqd * sdot, s, sdot).sddot
    th, dth, _ = (float(v) for v in gait.foot_rotation.pitch(s))
    return law.compute_rotation("left", th, qd, dth * sdot, dqd * sdot, s, sdot).sddot


def test_the_rotation_phases_zero_dynamics_are_the_laws_sddot_on_the_path(biped, rotating):
    """On the path (no error) the rotation law's s̈ is α ṡ² + β with `rotation_dynamics`' α, β."""
    s = np.linspace(S_R, 1.0, 6)
    rd = rotation_dynamics(biped, rotating, "left", s)
    law = Controller(biped, rotating)
    for i, si in enumerate(s):
        for sdot in (0.7, 1.9):
            assert _sddot(law, rotating, si, sdot) == pytest.approx(rd.alpha[i] * sdot ** 2 + rd.beta[i],
                                                                   rel=1e-11, abs=1e-11)
    with pytest.raises(GaitError, match="rotation phase starts at s_r = 0.8"):
        rotation_dynamics(biped, rotating, "left", np.array([0.5]))


@pytest.mark.parametrize("w0", [2.0, 4.0, 8.0])  # w > 0 all along (from 1.0 it falls back)
def test_the_two_phase_return_map_is_the_integrated_zero_dynamics_of_both_laws(biped, rotating, w0):
    """w(1) = Φ₂ (Φ₁ (w0 + I₁) + I₂) against DOP853 at 1e-12 on dw/ds = 2 s̈(s, √w), s̈ from the flat
    law up to s_r and the rotation law after it, at the path's states (measured 3e-12 relative)."""
    law = Controller(biped, rotating)
    rmap = rotation_return_map(biped, rotating)

    def rate(s, w):
        return [2.0 * _sddot(law, rotating, s, float(np.sqrt(w[0])))]

    w_r = solve_ivp(rate, (0.0, S_R), [w0], method="DOP853", rtol=1e-12, atol=1e-12).y[0, -1]
    w_1 = solve_ivp(rate, (S_R, 1.0), [w_r], method="DOP853", rtol=1e-12, atol=1e-12).y[0, -1]
    assert rmap.w_end(w0) == pytest.approx(w_1, rel=1e-9)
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
        Delta, impulse = toe_impact_map(biped, "left", theta, q)
        q_f = biped.toe_configuration("left", theta, q)
        sole = biped.sole_frame_id("left")
        pin.computeJointJacobians(model, data, q_f)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, sole, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        off = data.oMf[sole].rotation @ np.array([biped.description.toe_x, 0.0, 0.0])
        A = np.vstack((J[0] + off[2] * J[4], J[2] - off[0] * J[4], J[4]))  # toe x, z velocity; pitch rate
        v = np.zeros(model.nv)
        v[idx] = dq
        v[:3] = np.linalg.solve(A[:, :3], np.array([0.0, 0.0, dtheta]) - A @ v)
        J2 = biped.sole_jacobian("right", q_f)
        v_after = pin.impulseDynamics(model, data, q_f, v, J2, 0.0, 0.0)
        np.testing.assert_allclose(Delta @ np.r_[dtheta, dq], v_after[landing], rtol=0, atol=1e-11)
        np.testing.assert_allclose(impulse @ np.r_[dtheta, dq], data.impulse_c, rtol=0, atol=1e-10)
