"""Adapting the controller's model in MuJoCo (docs/mujoco.md, "(c) Adapting the model"): on the plants of
the authority study and the shipped one, the torso's parameters fitted to MuJoCo's measurements of the
first steps against the plant's own, and the walk from the walk's perturbed start with the hand-over's
ṡ⁺ from the model's impact factor, regulated to a target speed (and unregulated), under:

    none        the law as it is (the authority study's row)
    both        the measured wrench and the joint observer (the authority study's row)
    adapt       the model adapted after the first N steps (EngineSettings.adapt_after_steps), nothing else
    adapt+both  the adapted model with the measured wrench and the joint observer

    python -m scripts.experiments.mujoco_adaptation [--plants shipped,torso_x1.3] [--modes adapt,adapt+both]
                                                    [--adapt-after 1] [--steps 20] [--target 0.42]
                                                    [--observer-time 0.3] [--unregulated]

One line per walk (`mujoco_authority.line`: steps walked, the last 5 steps' mean speed against the target,
the largest CoP error after the transient over steps 5 on and its median, the largest foot pitch), and per
plant the estimate: mass [kg], CoM (x, z) [mm] and pitch inertia about the CoM [kg·m²] against the plant's,
with the fit's samples, residual RMS and condition number.
"""
from __future__ import annotations

from zmp_pathfollow import Biped, load_gait
from zmp_pathfollow.cli.parser import OneLineParser, comma_choices, non_negative_float, positive_int
from zmp_pathfollow.gait import DEFAULT_GAIT
from zmp_pathfollow.identification import TorsoParameters
from zmp_pathfollow.mujoco_engine import EngineSettings

from . import guarded
from .mujoco_authority import line
from .mujoco_speed import plant_changes, plants, run, walk_start

MODES = ("none", "both", "adapt", "adapt+both")
DEFAULT_PLANTS = ("shipped", "torso_x1.2", "torso_x1.3", "com_-1cm", "com_-2cm")


def settings(mode: str, adapt_after: int, observer_time: float) -> EngineSettings:
    """The engine's settings for one mode (`MODES`), ṡ⁺ from the model's impact factor."""
    both = mode in ("both", "adapt+both")
    return EngineSettings(sdot_estimate="impact_factor", row_correction="wrench" if both else "none",
                          observer_time=observer_time if both else 0.0,
                          adapt_after_steps=adapt_after if mode.startswith("adapt") else 0)


def estimate_line(result, truth: TorsoParameters) -> str:
    """The adaptation's estimate against the plant's torso, or why there is none."""
    a = result.adaptation
    if a is None:
        return "no adaptation (the walk ended before it)"
    if a.estimate is None:
        return f"no estimate: {a.error}"
    e, fit = a.estimate.estimate, a.estimate
    text = (f"m {e.mass:.6f} kg (plant {truth.mass:.6f}, {(e.mass / truth.mass - 1) * 100:+.1e} %), "
            f"c ({e.com[0] * 1e3:+.4f}, {e.com[1] * 1e3:.4f}) mm (plant ({truth.com[0] * 1e3:+.4f}, "
            f"{truth.com[1] * 1e3:.4f})), I {e.inertia:.6f} kg m2 (plant {truth.inertia:.6f}); "
            f"{fit.samples} samples before step {a.step}, residual RMS "
            f"({', '.join(f'{v:.1e}' for v in fit.residual_rms)}) of ({', '.join(f'{v:.3g}' for v in fit.rhs_rms)}), "
            f"condition {fit.condition:.3g}, impact residual {a.impact_residual:.4f}")
    return text if a.adapted else text + f"; model kept: {a.error}"


def main(argv: list[str] | None = None) -> int:
    """Run the study and print one line per walk and per estimate."""
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=comma_choices(tuple(plant_changes())), default=DEFAULT_PLANTS)
    parser.add_argument("--modes", type=comma_choices(MODES), default=MODES)
    parser.add_argument("--adapt-after", type=positive_int, default=1)
    parser.add_argument("--steps", type=positive_int, default=20)
    parser.add_argument("--target", type=float, default=0.42)
    parser.add_argument("--observer-time", type=non_negative_float, default=0.3)
    parser.add_argument("--unregulated", action="store_true", help="also walk each plant unregulated")
    args = parser.parse_args(argv)
    return guarded(lambda: study(args))


def study(args) -> None:
    """The walks of `main`, printed as they end."""
    gait = load_gait(DEFAULT_GAIT)
    start = walk_start(Biped(), gait)
    for name, biped in plants(args.plants):
        truth = TorsoParameters.of(biped)
        for mode in args.modes:
            schedules = ((None,) if args.unregulated else ()) + (((0, args.target),),)
            for schedule in schedules:
                result, _ = run(biped, gait, start, args.steps,
                                settings(mode, args.adapt_after, args.observer_time), schedule)
                what = "unregulated" if schedule is None else f"target {args.target:g}"
                print(f"{name:11s} {mode:10s} {what:12s} {line(result, args.target)}", flush=True)
                if mode.startswith("adapt"):
                    print(f"{name:11s} {'':10s} {'':12s} estimate {estimate_line(result, truth)}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
