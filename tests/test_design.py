"""Gait designer: the parametrisation is impact-compatible and lands flat by construction, the shipped
gait meets every design constraint on a fine grid, SLSQP finds feasible gaits (step length and speed),
a ZMP-constrained request continues from the ZMP-free solution, a stalled solve restarts from its best
iterate, and the command line names what it refuses."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zmp_pathfollow import analysis, design
from zmp_pathfollow.cli import design as design_cli
from zmp_pathfollow.description import other_side
from zmp_pathfollow.errors import DesignError, DesignFailure
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.model import swap_roles

REPO = Path(__file__).resolve().parents[1]
#: Settings the shipped gait was designed with (zmp_pathfollow/data/default_gait.md).
SHIPPED_SETTINGS = design.DesignSettings(zmp_travel_min=0.12)


@pytest.fixture(scope="module")
def shipped():
    return load_gait(DEFAULT_GAIT)


def _random_x(param: design.Parametrisation, rng) -> np.ndarray:
    k = param.n_interior
    stance = np.array([0.05, 0.4, -0.45]) + rng.normal(0, 0.03, 3)
    qi = [np.array([-0.2, 0.3, -0.1, 0.1, 0.9, -0.5]) + rng.normal(0, 0.05, 6) for _ in range(k)]
    dq1 = rng.normal(0, 1.0, 6)
    x = np.concatenate([stance, *qi, dq1, [1.3, 0.1, 0.8]])
    return np.append(x, 0.35) if param.free_length else x


@pytest.mark.parametrize("degree", [3, 4, 6])
def test_parametrisation_is_impact_compatible_periodic_and_lands_flat(biped, rng, degree):
    param = design.Parametrisation.create(degree, 0.4)
    x = _random_x(param, rng)
    gait, kappa = param.gait(biped, x, "left")
    stance1, qi, dq1, _, l0, l1 = param.split(x)
    q1, dq1_g, _ = gait.path(1.0)
    q0, dq0, _ = gait.path(0.0)
    np.testing.assert_allclose(q1[:3], stance1, atol=1e-12)
    np.testing.assert_allclose(dq1_g, dq1, atol=1e-11)
    np.testing.assert_allclose(q0, swap_roles(q1), atol=1e-12)
    for s, q in zip(design.interior_points(degree), qi, strict=True):
        np.testing.assert_allclose(gait.path(float(s))[0], q, atol=1e-11)
    delta, residual = analysis.impact_factor(analysis.impact_map(biped, "left", q1), dq1, dq0)
    assert residual < 1e-12 and delta == pytest.approx(1.0 / kappa, rel=1e-12)
    landing = biped.sole_pose("right", biped.configuration("left", q1))
    np.testing.assert_allclose(landing, [0.4, 0.0, 0.0], atol=1e-12)
    assert q1[4] > 0, "the landing knee bends forward"
    assert (gait.zmp_start, gait.zmp_end) == pytest.approx((l0, l1))
    np.testing.assert_allclose(param.from_gait(biped, gait, "left"), x, atol=1e-10)


def test_degree_below_three_is_refused():
    with pytest.raises(DesignError) as info:
        design.Parametrisation.create(2, 0.4)
    assert info.value.setting == "degree"


@pytest.mark.parametrize("step_length, speed", [(None, None), (0.4, 0.5), (-0.1, None), (2.0, None),
                                                (None, 0.0), (None, float("nan"))])
def test_bad_requests_are_refused_before_optimising(biped, step_length, speed):
    with pytest.raises(DesignError):
        design.design_gait(biped, design.DesignSettings(step_length=step_length, speed=speed))


@pytest.mark.parametrize("field, value", [("nodes", 2), ("max_iterations", 0), ("fine_samples", 2),
                                          ("refinements", -1), ("restarts", 1.5), ("tolerance", 0.0),
                                          ("side", "middle")])
def test_settings_refuse_a_budget_the_designer_cannot_use_and_name_it(field, value):
    with pytest.raises(DesignError) as info:
        design.DesignSettings(step_length=0.4, **{field: value})
    assert info.value.setting == field and info.value.value == value


def test_initial_guess_is_inverse_kinematics_of_a_cartesian_gait(biped):
    geom = design.leg_geometry(biped)
    assert (geom.femur, geom.tibia, geom.ankle_height) == pytest.approx((0.4, 0.4, 0.08))
    q = design.cartesian_posture(geom, 0.5, 0.4, 0.8, 0.06)
    q_f = biped.configuration("left", q)
    swing = biped.sole_pose("right", q_f)
    np.testing.assert_allclose(swing, [0.0, 4 * 0.06 * 0.25, 0.0], atol=1e-12)
    assert q_f[2] == pytest.approx(0.0, abs=1e-12), "torso upright"


def test_shipped_gait_meets_every_design_constraint_on_a_fine_grid(biped, shipped):
    """The margins of `default_gait.md`: every inequality family >= 0 on 801 samples, landing exact,
    and the analytic conditions (existence, uniqueness, stability) hold."""
    side = "left"
    fine = analysis.analyse(biped, shipped, side, samples=801)
    rmap = analysis.return_map(biped, shipped, side, design.DEFAULT_NODES)
    report = design.constraint_report(biped, SHIPPED_SETTINGS, shipped, rmap, fine, fine.step_length)
    bad = [str(c) for c in report if (c.fine_margin > 1e-9 if c.equality else c.fine_margin < -1e-12)]
    assert not bad, "\n".join(bad)
    assert fine.exists and fine.unique and fine.stable and fine.admissible
    assert shipped.zmp_end - shipped.zmp_start >= 0.12 - 1e-9, "the ZMP travels along the sole (Fig. 6)"
    assert fine.impact.energy_loss < 0.5


def _cost_in_time(a: analysis.OrbitAnalysis) -> float:
    """(1/L) ∫ τᵀτ dt by the trapezoidal rule in time on the fine orbit samples (independent of the
    spectral rule in s)."""
    o = a.orbit
    return float(np.trapezoid(np.sum(o.torques ** 2, axis=1), o.t) / a.step_length)


def test_speed_mode_meets_the_requested_speed_and_lowers_the_cost_from_a_warm_start(biped, shipped):
    """Speed mode frees the step length: 30 SLSQP iterations from the shipped gait already hold the
    requested speed on the fine orbit and walk for less effort per metre (a full run, ~90 s, is a benchmark)."""
    base = analysis.analyse(biped, shipped, samples=101)
    start_cost = design.effort_per_metre(base.return_map, base.step_length)
    target = round(base.speed + 0.03, 3)
    settings = dataclasses.replace(SHIPPED_SETTINGS, speed=target, max_iterations=30, restarts=0, refinements=0)
    r = design.design_gait(biped, settings, warm_start=shipped)
    assert r.analysis.speed == pytest.approx(target, rel=1e-4)
    assert r.analysis.exists and r.analysis.stable and r.analysis.admissible, r.summary()
    assert r.cost < start_cost
    assert r.analysis.step_length != pytest.approx(base.step_length, abs=1e-3), "the step length is free"
    names = {c.name for c in r.constraints}
    assert "speed" in names and "landing_pose" in names


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scripts.design_gait", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize("args", [
    ("--step-length", "abc"), ("--step-length", "-0.2"), ("--speed", "5"), ("--step-length", "0.4", "--degree", "2"),
    ("--step-length", "0.4", "--speed", "0.5"), (), ("--step-length", "0.4", "--warm-start", "/nonexistent.json"),
    ("--step-length", "0.4", "--eigenvalue-max", "1.0"), ("--step-length", "0.4", "--degree", "100"),
    ("--step-length", "0.4", "--torque-limit", "-5"), ("--step-length", "0.4", "--landing-speed", "-1"),
    ("--step-length", "0.4", "--zmp-start", "nan"), ("--step-length", "0.4", "--zmp-travel", "-1"),
    ("--step-length", "0.4", "--out", "/nonexistent-folder/gait.json"),
])
def test_cli_bad_input_is_one_line_with_exit_status_2(args):
    p = _cli(*args)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("error: "), p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("args, words", [
    (("--zmp-start", "0.3"), ("zmp_start = 0.3 m is off the sole", "toe 0.2 m")),
    (("--zmp-end", "-0.1"), ("zmp_end = -0.1 m is off the sole",)),
    (("--zmp-travel", "0.5"), ("travel of 0.5 m does not fit",)),
    (("--zmp-start", "0.1", "--zmp-end", "0.12", "--zmp-travel", "0.05"), ("travel of 0.05 m", "0.1 and 0.12")),
])
def test_a_zmp_request_that_does_not_fit_on_the_sole_is_refused_before_optimising(args, words):
    p = _cli("--step-length", "0.4", *args)
    assert p.returncode == 2 and p.stdout == "", p.stdout + p.stderr  # no optimiser progress line
    line = p.stderr.strip()
    assert len(line.splitlines()) == 1 and all(w in line for w in words), line


def test_cli_designs_a_feasible_gait_from_inverse_kinematics_and_writes_it(biped, tmp_path):
    """`python -m scripts.design_gait --step-length 0.5` from the inverse-kinematics start: exit 0,
    progress and constraint report printed, and the written gait meets every constraint on 801 samples."""
    out = tmp_path / "g.json"
    p = _cli("--step-length", "0.5", "--out", str(out))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "iter" in p.stdout and "lambda" in p.stdout and "landing_pose" in p.stdout
    gait = load_gait(out)
    fine = analysis.analyse(biped, gait, samples=801)
    assert fine.exists and fine.unique and fine.stable and fine.admissible
    assert fine.step_length == pytest.approx(0.5, abs=1e-12)
    rmap = analysis.return_map(biped, gait, "left", design.DEFAULT_NODES)
    report = design.constraint_report(biped, design.DesignSettings(), gait, rmap, fine, 0.5)
    bad = [str(c) for c in report if (c.fine_margin > 1e-9 if c.equality else c.fine_margin < -1e-9)]
    assert not bad, "\n".join(bad)
    cost = design.effort_per_metre(fine.return_map, fine.step_length)
    assert cost == pytest.approx(_cost_in_time(fine), rel=1e-3), "spectral cost in s = trapezoid in t"
    assert f"cost {cost:.6g}"[:10] in p.stdout


def test_closed_form_swing_sole_matches_pinocchio_kinematics(biped, rng):
    geom = design.leg_geometry(biped)
    q = rng.uniform(-0.8, 0.8, (6, 6))
    pose = design.planar_swing_sole(geom, q)
    for side in ("left", "right"):
        for qi, p in zip(q, pose, strict=True):
            np.testing.assert_allclose(biped.sole_pose(other_side(side), biped.configuration(side, qi)), p,
                                       atol=1e-14)


# -- the optimiser's path: continuation, restarts, failure ------------------------------------------
class _Solves:
    """Wraps the designer's SLSQP call: the start of every solve and every iterate it reports."""

    def __init__(self, minimize):
        self.minimize = minimize
        self.starts: list[np.ndarray] = []
        self.iterates: list[np.ndarray] = []

    def __call__(self, fun, x0, *args, callback, **kwargs):
        self.starts.append(np.array(x0, copy=True))

        def record(xk):
            self.iterates.append(np.array(xk, copy=True))
            callback(xk)
        return self.minimize(fun, x0, *args, callback=record, **kwargs)


