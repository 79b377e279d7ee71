"""Hybrid walking simulator: single support by RK4, touchdown located inside the step, impact, leg swap.

The plant and the controller are separate (DESIGN.md, last section). The plant is a `Biped` whose
constrained single-support dynamics M q̈ + h = τ (stance sole a bilateral contact) are integrated;
the controller computes τ and s̈ from the plant's state with its own `Biped`. The integrated state is
x = (q, q̇, s, ṡ) in role order, with

    ẋ = (q̇, M_plant⁻¹ (τ - h_plant), ṡ, s̈),      (τ, s̈) = controller(q, q̇, s, ṡ).

Continuous mode: the controller is evaluated at every RK4 stage. Sampled-data mode (`control_rate`):
τ and s̈ are computed at the control instants and held (zero-order hold) over the control period,
the plant still integrated by RK4 at `dt`; the control clock restarts at each touchdown (the contact
switch triggers the controller). Ground reaction, ZMP and the failure checks are evaluated at the
grid samples from the plant's own wrench at its own q̈.

Routes (`route`): "native" (the default) integrates the same equations in the native coordinates of
the stance models re-rooted at the stance sole (`StanceModel`): x = (0, 0, 0, y, 0, 0, 0, ẏ, s, ṡ)
with y = S q, each grid sample and its RK4 step one call of the C++ extension (`native`): one crba
and one nonLinearEffects per controller evaluation feed the law, the ground wrench, the swing sole and,
when the plant's model equals the controller's, the plant's ÿ (Cholesky); a plant with other dynamics
gets its ÿ from its own welded stance model's ABA and its wrench from its own terms. Role order only
in the log (converted once, at the end) and at impacts. "reference" is the role-ordered numpy route
(`Controller.command`, `Biped.support`, Cholesky). `tests/test_fastpath.py` shows the two agree to
round-off, step by step.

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
  than `scuff_tolerance` before the touchdown event, or the sole origin reaches the ground at
  s < 1 - `touchdown_window`, or it lands with heel or toe below the ground by more than
  `scuff_tolerance` (not flat). At s = 0 the swing foot still rests on the ground: that is not scuffing;
- "no_touchdown": no touchdown within `max_step_time` of the step's start, or s > 1 + `touchdown_window`;
- "non_finite": a non-finite state;
- "inadmissible_impact": the impact violates an admissibility condition (`ImpactResult.violations`);
- "control_singular": the controller raised `ControlError` (eq. 28's denominator vanished).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.optimize import brentq

from . import native
from .controller import Controller
from .description import SIDES
from .errors import ControlError, OptionError
from .gait import Gait
from .impact import DEFAULT_MU, ImpactResult, impact
from .model import Biped, StanceModel

FAILURE_REASONS: tuple[str, ...] = (
    "zmp_off_sole", "foot_lift", "slip", "fell_back", "scuffing", "no_touchdown", "non_finite",
    "inadmissible_impact", "control_singular",
)
#: Default integration step [s].
DEFAULT_DT = 1e-3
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

    def __post_init__(self) -> None:
        if self.reason not in FAILURE_REASONS:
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

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class StepRecord:
    """One single-support phase and the impact that ends it.

    `max_zmp_error` max |l - l_d(s)| [m], `min_normal_force` min R_z [N], `max_friction_ratio`
    max |R_x|/R_z, all over every grid sample of the step (not only the logged ones) and the touchdown
    state; `length` the landing sole's x minus the stance sole's x [m]; `s_at_touchdown`.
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
    impulse: np.ndarray
    impact_admissible: bool
    impact: ImpactResult


@dataclass(frozen=True)
class SimulationResult:
    """`status` "walking" (all steps done) or "fell" (`failure` says why); `final` the state after the
    last impact (None if the run failed); `wall_time` [s] and `rhs_evaluations` (right-hand sides
    evaluated; the native route recomputes the first RK4 stage at each touchdown re-integration, where
    the reference route reuses it, so its count is a few dozen higher per step)."""

    status: str
    failure: Failure | None
    log: SimulationLog
    steps: tuple[StepRecord, ...]
    final: InitialState | None
    dt: float
    control_rate: float | None
    wall_time: float
    rhs_evaluations: int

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


