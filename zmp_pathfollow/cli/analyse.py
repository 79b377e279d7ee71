"""`zmp-analyse`: a gait's analytic periodic orbit and every condition, and its full-order Poincaré map.

    zmp-analyse [--gait FILE] [--urdf FILE] [--poincare] [--dt SECONDS] [--speed-range] [--json FILE]

(`python -m scripts.analyse` from the repository runs the same command.) Exit status: 0 every
analytic condition holds, 1 one fails (printed), 2 bad input or a Poincaré map that cannot be
evaluated (one line on stderr).

A gait with a foot rotation (format version 2) prints its two-phase orbit and the conditions of both
phases (docs/rotation.md); its JSON adds a `foot_rotation` object. `--speed-range` sweeps the linear ZMP
paths of a flat-foot gait and refuses a rotation gait; `--poincare` on one runs if the simulator takes
it, and otherwise says so naming the option.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from zmp_pathfollow import poincare, speed
from zmp_pathfollow.analysis import Condition, OrbitAnalysis, analyse
from zmp_pathfollow.cli.parser import OneLineParser, add_model_options
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.errors import GaitError, OptionError, PoincareError, ZmpPathfollowError
from zmp_pathfollow.gait import Gait, load_gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import DEFAULT_DT, SimulationSettings, check_time_step
from zmp_pathfollow.walk import check_output_file, orbit_report, writing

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
    p.add_argument("--dt", type=float, default=None, metavar="SECONDS",
                   help=f"with --poincare: integration step of the simulated map [s] (default {DEFAULT_DT})")
    p.add_argument("--speed-range", action="store_true",
                   help="also sweep the linear ZMP paths over the sole (within the design's margin) and print the "
                        "speeds the gait's joint path walks at through its ZMP path, with the path of each (flat-foot "
                        "gaits only)")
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


def condition_record(c: Condition) -> dict:
    """One condition of the JSON output: its name, whether it holds, its value, relation and bound."""
    return {"name": c.name, "holds": c.holds, "value": _finite(c.value), "relation": c.relation,
            "bound": _finite(c.bound)}


def _finite(value: float) -> float | None:
    """A float for JSON, None where it is not finite (JSON has no nan or inf)."""
    return float(value) if math.isfinite(value) else None


def rotation_record(orbit: OrbitAnalysis) -> dict:
    """The `foot_rotation` object of a rotation gait's JSON output: s_r, the phases' Φ and I, the
    two-phase map (δ, λ, Ψ, w*, period), the rotation's start time on the orbit, the foot's pitch at the
    impact and its largest value, the toe reaction's margins, the landing pose and every condition."""
    f = orbit.foot_rotation
    return {
        "s_r": f.start,
        "phases": {"flat": {"Phi": _finite(f.Phi1), "I": _finite(f.I1)},
                   "rotation": {"Phi": _finite(f.Phi2), "I": _finite(f.I2)}},
        "delta": _finite(orbit.delta), "eigenvalue": _finite(orbit.eigenvalue), "Psi": _finite(orbit.Psi),
        "w_star": _finite(orbit.w_star), "step_duration": _finite(orbit.step_duration),
        "rotation_start_time": _finite(f.start_time), "final_foot_pitch": f.final_pitch,
        "max_foot_pitch": f.max_pitch, "heel_lift_margin": f.heel_lift_margin,
        "min_toe_normal_force": _finite(f.min_toe_normal_force),
        "max_toe_friction_ratio": _finite(f.max_toe_friction_ratio),
        "landing_pose": [_finite(v) for v in f.landing_pose],
        "conditions": [condition_record(c) for c in orbit.conditions],
    }


def speed_range_record(result: speed.SpeedRange) -> dict:
    """The `speed_range` object of the JSON output."""
    return {
        "min": result.min, "max": result.max, "candidates": result.candidates, "admissible": result.admissible,
        "zmp_bounds": list(result.zmp_bounds), "spacing": result.spacing,
        "rows": [{"speed": r.speed, "zmp_start": r.zmp_start, "zmp_end": r.zmp_end, "eigenvalue": r.eigenvalue,
                  "step_duration": r.step_duration} for r in result.rows],
    }


def _poincare(biped: Biped, gait: Gait, orbit: OrbitAnalysis, args: argparse.Namespace) -> poincare.PoincareAnalysis:
    """The Poincaré map of `--poincare`; on a rotation gait a refusal or failure names the option (the
    simulator's rotation phase may not take the gait, and then the map cannot be taken)."""
    try:
        return poincare.analyse_poincare(Biped(args.urdf), Controller(biped, gait), orbit,
                                         SimulationSettings(dt=DEFAULT_DT if args.dt is None else args.dt))
    except ZmpPathfollowError as exc:
        if isinstance(exc, PoincareError) and exc.reason == "no_orbit":  # the gait's fault, not the option's
            raise GaitError(f"--poincare: {exc}", path=gait.source) from None
        if gait.foot_rotation is None:
            raise
        raise OptionError(f"cannot take the Poincare map of a gait with a foot rotation: {exc}",
                          option="--poincare") from None


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    """Run `zmp-analyse` with `argv` (default: the process's arguments); returns the exit status."""
    args = parser(prog).parse_args(argv)
    try:
        if args.dt is not None:
            if not args.poincare:
                raise OptionError("is the step of the simulated Poincare map: give --poincare", option="--dt")
            check_time_step(args.dt)
        check_output_file(args.json, "--json")
        biped = Biped(args.urdf)
        gait = load_gait(args.gait, biped.description)
        if args.speed_range and gait.foot_rotation is not None:
            raise OptionError(f"sweeps the linear ZMP paths of a flat-foot gait; {args.gait} has a foot rotation "
                              f"from s = {gait.foot_rotation.start:g}, whose ZMP path ends at the toe",
                              option="--speed-range")
        orbit = analyse(biped, gait)
        print(orbit.summary(), flush=True)
        record = {"gait": str(args.gait), "urdf": str(args.urdf), "orbit": asdict(orbit_report(orbit))}
        if orbit.foot_rotation is not None:
            record["foot_rotation"] = rotation_record(orbit)
        if args.poincare:
            result = _poincare(biped, gait, orbit, args)
            print(result.summary(), flush=True)
            record["poincare"] = poincare_record(result)
        if args.speed_range:
            result = speed.speed_range(speed.zmp_family(biped, gait))
            print(result.summary(), flush=True)
            record["speed_range"] = speed_range_record(result)
        if args.json is not None:
            with writing(args.json, "--json"):
                args.json.write_text(json.dumps(record, indent=2, allow_nan=False) + "\n")
    except ZmpPathfollowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_HOLDS if not orbit.failed else EXIT_FAILS
