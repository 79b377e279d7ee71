"""`zmp-robustness`: survival maps of the ZMP controller and the time-tracking baseline under disturbances.

    zmp-robustness STUDY [--gait FILE] [--urdf FILE] --json OUT [--csv OUT] [--plots DIR]
                   [--controller zmp|time_tracking|zmp_regulated|both|all]
                   [--workers N | --threads N | --scheduler tcp://HOST:PORT] ...

STUDY is push, grid, mismatch, noise or initial (`zmp_pathfollow.robustness`). (`python -m
scripts.robustness` from the repository runs the same command.) Exit status: 0 the study ran (a case
that falls is a result), 2 bad input (one line on stderr), 130 interrupted.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from zmp_pathfollow import robustness as rb
from zmp_pathfollow.cli.parser import OneLineParser, add_model_options
from zmp_pathfollow.errors import OptionError, ZmpPathfollowError
from zmp_pathfollow.gait import load_gait
from zmp_pathfollow.simulate import DEFAULT_DT
from zmp_pathfollow.walk import (
    check_distinct_outputs,
    check_output_dir,
    check_output_file,
    initial_joint_error,
    writing,
)

#: The command's name as installed (`pyproject.toml`, `[project.scripts]`).
PROG = "zmp-robustness"
#: Exit statuses [-]: the study ran, bad input, interrupted.
EXIT_DONE, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 2, 130

#: The options that belong to some studies only, and their studies.
STUDY_OPTIONS: dict[str, tuple[str, ...]] = {
    "phases": ("push", "grid"), "push_step": ("push", "grid"), "steps_after": ("push", "grid"),
    "push_duration": ("push", "grid"), "push_max": ("push",), "push_scan": ("push",), "push_resolution": ("push",),
    "impulses": ("grid",), "mass_scales": ("mismatch",), "com_shifts": ("mismatch",), "all_links": ("mismatch",),
    "noise_q": ("noise",), "noise_dq": ("noise",), "seeds": ("noise",), "control_rate": ("noise",),
    "sdot_fractions": ("initial",), "joint_errors": ("initial",), "steps": ("mismatch", "noise", "initial"),
}


def parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The command line of `zmp-robustness`; `prog` is the name shown in the usage line."""
    p = OneLineParser(
        prog=prog,
        description="Run a robustness study: many simulated walks of the ZMP path-following controller and of "
                    "the time-tracking baseline under pushes, model mismatch, sensor noise or off-orbit starts, "
                    "one row per walk (JSON, CSV), figures, on this machine or a Dask cluster.",
        epilog="Every walk starts at s = 0 on the analytic periodic orbit (unless the initial study varies the "
               "start). Exit status: 0 the study ran; 2 bad input (one line on stderr).")
    p.add_argument("study", choices=rb.STUDIES, metavar="STUDY", help=f"one of {', '.join(rb.STUDIES)}")
    add_model_options(p)
    p.add_argument("--json", type=Path, required=True, metavar="OUT", help="write the study's table and summary here")
    p.add_argument("--csv", type=Path, default=None, metavar="OUT", help="also write the table as CSV here")
    p.add_argument("--plots", type=Path, default=None, metavar="DIR", help="write the study's figures (PNG) here")
    p.add_argument("--controller", choices=("zmp", "time_tracking", "zmp_regulated", "both", "all"), default="both",
                   help="the ZMP controller, the time-tracking baseline, the ZMP controller with the speed "
                        "regulator holding the orbit's speed, both of the first two (default) or all three")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="run the cases on a local pool of N processes (default: in this process)")
    where.add_argument("--threads", type=int, default=None, metavar="N",
                       help="run the cases on N threads of this process (simulate_many: each walk's single "
                            "support in C++ without the GIL, its impacts and events in Python)")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="run the cases on the Dask cluster of this scheduler (needs the dask extra)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT, metavar="SECONDS",
                   help=f"integration step of the plant [s] (default {DEFAULT_DT})")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    g = p.add_argument_group("push and grid")
    g.add_argument("--phases", nargs="+", default=None, metavar="S",
                   help="path parameters of the pushed step (push: default "
                        f"{' '.join(rb.DEFAULT_PHASES)}; grid: {rb.DEFAULT_GRID_PHASES[0]} to "
                        f"{rb.DEFAULT_GRID_PHASES[-1]} by 0.1)")
    g.add_argument("--push-step", type=int, default=None, metavar="K",
                   help=f"the pushed step, 0-based (default {rb.DEFAULT_PUSH_STEP})")
    g.add_argument("--steps-after", type=int, default=None, metavar="N",
                   help=f"steps to walk after the pushed one to survive (default {rb.DEFAULT_STEPS_AFTER})")
    g.add_argument("--push-duration", type=float, default=None, metavar="SECONDS",
                   help="spread each push over this time as a constant force (default 0: impulsive)")
    g.add_argument("--push-max", type=float, default=None, metavar="NS",
                   help=f"push: the largest magnitude tried [N s] (default {rb.DEFAULT_PUSH_MAX:g})")
    g.add_argument("--push-scan", type=float, default=None, metavar="NS",
                   help=f"push: spacing of the scan from 0 before bisection [N s] (default {rb.DEFAULT_PUSH_SCAN:g})")
    g.add_argument("--push-resolution", type=float, default=None, metavar="NS",
                   help=f"push: bisection stops when the edge is known to this [N s] (default {rb.PUSH_RESOLUTION:g})")
    g.add_argument("--impulses", type=float, nargs="+", default=None, metavar="NS",
                   help="grid: the push impulses P_x [N s], signed (default -20 to 20 by 2)")
    g = p.add_argument_group("mismatch")
    g.add_argument("--mass-scales", type=float, nargs="+", default=None, metavar="X",
                   help=f"the plant's torso mass scales (default {' '.join(map(str, rb.DEFAULT_MASS_SCALES))})")
    g.add_argument("--com-shifts", type=float, nargs="+", default=None, metavar="M",
                   help="the plant's torso CoM shifts forward [m] (default "
                        f"{' '.join(map(str, rb.DEFAULT_COM_SHIFTS))})")
    g.add_argument("--all-links", action="store_true", default=None,
                   help="scale every link's mass (and inertia), not only the torso's")
    g = p.add_argument_group("noise")
    g.add_argument("--noise-q", type=float, nargs="+", default=None, metavar="STD",
                   help=f"joint angle noise levels [rad] (default {' '.join(map(str, rb.DEFAULT_NOISE_Q))})")
    g.add_argument("--noise-dq", type=float, nargs="+", default=None, metavar="STD",
                   help=f"joint rate noise levels [rad/s] (default {' '.join(map(str, rb.DEFAULT_NOISE_DQ))})")
    g.add_argument("--seeds", type=int, default=None, metavar="N",
                   help=f"seeds 0 to N-1 per noise level (default {rb.DEFAULT_SEEDS})")
    g.add_argument("--control-rate", type=float, default=None, metavar="HZ",
                   help=f"sampled-data controller rate [Hz] (default {rb.DEFAULT_CONTROL_RATE:g})")
    g = p.add_argument_group("initial")
    g.add_argument("--sdot-fractions", type=float, nargs="+", default=None, metavar="F",
                   help="initial sdot as fractions of the orbit's sdot+ (default "
                        f"{' '.join(map(str, rb.DEFAULT_SDOT_FRACTIONS))})")
    g.add_argument("--joint-errors", type=float, nargs="+", default=None, metavar="RAD",
                   help="initial joint error magnitudes [rad], signs as zmp-walk chooses them (default "
                        f"{' '.join(map(str, rb.DEFAULT_JOINT_ERRORS))})")
    g = p.add_argument_group("mismatch, noise and initial")
    g.add_argument("--steps", type=int, default=None, metavar="N", help=f"steps to walk (default {rb.DEFAULT_STEPS})")
    return p