def sample_passes(r_z: float, zmp: float, ratio: float, ds: float, z: float, pitch: float, elapsed: float,
                  s: float, limits: tuple[float, float, float, float, float, float]) -> bool:
    """Whether a grid sample passes every check of `_Run.check`, with `limits` = (heel_x, toe_x, μ,
    scuff tolerance, max step time, s_high): the hot path's test, so that only a sample that may fail
    pays for `check`, which alone decides and names the failure (NaN makes this False, not `check`)."""
    heel_x, toe_x, mu, scuff, max_step_time, s_high = limits
    sn = math.sin(pitch)
    return (r_z > 0.0 and heel_x <= zmp <= toe_x and ratio <= mu and ds > 0.0
            and min(z - sn * heel_x, z - sn * toe_x) >= -scuff and elapsed <= max_step_time and s <= s_high)


class _Log:
    """The logged samples as they come, one tuple per sample: the integrated state x in the run's own
    layout, τ as the right-hand side has it, the swing sole pose, t, ZMP, l_d, R_x, R_z, the stance x,
    side and step. Every x, τ and pose the run logs is a fresh object it never writes again, so a
    sample costs one list append; `freeze` converts them to the `SimulationLog` arrays at once (role
    order, floating configurations)."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def __len__(self) -> int:
        return len(self.rows)

    def freeze(self, run: "_Run") -> SimulationLog:
        n = len(self.rows)
        width = run.STATE_WIDTH
        if n:
            xs, taus, poses, *scalars = zip(*self.rows)
            x, tau, pose = np.array(xs, dtype=float), np.array(taus, dtype=float), np.array(poses, dtype=float)
            t, zmp, l_d, r_x, r_z, stance_x = (np.array(v, dtype=float) for v in scalars[:6])
            side_idx, step = (np.array(v, dtype=int) for v in scalars[6:])
        else:
            x, tau, pose = np.empty((0, width)), np.empty((0, 6)), np.empty((0, 3))
            t = zmp = l_d = r_x = r_z = stance_x = np.empty(0)
            side_idx = step = np.empty(0, dtype=int)
        q, dq = run.roles_rows(x)
        q_f = np.empty((n, run.plant.model.nq))
        for i, side in enumerate(SIDES):
            rows = side_idx == i
            if rows.any():
                q_f[rows] = run.plant.configurations(side, q[rows], stance_x[rows])
        si = run.S_INDEX
        fields = dict(t=t, q=q, dq=dq, s=x[:, si], ds=x[:, si + 1], tau=run.roles_tau(tau), zmp=zmp,
                      zmp_desired=l_d, reaction=np.column_stack((r_x, r_z)), swing_pose=pose,
                      stance_side=side_idx, stance_x=stance_x, step=step, q_f=q_f)
        for name, arr in fields.items():
            arr = np.array(arr)
            arr.setflags(write=False)
            fields[name] = arr
        return SimulationLog(**fields)


class _Failed(Exception):
    def __init__(self, failure: Failure):
        self.failure = failure


class _Run:
    """One simulation run on the reference route: role-ordered state x = (q, q̇, s, ṡ) (14), the
    controller's `command` and the plant's `support` / Cholesky forward dynamics at every stage.

    `single_support` (the hybrid logic: checks, statistics, logging, touchdown) is shared with
    `_NativeRun`, which overrides the state layout and the right-hand side only.
    """

    #: index of s in the state (ṡ follows), and the state's size
    S_INDEX = 12
    STATE_WIDTH = 14

    def __init__(self, plant: Biped, controller: Controller, dt: float, n_hold: int | None, mu: float,
                 max_step_time: float, log_every: int, lift_height: float, scuff_tolerance: float,
                 touchdown_window: float):
        self.plant = plant
        self.controller = controller
        self.gait = controller.gait
        self.dt = dt
        self.n_hold = n_hold
        self.mu = mu
        self.max_step_time = max_step_time
        self.log_every = log_every
        self.lift_height = lift_height
        self.scuff_tolerance = scuff_tolerance
        self.touchdown_window = touchdown_window
        self.heel_x = plant.description.heel_x
        self.toe_x = plant.description.toe_x
        self.log = _Log()
        self.evaluations = 0
        self.step = 0
        self.t = 0.0

    # -- state layout -------------------------------------------------------------------------
    def enter(self, side: str, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
        """The integrated state of a step starting at (q, q̇, s, ṡ) in role order."""
        return np.concatenate((q, dq, (s, ds)))

    def roles(self, side: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in role order at the integrated state x."""
        return x[:6], x[6:12]

    def roles_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in role order for rows of integrated states."""
        return x[:, :6], x[:, 6:12]

    def roles_tau(self, tau: np.ndarray) -> np.ndarray:
        """τ in role order from the right-hand side's τ (rows or one vector)."""
        return tau

    # -- dynamics -----------------------------------------------------------------------------
    def stage(self, side: str, x: np.ndarray, hold: tuple[np.ndarray, float] | None, full: bool = False,
              stance_x: float = 0.0):
        """ẋ at x, with (τ, s̈) from the controller (hold None) or held, and τ.

        `full`: also the plant's `SingleSupport` (swing sole, ground wrench) and q̈, for the checks and
        the log; otherwise only the plant's (M, h) are formed (RK4's inner stages).
        """
        q = x[:6]
        dq = x[6:12]
        if hold is None:
            try:
                tau, sddot = self.controller.command(side, q, dq, x[12], x[13])
            except ControlError as exc:
                raise _Failed(Failure("control_singular", str(exc), self.t, self.step)) from None
        else:
            tau, sddot = hold
        if full:
            support = self.plant.support(side, q, dq, stance_x)
            M, h = support.M, support.h
        else:
            support = None
            M, h = self.plant.stance_model(side).terms(q, dq)[:2]
        ddq = solve_spd(M, tau - h)
        self.evaluations += 1
        dx = np.empty(14)
        dx[:6] = dq
        dx[6:12] = ddq
        dx[12] = x[13]
        dx[13] = sddot
        return dx, tau, support, ddq

    def sample(self, side: str, x: np.ndarray, hold, stance_x: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """At a grid sample: (ẋ, τ, swing sole world pose (x, z, pitch), plant ground wrench λ)."""
        k1, tau, support, ddq = self.stage(side, x, hold, True, stance_x)
        return k1, tau, support.swing_pose, support.wrench(ddq)

    def advance(self, side: str, x: np.ndarray, h: float, hold, control_now: bool, stance_x: float):
        """The grid sample at x and the RK4 step of length h from it: (x_new, finite, ẋ, τ, swing sole
        pose, wrench, hold). `control_now`: a control instant of the sampled-data mode, whose (τ, s̈)
        is computed here and returned as the new hold."""
        if control_now:
            hold = self.control(side, x)
        k1, tau, pose, wrench = self.sample(side, x, hold, stance_x)
        x_new, finite = self.rk4(side, x, h, k1, hold)
        return x_new, finite, k1, tau, pose, wrench, hold

    def rk4(self, side: str, x: np.ndarray, h: float, k1: np.ndarray, hold) -> tuple[np.ndarray, bool]:
        """One classical RK4 step of length h from x, with k1 = ẋ(x) already known; and whether it is finite."""
        k2 = self.stage(side, x + (0.5 * h) * k1, hold)[0]
        k3 = self.stage(side, x + (0.5 * h) * k2, hold)[0]
        k4 = self.stage(side, x + h * k3, hold)[0]
        x_new = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        return x_new, bool(np.all(np.isfinite(x_new)))

    def control(self, side: str, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(τ, s̈) at a control instant of the sampled-data mode."""
        try:
            return self.controller.command(side, x[:6], x[6:12], x[12], x[13])
        except ControlError as exc:
            raise _Failed(Failure("control_singular", str(exc), self.t, self.step)) from None

    def swing_height(self, side: str, x: np.ndarray) -> float:
        """Height of the swing sole origin [m] (plant kinematics)."""
        return float(self.plant.stance_model(side).swing_sole(x[:6], x[6:12])[0][1])

    # -- logging ------------------------------------------------------------------------------
    def record(self, side: str, x: np.ndarray, tau: np.ndarray, pose, zmp: float, l_d: float,
               wrench, stance_x: float) -> None:
        self.log.rows.append((x, tau, pose, self.t, zmp, l_d, wrench[0], wrench[1], stance_x,
                              _SIDE_INDEX[side], self.step))

    # -- one single-support phase and its impact ---------------------------------------------
    def single_support(self, side: str, x: np.ndarray, stance_x: float, t_start: float
                       ) -> tuple[StepRecord, np.ndarray]:
        """Integrate from x until touchdown; apply the impact. Returns the record and the new x."""
        dt, gait = self.dt, self.gait
        heel_x, toe_x, scuff = self.heel_x, self.toe_x, self.scuff_tolerance
        log_every = self.log_every
        s_high = 1.0 + self.touchdown_window
        limits = (heel_x, toe_x, self.mu, scuff, self.max_step_time, s_high)
        si = self.S_INDEX
        zmp_start, zmp_slope = gait.zmp_start, gait.zmp_end - gait.zmp_start  # l_d(s), `Gait.zmp`
        armed = False
        max_zmp_err, min_rz, max_fric = 0.0, math.inf, 0.0
        hold = None
        prev = None
        k = 0
        while True:
            self.t = t_start + k * dt
            control_now = self.n_hold is not None and k % self.n_hold == 0
            x_new, finite, k1, tau, pose, wrench, hold = self.advance(side, x, dt, hold, control_now, stance_x)
            z = pose[1]
            if armed and z <= 0.0:
                x_prev, k1_prev, hold_prev, t_prev = prev
                h = self.locate_touchdown(side, x_prev, k1_prev, hold_prev)
                x = self.rk4(side, x_prev, h, k1_prev, hold_prev)[0] if h > 0.0 else x_prev
                self.t = t_prev + h
                k1, tau, pose, wrench = self.sample(side, x, hold_prev, stance_x)
                zmp = -wrench[2] / wrench[1]
                l_d = gait.zmp(x[si])
                max_zmp_err = max(max_zmp_err, abs(zmp - l_d))
                min_rz = min(min_rz, wrench[1])
                ratio = abs(wrench[0]) / wrench[1] if wrench[1] > 0 else math.inf
                max_fric = max(max_fric, ratio)
                self.record(side, x, tau, pose, zmp, l_d, wrench, stance_x)
                # the touchdown instant is the step's last single-support sample: the contact must hold there too
                failure = self.check_contact(float(x[si]), float(x[si + 1]), float(wrench[0]), float(wrench[1]),
                                             zmp, ratio, heel_x, toe_x)
                if failure is not None:
                    raise _Failed(failure)
                return self.touchdown(side, x, pose, stance_x, t_start, max_zmp_err, min_rz, max_fric)
            r_x, r_z = float(wrench[0]), float(wrench[1])
            zmp = -float(wrench[2]) / r_z if r_z != 0.0 else math.nan
            s, ds = float(x[si]), float(x[si + 1])
            l_d = zmp_start + zmp_slope * s
            err = abs(zmp - l_d)
            if err > max_zmp_err:
                max_zmp_err = err
            if r_z < min_rz:
                min_rz = r_z
            ratio = abs(r_x) / r_z if r_z > 0.0 else math.inf
            if ratio > max_fric:
                max_fric = ratio
            failure = None
            if not sample_passes(r_z, zmp, ratio, ds, z, pose[2], self.t - t_start, s, limits):
                failure = self.check(pose, s, ds, r_x, r_z, zmp, ratio, t_start, heel_x, toe_x, scuff, s_high)
            if failure is not None or k % log_every == 0:
                self.record(side, x, tau, pose, zmp, l_d, wrench, stance_x)
            if failure is not None:
                raise _Failed(failure)
            # Right after an impact (s = 0) the swing foot rests on the ground and must first lift; a
            # run started mid-step (s > 0) with the swing sole in the air is armed at once.
            if not armed and (z > self.lift_height or (k == 0 and s > 0.0 and z > 0.0)):
                armed = True
            if not finite:
                raise _Failed(Failure("non_finite", f"non-finite state after the RK4 step from t = {self.t:.6f} s",
                                      self.t + dt, self.step))
            prev = (x, k1, hold, self.t)
            x = x_new
            k += 1

    def check(self, pose: np.ndarray, s: float, ds: float, r_x: float, r_z: float, zmp: float, ratio: float,
              t_start: float, heel_x: float, toe_x: float, scuff: float, s_high: float) -> Failure | None:
        """The single-support failure checks at one grid sample (module docstring, in that order)."""
        failure = self.check_contact(s, ds, r_x, r_z, zmp, ratio, heel_x, toe_x)
        if failure is not None:
            return failure
        t, step = self.t, self.step
        z, pitch = pose[1], pose[2]
        sn = math.sin(pitch)
        low = min(z - sn * heel_x, z - sn * toe_x)
        if low < -scuff:
            return Failure("scuffing", f"swing foot {(-low) * 1e3:.3g} mm below the ground before touchdown "
                           f"at s = {s:.4f}", t, step)
        if t - t_start > self.max_step_time:
            return Failure("no_touchdown", f"no touchdown within {self.max_step_time} s (s = {s:.4f})", t, step)
        if s > s_high:
            return Failure("no_touchdown", f"s = {s:.4f} > {s_high} without touchdown", t, step)
        return None

    def check_contact(self, s: float, ds: float, r_x: float, r_z: float, zmp: float, ratio: float,
                      heel_x: float, toe_x: float) -> Failure | None:
        """The stance foot's contact (R_z > 0, ZMP on the sole, friction cone) and ṡ > 0 at one sample."""
        t, step = self.t, self.step
        if not r_z > 0.0:
            return Failure("foot_lift", f"normal force R_z = {r_z:.4g} N <= 0 at s = {s:.4f}", t, step)
        if not heel_x <= zmp <= toe_x:
            return Failure("zmp_off_sole", f"ZMP {zmp:.4g} m off the sole [{heel_x}, {toe_x}] m at s = {s:.4f}",
                           t, step)
        if ratio > self.mu:
            return Failure("slip", f"friction ratio |R_x|/R_z = {ratio:.4g} > mu = {self.mu} "
                           f"(R_x = {r_x:.4g} N, R_z = {r_z:.4g} N) at s = {s:.4f}", t, step)
        if not ds > 0.0:
            return Failure("fell_back", f"sdot = {ds:.4g} 1/s <= 0 at s = {s:.4f}", t, step)
        return None

    def locate_touchdown(self, side: str, x_prev: np.ndarray, k1_prev: np.ndarray, hold) -> float:
        """h in [0, dt] where the RK4 step of length h from x_prev puts the swing sole at z = 0."""
        def height(h: float) -> float:
            return self.swing_height(side, self.rk4(side, x_prev, h, k1_prev, hold)[0])

        if self.swing_height(side, x_prev) <= 0.0:
            return 0.0
        if height(self.dt) > 0.0:  # the grid sample's z <= 0 and this re-integration differ in round-off
            return self.dt
        return brentq(height, 0.0, self.dt, xtol=TOUCHDOWN_XTOL, rtol=4 * np.finfo(float).eps, maxiter=200)

    def touchdown(self, side: str, x: np.ndarray, pose: np.ndarray, stance_x: float, t_start: float,
                  max_zmp_err: float, min_rz: float, max_fric: float) -> tuple[StepRecord, np.ndarray]:
        t, step = self.t, self.step
        si = self.S_INDEX
        s = x[si]
        if s < 1.0 - self.touchdown_window:
            raise _Failed(Failure("scuffing", f"swing sole reached the ground early, at s = {s:.4f} "
                                  f"< {1.0 - self.touchdown_window}", t, step))
        pitch = pose[2]
        sn = math.sin(pitch)
        low = min(-sn * self.heel_x, -sn * self.toe_x)
        if low < -self.scuff_tolerance:
            raise _Failed(Failure("scuffing", f"swing sole landed not flat: pitch {pitch:.4g} rad puts the "
                                  f"{'toe' if -sn * self.toe_x < -sn * self.heel_x else 'heel'} "
                                  f"{-low * 1e3:.3g} mm below the ground", t, step))
        q, dq = self.roles(side, x)
        result = impact(self.plant, side, q, dq, stance_x, mu=self.mu, gait=self.gait)
        record = StepRecord(
            index=step, stance_side=side, t_start=t_start, duration=t - t_start,
            length=result.stance_x - stance_x, s_at_touchdown=float(s), sdot_before_impact=float(x[si + 1]),
            sdot_after_impact=float(result.sdot), max_zmp_error=float(max_zmp_err),
            min_normal_force=float(min_rz), max_friction_ratio=float(max_fric), impulse=result.impulse,
            impact_admissible=result.admissible, impact=result)
        return record, self.enter(result.new_side, result.q, result.dq, 0.0, float(result.sdot))


class _NativeRun(_Run):
    """The fast route: the same hybrid logic, each grid sample and its RK4 step in the extension.

    x = (q9, v9, s, ṡ) with q9 = (0, 0, 0, y), y = S q (`native`, `StanceModel`). The extension's
    `Stepper` holds the controller's laws (`Controller.native`) and copies of the plant's floating and
    welded stance models of both sides; conversion to role order happens only when logging and at
    impacts. Plant and controller share the native coordinates because S depends only on the joint
    layout (`StanceModel.ORDER`, `SIGN`), not on the masses.
    """

    S_INDEX = native.S_IDX
    STATE_WIDTH = native.STATE_SIZE

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._build()

    def _build(self) -> None:
        self._laws = {side: self.controller.native(side) for side in SIDES}
        self._stepper = native.stepper(self.plant, self.controller)
        self._advance, self._sample, self._step = self._stepper.advance, self._stepper.sample, self._stepper.step

    def single_support(self, side: str, x: np.ndarray, stance_x: float, t_start: float
                       ) -> tuple[StepRecord, np.ndarray]:
        # the controller may have been given another gait, gains or model between steps (`on_step`):
        # the reference route reads it at every call, this one at the start of every step
        if any(self.controller.native(s) is not law for s, law in self._laws.items()):
            self._build()
        return super().single_support(side, x, stance_x, t_start)

    def enter(self, side: str, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
        return native.native_state(q, dq, s, ds)

    def roles(self, side: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (StanceModel.from_native(x[native.Y0:native.Y0 + 6]),
                StanceModel.from_native(x[native.DY0:native.DY0 + 6]))

    def roles_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (StanceModel.from_native(x[:, native.Y0:native.Y0 + 6]),
                StanceModel.from_native(x[:, native.DY0:native.DY0 + 6]))

    def roles_tau(self, tau: np.ndarray) -> np.ndarray:
        return StanceModel.from_native(tau)

    def _singular(self, side: str) -> _Failed:
        return _Failed(Failure("control_singular", str(self._laws[side].singular()), self.t, self.step))

    @staticmethod
    def _mode(hold) -> tuple:
        return (native.CONTINUOUS,) if hold is None else (native.HOLD, hold[0], hold[1])

    def advance(self, side: str, x: np.ndarray, h: float, hold, control_now: bool, stance_x: float):
        # out = (x_new, τ_y, s̈, F_x, F_z, M_y, sole x, sole z, pitch, finite)
        i = _SIDE_INDEX[side]
        try:
            if control_now:
                out = self._advance(i, x, h, native.CONTROL_AND_HOLD)
                hold = (out[1], out[2])
            elif hold is None:
                out = self._advance(i, x, h, native.CONTINUOUS)
            else:
                out = self._advance(i, x, h, native.HOLD, hold[0], hold[1])
        except native.Singular:
            raise self._singular(side) from None
        self.evaluations += 4
        return out[0], out[9], None, out[1], (out[6] + stance_x, out[7], out[8]), out[3:6], hold

    def sample(self, side: str, x: np.ndarray, hold, stance_x: float):
        try:
            tau, _, f_x, f_z, m_y, sole_x, sole_z, pitch = self._sample(_SIDE_INDEX[side], x, *self._mode(hold))
        except native.Singular:
            raise self._singular(side) from None
        self.evaluations += 1
        return None, tau, (sole_x + stance_x, sole_z, pitch), (f_x, f_z, m_y)

    def rk4(self, side: str, x: np.ndarray, h: float, k1: np.ndarray | None, hold) -> tuple[np.ndarray, bool]:
        """The RK4 step from x (its first stage recomputed by the extension: `k1` is not used)."""
        try:
            out = self._step(_SIDE_INDEX[side], x, h, *self._mode(hold))
        except native.Singular:
            raise self._singular(side) from None
        self.evaluations += 4
        return out

    def swing_height(self, side: str, x: np.ndarray) -> float:
        return self._stepper.swing_height(_SIDE_INDEX[side], x)


def simulate(plant: Biped, controller: Controller, initial: InitialState, steps: int = 10,
             dt: float = DEFAULT_DT, control_rate: float | None = None, mu: float = DEFAULT_MU,
             max_step_time: float = DEFAULT_MAX_STEP_TIME, log_every: int = 1, *,
             lift_height: float = DEFAULT_LIFT_HEIGHT, scuff_tolerance: float = DEFAULT_SCUFF_TOLERANCE,
             touchdown_window: float = DEFAULT_TOUCHDOWN_WINDOW,
             on_step: Callable[[StepRecord], None] | None = None, route: str = "native") -> SimulationResult:
    """Walk `steps` steps of the controller's gait on `plant` from `initial` (module docstring).

    `on_step`, if given, is called with each `StepRecord` as soon as its impact is computed (progress).

    `route` (`ROUTES`): "native" (default) integrates in the stance models' native coordinates, one
    C++ call around Pinocchio per grid sample and RK4 step (`native`); "reference" in role order
    through `Controller.command` and `Biped.support` with numpy. Both integrate the same equations;
    tests check that they agree to round-off.

    `control_rate` [Hz]: None for the continuous controller; otherwise the sampled-data mode, whose
    period must be an integer multiple of `dt` (`OptionError` otherwise).
    """
    if not steps >= 1:
        raise OptionError(f"must be >= 1, got {steps}", option="steps", value=steps)
    if not dt > 0.0:
        raise OptionError(f"must be positive, got {dt}", option="dt", value=dt)
    if not log_every >= 1:
        raise OptionError(f"must be >= 1, got {log_every}", option="log_every", value=log_every)
    n_hold = None
    if control_rate is not None:
        if not control_rate > 0.0:
            raise OptionError(f"must be positive, got {control_rate}", option="control_rate", value=control_rate)
        ratio = 1.0 / (control_rate * dt)
        n_hold = int(round(ratio))
        if n_hold < 1 or abs(ratio - n_hold) > 1e-9 * ratio:
            raise OptionError(f"the control period 1/{control_rate} s is not an integer multiple of dt = {dt} s "
                              f"(ratio {ratio:.9g}); choose dt dividing the period", option="control_rate",
                              value=control_rate)
    if route not in ROUTES:
        raise OptionError(f"must be one of {ROUTES}, got {route!r}", option="route", value=route)
    run = (_NativeRun if route == "native" else _Run)(plant, controller, dt, n_hold, mu, max_step_time, log_every,
                                                      lift_height, scuff_tolerance, touchdown_window)
    x = run.enter(initial.side, initial.q, initial.dq, initial.s, initial.ds)
    side, stance_x, t = initial.side, float(initial.stance_x), 0.0
    records: list[StepRecord] = []
    failure = None
    final = None
    wall = time.perf_counter()
    try:
        if not (np.all(np.isfinite(x)) and math.isfinite(stance_x)):
            state = np.concatenate((initial.q, initial.dq, (initial.s, initial.ds)))
            raise _Failed(Failure("non_finite", f"non-finite initial state {state.tolist()}", 0.0, 0))
        for index in range(steps):
            run.step = index
            record, x = run.single_support(side, x, stance_x, t)
            records.append(record)
            if on_step is not None:
                on_step(record)
            t = record.t_start + record.duration
            if not record.impact_admissible:
                raise _Failed(Failure("inadmissible_impact", "; ".join(record.impact.violations()),
                                      t, index))
            side, stance_x = record.impact.new_side, record.impact.stance_x
            if not np.all(np.isfinite(x)):
                raise _Failed(Failure("non_finite", "non-finite state after the impact", t, index))
        q, dq = run.roles(side, x)
        si = run.S_INDEX
        final = InitialState(side=side, q=q, dq=dq, s=float(x[si]), ds=float(x[si + 1]), stance_x=stance_x)
    except _Failed as exc:
        failure = exc.failure
    wall = time.perf_counter() - wall
    return SimulationResult(status="walking" if failure is None else "fell", failure=failure,
                            log=run.log.freeze(run), steps=tuple(records), final=final, dt=dt,
                            control_rate=control_rate, wall_time=wall, rhs_evaluations=run.evaluations)


__all__ = [
    "FAILURE_REASONS", "ROUTES", "Failure", "InitialState", "SimulationLog", "SimulationResult", "StepRecord",
    "initial_state_on_path", "simulate",
]
