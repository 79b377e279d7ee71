"""The main job: walk a gait from a perturbed start, report it against the analytic return map, write it.

`run_walk(options)` loads the robot and the gait, analyses the gait's periodic orbit (the analytic
return map), starts on the path at s = 0 with joint errors and a ṡ off the orbit's, simulates, and
returns a `WalkOutcome` whose `report` is the JSON object of `--json` (frozen dataclasses,
`to_dict()`). `write_outputs` writes the JSON, the figures and the HTML animation. A walk that falls
is a result, not an error: its report says why, and everything computed up to the fall is written.
Bad input (files, options, output paths) raises a `ZmpPathfollowError` before anything is simulated.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import analysis
from . import simulate as sim
from .analysis import OrbitAnalysis, analyse
from .controller import Controller, ControllerParams
from .description import DEFAULT_URDF, ROLES, SIDES, other_side
from .disturbance import Delay, Force, ForceRecord, Push, PushRecord, SensorNoise
from .errors import ControlError, GaitError, OptionError
from .gait import DEFAULT_GAIT, Gait, load_gait
from .model import Biped, heel_toe_heights
from .mujoco_engine import DEFAULT_CONTROL_RATE as ENGINE_CONTROL_RATE
from .mujoco_engine import DEFAULT_TIMESTEP as ENGINE_TIMESTEP
from .mujoco_engine import ROW_CORRECTIONS, Adaptation, EngineSettings, EngineStep, mujoco_walk
from .speed import SpeedDecision, SpeedRegulator, simulate_regulated, zmp_family, zmp_line

#: Engines a walk runs on: the package's rigid simulator, or MuJoCo with unilateral foot contact.
ENGINES: tuple[str, ...] = ("rigid", "mujoco")

#: Steps walked by default [-].
DEFAULT_STEPS = 10
#: Integration step of the plant [s] (the simulator's own default).
DEFAULT_DT = sim.DEFAULT_DT
#: Initial joint error [rad]: every joint starts this far off the path (signs: `initial_joint_error`).
DEFAULT_INITIAL_ERROR = 0.03
#: Offsets of the default initial ṡ from the orbit's ṡ after impact, tried in this order [-]: large
#: enough that the convergence of ṡ⁻ to the fixed point shows over the first steps (`default_sdot0`).
SDOT_OFFSETS = (0.12, -0.12, 0.06, -0.06, 0.03, -0.03)
#: Samples along s of the analytic first-step check [-].
MARGIN_SAMPLES = 201
#: Largest fraction of a step's path one integration step may cover at the start, ṡ0 dt [-] (20 steps per step).
MAX_PATH_FRACTION_PER_DT = 0.05
#: Coulomb friction coefficient sole/ground [-].
DEFAULT_MU = analysis.DEFAULT_MU

Progress = Callable[[str], None]


def _finite(x: float | None) -> float | None:
    """A JSON-safe float: NaN and infinities become null."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def check_output_file(path: Path | None, option: str) -> None:
    """`OptionError` unless `path` can be written as a file (checked before a long walk)."""
    if path is None:
        return
    if path.is_dir():
        raise OptionError(f"'{path}' is a directory, expected a file path", option=option, value=str(path))
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OptionError(f"cannot write '{path}': directory '{parent}' does not exist", option=option,
                          value=str(path))
    if (path.exists() and not os.access(path, os.W_OK)) or not os.access(parent, os.W_OK):
        raise OptionError(f"cannot write '{path}': permission denied", option=option, value=str(path))


def check_distinct_outputs(*outputs: tuple[Path | None, str]) -> None:
    """`OptionError` if two output options, (path, option) pairs, name one file: the later write would
    silently replace the earlier."""
    seen: dict[Path, str] = {}
    for path, option in outputs:
        if path is None:
            continue
        key = path.resolve()
        if key in seen:
            raise OptionError(f"'{path}' is also the file of {seen[key]}: one output would overwrite the other",
                              option=option, value=str(path))
        seen[key] = option


@contextmanager
def writing(path: Path, option: str) -> Iterator[None]:
    """Around the writes of one output: an `OSError` (a full disk, a path under /proc) becomes an
    `OptionError` naming `option` and the file."""
    try:
        yield
    except OSError as exc:
        raise OptionError(f"cannot write '{path}' ({exc.strerror or exc})", option=option, value=str(path)) from None

def check_output_dir(path: Path | None, option: str) -> None:
    """`OptionError` unless `path` is, or can be made, a writable directory (created now)."""
    if path is None:
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OptionError(f"cannot use '{path}' as a directory: a file is in the way", option=option,
                          value=str(path)) from None
    except OSError as exc:
        raise OptionError(f"cannot create directory '{path}' ({exc.strerror})", option=option,
                          value=str(path)) from None
    if not os.access(path, os.W_OK):
        raise OptionError(f"cannot write into '{path}': permission denied", option=option, value=str(path))


