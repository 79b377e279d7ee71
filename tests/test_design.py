"""Gait designer: exact derivatives of every piece against central differences; the parametrisation is
impact-compatible and lands flat by construction on in-line and offset legs; the optimiser's gradients
equal central differences; the multi-start search finds the same gait for every seed, worker count
and BLAS kernel; the three objectives do what they say within their torque budget; the shipped gait
meets every design constraint; and the command line reports and refuses what it should."""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from zmp_pathfollow import analysis, derivatives, design, speed
from zmp_pathfollow.cli import design as design_cli
from zmp_pathfollow.derivatives import PlanarChain
from zmp_pathfollow.description import DEFAULT_URDF, other_side
from zmp_pathfollow.errors import DesignError, DesignFailure
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.model import Biped, swap_roles

REPO = Path(__file__).resolve().parents[1]
#: Settings the shipped gait was designed with (zmp_pathfollow/data/default_gait.md).
SHIPPED_SETTINGS = design.DesignSettings(zmp_travel_min=0.12)
#: The default request's cost [N²·m²·s/m] before the impact bound was an option (195.988, measured), and
#: the issue's reproducibility (0.1 %).
DEFAULT_REQUEST_COST = 195.988
REPRODUCIBLE_RTOL = 1e-3
#: The designs below run their starts on two processes (the CI machine's cores).
WORKERS = 2


@pytest.fixture(scope="module")
def shipped():
    return load_gait(DEFAULT_GAIT)


@pytest.fixture(scope="module")
def default_design(biped):
    """The default request (`--step-length 0.4`, seed 0), designed once for the module."""
    return design.design_gait(biped, design.DesignSettings(step_length=0.4, workers=WORKERS))


def _random_x(param: design.Parametrisation, rng) -> np.ndarray:
    k = param.n_interior
    landing = np.array([0.4, 0.1, 0.05]) + rng.uniform(0.0, 0.05, 3)  # stance knee, swing knee, torso
    qi = [np.array([-0.2, 0.3, -0.1, 0.1, 0.9, -0.5]) + rng.normal(0, 0.05, 6) for _ in range(k)]
    dq1 = rng.normal(0, 1.0, 6)
    x = np.concatenate([landing, *qi, dq1, [1.3, 0.1, 0.8]])
    return np.append(x, 0.35) if param.free_length else x


# -- parametrisation and inverse kinematics --------------------------------------------------------
@pytest.mark.parametrize("degree", [3, 4, 6])
@pytest.mark.parametrize("legs", ["in-line", "offset"])
def test_parametrisation_is_impact_compatible_periodic_and_lands_flat(biped, offset_biped, rng, degree, legs):
    robot = biped if legs == "in-line" else offset_biped
    param = design.Parametrisation.create(degree, 0.4)
    x = _random_x(param, rng)
    gait, kappa = param.gait(robot, x, "left")
    landing, qi, dq1, _, l0, l1 = param.split(x)
    q1, dq1_g, _ = gait.path(1.0)
    q0, dq0, _ = gait.path(0.0)
    q_f = robot.configuration("left", q1)
    np.testing.assert_allclose([q1[1], q1[4], q_f[2]], landing, atol=1e-12)  # knees and torso pitch
    np.testing.assert_allclose(dq1_g, dq1, atol=1e-11)
    np.testing.assert_allclose(q0, swap_roles(q1), atol=1e-12)
    for s, q in zip(design.interior_points(degree), qi, strict=True):
        np.testing.assert_allclose(gait.path(float(s))[0], q, atol=1e-11)
    delta, residual = analysis.impact_factor(analysis.impact_map(robot, "left", q1), dq1, dq0)
    assert residual < 1e-12 and delta == pytest.approx(1.0 / kappa, rel=1e-12)
    np.testing.assert_allclose(robot.sole_pose("right", q_f), [0.4, 0.0, 0.0], atol=1e-12)
    assert (gait.zmp_start, gait.zmp_end) == pytest.approx((l0, l1))
    np.testing.assert_allclose(param.from_gait(robot, gait, "left"), x, atol=1e-10)


@pytest.mark.parametrize("legs", ["in-line", "offset"])
def test_landing_posture_lands_flat_and_its_jacobian_is_central_differences(biped, offset_biped, legs):
    """The landing posture's closed-form inverse kinematics puts both soles flat (Pinocchio's frames),
    the knees and torso where asked; its Jacobian and the triangle height's gradient equal central
    differences."""
    robot = biped if legs == "in-line" else offset_biped
    chain = PlanarChain.of(robot, "left")
    base = np.array([0.35, 0.08, 0.06, 0.42])
    lp = design.landing_posture(chain, (base[0], base[1]), base[2], base[3])
    q_f = robot.configuration("left", lp.q)
    np.testing.assert_allclose(robot.sole_pose("right", q_f), [base[3], 0.0, 0.0], atol=1e-13)
    assert (lp.q[1], lp.q[4], q_f[2]) == pytest.approx(tuple(base[:3]), abs=1e-13)
    assert lp.height2 > design.LANDING_HEIGHT_MIN_M ** 2

    def at(v):
        return design.landing_posture(chain, (v[0], v[1]), v[2], v[3])
    for k in range(4):
        def moved(e, k=k, what="q"):
            v = base.copy()
            v[k] += e
            return getattr(at(v), what)
        np.testing.assert_allclose(_central4(moved, 1e-4), lp.jacobian[:, k], rtol=0, atol=1e-9)
        assert _central4(lambda e, k=k: moved(e, k, "height2"), 1e-4) == pytest.approx(lp.height2_gradient[k],
                                                                                         abs=1e-10)


