"""python -m scripts.bench: the figures the issue asks for are all there and consistent with each other;
bad input is a one-line error with exit status 2 before any timing. (No timing is asserted: speed is
measured by the benchmark script, not by tests.)"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from scripts import bench as cli
from zmp_pathfollow import bench
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT

ROOT = Path(__file__).resolve().parents[1]
ISSUE_KEYS = {"rtf_continuous", "rtf_sampled", "us_per_step_continuous", "us_per_step_sampled",
              "pinocchio_floor_us_per_step", "mujoco_us_per_step", "mujoco_ratio", "return_map_ms", "design_s",
              "poincare_step_ms", "machine", "versions"}


@pytest.fixture(scope="module")
def quick() -> bench.BenchResult:
    pytest.importorskip("mujoco")
    return bench.run_benchmark(repeats=1, with_design=False, steps=1)


def test_json_has_the_issues_keys_and_consistent_figures(quick, tmp_path):
    path = tmp_path / "bench.json"
    bench.write_json(quick, path)
    out = json.loads(path.read_text())
    assert ISSUE_KEYS <= set(out)
    for key in ISSUE_KEYS - {"machine", "versions", "design_s"}:
        assert math.isfinite(out[key]) and out[key] > 0.0, key
    assert out["design_s"] is None and out["design_status"] == "skipped"
    c = quick.continuous
    assert c.status == "walking" and c.steps == 1
    # RTF and µs per step are two views of the same wall time at dt = 1 ms
    assert out["rtf_continuous"] == pytest.approx(1e6 * bench.DT / out["us_per_step_continuous"])
    assert out["rtf_sampled"] == pytest.approx(1e6 * bench.DT / out["us_per_step_sampled"])
    assert out["mujoco_ratio"] == pytest.approx(out["us_per_step_continuous"] / out["mujoco_us_per_step"])
    assert quick.mujoco_rk4.integrator == "RK4" and quick.mujoco_euler.integrator == "Euler"
    f = quick.floor
    assert out["pinocchio_floor_us_per_step"] == pytest.approx(4 * (f.crba + f.nonlinear_effects) + f.frame_placement)
    assert out["pinocchio_floor_native_us_per_step"] == pytest.approx(
        4 * (f.native_crba + f.native_nonlinear_effects) + f.native_frame_placement)
    assert f.sampled == pytest.approx(f.native_crba + f.native_nonlinear_effects + 3 * f.native_aba
                                      + f.native_frame_placement)
    # every per-call figure was measured (a missing one would be 0 or NaN)
    assert all(math.isfinite(v) and v > 0.0 for v in (f.crba, f.nonlinear_effects, f.aba, f.frame_placement,
                                                      f.native_crba, f.native_nonlinear_effects, f.native_aba,
                                                      f.native_frame_placement))
    b = quick.breakdown_continuous
    assert b.controller > 0.0 and b.dynamics > 0.0 and b.event_handling > 0.0 and b.logging > 0.0
    assert out["versions"]["pin"] != "not installed"
    assert out["machine"]["logical_cpus"] >= 1


def test_table_names_every_figure(quick):
    table = quick.table()
    for label in ("real-time factor", "us per control step", "Pinocchio floor from Python", "Pinocchio floor in C++",
                  "gap to it",
                  "MuJoCo RK4", "MuJoCo Euler", "controller", "plant dynamics", "integration",
                  "event handling", "logging", "bare Python loop", "return map", "gait design", "Poincare",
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
        bench.run_benchmark(repeats=1, with_design=False, steps=1)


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
