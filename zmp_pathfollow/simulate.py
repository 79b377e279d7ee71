"""Hybrid walking simulator: single support by RK4, touchdown located inside the step, impact, leg swap.

The plant and the controller are separate (docs/method.md, "The simulator"). The plant is a `Biped` whose
constrained single-support dynamics M q̈ + h = τ (stance sole a bilateral contact) are integrated;
the controller computes τ and s̈ from the plant's state with its own `Biped`. The integrated state is
x = (q, q̇, s, ṡ) in role order, with

    ẋ = (q̇, M_plant⁻¹ (τ - h_plant), ṡ, s̈),      (τ, s̈) = controller(q, q̇, s, ṡ).

Continuous mode: the controller is evaluated at every RK4 stage. Sampled-data mode (`control_rate`):
τ and s̈ are computed at the control instants and held (zero-order hold) over the control period,
the plant still integrated by RK4 at `dt`; the control clock restarts at each touchdown (the contact
switch triggers the controller). Ground reaction, ZMP and the failure checks are evaluated at the
grid samples from the plant's own wrench at its own q̈.

Routes (`route`): "native" (the default when the C++ extension is built) integrates the same
equations in the native coordinates of the stance models re-rooted at the stance sole
(`StanceModel`): x = (0, 0, 0, y, 0, 0, 0, ẏ, s, ṡ) with y = S q, each grid sample and its RK4 step
in the C++ extension (`native`): one crba and one nonLinearEffects per controller evaluation feed
the law, the ground wrench, the swing sole and, when the plant's model equals the controller's, the
plant's ÿ (the law's commanded ÿ under the continuous law unclipped and unforced, which is M_y⁻¹(τ -
h_y) for that τ; a Cholesky solve otherwise); a plant with other dynamics gets its ÿ from its own
welded stance model's ABA and its wrench from its own terms. Role order only in the log and at
impacts. "reference" is the role-ordered numpy route (`Controller.command`, `Biped.support`,
Cholesky). `tests/test_fastpath.py` shows the two agree to round-off, step by step.

The native loop (`SimulationSettings.native_loop`, on by default): on the native route the stretches
of grid samples that need nothing of Python run in one extension call each (`_stepper.Loop`, without
the GIL), which keeps the step's statistics, runs `sample_passes`, the heel and grazing tests, logs
the rows, measures under noise and delay (`measure`'s arithmetic, on blocks of the run's generator)
and arms and locates the touchdown with the Python loop's arithmetic, comparison for comparison. It
stops at the first sample that Python handles (a force's edge, a sample that fails or may graze, a
singular law, a non-finite step, s reaching a push's s or s_r, a touchdown where the foot may still
turn), which the Python loop then runs as every sample, from its state: the walk is, bit for bit,
the one of an extension call per grid sample (`native_loop=False`; tested).

`simulate_many` runs independent walks on threads: while one walk is in the native loop, the others
run.

Forces on the torso (`disturbance.Force`, and a `Push` with a duration) act in the plant's dynamics
at every RK4 stage: a grid step that a force's start or end falls in is split there, so that each
piece integrates smooth dynamics; the grid and the control instants do not move.

Touchdown: the swing sole origin's height z (flat landing: z is the sole's height) crosses 0 while
descending, once the swing sole has risen above `lift_height` (or at once for a start with s > 0 and
the swing sole above the ground). It is located inside the RK4 step by
re-integrating from the step start with one RK4 step of length h ∈ (0, dt] and solving z(h) = 0 with
Brent's method: the RK4 map is a smooth function of h, so the root is the integrator's own crossing.

Failures (`FAILURE_REASONS`) end the run and keep the log up to the failing sample:
- "foot_lift": R_z <= 0 (the stance foot would lift);
- "zmp_off_sole": the ZMP leaves [heel_x, toe_x] (the stance foot would rotate);
- "slip": |R_x| > μ R_z;
- "fell_back": ṡ <= 0 (the robot falls back along its path);
- "scuffing": the swing foot touches the ground early, i.e. its heel or toe is below the ground by more
  than `scuff_tolerance` before the touchdown event (at a grid sample, or between two: where the
  samples' lowest sole points have a local minimum near the ground, the lowest point of the RK4 map
  over the two steps is found as the touchdown is, and judged), or the sole origin reaches the ground
  at s < 1 - `touchdown_window`, or it lands with heel or toe below the ground by more than
  `scuff_tolerance` (not flat). At s = 0 the swing foot still rests on the ground: that is not scuffing;
- "no_touchdown": no touchdown within `max_step_time` of the step's start, or s > 1 + `touchdown_window`;
- "non_finite": a non-finite state;
- "inadmissible_impact": the impact violates an admissibility condition (`ImpactResult.violations`);
- "control_singular": the controller raised `ControlError` (eq. 28's denominator vanished);
- "heel_strike": in the rotation phase, the stance heel comes back below the ground by more than
  `scuff_tolerance` (θ_f < 0: the foot would land flat again).

Foot rotation (a gait with `foot_rotation`, docs/rotation.md): where s crosses s_r (located inside the
grid step by Brent's method on the RK4 map's s, as a push), the run switches to the rotation phase's
integrator (`ReferenceRotationIntegrator`, `NativeRotationIntegrator`): the plant pivots on its stance
toe edge (`model.ToeModel`, 7 DOF) and the law on the pivot row (`Controller.compute_rotation`); the
state is continuous there (θ_f = θ̇_f = 0), the switch is a control instant of the sampled-data mode.
The stance checks become the toe's (R_z > 0, friction, the heel up); the ZMP is at the toe by
construction. The touchdown's impact is `impact.toe_impact` (`impact.native_toe_impact` on the native
route). Where a rotation gait's plant has its ZMP
pass the toe before s_r (a plant off the controller's model, noise, a delay), its foot turns there
(`Run.tip`: the crossing located by Brent's method on the re-integrated ZMP, the grid step integrated
again from it) on the plant on its toe under the flat phase's law, which does not see the foot's pitch;
the rotation law takes over at s_r as scheduled. A flat-foot gait's ZMP off the sole is a failure.
"""
from __future__ import annotations

import copy
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.optimize import brentq, minimize_scalar

from . import native
from .controller import Controller, NativeLaw, NativeRotationLaw
from .description import SIDES
from .disturbance import Delay, Force, ForceRecord, Push, PushRecord, SensorNoise, push_jump, toe_push_jump
from .errors import ControlError, OptionError
from .gait import Gait
from .impact import DEFAULT_MU, ImpactResult, impact, native_impact, native_toe_impact, toe_impact
from .model import Biped, StanceModel, heel_toe_heights

FAILURE_REASONS: tuple[str, ...] = (
    "zmp_off_sole", "foot_lift", "slip", "fell_back", "scuffing", "no_touchdown", "non_finite",
    "inadmissible_impact", "control_singular", "heel_strike",
)
#: Default integration step [s].
DEFAULT_DT = 1e-3
#: The integration steps a command line takes [s]: above the upper one RK4 no longer resolves a step
#: (about 1 s long), below the lower one a 10-step walk would take 10⁶ grid samples per second of walk.
DT_RANGE = (1e-5, 0.02)
#: Default limit on one step's duration [s].
DEFAULT_MAX_STEP_TIME = 3.0
#: The swing sole must rise above this height [m] before a touchdown can be detected.
DEFAULT_LIFT_HEIGHT = 5e-3
#: Heel or toe of the swing foot may dip this far below the ground [m] before it counts as scuffing.
DEFAULT_SCUFF_TOLERANCE = 1e-3
#: A touchdown counts as the planned one for |s - 1| <= this [-].
DEFAULT_TOUCHDOWN_WINDOW = 0.1
#: Integration routes of `simulate`: native coordinates in C++ (default) and the numpy reference.
ROUTES: tuple[str, ...] = ("native", "reference")
#: Absolute tolerance of the touchdown time [s].
TOUCHDOWN_XTOL = 1e-14
#: control instants' noise drawn at once for the native loop (`Run.run_native`), 12 normals each
NOISE_BLOCK = 512
#: A force's start or end closer than this to a grid sample [s] acts at the sample (no sliver of a step).
EDGE_TOL = 1e-12
#: Absolute tolerance of the time of a swing foot's lowest point between two samples [s].
GRAZE_XTOL = 1e-9


@dataclass(frozen=True)
class InitialState:
    """Start of a run: stance `side`, joints q, q̇ (role order) [rad, rad/s], path state s, ṡ [-, 1/s],
    stance sole x in the world [m]."""

    side: str
    q: np.ndarray
    dq: np.ndarray
    s: float
    ds: float
    stance_x: float = 0.0

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise OptionError(f"side must be one of {SIDES}, got {self.side!r}", option="side", value=self.side)
        for name in ("q", "dq"):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != (6,):
                raise OptionError(f"must be a 6-vector in role order, got shape {value.shape}",
                                  option=name, value=value)
            value.setflags(write=False)
            object.__setattr__(self, name, value)


def initial_state_on_path(gait: Gait, side: str = "left", *, sdot: float, s: float = 0.0,
                          joint_error: float | np.ndarray = 0.0, joint_rate_error: float | np.ndarray = 0.0,
                          stance_x: float = 0.0) -> InitialState:
    """A start on (or near) the path: q = q_d(s) - e₀, q̇ = q_d'(s) ṡ - ė₀ (so e(0) = e₀, ė(0) = ė₀)."""
    qd, dqd, _ = gait.path(s)
    q = qd - np.broadcast_to(np.asarray(joint_error, dtype=float), (6,))
    dq = dqd * sdot - np.broadcast_to(np.asarray(joint_rate_error, dtype=float), (6,))
    return InitialState(side=side, q=q, dq=dq, s=float(s), ds=float(sdot), stance_x=float(stance_x))


@dataclass(frozen=True)
class Failure:
    """Why a run ended early: `reason` (one of `FAILURE_REASONS`), one-line `message` with the values,
    simulated `time` [s] and `step` index."""

    reason: str
    message: str
    time: float
    step: int
    #: the reasons this kind of run can end with (an engine's own failure type names its own)
    REASONS = FAILURE_REASONS

    def __post_init__(self) -> None:
        if self.reason not in self.REASONS:
            raise OptionError(f"unknown failure reason {self.reason!r}", option="reason", value=self.reason)


