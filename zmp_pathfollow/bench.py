"""Benchmark: the walking simulation, its Pinocchio floor, MuJoCo's PD loop and the analysis, in one run.

Every timing is a median over `repeats` runs measured with `time.perf_counter` on the default gait,
started on its analytic periodic orbit (`analysis.analyse`), 10 steps at dt = 1 ms (RK4):

- walk: wall time of `simulate` (continuous controller, and sampled-data at 1 kHz), µs per control
  step = wall / (simulated time / dt), real-time factor = simulated time / wall;
- breakdown: the controller (crba + nonLinearEffects + eqs. 17-29) and the plant dynamics (none
  under the continuous law, whose commanded ÿ the plant sharing its terms takes; at a sample-and-hold
  instant the Cholesky solve on shared terms, ABA at the inner stages), each timed alone inside the
  extension at a mid-step state
  and multiplied by its count per step; the extension's single-support loop per grid sample
  (`_stepper.Loop.run` over a whole step from the orbit's start to its located touchdown), whose rest
  beyond those two is the RK4 combinations, the swing sole, the checks, statistics, log rows and the
  touchdown search; the rest of the measured step is Python's (the touchdowns' checks and leg swaps,
  the run's set-up and its results, spread over the step's grid samples);
- one call per sample: the same walk with one extension call per grid sample (`native_loop=False`);
- batch: `simulate_many` of `BATCH_WALKS` walks from the orbit (starts 1 % apart in ṡ) on 1 and on 2
  threads, back to back in rounds (the order alternating), `batch_speedup_2` the median of the rounds'
  ratios, as for the floor, and what the threads lose split into the walks' CPU time on 2 threads over
  on 1 (`batch_cpu_ratio_2`) and how busy the 2 threads were (`batch_occupancy_2`; `BatchTiming`);
- floor: the Pinocchio calls one step needs (crba + nonLinearEffects per controller evaluation, ABA per
  plant evaluation that cannot share them, one frame placement per grid sample), each timed alone and
  summed, both from Python (what a Python loop around Pinocchio cannot beat) and from C++ inside the
  extension (what this route cannot beat); the walks and the C++ timings are made in rounds, back to
  back (`walks_beside_floor`), and `floor_ratio_*` is the median of the rounds' ratios;
- impact and pushes: one flat impact at the orbit's touchdown, warm, in one extension call and in
  Python (µs); the continuous walk with an impulsive push at mid-step of steps `PUSH_STEPS`, and what
  a push costs its walk beyond its grid samples' undisturbed cost (ms);
- optionally (`with_reference`) the role-ordered numpy route, `simulate(..., route="reference")`;
- peer: MuJoCo stepping the same URDF at 1 kHz under a Python PD loop (`peer.mujoco_pd_walk`), RK4
  (like for like: `mujoco_ratio`) and its default Euler; ratio = our cost per simulated second over
  MuJoCo's (both at 1 kHz, so the ratio of µs per step);
- analysis: the analytic return map of the gait (ms), the designer's two requests
  (`design.time_designs`: step length 0.4 m and `--speed 0.45`, s) and one full-order Poincaré map
  evaluation (one simulated step from the post-impact
  state to the next impact, log thinned to the touchdown row, ms).

Before any timing, `WARM_UP_WALKS` walks of each timed mode and one batch of the timed size run
(imports, caches, first-use costs); the walks beside their floor and the batches take `PAIRED_ROUNDS`
rounds.
"""
from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import statistics
import time
import timeit
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import analysis, design, impact, mujoco_engine, native, peer, poincare, robustness
from .controller import Controller
from .description import SIDES
from .disturbance import Push
from .errors import GaitError, OptionError
from .gait import DEFAULT_GAIT, Gait, load_gait
from .model import Biped
from .simulate import (
    DEFAULT_DT,
    NativeIntegrator,
    Run,
    SimulationResult,
    SimulationSettings,
    initial_state_on_path,
    simulate,
    simulate_many,
)

#: Simulated steps of each benchmark walk.
WALK_STEPS = 10
#: Integration step of every walk [s] (1 kHz): the simulator's default.
DT = DEFAULT_DT
#: Sampled-data control rate [Hz].
CONTROL_RATE = 1000.0
#: Calls per timing sample of a micro-benchmark.
_MICRO_CALLS = 2000
#: Impulsive pushes of the pushed walk (`push_timing`): one at mid-step of each of these steps, forward [N·s].
PUSH_STEPS = (1, 2, 3, 4, 5)
PUSH_IMPULSE = (3.0, 0.0)
#: Walks of the batch timing (`batch_timing`), and the threads it compares [-]. 16 walks, not 8: the
#: pool hands walks to whichever thread is free, so a vCPU running 10-15 % slower for a while ends a
#: batch of 8 split 5 to 3 (measured), and the last walk alone on one thread; 16 halve that loss, as
#: a study's hundreds of walks do away with it.
BATCH_WALKS = 16
BATCH_THREADS = 2
#: Rounds of the paired timings, the walks beside their floor (`walks_beside_floor`) and the batches on
#: 1 and 2 threads (`batch_timing`), at least `repeats` [-]. A slow spell of this VM lasts about a
#: second, 3 rounds of the walks, and has taken 3 of 5 rounds (measured): 15 rounds keep one out of the
#: median. One batch round's ratio ranged 1.45-2.20 within a run of 5 (measured, 4 runs).
PAIRED_ROUNDS = 15
#: Warm-up walks of each timed mode, the timed walks themselves, before any timing [-]: after 1-step
#: warm-up walks, the second round's continuous walk ran 1.54, 2.17 and 1.56 times its floor in 3
#: processes, against about 1.25 in the later rounds (measured).
WARM_UP_WALKS = 2


