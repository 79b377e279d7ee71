"""Analytic return map: each quantity against an independent route (direct ZMP and dynamics evaluation,
the centroidal route, scipy's ODE integrator, Pinocchio's impulseDynamics, the impact solver), and the
shipped gait's conditions on a fine grid."""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from zmp_pathfollow import analysis
from zmp_pathfollow.analysis import analyse, impact_map, path_dynamics, return_map, spectral_grid
from zmp_pathfollow.gait import DEFAULT_GAIT, Gait, load_gait
from zmp_pathfollow.impact import impact
from zmp_pathfollow.model import swap_roles


@pytest.fixture(scope="module")
def gait() -> Gait:
    return load_gait(DEFAULT_GAIT)


@pytest.fixture(scope="module")
def orbit(biped, gait) -> analysis.OrbitAnalysis:
    return analyse(biped, gait, samples=801)


# -- quadrature -------------------------------------------------------------------------------------
def test_spectral_cumulative_integral_is_exact_for_polynomials_and_spectral_for_smooth_functions():
    grid = spectral_grid(17)
    s = grid.s
    p = np.polynomial.Polynomial([0.3, -1.0, 2.0, 0.5, -4.0, 1.5] + [0.1] * 10)  # degree 15 < 17
    np.testing.assert_allclose(grid.cumulative @ p(s), p.integ()(s) - p.integ()(0.0), atol=1e-13)
    np.testing.assert_allclose(grid.cumulative @ np.exp(np.sin(3 * s)),
                               [_quad(lambda r: math.exp(math.sin(3 * r)), si) for si in s], atol=1e-10)
    fine = np.linspace(0, 1, 11)
    np.testing.assert_allclose(grid.interpolate(np.cos(2 * s), fine), np.cos(2 * fine), atol=1e-12)


def _quad(f, b: float) -> float:
    from scipy.integrate import quad
    return quad(f, 0.0, b, epsabs=1e-13, epsrel=1e-13)[0]


# -- zero dynamics ----------------------------------------------------------------------------------
@pytest.mark.parametrize("side", ["left", "right"])
def test_alpha_beta_put_the_zmp_on_the_path_by_both_routes(biped, gait, rng, side):
    """s̈ = α ṡ² + β makes q̈ = q_d' s̈ + q_d'' ṡ² hold the ZMP at l_d(s), for any ṡ: checked with the
    wrench route (`SingleSupport.zmp`) and the CoM / angular-momentum route (`Centroidal.zmp`)."""
    s = rng.uniform(0.0, 1.0, 6)
    dyn = path_dynamics(biped, gait, side, s)
    for i, si in enumerate(s):
        q, dq, ddq = gait.path(float(si))
        for sdot in (0.4, 1.7):
            sdd = dyn.alpha[i] * sdot ** 2 + dyn.beta[i]
            acc = dq * sdd + ddq * sdot ** 2
            sup = biped.support(side, q, dq * sdot)
            assert sup.zmp(acc) == pytest.approx(gait.zmp(si), abs=1e-12)
            assert biped.centroidal(sup).zmp(acc) == pytest.approx(gait.zmp(si), abs=1e-12)


def test_torques_and_ground_wrench_match_inverse_and_forward_dynamics(biped, gait, rng):
    """τ = tau_w w + tau_0 is the inverse dynamics of the path motion, and the plant's forward dynamics
    under that τ returns the path acceleration; the wrench matches the centroidal reaction m(G̈ + g)."""
    s = rng.uniform(0.0, 1.0, 5)
    dyn = path_dynamics(biped, gait, "left", s)
    w = rng.uniform(0.3, 4.0, len(s))
    tau = dyn.torques(w)
    wrench = dyn.wrench(w)
    for i, si in enumerate(s):
        q, dq, ddq = gait.path(float(si))
        acc = dq * (dyn.alpha[i] * w[i] + dyn.beta[i]) + ddq * w[i]
        sup = biped.support("left", q, dq * math.sqrt(w[i]))
        np.testing.assert_allclose(tau[i], sup.inverse_dynamics(acc), atol=1e-10)
        np.testing.assert_allclose(sup.forward_dynamics(tau[i]), acc, atol=1e-9)
        np.testing.assert_allclose(wrench[i, :2], biped.centroidal(sup).reaction(acc), atol=1e-9)


