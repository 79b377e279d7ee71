"""A test gait built from inverse-kinematics postures, independent of the shipped default gait.

The torso stays upright at a constant hip height while the hip moves from -L/2 to +L/2 over the stance
foot; the swing sole goes from -L to +L flat along x = -L cos(pi s), z = c sin(pi s), so it lifts and
lands vertically. Each joint's quartic matches the postures at s = 0, 1/2, 1, the IK path's rate at
s = 1, and at s = 0 a positive multiple of the post-impact velocity of q_d'(1) (docs/method.md, "Gait design": impact
compatibility by construction), so q_d(0) = swap(q_d(1)) and q_d'(0) ∥ the post-impact q̇.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy.optimize import least_squares

from zmp_pathfollow.gait import Gait
from zmp_pathfollow.model import Biped

STEP_LENGTH = 0.2  # [m]
HIP_HEIGHT = 0.86  # [m] above the floor (nearly straight legs: the trailing foot then lifts at impact)
CLEARANCE = 0.03  # [m] swing sole height at mid-step
HIP_LEAD = 0.06  # [m] hip x ahead of -L/2 .. L/2 (the CoM starts a step 4 cm behind the ankle)
ZMP_START, ZMP_END = -0.02, 0.10  # [m]
KNOTS = (0.0, 0.5, 1.0)
_FD = 1e-5  # finite-difference step in s for the IK path's rate


def posture(biped: Biped, s: float, guess: np.ndarray, step_length: float = STEP_LENGTH,
            hip_height: float = HIP_HEIGHT, clearance: float = CLEARANCE, hip_lead: float = 0.0,
            arch: float = 1.0) -> np.ndarray:
    """Joint angles (role order, left stance at x = 0) of the test gait's posture at s.

    The swing sole follows z = clearance sin(pi s / arch): `arch` = 1 lands at s = 1, `arch` = 0.5 is back on
    the ground at s = 1/2 (a gait that scuffs).
    """
    target_hip = np.array([step_length * (s - 0.5) + hip_lead, hip_height, 0.0])
    target_swing = np.array([-step_length * math.cos(math.pi * s), clearance * math.sin(math.pi * s / arch), 0.0])

    def residual(q: np.ndarray) -> np.ndarray:
        q_f = biped.configuration("left", q)
        return np.concatenate((q_f[:3] - target_hip, biped.sole_pose("right", q_f) - target_swing))

    sol = least_squares(residual, guess, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    if np.abs(sol.fun).max() > 1e-10:
        raise RuntimeError(f"test-gait IK did not converge at s = {s}: residual {np.abs(sol.fun).max():.2e}")
    return sol.x


def _quartic(q0: float, q_half: float, q1: float, dq0: float, dq1: float) -> np.ndarray:
    """Coefficients (highest power first) of the quartic with these values at 0, 1/2, 1 and rates at 0, 1."""
    rows, rhs = [], []
    for s, val in ((0.0, q0), (0.5, q_half), (1.0, q1)):
        rows.append([s ** 4, s ** 3, s ** 2, s, 1.0])
        rhs.append(val)
    for s, val in ((0.0, dq0), (1.0, dq1)):
        rows.append([4 * s ** 3, 3 * s ** 2, 2 * s, 1.0, 0.0])
        rhs.append(val)
    return np.linalg.solve(np.array(rows), np.array(rhs))


@functools.lru_cache(maxsize=8)
def _ik_gait(step_length: float, hip_height: float, clearance: float, hip_lead: float, zmp_start: float,
             zmp_end: float, arch: float) -> Gait:
    from zmp_pathfollow.impact import impact

    biped = Biped()
    guess = np.array([-0.2, 0.4, -0.2, 0.2, 0.4, -0.6])  # knees flexed forward, as a human's
    knots = {}
    for s in KNOTS:
        guess = posture(biped, s, guess, step_length, hip_height, clearance, hip_lead, arch)
        knots[s] = guess
    before = posture(biped, 1.0 - _FD, knots[1.0], step_length, hip_height, clearance, hip_lead, arch)
    after = posture(biped, 1.0 + _FD, knots[1.0], step_length, hip_height, clearance, hip_lead, arch)
    dq1 = (after - before) / (2 * _FD)
    start_after = posture(biped, _FD, knots[0.0], step_length, hip_height, clearance, hip_lead, arch)
    start_before = posture(biped, -_FD, knots[0.0], step_length, hip_height, clearance, hip_lead, arch)
    dq0_ik = (start_after - start_before) / (2 * _FD)
    dq_plus = impact(biped, "left", knots[1.0], dq1).dq
    # q_d'(0) = dq⁺ / δ with δ > 0 chosen so that |q_d'(0)| equals the IK path's rate at s = 0.
    dq0 = dq_plus * (np.linalg.norm(dq0_ik) / np.linalg.norm(dq_plus))
    coeffs = np.array([_quartic(knots[0.0][j], knots[0.5][j], knots[1.0][j], dq0[j], dq1[j])
                       for j in range(6)])
    return Gait(coefficients=coeffs, zmp_start=zmp_start, zmp_end=zmp_end,
                description=f"test gait: impact-compatible IK quartics, step {step_length} m")


def ik_gait(step_length: float = STEP_LENGTH, hip_height: float = HIP_HEIGHT, clearance: float = CLEARANCE,
            hip_lead: float = HIP_LEAD, zmp_start: float = ZMP_START, zmp_end: float = ZMP_END,
            arch: float = 1.0) -> Gait:
    """The IK test gait (cached; frozen, so sharing it is safe)."""
    return _ik_gait(float(step_length), float(hip_height), float(clearance), float(hip_lead), float(zmp_start),
                    float(zmp_end), float(arch))
