"""Gait design: polynomial joint paths and a ZMP path of minimal torque effort per metre walked.

Cost (issue 4): J = (1/L) ∫ τᵀτ dt over one step on the analytic periodic orbit, dt = ds / ṡ, i.e.
J = (1/L) ∫₀¹ τ(s)ᵀτ(s) / √w(s) ds with τ = tau_w w + tau_0 from `analysis.path_dynamics`.

Parametrisation (docs/method.md, "Gait design"): each joint's polynomial of degree d >= 3 is fixed by its
posture at s = 1, its posture at d - 3 interior points s_j = j / (d - 2), its velocity at s = 1 and
the two conditions at s = 0 that make the path impact-compatible by construction:
q_d(0) = swap(q_d(1)) and q_d'(0) = κ Δ(q_d(1)) q_d'(1), κ > 0 (Δ the impact map, so δ = 1/κ).
The swing leg at s = 1 follows from the stance leg by inverse kinematics, so the swing sole lands
flat at the step length exactly. The ZMP end points are free within the sole margins; in speed
mode the step length is free too.

Solver: SLSQP (scipy) with forward-difference gradients of one cached evaluation of cost and
constraints. Dynamic constraints (ground reaction, friction, torques, ṡ²) are evaluated on
Chebyshev nodes, kinematic ones (clearance, knees, torso, joint ranges) in closed form on a uniform
grid. The result is checked on a fine uniform grid (`analysis.analyse`); a violation there triggers
a warm re-solve on denser grids. SLSQP has no trust region: when it stalls it restarts from its
best iterate, and a request that constrains the ZMP path starts from the ZMP-free optimum.

`design_gait(biped, settings)` runs these as named steps: the request check (`check_design_request`),
the start point (`start_point`), one SLSQP solve (`_slsqp`), the restarts (`_solve_with_restarts`),
the fine check and the refinement rounds (`_design_stage`), and the continuation from the ZMP-free
solution to the constrained one (`_continuation`). Every number of the request lives in one
`DesignSettings`.
"""
from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import pinocchio as pin
from scipy.optimize import OptimizeResult, minimize

from . import analysis
from .analysis import OrbitAnalysis, ReturnMap
from .description import SIDES, other_side
from .errors import DesignError, DesignFailure
from .gait import Gait
from .model import Biped, heel_toe_heights, swap_roles

# -- default bounds (units in the names) -------------------------------------------------------------
#: Joint torque bound of the design [N·m] (the URDF allows 400; a gait should not need it).
TORQUE_LIMIT_NM = 150.0
#: Friction coefficient [-] and the fraction of it the design may use (margin against slipping).
MU = analysis.DEFAULT_MU
FRICTION_USE = 0.9
#: Smallest normal ground reaction along the step [N].
NORMAL_FORCE_MIN_N = 50.0
#: ZMP kept this far inside heel and toe [m]; also the margin of the impulse's centre of pressure.
ZMP_MARGIN_M = 0.02
#: Swing heel and toe above the ground by at least CLEARANCE_M * (4 s (1 - s))² [m] (peak at mid-step).
CLEARANCE_M = 0.02
#: Knees never hyperextend: knee angle >= this [rad] (positive flexes the knee forward).
KNEE_MIN_RAD = 0.02
#: Torso pitch within ± this [rad].
TORSO_PITCH_MAX_RAD = 0.15
#: Joint ranges of the design, per joint (hip, knee, ankle) of either leg [rad], intersected with the
#: URDF's limits: a human-like range keeps the optimiser from folding the swing foot away.
JOINT_RANGE_RAD = ((-1.2, 1.2), (0.0, 2.2), (-0.8, 0.8))
#: ṡ² on the orbit never below this [1/s²] (w > 0 with margin).
W_MIN = 0.25
#: Eigenvalue of the return map at most this [-] (0 <= λ < 1 with margin).
EIGENVALUE_MAX = 0.9
#: Heel and toe speed of the landing sole at impact at most this [m/s] (a gentle landing).
LANDING_SPEED_MAX_MPS = 0.6
#: Heel and toe of the landing sole move down at impact at least this fast [m/s].
LANDING_DESCENT_MIN_MPS = 0.02
#: Heel and toe of the old stance sole move up after the impact at least this fast [m/s].
LIFTOFF_SPEED_MIN_MPS = 0.002
#: Bounds of κ = 1/δ [-] and of the end velocities q_d'(1) [rad per unit s].
KAPPA_BOUNDS = (0.25, 4.0)
VELOCITY_BOUND = 12.0
#: Largest speed a request may ask for [m/s].
SPEED_MAX_MPS = 1.5
#: Step length bounds (requests, and the free step length in speed mode) [m].
STEP_LENGTH_BOUNDS_M = (0.08, 0.8)
#: Cost scale for the optimiser [N²·m²·s / m]; the refinement rounds (denser nodes, warm start) use
#: REFINE_COST_SCALE, so that SLSQP's first steps (identity Hessian) restore feasibility and stay close.
COST_SCALE = 1e4
REFINE_COST_SCALE = 1e6
#: Largest scaled constraint violation counted as feasible by the optimiser's restarts [-].
FEASIBILITY_TOL = 1e-6
#: A constraint whose margin is below this fraction of its scale is reported active.
ACTIVE_TOL = 1e-4
#: Chebyshev nodes of the optimiser's evaluation (cost, constraints); the result is re-analysed with
#: `analysis.DEFAULT_NODES` nodes and on a fine uniform grid.
DEFAULT_NODES = 17
DEFAULT_FINE_SAMPLES = 801
#: Uniform samples of the kinematic constraints during optimisation (added to the Chebyshev nodes).
KINEMATIC_SAMPLES = 201
#: Each refinement round adds this many Chebyshev nodes [-] (and doubles the kinematic intervals).
REFINE_NODES_ADDED = 8
#: Optimiser budget by default: SLSQP iterations per solve [-], its ftol [-], warm re-solves on denser
#: grids [-] and restarts of a stalled solve from its best iterate [-].
MAX_ITERATIONS = 200
TOLERANCE = 1e-9
REFINEMENTS = 2
RESTARTS = 3
#: Start of the inverse-kinematics guess: ZMP end points [m] (the end at least the requested travel)
#: and, in speed mode, a step of this duration [s] with its length clipped to GUESS_LENGTH_M [m].
GUESS_ZMP_M = (0.0, 0.04)
GUESS_DURATION_S = 0.8
GUESS_LENGTH_M = (0.2, 0.5)


#: Highest polynomial degree of q_d the designer accepts.
DEGREE_MAX = 8


