"""The speed regulator in MuJoCo (docs/mujoco.md, "Speed regulation in MuJoCo"): each mismatched plant
walked 20 steps from the walk's perturbed start, unregulated and at a target speed, under each ṡ⁺
estimate of the hand-over; then a speed schedule on the shipped plant.

    python -m scripts.experiments.mujoco_speed [--steps 20] [--target 0.42] [--estimates eq32,impact_factor]
                                               [--plants shipped,torso_x1.3,...] [--schedule 0:0.42,6:0.8,14:0.5]

One line per walk: plant, estimate, regulated or not, steps walked (and the failure), mean speed of
the last 5 steps and its error against the target, the largest CoP error after the transient.
"""
from __future__ import annotations

import math
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from zmp_pathfollow import Biped, Controller, analyse, load_gait
from zmp_pathfollow import simulate as sim
from zmp_pathfollow import walk as wk
from zmp_pathfollow.cli.parser import OneLineParser, comma_choices, positive_int, speed_schedule
from zmp_pathfollow.description import DEFAULT_URDF
from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
from zmp_pathfollow.gait import DEFAULT_GAIT
from zmp_pathfollow.mujoco_engine import SDOT_ESTIMATES, EngineSettings, mujoco_walk
from zmp_pathfollow.robustness import massive_links
from zmp_pathfollow.speed import SpeedRegulator, zmp_family, zmp_line

from . import guarded


def plant_changes() -> dict[str, list[LinkChange]]:
    """The plants of issue 13's mismatch list, by name (the torso's CoM moved along its x, forward +)."""
    out: dict[str, list[LinkChange]] = {"shipped": []}
    for scale in (0.9, 1.1, 1.2, 1.3):
        out[f"torso_x{scale:g}"] = [LinkChange("torso", mass_scale=scale)]
    for dx in (-0.02, -0.01, 0.01, 0.02):
        out[f"com_{dx * 100:+g}cm"] = [LinkChange("torso", com_shift=(dx, 0.0))]
    links = massive_links(Path(DEFAULT_URDF).read_text())
    for scale in (0.95, 1.05):
        out[f"all_x{scale:g}"] = [LinkChange(link, mass_scale=scale) for link in links]
    return out


def plants(names: tuple[str, ...]) -> Iterator[tuple[str, Biped]]:
    """(name, `Biped`) of each plant of `names` (`plant_changes`), their URDFs in a temporary folder
    that lasts while the plants are walked."""
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            changes = plant_changes()[name]
            yield name, (Biped(perturbed_urdf(DEFAULT_URDF, changes, Path(tmp) / f"{name}.urdf")) if changes
                         else Biped())


def walk_start(biped: Biped, gait) -> sim.InitialState:
    """The start of `scripts.walk`: the default ṡ off the orbit's and 0.03 rad joint errors."""
    orbit = analyse(biped, gait)
    sdot0 = wk.default_sdot0(biped, gait, orbit, wk.DEFAULT_MU)
    error = wk.initial_joint_error(Controller(Biped(), gait), "left", wk.DEFAULT_INITIAL_ERROR, sdot0)
    return sim.initial_state_on_path(gait, "left", sdot=sdot0, joint_error=error)


def run(plant_biped: Biped, gait, start, steps: int, settings: EngineSettings,
        schedule: tuple[tuple[int, float], ...] | None, option: str = "--target"):
    """One MuJoCo walk, regulated to `schedule` (None: unregulated; given by `option`); (result, regulator)."""
    regulator = None
    if schedule:
        family = zmp_family(Biped(), gait)
        regulator = SpeedRegulator(family, zmp_line(family), schedule, option=option)
    result = mujoco_walk(Controller(Biped(), gait), start, steps, settings, plant=plant_biped, regulator=regulator)
    return result, regulator


def summary(result, target: float | None, last: int = 5) -> str:
    """Steps walked, the mean speed of the last `last` steps and its error against `target`, the CoP error."""
    speeds = np.array([st.speed for st in result.steps])
    fail = "" if result.failure is None else f" ({result.failure.reason}, step {result.failure.step})"
    mean = float(np.mean(speeds[-last:])) if len(speeds) >= last else math.nan
    err = f"{(mean / target - 1) * 100:+.2f} %" if target and math.isfinite(mean) else "-"
    cop = max((st.max_cop_error for st in result.steps[1:]), default=math.nan)
    return f"{len(result.steps):2d} steps{fail:28s} last-{last} speed {mean:.4f} m/s ({err}), CoP {cop * 1e3:.2f} mm"


def main(argv: list[str] | None = None) -> int:
    """Run the study and print one line per walk, then the schedule's steps."""
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=positive_int, default=20)
    parser.add_argument("--target", type=float, default=0.42)
    parser.add_argument("--estimates", type=comma_choices(SDOT_ESTIMATES), default=SDOT_ESTIMATES)
    parser.add_argument("--plants", type=comma_choices(tuple(plant_changes())), default=tuple(plant_changes()))
    parser.add_argument("--schedule", type=lambda text: speed_schedule(text) if text else (),
                        default="0:0.42,6:0.8,14:0.5", help="K:V[,K:V...] on the shipped plant ('' for none)")
    parser.add_argument("--unregulated", action="store_true", help="also walk each plant unregulated")
    parser.add_argument("--per-step", action="store_true", help="print every step's speed and ZMP path")
    args = parser.parse_args(argv)
    return guarded(lambda: study(args.steps, args.target, args.estimates, args.plants, args.schedule,
                                 args.unregulated, args.per_step))


def study(steps: int, target: float, estimates: tuple[str, ...], names: tuple[str, ...],
          schedule: tuple[tuple[int, float], ...], unregulated: bool, per_step: bool) -> None:
    """The walks of `main`, printed as they end."""
    gait = load_gait(DEFAULT_GAIT)
    start = walk_start(Biped(), gait)
    for name, biped in plants(names):
        for estimate in estimates:
            settings = EngineSettings(sdot_estimate=estimate)
            for pairs in ((None,) if unregulated else ()) + (((0, target),),):
                result, _ = run(biped, gait, start, steps, settings, pairs)
                what = "unregulated" if pairs is None else f"target {target:g}"
                print(f"{name:12s} {estimate:13s} {what:12s} {summary(result, target)}", flush=True)
                if per_step:
                    print("   " + " ".join(f"{st.speed:.3f}@{st.zmp_end:+.3f}" for st in result.steps))
    if schedule:
        text = ",".join(f"{k}:{v:g}" for k, v in schedule)
        for estimate in estimates:
            result, _ = run(Biped(), gait, start, steps, EngineSettings(sdot_estimate=estimate), schedule,
                            "--schedule")
            print(f"schedule {text} {estimate}: {result.status}, {len(result.steps)} steps")
            for st in result.steps:
                gap = (st.speed / st.target_speed - 1) * 100
                print(f"  step {st.index:2d} target {st.target_speed:.3f} speed {st.speed:.4f} ({gap:+.2f} %) "
                      f"ZMP ({st.zmp_start:+.4f}, {st.zmp_end:+.4f})")


if __name__ == "__main__":
    raise SystemExit(main())