@pytest.mark.parametrize("legs", ["in-line", "offset"])
def test_initial_guess_is_inverse_kinematics_of_a_cartesian_gait(biped, offset_biped, legs):
    """At mid-step the Cartesian gait's stance hip is over the stance ankle at its height, the torso
    upright and the swing sole flat at (0, 4 lift / 4) (Pinocchio's kinematics), for either legs."""
    robot = biped if legs == "in-line" else offset_biped
    chain = PlanarChain.of(robot, "left")
    shape = design.GuessShape(hip_height=0.95, lift=0.06)
    q = design.cartesian_posture(chain, 0.5, 0.4, shape)
    q_f = robot.configuration("left", q)
    np.testing.assert_allclose(robot.sole_pose("right", q_f), [0.0, 0.06, 0.0], atol=1e-12)
    assert q_f[2] == pytest.approx(0.0, abs=1e-12), "torso upright"
    hip = chain.poses(q).origins[0, 2]
    assert hip[0] == pytest.approx(chain.vector(0)[0], abs=1e-12), "the hip over the stance ankle at mid-step"
    assert q[1] > 0 and q[4] > 0, "both knees bend forward"


def test_degree_below_three_is_refused():
    with pytest.raises(DesignError) as info:
        design.Parametrisation.create(2, 0.4)
    assert info.value.setting == "degree"


@pytest.mark.parametrize("step_length, speed", [(None, None), (0.4, 0.5), (-0.1, None), (2.0, None),
                                                (None, 0.0), (None, float("nan"))])
def test_bad_requests_are_refused_before_optimising(biped, step_length, speed):
    with pytest.raises(DesignError):
        design.design_gait(biped, design.DesignSettings(step_length=step_length, speed=speed))


@pytest.mark.parametrize("field, value", [("nodes", 2), ("max_iterations", 0), ("fine_samples", 2),
                                          ("refinements", -1), ("restarts", 1.5), ("tolerance", 0.0),
                                          ("side", "middle"), ("objective", "beauty"), ("torque_budget", -1.0),
                                          ("starts", 0), ("workers", 0), ("seed", -1), ("seed", True),
                                          ("polish_tolerance", 0.0), ("impact_min", 0.2), ("impact_min", 4.0),
                                          ("impact_min", float("nan")), ("impact_min", float("inf"))])
def test_settings_refuse_a_budget_the_designer_cannot_use_and_name_it(field, value):
    with pytest.raises(DesignError) as info:
        design.DesignSettings(step_length=0.4, **{field: value})
    assert info.value.setting == field and info.value.value is value


def test_the_default_impact_bound_is_the_parametrisations_own_and_leaves_the_default_request_unchanged(
        biped, default_design):
    """`impact_min` by default is 1/κ_max: κ's bounds, SLSQP's box and the impact_factor margins are those
    of KAPPA_BOUNDS to the bit, and the default request designs the gait it designed before the option
    (cost within the issue's 0.1 %); the report's request carries the bound."""
    st = design.DesignSettings(step_length=0.4)
    assert st.impact_min == design.IMPACT_MIN == 0.25 and st.kappa_bounds == design.KAPPA_BOUNDS
    param = design.Parametrisation.create(4, 0.4)
    assert design._bounds(biped, param, st)[param.kappa_index] == design.KAPPA_BOUNDS
    assert default_design.cost == pytest.approx(DEFAULT_REQUEST_COST, rel=REPRODUCIBLE_RTOL)
    assert default_design.report()["request"]["impact_min"] == 0.25


def test_an_impact_bound_that_binds_holds_on_the_designed_gait_and_is_reported_active(biped, default_design,
                                                                                     tmp_path):
    """The default request lands at δ = 1.737 (measured); `--impact-min 1.9` binds: the gait's δ (by
    `analyse` on the fine grid, eq. 32 on Pinocchio's impact) is at least 1.9, the impact_factor family is
    active, the cost is above the unbounded optimum's, and the JSON report's request holds the bound."""
    assert default_design.analysis.delta < 1.9
    out, rep = tmp_path / "g.json", tmp_path / "r.json"
    p = _cli("--step-length", "0.4", "--impact-min", "1.9", "--workers", "2", "--quiet", "--out", str(out),
             "--json", str(rep))
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads(rep.read_text())
    fine = analysis.analyse(biped, load_gait(out), samples=801)
    assert fine.admissible and fine.delta >= 1.9 - 1e-9 and r["orbit"]["delta"] == pytest.approx(fine.delta)
    assert "impact_factor" in [a["name"] for a in r["active"]] and r["feasible"]
    assert r["cost"] > default_design.cost and r["request"]["impact_min"] == 1.9
    report = design.constraint_report(biped, design.DesignSettings(impact_min=1.9), load_gait(out), fine, 0.4)
    assert all(c.holds for c in report), [str(c) for c in report if not c.holds]


def test_the_basin_objective_without_a_torque_budget_is_refused_in_one_line_naming_the_budget(capsys):
    """Unbudgeted, the widest basin runs to the torque limit and fails between the samples
    (docs/design.md): the request is refused before optimising, by the settings and the command."""
    with pytest.raises(DesignError) as err:
        design.DesignSettings(step_length=0.4, objective="basin")
    assert err.value.setting == "torque_budget"
    assert design_cli.main(["--step-length", "0.4", "--objective", "basin"]) == design_cli.EXIT_BAD_INPUT
    out = capsys.readouterr().err
    assert out.count("\n") == 1 and out.startswith("error: --torque-budget: the basin objective needs"), out


