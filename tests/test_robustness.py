"""The robustness studies (`zmp_pathfollow.robustness`, `zmp-robustness`): the push edges bracket a survived
and a failed walk within the resolution; the analytic slow edge of the basin separates the walks that
fall back from those that walk; the nominal cell of the mismatch study is the unperturbed walk, with
the ZMP on its path to round-off; rows are identical, bit for bit, whether the cases ran in this
process, on a local pool, on a Dask LocalCluster or on a `dask scheduler` and `dask worker` started as
processes; bad input ends in one line and exit status 2. Small grids and few steps keep it fast."""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zmp_pathfollow import robustness as rb
from zmp_pathfollow.cli import robustness as cli
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT
from zmp_pathfollow.simulate import SimulationSettings, initial_state_on_path, simulate

ROOT = Path(__file__).resolve().parents[1]
#: Steps walked after the pushed one in these tests (the command's default is 10) [-].
STEPS_AFTER = 2

needs_baseline = pytest.mark.skipif(not rb.time_tracking_available(),
                                    reason="controller.TimeTracking is not in this version yet")


def dask_available() -> bool:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        return False
    return True


needs_dask = pytest.mark.skipif(not dask_available(), reason="dask.distributed is not installed (extra 'dask')")


@pytest.fixture(scope="module")
def model() -> rb.ModelSource:
    return rb.ModelSource.from_files()


@pytest.fixture(scope="module")
def grid(model) -> rb.GridStudy:
    """Four pushed walks, two of which fall (backward pushes of 4 N s fall back at both phases)."""
    return rb.GridStudy(model, phases=("0.2", "0.8"), impulses=(-4.0, 4.0), steps_after=STEPS_AFTER)


@pytest.fixture(scope="module")
def grid_serial(grid) -> rb.StudyResult:
    with rb.Runner() as runner:
        return grid.run(runner)


def rows_of(result: rb.StudyResult) -> list[dict]:
    return [row.to_dict() for row in result.rows]


# -- the studies -------------------------------------------------------------------------------------
def test_push_edges_bracket_a_survived_and_a_failed_walk_within_the_resolution(model):
    study = rb.PushStudy(model, phases=("0.50",), steps_after=STEPS_AFTER, push_max=24.0, scan=2.0)
    with rb.Runner() as runner:
        result = study.run(runner)
    cell = result.to_dict()["edges"]["zmp"]["0.50"]  # the phase as it was given
    assert set(cell) >= {"forward", "backward", "forward_reason", "backward_reason"}
    by_impulse = {row.param("impulse"): row.outcome for row in result.rows if row.param("phase") == "0.50"}
    for direction, sign in (("forward", 1.0), ("backward", -1.0)):
        edge, failed = cell[direction], cell[f"{direction}_failed_at"]
        assert sign * edge >= 0.0 and failed is not None
        assert 0.0 < abs(failed) - abs(edge) <= rb.PUSH_RESOLUTION
        assert abs(edge) == 0.0 or by_impulse[edge].survived  # the edge is a walk that survived ...
        assert not by_impulse[failed].survived  # ... next to one that failed, for the reason reported
        assert by_impulse[failed].reason == cell[f"{direction}_reason"]
        # every magnitude tried up to the edge survived: the edge bounds the survived interval around 0
        tried = [p for p in by_impulse if sign * p > 0 and abs(p) <= abs(edge)]
        assert tried and all(by_impulse[p].survived for p in tried)
    assert [row.index for row in result.rows] == list(range(len(result.rows)))
    # the first row is the unpushed walk, which survives (else no edge would be meaningful)
    assert result.rows[0].param("phase") is None and result.rows[0].outcome.survived


def test_the_zmp_controller_keeps_the_zmp_on_its_path_to_round_off_through_pushes(grid_serial):
    for row in grid_serial.rows:
        assert row.outcome.max_zmp_error < 1e-12, row  # ZMP regulation holds through the push too
    assert {row.outcome.survived for row in grid_serial.rows} == {True, False}


def test_initial_study_falls_back_below_the_analytic_slow_edge_and_walks_above(model):
    orbit = rb.context(model).orbit
    edge = orbit.slowest_sdot_after_impact / orbit.sdot_after_impact
    study = rb.InitialStudy(model, sdot_fractions=(0.98 * edge, 1.02 * edge, 1.0), joint_errors=(0.0,), steps=2)
    with rb.Runner() as runner:
        result = study.run(runner)
    slow, fast, orbit_row = result.rows
    assert not slow.outcome.survived and slow.outcome.reason == "fell_back" and slow.outcome.failed_step == 0
    assert fast.outcome.survived and orbit_row.outcome.survived
    assert result.summary["analytic_slow_edge"]["fraction"] == pytest.approx(edge, rel=1e-12)
    assert result.summary["measured_slow_edge"][0]["slowest_survived"] == pytest.approx(1.02 * edge)