@dataclass(frozen=True)
class WalkOptions:
    """Everything a walk needs; the command line maps one option to one field.

    `steps` [-] and `dt` [s] must be positive; `control_rate` [Hz] (None: the controller acts at every
    integration step) turns on the sampled-data mode; `initial_error` [rad] is the magnitude of the
    initial joint errors; `sdot0` [1/s] the initial ṡ (None: `default_sdot0`, a few percent off the
    orbit's ṡ after impact); `mu` [-] the friction coefficient; `pushes` impulses on the torso that
    only the plant feels (`disturbance.Push`, step index within `steps`), `forces` constant forces on
    it over time windows (`disturbance.Force`); `plant_urdf` the simulated
    robot's own URDF (None: `urdf`, the controller's model; `disturbance.perturbed_urdf` writes one with
    other masses or CoMs); `noise_q` [rad], `noise_dq` [rad/s], `seed` and `delay` [control periods]
    act on the controller's measurements in the sampled-data mode (`disturbance.SensorNoise`,
    `Delay`); `torque_limit` [N·m] clips what the plant's joints receive (a value or "urdf": each
    joint's effort); `target_speed` [m/s] or `speed_schedule` ((step, speed) pairs from step 0)
    regulate the speed step to step through the ZMP path (`speed.SpeedRegulator`); `engine` "rigid"
    (the package's simulator) or "mujoco" (`mujoco_engine`, unilateral contact; sampled at
    `control_rate`, default 1 kHz, none of the disturbances; `sdot_estimate` its ṡ⁺ at each hand-over,
    `mujoco_engine.SDOT_ESTIMATES`; `row_correction` the ZMP row corrected by the measured foot wrench,
    `observer_time` [s] a joint momentum observer's time constant, 0 for none; `adapt_after` the steps
    after which the controller's torso is fitted to MuJoCo's measurements, 0 for never). Output paths
    are optional.
    """

    gait: Path = DEFAULT_GAIT
    urdf: Path = DEFAULT_URDF
    steps: int = DEFAULT_STEPS
    dt: float = DEFAULT_DT
    control_rate: float | None = None
    initial_error: float = DEFAULT_INITIAL_ERROR
    sdot0: float | None = None
    mu: float = DEFAULT_MU
    side: str = "left"
    json_path: Path | None = None
    plots_dir: Path | None = None
    html_path: Path | None = None
    pushes: tuple[Push, ...] = ()
    forces: tuple[Force, ...] = ()
    plant_urdf: Path | None = None
    noise_q: float = 0.0
    noise_dq: float = 0.0
    seed: int = 0
    delay: int = 0
    torque_limit: float | str | None = None
    target_speed: float | None = None
    speed_schedule: tuple[tuple[int, float], ...] = ()
    engine: str = "rigid"
    sdot_estimate: str = "eq32"
    row_correction: str = "none"
    observer_time: float = 0.0
    adapt_after: int = 0

    @property
    def schedule(self) -> tuple[tuple[int, float], ...]:
        """The regulator's (step, target speed) pairs; () for an unregulated walk."""
        return ((0, self.target_speed),) if self.target_speed is not None else self.speed_schedule

    def validate(self) -> None:
        """Raise `OptionError` naming the first unusable option; prepares the output directory."""
        if not (isinstance(self.steps, int) and self.steps > 0):
            raise OptionError(f"must be a positive integer, got {self.steps}", option="--steps", value=self.steps)
        sim.check_time_step(self.dt)
        if self.control_rate is not None:
            if not (math.isfinite(self.control_rate) and self.control_rate > 0.0):
                raise OptionError(f"must be a positive rate in Hz, got {self.control_rate}",
                                  option="--control-rate", value=self.control_rate)
            # the engine holds the torques over whole integration steps (simulate.simulate; MuJoCo's own step)
            step = ENGINE_TIMESTEP if self.engine == "mujoco" else self.dt
            ratio = 1.0 / (self.control_rate * step)
            if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                what = f"MuJoCo's step of {step:g} s" if self.engine == "mujoco" else f"dt = {step:g} s"
                raise OptionError(f"the control period 1/{self.control_rate:g} s is not a multiple of {what}; "
                                  "choose a rate so that it is", option="--control-rate", value=self.control_rate)
        if not (math.isfinite(self.initial_error) and self.initial_error >= 0.0):
            raise OptionError(f"must be a non-negative angle in radians, got {self.initial_error}",
                              option="--initial-error", value=self.initial_error)
        if self.sdot0 is not None and not (math.isfinite(self.sdot0) and self.sdot0 > 0.0):
            raise OptionError(f"must be a positive path rate in 1/s, got {self.sdot0}", option="--sdot0",
                              value=self.sdot0)
        if self.sdot0 is not None and self.sdot0 * self.dt > MAX_PATH_FRACTION_PER_DT:
            raise OptionError(f"{self.sdot0:g} 1/s would cross a step in fewer than "
                              f"{1.0 / MAX_PATH_FRACTION_PER_DT:g} integration steps of --dt {self.dt:g} s "
                              f"(at most {MAX_PATH_FRACTION_PER_DT / self.dt:g} 1/s)", option="--sdot0",
                              value=self.sdot0)
        if not (math.isfinite(self.mu) and self.mu > 0.0):
            raise OptionError(f"must be positive, got {self.mu}", option="--mu", value=self.mu)
        if self.side not in SIDES:
            raise OptionError(f"must be one of {SIDES}, got {self.side!r}", option="--side", value=self.side)
        for option, value in (("--noise-q", self.noise_q), ("--noise-dq", self.noise_dq)):
            if not (math.isfinite(value) and value >= 0.0):
                raise OptionError(f"must be a standard deviation >= 0, got {value}", option=option, value=value)
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise OptionError(f"must be an integer >= 0, got {self.seed}", option="--seed", value=self.seed)
        if self.delay < 0:
            raise OptionError(f"must be a number of control periods >= 0, got {self.delay}", option="--delay",
                              value=self.delay)
        if self.control_rate is None:
            for option, value in (("--noise-q", self.noise_q), ("--noise-dq", self.noise_dq), ("--delay", self.delay)):
                if value:
                    raise OptionError("acts on the controller's measurements, which only the sampled-data mode "
                                      "takes: give --control-rate", option=option, value=value)
        if self.torque_limit is not None and self.torque_limit != "urdf" and not (
                isinstance(self.torque_limit, float) and math.isfinite(self.torque_limit) and self.torque_limit > 0.0):
            raise OptionError(f"must be a positive torque in N m or 'urdf', got {self.torque_limit!r}",
                              option="--torque-limit", value=self.torque_limit)
        if self.engine not in ENGINES:
            raise OptionError(f"must be one of {', '.join(ENGINES)}, got {self.engine!r}", option="--engine",
                              value=self.engine)
        if self.sdot_estimate != "eq32" and self.engine != "mujoco":
            raise OptionError("chooses MuJoCo's hand-over estimate: give --engine mujoco", option="--sdot-estimate",
                              value=self.sdot_estimate)
        if self.row_correction not in ROW_CORRECTIONS:
            raise OptionError(f"must be one of {', '.join(ROW_CORRECTIONS)}, got {self.row_correction!r}",
                              option="--row-correction", value=self.row_correction)
        if not (math.isfinite(self.observer_time) and self.observer_time >= 0.0):
            raise OptionError(f"must be a time constant >= 0 in seconds, got {self.observer_time}",
                              option="--observer-time", value=self.observer_time)
        if not (isinstance(self.adapt_after, int) and self.adapt_after >= 0):
            raise OptionError(f"must be a number of steps >= 0, got {self.adapt_after}", option="--adapt-after",
                              value=self.adapt_after)
        for option, value in (("--row-correction", self.row_correction), ("--observer-time", self.observer_time),
                              ("--adapt-after", self.adapt_after)):
            if value not in ("none", 0, 0.0) and self.engine != "mujoco":
                raise OptionError("corrects the law from MuJoCo's measurements: give --engine mujoco", option=option,
                                  value=value)
        if self.adapt_after >= self.steps:
            raise OptionError(f"step {self.adapt_after} is beyond the walk's {self.steps} steps",
                              option="--adapt-after", value=self.adapt_after)
        if self.engine == "mujoco":
            taken = [name for name, given in (("--push", self.pushes), ("--force", self.forces),
                                              ("--noise-q", self.noise_q), ("--noise-dq", self.noise_dq),
                                              ("--delay", self.delay), ("--torque-limit", self.torque_limit))
                     if given]
            if taken:
                raise OptionError(f"--engine mujoco does not take {', '.join(taken)} (the rigid simulator's)",
                                  option="--engine", value=taken)
            if self.dt != DEFAULT_DT:
                raise OptionError(f"is the rigid simulator's step; MuJoCo steps at {ENGINE_TIMESTEP * 1e3:g} ms",
                                  option="--dt", value=self.dt)
        if self.target_speed is not None and self.speed_schedule:
            raise OptionError("give --target-speed or --speed-schedule, not both", option="--speed-schedule",
                              value=self.speed_schedule)
        for option, pairs in (("--target-speed", ((0, self.target_speed),) if self.target_speed is not None else ()),
                              ("--speed-schedule", self.speed_schedule)):
            for step, speed in pairs:
                if not (math.isfinite(speed) and speed > 0.0):
                    raise OptionError(f"must be a positive speed in m/s, got {speed}", option=option, value=speed)
                if step < 0:
                    raise OptionError(f"a step index must be >= 0, got {step}", option=option, value=step)
                if step >= self.steps:
                    raise OptionError(f"step {step} is beyond the walk's {self.steps} steps (0 to {self.steps - 1})",
                                      option=option, value=step)
        steps_given = [k for k, _ in self.speed_schedule]
        if len(set(steps_given)) != len(steps_given):
            twice = sorted({k for k in steps_given if steps_given.count(k) > 1})
            raise OptionError(f"step {twice[0]} is given twice", option="--speed-schedule", value=self.speed_schedule)
        if self.speed_schedule and min(k for k, _ in self.speed_schedule) != 0:
            raise OptionError("the schedule must give the speed from step 0 (0:V first)", option="--speed-schedule",
                              value=self.speed_schedule)
        for push in self.pushes:
            if push.step >= self.steps:
                raise OptionError(f"step {push.step} is beyond the walk's {self.steps} steps (0 to {self.steps - 1})",
                                  option="--push", value=push.step)
        check_output_file(self.json_path, "--json")
        check_output_file(self.html_path, "--html")
        check_distinct_outputs((self.json_path, "--json"), (self.html_path, "--html"))
        check_output_dir(self.plots_dir, "--plots")


