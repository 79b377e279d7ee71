"""The extension's own pieces of a step that the Python loop used to do: the touchdown search (Brent's
method on the RK4 map, `_stepper.Stepper.locate_touchdown`) against scipy's brentq on the same map and
against the reference route's `brent_root`,
and the plant taking the law's commanded ÿ where that is exact (`exact_cancellation`) against its
Cholesky solve."""
from __future__ import annotations

import numpy as np
import pytest
from helpers_gait import ik_gait
from helpers_native import needs_native
from scipy.optimize import brentq

from zmp_pathfollow import native
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import TOUCHDOWN_XTOL, NativeIntegrator, brent_root, initial_state_on_path, simulate

pytestmark = needs_native

DT = 1e-3
RTOL = 4 * np.finfo(float).eps


def _before_touchdown(biped: Biped, control_rate: float | None):
    """The native state at the last grid sample before the first touchdown of a walk of the IK gait,
    the command held over that grid step (None: the continuous law), and the integrator."""
    gait = ik_gait()
    ctrl = Controller(Biped(), gait)
    result = simulate(biped, ctrl, initial_state_on_path(gait, sdot=1.5), steps=1, control_rate=control_rate)
    assert result.status == "walking"
    log, integ = result.log, NativeIntegrator(biped, ctrl)
    k = np.flatnonzero(log.step == 0)[-2]  # the sample before the touchdown row
    x = integ.enter(log.q[k], log.dq[k], log.s[k], log.ds[k])
    hold = None
    if control_rate is not None:
        tau, sddot = integ.command("left", x)
        hold = (tau, sddot)
    return integ, x, hold


@pytest.mark.parametrize("control_rate", [None, 1000.0])
def test_the_extensions_touchdown_root_is_brentq_on_the_same_rk4_map(biped, control_rate):
    """Brent's method in C++ and scipy's brentq stop within 2 tol = xtol + rtol h of the same root of
    h -> z(RK4(x, h)): the two agree to 2e-14 s, and the sole is at the ground there to |ż| 2e-14."""
    integ, x, hold = _before_touchdown(biped, control_rate)

    def height(h: float) -> float:
        return integ.swing_height("left", integ.step("left", x, h, hold).x)

    assert height(0.0) > 0.0 > height(DT)  # the touchdown is inside this grid step
    h_native = integ.locate_touchdown("left", x, hold, DT)
    h_scipy = brentq(height, 0.0, DT, xtol=TOUCHDOWN_XTOL, rtol=RTOL, maxiter=200)
    # the reference route's Brent is the extension's statement for statement: the same root, to the bit
    assert brent_root(height, 0.0, DT)[0] == h_native
    assert 0.0 < h_native < DT
    assert abs(h_native - h_scipy) <= 2 * (TOUCHDOWN_XTOL + RTOL * DT)
    sole_speed = abs(height(h_native + 1e-6) - height(h_native - 1e-6)) / 2e-6
    assert abs(height(h_native)) <= sole_speed * 2 * (TOUCHDOWN_XTOL + RTOL * DT)


def test_the_touchdown_search_returns_the_ends_of_the_step_as_the_python_search_does(biped):
    """At the ground already: h = 0; still above it at the step's end: h = h_max (the grid's z <= 0 and
    the search's re-integration may differ in round-off); each counted in the integrator's evaluations."""
    integ, x, _ = _before_touchdown(biped, None)
    before = integ.evaluations
    assert integ.locate_touchdown("left", x, None, 1e-5) == 1e-5  # 10 µs on: still in the air
    assert integ.evaluations == before + 4
    landed = integ.step("left", x, DT, None).x
    assert integ.swing_height("left", landed) <= 0.0
    assert integ.locate_touchdown("left", landed, None, DT) == 0.0


def _advance_both_ways(stepper, x: np.ndarray, mode: int):
    outs = []
    for exact in (True, False):
        stepper.exact_cancellation = exact
        outs.append(stepper.advance(0, x, DT, mode))
    stepper.exact_cancellation = True
    return outs