def test_orbit_swing_heights_match_the_model_foot_points(biped, orbit):
    o = orbit.orbit
    for i in (160, 400, 640):  # s = 0.2, 0.5, 0.8 of the 801 samples
        q_f = biped.configuration("left", o.q[i])
        pts = biped.foot_points(biped.sole_pose("right", q_f), np.zeros(3))
        assert o.heel_clearance[i] == pytest.approx(pts.heel[1], abs=1e-14)
        assert o.toe_clearance[i] == pytest.approx(pts.toe[1], abs=1e-14)


# -- return map -------------------------------------------------------------------------------------
def _sdot_at_end(biped, gait, sdot0: float, side: str = "left") -> tuple[float, float]:
    """Integrate s̈ = α(s) ṡ² + β(s) in time (α, β evaluated pointwise, no quadrature) to s = 1."""

    def rhs(_t, y):
        d = path_dynamics(biped, gait, side, np.array([min(max(y[0], 0.0), 1.0)]))
        return [y[1], d.alpha[0] * y[1] ** 2 + d.beta[0]]

    def reach_end(_t, y):
        return y[0] - 1.0
    reach_end.terminal = True
    sol = solve_ivp(rhs, (0.0, 10.0), [0.0, sdot0], method="DOP853", rtol=1e-12, atol=1e-12, events=reach_end)
    assert sol.status == 1, "s reaches 1"
    return float(sol.y_events[0][0][1]), float(sol.t_events[0][0])


def test_phi_psi_and_step_duration_match_time_integration_of_the_zero_dynamics(biped, gait, orbit):
    rmap = orbit.return_map
    for w0 in (orbit.delta ** 2 * orbit.w_star, 5.0):
        sdot1, duration = _sdot_at_end(biped, gait, math.sqrt(w0))
        tol = analysis.QUADRATURE_RTOL
        assert sdot1 ** 2 == pytest.approx(rmap.Phi * w0 + rmap.Psi, rel=tol)
        if w0 != 5.0:
            assert sdot1 == pytest.approx(orbit.sdot_before_impact, rel=tol)
            assert duration == pytest.approx(orbit.step_duration, rel=tol)


def test_quadrature_has_converged_at_the_default_node_count(biped, gait):
    a, b = return_map(biped, gait, nodes=analysis.DEFAULT_NODES), return_map(biped, gait, nodes=41)
    for name in ("Phi", "Psi", "w_star", "eigenvalue"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=analysis.QUADRATURE_RTOL), name


def _next_w_minus(biped, gait, w_minus: float) -> float:
    """One step of the hybrid zero dynamics without the return map: the impact solver at s = 1
    (Pinocchio's impulseDynamics, ṡ⁺ by eq. 32's fit) and the time integration of the next step."""
    q1, dq1, _ = gait.path(1.0)
    sdot_plus = impact(biped, "left", q1, dq1 * math.sqrt(w_minus), gait=gait).sdot
    return _sdot_at_end(biped, gait, sdot_plus, side="right")[0] ** 2


def test_eigenvalue_and_fixed_point_match_the_step_to_step_map_iterated_numerically(biped, gait, orbit):
    """w* is a fixed point of the numerically iterated map, its slope between two starts is λ (the map is
    affine), and `predict_sdot_before_impact` is that map (both starts complete the step: ṡ⁺ above the
    slow edge of the basin)."""
    tol = analysis.QUADRATURE_RTOL
    w_star = orbit.w_star
    assert _next_w_minus(biped, gait, w_star) == pytest.approx(w_star, rel=tol)
    w_fast, w_slow = 1.5 * w_star, 0.9 * w_star
    assert orbit.delta * math.sqrt(w_slow) > orbit.slowest_sdot_after_impact
    next_fast, next_slow = _next_w_minus(biped, gait, w_fast), _next_w_minus(biped, gait, w_slow)
    assert (next_fast - next_slow) / (w_fast - w_slow) == pytest.approx(orbit.eigenvalue, rel=tol)
    predicted = orbit.predict_sdot_before_impact(math.sqrt(w_fast), 1)
    assert predicted[1] == pytest.approx(math.sqrt(next_fast), rel=tol)