@dataclass(frozen=True)
class Machine:
    """Where the timings were measured."""

    platform: str
    processor: str
    cpu_model: str
    logical_cpus: int
    python: str
    omp_num_threads: str | None


@dataclass(frozen=True)
class WalkTiming:
    """One walk mode: medians over the repeats; `samples` the wall times [s]."""

    mode: str
    status: str
    steps: int
    simulated_time: float
    wall_time: float
    us_per_step: float
    real_time_factor: float
    samples: tuple[float, ...]

    @property
    def best_real_time_factor(self) -> float:
        """Simulated time over the fastest run's wall time (the least disturbed on a shared machine)."""
        return self.simulated_time / min(self.samples)


@dataclass(frozen=True)
class Breakdown:
    """Cost of one native-route control step [µs] by part: `controller` and `dynamics` (count per step x
    per-call median in the extension), `native_loop` the extension's loop per grid sample (median over
    whole steps), `measured` the walk's; `per_sample` the same walk with one extension call per grid
    sample (`SimulationSettings.native_loop` False)."""

    controller: float
    dynamics: float
    native_loop: float
    measured: float
    per_sample: float

    @property
    def loop_rest(self) -> float:
        """The native loop's own per sample: RK4 combinations, swing sole, checks, statistics, log rows
        and the touchdown search."""
        return self.native_loop - self.controller - self.dynamics

    @property
    def python(self) -> float:
        """The measured step's rest, Python's: the touchdown's checks, impacts, set-up and log, per grid
        sample."""
        return self.measured - self.native_loop


@dataclass(frozen=True)
class BatchTiming:
    """`simulate_many` of `walks` walks of `steps` steps on 1 thread and on `threads`: median walls [s]
    over the repeats, and the wall samples (timed in turn, the order alternating: 1 then `threads`,
    `threads` then 1, so that a steady drift of the machine's speed favours neither), with the CPU time
    [s] the process spent in each (`time.process_time`, every thread's).

    A round's speedup splits exactly into what the threads lose, W_1 / W_n = n (C_n / (n W_n)) /
    ((C_1 / W_1) (C_n / C_1)): `occupancy` (the first factor, how busy the walks kept the n threads)
    against `cpu_ratio` (the last, the same walks' CPU time on n threads over on 1); C_1 / W_1 is the
    one thread's own occupancy, 1 but for the kernel's pauses."""

    walks: int
    steps: int
    threads: int
    wall_1: float
    wall_n: float
    samples_1: tuple[float, ...]
    samples_n: tuple[float, ...]
    cpu_1: tuple[float, ...]
    cpu_n: tuple[float, ...]

    def _median(self, ratio: Callable[[float, float, float, float], float]) -> float:
        return statistics.median(ratio(*r) for r in zip(self.samples_1, self.samples_n, self.cpu_1, self.cpu_n,
                                                        strict=True))

    @property
    def speedup(self) -> float:
        """The median over rounds of the round's wall on 1 thread over its wall on `threads` [-]: the
        two of a round are timed back to back, so that a slow spell of the machine slows both."""
        return self._median(lambda w_1, w_n, c_1, c_n: w_1 / w_n)

    @property
    def cpu_ratio(self) -> float:
        """The median over rounds of the CPU time on `threads` threads over that on 1 [-]: above 1, the
        same walks cost more with `threads` cores busy (their shared caches and memory, a virtual
        machine's host running other work beside its cores, the GIL's hand-overs between cores)."""
        return self._median(lambda w_1, w_n, c_1, c_n: c_n / c_1)

    @property
    def occupancy(self) -> float:
        """The median over rounds of the CPU time on `threads` threads over `threads` times their wall
        [-]: below 1, threads wait (for the GIL or the lock under which a walk's run is built), or one
        ends its last walk while the others have none left."""
        return self._median(lambda w_1, w_n, c_1, c_n: c_n / (self.threads * w_n))


@dataclass(frozen=True)
class Floor:
    """The Pinocchio calls of one native-route step timed alone [µs]: per call from Python and from C++
    (`native_*`, inside the extension), and summed per mode (`python_*` from Python).

    Continuous: 4 x (crba + nonLinearEffects), the plant sharing them, and one frame placement.
    Sampled-data at the integration rate: one crba + nonLinearEffects at the sample, 3 ABA, one
    frame placement.
    """

    crba: float
    nonlinear_effects: float
    aba: float
    frame_placement: float
    native_crba: float
    native_nonlinear_effects: float
    native_aba: float
    native_frame_placement: float

    #: the C++ sums (`continuous`, `sampled`) of each round's own timings (`walks_beside_floor`)
    rounds_continuous: tuple[float, ...] = ()
    rounds_sampled: tuple[float, ...] = ()

    @staticmethod
    def sums(crba: float, nle: float, aba: float, ufp: float) -> tuple[float, float]:
        """(continuous, sampled) sums of one step's calls from per-call costs [µs]."""
        return 4 * (crba + nle) + ufp, (crba + nle) + 3 * aba + ufp

    @property
    def python_continuous(self) -> float:
        """Continuous step's Pinocchio calls timed from Python [µs]: 4 (crba + nle) + frame placement."""
        return self.sums(self.crba, self.nonlinear_effects, self.aba, self.frame_placement)[0]

    @property
    def python_sampled(self) -> float:
        """Sampled step's Pinocchio calls timed from Python [µs]: crba + nle + 3 aba + frame placement."""
        return self.sums(self.crba, self.nonlinear_effects, self.aba, self.frame_placement)[1]

    @property
    def continuous(self) -> float:
        """The continuous step's calls timed in C++ [µs]."""
        return self.sums(self.native_crba, self.native_nonlinear_effects, self.native_aba,
                          self.native_frame_placement)[0]

    @property
    def sampled(self) -> float:
        """The sampled step's calls timed in C++ [µs]."""
        return self.sums(self.native_crba, self.native_nonlinear_effects, self.native_aba,
                          self.native_frame_placement)[1]


