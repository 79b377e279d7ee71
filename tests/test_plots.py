"""The figures: every PNG is written, and each plots the data it claims to (its curves' line data are
checked against the log and the orbit they were drawn from, computed here by other routes)."""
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
#: ṡ⁻ of the stand-in walk's steps [1/s]: near, but not on, what the stand-in map predicts.
SDOT_MINUS = (2.0, 1.83, 1.72)
#: What the stand-in map w⁻ -> λ w⁻ + (1 - λ) w* predicts from ṡ⁻_0 = 2, worked by hand:
#: w = 4, then 0.5 * 4 + 0.5 * 2.56 = 3.28, then 0.5 * 3.28 + 1.28 = 2.92 [1/s²].
PREDICTED = (2.0, 3.28 ** 0.5, 2.92 ** 0.5)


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
    sdm = np.array(SDOT_MINUS)
    ds = sdm[step] * (0.9 + 0.1 * s)
    log = SimpleNamespace(
        t=t, q=q_d - error, dq=np.zeros((len(t), 6)), s=s, ds=ds,
        tau=40.0 * np.sin(np.outer(t, np.arange(1, 7))), zmp=gait.zmp(s) + 1e-4 * error[:, 0],
        zmp_desired=gait.zmp(s), reaction=np.c_[30.0 * np.sin(2 * np.pi * s), 383.0 + 40.0 * np.cos(2 * np.pi * s)],
        step=step)
    steps = tuple(SimpleNamespace(index=k, t_start=k * STEP_TIME, duration=STEP_TIME, sdot_before_impact=sdm[k])
                  for k in range(STEPS))
    so = np.linspace(0.0, 1.0, 50)
    samples = SimpleNamespace(s=so, t=so * STEP_TIME, sdot=SDOT_STAR * (0.9 + 0.1 * so),
                              R_x=30.0 * np.sin(2 * np.pi * so), R_z=383.0 + 40.0 * np.cos(2 * np.pi * so))

    def predict(sdot0: float, n: int) -> np.ndarray:
        w = [sdot0 ** 2]
        for _ in range(n):
            w.append(LAMBDA * w[-1] + (1.0 - LAMBDA) * SDOT_STAR ** 2)
        return np.sqrt(w)

    orbit = SimpleNamespace(sdot_before_impact=SDOT_STAR, eigenvalue=LAMBDA, orbit=samples,
                            predict_sdot_before_impact=predict)
    return SimpleNamespace(log=log, steps=steps, gait=gait, orbit=orbit)


def _curves(ax) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Label -> (x, y) of every line of the axes."""
    return {line.get_label(): (np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
            for line in ax.lines}


def _unbroken(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A curve without the NaNs that break it at the impacts."""
    keep = ~(np.isnan(x) | np.isnan(y))
    return x[keep], y[keep]


def test_every_figure_is_written_as_a_png_of_the_figure_size(walk, tmp_path):
    figs = plots.write_figures(tmp_path / "figs", walk.log, walk.steps, walk.gait, RobotDescription(), walk.orbit)
    assert set(figs.paths) == {"fig3_ground_reaction", "fig5_joint_path", "fig6_zmp", "fig7_phase_plane",
                               "joint_torques", "tracking_errors", "return_map"}
    for name, path in figs.paths.items():
        size = plots.ZMP_FIG_SIZE if name == "fig6_zmp" else plots.FIG_SIZE
        img = Image.open(path)
        assert img.size == (round(size[0] * plots.DPI), round(size[1] * plots.DPI)), name
        assert (np.asarray(img.convert("L")) < 200).mean() > 0.01, f"{name} looks blank"


def test_ground_reaction_figure_draws_the_last_step_and_the_orbit(walk):
    curves = _curves(plots.ground_reaction(walk.log, walk.steps, walk.orbit).axes[0])
    last = walk.log.step == STEPS - 1
    t, y = curves["$R_z$ (normal), simulated"]
    assert t == pytest.approx(walk.log.t[last] - (STEPS - 1) * STEP_TIME)
    assert y == pytest.approx(383.0 + 40.0 * np.cos(2 * np.pi * walk.log.s[last]))
    t, y = curves["$R_x$ (tangential), simulated"]
    assert y == pytest.approx(30.0 * np.sin(2 * np.pi * walk.log.s[last]))
    t, y = curves["periodic orbit (analytic)"]
    assert (t, y) == (pytest.approx(walk.orbit.orbit.t), pytest.approx(walk.orbit.orbit.R_z))


