"""The full-order Poincaré map of the simulated closed loop (docs/method.md, "Zero dynamics and the
return map").

The section is the instant just after an impact, s = 0. A point on it is

    z = (q, q̇, ṡ) ∈ R¹³        (role order, new stance leg; ṡ the controller's path rate)

and P(z) is the section point after one simulated step: single support by the simulator (either
route, every check), the rigid impact, the leg swap. Roles make P the same map whichever leg stands,
for a robot whose legs are alike. On the path the analytic return map predicts one eigenvalue of
DP at the fixed point, λ = δ²Φ of the zero dynamics (in w = ṡ² or in ṡ alike: dṡ⁺'/dṡ⁺ = λ ṡ⁺/ṡ⁺' = λ
at the fixed point), and the finite-time feedback brings every other direction onto the path within
the step, so the remaining twelve eigenvalues vanish. `analyse_poincare` measures all of them:
Newton on z - P(z) = 0 from the analytic orbit, then DP by central differences at several step sizes.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .analysis import OrbitAnalysis
from .controller import Controller
from .errors import OptionError, PoincareError
from .model import Biped
from .simulate import InitialState, SimulationSettings, simulate

#: Size of a section point z = (q, q̇, ṡ).
SECTION_SIZE = 13
#: Central-difference steps of the Jacobian study, relative to max(1, |z_j|) [-]; the middle one is
#: the reported Jacobian (measured on the shipped gait: 1e-5 … 1e-7 agree on λ to 1e-6).
DEFAULT_STEP_SIZES: tuple[float, ...] = (1e-5, 1e-6, 1e-7)
#: Newton stops when max |P(z) - z| falls below this [rad, rad/s, 1/s].
FIXED_POINT_TOL = 1e-11
#: Newton (chord) iterations at most.
MAX_ITERATIONS = 20
#: The simulator logs nothing but each touchdown: a map evaluation is one step, its log unused.
_LOG_EVERY = 10 ** 9


def section_point(initial: InitialState) -> np.ndarray:
    """z = (q, q̇, ṡ) of a start at s = 0 (role order)."""
    return np.concatenate((initial.q, initial.dq, (initial.ds,)))


def orbit_point(controller: Controller, orbit: OrbitAnalysis) -> np.ndarray:
    """The analytic orbit's section point: q = q_d(0), q̇ = q_d'(0) ṡ⁺*, ṡ = ṡ⁺*."""
    qd, dqd, _ = controller.gait.path(0.0)
    sdot = orbit.sdot_after_impact
    return np.concatenate((qd, dqd * sdot, (sdot,)))


def step_map(plant: Biped, controller: Controller, z: np.ndarray, side: str = "left",
             settings: SimulationSettings | None = None) -> np.ndarray:
    """P(z): the section point after one simulated step from z with `side` standing.

    `PoincareError` (with the simulator's failure reason) if the step fails.
    """
    z = np.asarray(z, dtype=float)
    if z.shape != (SECTION_SIZE,):
        raise OptionError(f"a section point has {SECTION_SIZE} values (q, dq, sdot), got shape {z.shape}",
                          option="z", value=z)
    settings = replace(settings or SimulationSettings(), log_every=_LOG_EVERY)
    result = simulate(plant, controller, InitialState(side, z[:6], z[6:12], 0.0, float(z[12])), steps=1,
                      settings=settings)
    if result.failure is not None:
        raise PoincareError(f"the step from the section point fails: {result.failure.reason}: "
                            f"{result.failure.message}", reason=result.failure.reason)
    final = result.final
    return np.concatenate((final.q, final.dq, (final.ds,)))


def jacobian(plant: Biped, controller: Controller, z: np.ndarray, step: float, side: str = "left",
             settings: SimulationSettings | None = None) -> np.ndarray:
    """DP(z) by central differences, column j from z ± h_j e_j with h_j = step · max(1, |z_j|)."""
    J = np.empty((SECTION_SIZE, SECTION_SIZE))
    for j in range(SECTION_SIZE):
        h = step * max(1.0, abs(float(z[j])))
        dz = np.zeros(SECTION_SIZE)
        dz[j] = h
        J[:, j] = (step_map(plant, controller, z + dz, side, settings)
                   - step_map(plant, controller, z - dz, side, settings)) / (2.0 * h)
    return J


def fixed_point(plant: Biped, controller: Controller, z0: np.ndarray, step: float = DEFAULT_STEP_SIZES[1],
                side: str = "left", settings: SimulationSettings | None = None,
                tol: float = FIXED_POINT_TOL, max_iterations: int = MAX_ITERATIONS
                ) -> tuple[np.ndarray, float, int]:
    """z* with P(z*) = z* by chord Newton from z0: z ← z - (I - J₀)⁻¹ (z - P(z)), J₀ = DP(z0).

    Returns (z*, max |P(z*) - z*|, iterations). `PoincareError` if it does not converge. One Jacobian
    suffices: near the orbit DP barely changes, and the iteration contracts at the size of its error.
    """
    z = np.asarray(z0, dtype=float).copy()
    step_matrix = np.eye(SECTION_SIZE) - jacobian(plant, controller, z, step, side, settings)
    for iteration in range(max_iterations + 1):
        gap = z - step_map(plant, controller, z, side, settings)
        residual = float(np.max(np.abs(gap)))
        if residual <= tol:
            return z, residual, iteration
        z = z - np.linalg.solve(step_matrix, gap)
    raise PoincareError(f"Newton on z = P(z) did not converge in {max_iterations} iterations "
                        f"(max |P(z) - z| = {residual:.3e})", reason="no_convergence")


def _by_magnitude(values: np.ndarray) -> np.ndarray:
    return values[np.argsort(-np.abs(values), kind="stable")]


@dataclass(frozen=True)
class StepSizeStudy:
    """DP's eigenvalues at one central-difference step: the `step` [-], the `leading` magnitude and
    the `second` largest one (which the path's attraction makes vanish)."""

    step: float
    leading: float
    second: float


@dataclass(frozen=True)
class PoincareAnalysis:
    """The simulated map's fixed point and linearisation.

    `fixed_point` z* (13, role order), `fixed_point_residual` max |P(z*) - z*|, `iterations` of Newton;
    `jacobian` DP(z*) at the middle step size; `eigenvalues` of it by decreasing magnitude (complex);
    `study` the eigenvalues at every step size; `dt` [s] the simulation's step; `analytic_eigenvalue`
    λ of the return map, which the leading eigenvalue must reproduce.
    """

    fixed_point: np.ndarray
    fixed_point_residual: float
    iterations: int
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    study: tuple[StepSizeStudy, ...]
    dt: float
    analytic_eigenvalue: float

    @property
    def dimension(self) -> int:
        """Dimension of the section."""
        return SECTION_SIZE

    @property
    def leading(self) -> float:
        """|μ₁|, the largest eigenvalue magnitude of DP(z*)."""
        return float(abs(self.eigenvalues[0]))

    @property
    def step_sizes(self) -> tuple[float, ...]:
        """The central-difference steps of the study."""
        return tuple(s.step for s in self.study)

    def summary(self) -> str:
        """Lines for a terminal: the fixed point's residual, |μ| against λ, the step-size study."""
        lines = [f"full-order Poincaré map (section just after impact, {self.dimension} states, dt = {self.dt:g} s):",
                 f"  fixed point by Newton: {self.iterations} iterations, max |P(z*) - z*| = "
                 f"{self.fixed_point_residual:.2e}",
                 f"  leading eigenvalue |mu1| = {self.leading:.6f}  (analytic lambda = {self.analytic_eigenvalue:.6f}, "
                 f"difference {self.leading - self.analytic_eigenvalue:+.2e})",
                 f"  other eigenvalues: |mu2| = {abs(self.eigenvalues[1]):.2e}, ..., "
                 f"|mu13| = {abs(self.eigenvalues[-1]):.2e}",
                 "  step-size study (central differences, step relative to max(1, |z_j|)):"]
        lines += [f"    step {s.step:.0e}: |mu1| = {s.leading:.6f}, |mu2| = {s.second:.2e}" for s in self.study]
        return "\n".join(lines)


def analyse_poincare(plant: Biped, controller: Controller, orbit: OrbitAnalysis,
                     settings: SimulationSettings | None = None,
                     step_sizes: Sequence[float] = DEFAULT_STEP_SIZES, side: str = "left") -> PoincareAnalysis:
    """The fixed point of the simulated map from the analytic orbit, DP there at each of `step_sizes`
    (the middle one reported), and its eigenvalues.

    Args:
        plant: the simulated robot.
        controller: the law, its gait and its model of the robot.
        orbit: the gait's analytic orbit (`analysis.analyse`), the Newton start and the λ to compare.
        settings: the simulator's settings (dt, route, ...); the default's otherwise.
        step_sizes: relative central-difference steps of the Jacobian study (at least one, all > 0).
        side: the stance side of the mapped step.

    Raises:
        PoincareError: the gait has no orbit to start from, a step fails, or Newton does not converge.
    """
    steps = tuple(float(h) for h in step_sizes)
    if not steps or not all(h > 0.0 for h in steps):
        raise OptionError(f"need at least one positive step, got {steps}", option="step_sizes", value=steps)
    if not (orbit.exists and np.isfinite(orbit.sdot_after_impact) and orbit.sdot_after_impact > 0.0):
        raise PoincareError("the gait has no periodic orbit to start Newton from (failed: "
                            f"{', '.join(c.name for c in orbit.failed) or 'none'})", reason="no_orbit")
    settings = settings or SimulationSettings()
    middle = steps[len(steps) // 2]
    z, residual, iterations = fixed_point(plant, controller, orbit_point(controller, orbit), middle, side, settings)
    study, reported = [], None
    for h in steps:
        J = jacobian(plant, controller, z, h, side, settings)
        eig = _by_magnitude(np.linalg.eigvals(J))
        study.append(StepSizeStudy(step=h, leading=float(abs(eig[0])), second=float(abs(eig[1]))))
        if h == middle:
            reported = (J, eig)
    J, eig = reported
    return PoincareAnalysis(fixed_point=z, fixed_point_residual=residual, iterations=iterations, jacobian=J,
                            eigenvalues=eig, study=tuple(study), dt=settings.dt,
                            analytic_eigenvalue=float(orbit.eigenvalue))