@dataclass(frozen=True)
class PushTiming:
    """The continuous walk with `pushes` pushes and the same walk undisturbed, timed in turn (`push_timing`);
    `push_ms` what a push costs its walk [ms]: per round, the pushed walk's wall less its grid samples at
    the undisturbed walk's cost per sample of the same round, per push; the median of the rounds."""

    pushed: WalkTiming
    undisturbed: WalkTiming
    pushes: int
    push_ms: float


@dataclass(frozen=True)
class BenchResult:
    """Everything `python -m scripts.bench` reports (`to_json` gives the issue's keys and the detail)."""

    machine: Machine
    versions: dict[str, str]
    repeats: int
    continuous: WalkTiming
    sampled: WalkTiming
    breakdown_continuous: Breakdown
    breakdown_sampled: Breakdown
    floor: Floor
    mujoco_rk4: peer.PeerTiming
    mujoco_euler: peer.PeerTiming
    return_map_ms: float
    design_s: float | None
    design_status: str
    poincare_step_ms: float
    reference: tuple[WalkTiming, WalkTiming] | None = None
    #: the `--speed 0.45` request's design time [s] (None when skipped)
    speed_design_s: float | None = None
    #: robustness cases (10-step walks from the orbit) per second on 1 and 2 worker processes
    cases_per_s_1: float | None = None
    cases_per_s_2: float | None = None
    #: the same on 2 threads of one process (`robustness.ThreadRunner`, `simulate_many`)
    cases_per_s_threads_2: float | None = None
    #: the package's controller walking in MuJoCo (unilateral contact, 0.5 ms, control at 1 kHz)
    mujoco_walk: mujoco_engine.MujocoWalkTiming | None = None
    #: `simulate_many` on 1 and 2 threads
    batch: BatchTiming | None = None
    #: one flat impact at the orbit's touchdown [µs], warm: `impact.native_impact` and `impact.impact`
    impact_native_us: float | None = None
    impact_python_us: float | None = None
    #: the continuous walk with `PUSH_STEPS`' pushes beside the undisturbed one (`push_timing`)
    pushes: PushTiming | None = None

    @staticmethod
    def _rounds_ratio(walk: WalkTiming, floors: tuple[float, ...], floor: float) -> float:
        """The median over rounds of the round's µs per step over its own floor [µs]
        (`walks_beside_floor`: each walk and the floor timed right after it); the ratio of the medians
        where there are no rounds. (On this machine the two agree to a few thousandths.)"""
        if len(floors) != len(walk.samples):
            return walk.us_per_step / floor
        per_step = walk.us_per_step / walk.wall_time  # µs per step per second of wall
        return statistics.median(w * per_step / f for w, f in zip(walk.samples, floors, strict=True))

    @property
    def floor_ratio_continuous(self) -> float:
        """The continuous step over its Pinocchio calls timed in C++ (issue 16 aims at <= 1.3): the
        median over rounds (`_rounds_ratio`)."""
        return self._rounds_ratio(self.continuous, self.floor.rounds_continuous, self.floor.continuous)

    @property
    def floor_ratio_sampled(self) -> float:
        """The sampled-data step over its Pinocchio calls timed in C++, likewise."""
        return self._rounds_ratio(self.sampled, self.floor.rounds_sampled, self.floor.sampled)

    @property
    def mujoco_ratio(self) -> float:
        """Our cost per simulated second (continuous) over MuJoCo RK4's, both at 1 kHz."""
        return self.continuous.us_per_step / self.mujoco_rk4.us_per_step

    def to_json(self) -> dict:
        """The issue's keys first, then the detail."""
        return {
            "rtf_continuous": self.continuous.real_time_factor,
            "rtf_sampled": self.sampled.real_time_factor,
            "us_per_step_continuous": self.continuous.us_per_step,
            "us_per_step_sampled": self.sampled.us_per_step,
            "pinocchio_floor_us_per_step": self.floor.python_continuous,
            "pinocchio_floor_us_per_step_sampled": self.floor.python_sampled,
            "pinocchio_floor_native_us_per_step": self.floor.continuous,
            "pinocchio_floor_native_us_per_step_sampled": self.floor.sampled,
            "floor_ratio_continuous": self.floor_ratio_continuous,
            "floor_ratio_sampled": self.floor_ratio_sampled,
            "batch_speedup_2": None if self.batch is None else self.batch.speedup,
            "batch_cpu_ratio_2": None if self.batch is None else self.batch.cpu_ratio,
            "batch_occupancy_2": None if self.batch is None else self.batch.occupancy,
            "mujoco_us_per_step": self.mujoco_rk4.us_per_step,
            "mujoco_ratio": self.mujoco_ratio,
            "mujoco_euler_us_per_step": self.mujoco_euler.us_per_step,
            "mujoco_euler_ratio": self.continuous.us_per_step / self.mujoco_euler.us_per_step,
            "return_map_ms": self.return_map_ms,
            "design_s": self.design_s,
            "speed_design_s": self.speed_design_s,
            "design_status": self.design_status,
            "poincare_step_ms": self.poincare_step_ms,
            "mujoco_walk_us_per_step": None if self.mujoco_walk is None else self.mujoco_walk.us_per_step,
            "mujoco_walk_rtf": None if self.mujoco_walk is None else self.mujoco_walk.rtf,
            "cases_per_s_1": self.cases_per_s_1,
            "cases_per_s_2": self.cases_per_s_2,
            "cases_per_s_threads_2": self.cases_per_s_threads_2,
            "impact_native_us": self.impact_native_us,
            "impact_python_us": self.impact_python_us,
            "push_ms": None if self.pushes is None else self.pushes.push_ms,
            "machine": asdict(self.machine),
            "versions": self.versions,
            "repeats": self.repeats,
            "walk": {mode: {**asdict(w), "best_real_time_factor": w.best_real_time_factor}
                     for mode, w in (("continuous", self.continuous), ("sampled", self.sampled))},
            "batch": None if self.batch is None else {**asdict(self.batch), "speedup": self.batch.speedup,
                                                      "cpu_ratio": self.batch.cpu_ratio,
                                                      "occupancy": self.batch.occupancy},
            "breakdown_us": {
                mode: {**asdict(b), "loop_rest": b.loop_rest, "python": b.python}
                for mode, b in (("continuous", self.breakdown_continuous), ("sampled", self.breakdown_sampled))},
            "floor_us": {**asdict(self.floor), "python_continuous": self.floor.python_continuous,
                         "python_sampled": self.floor.python_sampled, "continuous": self.floor.continuous,
                         "sampled": self.floor.sampled},
            "reference_route": None if self.reference is None else {
                "continuous": asdict(self.reference[0]), "sampled": asdict(self.reference[1])},
            "mujoco": {name: {**asdict(p), "fell": p.fell}
                       for name, p in (("rk4", self.mujoco_rk4), ("euler", self.mujoco_euler))},
        }

    def table(self) -> str:
        """The timings as a plain-text table."""
        c, s, f = self.continuous, self.sampled, self.floor
        bc, bs = self.breakdown_continuous, self.breakdown_sampled
        m4, me = self.mujoco_rk4, self.mujoco_euler
        design_s = ("skipped" if self.design_s is None else
                    f"{self.design_s:.1f} s, --speed {design.TIMING_SPEED_MPS}: {self.speed_design_s:.1f} s "
                    f"({self.design_status})")
        rows = [
            f"machine: {self.machine.cpu_model} ({self.machine.logical_cpus} logical CPUs), "
            f"{self.machine.platform}, OMP_NUM_THREADS={self.machine.omp_num_threads}",
            "versions: " + ", ".join(f"{k} {v}" for k, v in self.versions.items()),
            f"medians over {self.repeats} runs (the walks beside their floor: {len(c.samples)} rounds); "
            f"{WALK_STEPS} steps of the default gait at dt = {DT * 1e3:g} ms RK4",
            "",
            f"{'':34s}{'continuous':>14s}{'sampled 1 kHz':>16s}",
            f"{'wall time [s]':34s}{c.wall_time:14.3f}{s.wall_time:16.3f}",
            f"{'us per control step':34s}{c.us_per_step:14.1f}{s.us_per_step:16.1f}",
            f"{'real-time factor':34s}{c.real_time_factor:14.1f}{s.real_time_factor:16.1f}",
            f"{'  (fastest run)':34s}{c.best_real_time_factor:14.1f}{s.best_real_time_factor:16.1f}",
            f"{'  native loop per grid sample':34s}{bc.native_loop:14.1f}{bs.native_loop:16.1f}",
            f"{'    controller':34s}{bc.controller:14.1f}{bs.controller:16.1f}",
            f"{'    plant dynamics (Cholesky, ABA)':34s}{bc.dynamics:14.1f}{bs.dynamics:16.1f}",
            f"{'    RK4, sole, checks, log, search':34s}{bc.loop_rest:14.1f}{bs.loop_rest:16.1f}",
            f"{'  Python (touchdowns, set-up)':34s}{bc.python:14.1f}{bs.python:16.1f}",
            f"{'one extension call per sample':34s}{bc.per_sample:14.1f}{bs.per_sample:16.1f}",
            *([] if self.reference is None else [
                f"{'reference route [us/step]':34s}{self.reference[0].us_per_step:14.1f}"
                f"{self.reference[1].us_per_step:16.1f}"]),
            f"{'Pinocchio floor from Python':34s}{f.python_continuous:14.1f}{f.python_sampled:16.1f}",
            f"{'  gap to it':34s}{c.us_per_step / f.python_continuous:13.2f}x"
            f"{s.us_per_step / f.python_sampled:15.2f}x",
            f"{'Pinocchio floor in C++':34s}{f.continuous:14.1f}{f.sampled:16.1f}",
            f"{'  gap to it (floor_ratio_*)':34s}{self.floor_ratio_continuous:13.2f}x"
            f"{self.floor_ratio_sampled:15.2f}x   (median of rounds: each walk beside its floor)",
            f"{'MuJoCo RK4 PD loop [us/step]':34s}{m4.us_per_step:14.1f}"
            f"   (its robot {'falls' if m4.fell else 'stays up'}: a joint PD loop does not balance it)",
            f"{'  ratio ours / MuJoCo RK4':34s}{c.us_per_step / m4.us_per_step:13.2f}x"
            f"{s.us_per_step / m4.us_per_step:15.2f}x",
            *([] if self.mujoco_walk is None else [
                f"{'MuJoCo, our controller [us/step]':34s}{self.mujoco_walk.us_per_step:14.1f}"
                f"   ({self.mujoco_walk.timestep * 1e3:g} ms steps, {self.mujoco_walk.rtf:.1f}x real time, "
                f"{self.mujoco_walk.status})"]),
            f"{'MuJoCo Euler PD loop [us/step]':34s}{me.us_per_step:14.1f}",
            f"{'  ratio ours / MuJoCo Euler':34s}{c.us_per_step / me.us_per_step:13.2f}x"
            f"{s.us_per_step / me.us_per_step:15.2f}x",
            "",
            f"Pinocchio per call from Python [us]: crba {f.crba:.2f}, nonLinearEffects {f.nonlinear_effects:.2f} "
            f"(9 dof), aba {f.aba:.2f} (6 dof), updateFramePlacement {f.frame_placement:.2f}",
            f"Pinocchio per call in C++ [us]: crba {f.native_crba:.2f}, nonLinearEffects "
            f"{f.native_nonlinear_effects:.2f}, aba {f.native_aba:.2f}, updateFramePlacement "
            f"{f.native_frame_placement:.2f}",
            f"analytic return map: {self.return_map_ms:.2f} ms per gait",
            f"gait design (step {design.TIMING_STEP_LENGTH_M} m, multi-start on every core): {design_s}",
            f"full-order Poincare map (one step from the impact state): {self.poincare_step_ms:.1f} ms",
            "flat impact at the touchdown (warm): " + (
                "skipped" if self.impact_native_us is None else
                f"{self.impact_native_us:.1f} us in one extension call (impact.native_impact), "
                f"{self.impact_python_us:.1f} us in Python (impact.impact)"),
            "pushes (one at mid-step of steps " + ", ".join(map(str, PUSH_STEPS)) + "): " + (
                "skipped" if self.pushes is None else
                f"{self.pushes.pushed.us_per_step:.2f} against {self.pushes.undisturbed.us_per_step:.2f} us per "
                f"control step undisturbed, {self.pushes.push_ms:.2f} ms a push ({self.pushes.pushed.status})"),
            "walks on threads (simulate_many, batch_speedup_2): " + (
                "skipped" if self.batch is None else
                f"{self.batch.walks} walks of {self.batch.steps} steps in {self.batch.wall_1:.3f} s on 1 thread, "
                f"{self.batch.wall_n:.3f} s on {self.batch.threads} ({self.batch.speedup:.2f}x); on "
                f"{self.batch.threads} the walks' CPU time {self.batch.cpu_ratio:.3f}x that on 1 (batch_cpu_ratio_2), "
                f"the threads busy {self.batch.occupancy:.1%} of the wall (batch_occupancy_2)"),
            "robustness cases (10-step walks) per second: " + (
                "skipped" if self.cases_per_s_1 is None else
                f"{self.cases_per_s_1:.2f} on 1 worker, {self.cases_per_s_2:.2f} on 2 "
                f"({self.cases_per_s_2 / self.cases_per_s_1:.2f}x), {self.cases_per_s_threads_2:.2f} on 2 threads "
                f"(--threads)"),
        ]
        return "\n".join(rows)


