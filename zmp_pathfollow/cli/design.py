"""`zmp-design`: design a gait (minimal torque effort, widest basin or widest speed range) and write it.

    zmp-design --step-length M | --speed MPS [--objective torque|basin|speed-range] [--torque-budget J]
               [--zmp-travel M] [--impact-min DELTA]
               [--foot-rotation [--rotation-start S] [--rotation-pitch-min RAD]]
               [--seed N] [--starts N] [--workers N] [--out FILE] [--json REPORT] [--urdf FILE] [--quiet]
    zmp-design --sweep 0.3 0.4 0.5 [--out-dir DIR] [--json REPORT]

(`python -m scripts.design_gait` from the repository runs the same command.) Exit status: 0 a gait
satisfying every constraint was found (and written), 1 the optimiser found none (nothing written),
2 bad input (one-line message on stderr, naming the option).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

from zmp_pathfollow import design
from zmp_pathfollow.cli.parser import OneLineParser
from zmp_pathfollow.description import DEFAULT_URDF
from zmp_pathfollow.errors import DesignError, DesignFailure, OptionError, ZmpPathfollowError
from zmp_pathfollow.gait import Gait, load_gait, save_gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.walk import check_distinct_outputs, check_output_dir, check_output_file, writing

#: The command's name as installed (`pyproject.toml`, `[project.scripts]`).
PROG = "zmp-design"
#: Exit statuses [-]: a feasible gait found, none found, bad input.
EXIT_DESIGNED, EXIT_NOT_FOUND, EXIT_BAD_INPUT = 0, 1, 2
#: The option that sets each `DesignSettings` field (a `DesignError` names its setting).
OPTION_OF_SETTING = {
    "step_length": "--step-length", "speed": "--speed", "degree": "--degree", "mu": "--mu",
    "clearance": "--clearance", "torque_limit": "--torque-limit", "landing_speed_max": "--landing-speed",
    "eigenvalue_max": "--eigenvalue-max", "zmp_travel_min": "--zmp-travel", "zmp_start": "--zmp-start",
    "zmp_end": "--zmp-end", "impact_min": "--impact-min", "max_iterations": "--max-iter", "objective": "--objective",
    "torque_budget": "--torque-budget", "seed": "--seed", "starts": "--starts", "workers": "--workers",
    "foot_rotation": "--foot-rotation", "rotation_start": "--rotation-start",
    "rotation_pitch_min": "--rotation-pitch-min", "warm_start": "--warm-start",
}


def _fixed_bounds() -> str:
    """The design bounds the command does not expose, with their values and units (for --help)."""
    ranges = ", ".join(f"{name} [{lo}, {hi}]" for name, (lo, hi) in zip(("hip", "knee", "ankle"),
                                                                      design.JOINT_RANGE_RAD, strict=True))
    return (f"Fixed bounds: {100 * design.FRICTION_USE:.0f} % of mu usable; normal force >= "
            f"{design.NORMAL_FORCE_MIN_N} N; ZMP and impulse centre of pressure {design.ZMP_MARGIN_M} m inside "
            f"heel and toe; knees >= {design.KNEE_MIN_RAD} rad; torso pitch within +-{design.TORSO_PITCH_MAX_RAD} "
            f"rad; joint ranges {ranges} rad; sdot^2 >= {design.W_MIN} 1/s^2; landing heel and toe descending >= "
            f"{design.LANDING_DESCENT_MIN_MPS} m/s; old stance heel and toe lifting >= "
            f"{design.LIFTOFF_SPEED_MIN_MPS} m/s.")


def parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The command line of `zmp-design`; `prog` is the name shown in the usage line."""
    lo, hi = design.STEP_LENGTH_BOUNDS_M
    p = OneLineParser(prog=prog,
                      description="Optimise the joint path q_d(s) and the ZMP path l_d(s) of a periodic gait "
                                  "(by default the least integral of tau^T tau per metre) by a multi-start "
                                  "search with exact gradients, and write it as a gait file.",
                      epilog=_fixed_bounds() + " Exit status: 0 a gait satisfying every constraint was found; "
                             "1 the optimiser found none (nothing written); 2 bad input (one line on stderr).")
    goal = p.add_mutually_exclusive_group(required=True)
    goal.add_argument("--step-length", type=float, metavar="M",
                      help=f"requested step length [m], in [{lo}, {hi}]")
    goal.add_argument("--speed", type=float, metavar="MPS",
                      help=f"requested walking speed [m/s], in (0, {design.SPEED_MAX_MPS}]; the step length is "
                           f"then free in [{lo}, {hi}] m")
    goal.add_argument("--sweep", type=float, nargs="+", metavar="M",
                      help=f"design one gait per step length [m], each in [{lo}, {hi}], and print a table")
    p.add_argument("--objective", choices=design.OBJECTIVES, default="torque",
                   help="torque: least (1/L) int tau^T tau dt; basin: the slowest sdot+ that completes a step as "
                        "far below the orbit's as possible (needs --torque-budget); speed-range: the widest span of "
                        "orbit speeds through the ZMP path (default torque)")
    p.add_argument("--torque-budget", type=float, default=None, metavar="J",
                   help="the gait's (1/L) int tau^T tau dt at most this [N^2 m^2 s/m] (default: no budget)")
    p.add_argument("--foot-rotation", action="store_true",
                   help="design a gait whose stance heel rises about the toe from s_r on (gait format version 2): "
                        "s_r and the foot's pitch theta_d(s) are optimised with the joint path, the ZMP runs to the "
                        "toe at s_r (torque objective only)")
    lo, hi = design.ROTATION_START_BOUNDS
    p.add_argument("--rotation-start", type=float, default=None, metavar="S",
                   help=f"with --foot-rotation: fix s_r, in [{lo}, {hi}] (default: optimised)")
    p.add_argument("--rotation-pitch-min", type=float, default=0.0, metavar="RAD",
                   help="with --foot-rotation: the stance foot's pitch at the landing theta_d(1) at least this [rad] "
                        f"(default 0; below {design.ROTATION_PITCH_BOUNDS_RAD[1]})")
    p.add_argument("--degree", type=int, default=4, metavar="N",
                   help=f"polynomial degree of q_d, 3 to {design.DEGREE_MAX} (default 4)")
    p.add_argument("--seed", type=int, default=design.SEED, metavar="N",
                   help=f"seed of the multi-start search's starts, >= 0 (default {design.SEED})")
    p.add_argument("--starts", type=int, default=None, metavar="N",
                   help=f"starts of the multi-start search (default {design.STARTS})")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes the starts run on (default: every CPU this process may use, "
                        f"here {design.available_workers()}); the result does not depend on it")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="write the gait file here")
    p.add_argument("--out-dir", type=Path, default=None, metavar="DIR", help="with --sweep: write each gait here")
    p.add_argument("--json", type=Path, default=None, metavar="REPORT",
                   help="write the design report here (cost, feasibility, the optimiser's counts, seed and starts, "
                        "the active constraints and their margins, the request); a list with --sweep")
    p.add_argument("--urdf", type=Path, default=DEFAULT_URDF, metavar="FILE",
                   help="robot URDF; default: models/biped_planar.urdf")
    p.add_argument("--zmp-travel", type=float, default=0.0, metavar="M",
                   help="the ZMP moves forward along the sole by at least this over the step [m] (default 0)")
    p.add_argument("--zmp-start", type=float, default=None, metavar="M", help="fix l_d(0) [m]")
    p.add_argument("--zmp-end", type=float, default=None, metavar="M", help="fix l_d(1) [m]")
    lo, hi = design.IMPACT_MIN_RANGE
    p.add_argument("--impact-min", type=float, default=design.IMPACT_MIN, metavar="DELTA",
                   help=f"the impact factor delta = sdot+/sdot- = 1/kappa at least this [-], in [{lo}, {hi}) "
                        f"(default {design.IMPACT_MIN}: the parametrisation's own bound); a torque optimum may "
                        "drive delta to 0.25, a hard landing")
    p.add_argument("--mu", type=float, default=design.MU, metavar="MU",
                   help=f"friction coefficient mu [-] of the ground reaction and the impact impulse "
                        f"(default {design.MU})")
    p.add_argument("--clearance", type=float, default=design.CLEARANCE_M, metavar="M",
                   help="swing heel and toe clearance at mid-step [m]: both stay above clearance (4 s (1 - s))^2 "
                        f"(default {design.CLEARANCE_M})")
    p.add_argument("--torque-limit", type=float, default=design.TORQUE_LIMIT_NM, metavar="NM",
                   help=f"joint torque bound [N m] (default {design.TORQUE_LIMIT_NM})")
    p.add_argument("--landing-speed", type=float, default=design.LANDING_SPEED_MAX_MPS, metavar="MPS",
                   help=f"heel and toe speed bound at landing [m/s] (default {design.LANDING_SPEED_MAX_MPS})")
    p.add_argument("--eigenvalue-max", type=float, default=design.EIGENVALUE_MAX, metavar="LAMBDA",
                   help=f"bound on the return map's eigenvalue, in (0, 1) (default {design.EIGENVALUE_MAX}); "
                        "lower converges to the periodic orbit in fewer steps")
    p.add_argument("--max-iter", type=int, default=design.MAX_ITERATIONS, metavar="N",
                   help=f"SLSQP iterations per solve (default {design.MAX_ITERATIONS})")
    p.add_argument("--warm-start", type=Path, default=None, metavar="FILE",
                   help="one start, from this gait file, instead of the drawn ones")
    p.add_argument("--description", default=None, help="description string written into the gait file")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _settings(args: argparse.Namespace, step_length: float | None, speed: float | None) -> design.DesignSettings:
    goal = f"step length {step_length} m" if step_length is not None else f"speed {speed} m/s"
    rotation = ", with foot rotation" if args.foot_rotation else ""
    description = args.description or (f"designed by scripts.design_gait for {goal}, degree {args.degree}, "
                                       f"objective {args.objective}, seed {args.seed}{rotation}")
    workers = args.workers if args.workers is not None else design.available_workers()
    return design.DesignSettings(step_length=step_length, speed=speed, degree=args.degree, description=description,
                                 objective=args.objective, torque_budget=args.torque_budget, mu=args.mu,
                                 clearance=args.clearance, torque_limit=args.torque_limit,
                                 landing_speed_max=args.landing_speed, eigenvalue_max=args.eigenvalue_max,
                                 zmp_travel_min=args.zmp_travel, impact_min=args.impact_min,
                                 zmp_start=args.zmp_start, zmp_end=args.zmp_end,
                                 max_iterations=args.max_iter, seed=args.seed,
                                 starts=design.STARTS if args.starts is None else args.starts, workers=workers,
                                 foot_rotation=args.foot_rotation, rotation_start=args.rotation_start,
                                 rotation_pitch_min=args.rotation_pitch_min)


