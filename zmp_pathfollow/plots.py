"""Figures of a walk (matplotlib, Agg canvas, no display and no pyplot global state).

The paper's figures: the ground reaction over a step (Fig. 3), the joint path q_d(s) (Fig. 5), the ZMP
along the sole and its error |l - l_d(s)| on a log scale (Fig. 6), the (s, ṡ) phase plane converging to
the periodic orbit (Fig. 7); and three that show why it walks: ṡ before each impact against the
analytic return map (docs/method.md, "Zero dynamics and the return map"), the joint torques, and the
tracking errors on a log scale (finite-time convergence: they drop to round-off within a step).

Every function takes plain arrays through small protocols (a simulation log, its step records, the
analytic orbit), returns a `matplotlib.figure.Figure`, and `write_figures` saves them all as PNG.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .description import ROLES, RobotDescription
from .gait import Gait

if TYPE_CHECKING:  # annotations only: the figures read these fields, duck-typed
    from .analysis import OrbitAnalysis
    from .disturbance import ForceRecord, PushRecord
    from .simulate import SimulationLog, StepRecord
    from .speed import SpeedDecision

#: Figure size [inch] and resolution [dot/inch] of the written PNGs; Fig. 6 is taller (two panels).
FIG_SIZE = (7.0, 4.2)
ZMP_FIG_SIZE = (7.0, 5.6)
DPI = 130
#: Errors below this are drawn at this value on the log scale [rad] (an exact zero has no logarithm).
ERROR_FLOOR = 1e-16
#: ZMP errors below this are drawn at this value on the log scale [m]: below the spacing of doubles
#: near the sole's 0.1 m (about 1.4e-17 m), so round-off errors stay above it and exact zeros sit on it.
ZMP_ERROR_FLOOR = 1e-18
#: Legend label of the dotted segments of Fig. 7 that join one step's end to the next one's start.
IMPACT_LABEL = r"impact ($\dot s^- \to \dot s^+$, $s$ back to 0)"

_ROLE_LABELS = tuple(r.replace("_", " ") for r in ROLES)
_ROLE_STYLE = tuple((c, ls) for ls in ("-", "--") for c in ("C0", "C1", "C2"))


def _figure(title: str, size: tuple[float, float] = FIG_SIZE) -> tuple[Figure, object]:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _step_boundaries(ax: object, steps: Sequence[StepRecord]) -> None:
    """Thin vertical lines at each impact."""
    for st in steps:
        ax.axvline(st.t_start + st.duration, color="0.6", lw=0.6, zorder=0)


def _broken_at_impacts(log: SimulationLog, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) with a NaN between steps, so that a curve is not joined across an impact's jump."""
    t = np.asarray(log.t, dtype=float)
    y = np.asarray(y, dtype=float)
    cut = np.flatnonzero(np.diff(np.asarray(log.step)) != 0) + 1
    return np.insert(t, cut, np.nan), np.insert(y, cut, np.nan)


def _step_mask(log: SimulationLog, index: int) -> np.ndarray:
    return np.asarray(log.step) == index


def ground_reaction(log: SimulationLog, steps: Sequence[StepRecord], orbit: OrbitAnalysis | None = None) -> Figure:
    """Fig. 3: ground reaction (R_x, R_z) over the last walked step, against the periodic orbit's."""
    index = int(steps[-1].index) if steps else int(np.max(log.step))
    mask = _step_mask(log, index)
    t = np.asarray(log.t)[mask]
    r = np.asarray(log.reaction)[mask]
    fig, ax = _figure(f"Fig. 3 - ground reaction over step {index}")
    t0 = t[0] if t.size else 0.0
    ax.plot(t - t0, r[:, 1], color="C0", label="$R_z$ (normal), simulated")
    ax.plot(t - t0, r[:, 0], color="C3", label="$R_x$ (tangential), simulated")
    if orbit is not None:
        o = orbit.orbit
        ax.plot(o.t, o.R_z, color="k", ls="--", lw=1.0, label="periodic orbit (analytic)")
        ax.plot(o.t, o.R_x, color="k", ls="--", lw=1.0)
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_xlabel("time since the step began [s]")
    ax.set_ylabel("force on the stance foot [N]")
    ax.legend(loc="best", fontsize=8)
    return fig