def test_the_speed_range_objective_refuses_fixed_zmp_end_points():
    with pytest.raises(DesignError) as info:
        design.DesignSettings(step_length=0.4, objective="speed-range", zmp_end=0.05)
    assert info.value.setting == "zmp_end"


def test_a_start_depends_on_its_seed_and_index_only(biped):
    """Start k of seed s is the same whatever the number of starts; another seed draws other starts."""
    st = design.DesignSettings(step_length=0.4)
    param = design.Parametrisation.create(4, 0.4)
    three = design.start_points(biped, param, st, count=3, seed=7)
    five = design.start_points(biped, param, st, count=5, seed=7)
    for a, b in zip(three, five, strict=False):
        np.testing.assert_array_equal(a, b)
    assert np.abs(design.start_points(biped, param, st, count=1, seed=8)[0] - three[0]).max() > 1e-3
    bounds = np.array(design._bounds(biped, param, st))
    assert all(np.all((x >= bounds[:, 0]) & (x <= bounds[:, 1])) for x in five)


# -- the optimiser's gradients ---------------------------------------------------------------------
@pytest.mark.parametrize("request_, between", [
    (dict(step_length=0.4), False), (dict(step_length=0.4), True), (dict(speed=0.45), False),
    (dict(step_length=0.4, objective="basin", torque_budget=800.0), False),
    (dict(step_length=0.4, objective="speed-range", zmp_travel_min=0.02), True),
])
def test_the_optimisers_gradients_are_central_differences_of_its_values(biped, default_design, request_, between):
    """Every row SLSQP sees (the objective, every equality and inequality, scaled) has the exact
    Jacobian the chain rule gives: central differences agree to 1e-6 of each row's largest partial,
    for each objective, speed mode, and the polish's problem (exact clearance and orbit minima)."""
    st = design.DesignSettings(**request_)
    param = design.Parametrisation.create(st.degree, st.step_length)
    prob = design._Problem(biped, param, st, 1.0, between_samples=between)
    x0 = default_design.x if st.step_length is not None else np.append(default_design.x, 0.4)
    x = prob.extend(x0 + np.random.default_rng(3).normal(0.0, 1e-3, len(x0)))
    J = prob.jacobian(x)
    num = np.empty_like(J)
    for k in range(len(x)):
        def row(e, k=k):
            xe = x.copy()
            xe[k] += e
            return prob._vector(xe)[0]
        num[:, k] = (row(1e-6) - row(-1e-6)) / 2e-6
    scale = np.maximum(np.abs(J).max(axis=1), 1e-2)  # rows with gradients near 0: an absolute floor
    worst = np.max(np.abs(num - J).max(axis=1) / scale)
    assert worst < 1e-6, worst


# -- the search: reproducible, global enough, fast -------------------------------------------------
def test_the_default_request_gives_the_same_gait_for_every_seed_worker_count_and_blas_kernel(biped, default_design):
    """Seed 0 on two processes (the module's design), seed 1 in this process, and seed 0 on one process
    with another BLAS kernel (OPENBLAS_CORETYPE, which changes round-off and with it every start's
    path): the same gait, coefficients within 1e-6 and cost within 1e-6 relative, each start's end
    point polished to the same KKT point; feasible on the fine grid."""
    other_seed = design.design_gait(biped, design.DesignSettings(step_length=0.4, seed=1, workers=1))
    code = ("import json, sys; from zmp_pathfollow import design; from zmp_pathfollow.model import Biped; "
            "r = design.design_gait(Biped(), design.DesignSettings(step_length=0.4, workers=1)); "
            "json.dump({'c': r.gait.coefficients.tolist(), 'cost': r.cost}, sys.stdout)")
    env = dict(os.environ, OPENBLAS_CORETYPE="Haswell", OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env, cwd=REPO)
    assert p.returncode == 0, p.stderr
    kernel = json.loads(p.stdout)
    for coefficients, cost in ((other_seed.gait.coefficients, other_seed.cost),
                               (np.array(kernel["c"]), kernel["cost"])):
        np.testing.assert_allclose(coefficients, default_design.gait.coefficients, rtol=0, atol=1e-6)
        assert cost == pytest.approx(default_design.cost, rel=1e-6)
    assert default_design.feasible and default_design.analysis.admissible
    assert default_design.polish is not None and default_design.polish.accepted
    assert {o.index for o in default_design.starts} == set(range(design.STARTS))


def test_the_default_design_costs_less_than_the_shipped_recipe_and_is_checked_by_an_independent_route(
        biped, default_design):
    """The designed gait's cost, recomputed as (1/L) ∫ τᵀτ dt by the trapezoidal rule in time on 801
    samples of `analyse`, agrees with the spectral cost; every design constraint holds on that grid and
    every condition of `analyse`; it walks for less effort per metre than the README's best optimum of
    the previous designer at this step length (554 N²m²s/m)."""
    fine = analysis.analyse(biped, default_design.gait, samples=801)
    assert fine.admissible
    assert default_design.cost == pytest.approx(_cost_in_time(fine), rel=1e-3)
    report = design.constraint_report(biped, design.DesignSettings(), default_design.gait, fine, 0.4)
    assert all(c.holds for c in report), [str(c) for c in report if not c.holds]
    assert default_design.cost < 554.0


