"""The figures: every PNG is written and drawn, and each plots the data it claims to."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from zmp_pathfollow import plots
from zmp_pathfollow.description import RobotDescription
from zmp_pathfollow.gait import Gait

STEPS = 3
STEP_TIME = 0.5  # [s]
SDOT_STAR = 1.6  # [1/s] fixed point of the stand-in return map
LAMBDA = 0.5


def _gait() -> Gait:
    c = np.zeros((6, 3))
    c[:, 1] = np.linspace(-0.5, 0.5, 6)
    c[:, 2] = np.linspace(0.2, -0.2, 6)
    return Gait(coefficients=c, zmp_start=-0.02, zmp_end=0.12)


@pytest.fixture(scope="module")
def walk() -> SimpleNamespace:
    """A stand-in walk: a log with the fields a simulation log has, its steps and an orbit whose return
    map is w⁻ -> λ w⁻ + (1 - λ) w*."""
    gait = _gait()
    n_step = 100
    s = np.tile(np.linspace(0.0, 1.0, n_step, endpoint=False), STEPS)
    step = np.repeat(np.arange(STEPS), n_step)
    t = step * STEP_TIME + s * STEP_TIME
    q_d = gait.path_grid(s)[0]
    error = 0.03 * np.clip(1.0 - t / 0.2, 0.0, None)[:, None] * np.ones(6)  # reaches exactly 0 at 0.2 s
    sdm = np.sqrt(SDOT_STAR ** 2 + (2.0 ** 2 - SDOT_STAR ** 2) * LAMBDA ** np.arange(STEPS))
    ds = sdm[step] * (0.9 + 0.1 * s)
    log = SimpleNamespace(
        t=t, q=q_d - error, dq=np.zeros((len(t), 6)), s=s, ds=ds,
        tau=40.0 * np.sin(np.outer(t, np.arange(1, 7))), zmp=gait.zmp(s) + 1e-4 * error[:, 0],
        zmp_desired=gait.zmp(s), reaction=np.c_[30.0 * np.sin(2 * np.pi * s), 383.0 + 40.0 * np.cos(2 * np.pi * s)],
        step=step)
    steps = tuple(SimpleNamespace(index=k, t_start=k * STEP_TIME, duration=STEP_TIME, sdot_before_impact=sdm[k])
                  for k in range(STEPS))
    so = np.linspace(0.0, 1.0, 50)
    samples = SimpleNamespace(s=so, t=so * STEP_TIME, sdot=SDOT_STAR * (0.9 + 0.1 * so), R_x=30.0 * np.sin(2 * np.pi * so),
                              R_z=383.0 + 40.0 * np.cos(2 * np.pi * so))

    def predict(sdot0: float, n: int) -> np.ndarray:
        w = SDOT_STAR ** 2 + (sdot0 ** 2 - SDOT_STAR ** 2) * LAMBDA ** np.arange(n + 1)
        return np.sqrt(w)

    orbit = SimpleNamespace(sdot_before_impact=SDOT_STAR, eigenvalue=LAMBDA, orbit=samples,
                            predict_sdot_before_impact=predict)
    return SimpleNamespace(log=log, steps=steps, gait=gait, orbit=orbit)


def test_every_figure_is_written_as_a_drawn_png(walk, tmp_path):
    figs = plots.write_figures(tmp_path / "figs", walk.log, walk.steps, walk.gait, RobotDescription(), walk.orbit)
    assert set(figs.paths) == {"fig3_ground_reaction", "fig5_joint_path", "fig6_zmp", "fig7_phase_plane",
                               "joint_torques", "tracking_errors", "return_map"}
    for name, path in figs.paths.items():
        img = np.asarray(Image.open(path).convert("L"))
        assert img.shape[0] > 400 and img.shape[1] > 700, name
        # drawn, not blank: a good share of pixels is ink (axes, curves, labels)
        assert (img < 200).mean() > 0.01, f"{name} looks blank"


def test_zmp_figure_draws_the_heel_and_toe_of_the_robot_and_both_zmp_curves(walk):
    robot = RobotDescription()
    ax = plots.zmp(walk.log, walk.steps, robot).axes[0]
    horizontals = {round(float(line.get_ydata()[0]), 6) for line in ax.lines
                   if len(set(np.round(line.get_ydata(), 9))) == 1}
    assert {robot.heel_x, robot.toe_x} <= horizontals
    curves = [line for line in ax.lines if len(line.get_xdata()) > 2]
    ys = [np.asarray(line.get_ydata())[~np.isnan(line.get_ydata())] for line in curves]
    assert any(np.allclose(y, walk.log.zmp) for y in ys) and any(np.allclose(y, walk.log.zmp_desired) for y in ys)


def test_error_figure_plots_the_path_error_with_exact_zeros_at_the_floor(walk):
    ax = plots.tracking_errors(walk.log, walk.gait, walk.steps).axes[0]
    assert ax.get_yscale() == "log"
    first = next(line for line in ax.lines if len(line.get_ydata()) >= len(walk.log.t))
    t, y = np.asarray(first.get_xdata()), np.asarray(first.get_ydata())
    assert y[0] == pytest.approx(0.03)
    assert np.all(y[t >= 0.2] == plots.ERROR_FLOOR)
    assert np.isnan(y).sum() == STEPS - 1  # not joined across the impacts, where the roles swap


def test_return_map_figure_compares_the_walk_with_the_map_prediction(walk):
    ax = plots.return_map(walk.steps, walk.orbit).axes[0]
    data = {line.get_label(): np.asarray(line.get_ydata()) for line in ax.lines}
    sim = data["simulated walk"]
    pred = next(v for k, v in data.items() if k.startswith("return map"))
    assert sim == pytest.approx(pred)  # the stand-in walk obeys its own map exactly
    assert sim[-1] - SDOT_STAR < sim[0] - SDOT_STAR


def test_phase_plane_draws_each_step_and_the_orbit(walk):
    ax = plots.phase_plane(walk.log, walk.orbit).axes[0]
    labels = [line.get_label() for line in ax.lines]
    assert [f"step {k}" for k in range(STEPS)] == [lb for lb in labels if lb.startswith("step")]
    assert "periodic orbit (analytic)" in labels
