"""`zmp-walk`: walk a gait under the ZMP path-following controller and report it against the analytic return map.

    zmp-walk [--gait FILE] [--steps N] [--json FILE] [--plots DIR] [--html FILE] [--viz]

(`python -m scripts.walk` from the repository runs the same command.) Exit status: 0 the robot walked
every step, 1 it fell (the JSON and figures keep what was computed), 2 bad input (one-line message on
stderr, nothing simulated) or an output that could not be written after a walk that walked (a walk
that fell still exits 1, with both lines).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
from pathlib import Path

from zmp_pathfollow import walk
from zmp_pathfollow.cli.parser import OneLineParser, add_model_options, speed_schedule
from zmp_pathfollow.disturbance import MIN_DURATION, Force, Push
from zmp_pathfollow.errors import OptionError, ZmpPathfollowError
from zmp_pathfollow.mujoco_engine import ROW_CORRECTIONS

#: The command's name as installed (`pyproject.toml`, `[project.scripts]`).
PROG = "zmp-walk"
#: Exit statuses [-]: every step walked, the robot fell, bad input, interrupted (128 + SIGINT).
EXIT_WALKED, EXIT_FELL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The command line of `zmp-walk`; `prog` is the name shown in the usage line."""
    p = OneLineParser(
        prog=prog,
        description="Walk the planar biped under the ZMP path-following controller from a perturbed "
                    "start and compare the walk with the gait's analytic periodic orbit.",
        epilog="Exit status: 0 the robot walked every step; 1 it fell (the reason is printed, and the "
               "JSON, figures and HTML keep what was computed); 2 bad input (one line on stderr).")
    add_model_options(p)
    p.add_argument("--plant-urdf", type=Path, default=None, metavar="FILE",
                   help="the simulated robot's own URDF (model mismatch: the controller keeps --urdf); "
                        "default: --urdf")
    p.add_argument("--engine", choices=walk.ENGINES, default="rigid",
                   help="rigid: the package's simulator (bilateral flat stance foot, rigid impacts; default); "
                        "mujoco: MuJoCo with unilateral foot contact that can lift, rotate and slip (the bench "
                        "extra), the controller sampled at --control-rate (default 1000 Hz)")
    p.add_argument("--sdot-estimate", choices=("eq32", "impact_factor"), default="eq32",
                   help="with --engine mujoco, the law's sdot+ at each hand-over: eq. 32 on MuJoCo's joint rates "
                        "(default), or the controller model's impact factor on the law's own sdot- (a plant whose "
                        "landing rebounds through the joints)")
    p.add_argument("--row-correction", choices=ROW_CORRECTIONS, default="none",
                   help="with --engine mujoco, correct the ZMP row from the stance foot's measured wrench (wrench), "
                        "as a foot force sensor would; default none")
    p.add_argument("--observer-time", type=float, default=0.0, metavar="SECONDS",
                   help="with --engine mujoco, subtract the model error torque that a joint momentum observer of "
                        "this time constant estimates (0.3 s measured to work, 0.02 s unstable); default 0: none")
    p.add_argument("--adapt-after", type=int, default=0, metavar="N",
                   help="with --engine mujoco, fit the controller's torso (mass, CoM, inertia) to MuJoCo's measured "
                        "floor wrench over the first N steps and walk on with the adapted model; default 0: never")
    p.add_argument("--steps", type=int, default=walk.DEFAULT_STEPS, metavar="N",
                   help=f"steps to walk (default {walk.DEFAULT_STEPS})")
    p.add_argument("--dt", type=float, default=walk.DEFAULT_DT, metavar="SECONDS",
                   help=f"integration step of the plant [s] (default {walk.DEFAULT_DT})")
    p.add_argument("--control-rate", type=float, default=None, metavar="HZ",
                   help="run the controller at this fixed rate, torques held between samples "
                        "(sampled-data mode); default: every integration step")
    p.add_argument("--initial-error", type=float, default=walk.DEFAULT_INITIAL_ERROR, metavar="RAD",
                   help="every joint starts this far off the path [rad], signs chosen to keep the swing foot "
                        f"clear and the start within friction (default {walk.DEFAULT_INITIAL_ERROR})")
    p.add_argument("--sdot0", type=float, default=None, metavar="PER_SECOND",
                   help="initial path rate ds/dt [1/s] (default: up to 12%% off the analytic orbit's rate "
                        "after impact, as far as the first step keeps half the orbit's margins)")
    p.add_argument("--push", type=_push, action="append", default=[], metavar="K:S:PX[:PZ]",
                   help="an impulse (PX, PZ) [N s] on the torso centre of mass when step K (0-based) reaches "
                        "path parameter S in [0, 1]; felt by the plant only (repeatable)")
    p.add_argument("--push-duration", type=_duration, default=0.0, metavar="SECONDS",
                   help="spread every --push over this time as the constant force P / SECONDS (default 0: "
                        "impulsive, the joint rates jump)")
    p.add_argument("--force", type=_force, action="append", default=[], metavar="T0:DURATION:FX[:FZ]",
                   help="a constant force (FX, FZ) [N] on the torso centre of mass from time T0 [s] for "
                        "DURATION [s], in the plant's dynamics only (repeatable)")
    p.add_argument("--noise-q", type=float, default=0.0, metavar="STD",
                   help="Gaussian noise on the joint angles the controller measures [rad] (needs --control-rate)")
    p.add_argument("--noise-dq", type=float, default=0.0, metavar="STD",
                   help="Gaussian noise on the joint rates the controller measures [rad/s] (needs --control-rate)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the measurement noise (default 0)")
    p.add_argument("--delay", type=int, default=0, metavar="N",
                   help="the controller acts on measurements N control periods old (needs --control-rate)")
    p.add_argument("--torque-limit", type=_torque_limit, default=None, metavar="NM|urdf",
                   help="the plant's joints receive |tau| clipped to NM [N m], or to each joint's URDF effort")
    p.add_argument("--target-speed", type=float, default=None, metavar="M_PER_S",
                   help="regulate the walking speed [m/s] step to step through the ZMP path (refused, with the "
                        "range, outside the speeds the gait's joint path can walk at)")
    p.add_argument("--speed-schedule", type=speed_schedule, default=(), metavar="K:V[,K:V...]",
                   help="regulated target speeds: from step K on, V [m/s] (the first K is 0)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the JSON report here")
    p.add_argument("--plots", type=Path, default=None, metavar="DIR", help="write the PNG figures here")
    p.add_argument("--html", type=Path, default=None, metavar="FILE",
                   help="write a self-contained HTML animation of the walk (plays offline)")
    p.add_argument("--viz", action="store_true",
                   help="replay the walk in a live meshcat viewer (prints its URL)")
    p.add_argument("--quiet", action="store_true", help="no progress lines and no summary")
    return p


