"""Analytic return map of a path-following ZMP gait (docs/method.md, "Zero dynamics and the return map").

On the path (e = 0) the joints are q = q_d(s), q̇ = q_d' ṡ, q̈ = q_d' s̈ + q_d'' ṡ², and the ZMP row
a(q)·q̈ + b(q, q̇) = 0 held at l = l_d(s) (eq. 10, corrected; `model.zmp_row`) reduces to the
zero dynamics (seed eqs. 30-31)

    s̈ = α(s) ṡ² + β(s),   α = -(a·q_d'' + b_c) / (a·q_d'),   β = -b_g / (a·q_d'),

with b = b_g + b_c ṡ² split into its gravity part b_g = b(q, 0) and its part quadratic in velocity
b_c = b(q, q_d') - b(q, 0). With w = ṡ², dw/ds = 2(α w + β) is linear in w, so

    w(1) = Φ w(0) + Ψ,   Φ = exp(∫₀¹ 2α ds),   Ψ = ∫₀¹ 2β(r) exp(∫_r¹ 2α ds) dr.

The flat-foot impact at s = 1 is linear in velocity: the joint velocity after it, in the swapped roles,
is Δ q_d'(1) ṡ⁻, and the least-squares fit of q_d'(0) ṡ⁺ to it (seed eq. 32) gives ṡ⁺ = δ ṡ⁻ with
δ = q_d'(0)ᵀ Δ q_d'(1) / |q_d'(0)|². The return map on w⁻ = (ṡ⁻)² is affine,
w⁻_{k+1} = λ w⁻_k + Ψ with λ = δ² Φ; its fixed point w* = Ψ / (1 - λ) is a periodic walking motion
when w* > 0 and w(s) > 0 along the step, exponentially stable when 0 <= λ < 1.

The integrals use Chebyshev-Lobatto nodes on [0, 1] with spectral cumulative integration (exact for
polynomials of degree below the node count; α, β are smooth along a regular path, so the error falls
geometrically with the node count). Everything that the dynamics make affine in w on the path
(torques, ground wrench, s̈) is kept as a pair (coefficient of w, constant) so that the orbit, the
designer's constraints and the cost come from one evaluation per node.

A gait with a foot rotation (format version 2, docs/rotation.md) has two phases: the flat foot on
[0, s_r] (the ZMP row, l_d running to the toe) and the foot turning about its toe edge on [s_r, 1]
(the pivot row of `model.ToeModel` on the 7-D path (θ_d, q_d)). Each phase has its own α, β, smooth
inside it and jumping at s_r, so each is integrated on its own nodes (`PhaseMap`), and with the impact
on the toe the return map stays affine: w(1) = Φ₂ (Φ₁ (w(0) + I₁) + I₂), λ = δ² Φ₁ Φ₂
(`RotationReturnMap`). `analyse` takes both kinds of gait.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np
import pinocchio as pin
from numpy.polynomial import chebyshev as cheb

from .description import N_JOINTS, other_side
from .errors import GaitError
from .gait import FootRotation, Gait
from .impact import DEFAULT_MU  # one friction coefficient for the impact and the orbit's checks
from .model import Biped, heel_toe_heights, swap_roles, zmp_row

#: Chebyshev-Lobatto nodes of the return map: 33 nodes integrate the zero dynamics of the shipped gait
#: to ~1e-10 relative in Φ, Ψ, w*, λ (25 nodes: ~1e-8, 17 nodes: ~3e-6) in ~4 ms; the package states
#: QUADRATURE_RTOL, which tests/test_analysis.py checks against solve_ivp and against 41 nodes.
DEFAULT_NODES = 33
QUADRATURE_RTOL = 1e-8
#: Uniformly spaced samples for the along-orbit checks (ground reaction, clearance, torques).
DEFAULT_SAMPLES = 401
#: An impact-compatible path has q_d'(0) parallel to Δ q_d'(1); residual below this counts as exact [-].
IMPACT_RESIDUAL_TOL = 1e-6
#: Largest accepted |q_d(0) - swap(q_d(1))| [rad]: the next step starts where this one ends.
POSITION_PERIODICITY_TOL = 1e-9
#: The swing sole must land flat at s = 1: height and pitch within this [m, rad].
LANDING_TOL = 1e-6
#: Interior of the step on which the swing foot must be strictly above the ground [-].
CLEARANCE_INTERIOR = (0.05, 0.95)


# --------------------------------------------------------------------------------------------------
# Spectral quadrature on [0, 1]
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SpectralGrid:
    """Chebyshev-Lobatto nodes s_j = (1 - cos(π j / (n-1))) / 2 on [0, 1], ascending.

    `cumulative @ f` gives ∫₀^{s_j} f ds at the nodes for f sampled at the nodes (integral of the
    interpolating polynomial); its last row is the Clenshaw-Curtis rule. `to_coefficients @ f` gives
    the Chebyshev coefficients of the interpolant in x = 2s - 1.
    """

    s: np.ndarray
    cumulative: np.ndarray
    to_coefficients: np.ndarray

    @property
    def weights(self) -> np.ndarray:
        """Clenshaw-Curtis weights: ∫₀¹ f ds ≈ weights @ f."""
        return self.cumulative[-1]

    def interpolate(self, values: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The node interpolant of `values` (first axis over nodes) evaluated at `s`."""
        coef = self.to_coefficients @ values
        return cheb.chebval(2.0 * np.asarray(s, dtype=float) - 1.0, coef)


@lru_cache(maxsize=16)
def spectral_grid(n: int) -> SpectralGrid:
    """The `SpectralGrid` with n >= 3 nodes (cached: the matrices depend on n only)."""
    if n < 3:
        raise ValueError(f"a spectral grid needs at least 3 nodes, got {n}")
    x = -np.cos(np.pi * np.arange(n) / (n - 1))
    V = cheb.chebvander(x, n - 1)
    Vinv = np.linalg.inv(V)
    # ∫_{-1}^{x} T_k dx for every k, evaluated at the nodes; ds = dx / 2.
    Vint = np.column_stack([cheb.chebval(x, cheb.chebint(np.eye(n)[k], lbnd=-1.0)) for k in range(n)])
    C = 0.5 * Vint @ Vinv
    s = 0.5 * (x + 1.0)
    for arr in (s, C, Vinv):
        arr.setflags(write=False)
    return SpectralGrid(s=s, cumulative=C, to_coefficients=Vinv)


# --------------------------------------------------------------------------------------------------
# Zero dynamics on the path
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PathDynamics:
    """The robot held on the path at parameters `s` (first axis), with ṡ² = w left free.

    s̈ = α w + β; joint torques τ = tau_w w + tau_0 (eq. 29 with e = 0); ground wrench on the stance
    foot (F_x, F_z, M_y) at the sole origin = wrench_w w + wrench_0; `denominator` = a·q_d' (the
    denominator of eq. 28, which must keep one sign). Swing sole pose (x, z, pitch) and its
    s-derivative d(pose)/ds (the velocity per unit ṡ) relative to the stance sole.

    In the rotation phase of a foot-rotation gait (`rotating` True, `rotation_dynamics`) the row is
    the pivot row and `denominator` = m₀·Q_d'; (F_x, F_z) is the toe reaction, M_y its moment about
    A0, the place of the stance sole's origin when flat (the toe edge stays at toe_x from it), and the
    swing sole's pose and rate are in that frame (world axes); `foot_pitch` is θ_d(s) (zero when flat)
    and `torso_pitch` the torso's absolute pitch θ_d - (q_hip + q_knee + q_ankle) of the stance leg.
    """

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    zmp: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    denominator: np.ndarray
    tau_w: np.ndarray
    tau_0: np.ndarray
    wrench_w: np.ndarray
    wrench_0: np.ndarray
    swing_pose: np.ndarray
    swing_rate: np.ndarray
    torso_pitch: np.ndarray
    foot_pitch: np.ndarray
    rotating: np.ndarray

    def torques(self, w: np.ndarray) -> np.ndarray:
        """τ(s) [N·m] for ṡ² = w(s) at the samples."""
        return self.tau_w * w[:, None] + self.tau_0

    def wrench(self, w: np.ndarray) -> np.ndarray:
        """Ground wrench (F_x, F_z, M_y) [N, N, N·m] for ṡ² = w(s) at the samples."""
        return self.wrench_w * w[:, None] + self.wrench_0

    def sddot(self, w: np.ndarray) -> np.ndarray:
        """s̈ = α w + β [1/s²]."""
        return self.alpha * w + self.beta


