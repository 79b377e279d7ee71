"""Gait design: polynomial joint paths and a ZMP path, optimised for torque effort, basin or speed range
(docs/design.md; docs/method.md, "Gait design").

Cost (objective `torque`): J = (1/L) ∫ τᵀτ dt over one step on the analytic periodic orbit, dt = ds / ṡ,
i.e. J = (1/L) ∫₀¹ τ(s)ᵀτ(s) / √w(s) ds with τ = τ_w w + τ_0 on the path (`analysis.path_dynamics`);
SLSQP minimises ln J. Objective `basin`: the smallest ṡ⁺² that completes a step on the path
(`ReturnMap.slowest_start`), relative to the orbit's ṡ⁺² = δ² w*, as small as possible. Objective
`speed-range`: the widest span v_fast - v_slow of orbit speeds that one joint path walks through two
linear ZMP paths, their mean being the gait's own; the slow and fast orbits meet every condition of
`analysis.analyse` with the design's margins. Each takes a torque budget J <= B on the gait's orbit.

Parametrisation: each joint's polynomial of degree d >= 3 is fixed by its posture at s = 1, its
posture at d - 3 interior points s_j = j / (d - 2), its velocity at s = 1 and the two conditions at
s = 0 that make the path impact-compatible by construction: q_d(0) = swap(q_d(1)) and
q_d'(0) = κ Δ(q_d(1)) q_d'(1), κ > 0 (Δ the impact map, so δ = 1/κ; κ within KAPPA_BOUNDS and at most
1/`impact_min`, a request's least δ). The posture at s = 1 is its
landing posture (stance knee, swing knee, torso pitch), completed by inverse kinematics on the URDF's
own chain (`landing_posture`, `derivatives.PlanarChain`: hip, knee and ankle offsets of any kind), so
that both soles are flat on the ground, the swing sole at the step length, exactly.

Solver: SLSQP (scipy) with exact gradients of the cost and of every constraint (`derivatives`:
Pinocchio's RNEA derivatives through the path dynamics, the impact map's KKT system and the planar
chain, then the chain rule through the spectral return map), from `starts` deterministic starts drawn
from `seed` (perturbed inverse-kinematics gaits, each with its least-violating ZMP path), run across
`workers` processes on one BLAS thread each. The best feasible end point is polished: SLSQP to a tight
tolerance on a problem that also bounds the clearance and the orbit at their exact minima between
samples, Newton's method on its KKT conditions (`kkt_polish`), the fine check (`analysis.analyse`), and
a re-solve on denser grids while a constraint fails there.
"""
from __future__ import annotations

import contextlib
import ctypes
import math
import multiprocessing
import numbers
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np
from numpy.polynomial import chebyshev as cheb
from scipy.optimize import OptimizeResult, minimize

from . import analysis
from .analysis import OrbitAnalysis
from .derivatives import (
    SWAP,
    ImpactTerms,
    PlanarChain,
    Tangent,
    concatenate,
    impact_terms,
    matvec,
    path_primitives,
    path_terms,
    stack,
    toe_impact_terms,
    toe_path_terms,
)
from .description import SIDES, RobotDescription, other_side
from .errors import DesignError, DesignFailure
from .gait import FootRotation, Gait
from .model import Biped, swap_roles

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
#: The landing posture's triangle (`LandingPosture`): the stance hip at least this far from the line
#: between the hip offset point and the landing ankle [m] (far from the legs' reach; it keeps the
#: inverse kinematics regular).
LANDING_HEIGHT_MIN_M = 0.1
#: Bounds of κ = 1/δ [-] and of the end velocities q_d'(1) [rad per unit s].
KAPPA_BOUNDS = (0.25, 4.0)
#: The impact factor δ = ṡ⁺/ṡ⁻ = 1/κ at least this by default [-]: KAPPA_BOUNDS' own bound, so that the
#: default adds nothing. A request's `impact_min` lies in IMPACT_MIN_RANGE = [lo, hi) [-], the range of
#: δ that KAPPA_BOUNDS leaves: below lo the κ bound would override it unsaid, at hi it would fix κ. δ is a
#: ratio of path speeds, not of energies, and may exceed 1 (measured: the torque optimum at 0.4 m with the
#: ZMP free lands at δ = 1.74, 40 % of the kinetic energy lost; with the ZMP travelling 0.12 m at the
#: bound δ = 0.25, 43 % lost, where the default gait asks δ >= 0.56, 31 % lost).
IMPACT_MIN = 1.0 / KAPPA_BOUNDS[1]
IMPACT_MIN_RANGE = (IMPACT_MIN, 1.0 / KAPPA_BOUNDS[0])
VELOCITY_BOUND = 12.0
#: Largest speed a request may ask for [m/s].
SPEED_MAX_MPS = 1.5
#: Step length bounds (requests, and the free step length in speed mode) [m].
STEP_LENGTH_BOUNDS_M = (0.08, 0.8)
#: Cost unit of the torque objective ln(J / COST_SCALE) [N²·m²·s / m].
COST_SCALE = 1e4
#: Largest scaled constraint violation counted as feasible [-].
FEASIBILITY_TOL = 1e-6
#: A constraint whose margin is below this fraction of its scale is reported active.
ACTIVE_TOL = 1e-4
#: Chebyshev nodes of the optimiser's evaluation (cost, constraints); the result is re-analysed with
#: `analysis.DEFAULT_NODES` nodes and on a fine uniform grid.
DEFAULT_NODES = 17
DEFAULT_FINE_SAMPLES = 801
#: Uniform samples of the swing foot's clearance during optimisation (added to the Chebyshev nodes);
#: joint ranges, knees and torso are bounded at their exact extrema (`path_extrema`).
KINEMATIC_SAMPLES = 61
#: Uniform samples (with the ends) of the orbit's constraints between the Chebyshev nodes: w, the
#: ground reaction and the torques there come from the nodes' spectral interpolants.
DYNAMIC_SAMPLES = 41
#: Uniform samples of I(s) in the basin objective's bound (interpolated from the nodes).
BASIN_SAMPLES = 101
#: Each refinement round adds this many Chebyshev nodes [-] (and doubles the kinematic intervals).
REFINE_NODES_ADDED = 8
#: Optimiser budget by default: SLSQP iterations per solve [-], its ftol for the starts [-] and for the
#: polish of the best start [-] (on ln J: relative changes of the cost), warm re-solves on denser
#: grids [-], restarts of a stalled polish from its best iterate [-].
MAX_ITERATIONS = 200
TOLERANCE = 1e-7
POLISH_TOLERANCE = 1e-10
REFINEMENTS = 2
RESTARTS = 1
#: The Newton polish of the best start (`kkt_polish`): at most this many steps [-], stopping when a
#: step is below KKT_STEP_TOL [-]; constraints with SLSQP multipliers above KKT_MULTIPLIER_TOL [-]
#: count as active, rows of the active set below KKT_RANK_TOL x the largest pivot as dependent [-];
#: the Lagrangian's Hessian by forward differences of step KKT_HESSIAN_STEP [-].
KKT_STEPS = 6
KKT_STEP_TOL = 1e-11
KKT_MULTIPLIER_TOL = 1e-10
KKT_RANK_TOL = 1e-9
KKT_HESSIAN_STEP = 1e-6
#: The polish starts from an SLSQP end point at most this infeasible (scaled) [-].
KKT_START_VIOLATION = 1e-4
#: A solve stops after this many evaluations per allowed iteration [-] (a converging start needs 1.3).
EVALUATIONS_PER_ITERATION = 1.5
#: A start is abandoned when, from its ABANDON_AFTER-th iteration on, an iterate's scaled violation
#: exceeds ABANDON_VIOLATION [-] (measured: starts that came back to converge passed 1e6 on the way,
#: the ones that never return pass 1e20).
ABANDON_AFTER = 10
ABANDON_VIOLATION = 1e20
#: Starts of the multi-start search by default [-] and the seed that draws them [-].
STARTS = 8
SEED = 0
#: Start of the inverse-kinematics guess: ZMP end points [m] (the end at least the requested travel)
#: and, in speed mode, a step of this duration [s] with its length clipped to GUESS_LENGTH_M [m].
GUESS_ZMP_M = (0.0, 0.04)
GUESS_DURATION_S = 0.8
GUESS_LENGTH_M = (0.2, 0.5)
#: The inverse-kinematics guess (`cartesian_posture`): hip height as a fraction of the leg's reach
#: over half a step [-] and the swing ankle's rise at mid-step [m]; the starts of the multi-start
#: search draw them (and the torso lean [rad], a shift of the hip [m]) uniformly from these ranges.
GUESS_HIP_HEIGHT = 0.97
GUESS_LIFT_M = 0.06
START_HIP_HEIGHT = (0.90, 0.99)
START_LIFT_M = (0.03, 0.10)
START_LEAN_RAD = (-0.05, 0.12)
START_HIP_SHIFT_M = (-0.05, 0.05)
#: The starts' ZMP path: l_d(0) drawn from heel + margin up to this [m] (a ZMP far ahead of the ankle
#: at the start of the step throws the robot back), l_d(1) the requested travel ahead plus a draw from
#: this range [m].
START_ZMP_START_MAX_M = 0.02
START_ZMP_EXTRA_TRAVEL_M = (0.0, 0.06)
#: The ZMP paths a start's joint path is screened with (`_start_zmp`): this many start points over the
#: sole [-], each with these travels beyond the requested one [m].
START_ZMP_STARTS = 11
START_ZMP_TRAVELS = (0.0, 0.02, 0.04)
#: The speed-range search's start: the grid of ZMP end points screened on the torque-optimal joint
#: path (`_speed_range_start`) [m].
START_RANGE_SPACING_M = 0.01
#: Standard deviations of the noise the starts add to the guess's interior postures [rad] and end
#: velocities [rad per unit s].
START_POSTURE_NOISE_RAD = 0.02
START_VELOCITY_NOISE = 0.05
#: Highest polynomial degree of q_d the designer accepts.
DEGREE_MAX = 8
#: Design criteria (`DesignSettings.objective`).
OBJECTIVES = ("torque", "basin", "speed-range")


@dataclass(frozen=True, kw_only=True)
class DesignSettings:
    """One design request: what to design, the bounds the gait must meet and the optimiser's budget.

    Request: exactly one of `step_length` [m] and `speed` [m/s] (`check_request`; a settings object
    without either still serves `constraint_report`), the degree of q_d, the stance `side`, the
    `objective` (`OBJECTIVES`) with an optional `torque_budget` J <= it [N²·m²·s/m], and the gait
    file's `description`. Bounds (defaults: the module constants of the same meaning, units there):
    `zmp_start`, `zmp_end` fix l_d(0), l_d(1) [m] when given, `zmp_travel_min` asks
    l_d(1) - l_d(0) >= it [m], `impact_min` asks the impact factor δ = 1/κ >= it [-] (in
    IMPACT_MIN_RANGE; the default IMPACT_MIN is the parametrisation's own bound). Optimiser: `starts`
    starts drawn from `seed`, run on `workers` processes (the result does not depend on their number);
    `nodes` Chebyshev nodes of the cost and dynamic constraints, `max_iterations` SLSQP iterations per
    solve, its ftol `tolerance` (starts, on ln J) and `polish_tolerance` (the best start),
    `fine_samples` uniform samples of the final check, up to `refinements` warm re-solves on denser
    grids, up to `restarts` restarts of the polish from its best iterate when it stalls (a start is
    not restarted: the other starts are);
    `continuation`: each start of a ZMP-constrained request is solved first with the ZMP free.
    """

    step_length: float | None = None
    speed: float | None = None
    degree: int = 4
    side: str = "left"
    description: str = ""
    objective: str = "torque"
    torque_budget: float | None = None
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
    impact_min: float = IMPACT_MIN
    joint_range: tuple[tuple[float, float], ...] = JOINT_RANGE_RAD
    zmp_start: float | None = None
    zmp_end: float | None = None
    seed: int = SEED
    starts: int = STARTS
    workers: int = 1
    nodes: int = DEFAULT_NODES
    max_iterations: int = MAX_ITERATIONS
    tolerance: float = TOLERANCE
    polish_tolerance: float = POLISH_TOLERANCE
    fine_samples: int = DEFAULT_FINE_SAMPLES
    refinements: int = REFINEMENTS
    restarts: int = RESTARTS
    continuation: bool = False
    foot_rotation: bool = False
    rotation_start: float | None = None
    rotation_pitch_min: float = 0.0

    def __post_init__(self) -> None:
        """Refuse a bound or a budget the designer cannot use (`DesignError` names the setting)."""
        positive = ("torque_limit", "mu", "friction_use", "torso_pitch_max", "w_min", "eigenvalue_max",
                    "landing_speed_max", "tolerance", "polish_tolerance")
        non_negative = ("normal_force_min", "zmp_margin", "clearance", "landing_descent_min",
                        "liftoff_speed_min", "zmp_travel_min")
        for name in positive + non_negative + ("knee_min", "zmp_start", "zmp_end", "torque_budget", "impact_min"):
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
        lo, hi = IMPACT_MIN_RANGE
        if not lo <= self.impact_min < hi:
            raise DesignError(f"impact_min = {self.impact_min} must lie in [{lo}, {hi}): the impact factor "
                              f"delta = 1/kappa lies in [{lo}, {hi}] by the bounds on kappa", setting="impact_min",
                              value=self.impact_min)
        if self.torque_budget is not None and not self.torque_budget > 0.0:
            raise DesignError(f"torque_budget = {self.torque_budget} must be positive", setting="torque_budget",
                              value=self.torque_budget)
        if not (self.friction_use <= 1.0 and self.eigenvalue_max < 1.0):
            raise DesignError(f"friction_use = {self.friction_use} must be <= 1 and eigenvalue_max = "
                              f"{self.eigenvalue_max} < 1", setting="friction_use/eigenvalue_max")
        # nodes: a spectral grid needs 3; fine_samples: the fine check needs one inside the step
        for name, least in (("nodes", 3), ("max_iterations", 1), ("fine_samples", 3), ("refinements", 0),
                            ("restarts", 0), ("starts", 1), ("workers", 1), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, numbers.Integral) and value >= least):
                raise DesignError(f"{name} = {value} must be an integer >= {least}", setting=name, value=value)
        if self.side not in SIDES:
            raise DesignError(f"side = {self.side!r} must be one of {SIDES}", setting="side", value=self.side)
        if self.objective not in OBJECTIVES:
            raise DesignError(f"objective = {self.objective!r} must be one of {', '.join(OBJECTIVES)}",
                              setting="objective", value=self.objective)
        self._check_rotation()  # first: a rotation design refuses every objective but torque, budget or not
        if self.objective == "basin" and self.torque_budget is None:
            # measured at 0.4 m: the unbudgeted basin runs to the torque limit (J = 18024, 1.39 m/s) and its
            # gait fails the friction bound between the samples (docs/design.md, "Other objectives")
            raise DesignError("the basin objective needs a torque budget: without one the widest basin runs to "
                              "the torque limit and fails its friction bound between the samples",
                              setting="torque_budget", value=None)
        if self.objective == "speed-range" and (self.zmp_start is not None or self.zmp_end is not None):
            raise DesignError("the speed-range objective chooses both ZMP paths: it takes a ZMP travel, not "
                              "fixed ZMP end points", setting="zmp_start" if self.zmp_start is not None
                              else "zmp_end", value=self.zmp_start if self.zmp_start is not None else self.zmp_end)

    def _check_rotation(self) -> None:
        """Refuse a foot-rotation setting the designer cannot use (`DesignError` names it)."""
        if not self.foot_rotation:
            for name, unset in (("rotation_start", None), ("rotation_pitch_min", 0.0)):
                if getattr(self, name) != unset:
                    raise DesignError(f"{name} = {getattr(self, name)} needs foot_rotation", setting=name,
                                      value=getattr(self, name))
            return
        if self.objective != "torque":
            raise DesignError(f"foot_rotation designs for the torque objective only, not {self.objective!r}",
                              setting="objective", value=self.objective)
        if self.zmp_end is not None:
            raise DesignError("with foot_rotation the ZMP path ends at the toe at s_r: zmp_end cannot be fixed",
                              setting="zmp_end", value=self.zmp_end)
        lo, hi = ROTATION_START_BOUNDS
        if self.rotation_start is not None and not (math.isfinite(self.rotation_start)
                                                    and lo <= self.rotation_start <= hi):
            raise DesignError(f"rotation_start = {self.rotation_start} must lie in [{lo}, {hi}]",
                              setting="rotation_start", value=self.rotation_start)
        lo, hi = ROTATION_PITCH_BOUNDS_RAD
        if not (math.isfinite(self.rotation_pitch_min) and lo <= self.rotation_pitch_min < hi):
            raise DesignError(f"rotation_pitch_min = {self.rotation_pitch_min} rad must lie in [{lo}, {hi})",
                              setting="rotation_pitch_min", value=self.rotation_pitch_min)

    @property
    def kappa_bounds(self) -> tuple[float, float]:
        """Bounds of κ = 1/δ [-]: KAPPA_BOUNDS, the upper one lowered to 1/`impact_min` (δ >= impact_min)."""
        return KAPPA_BOUNDS[0], min(KAPPA_BOUNDS[1], 1.0 / self.impact_min)

    @property
    def zmp_constrained(self) -> bool:
        """The request constrains the ZMP path: a travel or a fixed end point."""
        return self.zmp_travel_min > 0.0 or self.zmp_start is not None or self.zmp_end is not None

    def zmp_free(self) -> "DesignSettings":
        """The same request with the ZMP path free (the first stage of the continuation)."""
        return replace(self, zmp_travel_min=0.0, zmp_start=None, zmp_end=None)

    def request(self) -> dict:
        """Every setting as plain JSON values (the report's `request`)."""
        out = asdict(self)
        out["joint_range"] = [list(r) for r in self.joint_range]
        return out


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
    """One step of the search, as handed to the progress callback: a finished start (`start` its index)
    or an iteration of the polish (`start` None); `iteration` counts SLSQP iterations so far."""

    iteration: int
    cost: float
    max_violation: float
    elapsed: float
    start: int | None = None
    feasible: bool = False


@dataclass(frozen=True)
class StartOutcome:
    """Where one start of the multi-start search ended: its decision vector and scaled objective, the
    largest scaled violation on the optimiser's grid, and the optimiser's counts and message."""

    index: int
    x: np.ndarray = field(repr=False)
    objective: float
    cost: float
    violation: float
    iterations: int
    evaluations: int
    wall_time: float
    success: bool
    message: str

    @property
    def feasible(self) -> bool:
        """Every constraint holds on the optimiser's grid to FEASIBILITY_TOL."""
        return self.violation <= FEASIBILITY_TOL


@dataclass(frozen=True)
class OrbitSummary:
    """One orbit of a designed joint path (speed-range designs have three): its ZMP path [m], speed
    [m/s], period [s], eigenvalue [-], cost [N²·m²·s/m] and whether `analyse` admits it."""

    name: str
    zmp_start: float
    zmp_end: float
    speed: float
    period: float
    eigenvalue: float
    cost: float
    admissible: bool


@dataclass(frozen=True)
class DesignResult:
    """A designed gait and how it was obtained.

    `cost` = (1/L) ∫ τᵀτ dt [N²·m²·s/m] on the fine orbit; `objective_value` the criterion of
    `settings.objective` on the fine orbit (the cost; the basin's ṡ⁺² ratio; the speed span [m/s]);
    `constraints` the margins per family; `starts` every start's outcome; `orbits` the orbits of the
    joint path the objective looked at (one, or the slow, nominal and fast orbits of speed-range).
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
    settings: DesignSettings = field(default_factory=DesignSettings, repr=False)
    objective_value: float = math.nan
    starts: tuple[StartOutcome, ...] = ()
    best_start: int | None = None
    orbits: tuple[OrbitSummary, ...] = ()
    polish: "KktPolish | None" = None

    @property
    def feasible(self) -> bool:
        """Every constraint family holds on the fine grid (`ConstraintReport.holds`)."""
        return all(c.holds for c in self.constraints)

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the active constraint families."""
        return tuple(c.name for c in self.constraints if c.active)

    @property
    def basin_margin(self) -> float:
        """1 - ṡ⁺²_min / ṡ⁺²* on the fine orbit: how far below the orbit's post-impact ṡ² a step still
        completes, relative to it (`ReturnMap.slowest_start`; of a rotation gait, through both phases) [-]."""
        a = self.analysis
        slowest = a.slowest_start if isinstance(a, RotationAnalysis) else a.return_map.slowest_start()
        return 1.0 - slowest / a.sdot_after_impact ** 2

    def summary(self) -> str:
        """A few lines: the orbit, the cost, the optimiser's counts and every constraint's margins."""
        a = self.analysis
        lines = [
            f"step length {a.step_length:.4f} m, period {a.step_duration:.4f} s, speed {a.speed:.4f} m/s, "
            f"cost {self.cost:.6g} N^2 m^2 s/m",
            f"lambda {a.eigenvalue:.5f}, delta {a.delta:.5f}, Phi {a.Phi:.5f}, Psi {a.Psi:.5f}, "
            f"sdot- {a.sdot_before_impact:.5f} 1/s, sdot+ {a.sdot_after_impact:.5f} 1/s",
            f"ZMP {self.gait.zmp_start:+.4f} -> {self.gait.zmp_end:+.4f} m, impact energy loss "
            f"{100 * a.impact.energy_loss:.1f} %, max |tau| {a.max_torque:.1f} N m, basin margin "
            f"{self.basin_margin:.4f}",
            f"objective {self.settings.objective}: {self.objective_value:.6g}",
        ]
        if len(self.orbits) > 1:
            lines += [f"  orbit {o.name:<7s} ZMP {o.zmp_start:+.4f} -> {o.zmp_end:+.4f} m, speed {o.speed:.4f} m/s, "
                      f"period {o.period:.4f} s, lambda {o.eigenvalue:.4f}, cost {o.cost:.6g}, "
                      f"admissible {o.admissible}" for o in self.orbits]
        feasible = sum(s.feasible for s in self.starts)
        lines += [
            f"exists {a.exists}, unique {a.unique}, stable {a.stable}, admissible {a.admissible}; "
            f"optimiser: {self.message} ({self.iterations} iterations, {self.evaluations} evaluations, "
            f"{self.wall_time:.1f} s; seed {self.settings.seed}, {len(self.starts)} starts, {feasible} feasible, "
            f"best start {self.best_start})",
            "constraints (margin >= 0 feasible):",
        ]
        lines += ["  " + str(c) for c in self.constraints]
        return "\n".join(lines)

    def report(self) -> dict:
        """The design as plain JSON values (`zmp-design --json`): cost, feasibility, the optimiser's
        counts, seed and starts, the active constraints with their margins, the orbit and the request
        (a number that is not finite is null)."""
        return _json_safe(self._report())

    def _report(self) -> dict:
        a = self.analysis
        return {
            "cost": self.cost,
            "objective": self.settings.objective,
            "objective_value": self.objective_value,
            "feasible": self.feasible,
            "admissible": a.admissible,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "wall_time": self.wall_time,
            "seed": self.settings.seed,
            "starts": [{"index": s.index, "cost": s.cost, "feasible": s.feasible, "violation": s.violation,
                        "iterations": s.iterations, "wall_time": s.wall_time, "message": s.message}
                       for s in self.starts],
            "best_start": self.best_start,
            "optimizer_message": self.message,
            "active": [{"name": c.name, "unit": c.unit, "coarse_margin": c.coarse_margin,
                        "fine_margin": c.fine_margin} for c in self.constraints if c.active],
            "constraints": [{"name": c.name, "unit": c.unit, "equality": c.equality, "active": c.active,
                             "coarse_margin": c.coarse_margin, "fine_margin": c.fine_margin, "holds": c.holds}
                            for c in self.constraints],
            "orbit": {"step_length": a.step_length, "period": a.step_duration, "speed": a.speed,
                      "eigenvalue": a.eigenvalue, "delta": a.delta, "sdot_before_impact": a.sdot_before_impact,
                      "sdot_after_impact": a.sdot_after_impact, "basin_margin": self.basin_margin,
                      "zmp_start": self.gait.zmp_start, "zmp_end": self.gait.zmp_end,
                      "max_torque": a.max_torque, "min_normal_force": a.min_normal_force,
                      "max_friction_ratio": a.max_friction_ratio, "energy_loss": a.impact.energy_loss},
            "orbits": [asdict(o) for o in self.orbits],
            "foot_rotation": None if self.gait.foot_rotation is None else {
                **self.gait.foot_rotation.to_dict(), "end_pitch": float(self.gait.foot_rotation.pitch(1.0)[0][()])},
            "polish": None if self.polish is None else {
                "accepted": self.polish.accepted, "kkt_residual_before": self.polish.gradient_before,
                "kkt_residual_after": self.polish.gradient_after, "active": self.polish.active,
                "steps": self.polish.steps},
            "request": self.settings.request(),
        }