# ------------------------------------------------------------------------------------------------
# The report (the `--json` object)
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FailureReport:
    """Why a walk stopped: `reason` (a short code), `message`, `time` [s], `step` (index)."""

    reason: str
    message: str
    time: float
    step: int


@dataclass(frozen=True)
class StepReport:
    """One walked step, SI units: duration [s], length [m], ṡ at impact [1/s], ZMP error [m], forces [N],
    the largest |τ| the plant received [N·m] and the samples a torque limit clipped; its `speed`
    (length / duration) [m/s], the ZMP path it walked (`zmp_start`, `zmp_end` [m]) and, under speed
    regulation, its `target_speed` [m/s] (and `predicted_sdot_before_impact` then the regulator's); in
    MuJoCo also the stance foot's largest pitch [rad] and slip [m], the centre of pressure's largest
    error against l_d(s) beyond the touchdown transient [m] and the double support's duration [s]; with
    a foot rotation, when it began [s], the stance foot's largest pitch [rad] and the toe reaction's
    least R_z [N] and largest friction ratio during it."""

    index: int
    stance_side: str
    t_start: float
    duration: float
    length: float
    sdot_before_impact: float | None
    sdot_after_impact: float | None
    max_zmp_error: float
    min_normal_force: float
    max_friction_ratio: float
    impact_admissible: bool
    predicted_sdot_before_impact: float | None = None
    max_abs_torque: float | None = None
    saturated_samples: int = 0
    speed: float | None = None
    zmp_start: float | None = None
    zmp_end: float | None = None
    target_speed: float | None = None
    max_foot_pitch: float | None = None
    max_foot_slip: float | None = None
    max_cop_error: float | None = None
    double_support_time: float | None = None
    rotation_start_time: float | None = None
    max_foot_rotation: float | None = None
    min_toe_force: float | None = None
    max_toe_friction_ratio: float | None = None


@dataclass(frozen=True)
class OrbitReport:
    """The gait's periodic orbit from the analytic return map (docs/method.md, "Zero dynamics and the
    return map"), SI units."""

    sdot_before_impact: float | None
    sdot_after_impact: float | None
    eigenvalue: float | None
    step_duration: float | None
    step_length: float | None
    speed: float | None
    exists: bool
    stable: bool
    admissible: bool
    failed_conditions: tuple[str, ...]


@dataclass(frozen=True)
class WalkSummary:
    """Measured over the walked steps: mean speed [m/s] over the whole walk (transient included) and
    the last step's speed, length [m] and period [s]; the worst ZMP error [m] and the smallest normal
    force [N] over the whole walk; the gap between the last ṡ⁻ and the fixed point [1/s]; the grid
    samples a torque limit clipped over the whole walk (the failed step's too)."""

    steps_walked: int
    distance: float
    walk_time: float
    mean_speed: float | None
    speed: float | None
    step_length: float | None
    step_period: float | None
    max_zmp_error: float | None
    min_normal_force: float | None
    sdot_gap_to_fixed_point: float | None
    saturated_samples: int = 0


@dataclass(frozen=True)
class RunSettings:
    """What the walk was run with: steps, dt [s] (the engine's step: MuJoCo's under `engine` "mujoco"),
    control rate [Hz] (None: continuous), initial joint error magnitude [rad] and the errors applied
    (e = q_d(0) - q, role order) [rad], initial ṡ [1/s], friction coefficient [-], first stance side,
    the role order of every 6-vector, the disturbances asked for (`pushes` as (step, s, P_x, P_z,
    duration), `forces` as (t0, duration, F_x, F_z)), the speed regulation's (step, target) pairs
    (`speed_schedule`, empty: unregulated), the `engine` and MuJoCo's hand-over estimate and
    corrections (`sdot_estimate`, `row_correction`, `observer_time` [s])."""

    steps: int
    dt: float
    control_rate: float | None
    initial_error: float
    initial_joint_error: tuple[float, ...]
    sdot0: float
    mu: float
    side: str
    roles: tuple[str, ...] = ROLES
    plant_urdf: str | None = None
    noise_q: float = 0.0
    noise_dq: float = 0.0
    seed: int = 0
    delay: int = 0
    torque_limit: float | str | None = None
    pushes: tuple[tuple[float, ...], ...] = ()
    forces: tuple[tuple[float, ...], ...] = ()
    speed_schedule: tuple[tuple[int, float], ...] = ()
    engine: str = "rigid"
    sdot_estimate: str = "eq32"
    row_correction: str = "none"
    observer_time: float = 0.0
    adapt_after: int = 0

    @classmethod
    def of(cls, options: WalkOptions, result: sim.SimulationResult, error: np.ndarray, sdot0: float) -> RunSettings:
        """The settings of a walk run with `options`: each option of the same name as given, and what the
        run resolved (its engine's step and control rate, the joint errors and ṡ it started from, the
        disturbances and the regulator's schedule in the report's plain form)."""
        given = {f.name: getattr(options, f.name) for f in fields(cls) if hasattr(options, f.name)}
        return cls(**{**given, "dt": float(result.dt), "control_rate": result.control_rate,
                      "initial_joint_error": tuple(float(v) for v in error), "sdot0": float(sdot0),
                      "plant_urdf": None if options.plant_urdf is None else str(options.plant_urdf),
                      "pushes": tuple((p.step, p.s, *p.impulse, p.duration) for p in options.pushes),
                      "forces": tuple((f.t0, f.duration, *f.force) for f in options.forces),
                      "speed_schedule": options.schedule})


