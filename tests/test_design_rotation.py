"""Gait designer with foot rotation (`--foot-rotation`): the rotation phase's path terms, the impact on the
toe, the toe's floating Jacobian and the landing on the toe equal independent routes at round-off and
their derivatives central differences; every row SLSQP sees has the chain rule's exact Jacobian; a
design is feasible, checked by the analysis' routes and the same for every worker count and seed; the
shipped rotation gait meets every condition; and bad options are refused in one line naming them."""
from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from test_design import (
    DERIVATIVE_RTOL,
    _central4,
    assert_path_partials,
    landing_margins,
    landing_point_velocities,
    offset_urdf,
)

from zmp_pathfollow import analysis, derivatives, design
from zmp_pathfollow.cli import design as design_cli
from zmp_pathfollow.derivatives import PlanarChain, StanceModel
from zmp_pathfollow.errors import DesignError
from zmp_pathfollow.gait import load_gait
from zmp_pathfollow.impact import toe_impact
from zmp_pathfollow.model import Biped

ROTATION_GAIT = design.__file__.rsplit("/", 1)[0] + "/data/rotation_gait.json"
#: The request the shipped rotation gait was designed with (zmp_pathfollow/data/rotation_gait.md).
SHIPPED_REQUEST = dict(step_length=0.4, foot_rotation=True, rotation_pitch_min=0.1)


@pytest.fixture(scope="module")
def rotation_gait():
    return load_gait(ROTATION_GAIT)


@pytest.fixture(scope="module")
def offset_biped(tmp_path_factory):
    return Biped(offset_urdf(tmp_path_factory.mktemp("urdf")))


def _rotation_path(gait, s):
    q, dq, ddq = gait.path_grid(s)
    th, dth, ddth = gait.foot_rotation.pitch(s)
    return np.column_stack([th, q]), np.column_stack([dth, dq]), np.column_stack([ddth, ddq])


# -- the rotation phase's derivatives ----------------------------------------------------------------
def test_toe_path_terms_equal_the_toe_models_dynamics_and_their_partials_central_differences(biped, rotation_gait):
    """α, β, the pivot row's denominator and the w-affine toe reaction and torques of
    `derivatives.toe_path_terms` (Pinocchio's RNEA derivatives on the toe model) equal the toe model's
    crba and nonLinearEffects (`ToeModel.terms`) to round-off, and every partial in (θ, q), (θ', q'),
    (θ'', q'') equals a fourth-order central difference to DERIVATIVE_RTOL (the root pitch's columns
    included, which Pinocchio's composite root differentiates in its own moving frame)."""
    s = np.linspace(rotation_gait.foot_rotation.start + 0.02, 0.98, 4)
    Q, dQ, ddQ = _rotation_path(rotation_gait, s)
    terms = derivatives.toe_path_terms(biped, "left", Q, dQ, ddQ)
    toe = biped.toe_model("left")
    for i in range(len(s)):
        M7, h7, W, w = toe.terms(Q[i, 0], Q[i, 1:], dQ[i, 0], dQ[i, 1:])
        _, hg, _, wg = toe.terms(Q[i, 0], Q[i, 1:], 0.0, np.zeros(6))
        den = M7[0] @ dQ[i]
        alpha, beta = -(M7[0] @ ddQ[i] + h7[0] - hg[0]) / den, -hg[0] / den
        acc_w, acc_0 = dQ[i] * alpha + ddQ[i], dQ[i] * beta
        for mine, theirs in ((terms.denominator[i], den), (terms.alpha[i], alpha), (terms.beta[i], beta),
                             (terms.f_w[i, 3:], M7[1:] @ acc_w + h7[1:] - hg[1:]),
                             (terms.f_0[i, 3:], M7[1:] @ acc_0 + hg[1:]),
                             (terms.f_w[i, :2], W @ acc_w + w - wg), (terms.f_0[i, :2], W @ acc_0 + wg),
                             (terms.f_w[i, 2], 0.0), (terms.f_0[i, 2], 0.0)):
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-11 * max(1.0, np.abs(theirs).max()))
    assert_path_partials(lambda *args: derivatives.toe_path_terms(biped, "left", *args), (Q, dQ, ddQ), terms)


