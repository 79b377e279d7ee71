"""ZMP path-following controller (seed section IV, corrected: docs/method.md, "Control law").

The joints track the path q_d(s); the path parameter s is a controller state whose acceleration s̈ is
a supplementary input chosen so that the ZMP sits on l_d(s) at every instant, transients included:

    e = q_d(s) - q,   ė = q_d'(s) ṡ - q̇                                        (eqs. 17-18)
    q̈ = q_d'(s) s̈ + v,   v = q_d''(s) ṡ² + ψ(e, ė)                              (eqs. 23-24)
    s̈ = -[(N_0 + l_d N_L) v + h_0 + l_d h_l] / [(N_0 + l_d N_L) q_d']          (eq. 28)
    τ = M (q_d' s̈ + v) + h                                                      (eq. 29)

The ZMP row (N_0 + l N_L, h_0 + l h_l) of eq. 10 is taken from the ground wrench of the constrained
model, `model.zmp_row` (M_y + l F_z = 0), which the tests verify equal to the centroidal route.
Everything is evaluated at the actual state with the controller's own `Biped`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import native
from .errors import ControlError
from .gait import Gait
from .model import Biped, SingleSupport, zmp_row

#: Finite-time exponent ν of the Bhat-Bernstein feedback (dimensionless, 0 < ν < 1).
DEFAULT_NU = 0.7
#: Time scale ε of the feedback [s]. With ν = 0.7 an error of 0.05 rad at rest settles in 0.235 s
#: (exact error dynamics ë = -ψ, RK4 at 10 µs); peak |ψ| = |0.05|^(ν/(2-ν)) / ε² = 20 rad/s².
DEFAULT_EPSILON = 0.1
#: Smallest admissible |(N_0 + l_d N_L) q_d'| relative to |N_0 + l_d N_L| |q_d'| (a cosine).
DEFAULT_SINGULAR_TOL = 1e-6


@dataclass(frozen=True)
class ControllerParams:
    """Gains of the finite-time feedback ψ and the singularity guard of eq. 28.

    `nu` is ν in (0, 1); `epsilon` is ε > 0 [s] (the settling time scales with ε);
    `singular_tol` is the smallest accepted |den| / (|N_0 + l_d N_L| |q_d'|) of eq. 28.
    """

    nu: float = DEFAULT_NU
    epsilon: float = DEFAULT_EPSILON
    singular_tol: float = DEFAULT_SINGULAR_TOL

    def __post_init__(self) -> None:
        if not 0.0 < self.nu < 1.0:
            raise ControlError(f"nu = {self.nu} must lie in (0, 1)", value=self.nu)
        if not self.epsilon > 0.0:
            raise ControlError(f"epsilon = {self.epsilon} s must be positive", value=self.epsilon)
        if not self.singular_tol >= 0.0:
            raise ControlError(f"singular_tol = {self.singular_tol} must be >= 0", value=self.singular_tol)


def finite_time_feedback(e: np.ndarray, de: np.ndarray, nu: float, epsilon: float) -> np.ndarray:
    """ψ(e, ė) of Bhat & Bernstein (1998), per joint (docs/method.md, "Control law", corrected eq. 20):

    φ = e + sign(ε ė) |ε ė|^(2-ν) / (2-ν),
    ψ = (1/ε²) (sign(ε ė) |ε ė|^ν + sign(φ) |φ|^(ν/(2-ν))).

    With q̈ = q̈_d + ψ the error obeys ë = -ψ(e, ė) and reaches 0 in finite time. sign(0) = 0 and every
    exponent is positive, so ψ(0, 0) = 0 exactly (continuous, not differentiable at 0).
    """
    y = epsilon * de
    ay = np.abs(y)
    sy = np.sign(y)
    phi = e + sy * ay ** (2.0 - nu) / (2.0 - nu)
    return (sy * ay ** nu + np.sign(phi) * np.abs(phi) ** (nu / (2.0 - nu))) / (epsilon * epsilon)


@dataclass(frozen=True)
class ControlOutput:
    """One evaluation of the control law at (q, q̇, s, ṡ).

    `tau` (6, role order) [N·m], `sddot` s̈ [1/s²], `ddq` the commanded q̈ = q_d' s̈ + v [rad/s²],
    `error` e and `error_rate` ė [rad, rad/s], `zmp_desired` l_d(s) [m], `denominator` of eq. 28,
    `support` the controller model's single-support dynamics at the state.
    """

    tau: np.ndarray
    sddot: float
    ddq: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    zmp_desired: float
    denominator: float
    support: SingleSupport


class Controller:
    """The ZMP path-following law for one gait, on the controller's own model of the robot.

    `compute` returns every intermediate of the law (for logs and diagnostics); `command` returns only
    (τ, s̈) and skips the swing-foot kinematics and the result objects (the reference route's loop).
    """

    def __init__(self, biped: Biped, gait: Gait, params: ControllerParams | None = None):
        self.biped = biped
        self.gait = gait
        self.params = params or ControllerParams()
        self._native: dict[str, NativeLaw] = {}
        self._native_rotation: dict[str, NativeRotationLaw] = {}

    def native(self, side: str) -> "NativeLaw":
        """The same law in the native coordinates of the `side` stance model (the native route's loop).

        Cached per side, and rebuilt when `biped`, `gait` or `params` have been replaced since.
        """
        law = self._native.get(side)
        current = (self.biped, self.gait, self.params)
        if law is None or any(a is not b for a, b in zip(law.source, current, strict=True)):
            law = self._native[side] = NativeLaw(self, side)
        return law

    def native_rotation(self, side: str) -> "NativeRotationLaw":
        """The rotation phase's law (`compute_rotation`) in the native coordinates of the `side` toe
        model (the native route's rotation phase), cached and rebuilt as `native`."""
        law = self._native_rotation.get(side)
        current = (self.biped, self.gait, self.params)
        if law is None or any(a is not b for a, b in zip(law.source, current, strict=True)):
            law = self._native_rotation[side] = NativeRotationLaw(self, side)
        return law

    #: whether s̈ is the orbit's clock (`TimeTracking`) rather than the ZMP row at the state
    tracks_time = False

    def _law(self, side: str, q: np.ndarray, dq: np.ndarray, s: float, ds: float, M: np.ndarray, h: np.ndarray,
             W: np.ndarray, w: np.ndarray):
        """Eqs. 17-29 from the reduced dynamics (M, h) and the ground wrench λ = W q̈ + w at the state."""
        p = self.params
        qd, dqd, ddqd = self.gait.path(s)
        e = qd - q
        de = dqd * ds - dq
        feedforward = ddqd * (ds * ds)
        v = feedforward + finite_time_feedback(e, de, p.nu, p.epsilon)
        l_d = self.gait.zmp(s)
        if self.tracks_time:  # eq. 28 on the path's own state, where e = ė = 0 and v = q_d'' ṡ²
            _, _, W, w = self.biped.stance_model(side).terms(qd, dqd * ds)
            sddot, den = path_acceleration(W, w, l_d, dqd, feedforward, s, p.singular_tol)
        else:
            sddot, den = path_acceleration(W, w, l_d, dqd, v, s, p.singular_tol)
        ddq = dqd * sddot + v
        tau = M @ ddq + h
        return tau, sddot, ddq, e, de, l_d, den

    def compute(self, side: str, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> ControlOutput:
        """τ and s̈ at the actual state (eqs. 17-29); `ControlError` if eq. 28's denominator vanishes."""
        support = self.biped.support(side, q, dq)
        tau, sddot, ddq, e, de, l_d, den = self._law(side, np.asarray(q, dtype=float), np.asarray(dq, dtype=float),
                                                     s, ds, support.M, support.h, support.W, support.w)
        return ControlOutput(tau=tau, sddot=sddot, ddq=ddq, error=e, error_rate=de, zmp_desired=float(l_d),
                             denominator=den, support=support)

    def command(self, side: str, q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> tuple[np.ndarray, float]:
        """(τ, s̈) of `compute`, from the same model terms, without the diagnostics."""
        M, h, W, w = self.biped.stance_model(side).terms(q, dq)
        tau, sddot, *_ = self._law(side, q, dq, s, ds, M, h, W, w)
        return tau, sddot

    def sdot_after_impact(self, sdot: float) -> float:
        """The ṡ⁺ the law starts a step with, given eq. 32's ṡ⁺ on the plant's post-impact state: that."""
        return sdot

    def compute_rotation(self, side: str, theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray, s: float,
                         ds: float) -> RotationOutput:
        """The law in the rotation phase (s >= s_r of a gait with `foot_rotation`), on the 7-D path
        Q_d = (θ_d, q_d) of the stance foot's pitch and the joints, with the pivot row of `ToeModel`
        in place of the ZMP row (docs/method.md, "The rotation phase's model"):

            E = Q_d - Q,  Ė = Q_d' ṡ - Q̇,  v = Q_d'' ṡ² + ψ(E, Ė)          (eqs. 17-24 in 7-D)
            s̈ = -(m₀·v + h₇[0]) / (m₀·Q_d'),   m₀ = M₇[0, :]               (eq. 28, pivot row)
            τ = M₇[1:, :] (Q_d' s̈ + v) + h₇[1:]                             (eq. 29)

        so that the commanded Q̈ = Q_d' s̈ + v leaves the pivot without moment: the ZMP stays at the toe.
        `ControlError` where m₀·Q_d' vanishes (the singularity guard of eq. 28)."""
        rotation = self.gait.foot_rotation
        if rotation is None:
            raise ControlError("the gait has no foot-rotation phase", s=s)
        p = self.params
        qd, dqd, ddqd = self.gait.path(s)
        th, dth, ddth = (float(v) for v in rotation.pitch(s))
        Qd, dQd, ddQd = np.r_[th, qd], np.r_[dth, dqd], np.r_[ddth, ddqd]
        Q, dQ = np.r_[theta, q], np.r_[dtheta, dq]
        e, de = Qd - Q, dQd * ds - dQ
        v = ddQd * (ds * ds) + finite_time_feedback(e, de, p.nu, p.epsilon)
        M7, h7, W, w = self.biped.toe_model(side).terms(theta, q, dtheta, dq)
        sddot, den = row_acceleration(M7[0], float(h7[0]), dQd, v, s, p.singular_tol)
        ddQ = dQd * sddot + v
        tau = M7[1:] @ ddQ + h7[1:]
        return RotationOutput(tau=tau, sddot=sddot, ddQ=ddQ, error=e, error_rate=de, denominator=den,
                              reaction=W @ ddQ + w)


@dataclass(frozen=True)
class RotationOutput:
    """One evaluation of the rotation phase's law (`Controller.compute_rotation`): `tau` (6, role order)
    [N·m], `sddot` [1/s²], the commanded `ddQ` = (θ̈_f, q̈) [rad/s²], the 7-D errors `error`,
    `error_rate`, eq. 28's `denominator` (pivot row), and the toe `reaction` (R_x, R_z) [N] the
    commanded motion asks of the ground."""

    tau: np.ndarray
    sddot: float
    ddQ: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    denominator: float
    reaction: np.ndarray


class TimeTracking(Controller):
    """The classical baseline: computed torque on the same joint path q_d(s(t)) and the same feedback ψ,
    with s(t) the analytic periodic orbit's own timing and no ZMP regulation.

    The clock is the orbit's zero dynamics: s̈ = -[(N_0 + l_d N_L) q_d'' ṡ² + h_0 + l_d h_l] /
    [(N_0 + l_d N_L) q_d'] (eq. 28) evaluated on the path's own state (q_d(s), q_d'(s) ṡ) of the
    controller's model, i.e. s̈ = α(s) ṡ² + β(s), restarted at each touchdown at s = 0, ṡ = `sdot_plus`
    (the orbit's ṡ⁺*), so that ṡ² follows w*(s) whatever the robot does. The torque is eq. 29 at the
    actual state, τ = M (q_d' s̈ + q_d'' ṡ² + ψ(e, ė)) + h: on the nominal model from the orbit, with no
    error, it is the ZMP law's τ and the walk is the same; off it, the ZMP goes where the dynamics put it.
    """

    tracks_time = True

    def __init__(self, biped: Biped, gait: Gait, sdot_plus: float, params: ControllerParams | None = None):
        if not (math.isfinite(sdot_plus) and sdot_plus > 0.0):
            raise ControlError(f"the orbit's sdot+ = {sdot_plus} 1/s must be positive", value=sdot_plus)
        super().__init__(biped, gait, params)
        #: ṡ⁺* [1/s], where the clock restarts at each touchdown
        self.sdot_plus = float(sdot_plus)

    def sdot_after_impact(self, sdot: float) -> float:
        """The clock restarts at the orbit's ṡ⁺*, whatever eq. 32 gives on the plant's state."""
        return self.sdot_plus


class NativeLaw:
    """`Controller.command` for one stance side, in the controller model's native coordinates.

    The state is the native vector x = (q9, v9, s, ṡ) (`native`), q9 = (0, 0, 0, y), y = S q; the
    output is τ_y = S τ. The extension's `Law` runs one `crba` and one `nonLinearEffects` on its copy
    of the re-rooted model and eqs. 17-29 on M_f and h_f (ZMP row a = M_f[2, 3:] + l_d M_f[1, 3:],
    b = h_f[2] + l_d h_f[1]), with no permutation or sign flip.
    """

    def __init__(self, controller: Controller, side: str):
        self.side = side
        #: what the law was built from (`Controller.native` rebuilds it when one is replaced)
        self.source = (controller.biped, controller.gait, controller.params)
        self.singular_tol = float(controller.params.singular_tol)
        #: the model the law was built on (`native.stepper` shares its terms with an identical plant), and the law
        self.model, self.law = self._build(controller, side)

    def _build(self, controller: Controller, side: str) -> tuple:
        p = controller.params
        model = controller.biped.stance_model(side).model
        return model, native.law(model, controller.gait, p.nu, p.epsilon, self.singular_tol,
                                 clock=controller.tracks_time)

    def command(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(τ_y, s̈) at the native state x; `ControlError` as `Controller.compute` if eq. 28 is singular."""
        try:
            return self.law.command(x)
        except native.Singular:
            raise self.singular() from None

    def singular(self) -> ControlError:
        """The error `Controller.compute` raises, for the law's last evaluation (where eq. 28's
        denominator vanished: `native.Singular`)."""
        return singular_error(self.law.last_s, self.law.last_den, self.law.last_scale, self.singular_tol)


class NativeRotationLaw(NativeLaw):
    """`Controller.compute_rotation`'s (τ_y, s̈) for one stance side in the native coordinates of its toe
    model (`model.ToeModel`): the state x = (q9, v9, s, ṡ) with q9 = (0, 0, θ_f, y) (`native.rotation_state`);
    the extension's `RotationLaw` runs one crba and one nonLinearEffects on its copy of the toe model."""

    def _build(self, controller: Controller, side: str) -> tuple:
        p = controller.params
        model = controller.biped.toe_model(side).model
        return model, native.rotation_law(model, controller.gait, p.nu, p.epsilon, self.singular_tol)


def path_acceleration(W: np.ndarray, w: np.ndarray, l_d: float, dqd: np.ndarray, v: np.ndarray, s: float,
                      tol: float) -> tuple[float, float]:
    """(s̈, den) of eq. 28 on the ZMP row (a, b) = `zmp_row`(W, w, l_d) (`row_acceleration`)."""
    a, b = zmp_row(W, w, l_d)
    return row_acceleration(a, b, dqd, v, s, tol)


def row_acceleration(a: np.ndarray, b: float, dqd: np.ndarray, v: np.ndarray, s: float, tol: float
                     ) -> tuple[float, float]:
    """(s̈, den) that zero a row a·q̈ + b on the commanded q̈ = q_d' s̈ + v (eq. 28): s̈ = -(a·v + b) / den,
    den = a·q_d'; `ControlError` when |den| <= tol |a| |q_d'| (the denominator vanishes)."""
    den = float(a @ dqd)
    scale = math.sqrt(float(a @ a) * float(dqd @ dqd))
    if not abs(den) > tol * scale:
        raise singular_error(float(s), den, scale, tol)
    return -(float(a @ v) + b) / den, den


def singular_error(s: float, den: float, scale: float, tol: float) -> ControlError:
    """The `ControlError` of a vanishing eq. 28 denominator den = (N_0 + l_d N_L) q_d' at s, with
    scale = |N_0 + l_d N_L| |q_d'| and the guard's tolerance `tol`."""
    return ControlError(
        f"eq. 28 denominator (N_0 + l_d N_L) q_d' = {den:.3e} vanishes at s = {s:.6f} "
        f"(relative {abs(den) / scale if scale > 0 else 0.0:.2e} <= {tol:.1e})",
        s=s, value=den)