def path_dynamics(biped: Biped, gait: Gait, side: str = "left", s: np.ndarray | None = None) -> PathDynamics:
    """Evaluate the zero dynamics and the w-affine quantities of `gait` at the parameters `s`.

    One `Biped.support` call per sample at (q_d, q_d') gives M, h, W, w with the velocity part; the
    stance model's terms at (q_d, 0) give the gravity part h(q, 0), w(q, 0) (which is the static
    wrench (0, m g, -m g x_G): tests/test_analysis.py checks it). The torso pitch is minus the sum of
    the stance leg's angles (unrotated joint frames, `model.validate_urdf`).

    With a foot rotation, the samples after s_r are in the rotation phase (`rotation_dynamics`), those
    up to s_r, s_r itself included, in the flat phase (the rotation phase's limit at s_r from the
    right is `rotation_dynamics` at s_r).
    """
    s = spectral_grid(DEFAULT_NODES).s if s is None else np.asarray(s, dtype=float)
    rotation = gait.foot_rotation
    after = np.zeros(len(s), dtype=bool) if rotation is None else s > rotation.start
    if not after.any():
        return _flat_phase(biped, gait, side, s)
    if after.all():
        return rotation_dynamics(biped, gait, side, s)
    return _interleave(after, _flat_phase(biped, gait, side, s[~after]), rotation_dynamics(biped, gait, side, s[after]))


def _interleave(mask: np.ndarray, flat: PathDynamics, rotating: PathDynamics) -> PathDynamics:
    """One `PathDynamics` with the samples of `rotating` where `mask` holds and those of `flat` elsewhere."""
    out = {}
    for f in fields(PathDynamics):
        a, b = getattr(flat, f.name), getattr(rotating, f.name)
        merged = np.empty((len(mask),) + a.shape[1:], dtype=a.dtype)
        merged[~mask], merged[mask] = a, b
        out[f.name] = merged
    return PathDynamics(**out)


def _concatenate(first: PathDynamics, second: PathDynamics) -> PathDynamics:
    """The samples of `first` followed by those of `second` (a step's two phases, in order)."""
    return PathDynamics(**{f.name: np.concatenate((getattr(first, f.name), getattr(second, f.name)))
                           for f in fields(PathDynamics)})


def _flat_phase(biped: Biped, gait: Gait, side: str, s: np.ndarray) -> PathDynamics:
    """`PathDynamics` with the stance sole flat (the ZMP row at l_d(s)) at every s."""
    q, dq, ddq = gait.path_grid(s)
    zmp = np.asarray(gait.zmp(s), dtype=float)
    n = len(s)
    stance = biped.stance_model(side)
    zero = np.zeros(N_JOINTS)
    alpha = np.empty(n)
    beta = np.empty(n)
    den = np.empty(n)
    tau_w = np.empty((n, N_JOINTS))
    tau_0 = np.empty((n, N_JOINTS))
    wr_w = np.empty((n, 3))
    wr_0 = np.empty((n, 3))
    sw_pose = np.empty((n, 3))
    sw_rate = np.empty((n, 3))
    with np.errstate(invalid="ignore", divide="ignore"):  # a·q_d' = 0: no zero dynamics, the conditions fail
        for i in range(n):
            sup = biped.support(side, q[i], dq[i])
            _, h_g, _, w_g = stance.terms(q[i], zero)
            a, b = zmp_row(sup.W, sup.w, zmp[i])
            _, b_g = zmp_row(sup.W, w_g, zmp[i])  # the row's constant at rest (W depends on q only)
            b_c = b - b_g
            d = a @ dq[i]
            al = -(a @ ddq[i] + b_c) / d
            be = -b_g / d
            acc_w = dq[i] * al + ddq[i]
            acc_0 = dq[i] * be
            alpha[i], beta[i], den[i] = al, be, d
            tau_w[i] = sup.M @ acc_w + sup.h - h_g
            tau_0[i] = sup.M @ acc_0 + h_g
            wr_w[i] = sup.W @ acc_w + sup.w - w_g
            wr_0[i] = sup.W @ acc_0 + w_g
            sw_pose[i] = sup.swing_pose
            sw_rate[i] = sup.swing_velocity
    torso = -np.sum(q[:, :3], axis=1)
    return PathDynamics(s=s, q=q, dq=dq, ddq=ddq, zmp=zmp, alpha=alpha, beta=beta, denominator=den,
                        tau_w=tau_w, tau_0=tau_0, wrench_w=wr_w, wrench_0=wr_0,
                        swing_pose=sw_pose, swing_rate=sw_rate, torso_pitch=torso,
                        foot_pitch=np.zeros(n), rotating=np.zeros(n, dtype=bool))