@pytest.mark.parametrize("legs", ["in-line", "offset"])
def test_toe_impact_terms_equal_pinocchios_impulse_dynamics_and_their_derivative_central_differences(
        biped, offset_biped, rotation_gait, legs):
    """The impact on the toe of `derivatives.toe_impact_terms` (the toe model's KKT system) equals
    Pinocchio's `impulseDynamics` on the floating model tilted on its toe (joint velocities after it in
    the new roles, the impulse, the old stance toe's rate, the landing sole's rate before it), per unit
    (θ̇, q̇)⁻, to round-off; its derivative in (θ, q) equals central differences."""
    robot = biped if legs == "in-line" else offset_biped
    q1 = rotation_gait.path(1.0)[0]
    theta = 0.15
    terms = derivatives.toe_impact_terms(robot, "left", theta, q1)
    q_f = robot.toe_configuration("left", theta, q1)
    T7 = robot.toe_velocity_map("left", q_f)
    J2 = robot.sole_jacobian("right", q_f)
    for k in range(7):
        v_plus = pin.impulseDynamics(robot.model, robot.data, q_f, T7[:, k], J2, 0.0, 0.0)
        np.testing.assert_allclose(terms.Delta[:, k], v_plus[robot.joint_indices("right")], rtol=0, atol=1e-11)
        np.testing.assert_allclose(terms.impulse[:, k], robot.data.impulse_c[:3], rtol=0, atol=1e-10)
        pts = robot.foot_points(robot.sole_pose("left", q_f), robot.sole_velocity("left", q_f, v_plus))
        np.testing.assert_allclose(terms.old_stance_rate[:2, k], pts.toe_velocity, rtol=0, atol=1e-11)
        np.testing.assert_allclose(terms.landing_rate[:, k], robot.sole_velocity("right", q_f, T7[:, k]), rtol=0,
                                   atol=1e-12)
    for name in ("Delta", "impulse", "old_stance_rate", "landing_rate"):
        d = getattr(terms, "d_" + name)
        for k in range(7):
            def moved(e, name=name, k=k):
                qq, th = q1.copy(), theta + (e if k == 0 else 0.0)
                if k:
                    qq[k - 1] += e
                return getattr(derivatives.toe_impact_terms(robot, "left", th, qq), name)
            err = np.abs(_central4(moved, 1e-3) - d[..., k]).max()
            assert err <= DERIVATIVE_RTOL * np.abs(d).max(), (name, k, err)


