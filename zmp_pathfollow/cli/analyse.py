"""`zmp-analyse`: a gait's analytic periodic orbit and every condition, and its full-order Poincaré map.

    zmp-analyse [--gait FILE] [--urdf FILE] [--poincare] [--dt SECONDS] [--speed-range] [--json FILE]

(`python -m scripts.analyse` from the repository runs the same command.) Exit status: 0 every
analytic condition holds, 1 one fails (printed), 2 bad input or a Poincaré map that cannot be
evaluated (one line on stderr).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from zmp_pathfollow import poincare, speed
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.cli.parser import OneLineParser, add_model_options
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.errors import OptionError, ZmpPathfollowError
from zmp_pathfollow.gait import load_gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import DEFAULT_DT, SimulationSettings
from zmp_pathfollow.walk import check_output_file, orbit_report

#: The command's name as installed (`pyproject.toml`, `[project.scripts]`).
PROG = "zmp-analyse"
#: Exit statuses [-]: every condition holds, one fails, bad input.
EXIT_HOLDS, EXIT_FAILS, EXIT_BAD_INPUT = 0, 1, 2


def parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The command line of `zmp-analyse`; `prog` is the name shown in the usage line."""
    p = OneLineParser(
        prog=prog,
        description="Print a gait's analytic periodic orbit (the return map of the zero dynamics) and every "
                    "existence, stability and admissibility condition; with --poincare, also find the fixed "
                    "point of the simulated step-to-step map by Newton and the eigenvalues of its Jacobian.",
        epilog="Exit status: 0 every analytic condition holds; 1 one fails (printed); 2 bad input or a "
               "Poincare map that cannot be evaluated (one line on stderr).")
    add_model_options(p)
    p.add_argument("--poincare", action="store_true",
                   help="also linearise the full-order Poincare map at its fixed point (about 100 simulated "
                        "steps)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT, metavar="SECONDS",
                   help=f"integration step of the simulated map [s] (default {DEFAULT_DT})")
    p.add_argument("--speed-range", action="store_true",
                   help="also sweep the linear ZMP paths over the sole (within the design's margin) and print the "
                        "speeds the gait's joint path walks at through its ZMP path, with the path of each")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the results here as JSON")
    return p


def poincare_record(result: poincare.PoincareAnalysis) -> dict:
    """The `poincare` object of the JSON output (docs: the README's "Command line")."""
    return {
        "dimension": result.dimension,
        "eigenvalues": [[float(v.real), float(v.imag)] for v in result.eigenvalues],
        "leading": result.leading,
        "analytic_eigenvalue": result.analytic_eigenvalue,
        "fixed_point": [float(v) for v in result.fixed_point],
        "fixed_point_residual": result.fixed_point_residual,
        "iterations": result.iterations,
        "dt": result.dt,
        "step_sizes": list(result.step_sizes),
        "study": [{"step": s.step, "leading": s.leading, "second": s.second} for s in result.study],
    }




def speed_range_record(result: speed.SpeedRange) -> dict:
    """The `speed_range` object of the JSON output."""
    return {
        "min": result.min, "max": result.max, "candidates": result.candidates, "admissible": result.admissible,
        "zmp_bounds": list(result.zmp_bounds), "spacing": result.spacing,
        "rows": [{"speed": r.speed, "zmp_start": r.zmp_start, "zmp_end": r.zmp_end, "eigenvalue": r.eigenvalue,
                  "step_duration": r.step_duration} for r in result.rows],
    }


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    """Run `zmp-analyse` with `argv` (default: the process's arguments); returns the exit status."""
    args = parser(prog).parse_args(argv)
    try:
        if not args.dt > 0.0:
            raise OptionError(f"must be a positive time step in seconds, got {args.dt}", option="--dt")
        check_output_file(args.json, "--json")
        biped = Biped(args.urdf)
        gait = load_gait(args.gait, biped.description)
        orbit = analyse(biped, gait)
        print(orbit.summary(), flush=True)
        record = {"gait": str(args.gait), "urdf": str(args.urdf), "orbit": asdict(orbit_report(orbit))}
        if args.poincare:
            result = poincare.analyse_poincare(Biped(args.urdf), Controller(biped, gait), orbit,
                                               SimulationSettings(dt=args.dt))
            print(result.summary(), flush=True)
            record["poincare"] = poincare_record(result)
        if args.speed_range:
            result = speed.speed_range(speed.zmp_family(biped, gait))
            print(result.summary(), flush=True)
            record["speed_range"] = speed_range_record(result)
        if args.json is not None:
            args.json.write_text(json.dumps(record, indent=2, allow_nan=False) + "\n")
    except ZmpPathfollowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_HOLDS if not orbit.failed else EXIT_FAILS