def _json_safe(value):
    """`value` with every float that is not finite replaced by None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- parametrisation -------------------------------------------------------------------------------
def interior_points(degree: int) -> np.ndarray:
    """The d - 3 interior points s_j = j / (d - 2), j = 1 .. d - 3, where q_d is a decision variable."""
    return np.arange(1, degree - 2) / (degree - 2)


#: The ZMP end points enter the decision vector in this unit [m], which puts them on the scale of
#: the joint angles [rad] for SLSQP's quasi-Newton steps.
ZMP_UNIT_M = 0.1


def _powers(degree: int, s: np.ndarray, order: int) -> np.ndarray:
    """Rows d^order/ds^order of (s^d, ..., s, 1) at each s (highest power first)."""
    pw = np.arange(degree, -1, -1, dtype=float)
    coef = np.ones_like(pw)
    p = pw.copy()
    for _ in range(order):
        coef = coef * p
        p = p - 1.0
    s = np.asarray(s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(p >= 0, coef * s[:, None] ** np.maximum(p, 0.0), 0.0)
    return out


@dataclass(frozen=True)
class PathValues:
    """The interpolation values of q_d for a decision vector, with their Jacobians: the rows
    swap(q₁), q_d'(0), q_d(s_j)..., q₁, q_d'(1) ((d+1) x 6), the posture q₁ and velocity q_d'(1) at
    s = 1, κ, the step length L, the impact map at q₁ and the landing posture's inverse kinematics."""

    values: Tangent
    q1: Tangent
    dq1: Tangent
    kappa: Tangent
    length: Tangent
    impact: ImpactTerms
    q1_jacobian: np.ndarray
    landing: "LandingPosture"


@dataclass(frozen=True)
class Parametrisation:
    """Decision vector x ↔ gait, for one degree, stance side and step length.

    x = [landing posture at s = 1 (stance knee, swing knee, torso pitch), q_d(s_j) at the d-3 interior
    s_j (6 each), q_d'(1) (6), κ, l_d(0)/ZMP_UNIT_M, l_d(1)/ZMP_UNIT_M] and, in speed mode
    (`step_length` None), the step length L [m].
    The posture at s = 1 follows from its landing posture by inverse kinematics (`landing_posture`):
    both soles flat on the ground, the swing sole at x = L, exactly. The 6 x (d+1) coefficients solve the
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
        ends = np.array([0.0, 1.0])
        val, der = _powers(degree, ends, 0), _powers(degree, ends, 1)
        rows = [val[0], der[0], *_powers(degree, interior_points(degree), 0), val[1], der[1]]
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

    @property
    def kappa_index(self) -> int:
        """Index of κ in x (the ZMP end points follow it)."""
        return 9 + 6 * self.n_interior

    def length(self, x: np.ndarray) -> float:
        """The step length L [m] of x (the fixed one, or entry `size - 1` in speed mode)."""
        return float(x[self.size - 1]) if self.free_length else float(self.step_length)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """x as (landing posture: stance knee, swing knee, torso pitch at s = 1, q_d(s_j) rows, q_d'(1),
        κ, l_d(0) [m], l_d(1) [m])."""
        k = self.n_interior
        landing = x[:3]
        qi = x[3:3 + 6 * k].reshape(k, 6)
        dq1 = x[3 + 6 * k:9 + 6 * k]
        kappa, z0, z1 = x[9 + 6 * k:12 + 6 * k]
        return landing, qi, dq1, float(kappa), float(z0) * ZMP_UNIT_M, float(z1) * ZMP_UNIT_M

    def coefficients(self, q1: np.ndarray, qi: np.ndarray, dq1: np.ndarray, dq0: np.ndarray) -> np.ndarray:
        """The 6 x (d+1) monomial coefficients (highest power first) with q_d(0) = swap(q1), q_d'(0) = dq0,
        q_d(s_j) = qi[j], q_d(1) = q1, q_d'(1) = dq1."""
        values = np.vstack([swap_roles(q1), dq0, *qi, q1, dq1])  # (d+1) x 6
        return (self.interp_inverse @ values).T

    def values(self, biped: Biped, chain: PlanarChain, x: np.ndarray, side: str, width: int | None = None,
               jacobian: bool = True) -> PathValues:
        """The interpolation values of x with their Jacobians in the first `width` (default len(x))
        decision variables (`PathValues`; none with `jacobian` False)."""
        width = len(x) if width is None else width
        landing, qi, dq1, kappa, _, _ = self.split(x)
        L = self.length(x)
        lp = landing_posture(chain, (landing[0], landing[1]), landing[2], L)
        q1 = lp.q
        kx = self.kappa_index
        if jacobian:
            E = np.eye(width)[:self.size]  # ∂x/∂x rows, padded to the optimiser's width
            Jq1 = lp.jacobian[:, :3] @ E[:3]
            if self.free_length:
                Jq1 = Jq1 + np.outer(lp.jacobian[:, 3], E[self.size - 1])
            J_dq1 = E[kx - 6:kx]
            J_kappa, J_qi = E[kx], E[3:kx - 6].reshape(self.n_interior, 6, width)
            J_L = E[self.size - 1] if self.free_length else np.zeros(width)
        else:
            Jq1 = J_dq1 = J_kappa = J_qi = J_L = None
        imp = impact_terms(biped, side, q1, chain)
        q1_t = Tangent(q1, Jq1)
        dq1_t = Tangent(dq1, J_dq1)
        kappa_t = Tangent(kappa, J_kappa)
        Delta = Tangent(imp.Delta, None if Jq1 is None else np.einsum("abk,kx->abx", imp.d_Delta, Jq1))
        dq0 = kappa_t * matvec(Delta, dq1_t)
        swapped = Tangent(SWAP @ q1, None if Jq1 is None else SWAP @ Jq1)
        rows = [swapped, dq0] + [Tangent(qi[j], None if J_qi is None else J_qi[j]) for j in range(self.n_interior)]
        rows += [q1_t, dq1_t]
        return PathValues(values=stack(rows), q1=q1_t, dq1=dq1_t, kappa=kappa_t,
                          length=Tangent(L, J_L), impact=imp, q1_jacobian=Jq1, landing=lp)

    def gait(self, biped: Biped, x: np.ndarray, side: str, description: str = "",
             chain: PlanarChain | None = None) -> tuple[Gait, float]:
        """The gait for x (and κ)."""
        chain = chain or PlanarChain.of(biped, side)
        pv = self.values(biped, chain, x, side, jacobian=False)
        _, _, _, kappa, l0, l1 = self.split(x)
        coefficients = (self.interp_inverse @ pv.values.value).T
        return Gait(coefficients=coefficients, zmp_start=l0, zmp_end=l1, description=description), kappa

    def from_gait(self, biped: Biped, gait: Gait, side: str) -> np.ndarray:
        """Decision vector of an existing gait (κ from the least-squares fit of q_d'(0); in speed
        mode L from its landing)."""
        q1, dq1, _ = gait.path(1.0)
        _, dq0, _ = gait.path(0.0)
        qi = [gait.path(s)[0] for s in interior_points(self.degree)]
        u = analysis.impact_map(biped, side, q1).Delta @ dq1
        kappa = _kappa_fit(dq0, u)
        x = np.concatenate([landing_variables(biped, side, q1), *qi, dq1,
                            [kappa, gait.zmp_start / ZMP_UNIT_M, gait.zmp_end / ZMP_UNIT_M]])
        if self.free_length:
            x = np.append(x, PlanarChain.of(biped, side).poses(q1).pose[0, 0])
        return x