@dataclass(frozen=True)
class AdaptationReport:
    """The controller's model adapted in MuJoCo (`mujoco_engine.Adaptation`): at the switch to `step`,
    from `samples` samples, the torso's estimated `mass` [kg], `com` (x, z) [m] and pitch `inertia`
    [kg·m²] against the model's (`model_mass`, `model_com`, `model_inertia`), the fit's residual RMS
    per row and condition number; `error` why the model was kept instead (then the estimate is None)."""

    step: int
    samples: int
    adapted: bool
    mass: float | None = None
    com: tuple[float, float] | None = None
    inertia: float | None = None
    model_mass: float | None = None
    model_com: tuple[float, float] | None = None
    model_inertia: float | None = None
    residual_rms: tuple[float, float, float] | None = None
    condition: float | None = None
    impact_residual: float | None = None
    error: str | None = None


def adaptation_line(adaptation: Adaptation) -> str:
    """One progress line: the torso the controller's model was adapted to, or why it was not."""
    head = f"adaptation at step {adaptation.step} from {adaptation.samples} MuJoCo samples: "
    if adaptation.estimate is None or not adaptation.adapted:
        return head + f"model kept ({adaptation.error})"
    e, m = adaptation.estimate.estimate, adaptation.estimate.model
    return head + (f"torso {e.mass:.4g} kg (model {m.mass:.4g}), CoM ({e.com[0]:+.4f}, {e.com[1]:+.4f}) m "
                   f"(model ({m.com[0]:+.4f}, {m.com[1]:+.4f})), inertia {e.inertia:.4g} kg m^2")


def adaptation_report(adaptation: Adaptation) -> AdaptationReport:
    """The report of an `Adaptation`."""
    fit = adaptation.estimate
    values = {}
    if fit is not None:
        e, m = fit.estimate, fit.model
        values = dict(mass=e.mass, com=tuple(e.com), inertia=e.inertia, model_mass=m.mass, model_com=tuple(m.com),
                      model_inertia=m.inertia, residual_rms=tuple(fit.residual_rms), condition=fit.condition)
    return AdaptationReport(step=int(adaptation.step), samples=int(adaptation.samples), adapted=adaptation.adapted,
                            impact_residual=_finite(adaptation.impact_residual), error=adaptation.error, **values)


@dataclass(frozen=True)
class DisturbanceReport:
    """One disturbance as it happened (`kind` "push" or "force"): its `step`, `s` and `time` [s] (where
    it began), the `impulse` (P_x, P_z) [N·s] of a push (None for a force), the `force` (F_x, F_z) [N]
    over `duration` [s] of a force or finite push (None and 0 for an impulsive push); the state just
    before it (`q`, `dq`, role order, `stance_side`); for an impulsive push the joint-rate jump
    `dq_jump` [rad/s] and the `ground_impulse` (Λ_x, Λ_z, Λ_My) the stance foot took (None otherwise)."""

    kind: str
    step: int
    s: float
    time: float
    impulse: tuple[float, float] | None
    force: tuple[float, float] | None
    duration: float
    stance_side: str
    q: tuple[float, ...]
    dq: tuple[float, ...]
    dq_jump: tuple[float, ...] | None
    ground_impulse: tuple[float, float, float] | None


def disturbance_report(record: PushRecord | ForceRecord) -> DisturbanceReport:
    """A push's or force's record for the report."""
    common = dict(kind=record.kind, step=int(record.step), s=float(record.s), time=float(record.time),
                  stance_side=record.stance_side, q=tuple(map(float, record.q)), dq=tuple(map(float, record.dq)))
    if record.impulsive:
        return DisturbanceReport(**common, impulse=tuple(record.push.impulse), force=None, duration=0.0,
                                 dq_jump=tuple(map(float, record.dq_jump)),
                                 ground_impulse=tuple(map(float, record.ground_impulse)))
    impulse = tuple(record.source.impulse) if isinstance(record.source, Push) else None
    return DisturbanceReport(**common, impulse=impulse, force=tuple(record.force), duration=float(record.duration),
                             dq_jump=None, ground_impulse=None)


def disturbance_line(record: PushRecord | ForceRecord) -> str:
    """One progress line for a push or force as it happened."""
    where = f"in step {record.step} at s = {record.s:.4f} (t = {record.time:.4f} s)"
    if record.impulsive:
        (px, pz), g = record.push.impulse, record.ground_impulse
        return (f"push {where}: P = ({px:+g}, {pz:+g}) N s, ground impulse ({g[0]:+.3f}, {g[1]:+.3f}) N s")
    fx, fz = record.force
    what = ("push of P = ({:+g}, {:+g}) N s as".format(*record.source.impulse) if record.kind == "push"
            else "force")
    return f"{what} F = ({fx:+.4g}, {fz:+.4g}) N for {record.duration:g} s, starting {where}"


@dataclass(frozen=True)
class WalkReport:
    """The `--json` object: status, failure, steps, analytic orbit, gait path, and the run's settings."""

    status: str
    failure: FailureReport | None
    steps: tuple[StepReport, ...]
    orbit: OrbitReport
    gait: str
    urdf: str
    summary: WalkSummary
    settings: RunSettings
    disturbances: tuple[DisturbanceReport, ...] = ()
    #: MuJoCo's adapted model (`--adapt-after`), None otherwise
    adaptation: AdaptationReport | None = None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (non-finite numbers become null)."""
        def clean(x: Any) -> Any:
            if isinstance(x, float):
                return _finite(x)
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [clean(v) for v in x]
            return x
        return clean(asdict(self))

    def to_json(self) -> str:
        """The report as indented JSON text."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"


def orbit_report(orbit: OrbitAnalysis) -> OrbitReport:
    """The analytic orbit's numbers for the report."""
    return OrbitReport(
        sdot_before_impact=_finite(orbit.sdot_before_impact), sdot_after_impact=_finite(orbit.sdot_after_impact),
        eigenvalue=_finite(orbit.eigenvalue), step_duration=_finite(orbit.step_duration),
        step_length=_finite(orbit.step_length), speed=_finite(orbit.speed), exists=bool(orbit.exists),
        stable=bool(orbit.stable), admissible=bool(orbit.admissible),
        failed_conditions=tuple(c.name for c in orbit.failed))


