"""The walking speed through the ZMP path: one joint path, a family of linear ZMP paths, their orbits.

On the path the joint path fixes q, q', q'' at every s, and the ZMP path enters the zero dynamics only
through l = l_d(s) in the ZMP row (`model.zmp_row`): a = a₀ + l a₁, b = b₀ + l b₁, each part affine
in l (docs/method.md, "Zero dynamics and the return map"). So at every node

    α(s; l) = -[(n₀ + c₀) + l (n₁ + c₁)] / (d₀ + l d₁),   β(s; l) = -(g₀ + l g₁) / (d₀ + l d₁),

with d = a·q_d', n = a·q_d'', c the row's velocity part at unit ṡ and g its gravity part, and the
torques and ground wrench on the path are affine in (α, β, w) with coefficients of the joint path
alone. One evaluation of the joint path's parts (`zmp_family`) then gives the return map
w⁻ ↦ Φ (δ² w⁻ + I(1)) (impact factor δ from the joint path only), the fixed point, the orbit's speed and
period and every analytic condition of `analysis.analyse` that the ZMP path touches, for any number
of linear ZMP paths l_d(s) = l₀ + (l₁ - l₀) s at once, vectorized: `ZmpFamily.orbits`. The conditions
of the joint path alone (periodicity, impact compatibility, landing, clearance, joint limits and
the impact's, whose signs do not depend on the speed) are `analyse`'s, checked once.

`speed_range` sweeps the end points (l₀, l₁) over the sole within the design's margin and keeps the
admissible orbits: the speeds the joint path can walk at through its ZMP path alone.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.polynomial import chebyshev as cheb
from scipy.optimize import brentq

from .analysis import DEFAULT_NODES, DEFAULT_SAMPLES, OrbitAnalysis, analyse, joint_limits, spectral_grid
from .controller import Controller
from .description import N_JOINTS
from .errors import GaitError, OptionError
from .gait import Gait
from .impact import DEFAULT_MU
from .model import Biped
from .simulate import InitialState, Run, SimulationResult, SimulationSettings, StepRecord

#: The ZMP path is kept this far inside heel and toe [m] (the designer's margin, `design.ZMP_MARGIN_M`).
ZMP_MARGIN_M = 0.02
#: The ZMP path's end points may pass the margin's bounds by this round-off [m].
ZMP_BOUND_TOL = 1e-12
#: Spacing of the end points of the ZMP paths `speed_range` sweeps [m].
DEFAULT_ZMP_SPACING_M = 2.5e-3
#: Width of the speed bins of `SpeedRange.rows` [m/s].
DEFAULT_SPEED_BIN = 0.02
#: Candidates evaluated together by `ZmpFamily.orbits` (memory: a few arrays of samples x this).
_CHUNK = 512

#: `analyse`'s conditions that the ZMP path does not change (checked once on the joint path).
JOINT_PATH_CONDITIONS = (
    "position_periodic", "impact_compatible", "impact_factor_positive", "landing_height", "landing_pitch",
    "swing_heel_clearance", "swing_toe_clearance", "swing_foot_above_ground", "joint_limits",
    "impact_normal_impulse_positive", "impact_friction", "impact_cop_behind_toe", "impact_cop_ahead_of_heel",
    "old_stance_heel_lifts_off", "old_stance_toe_lifts_off",
)


@dataclass(frozen=True)
class PathParts:
    """The joint path's parts of the zero dynamics at points s (first axis), each the constant and the
    coefficient of l in the ZMP row: d = a·q_d', n = a·q_d'', c (velocity part at unit ṡ), g (gravity);
    and what makes torques τ = T_a α w + T_w w + T_a β + T_0 ... (`torques`) and wrench affine."""

    s: np.ndarray
    d: np.ndarray  # (n, 2): d₀, d₁
    n: np.ndarray
    c: np.ndarray
    g: np.ndarray
    wrench_dq: np.ndarray  # W q_d' (n, 3): the wrench per unit s̈
    wrench_w: np.ndarray  # W q_d'' + w - w_g (n, 3): per unit ṡ², besides s̈
    wrench_0: np.ndarray  # w_g (n, 3)
    torque_dq: np.ndarray  # M q_d' (n, 6)
    torque_w: np.ndarray  # M q_d'' + h - h_g (n, 6)
    torque_0: np.ndarray  # h_g (n, 6)

    def alpha_beta(self, l: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(α, β, den) at the points for ZMP positions l (points x candidates)."""
        den = self.d[:, :1] + l * self.d[:, 1:]
        with np.errstate(invalid="ignore", divide="ignore"):  # den = 0: a candidate without zero dynamics
            alpha = -((self.n[:, :1] + self.c[:, :1]) + l * (self.n[:, 1:] + self.c[:, 1:])) / den
            beta = -(self.g[:, :1] + l * self.g[:, 1:]) / den
        return alpha, beta, den


