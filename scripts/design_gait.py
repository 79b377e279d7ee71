"""Design a gait of minimal torque effort per metre for a step length or a speed, and write it.

    python -m scripts.design_gait --step-length M | --speed MPS [--degree N] [--out FILE] [--quiet]
    python -m scripts.design_gait --sweep 0.3 0.4 0.5 [--out-dir DIR]

Exit status: 0 a gait satisfying every constraint was found (and written), 1 the optimiser found
none (nothing written), 2 bad input (one-line message on stderr).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from zmp_pathfollow.cli.parser import OneLineParser
from zmp_pathfollow import design
from zmp_pathfollow.errors import DesignFailure, ZmpPathfollowError
from zmp_pathfollow.gait import load_gait, save_gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.walk import check_output_dir, check_output_file


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m scripts.design_gait",
                description="Optimise the joint path q_d(s) and the ZMP path l_d(s) of a periodic gait "
                            "(minimal integral of tau^T tau per metre) and write it as a gait file.")
    goal = p.add_mutually_exclusive_group(required=True)
    goal.add_argument("--step-length", type=float, metavar="M", help="requested step length [m]")
    goal.add_argument("--speed", type=float, metavar="MPS", help="requested walking speed [m/s]")
    goal.add_argument("--sweep", type=float, nargs="+", metavar="M",
                      help="design one gait per step length [m] and print a table")
    p.add_argument("--degree", type=int, default=4, metavar="N", help="polynomial degree of q_d (default 4)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="write the gait file here")
    p.add_argument("--out-dir", type=Path, default=None, metavar="DIR", help="with --sweep: write each gait here")
    p.add_argument("--zmp-travel", type=float, default=0.0, metavar="M",
                   help="the ZMP moves forward along the sole by at least this over the step [m] (default 0)")
    p.add_argument("--zmp-start", type=float, default=None, metavar="M", help="fix l_d(0) [m]")
    p.add_argument("--zmp-end", type=float, default=None, metavar="M", help="fix l_d(1) [m]")
    p.add_argument("--torque-limit", type=float, default=design.TORQUE_LIMIT_NM, metavar="NM",
                   help=f"joint torque bound [N m] (default {design.TORQUE_LIMIT_NM})")
    p.add_argument("--landing-speed", type=float, default=design.LANDING_SPEED_MAX_MPS, metavar="MPS",
                   help=f"heel and toe speed bound at landing [m/s] (default {design.LANDING_SPEED_MAX_MPS})")
    p.add_argument("--eigenvalue-max", type=float, default=design.EIGENVALUE_MAX, metavar="LAMBDA",
                   help=f"bound on the return map's eigenvalue, in (0, 1) (default {design.EIGENVALUE_MAX}); "
                        "lower converges to the periodic orbit in fewer steps")
    p.add_argument("--max-iter", type=int, default=200, metavar="N", help="SLSQP iterations per round (default 200)")
    p.add_argument("--warm-start", type=Path, default=None, metavar="FILE", help="start from this gait file")
    p.add_argument("--description", default=None, help="description string written into the gait file")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _settings(args: argparse.Namespace) -> design.DesignSettings:
    return design.DesignSettings(torque_limit=args.torque_limit, landing_speed_max=args.landing_speed,
                                 eigenvalue_max=args.eigenvalue_max,
                                 zmp_travel_min=args.zmp_travel, zmp_start=args.zmp_start, zmp_end=args.zmp_end)


def _progress(quiet: bool):
    if quiet:
        return None

    def show(p: design.DesignProgress) -> None:
        print(f"  iter {p.iteration:4d}  cost {p.cost:12.6g} N^2 m^2 s/m  violation {p.max_violation:9.2e}  "
              f"{p.elapsed:6.1f} s", flush=True)
    return show


def _one(biped: Biped, args: argparse.Namespace, step_length: float | None, speed: float | None,
         warm) -> design.DesignResult:
    goal = f"step length {step_length} m" if step_length is not None else f"speed {speed} m/s"
    description = args.description or f"designed by scripts.design_gait for {goal}, degree {args.degree}"
    return design.design_gait(biped, step_length=step_length, speed=speed, degree=args.degree,
                              settings=_settings(args), max_iterations=args.max_iter, warm_start=warm,
                              description=description, progress=_progress(args.quiet))


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.max_iter < 1:
            raise design.DesignError(f"--max-iter must be >= 1, got {args.max_iter}")
        if not 0.0 < args.eigenvalue_max < 1.0:
            raise design.DesignError(f"--eigenvalue-max must be in (0, 1), got {args.eigenvalue_max}")
        for value in ((args.sweep or [args.step_length]) if args.speed is None else []):
            design.check_request(value, None, args.degree)
        if args.speed is not None:
            design.check_request(None, args.speed, args.degree)
        # outputs are checked before a long optimisation, not after it
        check_output_file(args.out, "--out")
        check_output_dir(args.out_dir, "--out-dir")
        biped = Biped()
        warm = load_gait(args.warm_start) if args.warm_start is not None else None
        if args.sweep:
            return _sweep(biped, args, warm)
        result = _one(biped, args, args.step_length, args.speed, warm)
        print(result.summary())
        if not (result.feasible and result.analysis.admissible):
            print("error: the optimiser found no gait satisfying every constraint; nothing written",
                  file=sys.stderr)
            return 1
        if args.out is not None:
            save_gait(result.gait, args.out)
            print(f"wrote {args.out}")
    except DesignFailure as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except (ZmpPathfollowError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _sweep(biped: Biped, args: argparse.Namespace, warm) -> int:
    rows = []
    for length in args.sweep:
        if not args.quiet:
            print(f"step length {length} m:", flush=True)
        r = _one(biped, args, length, None, warm)
        ok = r.feasible and r.analysis.admissible
        rows.append((length, r, ok))
        if ok and args.out_dir is not None:
            args.out_dir.mkdir(parents=True, exist_ok=True)
            save_gait(r.gait, args.out_dir / f"gait_{length:.2f}m.json")
    print(f"{'L [m]':>6} {'speed [m/s]':>11} {'period [s]':>10} {'lambda':>7} {'cost [N^2m^2s/m]':>16} "
          f"{'ZMP [m]':>15} {'iter':>5} {'time [s]':>8} feasible")
    for length, r, ok in rows:
        a = r.analysis
        print(f"{a.step_length:6.3f} {a.speed:11.4f} {a.step_duration:10.4f} {a.eigenvalue:7.4f} {r.cost:16.6g} "
              f"{r.gait.zmp_start:+7.3f}..{r.gait.zmp_end:+.3f} {r.iterations:5d} {r.wall_time:8.1f} {ok}")
    return 0 if all(ok for _, _, ok in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
