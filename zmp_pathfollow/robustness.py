"""Robustness studies: which disturbances each controller survives, case by case, on one machine or many.

A study is a set of cases; a case is one simulated walk (`Case`), a pure function of its parameters
(`run_case`): the model and gait travel inside the case as text (`ModelSource`), so any process that
has the package installed, a local worker or a Dask worker on another machine, computes the same
`Outcome`, bit for bit. Rows are kept in the order the study made its cases, so a table is identical
row for row however the cases ran (`Runner`: in process, a local process pool, a Dask cluster).

Protocol (every study): the walk starts at s = 0 of a step on the controller model's analytic periodic
orbit (ṡ = ṡ⁺*, joints on the path) unless the study varies that start; it survives when it walks all
its steps with no failure (`simulate.FAILURE_REASONS` says why it did not). The controllers:

- "zmp": `controller.Controller`, the ZMP path-following law (s̈ from the ZMP constraint, eq. 28);
- "time_tracking": `controller.TimeTracking`, computed torque on q_d(s(t)) with s(t) the orbit's own
  timing (ṡ² = w*(s), restarted at each touchdown), the same feedback ψ, no ZMP regulation.

Studies:

- `PushStudy`: the largest forward and backward torso push [N·s] survived at each phase s of step
  `push_step`, walking `steps_after` steps after it. For each edge (controller, phase, direction) a
  scan at `scan` N·s from 0 finds the first magnitude that fails (in chunks of `SCAN_CHUNK`
  magnitudes, so a whole chunk of every open edge is one batch of cases), then bisection between it
  and the survived magnitude below refines the edge to `resolution` (a round of bisection over every
  edge at once is one batch). Survival need not be monotone in the magnitude: the edge is that of the
  survived interval that contains 0, at the scan's resolution, and `GridStudy` shows the whole map.
- `GridStudy`: survival and failure reason over push impulse × phase.
- `MismatchStudy`: the plant's torso mass scale × torso CoM shift (forward, in the torso's frame),
  optionally every link's mass scaled; the controller keeps the nominal model.
- `NoiseStudy`: Gaussian noise on the measured q and q̇ (levels × seeds) at a control rate.
- `InitialStudy`: the initial ṡ as a fraction of the orbit's ṡ⁺* × an initial joint error, against the
  analytic slow edge of the basin on the path (`OrbitAnalysis.slowest_sdot_after_impact`).

`throughput(workers)` measures the cases per second of a local pool on a 10-step walk case.
"""
from __future__ import annotations

import atexit
import csv
import hashlib
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import controller as control
from .analysis import OrbitAnalysis, analyse
from .description import DEFAULT_URDF, N_JOINTS
from .disturbance import LinkChange, Push, SensorNoise, perturbed_urdf
from .errors import DependencyError, GaitError, ModelError, OptionError, ZmpPathfollowError
from .gait import DEFAULT_GAIT, Gait, load_gait
from .model import Biped
from .simulate import (
    DEFAULT_DT,
    InitialState,
    SimulationResult,
    SimulationSettings,
    check_time_step,
    initial_state_on_path,
    simulate,
    simulate_many,
)
from .speed import SpeedRegulator, ZmpFamily, ZmpLine, simulate_regulated, zmp_family, zmp_line

#: The controllers a study compares (`make_controller`).
CONTROLLERS: tuple[str, ...] = ("zmp", "time_tracking", "zmp_regulated")
#: The studies, by their command-line name.
STUDIES: tuple[str, ...] = ("push", "grid", "mismatch", "noise", "initial")
#: Phases s of the pushed step where the push study finds its edges [-].
DEFAULT_PHASES: tuple[str, ...] = ("0.1", "0.5", "0.9")
#: The step (0-based) in which the push comes [-].
DEFAULT_PUSH_STEP = 3
#: Steps that must be walked after the pushed one for the push to count as survived [-].
DEFAULT_STEPS_AFTER = 10
#: Steps walked by the mismatch, noise and initial studies [-].
DEFAULT_STEPS = 10
#: Resolution of a push edge [N·s]: bisection stops when the bracket is no wider.
PUSH_RESOLUTION = 0.1
#: Spacing of the push study's scan from 0 [N·s].
DEFAULT_PUSH_SCAN = 1.0
#: Largest push magnitude the push study tries [N·s] (an edge beyond it is reported as not bracketed).
DEFAULT_PUSH_MAX = 40.0
#: Scan magnitudes of one edge run in one batch [-].
SCAN_CHUNK = 8
#: The grid study's phases [-] and impulses [N·s] by default.
DEFAULT_GRID_PHASES: tuple[str, ...] = ("0.1", "0.2", "0.3", "0.4", "0.5", "0.6", "0.7", "0.8", "0.9")
DEFAULT_GRID_IMPULSES: tuple[float, ...] = tuple(float(v) for v in range(-20, 21, 2))
#: The mismatch study's torso mass scales [-] and forward torso CoM shifts [m] by default.
DEFAULT_MASS_SCALES: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.2)
DEFAULT_COM_SHIFTS: tuple[float, ...] = (-0.01, -0.005, 0.0, 0.005, 0.01)
#: The noise study's standard deviations of q [rad] and q̇ [rad/s], seeds and control rate [Hz].
DEFAULT_NOISE_Q: tuple[float, ...] = (0.0, 0.00025, 0.0005, 0.001)
DEFAULT_NOISE_DQ: tuple[float, ...] = (0.0, 0.005, 0.01, 0.02)
DEFAULT_SEEDS = 4
# 1 kHz: the time-tracking baseline falls undisturbed at 500 Hz (ZMP off the sole in step 1), the ZMP law
# does not; at 1 kHz both walk the noise-free case, so that the noise is what the study varies
DEFAULT_CONTROL_RATE = 1000.0
#: The initial study's ṡ fractions of ṡ⁺* [-] and joint error magnitudes [rad] by default.
DEFAULT_SDOT_FRACTIONS: tuple[float, ...] = (0.8, 0.85, 0.88, 0.9, 0.92, 0.95, 1.0, 1.1, 1.2, 1.3)
DEFAULT_JOINT_ERRORS: tuple[float, ...] = (0.0, 0.01, 0.03, 0.05)
#: Walk steps of the throughput case [-] and its cases per worker and timed batch [-].
THROUGHPUT_STEPS = 10
THROUGHPUT_CASES_PER_WORKER = 8
#: Timed batches of `throughput`, the best kept [-].
THROUGHPUT_REPEATS = 3

_ZERO_ERROR: tuple[float, ...] = (0.0,) * N_JOINTS