def test_joint_path_figure_draws_each_role_polynomial(walk):
    curves = _curves(plots.joint_path(walk.gait).axes[0])
    assert len(curves) == 6
    for i, (s, q) in enumerate(curves.values()):
        # the stand-in path is linear in s: coefficient column 1 times s plus column 2
        c = walk.gait.coefficients[i]
        assert s[0] == 0.0 and s[-1] == 1.0
        assert q == pytest.approx(c[1] * s + c[2], abs=1e-12)


def test_torque_figure_draws_each_joint_torque_broken_at_the_impacts(walk):
    curves = list(_curves(plots.torques(walk.log, walk.steps).axes[0]).values())
    curves = [c for c in curves if len(c[0]) > 2]  # not the impact markers
    assert len(curves) == 6
    for i, (t, tau) in enumerate(curves):
        assert np.isnan(tau).sum() == STEPS - 1
        t, tau = _unbroken(t, tau)
        assert tau == pytest.approx(40.0 * np.sin((i + 1) * walk.log.t))


def test_zmp_figure_draws_the_heel_and_toe_of_the_robot_and_both_zmp_curves(walk):
    robot = RobotDescription()
    ax = plots.zmp(walk.log, walk.steps, robot).axes[0]
    horizontals = {round(float(line.get_ydata()[0]), 6) for line in ax.lines
                   if len(set(np.round(line.get_ydata(), 9))) == 1}
    assert {robot.heel_x, robot.toe_x} <= horizontals
    curves = [line for line in ax.lines if len(line.get_xdata()) > 2]
    ys = [np.asarray(line.get_ydata())[~np.isnan(line.get_ydata())] for line in curves]
    assert any(np.allclose(y, walk.log.zmp) for y in ys) and any(np.allclose(y, walk.log.zmp_desired) for y in ys)


def test_zmp_figure_draws_the_desired_path_dashed_over_the_actual_one(walk):
    ax = plots.zmp(walk.log, walk.steps, RobotDescription()).axes[0]
    by_label = {line.get_label(): line for line in ax.lines}
    desired, actual = by_label["desired $l_d(s)$"], by_label["actual (ground wrench of the plant)"]
    assert _unbroken(*desired.get_data())[1] == pytest.approx(walk.gait.zmp(walk.log.s))
    # the curves coincide where the walk tracks l_d exactly: the desired one must stay visible
    assert desired.get_zorder() > actual.get_zorder() and desired.get_linestyle() == "--"
    assert desired.get_linewidth() < actual.get_linewidth()


def test_zmp_figure_has_an_error_panel_on_a_log_scale_with_exact_zeros_at_the_floor(walk):
    fig = plots.zmp(walk.log, walk.steps, RobotDescription())
    assert len(fig.axes) == 2
    ax = fig.axes[1]
    assert ax.get_yscale() == "log"
    t, err = _curves(ax)["$|l - l_d(s)|$"]
    assert np.isnan(err).sum() == STEPS - 1
    t, err = _unbroken(t, err)
    # the stand-in ZMP is off l_d by 1e-4 times the joint error, which falls linearly to 0 at 0.2 s
    expected = 1e-4 * 0.03 * np.clip(1.0 - t / 0.2, 0.0, None)
    moving = t < 0.19
    assert err[moving] == pytest.approx(expected[moving], rel=1e-9)
    assert np.all(err[t >= 0.2] == plots.ZMP_ERROR_FLOOR)
    assert ax.get_ylim()[0] < plots.ZMP_ERROR_FLOOR


def test_error_figure_plots_the_path_error_with_exact_zeros_at_the_floor(walk):
    ax = plots.tracking_errors(walk.log, walk.gait, walk.steps).axes[0]
    assert ax.get_yscale() == "log"
    first = next(line for line in ax.lines if len(line.get_ydata()) >= len(walk.log.t))
    t, y = np.asarray(first.get_xdata()), np.asarray(first.get_ydata())
    assert y[0] == pytest.approx(0.03)
    assert np.all(y[t >= 0.2] == plots.ERROR_FLOOR)
    assert np.isnan(y).sum() == STEPS - 1  # not joined across the impacts, where the roles swap


def test_return_map_figure_draws_the_walk_the_prediction_from_its_first_step_and_the_fixed_point(walk):
    ax = plots.return_map(walk.steps, walk.orbit).axes[0]
    curves = _curves(ax)
    k, sim = curves["simulated walk"]
    assert k == pytest.approx(range(STEPS)) and sim == pytest.approx(SDOT_MINUS)
    k, pred = next(v for label, v in curves.items() if label.startswith("return map from step 0"))
    assert k == pytest.approx(range(STEPS)) and pred == pytest.approx(PREDICTED, rel=1e-12)
    fixed = next(v for label, v in curves.items() if label.startswith("fixed point"))
    assert fixed[1] == pytest.approx([SDOT_STAR, SDOT_STAR])