# -- impact -----------------------------------------------------------------------------------------
def test_linear_impact_map_matches_pinocchio_impulse_dynamics(biped, gait, rng):
    q1, dq1, _ = gait.path(1.0)
    imp = impact_map(biped, "left", q1)
    dq_minus = dq1 * 1.3 + rng.normal(0.0, 0.2, 6)
    v_minus = imp.T @ dq_minus
    model, data = biped.model, biped.data
    pin.computeJointJacobians(model, data, imp.q_f)
    J2 = biped.sole_jacobian("right", imp.q_f)
    pin.impulseDynamics(model, data, imp.q_f, v_minus, J2, 0.0, 0.0)
    np.testing.assert_allclose(imp.velocity @ dq_minus, data.dq_after, atol=1e-11)
    np.testing.assert_allclose(imp.impulse @ dq_minus, data.impulse_c, atol=1e-10)
    np.testing.assert_allclose(J2 @ data.dq_after, 0.0, atol=1e-12)
    # Delta is the post-impact joint velocity in the swapped roles (new stance = the landed leg)
    np.testing.assert_allclose(imp.Delta @ dq_minus, data.dq_after[biped.joint_indices("right")], atol=1e-11)
    # and the post-impact state is a single-support state on the landed foot
    v_plus = biped.velocity_map("right", imp.q_f) @ (imp.Delta @ dq_minus)
    np.testing.assert_allclose(v_plus, data.dq_after, atol=1e-11)


def test_impact_factor_is_the_least_squares_fit_of_the_post_impact_velocity(orbit, gait):
    imp = orbit.return_map.impact
    dq0 = gait.path(0.0)[1]
    post = imp.Delta @ gait.path(1.0)[1] * orbit.sdot_before_impact
    fitted = float(np.linalg.lstsq(dq0[:, None], post, rcond=None)[0][0])
    assert orbit.sdot_after_impact == pytest.approx(fitted, rel=1e-12)
    assert orbit.impact_residual < 1e-12, "the designer makes q_d'(0) parallel to Δ q_d'(1)"


def test_landed_configuration_is_the_swapped_start_of_the_next_step(biped, gait, orbit):
    q1 = gait.path(1.0)[0]
    q_f = biped.configuration("left", q1)
    q_next = biped.configuration("right", swap_roles(q1), stance_x=orbit.step_length)
    np.testing.assert_allclose(q_next, q_f, atol=1e-9)
    np.testing.assert_allclose(gait.path(0.0)[0], swap_roles(q1), atol=1e-12)


def test_impact_on_the_orbit_is_the_impact_solvers_at_the_orbits_touchdown_and_is_admissible(biped, gait, orbit):
    """The orbit's impact (the impact map's matrices times q_d'(1) ṡ⁻*) against `impact.impact`'s
    floating KKT solve at that state: the impulse, the old stance heel's and toe's rise, the energy
    loss 1 - E⁺/E⁻ of its kinetic energies (which `test_impact` holds to the Carnot identity)."""
    imp = orbit.impact
    q1, dq1, _ = gait.path(1.0)
    solved = impact(biped, "left", q1, dq1 * orbit.sdot_before_impact)
    np.testing.assert_allclose(imp.impulse, solved.impulse, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose([imp.liftoff_heel_velocity[1], imp.liftoff_toe_velocity[1]], solved.lift_velocity,
                               rtol=1e-10, atol=1e-12)
    loss = 1.0 - solved.kinetic_energy_after / solved.kinetic_energy_before
    assert imp.energy_loss == pytest.approx(loss, rel=1e-10) and 0.0 < loss < 1.0
    assert imp.admissible, [str(c) for c in imp.conditions if not c.holds]
    assert imp.impulse[1] > 0 and abs(imp.impulse[0]) <= 0.7 * imp.impulse[1]


# -- the shipped gait -------------------------------------------------------------------------------
def test_shipped_gait_walks_periodically_uniquely_and_stably(orbit):
    assert orbit.exists and orbit.unique and orbit.stable
    assert orbit.admissible, "\n".join(str(c) for c in orbit.failed)
    assert 0.0 <= orbit.eigenvalue < 1.0 and orbit.w_star > 0 and orbit.w_min > 0


def test_shipped_gait_orbit_is_consistent_with_the_kinematics(biped, gait, orbit):
    q_f = biped.configuration("left", gait.path(1.0)[0])
    assert orbit.step_length == pytest.approx(biped.sole_pose("right", q_f)[0], abs=1e-12)
    o = orbit.orbit
    np.testing.assert_allclose(o.zmp_check, o.zmp, atol=1e-12)
    assert np.all(np.diff(o.t) > 0) and o.t[0] == pytest.approx(0.0, abs=1e-14)
    assert orbit.min_normal_force == pytest.approx(o.R_z.min())
    assert orbit.max_friction_ratio <= 0.7


def test_stance_side_does_not_change_the_orbit(biped, gait, orbit):
    right = analyse(biped, gait, side="right", samples=21)
    for name in ("Phi", "Psi", "delta", "eigenvalue", "w_star", "step_duration", "step_length"):
        assert getattr(right, name) == pytest.approx(getattr(orbit, name), rel=1e-10), name


# -- failing conditions are reported with their values ----------------------------------------------
def test_incompatible_path_is_reported_as_such(biped, gait):
    c = np.array(gait.coefficients)
    c[:, -2] += np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2])  # changes q_d'(0) only
    bad = Gait(coefficients=c, zmp_start=gait.zmp_start, zmp_end=gait.zmp_end)
    a = analyse(biped, bad, samples=21)
    cond = a.condition("impact_compatible")
    assert not cond.holds and cond.value == pytest.approx(a.impact_residual) and cond.value > 1e-3
    assert not a.exists and not a.stable and not a.admissible