def _finite(x: float | None) -> float | None:
    """A JSON-safe float: NaN and infinities become None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# ------------------------------------------------------------------------------------------------
# The model a case runs on, and the process-wide context built from it
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModelSource:
    """The controller's robot and gait as file text (`urdf_text`, `gait_text`), with the names they were
    read from (`urdf_name`, `gait_name`, for reports only): a case carries them, so that a worker on
    another machine needs no shared file system."""

    urdf_name: str
    urdf_text: str
    gait_name: str
    gait_text: str

    @classmethod
    def from_files(cls, urdf: str | Path = DEFAULT_URDF, gait: str | Path = DEFAULT_GAIT) -> "ModelSource":
        """Read both files; `ModelError` / `GaitError` name the one that cannot be read. The content is
        validated by `context` (Pinocchio, the gait format, the analytic orbit)."""
        try:
            urdf_text = Path(urdf).read_text()
        except OSError as exc:
            raise ModelError(f"cannot read the URDF ({exc.strerror or exc})", path=str(urdf)) from None
        try:
            gait_text = Path(gait).read_text()
        except OSError as exc:
            raise GaitError(f"cannot read the gait file ({exc.strerror or exc})", path=str(gait)) from None
        return cls(urdf_name=str(urdf), urdf_text=urdf_text, gait_name=str(gait), gait_text=gait_text)

    @property
    def digest(self) -> str:
        """sha256 of both texts (the name of this process's copies of the files)."""
        return hashlib.sha256(self.urdf_text.encode() + b"\0" + self.gait_text.encode()).hexdigest()


class Context:
    """What one process builds once per `ModelSource`: the controller's model `biped`, the `gait`, the
    analytic `orbit` of that model, the nominal `plant` (its own instance) and plants with changed links
    (`plant_for`). Built by `context`, which keeps one per source for the life of the process."""

    def __init__(self, source: ModelSource, folder: Path):
        self.source = source
        self.folder = folder
        digest = source.digest[:16]
        self.urdf_path = folder / f"{digest}.urdf"
        gait_path = folder / f"{digest}.gait.json"
        self.urdf_path.write_text(source.urdf_text)
        gait_path.write_text(source.gait_text)
        try:
            self.biped = Biped(self.urdf_path)
        except ModelError as exc:
            raise ModelError(str(exc).replace(str(self.urdf_path), "").lstrip(": "), path=source.urdf_name) from None
        try:
            self.gait: Gait = load_gait(gait_path, self.biped.description)
        except GaitError as exc:
            raise GaitError(str(exc).replace(str(gait_path), "").lstrip(": "), path=source.gait_name,
                            key=exc.key) from None
        with np.errstate(all="ignore"):
            self.orbit: OrbitAnalysis = analyse(self.biped, self.gait)
        if not (self.orbit.exists and math.isfinite(self.orbit.sdot_after_impact) and self.orbit.sdot_after_impact > 0):
            raise GaitError("the gait has no periodic orbit to start the studies on (failed: "
                            + ", ".join(c.name for c in self.orbit.failed[:4]) + ")", path=source.gait_name,
                            key="joint_path")
        self.plant = Biped(self.urdf_path)
        self._plants: dict[tuple[LinkChange, ...], Biped] = {(): self.plant}
        self._speed: tuple[ZmpFamily, ZmpLine] | None = None

    def regulator(self) -> SpeedRegulator:
        """A fresh speed regulator holding the orbit's speed (its family and line built once)."""
        if self._speed is None:
            family = zmp_family(self.biped, self.gait)
            self._speed = (family, zmp_line(family))
        return SpeedRegulator(*self._speed, ((0, self.orbit.speed),))

    def plant_for(self, changes: tuple[LinkChange, ...]) -> Biped:
        """The plant with `changes` applied to its links (`disturbance.perturbed_urdf`), built once."""
        plant = self._plants.get(changes)
        if plant is None:
            key = hashlib.sha256(repr(changes).encode()).hexdigest()[:16]
            path = perturbed_urdf(self.urdf_path, changes, self.folder / f"{self.source.digest[:16]}-{key}.urdf")
            plant = self._plants[changes] = Biped(path)
        return plant


_CONTEXTS: dict[ModelSource, Context] = {}
_FOLDER: list[Path] = []


def _folder() -> Path:
    """This process's folder for the model files (removed when the process exits)."""
    if not _FOLDER:
        path = Path(tempfile.mkdtemp(prefix="zmp-robustness-"))
        atexit.register(shutil.rmtree, path, True)
        _FOLDER.append(path)
    return _FOLDER[0]


def context(source: ModelSource) -> Context:
    """The process's `Context` of `source` (built on first use)."""
    ctx = _CONTEXTS.get(source)
    if ctx is None:
        ctx = _CONTEXTS[source] = Context(source, _folder())
    return ctx


def time_tracking_available() -> bool:
    """Whether this version of the package has the time-tracking baseline (`controller.TimeTracking`)."""
    return hasattr(control, "TimeTracking")


def push_duration_available() -> bool:
    """Whether `disturbance.Push` takes a `duration` (finite pushes)."""
    return "duration" in {f.name for f in fields(Push)}


def make_controller(name: str, ctx: Context) -> Any:
    """A fresh controller `name` (`CONTROLLERS`) on the context's model: "zmp" the ZMP path-following
    law, "time_tracking" the baseline on the orbit's own timing (its ṡ⁺ = the orbit's ṡ⁺*),
    "zmp_regulated" the ZMP law whose ZMP path a `speed.SpeedRegulator` chooses step by step to hold
    the orbit's speed (`run_case` runs it through `speed.simulate_regulated`)."""
    if name in ("zmp", "zmp_regulated"):
        return control.Controller(ctx.biped, ctx.gait)
    if name == "time_tracking":
        if not time_tracking_available():
            raise OptionError("time_tracking: this version of zmp_pathfollow has no controller.TimeTracking",
                              option="--controller", value=name)
        return control.TimeTracking(ctx.biped, ctx.gait, ctx.orbit.sdot_after_impact)
    raise OptionError(f"must be one of {CONTROLLERS}, got {name!r}", option="--controller", value=name)


# ------------------------------------------------------------------------------------------------
# A case and its outcome
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One simulated walk of a study.

    `params` are the study's parameters as (name, value) pairs, for the table; the rest say what is
    simulated: `controller` (`CONTROLLERS`), `steps` walked at `dt` [s] from s = 0, the joints at
    q = q_d(0) - `joint_error` [rad] (role order) moving at q̇ = q_d'(0) ṡ0, ṡ0 = `sdot_fraction` × the
    orbit's ṡ⁺* (the law's own ṡ starts at `sdot_after_impact(ṡ0)`: ṡ0 for the ZMP law, ṡ⁺* for the
    time-tracking clock); `pushes` on the torso, `plant_changes` of the plant's links, `control_rate`
    [Hz] (None: continuous controller) and measurement `noise`.
    """

    study: str
    controller: str
    params: tuple[tuple[str, Any], ...]
    model: ModelSource
    steps: int
    dt: float = DEFAULT_DT
    sdot_fraction: float = 1.0
    joint_error: tuple[float, ...] = _ZERO_ERROR
    pushes: tuple[Push, ...] = ()
    plant_changes: tuple[LinkChange, ...] = ()
    control_rate: float | None = None
    noise: SensorNoise | None = None


@dataclass(frozen=True)
class Outcome:
    """What a case gave: `survived` (every step walked), the simulator's `status`, the failure `reason`
    (None if it survived) and the 0-based `failed_step`; `steps_walked`; the last walked step's speed
    `final_speed` [m/s] and its ratio to the orbit's `final_speed_ratio` [-] and ṡ⁻
    `final_sdot_before_impact` [1/s]; over every grid sample up to the end (the failing one included)
    the largest |l - l_d(s)| `max_zmp_error` [m], |τ| `max_abs_torque` [N·m] and the smallest normal
    force `min_normal_force` [N]."""

    survived: bool
    status: str
    reason: str | None
    failed_step: int | None
    steps_walked: int
    final_speed: float | None
    final_speed_ratio: float | None
    final_sdot_before_impact: float | None
    max_zmp_error: float | None
    max_abs_torque: float | None
    min_normal_force: float | None


def outcome(result: SimulationResult, orbit: OrbitAnalysis) -> Outcome:
    """The `Outcome` of a finished run against the controller model's orbit."""
    steps = tuple(result.steps)
    log = result.log
    n = len(np.asarray(log.t))
    zmp = np.abs(np.asarray(log.zmp) - np.asarray(log.zmp_desired)) if n else np.empty(0)
    zmp_errors = [st.max_zmp_error for st in steps] + ([float(np.max(zmp))] if zmp.size else [])
    tau = [st.max_abs_torque for st in steps]
    if n:
        tau.append(float(np.max(np.abs(np.asarray(log.tau)))))
    fz = [st.min_normal_force for st in steps]
    if n:
        fz.append(float(np.min(np.asarray(log.reaction)[:, 1])))
    last = steps[-1] if steps else None
    speed = last.length / last.duration if last is not None and last.duration > 0 else None
    failure = result.failure
    return Outcome(
        survived=result.status == "walking", status=str(result.status),
        reason=None if failure is None else str(failure.reason),
        failed_step=None if failure is None else int(failure.step), steps_walked=len(steps),
        final_speed=_finite(speed),
        final_speed_ratio=_finite(speed / orbit.speed) if speed is not None and orbit.speed else None,
        final_sdot_before_impact=None if last is None else _finite(last.sdot_before_impact),
        max_zmp_error=_finite(max(zmp_errors)) if zmp_errors else None,
        max_abs_torque=_finite(max(tau)) if tau else None,
        min_normal_force=_finite(min(fz)) if fz else None)