def test_the_timing_function_designs_both_benchmark_requests_feasibly(biped):
    """`time_designs` (the benchmark's design_s and the speed request) returns its frozen record: both
    designs feasible, the speed request's orbit at 0.45 m/s with a free step length."""
    t = design.time_designs(biped, workers=WORKERS)
    assert t.design_feasible and t.speed_design_feasible
    assert t.design_s > 0.0 and t.speed_design_s > 0.0 and t.workers == WORKERS
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.design_s = 0.0  # type: ignore[misc]
    r = design.design_gait(biped, design.DesignSettings(speed=0.45, workers=WORKERS, starts=2))
    assert r.analysis.speed == pytest.approx(0.45, rel=1e-6)
    assert {"speed", "landing_pose"} <= {c.name for c in r.constraints}


def test_a_warm_start_is_one_start_from_that_gait_and_a_continuation_solves_the_zmp_free_request_first(
        biped, shipped):
    """From the shipped gait (its own request, 0.4 m with the 0.12 m travel) the designer runs one start,
    keeps the gait's ZMP path as its start, and ends feasible and cheaper than the shipped gait (920.9,
    default_gait.md). With `continuation` each start first solves the request with the ZMP free: the
    result meets the travel all the same."""
    settings = dataclasses.replace(SHIPPED_SETTINGS, step_length=0.4, workers=1)
    warm = design.design_gait(biped, settings, warm_start=shipped)
    shipped_cost = design.effort_per_metre(analysis.return_map(biped, shipped), 0.4)
    assert len(warm.starts) == 1 and warm.feasible and warm.cost < shipped_cost
    continued = design.design_gait(biped, dataclasses.replace(settings, continuation=True, starts=2, workers=WORKERS))
    assert continued.feasible and continued.gait.zmp_slope >= 0.12 - 1e-9


# -- objectives ------------------------------------------------------------------------------------
def test_the_basin_objective_widens_the_basin_within_its_torque_budget(biped, default_design):
    """With a budget of four times the torque optimum's cost, the basin design's slowest completing
    ṡ⁺² (ReturnMap.slowest_start) lies further below its orbit's than the torque optimum's, its cost is
    within the budget, and every constraint holds."""
    budget = 4.0 * default_design.cost
    r = design.design_gait(biped, design.DesignSettings(step_length=0.4, objective="basin", torque_budget=budget,
                                                        workers=WORKERS, starts=4))
    assert r.feasible and r.analysis.admissible
    assert r.cost <= budget * (1 + 1e-6)
    assert r.basin_margin > default_design.basin_margin + 0.1
    assert r.objective_value == pytest.approx(r.basin_margin)


def test_the_speed_range_objective_widens_the_joint_paths_speed_span(biped, default_design):
    """A speed-range design's slow and fast orbits, through their own linear ZMP paths on the same joint
    path, each meet every condition of `analyse`; their span is the objective's value and wider than
    what the torque optimum's joint path admits under the same constraints; `speed.speed_range`, which
    sweeps every linear ZMP path on the sole with `analyse`'s conditions, contains it."""
    budget = 4.0 * default_design.cost
    st = design.DesignSettings(step_length=0.4, objective="speed-range", torque_budget=budget, workers=WORKERS,
                               starts=4)
    r = design.design_gait(biped, st)
    assert r.feasible and all(o.admissible for o in r.orbits), r.summary()
    slow, nominal, fast = r.orbits
    assert r.objective_value == pytest.approx(fast.speed - slow.speed, rel=1e-9)
    assert nominal.cost <= budget * (1 + 1e-6)
    x = design._speed_range_start(biped, design.Parametrisation.create(4, 0.4), st, default_design.x)
    prob = design._Problem(biped, design.Parametrisation.create(4, 0.4), st, 1.0)
    _, ev = prob.evaluate(x, jacobian=False)
    torque_span = float((ev.orbits[-1].length / ev.orbits[-1].duration - ev.orbits[0].length
                         / ev.orbits[0].duration).value)
    assert r.objective_value > torque_span + 0.02
    swept = speed.speed_range(speed.zmp_family(biped, r.gait), spacing=5e-3)
    assert swept.min <= slow.speed + 0.01 and swept.max >= fast.speed - 0.01


def test_a_gait_is_designed_for_legs_that_are_not_in_line(offset_biped):
    """On the offset legs' URDF the designer lands the swing sole flat at the step length (Pinocchio's
    frame), and the gait meets every design constraint and every condition of `analyse` on 801 samples."""
    r = design.design_gait(offset_biped, design.DesignSettings(step_length=0.35, workers=WORKERS, starts=4))
    assert r.feasible and r.analysis.admissible, r.summary()
    q1 = r.gait.path(1.0)[0]
    np.testing.assert_allclose(offset_biped.sole_pose("right", offset_biped.configuration("left", q1)),
                               [0.35, 0.0, 0.0], atol=1e-12)
    fine = analysis.analyse(offset_biped, r.gait, samples=801)
    report = design.constraint_report(offset_biped, design.DesignSettings(), r.gait, fine, 0.35)
    assert all(c.holds for c in report), [str(c) for c in report if not c.holds]


