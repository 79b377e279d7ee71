"""`simulate_many`: a batch of independent walks on threads is the walks run one by one, to the bit, and
the native loop lets the other threads run while it integrates (it releases the GIL)."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from helpers_gait import ik_gait
from helpers_native import needs_native

from zmp_pathfollow import native
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.disturbance import Push
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import Run, SimulationSettings, initial_state_on_path, simulate, simulate_many

pytestmark = needs_native


def _same(a, b) -> None:
    assert (a.status, a.failure, a.rhs_evaluations, a.saturated_samples) == (
        b.status, b.failure, b.rhs_evaluations, b.saturated_samples)
    for name in a.log.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a.log, name), getattr(b.log, name), err_msg=name)
    assert [r.sdot_after_impact for r in a.steps] == [r.sdot_after_impact for r in b.steps]
    assert [r.max_zmp_error for r in a.steps] == [r.max_zmp_error for r in b.steps]


def test_a_batch_on_two_threads_is_the_walks_one_by_one(tmp_path):
    """Starts, settings (sampled, pushed, failing), plants (one heavier) and controllers (one of the
    rotation gait) differ walk by walk; one controller and one plant object serve several walks at once."""
    from zmp_pathfollow.analysis import analyse
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
    path = tmp_path / "heavy.urdf"
    path.write_text(DEFAULT_URDF.read_text().replace('<mass value="17.0"/>', '<mass value="19.0"/>'))
    gait, rotation = ik_gait(), load_gait(DEFAULT_GAIT.parent / "rotation_gait.json")
    controller, plant, heavy = Controller(Biped(), gait), Biped(), Biped(path)
    starts = [initial_state_on_path(gait, sdot=v, joint_error=e) for v, e in ((1.5, 0.0), (1.4, 0.003), (1.6, -0.002),
                                                                               (0.3, 0.0), (1.5, 0.002))]
    starts.append(initial_state_on_path(rotation, sdot=analyse(Biped(), rotation).sdot_after_impact, joint_error=0.002))
    settings = [SimulationSettings(), SimulationSettings(control_rate=500.0),
                SimulationSettings(pushes=(Push(0, 0.5, (2.0, 0.0)),)), SimulationSettings(),
                SimulationSettings(control_rate=1000.0), SimulationSettings()]
    plants = [plant, heavy, plant, plant, heavy, plant]
    controllers = [controller] * 5 + [Controller(Biped(), rotation)]
    batch = simulate_many(plants, controllers, starts, steps=2, settings=settings, threads=2)
    alone = [simulate(p, c, x, steps=2, settings=s)
             for p, c, x, s in zip(plants, controllers, starts, settings, strict=True)]
    assert [r.status for r in batch] == ["walking", "walking", "walking", "fell", "walking", "walking"]
    assert batch[-1].steps[0].rotation_start_time > 0.0  # the rotation phase ran on its thread
    for a, b in zip(batch, alone, strict=True):
        _same(a, b)


def test_one_value_serves_every_walk_and_wrong_lengths_are_refused():
    gait = ik_gait()
    controller = Controller(Biped(), gait)
    starts = [initial_state_on_path(gait, sdot=1.5), initial_state_on_path(gait, sdot=1.45)]
    one = simulate_many(Biped(), controller, starts, steps=1, settings=SimulationSettings(control_rate=500.0))
    assert len(one) == 2 and one[0].control_rate == one[1].control_rate == 500.0
    with pytest.raises(OptionError, match="sequence of 2") as info:
        simulate_many(Biped(), controller, starts, steps=1, settings=[SimulationSettings()] * 3)
    assert info.value.option == "settings"
    with pytest.raises(OptionError, match="integer >= 1") as info:
        simulate_many(Biped(), controller, starts, steps=1, threads=0)
    assert info.value.option == "threads"


def test_the_native_loop_lets_other_threads_run_while_it_integrates():
    """One `Loop.run` over a whole step at dt = 0.25 ms (about 2700 samples, tens of ms) on a thread: the
    main thread, spinning meanwhile, never waits as long as the call lasts (it would wait the whole call
    if the loop held the GIL)."""
    gait = ik_gait()
    run = Run.create(Biped(), Controller(Biped(), gait), SimulationSettings(dt=2.5e-4), private=True)
    init = initial_state_on_path(gait, sdot=1.5)
    loop, integ = run.loop, run.integrator
    loop.t_start, loop.zmp_start, loop.zmp_slope = 0.0, gait.zmp_start, gait.zmp_slope
    loop.k, loop.armed, loop.hold = 0, False, None
    x = integ.enter(init.q, init.dq, init.s, init.ds)
    run.log.reserve(run.log_rows(1))
    span = {}

    def call() -> None:
        t0 = time.perf_counter()
        loop.run(integ.stepper, 0, x, run.log.table)
        span["call"] = time.perf_counter() - t0

    worker = threading.Thread(target=call)
    stamps = [time.perf_counter()]
    worker.start()
    while worker.is_alive():
        stamps.append(time.perf_counter())
    worker.join()
    assert loop.processed > 2000, loop.processed  # the call ran the step up to its touchdown
    gaps = np.diff(stamps)
    assert gaps.max() < 0.5 * span["call"], (gaps.max(), span["call"])


def test_native_loop_objects_are_the_runs_own_when_private():
    gait = ik_gait()
    controller = Controller(Biped(), gait)
    shared = Run.create(Biped(), controller, SimulationSettings())
    own = Run.create(Biped(), controller, SimulationSettings(), private=True)
    assert shared.integrator.laws()[0] is controller.native("left")
    assert own.integrator.laws()[0] is not controller.native("left")
    assert isinstance(own.loop, type(native.new_loop()))


def test_the_native_loop_refuses_a_log_table_it_cannot_write_into():
    """`Loop.run` writes its rows into the caller's table without the GIL: a table of another type,
    width or layout, a read-only one, a start row outside it, or a loop without its floating map is
    refused with a message naming it."""
    gait = ik_gait()
    run = Run.create(Biped(), Controller(Biped(), gait), SimulationSettings(), private=True)
    loop, integ = run.loop, run.integrator
    init = initial_state_on_path(gait, sdot=1.5)
    x = integ.enter(init.q, init.dq, init.s, init.ds)
    good = np.empty((64, native.LOG_WIDTH))
    read_only = good.copy()
    read_only.setflags(write=False)
    for table in (good.astype(np.float32), np.empty((64, native.LOG_WIDTH - 1)),
                  np.empty((native.LOG_WIDTH, 64)).T, read_only):
        with pytest.raises(ValueError, match="log table"):
            loop.run(integ.stepper, 0, x, table)
    loop.rows = 65
    with pytest.raises(IndexError, match="outside the log table"):
        loop.run(integ.stepper, 0, x, good)
    bare = native.new_loop()
    bare.dt = 1e-3
    with pytest.raises(ValueError, match="set_floating"):
        bare.run(integ.stepper, 0, x, good)