def initial_state(case: Case, ctx: Context, law: Any) -> InitialState:
    """The start of `case` for the controller `law`: s = 0, q = q_d(0) - e₀, q̇ = q_d'(0) ṡ0 with
    ṡ0 = `sdot_fraction` ṡ⁺*, and the law's own path rate at `law.sdot_after_impact(ṡ0)`."""
    sdot0 = case.sdot_fraction * ctx.orbit.sdot_after_impact
    # The law's path state starts where it would after a touchdown at ṡ0: ṡ0 for the ZMP law, the
    # orbit's ṡ⁺* for the time-tracking clock (its reference is the orbit's timing from the first
    # instant; joints that move at ṡ0 then lag or lead it: ė₀ = q_d'(0) (ṡ - ṡ0)).
    clock = float(law.sdot_after_impact(sdot0))
    dqd = ctx.gait.path(0.0)[1]
    return initial_state_on_path(ctx.gait, ctx.orbit.side, sdot=clock, joint_error=np.array(case.joint_error),
                                 joint_rate_error=dqd * (clock - sdot0))


def case_inputs(case: Case) -> tuple[Context, Biped, Any, InitialState, SimulationSettings]:
    """What `case` walks: its context, plant, fresh controller, start and settings."""
    ctx = context(case.model)
    law = make_controller(case.controller, ctx)
    settings = SimulationSettings(dt=case.dt, control_rate=case.control_rate, pushes=case.pushes, noise=case.noise)
    return ctx, ctx.plant_for(case.plant_changes), law, initial_state(case, ctx, law), settings


def run_case(case: Case) -> Outcome:
    """Simulate `case` (a pure function of it: every input is in the case, the controller is fresh)."""
    ctx, plant, law, initial, settings = case_inputs(case)
    # a falling robot's last samples can overflow; the simulator reports that as a failure reason
    with np.errstate(all="ignore"):
        if case.controller == "zmp_regulated":
            result = simulate_regulated(plant, law, initial, case.steps, ctx.regulator(), settings)
        else:
            result = simulate(plant, law, initial, steps=case.steps, settings=settings)
    return outcome(result, ctx.orbit)


@dataclass(frozen=True)
class Row:
    """One row of a study's table: the case's `index` (the order the study made it), `study`,
    `controller`, its parameters and its `Outcome`."""

    index: int
    study: str
    controller: str
    params: tuple[tuple[str, Any], ...]
    outcome: Outcome

    def param(self, name: str) -> Any:
        """The value of parameter `name`."""
        return dict(self.params)[name]

    def to_dict(self) -> dict[str, Any]:
        """The flat record of JSON and CSV: index, study, controller, the parameters, the outcome."""
        return {"index": self.index, "study": self.study, "controller": self.controller, **dict(self.params),
                **asdict(self.outcome)}


# ------------------------------------------------------------------------------------------------
# Running cases: in process, on a local process pool, on a Dask cluster
# ------------------------------------------------------------------------------------------------
class Progress:
    """A tqdm bar on a terminal (stderr), or nothing: without tqdm, when not on a terminal, or when
    `enabled` is False. Its total grows as a study adds batches."""

    def __init__(self, enabled: bool, description: str = ""):
        self.bar = None
        if enabled and sys.stderr is not None and sys.stderr.isatty():
            try:
                from tqdm import tqdm
            except ImportError:
                return
            self.bar = tqdm(total=0, desc=description, unit="case", file=sys.stderr, leave=True)

    def add(self, n: int) -> None:
        """Announce `n` more cases."""
        if self.bar is not None:
            self.bar.total += n
            self.bar.refresh()

    def done(self, n: int = 1) -> None:
        """`n` cases finished."""
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()


class Runner:
    """Runs batches of cases and returns their outcomes in the batch's order (`run`). The base class
    runs them here, one after the other; `PoolRunner` and `DaskRunner` run them elsewhere. A context
    manager: leaving it stops what it started."""

    name = "serial"

    def __init__(self, progress: Progress | None = None):
        self.progress = progress or Progress(False)

    def completed(self, cases: Sequence[Case]) -> Iterator[tuple[int, Outcome]]:
        """(index in `cases`, outcome) as each case finishes, in any order."""
        for i, case in enumerate(cases):
            yield i, run_case(case)

    def run(self, cases: Sequence[Case]) -> list[Outcome]:
        """The outcomes of `cases`, in their order, whatever order they finished in."""
        self.progress.add(len(cases))
        out: list[Outcome | None] = [None] * len(cases)
        for i, result in self.completed(cases):
            out[i] = result
            self.progress.done()
        return out  # type: ignore[return-value]

    def close(self) -> None:
        """Stop the workers (nothing to stop here)."""

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
        self.progress.close()


def _single_threaded_worker() -> None:
    # BLAS threads on 6x6 matrices only compete with the other workers for the cores
    os.environ["OMP_NUM_THREADS"] = "1"


class PoolRunner(Runner):
    """Cases on a local pool of `workers` processes (spawned, so each imports the package afresh,
    with `OMP_NUM_THREADS=1` in its environment from the start). Spawned processes import the main
    script: a script that opens a pool keeps its work under `if __name__ == "__main__":`."""

    name = "pool"

    def __init__(self, workers: int, progress: Progress | None = None):
        super().__init__(progress)
        import multiprocessing

        self.workers = _check_positive_int(workers, "--workers")
        before = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the spawned children
        try:
            self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_single_threaded_worker)
            # start every process now, while the environment says one thread
            list(self.pool.map(_noop, range(workers)))
        finally:
            if before is None:
                os.environ.pop("OMP_NUM_THREADS", None)
            else:
                os.environ["OMP_NUM_THREADS"] = before

    def completed(self, cases: Sequence[Case]) -> Iterator[tuple[int, Outcome]]:
        """Submit every case, yield each as it finishes."""
        futures = {self.pool.submit(run_case, case): i for i, case in enumerate(cases)}
        for future in as_completed(futures):
            yield futures[future], future.result()

    def close(self) -> None:
        """Shut the pool down."""
        self.pool.shutdown(wait=True, cancel_futures=True)


def _noop(x: int) -> int:
    return x


class ThreadRunner(Runner):
    """Cases on `threads` threads of this process, in batches through `simulate.simulate_many`: each
    walk's single-support phases run in the extension without the GIL, on its own copies of the plant
    and the extension's objects, so walks on other threads run meanwhile (no processes to start, no
    cases or models to send). What Python does in a walk (the touchdowns' checks and leg swaps, a push's
    or a force's edges, the results) holds the GIL, so two threads gain somewhat less than two processes
    (`PoolRunner`). The regulated controller's walks (`speed.simulate_regulated`, a regulator choosing
    every step in Python) run here in turn after the batches. Outcomes are `run_case`'s, bit for bit."""

    name = "threads"
    #: cases per thread in one `simulate_many` batch (the progress bar moves by batches)
    CASES_PER_THREAD = 4

    def __init__(self, threads: int, progress: Progress | None = None):
        super().__init__(progress)
        self.threads = _check_positive_int(threads, "--threads")

    def completed(self, cases: Sequence[Case]) -> Iterator[tuple[int, Outcome]]:
        """Each batch of walks on the threads, then the regulated cases; (index, outcome) as they end."""
        plain = [i for i, case in enumerate(cases) if case.controller != "zmp_regulated"]
        size = self.CASES_PER_THREAD * self.threads
        for start in range(0, len(plain), size):
            by_steps: dict[int, list[int]] = {}
            for i in plain[start:start + size]:
                by_steps.setdefault(cases[i].steps, []).append(i)
            for steps, batch in by_steps.items():
                inputs = [case_inputs(cases[i]) for i in batch]
                ctxs, plants, laws, starts, settings = zip(*inputs, strict=True)
                with np.errstate(all="ignore"):  # as `run_case`: the walks' threads take it
                    results = simulate_many(list(plants), list(laws), list(starts), steps, settings=list(settings),
                                            threads=self.threads)
                for i, ctx, result in zip(batch, ctxs, results, strict=True):
                    yield i, outcome(result, ctx.orbit)
        for i, case in enumerate(cases):
            if case.controller == "zmp_regulated":
                yield i, run_case(case)


