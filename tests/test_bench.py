"""python -m scripts.bench: the timings the benchmark promises are all there, taken on the walks they name;
bad input is a one-line error with exit status 2 before any timing. (No timing is asserted: speed is
measured by the benchmark script, not by tests.)"""
from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

from zmp_pathfollow import bench, native
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.cli import bench as cli
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.model import Biped

ROOT = Path(__file__).resolve().parents[1]
ISSUE_KEYS = {"rtf_continuous", "rtf_sampled", "us_per_step_continuous", "us_per_step_sampled",
              "pinocchio_floor_us_per_step", "mujoco_us_per_step", "mujoco_ratio", "return_map_ms", "design_s",
              "poincare_step_ms", "cases_per_s_1", "cases_per_s_2", "mujoco_walk_us_per_step", "mujoco_walk_rtf",
              "floor_ratio_continuous", "floor_ratio_sampled", "batch_speedup_2", "machine", "versions"}


@pytest.fixture(scope="module")
def quick() -> bench.BenchResult:
    pytest.importorskip("mujoco", exc_type=ImportError)
    if not native.AVAILABLE:
        pytest.skip("the benchmark times the native route: the C++ extension is not built")
    return bench.run_benchmark(repeats=1, with_design=False, steps=1, with_throughput=False, paired_rounds=3)