def step_reports(steps: tuple[sim.StepRecord, ...], orbit: OrbitAnalysis, gait: Gait | None = None,
                 decisions: tuple[SpeedDecision, ...] = ()) -> tuple[StepReport, ...]:
    """Step records of the simulation, with the return map's prediction of ṡ⁻ from the first step and
    the ZMP path of `gait`, or under regulation the regulator's `decisions` (one per step)."""
    pred: np.ndarray | None = None
    if steps and steps[0].sdot_before_impact is not None and math.isfinite(steps[0].sdot_before_impact):
        pred = orbit.predict_sdot_before_impact(float(steps[0].sdot_before_impact), len(steps) - 1)
    chosen = {d.step: d for d in decisions}
    out = []
    for k, st in enumerate(steps):
        d = chosen.get(int(st.index))
        if d is not None:
            zmp, target, predicted = (d.zmp_start, d.zmp_end), d.target_speed, d.predicted_sdot_before_impact
        elif decisions and getattr(st, "zmp_start", None) is not None:
            # a regulated MuJoCo walk's settling step on its adapted model: the path it walked, no prediction
            zmp, target, predicted = (st.zmp_start, st.zmp_end), st.target_speed, None
        else:
            zmp = (gait.zmp_start, gait.zmp_end) if gait is not None else (None, None)
            target, predicted = None, None if pred is None else _finite(pred[k])
        out.append(StepReport(
            index=int(st.index), stance_side=str(st.stance_side), t_start=float(st.t_start),
            duration=float(st.duration),
            length=float(st.length), sdot_before_impact=_finite(st.sdot_before_impact),
            sdot_after_impact=_finite(st.sdot_after_impact), max_zmp_error=float(st.max_zmp_error),
            min_normal_force=float(st.min_normal_force), max_friction_ratio=float(st.max_friction_ratio),
            impact_admissible=bool(st.impact_admissible), predicted_sdot_before_impact=predicted,
            max_abs_torque=float(st.max_abs_torque), saturated_samples=int(st.saturated_samples),
            speed=float(st.length / st.duration) if st.duration > 0 else None,
            zmp_start=None if zmp[0] is None else float(zmp[0]), zmp_end=None if zmp[1] is None else float(zmp[1]),
            target_speed=None if target is None else float(target),
            **{name: _finite(getattr(st, name)) for name in _ENGINE_STEP_FIELDS + _ROTATION_STEP_FIELDS
               if hasattr(st, name)}))
    return tuple(out)


#: What a step in MuJoCo reports beyond the rigid simulator's (`mujoco_engine.EngineStep`).
_ENGINE_STEP_FIELDS = ("max_foot_pitch", "max_foot_slip", "max_cop_error", "double_support_time")
#: What a step with a foot rotation reports (`simulate.StepRecord`; None for a flat-foot step).
_ROTATION_STEP_FIELDS = ("rotation_start_time", "max_foot_rotation", "min_toe_force", "max_toe_friction_ratio")


def walk_summary(steps: tuple[StepReport, ...], log: sim.SimulationLog, orbit: OrbitAnalysis,
                 saturated_samples: int = 0) -> WalkSummary:
    """Measured numbers of the walk (mean speed over the completed steps, the last step's timing)."""
    done = [s for s in steps if s.sdot_before_impact is not None]
    distance = float(sum(s.length for s in done))
    walk_time = float(sum(s.duration for s in done))
    n = len(np.asarray(log.t))
    # nan where a foot carries nothing (MuJoCo's contact can leave the stance foot unloaded for a sample)
    zmp_err = float(np.nanmax(np.abs(np.asarray(log.zmp) - np.asarray(log.zmp_desired)))) if n else None
    fz = float(np.min(np.asarray(log.reaction)[:, 1])) if n else None
    gap = None
    if done and math.isfinite(orbit.sdot_before_impact):
        gap = float(done[-1].sdot_before_impact - orbit.sdot_before_impact)
    return WalkSummary(
        steps_walked=len(done), distance=distance, walk_time=walk_time,
        mean_speed=distance / walk_time if walk_time > 0 else None,
        speed=done[-1].length / done[-1].duration if done and done[-1].duration > 0 else None,
        step_length=done[-1].length if done else None, step_period=done[-1].duration if done else None,
        max_zmp_error=zmp_err, min_normal_force=fz, sdot_gap_to_fixed_point=gap,
        saturated_samples=int(saturated_samples))


# ------------------------------------------------------------------------------------------------
# Running
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WalkOutcome:
    """A finished (or fallen) walk: the report, and what it was computed from."""

    report: WalkReport
    result: sim.SimulationResult
    gait: Gait
    orbit: OrbitAnalysis
    biped: Biped
    initial: sim.InitialState
    #: the speed regulator's choice for every step (empty for an unregulated walk)
    decisions: tuple[SpeedDecision, ...] = ()

    @property
    def fell(self) -> bool:
        """Whether the robot fell (or the walk stopped early for another stated reason)."""
        return self.report.status != "walking"


def _swing_foot_heights(biped: Biped, side: str, q: np.ndarray) -> np.ndarray:
    """Heights of the swing heel and toe above the ground [m] with the `side` sole flat at x = 0."""
    _, z, pitch = biped.sole_pose(other_side(side), biped.configuration(side, q))
    d = biped.description
    return np.array(heel_toe_heights(float(z), float(pitch), d.heel_x, d.toe_x))


def initial_joint_error(controller: Controller, side: str, magnitude: float, sdot0: float) -> np.ndarray:
    """Joint errors e = q_d(0) - q of the start [rad]: every joint off the path by `magnitude`.

    The signs matter. At s = 0 the swing foot still rests on the ground, so half the perturbations
    push it into the floor; and the finite-time feedback answers a start error with a burst of joint
    acceleration whose horizontal ground reaction can exceed friction at once. Of the 2⁶ sign
    patterns, take the one that keeps the swing heel and toe no lower than on the path and needs the
    least friction |R_x|/R_z at the first instant (control law on the controller's model, ZMP on
    l_d). `GaitError` if none keeps the foot clear.
    """
    n = len(ROLES)
    if magnitude == 0.0:
        return np.zeros(n)
    biped = controller.biped
    q0, dq0, _ = controller.gait.path(0.0)
    floor = float(np.min(_swing_foot_heights(biped, side, q0))) - 1e-12
    best: tuple[float, np.ndarray] | None = None
    for code in range(2 ** n):
        error = magnitude * np.array([1.0 if code >> i & 1 else -1.0 for i in range(n)])
        q = q0 - error
        if np.min(_swing_foot_heights(biped, side, q)) < floor:
            continue
        out = controller.compute(side, q, dq0 * sdot0, 0.0, sdot0)
        r_x, r_z = out.support.wrench(out.ddq)[:2]
        ratio = abs(r_x) / r_z if r_z > 0.0 else math.inf
        if best is None or ratio < best[0]:
            best = (ratio, error)
    if best is None:
        raise GaitError(f"no joint error of {magnitude} rad keeps the swing foot above the ground at s = 0; "
                        "lower --initial-error", path=controller.gait.source, key="joint_path")
    return best[1]