def joint_path(gait: Gait, samples: int = 201) -> Figure:
    """Fig. 5: the reference path q_d(s) of every joint, in roles."""
    s = np.linspace(0.0, 1.0, samples)
    q = gait.path_grid(s)[0]
    fig, ax = _figure("Fig. 5 - joint reference path $q_d(s)$")
    for i, label in enumerate(_ROLE_LABELS):
        color, ls = _ROLE_STYLE[i]
        ax.plot(s, q[:, i], color=color, ls=ls, label=label)
    ax.set_xlabel("path parameter $s$ [-]")
    ax.set_ylabel("joint angle [rad]")
    ax.set_xlim(0.0, 1.0)
    ax.legend(loc="best", fontsize=8, ncol=2)
    return fig


def zmp(log: SimulationLog, steps: Sequence[StepRecord], robot: RobotDescription) -> Figure:
    """Fig. 6: the ZMP along the stance sole, actual and desired, with the heel and toe; below it, the
    error |l - l_d(s)| on a log scale (exact zeros at `ZMP_ERROR_FLOOR`).

    With an exact model the two ZMP curves coincide to round-off: the desired one is drawn dashed over
    the actual one so that both stay visible, and only the error panel shows how close they are.
    """
    fig = Figure(figsize=ZMP_FIG_SIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_err = fig.subplots(2, 1, sharex=True, height_ratios=(2.0, 1.0))
    ax.set_title("Fig. 6 - ZMP along the stance sole")
    ax.axhspan(robot.heel_x, robot.toe_x, color="0.92", zorder=0)
    ax.axhline(robot.toe_x, color="0.35", lw=1.0, ls=":", label=f"toe ({robot.toe_x:+.2f} m)")
    ax.axhline(robot.heel_x, color="0.35", lw=1.0, ls="-.", label=f"heel ({robot.heel_x:+.2f} m)")
    ax.plot(*_broken_at_impacts(log, log.zmp), color="C3", lw=2.2, zorder=2,
            label="actual (ground wrench of the plant)")
    ax.plot(*_broken_at_impacts(log, log.zmp_desired), color="k", ls="--", lw=1.2, zorder=3,
            label="desired $l_d(s)$")
    ax.set_ylabel("ZMP from the stance ankle [m]")
    margin = 0.1 * robot.foot_length
    ax.set_ylim(robot.heel_x - margin, robot.toe_x + margin)
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    error = np.abs(np.asarray(log.zmp, dtype=float) - np.asarray(log.zmp_desired, dtype=float))
    ax_err.semilogy(*_broken_at_impacts(log, np.maximum(error, ZMP_ERROR_FLOOR)), color="C3", lw=1.0,
                    label=r"$|l - l_d(s)|$")
    ax_err.axhline(ZMP_ERROR_FLOOR, color="0.35", lw=0.8, ls=":",
                   label=f"exact zero (drawn at {ZMP_ERROR_FLOOR:.0e} m)")
    # a failing sample's ZMP may be NaN or ±inf (R_z = 0): the scale is set by the finite errors
    finite = error[np.isfinite(error)]
    ax_err.set_ylim(ZMP_ERROR_FLOOR / 3.0, max(1e-12, 3.0 * float(np.max(finite))) if finite.size else 1e-12)
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel("ZMP error [m]")
    ax_err.legend(loc="upper right", fontsize=8, ncol=2)
    for a in (ax, ax_err):
        a.grid(True, alpha=0.3)
        _step_boundaries(a, steps)
    _rotation_windows(ax, steps)
    return fig


def _rotation_windows(ax: object, steps: Sequence[StepRecord]) -> None:
    """Shade each step's rotation phase (heel up, the ZMP at the toe), from s_r to the touchdown."""
    label = "foot on its toe (heel up)"
    for st in steps:
        start = getattr(st, "rotation_start_time", float("nan"))
        if np.isfinite(start):
            ax.axvspan(start, st.t_start + st.duration, color="C1", alpha=0.12, lw=0, label=label)
            label = None
    if label is None:
        ax.legend(loc="upper right", fontsize=8, ncol=2)


def foot_rotation(log: SimulationLog, steps: Sequence[StepRecord], gait: Gait) -> Figure:
    """The rotation phase: the stance foot's pitch θ_f against the path's θ_d(s) (top), and the stance
    foot's normal force R_z (bottom), on the flat sole up to s_r and on the toe edge after it."""
    fig = Figure(figsize=ZMP_FIG_SIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_f = fig.subplots(2, 1, sharex=True)
    ax.set_title("Stance foot rotation about its toe")
    pitch = np.asarray(log.foot_pitch, dtype=float)
    desired = gait.foot_rotation.pitch(np.asarray(log.s, dtype=float))[0]
    ax.plot(*_broken_at_impacts(log, pitch), color="C1", lw=2.2, label=r"actual $\theta_f$")
    ax.plot(*_broken_at_impacts(log, desired), color="k", ls="--", lw=1.2, label=r"desired $\theta_d(s)$")
    ax.set_ylabel("foot pitch, heel up [rad]")
    r_z = np.asarray(log.reaction, dtype=float)[:, 1]
    on_toe = pitch > 0.0
    ax_f.plot(*_broken_at_impacts(log, np.where(on_toe, np.nan, r_z)), color="C0", lw=1.5, label="flat sole $R_z$")
    ax_f.plot(*_broken_at_impacts(log, np.where(on_toe, r_z, np.nan)), color="C1", lw=1.5, label="toe $R_z$")
    ax_f.set_ylabel("normal force [N]")
    ax_f.set_xlabel("time [s]")
    for a in (ax, ax_f):
        a.grid(True, alpha=0.3)
        _step_boundaries(a, steps)
        a.legend(loc="upper left", fontsize=8)
    return fig


def phase_plane(log: SimulationLog, orbit: OrbitAnalysis | None = None) -> Figure:
    """Fig. 7: (s, ṡ) of every step, converging to the analytic periodic orbit; impacts dotted (one
    legend entry for them all)."""
    s = np.asarray(log.s)
    ds = np.asarray(log.ds)
    step = np.asarray(log.step)
    indices = np.unique(step)
    fig, ax = _figure("Fig. 7 - phase plane of the zero dynamics")
    colours = colormaps["viridis"](np.linspace(0.0, 0.85, max(len(indices), 1)))
    ends = []
    for colour, k in zip(colours[:len(indices)], indices, strict=True):
        m = step == k
        ax.plot(s[m], ds[m], color=colour, lw=1.2, label=f"step {k}" if len(indices) <= 12 else None)
        ends.append(((s[m][0], ds[m][0]), (s[m][-1], ds[m][-1])))
    for j, ((_, before), (after, _)) in enumerate(pairwise(ends)):
        ax.plot([before[0], after[0]], [before[1], after[1]], color="0.5", ls=":", lw=0.8,
                label=IMPACT_LABEL if j == 0 else None)
    if orbit is not None:
        ax.plot(orbit.orbit.s, orbit.orbit.sdot, color="C3", ls="--", lw=2.0, label="periodic orbit (analytic)")
    ax.set_xlabel("path parameter $s$ [-]")
    ax.set_ylabel(r"$\dot s$ [1/s]")
    ax.set_xlim(-0.02, 1.02)
    ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


#: What the return-map figure says when the walk reached no impact.
NO_IMPACT_NOTE = "no step completed: the walk ended before its first impact,\nso there is no simulated ṡ⁻ to compare"


def return_map(steps: Sequence[StepRecord], orbit: OrbitAnalysis) -> Figure:
    """ṡ before each impact: simulated, predicted by the analytic return map from the first, fixed point.

    A walk that ended before its first impact still gets the figure, with the fixed point and
    `NO_IMPACT_NOTE` written in the axes, so that a fall does not leave the file silently missing.
    """
    k = np.array([st.index for st in steps], dtype=float)
    sim = np.array([st.sdot_before_impact for st in steps], dtype=float)
    fig, ax = _figure(r"$\dot s$ before impact: walk against the analytic return map")
    ax.axhline(orbit.sdot_before_impact, color="k", ls="--", lw=1.0,
               label=rf"fixed point $\dot s^-_*$ = {orbit.sdot_before_impact:.4f} 1/s")
    if sim.size:
        pred = orbit.predict_sdot_before_impact(float(sim[0]), len(sim) - 1)
        ax.plot(k, pred, "s", mfc="none", color="C3", ms=8,
                label=rf"return map from step {int(k[0])} ($\lambda$ = {orbit.eigenvalue:.3f})")
        ax.plot(k, sim, "o-", color="C0", ms=4, label="simulated walk")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    else:
        ax.text(0.5, 0.3, NO_IMPACT_NOTE, transform=ax.transAxes, ha="center", va="center", fontsize=9,
                bbox={"facecolor": "white", "edgecolor": "0.6"})
        ax.set_xlim(-0.5, 0.5)
        ax.set_xticks([0])
    ax.set_xlabel("step [-]")
    ax.set_ylabel(r"$\dot s^-$ [1/s]")
    ax.legend(loc="best", fontsize=8)
    return fig


def torques(log: SimulationLog, steps: Sequence[StepRecord]) -> Figure:
    """Joint torques τ(t) in roles (stance/swing swap at each impact)."""
    tau = np.asarray(log.tau)
    fig, ax = _figure("Joint torques")
    _step_boundaries(ax, steps)
    for i, label in enumerate(_ROLE_LABELS):
        color, ls = _ROLE_STYLE[i]
        ax.plot(*_broken_at_impacts(log, tau[:, i]), color=color, ls=ls, lw=1.0, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque [N·m]")
    ax.legend(loc="best", fontsize=8, ncol=2)
    return fig


def tracking_errors(log: SimulationLog, gait: Gait, steps: Sequence[StepRecord]) -> Figure:
    """|q_d(s) - q| per joint on a log scale.

    Finite-time convergence shows as a plunge by orders of magnitude within a fraction of the first step
    (an exponential one would be a straight line), down to the integrator's resolution.
    """
    e = np.abs(gait.path_grid(np.asarray(log.s))[0] - np.asarray(log.q))
    fig, ax = _figure("Tracking errors $|q_d(s) - q|$ (finite-time convergence)")
    _step_boundaries(ax, steps)
    for i, label in enumerate(_ROLE_LABELS):
        color, ls = _ROLE_STYLE[i]
        ax.semilogy(*_broken_at_impacts(log, np.maximum(e[:, i], ERROR_FLOOR)), color=color, ls=ls, lw=1.0,
                    label=label)
    positive = e[e > 0.0]
    bottom = max(ERROR_FLOOR / 2, 0.2 * float(np.percentile(positive, 1))) if positive.size else ERROR_FLOOR / 2
    ax.set_ylim(bottom, max(1.0, 2.0 * float(np.max(e))) if e.size else 1.0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint error [rad]")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    return fig


@dataclass(frozen=True)
class Figures:
    """PNG files written by `write_figures`, by name."""

    paths: dict[str, Path]

    def __iter__(self) -> Iterator[Path]:
        return iter(self.paths.values())


def disturbances(log: SimulationLog, steps: Sequence[StepRecord], records: Sequence[PushRecord | ForceRecord],
                 robot: RobotDescription, orbit: OrbitAnalysis | None = None) -> Figure:
    """The walk through its pushes and forces: the ZMP against l_d(s) on the sole (top) and ṡ against
    the orbit's ṡ⁺* … ṡ⁻* band (bottom), a vertical line and the impulse at each impulsive push, a
    shaded window and the force over each finite push or force."""
    fig = Figure(figsize=ZMP_FIG_SIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_s = fig.subplots(2, 1, sharex=True)
    ax.set_title("ZMP and path rate through the pushes")
    ax.axhspan(robot.heel_x, robot.toe_x, color="0.92", zorder=0)
    ax.plot(*_broken_at_impacts(log, log.zmp), color="C3", lw=2.0, label="actual ZMP")
    ax.plot(*_broken_at_impacts(log, log.zmp_desired), color="k", ls="--", lw=1.0, label="desired $l_d(s)$")
    ax.set_ylabel("ZMP from the stance ankle [m]")
    margin = 0.1 * robot.foot_length
    ax.set_ylim(robot.heel_x - margin, robot.toe_x + margin)
    ax_s.plot(*_broken_at_impacts(log, log.ds), color="C0", lw=1.5, label=r"$\dot s$")
    if orbit is not None and np.isfinite(orbit.sdot_before_impact):
        ax_s.axhspan(orbit.sdot_after_impact, orbit.sdot_before_impact, color="C0", alpha=0.1,
                     label=r"periodic orbit's $\dot s^+ \ldots \dot s^-$")
    ax_s.set_ylabel(r"$\dot s$ [1/s]")
    ax_s.set_xlabel("time [s]")
    labelled = set()
    for r in records:
        if r.impulsive:  # a `PushRecord`: the velocities jumped
            label, text = "push", "P = ({:+g}, {:+g}) N s".format(*r.push.impulse)
            for a in (ax, ax_s):
                a.axvline(r.time, color="C2", lw=1.2, label=label if a is ax and label not in labelled else None)
        else:
            label, text = "force on the torso", "F = ({:+.4g}, {:+.4g}) N".format(*r.force)
            for a in (ax, ax_s):
                a.axvspan(r.time, r.time + r.duration, color="C2", alpha=0.25,
                          label=label if a is ax and label not in labelled else None)
        labelled.add(label)
        ax.annotate(text, (r.time, robot.toe_x), xytext=(4, -12), textcoords="offset points", fontsize=8,
                    color="C2")
    for a in (ax, ax_s):
        a.grid(True, alpha=0.3)
        _step_boundaries(a, steps)
        a.legend(loc="upper right", fontsize=8)
    return fig


def speed_regulation(steps: Sequence[StepRecord], decisions: Sequence[SpeedDecision],
                     robot: RobotDescription) -> Figure:
    """The regulated walk step by step: each step's speed (length / duration) against its target
    (top), and the ZMP path the regulator chose for it, start and end, on the sole (bottom)."""
    fig = Figure(figsize=ZMP_FIG_SIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_z = fig.subplots(2, 1, sharex=True)
    chosen = {d.step: d for d in decisions}
    k = np.array([st.index for st in steps if st.index in chosen])
    speed = np.array([st.length / st.duration for st in steps if st.index in chosen])
    ax.set_title("Speed regulated through the ZMP path")
    ax.step(k, [chosen[i].target_speed for i in k], where="mid", color="k", ls="--", lw=1.0, label="target")
    ax.plot(k, speed, "o-", color="C0", ms=4, label="step speed (length / duration)")
    ax.set_ylabel("speed [m/s]")
    ax_z.axhspan(robot.heel_x, robot.toe_x, color="0.92", zorder=0, label="sole")
    ax_z.plot(k, [chosen[i].zmp_start for i in k], "s-", color="C2", ms=4, label="ZMP path start $l_d(0)$")
    ax_z.plot(k, [chosen[i].zmp_end for i in k], "^-", color="C3", ms=4, label="ZMP path end $l_d(1)$")
    ax_z.set_ylabel("ZMP from the stance ankle [m]")
    ax_z.set_xlabel("step")
    ax_z.xaxis.set_major_locator(MaxNLocator(integer=True))
    for a in (ax, ax_z):
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=8)
    return fig


def write_figures(directory: str | Path, log: SimulationLog, steps: Sequence[StepRecord], gait: Gait,
                  robot: RobotDescription, orbit: OrbitAnalysis | None = None,
                  pushes: Sequence[PushRecord | ForceRecord] = (),
                  decisions: Sequence[SpeedDecision] = ()) -> Figures:
    """Draw every figure and save it as `<directory>/<name>.png` (directory created if needed)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "fig3_ground_reaction": lambda: ground_reaction(log, steps, orbit),
        "fig5_joint_path": lambda: joint_path(gait),
        "fig6_zmp": lambda: zmp(log, steps, robot),
        "fig7_phase_plane": lambda: phase_plane(log, orbit),
        "joint_torques": lambda: torques(log, steps),
        "tracking_errors": lambda: tracking_errors(log, gait, steps),
    }
    if orbit is not None:
        figures["return_map"] = lambda: return_map(steps, orbit)
    if pushes:
        figures["disturbances"] = lambda: disturbances(log, steps, pushes, robot, orbit)
    if decisions:
        figures["speed_regulation"] = lambda: speed_regulation(steps, decisions, robot)
    if gait.foot_rotation is not None and log.foot_pitch is not None:
        figures["foot_rotation"] = lambda: foot_rotation(log, steps, gait)
    paths = {}
    for name, draw in figures.items():
        path = out / f"{name}.png"
        draw().savefig(path)
        paths[name] = path
    return Figures(paths=paths)