def pose_about_toe(pose: np.ndarray, rate: np.ndarray, theta: float, dtheta: float, toe_x: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """A pose (x, z, pitch) and its rate (ẋ, ż, ω) given relative to the stance sole, in the frame of
    A0 (the sole origin's place when flat, world axes) with the sole pitched θ about its toe edge at
    (toe_x, 0) and turning at θ̇: p = p_toe + R_y(θ) (p_rel - (toe_x, 0)), pitch θ + pitch_rel;
    ṗ = R_y(θ) ṗ_rel + θ̇ e_y × (p - p_toe), ω = θ̇ + ω_rel, with R_y(θ)(x, z) = (c x + s z, -s x + c z)
    and e_y × r = (r_z, -r_x) (docs/method.md, "Conventions")."""
    c, s = math.cos(theta), math.sin(theta)
    rx, rz = pose[0] - toe_x, pose[1]
    arm = np.array([c * rx + s * rz, -s * rx + c * rz])  # toe to the point, world axes
    vel = np.array([c * rate[0] + s * rate[1], -s * rate[0] + c * rate[1]])
    return (np.array([toe_x + arm[0], arm[1], theta + pose[2]]),
            np.array([vel[0] + dtheta * arm[1], vel[1] - dtheta * arm[0], dtheta + rate[2]]))


def rotation_dynamics(biped: Biped, gait: Gait, side: str, s: np.ndarray) -> PathDynamics:
    """`PathDynamics` of a rotation gait's rotation phase at s (each >= s_r), on the 7-D path
    Q_d = (θ_d, q_d) with the pivot row of `model.ToeModel` (M₇ Q̈ + h₇ = (0, τ), toe reaction
    R = W Q̈ + w) in place of the ZMP row (docs/rotation.md):

        s̈ = α w + β,  α = -(m₀·Q_d'' + b_c) / (m₀·Q_d'),  β = -b_g / (m₀·Q_d'),  m₀ = M₇[0, :],

    b = h₇[0] split into its gravity part b_g (at Q̇ = 0) and the part b_c quadratic in velocity at
    unit ṡ. On the path Q̈ = Q_d' s̈ + Q_d'' w, so τ = M₇[1:] Q̈ + h₇[1:] and R are affine in w; the
    moment about the toe m₀·Q̈ + h₇[0] (zero by construction) gives M_y about A0 as that moment minus
    toe_x R_z. The swing sole's pose and rate come from `StanceModel.swing_sole` turned about the toe
    (`pose_about_toe`)."""
    rotation = gait.foot_rotation
    if rotation is None:
        raise GaitError("the gait has no foot-rotation phase", path=gait.source, key="foot_rotation")
    s = np.asarray(s, dtype=float)
    if np.any(s < rotation.start):
        raise GaitError(f"the rotation phase starts at s_r = {rotation.start}; got s = {float(s.min())}",
                        path=gait.source, key="foot_rotation.start")
    q, dq, ddq = gait.path_grid(s)
    th, dth, ddth = (np.asarray(v, dtype=float) for v in rotation.pitch(s))
    toe = biped.toe_model(side)
    stance = biped.stance_model(side)
    toe_x = biped.description.toe_x
    n = len(s)
    zero = np.zeros(N_JOINTS)
    alpha, beta, den = (np.empty(n) for _ in range(3))
    tau_w, tau_0 = np.empty((n, N_JOINTS)), np.empty((n, N_JOINTS))
    wr_w, wr_0, sw_pose, sw_rate = (np.empty((n, 3)) for _ in range(4))
    for i in range(n):
        M7, h7, W, w = toe.terms(float(th[i]), q[i], float(dth[i]), dq[i])
        _, h_g, _, w_g = toe.terms(float(th[i]), q[i], 0.0, zero)
        m0, dQ, ddQ = M7[0], np.r_[dth[i], dq[i]], np.r_[ddth[i], ddq[i]]
        d = m0 @ dQ
        b_c = h7[0] - h_g[0]
        al = -(m0 @ ddQ + b_c) / d
        be = -h_g[0] / d
        acc_w = dQ * al + ddQ
        acc_0 = dQ * be
        alpha[i], beta[i], den[i] = al, be, d
        tau_w[i] = M7[1:] @ acc_w + h7[1:] - h_g[1:]
        tau_0[i] = M7[1:] @ acc_0 + h_g[1:]
        r_w, r_0 = W @ acc_w + w - w_g, W @ acc_0 + w_g
        pivot_w, pivot_0 = m0 @ acc_w + b_c, m0 @ acc_0 + h_g[0]  # the moment about the toe
        wr_w[i] = r_w[0], r_w[1], pivot_w - toe_x * r_w[1]
        wr_0[i] = r_0[0], r_0[1], pivot_0 - toe_x * r_0[1]
        rel_pose, rel_rate = stance.swing_sole(q[i], dq[i])
        sw_pose[i], sw_rate[i] = pose_about_toe(rel_pose, rel_rate, float(th[i]), float(dth[i]), toe_x)
    torso = th - np.sum(q[:, :3], axis=1)
    return PathDynamics(s=s, q=q, dq=dq, ddq=ddq, zmp=np.full(n, toe_x), alpha=alpha, beta=beta,
                        denominator=den, tau_w=tau_w, tau_0=tau_0, wrench_w=wr_w, wrench_0=wr_0,
                        swing_pose=sw_pose, swing_rate=sw_rate, torso_pitch=torso, foot_pitch=th,
                        rotating=np.ones(n, dtype=bool))


# --------------------------------------------------------------------------------------------------
# Flat-foot impact, linear in velocity
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImpactMap:
    """Rigid flat-foot impact of the swing sole at joint posture q (roles before impact), per unit q̇⁻.

    KKT system (docs/method.md, "Impact and leg swap"), old stance released, landing sole stopped:
    [M_f  -J_2ᵀ; J_2  0] [q̇_f⁺; Λ] = [M_f q̇_f⁻; 0],  q̇_f⁻ = T q̇⁻.
    `Delta` maps q̇⁻ (old roles) to the joint velocity after impact in the new, swapped roles;
    `impulse` maps q̇⁻ to Λ = (Λ_x, Λ_z, Λ_My) on the landing foot at its sole origin [N·s, N·m·s];
    `base` maps q̇⁻ to the floating velocity after impact; `old_stance_rate` to the old stance sole's
    (ẋ, ż, ω) after impact, `landing_rate` to the landing sole's (ẋ, ż, ω) before impact.

    On the toe (`toe_impact_map`) the old stance foot stands on its toe edge pitched `theta` [rad] and
    every map is per unit (θ̇_f, q̇)⁻ (7 columns), `T` being T₇ of `Biped.toe_velocity_map`.
    """

    side: str
    q: np.ndarray
    q_f: np.ndarray
    Delta: np.ndarray
    impulse: np.ndarray
    velocity: np.ndarray
    old_stance_rate: np.ndarray
    landing_rate: np.ndarray
    M_f: np.ndarray
    T: np.ndarray
    theta: float = 0.0


def impact_map(biped: Biped, side: str, q: np.ndarray) -> ImpactMap:
    """The linear impact map at posture q (stance `side` before impact, swing sole landing)."""
    model, data = biped.model, biped.data
    q = np.asarray(q, dtype=float)
    q_f = biped.configuration(side, q)
    T = biped.velocity_map(side, q_f)
    J1 = biped.sole_jacobian(side, q_f)
    J2 = biped.sole_jacobian(other_side(side), q_f)
    Mf = pin.crba(model, data, q_f)
    nv = model.nv
    K = np.zeros((nv + 3, nv + 3))
    K[:nv, :nv] = Mf
    K[:nv, nv:] = -J2.T
    K[nv:, :nv] = J2
    rhs = np.zeros((nv + 3, N_JOINTS))
    rhs[:nv] = Mf @ T
    sol = np.linalg.solve(K, rhs)
    vel = sol[:nv]
    Delta = vel[biped.joint_indices(other_side(side))]
    return ImpactMap(side=side, q=q, q_f=q_f, Delta=Delta, impulse=sol[nv:], velocity=vel,
                     old_stance_rate=J1 @ vel, landing_rate=J2 @ T, M_f=Mf, T=T)


def impact_factor(impact: ImpactMap, dq_end: np.ndarray, dq_start: np.ndarray) -> tuple[float, float]:
    """δ = q_d'(0)ᵀ Δ q_d'(1) / |q_d'(0)|² (seed eq. 32) and the compatibility residual
    |Δ q_d'(1) - δ q_d'(0)| / |Δ q_d'(1)|."""
    post = impact.Delta @ dq_end
    with np.errstate(invalid="ignore", divide="ignore"):  # a path at rest at its ends: NaN, which fails
        delta = float(dq_start @ post / (dq_start @ dq_start))
        residual = float(np.linalg.norm(post - delta * dq_start) / np.linalg.norm(post))
    return delta, residual


# --------------------------------------------------------------------------------------------------
# Return map
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReturnMap:
    """w⁻_{k+1} = λ w⁻_k + Ψ from the zero dynamics at spectral nodes and the impact at s = 1.

    `A` = ∫₀^s 2α and `I` = ∫₀^s 2β e^{-A} at the nodes, so w(s) = e^{A(s)} (w(0) + I(s)).
    `w_star` is the pre-impact fixed point, nan when λ >= 1 (no fixed point of the affine map).
    """

    grid: SpectralGrid
    dynamics: PathDynamics
    impact: ImpactMap
    A: np.ndarray
    I: np.ndarray
    Phi: float
    Psi: float
    delta: float
    impact_residual: float
    eigenvalue: float
    w_star: float

    def w_from(self, w0: float) -> np.ndarray:
        """w(s) at the nodes for w(0) = w0 (the exact solution of dw/ds = 2(α w + β))."""
        return np.exp(self.A) * (w0 + self.I)

    def w_at(self, w0: float, s: np.ndarray) -> np.ndarray:
        """w(s) = e^{A(s)} (w0 + I(s)) at any s in [0, 1], A and I interpolated on the nodes."""
        return np.exp(self.grid.interpolate(self.A, s)) * (w0 + self.grid.interpolate(self.I, s))

    def next_w(self, w_minus: float) -> float:
        """One step of the return map on w⁻ = (ṡ⁻)²."""
        return self.eigenvalue * w_minus + self.Psi

    def orbit_w(self) -> np.ndarray:
        """w(s) at the nodes on the periodic orbit (w(0) = δ² w*)."""
        return self.w_from(self.delta ** 2 * self.w_star)

    def slowest_start(self, samples: int = 2001) -> float:
        """The smallest w(0) = ṡ⁺² from which the step is completed on the path [1/s²].

        w(s) = e^{A(s)} (w(0) + I(s)) stays positive on (0, 1] iff w(0) > max_s -I(s) (evaluated on
        the interpolant of I, `samples` uniform points). The return map is increasing and contracts
        towards w*, so every on-path start above this bound (and below the orbit's ṡ⁺*) walks on and
        converges: it is the slow edge of the orbit's basin on the path.
        """
        s = np.linspace(0.0, 1.0, samples)
        return max(0.0, float(np.max(-self.grid.interpolate(self.I, s))))


def return_map(biped: Biped, gait: Gait, side: str = "left", nodes: int = DEFAULT_NODES) -> ReturnMap:
    """Φ, Ψ, δ, λ = δ²Φ and w* = Ψ / (1 - λ) of a gait (the hot part of `analyse`); a gait with a foot
    rotation has two phases (`rotation_return_map`), which one spectral integral cannot take."""
    gait.require_flat_foot("the one-phase return map (rotation_return_map takes both phases)")
    grid = spectral_grid(nodes)
    dyn = path_dynamics(biped, gait, side, grid.s)
    A = grid.cumulative @ (2.0 * dyn.alpha)
    with np.errstate(over="ignore", invalid="ignore"):
        I_nodes = grid.cumulative @ (2.0 * dyn.beta * np.exp(-A))
    with np.errstate(over="ignore", invalid="ignore"):
        # a path whose denominator a·q_d' nearly vanishes overflows here: Φ = inf reports it.
        Phi = float(np.exp(A[-1]))
        Psi = float(Phi * I_nodes[-1])
    imp = impact_map(biped, side, dyn.q[-1])
    delta, residual = impact_factor(imp, dyn.dq[-1], dyn.dq[0])
    lam = delta ** 2 * Phi
    w_star = Psi / (1.0 - lam) if lam < 1.0 else math.nan
    return ReturnMap(grid=grid, dynamics=dyn, impact=imp, A=A, I=I_nodes, Phi=Phi, Psi=Psi, delta=delta,
                     impact_residual=residual, eigenvalue=lam, w_star=w_star)


# --------------------------------------------------------------------------------------------------
# The rotation phase (foot rotation, gait format version 2)
# --------------------------------------------------------------------------------------------------
def toe_impact_map(biped: Biped, side: str, theta: float, q: np.ndarray) -> ImpactMap:
    """The flat landing of the swing sole while the `side` foot stands on its toe edge pitched by θ
    [rad], per unit (θ̇_f, q̇)⁻: the KKT system of `impact_map` with q̇_f⁻ = T₇ (θ̇_f, q̇)
    (`Biped.toe_velocity_map`), the old stance toe released. `Delta` (6x7) gives the joint velocity
    after the impact in the new, swapped roles, `impulse` (3x7) the landing impulse (Λ_x, Λ_z, Λ_My)."""
    model, data = biped.model, biped.data
    q = np.asarray(q, dtype=float)
    q_f = biped.toe_configuration(side, theta, q)
    T7 = biped.toe_velocity_map(side, q_f)
    J1 = biped.sole_jacobian(side, q_f)
    J2 = biped.sole_jacobian(other_side(side), q_f)
    Mf = pin.crba(model, data, q_f)
    Mf = np.triu(Mf) + np.triu(Mf, 1).T
    nv = model.nv
    K = np.block([[Mf, -J2.T], [J2, np.zeros((3, 3))]])
    sol = np.linalg.solve(K, np.vstack((Mf @ T7, np.zeros((3, N_JOINTS + 1)))))
    vel = sol[:nv]
    return ImpactMap(side=side, q=q, q_f=q_f, Delta=vel[biped.joint_indices(other_side(side))], impulse=sol[nv:],
                     velocity=vel, old_stance_rate=J1 @ vel, landing_rate=J2 @ T7, M_f=Mf, T=T7,
                     theta=float(theta))


@dataclass(frozen=True)
class PhaseMap:
    """One phase s ∈ [start, end] of a step on its own Chebyshev-Lobatto nodes (α and β are smooth
    inside a phase and jump at s_r, so a phase is never integrated across it).

    `A` = ∫_start^s 2α and `I` = ∫_start^s 2β e^{-A} at the nodes, so that
    w(s) = e^{A(s)} (w(start) + I(s)); `Phi` = e^{A(end)}, `I_end` = I(end); `dynamics` at the nodes;
    `cumulative` integrates node values from `start` (the grid's matrix scaled to the phase).
    """

    start: float
    end: float
    grid: SpectralGrid
    cumulative: np.ndarray
    dynamics: PathDynamics
    A: np.ndarray
    I: np.ndarray
    Phi: float
    I_end: float

    def _local(self, s: np.ndarray) -> np.ndarray:
        return (np.asarray(s, dtype=float) - self.start) / (self.end - self.start)

    def w_from(self, w_start: float) -> np.ndarray:
        """w(s) at the nodes for w(start) = w_start."""
        return np.exp(self.A) * (w_start + self.I)

    def w_at(self, w_start: float, s: np.ndarray) -> np.ndarray:
        """w(s) = e^{A(s)} (w_start + I(s)) at any s of the phase, A and I interpolated on the nodes."""
        x = self._local(s)
        return np.exp(self.grid.interpolate(self.A, x)) * (w_start + self.grid.interpolate(self.I, x))

    def time_at(self, w_start: float, s: np.ndarray) -> np.ndarray:
        """t(s) - t(start) = ∫_start^s ds / √w [s] from w(start) = w_start (nan where w <= 0)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.grid.interpolate(self.cumulative @ (1.0 / np.sqrt(self.w_from(w_start))), self._local(s))


def phase_map(grid: SpectralGrid, dynamics: PathDynamics, start: float, end: float) -> PhaseMap:
    """The `PhaseMap` of `dynamics` evaluated at the nodes of `grid` mapped onto [start, end]."""
    C = (end - start) * grid.cumulative
    A = C @ (2.0 * dynamics.alpha)
    with np.errstate(over="ignore", invalid="ignore"):
        # a denominator that nearly vanishes overflows here: Φ = inf reports it
        I_nodes = C @ (2.0 * dynamics.beta * np.exp(-A))
        Phi = float(np.exp(A[-1]))
    return PhaseMap(start=float(start), end=float(end), grid=grid, cumulative=C, dynamics=dynamics, A=A,
                    I=I_nodes, Phi=Phi, I_end=float(I_nodes[-1]))


@dataclass(frozen=True)
class RotationReturnMap:
    """The two-phase return map of a rotation gait: w(s_r) = Φ₁ (w(0) + I₁), w(1) = Φ₂ (w(s_r) + I₂)
    (`flat` phase with the ZMP row, l_d to the toe; `rotation` phase with the pivot row), the impact on
    the toe with factor δ (eq. 32 on the post-impact joint velocities), so w⁻_{k+1} = λ w⁻_k + Ψ with
    λ = δ² Φ₁ Φ₂ and Ψ = Φ₂ (Φ₁ I₁ + I₂); `w_star` = Ψ / (1 - λ) (nan for λ >= 1).

    `impact` is the toe impact at (θ_d(1), q_d(1)), `impact_residual` |Δ Q_d'(1) - δ q_d'(0)| /
    |Δ Q_d'(1)| and `end_rate` Q_d'(1) = (θ_d'(1), q_d'(1)), the pre-impact velocity per unit ṡ⁻.
    """

    Phi1: float
    I1: float
    Phi2: float
    I2: float
    delta: float
    eigenvalue: float
    Psi: float
    w_star: float
    flat: PhaseMap
    rotation: PhaseMap
    impact: ImpactMap
    impact_residual: float
    end_rate: np.ndarray

    @property
    def start(self) -> float:
        """s_r, where the rotation phase starts."""
        return self.flat.end

    @property
    def Phi(self) -> float:
        """Φ = Φ₁ Φ₂: w(1) = Φ w(0) + Ψ."""
        return self.Phi1 * self.Phi2

    def w_switch(self, w0: float) -> float:
        """w(s_r) of a step started at w(0) = w0 (ṡ is continuous at s_r)."""
        return self.Phi1 * (w0 + self.I1)

    def w_end(self, w0: float) -> float:
        """w(1) of a step started at w(0) = w0."""
        return self.Phi2 * (self.Phi1 * (w0 + self.I1) + self.I2)

    def next_w(self, w_minus: float) -> float:
        """One step of the return map on w⁻ = (ṡ⁻)²."""
        return self.eigenvalue * w_minus + self.Psi

    def w_at(self, w0: float, s: np.ndarray) -> np.ndarray:
        """w(s) at any s in [0, 1] for w(0) = w0: the flat phase's up to s_r, the rotation phase's after."""
        s = np.asarray(s, dtype=float)
        after = s > self.start
        out = np.empty(s.shape)
        out[~after] = self.flat.w_at(w0, s[~after])
        out[after] = self.rotation.w_at(self.w_switch(w0), s[after])
        return out

    def orbit_w(self) -> np.ndarray:
        """w at the nodes of both phases on the periodic orbit (w(0) = δ² w*), flat phase first."""
        w0 = self.delta ** 2 * self.w_star
        return np.concatenate((self.flat.w_from(w0), self.rotation.w_from(self.w_switch(w0))))

    def slowest_start(self, samples: int = 2001) -> float:
        """The smallest w(0) = ṡ⁺² from which the step is completed on the path [1/s²]: w > 0 on the flat
        phase iff w(0) > -I(s) there, and on the rotation phase iff Φ₁ (w(0) + I₁) + I₂(s) > 0, i.e.
        w(0) > -I₁ - I₂(s) / Φ₁ (each phase's interpolant at `samples` uniform points)."""
        x = np.linspace(0.0, 1.0, samples)
        flat = np.max(-self.flat.grid.interpolate(self.flat.I, x))
        rot = np.max(-self.I1 - self.rotation.grid.interpolate(self.rotation.I, x) / self.Phi1)
        return max(0.0, float(flat), float(rot))


def rotation_return_map(biped: Biped, gait: Gait, side: str = "left", nodes: int = DEFAULT_NODES
                        ) -> RotationReturnMap:
    """`RotationReturnMap` of a rotation gait, each phase on its own Chebyshev-Lobatto nodes."""
    rotation = gait.foot_rotation
    if rotation is None:
        raise GaitError("the gait has no foot-rotation phase", path=gait.source, key="foot_rotation")
    grid = spectral_grid(nodes)
    s_r = rotation.start
    flat = phase_map(grid, _flat_phase(biped, gait, side, s_r * grid.s), 0.0, s_r)
    turn = phase_map(grid, rotation_dynamics(biped, gait, side, s_r + (1.0 - s_r) * grid.s), s_r, 1.0)
    qd1, dqd1, _ = gait.path(1.0)
    th1, dth1, _ = (float(v) for v in rotation.pitch(1.0))
    imp = toe_impact_map(biped, side, th1, qd1)
    end_rate = np.r_[dth1, dqd1]
    delta, residual = impact_factor(imp, end_rate, gait.path(0.0)[1])
    Phi1, I1, Phi2, I2 = flat.Phi, flat.I_end, turn.Phi, turn.I_end
    lam = delta ** 2 * Phi1 * Phi2
    Psi = Phi2 * (Phi1 * I1 + I2)
    return RotationReturnMap(Phi1=Phi1, I1=I1, Phi2=Phi2, I2=I2, delta=delta, eigenvalue=lam, Psi=Psi,
                             w_star=Psi / (1.0 - lam) if lam < 1.0 else math.nan, flat=flat, rotation=turn,
                             impact=imp, impact_residual=residual, end_rate=end_rate)


# --------------------------------------------------------------------------------------------------
# Orbit analysis
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Condition:
    """One checked condition: `value` compared with `bound` by `relation` ('<', '<=', '>', '>=')."""

    name: str
    holds: bool
    value: float
    bound: float
    relation: str

    def __str__(self) -> str:
        mark = "ok  " if self.holds else "FAIL"
        return f"[{mark}] {self.name}: {self.value:.6g} {self.relation} {self.bound:.6g}"


def _condition(name: str, value: float, relation: str, bound: float) -> Condition:
    ops = {"<": value < bound, "<=": value <= bound, ">": value > bound, ">=": value >= bound}
    return Condition(name=name, holds=bool(ops[relation]) and math.isfinite(value),
                     value=float(value), bound=float(bound), relation=relation)


@dataclass(frozen=True)
class OrbitSamples:
    """The periodic orbit sampled at s (uniform): time, ṡ, joints, ZMP, ground reaction, swing foot.

    Clearances are heights of the swing heel and toe above the ground [m]; `friction_ratio` = |R_x|/R_z.
    With a foot rotation each phase has its own uniform samples, so s_r appears twice (the flat phase's
    end, then the rotation phase's start: the state is the same, accelerations, torques and the
    reaction jump); `rotating` marks the rotation phase's samples, where (R_x, R_z) is the toe reaction
    and the ZMP is at the toe; `foot_pitch` is the stance foot's pitch θ_d(s) [rad].
    """

    s: np.ndarray
    t: np.ndarray
    w: np.ndarray
    sdot: np.ndarray
    sddot: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    zmp: np.ndarray
    zmp_check: np.ndarray
    R_x: np.ndarray
    R_z: np.ndarray
    friction_ratio: np.ndarray
    heel_clearance: np.ndarray
    toe_clearance: np.ndarray
    torques: np.ndarray
    torso_pitch: np.ndarray
    denominator: np.ndarray
    foot_pitch: np.ndarray
    rotating: np.ndarray


@dataclass(frozen=True)
class ImpactAtOrbit:
    """The impact on the periodic orbit (ṡ⁻ = ṡ⁻*), with its admissibility (docs/method.md, "Impact and leg swap").

    `impulse` = (Λ_x, Λ_z, Λ_My) on the landing foot [N·s, N·s, N·m·s]; `impulse_cop` = -Λ_My/Λ_z [m]
    from the landing ankle; lift-off and landing heel/toe velocities (ẋ, ż) [m/s];
    `energy_loss` = fraction of the kinetic energy the impact takes.
    """

    impulse: np.ndarray
    impulse_cop: float
    friction_ratio: float
    liftoff_heel_velocity: np.ndarray
    liftoff_toe_velocity: np.ndarray
    landing_heel_velocity: np.ndarray
    landing_toe_velocity: np.ndarray
    energy_loss: float
    conditions: tuple[Condition, ...]

    @property
    def admissible(self) -> bool:
        """Λ_z > 0, friction cone, impulse centre of pressure on the sole, old stance foot lifting off."""
        return all(c.holds for c in self.conditions)


_EXISTENCE = ("position_periodic", "impact_compatible", "impact_factor_positive", "zmp_denominator_keeps_sign",
              "fixed_point_positive", "w_positive_along_step")
#: A rotation gait's existence conditions: the flat gait's and the rotation phase's eq.-28 denominator.
_EXISTENCE_ROTATION = _EXISTENCE + ("pivot_denominator_keeps_sign",)


@dataclass(frozen=True)
class RotationOrbit:
    """The foot rotation on the periodic orbit of a rotation gait (docs/rotation.md).

    `start` s_r; the phases' return maps w(s_r) = Φ₁ (w(0) + I₁), w(1) = Φ₂ (w(s_r) + I₂) (`Phi1`,
    `I1` [1/s²], `Phi2`, `I2` [1/s²]); `start_time` t(s_r) [s] on the orbit; the stance foot's pitch
    θ_d(1) at the impact (`final_pitch`) and its largest value over the step (`max_pitch`) [rad];
    `heel_lift_margin` the smallest θ_d / (s - s_r)² over the rotation phase [rad]; the toe reaction's
    smallest R_z [N] and largest |R_x| / R_z; `landing_pose` the swing sole's (x, z, pitch) at s = 1 in
    the world (the frame of the stance sole's flat place) [m, m, rad].
    """

    start: float
    Phi1: float
    I1: float
    Phi2: float
    I2: float
    start_time: float
    final_pitch: float
    max_pitch: float
    heel_lift_margin: float
    min_toe_normal_force: float
    max_toe_friction_ratio: float
    landing_pose: np.ndarray

    def summary(self) -> str:
        """One line: s_r, the phases' maps, θ_d(1), when the rotation starts and the largest pitch."""
        return (f"foot rotation: s_r={self.start:.6g} Phi1={self.Phi1:.6g} I1={self.I1:.6g} Phi2={self.Phi2:.6g} "
                f"I2={self.I2:.6g} theta_d(1)={self.final_pitch:.6g} rad, rotation from t={self.start_time:.6g} s, "
                f"max pitch={self.max_pitch:.6g} rad")


@dataclass(frozen=True)
class OrbitAnalysis:
    """Analytic periodic orbit of a gait and its checks (docs/method.md, "Zero dynamics and the return map";
    seed eqs. 30-32).

    `sdot_before_impact` = √w*, `sdot_after_impact` = δ √w*; `eigenvalue` = λ; `step_duration` T =
    ∫₀¹ ds/√w [s]; `step_length` [m] is the landing sole's x; `speed` = step_length / T [m/s].
    `conditions` are the analytic conditions (existence, uniqueness, stability) followed by the
    admissibility of the orbit (ground reaction, friction, ZMP, clearance, limits, impact).

    A gait with a foot rotation (docs/rotation.md) has `foot_rotation` (`RotationOrbit`) and a
    `RotationReturnMap` as `return_map`; then `Phi` = Φ₁ Φ₂, `Psi` = Φ₂ (Φ₁ I₁ + I₂), the normal
    force, friction and clearance figures cover both phases (the toe reaction in the rotation phase)
    and `impact` is the impact on the toe.
    """

    side: str
    Phi: float
    Psi: float
    delta: float
    impact_residual: float
    eigenvalue: float
    w_star: float
    sdot_before_impact: float
    sdot_after_impact: float
    w_min: float
    step_duration: float
    step_length: float
    speed: float
    min_normal_force: float
    max_friction_ratio: float
    min_heel_clearance: float
    min_toe_clearance: float
    max_torque: float
    conditions: tuple[Condition, ...]
    orbit: OrbitSamples
    impact: ImpactAtOrbit
    return_map: ReturnMap | RotationReturnMap
    foot_rotation: RotationOrbit | None = None

    @property
    def slowest_sdot_after_impact(self) -> float:
        """The smallest ṡ⁺ from which an on-path step is completed (`ReturnMap.slowest_start`) [1/s]."""
        return math.sqrt(self.return_map.slowest_start())

    def condition(self, name: str) -> Condition:
        """The condition called `name` (KeyError if there is none)."""
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(name)

    @property
    def exists(self) -> bool:
        """A periodic motion exists: compatible impact, δ > 0, each phase's eq.-28 denominator one-signed,
        w* > 0, w(s) > 0."""
        names = _EXISTENCE if self.foot_rotation is None else _EXISTENCE_ROTATION
        return all(self.condition(n).holds for n in names)

    @property
    def unique(self) -> bool:
        """The affine return map has exactly one fixed point (λ != 1) and it is a motion."""
        return self.exists and self.eigenvalue != 1.0

    @property
    def stable(self) -> bool:
        """The periodic motion is exponentially stable: 0 <= λ < 1."""
        return self.exists and self.condition("eigenvalue_in_unit_interval").holds

    @property
    def admissible(self) -> bool:
        """Every condition holds (analytic and physical)."""
        return all(c.holds for c in self.conditions)

    @property
    def failed(self) -> tuple[Condition, ...]:
        """The conditions that do not hold."""
        return tuple(c for c in self.conditions if not c.holds)

    def predict_sdot_before_impact(self, sdot0_minus: float, steps: int) -> np.ndarray:
        """ṡ⁻ over `steps` impacts of the return map from ṡ⁻_0 (nan once w⁻ <= 0)."""
        w = np.empty(steps + 1)
        w[0] = sdot0_minus ** 2
        for k in range(steps):
            w[k + 1] = self.return_map.next_w(w[k])
        with np.errstate(invalid="ignore"):
            return np.where(w > 0.0, np.sqrt(np.abs(w)), np.nan)

    def summary(self) -> str:
        """A few lines: the fixed point, the timing (and the foot rotation) and every condition."""
        lines = [
            f"Phi={self.Phi:.6g} Psi={self.Psi:.6g} delta={self.delta:.6g} lambda={self.eigenvalue:.6g} "
            f"w*={self.w_star:.6g}",
            f"sdot-={self.sdot_before_impact:.6g} 1/s sdot+={self.sdot_after_impact:.6g} 1/s "
            f"T={self.step_duration:.4f} s L={self.step_length:.4f} m v={self.speed:.4f} m/s",
        ]
        if self.foot_rotation is not None:
            lines.append(self.foot_rotation.summary())
        if self.exists and self.stable:
            lines.append(f"basin on the path: every start with sdot+ > {self.slowest_sdot_after_impact:.6g} 1/s "
                         "walks on and converges")
        lines += [str(c) for c in self.conditions]
        return "\n".join(lines)


def joint_limits(biped: Biped, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The URDF's lower and upper position limits [rad] and effort limits [N·m] of the 6 joints in role
    order for stance `side` (stance hip, knee, ankle, swing hip, knee, ankle)."""
    idx = biped.joint_indices(side)
    model = biped.model
    return model.lowerPositionLimit[idx], model.upperPositionLimit[idx], model.effortLimit[idx]


def impact_at_orbit(biped: Biped, imp: ImpactMap, rate_end: np.ndarray, sdot_minus: float,
                    mu: float) -> ImpactAtOrbit:
    """The impact of `imp` (flat, `impact_map`, or on the toe, `toe_impact_map`) at the pre-impact
    velocity `rate_end` ṡ⁻ (`rate_end` = q_d'(1), or Q_d'(1) = (θ_d'(1), q_d'(1)) on the toe) and its
    admissibility: Λ_z > 0, |Λ_x| <= μ Λ_z, the impulse's centre of pressure on the landing sole, the
    old stance heel and toe moving up after it."""
    d = biped.description
    dq_end = np.asarray(rate_end, dtype=float) * sdot_minus
    lam = imp.impulse @ dq_end
    after = imp.old_stance_rate @ dq_end
    before = imp.landing_rate @ dq_end
    old_pose = biped.sole_pose(imp.side, imp.q_f)
    land_pose = biped.sole_pose(other_side(imp.side), imp.q_f)
    lift = biped.foot_points(old_pose, after)
    land = biped.foot_points(land_pose, before)
    v_minus = imp.T @ dq_end
    v_plus = imp.velocity @ dq_end
    e_minus = 0.5 * v_minus @ imp.M_f @ v_minus
    e_plus = 0.5 * v_plus @ imp.M_f @ v_plus
    cop = -lam[2] / lam[1]
    fr = abs(lam[0]) / lam[1] if lam[1] > 0 else math.inf
    conds = (
        _condition("impact_normal_impulse_positive", lam[1], ">", 0.0),
        _condition("impact_friction", fr, "<=", mu),
        _condition("impact_cop_behind_toe", cop, "<=", d.toe_x),
        _condition("impact_cop_ahead_of_heel", cop, ">=", d.heel_x),
        _condition("old_stance_heel_lifts_off", lift.heel_velocity[1], ">", 0.0),
        _condition("old_stance_toe_lifts_off", lift.toe_velocity[1], ">", 0.0),
    )
    return ImpactAtOrbit(impulse=lam, impulse_cop=float(cop), friction_ratio=float(fr),
                         liftoff_heel_velocity=lift.heel_velocity, liftoff_toe_velocity=lift.toe_velocity,
                         landing_heel_velocity=land.heel_velocity, landing_toe_velocity=land.toe_velocity,
                         energy_loss=float(1.0 - e_plus / e_minus), conditions=conds)


def _samples(biped: Biped, dyn: PathDynamics, t: np.ndarray, w: np.ndarray) -> OrbitSamples:
    """`OrbitSamples` of the path dynamics `dyn` at the step's w(s) and t(s) there."""
    with np.errstate(invalid="ignore"):
        sdot = np.sqrt(w)
    wrench = dyn.wrench(w)
    heel, toe = heel_toe_heights(dyn.swing_pose[:, 1], dyn.swing_pose[:, 2], biped.description.heel_x,
                                 biped.description.toe_x)
    sddot = dyn.sddot(w)
    zmp_check = -wrench[:, 2] / wrench[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        fr = np.abs(wrench[:, 0]) / wrench[:, 1]
    return OrbitSamples(s=dyn.s, t=t, w=w, sdot=sdot, sddot=sddot, q=dyn.q, dq=dyn.dq * sdot[:, None],
                        zmp=dyn.zmp, zmp_check=zmp_check, R_x=wrench[:, 0], R_z=wrench[:, 1],
                        friction_ratio=fr, heel_clearance=heel, toe_clearance=toe,
                        torques=dyn.torques(w), torso_pitch=dyn.torso_pitch, denominator=dyn.denominator,
                        foot_pitch=dyn.foot_pitch, rotating=dyn.rotating)


def phase_samples(samples: int, start: float) -> tuple[np.ndarray, np.ndarray]:
    """Uniform samples of the flat phase [0, s_r] and of the rotation phase [s_r, 1], `samples` + 1 in
    all (s_r in both), spaced as `samples` uniform points of [0, 1] would be (at least 2 per phase)."""
    n_flat = max(2, min(samples - 1, round((samples - 1) * start) + 1))
    return np.linspace(0.0, start, n_flat), np.linspace(start, 1.0, max(2, samples + 1 - n_flat))


def orbit_samples(biped: Biped, gait: Gait, rmap: ReturnMap | RotationReturnMap, side: str, samples: int,
                  w0: float | None = None) -> OrbitSamples:
    """The orbit at `samples` uniform s: dynamics evaluated there, w from the spectral solution.

    w(s) = e^{A(s)} (δ² w* + I(s)) on the interpolants of A and I; t(s) = ∫₀^s ds / √w. A rotation gait
    (`RotationReturnMap`) is sampled on each phase (`phase_samples`), w and t carried across s_r.

    Args:
        biped: the robot.
        gait: the gait whose orbit is sampled.
        rmap: its return map (`return_map` or `rotation_return_map`), which gives w* and the spectral A, I.
        side: stance side of the step.
        samples: number of uniform samples of s in [0, 1].
        w0: w(0) = ṡ(0)² [1/s²] of the step to sample (default: the orbit's, δ² w*).
    """
    w0 = rmap.delta ** 2 * rmap.w_star if w0 is None else float(w0)
    if isinstance(rmap, RotationReturnMap):
        s_flat, s_turn = phase_samples(samples, rmap.start)
        w_switch = rmap.w_switch(w0)
        t_switch = float(rmap.flat.time_at(w0, np.array([rmap.start]))[0])
        dyn = _concatenate(_flat_phase(biped, gait, side, s_flat), rotation_dynamics(biped, gait, side, s_turn))
        w = np.concatenate((rmap.flat.w_at(w0, s_flat), rmap.rotation.w_at(w_switch, s_turn)))
        t = np.concatenate((rmap.flat.time_at(w0, s_flat), t_switch + rmap.rotation.time_at(w_switch, s_turn)))
        return _samples(biped, dyn, t, w)
    s = np.linspace(0.0, 1.0, samples)
    dyn = path_dynamics(biped, gait, side, s)
    grid = rmap.grid
    w = rmap.w_at(w0, s)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_sdot_nodes = 1.0 / np.sqrt(rmap.w_from(w0))
        t = grid.interpolate(grid.cumulative @ inv_sdot_nodes, s)
    return _samples(biped, dyn, t, w)


def _denominator_sign(den: np.ndarray) -> float:
    """min_s den(s) sign(den(0)) / max_s |den(s)|: positive iff eq. 28's denominator keeps one sign."""
    with np.errstate(invalid="ignore", divide="ignore"):  # den = 0 everywhere: NaN, not positive
        return float(np.min(den * np.sign(den[0])) / np.max(np.abs(den)))


def _periodicity(gait: Gait) -> float:
    """max |q_d(0) - swap(q_d(1))| [rad]."""
    return float(np.max(np.abs(gait.path(0.0)[0] - swap_roles(gait.path(1.0)[0]))))


def _limit_conditions(biped: Biped, side: str, orbit: OrbitSamples) -> tuple[Condition, ...]:
    """The joints within the URDF's position limits and the torques within its efforts, on the samples."""
    lo, hi, effort = joint_limits(biped, side)
    joint_margin = float(np.min(np.minimum(orbit.q - lo, hi - orbit.q)))
    torque_margin = float(np.min(effort - np.abs(orbit.torques)))
    return (_condition("joint_limits", joint_margin, ">=", 0.0),
            _condition("torque_limits", torque_margin, ">=", 0.0))


def _clearance_conditions(orbit: OrbitSamples, inner: np.ndarray) -> tuple[Condition, ...]:
    """Swing heel and toe strictly above the ground inside the step, never below it (to LANDING_TOL)."""
    return (
        _condition("swing_heel_clearance", float(np.min(orbit.heel_clearance[inner])), ">", 0.0),
        _condition("swing_toe_clearance", float(np.min(orbit.toe_clearance[inner])), ">", 0.0),
        _condition("swing_foot_above_ground",
                   float(np.min(np.minimum(orbit.heel_clearance, orbit.toe_clearance))), ">=", -LANDING_TOL),
    )


def analyse(biped: Biped, gait: Gait, side: str = "left", mu: float = DEFAULT_MU,
            nodes: int = DEFAULT_NODES, samples: int = DEFAULT_SAMPLES) -> OrbitAnalysis:
    """The analytic return map of `gait` with stance `side`, its fixed point and every check.

    Analytic conditions (docs/method.md, "Zero dynamics and the return map"): impact compatibility,
    δ > 0, a·q_d' of one sign, w* > 0, w(s) > 0 on the step (existence and uniqueness), 0 <= λ < 1
    (stability). Admissibility along the orbit on `samples` uniform points: landing flat, R_z > 0,
    |R_x| <= μ R_z, ZMP on the sole, swing heel and toe above the ground inside the step, joint and
    torque limits of the URDF, and the impact (`ImpactAtOrbit`). A gait with a foot rotation has the
    conditions of both phases (`analyse_rotation`).

    Args:
        biped: the robot.
        gait: the gait to analyse.
        side: stance side of the step (the orbit does not depend on it).
        mu: friction coefficient [-] of the friction checks (ground reaction and impact impulse).
        nodes: Chebyshev-Lobatto nodes of the return map's quadrature (per phase with a foot rotation).
        samples: uniform samples of the along-orbit checks.
    """
    if gait.foot_rotation is not None:
        return analyse_rotation(biped, gait, side, mu, nodes, samples)
    rmap = return_map(biped, gait, side, nodes)
    orbit = orbit_samples(biped, gait, rmap, side, samples)
    w_star = rmap.w_star
    sdm = math.sqrt(w_star) if w_star > 0 else math.nan
    imp = impact_at_orbit(biped, rmap.impact, rmap.dynamics.dq[-1], sdm, mu)
    w_nodes = rmap.orbit_w()
    w_min = float(min(np.min(w_nodes), np.min(orbit.w)))
    duration = float(orbit.t[-1])
    land = rmap.dynamics.swing_pose[-1]
    step_length = float(land[0])
    inner = (orbit.s >= CLEARANCE_INTERIOR[0]) & (orbit.s <= CLEARANCE_INTERIOR[1])
    conds = _orbit_conditions(biped, gait, side, mu, rmap, orbit, imp, w_min, land, inner, slice(None),
                              (("zmp_denominator_keeps_sign", orbit.denominator),))
    return _orbit_analysis(side, rmap, w_star, sdm, w_min, duration, step_length, orbit, inner, conds, imp)


def _orbit_conditions(biped: Biped, gait: Gait, side: str, mu: float, rmap, orbit: OrbitSamples,
                      imp: ImpactAtOrbit, w_min: float, land: np.ndarray, inner: np.ndarray, contact,
                      denominators: tuple[tuple[str, np.ndarray], ...], extra: tuple[Condition, ...] = ()
                      ) -> tuple[Condition, ...]:
    """Every condition of an orbit, in the report's order: existence, uniqueness and stability (with
    eq. 28's `denominators` one-signed, each phase's), the landing, the stance foot's contact on its
    `contact` samples (the flat sole's: all of a flat-foot step, the flat phase of a rotation), the ZMP
    path's ends on the sole and the ZMP on it, the `extra` conditions (the rotation phase's), the
    clearances inside the step, the joint and torque limits and the impact's."""
    d = biped.description
    return (
        _condition("position_periodic", _periodicity(gait), "<=", POSITION_PERIODICITY_TOL),
        _condition("impact_compatible", rmap.impact_residual, "<=", IMPACT_RESIDUAL_TOL),
        _condition("impact_factor_positive", rmap.delta, ">", 0.0),
        *(_condition(name, _denominator_sign(den), ">", 0.0) for name, den in denominators),
        _condition("fixed_point_positive", rmap.w_star, ">", 0.0),
        _condition("w_positive_along_step", w_min, ">", 0.0),
        _condition("eigenvalue_in_unit_interval", rmap.eigenvalue, "<", 1.0),
        _condition("eigenvalue_nonnegative", rmap.eigenvalue, ">=", 0.0),
        _condition("landing_height", abs(land[1]), "<=", LANDING_TOL),
        _condition("landing_pitch", abs(land[2]), "<=", LANDING_TOL),
        _condition("normal_force_positive", float(np.min(orbit.R_z[contact])), ">", 0.0),
        _condition("friction", float(np.max(orbit.friction_ratio[contact])), "<=", mu),
        _condition("zmp_ahead_of_heel", float(min(gait.zmp_start, gait.zmp_end)), ">=", d.heel_x),
        _condition("zmp_behind_toe", float(max(gait.zmp_start, gait.zmp_end)), "<=", d.toe_x),
        _condition("zmp_tracks_path", float(np.max(np.abs(orbit.zmp_check - orbit.zmp))), "<=", 1e-9),
    ) + extra + _clearance_conditions(orbit, inner) + _limit_conditions(biped, side, orbit) + imp.conditions


def _orbit_analysis(side: str, rmap, w_star: float, sdm: float, w_min: float, duration: float, step_length: float,
                    orbit: OrbitSamples, inner: np.ndarray, conds: tuple[Condition, ...], imp: ImpactAtOrbit,
                    foot: RotationOrbit | None = None) -> OrbitAnalysis:
    """The `OrbitAnalysis` of a return map (flat-foot or two-phase) and its orbit's samples, with the
    margins read from the samples (`inner`: the clearances' interior)."""
    return OrbitAnalysis(
        side=side, Phi=rmap.Phi, Psi=rmap.Psi, delta=rmap.delta, impact_residual=rmap.impact_residual,
        eigenvalue=rmap.eigenvalue, w_star=w_star, sdot_before_impact=sdm,
        sdot_after_impact=rmap.delta * sdm, w_min=w_min, step_duration=duration, step_length=step_length,
        speed=step_length / duration, min_normal_force=float(np.min(orbit.R_z)),
        max_friction_ratio=float(np.max(orbit.friction_ratio)),
        min_heel_clearance=float(np.min(orbit.heel_clearance[inner])),
        min_toe_clearance=float(np.min(orbit.toe_clearance[inner])),
        max_torque=float(np.max(np.abs(orbit.torques))), conditions=conds, orbit=orbit, impact=imp,
        return_map=rmap, foot_rotation=foot)


def _real_roots_inside(coefficients: np.ndarray, end: float) -> np.ndarray:
    """The real roots in (0, end) of a polynomial (highest power first)."""
    if len(coefficients) < 2 or not np.any(coefficients[:-1]):
        return np.empty(0)
    r = np.roots(np.trim_zeros(coefficients, "f"))
    # a simple real root comes out real; a pair within round-off of a double root is an inflection
    # of the integral, never its extremum, so it may be dropped
    r = r.real[np.abs(r.imag) <= 1e-9 * max(1.0, end)]
    return r[(r > 0.0) & (r < end)]


def heel_lift_margin(rotation: FootRotation) -> float:
    """min over σ ∈ [0, 1 - s_r] of p(σ) = θ_d / σ² = b_n σ^(n-2) + ... + b₂ [rad], exactly (at the ends
    and the real roots of p'): θ_d = σ² p(σ) > 0 on (s_r, 1], the heel up, when it is positive. p(0) =
    b₂ = θ_d''(s_r) / 2: a zero there counts as no margin (the heel leaves the ground with no angular
    acceleration)."""
    p = np.array(rotation.coefficients)
    end = 1.0 - rotation.start
    points = np.concatenate(([0.0, end], _real_roots_inside(np.polyder(p), end)))
    return float(np.min(np.polyval(p, points)))


def max_foot_pitch(rotation: FootRotation) -> float:
    """max over s ∈ [s_r, 1] of θ_d(s) [rad], exactly (at the ends and the real roots of θ_d')."""
    full = np.array(rotation.coefficients + (0.0, 0.0))
    end = 1.0 - rotation.start
    points = np.concatenate(([0.0, end], _real_roots_inside(np.polyder(full), end)))
    return float(np.max(np.polyval(full, points)))


def analyse_rotation(biped: Biped, gait: Gait, side: str = "left", mu: float = DEFAULT_MU,
                     nodes: int = DEFAULT_NODES, samples: int = DEFAULT_SAMPLES) -> OrbitAnalysis:
    """`analyse` of a gait with a foot rotation: the two-phase return map (`rotation_return_map`), its
    fixed point and the conditions of both phases (docs/rotation.md, "Conditions"), in this order:

    - existence and stability: q_d(0) = swap(q_d(1)); the toe impact compatible (q_d'(0) parallel to
      Δ Q_d'(1)); δ > 0; each phase's eq.-28 denominator one-signed (`zmp_denominator_keeps_sign` on
      [0, s_r], `pivot_denominator_keeps_sign` on [s_r, 1]); w* > 0; w > 0 over both phases (nodes and
      samples); 0 <= λ < 1;
    - the landing: the swing sole at height 0 and pitch 0 in the world at s = 1 with the stance foot
      pitched θ_d(1) about its toe;
    - the flat phase: R_z > 0 and |R_x| <= μ R_z of the ground wrench; the ZMP on the sole, l_d(0) and
      l_d(s_r) in [heel_x, toe_x]. l_d(s_r) is the toe by construction (the foot starts to turn when
      the ZMP reaches it), so the designer's toe-side margin cannot apply to this phase and the check is
      that l_d(0) lies on the sole, not past the toe; the ZMP on l_d(s) at every sample of both phases
      (at the toe in the rotation phase, where it follows from the pivot row);
    - the rotation phase: the toe reaction R_z > 0 and |R_x| <= μ R_z; the heel up, θ_d > 0 on
      (s_r, 1] (`heel_lift_margin`, exact);
    - both phases: swing heel and toe above the ground inside the step; joint and torque limits;
    - the impact on the toe (`ImpactAtOrbit`): the landing impulse in the friction cone with its centre
      of pressure on the landing sole, the old stance foot's heel and toe moving up after it.

    Arguments as `analyse`; `samples` uniform samples are shared by the two phases (`phase_samples`).
    """
    rotation = gait.foot_rotation
    if rotation is None:
        raise GaitError("the gait has no foot-rotation phase", path=gait.source, key="foot_rotation")
    rmap = rotation_return_map(biped, gait, side, nodes)
    orbit = orbit_samples(biped, gait, rmap, side, samples)
    w_star = rmap.w_star
    sdm = math.sqrt(w_star) if w_star > 0 else math.nan
    imp = impact_at_orbit(biped, rmap.impact, rmap.end_rate, sdm, mu)
    w_min = float(min(np.min(rmap.orbit_w()), np.min(orbit.w)))
    flat, turn = ~orbit.rotating, orbit.rotating
    land = rmap.rotation.dynamics.swing_pose[-1]
    step_length = float(land[0])
    duration = float(orbit.t[-1])
    inner = (orbit.s >= CLEARANCE_INTERIOR[0]) & (orbit.s <= CLEARANCE_INTERIOR[1])
    heel_margin = heel_lift_margin(rotation)
    conds = _orbit_conditions(
        biped, gait, side, mu, rmap, orbit, imp, w_min, land, inner, flat,
        (("zmp_denominator_keeps_sign", orbit.denominator[flat]), ("pivot_denominator_keeps_sign",
                                                                   orbit.denominator[turn])),
        (_condition("toe_normal_force_positive", float(np.min(orbit.R_z[turn])), ">", 0.0),
         _condition("toe_friction", float(np.max(orbit.friction_ratio[turn])), "<=", mu),
         _condition("heel_up", heel_margin, ">", 0.0)))
    foot = RotationOrbit(
        start=rotation.start, Phi1=rmap.Phi1, I1=rmap.I1, Phi2=rmap.Phi2, I2=rmap.I2,
        start_time=float(orbit.t[flat][-1]), final_pitch=float(rotation.pitch(1.0)[0]),
        max_pitch=max_foot_pitch(rotation), heel_lift_margin=heel_margin,
        min_toe_normal_force=float(np.min(orbit.R_z[turn])),
        max_toe_friction_ratio=float(np.max(orbit.friction_ratio[turn])), landing_pose=land)
    return _orbit_analysis(side, rmap, w_star, sdm, w_min, duration, step_length, orbit, inner, conds, imp, foot)