def _push(text: str) -> Push:
    """K:S:PX[:PZ] -> `Push`; argparse reports a ValueError or ArgumentTypeError on one line."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise argparse.ArgumentTypeError(f"expected K:S:PX[:PZ] (step, path parameter, impulse in N s), got {text!r}")
    try:
        step, s, impulse = int(parts[0]), float(parts[1]), tuple(float(v) for v in parts[2:])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer step and numbers in K:S:PX[:PZ], got {text!r}") from None
    try:
        return Push(step=step, s=s, impulse=impulse if len(impulse) == 2 else (impulse[0], 0.0))
    except ZmpPathfollowError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc.args[0].split(': ', 1)[-1]}") from None


def _duration(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and (value == 0.0 or value >= MIN_DURATION)):
        raise argparse.ArgumentTypeError(f"expected 0 (impulsive) or a duration of at least {MIN_DURATION:g} s, "
                                         f"got {text!r}")
    return value


def _force(text: str) -> Force:
    """T0:DURATION:FX[:FZ] -> `Force`."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise argparse.ArgumentTypeError(f"expected T0:DURATION:FX[:FZ] (start [s], duration [s], force in N), "
                                         f"got {text!r}")
    try:
        t0, duration, *force = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers in T0:DURATION:FX[:FZ], got {text!r}") from None
    try:
        return Force(t0=t0, duration=duration, force=(force[0], force[1] if len(force) == 2 else 0.0))
    except ZmpPathfollowError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc.args[0].split(': ', 1)[-1]}") from None


def _torque_limit(text: str) -> float | str:
    if text == "urdf":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a torque in N m or 'urdf', got {text!r}") from None


def _terminate(signum: int, frame: object) -> None:
    # SystemExit unwinds the `with` blocks, so a live viewer's meshcat server is stopped too
    raise SystemExit(128 + signum)


def _options(args: argparse.Namespace) -> walk.WalkOptions:
    return walk.WalkOptions(
        gait=args.gait, urdf=args.urdf, steps=args.steps, dt=args.dt, control_rate=args.control_rate,
        initial_error=args.initial_error, sdot0=args.sdot0, json_path=args.json, plots_dir=args.plots,
        html_path=args.html, pushes=tuple(dataclasses.replace(p, duration=args.push_duration) for p in args.push),
        forces=tuple(args.force), plant_urdf=args.plant_urdf, noise_q=args.noise_q,
        noise_dq=args.noise_dq, seed=args.seed, delay=args.delay, torque_limit=args.torque_limit,
        target_speed=args.target_speed, speed_schedule=args.speed_schedule, engine=args.engine,
        sdot_estimate=args.sdot_estimate, row_correction=args.row_correction, observer_time=args.observer_time,
        adapt_after=args.adapt_after)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    """Run `zmp-walk` with `argv` (default: the process's arguments); returns the exit status."""
    p = parser(prog)
    args = p.parse_args(argv)
    if args.push_duration and not args.push:
        p.error("argument --push-duration: spreads the pushes of --push, and none is given")
    signal.signal(signal.SIGTERM, _terminate)
    options = _options(args)
    unwritten = None
    try:
        outcome = walk.run_walk(options, progress=None if args.quiet else _say)
        try:  # an output that fails after the walk (a full disk) must not hide how the walk ended
            for note in walk.write_outputs(outcome, options).skipped:
                _say(note)
        except OptionError as exc:
            unwritten = exc
        if not args.quiet:
            print(walk.format_summary(outcome.report), flush=True)
        if args.viz and unwritten is None:
            walk.live_view(outcome, announce=_say)
    except ZmpPathfollowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    if unwritten is not None:
        print(f"error: {unwritten}", file=sys.stderr)
    if outcome.fell:
        f = outcome.report.failure
        _say(f"the robot fell: {f.reason}: {f.message}" if f else f"walk stopped: {outcome.report.status}")
        return EXIT_FELL
    return EXIT_WALKED if unwritten is None else EXIT_BAD_INPUT