def test_exact_cancellation_is_the_cholesky_solve_to_round_off_and_only_where_it_is_exact(biped, rng):
    """A plant that shares the law's terms takes ÿ = y_d' s̈ + v, the law's command (M_y⁻¹ (τ - h_y) with
    τ = M_y ÿ_c + h_y): the RK4 step and the wrench equal the Cholesky route's to round-off under the
    continuous law. A control instant (held command), a force on the torso and a clipped torque keep
    the plant's own solve: there the two settings give the same bits."""
    gait = ik_gait()
    integ = NativeIntegrator(biped, Controller(biped, gait))
    stepper = integ.stepper
    assert stepper.shared and stepper.exact_cancellation
    qd, dqd, _ = gait.path(0.4)
    x = native.native_state(qd + rng.normal(size=6) * 0.03, dqd * 1.3 + rng.normal(size=6) * 0.3, 0.4, 1.3)
    fast, solved = _advance_both_ways(stepper, x, native.CONTINUOUS)
    np.testing.assert_allclose(fast.x, solved.x, rtol=0, atol=1e-15)
    np.testing.assert_allclose((fast.f_x, fast.f_z, fast.m_y), (solved.f_x, solved.f_z, solved.m_y), rtol=1e-13)
    held = _advance_both_ways(stepper, x, native.CONTROL_AND_HOLD)
    np.testing.assert_array_equal(held[0].x, held[1].x)
    stepper.set_force(30.0, -10.0)
    forced = _advance_both_ways(stepper, x, native.CONTINUOUS)
    stepper.set_force(0.0, 0.0)
    np.testing.assert_array_equal(forced[0].x, forced[1].x)
    assert not np.array_equal(forced[0].x, fast.x)
    for i in range(2):
        stepper.set_torque_limit(i, np.full(6, 5.0))
    clipped = _advance_both_ways(stepper, x, native.CONTINUOUS)
    assert clipped[0].saturated
    np.testing.assert_array_equal(clipped[0].x, clipped[1].x)


def test_a_walk_with_exact_cancellation_is_the_walk_with_the_cholesky_solve_to_round_off(biped):
    """Two steps from 0.05 rad knee errors, the impact between: the state agrees to 1e-12 and the
    finite-time feedback's amplified round-off in τ stays below 1e-6 N·m (as between the routes)."""
    from zmp_pathfollow.simulate import Run, SimulationSettings
    gait = ik_gait()
    init = initial_state_on_path(gait, sdot=1.5, joint_error=np.array([0.0, 0.05, 0.0, 0.0, 0.05, 0.0]))
    results = []
    for exact in (True, False):
        run = Run.create(biped, Controller(Biped(), gait), SimulationSettings())
        run.integrator.stepper.exact_cancellation = exact
        results.append(run.walk(init, 2))
    fast, solved = results
    assert fast.status == solved.status == "walking" and len(fast.log) == len(solved.log)
    for name, atol in (("q", 1e-12), ("s", 1e-12), ("dq", 1e-9), ("ds", 1e-9), ("tau", 1e-6), ("reaction", 1e-6)):
        np.testing.assert_allclose(getattr(fast.log, name), getattr(solved.log, name), rtol=0, atol=atol,
                                   err_msg=name)
    assert not np.array_equal(fast.log.q, solved.log.q)  # the setting took effect
    for a, b in zip(fast.steps, solved.steps, strict=True):
        assert a.duration == pytest.approx(b.duration, abs=1e-13)
        assert a.max_zmp_error < 1e-12 and b.max_zmp_error < 1e-12


