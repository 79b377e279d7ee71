"""The analytic return map against the full hybrid simulation, on the shipped gait.

Two independent routes to the same numbers: `analysis` integrates the scalar zero dynamics
dw/ds = 2(α w + β) and composes them with the linear impact map (δ); `simulate` integrates the
plant's 6-joint constrained dynamics under the controller with RK4 and solves every impact on the
floating model. On an impact-compatible path they must agree to the integrator's error.
"""
from __future__ import annotations

import numpy as np
import pytest

from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.impact import impact
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import initial_state_on_path, simulate


@pytest.fixture(scope="module")
def gait():
    return load_gait(DEFAULT_GAIT)


@pytest.fixture(scope="module")
def orbit(gait):
    return analyse(Biped(), gait)


def walk(gait, sdot_after_impact: float, steps: int):
    """On the path (no joint error) from s = 0 with ṡ⁺ given, at the default 1 kHz RK4."""
    start = initial_state_on_path(gait, sdot=sdot_after_impact)
    run = simulate(Biped(), Controller(Biped(), gait), start, steps=steps, dt=1e-3, log_every=100)
    assert run.status == "walking", run.failure
    return run


@pytest.fixture(scope="module")
def converging_walk(gait, orbit):
    """From 1 % fast in ṡ⁺: λ^30 shrinks the 2 % error in w⁻ to ~1e-4, so ṡ⁻ ends within ~1e-4/2."""
    return walk(gait, 1.01 * orbit.sdot_after_impact, steps=30)


@pytest.fixture(scope="module")
def contracting_walk(gait, orbit):
    """From 10 % fast: deviations of w⁻ far above the integrator's ~1e-5 error per step."""
    return walk(gait, 1.1 * orbit.sdot_after_impact, steps=10)


def test_shipped_gait_has_a_unique_stable_periodic_orbit(orbit):
    assert orbit.exists and orbit.unique and orbit.stable, orbit.failed
    assert 0.0 <= orbit.eigenvalue < 1.0 and orbit.w_star > 0.0


def test_simulated_sdot_before_impact_converges_to_the_analytic_fixed_point(converging_walk, orbit):
    sdot = converging_walk.sdot_before_impact
    assert abs(sdot[0] / orbit.sdot_before_impact - 1.0) > 5e-3  # it did start away from the orbit
    np.testing.assert_allclose(sdot[-1], orbit.sdot_before_impact, rtol=1e-4)
    assert np.all(np.diff(np.abs(sdot - orbit.sdot_before_impact)) < 0)


def test_step_to_step_contraction_of_sdot_squared_matches_the_eigenvalue(contracting_walk, orbit):
    w = contracting_walk.sdot_before_impact ** 2
    deviation = w - orbit.w_star
    # the affine map contracts deviations by λ whatever their size; use those well above integrator error
    usable = np.abs(deviation[:-1]) > 1e-2 * orbit.w_star
    assert usable.sum() >= 5
    ratios = deviation[1:][usable] / deviation[:-1][usable]
    np.testing.assert_allclose(ratios, orbit.eigenvalue, atol=1e-3)


def test_simulated_step_durations_match_the_zero_dynamics(converging_walk, orbit):
    """T = ∫₀¹ ds / √w(s) with w(s) = e^{A(s)} (w⁺ + I(s)) from each step's own ṡ⁺, against the walk."""
    rmap = orbit.return_map
    sdot_plus = [converging_walk.log.ds[0]] + [r.sdot_after_impact for r in converging_walk.steps[:-1]]
    predicted = [rmap.grid.weights @ (1.0 / np.sqrt(rmap.w_from(sp ** 2))) for sp in sdot_plus]
    durations = [r.duration for r in converging_walk.steps]
    # step 0 starts exactly on the path: round-off; later steps inherit RK4's error at the impacts
    # (measured 2.6e-5 at dt = 1 ms, 3.9e-6 at 0.5 ms, 1.6e-4 at 2 ms: it is the integrator's)
    assert durations[0] == pytest.approx(predicted[0], rel=1e-6)
    np.testing.assert_allclose(durations, predicted, rtol=1e-4)
    assert durations[-1] == pytest.approx(orbit.step_duration, rel=1e-3)
    np.testing.assert_allclose([r.length for r in converging_walk.steps], orbit.step_length, atol=1e-6)


@pytest.mark.parametrize("factor, walks", [(1.01, True), (0.99, False)])
def test_slow_edge_of_the_basin_is_where_the_simulated_robot_stops_falling_back(gait, orbit, factor, walks):
    """Just above the analytic slowest ṡ⁺ the step completes; just below, ṡ reaches 0 and it falls back."""
    slowest = orbit.slowest_sdot_after_impact
    assert 0.0 < slowest < orbit.sdot_after_impact
    start = initial_state_on_path(gait, sdot=factor * slowest)
    run = simulate(Biped(), Controller(Biped(), gait), start, steps=1, dt=1e-3, log_every=20)
    if walks:
        assert run.status == "walking", run.failure
    else:
        assert run.status == "fell" and run.failure.reason == "fell_back", run.failure


def test_impact_factor_of_the_analysis_equals_the_impact_solver_on_the_orbit(gait, orbit):
    """δ from the analysis' linear impact map against impact.py's impulse solve at s = 1 on the orbit."""
    biped = Biped()
    q1, dq1, _ = gait.path(1.0)
    sdot_minus = orbit.sdot_before_impact
    result = impact(biped, "left", q1, dq1 * sdot_minus, gait=gait)
    assert result.admissible, result.violations()
    assert result.sdot == pytest.approx(orbit.delta * sdot_minus, rel=1e-12)
    q0, dq0, _ = gait.path(0.0)
    np.testing.assert_allclose(result.q, q0, atol=1e-9)  # position periodicity with the role swap
    np.testing.assert_allclose(result.dq, dq0 * result.sdot, atol=1e-6 * np.abs(result.dq).max())