@pytest.fixture
def solves(monkeypatch) -> _Solves:
    wrapper = _Solves(design.minimize)
    monkeypatch.setattr(design, "minimize", wrapper)
    return wrapper


def test_a_zmp_constrained_request_is_solved_from_the_zmp_free_solution(biped):
    """The shipped gait's request (--zmp-travel 0.12) on a 5-iteration budget: the first stage leaves the
    ZMP free, the second starts from its gait, and the result is exactly that two-stage solve, with the
    iterations, evaluations and progress counted across both. Solved directly from the inverse-kinematics
    start, SLSQP stalls at once (default_gait.md): the continuation gets further."""
    settings = dataclasses.replace(SHIPPED_SETTINGS, step_length=0.4, max_iterations=5, restarts=0, refinements=0)
    seen = []
    result = design.design_gait(biped, settings, progress=seen.append)
    free = design.design_gait(biped, settings.zmp_free())
    second = design.design_gait(biped, dataclasses.replace(settings, continuation=False), warm_start=free.gait)
    assert free.gait.zmp_slope < 0.12 - 1e-3, "the first stage leaves the ZMP free"
    np.testing.assert_array_equal(result.gait.coefficients, second.gait.coefficients)
    assert (result.gait.zmp_start, result.gait.zmp_end) == (second.gait.zmp_start, second.gait.zmp_end)
    assert result.iterations == free.iterations + second.iterations == len(seen)
    assert result.evaluations == free.evaluations + second.evaluations
    assert [p.iteration for p in seen] == list(range(1, len(seen) + 1))
    assert all(b.elapsed >= a.elapsed for a, b in zip(seen, seen[1:], strict=False))
    seen_direct = []
    direct = design.design_gait(biped, dataclasses.replace(settings, continuation=False), progress=seen_direct.append)
    assert direct.iterations < settings.max_iterations, direct.message
    assert min(p.max_violation for p in seen[free.iterations:]) < min(p.max_violation for p in seen_direct)