def test_mismatch_nominal_cell_is_the_unperturbed_walk_and_the_others_change_the_plant(model):
    study = rb.MismatchStudy(model, mass_scales=(1.0, 1.2), com_shifts=(0.0, 0.02), steps=2)
    cases = study.cases()
    nominal = next(c for c in cases if c.params == (("mass_scale", 1.0), ("com_shift", 0.0), ("all_links", False)))
    assert nominal.plant_changes == ()
    ctx = rb.context(model)
    direct = simulate(rb.context(model).plant, rb.make_controller("zmp", ctx),
                      initial_state_on_path(ctx.gait, sdot=ctx.orbit.sdot_after_impact), steps=2)
    assert rb.run_case(nominal) == rb.outcome(direct, ctx.orbit)
    heavy = next(c for c in cases if dict(c.params)["mass_scale"] == 1.2 and dict(c.params)["com_shift"] == 0.0)
    torso_mass = 17.0  # models/biped_planar.urdf, the seed paper's Table I
    assert ctx.plant_for(heavy.plant_changes).mass == pytest.approx(ctx.plant.mass + 0.2 * torso_mass, rel=1e-12)
    every = rb.MismatchStudy(model, mass_scales=(1.2,), com_shifts=(0.0,), all_links=True, steps=2).cases()[0]
    assert ctx.plant_for(every.plant_changes).mass == pytest.approx(1.2 * ctx.plant.mass, rel=1e-12)
    # the controller's model no longer matches the plant: its ZMP leaves l_d(s) measurably
    assert rb.run_case(heavy).max_zmp_error > 1e-6


def test_noise_study_zero_noise_is_the_noiseless_sampled_walk_and_seeds_differ(model):
    study = rb.NoiseStudy(model, noise_q=(0.0, 0.003), noise_dq=(0.0,), seeds=2, control_rate=500.0, steps=2)
    result = study.run(rb.Runner())
    zero = [r.outcome for r in result.rows if r.param("noise_q") == 0.0]
    noisy = [r.outcome for r in result.rows if r.param("noise_q") == 0.003]
    ctx = rb.context(model)
    plain = simulate(ctx.plant, rb.make_controller("zmp", ctx),
                     initial_state_on_path(ctx.gait, sdot=ctx.orbit.sdot_after_impact), steps=2,
                     settings=SimulationSettings(control_rate=500.0))
    assert zero == [rb.outcome(plain, ctx.orbit)] * 2
    assert noisy[0].max_abs_torque != noisy[1].max_abs_torque
    level = next(lv for lv in result.summary["levels"] if lv["noise_q"] == 0.003)
    assert level["cases"] == 2 and level["survival_rate"] == sum(o.survived for o in noisy) / 2


def test_json_and_csv_hold_one_row_per_case_and_the_figures_are_written(grid_serial, tmp_path):
    data = json.loads(grid_serial.to_json())
    assert len(data["rows"]) == 4 and data["rows"] == json.loads(json.dumps(rows_of(grid_serial)))
    lines = grid_serial.to_csv().splitlines()
    assert len(lines) == 5 and lines[0].split(",")[:4] == ["index", "study", "controller", "phase"]
    assert [p.name for p in rb.write_figures(grid_serial, tmp_path)] == ["grid_survival.png"]
    assert (tmp_path / "grid_survival.png").stat().st_size > 10_000


# -- the baseline ------------------------------------------------------------------------------------
@needs_baseline
def test_both_controllers_walk_the_nominal_model_from_the_orbit(model):
    study = rb.MismatchStudy(model, controllers=rb.CONTROLLERS, mass_scales=(1.0,), com_shifts=(0.0,), steps=3)
    rows = study.run(rb.Runner()).rows
    assert [r.controller for r in rows] == list(rb.CONTROLLERS)
    for r in rows:
        assert r.outcome.survived, r
        assert r.outcome.final_speed_ratio == pytest.approx(1.0, abs=1e-4)  # the same gait, the same timing


