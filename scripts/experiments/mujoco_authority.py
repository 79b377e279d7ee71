"""The ZMP law's authority in MuJoCo (docs/mujoco.md, "Authority"): the plants where the ZMP path has
too little of it (the torso 20-30 % heavier, its CoM 1-2 cm back), walked 20 steps from the walk's
perturbed start with the hand-over's ṡ⁺ from the model's impact factor, unregulated and at a target
speed, under each correction of the law from MuJoCo's measurements:

    none      the law as it is
    wrench    the ZMP row corrected by the stance foot's measured wrench (EngineSettings.row_correction)
    observer  a momentum observer's model error torque subtracted from τ (EngineSettings.observer_time)
    both      the two together

    python -m scripts.experiments.mujoco_authority [--plants torso_x1.3,com_-2cm] [--corrections none,wrench]
                                                   [--steps 20] [--target 0.42] [--observer-time 0.3]

One line per walk: steps walked (and the failure), mean speed of the last 5 steps and its error against
the target, the largest CoP error after the transient over steps 5 on (and its median), the largest foot pitch.
"""
from __future__ import annotations

import math

import numpy as np

from zmp_pathfollow import Biped, load_gait
from zmp_pathfollow.cli.parser import OneLineParser, comma_choices, non_negative_float, positive_int
from zmp_pathfollow.gait import DEFAULT_GAIT
from zmp_pathfollow.mujoco_engine import EngineSettings

from . import guarded
from .mujoco_speed import plant_changes, plants, run, walk_start

CORRECTIONS = ("none", "wrench", "observer", "both")


def settings(correction: str, observer_time: float) -> EngineSettings:
    """The engine's settings for one correction (`CORRECTIONS`), ṡ⁺ from the model's impact factor."""
    return EngineSettings(sdot_estimate="impact_factor",
                          row_correction="wrench" if correction in ("wrench", "both") else "none",
                          observer_time=observer_time if correction in ("observer", "both") else 0.0)


def line(result, target: float, last: int = 5, settled: int = 5) -> str:
    """Steps, the last steps' mean speed against the target, the CoP error and foot pitch."""
    speeds = np.array([st.speed for st in result.steps])
    fail = "" if result.failure is None else f" ({result.failure.reason}, step {result.failure.step})"
    mean = float(np.mean(speeds[-last:])) if len(speeds) >= last else math.nan
    err = f"{(mean / target - 1) * 100:+.2f} %" if math.isfinite(mean) else "-"
    cop = [st.max_cop_error for st in result.steps[settled:]]
    cop_txt = f"{max(cop) * 1e3:.2f} mm (median {np.median(cop) * 1e3:.2f})" if cop else "-"
    pitch = max((st.max_foot_pitch for st in result.steps), default=math.nan)
    return (f"{len(result.steps):2d} steps{fail:26s} last-{last} {mean:.4f} m/s ({err:>8s}), "
            f"CoP steps {settled}+ {cop_txt}, pitch {pitch * 1e3:.2f} mrad")


def main(argv: list[str] | None = None) -> int:
    """Run the study and print one line per walk."""
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=comma_choices(tuple(plant_changes())),
                        default=("torso_x1.2", "torso_x1.3", "com_-1cm", "com_-2cm"))
    parser.add_argument("--corrections", type=comma_choices(CORRECTIONS), default=CORRECTIONS)
    parser.add_argument("--steps", type=positive_int, default=20)
    parser.add_argument("--target", type=float, default=0.42)
    parser.add_argument("--observer-time", type=non_negative_float, default=0.3)
    args = parser.parse_args(argv)
    return guarded(lambda: study(args))


def study(args) -> None:
    """The walks of `main`, printed as they end."""
    gait = load_gait(DEFAULT_GAIT)
    start = walk_start(Biped(), gait)
    for name, biped in plants(args.plants):
        for correction in args.corrections:
            for schedule in (None, ((0, args.target),)):
                result, _ = run(biped, gait, start, args.steps, settings(correction, args.observer_time), schedule)
                what = "unregulated" if schedule is None else f"target {args.target:g}"
                print(f"{name:11s} {correction:9s} {what:12s} {line(result, args.target)}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