def machine() -> Machine:
    """Platform, CPU model (from /proc/cpuinfo when there is one) and thread settings."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return Machine(platform=platform.platform(), processor=platform.machine(), cpu_model=cpu,
                   logical_cpus=os.cpu_count() or 0, python=platform.python_version(),
                   omp_num_threads=os.environ.get("OMP_NUM_THREADS"))


def versions() -> dict[str, str]:
    """Versions of the libraries on the timed paths."""
    out = {"python": platform.python_version()}
    for dist in ("pin", "numpy", "scipy", "mujoco", "zmp_pathfollow"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _median_call_us(fn: Callable[[], object], repeats: int, calls: int = _MICRO_CALLS) -> float:
    """Median over `repeats` samples of the mean cost of one call [µs]."""
    return statistics.median(timeit.repeat(fn, number=calls, repeat=max(repeats, 3))) / calls * 1e6


def _median_wall(fn: Callable[[], object], repeats: int) -> tuple[float, tuple[float, ...], object]:
    samples, last = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        last = fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples), tuple(samples), last


def _simulated_time(result: SimulationResult) -> float:
    return result.log.t[-1]


def _walk(plant: Biped, controller: Controller, gait: Gait, sdot: float, control_rate: float | None, steps: int,
          route: str = "native", native_loop: bool = True, pushes: tuple[Push, ...] = ()
          ) -> Callable[[], SimulationResult]:
    """One benchmark walk from the orbit (default logging: every grid sample), to be timed."""
    init = initial_state_on_path(gait, sdot=sdot)
    settings = SimulationSettings(dt=DT, control_rate=control_rate, route=route, native_loop=native_loop,
                                  pushes=pushes)
    return lambda: simulate(plant, controller, init, steps=steps, settings=settings)


def _walk_timing(samples: tuple[float, ...], result: SimulationResult, control_rate: float | None,
                 route: str = "native") -> WalkTiming:
    """The `WalkTiming` of wall samples [s] of one walk, `result` one of its runs."""
    wall, sim_t = statistics.median(samples), _simulated_time(result)
    mode = "continuous" if control_rate is None else f"sampled {control_rate:g} Hz"
    return WalkTiming(mode=mode if route == "native" else f"{mode}, {route} route",
                      status=result.status, steps=len(result.steps), simulated_time=sim_t, wall_time=wall,
                      us_per_step=wall / (sim_t / DT) * 1e6, real_time_factor=sim_t / wall, samples=samples)


def walk_timing(plant: Biped, controller: Controller, gait: Gait, sdot: float, control_rate: float | None,
                repeats: int, steps: int = WALK_STEPS, route: str = "native", native_loop: bool = True) -> WalkTiming:
    """Median wall time of `simulate` over `repeats` walks (default logging: every grid sample)."""
    _, samples, result = _median_wall(_walk(plant, controller, gait, sdot, control_rate, steps, route, native_loop),
                                      repeats)
    return _walk_timing(samples, result, control_rate, route)


def walks_beside_floor(plant: Biped, controller: Controller, gait: Gait, sdot: float, repeats: int,
                       steps: int = WALK_STEPS, side: str = "left"
                       ) -> tuple[WalkTiming, WalkTiming, tuple[dict[str, float], ...]]:
    """The continuous walk, the sampled-data walk and the extension's own timings of the Pinocchio calls
    (`Stepper.time_calls`), back to back in each of `repeats` rounds (at least 3): the two walks'
    `WalkTiming`s and each round's per-call timings [µs], so that each round's floor ratio compares
    a walk with the floor timed within a fraction of a second of it (`BenchResult.floor_ratio_*`)."""
    walks = {rate: _walk(plant, controller, gait, sdot, rate, steps) for rate in (None, CONTROL_RATE)}
    stepper, x = NativeIntegrator(plant, controller).stepper, _mid_step(gait)
    samples: dict[float | None, list[float]] = {rate: [] for rate in walks}
    results: dict[float | None, SimulationResult] = {}
    rounds = []
    for _ in range(max(repeats, 3)):
        for rate, walk in walks.items():
            t0 = time.perf_counter()
            results[rate] = walk()
            samples[rate].append(time.perf_counter() - t0)
        rounds.append(stepper.time_calls(SIDES.index(side), x, 20000))
    cont, samp = (_walk_timing(tuple(samples[rate]), results[rate], rate) for rate in walks)
    return cont, samp, tuple(rounds)


def _mid_step(gait: Gait) -> np.ndarray:
    """A native state in mid-step (s = 0.5) moving along the path, with a 2 mrad error in every joint."""
    qd, dqd, _ = gait.path(0.5)
    return native.native_state(qd + 0.002, dqd * 1.2, 0.5, 1.2)


def pinocchio_floor(plant: Biped, controller: Controller, gait: Gait, repeats: int, side: str = "left",
                    rounds: Sequence[dict[str, float]] = ()) -> Floor:
    """Each Pinocchio call of one native-route step timed alone at a mid-step state, from Python on the
    Python models and from C++ inside the extension (`Stepper.time_calls`; `rounds`, if given, are such
    timings already made, `walks_beside_floor`), and their sums (`Floor`): medians, and the C++ sums of
    each round."""
    st = controller.biped.stance_model(side)
    x = _mid_step(gait)
    q9, v9, y, dy = x[:9], x[9:18], x[native.Y0:native.Y0 + 6], x[native.DY0:native.DY0 + 6]
    tau = np.zeros(6)
    m, d = st.model, st.data
    wm, wd, fid = st.welded, st.welded_data, st.swing_sole_id
    crba = _median_call_us(lambda: pin.crba(m, d, q9), repeats)
    nle = _median_call_us(lambda: pin.nonLinearEffects(m, d, q9, v9), repeats)
    aba = _median_call_us(lambda: pin.aba(wm, wd, y, dy, tau), repeats)
    ufp = _median_call_us(lambda: pin.updateFramePlacement(m, d, fid), repeats)
    rounds = rounds or _native_call_rounds(plant, controller, x, repeats, side)
    inside = _median_calls(rounds)
    sums = [Floor.sums(r["crba"], r["nonlinear_effects"], r["aba"], r["frame_placement"]) for r in rounds]
    return Floor(crba=crba, nonlinear_effects=nle, aba=aba, frame_placement=ufp, native_crba=inside["crba"],
                 native_nonlinear_effects=inside["nonlinear_effects"], native_aba=inside["aba"],
                 native_frame_placement=inside["frame_placement"],
                 rounds_continuous=tuple(c for c, _ in sums), rounds_sampled=tuple(s for _, s in sums))


def _native_call_rounds(plant: Biped, controller: Controller, x: np.ndarray, repeats: int, side: str
                        ) -> list[dict[str, float]]:
    """`repeats` (at least 3) rounds of the extension's own per-call timings [µs] (`Stepper.time_calls`)."""
    stepper = NativeIntegrator(plant, controller).stepper
    return [stepper.time_calls(SIDES.index(side), x, 20000) for _ in range(max(repeats, 3))]