def test_the_shipped_gait_meets_every_design_constraint_on_a_fine_grid(biped, shipped):
    """The margins of `default_gait.md`: every inequality family >= 0 on 801 samples, landing exact,
    and the analytic conditions (existence, uniqueness, stability) hold. Knees and torso are bounded
    at their exact extrema now; the designer that made the file bounded them on 201 uniform samples
    and its 17 nodes, where they hold, and between which its torso and stance knee pass their bounds
    by 2.6e-7 and 4.2e-8 rad."""
    fine = analysis.analyse(biped, shipped, "left", samples=801)
    report = design.constraint_report(biped, SHIPPED_SETTINGS, shipped, fine, fine.step_length)
    sampled = ("knee_bending", "torso_upright")
    bad = [str(c) for c in report if (c.fine_margin > 1e-9 if c.equality else
                                      c.fine_margin < (-3e-7 if c.name in sampled else -1e-12))]
    assert not bad, "\n".join(bad)
    s = np.concatenate([analysis.spectral_grid(17).s, np.linspace(0.0, 1.0, 201)])
    q = shipped.path_grid(s)[0]
    assert np.min(q[:, [1, 4]]) >= design.KNEE_MIN_RAD - 1e-12
    assert np.max(np.abs(q[:, :3].sum(axis=1))) <= design.TORSO_PITCH_MAX_RAD + 1e-12
    assert fine.exists and fine.unique and fine.stable and fine.admissible
    assert shipped.zmp_end - shipped.zmp_start >= 0.12 - 1e-9, "the ZMP travels along the sole (Fig. 6)"


def landing_point_velocities(biped: Biped, configuration, sdot: float, landing: str = "right") -> np.ndarray:
    """(ẋ, ż) of the landing sole's heel and toe [m/s] just before the impact: Pinocchio's placements
    of those two points along the path (`configuration(s)`, the floating q_f) differentiated in s at
    s = 1 (`_central4`, h = 1e-4: about 1e-11 m/s) times ṡ⁻ — no Jacobian, no velocity map."""
    m, d = biped.model, biped.data
    fid = biped.sole_frame_id(landing)
    points = [np.array([x, 0.0, 0.0]) for x in (biped.description.heel_x, biped.description.toe_x)]

    def at(e: float) -> np.ndarray:
        pin.framesForwardKinematics(m, d, configuration(1.0 + e))
        return np.array([d.oMf[fid].act(r)[[0, 2]] for r in points])
    return _central4(at, 1e-4) * sdot


def landing_margins(st: design.DesignSettings, v: np.ndarray) -> tuple[float, float]:
    """The gentle landing's margins of heel and toe velocities `v` (rows): v_max² - |v|² and -ż - ż_min,
    the smaller of the two points."""
    return (st.landing_speed_max ** 2 - float(np.max(np.sum(v * v, axis=1))),
            float(np.min(-v[:, 1])) - st.landing_descent_min)