def test_the_regulated_walk_learns_from_every_sample_of_the_native_loop():
    """The speed regulator corrects its predictions from each step's logged (s, ṡ) (`LogRecorder.
    step_path`): with the native loop's samples in blocks and with one extension call per sample, the
    walk regulated to 0.42 then 0.5 m/s chooses the same ZMP paths and walks the same steps, bit for
    bit, and learns the same correction, which on the controller's own model is the integrator's
    error (below 1e-4 s⁻²; from the touchdown sample alone it was 1.9 s⁻²)."""
    from zmp_pathfollow.analysis import analyse
    from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
    from zmp_pathfollow.simulate import SimulationSettings
    from zmp_pathfollow.speed import SpeedRegulator, simulate_regulated, zmp_family, zmp_line
    gait = load_gait(DEFAULT_GAIT)
    family = zmp_family(Biped(), gait)
    line = zmp_line(family)
    start = initial_state_on_path(gait, sdot=analyse(Biped(), gait).sdot_after_impact)
    runs = []
    for loop in (True, False):
        regulator = SpeedRegulator(family, line, ((0, 0.42), (2, 0.5)))
        result = simulate_regulated(Biped(), Controller(Biped(), gait), start, 6, regulator,
                                    SimulationSettings(native_loop=loop))
        runs.append((result, regulator))
    (fast, reg_fast), (slow, reg_slow) = runs
    assert fast.status == slow.status == "walking"
    assert [(d.zmp_start, d.zmp_end) for d in reg_fast.decisions] == [(d.zmp_start, d.zmp_end)
                                                                      for d in reg_slow.decisions]
    assert [r.sdot_before_impact for r in fast.steps] == [r.sdot_before_impact for r in slow.steps]
    np.testing.assert_array_equal(fast.log.q, slow.log.q)
    np.testing.assert_array_equal(reg_fast.correction, reg_slow.correction)
    assert np.max(np.abs(reg_fast.correction)) < 1e-4  # the model is the plant's: the integrator's error
    for st, d in zip(fast.steps, reg_fast.decisions, strict=True):
        assert st.sdot_before_impact == pytest.approx(d.predicted_sdot_before_impact, abs=1e-5)


@pytest.mark.parametrize("f, root", [(lambda h: np.cos(h) - h, 0.7390851332151607),
                                     (lambda h: h ** 3 - 2.0, 2.0 ** (1 / 3)),
                                     (lambda h: np.exp(h) - 10.0, np.log(10.0))])
def test_brent_root_finds_roots_to_its_tolerance_in_fewer_evaluations_than_bisection(f, root):
    """Brent's method brackets the root to (xtol + rtol |b|) / 2 as brentq does, superlinearly: far fewer
    evaluations than the 60 bisections of [0, 3] to 1e-14."""
    h, evaluations = brent_root(f, 0.0, 3.0)
    assert abs(h - root) <= TOUCHDOWN_XTOL + RTOL * abs(root)
    assert evaluations < 20
    with pytest.raises(ValueError, match="opposite signs"):
        brent_root(f, root + 1.0, root + 2.0)


def test_a_tool_that_watches_measure_sees_every_measured_instant_with_the_loop_too(biped, monkeypatch):
    """The loop measures natively unless `Run.measure` was replaced (on the class here, as a profiler
    or a test would): then each measured control instant is Python's, the same instants as with one
    extension call per sample, and the walk is the same."""
    from zmp_pathfollow.disturbance import Delay, SensorNoise
    from zmp_pathfollow.simulate import Run, SimulationSettings
    gait = ik_gait()
    calls: list[int] = []
    measure = Run.measure

    def counted(self, side, x, measurements):
        calls.append(self.step)
        return measure(self, side, x, measurements)

    monkeypatch.setattr(Run, "measure", counted)
    counts, logs = [], []
    for loop in (True, False):
        calls.clear()
        settings = SimulationSettings(control_rate=250.0, noise=SensorNoise(1e-4, 1e-3, seed=2), delay=Delay(1),
                                      native_loop=loop)
        result = simulate(biped, Controller(Biped(), gait), initial_state_on_path(gait, sdot=1.5), steps=1,
                          settings=settings)
        assert result.status == "walking"
        counts.append(len(calls))
        logs.append(result.log.q)
    assert counts[0] == counts[1] > 100
    np.testing.assert_array_equal(logs[0], logs[1])