def path_parts(biped: Biped, gait: Gait, side: str, s: np.ndarray) -> PathParts:
    """`PathParts` of `gait`'s joint path at s, from the stance model's terms at (q_d, q_d') and (q_d, 0)."""
    q, dq, ddq = gait.path_grid(s)
    stance = biped.stance_model(side)
    zero = np.zeros(N_JOINTS)
    n = len(s)
    d, nn, c, g = (np.empty((n, 2)) for _ in range(4))
    wrench_dq, wrench_w, wrench_0 = (np.empty((n, 3)) for _ in range(3))
    torque_dq, torque_w, torque_0 = (np.empty((n, N_JOINTS)) for _ in range(3))
    for i in range(n):
        M, h, W, w = stance.terms(q[i], dq[i])
        _, h_g, _, w_g = stance.terms(q[i], zero)
        a0, a1 = W[2], W[1]  # a = a₀ + l a₁ (`zmp_row`)
        d[i] = a0 @ dq[i], a1 @ dq[i]
        nn[i] = a0 @ ddq[i], a1 @ ddq[i]
        c[i] = w[2] - w_g[2], w[1] - w_g[1]
        g[i] = w_g[2], w_g[1]
        wrench_dq[i], wrench_w[i], wrench_0[i] = W @ dq[i], W @ ddq[i] + w - w_g, w_g
        torque_dq[i], torque_w[i], torque_0[i] = M @ dq[i], M @ ddq[i] + h - h_g, h_g
    return PathParts(s=np.asarray(s, dtype=float), d=d, n=nn, c=c, g=g, wrench_dq=wrench_dq, wrench_w=wrench_w,
                     wrench_0=wrench_0, torque_dq=torque_dq, torque_w=torque_w, torque_0=torque_0)


@dataclass(frozen=True)
class FamilyOrbits:
    """The periodic orbit of each candidate ZMP path (l₀, l₁) = (`zmp_start`, `zmp_end`) of a family
    (arrays over candidates): `Phi`, `I1` (w(1) = Φ (w(0) + I(1))), λ = δ² Φ (`eigenvalue`), w* and
    ṡ⁻* (`w_star`, `sdot_before_impact`), `step_duration` [s], `speed` [m/s] and the margins of the
    conditions the ZMP path touches: `w_min`, `min_normal_force` [N], `max_friction_ratio`,
    `torque_margin` [N·m], `denominator_sign` (min over s of den sign(den(0)) / max |den|), and
    `admissible` (every condition of `analyse` holds, the ZMP within the margin)."""

    zmp_start: np.ndarray
    zmp_end: np.ndarray
    Phi: np.ndarray
    I1: np.ndarray
    eigenvalue: np.ndarray
    w_star: np.ndarray
    sdot_before_impact: np.ndarray
    step_duration: np.ndarray
    speed: np.ndarray
    w_min: np.ndarray
    min_normal_force: np.ndarray
    max_friction_ratio: np.ndarray
    torque_margin: np.ndarray
    denominator_sign: np.ndarray
    admissible: np.ndarray


@dataclass(frozen=True)
class StepPrediction:
    """One step of a candidate ZMP path from w(0) = `w0` (arrays over candidates): w⁻ = w(1) at the
    impact, the smallest w(s) along the step, the smallest R_z [N], the largest friction ratio, the
    torque margin [N·m] and the sign margin of eq. 28's denominator; `admissible` when every one holds."""

    w_minus: np.ndarray
    w_min: np.ndarray
    min_normal_force: np.ndarray
    max_friction_ratio: np.ndarray
    torque_margin: np.ndarray
    admissible: np.ndarray