@dataclass(frozen=True, kw_only=True)
class DesignSettings:
    """One design request: what to design, the bounds the gait must meet and the optimiser's budget.

    Request: exactly one of `step_length` [m] and `speed` [m/s] (`check_request`; a settings object
    without either still serves `constraint_report`), the degree of q_d, the stance `side` and the
    gait file's `description`. Bounds (defaults: the module constants of the same meaning, units
    there): `zmp_start`, `zmp_end` fix l_d(0), l_d(1) [m] when given, `zmp_travel_min` asks
    l_d(1) - l_d(0) >= it [m]. Optimiser: `nodes` Chebyshev nodes of the cost and dynamic
    constraints, `max_iterations` SLSQP iterations per solve and its ftol `tolerance`, `fine_samples`
    uniform samples of the final check, up to `refinements` warm re-solves on denser grids, up to
    `restarts` restarts of a stalled solve from its best iterate; `continuation`: a ZMP-constrained
    request is solved from the ZMP-free optimum (`design_gait`).
    """

    step_length: float | None = None
    speed: float | None = None
    degree: int = 4
    side: str = "left"
    description: str = ""
    torque_limit: float = TORQUE_LIMIT_NM
    mu: float = MU
    friction_use: float = FRICTION_USE
    normal_force_min: float = NORMAL_FORCE_MIN_N
    zmp_margin: float = ZMP_MARGIN_M
    clearance: float = CLEARANCE_M
    knee_min: float = KNEE_MIN_RAD
    torso_pitch_max: float = TORSO_PITCH_MAX_RAD
    w_min: float = W_MIN
    eigenvalue_max: float = EIGENVALUE_MAX
    landing_speed_max: float = LANDING_SPEED_MAX_MPS
    landing_descent_min: float = LANDING_DESCENT_MIN_MPS
    liftoff_speed_min: float = LIFTOFF_SPEED_MIN_MPS
    zmp_travel_min: float = 0.0
    joint_range: tuple[tuple[float, float], ...] = JOINT_RANGE_RAD
    zmp_start: float | None = None
    zmp_end: float | None = None
    nodes: int = DEFAULT_NODES
    max_iterations: int = MAX_ITERATIONS
    tolerance: float = TOLERANCE
    fine_samples: int = DEFAULT_FINE_SAMPLES
    refinements: int = REFINEMENTS
    restarts: int = RESTARTS
    continuation: bool = True

    def __post_init__(self) -> None:
        """Refuse a bound or a budget the designer cannot use (`DesignError` names the setting)."""
        positive = ("torque_limit", "mu", "friction_use", "torso_pitch_max", "w_min", "eigenvalue_max",
                    "landing_speed_max", "tolerance")
        non_negative = ("normal_force_min", "zmp_margin", "clearance", "landing_descent_min",
                        "liftoff_speed_min", "zmp_travel_min")
        for name in positive + non_negative + ("knee_min", "zmp_start", "zmp_end"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise DesignError(f"{name} = {value} is not a finite number", setting=name, value=value)
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise DesignError(f"{name} = {getattr(self, name)} must be positive", setting=name,
                                  value=getattr(self, name))
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise DesignError(f"{name} = {getattr(self, name)} must be >= 0", setting=name,
                                  value=getattr(self, name))
        if not (self.friction_use <= 1.0 and self.eigenvalue_max < 1.0):
            raise DesignError(f"friction_use = {self.friction_use} must be <= 1 and eigenvalue_max = "
                              f"{self.eigenvalue_max} < 1", setting="friction_use/eigenvalue_max")
        # nodes: a spectral grid needs 3; fine_samples: the fine check needs one inside the step
        for name, least in (("nodes", 3), ("max_iterations", 1), ("fine_samples", 3), ("refinements", 0),
                            ("restarts", 0)):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Integral) and value >= least):
                raise DesignError(f"{name} = {value} must be an integer >= {least}", setting=name, value=value)
        if self.side not in SIDES:
            raise DesignError(f"side = {self.side!r} must be one of {SIDES}", setting="side", value=self.side)

    @property
    def zmp_constrained(self) -> bool:
        """The request constrains the ZMP path: a travel or a fixed end point."""
        return self.zmp_travel_min > 0.0 or self.zmp_start is not None or self.zmp_end is not None

    def zmp_free(self) -> "DesignSettings":
        """The same request with the ZMP path free (the first stage of the continuation)."""
        return replace(self, zmp_travel_min=0.0, zmp_start=None, zmp_end=None)


@dataclass(frozen=True)
class ConstraintReport:
    """One constraint family: smallest margin (>= 0 feasible, equality: |residual|) on the optimiser's
    nodes and on the fine grid, in `unit`; `active` when the coarse margin is within tolerance of 0."""

    name: str
    unit: str
    coarse_margin: float
    fine_margin: float
    active: bool
    equality: bool = False
    tolerance: float = 0.0

    @property
    def holds(self) -> bool:
        """On the fine grid: margin >= -tolerance, or |residual| <= tolerance for an equality
        (`tolerance` = FEASIBILITY_TOL x the family's scale, SLSQP's own feasibility)."""
        return abs(self.fine_margin) <= self.tolerance if self.equality else self.fine_margin >= -self.tolerance

    def __str__(self) -> str:
        kind = "eq " if self.equality else "ineq"
        flag = "ACTIVE" if self.active else ""
        return (f"{self.name:<24s} {kind} coarse {self.coarse_margin:+.4e} fine {self.fine_margin:+.4e} "
                f"{self.unit:<7s} {flag}")


@dataclass(frozen=True)
class DesignProgress:
    """One optimiser iteration, as handed to the progress callback."""

    iteration: int
    cost: float
    max_violation: float
    elapsed: float