def _scaled_violation(report: tuple[design.ConstraintReport, ...]) -> float:
    """The optimiser's measure of a point's infeasibility, from the margins on its nodes: the largest
    |residual| or -margin over the families, each in units of its scale."""
    worst = 0.0
    for c in report:
        scale = c.tolerance / design.FEASIBILITY_TOL
        worst = max(worst, abs(c.coarse_margin) / scale if c.equality else -c.coarse_margin / scale)
    return worst


def test_a_stalled_solve_is_restarted_from_its_best_iterate_and_the_best_is_returned(biped, solves):
    """4 iterations per solve, 2 restarts: none converges, so SLSQP runs three times, each restart from
    the best iterate so far (the least violation: none is feasible), and the result is the best of all."""
    settings = design.DesignSettings(step_length=0.4, max_iterations=4, restarts=2, refinements=0)
    seen = []
    result = design.design_gait(biped, settings, progress=seen.append)
    assert len(solves.starts) == settings.restarts + 1 and not result.success
    assert result.iterations == len(seen) == len(solves.iterates) == 3 * settings.max_iterations
    assert min(p.max_violation for p in seen) > design.FEASIBILITY_TOL, "no iterate is feasible"
    for k, start in enumerate(solves.starts[1:], start=1):
        before = seen[:k * settings.max_iterations]
        best = min(range(len(before)), key=lambda i: before[i].max_violation)
        np.testing.assert_array_equal(start, solves.iterates[best])
    best = min(range(len(seen)), key=lambda i: seen[i].max_violation)
    np.testing.assert_array_equal(result.x, solves.iterates[best])
    rmap = analysis.return_map(biped, result.gait, "left", settings.nodes)
    report = design.constraint_report(biped, settings, result.gait, rmap, result.analysis, 0.4)
    assert _scaled_violation(report) == pytest.approx(seen[best].max_violation, rel=1e-9)


