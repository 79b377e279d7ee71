"""Forces on the torso over a time window, felt by the plant only: the generalized force and the ground
wrench against the floating model (round-off), a forced walk against an independent integration of the
same force, a finite push converging to the impulsive one as it shortens, both routes alike, the
contact judged where a force starts between samples, and bad forces refused."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers_native import ROUTES, needs_native
from scipy.integrate import solve_ivp

from zmp_pathfollow import Biped, Controller, native
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.disturbance import Force, ForceRecord, Push, push_jump, torso_com_jacobian
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.simulate import Run, SimulationSettings, initial_state_on_path, simulate

#: A push the foot can take whether impulsive or spread (its ground impulse presses: Λ_z = +7.4 N·s).
PRESSING = (4.0, -8.0)


@pytest.fixture(scope="module")
def orbit_sdot(gait):
    return analyse(Biped(), gait).sdot_after_impact


@pytest.fixture(scope="module")
def start(gait, orbit_sdot):
    return initial_state_on_path(gait, sdot=orbit_sdot)


def _state(gait, rng):
    s = rng.uniform(0.1, 0.9)
    qd, dqd, _ = gait.path(s)
    return qd + rng.normal(size=6) * 0.02, dqd * rng.uniform(1.0, 2.0) + rng.normal(size=6) * 0.1, s


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_generalized_force_is_the_torso_com_jacobians_transpose(biped, gait, rng, side):
    """`StanceModel.torso_force` (the stance model's torso CoM frame) against J_tᵀ F with J_t = J_t,f T
    from the floating model (`torso_com_jacobian`), and the extension's `generalized_force` against
    the stance model's, both to round-off."""
    st = biped.stance_model(side)
    for _ in range(3):
        q, dq, _ = _state(gait, rng)
        F = tuple(rng.normal(size=2) * 50.0)
        g, _ = st.torso_force(q, F)
        fs = biped.floating_state(side, q, dq)
        np.testing.assert_allclose(g, (torso_com_jacobian(biped, fs.q_f) @ fs.T).T @ np.array(F), rtol=0, atol=1e-12)
        if native.AVAILABLE:
            c = Controller(biped, gait)
            stepper = native.stepper([c.native(s).law for s in ("left", "right")], biped,
                                     [c.native(s).model for s in ("left", "right")])
            stepper.set_force(*F)
            x = native.native_state(q, dq, 0.5, 1.0)
            q9 = np.zeros(9)
            q9[3:] = x[native.Y0:native.Y0 + 6]
            np.testing.assert_allclose(stepper.generalized_force(0 if side == "left" else 1, x),
                                       st.native_torso_force(q9, F), rtol=0, atol=1e-12)


@pytest.mark.parametrize("route", ROUTES)
def test_a_force_moves_the_joints_and_the_ground_as_the_floating_base_problem_says(biped, gait, rng, route):
    """At one state and a held τ, a force F changes q̈ by M⁻¹ J_tᵀ F and the ground wrench by the base
    rows of the floating model, Λ of `push_jump` with P = F (linear in F, drift unchanged): the
    sample's wrench to round-off, and q̈ by central differences of the RK4 map (O(h²))."""
    q, dq, s = _state(gait, rng)
    F = (35.0, -12.0)
    dq_rate, d_wrench = push_jump(biped, "left", q, dq, F)
    c = Controller(biped, gait)
    run = Run.create(biped, c, SimulationSettings(route=route))
    integ = run.integrator
    x = integ.enter(q, dq, s, 1.2)
    hold = integ.command("left", x)
    h = 1e-5

    def rate_change() -> np.ndarray:  # (q̇(h) - q̇(-h)) / 2h = q̈ + O(h²) along the held command's RK4 map
        ahead, behind = (integ.roles(integ.step("left", x, step, hold).x)[1] for step in (h, -h))
        return (ahead - behind) / (2 * h)

    free, free_rate, free_law = integ.sample("left", x, hold), rate_change(), integ.sample("left", x, None)
    integ.set_force(F)
    forced, forced_rate, forced_law = integ.sample("left", x, hold), rate_change(), integ.sample("left", x, None)
    integ.set_force((0.0, 0.0))
    np.testing.assert_allclose(np.subtract((forced.f_x, forced.f_z, forced.m_y), (free.f_x, free.f_z, free.m_y)),
                               d_wrench, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(forced_law.tau, free_law.tau)  # the law, evaluated at x, does not feel it
    np.testing.assert_allclose(forced_rate - free_rate, dq_rate, rtol=0, atol=2e-7)  # O(h²): 8.8e-8 measured


def _independent_rhs(biped: Biped, controller: Controller, force: np.ndarray):
    """ẋ of the closed loop with F on the torso CoM, from `Biped.support` and the floating model's
    torso Jacobian J_t,f T (not the stance model's torso frame that the simulator uses)."""
    def rhs(_t, y):
        q, dq, s, ds = y[:6], y[6:12], y[12], y[13]
        tau, sddot = controller.command("left", q, dq, s, ds)
        support = biped.support("left", q, dq)
        fs = biped.floating_state("left", q, dq)
        jt = torso_com_jacobian(biped, fs.q_f) @ fs.T
        return np.r_[dq, np.linalg.solve(support.M, tau - support.h + jt.T @ force), ds, sddot]
    return rhs


def test_a_forced_walk_follows_an_independent_integration_of_the_same_force(biped, gait, orbit_sdot):
    """From s = 0.3 a force (30, -20) N starts and ends between grid samples; DOP853 at 1e-12 over the
    three smooth pieces (before, during, after) of the independent dynamics gives the state at 60 ms.
    The simulator is within its RK4 error there (measured 3.3e-5 at 1 ms, 1.3e-6 at 0.5 ms, against
    8.5e-6 and 1.5e-6 without a force: the closed loop's ψ is not smooth at e = 0), and closer by more
    than 4x when dt halves (measured 25x; a force switched at the grid instead would give 2x)."""
    c = Controller(biped, gait)
    start = initial_state_on_path(gait, sdot=1.1 * orbit_sdot, s=0.3)
    t0, duration, end, F = 0.0123, 0.0305, 0.06, np.array([30.0, -20.0])
    y = np.r_[start.q, start.dq, start.s, start.ds]
    for a, b, f in ((0.0, t0, 0.0 * F), (t0, t0 + duration, F), (t0 + duration, end, 0.0 * F)):
        y = solve_ivp(_independent_rhs(biped, c, f), (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    errors = []
    for dt in (1e-3, 5e-4):
        result = simulate(biped, c, start, steps=1, dt=dt, forces=(Force(t0, duration, tuple(F)),))
        k = int(np.flatnonzero(np.isclose(result.log.t, end, rtol=0, atol=1e-12))[0])
        x = np.r_[result.log.q[k], result.log.dq[k], result.log.s[k], result.log.ds[k]]
        errors.append(float(np.max(np.abs(x - y))))
    assert errors[0] < 1e-4 and errors[1] < 5e-6
    assert errors[0] / errors[1] > 4.0


def test_a_finite_push_converges_to_the_impulsive_push_as_its_duration_shrinks(biped, gait, start):
    """P spread over D as P / D: the step's ṡ⁻ differs from the impulsive push's by O(D), halving with D
    (measured ratios 2.006-2.010 for D = 8 ... 0.5 ms)."""
    c = Controller(biped, gait)
    impulsive = simulate(biped, c, start, steps=2, pushes=(Push(1, 0.5, PRESSING),))
    assert impulsive.status == "walking"
    gaps = []
    for duration in (4e-3, 2e-3, 1e-3):
        spread = simulate(biped, c, start, steps=2, pushes=(Push(1, 0.5, PRESSING, duration=duration),))
        assert spread.status == "walking"
        gaps.append(spread.sdot_before_impact[-1] - impulsive.sdot_before_impact[-1])
    assert abs(gaps[-1]) < 2e-4
    for longer, shorter in zip(gaps, gaps[1:], strict=False):
        assert 1.9 < longer / shorter < 2.1


def test_a_finite_push_is_recorded_where_s_crosses_its_s_and_a_force_where_it_starts(biped, gait, start):
    c = Controller(biped, gait)
    force = Force(0.2003, 0.05, (40.0, -10.0))
    result = simulate(biped, c, start, steps=3, forces=(force,),
                      pushes=(Push(1, 0.5, PRESSING, duration=0.02),))
    assert result.status == "walking"
    first, second = result.disturbances
    assert isinstance(first, ForceRecord) and first.kind == "force" and first.source == force
    assert first.time == 0.2003 and first.step == 0 and first.force == (40.0, -10.0)
    k = int(np.searchsorted(result.log.t, first.time))  # the state there lies between the grid's neighbours
    assert result.log.s[k - 1] < first.s < result.log.s[k]
    assert second.kind == "push" and second.step == 1 and second.s == pytest.approx(0.5, abs=1e-12)
    assert second.force == pytest.approx((200.0, -400.0)) and second.duration == pytest.approx(0.02)


@needs_native
@pytest.mark.parametrize("control_rate", [None, 500.0])
def test_both_routes_walk_the_same_forced_walk(gait, start, control_rate):
    runs = [simulate(Biped(), Controller(Biped(), gait), start, steps=3, route=route, control_rate=control_rate,
                     forces=(Force(0.4003, 0.3, (25.0, -15.0)),),  # across the first impact
                     pushes=(Push(2, 0.3, PRESSING, duration=0.0137),)) for route in ("native", "reference")]
    fast, ref = runs
    assert fast.status == ref.status == "walking"
    assert [r.time for r in fast.disturbances] == pytest.approx([r.time for r in ref.disturbances], abs=1e-13)
    np.testing.assert_allclose(fast.log.q, ref.log.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.log.reaction, ref.log.reaction, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fast.sdot_before_impact, ref.sdot_before_impact, rtol=0, atol=1e-9)
    assert fast.rhs_evaluations == ref.rhs_evaluations


@pytest.mark.parametrize("route", ROUTES)
def test_a_force_across_an_impact_acts_on_both_stance_legs(gait, start, route):
    c = Controller(Biped(), gait)
    plain = simulate(Biped(), c, start, steps=2, route=route)
    t_impact = plain.steps[0].duration
    before = simulate(Biped(), c, start, steps=2, route=route, forces=(Force(0.3, t_impact - 0.3, (30.0, 0.0)),))
    across = simulate(Biped(), c, start, steps=2, route=route, forces=(Force(0.3, t_impact - 0.2, (30.0, 0.0)),))
    assert before.steps[0].sdot_before_impact == across.steps[0].sdot_before_impact
    assert before.steps[1].sdot_before_impact != across.steps[1].sdot_before_impact


@pytest.mark.parametrize("route", ROUTES)
def test_a_push_shorter_than_a_grid_step_is_judged_where_it_starts(gait, start, route):
    """A forward push of 10 N·s over 0.1 ms pulls the foot up with 100 kN (its impulsive form asks
    Λ_z < 0 of the ground): between two samples, the contact check at its start finds R_z < 0."""
    result = simulate(Biped(), Controller(Biped(), gait), start, steps=2, route=route,
                      pushes=(Push(1, 0.5, (10.0, 0.0), duration=1e-4),))
    assert result.status == "fell" and result.failure.reason == "foot_lift"
    assert result.failure.time == result.disturbances[0].time and result.log.t[-1] == result.failure.time


@pytest.mark.parametrize("kwargs, message", [
    (dict(t0=-0.1, duration=0.1, force=(1.0, 0.0)), "start time must be >= 0"),
    (dict(t0=0.1, duration=0.0, force=(1.0, 0.0)), "duration must be at least 1e-06 s"),
    (dict(t0=0.1, duration=1e-320, force=(1.0, 0.0)), "duration must be at least 1e-06 s"),
    (dict(t0=0.1, duration=0.1, force=(np.nan, 0.0)), "(F_x, F_z) in N, finite"),
    (dict(t0=0.1, duration=0.1, force=(1.0,)), "(F_x, F_z) in N, finite"),
])
def test_a_force_that_cannot_be_is_refused_naming_what(kwargs, message):
    with pytest.raises(OptionError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Force(**kwargs)


def test_a_push_with_a_negative_duration_and_forces_that_are_not_forces_are_refused():
    for duration in (-1e-3, 1e-320):  # 1e-320 s would fall inside the simulator's edge tolerance, lost
        with pytest.raises(OptionError, match=r"duration must be 0 \(impulsive\) or at least 1e-06 s"):
            Push(1, 0.5, (1.0, 0.0), duration=duration)
    with pytest.raises(OptionError, match="disturbance.Force"):
        SimulationSettings(forces=((0.1, 0.1, (1.0, 0.0)),))


@pytest.mark.parametrize("route", ROUTES)
def test_what_starts_after_the_touchdown_in_its_grid_step_belongs_to_the_next_step(biped, gait, start, route):
    """A force starting between the touchdown and the next grid sample acts from the next step on (it is
    recorded there, on the new stance foot), and a push at s = 1, which the touchdown (at s = 1 - 3e-8)
    comes before, never happens: neither is judged on the old stance foot."""
    c = Controller(biped, gait)
    plain = simulate(biped, c, start, steps=2, route=route)
    touchdown = plain.steps[0].duration
    grid_end = math.ceil(touchdown / 1e-3) * 1e-3
    force = Force(touchdown + 0.3 * (grid_end - touchdown), 0.05, (20.0, 0.0))
    result = simulate(biped, c, start, steps=2, route=route, forces=(force,))
    assert result.status == "walking"  # the step is split at the force's start: the touchdown's search differs
    assert result.steps[0].sdot_before_impact == pytest.approx(plain.steps[0].sdot_before_impact, abs=1e-13)
    (record,) = result.disturbances
    assert record.step == 1 and record.stance_side == "right" and 0.0 < record.s < 1e-3
    strong = simulate(biped, c, start, steps=2, route=route, forces=(dataclasses.replace(force, force=(3000.0, 0.0)),))
    assert len(strong.steps) >= 1 and (strong.failure is None or strong.failure.step == 1)
    late = simulate(biped, c, start, steps=2, route=route, pushes=(Push(0, 1.0, (5.0, 0.0)),))
    assert late.disturbances == ()
    np.testing.assert_array_equal(late.log.q, plain.log.q)