def test_start_posture_that_is_not_the_swapped_end_posture_is_no_periodic_gait(biped, gait):
    """0.03 (1 - s)² (1 + 2 s) moves q_d(0) only (q_d(1), q_d'(0), q_d'(1) unchanged): the velocities
    still line up at the impact, but the next step would not start where this one ends."""
    c = np.array(gait.coefficients)
    c[0, -4:] += 0.03 * np.array([2.0, -3.0, 0.0, 1.0])
    bad = Gait(coefficients=c, zmp_start=gait.zmp_start, zmp_end=gait.zmp_end)
    np.testing.assert_allclose(bad.path(1.0)[0], gait.path(1.0)[0], atol=1e-14)
    np.testing.assert_allclose(bad.path(1.0)[1], gait.path(1.0)[1], atol=1e-14)
    np.testing.assert_allclose(bad.path(0.0)[1], gait.path(0.0)[1], atol=1e-14)
    a = analyse(biped, bad, samples=21)
    cond = a.condition("position_periodic")
    assert not cond.holds and cond.value == pytest.approx(0.03, rel=1e-9)
    assert a.condition("impact_compatible").holds
    assert not a.exists and not a.admissible
    assert analyse(biped, gait, samples=21).condition("position_periodic").value < 1e-12


def test_zmp_at_the_toe_gives_no_periodic_orbit_and_says_so(biped, gait):
    toe = biped.description.toe_x
    bad = Gait(coefficients=gait.coefficients, zmp_start=toe, zmp_end=toe)
    a = analyse(biped, bad, samples=21)
    failed = {c.name for c in a.failed}
    assert "fixed_point_positive" in failed or "w_positive_along_step" in failed
    assert a.condition("fixed_point_positive").value == pytest.approx(a.w_star) or math.isnan(a.w_star)
    assert not a.exists and math.isnan(a.sdot_before_impact) == (a.w_star <= 0)


def test_gravity_part_is_the_static_wrench_and_torso_pitch_is_the_floating_base_pitch(biped, gait, rng):
    """At rest the ground carries m g under the centre of mass: w(q, 0) = (0, m g, -m g x_G); the
    torso pitch used by the designer equals the floating model's base pitch."""
    for s in rng.uniform(0.0, 1.0, 3):
        q = gait.path(float(s))[0]
        _, h_g, _, w_g = biped.stance_model("left").terms(q, np.zeros(6))
        q_f = biped.configuration("left", q)
        x_g = pin.centerOfMass(biped.model, biped.data, q_f)[0]
        np.testing.assert_allclose(w_g, [0.0, biped.mass * biped.gravity, -biped.mass * biped.gravity * x_g],
                                   atol=1e-10)
        sup = biped.support("left", q, np.zeros(6))
        np.testing.assert_allclose(h_g, sup.h, atol=1e-12)
        dyn = path_dynamics(biped, gait, "left", np.array([s]))
        assert dyn.torso_pitch[0] == pytest.approx(q_f[2], abs=1e-14)