def test_an_infeasible_request_exhausts_its_restarts_and_reports_the_violated_bound(biped, solves):
    """A 1 N·m torque bound cannot carry the robot: every solve ends infeasible, each restart is used,
    and the result says so (not feasible, the torque family short by what the gait needs)."""
    settings = design.DesignSettings(step_length=0.4, torque_limit=1.0, max_iterations=3, restarts=1,
                                     refinements=0)
    result = design.design_gait(biped, settings)
    assert len(solves.starts) == settings.restarts + 1
    assert not (result.success or result.feasible)
    torque = next(c for c in result.constraints if c.name == "torque_limits")
    needed = float(np.max(np.abs(result.analysis.orbit.torques)))
    assert not torque.holds and torque.fine_margin == pytest.approx(1.0 - needed, rel=1e-9)


def test_the_command_writes_nothing_when_no_gait_meets_every_bound(tmp_path, capsys):
    out = tmp_path / "g.json"
    status = design_cli.main(["--step-length", "0.4", "--torque-limit", "1", "--max-iter", "2", "--quiet",
                              "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 1 and not out.exists()
    assert captured.err == "error: the optimiser found no gait satisfying every constraint; nothing written\n"
    assert "torque_limits" in captured.out and "admissible False" in captured.out


def _singular(*_args, **_kwargs):
    raise np.linalg.LinAlgError("Singular matrix")


def test_a_gait_the_analysis_cannot_take_is_a_design_failure_with_both_diagnostics(biped, monkeypatch, tmp_path,
                                                                                    capsys):
    """The request is valid (no setting is blamed); the failure carries the analysis' error and what the
    optimiser said, and the command reports it on one line with status 1, writing nothing."""
    monkeypatch.setattr(analysis, "analyse", _singular)
    settings = design.DesignSettings(step_length=0.4, max_iterations=1, restarts=0, refinements=0)
    with pytest.raises(DesignFailure) as info:
        design.design_gait(biped, settings)
    message = str(info.value)
    assert "cannot be analysed (Singular matrix)" in message and "optimiser said: Iteration limit reached" in message
    assert isinstance(info.value, DesignError) and info.value.setting is None
    assert info.value.cause == "Singular matrix" and info.value.optimizer_message == "Iteration limit reached"
    out = tmp_path / "g.json"
    status = design_cli.main(["--step-length", "0.4", "--max-iter", "1", "--quiet", "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 1 and not out.exists() and captured.out == ""
    assert captured.err.startswith("error: the optimiser's gait cannot be analysed (Singular matrix)")
    assert len(captured.err.splitlines()) == 1


# -- the command line ------------------------------------------------------------------------------
@pytest.mark.parametrize("args, expected", [
    (["--step-length", "-0.2"], "error: --step-length: step length -0.2 m is outside [0.08, 0.8] m"),
    (["--sweep", "0.3", "2.0"], "error: --sweep: step length 2.0 m is outside [0.08, 0.8] m"),
    (["--speed", "5"], "error: --speed: speed 5.0 m/s is outside (0, 1.5] m/s"),
    (["--step-length", "0.4", "--degree", "9"], "error: --degree: degree must be <= 8, got 9"),
    (["--step-length", "0.4", "--torque-limit", "-5"], "error: --torque-limit: torque_limit = -5.0 must be positive"),
    (["--step-length", "0.4", "--mu", "0"], "error: --mu: mu = 0.0 must be positive"),
    (["--step-length", "0.4", "--clearance", "-0.01"], "error: --clearance: clearance = -0.01 must be >= 0"),
    (["--step-length", "0.4", "--zmp-travel", "0.5"],
     "error: --zmp-travel: a ZMP travel of 0.5 m does not fit between -0.04 and 0.18 m on the sole"),
    (["--step-length", "0.4", "--max-iter", "0"], "error: --max-iter must be >= 1, got 0"),
    # a sweep refuses a bad setting before it prints its first step length
    (["--sweep", "0.3", "0.4", "--mu", "0"], "error: --mu: mu = 0.0 must be positive"),
])
def test_a_design_error_names_its_option(args, expected, capsys):
    assert design_cli.main(args) == 2
    captured = capsys.readouterr()
    assert captured.err == expected + "\n" and captured.out == ""


def test_help_lists_friction_clearances_and_the_allowed_step_lengths_with_units_and_defaults():
    text = " ".join(design_cli.parser().format_help().split())
    for words in ("--mu MU friction coefficient mu [-]", "(default 0.7)",
                  "--clearance M swing heel and toe clearance at mid-step [m]", "(default 0.02)",
                  "requested step length [m], in [0.08, 0.8]", "in (0, 1.5]", "3 to 8 (default 4)",
                  "ZMP and impulse centre of pressure 0.02 m inside heel and toe"):
        assert words in text, words


def test_the_repository_wrapper_runs_the_same_command_under_its_own_name():
    p = _cli("--help")
    assert p.returncode == 0 and p.stdout.startswith("usage: python -m scripts.design_gait ")
    assert p.stdout.split("\n", 1)[1] == design_cli.parser("python -m scripts.design_gait").format_help().split(
        "\n", 1)[1]


# -- exact derivatives (zmp_pathfollow.derivatives) against central differences --------------------
def _central4(f, h: float):
    """Fourth-order central difference (-f(2h) + 8 f(h) - 8 f(-h) + f(-2h)) / 12h: truncation h⁴ f⁽⁵⁾/30,
    so at h = 1e-3 it resolves a first derivative to about 1e-10 relative on these smooth maps."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


#: The partials' largest error against `_central4` at h = 1e-3, relative to the partial's largest entry
#: (measured: 4e-10 on the path terms, 5e-10 on the impact terms).
DERIVATIVE_RTOL = 1e-8


def offset_urdf(tmp_dir: Path) -> Path:
    """The shipped URDF with legs that are not in line: hips 0.03 m forward and 0.02 m down of the
    torso's origin, knees 0.02 m forward of the hips, ankles 0.015 m behind the knees, the sole frame
    0.01 m forward of the ankle (both legs alike, so the leg swap still maps a step onto the next)."""
    import xml.etree.ElementTree as ET

    from zmp_pathfollow.description import DEFAULT_URDF

    tree = ET.parse(DEFAULT_URDF)
    moves = {"hip": (0.03, -0.02), "knee": (0.02, -0.4), "ankle": (-0.015, -0.4), "sole_joint": (0.01, -0.08)}
    for joint in tree.getroot().findall("joint"):
        name = joint.get("name")
        for key, (x, z) in moves.items():
            if name.endswith(key):
                origin = joint.find("origin")
                y = origin.get("xyz").split()[1]
                origin.set("xyz", f"{x} {y} {z}")
    path = tmp_dir / "offset_legs.urdf"
    tree.write(path)
    return path


@pytest.fixture(scope="module")
def offset_biped(tmp_path_factory):
    from zmp_pathfollow.model import Biped

    return Biped(offset_urdf(tmp_path_factory.mktemp("urdf")))


def test_path_terms_equal_the_path_dynamics_and_their_partials_central_differences(biped, shipped):
    """α, β, a·q_d' and the w-affine wrench and torques of `derivatives.path_terms` equal
    `analysis.path_dynamics` to round-off, and every partial (in q, q', q'', l) equals a fourth-order
    central difference to DERIVATIVE_RTOL."""
    from zmp_pathfollow import derivatives

    s = np.linspace(0.05, 0.95, 5)
    q, dq, ddq = shipped.path_grid(s)
    l = shipped.zmp(s)
    terms = derivatives.path_terms(biped, "left", q, dq, ddq, l)
    ref = analysis.path_dynamics(biped, shipped, "left", s)
    for mine, theirs in ((terms.alpha, ref.alpha), (terms.beta, ref.beta), (terms.denominator, ref.denominator),
                         (terms.f_w[:, 3:], ref.tau_w), (terms.f_0[:, 3:], ref.tau_0),
                         (terms.f_w[:, :3], ref.wrench_w), (terms.f_0[:, :3], ref.wrench_0)):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12 * max(1.0, np.abs(theirs).max()))
    names = ("denominator", "alpha", "beta", "f_w", "f_0")
    # a partial that vanishes identically (∂(a·q_d')/∂q'') is held to the scale of its siblings
    scales = {n: max(np.abs(p[n]).max() for p in (terms.d_q, terms.d_dq, terms.d_ddq)) for n in names}
    for which, partials in enumerate((terms.d_q, terms.d_dq, terms.d_ddq)):
        for k in range(6):
            def moved(e, name, which=which, k=k):
                args = [q.copy(), dq.copy(), ddq.copy()]
                args[which][:, k] += e
                return getattr(derivatives.path_terms(biped, "left", *args, l), name)
            for name in names:
                scale = scales[name]
                err = np.abs(_central4(lambda e, name=name: moved(e, name), 1e-3) - partials[name][..., k]).max()
                assert err <= DERIVATIVE_RTOL * scale, (which, k, name, err / scale)
    for name in names:
        num = _central4(lambda e, name=name: getattr(derivatives.path_terms(biped, "left", q, dq, ddq, l + e), name),
                        1e-3)
        assert np.abs(num - terms.d_l[name]).max() <= DERIVATIVE_RTOL * np.abs(terms.d_l[name]).max(), name


@pytest.mark.parametrize("which", ["shipped", "offset"])
def test_impact_terms_equal_the_impact_map_and_their_derivative_central_differences(biped, offset_biped, shipped,
                                                                                     which):
    """The re-rooted KKT impact of `derivatives.impact_terms` equals `analysis.impact_map` (the floating
    model's) to round-off, in-line legs or offset ones, and its derivative in q equals central
    differences."""
    from zmp_pathfollow import derivatives

    robot = biped if which == "shipped" else offset_biped
    q1 = shipped.path(1.0)[0]
    terms = derivatives.impact_terms(robot, "left", q1)
    ref = analysis.impact_map(robot, "left", q1)
    for name in ("Delta", "impulse", "old_stance_rate", "landing_rate"):
        np.testing.assert_allclose(getattr(terms, name), getattr(ref, name), rtol=0, atol=1e-11)
        d = getattr(terms, "d_" + name)
        for k in range(6):
            def moved(e, name=name, k=k):
                qq = q1.copy()
                qq[k] += e
                return getattr(derivatives.impact_terms(robot, "left", qq), name)
            err = np.abs(_central4(moved, 1e-3) - d[..., k]).max()
            assert err <= DERIVATIVE_RTOL * np.abs(d).max(), (name, k, err)


@pytest.mark.parametrize("side", ["left", "right"])
def test_planar_chain_is_pinocchios_kinematics_for_in_line_and_offset_legs(biped, offset_biped, rng, side):
    """The chain read from the URDF's placements gives the swing sole's pose (Pinocchio's frame
    placement), its rate J q' (Pinocchio's frame velocity), the torso pitch (the floating base's) and
    ∂J/∂q (central differences of J), for the shipped legs and for offset ones."""
    from zmp_pathfollow.derivatives import PlanarChain

    for robot in (biped, offset_biped):
        chain = PlanarChain.of(robot, side)
        q = rng.uniform(-0.6, 0.6, (4, 6))
        dq = rng.normal(0.0, 1.0, (4, 6))
        c = chain.poses(q, hessian=True)
        for qi, dqi, pose, J, torso in zip(q, dq, c.pose, c.jacobian, c.torso_pitch, strict=True):
            q_f = robot.configuration(side, qi)
            np.testing.assert_allclose(pose, robot.sole_pose(other_side(side), q_f), rtol=0, atol=1e-14)
            np.testing.assert_allclose(J @ dqi, robot.support(side, qi, dqi).swing_velocity, rtol=0, atol=1e-13)
            assert torso == pytest.approx(q_f[2], abs=1e-14)
        for k in range(6):
            def jac(e, k=k, q=q, chain=chain):
                qq = q.copy()
                qq[:, k] += e
                return chain.poses(qq).jacobian
            assert np.abs(_central4(jac, 1e-3) - c.hessian[..., k]).max() <= 1e-9