def test_json_has_the_issues_keys_from_walks_on_the_orbit(quick, tmp_path):
    path = tmp_path / "bench.json"
    bench.write_json(quick, path)
    out = json.loads(path.read_text())
    assert ISSUE_KEYS <= set(out)
    for key in ISSUE_KEYS - {"machine", "versions", "design_s", "cases_per_s_1", "cases_per_s_2"}:
        assert math.isfinite(out[key]) and out[key] > 0.0, key
    assert out["design_s"] is None and out["speed_design_s"] is None and out["design_status"] == "skipped"
    assert out["cases_per_s_1"] is None and out["cases_per_s_2"] is None  # skipped here: timed in test_robustness
    assert out["mujoco_walk_rtf"] == quick.mujoco_walk.rtf and quick.mujoco_walk.status == "walking"
    c, s = quick.continuous, quick.sampled
    # the gap to the Pinocchio-in-C++ floor measured in the same run (issue 16 asks for <= 1.3): per round,
    # a walk's µs per step over the floor timed right after it, and the median of the rounds
    f = quick.floor
    for walk, floors, key in ((c, f.rounds_continuous, "floor_ratio_continuous"),
                              (s, f.rounds_sampled, "floor_ratio_sampled")):
        assert len(floors) == len(walk.samples) >= 3
        per_step = [w / (walk.simulated_time / bench.DT) * 1e6 for w in walk.samples]
        ratios = sorted(w / fl for w, fl in zip(per_step, floors, strict=True))
        assert out[key] == pytest.approx(ratios[len(ratios) // 2], rel=1e-12) and out[key] > 0.0
    assert c.status == s.status == "walking" and c.steps == s.steps == 1
    # the timed walks are the gait's periodic orbit (they start on it): one step lasts the analytic period
    orbit = analyse(Biped(), load_gait(DEFAULT_GAIT))
    assert c.simulated_time == pytest.approx(orbit.step_duration, rel=1e-6)
    # ...and the 1 kHz zero-order hold shifts it slightly (its ZMP error is ~1e-4 m, not round-off)
    assert s.simulated_time == pytest.approx(orbit.step_duration, rel=2e-3) and s.simulated_time != c.simulated_time
    # the JSON carries the measured objects' numbers under the issue's names
    assert out["rtf_continuous"] == c.real_time_factor and out["us_per_step_sampled"] == s.us_per_step
    assert out["mujoco_us_per_step"] == quick.mujoco_rk4.us_per_step and quick.mujoco_rk4.integrator == "RK4"
    assert quick.mujoco_euler.integrator == "Euler"
    f = quick.floor
    # every per-call figure was measured (a missing one would be 0 or NaN)
    assert all(math.isfinite(v) and v > 0.0 for v in (f.crba, f.nonlinear_effects, f.aba, f.frame_placement,
                                                      f.native_crba, f.native_nonlinear_effects, f.native_aba,
                                                      f.native_frame_placement))
    for b in (quick.breakdown_continuous, quick.breakdown_sampled):
        # every part was measured, and one extension call per sample costs more than the loop's walk (about
        # twice); parts timed apart differ by less than timing noise on a busy machine, so no order of
        # them is asserted (docs/bench.txt)
        assert 0.0 < b.controller and 0.0 < b.native_loop and 0.0 < b.measured < b.per_sample
    assert quick.breakdown_sampled.dynamics > 0.0  # held, the plant is solved at every stage
    batch = quick.batch
    ratios = sorted(a / b for a, b in zip(batch.samples_1, batch.samples_n, strict=True))
    assert out["batch_speedup_2"] == batch.speedup == ratios[len(ratios) // 2] > 0.0  # an odd count: the middle one
    assert batch.wall_1 == statistics.median(batch.samples_1) and batch.wall_n == statistics.median(batch.samples_n)
    assert (batch.walks, batch.steps, batch.threads) == (bench.BATCH_WALKS, 1, 2) and len(batch.samples_1) >= 3
    # what the threads lose, split into the CPU ratio and the occupancy, each the median of the rounds' own:
    # a round's CPU time is the walks' and cannot exceed what its threads had (the clocks are read around the
    # walls, microseconds apart)
    rounds = list(zip(batch.samples_1, batch.samples_n, batch.cpu_1, batch.cpu_n, strict=True))
    for w_1, w_n, c_1, c_n in rounds:
        assert 0.0 < c_1 <= w_1 + 1e-4 and 0.0 < c_n <= 2 * w_n + 1e-4
    assert out["batch_cpu_ratio_2"] == batch.cpu_ratio == sorted(c_n / c_1 for _, _, c_1, c_n in rounds)[1]
    assert out["batch_occupancy_2"] == batch.occupancy == sorted(c_n / (2 * w_n) for _, w_n, _, c_n in rounds)[1]
    assert out["batch"]["cpu_ratio"] == batch.cpu_ratio and out["batch"]["cpu_n"] == list(batch.cpu_n)
    assert out["versions"]["pin"] != "not installed"
    assert out["machine"]["logical_cpus"] >= 1


def test_table_names_every_figure(quick):
    table = quick.table()
    for label in ("real-time factor", "us per control step", "Pinocchio floor from Python", "Pinocchio floor in C++",
                  "gap to it",
                  "MuJoCo RK4", "MuJoCo Euler", "controller", "plant dynamics", "native loop per grid sample",
                  "floor_ratio_*", "batch_speedup_2", "batch_cpu_ratio_2", "batch_occupancy_2",
                  "one extension call per sample", "return map", "gait design",
                  "Poincare",
                  "versions: "):
        assert label in table, label


@pytest.mark.parametrize("argv, message", [
    (["--repeats", "0"], "must be >= 1"),
    (["--steps", "x"], "is not an integer"),
    (["--bogus"], "unrecognized arguments"),
    (["--json", "/nonexistent-folder/bench.json"], "does not exist"),
    (["--gait", "/nonexistent-gait.json", "--no-design"], "gait file not found"),
])
def test_bad_input_is_a_one_line_error_with_status_2(argv, message):
    proc = subprocess.run([sys.executable, "-m", "scripts.bench", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], proc.stderr
    assert proc.stdout == ""


def test_parser_defaults_are_the_issues_benchmark():
    args = cli.parser().parse_args([])
    assert args.steps == 10 and args.repeats >= 3 and not args.no_design and args.json is None


def test_missing_mujoco_is_a_one_line_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # makes `import mujoco` raise ImportError
    with pytest.raises(OptionError, match=r"zmp_pathfollow\[bench\]"):
        bench.run_benchmark(repeats=1, with_design=False, steps=1, with_throughput=False)


def test_a_gait_without_a_periodic_orbit_is_a_one_line_error(tmp_path):
    gait = json.loads(DEFAULT_GAIT.read_text())
    gait["zmp_path"] = {"start": 0.2, "end": 0.2}  # on the sole, but no periodic motion exists
    path = tmp_path / "no_orbit.json"
    path.write_text(json.dumps(gait))
    proc = subprocess.run([sys.executable, "-m", "scripts.bench", "--gait", str(path), "--no-design",
                           "--repeats", "1", "--steps", "1"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no stable periodic orbit" in lines[0] and str(path) in lines[0], proc.stderr


def test_the_impact_and_push_timings_are_taken_on_walks_that_walk():
    """The flat impact timed both ways at a real touchdown, and the pushed walk walks its steps with
    every push applied (the benchmark's quick run skips the pushes: it walks 1 step)."""
    if not native.AVAILABLE:
        pytest.skip("the benchmark times the native route: the C++ extension is not built")
    plant, gait = Biped(), load_gait(DEFAULT_GAIT)
    from zmp_pathfollow.controller import Controller
    controller = Controller(Biped(), gait)
    sdot = analyse(plant, gait).sdot_after_impact
    native_us, python_us = bench.impact_us(plant, controller, gait, sdot, repeats=1)
    assert 0.0 < native_us and 0.0 < python_us
    steps = max(bench.PUSH_STEPS) + 1
    timing = bench.push_timing(plant, controller, gait, sdot, repeats=1, steps=steps)
    assert timing.pushes == len(bench.PUSH_STEPS) and math.isfinite(timing.push_ms)
    for walk in (timing.pushed, timing.undisturbed):
        assert walk.status == "walking" and walk.steps == steps and walk.us_per_step > 0.0
    walk = bench._walk(plant, controller, gait, sdot, None, steps, pushes=bench.pushes(steps))()
    assert [d.push.step for d in walk.disturbances] == list(bench.PUSH_STEPS)  # each push applied, in its step


@pytest.mark.parametrize("option", ["repeats", "design_repeats", "steps", "paired_rounds"])
def test_a_count_below_one_is_refused_naming_its_option(option):
    with pytest.raises(OptionError, match="must be >= 1") as raised:
        bench.run_benchmark(**{option: 0}, with_design=False, with_throughput=False)
    assert raised.value.option == option