def _check_options(args: argparse.Namespace) -> None:
    """`OptionError` for an option the chosen study does not take."""
    for name, studies in STUDY_OPTIONS.items():
        if getattr(args, name) is not None and args.study not in studies:
            raise OptionError(f"not an option of the {args.study} study (only {', '.join(studies)})",
                              option="--" + name.replace("_", "-"), value=getattr(args, name))


def _given(args: argparse.Namespace, **names: str) -> dict:
    """The study's keyword arguments for the options given (field name -> option name)."""
    return {f: getattr(args, a) for f, a in names.items() if getattr(args, a) is not None}


def build_study(args: argparse.Namespace) -> rb.Study:
    """The study the arguments ask for (validated when it runs)."""
    _check_options(args)
    model = rb.ModelSource.from_files(args.urdf, args.gait)
    controllers = {"both": rb.CONTROLLERS[:2], "all": rb.CONTROLLERS}.get(args.controller, (args.controller,))
    rotation = load_gait(args.gait).foot_rotation
    flat_only = [c for c in controllers if c != "zmp"]  # the baseline's clock and the regulator's family
    if rotation is not None and flat_only:
        verb = "takes" if len(flat_only) == 1 else "take"
        raise OptionError(f"{' and '.join(flat_only)} {verb} flat-foot gaits only; {args.gait} has a foot rotation "
                          f"from s = {rotation.start:g}: give --controller zmp", option="--controller",
                          value=args.controller)
    common = dict(model=model, controllers=controllers, dt=args.dt)
    if args.study == "push":
        return rb.PushStudy(**common, **_given(args, phases="phases", push_step="push_step", steps_after="steps_after",
                                               duration="push_duration", push_max="push_max", scan="push_scan",
                                               resolution="push_resolution"))
    if args.study == "grid":
        return rb.GridStudy(**common, **_given(args, phases="phases", push_step="push_step", steps_after="steps_after",
                                               duration="push_duration", impulses="impulses"))
    if args.study == "mismatch":
        return rb.MismatchStudy(**common, **_given(args, mass_scales="mass_scales", com_shifts="com_shifts",
                                                   all_links="all_links", steps="steps"))
    if args.study == "noise":
        return rb.NoiseStudy(**common, **_given(args, noise_q="noise_q", noise_dq="noise_dq", seeds="seeds",
                                                control_rate="control_rate", steps="steps"))
    return rb.InitialStudy(**common, error_pattern=initial_joint_error,
                           **_given(args, sdot_fractions="sdot_fractions", joint_errors="joint_errors", steps="steps"))


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    """Run `zmp-robustness` with `argv` (default: the process's arguments); returns the exit status."""
    args = parser(prog).parse_args(argv)
    try:
        check_output_file(args.json, "--json")
        check_output_file(args.csv, "--csv")
        check_distinct_outputs((args.json, "--json"), (args.csv, "--csv"))
        check_output_dir(args.plots, "--plots")
        chosen = build_study(args)
        rb.context(chosen.model)  # the model, the gait and the orbit, checked before any worker starts
        progress = rb.Progress(not args.quiet, description=args.study)
        with rb.open_runner(args.workers, args.scheduler, progress, threads=args.threads) as runner:
            result = chosen.run(runner)
        with writing(args.json, "--json"):
            args.json.write_text(result.to_json())
        if args.csv is not None:
            with writing(args.csv, "--csv"):
                args.csv.write_text(result.to_csv())
        if args.plots is not None:
            with writing(args.plots, "--plots"):
                rb.write_figures(result, args.plots)
        if not args.quiet:
            print(rb.format_summary(result), flush=True)
    except ZmpPathfollowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        _say("interrupted")
        return EXIT_INTERRUPTED
    return EXIT_DONE
