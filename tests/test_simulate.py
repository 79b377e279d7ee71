"""Hybrid simulator: ZMP held during transients, finite-time convergence, touchdown location, RK4 order,
sampled-data mode, plant/controller separation, every failure reason, the return map step by step."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_gait import ik_gait
from helpers_native import ROUTES, needs_native

from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.description import DEFAULT_URDF, RobotDescription
from zmp_pathfollow.errors import ControlError, OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT, FootRotation, Gait, load_gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import (
    FAILURE_REASONS,
    InitialState,
    Run,
    SimulationSettings,
    initial_state_on_path,
    simulate,
    solve_spd,
)

KNEE_ERROR = np.array([0.0, 0.05, 0.0, 0.0, 0.05, 0.0])  # both knees 0.05 rad more flexed than the path


@pytest.fixture(scope="module")
def plant() -> Biped:
    return Biped()


@pytest.fixture(scope="module")
def controller() -> Controller:
    return Controller(Biped(), ik_gait())


@pytest.fixture(scope="module")
def transient(plant, controller):
    """One step from 0.05 rad knee errors, continuous controller, dt = 1 ms."""
    init = initial_state_on_path(controller.gait, sdot=1.5, joint_error=KNEE_ERROR)
    return simulate(plant, controller, init, steps=1)


def _heavy_plant(tmp_path, torso_mass: float = 20.0) -> Biped:
    text = DEFAULT_URDF.read_text()
    assert text.count('<mass value="17.0"/>') == 1
    path = tmp_path / "heavy.urdf"
    path.write_text(text.replace('<mass value="17.0"/>', f'<mass value="{torso_mass}"/>'))
    return Biped(path)


def _state_at(log, i: int) -> InitialState:
    return InitialState(side="left" if log.stance_side[i] == 0 else "right", q=log.q[i], dq=log.dq[i],
                        s=float(log.s[i]), ds=float(log.ds[i]), stance_x=float(log.stance_x[i]))


def test_zmp_equals_ld_at_every_sample_during_the_transient(transient):
    assert transient.status == "walking", transient.failure
    log = transient.log
    assert len(log) == int(np.floor(transient.steps[0].duration / 1e-3)) + 2  # every grid sample + touchdown
    # the issue asks for 1e-8 m; with the exact model it is round-off
    np.testing.assert_allclose(log.zmp, ik_gait().zmp(log.s), rtol=0, atol=1e-12)
    assert transient.steps[0].max_zmp_error < 1e-12
    # the plant's own ground reaction was used: it is not the static weight
    assert np.ptp(log.reaction[:, 1]) > 10.0


def test_joint_errors_vanish_in_finite_time_within_the_first_step(transient):
    log = transient.log
    qd = ik_gait().path_grid(log.s)[0]
    err = np.abs(qd - log.q).max(axis=1)
    assert err[0] == pytest.approx(0.05)
    below = err < 1e-6
    first = int(np.argmax(below))
    assert below[first] and np.all(below[first:])
    t_settle, duration = log.t[first], transient.steps[0].duration
    assert t_settle < 0.6 * duration


def test_settled_joint_error_is_the_integrators_and_shrinks_with_dt(plant, controller, transient):
    """After settling, what is left (~1e-7 rad at 1 ms) comes from RK4's inner stages leaving the path by
    O(dt²) and the non-Lipschitz ψ answering them; it falls with dt, so the continuous loop has e = 0."""
    gait = controller.gait

    def floor(run):
        err = np.abs(gait.path_grid(run.log.s)[0] - run.log.q).max(axis=1)
        settled = run.log.t > 0.3  # 0.23 s settling at the default gains (test above)
        return err[settled].max()

    init = initial_state_on_path(gait, sdot=1.5, joint_error=KNEE_ERROR)
    coarse = simulate(plant, controller, init, steps=1, dt=2e-3)
    assert floor(transient) < 1e-6
    assert floor(transient) < floor(coarse) / 3


def test_log_and_step_record_are_complete_and_consistent(transient):
    log, rec = transient.log, transient.steps[0]
    n = len(log)
    for name, shape in (("q", (n, 6)), ("dq", (n, 6)), ("tau", (n, 6)), ("reaction", (n, 2)),
                        ("swing_pose", (n, 3)), ("q_f", (n, 9))):
        assert getattr(log, name).shape == shape
    assert np.all(np.diff(log.t) > 0) and log.t[0] == 0.0
    assert rec.index == 0 and rec.stance_side == "left" and rec.impact_admissible
    assert log.t[-1] == pytest.approx(rec.t_start + rec.duration, abs=1e-15)
    assert log.swing_pose[-1, 1] == pytest.approx(0.0, abs=1e-12)  # last row: touchdown, sole on the floor
    assert rec.length == pytest.approx(0.2, abs=1e-6)
    assert rec.sdot_before_impact == log.ds[-1]
    assert rec.sdot_after_impact == rec.impact.sdot
    assert rec.min_normal_force == pytest.approx(log.reaction[:, 1].min())
    assert rec.max_friction_ratio == pytest.approx(np.max(np.abs(log.reaction[:, 0]) / log.reaction[:, 1]))
    np.testing.assert_array_equal(rec.impulse, rec.impact.impulse)
    final = transient.final
    assert final.side == "right" and final.s == 0.0 and final.ds == rec.sdot_after_impact
    assert final.stance_x == pytest.approx(rec.impact.stance_x)
    with pytest.raises(ValueError):
        log.q[0, 0] = 1.0  # the log is read-only


def test_thinned_log_keeps_every_nth_sample_and_the_touchdown(plant, controller, transient):
    """log_every = 10 logs the same samples as the full log (same run), plus the touchdown row; a first step
    longer than the initial buffer (about 1 s per step) grows the buffers without losing rows."""
    init = initial_state_on_path(controller.gait, sdot=1.5, joint_error=KNEE_ERROR)
    thin = simulate(plant, controller, init, steps=1, log_every=10)
    full = transient.log
    np.testing.assert_array_equal(thin.log.t[:-1], full.t[:-1][::10])
    np.testing.assert_array_equal(thin.log.q[:-1], full.q[:-1][::10])
    assert thin.log.t[-1] == full.t[-1] and thin.steps[0].duration == transient.steps[0].duration
    assert thin.steps[0].max_zmp_error == transient.steps[0].max_zmp_error  # stats use every sample
    slow = simulate(plant, controller, initial_state_on_path(controller.gait, sdot=0.8), steps=1)
    assert slow.status == "walking" and slow.steps[0].duration > 1.2
    assert len(slow.log) == int(np.floor(slow.steps[0].duration / 1e-3)) + 2
    assert np.all(np.diff(slow.log.t) > 0) and np.all(np.isfinite(slow.log.q_f))


def test_touchdown_time_matches_a_refined_integration(plant, controller, transient):
    """Re-integrate the last 50 ms before touchdown with dt = 10 µs from the same state."""
    log, rec = transient.log, transient.steps[0]
    t_td = rec.t_start + rec.duration
    assert abs(t_td / 1e-3 - round(t_td / 1e-3)) > 1e-6  # not on the grid
    for back in (2, 51):
        i = len(log) - back
        fine = simulate(plant, controller, _state_at(log, i), steps=1, dt=1e-5)
        assert fine.status == "walking"
        assert log.t[i] + fine.steps[0].duration == pytest.approx(t_td, abs=1e-7)
        # ṡ⁻ agrees to the chatter of the finite-time feedback at dt = 1 ms: the settled error
        # (|e| ~ 1e-7 rad) still gets ψ ~ |e|^(ν/(2-ν))/ε² ~ 1e-2 rad/s², which moves ṡ by ~1e-5.
        assert fine.steps[0].sdot_before_impact == pytest.approx(rec.sdot_before_impact, abs=3e-5)


def test_plant_forward_dynamics_by_cholesky_equal_the_models(plant, rng):
    q, dq, tau = rng.normal(size=6) * 0.2, rng.normal(size=6), rng.normal(size=6) * 20
    support = plant.support("right", q, dq)
    np.testing.assert_allclose(solve_spd(support.M, tau - support.h), support.forward_dynamics(tau),
                               rtol=1e-12, atol=1e-10)


def test_step_callback_receives_each_record_as_it_is_made(plant, controller):
    seen = []
    run = simulate(plant, controller, initial_state_on_path(controller.gait, sdot=1.5), steps=2,
                   on_step=seen.append)
    assert run.status == "walking" and tuple(seen) == run.steps
    assert [r.stance_side for r in seen] == ["left", "right"] and seen[1].t_start == pytest.approx(
        seen[0].t_start + seen[0].duration)


def test_rk4_converges_at_fourth_order_on_a_smooth_stretch(plant, controller):
    """Every joint in transient (e, ė, φ away from 0), 16 ms: halving dt divides the error by ~16."""
    gait = controller.gait
    init = initial_state_on_path(gait, s=0.3, sdot=1.5,
                                 joint_error=np.array([0.01, 0.03, -0.01, 0.02, 0.03, -0.02]))
    warm = simulate(plant, controller, init, steps=1, max_step_time=0.02)
    assert warm.failure.reason == "no_touchdown"
    start = _state_at(warm.log, 20)  # t = 20 ms: ė != 0 on every joint
    finals = {}
    for dt in (4e-3, 2e-3, 1e-3, 5e-4, 1.25e-4):
        run = simulate(plant, controller, start, steps=1, dt=dt, max_step_time=0.016)
        j = int(np.argmin(np.abs(run.log.t - 0.016)))
        assert run.log.t[j] == pytest.approx(0.016, abs=1e-12)
        finals[dt] = np.concatenate((run.log.q[j], run.log.dq[j], [run.log.s[j], run.log.ds[j]]))
    errs = [np.abs(finals[dt] - finals[1.25e-4]).max() for dt in (4e-3, 2e-3, 1e-3, 5e-4)]
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 16.0, rtol=0.1)


def test_sampled_data_mode_holds_torques_and_still_walks(plant, controller):
    init = initial_state_on_path(controller.gait, sdot=1.5)
    run = simulate(plant, controller, init, steps=1, dt=1e-3, control_rate=250.0)
    assert run.status == "walking", run.failure
    tau = run.log.tau[:-1]  # the touchdown row is mid-period
    periods = len(tau) // 4
    held = tau[: 4 * periods].reshape(periods, 4, 6)
    np.testing.assert_array_equal(held, np.repeat(held[:, :1], 4, axis=1))  # zero-order hold over 4 ms
    assert not np.array_equal(held[0, 0], held[1, 0])
    # the held torque lets the ZMP drift off l_d between samples, but it stays close
    err = np.abs(run.log.zmp - run.log.zmp_desired)
    assert 1e-6 < err.max() < 5e-3
    assert err[::4][:-1].max() < 1e-8  # at the control instants the law is exact
    continuous = simulate(plant, controller, init, steps=1)
    assert run.steps[0].duration == pytest.approx(continuous.steps[0].duration, abs=5e-3)
    with pytest.raises(OptionError, match="not an integer multiple"):
        simulate(plant, controller, init, steps=1, dt=1e-3, control_rate=300.0)


def test_plant_heavier_than_the_controller_model_is_simulated_as_such(tmp_path, controller):
    heavy = _heavy_plant(tmp_path)
    assert heavy.mass == pytest.approx(42.0)
    init = initial_state_on_path(controller.gait, sdot=1.5)
    run = simulate(heavy, controller, init, steps=1)
    assert run.status == "walking", run.failure
    err = run.log.zmp - run.log.zmp_desired
    assert 1e-4 < np.abs(err).max() < 2e-2  # the model error shows in the ZMP...
    exact = simulate(Biped(), controller, init, steps=1)
    assert exact.steps[0].max_zmp_error < 1e-8  # ...and vanishes with the exact model
    assert run.steps[0].duration != pytest.approx(exact.steps[0].duration, abs=1e-3)


def _failure(run, reason):
    assert run.status == "fell"
    assert run.failure.reason == reason, run.failure
    if reason not in ("non_finite", "inadmissible_impact", "scuffing", "control_singular"):
        assert run.failure.time == run.log.t[-1]  # the failing sample is the last logged one
    return run.failure


def test_each_failure_reason_is_produced_by_a_constructed_case(tmp_path, plant, controller):
    gait = controller.gait
    seen = set()

    f = _failure(simulate(plant, controller, initial_state_on_path(gait, sdot=10.0), steps=1), "foot_lift")
    assert "R_z" in f.message and f.step == 0
    seen.add(f.reason)

    # the gait moves the ZMP to 0.10 m; this robot's toe is at 0.08 m: the foot would tip over its toe
    short_feet = Biped(description=RobotDescription(toe_x=0.08))
    run = simulate(short_feet, controller, initial_state_on_path(gait, sdot=1.5), steps=1)
    f = _failure(run, "zmp_off_sole")
    assert "off the sole" in f.message
    assert run.log.zmp[-1] > 0.08 >= run.log.zmp[-2]
    seen.add(f.reason)

    f = _failure(simulate(plant, controller, initial_state_on_path(gait, sdot=1.5), steps=1, mu=0.2), "slip")
    assert "> mu = 0.2" in f.message
    seen.add(f.reason)

    f = _failure(simulate(plant, controller, initial_state_on_path(gait, sdot=0.3), steps=1), "fell_back")
    assert f.time > 0.0 and "sdot" in f.message
    seen.add(f.reason)

    # knees straighter than the path push the swing foot into the floor at the start
    f = _failure(simulate(plant, controller, initial_state_on_path(gait, sdot=1.5, joint_error=-KNEE_ERROR),
                          steps=1), "scuffing")
    assert "below the ground" in f.message
    seen.add(f.reason)

    # the swing knee and ankle start with a fast downward rate: the sole reaches the floor at s ~ 0.31
    falling = initial_state_on_path(gait, s=0.3, sdot=1.5, joint_rate_error=np.array([0, 0, 0, 0, 12.0, -12.0]))
    f = _failure(simulate(plant, controller, falling, steps=1), "scuffing")
    assert "reached the ground early, at s = 0.31" in f.message

    run = simulate(plant, controller, initial_state_on_path(gait, sdot=1.5), steps=1, max_step_time=0.05)
    f = _failure(run, "no_touchdown")
    assert f.time == pytest.approx(0.051) and len(run.log) == 52  # the log is kept up to the failure
    seen.add(f.reason)

    bad = initial_state_on_path(gait, sdot=1.5, joint_rate_error=np.array([np.nan, 0, 0, 0, 0, 0]))
    f = _failure(simulate(plant, controller, bad, steps=1), "non_finite")
    seen.add(f.reason)

    bent = Controller(Biped(), ik_gait(step_length=0.25, hip_height=0.864, hip_lead=0.0))
    run = simulate(plant, bent, initial_state_on_path(bent.gait, sdot=2.5), steps=2)
    f = _failure(run, "inadmissible_impact")
    assert "does not lift" in f.message and len(run.steps) == 1 and not run.steps[0].impact_admissible
    assert f.time == pytest.approx(run.steps[0].t_start + run.steps[0].duration)
    seen.add(f.reason)

    q = gait.path(0.0)[0]
    still = Controller(Biped(), Gait(coefficients=np.column_stack((np.zeros(6), q)), zmp_start=0.0, zmp_end=0.0))
    f = _failure(simulate(plant, still, InitialState("left", q, np.zeros(6), 0.0, 1.0), steps=1), "control_singular")
    assert "denominator" in f.message
    seen.add(f.reason)

    # a rotation phase whose θ_d turns the heel down (-0.4 σ²): the heel goes into the floor
    down = dataclasses.replace(load_gait(DEFAULT_GAIT), foot_rotation=FootRotation(0.8, (-0.4,)),
                               zmp_end=plant.description.toe_x)
    f = _failure(simulate(plant, Controller(Biped(), down), initial_state_on_path(down, sdot=1.5), steps=1),
                 "heel_strike")
    assert "stance heel 1.05 mm below the ground" in f.message
    seen.add(f.reason)

    assert seen == set(FAILURE_REASONS)


def test_simulated_impacts_follow_the_analytic_return_map(plant, controller):
    """On the path (no initial error, impact-compatible gait) ṡ⁻ of each step is the return map's, and the
    difference shrinks with dt (it is the integrator's, not the model's)."""
    result = analyse(Biped(), controller.gait)
    sdot0 = 1.2
    # the return map acts on ṡ⁻; the first step starts at s = 0 with ṡ⁺ = 1.2, i.e. after an impact
    # from ṡ⁻ = 1.2 / δ
    predicted = result.predict_sdot_before_impact(sdot0 / result.delta, 3)[1:]
    errors = []
    for dt in (2e-3, 1e-3):
        run = simulate(plant, controller, initial_state_on_path(controller.gait, sdot=sdot0), steps=3, dt=dt)
        assert run.status == "walking", run.failure
        errors.append(np.abs(run.sdot_before_impact / predicted - 1.0).max())
        np.testing.assert_allclose([r.sdot_after_impact / r.sdot_before_impact for r in run.steps],
                                   result.delta, rtol=1e-4)  # the pre-impact state is on the path to ~1e-5
    assert errors[1] < 1e-5
    assert errors[1] < errors[0] / 4


def test_sdot_before_impact_converges_to_the_analytic_fixed_point_on_the_default_gait():
    """The shipped gait's return map w⁻_{k+1} = λ w⁻_k + Ψ (analysis) against the simulated walk, from a
    start 10 % slow: every simulated impact follows the affine map, and ṡ⁻ closes in on √w*."""
    gait = load_gait(DEFAULT_GAIT)
    orbit = analyse(Biped(), gait)
    assert orbit.stable and 0.0 < orbit.eigenvalue < 1.0
    run = simulate(Biped(), Controller(Biped(), gait),
                   initial_state_on_path(gait, sdot=0.9 * orbit.sdot_after_impact), steps=6)
    assert run.status == "walking", run.failure
    w = run.sdot_before_impact ** 2
    w_star, lam = orbit.w_star, orbit.eigenvalue
    np.testing.assert_allclose(w[1:], lam * w[:-1] + orbit.Psi, rtol=0, atol=1e-4 * w_star)
    deviation = np.abs(w - w_star)
    assert np.all(np.diff(deviation) < 0)  # monotone approach (0 < λ < 1)
    assert deviation[-1] <= lam ** 5 * deviation[0] + 1e-4 * w_star
    assert abs(run.sdot_before_impact[-1] - orbit.sdot_before_impact) < abs(
        run.sdot_before_impact[0] - orbit.sdot_before_impact)


@pytest.mark.parametrize("route", ROUTES)
def test_the_touchdown_instant_is_checked_like_every_other_sample(plant, controller, route):
    """The friction cone is checked at the located touchdown too, not only on the grid: with μ between
    the last grid sample's friction ratio and the touchdown's, the step slips at the touchdown time."""
    init = initial_state_on_path(controller.gait, sdot=1.5)
    ok = simulate(plant, controller, init, steps=1, route=route)
    assert ok.status == "walking", ok.failure
    ratio = np.abs(ok.log.reaction[:, 0]) / ok.log.reaction[:, 1]
    if not ratio[-1] > ratio[:-1].max():
        pytest.fail("the test gait's largest friction ratio is not at touchdown; construct another case")
    mu = 0.5 * (ratio[:-1].max() + ratio[-1])
    run = simulate(plant, controller, init, steps=1, mu=mu, route=route)
    assert run.status == "fell" and run.failure.reason == "slip", run.failure
    assert run.failure.time == pytest.approx(ok.log.t[-1], abs=1e-12)
    assert all(r.max_friction_ratio <= mu for r in run.steps)


def test_cholesky_solve_falls_back_to_lu_when_the_matrix_is_not_positive_definite(rng):
    """`solve_spd` answers M⁻¹ r on both branches: Cholesky for an SPD matrix, LU for a symmetric
    indefinite one (where LAPACK's dposv reports failure)."""
    A = rng.normal(size=(6, 6))
    spd = A @ A.T + 6.0 * np.eye(6)
    indefinite = spd - 40.0 * np.outer(A[0], A[0]) / (A[0] @ A[0])
    assert np.linalg.eigvalsh(indefinite).min() < 0.0  # the LU branch is the one taken
    r = rng.normal(size=6)
    for M in (spd, indefinite):
        x = solve_spd(M, r)
        np.testing.assert_allclose(M @ x, r, rtol=0, atol=1e-12)


@pytest.mark.parametrize("route", ROUTES)
def test_touchdown_search_returns_the_ends_of_the_step_where_no_root_is_inside(plant, controller, route):
    """`Run.locate_touchdown`: 0 when the swing sole already is at or below the ground at the step's start,
    dt when the re-integrated full step still ends above it (the grid sample and the re-integration
    may differ in round-off), and otherwise a root of z(h) inside (0, dt)."""
    run = Run.create(plant, controller, SimulationSettings(route=route))
    integ, gait = run.integrator, controller.gait
    dt = run.settings.dt
    low = initial_state_on_path(gait, sdot=1.5, joint_error=-KNEE_ERROR)  # straight knees: swing sole in the floor
    x_low = integ.enter(low.q, low.dq, low.s, low.ds)
    assert integ.swing_height("left", x_low) < 0.0
    assert run.locate_touchdown("left", x_low, None, dt) == 0.0
    mid = initial_state_on_path(gait, sdot=1.5, s=0.5)
    x_mid = integ.enter(mid.q, mid.dq, mid.s, mid.ds)
    assert integ.swing_height("left", integ.step("left", x_mid, dt, None).x) > 0.0
    assert run.locate_touchdown("left", x_mid, None, dt) == dt
    # the last grid step before the planned touchdown: a root strictly inside, at z = 0
    result = simulate(plant, controller, initial_state_on_path(gait, sdot=1.5), steps=1, route=route)
    t_touch = result.steps[0].duration
    k = int(t_touch // dt)
    x_prev = integ.enter(result.log.q[k], result.log.dq[k], result.log.s[k], result.log.ds[k])
    h = run.locate_touchdown("left", x_prev, None, dt)
    assert 0.0 < h < dt and k * dt + h == pytest.approx(t_touch, abs=1e-12)
    assert abs(integ.swing_height("left", integ.step("left", x_prev, h, None).x)) < 1e-12


def test_a_landing_that_is_not_flat_or_too_early_is_scuffing_naming_the_corner(plant):
    """`ContactMonitor.check_landing`: at touchdown the sole origin is on the ground, so a pitch p puts the
    toe sin(p)·toe_x below it (p > 0) or the heel sin(-p)·|heel_x| (p < 0); within the tolerance it lands."""
    monitor = Run.create(plant, Controller(plant, ik_gait())).monitor
    d = plant.description
    toe = monitor.check_landing(1.0, 3, 1.0, 0.05)
    assert toe.reason == "scuffing" and toe.step == 3 and toe.time == 1.0
    assert f"puts the toe {np.sin(0.05) * d.toe_x * 1e3:.3g} mm below the ground" in toe.message
    heel = monitor.check_landing(1.0, 3, 1.0, -0.05)
    assert f"puts the heel {np.sin(0.05) * -d.heel_x * 1e3:.3g} mm below the ground" in heel.message
    tilt_ok = 0.9e-3 / d.toe_x  # the toe 0.9 mm down, inside the 1 mm tolerance
    assert monitor.check_landing(1.0, 3, 1.0, tilt_ok) is None
    assert monitor.check_landing(1.0, 3, 0.95, 0.0) is None
    early = monitor.check_landing(1.0, 3, 0.85, 0.0)
    assert early.reason == "scuffing" and "reached the ground early, at s = 0.8500" in early.message


class _Lowered:
    """A grid sample with the swing sole `drop` [m] lower than the plant puts it."""

    def __init__(self, out, drop: float):
        self._out, self.sole_z = out, out.sole_z - drop

    def __getattr__(self, name):
        return getattr(self._out, name)


def _bumped_run(plant, controller, route: str, s_bump: float, depth: float, width: float = 2e-3) -> Run:
    """A run whose swing sole is lowered by depth (1 - ((s - s_bump) / width)²) where that is positive
    (a smooth bump of ground under the foot, seen by every sample, RK4 sub-step and search alike)."""
    run = Run.create(plant, controller, SimulationSettings(route=route))
    integ, si = run.integrator, run.integrator.S_INDEX
    advance, swing_pose, swing_height = integ.advance, integ.swing_pose, integ.swing_height

    def drop(x) -> float:
        return depth * max(0.0, 1.0 - ((float(x[si]) - s_bump) / width) ** 2)

    integ.advance = lambda side, x, *args, **kw: _Lowered(advance(side, x, *args, **kw), drop(x))
    integ.swing_pose = lambda side, x: (lambda p: (p[0], p[1] - drop(x), p[2]))(swing_pose(side, x))
    integ.swing_height = lambda side, x: swing_height(side, x) - drop(x)
    return run


@pytest.mark.parametrize("route", ROUTES)
def test_a_swing_foot_that_grazes_the_ground_between_two_samples_is_scuffing_located_there(plant, route):
    """A parabolic bump of ground 4e-3 wide in s (under 3 grid steps), centred between two grid samples
    of the early swing, reaching 1.5 mm above the swing foot's lowest point there: no sample sees the
    foot more than 1 mm below the ground (the bump's sides), the search between them finds the 1.5 mm
    and the time where s is at the bump; 0.5 mm above instead, within the tolerance, it walks on."""
    controller = Controller(plant, load_gait(DEFAULT_GAIT))
    start = initial_state_on_path(controller.gait, sdot=analyse(plant, controller.gait).sdot_after_impact)
    plain = simulate(plant, controller, start, steps=1, route=route)
    log, d = plain.log, plant.description
    k = int(np.searchsorted(log.s, 0.1))
    s_bump = 0.5 * (log.s[k] + log.s[k + 1])
    lowest = min(log.swing_pose[k, 1] - np.sin(log.swing_pose[k, 2]) * x for x in (d.heel_x, d.toe_x))
    assert lowest > 0.01  # the foot is well clear of the ground there
    grazed = _bumped_run(plant, controller, route, s_bump, lowest + 1.5e-3).walk(start, 1)
    f = _failure(grazed, "scuffing")
    assert "between two samples (grazing)" in f.message and log.t[k] < f.time < log.t[k + 1]
    depth_mm = float(f.message.split("swing foot ")[1].split(" mm")[0])
    assert 1.2 < depth_mm < 1.6
    assert grazed.log.t[-1] in (log.t[k + 1], log.t[k + 2])  # found at the sample after the lowest one
    assert _bumped_run(plant, controller, route, s_bump, lowest + 0.5e-3).walk(start, 1).status == "walking"


@pytest.mark.parametrize("route", ROUTES)
def test_a_non_finite_state_after_an_rk4_step_ends_the_run_and_keeps_the_log(plant, controller, route):
    """An RK4 step that leaves the finite numbers (made so by the integrator reporting it) ends the run as
    "non_finite" at the end of that step, with every sample up to it logged."""
    run = Run.create(plant, controller, SimulationSettings(route=route))
    advance, calls = run.integrator.advance, []

    class Overflowed:
        def __init__(self, out):
            self._out = out
            self.finite = False
            self.x = np.full_like(out.x, np.nan)

        def __getattr__(self, name):
            return getattr(self._out, name)

    def failing_advance(*args, **kwargs):
        calls.append(1)
        out = advance(*args, **kwargs)
        return Overflowed(out) if len(calls) == 40 else out

    run.integrator.advance = failing_advance
    result = run.walk(initial_state_on_path(controller.gait, sdot=1.5), steps=1)
    f = _failure(result, "non_finite")
    assert "after the RK4 step from t = 0.039000 s" in f.message and f.time == pytest.approx(0.040)
    assert len(result.log) == 40 and result.log.t[-1] == pytest.approx(0.039)


def test_a_non_finite_state_after_an_impact_ends_the_run_after_that_step(plant, controller, monkeypatch):
    """An impact whose post-impact velocity is not finite: the step is recorded, then the run stops."""
    import dataclasses

    import zmp_pathfollow.simulate as sim

    def overflowing(real):
        def overflowing_impact(*args, **kwargs):
            return dataclasses.replace(real(*args, **kwargs), dq=np.full(6, np.inf))
        return overflowing_impact

    for name in ("impact", "native_impact"):  # the reference route's and the native route's
        monkeypatch.setattr(sim, name, overflowing(getattr(sim, name)))
    result = simulate(plant, controller, initial_state_on_path(controller.gait, sdot=1.5), steps=3)
    f = _failure(result, "non_finite")
    assert f.message == "non-finite state after the impact" and f.step == 0 and len(result.steps) == 1
    assert f.time == pytest.approx(result.steps[0].duration)


@pytest.mark.parametrize("route", ROUTES)
def test_a_singular_law_inside_a_sample_or_a_step_is_a_control_error_on_both_routes(plant, route):
    """The touchdown search calls `sample` and `step` outside the loop's `advance`: a singular eq. 28 there
    is the same `ControlError` (s and the denominator), not the extension's `Singular`; held commands
    (sampled data) do not evaluate the law."""
    q = ik_gait().path(0.3)[0]
    still = Controller(plant, Gait(coefficients=np.column_stack((np.zeros(6), q)), zmp_start=0.0, zmp_end=0.0))
    integ = Run.create(plant, still, SimulationSettings(route=route)).integrator
    x = integ.enter(q, np.zeros(6), 0.3, 1.0)
    for call in (lambda: integ.sample("left", x, None), lambda: integ.step("left", x, 1e-3, None)):
        with pytest.raises(ControlError) as info:
            call()
        assert info.value.s == 0.3 and "denominator" in str(info.value)
    tau = plant.support("left", q, np.zeros(6)).h  # holds the robot still: any finite command will do
    native_tau = tau if route == "reference" else integ.roles_tau(tau)
    assert integ.step("left", x, 1e-3, (native_tau, 0.0)).finite


def test_without_the_extension_the_reference_route_walks_and_says_so_once():
    """A package without its C++ extension (as on a machine with no compiler; here forced by the
    environment variable) imports, walks on the reference route with one notice line for two runs, and
    refuses an explicit native route with one line naming the extension."""
    import os
    import subprocess
    import sys
    code = """
import numpy as np
from zmp_pathfollow import Biped, Controller, native
from zmp_pathfollow.errors import DependencyError
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.simulate import initial_state_on_path, simulate
assert not native.AVAILABLE
b, g = Biped(), load_gait(DEFAULT_GAIT)
init = initial_state_on_path(g, sdot=0.85, s=0.9)
for _ in range(2):
    r = simulate(b, Controller(b, g), init, steps=1)
    assert r.status == "walking", r.failure
try:
    simulate(b, Controller(b, g), init, steps=1, route="native")
except DependencyError as exc:
    print(exc)
"""
    env = dict(os.environ, ZMP_PATHFOLLOW_NATIVE="0")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == [
        "zmp_pathfollow: the C++ extension is not built; simulating on the numpy reference route (about 10x slower)"]
    assert p.stdout.count("\n") == 1 and "zmp_pathfollow._stepper" in p.stdout and "route='reference'" in p.stdout


def test_settings_and_keyword_settings_together_are_refused_naming_both(plant, controller):
    init = initial_state_on_path(controller.gait, sdot=1.5)
    with pytest.raises(OptionError, match=r"settings: given both in settings and as keywords \(dt, mu\)"):
        simulate(plant, controller, init, steps=1, dt=5e-4, mu=0.5, settings=SimulationSettings())


@needs_native
def test_both_routes_count_the_same_right_hand_sides():
    """`rhs_evaluations` counts the same work on both routes (4 per grid step, 1 per touchdown sample,
    4 per re-integration of the touchdown search, each recomputing its first stage)."""
    plant, gait = Biped(), load_gait(DEFAULT_GAIT)
    init = initial_state_on_path(gait, sdot=1.6)
    ref, fast = (simulate(plant, Controller(plant, gait), init, steps=2, route=route)
                 for route in ("reference", "native"))
    assert ref.rhs_evaluations == fast.rhs_evaluations > 4 * len(ref.log)


@pytest.mark.parametrize("route", ROUTES)
def test_a_gait_given_in_on_step_drives_the_next_step(plant, route):
    """`on_step` may hand the controller another gait: the next step follows it exactly as a walk
    started from the same post-impact state with that gait does."""
    first, second = ik_gait(), ik_gait(zmp_start=-0.03, zmp_end=0.08)
    ctrl = Controller(plant, first)

    def swap(record):
        ctrl.gait = second

    init = initial_state_on_path(first, sdot=1.5)
    swapped = simulate(plant, ctrl, init, steps=2, on_step=swap, route=route)
    imp = swapped.steps[0].impact
    again = simulate(plant, Controller(plant, second),
                     InitialState(imp.new_side, imp.q, imp.dq, 0.0, imp.sdot, imp.stance_x), steps=1, route=route)
    assert swapped.status == again.status == "walking"
    assert swapped.steps[1].duration == pytest.approx(again.steps[0].duration, abs=1e-12)
    assert swapped.steps[1].sdot_before_impact == pytest.approx(again.steps[0].sdot_before_impact, abs=1e-12)
    assert swapped.steps[1].max_zmp_error == pytest.approx(again.steps[0].max_zmp_error, abs=1e-13)