def _progress(quiet: bool) -> Callable[[design.DesignProgress], None] | None:
    if quiet:
        return None

    def show(p: design.DesignProgress) -> None:
        stage = f"start {p.start:3d}" if p.start is not None else "polish   "
        print(f"  {stage} iter {p.iteration:5d}  cost {p.cost:12.6g} N^2 m^2 s/m  violation {p.max_violation:9.2e}  "
              f"{p.elapsed:6.1f} s", flush=True)
    return show


def _one(biped: Biped, args: argparse.Namespace, step_length: float | None, speed: float | None,
         warm: Gait | None) -> design.DesignResult:
    return design.design_gait(biped, _settings(args, step_length, speed), warm_start=warm,
                              progress=_progress(args.quiet))


def _option_error(exc: DesignError, args: argparse.Namespace) -> str:
    """The one-line message of a design error, prefixed by the option that set the refused setting."""
    option = OPTION_OF_SETTING.get(exc.setting or "")
    if option == "--step-length" and args.sweep:
        option = "--sweep"
    return f"error: {option}: {exc}" if option else f"error: {exc}"


def _check(args: argparse.Namespace) -> None:
    """Everything that can be refused before a long optimisation, outputs included."""
    if args.max_iter < 1:
        raise DesignError(f"--max-iter must be >= 1, got {args.max_iter}")
    if not 0.0 < args.eigenvalue_max < 1.0:
        raise DesignError(f"--eigenvalue-max must be in (0, 1), got {args.eigenvalue_max}")
    # options that this request would silently ignore
    if args.out_dir is not None and not args.sweep:
        raise OptionError("writes the gaits of a --sweep; one design's gait goes to --out", option="--out-dir")
    if args.out is not None and args.sweep:
        raise OptionError("a --sweep writes one gait per step length: give --out-dir", option="--out")
    if args.warm_start is not None and args.starts is not None:
        raise OptionError(f"a --warm-start is the one start; --starts {args.starts} would be ignored",
                          option="--starts")
    for value in ((args.sweep or [args.step_length]) if args.speed is None else []):
        design.check_request(value, None, args.degree)
        _settings(args, value, None)  # every setting's own check, before any output
    if args.speed is not None:
        design.check_request(None, args.speed, args.degree)
        _settings(args, None, args.speed)
    check_output_file(args.out, "--out")
    check_output_file(args.json, "--json")
    check_distinct_outputs((args.out, "--out"), (args.json, "--json"))
    check_output_dir(args.out_dir, "--out-dir")