@dataclass(frozen=True)
class DesignResult:
    """A designed gait and how it was obtained.

    `cost` = (1/L) ∫ τᵀτ dt [N²·m²·s/m] on the fine orbit; `constraints` the margins per family.
    """

    gait: Gait
    analysis: OrbitAnalysis
    cost: float
    iterations: int
    evaluations: int
    wall_time: float
    success: bool
    message: str
    constraints: tuple[ConstraintReport, ...]
    x: np.ndarray = field(repr=False)

    @property
    def feasible(self) -> bool:
        """Every constraint family holds on the fine grid (`ConstraintReport.holds`)."""
        return all(c.holds for c in self.constraints)

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the active constraint families."""
        return tuple(c.name for c in self.constraints if c.active)

    def summary(self) -> str:
        """A few lines: the orbit, the cost, the optimiser's counts and every constraint's margins."""
        a = self.analysis
        lines = [
            f"step length {a.step_length:.4f} m, period {a.step_duration:.4f} s, speed {a.speed:.4f} m/s, "
            f"cost {self.cost:.6g} N^2 m^2 s/m",
            f"lambda {a.eigenvalue:.5f}, delta {a.delta:.5f}, Phi {a.Phi:.5f}, Psi {a.Psi:.5f}, "
            f"sdot- {a.sdot_before_impact:.5f} 1/s, sdot+ {a.sdot_after_impact:.5f} 1/s",
            f"ZMP {self.gait.zmp_start:+.4f} -> {self.gait.zmp_end:+.4f} m, impact energy loss "
            f"{100 * a.impact.energy_loss:.1f} %, max |tau| {a.max_torque:.1f} N m",
            f"exists {a.exists}, unique {a.unique}, stable {a.stable}, admissible {a.admissible}; "
            f"optimiser: {self.message} ({self.iterations} iterations, {self.evaluations} evaluations, "
            f"{self.wall_time:.1f} s)",
            "constraints (margin >= 0 feasible):",
        ]
        lines += ["  " + str(c) for c in self.constraints]
        return "\n".join(lines)


# -- parametrisation -------------------------------------------------------------------------------
def interior_points(degree: int) -> np.ndarray:
    """The d - 3 interior points s_j = j / (d - 2), j = 1 .. d - 3, where q_d is a decision variable."""
    return np.arange(1, degree - 2) / (degree - 2)


#: The ZMP end points enter the decision vector in this unit [m], which puts them on the scale of
#: the joint angles [rad] for SLSQP's quasi-Newton steps.
ZMP_UNIT_M = 0.1


@dataclass(frozen=True)
class Parametrisation:
    """Decision vector x ↔ gait, for one degree, stance side and step length.

    x = [stance leg at s = 1 (3), q_d(s_j) at the d-3 interior s_j (6 each), q_d'(1) (6), κ,
    l_d(0)/ZMP_UNIT_M, l_d(1)/ZMP_UNIT_M] and, in speed mode (`step_length` None), the step length L [m].
    The swing leg at s = 1 follows from the stance leg by inverse kinematics (`landing_leg`): the
    swing sole is flat on the ground at x = L, exactly. The 6 x (d+1) coefficients solve the
    Hermite-type system p(0), p'(0), p(s_j), p(1), p'(1) (one matrix for every joint).
    """

    degree: int
    step_length: float | None
    interp_inverse: np.ndarray

    @classmethod
    def create(cls, degree: int, step_length: float | None) -> "Parametrisation":
        """The parametrisation of q_d of `degree` >= 3; `step_length` None frees the step length."""
        if degree < 3:
            raise DesignError(f"degree must be >= 3 for an impact-compatible path (4 end conditions), got {degree}",
                              setting="degree", value=degree)
        pw = np.arange(degree, -1, -1, dtype=float)

        def val(s: float) -> np.ndarray:
            return s ** pw

        def der(s: float) -> np.ndarray:
            return np.where(pw > 0, pw * s ** np.maximum(pw - 1, 0), 0.0)

        rows = [val(0.0), der(0.0)] + [val(s) for s in interior_points(degree)] + [val(1.0), der(1.0)]
        return cls(degree=degree, step_length=step_length, interp_inverse=np.linalg.inv(np.array(rows)))

    @property
    def free_length(self) -> bool:
        """The step length is a decision variable (speed mode)."""
        return self.step_length is None

    @property
    def n_interior(self) -> int:
        """Number of interior points s_j (d - 3)."""
        return self.degree - 3

    @property
    def size(self) -> int:
        """Length of the decision vector x."""
        return 3 + 6 * (1 + self.n_interior) + 3 + int(self.free_length)

    def length(self, x: np.ndarray) -> float:
        """The step length L [m] of x (the fixed one, or x's last entry in speed mode)."""
        return float(x[-1]) if self.free_length else float(self.step_length)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """x as (stance leg at s = 1, q_d(s_j) rows, q_d'(1), κ, l_d(0) [m], l_d(1) [m])."""
        k = self.n_interior
        stance1 = x[:3]
        qi = x[3:3 + 6 * k].reshape(k, 6)
        dq1 = x[3 + 6 * k:9 + 6 * k]
        kappa, z0, z1 = x[9 + 6 * k:12 + 6 * k]
        return stance1, qi, dq1, float(kappa), float(z0) * ZMP_UNIT_M, float(z1) * ZMP_UNIT_M

    def coefficients(self, q1: np.ndarray, qi: np.ndarray, dq1: np.ndarray, dq0: np.ndarray) -> np.ndarray:
        """The 6 x (d+1) monomial coefficients (highest power first) with q_d(0) = swap(q1), q_d'(0) = dq0,
        q_d(s_j) = qi[j], q_d(1) = q1, q_d'(1) = dq1."""
        values = np.vstack([swap_roles(q1), dq0, *qi, q1, dq1])  # (d+1) x 6
        return (self.interp_inverse @ values).T

    def gait(self, biped: Biped, x: np.ndarray, side: str, description: str = "") -> tuple[Gait, float]:
        """The gait for x (and κ)."""
        stance1, qi, dq1, kappa, l0, l1 = self.split(x)
        q1 = np.concatenate([stance1, landing_leg(biped, side, stance1, self.length(x))])
        Delta = analysis.impact_map(biped, side, q1).Delta
        dq0 = kappa * (Delta @ dq1)
        return Gait(coefficients=self.coefficients(q1, qi, dq1, dq0), zmp_start=l0, zmp_end=l1,
                    description=description), kappa

    def from_gait(self, biped: Biped, gait: Gait, side: str) -> np.ndarray:
        """Decision vector of an existing gait (κ from the least-squares fit of q_d'(0); in speed
        mode L from its landing)."""
        q1, dq1, _ = gait.path(1.0)
        _, dq0, _ = gait.path(0.0)
        qi = [gait.path(s)[0] for s in interior_points(self.degree)]
        u = analysis.impact_map(biped, side, q1).Delta @ dq1
        kappa = float(dq0 @ u / (u @ u))
        x = np.concatenate([q1[:3], *qi, dq1, [kappa, gait.zmp_start / ZMP_UNIT_M, gait.zmp_end / ZMP_UNIT_M]])
        if self.free_length:
            q_f = biped.configuration(side, q1)
            x = np.append(x, biped.sole_pose(other_side(side), q_f)[0])
        return x


def landing_leg(biped: Biped, side: str, stance: np.ndarray, step_length: float,
                tol: float = 1e-13, max_newton: int = 4) -> np.ndarray:
    """Swing leg (hip, knee, ankle) that puts the swing sole flat on the ground at x = step_length,
    knee bent forward, for the stance leg angles `stance`.

    Closed-form two-link inverse kinematics (`leg_ik`) on the model's segment lengths, then Newton
    steps on the Pinocchio sole pose (swing joints only move the swing sole) to round-off.

    Args:
        biped: the robot.
        side: stance side.
        stance: stance hip, knee, ankle angles [rad].
        step_length: x of the landing sole from the stance sole [m].
        tol: Newton stops when the sole pose is this close [m, rad].
        max_newton: at most this many Newton steps.
    """
    geom = leg_geometry(biped)
    model, data = biped.model, biped.data
    q = np.concatenate([stance, np.zeros(3)])
    q_f = biped.configuration(side, q)
    pin.forwardKinematics(model, data, q_f)
    hip_id = model.getJointId(biped.description.joints(other_side(side))[0])
    hip = data.oMi[hip_id].translation[[0, 2]]
    q[3:] = leg_ik(geom, hip, np.array([step_length, geom.ankle_height]), torso_pitch=q_f[2])
    target = np.array([step_length, 0.0, 0.0])
    idx = biped.joint_indices(side)[3:]
    for _ in range(max_newton):
        q_f = biped.configuration(side, q)
        r = biped.sole_pose(other_side(side), q_f) - target
        if np.max(np.abs(r)) < tol:
            break
        J = biped.sole_jacobian(other_side(side), q_f)[:, idx]
        q[3:] -= np.linalg.solve(J, r)
    return q[3:]


# -- initial guess ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class LegGeometry:
    """Segment lengths of a leg [m]: hip to knee, knee to ankle, and the ankle's height above the sole."""

    femur: float
    tibia: float
    ankle_height: float


def leg_geometry(biped: Biped) -> LegGeometry:
    """Femur and tibia lengths and ankle height from the model (joint and sole frame placements)."""
    model = biped.fixed_model
    names = biped.description.joints("left")
    knee = model.jointPlacements[model.getJointId(names[1])].translation
    ankle = model.jointPlacements[model.getJointId(names[2])].translation
    sole = model.frames[model.getFrameId(biped.description.sole("left"))].placement.translation
    if max(abs(knee[0]), abs(ankle[0]), abs(sole[0])) > 1e-12:
        raise DesignError("the designer's inverse kinematics needs knee, ankle and sole directly below "
                          f"hip, knee and ankle at q = 0 (x offsets {knee[0]}, {ankle[0]}, {sole[0]} m)")
    return LegGeometry(femur=float(np.linalg.norm(knee)), tibia=float(np.linalg.norm(ankle)),
                        ankle_height=float(-sole[2]))


def leg_ik(geom: LegGeometry, hip: np.ndarray, ankle: np.ndarray, torso_pitch: float = 0.0,
           foot_pitch: float = 0.0) -> np.ndarray:
    """(hip, knee, ankle) angles putting the ankle at `ankle` from the hip, knee bent forward.

    A segment of pitch θ hanging from point p ends at p + ℓ (-sin θ, -cos θ) (docs/method.md,
    "Conventions"); femur pitch = torso + q_hip, tibia = femur + q_knee, foot = tibia + q_ankle.

    Args:
        geom: the leg's segment lengths.
        hip: hip position (x, z) [m].
        ankle: ankle position (x, z) [m], farther than the leg's reach is clipped to 0.999 of it.
        torso_pitch: torso pitch [rad].
        foot_pitch: pitch of the foot [rad].
    """
    d = np.asarray(ankle, float) - np.asarray(hip, float)
    r = float(np.linalg.norm(d))
    l1, l2 = geom.femur, geom.tibia
    r = min(r, 0.999 * (l1 + l2))
    theta = math.atan2(-d[0], -d[1])
    g1 = math.acos(np.clip((l1 ** 2 + r ** 2 - l2 ** 2) / (2 * l1 * r), -1, 1))
    g2 = math.acos(np.clip((l2 ** 2 + r ** 2 - l1 ** 2) / (2 * l2 * r), -1, 1))
    femur, tibia = theta - g1, theta + g2
    return np.array([femur - torso_pitch, tibia - femur, foot_pitch - tibia])


def cartesian_posture(geom: LegGeometry, s: float, L: float, hip_z: float, lift: float) -> np.ndarray:
    """Role-ordered posture of a simple Cartesian gait at s: the hip moves from -L/2 to L/2 over the
    stance ankle at constant height, torso upright, the swing ankle from -L to L along
    x = -L + 2L (3s² - 2s³), z = h + 4 lift s (1 - s), both feet flat.

    Args:
        geom: the leg's segment lengths.
        s: path parameter in [0, 1].
        L: step length [m].
        hip_z: hip height above the ground [m].
        lift: the swing ankle's rise at mid-step [m].
    """
    ha = geom.ankle_height
    hip = np.array([L * (s - 0.5), hip_z])
    swing = np.array([-L + 2 * L * (3 * s ** 2 - 2 * s ** 3), ha + 4 * lift * s * (1 - s)])
    return np.concatenate([leg_ik(geom, hip, [0.0, ha]), leg_ik(geom, hip, swing)])


def initial_guess(biped: Biped, step_length: float, degree: int, zmp: tuple[float, float],
                  side: str = "left") -> np.ndarray:
    """Decision vector of a simple Cartesian gait (`cartesian_posture`): its postures at s = 1 and the
    interior points, its derivative at s = 1, and κ from the least-squares fit of its derivative at
    s = 0 to the impact map's image of the one at s = 1.

    Args:
        biped: the robot.
        step_length: step length of the Cartesian gait [m].
        degree: polynomial degree of q_d.
        zmp: l_d(0), l_d(1) [m].
        side: stance side.
    """
    geom = leg_geometry(biped)
    L = step_length
    reach = geom.femur + geom.tibia
    hip_z = geom.ankle_height + 0.97 * math.sqrt(max(reach ** 2 - (0.5 * L) ** 2, 0.25 * reach ** 2))
    lift = 0.06

    def posture(s: float) -> np.ndarray:
        return cartesian_posture(geom, s, L, hip_z, lift)

    h = 1e-6
    q1 = posture(1.0)
    qi = [posture(s) for s in interior_points(degree)]
    dq1 = (posture(1.0) - posture(1.0 - h)) / h
    dq0 = (posture(h) - posture(0.0)) / h
    u = analysis.impact_map(biped, side, q1).Delta @ dq1
    kappa = float(np.clip(np.linalg.norm(dq0) / np.linalg.norm(u), *KAPPA_BOUNDS))
    return np.concatenate([q1[:3], *qi, dq1, [kappa, zmp[0] / ZMP_UNIT_M, zmp[1] / ZMP_UNIT_M]])


# -- evaluation ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Family:
    name: str
    unit: str
    scale: float
    equality: bool = False


def planar_swing_sole(geom: LegGeometry, q: np.ndarray) -> np.ndarray:
    """Swing sole (x, z, pitch) relative to the stance sole for role-ordered postures q (rows),
    in closed form for a collinear planar chain (the geometry `leg_geometry` accepts).

    Absolute pitches: stance tibia -q_sa, stance femur -q_sa - q_sk, torso -(q_sa + q_sk + q_sh),
    then down the swing leg adding q_wh, q_wk, q_wa. Going up a segment of pitch θ adds
    ℓ (sin θ, cos θ), going down subtracts it (docs/method.md, "Conventions"); the sole sits h below the
    ankle along the foot's -z: -h (sin θ_foot, cos θ_foot).
    """
    q = np.atleast_2d(q)
    tib_s = -q[:, 2]
    fem_s = tib_s - q[:, 1]
    torso = fem_s - q[:, 0]
    fem_w = torso + q[:, 3]
    tib_w = fem_w + q[:, 4]
    foot_w = tib_w + q[:, 5]
    lt, lf, h = geom.tibia, geom.femur, geom.ankle_height
    x = lt * (np.sin(tib_s) - np.sin(tib_w)) + lf * (np.sin(fem_s) - np.sin(fem_w)) - h * np.sin(foot_w)
    z = h + lt * (np.cos(tib_s) - np.cos(tib_w)) + lf * (np.cos(fem_s) - np.cos(fem_w)) - h * np.cos(foot_w)
    return np.column_stack([x, z, foot_w])


def _sole_heights(biped: Biped, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heel and toe heights [m] of soles with planar poses (x, z, pitch) (rows)."""
    d = biped.description
    return heel_toe_heights(pose[:, 1], pose[:, 2], d.heel_x, d.toe_x)


def _kinematics(biped: Biped, gait: Gait, s: np.ndarray) -> dict[str, np.ndarray]:
    """Joint angles, torso pitch and swing heel / toe heights at s (closed-form kinematics, checked
    against Pinocchio in tests/test_design.py)."""
    q = gait.path_grid(s)[0]
    pose = planar_swing_sole(leg_geometry(biped), q)
    torso = -np.sum(q[:, :3], axis=1)  # as analysis.path_dynamics
    heel, toe = _sole_heights(biped, pose)
    return dict(ks=s, kq=q, ktorso=torso, kheel=heel, ktoe=toe)


def _orbit_w(rmap: ReturnMap) -> tuple[float, np.ndarray]:
    """w* and w(s) at the return map's nodes on the periodic orbit, with 1 - λ kept >= 1e-3 so that a
    trial point without a fixed point (λ >= 1) still gives finite values."""
    w_star = rmap.Psi / max(1.0 - rmap.eigenvalue, 1e-3)
    return w_star, rmap.w_from(rmap.delta ** 2 * w_star)


def _orbit_arrays(biped: Biped, rmap: ReturnMap, gait: Gait, kinematic_samples: int) -> dict[str, np.ndarray]:
    """Orbit quantities at the return map's nodes (the coarse grid); the kinematic constraints
    (clearance, knees, torso, joint ranges) also on `kinematic_samples` uniform points, where they cost
    a forward kinematics each instead of a dynamics evaluation."""
    dyn = rmap.dynamics
    w_star, w = _orbit_w(rmap)
    wrench = dyn.wrench(w)
    heel, toe = _sole_heights(biped, dyn.swing_pose)
    duration = float(rmap.grid.weights @ (1.0 / np.sqrt(np.maximum(w, 1e-6))))
    arr = dict(s=dyn.s, w=w, w_star=np.array(w_star), duration=np.array(duration), q=dyn.q, tau=dyn.torques(w),
               R_x=wrench[:, 0], R_z=wrench[:, 1], den=dyn.denominator,
               ks=dyn.s, kq=dyn.q, ktorso=dyn.torso_pitch, kheel=heel, ktoe=toe)
    if kinematic_samples:
        extra = _kinematics(biped, gait, np.linspace(0.0, 1.0, kinematic_samples)[1:-1])
        for key, value in extra.items():
            arr[key] = np.concatenate([arr[key], value])
    return arr


def _margins(biped: Biped, st: DesignSettings, gait: Gait, arr: dict, rmap: ReturnMap, L: float,
             den_sign: float) -> dict[str, np.ndarray]:
    """Every constraint as margins (>= 0 feasible; equalities: residual), physical units."""
    s = arr["ks"]
    inner = (s > 1e-9) & (s < 1 - 1e-9)
    # (4 s (1 - s))² peaks at mid-step and is flat at both ends, where the foot leaves and meets the
    # ground: a linear start would demand a lift-off speed the impact cannot give.
    shape = st.clearance * (4 * s[inner] * (1 - s[inner])) ** 2
    lo, hi = _design_limits(biped, st)
    muz = st.mu * st.friction_use * arr["R_z"]
    w_star = float(arr["w_star"])
    sdm = math.sqrt(max(w_star, st.w_min))
    dyn = rmap.dynamics
    imp = rmap.impact
    lam_imp = imp.impulse @ dyn.dq[-1]  # per unit ṡ⁻ (> 0): signs and ratios as on the orbit
    heel_x, toe_x = biped.description.heel_x, biped.description.toe_x
    land_pose = dyn.swing_pose[-1]
    old_pose = np.zeros(3)
    lift = biped.foot_points(old_pose, imp.old_stance_rate @ dyn.dq[-1] * sdm)
    land = biped.foot_points(land_pose, dyn.swing_rate[-1] * sdm)
    knees = arr["kq"][:, [1, 4]]
    cop_lo, cop_hi = heel_x + st.zmp_margin, toe_x - st.zmp_margin
    m = {
        "landing_pose": np.array([land_pose[0] - L, land_pose[1], land_pose[2]]),
        "w_min": arr["w"] - st.w_min,
        "eigenvalue": np.array([st.eigenvalue_max - rmap.eigenvalue]),
        "zmp_denominator": den_sign * arr["den"] / np.max(np.abs(arr["den"])) - 0.05,
        "normal_force": arr["R_z"] - st.normal_force_min,
        "friction": np.concatenate([muz - arr["R_x"], muz + arr["R_x"]]),
        "heel_clearance": arr["kheel"][inner] - shape,
        "toe_clearance": arr["ktoe"][inner] - shape,
        "knee_bending": (knees - st.knee_min).ravel(),
        "torso_upright": np.concatenate([st.torso_pitch_max - arr["ktorso"], st.torso_pitch_max + arr["ktorso"]]),
        "joint_limits": np.concatenate([(arr["kq"] - lo).ravel(), (hi - arr["kq"]).ravel()]),
        "torque_limits": np.concatenate([(st.torque_limit - arr["tau"]).ravel(),
                                         (st.torque_limit + arr["tau"]).ravel()]),
        "zmp_on_sole": np.array([gait.zmp_start - cop_lo, cop_hi - gait.zmp_start,
                                 gait.zmp_end - cop_lo, cop_hi - gait.zmp_end]),
        "zmp_travel": np.array([gait.zmp_slope - st.zmp_travel_min]),
        "impact_normal": np.array([lam_imp[1]]),
        "impact_friction": np.array([st.mu * st.friction_use * lam_imp[1] - lam_imp[0],
                                     st.mu * st.friction_use * lam_imp[1] + lam_imp[0]]),
        "impact_cop": np.array([-lam_imp[2] - cop_lo * lam_imp[1], cop_hi * lam_imp[1] + lam_imp[2]]),
        "liftoff": np.array([lift.heel_velocity[1], lift.toe_velocity[1]]) - st.liftoff_speed_min,
        "landing_descent": -np.array([land.heel_velocity[1], land.toe_velocity[1]]) - st.landing_descent_min,
        "landing_speed": st.landing_speed_max ** 2 - np.array([land.heel_velocity @ land.heel_velocity,
                                                               land.toe_velocity @ land.toe_velocity]),
    }
    if st.speed is not None:
        m["speed"] = np.array([L - st.speed * float(arr["duration"])])
    return m


_FAMILIES = {
    "landing_pose": _Family("landing_pose", "m, rad", 0.1, equality=True),
    "speed": _Family("speed", "m", 0.1, equality=True),
    "w_min": _Family("w_min", "1/s^2", 1.0),
    "eigenvalue": _Family("eigenvalue", "-", 0.1),
    "zmp_denominator": _Family("zmp_denominator", "-", 0.1),
    "normal_force": _Family("normal_force", "N", 100.0),
    "friction": _Family("friction", "N", 100.0),
    "heel_clearance": _Family("heel_clearance", "m", 0.01),
    "toe_clearance": _Family("toe_clearance", "m", 0.01),
    "knee_bending": _Family("knee_bending", "rad", 0.1),
    "torso_upright": _Family("torso_upright", "rad", 0.1),
    "joint_limits": _Family("joint_limits", "rad", 1.0),
    "torque_limits": _Family("torque_limits", "N m", 50.0),
    "zmp_on_sole": _Family("zmp_on_sole", "m", 0.01),
    "zmp_travel": _Family("zmp_travel", "m", 0.01),
    "impact_normal": _Family("impact_normal", "N s/(1/s)", 10.0),
    "impact_friction": _Family("impact_friction", "N s/(1/s)", 10.0),
    "impact_cop": _Family("impact_cop", "N m s/(1/s)", 1.0),
    "liftoff": _Family("liftoff", "m/s", 0.1),
    "landing_descent": _Family("landing_descent", "m/s", 0.1),
    "landing_speed": _Family("landing_speed", "m^2/s^2", 0.1),
}


def _effort(rmap: ReturnMap, w: np.ndarray, tau: np.ndarray, L: float) -> float:
    """(1/L) ∫₀¹ τᵀτ / √w ds on the node grid."""
    integrand = np.sum(tau ** 2, axis=1) / np.sqrt(np.maximum(w, 1e-6))
    return float(rmap.grid.weights @ integrand) / L


def effort_per_metre(rmap: ReturnMap, step_length: float) -> float:
    """The design's cost J = (1/L) ∫ τᵀτ dt = (1/L) ∫₀¹ τᵀτ / √w ds [N²·m²·s/m] on the periodic orbit
    of `rmap`, by its nodes' Clenshaw-Curtis rule (`DesignResult.cost` on the fine orbit's map)."""
    w = _orbit_w(rmap)[1]
    return _effort(rmap, w, rmap.dynamics.torques(w), step_length)


class _Problem:
    """Cost and constraints of one design request, with one cached evaluation per x.

    `value(x)` = [cost / cost_scale, equalities / scale, inequalities / scale] (SLSQP's units, scales of
    `_FAMILIES`), its Jacobian by forward differences. `refine` moves to denser grids.
    """

    def __init__(self, biped: Biped, param: Parametrisation, settings: DesignSettings, den_sign: float):
        self.biped, self.param, self.st, self.den_sign = biped, param, settings, den_sign
        self.nodes = settings.nodes
        self.evaluations = 0
        self.cost_scale = COST_SCALE
        self.kinematic_samples = KINEMATIC_SAMPLES
        self._x = None
        self._val = None
        self._jx = None
        self._jac = None
        self.eq_names = [n for n in ("landing_pose", "speed") if n != "speed" or settings.speed is not None]

    def length(self, x: np.ndarray) -> float:
        return self.param.length(x)

    def evaluate_raw(self, x: np.ndarray) -> tuple[float, dict[str, np.ndarray], Gait, ReturnMap]:
        self.evaluations += 1
        gait, _ = self.param.gait(self.biped, x, self.st.side)
        rmap = analysis.return_map(self.biped, gait, self.st.side, self.nodes)
        arr = _orbit_arrays(self.biped, rmap, gait, self.kinematic_samples)
        L = self.length(x)
        margins = _margins(self.biped, self.st, gait, arr, rmap, L, self.den_sign)
        return _effort(rmap, arr["w"], arr["tau"], L), margins, gait, rmap

    def _vector(self, x: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            cost, margins, _, _ = self.evaluate_raw(x)
        eq = [margins[n] / _FAMILIES[n].scale for n in self.eq_names]
        ineq = [margins[n] / _FAMILIES[n].scale
                for n in margins if n not in self.eq_names]
        v = np.concatenate([[cost / self.cost_scale], *eq, *ineq])
        # A trial point with a singular path (a·q_d' ~ 0 overflows the integrals): large but finite
        # values keep SLSQP's line search stepping back.
        return np.nan_to_num(v, nan=-1e3, posinf=1e3, neginf=-1e3)

    def forget(self) -> None:
        """Drop the cached evaluation (after the grids or the cost scale change)."""
        self._x = self._jx = None

    def refine(self) -> None:
        """Denser grids for the next round (REFINE_NODES_ADDED nodes more, the kinematic intervals
        halved) and REFINE_COST_SCALE."""
        self.nodes += REFINE_NODES_ADDED
        self.kinematic_samples = 2 * self.kinematic_samples - 1
        self.cost_scale = REFINE_COST_SCALE
        self.forget()

    def value(self, x: np.ndarray) -> np.ndarray:
        if self._x is None or not np.array_equal(x, self._x):
            self._val = self._vector(x)
            self._x = x.copy()
        return self._val

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        if self._jx is None or not np.array_equal(x, self._jx):
            f0 = self.value(x)
            J = np.empty((len(f0), len(x)))
            for k in range(len(x)):
                h = 1e-6 * max(1.0, abs(x[k]))
                xk = x.copy()
                xk[k] += h
                J[:, k] = (self._vector(xk) - f0) / h
            self._jac = J
            self._jx = x.copy()
        return self._jac

    @property
    def n_eq(self) -> int:
        return 3 + int(self.st.speed is not None)

    # SLSQP's callables: the scaled cost, the equalities and the inequalities, and their Jacobians
    def cost(self, x: np.ndarray) -> float:
        return self.value(x)[0]

    def cost_gradient(self, x: np.ndarray) -> np.ndarray:
        return self.jacobian(x)[0]

    def equalities(self, x: np.ndarray) -> np.ndarray:
        return self.value(x)[1:1 + self.n_eq]

    def equality_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.jacobian(x)[1:1 + self.n_eq]

    def inequalities(self, x: np.ndarray) -> np.ndarray:
        return self.value(x)[1 + self.n_eq:]

    def inequality_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.jacobian(x)[1 + self.n_eq:]

    def violation(self, v: np.ndarray) -> float:
        """Largest scaled violation of a `value` vector: |equality| or -inequality [-]."""
        ne = self.n_eq
        return max(float(np.max(np.abs(v[1:1 + ne]))), float(-np.min(np.append(v[1 + ne:], 0.0))))


def _design_limits(biped: Biped, st: DesignSettings) -> tuple[np.ndarray, np.ndarray]:
    """Joint range of the design in role order: the URDF's limits cut to `st.joint_range`."""
    lo, hi, _ = analysis.joint_limits(biped, st.side)
    rng = np.array(st.joint_range * 2)
    return np.maximum(lo, rng[:, 0]), np.minimum(hi, rng[:, 1])


def _bounds(biped: Biped, param: Parametrisation, st: DesignSettings) -> list[tuple[float, float]]:
    lo, hi = _design_limits(biped, st)
    d = biped.description
    zmp_lo, zmp_hi = d.heel_x + st.zmp_margin, d.toe_x - st.zmp_margin
    b = [(float(a), float(c)) for a, c in zip(lo[:3], hi[:3], strict=True)]
    b += [(float(a), float(c)) for a, c in zip(lo, hi, strict=True)] * param.n_interior
    b += [(-VELOCITY_BOUND, VELOCITY_BOUND)] * 6 + [KAPPA_BOUNDS]
    u = ZMP_UNIT_M
    b += [(st.zmp_start / u, st.zmp_start / u) if st.zmp_start is not None else (zmp_lo / u, zmp_hi / u)]
    b += [(st.zmp_end / u, st.zmp_end / u) if st.zmp_end is not None else (zmp_lo / u, zmp_hi / u)]
    if param.free_length:
        b.append(STEP_LENGTH_BOUNDS_M)
    return b


def constraint_report(biped: Biped, settings: DesignSettings, gait: Gait, rmap: ReturnMap, fine: OrbitAnalysis,
                      step_length: float, kinematic_samples: int = KINEMATIC_SAMPLES) -> tuple[ConstraintReport, ...]:
    """Margins of every constraint family on the optimiser's nodes and on the fine orbit grid.

    Args:
        biped: the robot.
        settings: the bounds, the stance side and the speed (a speed request adds its equality).
        gait: the gait.
        rmap: its return map on the optimiser's nodes (the coarse grid).
        fine: its analysis on the fine grid (`analysis.analyse`).
        step_length: the step length the landing must meet [m] (the request's, or the free one).
        kinematic_samples: uniform samples of the kinematic constraints on the coarse grid.
    """
    sign = float(np.sign(rmap.dynamics.denominator[0]))
    coarse = _margins(biped, settings, gait, _orbit_arrays(biped, rmap, gait, kinematic_samples), rmap,
                      step_length, sign)
    o = fine.orbit
    fine_arr = dict(s=o.s, w=o.w, w_star=np.array(fine.w_star), duration=np.array(fine.step_duration), q=o.q,
                    tau=o.torques, R_x=o.R_x, R_z=o.R_z, den=o.denominator, ks=o.s, kq=o.q,
                    kheel=o.heel_clearance, ktoe=o.toe_clearance, ktorso=o.torso_pitch)
    fine_m = _margins(biped, settings, gait, fine_arr, rmap, step_length, sign)
    out = []
    for name, values in coarse.items():
        fam = _FAMILIES[name]
        if fam.equality:
            cm, fm = float(np.max(np.abs(values))), float(np.max(np.abs(fine_m[name])))
            active = True
        else:
            cm, fm = float(np.min(values)), float(np.min(fine_m[name]))
            active = cm <= ACTIVE_TOL * fam.scale
        out.append(ConstraintReport(name=name, unit=fam.unit, coarse_margin=cm, fine_margin=fm,
                                    active=active, equality=fam.equality, tolerance=FEASIBILITY_TOL * fam.scale))
    return tuple(out)


def check_zmp_request(biped: Biped, st: DesignSettings) -> None:
    """Raise `DesignError` if a fixed ZMP end point, or the requested travel, does not fit on the sole
    within the margin (the bounds the optimiser would otherwise be given empty)."""
    d = biped.description
    lo, hi = d.heel_x + st.zmp_margin, d.toe_x - st.zmp_margin
    for name, value in (("zmp_start", st.zmp_start), ("zmp_end", st.zmp_end)):
        if value is not None and not lo <= value <= hi:
            raise DesignError(f"{name} = {value} m is off the sole: it must lie in [{lo:.4g}, {hi:.4g}] m "
                              f"(heel {d.heel_x} m, toe {d.toe_x} m, margin {st.zmp_margin} m)", setting=name,
                              value=value)
    start = st.zmp_start if st.zmp_start is not None else lo
    end = st.zmp_end if st.zmp_end is not None else hi
    if end - start < st.zmp_travel_min:
        raise DesignError(f"a ZMP travel of {st.zmp_travel_min} m does not fit between {start:.4g} and "
                          f"{end:.4g} m on the sole", setting="zmp_travel_min", value=st.zmp_travel_min)


def check_request(step_length: float | None, speed: float | None, degree: int) -> None:
    """Raise `DesignError` naming the setting for a request the designer cannot serve."""
    if (step_length is None) == (speed is None):
        raise DesignError("give exactly one of step length and speed", setting="step_length/speed",
                          value=(step_length, speed))
    lo, hi = STEP_LENGTH_BOUNDS_M
    if step_length is not None and not (math.isfinite(step_length) and lo <= step_length <= hi):
        raise DesignError(f"step length {step_length} m is outside [{lo}, {hi}] m", setting="step_length",
                          value=step_length)
    if speed is not None and not (math.isfinite(speed) and 0.0 < speed <= SPEED_MAX_MPS):
        raise DesignError(f"speed {speed} m/s is outside (0, {SPEED_MAX_MPS}] m/s", setting="speed", value=speed)
    if degree < 3:
        raise DesignError(f"degree must be >= 3 for an impact-compatible path (4 end conditions), got {degree}",
                          setting="degree", value=degree)
    if degree > DEGREE_MAX:
        # monomials past this degree make SLSQP ill-conditioned and slow, with nothing gained
        raise DesignError(f"degree must be <= {DEGREE_MAX}, got {degree}", setting="degree", value=degree)


def check_design_request(biped: Biped, settings: DesignSettings) -> None:
    """The request check: raise `DesignError` (naming the setting) for a request the designer cannot
    serve, before any optimisation (`check_request`, `check_zmp_request`)."""
    check_request(settings.step_length, settings.speed, settings.degree)
    check_zmp_request(biped, settings)


# -- the design steps ------------------------------------------------------------------------------
def start_point(biped: Biped, param: Parametrisation, settings: DesignSettings,
                warm_start: Gait | None = None) -> np.ndarray:
    """The optimiser's start: the decision vector of `warm_start`, else the inverse-kinematics guess
    (`initial_guess`; in speed mode with a step of GUESS_DURATION_S at the requested speed), clipped
    to the bounds."""
    st = settings
    if st.step_length is not None:
        L0 = st.step_length
    else:
        L0 = float(np.clip(st.speed * GUESS_DURATION_S, *GUESS_LENGTH_M))
    zmp0 = (st.zmp_start if st.zmp_start is not None else GUESS_ZMP_M[0],
            st.zmp_end if st.zmp_end is not None else max(GUESS_ZMP_M[1], st.zmp_travel_min))
    if warm_start is not None:
        x0 = param.from_gait(biped, warm_start, st.side)
    else:
        x0 = initial_guess(biped, L0, st.degree, zmp0, st.side)
        if param.free_length:
            x0 = np.append(x0, L0)
    bounds = _bounds(biped, param, st)
    return np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds])


