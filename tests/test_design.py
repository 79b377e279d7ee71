"""Gait designer: the parametrisation is impact-compatible and lands flat by construction, the shipped
gait meets every design constraint on a fine grid, and SLSQP finds feasible gaits (step length and speed)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zmp_pathfollow import analysis, design
from zmp_pathfollow.errors import DesignError
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.description import other_side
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
    for s, q in zip(design._interior_points(degree), qi):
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
        design.design_gait(biped, step_length=step_length, speed=speed)


def test_initial_guess_is_inverse_kinematics_of_a_cartesian_gait(biped):
    geom = design._leg_geometry(biped)
    assert (geom.femur, geom.tibia, geom.ankle_height) == pytest.approx((0.4, 0.4, 0.08))
    q = design._ik_posture(geom, 0.5, 0.4, 0.8, 0.06)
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
    report = design.constraint_report(biped, side, SHIPPED_SETTINGS, shipped, rmap, fine, fine.step_length, None)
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
    start_cost = design._cost(base.return_map, design._orbit_arrays(biped, base.return_map), base.step_length)
    target = round(base.speed + 0.03, 3)
    r = design.design_gait(biped, speed=target, warm_start=shipped, settings=SHIPPED_SETTINGS, max_iterations=30,
                           restarts=0, refinements=0)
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
    report = design.constraint_report(biped, "left", design.DesignSettings(), gait, rmap, fine, 0.5, None)
    bad = [str(c) for c in report if (c.fine_margin > 1e-9 if c.equality else c.fine_margin < -1e-9)]
    assert not bad, "\n".join(bad)
    cost = design._cost(fine.return_map, design._orbit_arrays(biped, fine.return_map), fine.step_length)
    assert cost == pytest.approx(_cost_in_time(fine), rel=1e-3), "spectral cost in s = trapezoid in t"
    assert f"cost {cost:.6g}"[:10] in p.stdout


def test_closed_form_swing_sole_matches_pinocchio_kinematics(biped, rng):
    geom = design._leg_geometry(biped)
    q = rng.uniform(-0.8, 0.8, (6, 6))
    pose = design.planar_swing_sole(geom, q)
    for side in ("left", "right"):
        for qi, p in zip(q, pose):
            np.testing.assert_allclose(biped.sole_pose(other_side(side), biped.configuration(side, qi)), p,
                                       atol=1e-14)