def _native_calls(plant: Biped, controller: Controller, x: np.ndarray, repeats: int, side: str) -> dict[str, float]:
    """Median over `repeats` of the extension's own per-call timings [µs] (`Stepper.time_calls`)."""
    return _median_calls(_native_call_rounds(plant, controller, x, repeats, side))


def _median_calls(rounds: Sequence[dict[str, float]]) -> dict[str, float]:
    return {key: statistics.median(r[key] for r in rounds) for key in rounds[0]}


def native_loop_us(plant: Biped, controller: Controller, gait: Gait, sdot: float, sampled: bool,
                   repeats: int) -> float:
    """Median cost of one grid sample of the extension's single-support loop [µs] (`Breakdown`): one
    `Loop.run` from the orbit's post-impact state over the step, up to its touchdown, per sample."""
    init = initial_state_on_path(gait, sdot=sdot)
    settings = SimulationSettings(dt=DT, control_rate=CONTROL_RATE if sampled else None, route="native")
    s_r = gait.foot_rotation.start if gait.foot_rotation is not None else math.inf

    def one() -> float:
        run = Run.create(plant, controller, settings)
        loop = run.prepare_loop(0.0, init.stance_x)
        x = run.integrator.enter(init.q, init.dq, init.s, init.ds)
        t0 = time.perf_counter()
        run.run_native(loop, init.side, x, 0, None, False, -math.inf, -math.inf, [], [], next_push=math.inf,
                       rotating=False, s_r=s_r, tippable=False)
        return (time.perf_counter() - t0) / run.native_samples * 1e6

    one()
    return statistics.median(one() for _ in range(max(repeats, 3)))