def _denominator_sign(biped: Biped, param: Parametrisation, st: DesignSettings, x: np.ndarray) -> float:
    """Sign of a·q_d' (eq. 28's denominator) at s = 0 on the path of x: the sign the design keeps."""
    gait, _ = param.gait(biped, x, st.side)
    return float(np.sign(analysis.return_map(biped, gait, st.side, st.nodes).dynamics.denominator[0])) or 1.0


class _Iterates:
    """SLSQP's iterates as they arrive (its callback): counted over every solve of a stage, handed to
    the progress callback, and the best one kept: feasible to FEASIBILITY_TOL with the least cost,
    else the least violation."""

    def __init__(self, prob: _Problem, x0: np.ndarray, progress: Callable[[DesignProgress], None] | None):
        self.prob, self.progress = prob, progress
        self.count = 0
        self.best_key = (math.inf, math.inf)
        self.best_x = x0
        self.t0 = time.perf_counter()

    def __call__(self, xk: np.ndarray) -> None:
        self.count += 1
        v = self.prob.value(xk)
        viol = self.prob.violation(v)
        key = (0.0, float(v[0])) if viol <= FEASIBILITY_TOL else (viol, float(v[0]))
        if key < self.best_key:
            self.best_key, self.best_x = key, xk.copy()
        if self.progress is not None:
            self.progress(DesignProgress(iteration=self.count, cost=float(v[0] * self.prob.cost_scale),
                                         max_violation=viol, elapsed=self.elapsed()))

    def elapsed(self) -> float:
        """Wall time since the stage started [s]."""
        return time.perf_counter() - self.t0

    def forget_best(self) -> None:
        """A new round (other grids, other scale): its iterates are compared afresh."""
        self.best_key = (math.inf, math.inf)