def _kappa_fit(dq0: np.ndarray, u: np.ndarray) -> float:
    """κ of a gait's q_d'(0) ≈ κ u, u = Δ q_d'(1) the post-impact velocity per unit ṡ⁻ (least squares);
    NaN where u = 0 (a path at rest at s = 1), which `_design` refuses as a warm start."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(dq0 @ u / (u @ u))

# -- inverse kinematics on the URDF's chain ---------------------------------------------------------
def _angle(v: np.ndarray) -> float:
    """Direction of a planar vector in the chain's convention: R(θ) turns ang(v) into ang(v) - θ."""
    return math.atan2(v[1], v[0])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _rot(theta: float, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


def _knee_cosine(p_b: np.ndarray, p_c: np.ndarray, d: np.ndarray) -> float:
    """cos(u - ψ) of the two-link chain p_b + R(u) p_c reaching the vector d (law of cosines):
    (|d|² - |p_b|² - |p_c|²) / (2 |p_b| |p_c|)."""
    return float((d @ d - p_b @ p_b - p_c @ p_c) / (2.0 * np.linalg.norm(p_b) * np.linalg.norm(p_c)))


def two_link(base: float, p_b: np.ndarray, pitch_b: float, p_c: np.ndarray, d: np.ndarray,
             knee_sign: float) -> tuple[float, float]:
    """Joint angles (y_a, y_b) with R(base + y_a) [p_b + R(pitch_b + y_b) p_c] = d: a joint a at the
    origin carrying the link p_b to joint b, which carries p_c (placements of the URDF, `PlanarChain`).

    With u = pitch_b + y_b and ψ = atan2(p_b × p_c, p_b · p_c), |p_b + R(u) p_c| = |d| gives
    u = ψ ± acos(c), c = `_knee_cosine` (clipped to [-1, 1]: out of reach, the leg is straight);
    the branch whose y_b has the sign of `knee_sign` (the knee bending forward) is taken.
    """
    cross = p_b[0] * p_c[1] - p_b[1] * p_c[0]
    psi = math.atan2(cross, p_b @ p_c)
    bend = math.acos(min(1.0, max(-1.0, _knee_cosine(p_b, p_c, d))))
    candidates = [psi + bend, psi - bend]
    u = max(candidates, key=lambda c: knee_sign * _wrap(c - pitch_b))
    y_b = _wrap(u - pitch_b)
    v = p_b + _rot(u, p_c)
    y_a = _wrap(_angle(v) - _angle(d) - base)
    return y_a, y_b


@dataclass(frozen=True)
class LegTargets:
    """Where the inverse kinematics puts a leg: the swing sole's pose (x, z, pitch) [m, rad]."""

    x: float
    z: float
    pitch: float = 0.0


def _swing_leg(chain: PlanarChain, stance: np.ndarray, target: LegTargets) -> np.ndarray:
    """Swing hip, knee, ankle (role order) for the stance leg `stance` putting the swing sole at
    `target`, knee bent forward, in closed form on the chain (`two_link`)."""
    q = np.concatenate([stance, np.zeros(3)])
    c = chain.poses(q)
    hip = c.origins[0, 3]
    base = float(c.torso_pitch[0]) + chain.pitch(3)
    # the ankle sits where the sole's placement puts it, the foot at the target pitch
    ankle_pitch = target.pitch - chain.pitch(6)
    ankle = np.array([target.x, target.z]) - _rot(ankle_pitch, chain.vector(6))
    y_h, y_k = two_link(base, chain.vector(4), chain.pitch(4), chain.vector(5), ankle - hip, knee_sign=1.0)
    y_a = ankle_pitch - (base + y_h + chain.pitch(4) + y_k + chain.pitch(5))
    return np.array([y_h, y_k, _wrap(y_a)])  # the swing leg's native coordinates are its role angles


@dataclass(frozen=True)
class LandingPosture:
    """The posture q₁ at s = 1 of a landing posture (stance knee, swing knee, torso pitch) and step
    length L (`landing_posture`), its Jacobian in (stance knee, swing knee, torso pitch, L) (6 x 4),
    and the landing triangle's height h² [m²] with its gradient (4): the distance of the stance hip
    from the line joining the swing hip's offset point to the landing ankle, squared (0 when the legs
    cannot reach)."""

    q: np.ndarray
    jacobian: np.ndarray
    height2: float
    height2_gradient: np.ndarray


def _virtual_link(p_b: np.ndarray, pitch_b: float, p_c: np.ndarray, y_b: float) -> tuple[np.ndarray, np.ndarray]:
    """p_b + R(pitch_b + y_b) p_c (a leg's two links at the knee angle y_b) and its derivative in y_b."""
    u = pitch_b + y_b
    v = p_b + _rot(u, p_c)
    r = _rot(u, p_c)
    return v, np.array([r[1], -r[0]])


def landing_posture(chain: PlanarChain, knees: tuple[float, float], torso: float, step_length: float,
                    tol: float = 1e-13, max_newton: int = 6) -> LandingPosture:
    """q₁ with the stance sole flat at the origin, the swing sole flat at (L, 0), the knees at `knees`
    (stance, swing, role angles) and the torso at pitch `torso` [rad], on the URDF's chain.

    With the knees given, each leg is a rigid link from ankle to hip, v₁ (stance, up the reversed chain)
    and v₂ (swing); the stance hip lies on the circle of radius |v₁| about the stance ankle, shifted by
    the hip-to-hip offset R(θ) p₃, and on the circle of radius |v₂| about the landing ankle: the upper
    intersection (height h above the line between the centres) fixes the stance ankle angle, then the
    swing hip and ankle angles follow; Newton steps on the chain polish it to round-off. The Jacobian
    is the implicit function theorem's on F(q) = (pose(q) - (L, 0, 0), torso(q) - θ) = 0 in the four
    unknown angles: `landing_posture_at` with the target (L, 0, 0), its derivatives in x as those in L.
    """
    at = landing_posture_at(chain, knees, torso, (step_length, 0.0, 0.0), tol, max_newton)
    return LandingPosture(q=at.q, jacobian=at.jacobian[:, :4], height2=at.height2,
                          height2_gradient=at.height2_gradient[:4])


#: The joints the landing posture solves for (stance ankle and hip, swing hip and ankle) and those it
#: is given (the knees), in role order.
_POSTURE_UNKNOWN, _POSTURE_KNOWN = (0, 2, 3, 5), (1, 4)


def _polish_posture(ch: PlanarChain, q: np.ndarray, goal: np.ndarray, tol: float, max_newton: int) -> np.ndarray:
    """Newton on the unknown joints of q (in place) until the swing sole's pose and the torso's pitch
    reach `goal` = (x, z, pitch, torso) to `tol`; the Jacobian G of those four at the result (4 x 6)."""
    unknown = list(_POSTURE_UNKNOWN)
    t_row = ch.torso_row()
    for _ in range(max_newton):
        cp = ch.poses(q)
        r = np.append(cp.pose[0], t_row @ q + ch.torso_offset) - goal
        if np.max(np.abs(r)) < tol:
            break
        G = np.vstack([cp.jacobian[0], t_row])
        q[unknown] -= np.linalg.solve(G[:, unknown], r)
    return np.vstack([ch.poses(q).jacobian[0], t_row])


def landing_posture_at(chain: PlanarChain, knees: tuple[float, float], torso: float,
                       target: tuple[float, float, float], tol: float = 1e-13, max_newton: int = 6) -> LandingPosture:
    """`landing_posture` for a swing sole at any pose `target` = (x, z, pitch) relative to the stance
    sole [m, m, rad] (the stance foot on its toe sees the ground tilted): the same triangle, with the
    landing ankle at (x, z) - R(pitch - p₆) p₆ and the swing ankle angle closing the pitch. `jacobian`
    (6 x 6) and `height2_gradient` (6) are in (stance knee, swing knee, torso pitch relative to the
    stance sole, x, z, pitch)."""
    ch = chain
    tx, tz, tp = (float(v) for v in target)
    y1, y4 = -knees[0], knees[1]
    base0 = ch.pitch(0)
    o0 = ch.vector(0)
    v1, dv1 = _virtual_link(ch.vector(1), ch.pitch(1), ch.vector(2), y1)
    v2, dv2 = _virtual_link(ch.vector(4), ch.pitch(4), ch.vector(5), y4)
    sole = _rot(tp - ch.pitch(6), ch.vector(6))
    ankle = np.array([tx, tz]) - sole
    c = o0 + _rot(torso, ch.vector(3))
    e = ankle - c
    D2 = float(e @ e)
    D = math.sqrt(D2)
    r1s, r2s = float(v1 @ v1), float(v2 @ v2)
    a = (r1s - r2s + D2) / (2.0 * D)
    h2 = r1s - a * a
    h = math.sqrt(max(h2, 0.0))
    eh = e / D
    u = a * eh + h * np.array([-eh[1], eh[0]])
    y0 = _wrap(_angle(v1) - _angle(u) - base0)
    y2 = _wrap(torso - (base0 + y0 + ch.pitch(1) + y1 + ch.pitch(2)))
    y3 = _wrap(_angle(v2) - _angle(e - u) - torso - ch.pitch(3))
    y5 = _wrap(tp - (torso + ch.pitch(3) + y3 + ch.pitch(4) + y4 + ch.pitch(5) + ch.pitch(6)))
    q = np.array([-y2, knees[0], -y0, y3, knees[1], y5])
    unknown, known = list(_POSTURE_UNKNOWN), list(_POSTURE_KNOWN)
    G = _polish_posture(ch, q, np.array([tx, tz, tp, torso]), tol, max_newton)
    rhs = np.zeros((4, 6))
    rhs[:, :2] = -G[:, known]
    rhs[3, 2] = 1.0  # ∂torso
    rhs[0, 3] = rhs[1, 4] = rhs[2, 5] = 1.0  # ∂x, ∂z, ∂pitch
    J = np.zeros((6, 6))
    J[unknown] = np.linalg.solve(G[:, unknown], rhs)
    J[1, 0] = J[4, 1] = 1.0
    rot3 = _rot(torso, ch.vector(3))
    dD2 = np.zeros(6)
    dD2[2] = -2.0 * float(e @ np.array([rot3[1], -rot3[0]]))
    dD2[3], dD2[4] = 2.0 * e[0], 2.0 * e[1]
    dD2[5] = -2.0 * float(e @ np.array([sole[1], -sole[0]]))
    dr1s = np.zeros(6)
    dr1s[0] = -2.0 * float(v1 @ dv1)  # y1 = -knee_st
    dr2s = np.zeros(6)
    dr2s[1] = 2.0 * float(v2 @ dv2)
    da = (dr1s - dr2s + dD2) / (2.0 * D) - a * dD2 / (2.0 * D2)
    return LandingPosture(q=q, jacobian=J, height2=h2, height2_gradient=dr1s - 2.0 * a * da)


def toe_landing_target(theta: float, step_length: float, toe_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the swing sole must be, relative to the stance sole, to land flat at (L, 0) while the
    stance foot stands on its toe edge (x = toe_x of its sole) pitched θ: (x, z, pitch) =
    (t + cos θ (L - t), sin θ (L - t), -θ) (world from sole: p ↦ t + R(θ)(p - t)), and its derivative
    in (L, θ) (3 x 2)."""
    c, s = math.cos(theta), math.sin(theta)
    d = step_length - toe_x
    target = np.array([toe_x + c * d, s * d, -theta])
    return target, np.array([[c, -s * d], [s, c * d], [0.0, -1.0]])


def toe_landing_posture(chain: PlanarChain, knees: tuple[float, float], torso: float, theta: float,
                        step_length: float, toe_x: float) -> LandingPosture:
    """q₁ of a rotation gait: the stance foot on its toe edge pitched θ [rad], the swing sole flat on
    the ground at x = L [m] in the world, the knees at `knees` and the torso at world pitch `torso`
    [rad] (relative to the stance sole: torso - θ) (`landing_posture_at`, `toe_landing_target`).
    `jacobian` (6 x 5) and `height2_gradient` (5) are in (stance knee, swing knee, torso, L, θ)."""
    target, dt = toe_landing_target(theta, step_length, toe_x)
    lp = landing_posture_at(chain, knees, torso - theta, target)
    chain_rule = np.zeros((6, 5))  # (knee_st, knee_sw, torso_rel, x, z, pitch) per (knee_st, knee_sw, torso, L, θ)
    chain_rule[0, 0] = chain_rule[1, 1] = chain_rule[2, 2] = 1.0
    chain_rule[2, 4] = -1.0
    chain_rule[3:, 3:] = dt
    return LandingPosture(q=lp.q, jacobian=lp.jacobian @ chain_rule, height2=lp.height2,
                          height2_gradient=lp.height2_gradient @ chain_rule)


def landing_variables(biped: Biped, side: str, q1: np.ndarray) -> np.ndarray:
    """The landing posture's variables of a posture q₁: stance knee, swing knee, torso pitch [rad]."""
    chain = PlanarChain.of(biped, side)
    return np.array([q1[1], q1[4], chain.torso_row() @ q1 + chain.torso_offset])


# -- initial guess and the starts ------------------------------------------------------------------
@dataclass(frozen=True)
class GuessShape:
    """A Cartesian gait (`cartesian_posture`): hip height as a fraction of the reach over half a step
    [-], the swing ankle's rise at mid-step [m], the torso lean [rad] and a forward shift of the hip
    over the stance foot [m]."""

    hip_height: float = GUESS_HIP_HEIGHT
    lift: float = GUESS_LIFT_M
    lean: float = 0.0
    hip_shift: float = 0.0


def _stance_leg(chain: PlanarChain, hip: np.ndarray, lean: float) -> np.ndarray:
    """Stance hip, knee, ankle (role order) putting the stance hip at `hip` (x, z from the stance sole)
    with the torso at pitch `lean`, the foot flat (`two_link` up the reversed chain)."""
    ankle = chain.vector(0)
    base = chain.pitch(0)
    y_a, y_k = two_link(base, chain.vector(1), chain.pitch(1), chain.vector(2), hip - ankle, knee_sign=-1.0)
    y_h = lean - (base + y_a + chain.pitch(1) + y_k + chain.pitch(2))
    return chain.from_native_stance(np.array([y_a, y_k, _wrap(y_h)]))


def cartesian_posture(chain: PlanarChain, s: float, L: float, shape: GuessShape = GuessShape()) -> np.ndarray:
    """Role-ordered posture of a simple Cartesian gait at s: the stance hip moves from -L/2 to L/2 (plus
    the shift) over the stance ankle at constant height, torso at the lean, the swing sole from -L to
    L along x = -L + 2L (3s² - 2s³), z = 4 lift s (1 - s), both feet flat.

    Args:
        chain: the robot's planar chain.
        s: path parameter in [0, 1].
        L: step length [m].
        shape: hip height, lift, lean and hip shift of the gait.
    """
    ankle = chain.vector(0)
    reach = np.linalg.norm(chain.vector(1)) + np.linalg.norm(chain.vector(2))
    hip_z = ankle[1] + shape.hip_height * math.sqrt(max(reach ** 2 - (0.5 * L) ** 2, 0.25 * reach ** 2))
    hip = np.array([ankle[0] + L * (s - 0.5) + shape.hip_shift, hip_z])
    stance = _stance_leg(chain, hip, shape.lean)
    swing_x = -L + 2 * L * (3 * s ** 2 - 2 * s ** 3)
    return np.concatenate([stance, _swing_leg(chain, stance, LegTargets(swing_x, 4 * shape.lift * s * (1 - s)))])


def initial_guess(biped: Biped, step_length: float, degree: int, zmp: tuple[float, float],
                  side: str = "left", shape: GuessShape = GuessShape()) -> np.ndarray:
    """Decision vector of a simple Cartesian gait (`cartesian_posture`): its postures at s = 1 and the
    interior points, its derivative at s = 1, and κ from the least-squares fit of its derivative at
    s = 0 to the impact map's image of the one at s = 1.

    Args:
        biped: the robot.
        step_length: step length of the Cartesian gait [m].
        degree: polynomial degree of q_d.
        zmp: l_d(0), l_d(1) [m].
        side: stance side.
        shape: the Cartesian gait's hip height, lift, lean and hip shift.
    """
    chain = PlanarChain.of(biped, side)
    L = step_length

    def posture(s: float) -> np.ndarray:
        return cartesian_posture(chain, s, L, shape)

    h = 1e-6
    q1 = posture(1.0)
    qi = [posture(s) for s in interior_points(degree)]
    dq1 = (posture(1.0) - posture(1.0 - h)) / h
    dq0 = (posture(h) - posture(0.0)) / h
    u = analysis.impact_map(biped, side, q1).Delta @ dq1
    kappa = float(np.clip(np.linalg.norm(dq0) / np.linalg.norm(u), *KAPPA_BOUNDS))
    return np.concatenate([landing_variables(biped, side, q1), *qi, dq1,
                           [kappa, zmp[0] / ZMP_UNIT_M, zmp[1] / ZMP_UNIT_M]])


def start_points(biped: Biped, param: Parametrisation, settings: DesignSettings, count: int | None = None,
                 seed: int | None = None) -> list[np.ndarray]:
    """The multi-start search's starts: `count` (default `settings.starts`) inverse-kinematics gaits
    (`initial_guess`) of shapes drawn uniformly from the START_* ranges, their interior postures and
    end velocities perturbed by Gaussian noise, ZMP end points drawn on the sole (which `run_start`
    replaces by the screened ones of `_start_zmp`), each clipped to the bounds. Start k draws from
    the generator seeded with (seed, k) alone, so a start does not depend on how many others there
    are, nor on where it runs.

    In speed mode the step of each start lasts GUESS_DURATION_S at the requested speed, its length
    clipped to GUESS_LENGTH_M [m].
    """
    st = settings
    count = st.starts if count is None else count
    seed = st.seed if seed is None else seed
    L0 = st.step_length if st.step_length is not None else float(np.clip(st.speed * GUESS_DURATION_S,
                                                                        *GUESS_LENGTH_M))
    lo, hi = _zmp_range(biped, st)
    bounds = np.array(_bounds(biped, param, st))
    out = []
    for k in range(count):
        rng = np.random.default_rng([seed, k])
        shape = GuessShape(hip_height=rng.uniform(*START_HIP_HEIGHT), lift=rng.uniform(*START_LIFT_M),
                           lean=rng.uniform(*START_LEAN_RAD), hip_shift=rng.uniform(*START_HIP_SHIFT_M))
        travel = st.zmp_travel_min + rng.uniform(*START_ZMP_EXTRA_TRAVEL_M)
        z0 = st.zmp_start if st.zmp_start is not None else rng.uniform(lo, min(START_ZMP_START_MAX_M, hi - travel))
        z1 = st.zmp_end if st.zmp_end is not None else min(hi, z0 + travel)
        x = initial_guess(biped, L0, st.degree, (z0, z1), st.side, shape)
        k_qi = slice(3, 3 + 6 * param.n_interior)
        x[k_qi] += rng.normal(0.0, START_POSTURE_NOISE_RAD, 6 * param.n_interior)
        kx = param.kappa_index
        x[kx - 6:kx] += rng.normal(0.0, START_VELOCITY_NOISE, 6)
        if param.free_length:
            x = np.append(x, L0)
        out.append(np.clip(x, bounds[:, 0], bounds[:, 1]))
    return out


# -- evaluation: cost and constraints with their exact gradients -----------------------------------
@dataclass(frozen=True)
class _Family:
    name: str
    unit: str
    scale: float
    equality: bool = False


_FAMILIES = {
    "landing_pose": _Family("landing_pose", "m, rad", 0.1, equality=True),
    "speed": _Family("speed", "m", 0.1, equality=True),
    "landing_reach": _Family("landing_reach", "m^2", 0.01),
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
    "torque_budget": _Family("torque_budget", "N^2 m^2 s/m", 1e3),
    "impact_factor": _Family("impact_factor", "-", 1.0),
    "end_velocity": _Family("end_velocity", "rad", 1.0),
    "basin_bound": _Family("basin_bound", "1/s^2", 1.0),
    "heel_rise": _Family("heel_rise", "rad", 0.1),
}
#: Families held by construction (the inverse kinematics lands the sole exactly): reported, not
#: handed to the optimiser, whose gradient of them vanishes.
_BY_CONSTRUCTION = ("landing_pose",)
#: Families that are bounds of the decision vector: reported (an active bound shapes the optimum), held
#: by SLSQP as bounds.
_AS_BOUNDS = ("impact_factor", "end_velocity")
#: Internal families of an objective's epigraph form (not reported).
_INTERNAL = ("basin_bound",)
#: The speed-range objective's scale [m/s]: its scaled objective is of order 1.
SPEED_SCALE_MPS = 1.0
#: Floors that keep a trial point without a fixed point finite: 1 - λ [-] and w [1/s²].
_ONE_MINUS_LAMBDA_FLOOR = 1e-3
_W_FLOOR = 1e-6


@dataclass(frozen=True)
class OrbitData:
    """What the orbit constraints read from one orbit, as `Tangent`s (with or without Jacobians): w(s),
    the ZMP denominator, τ (N x 6) and the ground reaction at the grid's s; w*, λ, the step's duration
    and cost; the impulse, old stance rate and landing rate per unit ṡ⁻ (3 each); the landing pose;
    the ZMP end points and the step length; `extra`: more margins per family (`_minima_margins`)."""

    w: Tangent
    den: Tangent
    tau: Tangent
    R_x: Tangent
    R_z: Tangent
    w_star: Tangent
    eigenvalue: Tangent
    duration: Tangent
    cost: Tangent
    impulse: Tangent
    old_rate: Tangent
    land_rate: Tangent
    land_pose: Tangent
    zmp_start: Tangent
    zmp_end: Tangent
    length: Tangent
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PathData:
    """What the kinematic constraints read from the joint path: the swing sole's pose (M x 3) at M
    samples s; every joint angle and the torso pitch at their extrema over [0, 1] (`path_extrema`,
    7 x (d+1)); the landing pose, the landing triangle's height² (`LandingPosture`) and the step length;
    the swing sole's pose where the heel's and the toe's clearance are least (`clearance_minima`: s, pose),
    when the optimiser looks between its samples."""

    s: np.ndarray
    pose: Tangent
    extrema: Tangent
    land_pose: Tangent
    landing_height2: Tangent
    length: Tangent
    kappa: Tangent = field(default_factory=lambda: Tangent(1.0))
    end_velocity: Tangent = field(default_factory=lambda: Tangent(np.zeros(6)))
    minima_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    minima_pose: Tangent | None = None


def _zmp_range(biped: Biped, st: DesignSettings) -> tuple[float, float]:
    """The ZMP's range on the sole [m]: heel and toe with the margin."""
    d = biped.description
    return d.heel_x + st.zmp_margin, d.toe_x - st.zmp_margin


def _design_limits(biped: Biped, st: DesignSettings) -> tuple[np.ndarray, np.ndarray]:
    """Joint range of the design in role order: the URDF's limits cut to `st.joint_range`."""
    lo, hi, _ = analysis.joint_limits(biped, st.side)
    rng = np.array(st.joint_range * 2)
    return np.maximum(lo, rng[:, 0]), np.minimum(hi, rng[:, 1])


def path_extrema(coefficients: Tangent, torso_row: np.ndarray) -> Tangent:
    """Every joint angle and the torso pitch (Σ torso_row q, linear in q) at the d + 1 points of [0, 1]
    where each can be extreme: s = 0, s = 1 and the real roots of its derivative inside (0, 1), the
    missing roots filled with s = 0. `coefficients` are q_d's ((d+1) x 6, highest power first).

    A bound checked there holds on all of [0, 1], not only on samples. Where a root is a critical
    point, ∂p(s*)/∂x = ∂p/∂x at s*: its gradient is that of the polynomial at a fixed s (the
    envelope theorem), so the points enter as constants.
    """
    C = coefficients
    combos = np.column_stack([np.eye(6), torso_row])
    P = Tangent(C.value @ combos, None if C.jac is None else np.einsum("ijx,jk->ikx", C.jac, combos))
    d = C.shape[0] - 1
    rows = []
    for k in range(combos.shape[1]):
        c = P.value[:, k]
        roots = np.roots(_poly_derivative_row(c)) if np.any(c[:-1]) else np.array([])
        inside = [float(r.real) for r in np.atleast_1d(roots)
                  if abs(r.imag) <= 1e-12 * max(1.0, abs(r)) and 0.0 < r.real < 1.0]
        s = np.array(([0.0, 1.0] + sorted(inside) + [0.0] * d)[:d + 1])
        rows.append(_powers(d, s, 0))
    V = np.stack(rows)  # (7, d+1 points, d+1 powers)
    value = np.einsum("kpi,ik->kp", V, P.value)
    jac = None if P.jac is None else np.einsum("kpi,ikx->kpx", V, P.jac)
    return Tangent(value, jac)


def _poly_derivative_row(c: np.ndarray) -> np.ndarray:
    """Coefficients (highest power first) of the derivative of the polynomial c."""
    d = len(c) - 1
    return c[:-1] * np.arange(d, 0, -1)


def _clearances(biped: Biped, st: DesignSettings, s: np.ndarray, pose: Tangent) -> tuple[Tangent, Tangent]:
    """Swing heel and toe heights above their required clearance at s inside (0, 1) [m]: a sole point
    at x = d of a sole at height z and pitch θ is at z - sin θ d."""
    # (4 s (1 - s))² peaks at mid-step and is flat at both ends, where the foot leaves and meets the
    # ground: a linear start would demand a lift-off speed the impact cannot give.
    shape = st.clearance * (4 * s * (1 - s)) ** 2
    d = biped.description
    z, sin = pose[:, 1], pose[:, 2].sin()
    return z - sin * d.heel_x - shape, z - sin * d.toe_x - shape


def _parabola_vertex(s: np.ndarray, g: np.ndarray) -> float:
    """The vertex of the parabola through three points (s, g), clipped to their span."""
    (a, b, c), (fa, fb, fc) = s, g
    num = (b - a) ** 2 * (fb - fc) - (b - c) ** 2 * (fb - fa)
    den = (b - a) * (fb - fc) - (b - c) * (fb - fa)
    v = b - 0.5 * num / den if den != 0.0 else b
    return float(min(max(v, min(s)), max(s)))


def clearance_minima(biped: Biped, st: DesignSettings, chain: PlanarChain, coefficients: np.ndarray,
                     s: np.ndarray, steps: int = 8) -> np.ndarray:
    """Where the swing heel's and the toe's clearance margins g(s) (`_clearances`) are least (2 points):
    near the least of the samples s, located by the parabola through its neighbours, then by Newton's
    steps on g'(s) = 0 with g', g'' from the chain's
    Jacobian and its derivative (pose' = J q', pose'' = q'ᵀ ∂J q' + J q''), to round-off. A bound
    checked there as well as on the samples holds between them; at an exact minimum the margin's
    gradient in x is the one at a fixed s (the envelope theorem), so the points enter as constants.
    """
    order = np.argsort(s)
    s = s[order]
    inner = s[(s > 1e-9) & (s < 1 - 1e-9)]
    degree = coefficients.shape[0] - 1
    d = biped.description
    offsets = np.array([d.heel_x, d.toe_x])
    c = st.clearance

    def margins(points: np.ndarray) -> np.ndarray:
        q = _powers(degree, points, 0) @ coefficients
        heel, toe = _clearances(biped, st, points, Tangent(chain.poses(q).pose))
        return np.stack([heel.value, toe.value])

    g = margins(inner)
    rows, points, lo, hi = [], [], [], []
    for row in range(2):
        # the least sample: the global minimum's row is continuous in x (a min of continuous
        # functions), where a list of local minima would reorder
        i = int(np.clip(np.argmin(g[row]), 1, len(inner) - 2))
        rows.append(row)
        points.append(_parabola_vertex(inner[i - 1:i + 2], g[row, i - 1:i + 2]))
        lo.append(inner[i - 1])
        hi.append(inner[i + 1])
    sp, rows, lo, hi = np.array(points), np.array(rows, dtype=int), np.array(lo), np.array(hi)
    for _ in range(steps if len(sp) else 0):
        q, dq, ddq = (_powers(degree, sp, k) @ coefficients for k in range(3))
        cp = chain.poses(q, hessian=True)
        rate = np.einsum("nrk,nk->nr", cp.jacobian, dq)
        acc = np.einsum("nrab,na,nb->nr", cp.hessian, dq, dq) + np.einsum("nrk,nk->nr", cp.jacobian, ddq)
        th, dx = cp.pose[:, 2], offsets[rows]
        u = 4.0 * sp * (1.0 - sp)
        du, ddu = 4.0 - 8.0 * sp, -8.0
        g1 = rate[:, 1] - np.cos(th) * rate[:, 2] * dx - c * 2.0 * u * du
        g2 = (acc[:, 1] - np.cos(th) * acc[:, 2] * dx + np.sin(th) * rate[:, 2] ** 2 * dx
              - c * 2.0 * (du * du + u * ddu))
        step = np.where(g2 > 0.0, g1 / np.where(g2 > 0.0, g2, 1.0), 0.0)
        sp = np.clip(sp - step, lo, hi)
        if np.max(np.abs(step)) < 1e-14:
            break
    return sp


def _path_margins(biped: Biped, st: DesignSettings, p: PathData) -> dict[str, Tangent]:
    """The kinematic constraints as margins (>= 0 feasible; equalities: residuals), physical units."""
    s = p.s
    inner = np.flatnonzero((s > 1e-9) & (s < 1 - 1e-9))
    heel, toe = _clearances(biped, st, s[inner], p.pose[inner])
    if p.minima_s.size:
        # the heel's least point bounds the heel, the toe's the toe (`clearance_minima`)
        heel_m, _ = _clearances(biped, st, p.minima_s[:1], p.minima_pose[:1])
        _, toe_m = _clearances(biped, st, p.minima_s[1:], p.minima_pose[1:])
        heel, toe = concatenate([heel, heel_m]), concatenate([toe, toe_m])
    lo, hi = _design_limits(biped, st)
    kappa_lo, kappa_hi = st.kappa_bounds
    q, torso = p.extrema[:6], p.extrema[6]
    knees = concatenate([q[1], q[4]])
    n = q.shape[1]
    lo_f, hi_f = np.repeat(lo, n), np.repeat(hi, n)
    q = q.ravel()
    return {
        "landing_pose": concatenate([p.land_pose[0] - p.length, p.land_pose[1], p.land_pose[2]]),
        "landing_reach": concatenate([p.landing_height2 - LANDING_HEIGHT_MIN_M ** 2]),
        # κ = 1/δ and q_d'(1) within their bounds (`DesignSettings.kappa_bounds`, VELOCITY_BOUND)
        "impact_factor": concatenate([p.kappa - kappa_lo, kappa_hi - p.kappa]),
        "end_velocity": concatenate([VELOCITY_BOUND - p.end_velocity, VELOCITY_BOUND + p.end_velocity]),
        "heel_clearance": heel,
        "toe_clearance": toe,
        "knee_bending": knees - st.knee_min,
        "torso_upright": concatenate([st.torso_pitch_max - torso, st.torso_pitch_max + torso]),
        "joint_limits": concatenate([q - lo_f, hi_f - q]),
    }


def _orbit_margins(biped: Biped, st: DesignSettings, o: OrbitData, den_sign: float,
                   nominal: bool = True) -> dict[str, Tangent]:
    """The orbit's constraints as margins (>= 0 feasible; equalities: residuals), physical units. The
    gentle landing (speed and descent of the landing sole), the speed equality and the torque budget
    bind the `nominal` orbit only: the slow and fast orbits of speed-range meet every condition of
    `analysis.analyse` with the design's margins."""
    sdm = o.w_star.maximum(st.w_min).sqrt()
    d = biped.description
    heel_x, toe_x = d.heel_x, d.toe_x
    cop_lo, cop_hi = _zmp_range(biped, st)
    # old stance sole flat at the origin: heel and toe rise at ż - ω x
    lift = o.old_rate * sdm
    lift_z = concatenate([lift[1] - lift[2] * heel_x, lift[1] - lift[2] * toe_x])
    # landing sole at pitch θ: a sole point at x = d moves at (ẋ - ω sin θ d, ż - ω cos θ d)
    land = o.land_rate * sdm
    th = o.land_pose[2]
    s_th, c_th = th.sin(), th.cos()
    heel_v = (land[0] - land[2] * s_th * heel_x, land[1] - land[2] * c_th * heel_x)
    toe_v = (land[0] - land[2] * s_th * toe_x, land[1] - land[2] * c_th * toe_x)
    zmp_on_sole = concatenate([o.zmp_start - cop_lo, cop_hi - o.zmp_start, o.zmp_end - cop_lo, cop_hi - o.zmp_end])
    return _orbit_families(st, o, den_sign, zmp_on_sole, cop_lo, cop_hi, lift_z, heel_v, toe_v, nominal)


def _orbit_families(st: DesignSettings, o: OrbitData, den_sign: float, zmp_on_sole: Tangent, cop_lo: float,
                    cop_hi: float, lift_z: Tangent, heel_v: tuple[Tangent, Tangent], toe_v: tuple[Tangent, Tangent],
                    nominal: bool) -> dict[str, Tangent]:
    """The margin families of an orbit, flat or rotation gait alike, from its kind's ZMP range on the
    sole, its old stance foot's rising speeds and its landing sole's heel and toe velocities: w, λ,
    eq. 28's denominator, the ground reaction and torques, the ZMP, the impact impulse, the lift-off,
    and on the `nominal` orbit the gentle landing, the speed and the torque budget."""
    muz = st.mu * st.friction_use * o.R_z
    lam = o.impulse  # per unit ṡ⁻ (> 0): signs and ratios as on the orbit
    amax = int(np.argmax(np.abs(o.den.value)))
    den_scale = o.den[amax] * float(np.sign(o.den.value[amax]))
    m = {
        "w_min": o.w - st.w_min,
        "eigenvalue": concatenate([st.eigenvalue_max - o.eigenvalue]),
        "zmp_denominator": den_sign * o.den / den_scale - 0.05,
        "normal_force": o.R_z - st.normal_force_min,
        "friction": concatenate([muz - o.R_x, muz + o.R_x]),
        "torque_limits": concatenate([(st.torque_limit - o.tau).ravel(), (st.torque_limit + o.tau).ravel()]),
        "zmp_on_sole": zmp_on_sole,
        "zmp_travel": concatenate([o.zmp_end - o.zmp_start - st.zmp_travel_min]),
        "impact_normal": concatenate([lam[1]]),
        "impact_friction": concatenate([st.mu * st.friction_use * lam[1] - lam[0],
                                        st.mu * st.friction_use * lam[1] + lam[0]]),
        "impact_cop": concatenate([-lam[2] - cop_lo * lam[1], cop_hi * lam[1] + lam[2]]),
        "liftoff": lift_z - st.liftoff_speed_min,
    }
    for name, more in o.extra.items():
        m[name] = concatenate([m[name], more])
    if nominal:
        m["landing_descent"] = concatenate([-heel_v[1], -toe_v[1]]) - st.landing_descent_min
        m["landing_speed"] = concatenate([
            st.landing_speed_max ** 2 - (heel_v[0] * heel_v[0] + heel_v[1] * heel_v[1]),
            st.landing_speed_max ** 2 - (toe_v[0] * toe_v[0] + toe_v[1] * toe_v[1])])
    if nominal and st.speed is not None:
        m["speed"] = concatenate([o.length - st.speed * o.duration])
    if nominal and st.torque_budget is not None:
        m["torque_budget"] = concatenate([st.torque_budget - o.cost])
    return m


def _chain_rule(terms, name: str, q: Tangent, dq: Tangent, ddq: Tangent, l: Tangent) -> Tangent:
    """A path term (`derivatives.PathTerms`) as a Tangent in x: ∂V/∂q q_x + ∂V/∂q' q'_x + ∂V/∂q'' q''_x + ∂V/∂l l_x."""
    value = getattr(terms, name)
    if q.jac is None:
        return Tangent(value)
    jac = (np.einsum("n...k,nkx->n...x", terms.d_q[name], q.jac)
           + np.einsum("n...k,nkx->n...x", terms.d_dq[name], dq.jac)
           + np.einsum("n...k,nkx->n...x", terms.d_ddq[name], ddq.jac))
    dl = terms.d_l[name]
    if l.jac is not None:
        jac = jac + dl[..., None] * l.jac.reshape((len(value),) + (1,) * (dl.ndim - 1) + (-1,))
    return Tangent(value, jac)


def effort(grid: analysis.SpectralGrid, w: Tangent, tau: Tangent, L: Tangent) -> Tangent:
    """(1/L) ∫₀¹ τᵀτ / √w ds by the grid's Clenshaw-Curtis rule (w floored at 1e-6 1/s²)."""
    integrand = (tau * tau).sum(-1) / w.maximum(_W_FLOOR).sqrt()
    return integrand.left(grid.weights[None, :])[0] / L


def effort_per_metre(rmap: analysis.ReturnMap, step_length: float) -> float:
    """The design's cost J = (1/L) ∫ τᵀτ dt = (1/L) ∫₀¹ τᵀτ / √w ds [N²·m²·s/m] on the periodic orbit
    of `rmap`, by its nodes' Clenshaw-Curtis rule (`DesignResult.cost` on the fine orbit's map)."""
    w_star = rmap.Psi / max(1.0 - rmap.eigenvalue, _ONE_MINUS_LAMBDA_FLOOR)
    w = Tangent(rmap.w_from(rmap.delta ** 2 * w_star))
    return float(effort(rmap.grid, w, Tangent(rmap.dynamics.torques(w.value)), Tangent(step_length)).value)


@dataclass(frozen=True)
class _Grids:
    """The optimiser's grids for one degree: the spectral nodes with the maps from the interpolation
    values of q_d to q, q', q'' there, the kinematic samples (nodes and uniform) with theirs, and the
    interpolation of node values to the basin's uniform samples."""

    spectral: analysis.SpectralGrid
    node_maps: tuple[np.ndarray, np.ndarray, np.ndarray]
    kinematic_s: np.ndarray
    kinematic_map: np.ndarray
    basin_map: np.ndarray
    sample_map: np.ndarray | None

    @classmethod
    def create(cls, param: Parametrisation, nodes: int, kinematic_samples: int, samples: bool) -> "_Grids":
        grid = analysis.spectral_grid(nodes)
        maps = tuple(_powers(param.degree, grid.s, k) @ param.interp_inverse for k in range(3))
        ks = np.concatenate([grid.s, np.linspace(0.0, 1.0, kinematic_samples)[1:-1]])
        def interpolation(u: np.ndarray) -> np.ndarray:
            return cheb.chebvander(2.0 * u - 1.0, nodes - 1) @ grid.to_coefficients

        return cls(spectral=grid, node_maps=maps, kinematic_s=ks,
                   kinematic_map=_powers(param.degree, ks, 0) @ param.interp_inverse,
                   basin_map=interpolation(np.linspace(0.0, 1.0, BASIN_SAMPLES)),
                   sample_map=interpolation(np.linspace(0.0, 1.0, DYNAMIC_SAMPLES)[1:-1]) if samples else None)


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of a design point: the orbits of its ZMP paths (`OrbitData`; one, or slow,
    nominal, fast), the joint path's kinematics (`PathData`), the nominal orbit's I(s) at the nodes and
    w(0) = δ² w* (the basin's), and every constraint family's margins, orbit families concatenated."""

    orbits: tuple[OrbitData, ...]
    path: PathData
    I: Tangent
    w0: Tangent
    margins: dict


#: Uniform samples of the interpolated orbit on which `_dynamic_minima` looks for each constraint's
#: least value [-].
W_SEARCH_SAMPLES = 401


def _interpolation_rows(grid: analysis.SpectralGrid, s: np.ndarray) -> np.ndarray:
    """The node interpolant at points s (len(s) x nodes)."""
    return cheb.chebvander(2.0 * np.asarray(s, dtype=float) - 1.0, len(grid.s) - 1) @ grid.to_coefficients


def _refine_minima(s: np.ndarray, values: np.ndarray, at: Callable[[np.ndarray], np.ndarray],
                   steps: int = 8) -> np.ndarray:
    """For each column of `values` (a function sampled at the sorted points s), the point of its least
    value, refined by successive parabolas through its least three points; `at(points)` gives every
    function at the given points (points x functions)."""
    k = values.shape[1]
    least = np.argmin(np.where(np.isfinite(values), values, np.inf), axis=0)
    # a function least at an end of the samples is bounded there exactly (s fixed): a point nudged
    # inwards by a parabola would not be stationary, and its gradient in x would not be the value's
    edge = (least == 0) | (least == len(s) - 1)
    i = np.clip(least, 1, len(s) - 2)
    pts = np.stack([s[i - 1], s[i], s[i + 1]], axis=1)
    vals = np.stack([values[i - 1, np.arange(k)], values[i, np.arange(k)], values[i + 1, np.arange(k)]], axis=1)
    if not np.all(np.isfinite(vals)):
        return s[least]
    for _ in range(steps):
        v = np.array([_parabola_vertex(p, f) for p, f in zip(pts, vals, strict=True)])
        fv = at(v)[np.arange(k), np.arange(k)]
        for j in range(k):
            allp, allv = np.append(pts[j], v[j]), np.append(vals[j], fv[j])
            order = np.argsort(allp)
            allp, allv = allp[order], allv[order]
            m = int(np.clip(np.argmin(allv), 1, 2))
            pts[j], vals[j] = allp[m - 1:m + 2], allv[m - 1:m + 2]
    return np.where(edge, s[least], pts[np.arange(k), np.argmin(vals, axis=1)])


def _minima_margins(st: DesignSettings, grid: analysis.SpectralGrid, A: Tangent, I: Tangent, w0: Tangent,
                    f_w: Tangent, f_0: Tangent) -> dict[str, Tangent]:
    """Each of the orbit's 16 constraints along the step at its own least point (`_dynamic_minima`): w -
    w_min, the normal force, the two friction bounds, the twelve torque bounds, as margins per family.
    Each point bounds only its own function, whose minimum it is (elsewhere a point that moves with x
    would not carry the other functions' gradients)."""
    points = _dynamic_minima(st, grid, A, I, w0, f_w, f_0)
    rows = _interpolation_rows(grid, points)
    w = A.left(rows).exp() * (I.left(rows) + w0)
    f = f_w.left(rows) * w[:, None] + f_0.left(rows)
    k = np.arange(6)
    muz = st.mu * st.friction_use * f[:, 1]
    return {"w_min": concatenate([w[0] - st.w_min]),
            "normal_force": concatenate([f[1, 1] - st.normal_force_min]),
            "friction": concatenate([muz[2] - f[2, 0], muz[3] + f[3, 0]]),
            "torque_limits": concatenate([st.torque_limit - f[4 + k, 3 + k], st.torque_limit + f[10 + k, 3 + k]])}


def _dynamic_minima(st: DesignSettings, grid: analysis.SpectralGrid, A: Tangent, I: Tangent,
                    w0: Tangent, f_w: Tangent, f_0: Tangent) -> np.ndarray:
    """Where each of the orbit's constraints along the step is least, between the nodes: w - w_min,
    the normal force, the two friction bounds and the twelve torque bounds, on the node interpolants of
    A, I and the w-affine wrench and torques, from W_SEARCH_SAMPLES uniform samples refined by
    `_refine_minima` (16 points). At a minimum the margin's gradient in x is the one at a fixed s (the
    envelope theorem), so the points enter as constants."""
    def margins(points: np.ndarray) -> np.ndarray:
        rows = _interpolation_rows(grid, points)
        with np.errstate(all="ignore"):
            w = np.exp(rows @ A.value) * (w0.value + rows @ I.value)
            f = (rows @ f_w.value) * w[:, None] + rows @ f_0.value
        muz = st.mu * st.friction_use * f[:, 1]
        tau = f[:, 3:]
        return np.column_stack([w - st.w_min, f[:, 1] - st.normal_force_min, muz - f[:, 0], muz + f[:, 0],
                                st.torque_limit - tau, st.torque_limit + tau])

    u = np.linspace(0.0, 1.0, W_SEARCH_SAMPLES)
    return _refine_minima(u, margins(u), margins)


def _stack_rows(a: Tangent, b: Tangent) -> Tangent:
    """a and b stacked along their first axis (equal trailing shapes)."""
    value = np.concatenate([a.value, b.value])
    if a.jac is None and b.jac is None:
        return Tangent(value)
    return Tangent(value, np.concatenate([a.jac, b.jac]))


def _orbit(biped: Biped, st: DesignSettings, grids: _Grids, terms_of: Callable, q: Tangent, dq: Tangent,
           ddq: Tangent, pv: PathValues, delta: Tangent,
           zmp: tuple[Tangent, Tangent]) -> tuple[OrbitData, Tangent, Tangent]:
    """The periodic orbit of the path through one ZMP path (l_d(0), l_d(1)): the spectral return map
    (analysis.ReturnMap's A, I, Φ, Ψ, λ, w*) on Tangents, then w, τ, the ground reaction and the cost."""
    grid = grids.spectral
    s = grid.s
    l = zmp[0] * (1.0 - s) + zmp[1] * s
    terms = terms_of(l.value)
    alpha, beta = (_chain_rule(terms, n, q, dq, ddq, l) for n in ("alpha", "beta"))
    den = _chain_rule(terms, "denominator", q, dq, ddq, l)
    f_w, f_0 = (_chain_rule(terms, n, q, dq, ddq, l) for n in ("f_w", "f_0"))
    A = (2.0 * alpha).left(grid.cumulative)
    I = (2.0 * beta * (-A).exp()).left(grid.cumulative)
    Phi = A[-1].exp()
    Psi = Phi * I[-1]
    lam = delta * delta * Phi
    w_star = Psi / (1.0 - lam).maximum(_ONE_MINUS_LAMBDA_FLOOR)
    w0 = delta * delta * w_star
    w = A.exp() * (I + w0)
    wn = w[:, None]
    tau = f_w[:, 3:] * wn + f_0[:, 3:]
    # the constraints also at uniform samples between the nodes, on the spectral interpolants of A,
    # I and the w-affine wrench and torques (smooth along the path): a bound held on the nodes alone
    # dips between them
    E = grids.sample_map
    extra: dict[str, Tangent] = {}
    if E is None:
        w_all, f_w_all, f_0_all = w, f_w, f_0
        w_bound = w
    else:
        w_all = concatenate([w, A.left(E).exp() * (I.left(E) + w0)])
        f_w_all, f_0_all = _stack_rows(f_w, f_w.left(E)), _stack_rows(f_0, f_0.left(E))
        w_bound = w_all
        extra = _minima_margins(st, grid, A, I, w0, f_w, f_0)
    wn_all = w_all[:, None]
    tau_all = f_w_all[:, 3:] * wn_all + f_0_all[:, 3:]
    wrench = f_w_all[:, :3] * wn_all + f_0_all[:, :3]
    L = pv.length
    duration = (1.0 / w.maximum(_W_FLOOR).sqrt()).left(grid.weights[None, :])[0]
    imp, Jq1 = pv.impact, pv.q1_jacobian

    def at_q1(value: np.ndarray, d: np.ndarray) -> Tangent:
        return Tangent(value, None if Jq1 is None else np.einsum("abk,kx->abx", d, Jq1))

    impulse = matvec(at_q1(imp.impulse, imp.d_impulse), pv.dq1)
    old_rate = matvec(at_q1(imp.old_stance_rate, imp.d_old_stance_rate), pv.dq1)
    land_rate = matvec(at_q1(imp.landing_rate, imp.d_landing_rate), pv.dq1)
    data = OrbitData(w=w_bound, den=den, tau=tau_all, R_x=wrench[:, 0], R_z=wrench[:, 1], w_star=w_star,
                     eigenvalue=lam,
                     duration=duration, cost=effort(grid, w, tau, L), impulse=impulse, old_rate=old_rate,
                     land_rate=land_rate, land_pose=Tangent(np.zeros(3)), zmp_start=zmp[0], zmp_end=zmp[1],
                     length=L, extra=extra)
    return data, I, w0


class _Problem:
    """Objective and constraints of one design request on one pair of grids, evaluated with their exact
    Jacobians (one cached evaluation per x).

    The optimiser's x is the `Parametrisation`'s vector, then the objective's own variables: the
    basin's bound t on ṡ⁺²_min / ṡ⁺²*, or the fast ZMP path of speed-range (its slow one is the
    parametrisation's). `value(x)` = [objective, equalities / scale, inequalities / scale] (SLSQP's
    units, scales of `_FAMILIES`) and `jacobian(x)` its Jacobian.
    """

    def __init__(self, biped: Biped, param: Parametrisation, settings: DesignSettings, den_sign: float,
                 nodes: int | None = None, kinematic_samples: int = KINEMATIC_SAMPLES,
                 between_samples: bool = False):
        self.biped, self.param, self.st, self.den_sign = biped, param, settings, den_sign
        self.between_samples = between_samples
        self.chain = PlanarChain.of(biped, settings.side)
        self.nodes = settings.nodes if nodes is None else nodes
        self.kinematic_samples = kinematic_samples
        # the polish's problem (`between_samples`) also bounds the clearance at its exact minima and the
        # orbit between the nodes; the starts' leaner problem only finds the basin
        self.grids = _Grids.create(param, self.nodes, kinematic_samples, samples=between_samples)
        self.extra = {"torque": 0, "basin": 1, "speed-range": 2}[settings.objective]
        self.size = param.size + self.extra
        self.evaluations = 0
        self._x: np.ndarray | None = None
        self._value: np.ndarray | None = None
        self._jac: np.ndarray | None = None
        self.eq_names: list[str] = []
        self.ineq_names: list[str] = []
        self._n_eq = 0
        self.budget: int | None = None

    def refined(self) -> "_Problem":
        """The same problem on denser grids (REFINE_NODES_ADDED more nodes, the kinematic intervals halved)."""
        out = _Problem(self.biped, self.param, self.st, self.den_sign, self.nodes + REFINE_NODES_ADDED,
                       2 * self.kinematic_samples - 1, self.between_samples)
        out.evaluations = self.evaluations
        return out

    def length(self, x: np.ndarray) -> float:
        """The step length of x [m]."""
        return self.param.length(x)

    def bounds(self) -> list[tuple[float, float]]:
        """SLSQP's bounds on x."""
        b = _bounds(self.biped, self.param, self.st)
        if self.st.objective == "basin":
            b.append((0.0, 1.0))
        elif self.st.objective == "speed-range":
            lo, hi = _zmp_range(self.biped, self.st)
            b += [(lo / ZMP_UNIT_M, hi / ZMP_UNIT_M)] * 2
        return b

    def extend(self, x: np.ndarray) -> np.ndarray:
        """A parametrisation's vector with the objective's variables appended (the basin bound at 1,
        the fast ZMP path a tenth of the sole ahead of the slow one), within the bounds."""
        x = np.asarray(x, dtype=float)
        b = np.array(self.bounds())
        if len(x) == self.size:  # the objective's variables are there already
            return np.clip(x, b[:, 0], b[:, 1])
        x = x[:self.param.size]
        if self.st.objective == "basin":
            x = np.append(x, 1.0)
        elif self.st.objective == "speed-range":
            kx = self.param.kappa_index
            lo, hi = _zmp_range(self.biped, self.st)
            shift = 0.1 * (hi - lo) / ZMP_UNIT_M
            x = np.append(x, x[kx + 1:kx + 3] + shift)
        b = np.array(self.bounds())
        return np.clip(x, b[:, 0], b[:, 1])

    def zmp_paths(self, x: np.ndarray, jacobian: bool) -> list[tuple[Tangent, Tangent]]:
        """The ZMP paths (l_d(0), l_d(1)) [m] the objective looks at: the gait's; or slow, nominal (their
        mean) and fast for speed-range."""
        E = np.eye(self.size) if jacobian else None
        kx = self.param.kappa_index

        def end(i: int) -> Tangent:
            return Tangent(x[i] * ZMP_UNIT_M, None if E is None else ZMP_UNIT_M * E[i])

        own = (end(kx + 1), end(kx + 2))
        if self.st.objective != "speed-range":
            return [own]
        fast = (end(self.param.size), end(self.param.size + 1))
        return [own, (0.5 * (own[0] + fast[0]), 0.5 * (own[1] + fast[1])), fast]

    @property
    def nominal_index(self) -> int:
        """Index of the nominal orbit (the gait's own) in `zmp_paths`."""
        return 1 if self.st.objective == "speed-range" else 0

    def evaluate(self, x: np.ndarray, jacobian: bool = True, screen=None,
                 screen_nominal: bool = True) -> tuple[Tangent, Evaluation]:
        """The scaled objective and the `Evaluation` of x, with Jacobians when `jacobian`; `screen`
        (`_start_zmp`): ZMP paths to rank on x's joint path instead (no Jacobians)."""
        self.evaluations += 1
        st, biped, g = self.st, self.biped, self.grids
        pv = self.param.values(biped, self.chain, x, st.side, width=self.size, jacobian=jacobian)
        q, dq, ddq = (pv.values.left(m) for m in g.node_maps)
        prims = path_primitives(biped, st.side, q.value, dq.value, ddq.value)

        def terms_of(l: np.ndarray):
            return path_terms(biped, st.side, q.value, dq.value, ddq.value, l, primitives=prims)

        delta = 1.0 / pv.kappa
        path = self._path_data(x, pv, jacobian)
        if screen is not None:
            return Tangent(0.0), self._screen(x, pv, q, dq, ddq, terms_of, delta, path, screen, screen_nominal)
        orbits, Is, w0s = [], [], []
        for zmp in self.zmp_paths(x, jacobian):
            o, I, w0 = _orbit(biped, st, g, terms_of, q, dq, ddq, pv, delta, zmp)
            orbits.append(o)
            Is.append(I)
            w0s.append(w0)
        orbits = [replace(o, land_pose=path.land_pose) for o in orbits]
        margins = _path_margins(biped, st, path)
        for i, o in enumerate(orbits):
            for name, m in _orbit_margins(biped, st, o, self.den_sign, nominal=i == self.nominal_index).items():
                margins[name] = concatenate([margins[name], m]) if name in margins else m
        nominal = self.nominal_index
        if st.objective == "torque":
            # ln J: the same minimiser, and SLSQP's identity-started quasi-Newton steps take costs that
            # fall by decades from a start in a few tens of iterations instead of hundreds
            objective = (orbits[nominal].cost / COST_SCALE).log()
        elif st.objective == "basin":
            t = Tangent(x[-1], None if not jacobian else np.eye(self.size)[-1])
            margins["basin_bound"] = Is[nominal].left(g.basin_map) + t * w0s[nominal]
            objective = t
        else:
            speeds = [o.length / o.duration for o in orbits]
            objective = (speeds[0] - speeds[-1]) / SPEED_SCALE_MPS
        ev = Evaluation(orbits=tuple(orbits), path=path, I=Is[nominal], w0=w0s[nominal], margins=margins)
        if not self.eq_names and not self.ineq_names:
            self.eq_names = [n for n in margins if _FAMILIES[n].equality and n not in _BY_CONSTRUCTION]
            self.ineq_names = [n for n in margins if not _FAMILIES[n].equality and n not in _AS_BOUNDS]
            self._n_eq = sum(margins[n].value.size for n in self.eq_names)
        return objective, ev

    def _screen(self, x, pv, q, dq, ddq, terms_of, delta, path, paths, nominal: bool = True):
        """(violation, cost, speed) of each ZMP path (l_d(0), l_d(1)) [m] on x's joint path: the largest
        scaled violation of the orbit's and the path's constraints (a `nominal` orbit's with the speed
        and the budget), the orbit's effort J and speed [m/s]."""
        path_v = [m.value / _FAMILIES[n].scale for n, m in _path_margins(self.biped, self.st, path).items()
                  if n not in _BY_CONSTRUCTION]
        path_violation = max(float(-np.min(np.append(v, 0.0))) for v in path_v)
        out = []
        with np.errstate(all="ignore"):
            for l0, l1 in paths:
                o, _, _ = _orbit(self.biped, self.st, self.grids, terms_of, q, dq, ddq, pv, delta,
                                 (Tangent(l0), Tangent(l1)))
                o = replace(o, land_pose=path.land_pose)
                viol = path_violation
                for n, m in _orbit_margins(self.biped, self.st, o, self.den_sign, nominal).items():
                    v = m.value / _FAMILIES[n].scale
                    short = float(np.max(np.abs(v))) if _FAMILIES[n].equality else float(-np.min(np.append(v, 0)))
                    viol = max(viol, short)
                cost = float(o.cost.value)
                speed = float((o.length / o.duration).value)
                out.append((viol if np.isfinite(viol) else math.inf, cost if np.isfinite(cost) else math.inf,
                            speed if np.isfinite(speed) else math.nan))
        return out

    def _path_data(self, x: np.ndarray, pv: PathValues, jacobian: bool) -> PathData:
        g, chain = self.grids, self.chain
        coefficients = pv.values.left(self.param.interp_inverse)
        extra = (clearance_minima(self.biped, self.st, chain, coefficients.value, g.kinematic_s)
                 if self.between_samples else np.zeros(0))
        s = g.kinematic_s
        extra_map = _powers(self.param.degree, extra, 0) @ self.param.interp_inverse
        qk = pv.values.left(np.vstack([g.kinematic_map, extra_map]))
        poses = chain.poses(qk.value)
        m = len(s)
        land = chain.poses(pv.q1.value)
        lp = pv.landing
        extrema = path_extrema(coefficients, chain.torso_row())
        if jacobian:
            pose = Tangent(poses.pose, np.einsum("mrk,mkx->mrx", poses.jacobian, qk.jac))
            land_pose = Tangent(land.pose[0], land.jacobian[0] @ pv.q1_jacobian)
            g_x = np.zeros(self.size)
            g_x[:3] = lp.height2_gradient[:3]
            if self.param.free_length:
                g_x[self.param.size - 1] = lp.height2_gradient[3]
            reach = Tangent(lp.height2, g_x)
        else:
            pose, land_pose, reach = Tangent(poses.pose), Tangent(land.pose[0]), Tangent(lp.height2)
        return PathData(s=s, pose=pose[:m], extrema=extrema, land_pose=land_pose, landing_height2=reach,
                        length=pv.length, kappa=pv.kappa, end_velocity=pv.dq1, minima_s=extra,
                        minima_pose=pose[m:])

    def _vector(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(all="ignore"):
            objective, ev = self.evaluate(x)
        parts = [objective.ravel()]
        parts += [ev.margins[n] / _FAMILIES[n].scale for n in self.eq_names + self.ineq_names]
        v = concatenate(parts)
        # A trial point with a singular path (a·q_d' ~ 0 overflows the integrals): large but finite
        # values keep SLSQP's line search stepping back.
        return (np.nan_to_num(v.value, nan=-1e3, posinf=1e3, neginf=-1e3),
                np.nan_to_num(v.jac, nan=0.0, posinf=0.0, neginf=0.0))

    def value(self, x: np.ndarray) -> np.ndarray:
        """[objective, equalities, inequalities] at x, scaled (cached with the Jacobian)."""
        if self._x is None or not np.array_equal(x, self._x):
            if self.budget is not None and self.evaluations >= self.budget:
                raise _Budget()
            self._value, self._jac = self._vector(x)
            self._x = np.array(x, copy=True)
        return self._value

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """The Jacobian of `value` at x (exact)."""
        self.value(x)
        return self._jac

    @property
    def n_eq(self) -> int:
        """Number of scalar equality constraints (known after the first evaluation)."""
        return self._n_eq

    # SLSQP's callables: the scaled objective, the equalities and the inequalities, and their Jacobians
    def objective(self, x: np.ndarray) -> float:
        return float(self.value(x)[0])

    def objective_gradient(self, x: np.ndarray) -> np.ndarray:
        return self.jacobian(x)[0]

    def equalities(self, x: np.ndarray) -> np.ndarray:
        return self.value(x)[1:1 + self._n_eq]

    def equality_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.jacobian(x)[1:1 + self._n_eq]

    def inequalities(self, x: np.ndarray) -> np.ndarray:
        return self.value(x)[1 + self._n_eq:]

    def inequality_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.jacobian(x)[1 + self._n_eq:]

    def violation(self, v: np.ndarray) -> float:
        """Largest scaled violation of a `value` vector: |equality| or -inequality [-]."""
        ne = self._n_eq
        return max(float(np.max(np.abs(v[1:1 + ne]), initial=0.0)), float(-np.min(np.append(v[1 + ne:], 0.0))))

    def cost(self, x: np.ndarray) -> float:
        """The nominal orbit's effort J [N²·m²·s/m] at x on this problem's grid."""
        with np.errstate(all="ignore"):
            _, ev = self.evaluate(x, jacobian=False)
        self.evaluations -= 1
        return float(ev.orbits[self.nominal_index].cost.value)


def _bounds(biped: Biped, param: Parametrisation, st: DesignSettings) -> list[tuple[float, float]]:
    lo, hi = _design_limits(biped, st)
    zmp_lo, zmp_hi = _zmp_range(biped, st)
    b = [(max(float(lo[k]), st.knee_min), float(hi[k])) for k in (1, 4)]
    b.append((-st.torso_pitch_max, st.torso_pitch_max))
    b += [(float(a), float(c)) for a, c in zip(lo, hi, strict=True)] * param.n_interior
    b += [(-VELOCITY_BOUND, VELOCITY_BOUND)] * 6 + [st.kappa_bounds]
    u = ZMP_UNIT_M
    b += [(st.zmp_start / u, st.zmp_start / u) if st.zmp_start is not None else (zmp_lo / u, zmp_hi / u)]
    b += [(st.zmp_end / u, st.zmp_end / u) if st.zmp_end is not None else (zmp_lo / u, zmp_hi / u)]
    if param.free_length:
        b.append(STEP_LENGTH_BOUNDS_M)
    return b


# -- the solver ------------------------------------------------------------------------------------
class _Iterates:
    """SLSQP's iterates as they arrive (its callback): counted, handed to `progress`, and the best one
    kept: feasible to FEASIBILITY_TOL with the least objective, else the least violation."""

    def __init__(self, prob: _Problem, x0: np.ndarray, progress: Callable[[DesignProgress], None] | None = None,
                 t0: float | None = None, count: int = 0, abandon: bool = False):
        self.prob, self.progress, self.abandon = prob, progress, abandon
        self.count = count
        self.best_key = (math.inf, math.inf)
        self.best_x = np.array(x0, copy=True)
        self.t0 = time.perf_counter() if t0 is None else t0

    def __call__(self, xk: np.ndarray) -> None:
        self.count += 1
        v = self.prob.value(xk)
        viol = self.prob.violation(v)
        if self.abandon and self.count >= ABANDON_AFTER and not viol <= ABANDON_VIOLATION:
            # SLSQP has stepped where the orbit blows up (w* ~ 1e20 and more): its line searches do
            # not come back from there, and the other starts are the search
            raise _Budget()
        key = (0.0, float(v[0])) if viol <= FEASIBILITY_TOL else (viol, float(v[0]))
        if key < self.best_key:
            self.best_key, self.best_x = key, np.array(xk, copy=True)
        if self.progress is not None:
            self.progress(DesignProgress(iteration=self.count, cost=self.prob.cost(xk), max_violation=viol,
                                         elapsed=self.elapsed(), feasible=viol <= FEASIBILITY_TOL))

    def elapsed(self) -> float:
        """Wall time since the search started [s]."""
        return time.perf_counter() - self.t0


class _Budget(Exception):
    """A solve used its evaluations (`_Problem.budget`)."""


def _slsqp(prob: _Problem, x: np.ndarray, tolerance: float, iterates: _Iterates,
           budget: bool = False) -> OptimizeResult:
    """One SLSQP solve from x with a fresh quasi-Newton Hessian, exact gradients, and at most
    EVALUATIONS_PER_ITERATION x max_iterations evaluations (a start whose line searches keep failing
    far from feasibility ends at its best iterate instead of spending seconds there) with `budget`."""
    prob.value(x)  # sizes the constraint vectors
    prob.budget = prob.evaluations + int(EVALUATIONS_PER_ITERATION * prob.st.max_iterations) if budget else None
    constraints = [{"type": "ineq", "fun": prob.inequalities, "jac": prob.inequality_jacobian}]
    if prob.n_eq:
        constraints.insert(0, {"type": "eq", "fun": prob.equalities, "jac": prob.equality_jacobian})
    try:
        return minimize(prob.objective, x, jac=prob.objective_gradient, method="SLSQP", bounds=prob.bounds(),
                        constraints=constraints, options={"maxiter": prob.st.max_iterations, "ftol": tolerance},
                        callback=iterates)
    except _Budget:
        return OptimizeResult(x=iterates.best_x, success=False, status=-1, nit=iterates.count,
                              message="abandoned (evaluation budget, or the orbit blew up)", multipliers=None)
    finally:
        prob.budget = None


def _solve_with_restarts(prob: _Problem, x: np.ndarray, tolerance: float, iterates: _Iterates,
                         restarts: int | None = None) -> tuple[np.ndarray, OptimizeResult]:
    """SLSQP from x, restarted up to `restarts` times from the best iterate while it ends unsuccessful
    or infeasible; the converged point, else the best iterate, and the last solve's result."""
    res = None
    for _ in range((prob.st.restarts if restarts is None else restarts) + 1):
        res = _slsqp(prob, x, tolerance, iterates, budget=iterates.abandon)
        if res.success and prob.violation(prob.value(res.x)) <= FEASIBILITY_TOL:
            return res.x, res
        # SLSQP without a trust region can leave a good region; restart from the best iterate
        # with a fresh quasi-Newton Hessian.
        x = iterates.best_x
    return x, res


@dataclass(frozen=True)
class KktPolish:
    """The Newton polish of a converged point (`kkt_polish`): the point, the norm of the KKT residual
    F before and after [-] (SLSQP's units), the number of active rows kept, the Newton steps taken and
    whether the polish was accepted."""

    x: np.ndarray = field(repr=False)
    gradient_before: float
    gradient_after: float
    active: int
    steps: int
    accepted: bool


def kkt_polish(prob: _Problem, x: np.ndarray, multipliers: np.ndarray, steps: int = KKT_STEPS,
               step_tol: float = KKT_STEP_TOL) -> KktPolish:
    """Newton's method on the KKT conditions of the active set that SLSQP ended with: the constraints
    with positive multipliers, the equalities and the bounds x sits on, their dependent rows dropped
    (pivoted QR). With g_A the active constraints and A their Jacobian it solves

        F(x, λ) = [∇f(x) - A(x)ᵀ λ; g_A(x)] = 0,      [H  -Aᵀ; A  0] [Δx; Δλ] = -F,

    H the Hessian of the Lagrangian by forward differences of its exact gradient, once, then reused
    (each step costs one evaluation). The fixed point is set by the exact gradients alone, so it does
    not depend on where SLSQP stopped, nor on round-off in its path: ftol stops SLSQP where the cost
    changes by less than ftol, which leaves x loose by √(ftol / curvature) along the flat directions.
    The polish is kept only if it lowers |F|, the multipliers stay positive and no other constraint
    is violated.
    """
    from scipy.linalg import qr  # only here: the polish's pivoted QR

    n = len(x)
    bounds = np.array(prob.bounds())
    ne = prob.n_eq
    rows = list(range(ne)) + [ne + i for i in np.flatnonzero(multipliers[ne:] > KKT_MULTIPLIER_TOL)]
    lower = np.flatnonzero(np.abs(x - bounds[:, 0]) <= 1e-12 * np.maximum(1.0, np.abs(bounds[:, 0])))
    upper = np.flatnonzero(np.abs(x - bounds[:, 1]) <= 1e-12 * np.maximum(1.0, np.abs(bounds[:, 1])))
    eye = np.eye(n)

    def active(xx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        vv, JJ = prob.value(xx), prob.jacobian(xx)
        A = np.vstack([JJ[1:][rows], eye[lower], -eye[upper]])
        r = np.concatenate([vv[1:][rows], xx[lower] - bounds[lower, 0], bounds[upper, 1] - xx[upper]])
        return JJ[0], A, r

    grad, A, r = active(x)
    if len(A) == 0:
        return KktPolish(x=x, gradient_before=math.nan, gradient_after=math.nan, active=0, steps=0, accepted=False)
    _, R, piv = qr(A.T, pivoting=True, mode="economic")
    diag = np.abs(np.diag(R))
    keep = np.sort(piv[:int(np.sum(diag > KKT_RANK_TOL * diag[0]))])
    m = len(keep)

    def residual(xx: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gg, AA, rr = active(xx)
        return gg - AA[keep].T @ lam, rr[keep], AA[keep]

    lam = np.linalg.lstsq(A[keep].T, grad, rcond=None)[0]
    gl, rr, Ak = residual(x, lam)
    before = float(np.linalg.norm(np.concatenate([gl, rr])))
    H = np.empty((n, n))
    for k in range(n):
        xk = x.copy()
        xk[k] += KKT_HESSIAN_STEP
        H[:, k] = (residual(xk, lam)[0] - gl) / KKT_HESSIAN_STEP
    H = 0.5 * (H + H.T)
    K = np.block([[H, -Ak.T], [Ak, np.zeros((m, m))]])
    xn = x.copy()
    taken, size = 0, math.inf
    while taken < steps and size >= step_tol:
        step = np.linalg.solve(K, -np.concatenate([gl, rr]))
        xn = np.clip(xn + step[:n], bounds[:, 0], bounds[:, 1])
        lam = lam + step[n:]
        gl, rr, _ = residual(xn, lam)
        taken, size = taken + 1, float(np.max(np.abs(step[:n])))
    after = float(np.linalg.norm(np.concatenate([gl, rr])))
    vn = prob.value(xn)
    others = np.concatenate([vn[1 + ne:], xn - bounds[:, 0], bounds[:, 1] - xn])
    n_ineq = int(np.sum(keep >= ne))  # the kept rows of inequalities and bounds carry λ >= 0
    ok = (bool(np.all(np.isfinite(xn))) and after < before and float(np.min(lam[m - n_ineq:], initial=0.0)) >= 0.0
          and float(-np.min(others)) <= FEASIBILITY_TOL
          and float(np.max(np.abs(vn[1:1 + ne]), initial=0.0)) <= FEASIBILITY_TOL)
    return KktPolish(x=xn if ok else x, gradient_before=before, gradient_after=after, active=m, steps=taken,
                     accepted=ok)


def _parametrisation(st: DesignSettings) -> Parametrisation:
    """The request's parametrisation: of a rotation gait with `st.foot_rotation`, else of a flat-foot one."""
    return (RotationParametrisation if st.foot_rotation else Parametrisation).create(st.degree, st.step_length)


def _problem(biped: Biped, param: Parametrisation, st: DesignSettings, x: np.ndarray, **grids) -> _Problem:
    """The request's problem (`_RotationProblem` with `st.foot_rotation`) with the denominator's sign at
    s = 0 of x's path; `grids`: `_Problem`'s nodes, kinematic samples and between-samples flag."""
    if st.foot_rotation:
        gait, _ = param.gait(biped, x, st.side)
        den0 = analysis.path_dynamics(biped, gait, st.side, np.array([0.0])).denominator[0]
        return _RotationProblem(biped, param, st, float(np.sign(den0)) or 1.0, **grids)
    return _Problem(biped, param, st, _denominator_sign(biped, param, st, x), **grids)


def _denominator_sign(biped: Biped, param: Parametrisation, st: DesignSettings, x: np.ndarray) -> float:
    """Sign of a·q_d' (eq. 28's denominator) at s = 0 on the path of x: the sign the design keeps."""
    gait, _ = param.gait(biped, x, st.side)
    return float(np.sign(analysis.return_map(biped, gait, st.side, st.nodes).dynamics.denominator[0])) or 1.0


def run_start(biped: Biped, settings: DesignSettings, x0: np.ndarray, index: int,
              choose_zmp: bool = True, abandon: bool = True) -> StartOutcome:
    """One start of the multi-start search: SLSQP from x0 on the optimiser's lean grid to
    `settings.tolerance`, after the least-violating ZMP path of x0's joint path (`_start_zmp`, with
    `choose_zmp`); abandoned when its orbit blows up (`abandon`, ABANDON_*) or it uses its evaluations
    (EVALUATIONS_PER_ITERATION); with `settings.continuation` a ZMP-constrained request is solved first
    with the ZMP free and continued from there."""
    with single_blas_thread():
        return _run_start(biped, settings, x0, index, choose_zmp, abandon)


def _start_zmp(prob: _Problem, x: np.ndarray) -> np.ndarray:
    """x with the ZMP path of its joint path that violates the constraints least (then costs least)
    among START_ZMP_STARTS start points and START_ZMP_TRAVELS travels beyond the requested one (fixed
    end points kept): a start's joint path with an arbitrary ZMP path mostly has no orbit to speak of
    (w near 0 somewhere, J ~ 1e8), which costs SLSQP tens of iterations to leave."""
    st = prob.st
    lo, hi = _zmp_range(prob.biped, st)
    starts = [st.zmp_start] if st.zmp_start is not None else list(np.linspace(lo, hi, START_ZMP_STARTS))
    travels = st.zmp_travel_min + np.asarray(START_ZMP_TRAVELS)
    paths = []
    for z0 in starts:
        ends = [st.zmp_end] if st.zmp_end is not None else [z0 + t for t in travels]
        paths += [(z0, z1) for z1 in ends if lo <= z1 <= hi and z1 - z0 >= st.zmp_travel_min - 1e-12]
    if not paths:
        return x
    _, ranked = prob.evaluate(x, jacobian=False, screen=paths)
    best = min(range(len(paths)), key=lambda i: (ranked[i][:2], i))
    out = np.array(x, copy=True)
    kx = prob.param.kappa_index
    out[kx + 1], out[kx + 2] = paths[best][0] / ZMP_UNIT_M, paths[best][1] / ZMP_UNIT_M
    return out


def _run_start(biped: Biped, settings: DesignSettings, x0: np.ndarray, index: int,
               choose_zmp: bool, abandon: bool) -> StartOutcome:
    t0 = time.perf_counter()
    st = settings
    param = _parametrisation(st)
    x = np.asarray(x0, dtype=float)
    iterations = evaluations = 0
    stages = [st.zmp_free(), st] if st.continuation and st.zmp_constrained else [st]
    res = None
    prob = None
    for k, stage in enumerate(stages):
        prob = _problem(biped, param, stage, x)
        x = prob.extend(x)
        if k == 0 and choose_zmp:
            x = _rotation_start(prob, x) if stage.foot_rotation else _start_zmp(prob, x)
        iterates = _Iterates(prob, x, t0=t0, abandon=abandon)
        # a start that stalls is not restarted: the other starts are the search's restarts
        x, res = _solve_with_restarts(prob, x, stage.tolerance, iterates, restarts=0)
        iterations += iterates.count
        evaluations += prob.evaluations
    v = prob.value(x)
    return StartOutcome(index=index, x=x, objective=float(v[0]), cost=prob.cost(x), violation=prob.violation(v),
                        iterations=iterations, evaluations=evaluations, wall_time=time.perf_counter() - t0,
                        success=bool(res.success), message=str(res.message))


def _openblas_thread_setters() -> list:
    """`openblas_set_num_threads_local` of every OpenBLAS this process has loaded (numpy's and scipy's
    wheels each bring one), found in /proc/self/maps; none where that file or the symbol is missing."""
    try:
        with open("/proc/self/maps") as f:
            paths = list(dict.fromkeys(line.split()[-1] for line in f if "openblas" in line.lower()))
    except OSError:
        return []
    setters = []
    for path in paths:
        try:
            fn = ctypes.CDLL(path).openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
        setters.append(fn)
    return setters


@contextlib.contextmanager
def single_blas_thread():
    """BLAS on one thread in this thread for the duration (OpenBLAS's thread-local setting, restored
    after). SLSQP's small dense products gain nothing from threads and lose up to 10x to their start-up
    on a loaded machine, and the thread count changes their round-off (`docs/design.md`)."""
    setters = _openblas_thread_setters()
    before = [fn(1) for fn in setters]
    try:
        yield
    finally:
        for fn, n in zip(setters, before, strict=True):
            fn(n)


#: The robot of a worker process (`_pool_init`), built once per process.
_WORKER_BIPED: dict[str, Biped] = {}


def _pool_init(urdf: str, description: RobotDescription) -> None:
    # each start runs on one BLAS thread (`run_start`): the workers are the parallelism
    _WORKER_BIPED["biped"] = Biped(urdf, description)


def _pool_start(settings: DesignSettings, x0: np.ndarray, index: int, choose_zmp: bool) -> StartOutcome:
    return run_start(_WORKER_BIPED["biped"], settings, x0, index, choose_zmp)


def _run_starts(biped: Biped, settings: DesignSettings, starts: list[np.ndarray],
                progress: Callable[[DesignProgress], None] | None, t0: float,
                choose_zmp: bool = True) -> list[StartOutcome]:
    """Every start, on `settings.workers` processes (in this process for one worker): the outcomes in
    start order, whatever order they finish in (each start's computation is the same wherever it runs)."""
    outcomes: list[StartOutcome] = []
    done = 0

    def report(o: StartOutcome) -> None:
        nonlocal done
        done += o.iterations
        if progress is not None:
            progress(DesignProgress(iteration=done, cost=o.cost, max_violation=o.violation,
                                    elapsed=time.perf_counter() - t0, start=o.index, feasible=o.feasible))

    workers = min(settings.workers, len(starts))
    if workers <= 1:
        for k, x0 in enumerate(starts):
            outcomes.append(run_start(biped, settings, x0, k, choose_zmp))
            report(outcomes[-1])
        return outcomes
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_pool_init,
                             initargs=(str(biped.urdf_path), biped.description)) as pool:
        futures = [pool.submit(_pool_start, settings, x0, k, choose_zmp) for k, x0 in enumerate(starts)]
        for f in futures:
            outcomes.append(f.result())
            report(outcomes[-1])
    return outcomes


def _best(outcomes: list[StartOutcome]) -> StartOutcome:
    """The feasible outcome of least objective (ties: the lower start index), else the least violation."""
    return min(outcomes, key=lambda o: (0.0, o.objective, o.index) if o.feasible else (o.violation, o.objective,
                                                                                         o.index))


# -- the fine check and the report -----------------------------------------------------------------
def _fine_path_data(chain: PlanarChain, gait: Gait, s: np.ndarray, step_length: float, delta: float) -> PathData:
    """The path's kinematic data on the fine grid s, from the gait itself (κ = 1/δ of its impact fit)."""
    kappa = 1.0 / delta
    q = gait.path_grid(s)[0]
    q1 = gait.path(1.0)[0]
    torso = chain.torso_row() @ q1 + chain.torso_offset
    height2 = landing_posture(chain, (q1[1], q1[4]), torso, step_length).height2
    return PathData(s=s, pose=Tangent(chain.poses(q).pose),
                    extrema=path_extrema(Tangent(gait.coefficients.T), chain.torso_row()),
                    land_pose=Tangent(chain.poses(q1).pose[0]), landing_height2=Tangent(height2),
                    kappa=Tangent(kappa), end_velocity=Tangent(gait.path(1.0)[1]),
                    length=Tangent(step_length))


def _fine_orbit_data(fine: OrbitAnalysis, gait: Gait, step_length: float) -> OrbitData:
    o, rmap = fine.orbit, fine.return_map
    dq1 = rmap.dynamics.dq[-1]
    imp = rmap.impact
    return OrbitData(w=Tangent(o.w), den=Tangent(o.denominator), tau=Tangent(o.torques), R_x=Tangent(o.R_x),
                     R_z=Tangent(o.R_z), w_star=Tangent(fine.w_star), eigenvalue=Tangent(fine.eigenvalue),
                     duration=Tangent(fine.step_duration), cost=Tangent(effort_per_metre(rmap, step_length)),
                     impulse=Tangent(imp.impulse @ dq1), old_rate=Tangent(imp.old_stance_rate @ dq1),
                     land_rate=Tangent(imp.landing_rate @ dq1), land_pose=Tangent(rmap.dynamics.swing_pose[-1]),
                     zmp_start=Tangent(gait.zmp_start), zmp_end=Tangent(gait.zmp_end), length=Tangent(step_length))


def _margins_of(biped: Biped, st: DesignSettings, path: PathData, orbits: list[OrbitData], den_sign: float,
                nominal: int) -> dict[str, Tangent]:
    """Every family's margins: the path's, then each orbit's concatenated (as `_Problem.evaluate`)."""
    margins = _path_margins(biped, st, path)
    for i, o in enumerate(orbits):
        for name, m in _orbit_margins(biped, st, o, den_sign, nominal=i == nominal).items():
            margins[name] = concatenate([margins[name], m]) if name in margins else m
    return margins


def constraint_report(biped: Biped, settings: DesignSettings, gait: Gait, fine: OrbitAnalysis, step_length: float,
                      nodes: int = DEFAULT_NODES, kinematic_samples: int = KINEMATIC_SAMPLES,
                      x: np.ndarray | None = None,
                      others: tuple[OrbitAnalysis, ...] = ()) -> tuple[ConstraintReport, ...]:
    """Margins of every constraint family on the optimiser's grid and on the fine orbit grid.

    Args:
        biped: the robot.
        settings: the bounds, the stance side, the speed (a speed request adds its equality) and the
            torque budget; without `x` the gait's own orbit alone is checked.
        gait: the gait.
        fine: its analysis on the fine grid (`analysis.analyse`).
        step_length: the step length the landing must meet [m] (the request's, or the free one).
        nodes: Chebyshev nodes of the optimiser's grid.
        kinematic_samples: uniform samples of the kinematic constraints on the optimiser's grid.
        x: the optimiser's vector (with the objective's variables), when the report is of a design.
        others: for speed-range, the fine analyses of the slow and fast orbits (nominal `fine` between).
    """
    param = Parametrisation.create(gait.degree, None if settings.speed is not None else step_length)
    st = replace(settings, step_length=step_length if settings.speed is None else None, degree=gait.degree)
    if x is None:
        st = replace(st, objective="torque")
        x = param.from_gait(biped, gait, st.side)
    den0 = analysis.return_map(biped, gait, st.side, nodes).dynamics.denominator[0]
    prob = _Problem(biped, param, st, float(np.sign(den0)) or 1.0, nodes, kinematic_samples,
                    between_samples=True)
    with np.errstate(all="ignore"):
        _, ev = prob.evaluate(x, jacobian=False)
    coarse = ev.margins
    fines = [others[0], fine, others[1]] if len(others) == 2 else [fine]
    gaits = [replace(gait, zmp_start=f.return_map.dynamics.zmp[0], zmp_end=f.return_map.dynamics.zmp[-1])
             for f in fines]
    orbit_data = [_fine_orbit_data(f, g, step_length) for f, g in zip(fines, gaits, strict=True)]
    path = _fine_path_data(prob.chain, gait, fine.orbit.s, step_length, fine.delta)
    with np.errstate(all="ignore"):
        fine_m = _margins_of(biped, st, path, orbit_data, prob.den_sign, prob.nominal_index)
    out = []
    for name, values in coarse.items():
        if name in _INTERNAL:
            continue
        fam = _FAMILIES[name]
        cv, fv = values.value, fine_m[name].value
        if fam.equality:
            cm, fm = float(np.max(np.abs(cv))), float(np.max(np.abs(fv)))
            active = True
        else:
            cm, fm = float(np.min(cv)), float(np.min(fv))
            active = cm <= ACTIVE_TOL * fam.scale
        out.append(ConstraintReport(name=name, unit=fam.unit, coarse_margin=cm, fine_margin=fm,
                                    active=active, equality=fam.equality, tolerance=FEASIBILITY_TOL * fam.scale))
    return tuple(out)


def _analyse(biped: Biped, gait: Gait, st: DesignSettings, message: str) -> OrbitAnalysis:
    try:
        return analysis.analyse(biped, gait, st.side, mu=st.mu, samples=st.fine_samples)
    except (FloatingPointError, ValueError, OverflowError, np.linalg.LinAlgError) as exc:
        raise DesignFailure(f"the optimiser's gait cannot be analysed ({exc}); "
                            f"optimiser said: {message}", optimizer_message=message, cause=str(exc)) from None


@dataclass(frozen=True)
class _Checked:
    gait: Gait
    fine: OrbitAnalysis
    others: tuple[OrbitAnalysis, ...]
    report: tuple[ConstraintReport, ...]


def _fine_check(biped: Biped, prob: _Problem, x: np.ndarray, message: str) -> _Checked:
    """The gait of x (for speed-range: with the nominal ZMP path), its analysis on the fine grid (and the
    slow and fast orbits') and every constraint's margins."""
    st = prob.st
    gait, _ = prob.param.gait(biped, x, st.side, description=st.description, chain=prob.chain)
    paths = [(float(a.value), float(b.value)) for a, b in prob.zmp_paths(x, jacobian=False)]
    if st.objective == "speed-range":
        gait = replace(gait, zmp_start=paths[1][0], zmp_end=paths[1][1])
    fine = _analyse(biped, gait, st, message)
    others = tuple(_analyse(biped, replace(gait, zmp_start=a, zmp_end=b), st, message)
                   for a, b in (paths[0], paths[2])) if st.objective == "speed-range" else ()
    report = constraint_report(biped, st, gait, fine, prob.length(x), prob.nodes, prob.kinematic_samples, x=x,
                               others=others)
    return _Checked(gait=gait, fine=fine, others=others, report=report)


def _objective_value(st: DesignSettings, checked: _Checked, cost: float) -> float:
    """The objective on the fine orbit: J; the basin margin 1 - ṡ⁺²_min / ṡ⁺²*; the speed span [m/s]."""
    if st.objective == "torque":
        return cost
    if st.objective == "basin":
        f = checked.fine
        return 1.0 - f.return_map.slowest_start() / f.sdot_after_impact ** 2
    slow, fast = checked.others
    return fast.speed - slow.speed


def _orbit_summaries(st: DesignSettings, checked: _Checked) -> tuple[OrbitSummary, ...]:
    if isinstance(checked.fine, RotationAnalysis):
        a = checked.fine
        return (OrbitSummary(name="nominal", zmp_start=checked.gait.zmp_start, zmp_end=checked.gait.zmp_end,
                             speed=a.speed, period=a.step_duration, eigenvalue=a.eigenvalue, cost=a.cost,
                             admissible=a.admissible),)
    named = [("nominal", checked.fine)]
    if checked.others:
        named = [("slow", checked.others[0]), ("nominal", checked.fine), ("fast", checked.others[1])]
    return tuple(OrbitSummary(name=n, zmp_start=float(a.return_map.dynamics.zmp[0]),
                              zmp_end=float(a.return_map.dynamics.zmp[-1]), speed=a.speed, period=a.step_duration,
                              eigenvalue=a.eigenvalue, cost=effort_per_metre(a.return_map, a.step_length),
                              admissible=a.admissible) for n, a in named)


# -- requests and the design -----------------------------------------------------------------------
def check_zmp_request(biped: Biped, st: DesignSettings) -> None:
    """Raise `DesignError` if a fixed ZMP end point, or the requested travel, does not fit on the sole
    within the margin (the bounds the optimiser would otherwise be given empty)."""
    d = biped.description
    lo, hi = _zmp_range(biped, st)
    for name, value in (("zmp_start", st.zmp_start), ("zmp_end", st.zmp_end)):
        if value is not None and not lo <= value <= hi:
            raise DesignError(f"{name} = {value} m is off the sole: it must lie in [{lo:.4g}, {hi:.4g}] m "
                              f"(heel {d.heel_x} m, toe {d.toe_x} m, margin {st.zmp_margin} m)", setting=name,
                              value=value)
    start = st.zmp_start if st.zmp_start is not None else lo
    end = st.zmp_end if st.zmp_end is not None else hi
    if end - start < st.zmp_travel_min:
        if st.zmp_travel_min > 0.0:
            raise DesignError(f"a ZMP travel of {st.zmp_travel_min} m does not fit between {start:.4g} and "
                              f"{end:.4g} m on the sole", setting="zmp_travel_min", value=st.zmp_travel_min)
        setting = "zmp_end" if st.zmp_end is not None else "zmp_start"  # one of them is given: lo < hi
        raise DesignError(f"l_d(1) = {end:.4g} m lies behind l_d(0) = {start:.4g} m: the ZMP path must run "
                          "forward", setting=setting, value=getattr(st, setting))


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


def design_gait(biped: Biped, settings: DesignSettings, *, warm_start: Gait | None = None,
                progress: Callable[[DesignProgress], None] | None = None) -> DesignResult:
    """Optimise a gait of the requested step length [m] or speed [m/s] (docs/design.md).

    The multi-start search: `settings.starts` starts drawn from `settings.seed` (`start_points`), each
    solved by SLSQP with exact gradients to `settings.tolerance` on `settings.workers` processes; the
    best feasible end point (least objective, ties to the lower start) is polished to
    `settings.polish_tolerance`, re-analysed on `settings.fine_samples` uniform points, and re-solved on
    denser grids while a constraint fails between the nodes (up to `settings.refinements` times).

    Args:
        biped: the robot.
        settings: the request (step length or speed, degree, side, objective), its bounds and the
            optimiser's budget.
        warm_start: one start, from this gait, instead of the drawn ones.
        progress: called after every start and every polish iteration, iterations counted throughout.

    Returns:
        The gait with its fine-grid analysis, cost, objective value, margins, every start's outcome and
        the optimiser's counts; a gait that misses a constraint is returned too, with `feasible` False.

    Raises:
        DesignError: the request cannot be served (it names the setting).
        DesignFailure: the optimiser's gait cannot be analysed.
    """
    check_design_request(biped, settings)
    with single_blas_thread():
        return _design(biped, settings, warm_start, progress)


def _speed_range_start(biped: Biped, param: Parametrisation, st: DesignSettings, x: np.ndarray) -> np.ndarray:
    """The speed-range search's start from a torque-optimal design x: its joint path with, as slow and
    fast ZMP paths, the slowest and the fastest of a grid of linear ZMP paths (START_RANGE_SPACING_M
    apart over the sole) whose orbits meet every constraint on that joint path."""
    prob = _Problem(biped, param, st, _denominator_sign(biped, param, st, x))
    x = prob.extend(x)
    lo, hi = _zmp_range(biped, st)
    ends = np.arange(lo, hi + 0.5 * START_RANGE_SPACING_M, START_RANGE_SPACING_M)
    paths = [(a, b) for a in ends for b in ends if b - a >= st.zmp_travel_min - 1e-12]
    _, ranked = prob.evaluate(x, jacobian=False, screen=paths, screen_nominal=False)
    ok = [i for i, r in enumerate(ranked) if r[0] <= FEASIBILITY_TOL and math.isfinite(r[2])]
    if len(ok) < 2:
        return x
    slow = min(ok, key=lambda i: (ranked[i][2], i))
    fast = max(ok, key=lambda i: (ranked[i][2], -i))
    kx, n = param.kappa_index, param.size
    x[kx + 1], x[kx + 2] = paths[slow][0] / ZMP_UNIT_M, paths[slow][1] / ZMP_UNIT_M
    x[n], x[n + 1] = paths[fast][0] / ZMP_UNIT_M, paths[fast][1] / ZMP_UNIT_M
    return x


def _design(biped: Biped, st: DesignSettings, warm_start: Gait | None,
            progress: Callable[[DesignProgress], None] | None) -> DesignResult:
    t0 = time.perf_counter()
    param = _parametrisation(st)
    if st.objective == "speed-range":
        # the widest span starts from the torque-optimal joint path with its slowest and fastest
        # admissible ZMP paths: from the drawn starts, three orbits at once rarely become feasible
        torque = _design(biped, replace(st, objective="torque"), warm_start, progress)
        outcomes, iterations, evaluations = list(torque.starts), torque.iterations, torque.evaluations
        x0 = _speed_range_start(biped, param, st, torque.x)
        best = run_start(biped, st, x0, torque.best_start, choose_zmp=False, abandon=False)
        iterations += best.iterations
        evaluations += best.evaluations
    else:
        if warm_start is not None:
            bounds = np.array(_rotation_bounds(biped, param, st) if st.foot_rotation else _bounds(biped, param, st))
            x0 = param.from_gait(biped, warm_start, st.side)
            if not np.all(np.isfinite(x0)):  # e.g. a path at rest at s = 1: κ = 0/0
                raise DesignError(f"the gait of {warm_start.source or 'the warm start'} gives no start: "
                                  f"{int(np.sum(~np.isfinite(x0)))} of its {x0.size} design variables are not "
                                  "finite (does its joint path move at s = 1?)", setting="warm_start",
                                  value=warm_start.source)
            starts = [np.clip(x0, bounds[:, 0], bounds[:, 1])]
        elif st.foot_rotation:
            starts = rotation_start_points(biped, param, st)
        else:
            starts = start_points(biped, param, st)
        outcomes = _run_starts(biped, st, starts, progress, t0, choose_zmp=warm_start is None)
        best = _best(outcomes)
        iterations, evaluations = sum(o.iterations for o in outcomes), sum(o.evaluations for o in outcomes)
    return _polish(biped, st, param, best, outcomes, iterations, evaluations, progress, t0)


def _polish(biped: Biped, st: DesignSettings, param: Parametrisation, best: StartOutcome,
            outcomes: list[StartOutcome], iterations: int, evaluations: int,
            progress: Callable[[DesignProgress], None] | None, t0: float) -> DesignResult:
    """The best start's end point polished (SLSQP to `polish_tolerance`, then `kkt_polish`), checked on
    the fine grid and re-solved on denser grids while a constraint fails there."""
    prob = _problem(biped, param, st, best.x, between_samples=True)
    iterates = _Iterates(prob, best.x, progress, t0, count=iterations)
    x = prob.extend(best.x) if len(best.x) < prob.size else best.x
    polish = None
    for round_ in range(st.refinements + 1):
        x, res = _solve_with_restarts(prob, x, st.polish_tolerance, iterates)
        # SLSQP's ftol also ends a solve that converged to round-off as a failed line search: the
        # polish takes any near-feasible end point with multipliers, and keeps its result only if
        # it satisfies the KKT conditions better
        usable = res.get("multipliers") is not None and prob.violation(prob.value(x)) <= KKT_START_VIOLATION
        polish = kkt_polish(prob, x, np.asarray(res.multipliers)) if usable else None
        x = polish.x if polish is not None else x
        checked = (_rotation_fine_check if st.foot_rotation else _fine_check)(biped, prob, x, str(res.message))
        if all(c.holds for c in checked.report) or round_ == st.refinements:
            break
        evaluations += prob.evaluations
        prob = prob.refined()
        prob.evaluations = 0
        iterates.prob, iterates.best_key = prob, (math.inf, math.inf)
    evaluations += prob.evaluations
    fine = checked.fine
    cost = fine.cost if st.foot_rotation else effort_per_metre(fine.return_map, fine.step_length)
    return DesignResult(gait=checked.gait, analysis=fine, cost=cost, iterations=iterates.count,
                        evaluations=evaluations, wall_time=time.perf_counter() - t0, success=bool(res.success),
                        message=str(res.message), constraints=checked.report, x=x, settings=st,
                        objective_value=_objective_value(st, checked, cost), starts=tuple(outcomes),
                        best_start=best.index, orbits=_orbit_summaries(st, checked), polish=polish)


# -- foot rotation: the parametrisation ------------------------------------------------------------
#: Foot rotation (`DesignSettings.foot_rotation`, docs/design.md "Foot rotation"): bounds of the
#: rotation's start s_r [-], of the stance foot's pitch at the landing θ_d(1) [rad] and of its rate
#: θ_d'(1) [rad per unit s]; the starts begin from ROTATION_GUESS (s_r, θ_d(1), θ_d'(1)) [-, rad, rad].
ROTATION_START_BOUNDS = (0.4, 0.9)
ROTATION_PITCH_BOUNDS_RAD = (0.0, 0.6)
ROTATION_RATE_BOUNDS = (0.0, 6.0)
ROTATION_GUESS = (0.8, 0.04, 0.4)
#: The heel rises through the whole rotation phase: θ_d(σ) / σ² (linear in σ for the cubic θ_d) is at
#: least this on (0, 1 - s_r] [rad] (at its two ends, its extrema).
ROTATION_CURVATURE_MIN_RAD = 0.2
#: The rotation starts screened per start (`_rotation_start`) [-].
START_ROTATION_STARTS = (0.7, 0.8, 0.9)


def rotation_coefficients(theta1, rate1, sigma1):
    """(b₃, b₂) of the cubic θ_d(σ) = b₃ σ³ + b₂ σ² with θ_d(σ₁) = θ₁ and θ_d'(σ₁) = θ₁' (σ₁ = 1 - s_r):
    b₂ = (3 θ₁ - θ₁' σ₁) / σ₁², b₃ = (θ₁' σ₁ - 2 θ₁) / σ₁³ (floats or `Tangent`s)."""
    b3 = (rate1 * sigma1 - 2.0 * theta1) / (sigma1 * sigma1 * sigma1)
    return b3, (3.0 * theta1 - rate1 * sigma1) / (sigma1 * sigma1)


@dataclass(frozen=True)
class RotationPathValues(PathValues):
    """`PathValues` of a rotation gait, with the rotation's start s_r, the foot's pitch θ_d(1) and rate
    θ_d'(1) at the landing, and `end_jacobian` (7 x width): ∂(θ_d(1), q₁)/∂x."""

    rotation_start: Tangent = field(default_factory=lambda: Tangent(0.0))
    theta1: Tangent = field(default_factory=lambda: Tangent(0.0))
    rate1: Tangent = field(default_factory=lambda: Tangent(0.0))
    end_jacobian: np.ndarray | None = None


@dataclass(frozen=True)
class RotationParametrisation(Parametrisation):
    """Decision vector x ↔ rotation gait (format version 2): the `Parametrisation` of q_d with the
    landing on the toe, the ZMP path's end (the toe, at s_r) dropped and the rotation added.

    x = [landing posture at s = 1 (stance knee, swing knee, world torso pitch), q_d(s_j) at the d-3
    interior s_j, q_d'(1), κ, l_d(0)/ZMP_UNIT_M, s_r, θ_d(1), θ_d'(1)] (+ L in speed mode). The posture
    at s = 1 stands the stance foot on its toe edge at pitch θ_d(1) with the swing sole flat on the
    ground at x = L (`toe_landing_posture`); q_d'(0) = κ Δ(θ_d(1), q₁) (θ_d'(1), q_d'(1)), Δ the impact on
    the toe (`derivatives.toe_impact_terms`); θ_d is the cubic in σ = s - s_r with those end values
    (`rotation_coefficients`), zero with zero slope at s_r.
    """

    @property
    def size(self) -> int:
        """Length of x."""
        return 3 + 6 * (1 + self.n_interior) + 5 + int(self.free_length)

    @property
    def rotation_index(self) -> int:
        """Index of s_r in x (θ_d(1), θ_d'(1) follow)."""
        return self.kappa_index + 2

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """As `Parametrisation.split`; the ZMP path's end is the robot's toe, not in x (nan here)."""
        k = self.n_interior
        kx = self.kappa_index
        return (x[:3], x[3:3 + 6 * k].reshape(k, 6), x[3 + 6 * k:kx], float(x[kx]), float(x[kx + 1]) * ZMP_UNIT_M,
                math.nan)

    def rotation(self, x: np.ndarray) -> tuple[float, float, float]:
        """(s_r, θ_d(1), θ_d'(1)) of x."""
        r = self.rotation_index
        return float(x[r]), float(x[r + 1]), float(x[r + 2])

    def values(self, biped: Biped, chain: PlanarChain, x: np.ndarray, side: str, width: int | None = None,
               jacobian: bool = True) -> RotationPathValues:
        """The interpolation values of q_d, the landing on the toe and the rotation, with Jacobians in the
        first `width` decision variables (none with `jacobian` False)."""
        width = len(x) if width is None else width
        landing, qi, dq1, kappa, _, _ = self.split(x)
        s_r, th1, rate1 = self.rotation(x)
        L = self.length(x)
        lp = toe_landing_posture(chain, (landing[0], landing[1]), landing[2], th1, L, biped.description.toe_x)
        q1 = lp.q
        kx, ri = self.kappa_index, self.rotation_index
        if jacobian:
            E = np.eye(width)[:self.size]
            Jq1 = lp.jacobian[:, :3] @ E[:3] + np.outer(lp.jacobian[:, 4], E[ri + 1])
            if self.free_length:
                Jq1 = Jq1 + np.outer(lp.jacobian[:, 3], E[self.size - 1])
            J_dq1, J_kappa, J_qi = E[kx - 6:kx], E[kx], E[3:kx - 6].reshape(self.n_interior, 6, width)
            J_L = E[self.size - 1] if self.free_length else np.zeros(width)
            J_sr, J_th, J_rate = E[ri], E[ri + 1], E[ri + 2]
            end = np.vstack([J_th, Jq1])
        else:
            Jq1 = J_dq1 = J_kappa = J_qi = J_L = J_sr = J_th = J_rate = end = None
        imp = toe_impact_terms(biped, side, th1, q1, chain)
        q1_t, dq1_t, kappa_t = Tangent(q1, Jq1), Tangent(dq1, J_dq1), Tangent(kappa, J_kappa)
        th_t, rate_t = Tangent(th1, J_th), Tangent(rate1, J_rate)
        Delta = Tangent(imp.Delta, None if end is None else np.einsum("abk,kx->abx", imp.d_Delta, end))
        dq0 = kappa_t * matvec(Delta, concatenate([rate_t, dq1_t]))
        swapped = Tangent(SWAP @ q1, None if Jq1 is None else SWAP @ Jq1)
        rows = [swapped, dq0] + [Tangent(qi[j], None if J_qi is None else J_qi[j]) for j in range(self.n_interior)]
        rows += [q1_t, dq1_t]
        return RotationPathValues(values=stack(rows), q1=q1_t, dq1=dq1_t, kappa=kappa_t, length=Tangent(L, J_L),
                                  impact=imp, q1_jacobian=Jq1, landing=lp, rotation_start=Tangent(s_r, J_sr),
                                  theta1=th_t, rate1=rate_t, end_jacobian=end)

    def gait(self, biped: Biped, x: np.ndarray, side: str, description: str = "",
             chain: PlanarChain | None = None) -> tuple[Gait, float]:
        """The rotation gait for x (version 2: l_d to the toe at s_r, θ_d from s_r) and κ."""
        chain = chain or PlanarChain.of(biped, side)
        pv = self.values(biped, chain, x, side, jacobian=False)
        _, _, _, kappa, l0, _ = self.split(x)
        s_r, th1, rate1 = self.rotation(x)
        b3, b2 = rotation_coefficients(th1, rate1, 1.0 - s_r)
        coefficients = (self.interp_inverse @ pv.values.value).T
        return Gait(coefficients=coefficients, zmp_start=l0, zmp_end=biped.description.toe_x, description=description,
                    foot_rotation=FootRotation(s_r, (float(b3), float(b2))), version=2), kappa

    def from_gait(self, biped: Biped, gait: Gait, side: str) -> np.ndarray:
        """Decision vector of a gait: of a rotation gait, its own rotation; of a flat-foot gait, its joint
        path with the rotation ROTATION_GUESS (its landing then moves onto the toe)."""
        q1, dq1, _ = gait.path(1.0)
        _, dq0, _ = gait.path(0.0)
        qi = [gait.path(s)[0] for s in interior_points(self.degree)]
        chain = PlanarChain.of(biped, side)
        if gait.foot_rotation is None:
            s_r, th1, rate1 = ROTATION_GUESS
            u = analysis.impact_map(biped, side, q1).Delta @ dq1
        else:
            s_r = gait.foot_rotation.start
            th1, rate1, _ = (float(v) for v in gait.foot_rotation.pitch(1.0))
            u = toe_impact_terms(biped, side, th1, q1, chain).Delta @ np.r_[rate1, dq1]
        kappa = _kappa_fit(dq0, u)
        torso = chain.torso_row() @ q1 + chain.torso_offset + (th1 if gait.foot_rotation is not None else 0.0)
        x = np.concatenate([[q1[1], q1[4], torso], *qi, dq1, [kappa, gait.zmp_start / ZMP_UNIT_M, s_r, th1, rate1]])
        if self.free_length:
            pose = chain.poses(q1).pose[0]
            length = pose[0] if gait.foot_rotation is None else _world_sole_x(pose, th1, biped.description.toe_x)
            x = np.append(x, length)
        return x


def _world_sole_x(pose: np.ndarray, theta: float, toe_x: float) -> float:
    """World x of a sole at `pose` relative to a stance sole pitched θ about its toe edge at toe_x."""
    return float(toe_x + math.cos(theta) * (pose[0] - toe_x) + math.sin(theta) * pose[1])



# -- foot rotation: the evaluation -----------------------------------------------------------------
def _path_at(coefficients: Tangent, s: Tangent, degree: int) -> tuple[Tangent, Tangent, Tangent]:
    """q_d, q_d', q_d'' (N x 6) at points s (N) that move with x: ∂q⁽ᵏ⁾(s)/∂x = P_k(s) ∂C/∂x +
    q⁽ᵏ⁺¹⁾(s) ∂s/∂x, C the coefficients ((d+1) x 6, highest power first)."""
    C = coefficients
    P = [_powers(degree, s.value, k) for k in range(4)]
    out = []
    for k in range(3):
        value = P[k] @ C.value
        if C.jac is None and s.jac is None:
            out.append(Tangent(value))
            continue
        jac = np.einsum("np,pjx->njx", P[k], C.jac) if C.jac is not None else 0.0
        if s.jac is not None:
            jac = jac + (P[k + 1] @ C.value)[:, :, None] * s.jac[:, None, :]
        out.append(Tangent(value, jac))
    return out[0], out[1], out[2]


def _pitch_path(pv: RotationPathValues, u: np.ndarray) -> tuple[Tangent, Tangent, Tangent]:
    """θ_d, θ_d', θ_d'' (per unit s) at s = s_r + (1 - s_r) u: with σ₁ = 1 - s_r, θ_d = a u² + b u³,
    a = 3 θ₁ - θ₁' σ₁ = b₂ σ₁², b = θ₁' σ₁ - 2 θ₁ = b₃ σ₁³ (`rotation_coefficients`)."""
    sigma1 = 1.0 - pv.rotation_start
    a = 3.0 * pv.theta1 - pv.rate1 * sigma1
    b = pv.rate1 * sigma1 - 2.0 * pv.theta1
    th = a * u ** 2 + b * u ** 3
    dth = (a * (2.0 * u) + b * (3.0 * u ** 2)) / sigma1
    ddth = (2.0 * a + b * (6.0 * u)) / (sigma1 * sigma1)
    return th, dth, ddth


def _hstack(a: Tangent, b: Tangent) -> Tangent:
    """(N,) and (N, k) Tangents side by side: (N, k + 1)."""
    value = np.column_stack([a.value, b.value])
    if a.jac is None and b.jac is None:
        return Tangent(value)
    n = (a.jac if a.jac is not None else b.jac).shape[-1]
    ja = a.jac if a.jac is not None else np.zeros(a.value.shape + (n,))
    jb = b.jac if b.jac is not None else np.zeros(b.value.shape + (n,))
    return Tangent(value, np.concatenate([ja[:, None, :], jb], axis=1))


def _phase_map(alpha: Tangent, beta: Tangent, grid: analysis.SpectralGrid, length: Tangent
               ) -> tuple[Tangent, Tangent]:
    """A(u) = ∫ 2α ds and I(u) = ∫ 2β e^{-A} ds at a phase's nodes s = start + length u (the grid's
    cumulative rule scaled by the phase's length)."""
    A = (2.0 * alpha).left(grid.cumulative) * length
    I = (2.0 * beta * (-A).exp()).left(grid.cumulative) * length
    return A, I


class _RotationProblem(_Problem):
    """The design problem of a rotation gait (`RotationParametrisation`; objective torque): the flat
    phase on [0, s_r] with the ZMP row (l_d from l_d(0) to the toe), the rotation phase on [s_r, 1] with
    the pivot row of the toe model (`derivatives.toe_path_terms`), each on its own Chebyshev nodes
    (which move with s_r), the two-phase return map w⁻ ↦ λ w⁻ + Ψ, λ = δ² Φ₁ Φ₂, and every constraint of
    both phases and of the impact on the toe (`_rotation_margins`), with exact Jacobians."""

    def refined(self) -> "_RotationProblem":
        out = _RotationProblem(self.biped, self.param, self.st, self.den_sign, self.nodes + REFINE_NODES_ADDED,
                               2 * self.kinematic_samples - 1, self.between_samples)
        out.evaluations = self.evaluations
        return out

    def bounds(self) -> list[tuple[float, float]]:
        return _rotation_bounds(self.biped, self.param, self.st)

    def extend(self, x: np.ndarray) -> np.ndarray:
        b = np.array(self.bounds())
        return np.clip(np.asarray(x, dtype=float)[:self.size], b[:, 0], b[:, 1])

    def evaluate(self, x: np.ndarray, jacobian: bool = True, screen=None,
                 screen_nominal: bool = True) -> tuple[Tangent, Evaluation]:
        self.evaluations += 1
        st, biped, grids = self.st, self.biped, self.grids
        grid, u = grids.spectral, grids.spectral.s
        param = self.param
        pv = param.values(biped, self.chain, x, st.side, width=self.size, jacobian=jacobian)
        C = pv.values.left(param.interp_inverse)
        s_r = pv.rotation_start
        sigma1 = 1.0 - s_r
        toe_x = biped.description.toe_x
        kx = param.kappa_index
        z0 = Tangent(x[kx + 1] * ZMP_UNIT_M, None if not jacobian else ZMP_UNIT_M * np.eye(self.size)[kx + 1])
        # flat phase: its nodes s = s_r u, l_d = l_d(0) (1 - u) + toe u there (s_r drops out)
        q, dq, ddq = _path_at(C, s_r * u, param.degree)
        l = z0 * (1.0 - u) + toe_x * u
        terms = path_terms(biped, st.side, q.value, dq.value, ddq.value, l.value)
        alpha1, beta1, den1, fw1, f01 = (_chain_rule(terms, n, q, dq, ddq, l)
                                         for n in ("alpha", "beta", "denominator", "f_w", "f_0"))
        # rotation phase: s = s_r + σ₁ u on the 7-D path (θ_d, q_d)
        q2, dq2, ddq2 = _path_at(C, s_r + sigma1 * u, param.degree)
        th, dth, ddth = _pitch_path(pv, u)
        Q, dQ, ddQ = _hstack(th, q2), _hstack(dth, dq2), _hstack(ddth, ddq2)
        terms2 = toe_path_terms(biped, st.side, Q.value, dQ.value, ddQ.value)
        zero = Tangent(np.zeros(len(u)))
        alpha2, beta2, den2, fw2, f02 = (_chain_rule(terms2, n, Q, dQ, ddQ, zero)
                                         for n in ("alpha", "beta", "denominator", "f_w", "f_0"))
        A1, I1 = _phase_map(alpha1, beta1, grid, s_r)
        A2, I2 = _phase_map(alpha2, beta2, grid, sigma1)
        Phi1, Phi2 = A1[-1].exp(), A2[-1].exp()
        delta = 1.0 / pv.kappa
        lam = delta * delta * Phi1 * Phi2
        Psi = Phi2 * (Phi1 * I1[-1] + I2[-1])
        w_star = Psi / (1.0 - lam).maximum(_ONE_MINUS_LAMBDA_FLOOR)
        w0 = delta * delta * w_star
        w1 = A1.exp() * (I1 + w0)
        wr = w1[-1]
        w2 = A2.exp() * (I2 + wr)
        L = pv.length
        weights = grid.weights[None, :]

        def phase_effort(w: Tangent, f_w: Tangent, f_0: Tangent) -> tuple[Tangent, Tangent]:
            tau = f_w[:, 3:] * w[:, None] + f_0[:, 3:]
            return ((tau * tau).sum(-1) / w.maximum(_W_FLOOR).sqrt()).left(weights)[0], \
                (1.0 / w.maximum(_W_FLOOR).sqrt()).left(weights)[0]

        e1, t1 = phase_effort(w1, fw1, f01)
        e2, t2 = phase_effort(w2, fw2, f02)
        cost = (s_r * e1 + sigma1 * e2) / L
        duration = s_r * t1 + sigma1 * t2
        # the orbit along both phases: nodes, and in the polish interpolated samples between them and
        # each constraint at its least point (`_minima_margins`, per phase)
        ws, fws, f0s = [w1, w2], [fw1, fw2], [f01, f02]
        extra: dict[str, Tangent] = {}
        if grids.sample_map is not None:
            E = grids.sample_map
            for A, I, start, f_w, f_0 in ((A1, I1, w0, fw1, f01), (A2, I2, wr, fw2, f02)):
                ws.append(A.left(E).exp() * (I.left(E) + start))
                fws.append(f_w.left(E))
                f0s.append(f_0.left(E))
                for name, m in _minima_margins(st, grid, A, I, start, f_w, f_0).items():
                    extra[name] = concatenate([extra[name], m]) if name in extra else m
        w_all = concatenate(ws)
        f_w_all, f_0_all = fws[0], f0s[0]
        for a, b in zip(fws[1:], f0s[1:], strict=True):
            f_w_all, f_0_all = _stack_rows(f_w_all, a), _stack_rows(f_0_all, b)
        wn = w_all[:, None]
        tau_all = f_w_all[:, 3:] * wn + f_0_all[:, 3:]
        wrench = f_w_all[:, :3] * wn + f_0_all[:, :3]
        imp, end = pv.impact, pv.end_jacobian

        def at_end(value: np.ndarray, d: np.ndarray) -> Tangent:
            return Tangent(value, None if end is None else np.einsum("abk,kx->abx", d, end))

        dQ1 = concatenate([pv.rate1, pv.dq1])
        orbit = OrbitData(w=w_all, den=concatenate([den1, den2]), tau=tau_all, R_x=wrench[:, 0], R_z=wrench[:, 1],
                          w_star=w_star, eigenvalue=lam, duration=duration, cost=cost,
                          impulse=matvec(at_end(imp.impulse, imp.d_impulse), dQ1),
                          old_rate=matvec(at_end(imp.old_stance_rate, imp.d_old_stance_rate), dQ1),
                          land_rate=matvec(at_end(imp.landing_rate, imp.d_landing_rate), dQ1),
                          land_pose=Tangent(np.zeros(3)), zmp_start=z0, zmp_end=Tangent(toe_x), length=L,
                          extra=extra)
        margins = _rotation_path_margins(biped, st, self.chain, grids, pv, C, param.interp_inverse)
        for name, m in _rotation_orbit_margins(biped, st, orbit, pv.theta1, self.den_sign).items():
            margins[name] = concatenate([margins[name], m]) if name in margins else m
        I_all = concatenate([I1, I2])
        ev = Evaluation(orbits=(orbit,), path=None, I=I_all, w0=w0, margins=margins)
        if not self.eq_names and not self.ineq_names:
            self.eq_names = [n for n in margins if _FAMILIES[n].equality and n not in _BY_CONSTRUCTION]
            self.ineq_names = [n for n in margins if not _FAMILIES[n].equality and n not in _AS_BOUNDS]
            self._n_eq = sum(margins[n].value.size for n in self.eq_names)
        return (orbit.cost / COST_SCALE).log(), ev


def _rotation_bounds(biped: Biped, param: RotationParametrisation, st: DesignSettings) -> list[tuple[float, float]]:
    """SLSQP's bounds on a rotation gait's x: the flat designer's, without the ZMP path's end, with the
    rotation's (ROTATION_*_BOUNDS)."""
    flat = _bounds(biped, param, st)
    kx = param.kappa_index
    s_r = ROTATION_START_BOUNDS if st.rotation_start is None else (st.rotation_start, st.rotation_start)
    pitch = (max(ROTATION_PITCH_BOUNDS_RAD[0], st.rotation_pitch_min), ROTATION_PITCH_BOUNDS_RAD[1])
    out = flat[:kx + 2] + [s_r, pitch, ROTATION_RATE_BOUNDS]
    return out + ([STEP_LENGTH_BOUNDS_M] if param.free_length else [])


def _rotation_kinematics(biped: Biped, st: DesignSettings, chain: PlanarChain, coefficients: np.ndarray,
                         rotation: tuple[float, float, float], s: np.ndarray) -> np.ndarray:
    """The kinematic margins of a rotation gait at points s, values only (points x 4): the swing heel's and
    toe's clearance above the required shape, and the torso's world pitch within its bound, above and
    below (`_rotation_path_margins` on plain arrays)."""
    s_r, th1, rate1 = rotation
    q = _powers(coefficients.shape[0] - 1, s, 0) @ coefficients
    pose = chain.poses(q).pose
    b3, b2 = rotation_coefficients(th1, rate1, 1.0 - s_r)
    sigma = np.maximum(s - s_r, 0.0)
    th = b2 * sigma ** 2 + b3 * sigma ** 3
    d = biped.description
    _, z, pitch = (v.value for v in _world_poses(Tangent(pose), Tangent(th), d.toe_x))
    shape = st.clearance * (4 * s * (1 - s)) ** 2
    torso = q @ chain.torso_row() + chain.torso_offset + th
    return np.column_stack([z - np.sin(pitch) * d.heel_x - shape, z - np.sin(pitch) * d.toe_x - shape,
                            st.torso_pitch_max - torso, st.torso_pitch_max + torso])


def _rotation_kinematic_minima(biped: Biped, st: DesignSettings, chain: PlanarChain, pv: RotationPathValues,
                               coefficients: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Where each kinematic margin of `_rotation_kinematics` is least inside the step (4 points), from the
    samples s refined by successive parabolas (`_refine_minima`); as constants, by the envelope theorem."""
    inner = np.sort(s[(s > 1e-9) & (s < 1 - 1e-9)])
    rotation = (float(pv.rotation_start.value), float(pv.theta1.value), float(pv.rate1.value))

    def at(points: np.ndarray) -> np.ndarray:
        return _rotation_kinematics(biped, st, chain, coefficients, rotation, points)

    return _refine_minima(inner, at(inner), at)


def _world_poses(pose: Tangent, theta: Tangent, toe_x: float) -> tuple[Tangent, Tangent, Tangent]:
    """World (x, z, pitch) of sole poses `pose` (M x 3) relative to a stance sole pitched θ (M) about its
    toe edge at toe_x: t + R(θ)(p - t), pitch + θ."""
    dx, dz = pose[:, 0] - toe_x, pose[:, 1]
    c, s = theta.cos(), theta.sin()
    return toe_x + c * dx + s * dz, -s * dx + c * dz, pose[:, 2] + theta


def _rotation_path_margins(biped: Biped, st: DesignSettings, chain: PlanarChain, grids: "_Grids",
                           pv: RotationPathValues, C: Tangent, interp_inverse: np.ndarray) -> dict[str, Tangent]:
    """The kinematic constraints of a rotation gait as margins: the swing heel's and toe's clearance and
    the torso's world pitch on the kinematic samples (the stance foot pitched θ_d(s) after s_r), the
    joints and knees at their polynomials' extrema, the landing (by construction), its reach, the heel
    rising through the rotation and the parametrisation's bounds."""
    s = grids.kinematic_s
    kmap = grids.kinematic_map
    m = len(s)
    if grids.sample_map is not None:
        # the polish: each kinematic margin also at its own least point between the samples (that point
        # bounds only its function: the others' gradients there are not the envelope theorem's)
        extra = _rotation_kinematic_minima(biped, st, chain, pv, C.value, s)
        s = np.concatenate([s, extra])
        kmap = np.vstack([kmap, _powers(C.shape[0] - 1, extra, 0) @ interp_inverse])
    qk = pv.values.left(kmap)
    poses = chain.poses(qk.value)
    pose = Tangent(poses.pose, None if qk.jac is None else np.einsum("mrk,mkx->mrx", poses.jacobian, qk.jac))
    sigma1 = 1.0 - pv.rotation_start
    a = 3.0 * pv.theta1 - pv.rate1 * sigma1
    b = pv.rate1 * sigma1 - 2.0 * pv.theta1
    uk = (s - pv.rotation_start) / sigma1
    after = (uk.value > 0.0).astype(float)  # θ_d = 0 before s_r, where it is C¹ with zero slope
    th = (a * uk * uk + b * uk * uk * uk) * after
    d = biped.description
    _, z, pitch = _world_poses(pose, th, d.toe_x)
    inner = np.flatnonzero((s[:m] > 1e-9) & (s[:m] < 1 - 1e-9))
    own = np.arange(m, len(s))  # the least points of heel, toe, torso from above and from below
    heel_at, toe_at = np.append(inner, own[:1]), np.append(inner, own[1:2])
    upper_at, lower_at = np.append(np.arange(m), own[2:3]), np.append(np.arange(m), own[3:4])
    shape = st.clearance * (4 * s * (1 - s)) ** 2
    sin = pitch.sin()
    torso = (qk * chain.torso_row()).sum(-1) + chain.torso_offset + th
    lo, hi = _design_limits(biped, st)
    ext = path_extrema(C, chain.torso_row())
    qx = ext[:6]
    n = qx.shape[1]
    knees = concatenate([qx[1], qx[4]])
    lo_f, hi_f = np.repeat(lo, n), np.repeat(hi, n)
    qx = qx.ravel()
    lp = pv.landing
    land_q = chain.poses(pv.q1.value)
    lx, lz, lpitch = _world_poses(Tangent(land_q.pose), Tangent(np.array([pv.theta1.value])), d.toe_x)
    reach = Tangent(lp.height2)
    if pv.q1_jacobian is not None:
        param_width = pv.q1_jacobian.shape[1]
        g = np.zeros(param_width)
        g[:3] = lp.height2_gradient[:3]
        g += lp.height2_gradient[4] * pv.theta1.jac
        if pv.length.jac is not None:
            g += lp.height2_gradient[3] * pv.length.jac
        reach = Tangent(lp.height2, g)
    cmin = ROTATION_CURVATURE_MIN_RAD
    return {
        "landing_pose": concatenate([lx - pv.length.value, lz, lpitch]),
        "landing_reach": concatenate([reach - LANDING_HEIGHT_MIN_M ** 2]),
        "impact_factor": concatenate([pv.kappa - st.kappa_bounds[0], st.kappa_bounds[1] - pv.kappa]),
        "end_velocity": concatenate([VELOCITY_BOUND - pv.dq1, VELOCITY_BOUND + pv.dq1]),
        "heel_clearance": z[heel_at] - sin[heel_at] * d.heel_x - shape[heel_at],
        "toe_clearance": z[toe_at] - sin[toe_at] * d.toe_x - shape[toe_at],
        "knee_bending": knees - st.knee_min,
        "torso_upright": concatenate([st.torso_pitch_max - torso[upper_at], st.torso_pitch_max + torso[lower_at]]),
        "joint_limits": concatenate([qx - lo_f, hi_f - qx]),
        # θ_d / σ² = b₂ + b₃ σ is linear: at least cmin at σ = 0 (b₂) and at σ₁ (θ₁ / σ₁²)
        "heel_rise": concatenate([a / (sigma1 * sigma1) - cmin, pv.theta1 / (sigma1 * sigma1) - cmin]),
    }


def _rotation_orbit_margins(biped: Biped, st: DesignSettings, o: OrbitData, theta1: Tangent,
                            den_sign: float) -> dict[str, Tangent]:
    """The orbit's constraints of a rotation gait as margins: both phases' w, ground or toe reaction,
    friction, torques and eq. 28's or the pivot row's denominator (one sign through s_r, where the two
    rows agree), λ, l_d(0) on the sole and the travel to the toe, the impact on the toe (impulse in the
    cone with its centre of pressure on the landing sole; the old stance toe edge and heel rising), the
    gentle landing of the flat swing sole, and the speed and budget of the request."""
    sdm = o.w_star.maximum(st.w_min).sqrt()
    d = biped.description
    cop_lo, cop_hi = _zmp_range(biped, st)
    # the old stance foot turns about its toe edge: its heel, R(θ₁)(heel_x - toe_x, 0) from it, rises at
    # ż_toe - ω (heel_x - toe_x) cos θ₁
    lift = o.old_rate * sdm
    lift_z = concatenate([lift[1], lift[1] - lift[2] * theta1.cos() * (d.heel_x - d.toe_x)])
    land = o.land_rate * sdm  # the landing sole is flat (world pitch 0) at the impact
    heel_v = (land[0], land[1] - land[2] * d.heel_x)
    toe_v = (land[0], land[1] - land[2] * d.toe_x)
    zmp_on_sole = concatenate([o.zmp_start - cop_lo, cop_hi - o.zmp_start])  # l_d(1) is the toe
    return _orbit_families(st, o, den_sign, zmp_on_sole, cop_lo, cop_hi, lift_z, heel_v, toe_v, True)


# -- foot rotation: the check by the analysis' own routes ------------------------------------------
@dataclass(frozen=True)
class RotationImpact:
    """The impact of a rotation gait on its orbit: the landing impulse (Λ_x, Λ_z, Λ_My) [N·s, N·s, N·m·s],
    its centre of pressure -Λ_My/Λ_z [m], the old stance toe's and heel's vertical speed after it [m/s]
    and the fraction of kinetic energy it takes [-]."""

    impulse: np.ndarray
    impulse_cop: float
    toe_rise: float
    heel_rise: float
    energy_loss: float


@dataclass(frozen=True)
class RotationAnalysis:
    """A rotation gait's orbit and conditions, from the analysis' own routes (not the designer's
    derivatives): `analysis.rotation_return_map` (λ = δ² Φ₁ Φ₂, w*), the flat phase's
    `analysis.path_dynamics` and the rotation phase's `analysis.rotation_dynamics` with
    `model.ToeModel.terms` for the toe reaction and torques, the world kinematics of
    `Biped.toe_configuration`, and the impact by Pinocchio's `impulseDynamics` on the floating model with
    the stance foot on its toe. `samples` (s, w, R_x, R_z, torques, heel and toe clearance, foot pitch)
    are uniform in s; the names of the flat analysis' fields where they mean the same."""

    Phi: float
    Psi: float
    delta: float
    eigenvalue: float
    w_star: float
    sdot_before_impact: float
    sdot_after_impact: float
    step_duration: float
    step_length: float
    speed: float
    cost: float
    min_normal_force: float
    max_friction_ratio: float
    max_torque: float
    min_heel_clearance: float
    min_toe_clearance: float
    slowest_start: float
    impact: RotationImpact
    conditions: tuple[analysis.Condition, ...]
    samples: dict = field(repr=False, default_factory=dict)

    @property
    def failed(self) -> tuple[analysis.Condition, ...]:
        """The conditions that do not hold."""
        return tuple(c for c in self.conditions if not c.holds)

    @property
    def exists(self) -> bool:
        """An orbit exists (every condition before the eigenvalue's), is unique and stable (λ in [0, 1))."""
        return all(c.holds for c in self.conditions[:6])

    @property
    def unique(self) -> bool:
        """The return map is affine: an orbit that exists is unique."""
        return self.exists

    @property
    def stable(self) -> bool:
        """The orbit exists and 0 <= λ < 1."""
        return self.exists and 0.0 <= self.eigenvalue < 1.0

    @property
    def admissible(self) -> bool:
        """Every condition holds."""
        return all(c.holds for c in self.conditions)


def _holds(name: str, value: float, relation: str, bound: float) -> analysis.Condition:
    ok = {"<": value < bound, "<=": value <= bound, ">": value > bound, ">=": value >= bound}[relation]
    return analysis.Condition(name=name, holds=bool(ok) and math.isfinite(value), value=float(value),
                              bound=float(bound), relation=relation)


def _rotation_phase_samples(biped: Biped, gait: Gait, side: str, s: np.ndarray):
    """The rotation phase at s (>= s_r) by `model.ToeModel.terms`: α, β, the pivot row's denominator and
    the toe reaction (R_x, R_z) and torques per unit w and constant (on the path, s̈ = α w + β)."""
    q, dq, ddq = gait.path_grid(s)
    th, dth, ddth = gait.foot_rotation.pitch(s)
    toe = biped.toe_model(side)
    n = len(s)
    alpha, beta, den = np.empty(n), np.empty(n), np.empty(n)
    f_w, f_0 = np.empty((n, 8)), np.empty((n, 8))
    for i in range(n):
        M7, h7, W, w = toe.terms(float(th[i]), q[i], float(dth[i]), dq[i])
        _, hg, _, wg = toe.terms(float(th[i]), q[i], 0.0, np.zeros(6))
        dQ, ddQ = np.r_[dth[i], dq[i]], np.r_[ddth[i], ddq[i]]
        den[i] = M7[0] @ dQ
        alpha[i] = -(M7[0] @ ddQ + h7[0] - hg[0]) / den[i]
        beta[i] = -hg[0] / den[i]
        acc_w, acc_0 = dQ * alpha[i] + ddQ, dQ * beta[i]
        f_w[i] = np.r_[W @ acc_w + w - wg, M7[1:] @ acc_w + h7[1:] - hg[1:]]
        f_0[i] = np.r_[W @ acc_0 + wg, M7[1:] @ acc_0 + hg[1:]]
    return _PivotRows(alpha=alpha, beta=beta, denominator=den), f_w, f_0


@dataclass(frozen=True)
class _PivotRows:
    """α, β and the denominator m₀·Q_d' of the rotation phase's pivot row at some samples."""

    alpha: np.ndarray
    beta: np.ndarray
    denominator: np.ndarray


def analyse_rotation(biped: Biped, gait: Gait, side: str = "left", mu: float = analysis.DEFAULT_MU,
                     nodes: int = analysis.DEFAULT_NODES, samples: int = DEFAULT_FINE_SAMPLES) -> RotationAnalysis:
    """Every condition of a walkable rotation gait (docs/design.md, "Foot rotation"), by the analysis'
    routes (`RotationAnalysis`): position periodicity and impact compatibility on the toe, δ > 0, the
    denominators of both phases one-signed, w* > 0 and w > 0 along the step, 0 <= λ < 1, θ_d > 0 on
    (s_r, 1], the swing sole landing flat in the world, R_z > 0 and friction in both phases (the ground
    under the flat foot, the toe edge in rotation), l_d(0) on the sole, swing clearance inside the step,
    URDF joint and torque limits, and the impact: Λ_z > 0, friction, its centre of pressure on the
    landing sole, the old stance toe and heel rising.

    w(s) on each phase's Chebyshev-Lobatto nodes (`nodes`), interpolated to `samples` uniform points."""
    rotation = gait.foot_rotation
    if rotation is None:
        raise DesignError("the gait has no foot rotation", setting="foot_rotation")
    s_r = rotation.start
    grid = analysis.spectral_grid(nodes)
    d = biped.description
    u = np.linspace(0.0, 1.0, samples)
    flat_nodes = analysis.path_dynamics(biped, gait, side, s_r * grid.s)
    rot_nodes, fw2n, f02n = _rotation_phase_samples(biped, gait, side, s_r + (1.0 - s_r) * grid.s)
    rmap = _two_phase_map(biped, gait, side, grid, flat_nodes, rot_nodes)
    w0 = rmap.delta ** 2 * rmap.w_star
    phases = []
    start, effort_sum, duration, slow = w0, 0.0, 0.0, -math.inf
    i_end1 = 0.0
    for k, (alpha, beta, length) in enumerate(((flat_nodes.alpha, flat_nodes.beta, s_r),
                                               (rot_nodes.alpha, rot_nodes.beta, 1.0 - s_r))):
        A = length * (grid.cumulative @ (2.0 * alpha))
        I = length * (grid.cumulative @ (2.0 * beta * np.exp(-A)))
        w_nodes = np.exp(A) * (start + I)
        tau = (flat_nodes.torques(w_nodes) if k == 0 else fw2n[:, 2:] * w_nodes[:, None] + f02n[:, 2:])
        effort_sum += length * float(grid.weights @ (np.sum(tau * tau, axis=1) / np.sqrt(w_nodes)))
        duration += length * float(grid.weights @ (1.0 / np.sqrt(w_nodes)))
        # the slowest w(0) that completes the step: w(0) + I₁ > 0, then Φ₁ (w(0) + I₁(s_r)) + I₂ > 0
        slow = max(slow, float(np.max(-I))) if k == 0 else max(slow, float(np.max(-I / rmap.Phi1 - i_end1)))
        i_end1 = float(I[-1])
        phases.append((A, I, start))
        start = float(w_nodes[-1])
    in_flat = u <= s_r
    s_flat, s_rot = u[in_flat], u[~in_flat]
    flat = analysis.path_dynamics(biped, gait, side, s_flat)
    rot, fw2, f02 = _rotation_phase_samples(biped, gait, side, s_rot)
    w = np.empty(samples)
    for k, (A, I, st0) in enumerate(phases):
        mask = in_flat if k == 0 else ~in_flat
        uu = u[mask] / s_r if k == 0 else (u[mask] - s_r) / (1.0 - s_r)
        w[mask] = np.exp(grid.interpolate(A, uu)) * (st0 + grid.interpolate(I, uu))
    wf, wr = w[in_flat], w[~in_flat]
    wrench = flat.wrench(wf)
    R = np.vstack([wrench[:, :2], fw2[:, :2] * wr[:, None] + f02[:, :2]])
    tau = np.vstack([flat.torques(wf), fw2[:, 2:] * wr[:, None] + f02[:, 2:]])
    th = np.r_[np.zeros(len(s_flat)), rotation.pitch(s_rot)[0]]
    q = gait.path_grid(u)[0]
    poses = np.array([biped.sole_pose(other_side(side), biped.toe_configuration(side, float(t), qi))
                      for t, qi in zip(th, q, strict=True)])
    heel, toe = poses[:, 1] - np.sin(poses[:, 2]) * d.heel_x, poses[:, 1] - np.sin(poses[:, 2]) * d.toe_x
    inner = (u >= analysis.CLEARANCE_INTERIOR[0]) & (u <= analysis.CLEARANCE_INTERIOR[1])
    lo, hi, effort_max = analysis.joint_limits(biped, side)
    with np.errstate(invalid="ignore", divide="ignore"):
        friction = np.abs(R[:, 0]) / R[:, 1]
        zmp_err = float(np.max(np.abs(-wrench[:, 2] / wrench[:, 1] - flat.zmp)))
    den = np.r_[flat_nodes.denominator, rot_nodes.denominator]
    den_sign = float(np.min(den * np.sign(den[0])) / np.max(np.abs(den)))
    imp = _rotation_impact(biped, gait, side, rmap)
    q0, dq0, _ = gait.path(0.0)
    q1 = gait.path(1.0)[0]
    post = rmap.post_impact
    residual = float(np.linalg.norm(post - rmap.delta * dq0) / np.linalg.norm(post))
    sdm = math.sqrt(rmap.w_star) if rmap.w_star > 0 else math.nan
    land = poses[-1]
    th_rot = rotation.pitch(s_rot[s_rot > s_r])[0]
    conds = (
        _holds("position_periodic", float(np.max(np.abs(q0 - swap_roles(q1)))), "<=",
               analysis.POSITION_PERIODICITY_TOL),
        _holds("impact_compatible", residual, "<=", analysis.IMPACT_RESIDUAL_TOL),
        _holds("impact_factor_positive", rmap.delta, ">", 0.0),
        _holds("denominator_keeps_sign", den_sign, ">", 0.0),
        _holds("fixed_point_positive", rmap.w_star, ">", 0.0),
        _holds("w_positive_along_step", float(np.min(w)), ">", 0.0),
        _holds("eigenvalue_in_unit_interval", rmap.eigenvalue, "<", 1.0),
        _holds("eigenvalue_nonnegative", rmap.eigenvalue, ">=", 0.0),
        _holds("heel_up_in_rotation", float(np.min(th_rot)) if th_rot.size else math.nan, ">", 0.0),
        _holds("landing_height", abs(land[1]), "<=", analysis.LANDING_TOL),
        _holds("landing_pitch", abs(land[2]), "<=", analysis.LANDING_TOL),
        _holds("normal_force_positive", float(np.min(R[:, 1])), ">", 0.0),
        _holds("toe_reaction_positive", float(np.min(R[~in_flat, 1])) if (~in_flat).any() else math.nan, ">", 0.0),
        _holds("friction", float(np.max(friction)), "<=", mu),
        _holds("zmp_start_on_sole", gait.zmp_start, ">=", d.heel_x),
        _holds("zmp_tracks_path", zmp_err, "<=", 1e-9),
        _holds("swing_heel_clearance", float(np.min(heel[inner])), ">", 0.0),
        _holds("swing_toe_clearance", float(np.min(toe[inner])), ">", 0.0),
        _holds("swing_foot_above_ground", float(np.min(np.minimum(heel, toe))), ">=", -analysis.LANDING_TOL),
        _holds("joint_limits", float(np.min(np.minimum(q - lo, hi - q))), ">=", 0.0),
        _holds("torque_limits", float(np.min(effort_max - np.abs(tau))), ">=", 0.0),
        _holds("impact_normal_positive", float(imp.impulse[1]), ">", 0.0),
        _holds("impact_friction", abs(float(imp.impulse[0])) / float(imp.impulse[1]), "<=", mu),
        _holds("impact_cop_behind_toe", imp.impulse_cop, "<=", d.toe_x),
        _holds("impact_cop_ahead_of_heel", imp.impulse_cop, ">=", d.heel_x),
        _holds("old_stance_toe_lifts_off", imp.toe_rise, ">", 0.0),
        _holds("old_stance_heel_lifts_off", imp.heel_rise, ">", 0.0),
    )
    length = float(land[0])
    return RotationAnalysis(
        Phi=rmap.Phi1 * rmap.Phi2, Psi=rmap.Psi, delta=rmap.delta, eigenvalue=rmap.eigenvalue, w_star=rmap.w_star,
        sdot_before_impact=sdm, sdot_after_impact=rmap.delta * sdm, step_duration=duration, step_length=length,
        speed=length / duration, cost=effort_sum / length, min_normal_force=float(np.min(R[:, 1])),
        max_friction_ratio=float(np.max(friction)), max_torque=float(np.max(np.abs(tau))),
        min_heel_clearance=float(np.min(heel[inner])), min_toe_clearance=float(np.min(toe[inner])),
        slowest_start=max(slow, 0.0), impact=imp, conditions=conds,
        samples={"s": u, "w": w, "R_x": R[:, 0], "R_z": R[:, 1], "torques": tau, "foot_pitch": th,
                 "heel_clearance": heel, "toe_clearance": toe})


@dataclass(frozen=True)
class _TwoPhaseMap:
    """Φ₁ Φ₂, I₁, I₂, δ, λ, Ψ and w* of a rotation gait (`_two_phase_map`), and the joint velocity after
    the impact per unit ṡ⁻ (new roles)."""

    Phi1: float
    Phi2: float
    delta: float
    eigenvalue: float
    Psi: float
    w_star: float
    post_impact: np.ndarray


def _two_phase_map(biped: Biped, gait: Gait, side: str, grid: analysis.SpectralGrid,
                   flat: analysis.PathDynamics, rot: _PivotRows) -> _TwoPhaseMap:
    """The return map w⁻ ↦ λ w⁻ + Ψ of a rotation gait from both phases' α, β at their nodes
    (s_r times the grid, then s_r + (1 - s_r) times it): w(1) = Φ₂ (Φ₁ (w(0) + I₁) + I₂), λ = δ² Φ₁ Φ₂,
    with δ from eq. 32 on the joint velocities after Pinocchio's `impulseDynamics` on the toe."""
    s_r = gait.foot_rotation.start
    ends = []
    for alpha, beta, length in ((flat.alpha, flat.beta, s_r), (rot.alpha, rot.beta, 1.0 - s_r)):
        A = length * (grid.cumulative @ (2.0 * alpha))
        ends.append((math.exp(A[-1]), float(length * (grid.cumulative @ (2.0 * beta * np.exp(-A)))[-1])))
    (Phi1, I1), (Phi2, I2) = ends
    post = _toe_impact_velocity(biped, gait, side, 1.0)[2]
    dq0 = gait.path(0.0)[1]
    delta = float(dq0 @ post / (dq0 @ dq0))
    lam = delta ** 2 * Phi1 * Phi2
    Psi = Phi2 * (Phi1 * I1 + I2)
    return _TwoPhaseMap(Phi1=Phi1, Phi2=Phi2, delta=delta, eigenvalue=lam, Psi=Psi,
                        w_star=Psi / (1.0 - lam) if lam < 1.0 else math.nan, post_impact=post)


def _toe_impact_velocity(biped: Biped, gait: Gait, side: str, sdot: float):
    """Pinocchio's `impulseDynamics` at the landing of a rotation gait: the floating model with the
    stance foot on its toe at θ_d(1), q̇_f⁻ = T₇ (θ_d'(1), q_d'(1)) ṡ⁻, the landing sole's three
    velocities to zero. Returns (q_f, q̇_f⁻, joint velocity after the impact in the new roles, q̇_f⁺, the
    impulse (Λ_x, Λ_z, Λ_My))."""
    import pinocchio as pin  # only here: the check's independent impact

    q1, dq1, _ = gait.path(1.0)
    th1, dth1, _ = (float(v) for v in gait.foot_rotation.pitch(1.0))
    q_f = biped.toe_configuration(side, th1, q1)
    v_minus = biped.toe_velocity_map(side, q_f) @ np.r_[dth1, dq1] * sdot
    other = other_side(side)
    J2 = biped.sole_jacobian(other, q_f)
    v_plus = np.array(pin.impulseDynamics(biped.model, biped.data, q_f, v_minus, J2, 0.0, 0.0))
    impulse = np.array(biped.data.impulse_c)[:3].copy()
    return q_f, v_minus, v_plus[biped.joint_indices(other)], v_plus, impulse


def _rotation_impact(biped: Biped, gait: Gait, side: str, rmap: _TwoPhaseMap) -> RotationImpact:
    """The impact on the orbit by Pinocchio's `impulseDynamics`: the floating model with the stance foot
    on its toe at θ_d(1), q̇_f⁻ = T₇ (θ_d'(1), q_d'(1)) ṡ⁻*, the landing sole's three velocities to zero."""
    import pinocchio as pin  # only here: the kinetic energy

    q_f, v_minus, _, v_plus, impulse = _toe_impact_velocity(biped, gait, side, math.sqrt(max(rmap.w_star, 0.0)))
    M = pin.crba(biped.model, biped.data, q_f)
    M = np.triu(M) + np.triu(M, 1).T
    pts = biped.foot_points(biped.sole_pose(side, q_f), biped.sole_velocity(side, q_f, v_plus))
    e_minus, e_plus = 0.5 * v_minus @ M @ v_minus, 0.5 * v_plus @ M @ v_plus
    return RotationImpact(impulse=impulse, impulse_cop=float(-impulse[2] / impulse[1]),
                          toe_rise=float(pts.toe_velocity[1]), heel_rise=float(pts.heel_velocity[1]),
                          energy_loss=float(1.0 - e_plus / e_minus))


# -- foot rotation: the search and its check -------------------------------------------------------
def rotation_start_points(biped: Biped, param: RotationParametrisation, settings: DesignSettings,
                          count: int | None = None, seed: int | None = None) -> list[np.ndarray]:
    """The starts of a rotation design: the flat designer's (`start_points`, the same draws for the same
    seed and index) with the rotation ROTATION_GUESS (s_r, θ_d(1) at least the requested minimum,
    θ_d'(1)), which `run_start` screens with `_rotation_start`."""
    st = settings
    flat = Parametrisation.create(param.degree, param.step_length)
    kx = param.kappa_index
    b = np.array(_rotation_bounds(biped, param, st))
    s_r, th1, rate1 = ROTATION_GUESS
    rotation = [st.rotation_start if st.rotation_start is not None else s_r, max(th1, st.rotation_pitch_min), rate1]
    out = []
    for x in start_points(biped, flat, st, count, seed):
        xr = np.concatenate([x[:kx + 2], rotation, x[kx + 3:]])
        out.append(np.clip(xr, b[:, 0], b[:, 1]))
    return out


def _rotation_start(prob: "_RotationProblem", x: np.ndarray) -> np.ndarray:
    """x with the l_d(0) and s_r of its joint path that violate the constraints least (then cost least):
    START_ZMP_STARTS start points over the sole (a fixed one kept) times START_ROTATION_STARTS (a fixed
    s_r kept), as `_start_zmp` for a flat-foot start."""
    st = prob.st
    lo, hi = _zmp_range(prob.biped, st)
    kx, ri = prob.param.kappa_index, prob.param.rotation_index
    starts = [st.zmp_start] if st.zmp_start is not None else list(np.linspace(lo, hi, START_ZMP_STARTS))
    starts = [z for z in starts if prob.biped.description.toe_x - z >= st.zmp_travel_min - 1e-12] or starts
    s_rs = [st.rotation_start] if st.rotation_start is not None else list(START_ROTATION_STARTS)
    ranked = []
    with np.errstate(all="ignore"):
        for z0 in starts:
            for s_r in s_rs:
                xx = np.array(x, copy=True)
                xx[kx + 1], xx[ri] = z0 / ZMP_UNIT_M, s_r
                xx = prob.extend(xx)
                _, ev = prob.evaluate(xx, jacobian=False)
                prob.evaluations -= 1
                viol = 0.0
                for n, m in ev.margins.items():
                    if n in _BY_CONSTRUCTION:
                        continue
                    v = m.value / _FAMILIES[n].scale
                    short = float(np.max(np.abs(v))) if _FAMILIES[n].equality else float(-np.min(np.append(v, 0.0)))
                    viol = max(viol, short)
                cost = float(ev.orbits[0].cost.value)
                ranked.append(((viol if math.isfinite(viol) else math.inf, cost if math.isfinite(cost) else math.inf,
                                len(ranked)), xx))
    return min(ranked, key=lambda r: r[0])[1]


def _analyse_rotation_checked(biped: Biped, gait: Gait, st: DesignSettings, message: str) -> RotationAnalysis:
    try:
        return analyse_rotation(biped, gait, st.side, mu=st.mu, samples=st.fine_samples)
    except (FloatingPointError, ValueError, OverflowError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
        raise DesignFailure(f"the optimiser's rotation gait cannot be analysed ({exc}); optimiser said: {message}",
                            optimizer_message=message, cause=str(exc)) from None


def _rotation_fine_check(biped: Biped, prob: "_RotationProblem", x: np.ndarray, message: str) -> _Checked:
    """The rotation gait of x, its check by the analysis' routes (`analyse_rotation`) on the fine grid,
    and every constraint family's margins on the optimiser's grid and on a fine one (the designer's
    route on analysis.DEFAULT_NODES nodes per phase with the samples between them and each orbit
    constraint at its least point, and `fine_samples` kinematic samples)."""
    st = prob.st
    gait, _ = prob.param.gait(biped, x, st.side, description=st.description, chain=prob.chain)
    fine = _analyse_rotation_checked(biped, gait, st, message)
    fine_prob = _RotationProblem(biped, prob.param, st, prob.den_sign, max(analysis.DEFAULT_NODES, prob.nodes),
                                 max(st.fine_samples, prob.kinematic_samples), between_samples=True)
    with np.errstate(all="ignore"):
        _, coarse = prob.evaluate(x, jacobian=False)
        _, dense = fine_prob.evaluate(x, jacobian=False)
    prob.evaluations -= 1
    out = []
    for name, values in coarse.margins.items():
        fam = _FAMILIES[name]
        cv, fv = values.value, dense.margins[name].value
        if fam.equality:
            cm, fm, active = float(np.max(np.abs(cv))), float(np.max(np.abs(fv))), True
        else:
            cm, fm = float(np.min(cv)), float(np.min(fv))
            active = cm <= ACTIVE_TOL * fam.scale
        out.append(ConstraintReport(name=name, unit=fam.unit, coarse_margin=cm, fine_margin=fm, active=active,
                                    equality=fam.equality, tolerance=FEASIBILITY_TOL * fam.scale))
    return _Checked(gait=gait, fine=fine, others=(), report=tuple(out))


# -- timing ----------------------------------------------------------------------------------------
#: The benchmark's requests: the designer's default request (step length [m]) and a speed request [m/s].
TIMING_STEP_LENGTH_M = 0.4
TIMING_SPEED_MPS = 0.45


def available_workers() -> int:
    """The CPUs this process may run on (the default number of worker processes)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class DesignTiming:
    """Wall times of two design requests with every default (`time_designs`): the default request
    `--step-length 0.4` [s] and `--speed 0.45` [s], each with its cost [N²·m²·s/m] and whether every
    constraint held, on `workers` processes and `starts` starts."""

    design_s: float
    design_cost: float
    design_feasible: bool
    speed_design_s: float
    speed_design_cost: float
    speed_design_feasible: bool
    workers: int
    starts: int


def time_designs(biped: Biped | None = None, workers: int | None = None) -> DesignTiming:
    """Design the benchmark's two requests (TIMING_STEP_LENGTH_M, TIMING_SPEED_MPS) once each, timing
    the wall clock of `design_gait` (the pool's start-up included)."""
    biped = biped or Biped()
    workers = available_workers() if workers is None else workers
    out = {}
    for key, settings in (("design", DesignSettings(step_length=TIMING_STEP_LENGTH_M, workers=workers)),
                          ("speed_design", DesignSettings(speed=TIMING_SPEED_MPS, workers=workers))):
        t = time.perf_counter()
        r = design_gait(biped, settings)
        out[key] = (time.perf_counter() - t, r.cost, r.feasible and r.analysis.admissible)
    return DesignTiming(design_s=out["design"][0], design_cost=out["design"][1], design_feasible=out["design"][2],
                        speed_design_s=out["speed_design"][0], speed_design_cost=out["speed_design"][1],
                        speed_design_feasible=out["speed_design"][2], workers=workers, starts=STARTS)