@dataclass(frozen=True)
class StepMargins:
    """The zero dynamics (joints on the path) over one step from ṡ(0): smallest ṡ² [1/s²], smallest
    normal force R_z [N] and largest friction ratio |R_x|/R_z [-] along it."""

    w_min: float
    normal_force_min: float
    friction_max: float


def step_margins(biped: Biped, gait: Gait, orbit: OrbitAnalysis, sdot0: float,
                 samples: int = MARGIN_SAMPLES) -> StepMargins:
    """`StepMargins` of the step that starts at s = 0 with ṡ = sdot0, from the analytic solution.

    On the path, w = ṡ² solves dw/ds = 2(α w + β) exactly: w(s) = e^{A(s)} (w(0) + I(s)), and the
    ground wrench is affine in w (`analysis.PathDynamics`), so no time integration is needed.
    """
    s = np.linspace(0.0, 1.0, samples)
    w = orbit.return_map.w_at(sdot0 ** 2, s)
    wrench = analysis.path_dynamics(biped, gait, orbit.side, s).wrench(w)
    r_x, r_z = wrench[:, 0], wrench[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(r_z > 0.0, np.abs(r_x) / r_z, np.inf)
    return StepMargins(w_min=float(np.min(w)), normal_force_min=float(np.min(r_z)),
                       friction_max=float(np.max(ratio)))


def default_sdot0(biped: Biped, gait: Gait, orbit: OrbitAnalysis, mu: float) -> float:
    """ṡ at the start when none is given: off the orbit's ṡ after impact by the first of
    `SDOT_OFFSETS` whose first step keeps at least half of the orbit's own margins.

    Half the margins of ṡ², R_z and friction, judged on the zero dynamics (`step_margins`). The
    constraints are affine in w at each s and the return map moves w⁻ monotonically to the fixed point
    (0 <= λ < 1), so every later step lies between the first and the orbit and keeps them too.
    `GaitError` if the gait has no periodic motion or no offset keeps the margins.
    """
    if not (orbit.exists and math.isfinite(orbit.sdot_after_impact) and orbit.sdot_after_impact > 0):
        names = [c.name for c in orbit.failed]
        failed = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "") or "none"
        raise GaitError(f"the gait has no periodic walking motion to start near (failed: {failed}); "
                        "give --sdot0 to walk it anyway", path=gait.source, key="joint_path")
    ref = step_margins(biped, gait, orbit, orbit.sdot_after_impact)
    for offset in SDOT_OFFSETS:
        sdot0 = (1.0 + offset) * orbit.sdot_after_impact
        m = step_margins(biped, gait, orbit, sdot0)
        if (m.w_min >= 0.5 * ref.w_min and m.normal_force_min >= 0.5 * ref.normal_force_min
                and m.friction_max <= mu - 0.5 * (mu - ref.friction_max)):
            return float(sdot0)
    raise GaitError(f"no start within {max(abs(o) for o in SDOT_OFFSETS):.0%} of the orbit's sdot+ = "
                    f"{orbit.sdot_after_impact:.4g} 1/s keeps half of its margins; give --sdot0",
                    path=gait.source, key="joint_path")


def _simulate(plant: Biped, controller: Controller, initial: sim.InitialState, options: WalkOptions,
              progress: Progress | None, regulator: SpeedRegulator | None = None
              ) -> tuple[sim.SimulationResult, Adaptation | None]:
    """`simulate.simulate` (or `speed.simulate_regulated`, or MuJoCo) with the walk's options, and MuJoCo's
    adapted model if any; one progress line per step as it lands."""
    on_step = None
    if progress is not None:
        def on_step(record: sim.StepRecord) -> None:
            line = format_step(record)
            d = None if regulator is None else next((x for x in regulator.decisions if x.step == record.index), None)
            if d is not None:
                line += (f", target {d.target_speed:.3f} m/s, speed {record.length / record.duration:.3f} m/s, "
                         f"ZMP path ({d.zmp_start:+.4f}, {d.zmp_end:+.4f}) m")
            elif regulator is not None:  # MuJoCo's step that settles on the adapted model (`--adapt-after`)
                line += ", settling on the adapted model"
            progress(line)
    if options.engine == "mujoco":
        return _in_mujoco(plant, controller, initial, options, on_step, regulator)
    settings = sim.SimulationSettings(
        dt=options.dt, control_rate=options.control_rate, mu=options.mu, pushes=options.pushes, forces=options.forces,
        noise=SensorNoise(options.noise_q, options.noise_dq, options.seed) if options.noise_q or options.noise_dq
        else None, delay=Delay(options.delay) if options.delay else None, torque_limit=options.torque_limit)
    if regulator is not None:
        return simulate_regulated(plant, controller, initial, options.steps, regulator, settings, on_step), None
    return sim.simulate(plant, controller, initial, options.steps, on_step=on_step, settings=settings), None


def _in_mujoco(plant: Biped, controller: Controller, initial: sim.InitialState, options: WalkOptions,
               on_step: Callable[[EngineStep], None] | None, regulator: SpeedRegulator | None = None
               ) -> tuple[sim.SimulationResult, Adaptation | None]:
    """The walk in MuJoCo (`mujoco_engine.mujoco_walk`, with the speed `regulator` if given), as the
    rigid walk's result type: its steps (`EngineStep`, the `StepRecord` fields and MuJoCo's own), its log
    as a `SimulationLog`, its failure (`EngineFailure`, reasons of `mujoco_engine.ENGINE_FAILURE_REASONS`);
    and the controller's model adapted on the way (`--adapt-after`), if it was."""
    settings = EngineSettings(control_rate=options.control_rate or ENGINE_CONTROL_RATE,
                              sdot_estimate=options.sdot_estimate, row_correction=options.row_correction,
                              observer_time=options.observer_time, adapt_after_steps=options.adapt_after)
    result = mujoco_walk(controller, initial, options.steps, settings, plant=plant, on_step=on_step,
                         regulator=regulator)
    return sim.SimulationResult(status=result.status, failure=result.failure, log=result.log,
                                steps=result.steps, final=None, dt=settings.timestep,
                                control_rate=settings.control_rate, wall_time=result.wall_time,
                                rhs_evaluations=result.mujoco_steps), result.adaptation