def _slsqp(prob: _Problem, x: np.ndarray, bounds: list[tuple[float, float]], iterates: _Iterates) -> OptimizeResult:
    """One SLSQP solve from x, with a fresh quasi-Newton Hessian."""
    constraints = [{"type": "eq", "fun": prob.equalities, "jac": prob.equality_jacobian},
                   {"type": "ineq", "fun": prob.inequalities, "jac": prob.inequality_jacobian}]
    return minimize(prob.cost, x, jac=prob.cost_gradient, method="SLSQP", bounds=bounds, constraints=constraints,
                    options={"maxiter": prob.st.max_iterations, "ftol": prob.st.tolerance}, callback=iterates)


def _solve_with_restarts(prob: _Problem, x: np.ndarray, bounds: list[tuple[float, float]],
                         iterates: _Iterates) -> tuple[np.ndarray, OptimizeResult]:
    """SLSQP from x, restarted up to `restarts` times from the best iterate while it ends unsuccessful
    or infeasible; the converged point, else the best iterate, and the last solve's result."""
    for _ in range(prob.st.restarts + 1):
        res = _slsqp(prob, x, bounds, iterates)
        end = prob.value(res.x)
        if res.success and prob.violation(end) <= FEASIBILITY_TOL:
            return res.x, res
        # SLSQP without a trust region can leave a good region; restart from the best iterate
        # with a fresh quasi-Newton Hessian.
        x = iterates.best_x
    return x, res


