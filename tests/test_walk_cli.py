"""`python -m scripts.walk` (the `zmp-walk` command, `zmp_pathfollow.cli.walk`) end to end: a short walk
writes the JSON report, the figures and the HTML; every bad input ends with one line naming the problem
and exit status 2, without a traceback. Also the thin `python -m scripts.bench` wrapper's help."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers_cli import assert_refused
from test_viz import colour_masks

from zmp_pathfollow import simulate, walk
from zmp_pathfollow.cli import walk as walk_cli
from zmp_pathfollow.gait import DEFAULT_GAIT, Gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.viz import find_chromium, screenshot

ROOT = Path(__file__).resolve().parents[1]
STEPS = 2


def run_cli(*args: str, timeout: float = 240.0, module: str = "scripts.walk") -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_bad_input(proc: subprocess.CompletedProcess, *words: str) -> None:
    """A command run as a process and refused (`assert_refused`)."""
    assert_refused(proc.returncode, proc.stderr, *words)


@pytest.fixture(scope="module")
def gait_dict() -> dict:
    """A well-formed gait file's content (any valid path: it is refused before it is walked)."""
    coefficients = np.zeros((6, 3))
    coefficients[:, 1] = 0.1
    return Gait(coefficients=coefficients, zmp_start=-0.02, zmp_end=0.12).to_dict()


# -- bad input ----------------------------------------------------------------------------------------
def test_missing_gait_file_is_named(tmp_path):
    missing = tmp_path / "nope.json"
    assert_bad_input(run_cli("--gait", str(missing)), str(missing), "not found")


def test_malformed_gait_file_is_named_with_the_parse_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "zmp-pathfollow-gait/1", ')
    assert_bad_input(run_cli("--gait", str(bad)), str(bad), "not valid JSON")


def test_gait_whose_zmp_leaves_the_sole_is_refused(tmp_path, gait_dict):
    off = dict(gait_dict, zmp_path={"start": -0.02, "end": 0.35})
    path = tmp_path / "off_sole.json"
    path.write_text(json.dumps(off))
    assert_bad_input(run_cli("--gait", str(path)), str(path), "zmp_path.end", "leaves the sole")


def test_well_formed_gait_without_a_periodic_motion_is_refused(tmp_path):
    standing = Gait(coefficients=np.zeros((6, 2)), zmp_start=0.0, zmp_end=0.05)  # q_d(s) = 0: no step
    path = tmp_path / "standing.json"
    path.write_text(json.dumps(standing.to_dict()))
    assert_bad_input(run_cli("--gait", str(path)), str(path), "no periodic walking motion", "--sdot0")


def test_missing_urdf_is_named(tmp_path):
    missing = tmp_path / "robot.urdf"
    assert_bad_input(run_cli("--urdf", str(missing)), str(missing))


def test_a_directory_given_as_urdf_is_called_a_directory(tmp_path):
    proc = run_cli("--urdf", str(tmp_path))
    assert_bad_input(proc, str(tmp_path), "directory")
    assert "not found" not in proc.stderr


def test_malformed_urdf_is_named(tmp_path):
    bad = tmp_path / "robot.urdf"
    bad.write_text("<robot name='x'><link name='torso'>")
    assert_bad_input(run_cli("--urdf", str(bad)), str(bad))


@pytest.mark.parametrize("option, value, words", [
    ("--steps", "0", "positive"), ("--steps", "-3", "positive"),
    ("--dt", "0", "[1e-05, 0.02] s"), ("--dt", "-1e-3", "[1e-05, 0.02] s"),
])
def test_non_positive_steps_or_dt_are_refused(option, value, words):
    assert_bad_input(run_cli(f"{option}={value}"), option, words)


@pytest.mark.parametrize("args", [("--sdot0", "1e308"), ("--sdot0", "60"), ("--sdot0", "6", "--dt", "0.01")])
def test_a_start_too_fast_for_the_time_step_is_refused(args):
    """ṡ0 dt > 0.05: a step would be crossed in fewer than 20 integration steps (at 1e308, the state overflows)."""
    proc = run_cli(*args)
    assert_bad_input(proc, "--sdot0", "fewer than 20 integration steps")
    assert "Warning" not in proc.stderr