@needs_baseline
def test_an_off_orbit_start_moves_the_joints_at_its_speed_and_the_baseline_clock_at_the_orbits(model):
    ctx = rb.context(model)
    (zmp_case,) = rb.InitialStudy(model, sdot_fractions=(0.95,), joint_errors=(0.0,), steps=1).cases()
    tt_case = rb.Case(**{**zmp_case.__dict__, "controller": "time_tracking"})
    dqd = ctx.gait.path(0.0)[1]
    sdot0, sdot_plus = 0.95 * ctx.orbit.sdot_after_impact, ctx.orbit.sdot_after_impact
    for case, clock in ((zmp_case, sdot0), (tt_case, sdot_plus)):
        start = rb.initial_state(case, ctx, rb.make_controller(case.controller, ctx))
        assert start.ds == clock and start.s == 0.0
        np.testing.assert_allclose(start.dq, dqd * sdot0, rtol=0, atol=1e-14)


# -- parallel and distributed ------------------------------------------------------------------------
def test_a_local_pool_gives_the_rows_of_a_serial_run_bit_for_bit(grid, grid_serial):
    with rb.open_runner(workers=2) as runner:
        assert isinstance(runner, rb.PoolRunner)
        assert rows_of(grid.run(runner)) == rows_of(grid_serial)


def test_threads_give_the_rows_of_a_serial_run_bit_for_bit_for_every_controller(model, grid, grid_serial):
    """`--threads`: the grid's walks in `simulate_many` batches (two steps' lengths in one batch: the
    pushed step's and the rest), and the regulated controller's walks after them, each row as the
    serial run's."""
    with rb.open_runner(threads=2) as runner:
        assert isinstance(runner, rb.ThreadRunner)
        assert rows_of(grid.run(runner)) == rows_of(grid_serial)
    regulated = rb.InitialStudy(model, controllers=("zmp_regulated", "zmp"), sdot_fractions=(1.0,),
                                joint_errors=(0.0, 0.01), steps=3)
    with rb.Runner() as serial, rb.open_runner(threads=2) as threaded:
        assert rows_of(regulated.run(threaded)) == rows_of(regulated.run(serial))


def test_one_place_to_run_is_asked_for():
    with pytest.raises(OptionError, match="give one of --workers, --threads"):
        rb.open_runner(workers=2, threads=2)


@needs_dask
def test_a_dask_local_cluster_gives_the_rows_of_a_serial_run_bit_for_bit(grid, grid_serial):
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        with rb.DaskRunner(client=client) as runner:
            assert rows_of(grid.run(runner)) == rows_of(grid_serial)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@needs_dask