def _fine_check(biped: Biped, prob: _Problem, x: np.ndarray,
                res: OptimizeResult) -> tuple[Gait, OrbitAnalysis, tuple[ConstraintReport, ...]]:
    """The gait of x, its analysis on the fine grid and every constraint's margins."""
    st = prob.st
    gait, _ = prob.param.gait(biped, x, st.side, description=st.description)
    try:
        fine = analysis.analyse(biped, gait, st.side, mu=st.mu, samples=st.fine_samples)
    except (FloatingPointError, ValueError, OverflowError, np.linalg.LinAlgError) as exc:
        raise DesignFailure(f"the optimiser's gait cannot be analysed ({exc}); "
                            f"optimiser said: {res.message}", optimizer_message=str(res.message),
                            cause=str(exc)) from None
    rmap = analysis.return_map(biped, gait, st.side, prob.nodes)
    return gait, fine, constraint_report(biped, st, gait, rmap, fine, prob.length(x), prob.kinematic_samples)


def _design_stage(biped: Biped, st: DesignSettings, warm_start: Gait | None,
                  progress: Callable[[DesignProgress], None] | None) -> DesignResult:
    """One optimisation from the guess or `warm_start`: solves with restarts, each round checked on
    the fine grid; a violation between the nodes sends the next round to denser grids, warm, up to
    `st.refinements` times."""
    param = Parametrisation.create(st.degree, st.step_length)
    bounds = _bounds(biped, param, st)
    x = start_point(biped, param, st, warm_start)
    prob = _Problem(biped, param, st, _denominator_sign(biped, param, st, x))
    iterates = _Iterates(prob, x, progress)
    for round_ in range(st.refinements + 1):
        x, res = _solve_with_restarts(prob, x, bounds, iterates)
        gait, fine, report = _fine_check(biped, prob, x, res)
        short = [c for c in report if not c.equality and c.fine_margin < 0.0]
        if not short or round_ == st.refinements:
            break
        prob.refine()
        iterates.forget_best()
    wall = iterates.elapsed()
    return DesignResult(gait=gait, analysis=fine, cost=effort_per_metre(fine.return_map, fine.step_length),
                        iterations=iterates.count, evaluations=prob.evaluations, wall_time=wall,
                        success=bool(res.success), message=str(res.message), constraints=report, x=x)