def breakdown(plant: Biped, controller: Controller, gait: Gait, sdot: float, measured: WalkTiming, sampled: bool,
              repeats: int, steps: int, side: str = "left") -> Breakdown:
    """Parts of one native-route step (module docstring)."""
    inside = _native_calls(plant, controller, _mid_step(gait), repeats, side)
    # continuous: the law at all 4 stages, whose commanded ÿ the plant takes (`exact_cancellation`: no
    # solve); sampled: the law and the plant's Cholesky solve at the sample, ABA at the 3 inner stages
    ctrl = (1 if sampled else 4) * inside["control_law"]
    dyn = inside["cholesky_solve"] + 3 * inside["aba"] if sampled else 0.0
    per_sample = walk_timing(plant, controller, gait, sdot, CONTROL_RATE if sampled else None, repeats, steps,
                             native_loop=False)
    return Breakdown(controller=ctrl, dynamics=dyn, native_loop=native_loop_us(plant, controller, gait, sdot, sampled,
                                                                               repeats),
                     measured=measured.us_per_step, per_sample=per_sample.us_per_step)


def batch_timing(plant: Biped, controller: Controller, gait: Gait, sdot: float, repeats: int,
                 steps: int = WALK_STEPS, walks: int = BATCH_WALKS, threads: int = BATCH_THREADS) -> BatchTiming:
    """`simulate_many` of `walks` walks from the orbit (ṡ⁺ 1 % apart) on 1 thread and on `threads`,
    back to back in each of `repeats` rounds (at least 3; the order alternating): median walls, and
    every round's wall and CPU time (`BatchTiming`; module docstring)."""
    starts = [initial_state_on_path(gait, sdot=sdot * (1.0 + 0.01 * i)) for i in range(walks)]
    settings = SimulationSettings(dt=DT)
    simulate_many(plant, controller, starts, steps=steps, settings=settings, threads=threads)  # warm-up
    samples: dict[int, list[float]] = {1: [], threads: []}
    cpu: dict[int, list[float]] = {1: [], threads: []}
    for r in range(max(repeats, 3)):
        for n in ((1, threads) if r % 2 == 0 else (threads, 1)):
            c0, t0 = time.process_time(), time.perf_counter()
            simulate_many(plant, controller, starts, steps=steps, settings=settings, threads=n)
            samples[n].append(time.perf_counter() - t0)
            cpu[n].append(time.process_time() - c0)
    return BatchTiming(walks=walks, steps=steps, threads=threads, wall_1=statistics.median(samples[1]),
                       wall_n=statistics.median(samples[threads]), samples_1=tuple(samples[1]),
                       samples_n=tuple(samples[threads]), cpu_1=tuple(cpu[1]), cpu_n=tuple(cpu[threads]))