# -- the summary states the orbit's numbers ---------------------------------------------------------
def _numbers(line: str) -> dict[str, float]:
    return {k: float(v) for k, v in re.findall(r"([A-Za-z*+-]+)=([-+0-9.eE]+|nan|inf)", line)}


def test_summary_states_the_orbit_its_timing_its_basin_and_every_condition(orbit):
    lines = orbit.summary().splitlines()
    head, timing = _numbers(lines[0]), _numbers(lines[1])
    assert head == pytest.approx({"Phi": orbit.Phi, "Psi": orbit.Psi, "delta": orbit.delta,
                                  "lambda": orbit.eigenvalue, "w*": orbit.w_star}, rel=1e-5)
    assert timing["sdot-"] == pytest.approx(orbit.sdot_before_impact, rel=1e-5)
    assert timing["sdot+"] == pytest.approx(orbit.sdot_after_impact, rel=1e-5)
    assert (timing["T"], timing["L"], timing["v"]) == pytest.approx(
        (orbit.step_duration, orbit.step_length, orbit.speed), abs=5e-5)
    basin = re.search(r"sdot\+ > ([0-9.]+) 1/s walks on and converges", lines[2])
    assert basin and float(basin.group(1)) == pytest.approx(orbit.slowest_sdot_after_impact, rel=1e-5)
    conditions = lines[3:]
    assert len(conditions) == len(orbit.conditions)
    for line, c in zip(conditions, orbit.conditions, strict=True):
        assert line.startswith("[ok  ] " if c.holds else "[FAIL] ") and f" {c.name}: " in line
        value, relation, bound = line.split(": ", 1)[1].split(" ")
        assert (float(value), relation, float(bound)) == (pytest.approx(c.value, rel=1e-5),
                                                           c.relation, pytest.approx(c.bound, rel=1e-5))


def test_summary_of_a_gait_without_an_orbit_says_which_conditions_fail_and_claims_no_basin(biped, gait):
    toe = biped.description.toe_x
    a = analyse(biped, Gait(coefficients=gait.coefficients, zmp_start=toe, zmp_end=toe), samples=21)
    lines = a.summary().splitlines()
    assert not any("basin" in line for line in lines)
    failed = [line.split(": ")[0][len("[FAIL] "):] for line in lines if line.startswith("[FAIL] ")]
    assert failed == [c.name for c in a.failed] and failed


def test_w_between_the_nodes_solves_the_zero_dynamics_integrated_directly(biped):
    """`ReturnMap.w_at` (spectral interpolation of A and I) against dw/ds = 2(α(s) w + β(s)) integrated by
    scipy from the same w(0), with α, β evaluated on the path where they are asked (no interpolation)."""
    gait = load_gait(DEFAULT_GAIT)
    rmap = return_map(biped, gait)
    w0 = 0.9

    def rhs(s, w):
        pd = path_dynamics(biped, gait, "left", np.array([s]))
        return 2.0 * (pd.alpha * w + pd.beta)

    s = np.array([0.013, 0.37, 0.5, 0.81, 0.999])
    ref = solve_ivp(rhs, (0.0, 1.0), [w0], t_eval=s, rtol=1e-11, atol=1e-12).y[0]
    np.testing.assert_allclose(rmap.w_at(w0, s), ref, rtol=1e-8)
    np.testing.assert_allclose(rmap.w_at(w0, rmap.grid.s), rmap.w_from(w0), rtol=1e-14)


def test_zmp_analyse_json_of_a_flat_gait_keeps_its_keys(tmp_path, capsys, orbit):
    """Other tools read `zmp-analyse --json`: a flat-foot gait writes `gait`, `urdf` and `orbit` (the
    walk's orbit report) and nothing of the rotation analysis; the printout has no foot-rotation line."""
    from dataclasses import fields

    from zmp_pathfollow.cli.analyse import main
    from zmp_pathfollow.walk import OrbitReport
    out = tmp_path / "analysis.json"
    assert main(["--json", str(out)]) == 0
    assert not any(line.startswith("foot rotation") for line in capsys.readouterr().out.splitlines())
    record = json.loads(out.read_text())
    assert set(record) == {"gait", "urdf", "orbit"}
    assert set(record["orbit"]) == {f.name for f in fields(OrbitReport)}
    assert record["orbit"]["eigenvalue"] == pytest.approx(orbit.eigenvalue, rel=1e-12)