@dataclass(frozen=True)
class ZmpFamily:
    """A gait's joint path with its linear ZMP path left free: `PathParts` on the return map's
    Chebyshev nodes and on `analyse`'s uniform samples, the impact factor δ, the step length [m], the
    sole's bounds for the ZMP with the margin [m], μ, the joints' effort limits and whether the joint
    path's own conditions (`JOINT_PATH_CONDITIONS`) hold (`joint_path_ok`, `joint_path_failures`)."""

    gait: Gait
    side: str
    nodes: PathParts
    samples: PathParts
    delta: float
    step_length: float
    zmp_bounds: tuple[float, float]
    mu: float
    effort: np.ndarray
    joint_path_failures: tuple[str, ...]
    #: the node interpolant at the uniform samples as one matrix (samples x nodes)
    interpolation: np.ndarray

    @property
    def joint_path_ok(self) -> bool:
        """Whether every condition of the joint path alone holds."""
        return not self.joint_path_failures

    def _w(self, parts: PathParts, l0: np.ndarray, l1: np.ndarray):
        """A(s), I(s) on the nodes for the candidates (nodes x candidates; `SpectralGrid.interpolate`
        returns candidates x points), and (α, β, den) at `parts`' points."""
        grid = spectral_grid(len(self.nodes.s))
        alpha_n, beta_n, _ = self.nodes.alpha_beta(l0 + (l1 - l0) * self.nodes.s[:, None])
        A = grid.cumulative @ (2.0 * alpha_n)
        with np.errstate(over="ignore", invalid="ignore"):
            I = grid.cumulative @ (2.0 * beta_n * np.exp(-A))
        return grid, A, I, parts.alpha_beta(l0 + (l1 - l0) * parts.s[:, None])

    def _w_samples(self, A: np.ndarray, I: np.ndarray, w0) -> np.ndarray:
        """w(s) = e^{A(s)} (w0 + I(s)) at the uniform samples from A, I on the nodes (samples x candidates)."""
        return np.exp(self.interpolation @ A) * (w0 + self.interpolation @ I)

    def _along(self, parts: PathParts, w: np.ndarray, alpha: np.ndarray, beta: np.ndarray):
        """Normal force, friction ratio and torque margin at the points for w(s) (points x candidates):
        each component affine in (s̈, w) with the joint path's coefficients, one at a time."""
        sddot = alpha * w + beta

        def component(dq: np.ndarray, ww: np.ndarray, zero: np.ndarray) -> np.ndarray:
            return dq[:, None] * sddot + ww[:, None] * w + zero[:, None]

        r_x = component(parts.wrench_dq[:, 0], parts.wrench_w[:, 0], parts.wrench_0[:, 0])
        r_z = component(parts.wrench_dq[:, 1], parts.wrench_w[:, 1], parts.wrench_0[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(r_z > 0.0, np.abs(r_x) / r_z, np.inf)
        margin = np.full(w.shape[1], np.inf)
        for j in range(N_JOINTS):
            tau = component(parts.torque_dq[:, j], parts.torque_w[:, j], parts.torque_0[:, j])
            margin = np.minimum(margin, np.min(self.effort[j] - np.abs(tau), axis=0))
        return np.min(r_z, axis=0), np.max(ratio, axis=0), margin

    def _zmp_ok(self, l0: np.ndarray, l1: np.ndarray) -> np.ndarray:
        lo, hi = self.zmp_bounds  # to ZMP_BOUND_TOL: heel + margin is not exact in binary (-0.06 + 0.02)
        return (np.minimum(l0, l1) >= lo - ZMP_BOUND_TOL) & (np.maximum(l0, l1) <= hi + ZMP_BOUND_TOL)

    def orbits(self, zmp_start, zmp_end) -> FamilyOrbits:
        """The periodic orbit and its conditions for each ZMP path (l₀, l₁) (arrays of one shape)."""
        l0 = np.atleast_1d(np.asarray(zmp_start, dtype=float)).ravel()
        l1 = np.broadcast_to(np.asarray(zmp_end, dtype=float), l0.shape).ravel() if np.ndim(zmp_end) == 0 \
            else np.asarray(zmp_end, dtype=float).ravel()
        if l0.shape != l1.shape:
            raise OptionError(f"{l0.size} ZMP starts for {l1.size} ends", option="zmp_end", value=l1.size)
        parts = [self._orbit_chunk(l0[i:i + _CHUNK], l1[i:i + _CHUNK]) for i in range(0, l0.size, _CHUNK)]
        fields = {name: np.concatenate([getattr(p, name) for p in parts]) if parts else np.empty(0)
                  for name in FamilyOrbits.__dataclass_fields__}
        return FamilyOrbits(**fields)

    def _orbit_chunk(self, l0: np.ndarray, l1: np.ndarray) -> FamilyOrbits:
        grid, A, I, (alpha, beta, den) = self._w(self.samples, l0, l1)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            Phi = np.exp(A[-1])
            lam = self.delta ** 2 * Phi
            w_star = np.where(lam < 1.0, Phi * I[-1] / (1.0 - lam), np.nan)
            w0 = self.delta ** 2 * w_star
            w_nodes = np.exp(A) * (w0 + I)
            w = self._w_samples(A, I, w0)
            duration = (grid.cumulative @ (1.0 / np.sqrt(w_nodes)))[-1]
        w_min = np.minimum(np.min(w_nodes, axis=0), np.min(w, axis=0))
        r_z, ratio, torque = self._along(self.samples, w, alpha, beta)
        with np.errstate(invalid="ignore", divide="ignore"):  # den = 0 everywhere: NaN, not admissible
            den_sign = np.min(den * np.sign(den[:1]), axis=0) / np.max(np.abs(den), axis=0)
            admissible = (self.joint_path_ok & self._zmp_ok(l0, l1) & (den_sign > 0.0) & (w_star > 0.0)
                          & (w_min > 0.0) & (lam < 1.0) & (lam >= 0.0) & (r_z > 0.0) & (ratio <= self.mu)
                          & (torque >= 0.0))
        with np.errstate(invalid="ignore"):
            sdot_minus = np.sqrt(w_star)  # nan where there is no fixed point
        return FamilyOrbits(zmp_start=l0, zmp_end=l1, Phi=Phi, I1=I[-1], eigenvalue=lam, w_star=w_star,
                            sdot_before_impact=sdot_minus, step_duration=duration,
                            speed=self.step_length / duration, w_min=w_min, min_normal_force=r_z,
                            max_friction_ratio=ratio, torque_margin=torque, denominator_sign=den_sign,
                            admissible=admissible)

    def predict(self, zmp_start, zmp_end, w0: float, correction: np.ndarray | None = None) -> StepPrediction:
        """One step of each ZMP path (l₀, l₁) from w(0) = w0 = (ṡ⁺)², on the uniform samples:
        w(s) = e^{A(s)} (w0 + I(s)) + D(s), with D the `correction` at the uniform samples (what the
        plant measured beyond the model, None: 0), w⁻ = w(1), and the conditions along it."""
        l0 = np.atleast_1d(np.asarray(zmp_start, dtype=float))
        l1 = np.broadcast_to(np.asarray(zmp_end, dtype=float), l0.shape)
        grid, A, I, (alpha, beta, den) = self._w(self.samples, l0, l1)
        d_samples = np.zeros(len(self.samples.s)) if correction is None else np.asarray(correction, dtype=float)
        d_nodes = np.interp(self.nodes.s, self.samples.s, d_samples)
        with np.errstate(over="ignore", invalid="ignore"):
            w = (self._w_samples(A, I, w0)
                 + d_samples[:, None])
            w_minus = np.exp(A[-1]) * (w0 + I[-1]) + d_samples[-1]
            w_nodes = np.exp(A) * (w0 + I) + d_nodes[:, None]
            w_min = np.minimum(np.min(w_nodes, axis=0), np.min(w, axis=0))
        r_z, ratio, torque = self._along(self.samples, w, alpha, beta)
        den_sign = np.min(den * np.sign(den[:1]), axis=0)
        with np.errstate(invalid="ignore"):
            admissible = (self._zmp_ok(l0, l1) & (den_sign > 0.0) & (w_min > 0.0) & (r_z > 0.0)
                          & (ratio <= self.mu) & (torque >= 0.0))
        return StepPrediction(w_minus=w_minus, w_min=w_min, min_normal_force=r_z, max_friction_ratio=ratio,
                              torque_margin=torque, admissible=admissible)

    def profile(self, zmp_start: float, zmp_end: float, w0: float) -> np.ndarray:
        """The model's w(s) = e^{A(s)} (w0 + I(s)) of one ZMP path at the uniform samples."""
        grid, A, I, _ = self._w(self.samples, np.atleast_1d(float(zmp_start)), np.atleast_1d(float(zmp_end)))
        return self._w_samples(A, I, w0)[:, 0]


def zmp_family(biped: Biped, gait: Gait, side: str = "left", mu: float = DEFAULT_MU,
               margin: float = ZMP_MARGIN_M, nodes: int = DEFAULT_NODES,
               samples: int = DEFAULT_SAMPLES) -> ZmpFamily:
    """The `ZmpFamily` of `gait`'s joint path: its parts at the nodes and samples, δ and the step
    length from `analyse` of the gait itself (which also checks the joint path's own conditions).
    Flat-foot gaits only: a rotation gait's ZMP path is held at the toe after s_r."""
    gait.require_flat_foot("the ZMP-path family")
    d = biped.description
    if not 0.0 <= margin < 0.5 * (d.toe_x - d.heel_x):
        raise OptionError(f"a ZMP margin of {margin} m leaves no room on the sole [{d.heel_x}, {d.toe_x}] m",
                          option="margin", value=margin)
    base: OrbitAnalysis = analyse(biped, gait, side, mu, nodes, samples)
    failures = tuple(c.name for c in base.conditions if c.name in JOINT_PATH_CONDITIONS and not c.holds)
    uniform = np.linspace(0.0, 1.0, samples)
    return ZmpFamily(gait=gait, side=side, nodes=path_parts(biped, gait, side, spectral_grid(nodes).s),
                     samples=path_parts(biped, gait, side, uniform),
                     delta=base.delta, step_length=base.step_length,
                     zmp_bounds=(d.heel_x + margin, d.toe_x - margin), mu=mu,
                     effort=joint_limits(biped, side)[2], joint_path_failures=failures,
                     interpolation=cheb.chebvander(2.0 * uniform - 1.0, nodes - 1)
                     @ spectral_grid(nodes).to_coefficients)


@dataclass(frozen=True)
class SpeedRow:
    """A speed the joint path walks at and the ZMP path that gives it (the candidate of its speed bin
    with the smallest λ): `speed` [m/s], `zmp_start`, `zmp_end` [m], `eigenvalue`, `step_duration` [s],
    `sdot_before_impact` [1/s] and the margins `min_normal_force` [N], `max_friction_ratio`."""

    speed: float
    zmp_start: float
    zmp_end: float
    eigenvalue: float
    step_duration: float
    sdot_before_impact: float
    min_normal_force: float
    max_friction_ratio: float


@dataclass(frozen=True)
class SpeedRange:
    """The admissible speeds of a joint path through its linear ZMP path: `min` and `max` [m/s] over the
    swept candidates (`candidates` in all, `admissible` of them), one `SpeedRow` per speed bin."""

    min: float
    max: float
    rows: tuple[SpeedRow, ...]
    candidates: int
    admissible: int
    zmp_bounds: tuple[float, float]
    spacing: float

    def summary(self) -> str:
        """Lines for the console: the range, then the ZMP path of each bin."""
        lines = [f"speed range {self.min:.3f} to {self.max:.3f} m/s over a {self.spacing * 1e3:g} mm grid of end "
                 f"points ({self.admissible} of {self.candidates} linear ZMP paths in "
                 f"[{self.zmp_bounds[0]:.3f}, {self.zmp_bounds[1]:.3f}] m admissible; the speed falls steeply "
                 "at the slow edge, where w* -> 0, so a finer grid reaches lower)",
                 "  speed [m/s]  zmp start [m]  zmp end [m]  lambda   period [s]"]
        lines += [f"  {r.speed:10.3f}  {r.zmp_start:13.4f}  {r.zmp_end:11.4f}  {r.eigenvalue:6.4f}  "
                  f"{r.step_duration:9.4f}" for r in self.rows]
        return "\n".join(lines)


def speed_range(family: ZmpFamily, spacing: float = DEFAULT_ZMP_SPACING_M,
                speed_bin: float = DEFAULT_SPEED_BIN) -> SpeedRange:
    """Sweep (l₀, l₁) over the sole within the margin every `spacing` [m] and keep the admissible
    orbits; per `speed_bin` [m/s] the row of the smallest λ (the fastest-converging path)."""
    if not (math.isfinite(spacing) and spacing > 0.0):
        raise OptionError(f"must be a positive spacing in m, got {spacing}", option="spacing", value=spacing)
    lo, hi = family.zmp_bounds
    ends = np.arange(lo, hi + 0.5 * spacing, spacing)
    l0, l1 = (v.ravel() for v in np.meshgrid(ends, ends, indexing="ij"))
    orbits = family.orbits(l0, l1)
    ok = np.flatnonzero(orbits.admissible)
    if ok.size == 0:
        raise GaitError(f"no linear ZMP path in [{lo:.3f}, {hi:.3f}] m gives an admissible orbit "
                        f"({', '.join(family.joint_path_failures) or 'every candidate fails a condition'})",
                        path=family.gait.source)
    speeds = orbits.speed[ok]
    bins = np.floor(speeds / speed_bin).astype(int)
    rows = []
    for b in np.unique(bins):
        members = ok[bins == b]
        i = members[np.argmin(orbits.eigenvalue[members])]
        rows.append(SpeedRow(speed=float(orbits.speed[i]), zmp_start=float(orbits.zmp_start[i]),
                             zmp_end=float(orbits.zmp_end[i]), eigenvalue=float(orbits.eigenvalue[i]),
                             step_duration=float(orbits.step_duration[i]),
                             sdot_before_impact=float(orbits.sdot_before_impact[i]),
                             min_normal_force=float(orbits.min_normal_force[i]),
                             max_friction_ratio=float(orbits.max_friction_ratio[i])))
    return SpeedRange(min=float(speeds.min()), max=float(speeds.max()), rows=tuple(rows), candidates=int(l0.size),
                      admissible=int(ok.size), zmp_bounds=(float(lo), float(hi)), spacing=float(spacing))


#: The regulator's paths keep the predicted ṡ above this fraction of the step's ṡ⁺ all along it
#: (w(s) >= its square times w(0)): the prediction, corrected by the last step's error profile, does not
#: see the joints' transient after an impact off the model (measured: it overestimates the smallest w
#: by 0.09-0.15 1/s² on a torso CoM 2 cm back, with w(0) = 0.63 1/s²).
SDOT_MARGIN = 0.6
#: A step teaches the regulator its model's error only if it began this close to the path: joint
#: errors [rad] and rate errors [rad/s] at its start (a start off the path, as after a push or the
#: walk's perturbed start, adds the feedback's transient, which is not the plant's steady error).
LEARN_MAX_ERROR_RAD = 0.015
LEARN_MAX_RATE_ERROR = 0.3
#: A step ended on its aim when its ṡ⁻ is within this of the aimed ṡ⁻ [-]; the step after such a step
#: teaches the speed error.
ORBIT_RTOL = 0.01
#: Directions (d l₀, d l₁) along which `zmp_line` may move the gait's own ZMP path: its end point, its
#: start point, or both together.
LINE_DIRECTIONS: tuple[tuple[float, float], ...] = ((0.0, 1.0), (1.0, 0.0), (1.0, 1.0))
#: Points of a `ZmpLine`'s table.
DEFAULT_LINE_POINTS = 401


@dataclass(frozen=True)
class ZmpLine:
    """The regulator's one knob: the ZMP paths (l₀, l₁) = `base` + θ `direction` through the gait's own
    path, θ over the sole within the margin (`theta`), their orbits (`orbits`), and the interval of θ
    (`steady`, containing the base path) on which every orbit is admissible and the speed monotone,
    which spans the speeds `min_speed` to `max_speed` [m/s]."""

    base: tuple[float, float]
    direction: tuple[float, float]
    theta: np.ndarray
    orbits: FamilyOrbits
    steady: tuple[float, float]
    min_speed: float
    max_speed: float

    def path(self, theta: float | np.ndarray) -> tuple:
        """(l₀, l₁) at θ."""
        return self.base[0] + theta * self.direction[0], self.base[1] + theta * self.direction[1]


def _line(family: ZmpFamily, direction: tuple[float, float], points: int) -> ZmpLine | None:
    lo, hi = family.zmp_bounds
    base = (family.gait.zmp_start, family.gait.zmp_end)
    limits = []
    for b, u in zip(base, direction, strict=True):
        if u != 0.0:
            limits.append(sorted(((lo - b) / u, (hi - b) / u)))
    t_lo, t_hi = max(v[0] for v in limits), min(v[1] for v in limits)
    theta = np.linspace(t_lo, t_hi, points)
    theta[np.argmin(np.abs(theta))] = 0.0  # the base path itself is on the table
    orbits = family.orbits(*(base[0] + theta * direction[0], base[1] + theta * direction[1]))
    i0 = int(np.argmin(np.abs(theta)))
    if not orbits.admissible[i0]:
        return None
    i, j = i0, i0  # the admissible stretch around the base path on which the speed is monotone
    sign = 0.0
    while j + 1 < points and orbits.admissible[j + 1]:
        step = np.sign(orbits.speed[j + 1] - orbits.speed[j])
        if sign and step != sign:
            break
        sign, j = sign or step, j + 1
    while i > 0 and orbits.admissible[i - 1] and (not sign or np.sign(orbits.speed[i] - orbits.speed[i - 1]) == sign):
        sign, i = sign or np.sign(orbits.speed[i] - orbits.speed[i - 1]), i - 1
    v = orbits.speed[i:j + 1]
    return ZmpLine(base=base, direction=direction, theta=theta, orbits=orbits,
                   steady=(float(theta[i]), float(theta[j])), min_speed=float(v.min()), max_speed=float(v.max()))


def zmp_line(family: ZmpFamily, direction: tuple[float, float] | None = None,
             points: int = DEFAULT_LINE_POINTS) -> ZmpLine:
    """The `ZmpLine` along `direction`, or for None the one of `LINE_DIRECTIONS` spanning the widest
    range of speeds; `OptionError` when the gait's own orbit is not admissible."""
    lines = [line for d in ((direction,) if direction is not None else LINE_DIRECTIONS)
             if (line := _line(family, d, points)) is not None]
    if not lines:
        raise OptionError("the gait's own ZMP path gives no admissible orbit to regulate around", option="gait",
                          value=family.gait.source)
    return max(lines, key=lambda line: line.max_speed - line.min_speed)


@dataclass(frozen=True)
class SpeedDecision:
    """What the regulator chose for step `step` at its start: the `target_speed` [m/s] (and the one it
    aimed at after the integral correction, `aimed_speed`), the step's ZMP path (`zmp_start`,
    `zmp_end` [m]) at `theta` on the line, the measured ṡ⁺ it started from [1/s], the ṡ⁻ it aimed at
    and the one its corrected return map predicts [1/s], whether that path reaches the aim, and the
    joint errors at the start (`start_error`)."""

    step: int
    target_speed: float
    aimed_speed: float
    theta: float
    zmp_start: float
    zmp_end: float
    sdot_after_impact: float
    aimed_sdot_before_impact: float
    predicted_sdot_before_impact: float
    reached: bool
    #: the largest joint error [rad] and rate error [rad/s] at the step's start
    start_error: tuple[float, float] = (0.0, 0.0)

    @property
    def began_on_path(self) -> bool:
        """Whether the step began close enough to the path to teach the model's error."""
        return self.start_error[0] <= LEARN_MAX_ERROR_RAD and self.start_error[1] <= LEARN_MAX_RATE_ERROR


class SpeedRegulator:
    """Step-to-step speed regulation through the ZMP path (docs/method.md, "Speed through the ZMP path").

    The paths are those of a `ZmpLine`, c(θ) = c₀ + θ u through the gait's own path c₀. The target
    speed V has its steady path c(θ*(V)), the one whose orbit walks at V (Brent's method on the
    line's orbits). At the start of each step, from the measured ṡ⁺ (w₀ = ṡ⁺²), the return map of the
    step is affine in w for each path: w⁻(θ) = Φ(θ) (w₀ + I(θ)) + b. The regulator takes the θ whose w⁻
    is the target orbit's w*(θ*(V)) (Brent's method between table points), among the paths whose
    predicted step keeps every analytic condition (ZMP on the sole within the margin, R_z > 0,
    friction, torque limits, eq. 28's denominator one-signed, and ṡ(s) >= `SDOT_MARGIN` ṡ⁺ all along
    the step, a margin on w(s) > 0); where none keeps the margin, the path that keeps the most speed;
    where none reaches the aim, the
    admissible path that comes nearest. On the controller's own model this is deadbeat: the step ends
    on the target orbit's ṡ⁻ and the next one, from its ṡ⁺, is that orbit.

    Off the model its predictions are off. Two integral terms correct them from what the steps
    measured: the profile D(s) += `prediction_gain` (w measured(s) - w model(s) - D(s)) along the
    step (the plant's w = ṡ² against the model's from the same ṡ⁺ on the same path), added to every
    prediction, so that w⁻ and the conditions along the step (w(s) > 0 above all: a plant's error is
    largest mid-step) are judged on what the plant does; and the aimed speed V_aim += `speed_gain`
    (V - v) (v = length / duration), which removes the steady speed error that a right ṡ⁻ on another
    plant's orbit leaves. Each learns only from steps it can trust: D from steps that began on the
    joint path (`LEARN_MAX_ERROR_RAD`, `LEARN_MAX_RATE_ERROR`), V_aim from steps that follow one that
    ended on the same aim (`ORBIT_RTOL`), so that the transient of a perturbed start is not taken for
    the plant's. The last step's error on w⁻ widens the margin of the next choice (`uncertainty`).
    """

    def __init__(self, family: ZmpFamily, line: ZmpLine, schedule: tuple[tuple[int, float], ...],
                 prediction_gain: float = 1.0, speed_gain: float = 1.0, *, option: str = "schedule"):
        # `option`: what gave the schedule (a command line's option), named in a refusal
        if not schedule or min(k for k, _ in schedule) != 0:
            raise OptionError("a speed schedule starts at step 0", option=option, value=schedule)
        for _, v in schedule:
            if not line.min_speed <= v <= line.max_speed:
                raise OptionError(f"target speed {v:g} m/s is outside the gait's speed range "
                                  f"[{line.min_speed:.3f}, {line.max_speed:.3f}] m/s through its ZMP path",
                                  option=option, value=v)
        self.family, self.line = family, line
        self.schedule = tuple(sorted(schedule))
        self.prediction_gain, self.speed_gain = float(prediction_gain), float(speed_gain)
        self.correction = np.zeros(len(family.samples.s))  # D(s) [1/s²] at the family's uniform samples
        self.aim: dict[float, float] = {}  # V -> V_aim [m/s]
        self.decisions: list[SpeedDecision] = []
        #: |w⁻ measured - w⁻ predicted| of the last step [1/s²], added to the margin of the next choice
        self.uncertainty = 0.0
        self._ended_on_aim: dict[int, float] = {}
        lo, hi = line.steady
        inside = (line.theta >= lo) & (line.theta <= hi)
        self._steady_theta, self._steady_speed = line.theta[inside], line.orbits.speed[inside]

    def target(self, step: int) -> float:
        """The target speed [m/s] of `step`."""
        return [v for k, v in self.schedule if k <= step][-1]

    def steady(self, speed: float) -> tuple[float, float]:
        """(θ*, w*) of the path whose orbit walks at `speed` [m/s] (clipped to the line's range)."""
        th, v = self._steady_theta, self._steady_speed
        speed = float(np.clip(speed, self.line.min_speed, self.line.max_speed))
        k = int(np.clip(np.searchsorted(v if v[-1] > v[0] else -v, speed if v[-1] > v[0] else -speed), 1, len(v) - 1))

        def gap(t: float) -> float:
            return float(self.family.orbits(*self.line.path(t)).speed[0] - speed)

        a, b = th[k - 1], th[k]
        theta = a if gap(a) == 0.0 else (b if gap(a) * gap(b) > 0.0 else brentq(gap, a, b, xtol=1e-13))
        return float(theta), float(self.family.orbits(*self.line.path(theta)).w_star[0])

    def choose(self, step: int, sdot_after_impact: float, start_error: tuple[float, float] = (0.0, 0.0)
               ) -> SpeedDecision:
        """The ZMP path of `step` from its measured ṡ⁺ and joint errors at its start (recorded in
        `decisions`)."""
        target = self.target(step)
        aimed = float(np.clip(self.aim.get(target, target), self.line.min_speed, self.line.max_speed))
        _, w_aim = self.steady(aimed)
        w0 = sdot_after_impact ** 2
        theta = self.line.theta
        pred = self.family.predict(*self.line.path(theta), w0, self.correction)
        safe = pred.admissible & (pred.w_min >= SDOT_MARGIN ** 2 * w0 + self.uncertainty)
        gap = np.where(safe, pred.w_minus - w_aim, np.nan)
        ok = np.flatnonzero(np.isfinite(gap))
        reached = False
        if not ok.size:  # nothing keeps the margin: the path whose predicted step keeps the most speed
            w_min = np.where(pred.admissible, pred.w_min, -np.inf)
            best = float(theta[int(np.argmax(w_min if np.isfinite(w_min).any() else pred.w_min))])
        else:
            i = ok[np.argmin(np.abs(gap[ok]))]
            best = float(theta[i])
            for j in (i - 1, i):  # a sign change between admissible neighbours: the exact path
                if 0 <= j < len(theta) - 1 and np.isfinite(gap[j]) and np.isfinite(gap[j + 1]) \
                        and gap[j] * gap[j + 1] <= 0.0:
                    best = brentq(lambda t: float(self.family.predict(*self.line.path(t), w0,
                                                                      self.correction).w_minus[0]) - w_aim,
                                  theta[j], theta[j + 1], xtol=1e-13)
                    reached = True
                    break
        l0, l1 = self.line.path(best)
        predicted = float(self.family.predict(l0, l1, w0, self.correction).w_minus[0])
        decision = SpeedDecision(step=step, target_speed=target, aimed_speed=aimed, theta=float(best),
                                 zmp_start=float(l0), zmp_end=float(l1), sdot_after_impact=float(sdot_after_impact),
                                 aimed_sdot_before_impact=math.sqrt(w_aim),
                                 predicted_sdot_before_impact=math.sqrt(max(predicted, 0.0)), reached=reached,
                                 start_error=(float(start_error[0]), float(start_error[1])))
        self.decisions.append(decision)
        return decision

    def learn(self, step: int, s: np.ndarray, sdot: np.ndarray, length: float, duration: float) -> None:
        """Correct the predictions from step `step` as it happened: its samples (s, ṡ) up to the impact
        (s increasing), its length [m] and duration [s]."""
        d = next(x for x in reversed(self.decisions) if x.step == step)
        sdot_minus = float(sdot[-1])
        self.uncertainty = abs(sdot_minus ** 2 - d.predicted_sdot_before_impact ** 2)
        if abs(sdot_minus - d.aimed_sdot_before_impact) <= ORBIT_RTOL * d.aimed_sdot_before_impact:
            self._ended_on_aim[step] = d.aimed_sdot_before_impact
        if not d.began_on_path:
            return
        grid = self.family.samples.s
        measured = np.interp(grid, s, np.asarray(sdot, dtype=float) ** 2)  # held at the last sample beyond it
        w_model = self.family.profile(d.zmp_start, d.zmp_end, d.sdot_after_impact ** 2)
        self.correction += self.prediction_gain * (measured - w_model - self.correction)
        # a step that follows one that ended on the same aim walks on that orbit (the plant's): what its
        # speed misses is the plant's steady error
        if d.reached and self._ended_on_aim.get(step - 1) == d.aimed_sdot_before_impact:
            self.aim[d.target_speed] = d.aimed_speed + self.speed_gain * (d.target_speed - length / duration)


def simulate_regulated(plant: Biped, controller: Controller, initial: InitialState, steps: int,
                       regulator: SpeedRegulator, settings: SimulationSettings | None = None,
                       on_step: Callable[[StepRecord], None] | None = None) -> SimulationResult:
    """`simulate` with the ZMP path of every step chosen by `regulator` at its start (from the
    initial ṡ, then from each impact's ṡ⁺), and its predictions corrected after each step. The
    controller's gait is restored afterwards; `regulator.decisions` holds what was chosen."""
    if initial.s != 0.0:
        raise OptionError(f"speed regulation starts a step at s = 0, not at s = {initial.s}", option="initial",
                          value=initial.s)
    base = controller.gait

    def apply(step: int, q: np.ndarray, dq: np.ndarray, sdot: float) -> None:
        qd, dqd, _ = base.path(0.0)
        error = (float(np.max(np.abs(qd - q))), float(np.max(np.abs(dqd * sdot - dq))))
        d = regulator.choose(step, sdot, error)
        controller.gait = replace(base, zmp_start=d.zmp_start, zmp_end=d.zmp_end)

    run = Run.create(plant, controller, settings)
    si = run.integrator.S_INDEX

    def landed(record: StepRecord) -> None:
        s, ds = run.log.step_path(record.index, si)  # the step's logged samples, touchdown last
        regulator.learn(record.index, s, ds, record.length, record.duration)
        if record.index + 1 < steps:
            apply(record.index + 1, record.impact.q, record.impact.dq, record.sdot_after_impact)
        if on_step is not None:
            on_step(record)

    apply(0, initial.q, initial.dq, initial.ds)
    try:
        return run.walk(initial, steps, landed)
    finally:
        controller.gait = base


__all__ = ["FamilyOrbits", "PathParts", "SpeedDecision", "SpeedRange", "SpeedRegulator", "SpeedRow", "StepPrediction",
           "ZmpFamily", "ZmpLine", "path_parts", "simulate_regulated", "speed_range", "zmp_family", "zmp_line"]