@dataclass(frozen=True)
class SimulationLog:
    """One row per logged sample (grid samples every `log_every`, each touchdown's pre-impact state and
    the failing sample). Role order for q, q̇, τ; `zmp` is the plant's actual ZMP, `zmp_desired` l_d(s),
    both from the stance ankle [m]; `reaction` (R_x, R_z) on the stance foot [N]; `swing_pose` world
    (x, z, pitch); `stance_side` 0 = left, 1 = right; `q_f` the plant's floating configuration."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    s: np.ndarray
    ds: np.ndarray
    tau: np.ndarray
    zmp: np.ndarray
    zmp_desired: np.ndarray
    reaction: np.ndarray
    swing_pose: np.ndarray
    stance_side: np.ndarray
    stance_x: np.ndarray
    step: np.ndarray
    q_f: np.ndarray
    #: the stance foot's pitch θ_f [rad] (heel up; 0 with the foot flat), None where not recorded
    foot_pitch: np.ndarray | None = field(default=None, kw_only=True)

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class StepRecord:
    """One single-support phase and the impact that ends it.

    `max_zmp_error` max |l - l_d(s)| [m], `min_normal_force` min R_z [N], `max_friction_ratio`
    max |R_x|/R_z, all over every grid sample of the step (not only the logged ones) and the touchdown
    state; `length` the landing sole's x minus the stance sole's x [m]; `s_at_touchdown`;
    `max_abs_torque` the largest |τ| the plant received [N·m] and `saturated_samples` the samples the
    torque limit clipped, over the same samples. `sdot_after_impact` is the ṡ⁺ the law starts the next
    step with (`Controller.sdot_after_impact`: eq. 32's, `impact.sdot`, or a clock's).
    """

    index: int
    stance_side: str
    t_start: float
    duration: float
    length: float
    s_at_touchdown: float
    sdot_before_impact: float
    sdot_after_impact: float
    max_zmp_error: float
    min_normal_force: float
    max_friction_ratio: float
    max_abs_torque: float
    saturated_samples: int
    impulse: np.ndarray
    impact_admissible: bool
    impact: ImpactResult
    #: the rotation phase (a gait with `foot_rotation`): when s reached s_r [s] (nan: the foot stayed
    #: flat), the largest stance-foot pitch [rad], the least toe reaction R_z [N] and the largest toe
    #: friction ratio |R_x|/R_z over the phase's samples (nan without the phase)
    rotation_start_time: float = math.nan
    max_foot_rotation: float = math.nan
    min_toe_force: float = math.nan
    max_toe_friction_ratio: float = math.nan


@dataclass(frozen=True)
class SimulationResult:
    """`status` "walking" (all steps done) or "fell" (`failure` says why); `final` the state after the
    last impact (None if the run failed); `wall_time` [s] and `rhs_evaluations` (right-hand sides
    evaluated, the same count on both routes: each touchdown re-integration recomputes its first RK4
    stage); `disturbances` the pushes and forces as they happened, in time order
    (`disturbance.PushRecord`, `ForceRecord`); `saturated_samples`
    the grid samples whose command the torque limit clipped, every step's (the failed one's too)."""

    status: str
    failure: Failure | None
    log: SimulationLog
    steps: tuple[StepRecord, ...]
    final: InitialState | None
    dt: float
    control_rate: float | None
    wall_time: float
    rhs_evaluations: int
    disturbances: tuple[PushRecord | ForceRecord, ...] = ()
    saturated_samples: int = 0

    @property
    def sdot_before_impact(self) -> np.ndarray:
        """ṡ⁻ of every completed step."""
        return np.array([r.sdot_before_impact for r in self.steps])


def solve_spd(M: np.ndarray, r: np.ndarray) -> np.ndarray:
    """M⁻¹ r for the symmetric positive definite joint-space inertia: the plant's forward dynamics
    q̈ = M⁻¹ (τ - h) (`SingleSupport.forward_dynamics`) by Cholesky (LAPACK dposv, a third of the cost
    of `np.linalg.solve` at this size); LU if M is not numerically positive definite."""
    _, x, info = _dposv(M, r)
    if info != 0:
        return np.linalg.solve(M, r)
    return x


_SIDE_INDEX = {side: i for i, side in enumerate(SIDES)}
_CONTINUOUS, _HOLD, _CONTROL_AND_HOLD = native.CONTINUOUS, native.HOLD, native.CONTROL_AND_HOLD
_NATIVE_NOTICE_GIVEN = False


def resolve_route(route: str | None) -> str:
    """The route a run takes: `route` as asked (one of `ROUTES`, as `SimulationSettings` checks), or
    for None the native route when the C++ extension is built and the reference route otherwise (said
    once per process, in one line on the package's logger)."""
    global _NATIVE_NOTICE_GIVEN
    if route is None:
        if native.AVAILABLE:
            return "native"
        if not _NATIVE_NOTICE_GIVEN:
            _NATIVE_NOTICE_GIVEN = True
            logging.getLogger("zmp_pathfollow").warning(
                "zmp_pathfollow: the C++ extension is not built; simulating on the numpy reference route "
                "(about 10x slower)")
        return "reference"
    if route == "native":
        native.require()
    return route


@dataclass(frozen=True)
class SimulationSettings:
    """How `simulate` integrates and judges a walk (module docstring). Every field has a unit:

    `dt` RK4 step [s]; `control_rate` [Hz] None for the continuous controller, otherwise the
    sampled-data mode, whose period must be an integer multiple of `dt`; `mu` friction coefficient of
    the stance foot and the impact; `max_step_time` [s]; `log_every` log one grid sample in so many;
    `lift_height` [m], `scuff_tolerance` [m] and `touchdown_window` [-] of the touchdown rules;
    `route` ("native", "reference", or None for the native route when it is built); `pushes`
    impulses on the torso that only the plant feels (`disturbance.Push`), `forces` constant forces
    on it over time windows (`disturbance.Force`); `noise` and `delay` on the
    controller's measurements (`disturbance.SensorNoise`, `Delay`; sampled-data mode only);
    `torque_limit` [N·m] what the plant's joints can give: |τ| clipped to one value, to six (role
    order), or to each joint's URDF effort ("urdf"); None: no limit. `native_loop` (native route):
    the stretches of grid samples that need nothing of Python run in one extension call each
    (`Run.run_native`), the walk bit for bit the one of a call per sample (False).
    """

    dt: float = DEFAULT_DT
    control_rate: float | None = None
    mu: float = DEFAULT_MU
    max_step_time: float = DEFAULT_MAX_STEP_TIME
    log_every: int = 1
    lift_height: float = DEFAULT_LIFT_HEIGHT
    scuff_tolerance: float = DEFAULT_SCUFF_TOLERANCE
    touchdown_window: float = DEFAULT_TOUCHDOWN_WINDOW
    route: str | None = None
    pushes: tuple[Push, ...] = ()
    forces: tuple[Force, ...] = ()
    noise: SensorNoise | None = None
    delay: Delay | None = None
    torque_limit: float | str | tuple[float, ...] | None = None
    #: on the native route, run the grid samples that need nothing of Python in one extension call
    #: (`_stepper.Loop`), bit-identical to False: one extension call per grid sample
    native_loop: bool = True

    def __post_init__(self) -> None:
        if not self.dt > 0.0:
            raise OptionError(f"must be positive, got {self.dt}", option="dt", value=self.dt)
        if not self.log_every >= 1:
            raise OptionError(f"must be >= 1, got {self.log_every}", option="log_every", value=self.log_every)
        if self.control_rate is not None:
            rate = self.control_rate
            if not rate > 0.0:
                raise OptionError(f"must be positive, got {rate}", option="control_rate", value=rate)
            ratio, n_hold = 1.0 / (rate * self.dt), self.n_hold
            if n_hold < 1 or abs(ratio - n_hold) > 1e-9 * ratio:
                raise OptionError(f"the control period 1/{rate} s is not an integer multiple of dt = {self.dt} s "
                                  f"(ratio {ratio:.9g}); choose dt dividing the period", option="control_rate",
                                  value=rate)
        if self.route is not None and self.route not in ROUTES:
            raise OptionError(f"must be one of {ROUTES}, got {self.route!r}", option="route", value=self.route)
        pushes = tuple(self.pushes)
        if not all(isinstance(p, Push) for p in pushes):
            raise OptionError("must be a sequence of disturbance.Push", option="pushes", value=self.pushes)
        object.__setattr__(self, "pushes", pushes)
        forces = tuple(self.forces)
        if not all(isinstance(f, Force) for f in forces):
            raise OptionError("must be a sequence of disturbance.Force", option="forces", value=self.forces)
        object.__setattr__(self, "forces", forces)
        limit = self.torque_limit
        if limit is not None and limit != "urdf":
            try:
                values = np.asarray(limit, dtype=float).ravel()
            except (TypeError, ValueError):
                values = np.empty(0)
            if values.size not in (1, 6) or not np.all(values > 0.0) or np.ndim(limit) > 1:
                raise OptionError(f"must be a positive torque [N m], six of them (role order) or 'urdf', "
                                  f"got {limit!r}", option="torque_limit", value=limit)
            object.__setattr__(self, "torque_limit", float(values[0]) if values.size == 1 else tuple(values))
        for name, kind in (("noise", SensorNoise), ("delay", Delay)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise OptionError(f"must be a disturbance.{kind.__name__}", option=name, value=value)
            if value is not None and self.control_rate is None:
                raise OptionError("acts on the controller's measurements, which the sampled-data mode takes: "
                                  "give control_rate", option=name, value=value)

    @property
    def measures(self) -> bool:
        """Whether the controller acts on measurements other than the state (noise or delay)."""
        return self.noise is not None or self.delay is not None

    @property
    def n_hold(self) -> int | None:
        """Grid steps per control period in the sampled-data mode; None for the continuous controller."""
        if self.control_rate is None:
            return None
        return int(round(1.0 / (self.control_rate * self.dt)))


def check_time_step(dt: float, option: str = "--dt") -> float:
    """`dt` [s] if it is finite and within `DT_RANGE`, else `OptionError` naming `option`."""
    lo, hi = DT_RANGE
    if not (math.isfinite(dt) and lo <= dt <= hi):
        raise OptionError(f"must be a time step in [{lo:g}, {hi:g}] s, got {dt}", option=option, value=dt)
    return float(dt)

def torque_limits(plant: Biped, limit: float | str | tuple[float, ...] | None) -> dict[str, np.ndarray] | None:
    """|τ| the plant's joints can give with each side standing (role order) for a
    `SimulationSettings.torque_limit`: "urdf" reads each joint's effort from the plant's model."""
    if limit is None:
        return None
    if limit == "urdf":
        return {side: np.array(plant.model.effortLimit[plant.joint_indices(side)], dtype=float) for side in SIDES}
    return {side: np.broadcast_to(np.asarray(limit, dtype=float), (6,)).copy() for side in SIDES}


def sample_passes(r_z: float, zmp: float, ratio: float, ds: float, low: float, elapsed: float,
                  s: float, limits: tuple[float, float, float, float, float, float]) -> bool:
    """Whether a grid sample passes every check of `ContactMonitor.check`, with `low` the swing sole's
    lowest point (the lower of `heel_toe_heights`) and `limits` = (heel_x, toe_x, μ, scuff tolerance,
    max step time, s_high): the hot path's test, so that only a sample that may fail pays for
    `check`, which alone decides and names the failure (NaN makes this False, not `check`)."""
    heel_x, toe_x, mu, scuff, max_step_time, s_high = limits
    return (r_z > 0.0 and heel_x <= zmp <= toe_x and ratio <= mu and ds > 0.0
            and low >= -scuff and elapsed <= max_step_time and s <= s_high)


@dataclass(slots=True)
class GridStep:
    """A grid sample and the RK4 step from it, on the reference route: the fields of the extension's
    `StepResult` (the native route's), so that the hybrid loop reads both alike. `tau` and `sddot` are
    the command, (`f_x`, `f_z`, `m_y`) the plant's ground wrench at the stance sole [N, N, N·m],
    (`sole_x`, `sole_z`, `pitch`) the swing sole relative to the stance sole [m, m, rad], `saturated`
    whether the torque limit clipped the command and `tau_max` the largest |τ| the plant receives
    [N·m], `x` the state after the step (None for a sample alone) and `finite` whether it is."""

    tau: np.ndarray
    sddot: float
    f_x: float
    f_z: float
    m_y: float
    sole_x: float
    sole_z: float
    pitch: float
    saturated: bool = False
    tau_max: float = 0.0
    x: np.ndarray | None = None
    finite: bool = True
    #: the floating base's pose relative to the stance sole (the extension's results carry it; here the
    #: log computes it from the configuration)
    base: tuple[float, float, float] | None = None


class ReferenceIntegrator:
    """The closed loop on the reference route: role-ordered state x = (q, q̇, s, ṡ) (14 values), the
    controller's `command` and the plant's Cholesky forward dynamics at every RK4 stage, in numpy.

    Raises `ControlError` where the law is singular; counts the right-hand sides it evaluates.
    """

    #: index of s in the state (ṡ follows), and the state's size
    S_INDEX = 12
    STATE_WIDTH = 14
    #: index of the stance foot's pitch θ_f in a rotation phase's state (`ReferenceRotationIntegrator`)
    PITCH_INDEX = 14

    def __init__(self, plant: Biped, controller: Controller, limits: dict[str, np.ndarray] | None = None):
        self.plant = plant
        self.controller = controller
        #: |τ| the plant's joints can give per stance side (role order), None for no limit
        self.limits = limits
        #: the force (F_x, F_z) [N] on the torso CoM now, None for none (`set_force`)
        self.force: tuple[float, float] | None = None
        self.evaluations = 0

    def begin_step(self) -> None:
        """Nothing to refresh: this route reads the controller at every call."""

    def set_force(self, force: tuple[float, float]) -> None:
        """The constant force (F_x, F_z) [N] on the torso CoM from now on ((0, 0): none)."""
        self.force = None if force == (0.0, 0.0) else force

    # -- state layout -------------------------------------------------------------------------
    def enter(self, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
        """The integrated state of a step starting at (q, q̇, s, ṡ) in role order."""
        return np.concatenate((q, dq, (s, ds)))

    def roles(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in role order at the integrated state x (or rows of states)."""
        return x[..., :6], x[..., 6:12]

    def roles_tau(self, tau: np.ndarray) -> np.ndarray:
        """τ in role order from the right-hand side's τ (rows or one vector)."""
        return tau

    def jump_velocity(self, x: np.ndarray, dq_jump: np.ndarray) -> np.ndarray:
        """x with the joint velocities jumped by `dq_jump` (role order), s and ṡ as they are."""
        x = x.copy()
        x[6:12] += dq_jump
        return x

    def push_jump(self, side: str, x: np.ndarray, impulse: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """(Δq̇, Λ) of an impulse on the torso CoM at x (`disturbance.push_jump`, the plant's model)."""
        q, dq = self.roles(x)
        return push_jump(self.plant, side, q, dq, impulse)

    # -- dynamics -----------------------------------------------------------------------------
    def derivative(self, side: str, x: np.ndarray, hold: tuple[np.ndarray, float] | None,
                   terms: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, bool]:
        """(ẋ, τ, s̈, q̈, saturated) at x, with (τ, s̈) from the controller (hold None) or held, τ the
        torque the plant receives (clipped to `limits`: `saturated` says whether that changed it), and
        the plant's (M, h) at x given as `terms` or formed here."""
        q, dq = x[:6], x[6:12]
        tau, sddot = self.controller.command(side, q, dq, x[12], x[13]) if hold is None else hold
        saturated = False
        if self.limits is not None:  # the plant receives the command clipped
            clipped = np.clip(tau, -self.limits[side], self.limits[side])
            saturated, tau = not np.array_equal(clipped, tau), clipped
        if terms is None:
            M, h, _, _ = self.plant.stance_model(side).terms(q, dq)
        else:
            M, h = terms
        # M q̈ + h = τ + J_tᵀ F: a force on the torso moves the joints beside the actuators' τ
        applied = tau if self.force is None else tau + self.plant.stance_model(side).torso_force(q, self.force)[0]
        ddq = solve_spd(M, applied - h)
        self.evaluations += 1
        dx = np.empty(14)
        dx[:6] = dq
        dx[6:12] = ddq
        dx[12] = x[13]
        dx[13] = sddot
        return dx, tau, sddot, ddq, saturated

    def _sample(self, side: str, x: np.ndarray, hold, control_now: bool) -> tuple[GridStep, np.ndarray]:
        if control_now:
            hold = self.controller.command(side, x[:6], x[6:12], x[12], x[13])
        support = self.plant.support(side, x[:6], x[6:12])
        k1, tau, sddot, ddq, saturated = self.derivative(side, x, hold, (support.M, support.h))
        f_x, f_z, m_y = support.wrench(ddq)
        if self.force is not None:  # the ground takes what the force does not: λ = W q̈ + w - (J_t,fᵀ F)[:3]
            f_x, f_z, m_y = np.array((f_x, f_z, m_y)) - self.plant.stance_model(side).torso_force(x[:6], self.force)[1]
        pose = support.swing_pose
        return GridStep(tau, sddot, float(f_x), float(f_z), float(m_y), float(pose[0]), float(pose[1]),
                        float(pose[2]), saturated, float(np.max(np.abs(tau)))), k1

    def command(self, side: str, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(τ, s̈) of the law at the (measured) state x."""
        return self.controller.command(side, x[:6], x[6:12], x[12], x[13])

    def sample(self, side: str, x: np.ndarray, hold) -> GridStep:
        """The grid sample at x: the command (computed, or `hold`), the plant's wrench and swing sole."""
        return self._sample(side, x, hold, False)[0]

    def advance(self, side: str, x: np.ndarray, h: float, hold, control_now: bool = False) -> GridStep:
        """The grid sample at x and the RK4 step of length h from it. `control_now`: a control instant
        of the sampled-data mode, whose (τ, s̈) is computed here (the step holds it)."""
        out, k1 = self._sample(side, x, hold, control_now)
        out.x, out.finite = self._rk4(side, x, h, k1, (out.tau, out.sddot) if control_now else hold)
        return out

    def step(self, side: str, x: np.ndarray, h: float, hold) -> GridStep:
        """`advance` without a control instant (the touchdown search's re-integration)."""
        return self.advance(side, x, h, hold)

    def _rk4(self, side: str, x: np.ndarray, h: float, k1: np.ndarray, hold) -> tuple[np.ndarray, bool]:
        """One classical RK4 step of length h from x, with k1 = ẋ(x) already known; and whether it is finite."""
        k2 = self.derivative(side, x + (0.5 * h) * k1, hold)[0]
        k3 = self.derivative(side, x + (0.5 * h) * k2, hold)[0]
        k4 = self.derivative(side, x + h * k3, hold)[0]
        x_new = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        return x_new, bool(np.all(np.isfinite(x_new)))

    def swing_height(self, side: str, x: np.ndarray) -> float:
        """Height of the swing sole origin [m] (plant kinematics)."""
        return self.swing_pose(side, x)[1]

    def swing_pose(self, side: str, x: np.ndarray) -> tuple[float, float, float]:
        """Swing sole (x, z, pitch) relative to the stance sole [m, m, rad] (plant kinematics)."""
        pose, _ = self.plant.stance_model(side).swing_sole(x[:6], x[6:12])
        return float(pose[0]), float(pose[1]), float(pose[2])


class NativeIntegrator:
    """The closed loop on the native route: each grid sample and its RK4 step one call of the extension.

    x = (q9, v9, s, ṡ) with q9 = (0, 0, 0, y), y = S q (`native`, `StanceModel`). The extension's
    `Stepper` holds the controller's laws (`Controller.native`) and copies of the plant's floating and
    welded stance models of both sides; conversion to role order happens only when logging and at
    impacts. Plant and controller share the native coordinates because S depends only on the joint
    layout (`StanceModel.ORDER`, `SIGN`), not on the masses. Raises `ControlError` as the reference
    route does.
    """

    S_INDEX = native.S_IDX
    STATE_WIDTH = native.STATE_SIZE
    #: index of the stance foot's pitch θ_f (the root's pitch slot: 0 with the foot flat)
    PITCH_INDEX = 2

    #: the law of one stance side this route builds, and the controller's cached one
    LAW = NativeLaw

    def __init__(self, plant: Biped, controller: Controller, share: bool = True,
                 limits: dict[str, np.ndarray] | None = None, private: bool = False):
        self.plant = plant
        self.controller = controller
        self.share = share
        #: |τ| the plant's joints can give per stance side (role order), None for no limit
        self.limits = limits
        #: laws of this integrator's own instead of the controller's cached ones (`Controller.native`),
        #: so that runs on other threads share no extension object (`simulate_many`)
        self.private = private
        self.evaluations = 0
        self.stepper = None
        self._laws: list[NativeLaw] = []
        self._build()

    def cached_law(self, side: str) -> NativeLaw:
        """The controller's own law of `side` (`Controller.native`)."""
        return self.controller.native(side)

    def laws(self) -> list[NativeLaw]:
        """The laws of both sides for the controller as it is now: the controller's cached ones, or (private)
        this integrator's, rebuilt when the controller's model, gait or gains were replaced."""
        if not self.private:
            return [self.cached_law(side) for side in SIDES]
        now = (self.controller.biped, self.controller.gait, self.controller.params)
        if len(self._laws) == len(SIDES) and all(a is b for law in self._laws for a, b in zip(law.source, now,
                                                                                               strict=True)):
            return self._laws
        return [self.LAW(self.controller, side) for side in SIDES]

    def _build(self) -> None:
        force = (0.0, 0.0) if self.stepper is None else self.stepper.force  # a rebuild keeps the force on
        self._laws = self.laws()
        self.stepper = self.make_stepper([law.law for law in self._laws], [law.model for law in self._laws])
        self.stepper.set_force(*force)
        self._advance = self.stepper.advance  # bound once: the loop calls it at every grid sample
        for i, side in enumerate(SIDES):
            if self.limits is not None:  # a signed permutation: the limits' magnitudes in native order
                self.stepper.set_torque_limit(i, np.abs(StanceModel.to_native(self.limits[side])))

    def make_stepper(self, laws: list, models: list):
        """The extension's closed loop of `laws` on the plant (`native.stepper`)."""
        return native.stepper(laws, self.plant, models, self.share)

    def begin_step(self) -> None:
        """Rebuild the extension's loop if the controller was given another gait, gains or model (in
        `on_step`): the reference route reads the controller at every call, this one at every step."""
        if any(new is not law for new, law in zip(self.laws(), self._laws, strict=True)):
            self._build()

    def enter(self, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
        """The native state of a step starting at (q, q̇, s, ṡ) in role order."""
        return native.native_state(q, dq, s, ds)

    def roles(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in role order at the native state x (or rows of states)."""
        return (StanceModel.from_native(x[..., native.Y0:native.Y0 + 6]),
                StanceModel.from_native(x[..., native.DY0:native.DY0 + 6]))

    def roles_tau(self, tau: np.ndarray) -> np.ndarray:
        """τ in role order from τ_y (rows or one vector)."""
        return StanceModel.from_native(tau)

    def jump_velocity(self, x: np.ndarray, dq_jump: np.ndarray) -> np.ndarray:
        """x with the joint velocities jumped by `dq_jump` (role order), s and ṡ as they are."""
        x = x.copy()
        x[native.DY0:native.DY0 + 6] += StanceModel.to_native(dq_jump)
        return x

    def push_jump(self, side: str, x: np.ndarray, impulse: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """(Δq̇, Λ) of an impulse on the torso CoM at x (`disturbance.push_jump`, the plant's model)."""
        q, dq = self.roles(x)
        return push_jump(self.plant, side, q, dq, impulse)

    def _singular(self, side: str) -> ControlError:
        return self._laws[_SIDE_INDEX[side]].singular()

    @staticmethod
    def _mode(hold) -> tuple:
        return (native.CONTINUOUS,) if hold is None else (native.HOLD, hold[0], hold[1])

    def command(self, side: str, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(τ_y, s̈) of the law at the (measured) native state x."""
        return self._laws[_SIDE_INDEX[side]].command(x)

    def sample(self, side: str, x: np.ndarray, hold):
        """The grid sample at x (`_stepper.SampleResult`)."""
        try:
            out = self.stepper.sample(_SIDE_INDEX[side], x, *self._mode(hold))
        except native.Singular:
            raise self._singular(side) from None
        self.evaluations += 1
        return out

    def advance(self, side: str, x: np.ndarray, h: float, hold, control_now: bool = False):
        """The grid sample at x and the RK4 step of length h from it (`_stepper.StepResult`)."""
        try:
            if control_now:
                out = self._advance(_SIDE_INDEX[side], x, h, _CONTROL_AND_HOLD)
            elif hold is None:
                out = self._advance(_SIDE_INDEX[side], x, h, _CONTINUOUS)
            else:
                out = self._advance(_SIDE_INDEX[side], x, h, _HOLD, hold[0], hold[1])
        except native.Singular:
            raise self._singular(side) from None
        self.evaluations += 4
        return out

    def step(self, side: str, x: np.ndarray, h: float, hold):
        """`advance` without a control instant (the touchdown search's re-integration)."""
        return self.advance(side, x, h, hold)

    def swing_height(self, side: str, x: np.ndarray) -> float:
        """Height of the swing sole origin [m] (plant kinematics)."""
        return self.stepper.swing_height(_SIDE_INDEX[side], x)

    def locate_touchdown(self, side: str, x: np.ndarray, hold, h_max: float) -> float:
        """h in [0, h_max] where the RK4 step of length h from x puts the swing sole at z = 0
        (`Run.locate_touchdown`), in the extension."""
        try:
            h, steps = self.stepper.locate_touchdown(_SIDE_INDEX[side], x, h_max, *self._mode(hold))
        except native.Singular:
            raise self._singular(side) from None
        self.evaluations += 4 * steps
        return h

    def swing_pose(self, side: str, x: np.ndarray) -> tuple[float, float, float]:
        """Swing sole (x, z, pitch) relative to the stance sole [m, m, rad] (plant kinematics)."""
        return self.stepper.swing_pose(_SIDE_INDEX[side], x)

    def set_force(self, force: tuple[float, float]) -> None:
        """The constant force (F_x, F_z) [N] on the torso CoM from now on ((0, 0): none), in the extension."""
        self.stepper.set_force(*force)


class ReferenceRotationIntegrator(ReferenceIntegrator):
    """The rotation phase on the reference route: x = (q, q̇, s, ṡ, θ_f, θ̇_f) (16 values, the first 14
    laid out as `ReferenceIntegrator`'s), the controller's `compute_rotation` and the plant's toe-model
    dynamics M₇ Q̈ = (0, τ) + J_tᵀ F - h₇ (`model.ToeModel`, Cholesky) at every RK4 stage. The sample's
    wrench is the toe reaction (R_x, R_z) = W Q̈ + w - (J_t,fᵀ F)[:2] with M_y = -toe_x R_z at the flat
    sole's origin (the ZMP at the toe); the swing sole is relative to that origin."""

    STATE_WIDTH = 16
    #: indices of θ_f and θ̇_f in the state
    PITCH_INDEX, PITCH_RATE_INDEX = 14, 15

    def enter_rotation(self, x: np.ndarray) -> np.ndarray:
        """The state on the toe from the flat phase's x (θ_f = θ̇_f = 0: continuous), or a copy of one on
        the toe already (the foot turned before s_r)."""
        return x.copy() if len(x) == self.STATE_WIDTH else np.concatenate((x, (0.0, 0.0)))

    def enter(self, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
        """The state at (q, q̇, s, ṡ) (role order) with the foot flat (θ_f = θ̇_f = 0)."""
        return np.concatenate((q, dq, (s, ds, 0.0, 0.0)))

    def foot(self, x: np.ndarray) -> tuple[float, float]:
        """(θ_f, θ̇_f) [rad, rad/s] at x."""
        return float(x[14]), float(x[15])

    def jump_velocity(self, x: np.ndarray, dq_jump: np.ndarray) -> np.ndarray:
        """x with (θ̇_f, q̇) jumped by `dq_jump` (7: the foot's rate first, then role order)."""
        x = x.copy()
        x[15] += dq_jump[0]
        x[6:12] += dq_jump[1:]
        return x

    def command(self, side: str, x: np.ndarray) -> tuple[np.ndarray, float]:
        out = self.controller.compute_rotation(side, x[14], x[:6], x[15], x[6:12], x[12], x[13])
        return out.tau, out.sddot

    def derivative(self, side: str, x: np.ndarray, hold: tuple[np.ndarray, float] | None, terms=None
                   ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, bool]:
        """(ẋ, τ, s̈, Q̈, saturated) at x (`ReferenceIntegrator.derivative` on the toe model)."""
        theta, q, dtheta, dq = x[14], x[:6], x[15], x[6:12]
        tau, sddot = self.command(side, x) if hold is None else hold
        saturated = False
        if self.limits is not None:
            clipped = np.clip(tau, -self.limits[side], self.limits[side])
            saturated, tau = not np.array_equal(clipped, tau), clipped
        toe = self.plant.toe_model(side)
        M7, h7, W, w = toe.terms(theta, q, dtheta, dq) if terms is None else terms
        applied = np.r_[0.0, tau]
        if self.force is not None:
            applied = applied + toe.torso_force(theta, q, self.force)[0]
        ddQ = solve_spd(M7, applied - h7)
        self.evaluations += 1
        dx = np.empty(16)
        dx[:6], dx[6:12], dx[12], dx[13], dx[14], dx[15] = dq, ddQ[1:], x[13], sddot, dtheta, ddQ[0]
        return dx, tau, sddot, ddQ, saturated

    def _sample(self, side: str, x: np.ndarray, hold, control_now: bool) -> tuple[GridStep, np.ndarray]:
        if control_now:
            hold = self.command(side, x)
        toe = self.plant.toe_model(side)
        terms = toe.terms(x[14], x[:6], x[15], x[6:12])
        k1, tau, sddot, ddQ, saturated = self.derivative(side, x, hold, terms)
        r_x, r_z = terms[2] @ ddQ + terms[3]
        if self.force is not None:
            r_x, r_z = np.array((r_x, r_z)) - toe.torso_force(x[14], x[:6], self.force)[1]
        pose = toe.swing_pose(x[14], x[:6])
        return GridStep(tau, sddot, float(r_x), float(r_z), -toe.toe_x * float(r_z), float(pose[0]),
                        float(pose[1]), float(pose[2]), saturated, float(np.max(np.abs(tau)))), k1

    def swing_pose(self, side: str, x: np.ndarray) -> tuple[float, float, float]:
        pose = self.plant.toe_model(side).swing_pose(x[14], x[:6])
        return float(pose[0]), float(pose[1]), float(pose[2])

    def push_jump(self, side: str, x: np.ndarray, impulse: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """(ΔQ̇, Λ) of an impulse on the torso CoM at x (`disturbance.toe_push_jump`)."""
        return toe_push_jump(self.plant, side, float(x[14]), x[:6], impulse)


class NativeRotationIntegrator(NativeIntegrator):
    """The rotation phase on the native route: the native layout with θ_f at x[2] and θ̇_f at x[11]
    (`native.rotation_state`), each grid sample and its RK4 step one call of the extension's
    `RotationStepper` (the controller's `NativeRotationLaw`s on the plant's toe models)."""

    PITCH_INDEX, PITCH_RATE_INDEX = 2, 11
    LAW = NativeRotationLaw

    def cached_law(self, side: str) -> NativeRotationLaw:
        """The controller's own rotation-phase law of `side` (`Controller.native_rotation`)."""
        return self.controller.native_rotation(side)

    def make_stepper(self, laws: list, models: list):
        """The extension's closed loop of `laws` on the plant's toe models (`native.rotation_stepper`)."""
        return native.rotation_stepper(laws, self.plant, models, self.share)

    def enter_rotation(self, x: np.ndarray) -> np.ndarray:
        """The state on the toe from a native x: the same layout (a flat-foot x's pitch slots hold 0)."""
        return x.copy()

    def foot(self, x: np.ndarray) -> tuple[float, float]:
        """(θ_f, θ̇_f) [rad, rad/s] at x."""
        return float(x[2]), float(x[11])

    def jump_velocity(self, x: np.ndarray, dq_jump: np.ndarray) -> np.ndarray:
        """x with (θ̇_f, q̇) jumped by `dq_jump` (7: the foot's rate first, then role order)."""
        x = x.copy()
        x[11] += dq_jump[0]
        x[native.DY0:native.DY0 + 6] += StanceModel.to_native(dq_jump[1:])
        return x

    def push_jump(self, side: str, x: np.ndarray, impulse: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """(ΔQ̇, Λ) of an impulse on the torso CoM at x (`disturbance.toe_push_jump`)."""
        q, _ = self.roles(x)
        return toe_push_jump(self.plant, side, float(x[2]), q, impulse)


class ReferenceEarlyRotationIntegrator(ReferenceRotationIntegrator):
    """The plant on its toe under the flat phase's law, on the reference route: the foot turned before
    s_r, where the plant's ZMP reached the toe (`Run.tip`); the law (`Controller.command`) sees the
    joints and the path, as it does with the foot flat, and not the foot's pitch."""

    def command(self, side: str, x: np.ndarray) -> tuple[np.ndarray, float]:
        return self.controller.command(side, x[:6], x[6:12], x[12], x[13])


class NativeEarlyRotationIntegrator(NativeRotationIntegrator):
    """The plant on its toe under the flat phase's law, on the native route (the extension's
    `EarlyRotationStepper`: the controller's `NativeLaw`s on the plant's toe models, never sharing their
    flat-foot terms)."""

    LAW = NativeLaw

    def cached_law(self, side: str) -> NativeLaw:
        """The controller's own flat-foot law of `side` (`Controller.native`)."""
        return self.controller.native(side)


Integrator = ReferenceIntegrator | NativeIntegrator


def zmp_and_friction(r_x: float, r_z: float, m_y: float) -> tuple[float, float]:
    """The ZMP -M_y / R_z [m] (nan for R_z = 0) and the friction ratio |R_x| / R_z (inf for R_z <= 0) of
    a ground wrench at the stance sole."""
    zmp = -m_y / r_z if r_z != 0.0 else math.nan
    return zmp, (abs(r_x) / r_z if r_z > 0.0 else math.inf)


class ContactMonitor:
    """The single-support failure checks (module docstring, in that order) and the step's statistics
    (max ZMP error, min R_z, max friction ratio, max |τ| and the samples the torque limit clipped, over
    every grid sample and the touchdown state)."""

    def __init__(self, plant: Biped, settings: SimulationSettings):
        d = plant.description
        self.heel_x, self.toe_x = d.heel_x, d.toe_x
        self.mu = settings.mu
        self.scuff = settings.scuff_tolerance
        self.max_step_time = settings.max_step_time
        self.touchdown_window = settings.touchdown_window
        self.s_high = 1.0 + settings.touchdown_window
        #: `sample_passes`' limits
        self.limits = (self.heel_x, self.toe_x, self.mu, self.scuff, self.max_step_time, self.s_high)
        self.reset()

    def reset(self) -> None:
        """Start a step's statistics, with the stance foot flat."""
        self.max_zmp_error, self.min_normal_force, self.max_friction_ratio = 0.0, math.inf, 0.0
        self.max_abs_torque, self.saturated_samples = 0.0, 0
        #: whether the stance foot pivots on its toe (the rotation phase): the ZMP is the toe's x
        self.pivot = False
        self.max_foot_pitch = 0.0
        self._flat = (math.inf, 0.0)

    def start_rotation(self) -> None:
        """The rotation phase begins: the reaction's statistics from here on are the toe's."""
        self.pivot = True
        self._flat = (self.min_normal_force, self.max_friction_ratio)
        self.min_normal_force, self.max_friction_ratio = math.inf, 0.0

    def step_statistics(self) -> tuple[float, float, float, float]:
        """(min R_z, max |R_x|/R_z) over the whole step, and the rotation phase's own (nan without it)."""
        if not self.pivot:
            return self.min_normal_force, self.max_friction_ratio, math.nan, math.nan
        flat_min, flat_ratio = self._flat
        return (min(flat_min, self.min_normal_force), max(flat_ratio, self.max_friction_ratio),
                self.min_normal_force, self.max_friction_ratio)

    def zmp_and_friction(self, r_x: float, r_z: float, m_y: float) -> tuple[float, float]:
        """`zmp_and_friction` of a sample's wrench; the toe's x in the rotation phase (the pivot)."""
        zmp, ratio = zmp_and_friction(r_x, r_z, m_y)
        return (self.toe_x if self.pivot else zmp), ratio

    def observe(self, r_x: float, r_z: float, m_y: float, l_d: float, tau_max: float, saturated: bool
                ) -> tuple[float, float]:
        """The ZMP -M_y/R_z and friction ratio |R_x|/R_z of a sample's ground wrench, into the statistics
        with the sample's largest |τ| and whether the torque limit clipped it."""
        if tau_max > self.max_abs_torque:
            self.max_abs_torque = tau_max
        if saturated:
            self.saturated_samples += 1
        zmp, ratio = zmp_and_friction(r_x, r_z, m_y)
        if self.pivot:  # -M_y / R_z with M_y = -toe_x R_z: the toe, but for round-off
            zmp = self.toe_x
        err = abs(zmp - l_d)
        if err > self.max_zmp_error:
            self.max_zmp_error = err
        if r_z < self.min_normal_force:
            self.min_normal_force = r_z
        if ratio > self.max_friction_ratio:
            self.max_friction_ratio = ratio
        return zmp, ratio

    def check(self, t: float, step: int, elapsed: float, s: float, ds: float, r_x: float, r_z: float, zmp: float,
              ratio: float, z: float, pitch: float) -> Failure | None:
        """Every single-support check at one grid sample, `elapsed` [s] into the step."""
        failure = self.check_contact(t, step, s, ds, r_x, r_z, zmp, ratio)
        if failure is not None:
            return failure
        low = min(heel_toe_heights(z, pitch, self.heel_x, self.toe_x))
        if low < -self.scuff:
            return Failure("scuffing", f"swing foot {(-low) * 1e3:.3g} mm below the ground before touchdown "
                           f"at s = {s:.4f}", t, step)
        if elapsed > self.max_step_time:
            return Failure("no_touchdown", f"no touchdown within {self.max_step_time} s (s = {s:.4f})", t, step)
        if s > self.s_high:
            return Failure("no_touchdown", f"s = {s:.4f} > {self.s_high} without touchdown", t, step)
        return None

    def check_contact(self, t: float, step: int, s: float, ds: float, r_x: float, r_z: float, zmp: float,
                      ratio: float) -> Failure | None:
        """The stance foot's contact (R_z > 0, ZMP on the sole, friction cone) and ṡ > 0 at one sample."""
        if not r_z > 0.0:
            return Failure("foot_lift", f"normal force R_z = {r_z:.4g} N <= 0 at s = {s:.4f}", t, step)
        if not self.heel_x <= zmp <= self.toe_x:
            return Failure("zmp_off_sole", f"ZMP {zmp:.4g} m off the sole [{self.heel_x}, {self.toe_x}] m "
                           f"at s = {s:.4f}", t, step)
        if ratio > self.mu:
            return Failure("slip", f"friction ratio |R_x|/R_z = {ratio:.4g} > mu = {self.mu} "
                           f"(R_x = {r_x:.4g} N, R_z = {r_z:.4g} N) at s = {s:.4f}", t, step)
        if not ds > 0.0:
            return Failure("fell_back", f"sdot = {ds:.4g} 1/s <= 0 at s = {s:.4f}", t, step)
        return None

    def check_heel(self, t: float, step: int, s: float, theta: float) -> Failure | None:
        """The rotation phase's stance foot: its heel, (toe_x - heel_x) sin θ_f above the ground, must not
        come back below it by more than the scuff tolerance; keeps the step's largest θ_f."""
        if theta > self.max_foot_pitch:
            self.max_foot_pitch = theta
        heel = (self.toe_x - self.heel_x) * math.sin(theta)
        if heel < -self.scuff:
            return Failure("heel_strike", f"stance heel {-heel * 1e3:.3g} mm below the ground during the foot's "
                           f"rotation (pitch {theta:.4g} rad) at s = {s:.4f}", t, step)
        return None

    def check_landing(self, t: float, step: int, s: float, pitch: float) -> Failure | None:
        """The touchdown itself: near s = 1, and the landing sole flat (heel and toe not below the ground)."""
        if s < 1.0 - self.touchdown_window:
            return Failure("scuffing", f"swing sole reached the ground early, at s = {s:.4f} "
                           f"< {1.0 - self.touchdown_window}", t, step)
        heel_z, toe_z = heel_toe_heights(0.0, pitch, self.heel_x, self.toe_x)
        low = min(heel_z, toe_z)
        if low < -self.scuff:
            return Failure("scuffing", f"swing sole landed not flat: pitch {pitch:.4g} rad puts the "
                           f"{'toe' if toe_z < heel_z else 'heel'} {-low * 1e3:.3g} mm below the ground", t, step)
        return None


#: columns of a log row (`native.LOG_WIDTH`, the extension's `Loop` writes them): q, q̇ (role order),
#: s, ṡ, τ (role order), the swing sole's world x, z, pitch, t, ZMP, l_d, R_x, R_z, the stance foot's
#: pitch θ_f and the floating configuration q_f (the base's world x, z, pitch, then the joints in the
#: floating model's order)
_Q, _DQ, _S, _DS, _TAU = slice(0, 6), slice(6, 12), 12, 13, slice(14, 20)
_SOLE, _T, _ZMP, _LD, _REACTION, _FOOT_PITCH, _QF = slice(20, 23), 23, 24, 25, slice(26, 28), 28, slice(29, 38)
#: rows the log's table grows by at least where a run did not reserve enough (`LogRecorder.reserve`)
LOG_CHUNK = 4096
#: rows a walk reserves in the log's table at most, before its first step (`Run.log_rows`; 38 MB)
LOG_MAX_ROWS = 1 << 17


class _NativeBlock(NamedTuple):
    """Rows start:stop of the log's table, which the native loop wrote, all of one step and stance."""

    start: int
    stop: int
    stance_x: float
    side: int
    step: int


class _PythonRows(NamedTuple):
    """Rows the Python loop logged, as arrays: x in the run's layout, τ as the integrator has it, the
    sole, time, ZMP and reaction scalars, the base pose the extension gave (None on the reference
    route), and per row the stance x, side and step."""

    x: np.ndarray
    tau: np.ndarray
    scalars: np.ndarray
    base: np.ndarray | None
    stance_x: np.ndarray
    side: np.ndarray
    step: np.ndarray


class LogRecorder:
    """The logged samples as they come: one tuple per sample the Python loop logs (the integrated state x
    in the run's own layout, τ as the integrator has it, the swing sole's world x, z, pitch, t, ZMP, l_d,
    R_x, R_z, the floating base's pose where the extension gave it, the stance x, side and step), and the
    native loop's rows, which it writes in the log's columns into `table` (`record_block`), in the order
    they came. Every x and τ the run logs is a fresh object it never writes again, so a sample costs one
    list append; `freeze` converts them to the `SimulationLog` arrays at once (role order, floating
    configurations), and where every row is the native loop's the log is `table`'s rows as they are."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        #: what came before `rows`, stretch by stretch
        self.segments: list[_NativeBlock | _PythonRows] = []
        self._count = 0
        #: the native loop's rows (the first `used`), in the log's columns
        self.table = np.empty((0, native.LOG_WIDTH))
        self.used = 0

    def __len__(self) -> int:
        return self._count + len(self.rows)

    def reserve(self, rows: int) -> None:
        """Room in `table` for `rows` more rows of the native loop (at least doubling it when it grows)."""
        need = self.used + rows
        if need > len(self.table):
            table = np.empty((max(need, 2 * len(self.table)), native.LOG_WIDTH))
            table[:self.used] = self.table[:self.used]
            self.table = table

    def record(self, side: str, x: np.ndarray, out, stance_x: float, t: float, zmp: float, l_d: float,
               step: int) -> None:
        """Log the grid sample `out` (`GridStep` or the extension's result) taken at state x."""
        self.rows.append((x, out.tau, out.sole_x + stance_x, out.sole_z, out.pitch, t, zmp, l_d, out.f_x, out.f_z,
                          out.base, stance_x, _SIDE_INDEX[side], step))

    def _trimmed(self) -> np.ndarray:
        """`table` cut to its used rows, so that the log does not keep the rows the run reserved and
        did not use (`Run.log_rows` reserves for every step's `max_step_time`): in place where nothing
        else refers to it (a realloc, no copy), else a copy."""
        try:
            self.table.resize((self.used, native.LOG_WIDTH))
        except ValueError:  # referenced elsewhere (a view, a tool): cut by a copy
            self.table = self.table[:self.used].copy()
        return self.table

    def record_block(self, stop: int, side: str, stance_x: float, step: int) -> None:
        """Log the rows the native loop wrote into `table` (`_stepper.Loop.run`) up to row `stop`, all of
        one step."""
        if stop == self.used:
            return
        self._flush()
        self.segments.append(_NativeBlock(self.used, stop, stance_x, _SIDE_INDEX[side], step))
        self._count += stop - self.used
        self.used = stop

    def _flush(self) -> None:
        """The pending rows into a segment of arrays."""
        if not self.rows:
            return
        rows, self.rows = self.rows, []
        xs, taus, *scalars, bases, stance_x, side, step = zip(*rows, strict=True)
        if len(set(map(len, xs))) == 1:
            x = np.array(xs, dtype=float)
        else:  # the reference route's rotation phase appends (θ_f, θ̇_f) to the flat layout
            x = np.zeros((len(rows), max(map(len, xs))))
            for i, row in enumerate(xs):
                x[i, :len(row)] = row
        stance_x = np.array(stance_x, dtype=float)
        base = None
        if not any(b is None for b in bases):  # the extension's, relative to the stance sole: into the world
            base = np.array(bases, dtype=float)
            base[:, 0] += stance_x
        self.segments.append(_PythonRows(x, np.array(taus, dtype=float), np.array(scalars, dtype=float).T, base,
                                         stance_x, np.array(side, dtype=int), np.array(step, dtype=int)))
        self._count += len(rows)

    def step_path(self, step: int, s_index: int) -> tuple[np.ndarray, np.ndarray]:
        """(s, ṡ) of every sample logged so far for `step`, in order (its touchdown last once it landed),
        from the native loop's blocks and the Python loop's rows alike; `s_index` is s's index in the
        run's integrated state."""
        self._flush()
        s, ds = [np.empty(0)], [np.empty(0)]
        for seg in self.segments:
            if isinstance(seg, _NativeBlock):
                if seg.step == step:
                    s.append(self.table[seg.start:seg.stop, _S])
                    ds.append(self.table[seg.start:seg.stop, _DS])
            else:
                rows = seg.x[seg.step == step]
                s.append(rows[:, s_index])
                ds.append(rows[:, s_index + 1])
        return np.concatenate(s), np.concatenate(ds)

    @staticmethod
    def _table(segment: _PythonRows, integrator: Integrator, plant: Biped) -> np.ndarray:
        """The Python rows' arrays in the log's columns; the floating base's pose from the configurations
        (`Biped.configurations`, turned about the toe where θ_f ≠ 0) where the integrator gave none."""
        x, tau, scalars, base, stance_x, side_idx, _ = segment
        n = len(x)
        q, dq = integrator.roles(x)
        pi, si = integrator.PITCH_INDEX, integrator.S_INDEX
        foot_pitch = x[:, pi] if x.shape[1] > pi else np.zeros(n)
        q_f = np.empty((n, plant.model.nq))
        for i, side in enumerate(SIDES):
            rows = np.flatnonzero(side_idx == i)
            if base is None and len(rows):
                q_f[rows, :3] = plant.configurations(side, q[rows], stance_x[rows])[:, :3]
                for j in rows[foot_pitch[rows] != 0.0]:  # on its toe: turned about it
                    q_f[j, :3] = plant.toe_configuration(side, float(foot_pitch[j]), q[j], float(stance_x[j]))[:3]
            q_f[np.ix_(rows, plant.joint_indices(side))] = q[rows]
        if base is not None:
            q_f[:, :3] = base
        return np.column_stack((q, dq, x[:, si], x[:, si + 1], integrator.roles_tau(tau), scalars, foot_pitch, q_f))

    def freeze(self, integrator: Integrator, plant: Biped) -> SimulationLog:
        """The log as read-only arrays in role order."""
        self._flush()
        per_row = [(np.full(seg.stop - seg.start, seg.stance_x), np.full(seg.stop - seg.start, seg.side),
                    np.full(seg.stop - seg.start, seg.step)) if isinstance(seg, _NativeBlock)  # one of each
                   else (seg.stance_x, seg.side, seg.step) for seg in self.segments]
        if all(isinstance(seg, _NativeBlock) for seg in self.segments):  # the native loop's rows in order
            table = self._trimmed()
        else:
            tables = [self.table[seg.start:seg.stop] if isinstance(seg, _NativeBlock)
                      else self._table(seg, integrator, plant) for seg in self.segments]
            table = np.concatenate(tables) if tables else np.empty((0, native.LOG_WIDTH))
        # the log's columns are views of its own table, read-only (before any view is taken: a view keeps
        # the flag its base had then) like every array of the log
        table.setflags(write=False)
        stance_x, side_idx, step = (np.concatenate([rows[j] for rows in per_row]) if per_row else
                                    np.empty(0, dtype=float if j == 0 else int) for j in range(3))
        fields = dict(t=table[:, _T], q=table[:, _Q], dq=table[:, _DQ], s=table[:, _S], ds=table[:, _DS],
                      tau=table[:, _TAU], zmp=table[:, _ZMP], zmp_desired=table[:, _LD], reaction=table[:, _REACTION],
                      swing_pose=table[:, _SOLE], stance_side=side_idx, stance_x=stance_x, step=step,
                      q_f=table[:, _QF], foot_pitch=table[:, _FOOT_PITCH])
        for arr in (stance_x, side_idx, step):
            arr.setflags(write=False)
        return SimulationLog(**fields)


class ForceSchedule:
    """The forces on the torso over a run: windows [t_on, t_off) of constant force (each `Force`, and
    each finite `Push` once it starts), summed where they overlap. Times within `EDGE_TOL` of an edge
    count as at the edge."""

    def __init__(self, forces: tuple[Force, ...] = ()):
        self.windows: list[tuple[float, float, tuple[float, float], Force | Push]] = []
        self.edges: list[float] = []
        self._started: set[int] = set()
        for f in forces:
            self.add(f.t0, f.duration, f.force, f)

    def add(self, t_on: float, duration: float, force: tuple[float, float], source: Force | Push) -> None:
        """A constant `force` [N] from `t_on` for `duration` [s]."""
        self.windows.append((t_on, t_on + duration, force, source))
        self.edges = sorted({e for on, off, _, _ in self.windows for e in (on, off)})

    def at(self, t: float) -> tuple[float, float]:
        """The total force (F_x, F_z) [N] acting from t on (until the next edge)."""
        fx = fz = 0.0
        for on, off, (wx, wz), _ in self.windows:
            if on - EDGE_TOL <= t < off - EDGE_TOL:
                fx, fz = fx + wx, fz + wz
        if not (math.isfinite(fx) and math.isfinite(fz)):
            raise OptionError(f"the forces acting together at t = {t:.6f} s sum to ({fx}, {fz}) N, not a finite force",
                              option="force", value=(fx, fz))
        return fx, fz

    def next_edge(self, t: float) -> float:
        """The first start or end after t [s] (inf if none)."""
        for e in self.edges:
            if e > t + EDGE_TOL:
                return e
        return math.inf

    def starting(self, t: float) -> list[tuple[tuple[float, float], float, Force | Push]]:
        """(force, duration, source) of each window that starts at t and was not reported before."""
        found = []
        for i, (on, _, force, source) in enumerate(self.windows):
            if i not in self._started and abs(on - t) <= EDGE_TOL:
                self._started.add(i)
                found.append((force, source.duration, source))
        return found


#: A piece of a grid step: (x at its start, the held command or None, its start time [s], its length [s]).
Piece = tuple[np.ndarray, tuple | None, float, float]


class _Failed(Exception):
    def __init__(self, failure: Failure):
        self.failure = failure


class Run:
    """One simulation run: the hybrid loop (single support until touchdown, the impact) over an
    `Integrator`, judged by a `ContactMonitor` and logged by a `LogRecorder`. Built by `Run.create`,
    the one construction path of `simulate`, the benchmark and the tests."""

    def __init__(self, plant: Biped, controller: Controller, settings: SimulationSettings, integrator: Integrator):
        self.plant = plant
        self.controller = controller
        self.settings = settings
        #: the integrator of the phase now integrated: `flat`, or the plant on its toe's (`toe_integrator`)
        self.integrator = integrator
        self.flat = integrator
        #: the plant on its toe: under the rotation law (False) and under the flat law (True, `tip`)
        self._toe: dict[bool, Integrator] = {}
        #: the step's phases as (start time [s], integrator), in time order (`integrator_at`)
        self.phases: list[tuple[float, Integrator]] = [(-math.inf, integrator)]
        self.monitor = ContactMonitor(plant, settings)
        self.log = LogRecorder()
        self.disturbances: list[PushRecord | ForceRecord] = []
        self.forces = ForceSchedule(settings.forces)
        #: the force the integrator applies now, and the next time it may change [s]
        self.force_now = (0.0, 0.0)
        self.next_edge = math.inf
        #: the measurement noise's generator, one per run (a seed gives one run)
        self.rng = settings.noise.generator() if settings.noise is not None else None
        self.step = 0
        self.t = 0.0
        self.stance_x = 0.0
        #: whether the step's swing foot has risen enough for its touchdown to count (`single_support`)
        self.armed = False
        #: grid samples the native loop ran (`run_native`), of all the run's
        self.native_samples = 0
        #: the extension's single-support loop (native route with `native_loop`), None otherwise
        self.loop = self.native_loop() if isinstance(integrator, NativeIntegrator) and settings.native_loop else None

    def native_loop(self) -> "native.Loop":
        """The extension's loop over grid samples (`_stepper.Loop`) with this run's constants: the grid,
        the control period, the checks' limits (`ContactMonitor`) and the touchdown's lift height."""
        loop, monitor, settings = native.new_loop(), self.monitor, self.settings
        loop.dt, loop.n_hold, loop.log_every = settings.dt, settings.n_hold or 0, settings.log_every
        loop.measures = settings.measures
        loop.heel_x, loop.toe_x, loop.mu, loop.scuff = monitor.heel_x, monitor.toe_x, monitor.mu, monitor.scuff
        loop.max_step_time, loop.s_high = monitor.max_step_time, monitor.s_high
        loop.lift_height, loop.graze_band = settings.lift_height, -0.5 * monitor.scuff
        if settings.noise is not None:
            loop.noisy, loop.q_std, loop.dq_std = True, settings.noise.q_std, settings.noise.dq_std
        loop.delay_periods = settings.delay.periods if settings.delay is not None else 0
        loop.set_floating(*(self.plant.joint_indices(side).tolist() for side in SIDES))
        return loop

    @classmethod
    def create(cls, plant: Biped, controller: Controller, settings: SimulationSettings | None = None,
               private: bool = False) -> "Run":
        """A run of `controller` on `plant` with `settings` (default `SimulationSettings()`), on its route.
        `private` (native route): with extension objects of its own (laws, steppers, both phases built
        now), so that it may walk on a thread beside other runs of the same controller (`simulate_many`)."""
        settings = settings or SimulationSettings()
        if controller.tracks_time:
            controller.gait.require_flat_foot("the time-tracking baseline")
        route = resolve_route(settings.route)
        limits = torque_limits(plant, settings.torque_limit)
        integrator = (NativeIntegrator(plant, controller, limits=limits, private=private) if route == "native"
                      else ReferenceIntegrator(plant, controller, limits))
        run = cls(plant, controller, settings, integrator)
        if private and controller.gait.foot_rotation is not None:  # built now, under simulate_many's lock
            run.toe_integrator()
            run.toe_integrator(early=True)
        return run

    def log_rows(self, steps: int) -> int:
        """The native loop's log rows that `steps` steps can take: a step ends by `max_step_time` (then
        every sample of it logged one in `log_every`, and its touchdown); at most `LOG_MAX_ROWS`."""
        settings = self.settings
        per_step = settings.max_step_time / settings.dt / settings.log_every + 3
        return int(min(steps * per_step, LOG_MAX_ROWS))

    @property
    def rotation_time(self) -> float:
        """When the stance foot of this step began to turn [s] (at s_r, or earlier: `tip`); nan while flat."""
        return self.phases[1][0] if len(self.phases) > 1 else math.nan

    def integrator_at(self, t: float) -> Integrator:
        """The integrator of the phase that a piece starting at time t of this step belongs to (`phases`:
        flat, the foot turned before s_r, the rotation phase)."""
        return next(integ for start, integ in reversed(self.phases) if start <= t)

    def phase_start(self, pieces: list[Piece]) -> int:
        """The index of the first of `pieces` in the current phase (0 but in the grid step of the switch
        to the rotation phase, whose flat pieces come first; len(pieces) if the switch ends it)."""
        return next((j for j, p in enumerate(pieces) if self.integrator_at(p[2]) is self.integrator), len(pieces))

    def toe_integrator(self, early: bool = False) -> Integrator:
        """The plant on its toe on the run's route, built when first asked: under the rotation phase's
        law, or (`early`) under the flat phase's, the foot having turned before s_r (`tip`)."""
        if early not in self._toe:
            flat = self.flat
            if isinstance(flat, NativeIntegrator):
                kind = NativeEarlyRotationIntegrator if early else NativeRotationIntegrator
                self._toe[early] = kind(self.plant, self.controller, limits=flat.limits, private=flat.private)
            else:
                kind = ReferenceEarlyRotationIntegrator if early else ReferenceRotationIntegrator
                self._toe[early] = kind(self.plant, self.controller, flat.limits)
        return self._toe[early]

    @property
    def evaluations(self) -> int:
        """Right-hand sides evaluated by every phase's integrator."""
        return self.flat.evaluations + sum(integ.evaluations for integ in self._toe.values())

    def fail(self, reason: str, message: str, t: float | None = None) -> _Failed:
        """The exception that ends the run with a `Failure` at time t (default: now) of this step."""
        return _Failed(Failure(reason, message, self.t if t is None else t, self.step))

    def single_support(self, side: str, x: np.ndarray, stance_x: float, t_start: float
                       ) -> tuple[StepRecord, np.ndarray]:
        """Integrate from x until touchdown; apply the impact. Returns the record and the new x."""
        self.integrator = integ = self.flat
        monitor, log = self.monitor, self.log
        integ.begin_step()
        monitor.reset()
        settings, gait = self.settings, self.controller.gait
        # a rotation gait's switch to the rotation phase at s_r (never for a flat-foot gait)
        s_r = gait.foot_rotation.start if gait.foot_rotation is not None else math.inf
        rotating = False
        self.phases = [(-math.inf, integ)]
        # before s_r the plant's foot turns where its ZMP passes the toe (`tip`): a rotation gait only
        tippable = s_r < math.inf
        pivot = False  # the plant on its toe (`monitor.pivot`, a local in the loop)
        snapshot = None
        dt, n_hold, log_every = settings.dt, settings.n_hold, settings.log_every
        limits = monitor.limits
        si = integ.S_INDEX
        # the swing sole's lowest point at the last two samples; a local minimum m between neighbours
        # m + d0 and m + d2 is no lower than m - max(d0, d2) / 8 between them (a parabola through the
        # three), so 2 m - max(m + d0, m + d2) = m - max(d0, d2) < -scuff / 2 asks for a search: 8 times
        # the parabola's dip, against half the tolerance
        heel_x, toe_x = monitor.heel_x, monitor.toe_x
        graze_band = -0.5 * monitor.scuff
        low_1 = low_2 = -math.inf  # no minimum at the step's first sample: the swing foot rests there
        self.armed = armed = False
        hold = None
        pieces: list[Piece] = []
        last: list[Piece] = []
        pending = sorted((p for p in settings.pushes if p.step == self.step), key=lambda p: p.s)
        measures = settings.measures
        measurements: list[np.ndarray] = []
        self.stance_x = stance_x
        self.apply_force(side, x, t_start)
        loop = self.prepare_loop(t_start, stance_x)
        k = 0
        while True:
            if loop is not None:
                # the samples up to the next one that needs Python, natively; then that one here
                x, k, hold, armed, low_1, low_2, pieces, last, located = self.run_native(
                    loop, side, x, k, hold, armed, low_1, low_2, pieces, last,
                    next_push=pending[0].s if pending and (rotating or pending[0].s < s_r) else math.inf,
                    rotating=rotating, s_r=s_r, tippable=tippable,
                    measurements=measurements if measures and not self.measures_replaced() else None)
                if located is not None:
                    return self.touchdown(side, pieces, stance_x, t_start, located)
            self.t = t = t_start + k * dt
            if self.next_edge <= t + EDGE_TOL:
                self.apply_force(side, x, t)
            # a force that starts or ends inside this grid step splits it there
            h = dt if self.next_edge >= t + dt - EDGE_TOL else self.next_edge - t
            control_now = n_hold is not None and k % n_hold == 0
            try:
                if control_now and measures:  # the law at what the controller measures, then held
                    if tippable:  # `tip` may redo this instant from the turned foot's state: its draw too
                        snapshot = (list(measurements), None if self.rng is None else self.rng.bit_generator.state)
                    hold = integ.command(side, self.measure(side, x, measurements))
                    out = integ.advance(side, x, h, hold)
                else:
                    out = integ.advance(side, x, h, hold, control_now)
            except ControlError as exc:
                raise self.fail("control_singular", str(exc)) from None
            if control_now and not measures:
                hold = (out.tau, out.sddot)
            if tippable and out.f_z > 0.0 and -out.m_y / out.f_z > toe_x:  # the ZMP past the toe before s_r
                if control_now and measures:
                    measurements[:] = snapshot[0]
                    if self.rng is not None:
                        self.rng.bit_generator.state = snapshot[1]
                tipped = self.tip(side, pieces, x, measurements if measures else None)
                if tipped is not None:  # this sample again, from the foot turned where the ZMP reached the toe
                    x, pieces = tipped
                    integ, tippable, pivot = self.integrator, False, True
                    if loop is not None and _instrumented(integ):
                        loop = None
                    continue
                tippable = False  # it could not turn: the sample fails as it is ("zmp_off_sole")
                if control_now and measures:
                    hold = integ.command(side, self.measure(side, x, measurements))
            z = out.sole_z
            if armed and z <= 0.0:
                return self.touchdown(side, pieces, stance_x, t_start)
            r_x, r_z, pitch = out.f_x, out.f_z, out.pitch
            s, ds = float(x[si]), float(x[si + 1])
            l_d = gait.zmp(s)
            zmp, ratio = monitor.observe(r_x, r_z, out.m_y, l_d, out.tau_max, out.saturated)
            failure = None
            low = min(heel_toe_heights(z, pitch, heel_x, toe_x))
            if not sample_passes(r_z, zmp, ratio, ds, low, t - t_start, s, limits):
                failure = monitor.check(t, self.step, t - t_start, s, ds, r_x, r_z, zmp, ratio, z, pitch)
            if pivot and failure is None:
                failure = monitor.check_heel(t, self.step, s, float(x[integ.PITCH_INDEX]))
            if failure is None and low_1 < low_2 and low_1 <= low and 2.0 * low_1 - max(low_2, low) < graze_band:
                failure = self.graze(side, last + pieces)  # a local minimum near the ground: between the samples?
            low_2, low_1 = low_1, low
            if failure is not None or k % log_every == 0:
                log.record(side, x, out, stance_x, t, zmp, l_d, self.step)
            if failure is not None:
                raise _Failed(failure)
            # Right after an impact (s = 0) the swing foot rests on the ground and must first lift; a
            # run started mid-step (s > 0) with the swing sole in the air is armed at once.
            if not armed and (z > settings.lift_height or (k == 0 and s > 0.0 and z > 0.0)):
                self.armed = armed = True
            if not out.finite:
                raise self.fail("non_finite", f"non-finite state after the RK4 step from t = {t:.6f} s", t + h)
            last, pieces = pieces, [(x, hold, t, h)]
            x_next = out.x
            if h < dt:
                x_next = self.integrate(side, x_next, hold, t + h, dt - h, pieces)
            if pending:
                x_next, pieces = self.apply_pushes(side, pending, pieces, x_next, math.inf if rotating else s_r)
            if not rotating and float(x_next[si]) >= s_r:  # s crosses s_r in this grid step: the foot turns
                switched = self.rotate(side, pieces, x_next, s_r, measurements if measures else None)
                if switched is not None:
                    x_next, pieces, hold = switched
                    integ, rotating, tippable, pivot = self.integrator, True, False, True
                    if loop is not None and _instrumented(integ):
                        loop = None
                    if pending:
                        x_next, pieces = self.apply_pushes(side, pending, pieces, x_next, math.inf)
            x = x_next
            k += 1

    def prepare_loop(self, t_start: float, stance_x: float) -> "native.Loop | None":
        """The native loop for a step from t_start on the stance sole at stance_x, with the step's l_d(s)
        = start + slope min(s, s_r) (`Gait.zmp`); None where the samples are the Python loop's: the
        reference route, `native_loop` False, or an integrator whose calls were replaced on the instance
        (`_instrumented`: a test's or a tool's instrumentation sees every sample)."""
        if self.loop is None or _instrumented(self.integrator):
            return None
        gait, loop = self.controller.gait, self.loop
        loop.t_start, loop.stance_x = t_start, stance_x
        loop.zmp_start, loop.zmp_slope = gait.zmp_start, gait.zmp_slope
        loop.zmp_s_max = gait.foot_rotation.start if gait.foot_rotation is not None else math.inf
        return loop

    def run_native(self, loop: "native.Loop", side: str, x: np.ndarray, k: int, hold, armed: bool, low_1: float,
                   low_2: float, pieces: list[Piece], last: list[Piece], *, next_push: float, rotating: bool,
                   s_r: float, tippable: bool, measurements: list[np.ndarray] | None = None) -> tuple:
        """The grid samples from sample k at x in one extension call (`_stepper.Loop.run`), up to the
        first one that needs Python (a force's edge, a control instant on measurements, a failing or
        grazing sample, a non-finite step, s crossing `next_push` or, in the flat phase, `s_r`, a
        touchdown where the foot may still turn first (`tippable`)) or to the touchdown, which it also
        locates as `touchdown` does; each sample it runs is `single_support`'s (statistics, log row,
        arming) to the bit. With `measurements` (noise or delay), the loop measures at the control
        instants as `measure` does (the noise's next draws taken here in a block and the generator put
        back where the instants it used leave it) and updates the step's measurements. Returns the
        loop's variables at that sample (x, k, hold, armed, low_1, low_2, pieces, last) and the located
        touchdown (h, its state, its sample) or None."""
        monitor, integ = self.monitor, self.integrator
        loop.k, loop.armed, loop.low_1, loop.low_2, loop.hold = k, armed, low_1, low_2, hold
        loop.next_edge, loop.push_s, loop.rotating, loop.s_r = self.next_edge, next_push, rotating, s_r
        loop.pivot, loop.tippable = monitor.pivot, tippable
        loop.max_zmp_error, loop.min_normal_force = monitor.max_zmp_error, monitor.min_normal_force
        loop.max_friction_ratio, loop.max_abs_torque = monitor.max_friction_ratio, monitor.max_abs_torque
        loop.saturated, loop.max_foot_pitch = monitor.saturated_samples, monitor.max_foot_pitch
        rng = self.rng
        loop.measures_here = measurements is not None  # else a measured instant stops the loop before it
        if measurements is not None:
            loop.measured = measurements
            if rng is not None:
                before = rng.bit_generator.state
                loop.set_noise(rng.standard_normal(12 * NOISE_BLOCK))
        log = self.log
        if len(log.table) - log.used < 2:  # a run that reserved too little (`walk`): room for more rows
            log.reserve(LOG_CHUNK)
        loop.rows = log.used
        _, x, kept, located = loop.run(integ.stepper, _SIDE_INDEX[side], x, log.table)
        if measurements is not None:
            measurements[:] = loop.measured
            if rng is not None:  # the draws of the instants the loop measured, and no more, are taken
                rng.bit_generator.state = before
                rng.standard_normal(12 * loop.noise_used)
        log.record_block(loop.rows, side, self.stance_x, self.step)  # with the located touchdown's row
        n = loop.processed
        if n == 0:
            return x, k, hold, armed, low_1, low_2, pieces, last, None
        integ.evaluations += 4 * n
        if located is not None:  # the touchdown's sample that stopped it, the search, its step and sample
            integ.evaluations += 4 + 4 * located[3] + 1
        self.native_samples += n
        monitor.max_zmp_error, monitor.min_normal_force = loop.max_zmp_error, loop.min_normal_force
        monitor.max_friction_ratio, monitor.max_abs_torque = loop.max_friction_ratio, loop.max_abs_torque
        monitor.saturated_samples, monitor.max_foot_pitch = loop.saturated, loop.max_foot_pitch
        self.armed = loop.armed
        last, pieces = ([kept[0]], [kept[1]]) if n >= 2 else (pieces, [kept[0]])
        return x, loop.k, loop.hold, loop.armed, loop.low_1, loop.low_2, pieces, last, located[:3] if located else None

    def apply_pushes(self, side: str, pending: list[Push], pieces: list[Piece], x_end: np.ndarray, s_below: float
                     ) -> tuple[np.ndarray, list[Piece]]:
        """The pushes of `pending` (sorted by s) whose s the grid step made of `pieces` crosses, below
        `s_below` (s_r while the rotation phase is still ahead: the later ones are the rotation's),
        applied in order (`push`); the state at the step's end and its pieces."""
        si = self.integrator.S_INDEX
        # a push at s_r of a step that the switch ends is the next grid step's, at its first instant
        while (pending and pending[0].s < s_below and float(x_end[si]) >= pending[0].s
               and self.phase_start(pieces) < len(pieces)):
            pushed = self.push(side, pending[0], pieces, x_end)
            if pushed is None:  # the touchdown comes first: the push is not this step's
                break
            pending.pop(0)
            x_end, pieces = pushed
        return x_end, pieces

    def tip(self, side: str, pieces: list[Piece], x_end: np.ndarray, measurements: list[np.ndarray] | None
            ) -> tuple[np.ndarray, list[Piece]] | None:
        """The stance foot starts to turn about its toe before s_r: the grid step made of `pieces` (ending at
        `x_end`, whose sample has the plant's ZMP past the toe under the flat-foot law) again, from where
        the ZMP reached the toe (Brent's method on the re-integrated ZMP, in the piece that passes it; at
        the sample itself where its new command moved the ZMP there) on the plant on its toe under the flat
        phase's law (`toe_integrator(early=True)`), θ_f = θ̇_f = 0 there (forces act again as the schedule
        says). Returns the state at the step's end and its
        pieces; None, with nothing changed, where the step cannot be integrated again as it was: its swing
        foot landed, or an impulsive push jumped its velocities after the crossing."""
        flat, toe_x = self.integrator, self.monitor.toe_x

        def zmp_past_toe(x: np.ndarray, hold) -> float:
            out = flat.sample(side, x, hold)
            return -out.m_y / out.f_z - toe_x if out.f_z > 0.0 else math.inf

        ends = [p[0] for p in pieces[1:]] + [x_end]
        try:
            i = next((j for j, (p, xe) in enumerate(zip(pieces, ends, strict=True)) if zmp_past_toe(xe, p[1]) > 0.0),
                     None)
            if i is None:  # under the step's own command the ZMP stays on the sole: this sample's command moved it
                i, (x0, hold, t0, length) = len(pieces) - 1, pieces[-1]
                h, x_c = length, x_end
            else:
                x0, hold, t0, length = pieces[i]
                self.set_force_at(t0)
                h = 0.0 if zmp_past_toe(x0, hold) >= 0.0 else brentq(
                    lambda h: zmp_past_toe(flat.step(side, x0, h, hold).x, hold), 0.0, length, xtol=TOUCHDOWN_XTOL,
                    rtol=4 * np.finfo(float).eps, maxiter=200)
                x_c = flat.step(side, x0, h, hold).x if h > 0.0 else x0
        except ControlError as exc:
            raise self.fail("control_singular", str(exc)) from None
        t_c = t0 + h
        if self.landed_before(side, x_c) or any(r.impulsive and r.step == self.step and r.time > t_c
                                                for r in self.disturbances):
            self.set_force_at(pieces[-1][2] + pieces[-1][3])
            return None
        early = self.toe_integrator(early=True)
        early.begin_step()
        early.set_force(self.force_now)
        self.integrator = early
        self.phases.append((t_c, early))
        self.monitor.start_rotation()
        if measurements is not None:  # q, q̇ are continuous: the delay line goes on, in this layout
            measurements[:] = [early.enter_rotation(m) for m in measurements]
        kept = pieces[:i] + ([(x0, hold, t0, h)] if h > 0.0 else [])
        rest = (length - h) + sum(p[3] for p in pieces[i + 1:])
        self.set_force_at(t_c)
        return self.integrate(side, early.enter_rotation(x_c), hold, t_c, rest, kept), kept

    def rotate(self, side: str, pieces: list[Piece], x_end: np.ndarray, s_r: float,
               measurements: list[np.ndarray] | None) -> tuple[np.ndarray, list[Piece], tuple | None] | None:
        """Switch to the rotation phase where s crosses s_r inside the grid step made of `pieces` (ending at
        `x_end`): the crossing by Brent's method on the re-integrated s(h), there the rotation phase's
        state (θ_f = θ̇_f = 0) and integrator, the toe's contact checked, and the rest of the step in the
        rotation phase. In the sampled-data mode the switch is a control instant (with `measurements`,
        on what the controller measures), whose command the rest holds. Returns the state at the step's
        end, its pieces (the flat phase's up to s_r, then the rotation phase's) and the command held (None
        for the continuous law); None,
        with nothing changed, when the swing foot lands before s reaches s_r."""
        flat, si = self.integrator, self.integrator.S_INDEX
        ends = [p[0] for p in pieces[1:]] + [x_end]
        i = next(j for j, xe in enumerate(ends) if float(xe[si]) >= s_r)
        x0, hold, t0, length = pieces[i]
        rest = sum(p[3] for p in pieces[i + 1:])

        def gap(h: float) -> float:
            return float(flat.step(side, x0, h, hold).x[si]) - s_r

        try:
            self.set_force_at(t0)
            h = 0.0 if float(x0[si]) >= s_r else brentq(gap, 0.0, length, xtol=TOUCHDOWN_XTOL,
                                                         rtol=4 * np.finfo(float).eps, maxiter=200)
            x_r = flat.step(side, x0, h, hold).x if h > 0.0 else x0
        except ControlError as exc:
            raise self.fail("control_singular", str(exc)) from None
        t_r = t0 + h
        if self.landed_before(side, x_r):
            self.set_force_at(pieces[-1][2])
            return None
        rot = self.toe_integrator()
        rot.begin_step()
        rot.set_force(self.force_now)
        self.integrator = rot
        self.phases.append((t_r, rot))
        if not self.monitor.pivot:  # the foot turns here, not earlier (`tip`)
            self.monitor.start_rotation()
        x_rot = rot.enter_rotation(x_r)
        # s on s_r itself (the root's tolerance moves it by ~1e-14 ṡ): θ_d'' jumps there, and a stage a
        # round-off below s_r would take the flat side's θ_d'' = 0
        x_rot[si] = s_r
        try:
            if hold is None:
                hold_r = None
            else:
                if measurements is not None:  # q, q̇ are continuous: the delay line goes on, in this layout
                    measurements[:] = [rot.enter_rotation(m) for m in measurements]
                hold_r = rot.command(side, x_rot if measurements is None else self.measure(side, x_rot, measurements))
        except ControlError as exc:
            raise self.fail("control_singular", str(exc), t_r) from None
        self.check_contact_at(side, x_rot, hold_r, t_r)
        kept = pieces[:i] + ([(x0, hold, t0, h)] if h > 0.0 else [])  # the flat part, for the grazing search
        x_end = self.integrate(side, x_rot, hold_r, t_r, (length - h) + rest, kept)
        return x_end, kept, hold_r

    def set_force_at(self, t: float) -> None:
        """Set the integrator's force to the schedule's at time t, and nothing else (the searches that
        re-integrate a past piece)."""
        force = self.forces.at(t)
        if force != self.force_now:
            self.integrator.set_force(force)
            self.force_now = force

    def landed_before(self, side: str, x: np.ndarray) -> bool:
        """Whether the swing sole is already at or below the ground at state x of an armed step: the
        touchdown came first, and what follows in the grid step (forces starting, pushes) is not this
        step's."""
        return self.armed and self.integrator.swing_height(side, x) <= 0.0

    def apply_force(self, side: str, x: np.ndarray, t: float) -> None:
        """Set the integrator's force to the schedule's at time t (state x there), note the next edge,
        and record each force that starts at t."""
        self.set_force_at(t)
        self.next_edge = self.forces.next_edge(t)
        for value, duration, source in self.forces.starting(t):
            q, dq = self.integrator.roles(x)
            self.disturbances.append(ForceRecord(source=source, force=value, time=t, duration=duration,
                                                 step=self.step, s=float(x[self.integrator.S_INDEX]),
                                                 stance_side=side, q=q, dq=dq))

    def integrate(self, side: str, x: np.ndarray, hold, t: float, length: float, pieces: list[Piece]) -> np.ndarray:
        """x integrated from time t over `length` [s] under `hold`, in pieces split at the forces' edges
        (appended to `pieces`); the state at the end."""
        while length > EDGE_TOL:
            if self.landed_before(side, x):  # the rest of the grid step is past the touchdown: one piece
                h = length
            else:
                self.apply_force(side, x, t)
                if self.force_now != (0.0, 0.0):  # the contact is judged where a force starts, not only on the grid
                    self.check_contact_at(side, x, hold, t)
                h = length if self.next_edge >= t + length - EDGE_TOL else self.next_edge - t
            pieces.append((x, hold, t, h))
            try:
                out = self.integrator.step(side, x, h, hold)
            except ControlError as exc:
                raise self.fail("control_singular", str(exc)) from None
            if not out.finite:
                raise self.fail("non_finite", f"non-finite state after the RK4 step from t = {t:.6f} s", t + h)
            x, t, length = out.x, t + h, length - h
        return x

    def check_contact_at(self, side: str, x: np.ndarray, hold, t: float) -> None:
        """The stance foot's contact checks (`ContactMonitor.check_contact`) at state x, time t between
        grid samples; a failing sample is logged and ends the run."""
        monitor, si = self.monitor, self.integrator.S_INDEX
        try:
            out = self.integrator.sample(side, x, hold)
        except ControlError as exc:
            raise self.fail("control_singular", str(exc), t) from None
        s, ds = float(x[si]), float(x[si + 1])
        zmp, ratio = monitor.zmp_and_friction(out.f_x, out.f_z, out.m_y)
        failure = monitor.check_contact(t, self.step, s, ds, out.f_x, out.f_z, zmp, ratio)
        if failure is not None:
            l_d = self.controller.gait.zmp(s)
            self.log.record(side, x, out, self.stance_x, t, zmp, l_d, self.step)
            raise _Failed(failure)

    def graze(self, side: str, pieces: list[Piece]) -> Failure | None:
        """The swing foot's lowest point over `pieces` (the last two grid steps) by bounded Brent
        minimisation of the heel's and toe's heights along each piece's RK4 map; a `Failure` if it
        dips below the ground by more than the scuff tolerance. Each piece on its own phase's
        integrator (`integrator_at`: the two grid steps may span the switch to the rotation phase)."""
        monitor = self.monitor

        def lowest(h: float, integ: Integrator, x0: np.ndarray, hold) -> float:
            x = integ.step(side, x0, h, hold).x if h > 0.0 else x0
            _, z, pitch = integ.swing_pose(side, x)
            return min(heel_toe_heights(z, pitch, monitor.heel_x, monitor.toe_x))

        failure = None
        try:
            for x0, hold, t0, length in pieces:
                self.set_force_at(t0)
                integ = self.integrator_at(t0)
                best = minimize_scalar(lowest, bounds=(0.0, length), args=(integ, x0, hold), method="bounded",
                                       options={"xatol": GRAZE_XTOL})
                if best.fun < -monitor.scuff:
                    x = integ.step(side, x0, float(best.x), hold).x
                    s = float(x[integ.S_INDEX])
                    failure = Failure("scuffing", f"swing foot {-best.fun * 1e3:.3g} mm below the ground between "
                                      f"two samples (grazing) at s = {s:.4f}", t0 + float(best.x), self.step)
                    break
        except ControlError as exc:
            raise self.fail("control_singular", str(exc)) from None
        self.set_force_at(pieces[-1][2])  # the force of the grid step that goes on
        return failure

    def measures_replaced(self) -> bool:
        """Whether a tool replaced `measure` (on this run or on the class): then every measured control
        instant is Python's, none the native loop's."""
        return "measure" in vars(self) or type(self).measure is not _RUN_MEASURE

    def measure(self, side: str, x: np.ndarray, measurements: list[np.ndarray]) -> np.ndarray:
        """The state the controller acts on at a control instant: x with noise on q and q̇ (role order,
        q's draw first) and, with a delay of N periods, the joints of the measurement N instants back
        (the step's first while fewer exist); s and ṡ, the controller's own states, are exact."""
        integ, settings = self.integrator, self.settings
        q, dq = integ.roles(x)
        if self.rng is not None:
            noise = settings.noise
            q = q + noise.q_std * self.rng.standard_normal(6)
            dq = dq + noise.dq_std * self.rng.standard_normal(6)
        measurements.append(integ.enter(q, dq, 0.0, 0.0))
        if len(measurements) > (settings.delay.periods if settings.delay else 0) + 1:
            measurements.pop(0)  # keep the last N + 1: the oldest is the one the controller acts on
        si = integ.S_INDEX
        out = measurements[0].copy()
        out[si], out[si + 1] = x[si], x[si + 1]
        if integ is not self.flat:  # the foot's pitch and rate are measured exact (an IMU's)
            pi, ri = integ.PITCH_INDEX, integ.PITCH_RATE_INDEX
            out[pi], out[ri] = x[pi], x[ri]
        return out

    def push(self, side: str, push: Push, pieces: list[Piece], x_end: np.ndarray
             ) -> tuple[np.ndarray, list[Piece]] | None:
        """Apply `push` inside the grid step made of `pieces` (ending at `x_end`) where s crosses push.s:
        the crossing by Brent's method on the re-integrated s(h) in the piece that reaches it, there the
        jump of the joint velocities (`disturbance.push_jump`, the plant's model) or, for a finite push,
        the start of its force, then the rest of the step. Returns the state at the step's end and its
        pieces (for the touchdown search). A zero impulse is recorded and changes nothing (the step is
        not split: the undisturbed run, bit for bit). None, with nothing applied, when the swing foot
        lands before s reaches push.s."""
        integ, si = self.integrator, self.integrator.S_INDEX
        ends = [p[0] for p in pieces[1:]] + [x_end]
        i = next(j for j in range(self.phase_start(pieces), len(pieces)) if float(ends[j][si]) >= push.s)
        x0, hold, t0, length = pieces[i]
        rest = sum(p[3] for p in pieces[i + 1:])  # what the later pieces integrate, after this one's

        def gap(h: float) -> float:
            return float(integ.step(side, x0, h, hold).x[si]) - push.s

        try:
            self.set_force_at(t0)
            h = 0.0 if float(x0[si]) >= push.s else brentq(gap, 0.0, length, xtol=TOUCHDOWN_XTOL,
                                                             rtol=4 * np.finfo(float).eps, maxiter=200)
            x_p = integ.step(side, x0, h, hold).x if h > 0.0 else x0
            t_p = t0 + h
            if self.landed_before(side, x_p):
                self.set_force_at(pieces[-1][2])
                return None
            kept = pieces[:i] + ([(x0, hold, t0, h)] if h > 0.0 else [])
            if push.duration > 0.0:
                self.forces.add(t_p, push.duration, push.force, push)
                self.apply_force(side, x_p, t_p)
            else:
                q, dq = integ.roles(x_p)
                dq_jump, ground = integ.push_jump(side, x_p, push.impulse)
                pitch_jump = float(dq_jump[0]) if len(dq_jump) > 6 else 0.0  # on the toe: (θ̇_f, q̇) jump
                self.disturbances.append(PushRecord(push=push, time=t_p, s=float(x_p[si]), stance_side=side, q=q,
                                                    dq=dq, dq_jump=dq_jump[-6:], ground_impulse=ground,
                                                    foot_pitch_rate_jump=pitch_jump))
                if not any(push.impulse):
                    self.set_force_at(pieces[-1][2])
                    return x_end, pieces
                x_p = integ.jump_velocity(x_p, dq_jump)
        except ControlError as exc:
            raise self.fail("control_singular", str(exc)) from None
        x_end = self.integrate(side, x_p, hold, t_p, (length - h) + rest, kept)
        return x_end, kept

    def locate_touchdown(self, side: str, x_prev: np.ndarray, hold, dt: float) -> float:
        """h in [0, dt] where the RK4 step of length h from x_prev puts the swing sole at z = 0 (dt the
        length of the step from x_prev: the grid's, or a piece of it): Brent's method, in the extension
        on the native route (`_stepper.Stepper.locate_touchdown`, the loop's own) unless a tool replaced
        the integrator's calls on the instance."""
        integ = self.integrator
        if isinstance(integ, NativeIntegrator) and not _instrumented(integ):
            return integ.locate_touchdown(side, x_prev, hold, dt)

        def height(h: float) -> float:
            return integ.swing_height(side, integ.step(side, x_prev, h, hold).x)

        if integ.swing_height(side, x_prev) <= 0.0:
            return 0.0
        if height(dt) > 0.0:  # the grid sample's z <= 0 and this re-integration differ in round-off
            return dt
        return brent_root(height, 0.0, dt)[0]

    def touchdown(self, side: str, pieces: list[Piece], stance_x: float, t_start: float,
                  located: tuple | None = None) -> tuple[StepRecord, np.ndarray]:
        """The touchdown inside the grid step made of `pieces`, in the first piece that ends at or below
        the ground: its state, last checks and impact. `located`: (h, state, sample) of the touchdown
        in the single piece, as the native loop found them (`run_native`)."""
        integ, monitor = self.integrator, self.monitor
        try:
            i = next((j for j in range(self.phase_start(pieces), len(pieces) - 1)
                      if integ.swing_height(side, pieces[j + 1][0]) <= 0.0), len(pieces) - 1)
            x_prev, hold_prev, t_prev, length = pieces[i]
            self.set_force_at(t_prev)
            if located is None:
                h = self.locate_touchdown(side, x_prev, hold_prev, length)
                x = integ.step(side, x_prev, h, hold_prev).x if h > 0.0 else x_prev
                out = integ.sample(side, x, hold_prev)
            else:
                h, x, out = located
            self.t = t_prev + h
        except ControlError as exc:
            raise self.fail("control_singular", str(exc)) from None
        si = integ.S_INDEX
        s, ds = float(x[si]), float(x[si + 1])
        l_d = self.controller.gait.zmp(s)
        zmp, ratio = monitor.observe(out.f_x, out.f_z, out.m_y, l_d, out.tau_max, out.saturated)
        if located is None:  # the native loop logged the touchdown it located
            self.log.record(side, x, out, stance_x, self.t, zmp, l_d, self.step)
        rotating = integ is not self.flat
        # the touchdown instant is the step's last single-support sample: the contact must hold there too
        failure = (monitor.check_contact(self.t, self.step, s, ds, out.f_x, out.f_z, zmp, ratio)
                   or (monitor.check_heel(self.t, self.step, s, integ.foot(x)[0]) if rotating else None)
                   or monitor.check_landing(self.t, self.step, s, out.pitch))
        if failure is not None:
            raise _Failed(failure)
        q, dq = integ.roles(x)
        gait, mu = self.controller.gait, self.settings.mu
        # the native route's impacts in one extension call each, the same statements (`impact.native_impact`,
        # `impact.native_toe_impact`)
        on_native = isinstance(self.flat, NativeIntegrator)
        if rotating:  # the stance foot stands on its toe
            theta, dtheta = integ.foot(x)
            at_toe = native_toe_impact if on_native else toe_impact
            result = at_toe(self.plant, side, theta, q, dtheta, dq, stance_x, mu=mu, gait=gait)
        else:
            flat_impact = native_impact if on_native else impact
            result = flat_impact(self.plant, side, q, dq, stance_x, mu=mu, gait=gait)
        # the law's own restart: eq. 32 on the post-impact state (`Controller`), or a clock's (`TimeTracking`)
        sdot_plus = self.controller.sdot_after_impact(float(result.sdot))
        min_rz, max_ratio, min_toe, max_toe = monitor.step_statistics()
        record = StepRecord(
            index=self.step, stance_side=side, t_start=t_start, duration=self.t - t_start,
            length=result.stance_x - stance_x, s_at_touchdown=s, sdot_before_impact=ds,
            sdot_after_impact=sdot_plus, max_zmp_error=float(monitor.max_zmp_error),
            min_normal_force=float(min_rz), max_friction_ratio=float(max_ratio),
            max_abs_torque=float(monitor.max_abs_torque), saturated_samples=int(monitor.saturated_samples),
            impulse=result.impulse, impact_admissible=result.admissible, impact=result,
            rotation_start_time=self.rotation_time,
            max_foot_rotation=float(monitor.max_foot_pitch) if rotating else math.nan,
            min_toe_force=float(min_toe), max_toe_friction_ratio=float(max_toe))
        return record, self.flat.enter(result.q, result.dq, 0.0, sdot_plus)

    def walk(self, initial: InitialState, steps: int,
             on_step: Callable[[StepRecord], None] | None = None) -> SimulationResult:
        """Walk `steps` steps from `initial`; a failure ends the run and keeps what was computed."""
        integ = self.flat
        rotation = self.controller.gait.foot_rotation
        if rotation is not None and not initial.s < rotation.start:
            raise OptionError(f"a run of a rotation gait starts in its flat phase, s < s_r = {rotation.start}; "
                              f"got s = {initial.s}", option="initial", value=initial.s)
        x = integ.enter(initial.q, initial.dq, initial.s, initial.ds)
        side, stance_x, t = initial.side, float(initial.stance_x), 0.0
        if self.loop is not None:
            self.log.reserve(self.log_rows(steps))
        records: list[StepRecord] = []
        failure = None
        final = None
        wall = time.perf_counter()
        try:
            if not (np.all(np.isfinite(x)) and math.isfinite(stance_x)):
                state = np.concatenate((initial.q, initial.dq, (initial.s, initial.ds)))
                raise self.fail("non_finite", f"non-finite initial state {state.tolist()}", 0.0)
            for index in range(steps):
                self.step = index
                record, x = self.single_support(side, x, stance_x, t)
                records.append(record)
                if on_step is not None:
                    on_step(record)
                t = record.t_start + record.duration
                if not record.impact_admissible:
                    raise self.fail("inadmissible_impact", "; ".join(record.impact.violations()), t)
                side, stance_x = record.impact.new_side, record.impact.stance_x
                if not np.all(np.isfinite(x)):
                    raise self.fail("non_finite", "non-finite state after the impact", t)
            q, dq = integ.roles(x)
            si = integ.S_INDEX
            final = InitialState(side=side, q=q, dq=dq, s=float(x[si]), ds=float(x[si + 1]), stance_x=stance_x)
        except _Failed as exc:
            failure = exc.failure
        wall = time.perf_counter() - wall
        saturated = sum(r.saturated_samples for r in records)
        if failure is not None and len(records) == failure.step:  # failed before its impact: no record
            saturated += self.monitor.saturated_samples
        return SimulationResult(status="walking" if failure is None else "fell", failure=failure,
                                log=self.log.freeze(integ, self.plant), steps=tuple(records), final=final,
                                dt=self.settings.dt, control_rate=self.settings.control_rate, wall_time=wall,
                                rhs_evaluations=self.evaluations,
                                disturbances=tuple(sorted(self.disturbances, key=lambda r: r.time)),
                                saturated_samples=saturated)


def simulate(plant: Biped, controller: Controller, initial: InitialState, steps: int = 10,
             dt: float = DEFAULT_DT, control_rate: float | None = None, mu: float = DEFAULT_MU,
             max_step_time: float = DEFAULT_MAX_STEP_TIME, log_every: int = 1, *,
             lift_height: float = DEFAULT_LIFT_HEIGHT, scuff_tolerance: float = DEFAULT_SCUFF_TOLERANCE,
             touchdown_window: float = DEFAULT_TOUCHDOWN_WINDOW,
             on_step: Callable[[StepRecord], None] | None = None, route: str | None = None,
             pushes: tuple[Push, ...] = (), forces: tuple[Force, ...] = (), noise: SensorNoise | None = None,
             delay: Delay | None = None,
             torque_limit: float | str | tuple[float, ...] | None = None,
             settings: SimulationSettings | None = None) -> SimulationResult:
    """Walk `steps` steps of the controller's gait on `plant` from `initial` (module docstring).

    Args:
        plant: the simulated robot (its own model instance, which may differ from the controller's).
        controller: the law and its model of the robot.
        initial: the start (`initial_state_on_path`).
        steps: number of steps (single support and impact) to walk.
        dt, control_rate, mu, max_step_time, log_every, lift_height, scuff_tolerance, touchdown_window,
            route, pushes, forces, noise, delay, torque_limit: the fields of `SimulationSettings`, used when
            `settings` is None.
        on_step: called with each `StepRecord` as soon as its impact is computed (progress).
        settings: every run setting at once (then the keyword settings above must keep their defaults).

    `route` (`ROUTES`): "native" integrates in the stance models' native coordinates, in C++ around
    Pinocchio (`native`; the native loop runs the grid samples between events in one call); "reference"
    in role order through
    `Controller.command` and `Biped.support` with numpy; None (default) the native route when the
    extension is built. Both integrate the same equations; tests check that they agree to round-off.
    """
    if not steps >= 1:
        raise OptionError(f"must be >= 1, got {steps}", option="steps", value=steps)
    given = dict(dt=dt, control_rate=control_rate, mu=mu, max_step_time=max_step_time, log_every=log_every,
                 lift_height=lift_height, scuff_tolerance=scuff_tolerance, touchdown_window=touchdown_window,
                 route=route, pushes=tuple(pushes), forces=tuple(forces), noise=noise, delay=delay,
                 torque_limit=torque_limit)
    if settings is None:
        settings = SimulationSettings(**given)
    else:
        defaults = SimulationSettings()
        both = [name for name, value in given.items() if value != getattr(defaults, name)]
        if both:
            raise OptionError(f"given both in settings and as keywords ({', '.join(both)}): pass one of them",
                              option="settings", value=both)
    return Run.create(plant, controller, settings).walk(initial, steps, on_step)


#: `Run.measure` as the package defines it (`Run.measures_replaced`)
_RUN_MEASURE = Run.measure


def brent_root(f: Callable[[float], float], a: float, b: float, xtol: float = TOUCHDOWN_XTOL,
               rtol: float = 4 * np.finfo(float).eps, max_iter: int = 200) -> tuple[float, int]:
    """A root of f on [a, b] (f(a), f(b) of opposite signs or one zero) by Brent's method (R. P. Brent,
    Algorithms for Minimization without Derivatives, 1973, ch. 4), and the evaluations of f it took:
    the extension's `brent_root` statement for statement, so that both routes' touchdown searches take
    the same steps (scipy's brentq, a variant, stops within the same tolerance (xtol + rtol |b|) / 2
    after other iterations)."""
    fa, fb = f(a), f(b)
    evaluations = 2
    if fa == 0.0:
        return a, evaluations
    if fb == 0.0:
        return b, evaluations
    if (fa > 0.0) == (fb > 0.0):
        raise ValueError("Brent's method needs f(a) and f(b) of opposite signs")
    c, fc = a, fa
    d = e = b - a
    for _ in range(max_iter):
        if (fb > 0.0) == (fc > 0.0):  # the root left [b, c]: the bracket is [a, b] again
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):  # b the best estimate
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 0.5 * (xtol + rtol * abs(b))
        m = 0.5 * (c - b)
        if fb == 0.0 or abs(m) <= tol:
            return b, evaluations
        if abs(e) < tol or abs(fa) <= abs(fb):
            d = e = m  # the last steps did not shrink |f|: bisect
        else:
            sr = fb / fa
            if a == c:  # secant through a and b
                p, q = 2.0 * m * sr, 1.0 - sr
            else:  # inverse quadratic through a, b and c
                qa, rb = fa / fc, fb / fc
                p = sr * (2.0 * m * qa * (qa - rb) - (b - a) * (rb - 1.0))
                q = (qa - 1.0) * (rb - 1.0) * (sr - 1.0)
            if p > 0.0:
                q = -q
            else:
                p = -p
            # accept the step if it lands inside the bracket's inner three quarters and shrinks faster
            # than the step before last
            if 2.0 * p < min(3.0 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else (tol if m > 0.0 else -tol)
        fb = f(b)
        evaluations += 1
    raise RuntimeError(f"Brent's method did not converge in {max_iter} iterations")


def _instrumented(integrator) -> bool:
    """Whether a test or a tool replaced the integrator's sample, step or swing height calls on the
    instance: then every one of them goes through Python, none through the native loop or search."""
    return not {"advance", "step", "sample", "swing_height"}.isdisjoint(vars(integrator))


def _per_walk(value, kind: type, name: str, n: int) -> list:
    """`value` (one `kind`, or a sequence of n of them) as a list of n."""
    if value is None or isinstance(value, kind):
        return [value] * n
    values = list(value)
    if len(values) != n or not all(isinstance(v, kind) for v in values):
        raise OptionError(f"must be one {kind.__name__} or a sequence of {n} (one per walk), got "
                          f"{len(values)} values", option=name, value=len(values))
    return values


def simulate_many(plant: Biped | Sequence[Biped], controller: Controller | Sequence[Controller],
                  initials: InitialState | Sequence[InitialState], steps: int = 10, *,
                  settings: SimulationSettings | Sequence[SimulationSettings] | None = None,
                  threads: int | None = None) -> list[SimulationResult]:
    """Independent walks, walk i being `simulate(plant_i, controller_i, initials_i, steps, settings=settings_i)`
    to the bit (but its `wall_time`), on `threads` threads (default: one per core); each of `plant`,
    `controller`, `initials` and `settings` is one value for every walk or a sequence of one per walk.

    On the native route a walk spends its time in the extension's single-support loop, which runs
    without the GIL, so walks on other threads run meanwhile. Walks share no mutable object: each
    thread walks on its own copy of each plant (`copy.deepcopy`), and each walk has its own extension
    objects (`Run.create(..., private=True)`: its laws, steppers, both phases'), built one walk at a time.
    A walk on the reference route (numpy, under the GIL throughout) runs alone, as `simulate` runs it.
    """
    # the first sequence given says how many walks
    n = next((len(v) for v in (plant, controller, initials, settings)
              if v is not None and not isinstance(v, (Biped, Controller, InitialState, SimulationSettings))), 1)
    plants = _per_walk(plant, Biped, "plant", n)
    controllers = _per_walk(controller, Controller, "controller", n)
    starts = _per_walk(initials, InitialState, "initials", n)
    configs = [s or SimulationSettings() for s in _per_walk(settings, SimulationSettings, "settings", n)]
    if not (isinstance(steps, int) and steps >= 1):
        raise OptionError(f"must be an integer >= 1, got {steps!r}", option="steps", value=steps)
    threads = (os.cpu_count() or 1) if threads is None else threads
    if not (isinstance(threads, int) and threads >= 1):
        raise OptionError(f"must be an integer >= 1, got {threads!r}", option="threads", value=threads)
    serial = threading.Lock()  # building a run, and a reference-route walk, hold it
    local = threading.local()
    errors = np.geterr()  # numpy's error handling is per thread: the walks take the caller's

    def walk(i: int) -> SimulationResult:
        with np.errstate(**errors):
            with serial:
                copies = local.__dict__.setdefault("plants", {})
                if id(plants[i]) not in copies:
                    copies[id(plants[i])] = copy.deepcopy(plants[i])
                run = Run.create(copies[id(plants[i])], controllers[i], configs[i], private=True)
                if not isinstance(run.flat, NativeIntegrator):
                    return run.walk(starts[i], steps)
            return run.walk(starts[i], steps)

    if threads == 1 or n == 1:
        return [walk(i) for i in range(n)]
    with ThreadPoolExecutor(max_workers=min(threads, n), thread_name_prefix="zmp-walk") as pool:
        return list(pool.map(walk, range(n)))


__all__ = [
    "FAILURE_REASONS", "ROUTES", "Failure", "InitialState", "SimulationLog", "SimulationResult",
    "SimulationSettings", "StepRecord", "initial_state_on_path", "simulate", "simulate_many",
]