def test_a_walk_without_an_impact_still_gets_its_return_map_saying_why(walk, tmp_path):
    figs = plots.write_figures(tmp_path, walk.log, (), walk.gait, RobotDescription(), walk.orbit)
    assert figs.paths["return_map"].is_file()
    ax = plots.return_map((), walk.orbit).axes[0]
    assert [t.get_text() for t in ax.texts] == [plots.NO_IMPACT_NOTE]
    assert [label for label in _curves(ax)] == [next(iter(_curves(ax)))]  # the fixed point alone
    assert next(iter(_curves(ax).values()))[1] == pytest.approx([SDOT_STAR, SDOT_STAR])


def test_phase_plane_draws_each_step_and_the_orbit(walk):
    ax = plots.phase_plane(walk.log, walk.orbit).axes[0]
    curves = _curves(ax)
    for k in range(STEPS):
        s, ds = curves[f"step {k}"]
        m = walk.log.step == k
        assert s == pytest.approx(walk.log.s[m]) and ds == pytest.approx(SDOT_MINUS[k] * (0.9 + 0.1 * walk.log.s[m]))
    s, ds = curves["periodic orbit (analytic)"]
    assert ds == pytest.approx(SDOT_STAR * (0.9 + 0.1 * s))


def test_phase_plane_draws_every_impact_jump_under_one_legend_entry(walk):
    ax = plots.phase_plane(walk.log, walk.orbit).axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend.count(plots.IMPACT_LABEL) == 1
    jumps = [line for line in ax.lines if len(line.get_xdata()) == 2]
    assert len(jumps) == STEPS - 1 and jumps[0].get_label() == plots.IMPACT_LABEL
    for k, line in enumerate(jumps):
        before, after = walk.log.step == k, walk.log.step == k + 1
        assert np.asarray(line.get_xdata()) == pytest.approx([walk.log.s[before][-1], walk.log.s[after][0]])
        assert np.asarray(line.get_ydata()) == pytest.approx([walk.log.ds[before][-1], walk.log.ds[after][0]])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_failing_samples_non_finite_zmp_leaves_the_error_panels_scale_to_the_finite_errors(walk, bad):
    """The sample where a walk fails is logged; with R_z = 0 its ZMP is NaN or ±inf. The panel still
    draws, scaled to the largest finite error (3 × 3e-6 m here), not to 1e-12 or an error."""
    zmp = np.array(walk.log.zmp, dtype=float)
    zmp[-1] = bad
    log = SimpleNamespace(**{**vars(walk.log), "zmp": zmp})
    ax = plots.zmp(log, walk.steps, RobotDescription()).axes[1]
    assert ax.get_ylim()[1] == pytest.approx(3.0 * 1e-4 * 0.03)


def test_the_disturbance_figure_draws_the_zmp_and_sdot_and_a_line_at_each_push_and_a_window_at_each_force(
        walk, tmp_path):
    push = SimpleNamespace(push=SimpleNamespace(impulse=(10.0, 0.0)), time=1.234, impulsive=True)
    force = SimpleNamespace(force=(30.0, 0.0), time=0.5, duration=0.1, impulsive=False)
    orbit = SimpleNamespace(**vars(walk.orbit), sdot_after_impact=0.8 * SDOT_STAR)
    fig = plots.disturbances(walk.log, walk.steps, (push,), RobotDescription(), orbit)
    top, bottom = fig.axes
    t, zmp = _unbroken(*_curves(top)["actual ZMP"])
    assert zmp == pytest.approx(walk.log.zmp) and t == pytest.approx(walk.log.t)
    t, ds = _unbroken(*_curves(bottom)[r"$\dot s$"])
    assert ds == pytest.approx(walk.log.ds)
    for ax in (top, bottom):
        assert any(np.allclose(line.get_xdata(), 1.234) for line in ax.lines)
    windowed = plots.disturbances(walk.log, walk.steps, (force, push), RobotDescription(), orbit)
    for ax in windowed.axes:  # the force's window shaded from its start to its end (axvspan's Rectangle)
        assert any(abs(p.get_x() - 0.5) < 1e-12 and abs(p.get_width() - 0.1) < 1e-12 for p in ax.patches)
    figs = plots.write_figures(tmp_path, walk.log, walk.steps, walk.gait, RobotDescription(), orbit, (push,))
    assert "disturbances" in figs.paths and figs.paths["disturbances"].is_file()
    assert "disturbances" not in plots.write_figures(tmp_path / "none", walk.log, walk.steps, walk.gait,
                                                     RobotDescription(), walk.orbit).paths