def format_step(st: sim.StepRecord | EngineStep) -> str:
    """One progress line for a walked step (in MuJoCo: the CoP error beyond the touchdown transient,
    the foot's pitch and slip, for the ZMP error that includes the soft impact)."""
    side = st.stance_side
    sdm = st.sdot_before_impact
    sdm_txt = f"{sdm:.4f} 1/s" if sdm is not None and math.isfinite(sdm) else "-"
    head = f"step {st.index:2d} ({side:5s} stance): T = {st.duration:.3f} s, L = {st.length:.3f} m, sdot- = {sdm_txt}, "
    if isinstance(st, EngineStep):
        return head + (f"max |CoP err| = {st.max_cop_error:.1e} m, foot pitch {st.max_foot_pitch * 1e3:.2f} mrad, "
                       f"slip {st.max_foot_slip * 1e3:.2f} mm, min Fz = {st.min_normal_force:.0f} N")
    rotation = ""
    if math.isfinite(st.rotation_start_time):
        rotation = (f"heel up at t = {st.rotation_start_time:.3f} s to {st.max_foot_rotation:.3f} rad, toe "
                    f"min Fz = {st.min_toe_force:.0f} N, |Fx|/Fz <= {st.max_toe_friction_ratio:.3f}, ")
    return head + (f"max |ZMP err| = {st.max_zmp_error:.1e} m, min Fz = {st.min_normal_force:.0f} N, " + rotation
                   + f"impact {'ok' if st.impact_admissible else 'NOT admissible'}")


def check_disturbance_timing(options: WalkOptions, orbit: OrbitAnalysis) -> None:
    """Refuse (`OptionError`) a disturbance the walk would misreport: a finite push longer than the
    orbit's step (it would run into the next steps, or past the walk's end with less than its impulse
    delivered; a lasting load is a --force), and a force starting after `steps` of the longest step the
    simulator allows (`simulate.DEFAULT_MAX_STEP_TIME`), which no walk of `steps` steps reaches."""
    step = orbit.step_duration if math.isfinite(orbit.step_duration) else sim.DEFAULT_MAX_STEP_TIME
    for push in options.pushes:
        if push.duration > step:
            raise OptionError(f"{push.duration:g} s is longer than the orbit's step ({step:.3f} s); a force that "
                              "lasts is a --force", option="--push-duration", value=push.duration)
    latest = options.steps * sim.DEFAULT_MAX_STEP_TIME
    for force in options.forces:
        if force.t0 >= latest:
            raise OptionError(f"starts at t = {force.t0:g} s, after any walk of {options.steps} step(s) has ended "
                              f"(each at most {sim.DEFAULT_MAX_STEP_TIME:g} s): it would never act",
                              option="--force", value=force.t0)

def check_control_period(control_rate: float | None, orbit: OrbitAnalysis) -> None:
    """Refuse (`OptionError` on --control-rate) a sampled-data controller slower than one control per
    step: its period may not exceed the orbit's step duration (or, without an orbit, the longest step
    the simulator allows), since the law would then hold one command across a whole step."""
    if control_rate is None:
        return
    period = 1.0 / control_rate
    step = orbit.step_duration if math.isfinite(orbit.step_duration) else sim.DEFAULT_MAX_STEP_TIME
    if period > step:
        what = "the gait's step" if math.isfinite(orbit.step_duration) else "the longest step allowed"
        raise OptionError(f"{control_rate:g} Hz controls once every {period:.4g} s, longer than {what} "
                          f"({step:.4g} s): at least one control per step is needed", option="--control-rate",
                          value=control_rate)


def check_rotation_options(gait: Gait, options: WalkOptions) -> None:
    """Refuse (`OptionError`) what a gait with a foot rotation cannot take yet: the speed regulator (its
    ZMP-path family is the flat foot's) and the MuJoCo engine (its hand-over is the flat foot's)."""
    if gait.foot_rotation is None:
        return
    if options.schedule:
        option = "--target-speed" if options.target_speed is not None else "--speed-schedule"
        raise OptionError(f"regulates the ZMP path of a flat-foot gait; {options.gait} has a foot rotation from "
                          f"s = {gait.foot_rotation.start:g}", option=option, value=options.schedule)
    if options.engine == "mujoco":
        raise OptionError(f"MuJoCo walks flat-foot gaits only; {options.gait} has a foot rotation from "
                          f"s = {gait.foot_rotation.start:g}", option="--engine", value=options.engine)


def run_walk(options: WalkOptions, progress: Progress | None = None) -> WalkOutcome:
    """Validate, load, analyse, simulate and report one walk (nothing is written here)."""
    options.validate()
    biped = Biped(options.urdf)
    gait = load_gait(options.gait, biped.description)
    check_rotation_options(gait, options)
    # A gait far from walking makes the analysis divide by zero; its conditions report that, once.
    with np.errstate(all="ignore"):
        orbit = analyse(biped, gait, side=options.side, mu=options.mu)
    check_control_period(options.control_rate, orbit)
    check_disturbance_timing(options, orbit)
    sdot0 = options.sdot0 if options.sdot0 is not None else default_sdot0(biped, gait, orbit, options.mu)
    # The plant and the controller are separate model instances, so the controller cannot read the
    # plant's state from shared Pinocchio data (docs/method.md, "The simulator").
    plant = Biped(options.plant_urdf or options.urdf)
    controller = Controller(Biped(options.urdf), gait, ControllerParams())
    try:
        error = initial_joint_error(controller, options.side, options.initial_error, sdot0)
    except ControlError as exc:  # the law cannot start on this gait: the file's fault, said before any step
        raise GaitError(f"the controller cannot start on this gait: {exc}", path=gait.source) from None
    initial = sim.initial_state_on_path(gait, options.side, sdot=sdot0, joint_error=error)
    regulator = None
    if options.schedule:  # refused before anything is said or simulated if a target is out of reach
        family = zmp_family(controller.biped, gait, options.side, options.mu)
        regulator = SpeedRegulator(family, zmp_line(family), options.schedule,
                                   option="--target-speed" if options.target_speed is not None else "--speed-schedule")
    if progress is not None:
        progress(f"gait {options.gait}: orbit sdot- = {orbit.sdot_before_impact:.4f} 1/s, "
                 f"lambda = {orbit.eigenvalue:.4f}; start sdot = {sdot0:.4f} 1/s, "
                 f"joint errors {options.initial_error:g} rad")
    if progress is not None and regulator is not None:
        line = regulator.line
        progress(f"speed regulation through the ZMP path ({line.direction[0]:g}, {line.direction[1]:g}) "
                 f"x theta: {line.min_speed:.3f} to {line.max_speed:.3f} m/s; targets "
                 + ", ".join(f"{v:g} m/s from step {k}" for k, v in regulator.schedule))
    result, adaptation = _simulate(plant, controller, initial, options, progress, regulator)
    if progress is not None:
        for r in result.disturbances:
            progress(disturbance_line(r))
        if adaptation is not None:
            progress(adaptation_line(adaptation))
    steps = step_reports(tuple(result.steps), orbit, gait, tuple(regulator.decisions) if regulator else ())
    failure = None
    if result.failure is not None:
        f = result.failure
        failure = FailureReport(reason=str(f.reason), message=str(f.message), time=float(f.time), step=int(f.step))
    report = WalkReport(
        status=str(result.status), failure=failure, steps=steps, orbit=orbit_report(orbit),
        gait=str(options.gait), urdf=str(options.urdf),
        summary=walk_summary(steps, result.log, orbit, result.saturated_samples),
        settings=RunSettings.of(options, result, error, sdot0),
        disturbances=tuple(disturbance_report(r) for r in result.disturbances),
        adaptation=None if adaptation is None else adaptation_report(adaptation))
    return WalkOutcome(report=report, result=result, gait=gait, orbit=orbit, biped=biped, initial=initial,
                       decisions=tuple(regulator.decisions) if regulator else ())


