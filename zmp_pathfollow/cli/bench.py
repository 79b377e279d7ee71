"""`zmp-bench`: time the walking simulation against its Pinocchio floor and MuJoCo, and the analysis.

    zmp-bench [--json FILE] [--repeats N] [--design-repeats N] [--no-design] [--reference] [--steps N]
              [--no-throughput]

(`python -m scripts.bench` from the repository runs the same command.) Prints the machine, the library
versions and the table of `zmp_pathfollow.bench` (medians of measured timings and their ratios);
`--json` also writes them as JSON. Run it on an idle core (`OMP_NUM_THREADS=1`). Exit status 0, or 2 on
bad input.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from zmp_pathfollow import bench
from zmp_pathfollow.cli.parser import OneLineParser, positive_int
from zmp_pathfollow.errors import OptionError, ZmpPathfollowError
from zmp_pathfollow.gait import DEFAULT_GAIT
from zmp_pathfollow.walk import check_output_file

#: The command's name as installed (`pyproject.toml`, `[project.scripts]`).
PROG = "zmp-bench"
#: Exit statuses [-]: done, bad input.
EXIT_OK, EXIT_BAD_INPUT = 0, 2


def parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The command line of `zmp-bench`; `prog` is the name shown in the usage line."""
    p = OneLineParser(prog=prog,
                      description="Time the walking simulation (continuous and sampled-data), its Pinocchio "
                                  "floor, MuJoCo's PD loop on the same URDF, the analytic return map, a gait "
                                  "design and a full-order Poincare step; medians over repeated runs.")
    p.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="also write the results here as JSON (timings, ratios, machine, versions)")
    p.add_argument("--repeats", type=positive_int, default=5, metavar="N",
                   help="runs per timing (default 5)")
    p.add_argument("--design-repeats", type=positive_int, default=None, metavar="N",
                   help="gait designs to time (default 1: one takes seconds)")
    p.add_argument("--no-design", action="store_true", help="skip the gait design timing")
    p.add_argument("--reference", action="store_true",
                   help="also time the role-ordered numpy reference route (about 2 s per 10-step walk)")
    p.add_argument("--steps", type=positive_int, default=bench.WALK_STEPS, metavar="N",
                   help=f"steps per benchmark walk (default {bench.WALK_STEPS})")
    p.add_argument("--no-throughput", action="store_true",
                   help="skip the robustness cases per second on 1 and 2 worker processes")
    p.add_argument("--gait", type=Path, default=DEFAULT_GAIT, metavar="FILE", help="gait file (default: shipped)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    """Run `zmp-bench` with `argv` (default: the process's arguments); returns the exit status."""
    args = parser(prog).parse_args(argv)

    def say(line: str) -> None:
        print(f"bench: {line}", file=sys.stderr, flush=True)

    try:
        if args.no_design and args.design_repeats is not None:
            raise OptionError("times the gait design that --no-design skips", option="--design-repeats")
        if args.json is not None:
            check_output_file(Path(args.json), "--json")
        result = bench.run_benchmark(repeats=args.repeats, gait_path=args.gait,
                                     design_repeats=1 if args.design_repeats is None else args.design_repeats,
                                     with_design=not args.no_design, steps=args.steps,
                                     with_reference=args.reference, with_throughput=not args.no_throughput,
                                     progress=None if args.quiet else say)
        print(result.table(), flush=True)
        if args.json is not None:
            bench.write_json(result, args.json)
    except ZmpPathfollowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK
