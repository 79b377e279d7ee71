"""Speed through the ZMP path: the family's orbits against `analyse` (round-off), the speed range, the
one-step prediction against the simulated step, the regulator deadbeat on the controller's own model,
no steady speed error on another plant, unreachable targets refused, and the command lines."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from zmp_pathfollow import Biped, Controller
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.description import DEFAULT_URDF
from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.simulate import initial_state_on_path, simulate
from zmp_pathfollow.speed import SpeedRegulator, simulate_regulated, speed_range, zmp_family, zmp_line


@pytest.fixture(scope="module")
def family(gait):
    return zmp_family(Biped(), gait)


@pytest.fixture(scope="module")
def line(family):
    return zmp_line(family)


@pytest.mark.parametrize("zmp", [(-0.04, 0.08), (-0.03, 0.05), (-0.02, 0.02), (0.0, 0.1), (0.05, -0.03)])
def test_the_familys_orbit_of_a_zmp_path_is_analyses_to_round_off(gait, family, zmp):
    """Φ, λ = δ² Φ (so δ), w*, period, speed, the smallest R_z, the friction ratio, the torque margin and
    admissibility from the l-affine parts of the joint path against `analyse` of the gait with that ZMP
    path (whose torques `test_analysis` holds to Pinocchio's inverse dynamics)."""
    other = dataclasses.replace(gait, zmp_start=zmp[0], zmp_end=zmp[1])
    a = analyse(Biped(), other)
    o = family.orbits(*zmp)
    assert o.Phi[0] == pytest.approx(a.Phi, rel=1e-12)
    assert o.eigenvalue[0] == pytest.approx(a.eigenvalue, rel=1e-12)
    assert o.admissible[0] == (not a.failed)
    if a.w_min > 0:  # an orbit: w > 0 all along the step
        assert o.w_star[0] == pytest.approx(a.w_star, rel=1e-12) and o.w_min[0] == pytest.approx(a.w_min, rel=1e-10)
        assert o.step_duration[0] == pytest.approx(a.step_duration, rel=1e-12)
        assert o.speed[0] == pytest.approx(a.speed, rel=1e-12)
        assert o.min_normal_force[0] == pytest.approx(a.min_normal_force, rel=1e-12)
        assert o.max_friction_ratio[0] == pytest.approx(a.max_friction_ratio, rel=1e-12, abs=1e-15)
        torque = next(c for c in a.conditions if c.name == "torque_limits")
        assert o.torque_margin[0] == pytest.approx(torque.value, rel=1e-12)


def test_the_speed_range_holds_only_admissible_orbits_sorted_by_speed(gait, family, line):
    """Measured on the shipped joint path: 950 of 7921 linear ZMP paths (a 2.5 mm grid within 2 cm of
    heel and toe) walk, from 0.199 to 1.222 m/s; each row's path checked by `analyse` on its own. The
    regulator's line reaches 0.153 m/s between grid points, where the speed falls steeply as w* -> 0."""
    result = speed_range(family)
    assert 0.15 < result.min < 0.25 and 1.15 < result.max < 1.3 and result.admissible > 500
    speeds = [r.speed for r in result.rows]
    assert speeds == sorted(speeds) and speeds[0] == result.min and speeds[-1] == result.max
    for row in (result.rows[0], result.rows[len(result.rows) // 2], result.rows[-1]):
        a = analyse(Biped(), dataclasses.replace(gait, zmp_start=row.zmp_start, zmp_end=row.zmp_end))
        assert not a.failed and a.speed == pytest.approx(row.speed, rel=1e-12)
    lo, hi = family.zmp_bounds
    assert all(lo <= r.zmp_start <= hi and lo <= r.zmp_end <= hi for r in result.rows)
    assert line.min_speed < result.min and line.max_speed <= result.max


@pytest.mark.parametrize("zmp_end, sdot", [(0.05, 0.85), (0.1, 0.95)])
def test_the_one_step_prediction_is_the_simulated_step_on_the_nominal_model(gait, family, zmp_end, sdot):
    """w⁻ = Φ (w₀ + I(1)) of one path from ṡ⁺ against the simulated step (touchdown by the swing sole,
    at s = 1 - 4e-8): measured 3.9e-6 at dt = 1 ms and 6e-7 at 0.5 ms, the integrator's error."""
    other = dataclasses.replace(gait, zmp_end=zmp_end)
    predicted = float(np.sqrt(family.predict(gait.zmp_start, zmp_end, sdot ** 2).w_minus[0]))
    for dt, tol in ((1e-3, 1e-5), (5e-4, 2e-6)):
        result = simulate(Biped(), Controller(Biped(), other), initial_state_on_path(other, sdot=sdot), steps=1, dt=dt)
        assert result.sdot_before_impact[0] == pytest.approx(predicted, abs=tol)


def test_regulation_is_deadbeat_on_the_controllers_own_model(gait, family, line, orbit):
    """From the orbit, 0.42 then 0.5 m/s from step 2: step 2 ends on the 0.5 orbit's ṡ⁻ and step 3
    walks at 0.5 m/s, each to the integrator's error; the regulator's predictions match every step."""
    regulator = SpeedRegulator(family, line, ((0, 0.42), (2, 0.5)))
    controller = Controller(Biped(), gait)
    result = simulate_regulated(Biped(), controller, initial_state_on_path(gait, sdot=orbit.sdot_after_impact), 5,
                                regulator)
    assert result.status == "walking" and all(d.reached for d in regulator.decisions)
    speeds = [st.length / st.duration for st in result.steps]
    assert speeds[0] == pytest.approx(0.42, rel=1e-3)  # the shipped gait's own orbit walks at 0.4200
    assert regulator.decisions[2].zmp_end != gait.zmp_end
    aimed = regulator.decisions[2].aimed_sdot_before_impact
    assert result.steps[2].sdot_before_impact == pytest.approx(aimed, abs=1e-5)
    np.testing.assert_allclose(speeds[3:], 0.5, rtol=1e-4)
    for st, d in zip(result.steps, regulator.decisions, strict=True):
        assert st.sdot_before_impact == pytest.approx(d.predicted_sdot_before_impact, abs=1e-5)
    assert controller.gait is gait  # the regulator's paths were the run's only


def test_no_steady_speed_error_remains_on_another_plant(gait, family, line, orbit, tmp_path):
    """A torso 10 % lighter walks 0.42 m/s unregulated only while it lasts (it falls in step 15 from the
    walk's default start); regulated from the orbit, the last three steps of 14 are within 0.2 %."""
    plant = Biped(perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", mass_scale=0.9)], tmp_path / "light.urdf"))
    regulator = SpeedRegulator(family, line, ((0, 0.42),))
    start = initial_state_on_path(gait, sdot=orbit.sdot_after_impact)
    result = simulate_regulated(plant, Controller(Biped(), gait), start, 14, regulator)
    assert result.status == "walking"
    speeds = np.array([st.length / st.duration for st in result.steps])
    assert abs(speeds[0] / 0.42 - 1.0) > 0.05  # the model's prediction is off on this plant
    np.testing.assert_allclose(speeds[-3:], 0.42, rtol=2e-3)


@pytest.mark.parametrize("schedule", [((0, 2.0),), ((0, 0.42), (3, 0.05))])
def test_a_target_outside_the_speed_range_is_refused_with_the_range(family, line, schedule):
    with pytest.raises(OptionError, match=r"outside the gait's speed range \[0\.15\d, 1\.22\d\] m/s"):
        SpeedRegulator(family, line, schedule)


def _walk(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scripts.walk", *args], capture_output=True, text=True, timeout=300)


def test_the_walk_reports_the_regulated_steps(tmp_path):
    out = tmp_path / "w.json"
    proc = _walk("--steps", "4", "--quiet", "--speed-schedule", "0:0.42,2:0.5", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    steps = json.loads(out.read_text())["steps"]
    assert [s["target_speed"] for s in steps] == [0.42, 0.42, 0.5, 0.5]
    assert steps[-1]["speed"] == pytest.approx(0.5, rel=1e-3)
    assert all(s["zmp_start"] is not None and s["zmp_end"] is not None for s in steps)
    plain = tmp_path / "p.json"
    assert _walk("--steps", "1", "--quiet", "--json", str(plain)).returncode == 0
    (step,) = json.loads(plain.read_text())["steps"]
    assert step["target_speed"] is None and step["zmp_end"] == pytest.approx(0.08)


@pytest.mark.parametrize("args, words", [
    (["--target-speed", "3"], ("--target-speed", "outside the gait's speed range", "m/s")),
    (["--speed-schedule", "0:0.4,1:100"], ("--speed-schedule", "outside the gait's speed range")),
    (["--target-speed", "-1"], ("--target-speed", "positive speed")),
    (["--speed-schedule", "0:0.4,x"], ("--speed-schedule", "expected K:V")),
    (["--speed-schedule", "1:0.4"], ("--speed-schedule", "from step 0")),
    (["--speed-schedule", "0:0.4,9:0.5"], ("--speed-schedule", "beyond the walk's 2 steps")),
    (["--target-speed", "0.4", "--speed-schedule", "0:0.4"], ("--speed-schedule", "not both")),
    (["--speed-schedule", "0:0.42,0:0.8"], ("--speed-schedule", "step 0 is given twice")),
    (["--speed-schedule=0:0.4,-1:0.5"], ("--speed-schedule", "must be >= 0")),
])
def test_a_speed_request_that_cannot_be_is_one_line_with_exit_status_2(args, words):
    proc = _walk("--steps", "2", *args)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and "Traceback" not in line and all(w in line for w in words), line


def test_the_analysis_prints_and_writes_the_speed_range(tmp_path):
    out = tmp_path / "a.json"
    proc = subprocess.run([sys.executable, "-m", "scripts.analyse", "--speed-range", "--json", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "speed range 0.199 to 1.222 m/s over a 2.5 mm grid" in proc.stdout and proc.stderr == ""
    record = json.loads(out.read_text())["speed_range"]
    assert record["min"] < record["max"] and set(record["rows"][0]) == {
        "speed", "zmp_start", "zmp_end", "eigenvalue", "step_duration"}