def return_map_ms(biped: Biped, gait: Gait, repeats: int) -> float:
    """Median time of one `analysis.return_map` of the gait [ms]."""
    analysis.return_map(biped, gait)
    calls = 20
    return statistics.median(timeit.repeat(lambda: analysis.return_map(biped, gait), number=calls,
                                           repeat=max(repeats, 3))) / calls * 1e3


def design_seconds(biped: Biped, repeats: int) -> tuple[float, float, str]:
    """Median wall times [s] of the designer's two benchmark requests (`design.time_designs`: the
    default step length and `--speed`), and whether both designs hold every constraint."""
    runs = [design.time_designs(biped) for _ in range(repeats)]
    ok = all(r.design_feasible and r.speed_design_feasible for r in runs)
    return (statistics.median(r.design_s for r in runs), statistics.median(r.speed_design_s for r in runs),
            "feasible" if ok else "infeasible")


def impact_us(plant: Biped, controller: Controller, gait: Gait, sdot: float, repeats: int) -> tuple[float, float]:
    """Median cost of one flat impact [µs], warm, at the touchdown of a step from the orbit: in one
    extension call (`impact.native_impact`) and in Python (`impact.impact`)."""
    log = simulate(plant, controller, initial_state_on_path(gait, sdot=sdot), steps=1, dt=DT).log
    side, q, dq, x = SIDES[int(log.stance_side[-1])], log.q[-1], log.dq[-1], float(log.stance_x[-1])
    return tuple(_median_call_us(lambda f=f: f(plant, side, q, dq, x, gait=gait), repeats, calls=500)
                 for f in (impact.native_impact, impact.impact))


def pushes(steps: int) -> tuple[Push, ...]:
    """The pushed walk's pushes (`push_timing`): `PUSH_IMPULSE` at s = 0.5 of each step of `PUSH_STEPS`
    that a walk of `steps` steps has."""
    return tuple(Push(k, 0.5, PUSH_IMPULSE) for k in PUSH_STEPS if k < steps)


def push_timing(plant: Biped, controller: Controller, gait: Gait, sdot: float, repeats: int,
                steps: int = WALK_STEPS) -> PushTiming:
    """The continuous benchmark walk with `pushes(steps)` (each stops the native loop: Python locates and
    applies it) and undisturbed, in turn over `repeats` rounds (at least 3), and what a push costs
    (`PushTiming`)."""
    kicks = pushes(steps)
    walks = (_walk(plant, controller, gait, sdot, None, steps, pushes=kicks), _walk(plant, controller, gait, sdot,
                                                                                    None, steps))
    samples: tuple[list[float], list[float]] = ([], [])
    results = [None, None]
    for _ in range(max(repeats, 3)):
        for i, walk in enumerate(walks):
            t0 = time.perf_counter()
            results[i] = walk()
            samples[i].append(time.perf_counter() - t0)
    pushed, undisturbed = (_walk_timing(tuple(w), r, None) for w, r in zip(samples, results, strict=True))
    per_sample = [w / len(results[1].log) for w in samples[1]]  # a row per grid sample and touchdown, both
    cost = statistics.median((w - len(results[0].log) * c) / len(kicks) for w, c in zip(samples[0], per_sample,
                                                                                         strict=True))
    return PushTiming(pushed=pushed, undisturbed=undisturbed, pushes=len(kicks), push_ms=cost * 1e3)


def poincare_step_ms(plant: Biped, controller: Controller, orbit: analysis.OrbitAnalysis, repeats: int) -> float:
    """Median time of one full-order Poincaré map evaluation, `poincare.step_map` from the analytic
    orbit's post-impact point to the next impact [ms]."""
    z = poincare.orbit_point(controller, orbit)
    settings = SimulationSettings(dt=DT)
    wall, _, _ = _median_wall(lambda: poincare.step_map(plant, controller, z, settings=settings), max(repeats, 3))
    return wall * 1e3