def test_the_landing_and_lift_off_margins_are_the_soles_velocities_by_pinocchio(biped, shipped):
    """The designer's landing speed and descent and its lift-off margins on the fine grid (its own
    planar sole kinematics on the chain's rates) are those of the heel and toe velocities by another
    route: the landing sole's by differentiating Pinocchio's placements along the path, the old stance
    sole's from `impact.impact`'s post-impact q̇_f through Pinocchio's frame velocity."""
    from zmp_pathfollow import impact
    fine = analysis.analyse(biped, shipped, "left", samples=801)
    report = {c.name: c for c in design.constraint_report(biped, SHIPPED_SETTINGS, shipped, fine, fine.step_length)}
    sdot = fine.sdot_before_impact
    v = landing_point_velocities(biped, lambda s: biped.configuration("left", shipped.path(s)[0]), sdot)
    speed, descent = landing_margins(SHIPPED_SETTINGS, v)
    assert report["landing_speed"].fine_margin == pytest.approx(speed, abs=1e-10)
    assert report["landing_descent"].fine_margin == pytest.approx(descent, abs=1e-10)
    q1, dq1, _ = shipped.path(1.0)
    jump = impact.impact(biped, "left", q1, dq1 * sdot)
    m, d, fid = biped.model, biped.data, biped.sole_frame_id("left")
    pin.forwardKinematics(m, d, jump.q_f, jump.v_f_after)
    pin.updateFramePlacements(m, d)
    twist = pin.getFrameVelocity(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
    rise = [float((twist.linear + np.cross(twist.angular, d.oMf[fid].rotation @ [x, 0.0, 0.0]))[2])
            for x in (biped.description.heel_x, biped.description.toe_x)]
    assert report["liftoff"].fine_margin == pytest.approx(min(rise) - SHIPPED_SETTINGS.liftoff_speed_min, abs=1e-12)

def _cost_in_time(a: analysis.OrbitAnalysis) -> float:
    """(1/L) ∫ τᵀτ dt by the trapezoidal rule in time on the fine orbit samples (independent of the
    spectral rule in s)."""
    o = a.orbit
    return float(np.trapezoid(np.sum(o.torques ** 2, axis=1), o.t) / a.step_length)


# -- failure paths ---------------------------------------------------------------------------------
def test_an_infeasible_request_reports_the_violated_bound(biped):
    """A 1 N·m torque bound cannot carry the robot: no start is feasible, and the result says so (not
    feasible, the torque family short by what the gait needs)."""
    settings = design.DesignSettings(step_length=0.4, torque_limit=1.0, max_iterations=3, starts=2, refinements=0)
    result = design.design_gait(biped, settings)
    assert not result.feasible and not any(o.feasible for o in result.starts)
    torque = next(c for c in result.constraints if c.name == "torque_limits")
    needed = float(np.max(np.abs(result.analysis.orbit.torques)))
    assert not torque.holds and torque.fine_margin == pytest.approx(1.0 - needed, rel=1e-9)


def test_the_command_writes_nothing_when_no_gait_meets_every_bound(tmp_path, capsys):
    out = tmp_path / "g.json"
    status = design_cli.main(["--step-length", "0.4", "--torque-limit", "1", "--max-iter", "2", "--starts", "2",
                              "--quiet", "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 1 and not out.exists()
    assert captured.err == "error: the optimiser found no gait satisfying every constraint; nothing written\n"
    assert "torque_limits" in captured.out and "admissible False" in captured.out


def _singular(*_args, **_kwargs):
    raise np.linalg.LinAlgError("Singular matrix")


def test_a_gait_the_analysis_cannot_take_is_a_design_failure_with_both_diagnostics(biped, monkeypatch, tmp_path,
                                                                                    capsys):
    """The request is valid (no setting is blamed); the failure carries the analysis' error and what the
    optimiser said, and the command reports it on one line with status 1, writing nothing."""
    monkeypatch.setattr(analysis, "analyse", _singular)
    settings = design.DesignSettings(step_length=0.4, max_iterations=1, starts=1, refinements=0)
    with pytest.raises(DesignFailure) as info:
        design.design_gait(biped, settings)
    message = str(info.value)
    assert "cannot be analysed (Singular matrix)" in message and "optimiser said: " in message
    assert isinstance(info.value, DesignError) and info.value.setting is None
    assert info.value.cause == "Singular matrix" and info.value.optimizer_message
    out = tmp_path / "g.json"
    status = design_cli.main(["--step-length", "0.4", "--max-iter", "1", "--starts", "1", "--workers", "1",
                              "--quiet", "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 1 and not out.exists() and captured.out == ""
    assert captured.err.startswith("error: the optimiser's gait cannot be analysed (Singular matrix)")
    assert len(captured.err.splitlines()) == 1


# -- the command line ------------------------------------------------------------------------------
def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scripts.design_gait", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize("args", [
    ("--step-length", "abc"), ("--step-length", "-0.2"), ("--speed", "5"), ("--step-length", "0.4", "--degree", "2"),
    ("--step-length", "0.4", "--speed", "0.5"), (), ("--step-length", "0.4", "--warm-start", "/nonexistent.json"),
    ("--step-length", "0.4", "--eigenvalue-max", "1.0"), ("--step-length", "0.4", "--degree", "100"),
    ("--step-length", "0.4", "--torque-limit", "-5"), ("--step-length", "0.4", "--landing-speed", "-1"),
    ("--step-length", "0.4", "--zmp-start", "nan"), ("--step-length", "0.4", "--zmp-travel", "-1"),
    ("--step-length", "0.4", "--out", "/nonexistent-folder/gait.json"),
    ("--step-length", "0.4", "--json", "/nonexistent-folder/report.json"),
    ("--step-length", "0.4", "--objective", "beauty"), ("--step-length", "0.4", "--urdf", "/nonexistent.urdf"),
    ("--step-length", "0.4", "--impact-min", "1.0e9"), ("--step-length", "0.4", "--impact-min", "x"),
])
def test_cli_bad_input_is_one_line_with_exit_status_2(args):
    p = _cli(*args)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("error: "), p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("args, words", [
    (("--zmp-start", "0.3"), ("zmp_start = 0.3 m is off the sole", "toe 0.2 m")),
    (("--zmp-end", "-0.1"), ("zmp_end = -0.1 m is off the sole",)),
    (("--zmp-travel", "0.5"), ("travel of 0.5 m does not fit",)),
    (("--zmp-start", "0.1", "--zmp-end", "0.12", "--zmp-travel", "0.05"), ("travel of 0.05 m", "0.1 and 0.12")),
])
def test_a_zmp_request_that_does_not_fit_on_the_sole_is_refused_before_optimising(args, words):
    p = _cli("--step-length", "0.4", *args)
    assert p.returncode == 2 and p.stdout == "", p.stdout + p.stderr  # no optimiser progress line
    line = p.stderr.strip()
    assert len(line.splitlines()) == 1 and all(w in line for w in words), line


def test_cli_designs_a_feasible_gait_writes_it_and_its_json_report(biped, tmp_path):
    """`python -m scripts.design_gait --step-length 0.5 --json`: exit 0, progress per start and the
    constraint report printed, the gait written meets every constraint on 801 samples, and the report
    carries the cost, feasibility, the optimiser's counts, seed, starts, the active constraints with
    their margins and the request."""
    out, rep = tmp_path / "g.json", tmp_path / "report.json"
    p = _cli("--step-length", "0.5", "--workers", "2", "--out", str(out), "--json", str(rep))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "start   0" in p.stdout and "lambda" in p.stdout and "landing_pose" in p.stdout
    gait = load_gait(out)
    fine = analysis.analyse(biped, gait, samples=801)
    assert fine.admissible and fine.step_length == pytest.approx(0.5, abs=1e-12)
    report = design.constraint_report(biped, design.DesignSettings(), gait, fine, 0.5)
    assert all(c.holds for c in report), [str(c) for c in report if not c.holds]
    r = json.loads(rep.read_text())
    for key in ("cost", "feasible", "iterations", "evaluations", "wall_time", "seed", "starts", "active",
                "request", "constraints", "orbit"):
        assert key in r, key
    assert r["feasible"] is True and r["seed"] == 0 and len(r["starts"]) == design.STARTS
    assert r["request"]["step_length"] == 0.5 and r["request"]["objective"] == "torque"
    assert r["cost"] == pytest.approx(design.effort_per_metre(fine.return_map, fine.step_length), rel=1e-9)
    assert all(set(a) == {"name", "unit", "coarse_margin", "fine_margin"} for a in r["active"]) and r["active"]
    assert f"cost {r['cost']:.6g}"[:10] in p.stdout


@pytest.mark.parametrize("args, expected", [
    (["--step-length", "-0.2"], "error: --step-length: step length -0.2 m is outside [0.08, 0.8] m"),
    (["--sweep", "0.3", "2.0"], "error: --sweep: step length 2.0 m is outside [0.08, 0.8] m"),
    (["--speed", "5"], "error: --speed: speed 5.0 m/s is outside (0, 1.5] m/s"),
    (["--step-length", "0.4", "--degree", "9"], "error: --degree: degree must be <= 8, got 9"),
    (["--step-length", "0.4", "--torque-limit", "-5"], "error: --torque-limit: torque_limit = -5.0 must be positive"),
    (["--step-length", "0.4", "--mu", "0"], "error: --mu: mu = 0.0 must be positive"),
    (["--step-length", "0.4", "--clearance", "-0.01"], "error: --clearance: clearance = -0.01 must be >= 0"),
    (["--step-length", "0.4", "--zmp-travel", "0.5"],
     "error: --zmp-travel: a ZMP travel of 0.5 m does not fit between -0.04 and 0.18 m on the sole"),
    (["--step-length", "0.4", "--max-iter", "0"], "error: --max-iter must be >= 1, got 0"),
    (["--step-length", "0.4", "--torque-budget", "0"], "error: --torque-budget: torque_budget = 0.0 must be positive"),
    (["--step-length", "0.4", "--starts", "0"], "error: --starts: starts = 0 must be an integer >= 1"),
    (["--step-length", "0.4", "--workers", "0"], "error: --workers: workers = 0 must be an integer >= 1"),
    (["--step-length", "0.4", "--seed", "-3"], "error: --seed: seed = -3 must be an integer >= 0"),
    (["--step-length", "0.4", "--impact-min", "0.2"], "error: --impact-min: impact_min = 0.2 must lie in "
     "[0.25, 4.0): the impact factor delta = 1/kappa lies in [0.25, 4.0] by the bounds on kappa"),
    (["--step-length", "0.4", "--impact-min", "4"], "error: --impact-min: impact_min = 4.0 must lie in "
     "[0.25, 4.0): the impact factor delta = 1/kappa lies in [0.25, 4.0] by the bounds on kappa"),
    (["--step-length", "0.4", "--impact-min", "nan"], "error: --impact-min: impact_min = nan is not a finite number"),
    (["--step-length", "0.4", "--objective", "speed-range", "--zmp-start", "0.0"],
     "error: --zmp-start: the speed-range objective chooses both ZMP paths: it takes a ZMP travel, not fixed "
     "ZMP end points"),
    # a sweep refuses a bad setting before it prints its first step length
    (["--sweep", "0.3", "0.4", "--mu", "0"], "error: --mu: mu = 0.0 must be positive"),
])
def test_a_design_error_names_its_option(args, expected, capsys):
    assert design_cli.main(args) == 2
    captured = capsys.readouterr()
    assert captured.err == expected + "\n" and captured.out == ""


def test_help_lists_friction_clearances_objectives_and_the_allowed_step_lengths_with_units_and_defaults():
    text = " ".join(design_cli.parser().format_help().split())
    for words in ("--mu MU friction coefficient mu [-]", "(default 0.7)",
                  "--clearance M swing heel and toe clearance at mid-step [m]", "(default 0.02)",
                  "requested step length [m], in [0.08, 0.8]", "in (0, 1.5]", "3 to 8 (default 4)",
                  "ZMP and impulse centre of pressure 0.02 m inside heel and toe", "{torque,basin,speed-range}",
                  "--torque-budget J", "[N^2 m^2 s/m]", "--seed N", "--workers N", "--json REPORT"):
        assert words in text, words


def test_the_repository_wrapper_runs_the_same_command_under_its_own_name():
    p = _cli("--help")
    assert p.returncode == 0 and p.stdout.startswith("usage: python -m scripts.design_gait ")
    assert p.stdout.split("\n", 1)[1] == design_cli.parser("python -m scripts.design_gait").format_help().split(
        "\n", 1)[1]


# -- exact derivatives (zmp_pathfollow.derivatives) against central differences --------------------
def _central4(f, h: float):
    """Fourth-order central difference (-f(2h) + 8 f(h) - 8 f(-h) + f(-2h)) / 12h: truncation h⁴ f⁽⁵⁾/30,
    so at h = 1e-3 it resolves a first derivative to about 1e-10 relative on these smooth maps."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


#: The partials' largest error against `_central4` at h = 1e-3, relative to the partial's largest entry
#: (measured: 4e-10 on the path terms, 5e-10 on the impact terms).
DERIVATIVE_RTOL = 1e-8
#: The path terms whose partials in the path's position, velocity and acceleration the designer uses.
PATH_TERM_NAMES = ("denominator", "alpha", "beta", "f_w", "f_0")


def assert_path_partials(terms_of, args: tuple[np.ndarray, np.ndarray, np.ndarray], terms) -> None:
    """Each of `terms`' partials in (path, path', path'') (`d_q`, `d_dq`, `d_ddq`, one column per
    coordinate) against `_central4` of `terms_of(*args)` moved in that coordinate, to DERIVATIVE_RTOL of
    its largest sibling (a partial that vanishes identically, such as ∂(a·q_d')/∂q'', is held to that
    scale)."""
    scales = {n: max(np.abs(p[n]).max() for p in (terms.d_q, terms.d_dq, terms.d_ddq)) for n in PATH_TERM_NAMES}
    for which, partials in enumerate((terms.d_q, terms.d_dq, terms.d_ddq)):
        for k in range(args[0].shape[1]):
            def moved(e, name, which=which, k=k):
                moved_args = [a.copy() for a in args]
                moved_args[which][:, k] += e
                return getattr(terms_of(*moved_args), name)
            for name in PATH_TERM_NAMES:
                err = np.abs(_central4(lambda e, name=name: moved(e, name), 1e-3) - partials[name][..., k]).max()
                assert err <= DERIVATIVE_RTOL * scales[name], (which, k, name, err / scales[name])


def offset_urdf(tmp_dir: Path) -> Path:
    """The shipped URDF with legs that are not in line: hips 0.03 m forward and 0.02 m down of the
    torso's origin, knees 0.02 m forward of the hips, ankles 0.015 m behind the knees, the sole frame
    0.01 m forward of the ankle (both legs alike, so the leg swap still maps a step onto the next)."""
    tree = ET.parse(DEFAULT_URDF)
    moves = {"hip": (0.03, -0.02), "knee": (0.02, -0.4), "ankle": (-0.015, -0.4), "sole_joint": (0.01, -0.08)}
    for joint in tree.getroot().findall("joint"):
        name = joint.get("name")
        for key, (x, z) in moves.items():
            if name.endswith(key):
                origin = joint.find("origin")
                y = origin.get("xyz").split()[1]
                origin.set("xyz", f"{x} {y} {z}")
    path = tmp_dir / "offset_legs.urdf"
    tree.write(path)
    return path


@pytest.fixture(scope="module")
def offset_biped(tmp_path_factory):
    return Biped(offset_urdf(tmp_path_factory.mktemp("urdf")))


def test_path_terms_equal_the_path_dynamics_and_their_partials_central_differences(biped, shipped):
    """α, β, a·q_d' and the w-affine wrench and torques of `derivatives.path_terms` equal
    `analysis.path_dynamics` to round-off, and every partial (in q, q', q'', l) equals a fourth-order
    central difference to DERIVATIVE_RTOL."""
    s = np.linspace(0.05, 0.95, 5)
    q, dq, ddq = shipped.path_grid(s)
    l = shipped.zmp(s)
    terms = derivatives.path_terms(biped, "left", q, dq, ddq, l)
    ref = analysis.path_dynamics(biped, shipped, "left", s)
    for mine, theirs in ((terms.alpha, ref.alpha), (terms.beta, ref.beta), (terms.denominator, ref.denominator),
                         (terms.f_w[:, 3:], ref.tau_w), (terms.f_0[:, 3:], ref.tau_0),
                         (terms.f_w[:, :3], ref.wrench_w), (terms.f_0[:, :3], ref.wrench_0)):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12 * max(1.0, np.abs(theirs).max()))
    assert_path_partials(lambda *args: derivatives.path_terms(biped, "left", *args, l), (q, dq, ddq), terms)
    for name in PATH_TERM_NAMES:
        num = _central4(lambda e, name=name: getattr(derivatives.path_terms(biped, "left", q, dq, ddq, l + e), name),
                        1e-3)
        assert np.abs(num - terms.d_l[name]).max() <= DERIVATIVE_RTOL * np.abs(terms.d_l[name]).max(), name


@pytest.mark.parametrize("which", ["shipped", "offset"])
def test_impact_terms_equal_the_impact_map_and_their_derivative_central_differences(biped, offset_biped, shipped,
                                                                                     which):
    """The re-rooted KKT impact of `derivatives.impact_terms` equals `analysis.impact_map` (the floating
    model's) to round-off, in-line legs or offset ones, and its derivative in q equals central
    differences."""
    robot = biped if which == "shipped" else offset_biped
    q1 = shipped.path(1.0)[0]
    terms = derivatives.impact_terms(robot, "left", q1)
    ref = analysis.impact_map(robot, "left", q1)
    for name in ("Delta", "impulse", "old_stance_rate", "landing_rate"):
        np.testing.assert_allclose(getattr(terms, name), getattr(ref, name), rtol=0, atol=1e-11)
        d = getattr(terms, "d_" + name)
        for k in range(6):
            def moved(e, name=name, k=k):
                qq = q1.copy()
                qq[k] += e
                return getattr(derivatives.impact_terms(robot, "left", qq), name)
            err = np.abs(_central4(moved, 1e-3) - d[..., k]).max()
            assert err <= DERIVATIVE_RTOL * np.abs(d).max(), (name, k, err)


@pytest.mark.parametrize("side", ["left", "right"])
def test_planar_chain_is_pinocchios_kinematics_for_in_line_and_offset_legs(biped, offset_biped, rng, side):
    """The chain read from the URDF's placements gives the swing sole's pose (Pinocchio's frame
    placement), its rate J q' (Pinocchio's frame velocity), the torso pitch (the floating base's) and
    ∂J/∂q (central differences of J), for the shipped legs and for offset ones."""
    for robot in (biped, offset_biped):
        chain = PlanarChain.of(robot, side)
        q = rng.uniform(-0.6, 0.6, (4, 6))
        dq = rng.normal(0.0, 1.0, (4, 6))
        c = chain.poses(q, hessian=True)
        for qi, dqi, pose, J, torso in zip(q, dq, c.pose, c.jacobian, c.torso_pitch, strict=True):
            q_f = robot.configuration(side, qi)
            np.testing.assert_allclose(pose, robot.sole_pose(other_side(side), q_f), rtol=0, atol=1e-14)
            np.testing.assert_allclose(J @ dqi, robot.support(side, qi, dqi).swing_velocity, rtol=0, atol=1e-13)
            assert torso == pytest.approx(q_f[2], abs=1e-14)
        for k in range(6):
            def jac(e, k=k, q=q, chain=chain):
                qq = q.copy()
                qq[:, k] += e
                return chain.poses(qq).jacobian
            assert np.abs(_central4(jac, 1e-3) - c.hessian[..., k]).max() <= 1e-9