def test_unwritable_outputs_are_refused_before_walking(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert_bad_input(run_cli("--json", str(tmp_path / "no_dir" / "r.json")), "--json", "does not exist")
    assert_bad_input(run_cli("--html", str(tmp_path)), "--html", "is a directory")
    assert_bad_input(run_cli("--plots", str(blocker / "figs")), "--plots", str(blocker))


def test_unparsable_option_values_get_the_same_one_line_error():
    assert_bad_input(run_cli("--steps", "two"), "--steps", "invalid int value")


def test_the_command_module_returns_the_exit_status_and_prints_one_error_line(capsys):
    """`zmp-walk` is `zmp_pathfollow.cli.walk:main`: it returns the status instead of exiting, and the
    `python -m scripts.walk` wrapper (above) only changes the name in the usage line."""
    assert walk_cli.main(["--steps", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --steps: must be a positive integer, got 0"]
    assert walk_cli.parser().format_usage().startswith("usage: zmp-walk ")
    with pytest.raises(SystemExit) as exit_:
        walk_cli.main(["--steps", "two"])
    assert exit_.value.code == 2


def test_bench_help_calls_its_numbers_timings_not_figures():
    proc = run_cli("--help", module="scripts.bench")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: python -m scripts.bench ")
    assert "figure" not in proc.stdout.lower()
    assert "runs per timing" in proc.stdout


# -- walks --------------------------------------------------------------------------------------------
REQUIRED_STEP_KEYS = {"index", "stance_side", "duration", "length", "sdot_before_impact", "sdot_after_impact",
                      "max_zmp_error", "min_normal_force", "max_friction_ratio", "impact_admissible"}
REQUIRED_ORBIT_KEYS = {"sdot_before_impact", "eigenvalue", "step_duration", "step_length", "speed"}
FIGURES = {"fig3_ground_reaction", "fig5_joint_path", "fig6_zmp", "fig7_phase_plane", "joint_torques",
           "tracking_errors"}
WALK_GAIT = DEFAULT_GAIT


@pytest.fixture(scope="module")
def short_walk(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("walk")
    proc = run_cli("--gait", str(WALK_GAIT), "--steps", str(STEPS), "--json", str(out / "report.json"),
                   "--plots", str(out / "figs"), "--html", str(out / "walk.html"))
    return proc, out


def test_short_walk_writes_the_report_with_every_required_key(short_walk):
    proc, out = short_walk
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "walking" and report["failure"] is None
    assert report["gait"] == str(WALK_GAIT)
    assert len(report["steps"]) == STEPS
    for k, step in enumerate(report["steps"]):
        assert REQUIRED_STEP_KEYS <= set(step)
        assert step["index"] == k and step["stance_side"] == ("left", "right")[k % 2]
        assert step["impact_admissible"] is True
        assert step["duration"] > 0 and step["length"] > 0 and step["min_normal_force"] > 0
        assert 0 < step["sdot_after_impact"] < step["sdot_before_impact"]
        assert step["max_zmp_error"] < 1e-9  # exact model: the ZMP sits on l_d(s) to round-off
    orbit = report["orbit"]
    assert REQUIRED_ORBIT_KEYS <= set(orbit)
    assert 0.0 <= orbit["eigenvalue"] < 1.0
    # the step length is the path's geometry: every simulated landing is at the analytic orbit's
    assert [step["length"] for step in report["steps"]] == pytest.approx([orbit["step_length"]] * STEPS, abs=1e-6)
    # the walk obeys the analytic return map: ṡ⁻ of step 1 predicted from step 0
    s0, s1 = (step["sdot_before_impact"] for step in report["steps"][:2])
    w1 = orbit["eigenvalue"] * s0 ** 2 + (1 - orbit["eigenvalue"]) * orbit["sdot_before_impact"] ** 2
    assert s1 == pytest.approx(math.sqrt(w1), rel=1e-3)
    # and converges towards the fixed point from the perturbed start
    assert abs(s1 - orbit["sdot_before_impact"]) < abs(s0 - orbit["sdot_before_impact"])


def test_reported_orbit_speed_is_the_speed_of_a_simulated_step_on_that_orbit(short_walk, biped, default_setup):
    """The JSON's analytic speed (T from the integral of ds/ṡ over the zero dynamics) against the clock of
    the simulator: one step started on the path at the report's ṡ⁺, timed from its start to touchdown."""
    report = json.loads((short_walk[1] / "report.json").read_text())
    orbit = report["orbit"]
    gait, _, controller = default_setup
    start = simulate.initial_state_on_path(gait, "left", sdot=orbit["sdot_after_impact"])
    result = simulate.simulate(Biped(), controller, start, steps=1)
    assert result.status == "walking", result.failure
    step = result.steps[0]
    assert step.duration == pytest.approx(orbit["step_duration"], rel=1e-6)
    assert step.length / step.duration == pytest.approx(orbit["speed"], rel=1e-6)
    assert step.sdot_before_impact == pytest.approx(orbit["sdot_before_impact"], rel=1e-5)


def test_short_walk_prints_progress_and_the_summary(short_walk):
    proc, _ = short_walk
    progress = [line for line in proc.stderr.splitlines() if line.startswith("step ")]
    assert len(progress) == STEPS
    for word in ("status: walking", "speed:", "step length:", "period:", "sdot before impact", "lambda",
                 "max ZMP error", "min normal force"):
        assert word in proc.stdout


def test_short_walk_writes_the_figures_and_an_offline_animation_chromium_renders(short_walk):
    _, out = short_walk
    written = {p.stem: p for p in (out / "figs").glob("*.png")}
    assert FIGURES <= set(written)
    assert all(p.stat().st_size > 10_000 for p in written.values())
    html = (out / "walk.html").read_text()
    assert len(html) > 100_000 and f"{WALK_GAIT.name}, {STEPS} steps, walking" in html
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)  # nothing fetched: works offline
    chromium = find_chromium()
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is not installed (CI installs the Debian package 'chromium')")
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    png = screenshot(out / "walk.html", out / "walk.png", chromium=chromium, budget_ms=2500)
    blue, orange = colour_masks(png)
    assert blue.sum() > 300 and orange.sum() > 300, (blue.sum(), orange.sum())


def test_a_fall_exits_1_and_keeps_the_report_and_figures(tmp_path):
    # far too slow a start: the robot cannot get over its stance foot and falls back
    proc = run_cli("--gait", str(WALK_GAIT), "--steps", "2", "--sdot0", "0.05", "--quiet",
                   "--json", str(tmp_path / "r.json"), "--plots", str(tmp_path / "figs"))
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "fell" in proc.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "fell"
    assert set(report["failure"]) >= {"reason", "message", "time", "step"}
    assert report["failure"]["reason"] == "fell_back" and report["failure"]["step"] == 0
    # every figure, the return map too: it says that no step reached an impact
    assert FIGURES | {"return_map"} <= {p.stem for p in (tmp_path / "figs").glob("*.png")}


def test_outputs_a_walk_too_short_to_draw_are_named_with_the_reason(tmp_path):
    """A walk that logged no sample: no figure or animation can be drawn, and each asked-for output says
    so instead of being silently absent."""
    outcome = SimpleNamespace(result=SimpleNamespace(log=SimpleNamespace(t=np.zeros(0)), steps=()))
    options = walk.WalkOptions(plots_dir=tmp_path / "figs", html_path=tmp_path / "walk.html")
    written = walk.write_outputs(outcome, options)
    assert written.figures == () and written.html is None
    assert len(written.skipped) == 2
    assert written.skipped[0].startswith("--plots: ") and "0 sample" in written.skipped[0]
    assert written.skipped[1].startswith("--html: ") and str(tmp_path / "walk.html") in written.skipped[1]
    assert not (tmp_path / "walk.html").exists()


def test_live_viewer_prints_its_url_and_replays(tmp_path):
    proc = run_cli("--gait", str(WALK_GAIT), "--steps", "1", "--quiet", "--viz")
    assert proc.returncode == 0, proc.stderr
    assert "meshcat viewer: http://127.0.0.1:" in proc.stderr
    # without a terminal it replays once and stops: the last line must not promise more
    assert "replayed" in proc.stderr and "the viewer has stopped" in proc.stderr.splitlines()[-1]
    assert "play it again" not in proc.stderr


# -- the start ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def default_setup(biped):
    from zmp_pathfollow.analysis import analyse
    from zmp_pathfollow.controller import Controller
    from zmp_pathfollow.gait import load_gait

    gait = load_gait(DEFAULT_GAIT, biped.description)
    return gait, analyse(biped, gait), Controller(biped, gait)


def test_swing_foot_rests_on_the_ground_at_both_ends_of_the_path(biped, default_setup):
    """Heel and toe heights of the swing sole (`model.heel_toe_heights`): zero at s = 0 and s = 1, where
    the gait file's double support puts both soles flat on the ground, and above it mid-step."""
    gait = default_setup[0]
    for s in (0.0, 1.0):
        assert walk._swing_foot_heights(biped, "left", gait.path(s)[0]) == pytest.approx([0.0, 0.0], abs=1e-12)
    assert np.all(walk._swing_foot_heights(biped, "left", gait.path(0.5)[0]) > 0.01)


def test_the_walk_integrates_with_the_simulators_time_step():
    """One constant, one place: the default --dt is the simulator's object itself, not a copy."""
    assert walk.DEFAULT_DT is simulate.DEFAULT_DT
    assert walk.WalkOptions().dt is simulate.DEFAULT_DT
    assert walk_cli.parser().parse_args([]).dt is simulate.DEFAULT_DT


def test_start_is_off_the_path_by_the_error_asked_with_the_swing_foot_clear(biped, default_setup):
    gait, orbit, controller = default_setup
    error = walk.initial_joint_error(controller, "left", 0.03, orbit.sdot_after_impact)
    assert np.abs(error) == pytest.approx(np.full(6, 0.03))
    q0 = gait.path(0.0)[0]
    on_path = walk._swing_foot_heights(biped, "left", q0)
    assert np.min(walk._swing_foot_heights(biped, "left", q0 - error)) >= np.min(on_path) - 1e-12
    assert np.all(walk.initial_joint_error(controller, "left", 0.0, 1.0) == 0.0)


def test_default_start_keeps_half_the_orbit_margins_on_every_step_to_the_orbit(biped, default_setup):
    gait, orbit, _ = default_setup
    sdot0 = walk.default_sdot0(biped, gait, orbit, mu=walk.DEFAULT_MU)
    assert sdot0 != pytest.approx(orbit.sdot_after_impact, rel=0.02)  # visibly off the orbit
    ref = walk.step_margins(biped, gait, orbit, orbit.sdot_after_impact)
    # the constraints are affine in w = sdot², so every start between the default and the orbit's
    # (where the return map takes the walk) keeps the margins too
    for sdot in np.linspace(sdot0, orbit.sdot_after_impact, 4):
        m = walk.step_margins(biped, gait, orbit, float(sdot))
        assert m.w_min >= 0.5 * ref.w_min - 1e-9 and m.normal_force_min >= 0.5 * ref.normal_force_min - 1e-9
        assert m.friction_max <= walk.DEFAULT_MU - 0.5 * (walk.DEFAULT_MU - ref.friction_max) + 1e-9


def test_analytic_first_step_check_agrees_with_the_simulator(biped, default_setup):
    """Two routes to the same step: the zero dynamics' closed-form w(s) and the simulated closed loop."""
    from zmp_pathfollow.simulate import initial_state_on_path, simulate

    gait, orbit, controller = default_setup
    grid = orbit.sdot_after_impact * (1.0 + np.arange(-0.1, 3.0, 0.05))
    margins = [walk.step_margins(biped, gait, orbit, float(s)) for s in grid]
    fine = next(s for s, m in zip(grid, margins, strict=True)
                if m.friction_max < 0.9 * walk.DEFAULT_MU and m.w_min > 0.5)
    predicted = walk.step_margins(biped, gait, orbit, float(fine))
    result = simulate(Biped(), controller, initial_state_on_path(gait, "left", sdot=float(fine)), steps=1)
    assert result.status == "walking", result.failure
    record = result.steps[0]
    assert record.max_friction_ratio == pytest.approx(predicted.friction_max, rel=5e-3, abs=1e-3)
    assert record.min_normal_force == pytest.approx(predicted.normal_force_min, rel=5e-3)
    # too fast: the analytic step needs more friction than there is (or a pulling ground, R_z < 0)
    slipping = next(s for s, m in zip(grid, margins, strict=True) if m.friction_max > 1.1 * walk.DEFAULT_MU)
    result = simulate(Biped(), controller, initial_state_on_path(gait, "left", sdot=float(slipping)), steps=1)
    assert result.status == "fell" and result.failure.reason in ("slip", "foot_lift"), result.failure


def test_control_rate_runs_the_sampled_data_controller(tmp_path):
    """Torques held between 500 Hz samples: the ZMP leaves l_d(s) by far more than round-off, and still
    stays on the sole; a rate whose period is not a multiple of dt is refused."""
    proc = run_cli("--steps", "1", "--quiet", "--control-rate", "500", "--json", str(tmp_path / "r.json"))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["settings"]["control_rate"] == 500.0
    assert 1e-6 < report["steps"][0]["max_zmp_error"] < 0.01
    assert_bad_input(run_cli("--control-rate", "300"), "--control-rate", "multiple of dt")


@pytest.mark.parametrize("rate", ["1", "1e-6"])
def test_a_control_rate_slower_than_one_control_per_step_is_refused(rate):
    """The orbit's step lasts 0.952 s: one control per second or per 11 days would hold a single
    command over a whole step (1e-6 Hz passed the multiple-of-dt check before)."""
    assert_bad_input(run_cli("--control-rate", rate, "--steps", "1"), "--control-rate",
                     "longer than the gait's step (0.9519 s)", "at least one control per step")


def test_a_push_is_applied_recorded_in_the_json_and_said(tmp_path):
    """`--push 0:0.5:6`: the report's `disturbances` holds the push as it happened, with the state before
    it, the jump and the ground's impulse, equal to `disturbance.push_jump` at that state."""
    from zmp_pathfollow.disturbance import push_jump
    out = tmp_path / "push.json"
    proc = run_cli("--steps", "2", "--push", "0:0.5:6", "--json", str(out))
    assert proc.returncode in (0, 1), proc.stderr
    assert "push in step 0 at s = 0.5000" in proc.stderr
    (d,) = json.loads(out.read_text())["disturbances"]
    assert (d["kind"], d["step"], d["impulse"], d["stance_side"]) == ("push", 0, [6.0, 0.0], "left")
    assert d["s"] == pytest.approx(0.5, abs=1e-12) and d["time"] > 0.0
    dq_jump, ground = push_jump(Biped(), "left", np.array(d["q"]), np.array(d["dq"]), (6.0, 0.0))
    np.testing.assert_allclose(d["dq_jump"], dq_jump, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d["ground_impulse"], ground, rtol=0, atol=1e-12)


@pytest.mark.parametrize("push, words", [
    ("1:0.5", ("--push", "expected K:S:PX[:PZ]")),
    ("x:0.5:3", ("--push", "integer step")),
    ("1:1.5:3", ("--push", "must lie in [0, 1]")),
    ("9:0.5:3", ("--push", "step 9 is beyond the walk's 4 steps")),
])
def test_a_push_that_cannot_happen_is_one_line_with_exit_status_2(push, words):
    assert_bad_input(run_cli("--steps", "4", "--push", push), *words)


def test_a_force_and_a_finite_push_are_applied_recorded_in_the_json_and_said(tmp_path):
    """`--force 0.2:0.05:40:-10` and `--push 1:0.5:4:-8 --push-duration 0.02`: one record each, where
    they began, with the force over its duration (the push's P / duration) and no velocity jump."""
    out = tmp_path / "force.json"
    proc = run_cli("--steps", "2", "--force", "0.2:0.05:40:-10", "--push", "1:0.5:4:-8", "--push-duration", "0.02",
                   "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "force F = (+40, -10) N for 0.05 s, starting in step 0" in proc.stderr
    assert "push of P = (+4, -8) N s as F = (+200, -400) N for 0.02 s, starting in step 1 at s = 0.5000" in proc.stderr
    force, push = json.loads(out.read_text())["disturbances"]
    assert (force["kind"], force["step"], force["time"], force["force"], force["duration"]) == (
        "force", 0, 0.2, [40.0, -10.0], 0.05)
    assert force["impulse"] is None and force["dq_jump"] is None and force["ground_impulse"] is None
    assert (push["kind"], push["step"], push["impulse"], push["duration"]) == ("push", 1, [4.0, -8.0], 0.02)
    assert push["force"] == pytest.approx([200.0, -400.0]) and push["s"] == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("args, words", [
    (["--force", "0.2:0.05"], ("--force", "expected T0:DURATION:FX[:FZ]")),
    (["--force", "0.2:x:3"], ("--force", "expected numbers")),
    (["--force", "0.2:0:3"], ("--force", "duration must be at least 1e-06 s")),
    (["--force=-1:0.1:3"], ("--force", "start time must be >= 0")),
    (["--push", "0:0.5:3", "--push-duration", "-0.01"], ("--push-duration", "at least 1e-06 s")),
    (["--push", "0:0.5:3", "--push-duration", "1e-320"], ("--push-duration", "at least 1e-06 s")),
    (["--push-duration", "0.01"], ("--push-duration", "none is given")),
])
def test_a_force_or_push_duration_that_cannot_be_is_one_line_with_exit_status_2(args, words):
    assert_bad_input(run_cli("--steps", "1", *args), *words)


def test_the_plant_urdf_is_the_simulated_robot_and_the_report_says_so(tmp_path):
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    plant = perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", mass_scale=1.1)], tmp_path / "plant.urdf")
    out = tmp_path / "w.json"
    proc = run_cli("--steps", "1", "--quiet", "--plant-urdf", str(plant), "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    assert report["settings"]["plant_urdf"] == str(plant) and report["urdf"] == str(DEFAULT_URDF)
    assert report["steps"][0]["max_zmp_error"] > 1e-4  # the controller's model is not the plant
    assert_bad_input(run_cli("--plant-urdf", str(tmp_path / "none.urdf")), "none.urdf", "URDF file not found")


def test_measurement_noise_and_delay_from_the_command_line_reproduce_by_seed(tmp_path):
    reports = []
    for i, seed in enumerate(("4", "4", "5")):
        out = tmp_path / f"n{i}.json"
        proc = run_cli("--steps", "1", "--quiet", "--control-rate", "500", "--noise-q", "1e-3", "--noise-dq", "1e-2",
                       "--delay", "1", "--seed", seed, "--json", str(out))
        assert proc.returncode == 0, proc.stderr
        reports.append(json.loads(out.read_text()))
    s = reports[0]["settings"]
    assert (s["noise_q"], s["noise_dq"], s["seed"], s["delay"]) == (1e-3, 1e-2, 4, 1)
    assert reports[0]["steps"] == reports[1]["steps"] != reports[2]["steps"]


@pytest.mark.parametrize("args, words", [
    (["--noise-q", "1e-3"], ("--noise-q", "give --control-rate")),
    (["--delay", "2"], ("--delay", "give --control-rate")),
    (["--control-rate", "500", "--noise-dq", "-1"], ("--noise-dq", "standard deviation >= 0")),
    (["--control-rate", "500", "--delay", "-1"], ("--delay", "control periods >= 0")),
])
def test_noise_or_delay_that_cannot_act_is_one_line_with_exit_status_2(args, words):
    assert_bad_input(run_cli("--steps", "1", *args), *words)


def test_a_torque_limit_is_reported_per_step_and_in_the_summary(tmp_path):
    """The default start asks up to 116 N m: 110 N m clips it and the walk goes on; 100 N m lets the ZMP
    off the sole (the fall is the finding, and its samples are counted too)."""
    out = tmp_path / "t.json"
    proc = run_cli("--steps", "1", "--quiet", "--torque-limit", "110", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    assert report["settings"]["torque_limit"] == 110.0
    assert report["steps"][0]["max_abs_torque"] == pytest.approx(110.0, rel=1e-12)
    assert report["summary"]["saturated_samples"] == report["steps"][0]["saturated_samples"] > 0
    for limit, words in (("-3", "positive torque in N m or 'urdf'"), ("abc", "expected a torque in N m")):
        assert_bad_input(run_cli("--torque-limit", limit), "--torque-limit", words)


def test_the_walk_in_mujoco_reports_the_foot_and_the_centre_of_pressure(tmp_path):
    """`--engine mujoco`: the same report, with each step's stance-foot pitch and slip, CoP error beyond
    the touchdown transient and double support; the rigid simulator's disturbances are refused."""
    pytest.importorskip("mujoco", exc_type=ImportError)
    out = tmp_path / "mj.json"
    proc = run_cli("--engine", "mujoco", "--steps", "2", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    steps = json.loads(out.read_text())["steps"]
    assert len(steps) == 2 and "max |CoP err|" in proc.stderr and "max CoP error beyond" in proc.stdout
    for st in steps:
        assert 0.0 <= st["max_foot_pitch"] < 5e-3 and 0.0 <= st["max_foot_slip"] < 1e-3
        assert st["max_cop_error"] is not None and st["double_support_time"] > 0.0
    assert steps[1]["max_cop_error"] < 2e-3
    rigid = tmp_path / "rigid.json"
    assert run_cli("--steps", "1", "--quiet", "--json", str(rigid)).returncode == 0
    assert json.loads(rigid.read_text())["steps"][0]["max_foot_pitch"] is None
    assert_bad_input(run_cli("--engine", "mujoco", "--push", "0:0.5:3"), "--engine", "does not take --push")
    assert_bad_input(run_cli("--sdot-estimate", "impact_factor"), "--sdot-estimate", "give --engine mujoco")
    # MuJoCo steps at 0.5 ms: 2 kHz is a whole number of its steps, 1.5 kHz is not
    assert run_cli("--engine", "mujoco", "--control-rate", "2000", "--steps", "1", "--quiet").returncode == 0
    assert_bad_input(run_cli("--engine", "mujoco", "--control-rate", "1500"), "--control-rate", "MuJoCo's step")


def test_a_rotation_gait_walks_with_its_heel_rising_and_says_so(tmp_path):
    """The shipped rotation gait: each step reports when the heel rose, how far the foot turned and the
    toe's reaction; the foot-rotation figure is drawn; what the rotation cannot take yet is refused."""
    gait = str(ROOT / "zmp_pathfollow" / "data" / "rotation_gait.json")
    out, plots = tmp_path / "r.json", tmp_path / "plots"
    proc = run_cli("--gait", gait, "--steps", "2", "--json", str(out), "--plots", str(plots))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("heel up at t = ") == 2
    report = json.loads(out.read_text())
    for st in report["steps"]:
        assert st["t_start"] < st["rotation_start_time"] < st["t_start"] + st["duration"]
        assert st["max_foot_rotation"] == pytest.approx(0.1, abs=1e-3)  # θ_d(1) = 0.1 rad at the landing
        assert 0.0 < st["min_toe_force"] and 0.0 < st["max_toe_friction_ratio"] < 0.7
        assert st["impact_admissible"]
    assert (plots / "foot_rotation.png").stat().st_size > 0
    flat = tmp_path / "flat.json"
    assert run_cli("--steps", "1", "--quiet", "--json", str(flat)).returncode == 0
    assert json.loads(flat.read_text())["steps"][0]["rotation_start_time"] is None
    assert_bad_input(run_cli("--gait", gait, "--target-speed", "0.5"), "--target-speed", "has a foot rotation")
    assert_bad_input(run_cli("--gait", gait, "--engine", "mujoco"), "--engine", "flat-foot gaits only")


def test_the_speed_regulator_and_the_measured_corrections_run_in_mujoco(tmp_path):
    """`--engine mujoco --target-speed` with the measured wrench and the joint observer: each step says its
    target and ZMP path; the corrections are refused without MuJoCo."""
    pytest.importorskip("mujoco", exc_type=ImportError)
    out = tmp_path / "mj.json"
    proc = run_cli("--engine", "mujoco", "--steps", "3", "--target-speed", "0.42", "--sdot-estimate", "impact_factor",
                   "--row-correction", "wrench", "--observer-time", "0.3", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    assert [st["target_speed"] for st in report["steps"]] == [0.42] * 3
    assert all(st["zmp_start"] is not None and st["zmp_end"] is not None for st in report["steps"])
    assert report["settings"]["row_correction"] == "wrench" and report["settings"]["observer_time"] == 0.3
    assert_bad_input(run_cli("--row-correction", "wrench"), "--row-correction", "give --engine mujoco")
    assert_bad_input(run_cli("--engine", "mujoco", "--observer-time", "-1"), "--observer-time", ">= 0")


def test_the_controllers_model_adapted_in_mujoco_is_reported_with_its_torso(tmp_path):
    """`--adapt-after 1` on the shipped plant: the torso fitted to MuJoCo's measurements is the model's
    own (the plant is the model), said in one line and written as `adaptation`; refused without MuJoCo
    or beyond the walk."""
    pytest.importorskip("mujoco", exc_type=ImportError)
    out = tmp_path / "ad.json"
    proc = run_cli("--engine", "mujoco", "--steps", "2", "--adapt-after", "1", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "adaptation at step 1 from" in proc.stderr
    ad = json.loads(out.read_text())["adaptation"]
    assert ad["step"] == 1 and ad["adapted"] and ad["samples"] > 100
    assert ad["mass"] == pytest.approx(ad["model_mass"], rel=1e-8)
    np.testing.assert_allclose(ad["com"], ad["model_com"], atol=1e-8)
    assert_bad_input(run_cli("--adapt-after", "1"), "--adapt-after", "give --engine mujoco")
    assert_bad_input(run_cli("--engine", "mujoco", "--steps", "2", "--adapt-after", "2"), "--adapt-after", "beyond")


def test_the_settling_step_on_an_adapted_model_reports_the_path_it_walked(tmp_path):
    """Regulated in MuJoCo with the torso 20 % heavier, `--adapt-after 2`: step 2 settles on the adapted
    model's own path (no regulator decision); its JSON row gives that path and the target, not the gait
    file's path, and no prediction."""
    pytest.importorskip("mujoco", exc_type=ImportError)
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    plant = perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", 1.2)], tmp_path / "heavy.urdf")
    out = tmp_path / "settle.json"
    proc = run_cli("--engine", "mujoco", "--plant-urdf", str(plant), "--steps", "3", "--target-speed", "0.42",
                   "--sdot-estimate", "impact_factor", "--adapt-after", "2", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "settling on the adapted model" in proc.stderr
    settle = json.loads(out.read_text())["steps"][2]
    assert settle["target_speed"] == 0.42 and settle["predicted_sdot_before_impact"] is None
    assert settle["zmp_end"] != pytest.approx(0.08, abs=1e-3)  # the gait file's l_d(1)