def run_benchmark(repeats: int = 5, gait_path: str | Path = DEFAULT_GAIT, design_repeats: int = 1,
                  with_design: bool = True, steps: int = WALK_STEPS, with_reference: bool = False,
                  progress: Callable[[str], None] | None = None, with_throughput: bool = True,
                  paired_rounds: int = PAIRED_ROUNDS) -> BenchResult:
    """Measure every timing of the module docstring in one process; `with_reference` also times the
    role-ordered numpy route (`simulate(..., route="reference")`), about 10 times slower;
    `with_throughput` the robustness studies' cases per second on 1 and 2 worker processes and 2 threads
    (`robustness.throughput`: pools of spawned processes, a few seconds); the walks beside their floor
    and the batches in `max(repeats, paired_rounds)` rounds."""
    if repeats < 1:
        raise OptionError(f"must be >= 1, got {repeats}", option="repeats", value=repeats)
    if design_repeats < 1:
        raise OptionError(f"must be >= 1, got {design_repeats}", option="design_repeats", value=design_repeats)
    if steps < 1:
        raise OptionError(f"must be >= 1, got {steps}", option="steps", value=steps)
    if paired_rounds < 1:
        raise OptionError(f"must be >= 1, got {paired_rounds}", option="paired_rounds", value=paired_rounds)
    say = progress or (lambda _msg: None)
    plant = Biped()
    gait = load_gait(gait_path, robot=plant.description)
    controller = Controller(Biped(), gait)
    orbit = analysis.analyse(plant, gait)
    if not (orbit.exists and orbit.stable):
        # the walks start on the periodic orbit: without one there is nothing to time
        failed = ", ".join(c.name for c in orbit.failed) or "none"
        raise GaitError(f"the gait has no stable periodic orbit to benchmark on (failed: {failed})",
                        path=gait.source)
    peer.require_mujoco()  # after the inputs' checks: a bad input is named as such with or without MuJoCo
    native.require()  # the benchmark times the native route
    sdot = orbit.sdot_after_impact
    warm = initial_state_on_path(gait, sdot=sdot)
    for _ in range(WARM_UP_WALKS):  # first calls (imports, caches, first-use costs) before any timing
        for rate in (None, CONTROL_RATE):
            simulate(plant, controller, warm, steps=steps, dt=DT, control_rate=rate)
    say("walks and their floor")
    cont, samp, rounds = walks_beside_floor(plant, controller, gait, sdot, max(repeats, paired_rounds), steps)
    say("breakdown and floor")
    bc = breakdown(plant, controller, gait, sdot, cont, False, repeats, steps)
    bs = breakdown(plant, controller, gait, sdot, samp, True, repeats, steps)
    say("walks on 1 and 2 threads")
    batch = batch_timing(plant, controller, gait, sdot, max(repeats, paired_rounds), steps)
    floor = pinocchio_floor(plant, controller, gait, repeats, rounds=rounds)
    say("MuJoCo")
    duration = cont.simulated_time / max(cont.steps, 1)
    m4 = median_peer(gait, duration, steps, "RK4", repeats)
    me = median_peer(gait, duration, steps, "Euler", repeats)
    mj_walk = mujoco_engine.mujoco_walk_timing(gait, steps=steps, repeats=repeats)
    say("return map and Poincaré step")
    rmap = return_map_ms(plant, gait, repeats)
    pstep = poincare_step_ms(plant, controller, orbit, repeats)
    say("impact and pushes")
    imp_native, imp_python = impact_us(plant, controller, gait, sdot, repeats)
    pushed = push_timing(plant, controller, gait, sdot, repeats, steps) if steps > max(PUSH_STEPS) else None
    reference = None
    if with_reference:
        say("reference route")
        reference = (walk_timing(plant, controller, gait, sdot, None, repeats, steps, "reference"),
                     walk_timing(plant, controller, gait, sdot, CONTROL_RATE, repeats, steps, "reference"))
    design_s, speed_design_s, design_status = None, None, "skipped"
    if with_design:
        say("gait design")
        design_s, speed_design_s, design_status = design_seconds(plant, design_repeats)
    cases = (None, None, None)
    if with_throughput:
        say("robustness cases on 1 and 2 workers, and on 2 threads")
        cases = (robustness.throughput(1), robustness.throughput(2), robustness.throughput(2, threads=True))
    return BenchResult(machine=machine(), versions=versions(), repeats=repeats, continuous=cont, sampled=samp,
                       breakdown_continuous=bc, breakdown_sampled=bs, floor=floor, mujoco_rk4=m4,
                       mujoco_euler=me, return_map_ms=rmap, design_s=design_s, design_status=design_status,
                       speed_design_s=speed_design_s,
                       poincare_step_ms=pstep, reference=reference, cases_per_s_1=cases[0], cases_per_s_2=cases[1],
                       cases_per_s_threads_2=cases[2],
                       mujoco_walk=mj_walk, batch=batch, impact_native_us=imp_native, impact_python_us=imp_python,
                       pushes=pushed)


def median_peer(gait: Gait, step_duration: float, steps: int, integrator: str, repeats: int) -> peer.PeerTiming:
    """The MuJoCo PD loop's median run over `repeats` (µs per step)."""
    runs = sorted((peer.mujoco_pd_walk(gait, step_duration, steps=steps, dt=DT, integrator=integrator)
                   for _ in range(repeats)), key=lambda r: r.us_per_step)
    return runs[len(runs) // 2]


def write_json(result: BenchResult, path: str | Path) -> None:
    """Write `BenchResult.to_json` to a file; `OptionError` naming it if it cannot be written."""
    try:
        Path(path).write_text(json.dumps(result.to_json(), indent=2) + "\n")
    except OSError as exc:
        raise OptionError(f"cannot write {path} ({exc.strerror})", option="json", value=str(path)) from None