class DaskRunner(Runner):
    """Cases on a Dask cluster through `dask.distributed`: `Client.map` sends a batch, `as_completed`
    collects it. `address` is the scheduler's (tcp://HOST:PORT; connecting may take `timeout` [s] and
    at least one worker must join within `worker_timeout` [s]), or pass a `client`. The workers must
    have this package (same version) installed; the model and gait go inside the cases. A case that
    fails on the cluster for another reason than the package's own errors (a worker without the
    package, a lost worker) becomes an `OptionError` on --scheduler naming the case."""

    name = "dask"

    def __init__(self, address: str | None = None, client: Any = None, progress: Progress | None = None,
                 timeout: float = 10.0, worker_timeout: float = 60.0):
        super().__init__(progress)
        try:
            from dask.distributed import Client
        except ImportError:
            raise DependencyError("--scheduler: dask.distributed is not installed; pip install "
                                  "'zmp_pathfollow[dask]'", dependency="dask") from None
        self.own = client is None
        if client is None:
            if not (isinstance(address, str) and address.startswith(("tcp://", "tls://", "inproc://"))):
                raise OptionError(f"expected a scheduler address tcp://HOST:PORT, got {address!r}",
                                  option="--scheduler", value=address)
            try:
                client = Client(address, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                raise OptionError(f"cannot reach the Dask scheduler at {address} ({exc})", option="--scheduler",
                                  value=address) from None
            try:
                client.wait_for_workers(1, timeout=worker_timeout)
            except TimeoutError:
                client.close()
                raise OptionError(f"no worker joined the scheduler at {address} within {worker_timeout:g} s",
                                  option="--scheduler", value=address) from None
        self.client = client

    def completed(self, cases: Sequence[Case]) -> Iterator[tuple[int, Outcome]]:
        """`Client.map` the batch (pure=False: every case is run, even two equal ones), yield each as it
        finishes."""
        from dask.distributed import as_completed as dask_completed

        futures = self.client.map(run_case, list(cases), pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        for future in dask_completed(futures):
            try:
                result = future.result()
            except ZmpPathfollowError:
                raise
            except Exception as exc:  # a worker without the package, a lost worker, ...
                raise OptionError(f"case {index[future.key]} failed on the cluster: {type(exc).__name__}: {exc}",
                                  option="--scheduler") from None
            yield index[future.key], result

    def close(self) -> None:
        """Close the client if this runner opened it."""
        if self.own:
            self.client.close()


def open_runner(workers: int | None = None, scheduler: str | None = None, progress: Progress | None = None,
                threads: int | None = None) -> Runner:
    """The runner for `--workers N` (a local pool of processes; None or 1 runs in this process),
    `--threads N` (this process's threads, `ThreadRunner`) or `--scheduler ADDRESS` (a Dask cluster);
    `OptionError` if more than one is given."""
    given = [name for name, value in (("--workers", workers), ("--threads", threads), ("--scheduler", scheduler))
             if value is not None]
    if len(given) > 1:
        raise OptionError(f"give one of {', '.join(given)}", option=given[-1],
                          value={"--workers": workers, "--threads": threads, "--scheduler": scheduler}[given[-1]])
    if scheduler is not None:
        return DaskRunner(scheduler, progress=progress)
    if threads is not None:
        return ThreadRunner(threads, progress)
    if workers is None or _check_positive_int(workers, "--workers") == 1:
        return Runner(progress)
    return PoolRunner(workers, progress)


# ------------------------------------------------------------------------------------------------
# Studies
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyResult:
    """A finished study: its name, `settings` (what it was asked), the controller model's `orbit`
    numbers, the `rows` in case order and a study-specific `summary` (the push edges, survival rates,
    ...)."""

    study: str
    settings: dict[str, Any]
    orbit: dict[str, Any]
    rows: tuple[Row, ...]
    summary: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The `--json` object: study, settings, orbit, the study's summary keys, rows."""
        return _clean({"study": self.study, "settings": self.settings, "orbit": self.orbit, **self.summary,
                       "rows": [row.to_dict() for row in self.rows]})

    def to_json(self) -> str:
        """The result as indented JSON text."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    def to_csv(self) -> str:
        """The rows as CSV, one column per parameter and outcome field (empty: not applicable)."""
        records = [row.to_dict() for row in self.rows]
        columns: list[str] = []
        for record in records:
            columns += [k for k in record if k not in columns]
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for record in records:
            writer.writerow({k: "" if v is None else v for k, v in _clean(record).items()})
        return buffer.getvalue()


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return _finite(x)
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def orbit_numbers(orbit: OrbitAnalysis) -> dict[str, Any]:
    """The orbit's numbers a study is measured against [1/s, m/s, s]."""
    return {"sdot_after_impact": _finite(orbit.sdot_after_impact),
            "sdot_before_impact": _finite(orbit.sdot_before_impact),
            "slowest_sdot_after_impact": _finite(orbit.slowest_sdot_after_impact),
            "eigenvalue": _finite(orbit.eigenvalue), "speed": _finite(orbit.speed),
            "step_duration": _finite(orbit.step_duration), "step_length": _finite(orbit.step_length)}


def _check_controllers(controllers: Sequence[str]) -> tuple[str, ...]:
    controllers = tuple(controllers)
    if not controllers or any(c not in CONTROLLERS for c in controllers) or len(set(controllers)) != len(controllers):
        raise OptionError(f"must be distinct names among {CONTROLLERS}, got {controllers}", option="--controller",
                          value=controllers)
    if "time_tracking" in controllers and not time_tracking_available():
        raise OptionError("time_tracking: this version of zmp_pathfollow has no controller.TimeTracking; "
                          "use --controller zmp", option="--controller", value="time_tracking")
    return controllers


def _check_phases(phases: Sequence[str | float], option: str = "--phases") -> tuple[tuple[str, float], ...]:
    """(label as given, value) of each phase; `OptionError` unless each is a number in [0, 1]."""
    out = []
    if not phases:
        raise OptionError("needs at least one phase", option=option, value=phases)
    for phase in phases:
        label = phase if isinstance(phase, str) else repr(float(phase))
        try:
            value = float(phase)
        except ValueError:
            raise OptionError(f"expected a path parameter in [0, 1], got {phase!r}", option=option,
                              value=phase) from None
        if not 0.0 <= value <= 1.0:
            raise OptionError(f"a phase is a path parameter in [0, 1], got {phase}", option=option, value=phase)
        out.append((label, value))
    if len({v for _, v in out}) != len(out):
        raise OptionError(f"each phase once, got {list(phases)}", option=option, value=phases)
    return tuple(out)


def _check_numbers(values: Sequence[float], option: str, *, low: float = -math.inf, positive: bool = False,
                   nonnegative: bool = False) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    if not values:
        raise OptionError("needs at least one value", option=option, value=values)
    for v in values:
        if not math.isfinite(v) or v < low or (positive and v <= 0.0) or (nonnegative and v < 0.0):
            what = "positive" if positive else ">= 0" if nonnegative else f">= {low:g}" if low > -math.inf else "finite"
            raise OptionError(f"each value must be {what}, got {v:g}", option=option, value=v)
    if len(set(values)) != len(values):
        raise OptionError(f"each value once, got {list(values)}", option=option, value=values)
    return values


def _check_positive_int(value: int, option: str, minimum: int = 1) -> int:
    if not (isinstance(value, (int, np.integer)) and value >= minimum):
        raise OptionError(f"must be an integer >= {minimum}, got {value!r}", option=option, value=value)
    return int(value)


def _push(step: int, phase: float, impulse: float, duration: float) -> Push:
    """A horizontal push (impulse, 0) [N·s] at s = phase of `step`, over `duration` [s] (0: impulsive)."""
    if duration > 0.0:
        return Push(step, phase, (impulse, 0.0), duration=duration)  # type: ignore[call-arg]
    return Push(step, phase, (impulse, 0.0))


def _check_push_duration(duration: float, push_step_time: float) -> float:
    if not (math.isfinite(duration) and duration >= 0.0):
        raise OptionError(f"must be a time >= 0 s, got {duration}", option="--push-duration", value=duration)
    if duration > 0.0 and not push_duration_available():
        raise OptionError("finite pushes need disturbance.Push's duration, which this version lacks",
                          option="--push-duration", value=duration)
    if duration > push_step_time:
        raise OptionError(f"{duration:g} s is longer than the orbit's step ({push_step_time:.3f} s)",
                          option="--push-duration", value=duration)
    return float(duration)


@dataclass(frozen=True)
class Edge:
    """One push edge: `controller`, `phase` (as given), `direction` ("forward" or "backward"); the
    largest magnitude survived `survived` [N·s, signed: backward negative] and the smallest that failed
    `failed_at` [N·s, signed; None if every magnitude up to the study's maximum survived], with the
    failing case's `reason` and `failed_step`."""

    controller: str
    phase: str
    direction: str
    survived: float | None
    failed_at: float | None
    reason: str | None
    failed_step: int | None


@dataclass
class _Bracket:
    """The bisection state of one edge (magnitudes unsigned): `lo` survived, `hi` failed."""

    lo: float = 0.0
    hi: float | None = None
    reason: str | None = None
    failed_step: int | None = None
    next_scan: int = 1
    closed: bool = False


@dataclass(frozen=True)
class PushStudy:
    """The push edges (module docstring): each controller, phase and direction; pushes of `duration` [s]
    (0: impulsive) in step `push_step`, then `steps_after` steps; scan spacing `scan`, maximum
    `push_max` and `resolution` [N·s]."""

    model: ModelSource
    controllers: tuple[str, ...] = ("zmp",)
    phases: tuple[str | float, ...] = DEFAULT_PHASES
    push_step: int = DEFAULT_PUSH_STEP
    steps_after: int = DEFAULT_STEPS_AFTER
    duration: float = 0.0
    push_max: float = DEFAULT_PUSH_MAX
    scan: float = DEFAULT_PUSH_SCAN
    resolution: float = PUSH_RESOLUTION
    dt: float = DEFAULT_DT

    name = "push"

    def validate(self, orbit: OrbitAnalysis) -> None:
        """`OptionError` naming the first unusable setting."""
        _check_controllers(self.controllers)
        _check_phases(self.phases)
        _check_positive_int(self.push_step, "--push-step", 0)
        _check_positive_int(self.steps_after, "--steps-after", 0)
        _check_push_duration(self.duration, orbit.step_duration)
        check_time_step(self.dt)
        for option, value in (("--push-max", self.push_max), ("--push-scan", self.scan),
                              ("--push-resolution", self.resolution)):
            if not (math.isfinite(value) and value > 0.0):
                raise OptionError(f"must be a positive impulse in N s, got {value}", option=option, value=value)
        if self.scan > self.push_max:
            raise OptionError(f"{self.scan:g} N s is beyond --push-max {self.push_max:g}", option="--push-scan",
                              value=self.scan)

    def case(self, controller: str, phase: tuple[str, float] | None, direction: str, magnitude: float) -> Case:
        """The walk with a push of `magnitude` [N·s] in `direction` at `phase` (None with magnitude 0:
        the unpushed walk)."""
        sign = -1.0 if direction == "backward" else 1.0
        impulse = sign * magnitude
        pushes = () if phase is None else (_push(self.push_step, phase[1], impulse, self.duration),)
        params = (("phase", None if phase is None else phase[0]), ("phase_value", None if phase is None else phase[1]),
                  ("direction", direction), ("impulse", impulse), ("duration", self.duration))
        return Case(study=self.name, controller=controller, params=params, model=self.model,
                    steps=self.push_step + 1 + self.steps_after, dt=self.dt, pushes=pushes)

    def run(self, runner: Runner) -> StudyResult:
        """Scan, then bisect, every edge at once (a chunk of the scan or a round of bisection over every
        open edge is one batch of `runner`)."""
        orbit = context(self.model).orbit
        self.validate(orbit)
        phases = _check_phases(self.phases)
        rows: list[Row] = []

        def batch(cases: list[Case]) -> list[Outcome]:
            outs = runner.run(cases)
            first = len(rows)
            rows.extend([Row(first + i, c.study, c.controller, c.params, o)
                         for i, (c, o) in enumerate(zip(cases, outs, strict=True))])
            return outs

        # the unpushed walk of each controller: an edge is only meaningful if it survives
        base = dict(zip(self.controllers, batch([self.case(c, None, "none", 0.0) for c in self.controllers]),
                        strict=True))
        keys = [(c, ph, d) for c in self.controllers for ph in phases for d in ("forward", "backward")]
        state = {k: _Bracket() for k in keys}
        for (c, _, _), b in state.items():
            if not base[c].survived:
                b.hi, b.reason, b.failed_step, b.closed = 0.0, base[c].reason, base[c].failed_step, True
        n_scan = int(math.floor(self.push_max / self.scan + 1e-9))
        grid = [round(k * self.scan, 12) for k in range(1, n_scan + 1)]
        if not grid or grid[-1] < self.push_max:
            grid.append(self.push_max)
        while True:
            open_keys = [k for k in keys if state[k].hi is None and state[k].next_scan <= len(grid)]
            if not open_keys:
                break
            todo = [(k, grid[j - 1]) for k in open_keys
                    for j in range(state[k].next_scan, min(state[k].next_scan + SCAN_CHUNK, len(grid) + 1))]
            outs = batch([self.case(k[0], k[1], k[2], m) for k, m in todo])
            for (k, m), o in zip(todo, outs, strict=True):
                b = state[k]
                if b.hi is not None:
                    continue  # past the first failure of this chunk
                if o.survived:
                    b.lo = m
                else:
                    b.hi, b.reason, b.failed_step = m, o.reason, o.failed_step
            for k in open_keys:
                state[k].next_scan += SCAN_CHUNK
        while True:
            open_keys = [k for k in keys if state[k].hi is not None and not state[k].closed
                         and state[k].hi - state[k].lo > self.resolution * (1.0 + 1e-9)]
            if not open_keys:
                break
            mids = [0.5 * (state[k].lo + state[k].hi) for k in open_keys]
            outs = batch([self.case(k[0], k[1], k[2], m) for k, m in zip(open_keys, mids, strict=True)])
            for k, m, o in zip(open_keys, mids, outs, strict=True):
                b = state[k]
                if o.survived:
                    b.lo = m
                else:
                    b.hi, b.reason, b.failed_step = m, o.reason, o.failed_step
        edges = []
        for (c, ph, d), b in state.items():
            sign = 1.0 if d == "forward" else -1.0
            survived = None if b.closed else sign * b.lo
            edges.append(Edge(controller=c, phase=ph[0], direction=d, survived=survived,
                              failed_at=None if b.hi is None else sign * b.hi, reason=b.reason,
                              failed_step=b.failed_step))
        return StudyResult(study=self.name, settings=self.settings(), orbit=orbit_numbers(orbit), rows=tuple(rows),
                           summary={"edges": edges_table(edges, self.controllers, phases),
                                    "edge_list": [asdict(e) for e in edges]})

    def settings(self) -> dict[str, Any]:
        """The study's settings for the report."""
        return {"controllers": list(self.controllers), "phases": [str(p) for p in self.phases],
                "push_step": self.push_step, "steps_after": self.steps_after, "push_duration": self.duration,
                "push_max": self.push_max, "push_scan": self.scan, "resolution": self.resolution, "dt": self.dt,
                "urdf": self.model.urdf_name, "gait": self.model.gait_name}


def edges_table(edges: Iterable[Edge], controllers: Sequence[str], phases: Sequence[tuple[str, float]]
                ) -> dict[str, dict[str, dict[str, Any]]]:
    """`edges[controller][phase]` = {forward, backward, forward_reason, backward_reason, forward_failed_at,
    backward_failed_at} [N·s; forward positive, backward negative]."""
    table: dict[str, dict[str, dict[str, Any]]] = {c: {label: {} for label, _ in phases} for c in controllers}
    for e in edges:
        cell = table[e.controller][e.phase]
        cell[e.direction] = e.survived
        cell[f"{e.direction}_reason"] = e.reason
        cell[f"{e.direction}_failed_at"] = e.failed_at
    for c in controllers:
        for label, _ in phases:
            cell = table[c][label]
            table[c][label] = {k: cell.get(k) for k in ("forward", "backward", "forward_reason", "backward_reason",
                                                        "forward_failed_at", "backward_failed_at")}
    return table


@dataclass(frozen=True)
class GridStudy:
    """Survival over push `impulses` [N·s, signed] × `phases` of step `push_step`, `steps_after` steps
    after, pushes of `duration` [s]."""

    model: ModelSource
    controllers: tuple[str, ...] = ("zmp",)
    phases: tuple[str | float, ...] = DEFAULT_GRID_PHASES
    impulses: tuple[float, ...] = DEFAULT_GRID_IMPULSES
    push_step: int = DEFAULT_PUSH_STEP
    steps_after: int = DEFAULT_STEPS_AFTER
    duration: float = 0.0
    dt: float = DEFAULT_DT

    name = "grid"

    def cases(self, orbit: OrbitAnalysis) -> list[Case]:
        """Every (controller, impulse, phase) walk, in that order."""
        controllers = _check_controllers(self.controllers)
        phases = _check_phases(self.phases)
        impulses = _check_numbers(self.impulses, "--impulses")
        _check_positive_int(self.push_step, "--push-step", 0)
        _check_positive_int(self.steps_after, "--steps-after", 0)
        _check_push_duration(self.duration, orbit.step_duration)
        check_time_step(self.dt)
        return [Case(study=self.name, controller=c,
                     params=(("phase", label), ("phase_value", value), ("impulse", p), ("duration", self.duration)),
                     model=self.model, steps=self.push_step + 1 + self.steps_after, dt=self.dt,
                     pushes=(_push(self.push_step, value, p, self.duration),))
                for c in controllers for p in impulses for label, value in phases]

    def run(self, runner: Runner) -> StudyResult:
        """All cases in one batch."""
        orbit = context(self.model).orbit
        cases = self.cases(orbit)
        rows = _rows(cases, runner.run(cases))
        return StudyResult(study=self.name, settings=self.settings(), orbit=orbit_numbers(orbit), rows=rows,
                           summary={"survival": {c: survival_rate([r for r in rows if r.controller == c])
                                                 for c in self.controllers}})

    def settings(self) -> dict[str, Any]:
        """The study's settings for the report."""
        return {"controllers": list(self.controllers), "phases": [str(p) for p in self.phases],
                "impulses": list(self.impulses), "push_step": self.push_step, "steps_after": self.steps_after,
                "push_duration": self.duration, "dt": self.dt, "urdf": self.model.urdf_name,
                "gait": self.model.gait_name}


def _rows(cases: Sequence[Case], outcomes: Sequence[Outcome]) -> tuple[Row, ...]:
    pairs = zip(cases, outcomes, strict=True)
    return tuple(Row(i, c.study, c.controller, c.params, o) for i, (c, o) in enumerate(pairs))


def survival_rate(rows: Sequence[Row]) -> float | None:
    """Survived cases over cases [-] (None for none)."""
    return sum(r.outcome.survived for r in rows) / len(rows) if rows else None


def torso_link(urdf_text: str) -> str:
    """The URDF's root link (the torso of this package's bipeds): the link no joint has as its child."""
    root = ET.fromstring(urdf_text)
    children = {j.find("child").get("link") for j in root.iter("joint") if j.find("child") is not None}
    roots = [link.get("name") for link in root.iter("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise ModelError(f"expected one root link (the torso), found {roots}")
    return roots[0]


def massive_links(urdf_text: str) -> tuple[str, ...]:
    """The links with an <inertial> (the ones a mass scale changes), in the file's order."""
    return tuple(link.get("name") for link in ET.fromstring(urdf_text).iter("link")
                 if link.find("inertial") is not None)


@dataclass(frozen=True)
class MismatchStudy:
    """The plant's torso mass × `mass_scales` [-] and torso CoM moved forward by `com_shifts` [m] (in the
    torso's frame), with `all_links` every link's mass (and inertia) scaled instead of the torso's
    only; the controller keeps the nominal model. `steps` walked from the orbit."""

    model: ModelSource
    controllers: tuple[str, ...] = ("zmp",)
    mass_scales: tuple[float, ...] = DEFAULT_MASS_SCALES
    com_shifts: tuple[float, ...] = DEFAULT_COM_SHIFTS
    all_links: bool = False
    steps: int = DEFAULT_STEPS
    dt: float = DEFAULT_DT

    name = "mismatch"

    def changes(self, mass_scale: float, com_shift: float) -> tuple[LinkChange, ...]:
        """The plant's `LinkChange`s for one cell (none for the nominal robot)."""
        torso = torso_link(self.model.urdf_text)
        out = []
        for link in (massive_links(self.model.urdf_text) if self.all_links else (torso,)):
            shift = (com_shift, 0.0) if link == torso else (0.0, 0.0)
            if mass_scale != 1.0 or shift != (0.0, 0.0):
                out.append(LinkChange(link=link, mass_scale=mass_scale, com_shift=shift))
        return tuple(out)

    def cases(self) -> list[Case]:
        """Every (controller, mass scale, CoM shift) walk, in that order."""
        controllers = _check_controllers(self.controllers)
        scales = _check_numbers(self.mass_scales, "--mass-scales", positive=True)
        shifts = _check_numbers(self.com_shifts, "--com-shifts")
        _check_positive_int(self.steps, "--steps")
        check_time_step(self.dt)
        return [Case(study=self.name, controller=c,
                     params=(("mass_scale", m), ("com_shift", dx), ("all_links", self.all_links)),
                     model=self.model, steps=self.steps, dt=self.dt, plant_changes=self.changes(m, dx))
                for c in controllers for m in scales for dx in shifts]

    def run(self, runner: Runner) -> StudyResult:
        """All cases in one batch."""
        orbit = context(self.model).orbit
        cases = self.cases()
        rows = _rows(cases, runner.run(cases))
        return StudyResult(study=self.name, settings=self.settings(), orbit=orbit_numbers(orbit), rows=rows,
                           summary={"survival": {c: survival_rate([r for r in rows if r.controller == c])
                                                 for c in self.controllers},
                                    "designed_speed": _finite(orbit.speed)})

    def settings(self) -> dict[str, Any]:
        """The study's settings for the report."""
        return {"controllers": list(self.controllers), "mass_scales": list(self.mass_scales),
                "com_shifts": list(self.com_shifts), "all_links": self.all_links, "steps": self.steps,
                "dt": self.dt, "torso_link": torso_link(self.model.urdf_text), "urdf": self.model.urdf_name,
                "gait": self.model.gait_name}


@dataclass(frozen=True)
class NoiseStudy:
    """Measurement noise: every (`noise_q` [rad], `noise_dq` [rad/s]) pair × seeds 0 … `seeds` - 1 at
    `control_rate` [Hz] (sampled-data mode), `steps` walked from the orbit."""

    model: ModelSource
    controllers: tuple[str, ...] = ("zmp",)
    noise_q: tuple[float, ...] = DEFAULT_NOISE_Q
    noise_dq: tuple[float, ...] = DEFAULT_NOISE_DQ
    seeds: int = DEFAULT_SEEDS
    control_rate: float = DEFAULT_CONTROL_RATE
    steps: int = DEFAULT_STEPS
    dt: float = DEFAULT_DT

    name = "noise"

    def cases(self) -> list[Case]:
        """Every (controller, q noise, q̇ noise, seed) walk, in that order."""
        controllers = _check_controllers(self.controllers)
        levels_q = _check_numbers(self.noise_q, "--noise-q", nonnegative=True)
        levels_dq = _check_numbers(self.noise_dq, "--noise-dq", nonnegative=True)
        _check_positive_int(self.seeds, "--seeds")
        _check_positive_int(self.steps, "--steps")
        check_time_step(self.dt)
        try:
            SimulationSettings(dt=self.dt, control_rate=self.control_rate)
        except OptionError as exc:
            raise OptionError(str(exc).split(": ", 1)[-1], option="--control-rate", value=self.control_rate) from None
        return [Case(study=self.name, controller=c,
                     params=(("noise_q", nq), ("noise_dq", ndq), ("seed", seed), ("control_rate", self.control_rate)),
                     model=self.model, steps=self.steps, dt=self.dt, control_rate=self.control_rate,
                     noise=SensorNoise(nq, ndq, seed))
                for c in controllers for nq in levels_q for ndq in levels_dq for seed in range(self.seeds)]

    def run(self, runner: Runner) -> StudyResult:
        """All cases in one batch; the summary per (controller, q noise, q̇ noise) over the seeds."""
        orbit = context(self.model).orbit
        cases = self.cases()
        rows = _rows(cases, runner.run(cases))
        return StudyResult(study=self.name, settings=self.settings(), orbit=orbit_numbers(orbit), rows=rows,
                           summary={"levels": noise_levels(rows)})

    def settings(self) -> dict[str, Any]:
        """The study's settings for the report."""
        return {"controllers": list(self.controllers), "noise_q": list(self.noise_q), "noise_dq": list(self.noise_dq),
                "seeds": self.seeds, "control_rate": self.control_rate, "steps": self.steps, "dt": self.dt,
                "urdf": self.model.urdf_name, "gait": self.model.gait_name}


def noise_levels(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """Per (controller, noise_q, noise_dq), over its seeds: survival rate [-], the median and largest
    peak |τ| [N·m] and the largest ZMP error [m] of the survivors (None without survivors)."""
    groups: dict[tuple, list[Row]] = {}
    for r in rows:
        groups.setdefault((r.controller, r.param("noise_q"), r.param("noise_dq")), []).append(r)
    out = []
    for (c, nq, ndq), group in groups.items():
        alive = [r.outcome for r in group if r.outcome.survived]
        taus = [o.max_abs_torque for o in alive if o.max_abs_torque is not None]
        zmps = [o.max_zmp_error for o in alive if o.max_zmp_error is not None]
        out.append({"controller": c, "noise_q": nq, "noise_dq": ndq, "cases": len(group),
                    "survival_rate": survival_rate(group),
                    "reasons": sorted({r.outcome.reason for r in group if r.outcome.reason}),
                    "median_peak_torque": float(np.median(taus)) if taus else None,
                    "max_peak_torque": max(taus) if taus else None, "max_zmp_error": max(zmps) if zmps else None})
    return out


#: Chooses the signs of an initial joint error: (controller, side, magnitude [rad], ṡ0 [1/s]) -> e (6,)
#: [rad]. `walk.initial_joint_error` is the one the command line passes.
ErrorPattern = Callable[[Any, str, float, float], np.ndarray]


@dataclass(frozen=True)
class InitialStudy:
    """The start: ṡ(0) = `sdot_fractions` × the orbit's ṡ⁺* [-] × every joint off the path by
    `joint_errors` [rad] (signs from `error_pattern` on the zmp controller at the orbit's ṡ⁺*, one
    pattern per magnitude for every ṡ and every controller; None: all positive), `steps` walked."""

    model: ModelSource
    controllers: tuple[str, ...] = ("zmp",)
    sdot_fractions: tuple[float, ...] = DEFAULT_SDOT_FRACTIONS
    joint_errors: tuple[float, ...] = DEFAULT_JOINT_ERRORS
    steps: int = DEFAULT_STEPS
    dt: float = DEFAULT_DT
    error_pattern: ErrorPattern | None = field(default=None, compare=False)

    name = "initial"

    def cases(self) -> list[Case]:
        """Every (controller, joint error, ṡ fraction) walk, in that order."""
        controllers = _check_controllers(self.controllers)
        fractions = _check_numbers(self.sdot_fractions, "--sdot-fractions", positive=True)
        errors = _check_numbers(self.joint_errors, "--joint-errors", nonnegative=True)
        _check_positive_int(self.steps, "--steps")
        dt = check_time_step(self.dt)
        ctx = context(self.model)
        sdot_plus = ctx.orbit.sdot_after_impact
        for f in fractions:
            if f * sdot_plus * dt > 0.05:
                raise OptionError(f"{f:g} x sdot+ would cross a step in fewer than 20 steps of dt = {dt:g} s",
                                  option="--sdot-fractions", value=f)
        # one sign pattern per magnitude, chosen at the orbit's start, so that along a row of the map
        # only the initial speed changes
        vectors = {}
        for e in errors:
            if self.error_pattern is None or e == 0.0:
                vectors[e] = tuple(float(e) for _ in range(N_JOINTS))
            else:
                law = make_controller("zmp", ctx)
                vectors[e] = tuple(float(v) for v in self.error_pattern(law, ctx.orbit.side, e, sdot_plus))
        return [Case(study=self.name, controller=c,
                     params=(("joint_error", e), ("sdot_fraction", f), ("sdot0", f * sdot_plus)),
                     model=self.model, steps=self.steps, dt=dt, sdot_fraction=f, joint_error=vectors[e])
                for c in controllers for e in errors for f in fractions]

    def run(self, runner: Runner) -> StudyResult:
        """All cases in one batch; the measured slow edge per (controller, joint error) beside the analytic one."""
        orbit = context(self.model).orbit
        cases = self.cases()
        rows = _rows(cases, runner.run(cases))
        edge = orbit.slowest_sdot_after_impact
        return StudyResult(study=self.name, settings=self.settings(), orbit=orbit_numbers(orbit), rows=rows,
                           summary={"analytic_slow_edge": {"sdot": _finite(edge),
                                                           "fraction": _finite(edge / orbit.sdot_after_impact)},
                                    "measured_slow_edge": measured_slow_edges(rows)})

    def settings(self) -> dict[str, Any]:
        """The study's settings for the report."""
        return {"controllers": list(self.controllers), "sdot_fractions": list(self.sdot_fractions),
                "joint_errors": list(self.joint_errors), "steps": self.steps, "dt": self.dt,
                "error_signs": "all positive" if self.error_pattern is None else
                getattr(self.error_pattern, "__qualname__", "given"),
                "urdf": self.model.urdf_name, "gait": self.model.gait_name}


def measured_slow_edges(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """Per (controller, joint error): the smallest ṡ fraction from which it and every larger fraction up to
    1 survived (`slowest_survived`), and the largest below it that fell (`fastest_failed`) with its reason."""
    groups: dict[tuple, list[Row]] = {}
    for r in rows:
        groups.setdefault((r.controller, r.param("joint_error")), []).append(r)
    out = []
    for (c, e), group in groups.items():
        ordered = sorted(group, key=lambda r: -r.param("sdot_fraction"))
        below = [r for r in ordered if r.param("sdot_fraction") <= 1.0]
        slowest = failed = None
        for r in below:
            if not r.outcome.survived:
                failed = r
                break
            slowest = r
        out.append({"controller": c, "joint_error": e,
                    "slowest_survived": None if slowest is None else slowest.param("sdot_fraction"),
                    "fastest_failed": None if failed is None else failed.param("sdot_fraction"),
                    "reason": None if failed is None else failed.outcome.reason})
    return out


Study = PushStudy | GridStudy | MismatchStudy | NoiseStudy | InitialStudy


# ------------------------------------------------------------------------------------------------
# Throughput
# ------------------------------------------------------------------------------------------------
def throughput_case(model: ModelSource | None = None, steps: int = THROUGHPUT_STEPS) -> Case:
    """The benchmark's case: the zmp controller walking `steps` steps from the orbit, undisturbed."""
    return Case(study="throughput", controller="zmp", params=(), model=model or ModelSource.from_files(),
                steps=steps)


def throughput(workers: int, cases: int | None = None, model: ModelSource | None = None,
               steps: int = THROUGHPUT_STEPS, repeats: int = THROUGHPUT_REPEATS, threads: bool = False) -> float:
    """Cases per second [1/s] of a pool of `workers` processes (or with `threads`, a `ThreadRunner` of
    `workers` threads) on `throughput_case`.

    The pool is started and warmed first (each process builds its model and runs cases: a first
    batch of as many cases as are timed, untimed); then, `repeats` times, `cases` cases (default
    `THROUGHPUT_CASES_PER_WORKER` per worker) are submitted at once and timed with `time.perf_counter`
    from submission to the last result: rate = cases / wall, the best of the repeats (the one least
    slowed by other processes: on a shared machine the rate is that of the cores left over). One
    worker runs in a pool too, so that both rates pay the same transport.
    """
    _check_positive_int(workers, "workers")
    _check_positive_int(repeats, "repeats")
    n = THROUGHPUT_CASES_PER_WORKER * workers if cases is None else _check_positive_int(cases, "cases")
    case = throughput_case(model, steps)
    best = 0.0
    with (ThreadRunner(workers) if threads else PoolRunner(workers)) as runner:
        runner.run([case] * n)
        for _ in range(repeats):
            start = time.perf_counter()
            outs = runner.run([case] * n)
            best = max(best, n / (time.perf_counter() - start))
            if not all(o.survived for o in outs):
                raise GaitError("the throughput case did not walk its steps", path=case.model.gait_name)
    return best


# ------------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------------
#: Colour of each outcome in the survival maps.
OUTCOME_COLOURS: dict[str, str] = {
    "survived": "#2ca02c", "zmp_off_sole": "#d62728", "foot_lift": "#9467bd", "slip": "#ff7f0e",
    "fell_back": "#1f77b4", "scuffing": "#8c564b", "no_touchdown": "#e377c2", "non_finite": "#7f7f7f",
    "inadmissible_impact": "#bcbd22", "control_singular": "#17becf",
}


def _label(o: Outcome) -> str:
    return "survived" if o.survived else str(o.reason)


def _outcome_map(ax: Any, rows: Sequence[Row], x: str, y: str, xlabel: str, ylabel: str, title: str) -> set[str]:
    """Cells coloured by outcome on the (x, y) parameter grid; returns the outcomes drawn."""
    from matplotlib.colors import ListedColormap

    xs = sorted({r.param(x) for r in rows})
    ys = sorted({r.param(y) for r in rows})
    names = list(OUTCOME_COLOURS)
    grid = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        grid[ys.index(r.param(y)), xs.index(r.param(x))] = names.index(_label(r.outcome))
    ax.imshow(grid, origin="lower", aspect="auto", cmap=ListedColormap(list(OUTCOME_COLOURS.values())),
              vmin=-0.5, vmax=len(names) - 0.5, interpolation="nearest")
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], rotation=90 if len(xs) > 12 else 0)
    step = max(1, len(ys) // 12)
    ax.set_yticks(range(0, len(ys), step), [f"{v:g}" for v in ys[::step]])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return {_label(r.outcome) for r in rows}


def _legend(fig: Any, drawn: set[str]) -> None:
    from matplotlib.patches import Patch

    handles = [Patch(color=c, label=n) for n, c in OUTCOME_COLOURS.items() if n in drawn]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), frameon=False)


def _per_controller(result: StudyResult) -> list[tuple[str, list[Row]]]:
    controllers = list(dict.fromkeys(r.controller for r in result.rows))
    return [(c, [r for r in result.rows if r.controller == c]) for c in controllers]


def write_figures(result: StudyResult, folder: Path) -> tuple[Path, ...]:
    """The study's figures as PNG in `folder` (matplotlib, Agg): push edges, grid heatmaps, the mismatch
    and initial survival maps, the noise survival rates. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    groups = _per_controller(result)
    written = []

    def save(fig: Any, name: str) -> None:
        path = folder / name
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)

    if result.study == "push":
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        edges = result.summary["edges"]
        width = 0.8 / max(1, len(edges))
        for j, (c, cells) in enumerate(edges.items()):
            labels = list(cells)
            xs = np.arange(len(labels)) + (j - (len(edges) - 1) / 2) * width
            for key, hatch in (("forward", None), ("backward", "//")):
                vals = [cells[p][key] if cells[p][key] is not None else 0.0 for p in labels]
                ax.bar(xs, vals, width, color=f"C{j}", hatch=hatch, label=f"{c} {key}", edgecolor="k", lw=0.5)
            ax.set_xticks(np.arange(len(labels)), [f"s = {p}" for p in labels])
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel("largest push survived [N s]")
        ax.set_title(f"push edges (step {result.settings['push_step']}, "
                     f"{result.settings['steps_after']} steps after)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        save(fig, "push_edges.png")
    elif result.study in ("grid", "mismatch", "initial"):
        x, y, xl, yl = {"grid": ("phase_value", "impulse", "phase s of the pushed step", "push impulse P_x [N s]"),
                        "mismatch": ("com_shift", "mass_scale", "torso CoM shift forward [m]", "mass scale [-]"),
                        "initial": ("sdot_fraction", "joint_error", "initial sdot / orbit sdot+ [-]",
                                    "initial joint error [rad]")}[result.study]
        fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.4), squeeze=False)
        drawn: set[str] = set()
        for ax, (c, rows) in zip(axes[0], groups, strict=True):
            drawn |= _outcome_map(ax, rows, x, y, xl, yl, c)
            if result.study == "initial":
                xs = sorted({r.param(x) for r in rows})
                edge = result.summary["analytic_slow_edge"]["fraction"]
                if edge is not None:
                    ax.axvline(float(np.interp(edge, xs, range(len(xs)))), color="k", ls="--", lw=1.2,
                               label="analytic slow edge")
                    ax.legend(fontsize=8, loc="upper right")
        fig.tight_layout(rect=(0, 0.08, 1, 1))
        _legend(fig, drawn)
        save(fig, f"{result.study}_survival.png")
        if result.study == "mismatch":
            fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.0), squeeze=False)
            for ax, (c, rows) in zip(axes[0], groups, strict=True):
                scales = sorted({r.param("mass_scale") for r in rows})
                for k, m in enumerate(scales):
                    cell = sorted((r for r in rows if r.param("mass_scale") == m), key=lambda r: r.param("com_shift"))
                    ax.plot([r.param("com_shift") for r in cell],
                            [r.outcome.final_speed_ratio if r.outcome.survived else np.nan for r in cell],
                            "o-", color=f"C{k}", label=f"mass x{m:g}")
                ax.axhline(1.0, color="k", lw=0.8)
                ax.set_xlabel("torso CoM shift forward [m]")
                ax.set_ylabel("final speed / designed [-]")
                ax.set_title(c)
                ax.legend(fontsize=7)
            fig.tight_layout()
            save(fig, "mismatch_speed.png")
    elif result.study == "noise":
        fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.0), squeeze=False)
        levels = result.summary["levels"]
        for ax, (c, _) in zip(axes[0], groups, strict=True):
            mine = [lv for lv in levels if lv["controller"] == c]
            qs = sorted({lv["noise_q"] for lv in mine})
            dqs = sorted({lv["noise_dq"] for lv in mine})
            grid = np.full((len(qs), len(dqs)), np.nan)
            for lv in mine:
                grid[qs.index(lv["noise_q"]), dqs.index(lv["noise_dq"])] = lv["survival_rate"]
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="RdYlGn", vmin=0.0, vmax=1.0)
            for i in range(len(qs)):
                for j in range(len(dqs)):
                    ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=8)
            ax.set_xticks(range(len(dqs)), [f"{v:g}" for v in dqs])
            ax.set_yticks(range(len(qs)), [f"{v:g}" for v in qs])
            ax.set_xlabel("q-dot noise std [rad/s]")
            ax.set_ylabel("q noise std [rad]")
            ax.set_title(f"{c}: survival rate")
            fig.colorbar(im, ax=ax)
        fig.tight_layout()
        save(fig, "noise_survival.png")
    return tuple(written)


# ------------------------------------------------------------------------------------------------
# Text summary
# ------------------------------------------------------------------------------------------------
def _num(x: Any, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def format_summary(result: StudyResult) -> str:
    """A few lines per study: the push edges, the survival per controller, the noise levels, the slow edges."""
    lines = [f"{result.study}: {len(result.rows)} cases"]
    if result.study == "push":
        for c, cells in result.summary["edges"].items():
            for phase, e in cells.items():
                lines.append(f"  {c:13s} s = {phase:5s} forward {_num(e['forward'], '+.2f')} N s "
                             f"({e['forward_reason'] or 'none up to the maximum'}), backward "
                             f"{_num(e['backward'], '+.2f')} N s ({e['backward_reason'] or 'none up to the maximum'})")
    elif result.study == "noise":
        for lv in result.summary["levels"]:
            lines.append(f"  {lv['controller']:13s} q {lv['noise_q']:<7g} dq {lv['noise_dq']:<7g} survival "
                         f"{lv['survival_rate']:.2f}, peak |tau| median {_num(lv['median_peak_torque'], '.1f')} N m, "
                         f"max ZMP error {_num(lv['max_zmp_error'], '.2e')} m"
                         + (f" ({', '.join(lv['reasons'])})" if lv["reasons"] else ""))
    else:
        for c, rows in _per_controller(result):
            reasons: dict[str, int] = {}
            for r in rows:
                if r.outcome.reason:
                    reasons[r.outcome.reason] = reasons.get(r.outcome.reason, 0) + 1
            lines.append(f"  {c:13s} survived {sum(r.outcome.survived for r in rows)}/{len(rows)}"
                         + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) + ")" if reasons else ""))
        if result.study == "initial":
            edge = result.summary["analytic_slow_edge"]
            lines.append(f"  analytic slow edge: sdot+ > {_num(edge['sdot'], '.4f')} 1/s "
                         f"({_num(edge['fraction'], '.4f')} of the orbit's)")
            for m in result.summary["measured_slow_edge"]:
                lines.append(f"  {m['controller']:13s} joint error {m['joint_error']:g} rad: slowest survived "
                             f"{_num(m['slowest_survived'], 'g')}, fastest failed {_num(m['fastest_failed'], 'g')}"
                             + (f" ({m['reason']})" if m["reason"] else ""))
    return "\n".join(lines)


__all__ = [
    "CONTROLLERS", "STUDIES", "Case", "Context", "DaskRunner", "Edge", "GridStudy", "InitialStudy",
    "MismatchStudy", "ModelSource", "NoiseStudy", "Outcome", "PoolRunner", "Progress", "PushStudy", "Row",
    "Runner", "StudyResult", "context", "edges_table", "format_summary", "make_controller", "open_runner",
    "outcome", "run_case", "throughput", "throughput_case", "write_figures",
]
