"""Every command keeps the command-line contract on the inputs an audit found it broke: bad input is one
line `error: ...` naming the option or the file, exit status 2, no traceback, no numpy warning; an
option the request would ignore is refused, not dropped; two outputs never share a file; a walk that
fell still says so and exits 1 when an output fails after it."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers_cli import assert_refused

from zmp_pathfollow.cli import analyse as analyse_cli
from zmp_pathfollow.cli import bench as bench_cli
from zmp_pathfollow.cli import design as design_cli
from zmp_pathfollow.cli import robustness as robustness_cli
from zmp_pathfollow.cli import walk as walk_cli
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT
from zmp_pathfollow.walk import writing

#: A file no write can fill (the kernel's "disk full" device), though every check before writing passes.
FULL = "/dev/full"


@pytest.fixture(scope="module")
def still_gait(tmp_path_factory) -> Path:
    """The shipped gait with every joint's path at 0: well-formed, but it never moves (no zero dynamics,
    no impact velocity, no orbit)."""
    obj = json.loads(DEFAULT_GAIT.read_text())
    obj["joint_path"]["coefficients"] = {role: [0.0] * 5 for role in obj["joint_path"]["coefficients"]}
    path = tmp_path_factory.mktemp("gait") / "still.json"
    path.write_text(json.dumps(obj))
    return path


def refused(status: int, capsys, *words: str) -> str:
    """The one error line of a command run in this process and refused (`assert_refused`)."""
    return assert_refused(status, capsys.readouterr().err, *words)


# -- analyse -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, words", [
    (["--dt", "0.001"], ("--dt", "give --poincare")),
    (["--poincare", "--dt", "inf"], ("--dt", "[1e-05, 0.02] s")),
    (["--poincare", "--dt", "0.5"], ("--dt", "[1e-05, 0.02] s")),
    (["--json", FULL], ("--json", FULL, "No space left")),
])
def test_analyse_refuses_a_time_step_it_would_not_use_or_cannot_take_and_an_output_it_cannot_write(
        capsys, args, words):
    refused(analyse_cli.main(args), capsys, *words)


def test_analyse_of_a_gait_without_an_orbit_writes_its_json_with_nulls_and_no_warning(tmp_path, capsys, still_gait):
    out = tmp_path / "a.json"
    assert analyse_cli.main(["--gait", str(still_gait), "--json", str(out)]) == analyse_cli.EXIT_FAILS
    orbit = json.loads(out.read_text())["orbit"]
    assert orbit["eigenvalue"] is None and orbit["sdot_before_impact"] is None and not orbit["exists"]
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("option, words", [
    ("--poincare", ("--poincare", "no periodic orbit")),
    ("--speed-range", ("no linear ZMP path",)),
])
def test_analyse_names_the_gait_file_whose_orbit_an_option_needs(capsys, still_gait, option, words):
    line = refused(analyse_cli.main(["--gait", str(still_gait), option]), capsys, *words)
    assert line.startswith(f"error: {still_gait}: ")


# -- design ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, words", [
    (["--step-length", "0.4", "--out-dir", "{tmp}/d"], ("--out-dir", "--sweep")),
    (["--sweep", "0.3", "0.4", "--out", "{tmp}/g.json"], ("--out", "--out-dir")),
    (["--step-length", "0.4", "--warm-start", str(DEFAULT_GAIT), "--starts", "5"], ("--starts", "--warm-start")),
    (["--step-length", "0.4", "--out", "{tmp}/g.json", "--json", "{tmp}/g.json"], ("--json", "overwrite")),
    (["--step-length", "0.4", "--zmp-start", "0.1", "--zmp-end", "0.0"], ("--zmp-end", "behind l_d(0)")),
])
def test_design_refuses_options_it_would_ignore_or_that_contradict(tmp_path, capsys, args, words):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    refused(design_cli.main(args), capsys, *words)
    assert not (tmp_path / "d").exists(), "a refused request creates no directory"


def test_design_refuses_a_warm_start_that_gives_no_start_naming_it(capsys, still_gait):
    refused(design_cli.main(["--step-length", "0.4", "--warm-start", str(still_gait)]), capsys,
            "--warm-start", str(still_gait), "not finite")


def test_a_write_that_fails_is_an_option_error_naming_the_option_and_the_file():
    with pytest.raises(OptionError, match=f"--out: cannot write '{FULL}' \\(No space left on device\\)"):
        with writing(Path(FULL), "--out"):
            Path(FULL).write_text("x")


# -- robustness and bench ----------------------------------------------------------------------------
def test_robustness_refuses_one_file_for_its_json_and_its_csv(tmp_path, capsys):
    path = str(tmp_path / "r.out")
    refused(robustness_cli.main(["grid", "--json", path, "--csv", path, "--quiet"]), capsys, "--csv", "overwrite")


def test_bench_refuses_design_repeats_with_no_design(capsys):
    refused(bench_cli.main(["--no-design", "--design-repeats", "3"]), capsys, "--design-repeats", "--no-design")


# -- walk --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, words", [
    (["--dt", "1e-9"], ("--dt", "[1e-05, 0.02] s")),
    (["--control-rate", "500", "--noise-q", "0.01", "--seed", "-1"], ("--seed", ">= 0")),
    (["--push", "0:0.5:10", "--push-duration", "100"], ("--push-duration", "longer than the orbit's step")),
    (["--force", "100:1:10"], ("--force", "never act")),
    (["--json", "{tmp}/w.out", "--html", "{tmp}/w.out"], ("--html", "overwrite")),
])
def test_walk_refuses_what_it_would_misreport_or_never_finish(tmp_path, capsys, args, words):
    refused(walk_cli.main(["--steps", "1", *[a.replace("{tmp}", str(tmp_path)) for a in args]]), capsys, *words)


def test_walk_names_the_gait_file_its_controller_cannot_start_on(capsys, still_gait):
    line = refused(walk_cli.main(["--gait", str(still_gait), "--sdot0", "1", "--steps", "1"]), capsys,
                   "cannot start on this gait", "eq. 28 denominator")
    assert line.startswith(f"error: {still_gait}: ")


def test_a_walk_that_falls_exits_1_and_says_so_when_an_output_then_fails(tmp_path, capsys):
    out = tmp_path / "r.json"
    status = walk_cli.main(["--steps", "2", "--sdot0", "0.05", "--quiet", "--json", str(out), "--html", FULL])
    err = capsys.readouterr().err
    assert status == walk_cli.EXIT_FELL, err
    assert f"error: --html: cannot write '{FULL}'" in err and "the robot fell: fell_back" in err
    assert json.loads(out.read_text())["status"] == "fell"


# -- the experiment scripts --------------------------------------------------------------------------
@pytest.mark.parametrize("module, args, words", [
    ("mujoco_speed", ["--plants", "bogus"], ("--plants", "unknown 'bogus'")),
    ("mujoco_speed", ["--steps", "0"], ("--steps", ">= 1")),
    ("mujoco_speed", ["--schedule", "abc"], ("--schedule", "expected K:V")),
    ("mujoco_authority", ["--corrections", "bogus"], ("--corrections", "unknown 'bogus'")),
    ("mujoco_authority", ["--observer-time", "-1"], ("--observer-time", ">= 0")),
    ("mujoco_adaptation", ["--modes", "bogus"], ("--modes", "unknown 'bogus'")),
    ("mujoco_adaptation", ["--adapt-after", "-1"], ("--adapt-after", ">= 1")),
])
def test_an_experiment_script_refuses_a_bad_option_in_one_line(capsys, module, args, words):
    pytest.importorskip("mujoco")
    import importlib
    main = importlib.import_module(f"scripts.experiments.{module}").main
    with pytest.raises(SystemExit) as exit_:
        main(args)
    refused(exit_.value.code, capsys, *words)


def test_an_experiment_script_turns_the_packages_refusal_into_one_line(capsys):
    pytest.importorskip("mujoco")
    from scripts.experiments import mujoco_speed
    status = mujoco_speed.main(["--target", "-1", "--plants", "shipped", "--estimates", "eq32", "--steps", "1",
                                "--schedule", ""])
    refused(status, capsys, "--target", "outside the gait's speed range")


def test_the_install_provides_every_command_pyproject_declares():
    """The README's commands (`zmp-walk`, ...) are the installed distribution's console scripts, each the
    `main` of its module: an install older than `[project.scripts]` lacks them."""
    import importlib.metadata

    import tomllib
    declared = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    installed = {ep.name: ep for ep in importlib.metadata.distribution("zmp_pathfollow").entry_points
                 if ep.group == "console_scripts"}
    assert {name: ep.value for name, ep in installed.items()} == declared
    assert all(callable(ep.load()) for ep in installed.values())


def test_the_walks_summary_prints_a_dash_for_an_orbit_number_that_is_null():
    """The report's orbit numbers are null where the analysis gives NaN (a JSON-safe float); the
    summary prints `-` for them, as for every other null, instead of failing."""
    import dataclasses

    from zmp_pathfollow import walk
    report = walk.run_walk(walk.WalkOptions(steps=1)).report
    nulls = dataclasses.replace(report, orbit=dataclasses.replace(report.orbit, eigenvalue=None, step_length=None))
    text = walk.format_summary(nulls)
    assert "lambda (return-map eigenvalue): -" in text and "(orbit - m)" in text