def test_zmp_robustness_on_a_dask_scheduler_and_worker_started_as_processes(grid_serial, tmp_path):
    from dask.distributed import Client

    dask_cli = shutil.which("dask") or str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    procs = []
    try:
        procs.append(subprocess.Popen([dask_cli, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen([dask_cli, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        out = tmp_path / "grid.json"
        # the command in a process of its own, so that a cluster that stops answering cannot hang the suite
        proc = subprocess.run([sys.executable, "-m", "scripts.robustness", "grid", "--controller", "zmp", "--phases",
                               "0.2", "0.8", "--impulses", "-4", "4", "--steps-after", str(STEPS_AFTER), "--json",
                               str(out), "--scheduler", address, "--quiet"], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert json.loads(out.read_text())["rows"] == json.loads(grid_serial.to_json())["rows"]
    finally:
        for proc in reversed(procs):
            _stop(proc)


def test_throughput_is_a_rate_of_walked_cases(model):
    rate = rb.throughput(1, cases=2, model=model, steps=2, repeats=1)
    assert 0.0 < rate < 1000.0 and np.isfinite(rate)


# -- the command line --------------------------------------------------------------------------------
def test_the_command_writes_json_csv_and_figures(tmp_path, capsys):
    status = cli.main(["push", "--controller", "zmp", "--phases", "0.5", "--steps-after", "1", "--push-max", "2",
                       "--json", str(tmp_path / "p.json"), "--csv", str(tmp_path / "p.csv"),
                       "--plots", str(tmp_path / "figs")])
    assert status == 0
    data = json.loads((tmp_path / "p.json").read_text())
    assert set(data["edges"]["zmp"]) == {"0.5"}
    assert len((tmp_path / "p.csv").read_text().splitlines()) == len(data["rows"]) + 1
    assert (tmp_path / "figs" / "push_edges.png").is_file()
    assert "zmp           s = 0.5" in capsys.readouterr().out


def _bad(argv: list[str], capsys) -> str:
    try:
        status = cli.main(argv)
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(("args", "word"), [
    (["push", "--impulses", "3"], "--impulses"),
    (["push", "--phases", "1.5", "--controller", "zmp"], "--phases"),
    (["push", "--phases", "x", "--controller", "zmp"], "--phases"),
    (["grid", "--push-duration", "-1", "--controller", "zmp"], "--push-duration"),
    (["push", "--push-resolution", "0", "--controller", "zmp"], "--push-resolution"),
    (["noise", "--control-rate", "300", "--controller", "zmp"], "--control-rate"),
    (["mismatch", "--mass-scales", "0", "--controller", "zmp"], "--mass-scales"),
    (["initial", "--joint-errors", "-0.1", "--controller", "zmp"], "--joint-errors"),
    (["push", "--workers", "0", "--controller", "zmp"], "--workers"),
    (["push", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    (["push", "--scheduler", "localhost:1", "--controller", "zmp"], "--scheduler"),
    (["push", "--gait", "/nonexistent/gait.json", "--controller", "zmp"], "/nonexistent/gait.json"),
    (["push", "--gait", str(DEFAULT_GAIT.parent / "rotation_gait.json")], "give --controller zmp"),
    (["walk"], "STUDY"),
])
def test_bad_input_is_one_line_and_exit_status_2(args, word, tmp_path, capsys):
    line = _bad([*args, "--json", str(tmp_path / "out.json")], capsys)
    assert word in line, line
    assert not (tmp_path / "out.json").exists()


def _on_a_terminal(argv: list[str]) -> bytes:
    """What `python -m scripts.robustness argv` writes to stderr when stderr is a 100-column terminal."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 100, 0, 0))
    try:
        proc = subprocess.Popen([sys.executable, "-m", "scripts.robustness", *argv], cwd=ROOT, stdin=slave,
                                stdout=subprocess.DEVNULL, stderr=slave)
    finally:
        os.close(slave)
    data = b""
    try:
        while chunk := os.read(master, 4096):
            data += chunk
    except OSError:  # the terminal closes with the process
        pass
    finally:
        os.close(master)
    assert proc.wait(timeout=120) == 0
    return data


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a pseudo-terminal as on Linux")
def test_a_terminal_shows_a_progress_bar_unless_quiet(tmp_path):
    pytest.importorskip("tqdm")
    argv = ["grid", "--controller", "zmp", "--phases", "0.5", "--impulses", "-4", "4", "--steps-after", "0",
            "--json", str(tmp_path / "g.json")]
    assert b"2/2 [" in _on_a_terminal(argv)
    assert _on_a_terminal([*argv, "--quiet"]) == b""


@pytest.mark.skipif(not rb.push_duration_available(), reason="disturbance.Push has no duration in this version")
def test_a_finite_push_reaches_the_simulation_as_a_force_over_its_duration(model):
    impulsive = rb.GridStudy(model, phases=("0.5",), impulses=(8.0,), steps_after=1)
    finite = rb.GridStudy(model, phases=("0.5",), impulses=(8.0,), steps_after=1, duration=0.1)
    (case,) = finite.cases(rb.context(model).orbit)
    assert case.pushes[0].duration == 0.1 and dict(case.params)["duration"] == 0.1
    a, b = impulsive.run(rb.Runner()).rows[0].outcome, finite.run(rb.Runner()).rows[0].outcome
    assert a.final_sdot_before_impact != b.final_sdot_before_impact  # the same impulse, spread: another walk


def test_the_repository_wrapper_runs_the_command():
    proc = subprocess.run([sys.executable, "-m", "scripts.robustness", "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and "python -m scripts.robustness" in proc.stdout and "--scheduler" in proc.stdout


def test_the_regulated_zmp_law_holds_the_designed_speed_on_a_plant_the_plain_law_speeds_up_on(model):
    """A torso 20 % heavier: the plain ZMP law ends 10 steps 41 % above the orbit's speed, the speed
    regulator's ZMP paths bring it back to it (measured within 0.1 %)."""
    study = rb.MismatchStudy(model, controllers=("zmp", "zmp_regulated"), mass_scales=(1.2,), com_shifts=(0.0,),
                             steps=10)
    plain, regulated = study.run(rb.Runner()).rows
    assert plain.outcome.survived and regulated.outcome.survived
    assert plain.outcome.final_speed_ratio > 1.3
    assert regulated.outcome.final_speed_ratio == pytest.approx(1.0, abs=0.01)