def _write_json(path: Path | None, reports: list[dict] | dict) -> None:
    if path is not None:
        with writing(path, "--json"):
            path.write_text(json.dumps(reports, indent=2) + "\n")
        print(f"wrote {path}")


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    """Run `zmp-design` with `argv` (default: the process's arguments); returns the exit status."""
    args = parser(prog).parse_args(argv)
    try:
        _check(args)
        biped = Biped(args.urdf)
        warm = load_gait(args.warm_start) if args.warm_start is not None else None
        if args.sweep:
            return _sweep(biped, args, warm)
        result = _one(biped, args, args.step_length, args.speed, warm)
        print(result.summary())
        _write_json(args.json, result.report())
        if not (result.feasible and result.analysis.admissible):
            print("error: the optimiser found no gait satisfying every constraint; nothing written",
                  file=sys.stderr)
            return EXIT_NOT_FOUND
        if args.out is not None:
            with writing(args.out, "--out"):
                save_gait(result.gait, args.out)
            print(f"wrote {args.out}")
    except DesignFailure as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_NOT_FOUND
    except DesignError as exc:
        print(_option_error(exc, args), file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ZmpPathfollowError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_DESIGNED


def _sweep(biped: Biped, args: argparse.Namespace, warm: Gait | None) -> int:
    rows = []
    for length in args.sweep:
        if not args.quiet:
            print(f"step length {length} m:", flush=True)
        r = _one(biped, args, length, None, warm)
        ok = r.feasible and r.analysis.admissible
        rows.append((length, r, ok))
        if ok and args.out_dir is not None:
            args.out_dir.mkdir(parents=True, exist_ok=True)
            path = args.out_dir / f"gait_{length:.2f}m.json"
            with writing(path, "--out-dir"):
                save_gait(r.gait, path)
    print(f"{'L [m]':>6} {'speed [m/s]':>11} {'period [s]':>10} {'lambda':>7} {'cost [N^2m^2s/m]':>16} "
          f"{'ZMP [m]':>15} {'iter':>5} {'time [s]':>8} feasible")
    for _, r, ok in rows:
        a = r.analysis
        print(f"{a.step_length:6.3f} {a.speed:11.4f} {a.step_duration:10.4f} {a.eigenvalue:7.4f} {r.cost:16.6g} "
              f"{r.gait.zmp_start:+7.3f}..{r.gait.zmp_end:+.3f} {r.iterations:5d} {r.wall_time:8.1f} {ok}")
    _write_json(args.json, [r.report() for _, r, _ in rows])
    return EXIT_DESIGNED if all(ok for _, _, ok in rows) else EXIT_NOT_FOUND
