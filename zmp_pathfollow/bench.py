"""Benchmark: the walking simulation, its Pinocchio floor, MuJoCo's PD loop and the analysis, in one run.

Every figure is a median over `repeats` runs measured with `time.perf_counter` on the default gait,
started on its analytic periodic orbit (`analysis.analyse`), 10 steps at dt = 1 ms (RK4):

- walk: wall time of `simulate` (continuous controller, and sampled-data at 1 kHz), µs per control
  step = wall / (simulated time / dt), real-time factor = simulated time / wall;
- breakdown: each part of one native-route step timed alone on a mid-step state (controller, plant
  dynamics, RK4 combinations, event handling = the grid sample's wrench, swing sole and checks,
  logging), times its count per step; the rest of the measured step is the Python loop around them;
- bare loop: a straight-line Python loop making only the calls one step needs (Pinocchio and the
  compiled kernels, no checks or logging): what the simulator's bookkeeping costs on top of it;
- floor: the Pinocchio calls one step needs (crba + nonLinearEffects per controller evaluation, ABA
  per plant evaluation, RNEA + forward kinematics + frame placement per grid sample), each timed alone
  and summed: what a Python loop around Pinocchio cannot beat;
- optionally (`with_reference`) the role-ordered numpy route, `simulate(..., route="reference")`;
- peer: MuJoCo stepping the same URDF at 1 kHz under a Python PD loop (`peer.mujoco_pd_walk`), RK4
  (like for like: `mujoco_ratio`) and its default Euler; ratio = our cost per simulated second over
  MuJoCo's (both at 1 kHz, so the ratio of µs per step);
- analysis: the analytic return map of the gait (ms), a full gait design (the default gait's own
  request, s) and one full-order Poincaré map evaluation (one simulated step from the post-impact
  state to the next impact, log thinned to the touchdown row, ms).

JIT compilation of the native kernels (numba) happens in a warm-up walk before any timing.
"""
from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import statistics
import time
import timeit
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import analysis, design, kernels, peer
from .controller import Controller
from .errors import GaitError, OptionError
from .gait import DEFAULT_GAIT, Gait, load_gait
from .model import Biped, StanceModel
from .simulate import SimulationResult, _NativeRun, initial_state_on_path, simulate

#: Simulated steps of each benchmark walk.
WALK_STEPS = 10
#: Integration step of every walk [s] (1 kHz).
DT = 1e-3
#: Sampled-data control rate [Hz].
CONTROL_RATE = 1000.0
#: The default gait's design request (its record, `data/default_gait.md`): step length [m], ZMP travel [m].
DESIGN_STEP_LENGTH = 0.4
DESIGN_ZMP_TRAVEL = 0.12
#: Calls per timing sample of a micro-benchmark.
_MICRO_CALLS = 2000
#: Log thinning of the Poincaré map evaluation: only the first sample and the touchdown are logged.
_POINCARE_LOG_EVERY = 10 ** 9


@dataclass(frozen=True)
class Machine:
    """Where the figures were measured."""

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
    """Cost of one native-route control step [µs] by part (count per step x per-call median).

    `bare_loop`: a straight-line Python loop making only the calls one step needs (the Pinocchio calls
    and the compiled kernels, no checks, statistics, logging or touchdown search): the best a Python
    loop around these calls does; `measured` minus it is the hybrid simulator's bookkeeping.
    """

    controller: float
    dynamics: float
    integration: float
    event_handling: float
    logging: float
    measured: float
    bare_loop: float

    @property
    def loop(self) -> float:
        """The rest of the measured step: the Python loop around the parts (calls, branches, tuples)."""
        return self.measured - (self.controller + self.dynamics + self.integration + self.event_handling
                                + self.logging)