def _continued(progress: Callable[[DesignProgress], None] | None,
               before: DesignResult) -> Callable[[DesignProgress], None] | None:
    """`progress` for a later stage: its iterations and time continue those of `before`."""
    if progress is None:
        return None

    def report(p: DesignProgress) -> None:
        progress(replace(p, iteration=p.iteration + before.iterations, elapsed=p.elapsed + before.wall_time))
    return report


def _continuation(biped: Biped, st: DesignSettings,
                  progress: Callable[[DesignProgress], None] | None) -> DesignResult:
    """The ZMP-free optimum first, then the constrained request warm-started from it; iterations,
    evaluations and wall time are those of both stages."""
    first = _design_stage(biped, st.zmp_free(), None, progress)
    second = _design_stage(biped, st, first.gait, _continued(progress, first))
    return replace(second, iterations=first.iterations + second.iterations,
                   evaluations=first.evaluations + second.evaluations,
                   wall_time=first.wall_time + second.wall_time)


def design_gait(biped: Biped, settings: DesignSettings, *, warm_start: Gait | None = None,
                progress: Callable[[DesignProgress], None] | None = None) -> DesignResult:
    """Optimise a gait of the requested step length [m] or speed [m/s] (docs/method.md, "Gait design").

    Minimises (1/L) ∫ τᵀτ dt subject to the bounds of `settings` (module docstring); the result is
    re-analysed on `settings.fine_samples` uniform points and every constraint reported. With
    `settings.continuation` and no warm start, a request that constrains the ZMP path (travel or
    fixed end points) is solved first with the ZMP free, and that gait is the warm start: from the
    inverse-kinematics postures directly SLSQP stalls far more often (default_gait.md).

    Args:
        biped: the robot.
        settings: the request (step length or speed, degree, side), its bounds and the optimiser's budget.
        warm_start: start from this gait instead of the inverse-kinematics guess (then no continuation).
        progress: called after every SLSQP iteration, counted across restarts, rounds and stages.

    Returns:
        The gait with its fine-grid analysis, cost, margins and the optimiser's counts; a gait that
        misses a constraint after every restart is returned too, with `feasible` False.

    Raises:
        DesignError: the request cannot be served (it names the setting).
        DesignFailure: the optimiser's gait cannot be analysed.
    """
    check_design_request(biped, settings)
    if settings.continuation and warm_start is None and settings.zmp_constrained:
        return _continuation(biped, settings, progress)
    return _design_stage(biped, settings, warm_start, progress)