@pytest.mark.parametrize("legs", ["in-line", "offset"])
def test_toe_floating_jacobian_is_pinocchios_and_its_derivative_central_differences(biped, offset_biped, rng,
                                                                                     legs):
    """The swing sole's Jacobian in the toe model from the planar chain turned about the toe equals
    Pinocchio's frame Jacobian of that model, and ∂J/∂(θ, q) central differences."""
    robot = biped if legs == "in-line" else offset_biped
    chain = PlanarChain.of(robot, "left")
    toe = robot.toe_model("left")
    toe_x = robot.description.toe_x
    for _ in range(3):
        q, theta = rng.uniform(-0.5, 0.5, 6), float(rng.uniform(0.0, 0.4))
        y9 = np.r_[0.0, 0.0, theta, StanceModel.to_native(q)]
        pin.computeJointJacobians(toe.model, toe.data, y9)
        ref = pin.getFrameJacobian(toe.model, toe.data, toe.swing_sole_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        J, dJ = chain.toe_floating_jacobian(q, theta, toe_x)
        np.testing.assert_allclose(J, ref[[0, 2, 4]], rtol=0, atol=1e-13)
        for k in range(7):
            def jac(e, k=k, q=q, theta=theta):
                qq = q.copy()
                if k:
                    qq[k - 1] += e
                return chain.toe_floating_jacobian(qq, theta + (e if k == 0 else 0.0), toe_x)[0]
            assert np.abs(_central4(jac, 1e-3) - dJ[..., k]).max() <= 1e-9


@pytest.mark.parametrize("legs", ["in-line", "offset"])
def test_the_landing_on_the_toe_lands_flat_in_the_world_and_its_jacobian_is_central_differences(
        biped, offset_biped, legs):
    """`toe_landing_posture` stands the stance foot on its toe at θ and puts the swing sole flat at
    (L, 0) in the world, the torso at its world pitch (Pinocchio's frames); its Jacobian and the
    triangle height's gradient in (knees, torso, L, θ) equal central differences."""
    robot = biped if legs == "in-line" else offset_biped
    chain = PlanarChain.of(robot, "left")
    base = np.array([0.35, 0.08, 0.06, 0.45, 0.2])  # stance knee, swing knee, torso, L, θ

    def at(v):
        return design.toe_landing_posture(chain, (v[0], v[1]), v[2], v[4], v[3], robot.description.toe_x)
    lp = at(base)
    q_f = robot.toe_configuration("left", base[4], lp.q)
    np.testing.assert_allclose(robot.sole_pose("right", q_f), [base[3], 0.0, 0.0], atol=1e-13)
    assert (lp.q[1], lp.q[4], q_f[2]) == pytest.approx(tuple(base[:3]), abs=1e-13)
    for k in range(5):
        def moved(e, k=k, what="q"):
            v = base.copy()
            v[k] += e
            return getattr(at(v), what)
        np.testing.assert_allclose(_central4(moved, 1e-4), lp.jacobian[:, k], rtol=0, atol=1e-9)
        assert _central4(lambda e, k=k: moved(e, k, "height2"), 1e-4) == pytest.approx(lp.height2_gradient[k],
                                                                                         abs=1e-10)


def test_the_parametrisation_lands_on_the_toe_is_impact_compatible_and_reads_its_gait_back(biped, rotation_gait):
    """A rotation x gives a version-2 gait with q_d(0) = swap(q_d(1)), q_d'(0) parallel to the impact on
    the toe's image of (θ_d'(1), q_d'(1)), the swing sole flat at (L, 0) in the world and θ_d at its
    end values; `from_gait` reads the shipped gait back to the same gait."""
    param = design.RotationParametrisation.create(4, 0.4)
    x = param.from_gait(biped, rotation_gait, "left")
    gait, kappa = param.gait(biped, x, "left")
    np.testing.assert_allclose(gait.coefficients, rotation_gait.coefficients, rtol=0, atol=1e-9)
    assert gait.foot_rotation.start == rotation_gait.foot_rotation.start and gait.version == 2
    np.testing.assert_allclose(gait.foot_rotation.coefficients, rotation_gait.foot_rotation.coefficients, atol=1e-9)
    s_r, th1, rate1 = param.rotation(x)
    assert [float(v) for v in gait.foot_rotation.pitch(1.0)[:2]] == pytest.approx([th1, rate1], abs=1e-12)
    q1, dq1, _ = gait.path(1.0)
    q0, dq0, _ = gait.path(0.0)
    np.testing.assert_allclose(q0, design.swap_roles(q1), atol=1e-12)
    post = derivatives.toe_impact_terms(biped, "left", th1, q1).Delta @ np.r_[rate1, dq1]
    np.testing.assert_allclose(dq0, kappa * post, atol=1e-10)
    q_f = biped.toe_configuration("left", th1, q1)
    np.testing.assert_allclose(biped.sole_pose("right", q_f), [0.4, 0.0, 0.0], atol=1e-12)


# -- the optimiser's gradients -----------------------------------------------------------------------
@pytest.mark.parametrize("request_, between", [
    (dict(step_length=0.4), False), (dict(step_length=0.4), True),
    (dict(speed=0.55, torque_budget=5000.0), False), (dict(step_length=0.4, zmp_travel_min=0.1), True),
])
def test_the_rotation_problems_gradients_are_central_differences_of_its_values(biped, rotation_gait, request_,
                                                                               between):
    """Every row SLSQP sees in a rotation design (ln J, the speed equality, every inequality of both
    phases, the impact on the toe, the heel rising, the clearance and torso in the world; in the
    polish also between the nodes and at each constraint's least point), scaled, has the exact
    Jacobian of the chain rule through s_r, θ_d(1), θ_d'(1), the landing on the toe and the two-phase
    return map: fourth-order central differences at h = 1e-4 agree to 1e-6 of each row's largest partial
    (measured 2e-8 on the search's problem, 9e-8 on the polish's, whose least points are refined by
    parabolas; at h = 1e-6 the landing's Newton tolerance, 1e-13, is amplified past 1e-6)."""
    st = design.DesignSettings(foot_rotation=True, **request_)
    param = design.RotationParametrisation.create(st.degree, st.step_length)
    prob = design._RotationProblem(biped, param, st, 1.0, between_samples=between)
    x0 = param.from_gait(biped, rotation_gait, "left")
    x = prob.extend(x0 + np.random.default_rng(5).normal(0.0, 1e-3, len(x0)))
    J = prob.jacobian(x)
    num = np.empty_like(J)
    for k in range(len(x)):
        def row(e, k=k):
            xe = x.copy()
            xe[k] += e
            return prob._vector(xe)[0]
        num[:, k] = _central4(row, 1e-4)
    scale = np.maximum(np.abs(J).max(axis=1), 1e-2)
    worst = np.max(np.abs(num - J).max(axis=1) / scale)
    assert worst < 1e-6, worst


def test_the_designers_evaluation_equals_the_rotation_check_on_the_same_nodes(biped, rotation_gait):
    """The designer's two-phase orbit (RNEA derivatives, the toe model's KKT impact) and
    `design.analyse_rotation` (crba and nonLinearEffects of the toe model, Pinocchio's impulseDynamics)
    give the same λ, w*, step duration and cost on 33 nodes per phase, to round-off."""
    st = design.DesignSettings(**SHIPPED_REQUEST)
    param = design.RotationParametrisation.create(4, 0.4)
    prob = design._RotationProblem(biped, param, st, 1.0, nodes=analysis.DEFAULT_NODES)
    _, ev = prob.evaluate(param.from_gait(biped, rotation_gait, "left"), jacobian=False)
    o = ev.orbits[0]
    a = design.analyse_rotation(biped, rotation_gait, samples=201)
    for mine, theirs in ((o.eigenvalue, a.eigenvalue), (o.w_star, a.w_star), (o.duration, a.step_duration),
                         (o.cost, a.cost)):
        assert float(mine.value) == pytest.approx(theirs, rel=1e-10)


# -- designs -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_design(biped):
    """The shipped rotation gait's request with 3 starts of seed 0 on two workers."""
    return design.design_gait(biped, design.DesignSettings(starts=3, workers=2, **SHIPPED_REQUEST))


def test_a_rotation_design_is_feasible_checked_by_the_analysis_and_the_same_for_any_workers_and_seed(
        biped, small_design, rotation_gait):
    """The rotation design meets every design constraint on the fine grid and every condition of
    `analyse_rotation` (heel up, toe reaction and friction in rotation, the impact on the toe); one
    worker gives the same gait as two, another seed the same optimum; it is the shipped gait."""
    r = small_design
    assert r.feasible and r.analysis.admissible, ([c.name for c in r.constraints if not c.holds], r.analysis.failed)
    assert r.gait.version == 2 and r.gait.zmp_end == biped.description.toe_x
    th1 = float(r.gait.foot_rotation.pitch(1.0)[0])
    assert th1 >= 0.1 - 1e-9 and r.analysis.step_length == pytest.approx(0.4, abs=1e-12)
    one = design.design_gait(biped, design.DesignSettings(starts=3, workers=1, **SHIPPED_REQUEST))
    np.testing.assert_allclose(one.gait.coefficients, r.gait.coefficients, rtol=0, atol=1e-9)
    other = design.design_gait(biped, design.DesignSettings(starts=3, seed=1, workers=2, **SHIPPED_REQUEST))
    assert other.cost == pytest.approx(r.cost, rel=1e-6)
    np.testing.assert_allclose(r.gait.coefficients, rotation_gait.coefficients, rtol=0, atol=1e-6)
    assert r.cost == pytest.approx(design.analyse_rotation(biped, rotation_gait).cost, rel=1e-6)


def test_the_shipped_rotation_gait_meets_every_condition_of_the_rotation_check_and_its_records_numbers(
        biped, rotation_gait):
    """Every condition of the rotation check on 2001 samples, and the numbers its record
    (`rotation_gait.md`) states."""
    a = design.analyse_rotation(biped, rotation_gait, samples=2001)
    assert a.admissible, a.failed
    assert a.eigenvalue == pytest.approx(0.88062, abs=1e-5) and a.speed == pytest.approx(0.5738, abs=1e-4)
    assert a.cost == pytest.approx(4224.6, abs=0.1)
    rot = a.samples["s"] > rotation_gait.foot_rotation.start
    assert np.min(a.samples["R_z"][rot]) > 150.0 and np.min(a.samples["foot_pitch"][rot]) > 0.0


def test_the_shipped_rotation_gait_meets_every_design_constraint_and_its_landing_and_lift_off_are_pinocchios(
        biped, rotation_gait):
    """The designer's margins of the shipped rotation gait on its fine grid (`_rotation_fine_check`)
    all hold; its landing speed and descent are those of the flat landing sole's heel and toe by
    Pinocchio's placements along the two-phase path (the stance foot turned to θ_d(s) about its toe),
    and its lift-off that of the old stance toe and heel by Pinocchio's `impulseDynamics`
    (`RotationImpact`), which is `impact.toe_impact`'s floating KKT solve, its energy loss included. The
    landing speed and the toe's rise are active: 0 to within their tolerance."""
    st = design.DesignSettings(**SHIPPED_REQUEST)
    param = design.RotationParametrisation.create(st.degree, st.step_length)
    x = param.from_gait(biped, rotation_gait, "left")
    checked = design._rotation_fine_check(biped, design._problem(biped, param, st, x, nodes=analysis.DEFAULT_NODES),
                                          x, "the shipped gait")
    report = {c.name: c for c in checked.report}
    assert all(c.holds for c in checked.report), [str(c) for c in checked.report if not c.holds]
    rotation = rotation_gait.foot_rotation
    v = landing_point_velocities(biped, lambda s: biped.toe_configuration(
        "left", float(rotation.pitch(s)[0]), rotation_gait.path(s)[0]), checked.fine.sdot_before_impact)
    speed, descent = landing_margins(st, v)
    assert report["landing_speed"].fine_margin == pytest.approx(speed, abs=1e-10)
    assert report["landing_descent"].fine_margin == pytest.approx(descent, abs=1e-10)
    jump = checked.fine.impact
    lift = min(jump.toe_rise, jump.heel_rise) - st.liftoff_speed_min
    assert report["liftoff"].fine_margin == pytest.approx(lift, abs=1e-12)
    # that impact (impulseDynamics) is the floating KKT solve of `impact.toe_impact`, its energy loss too
    sdot = checked.fine.sdot_before_impact
    (th1, dth1), (q1, dq1, _) = rotation.pitch(1.0)[:2], rotation_gait.path(1.0)
    solved = toe_impact(biped, "left", float(th1), q1, float(dth1) * sdot, dq1 * sdot)
    np.testing.assert_allclose(jump.impulse, solved.impulse, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose([jump.heel_rise, jump.toe_rise], solved.lift_velocity, rtol=1e-9, atol=1e-12)
    assert jump.energy_loss == pytest.approx(1.0 - solved.kinetic_energy_after / solved.kinetic_energy_before,
                                             rel=1e-10)

# -- requests and the command line -------------------------------------------------------------------
@pytest.mark.parametrize("kw, setting", [
    (dict(foot_rotation=True, objective="speed-range"), "objective"),
    (dict(foot_rotation=True, zmp_end=0.1), "zmp_end"),
    (dict(foot_rotation=True, rotation_start=0.99), "rotation_start"),
    (dict(foot_rotation=True, rotation_pitch_min=0.7), "rotation_pitch_min"),
    (dict(rotation_start=0.8), "rotation_start"),
    (dict(rotation_pitch_min=0.1), "rotation_pitch_min"),
])
def test_rotation_settings_the_designer_cannot_use_are_refused_naming_them(kw, setting):
    with pytest.raises(DesignError) as err:
        design.DesignSettings(step_length=0.4, **kw)
    assert err.value.setting == setting


@pytest.mark.parametrize("args, option", [
    (["--foot-rotation", "--objective", "speed-range"], "--objective"),
    (["--foot-rotation", "--zmp-end", "0.1"], "--zmp-end"),
    (["--foot-rotation", "--rotation-start", "0.2"], "--rotation-start"),
    (["--rotation-pitch-min", "0.1"], "--rotation-pitch-min"),
])
def test_cli_refuses_bad_rotation_options_in_one_line_with_exit_status_2(args, option, capsys):
    assert design_cli.main(["--step-length", "0.4", *args]) == design_cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {option}:"), err


def test_the_report_of_a_rotation_design_names_its_rotation(small_design):
    report = json.loads(json.dumps(small_design.report()))
    fr = report["foot_rotation"]
    assert fr["start"] == pytest.approx(small_design.gait.foot_rotation.start)
    assert fr["end_pitch"] == pytest.approx(0.1, abs=1e-9)
    assert report["request"]["foot_rotation"] is True and report["feasible"] is True
    assert {"cost", "iterations", "evaluations", "wall_time", "seed", "starts", "active"} <= set(report)