@dataclass(frozen=True)
class WrittenOutputs:
    """Files a walk wrote (None where not asked for), and one line for each asked-for output that
    could not be written, saying why (`skipped`)."""

    json: Path | None
    figures: tuple[Path, ...]
    html: Path | None
    skipped: tuple[str, ...] = ()


def write_outputs(outcome: WalkOutcome, options: WalkOptions) -> WrittenOutputs:
    """Write the JSON report, the figures and the HTML animation that `options` ask for.

    The JSON goes first, so that it survives if a later output fails; an `OSError` while writing
    becomes an `OptionError` naming the option and the file (`writing`). A walk that fell at its first
    samples has too few to draw: the outputs it cannot have are listed in `skipped`, with the reason.
    """
    log = outcome.result.log
    n = len(np.asarray(log.t))
    json_path = html = None
    figures: tuple[Path, ...] = ()
    skipped: list[str] = []
    if options.json_path is not None:
        with writing(options.json_path, "--json"):
            options.json_path.write_text(outcome.report.to_json())
        json_path = options.json_path
    if options.plots_dir is not None and n > 1:
        from .plots import write_figures

        with writing(options.plots_dir, "--plots"):
            figures = tuple(write_figures(options.plots_dir, log, tuple(outcome.result.steps), outcome.gait,
                                          outcome.biped.description, outcome.orbit, outcome.result.disturbances,
                                          outcome.decisions))
    elif options.plots_dir is not None:
        skipped.append(f"--plots: no figures written to '{options.plots_dir}': the walk logged {n} "
                       "sample(s), too few to draw a curve")
    if options.html_path is not None and n > 0:
        from .viz import export_html, motion_from_log

        r = outcome.report
        title = (f"zmp_pathfollow: {Path(r.gait).name}, {r.summary.steps_walked} steps, {r.status}"
                 + (f" ({r.failure.reason})" if r.failure else ""))
        with writing(options.html_path, "--html"):
            export_html(outcome.biped, motion_from_log(log), options.html_path, title=title)
        html = options.html_path
    elif options.html_path is not None:
        skipped.append(f"--html: '{options.html_path}' not written: the walk logged no sample to animate")
    return WrittenOutputs(json=json_path, figures=figures, html=html, skipped=tuple(skipped))


def format_summary(report: WalkReport) -> str:
    """The end-of-run summary: status, timing, ṡ⁻ per step against the fixed point, λ, ZMP, force."""
    o, s = report.orbit, report.summary

    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    lines = [f"status: {report.status}" + (f" ({report.failure.reason}: {report.failure.message}, "
                                              f"t = {report.failure.time:.3f} s, step {report.failure.step})"
                                              if report.failure else "")]
    lines.append(f"steps: {s.steps_walked} walked, {s.distance:.3f} m in {s.walk_time:.3f} s")
    lines.append(f"speed: {num(s.speed, '.4f')} m/s over the last step, {num(s.mean_speed, '.4f')} m/s mean "
                 f"(orbit {num(o.speed, '.4f')} m/s)")
    lines.append(f"step length: {num(s.step_length, '.4f')} m (orbit {num(o.step_length, '.4f')} m)")
    lines.append(f"period: {num(s.step_period, '.4f')} s (orbit {num(o.step_duration, '.4f')} s)")
    lines.append(f"sdot before impact per step [1/s] (analytic fixed point {num(o.sdot_before_impact, '.5f')}, "
                 "return-map prediction in brackets):")
    for st in report.steps:
        lines.append(f"  step {st.index:2d}: {num(st.sdot_before_impact, '.5f')}  "
                     f"[{num(st.predicted_sdot_before_impact, '.5f')}]")
    lines.append(f"lambda (return-map eigenvalue): {num(o.eigenvalue, '.5f')}"
                 + ("" if o.stable else "  (NOT in [0, 1): no stable orbit)"))
    lines.append(f"max ZMP error: {num(s.max_zmp_error, '.2e')} m")
    cop = [st.max_cop_error for st in report.steps if st.max_cop_error is not None]
    if cop:  # MuJoCo: the centre of pressure beyond each touchdown transient, and the foot's motion
        lines.append(f"max CoP error beyond the touchdown transient: {max(cop):.2e} m (steps 1 on: "
                     f"{max(cop[1:], default=math.nan):.2e} m); stance foot pitch <= "
                     f"{max(st.max_foot_pitch for st in report.steps) * 1e3:.2f} mrad, slip <= "
                     f"{max(st.max_foot_slip for st in report.steps) * 1e3:.2f} mm per step")
    lines.append(f"min normal force: {num(s.min_normal_force, '.1f')} N")
    return "\n".join(lines)


def live_view(outcome: WalkOutcome, announce: Progress, speed: float = 1.0,
              interactive: bool | None = None, pause: float = 1.0) -> int:
    """Replay the walk in a live meshcat viewer at `speed` times real time; returns the frames sent.

    From a terminal (`interactive`, default: stdin is a TTY) the replay repeats, `pause` seconds
    apart, until Ctrl-C, so a browser opened at any time sees the walk; otherwise it replays once
    and stops the server, and says so only once it has stopped. (meshcat 0.3.2's `wait()` for a
    browser leaves its server deaf to the commands that follow, so the viewer never waits for one.)
    """
    from .viz import WalkScene, motion_from_log, prepare_live, replay_live

    log = outcome.result.log
    if len(np.asarray(log.t)) == 0:
        announce("nothing to show: the walk has no samples")
        return 0
    interactive = sys.stdin is not None and sys.stdin.isatty() if interactive is None else interactive
    motion = motion_from_log(log)
    frames = 0
    with WalkScene(outcome.biped) as scene:
        prepare_live(scene, motion)
        announce(f"meshcat viewer: {scene.url}")
        if interactive:
            announce("open that URL in a browser: the walk replays in real time until Ctrl-C")
        replayed_once = False
        try:
            while True:
                frames += replay_live(scene, motion, speed=speed)
                if not interactive:
                    replayed_once = True
                    break
                time.sleep(pause)
        except KeyboardInterrupt:
            pass
    if replayed_once:
        # after the `with`: the server is stopped, and the line must not promise a viewer that is gone
        announce(f"replayed {motion.duration:.2f} s of walking once; the viewer has stopped (run from a "
                 "terminal to keep it replaying until Ctrl-C)")
    return frames