@dataclass(frozen=True)
class Floor:
    """The Pinocchio calls of one step timed alone [µs]: per call, and summed per mode."""

    crba: float
    nonlinear_effects: float
    aba: float
    rnea: float
    forward_kinematics: float
    frame_placement: float
    continuous: float
    sampled: float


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
    jit_warmup_s: float
    reference: tuple[WalkTiming, WalkTiming] | None = None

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
            "pinocchio_floor_us_per_step": self.floor.continuous,
            "pinocchio_floor_us_per_step_sampled": self.floor.sampled,
            "mujoco_us_per_step": self.mujoco_rk4.us_per_step,
            "mujoco_ratio": self.mujoco_ratio,
            "mujoco_euler_us_per_step": self.mujoco_euler.us_per_step,
            "mujoco_euler_ratio": self.continuous.us_per_step / self.mujoco_euler.us_per_step,
            "return_map_ms": self.return_map_ms,
            "design_s": self.design_s,
            "design_status": self.design_status,
            "poincare_step_ms": self.poincare_step_ms,
            "jit_warmup_s": self.jit_warmup_s,
            "machine": asdict(self.machine),
            "versions": self.versions,
            "repeats": self.repeats,
            "walk": {mode: {**asdict(w), "best_real_time_factor": w.best_real_time_factor}
                     for mode, w in (("continuous", self.continuous), ("sampled", self.sampled))},
            "breakdown_us": {
                mode: {**asdict(b), "loop": b.loop}
                for mode, b in (("continuous", self.breakdown_continuous), ("sampled", self.breakdown_sampled))},
            "floor_us": asdict(self.floor),
            "reference_route": None if self.reference is None else {
                "continuous": asdict(self.reference[0]), "sampled": asdict(self.reference[1])},
            "mujoco": {name: {**asdict(p), "fell": p.fell}
                       for name, p in (("rk4", self.mujoco_rk4), ("euler", self.mujoco_euler))},
        }

    def table(self) -> str:
        """The figures as a plain-text table."""
        c, s, f = self.continuous, self.sampled, self.floor
        bc, bs = self.breakdown_continuous, self.breakdown_sampled
        m4, me = self.mujoco_rk4, self.mujoco_euler
        design_s = "skipped" if self.design_s is None else f"{self.design_s:.1f} s ({self.design_status})"
        rows = [
            f"machine: {self.machine.cpu_model} ({self.machine.logical_cpus} logical CPUs), "
            f"{self.machine.platform}, OMP_NUM_THREADS={self.machine.omp_num_threads}",
            "versions: " + ", ".join(f"{k} {v}" for k, v in self.versions.items()),
            f"medians over {self.repeats} runs; {WALK_STEPS} steps of the default gait at dt = {DT * 1e3:g} ms RK4; "
            f"numba JIT warm-up {self.jit_warmup_s:.2f} s excluded",
            "",
            f"{'':34s}{'continuous':>14s}{'sampled 1 kHz':>16s}",
            f"{'wall time [s]':34s}{c.wall_time:14.3f}{s.wall_time:16.3f}",
            f"{'us per control step':34s}{c.us_per_step:14.1f}{s.us_per_step:16.1f}",
            f"{'real-time factor':34s}{c.real_time_factor:14.1f}{s.real_time_factor:16.1f}",
            f"{'  (fastest run)':34s}{c.best_real_time_factor:14.1f}{s.best_real_time_factor:16.1f}",
            f"{'  controller [us/step]':34s}{bc.controller:14.1f}{bs.controller:16.1f}",
            f"{'  plant dynamics (ABA)':34s}{bc.dynamics:14.1f}{bs.dynamics:16.1f}",
            f"{'  integration (RK4 glue)':34s}{bc.integration:14.1f}{bs.integration:16.1f}",
            f"{'  event handling (wrench, sole)':34s}{bc.event_handling:14.1f}{bs.event_handling:16.1f}",
            f"{'  logging':34s}{bc.logging:14.1f}{bs.logging:16.1f}",
            f"{'  Python loop (rest)':34s}{bc.loop:14.1f}{bs.loop:16.1f}",
            f"{'bare Python loop, same calls':34s}{bc.bare_loop:14.1f}{bs.bare_loop:16.1f}",
            *([] if self.reference is None else [
                f"{'reference route [us/step]':34s}{self.reference[0].us_per_step:14.1f}"
                f"{self.reference[1].us_per_step:16.1f}"]),
            f"{'Pinocchio floor [us/step]':34s}{f.continuous:14.1f}{f.sampled:16.1f}",
            f"{'gap to the floor':34s}{c.us_per_step / f.continuous:13.2f}x{s.us_per_step / f.sampled:15.2f}x",
            f"{'MuJoCo RK4 PD loop [us/step]':34s}{m4.us_per_step:14.1f}"
            f"   (its robot {'falls' if m4.fell else 'stays up'}: a joint PD loop does not balance it)",
            f"{'  ratio ours / MuJoCo RK4':34s}{c.us_per_step / m4.us_per_step:13.2f}x"
            f"{s.us_per_step / m4.us_per_step:15.2f}x",
            f"{'MuJoCo Euler PD loop [us/step]':34s}{me.us_per_step:14.1f}",
            f"{'  ratio ours / MuJoCo Euler':34s}{c.us_per_step / me.us_per_step:13.2f}x"
            f"{s.us_per_step / me.us_per_step:15.2f}x",
            "",
            f"Pinocchio per call [us]: crba {f.crba:.2f}, nonLinearEffects {f.nonlinear_effects:.2f} (9 dof), "
            f"aba {f.aba:.2f} (6 dof), rnea {f.rnea:.2f}, forwardKinematics {f.forward_kinematics:.2f}, "
            f"updateFramePlacement {f.frame_placement:.2f}",
            f"analytic return map: {self.return_map_ms:.2f} ms per gait",
            f"gait design (step {DESIGN_STEP_LENGTH} m, ZMP travel {DESIGN_ZMP_TRAVEL} m): {design_s}",
            f"full-order Poincare map (one step from the impact state): {self.poincare_step_ms:.1f} ms",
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
    for dist in ("pin", "numpy", "scipy", "numba", "mujoco", "zmp_pathfollow"):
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


def walk_timing(plant: Biped, controller: Controller, gait: Gait, sdot: float, control_rate: float | None,
                repeats: int, steps: int = WALK_STEPS, route: str = "native") -> WalkTiming:
    """Median wall time of `simulate` over `repeats` walks (default logging: every grid sample)."""
    init = initial_state_on_path(gait, sdot=sdot)
    wall, samples, result = _median_wall(
        lambda: simulate(plant, controller, init, steps=steps, dt=DT, control_rate=control_rate, route=route),
        repeats)
    sim_t = _simulated_time(result)
    mode = "continuous" if control_rate is None else f"sampled {control_rate:g} Hz"
    return WalkTiming(mode=mode if route == "native" else f"{mode}, {route} route",
                      status=result.status, steps=len(result.steps), simulated_time=sim_t, wall_time=wall,
                      us_per_step=wall / (sim_t / DT) * 1e6, real_time_factor=sim_t / wall, samples=samples)


def pinocchio_floor(plant: Biped, controller: Controller, gait: Gait, repeats: int, side: str = "left") -> Floor:
    """Each Pinocchio call of one step timed alone at a mid-step state, and their sums per step.

    Continuous: 4 x (crba + nonLinearEffects) on the controller's model and 4 ABA on the plant's, plus
    one RNEA (ground wrench), forward kinematics and frame placement (swing sole) per grid sample.
    Sampled-data at the integration rate: one controller evaluation per step instead of four.
    """
    c_st, p_st = controller.biped.stance_model(side), plant.stance_model(side)
    qd, dqd, ddqd = gait.path(0.5)
    y, dy, ddy = StanceModel.to_native(qd), StanceModel.to_native(dqd), StanceModel.to_native(ddqd)
    q9, v9, a9 = (np.concatenate((np.zeros(3), v)) for v in (y, dy, ddy))
    tau = np.zeros(6)
    m, d = c_st.model, c_st.data
    pm, pd = p_st.model, p_st.data
    wm, wd, fid = p_st.welded, p_st.welded_data, p_st.welded_swing_sole_id
    crba = _median_call_us(lambda: pin.crba(m, d, q9), repeats)
    nle = _median_call_us(lambda: pin.nonLinearEffects(m, d, q9, v9), repeats)
    aba = _median_call_us(lambda: pin.aba(wm, wd, y, dy, tau), repeats)
    rnea = _median_call_us(lambda: pin.rnea(pm, pd, q9, v9, a9), repeats)
    fk = _median_call_us(lambda: pin.forwardKinematics(wm, wd, y), repeats)
    ufp = _median_call_us(lambda: pin.updateFramePlacement(wm, wd, fid), repeats)
    sample = rnea + fk + ufp
    return Floor(crba=crba, nonlinear_effects=nle, aba=aba, rnea=rnea, forward_kinematics=fk,
                 frame_placement=ufp, continuous=4 * (crba + nle + aba) + sample,
                 sampled=(crba + nle) + 4 * aba + sample)


def bare_loop_us(plant: Biped, controller: Controller, gait: Gait, sampled: bool, repeats: int,
                 side: str = "left", steps: int = 500) -> float:
    """Median cost of one step of a straight-line loop with only the calls a step needs [µs] (`Breakdown`).

    From the post-impact state on the path, `steps` RK4 steps at dt: the controller at every stage
    (continuous) or once per step (sampled), ABA at every stage, at each grid sample the RNEA wrench
    and the swing sole's forward kinematics and placement.
    """
    law, stance = controller.native(side), plant.stance_model(side)
    cm, cd, stack, params = law.model, law.data, law.stack, law.params
    wm, wd, pm, pd, fid = stance.welded, stance.welded_data, stance.model, stance.data, stance.welded_swing_sole_id
    crba, nle, aba, rnea = pin.crba, pin.nonLinearEffects, pin.aba, pin.rnea
    fk, ufp = pin.forwardKinematics, pin.updateFramePlacement
    control, stage, deriv, finish, axpy = (kernels.control_law, kernels.derivative_and_stage, kernels.derivative,
                                           kernels.rk4_finish, kernels.axpy)
    qd, dqd, _ = gait.path(0.0)
    xs = np.zeros(kernels.STATE_SIZE)
    q9, v9, y, dy = xs[:9], xs[9:18], xs[3:9], xs[12:18]
    k2, k3, k4 = (np.zeros(kernels.STATE_SIZE) for _ in range(3))
    tau = np.zeros(6)
    h = DT

    def run() -> None:
        x = np.zeros(kernels.STATE_SIZE)
        x[3:9], x[12:18], x[kernels.DS_IDX] = StanceModel.to_native(qd), StanceModel.to_native(dqd), 1.0
        for _ in range(steps):
            xq9, xv9 = x[:9], x[9:18]
            sdd = control(stack, x, crba(cm, cd, xq9), nle(cm, cd, xq9, xv9), params, tau)[0]
            k1 = np.zeros(kernels.STATE_SIZE)
            deriv(x, aba(wm, wd, x[3:9], x[12:18], tau), sdd, k1)
            rnea(pm, pd, xq9, xv9, k1[9:18])[:3].tolist()
            fk(wm, wd, x[3:9])
            ufp(wm, wd, fid).homogeneous
            axpy(x, 0.5 * h, k1, xs)
            if not sampled:
                sdd = control(stack, xs, crba(cm, cd, q9), nle(cm, cd, q9, v9), params, tau)[0]
            stage(xs, aba(wm, wd, y, dy, tau), sdd, k2, x, 0.5 * h, xs)
            if not sampled:
                sdd = control(stack, xs, crba(cm, cd, q9), nle(cm, cd, q9, v9), params, tau)[0]
            stage(xs, aba(wm, wd, y, dy, tau), sdd, k3, x, h, xs)
            if not sampled:
                sdd = control(stack, xs, crba(cm, cd, q9), nle(cm, cd, q9, v9), params, tau)[0]
            deriv(xs, aba(wm, wd, y, dy, tau), sdd, k4)
            out = np.empty(kernels.STATE_SIZE)
            finish(x, h, k1, k2, k3, k4, out)
            x = out

    run()
    return statistics.median(timeit.repeat(run, number=1, repeat=max(repeats, 3))) / steps * 1e6


def breakdown(plant: Biped, controller: Controller, gait: Gait, measured: WalkTiming, sampled: bool,
              repeats: int, side: str = "left") -> Breakdown:
    """Parts of one native-route step, each timed alone at a mid-step state (module docstring)."""
    run = _NativeRun(plant, controller, DT, 1 if sampled else None, 0.7, 3.0, 1, 5e-3, 1e-3, 0.1)
    qd, dqd, _ = gait.path(0.5)
    x = run.enter(side, qd, dqd * 1.2, 0.5, 1.2)
    law = controller.native(side)
    stance = plant.stance_model(side)
    tau = np.zeros(6)
    sddot = law.command(x, tau)
    ddy = stance.native_forward_dynamics(x[3:9], x[12:18], tau)
    k = [np.zeros(kernels.STATE_SIZE) for _ in range(4)]
    xs, out = np.zeros(kernels.STATE_SIZE), np.zeros(kernels.STATE_SIZE)
    ctrl = _median_call_us(lambda: law.command(x, tau), repeats)
    dyn = _median_call_us(lambda: pin.aba(stance.welded, stance.welded_data, x[3:9], x[12:18], tau), repeats)

    def integration() -> None:
        kernels.derivative(x, ddy, sddot, k[0])
        kernels.axpy(x, 0.5e-3, k[0], xs)
        kernels.derivative_and_stage(x, ddy, sddot, k[1], x, 0.5e-3, xs)
        kernels.derivative_and_stage(x, ddy, sddot, k[2], x, 1e-3, xs)
        kernels.derivative(x, ddy, sddot, k[3])
        kernels.rk4_finish(x, 1e-3, k[0], k[1], k[2], k[3], out)

    integ = _median_call_us(integration, repeats)
    l_d = gait.zmp(0.5)

    k1 = np.zeros(kernels.STATE_SIZE)
    kernels.derivative(x, ddy, sddot, k1)

    def events():
        pose, wrench = run.events(side, x, k1, 0.0)
        r_x, r_z = wrench[0], wrench[1]
        zmp = -wrench[2] / r_z
        run.check(pose, 0.5, 1.2, r_x, r_z, zmp, abs(r_x) / r_z, 0.0, run.heel_x, run.toe_x, 1e-3, 1.1)
        return pose, wrench, zmp

    ev = _median_call_us(events, repeats)
    pose, wrench, zmp = events()
    log = run.log

    def record() -> None:
        run.record(side, x, tau, pose, zmp, l_d, wrench, 0.0)

    logging = _median_call_us(record, repeats)
    log.rows.clear()
    n_ctrl = 1 if sampled else 4
    return Breakdown(controller=n_ctrl * ctrl, dynamics=4 * dyn, integration=integ, event_handling=ev,
                     logging=logging, measured=measured.us_per_step,
                     bare_loop=bare_loop_us(plant, controller, gait, sampled, repeats, side))


def return_map_ms(biped: Biped, gait: Gait, repeats: int) -> float:
    """Median time of one `analysis.return_map` of the gait [ms]."""
    analysis.return_map(biped, gait)
    calls = 20
    return statistics.median(timeit.repeat(lambda: analysis.return_map(biped, gait), number=calls,
                                           repeat=max(repeats, 3))) / calls * 1e3


def design_seconds(biped: Biped, repeats: int) -> tuple[float, str]:
    """Median wall time of the default gait's design request [s], and whether every constraint held."""
    settings = design.DesignSettings(zmp_travel_min=DESIGN_ZMP_TRAVEL)
    wall, _, result = _median_wall(
        lambda: design.design_gait(biped, step_length=DESIGN_STEP_LENGTH, settings=settings), repeats)
    return wall, "feasible" if result.feasible else "infeasible"


def poincare_step_ms(plant: Biped, controller: Controller, gait: Gait, sdot: float, repeats: int) -> float:
    """Median time of one full-order Poincaré map evaluation: post-impact state to the next impact [ms]."""
    init = initial_state_on_path(gait, sdot=sdot)
    wall, _, result = _median_wall(
        lambda: simulate(plant, controller, init, steps=1, dt=DT, log_every=_POINCARE_LOG_EVERY), max(repeats, 3))
    if result.status != "walking":
        raise OptionError(f"the Poincaré step failed: {result.failure}", option="gait")
    return wall * 1e3


def run_benchmark(repeats: int = 5, gait_path: str | Path = DEFAULT_GAIT, design_repeats: int = 1,
                  with_design: bool = True, steps: int = WALK_STEPS, with_reference: bool = False,
                  progress: Callable[[str], None] | None = None) -> BenchResult:
    """Measure every figure of the module docstring in one process; `with_reference` also times the
    role-ordered numpy route (`simulate(..., route="reference")`), seven times slower."""
    if repeats < 1:
        raise OptionError(f"must be >= 1, got {repeats}", option="repeats", value=repeats)
    if design_repeats < 1:
        raise OptionError(f"must be >= 1, got {design_repeats}", option="design_repeats", value=design_repeats)
    if steps < 1:
        raise OptionError(f"must be >= 1, got {steps}", option="steps", value=steps)
    say = progress or (lambda _msg: None)
    peer.require_mujoco()
    gait = load_gait(gait_path)
    plant, controller = Biped(), Controller(Biped(), gait)
    orbit = analysis.analyse(plant, gait)
    if not (orbit.exists and orbit.stable):
        # the walks start on the periodic orbit: without one there is nothing to time
        failed = ", ".join(c.name for c in orbit.failed) or "none"
        raise GaitError(f"the gait has no stable periodic orbit to benchmark on (failed: {failed})",
                        path=gait.source)
    sdot = orbit.sdot_after_impact
    t0 = time.perf_counter()
    warm = initial_state_on_path(gait, sdot=sdot)
    simulate(plant, controller, warm, steps=1, dt=DT)  # numba JIT (or its cache) before any timing
    simulate(plant, controller, warm, steps=1, dt=DT, control_rate=CONTROL_RATE)
    jit = time.perf_counter() - t0
    say("walks")
    cont = walk_timing(plant, controller, gait, sdot, None, repeats, steps)
    samp = walk_timing(plant, controller, gait, sdot, CONTROL_RATE, repeats, steps)
    say("breakdown and floor")
    bc = breakdown(plant, controller, gait, cont, False, repeats)
    bs = breakdown(plant, controller, gait, samp, True, repeats)
    floor = pinocchio_floor(plant, controller, gait, repeats)
    say("MuJoCo")
    duration = cont.simulated_time / max(cont.steps, 1)
    m4 = median_peer(gait, duration, steps, "RK4", repeats)
    me = median_peer(gait, duration, steps, "Euler", repeats)
    say("return map and Poincaré step")
    rmap = return_map_ms(plant, gait, repeats)
    pstep = poincare_step_ms(plant, controller, gait, sdot, repeats)
    reference = None
    if with_reference:
        say("reference route")
        reference = (walk_timing(plant, controller, gait, sdot, None, repeats, steps, "reference"),
                     walk_timing(plant, controller, gait, sdot, CONTROL_RATE, repeats, steps, "reference"))
    design_s, design_status = None, "skipped"
    if with_design:
        say("gait design")
        design_s, design_status = design_seconds(plant, design_repeats)
    return BenchResult(machine=machine(), versions=versions(), repeats=repeats, continuous=cont, sampled=samp,
                       breakdown_continuous=bc, breakdown_sampled=bs, floor=floor, mujoco_rk4=m4,
                       mujoco_euler=me, return_map_ms=rmap, design_s=design_s, design_status=design_status,
                       poincare_step_ms=pstep, jit_warmup_s=jit, reference=reference)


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
