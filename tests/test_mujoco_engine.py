"""The package's controller walking in MuJoCo (`zmp_pathfollow.mujoco_engine`): the plant against
Pinocchio, the contact wrench by two routes, a short walk within the bounds the module documents,
falls detected with their reason."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco", exc_type=ImportError)

from zmp_pathfollow import simulate as sim  # noqa: E402
from zmp_pathfollow import walk as wk  # noqa: E402
from zmp_pathfollow.analysis import analyse  # noqa: E402
from zmp_pathfollow.controller import Controller  # noqa: E402
from zmp_pathfollow.description import SIDES  # noqa: E402
from zmp_pathfollow.errors import OptionError  # noqa: E402
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait  # noqa: E402
from zmp_pathfollow.model import Biped  # noqa: E402
from zmp_pathfollow.mujoco_engine import (  # noqa: E402
    ENGINE_FAILURE_REASONS,
    ContactSettings,
    EngineSettings,
    MujocoPlant,
    MujocoWalk,
    mujoco_walk,
    mujoco_walk_timing,
)

#: The bounds of issue 14 that a walk in MuJoCo keeps (docs/mujoco.md).
FOOT_PITCH_MAX = 5e-3  # rad
FOOT_SLIP_MAX = 1e-3  # m per step
COP_ERROR_MAX = 2e-3  # m, beyond the touchdown transient
SDOT_RIGID_RTOL = 0.02  # ṡ⁻ against the rigid simulator's from the same start
PENETRATION_MAX = 1e-3  # m


@pytest.fixture(scope="module")
def gait(biped):
    return load_gait(DEFAULT_GAIT, biped.description)


@pytest.fixture(scope="module")
def plant(biped):
    return MujocoPlant(Biped())


@pytest.fixture(scope="module")
def walk_start(biped, gait):
    """The start of `scripts.walk`: the default ṡ off the orbit's and 0.03 rad joint errors."""
    orbit = analyse(biped, gait)
    sdot0 = wk.default_sdot0(biped, gait, orbit, wk.DEFAULT_MU)
    error = wk.initial_joint_error(Controller(Biped(), gait), "left", wk.DEFAULT_INITIAL_ERROR, sdot0)
    return sim.initial_state_on_path(gait, "left", sdot=sdot0, joint_error=error)


def test_mujoco_mass_matrix_and_bias_forces_equal_pinocchio_at_random_states(plant, rng):
    """mj_fullM = crba, qfrc_bias = nonLinearEffects and, at rest, = computeGeneralizedGravity, on the
    floating planar model, in Pinocchio's coordinate order: the URDF's inertias reach MuJoCo untouched
    and no armature is added."""
    m, d = plant.model, plant.data
    pm = plant.biped.model
    pd = pm.createData()
    assert np.all(m.dof_armature == 0.0) and np.all(m.dof_damping == 0.0)
    idx = plant.pin_q_index
    M = np.zeros((m.nv, m.nv))
    for _ in range(20):
        q_f = rng.uniform(-1.0, 1.0, pm.nq)
        q_f[1] += 3.0  # well above the floor: no contact
        v_f = rng.uniform(-3.0, 3.0, pm.nv)
        d.qpos[idx], d.qvel[idx] = q_f, v_f
        mujoco.mj_forward(m, d)
        assert d.ncon == 0
        mujoco.mj_fullM(m, d, M)
        M_pin = pin.crba(pm, pd, q_f)
        np.testing.assert_allclose(M[np.ix_(idx, idx)], M_pin, rtol=0, atol=1e-12 * np.abs(M_pin).max())
        h = pin.nonLinearEffects(pm, pd, q_f, v_f)
        np.testing.assert_allclose(d.qfrc_bias[idx], h, rtol=0, atol=1e-12 * np.abs(h).max())
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        g = pin.computeGeneralizedGravity(pm, pd, q_f)
        np.testing.assert_allclose(d.qfrc_bias[idx], g, rtol=0, atol=1e-12 * np.abs(g).max())


def test_plant_has_sole_boxes_from_the_description_motors_on_the_joints_and_the_urdf_masses(plant):
    m, desc = plant.model, plant.biped.description
    assert m.body_mass.sum() == pytest.approx(plant.biped.mass, rel=1e-15)
    for side in SIDES:
        gid = plant.foot_geom[side]
        assert m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_bodyid[gid] == plant.sole_body[side]
        half, centre = m.geom_size[gid], m.geom_pos[gid]  # in the sole frame
        assert centre[0] - half[0] == pytest.approx(desc.heel_x, abs=1e-15)
        assert centre[0] + half[0] == pytest.approx(desc.toe_x, abs=1e-15)
        assert centre[2] - half[2] == pytest.approx(0.0, abs=1e-15)  # the bottom face is the sole plane
        assert m.geom_friction[gid][0] == plant.contact.mu
        acts = plant.ctrl_index[side]
        assert np.all(m.actuator_trntype[acts] == mujoco.mjtTrn.mjTRN_JOINT)
        assert np.all(m.actuator_gear[acts, 0] == 1.0) and not m.actuator_ctrllimited[acts].any()
        joints = m.actuator_trnid[acts, 0]
        assert [m.joint(j).name for j in joints] == list(desc.joints(side) + desc.joints(
            "right" if side == "left" else "left"))
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_floor_wrenches_equal_the_sum_over_the_contact_list(plant, gait, rng):
    """The feet's wrenches from cfrc_ext equal those summed from mj_contactForce per contact, on a
    robot standing on both feet (s = 0) settling under zero torque."""
    q0, _, _ = gait.path(0.0)
    plant.set_state("left", q0, np.zeros(6))
    plant.data.ctrl[:] = 0.0
    checked = 0
    for _ in range(40):
        mujoco.mj_step(plant.model, plant.data)
        w = plant.floor_wrenches()
        w2 = plant.wrenches_from_contacts()
        np.testing.assert_allclose(w, w2[:2], rtol=0, atol=1e-9 * max(1.0, np.abs(w2).max()))
        checked += int(w[:, 1].min() > 0.0)
    assert checked > 30  # both feet carried weight in most of the samples


@pytest.fixture(scope="module")
def short_walk(gait, walk_start):
    controller = Controller(Biped(), gait)
    result = mujoco_walk(controller, walk_start, steps=4)
    rigid = sim.simulate(Biped(), Controller(Biped(), gait), walk_start, steps=4, dt=5e-4, control_rate=1000.0)
    return result, rigid


def test_short_walk_keeps_the_foot_flat_still_and_the_cop_on_the_zmp_path(short_walk):
    result, rigid = short_walk
    assert result.status == "walking" and len(result.steps) == 4, result.failure
    for st in result.steps:
        assert st.max_foot_pitch < FOOT_PITCH_MAX, st
        assert st.max_foot_slip < FOOT_SLIP_MAX, st
        assert st.max_penetration < PENETRATION_MAX, st
        # the hand-over is over within a few MuJoCo steps: impact, switch, lift-off
        assert 0.0 <= st.impact_time <= st.transient_time < 0.02, st
    # every step after the first starts at a touchdown: its CoP follows l_d once the transient is over
    for st in result.steps[1:]:
        assert st.max_cop_error < COP_ERROR_MAX, st
    np.testing.assert_allclose(result.sdot_before_impact, rigid.sdot_before_impact, rtol=SDOT_RIGID_RTOL)


def test_short_walk_reports_in_the_rigid_walks_format(short_walk, biped, gait):
    """walk.format_step and walk.step_reports read the engine's steps; the log converts to the rigid
    simulator's log type with one floating configuration per row."""
    result, _ = short_walk
    orbit = analyse(biped, gait)
    lines = [wk.format_step(st) for st in result.steps]
    assert lines[0].startswith("step  0 (left  stance)")
    reports = wk.step_reports(result.steps, orbit)
    assert [r.sdot_before_impact for r in reports] == list(result.sdot_before_impact)
    log = result.log  # a SimulationLog with MuJoCo's fields beside
    assert isinstance(log, sim.SimulationLog) and log.q_f.shape == (len(result.log), biped.model.nq)
    assert np.all(np.diff(log.t) > 0.0) and set(np.unique(log.step)) == {0, 1, 2, 3, 4}


class _Limp(Controller):
    """No torque at all, and every step restarted at ṡ = 1 whatever eq. 32 says: the robot collapses."""

    def command(self, side, q, dq, s, ds):
        return np.zeros(6), 0.0

    def sdot_after_impact(self, sdot):
        return 1.0


def test_a_robot_without_torque_drops_its_swing_foot_early(gait, walk_start):
    result = mujoco_walk(_Limp(Biped(), gait), walk_start, steps=2, settings=EngineSettings(route="reference"))
    assert result.status == "fell" and not result.steps
    f = result.failure
    assert f.reason == "scuffing" and f.reason in ENGINE_FAILURE_REASONS and f.step == 0
    assert f.message.startswith("the right foot carries") and f.time < 0.1


def test_a_robot_without_torque_that_takes_any_landing_falls_on_its_knees(gait, walk_start):
    """With every early landing accepted as a touchdown, the limp robot goes down until a leg hits."""
    settings = EngineSettings(route="reference", touchdown_window=1.0)
    result = mujoco_walk(_Limp(Biped(), gait), walk_start, steps=20, settings=settings)
    assert result.status == "fell" and result.failure.reason == "body_contact", result.failure
    assert "femur" in result.failure.message or "tibia" in result.failure.message


def test_a_push_on_the_stance_hip_tips_the_stance_foot_over(gait, walk_start):
    dq = walk_start.dq.copy()
    dq[0] -= 4.0  # rad/s on the stance hip at the start: a shove the flat foot cannot hold
    pushed = sim.InitialState(side="left", q=walk_start.q, dq=dq, s=0.0, ds=walk_start.ds)
    result = mujoco_walk(Controller(Biped(), gait), pushed, steps=2)
    assert result.status == "fell" and result.failure.reason == "foot_rotation", result.failure
    assert "left stance foot pitched" in result.failure.message and result.failure.time < 0.2
    assert len(result.log) > 0 and np.abs(result.log.stance_pose[:, 2]).max() > 0.05


def test_a_start_too_slow_to_cross_the_step_falls_back(gait, walk_start):
    slow = sim.InitialState(side="left", q=walk_start.q, dq=0.3 * walk_start.dq, s=0.0, ds=0.3 * walk_start.ds)
    result = mujoco_walk(Controller(Biped(), gait), slow, steps=1)
    assert result.status == "fell" and result.failure.reason == "fell_back", result.failure
    assert "sdot" in result.failure.message


@pytest.mark.parametrize("kwargs, option", [
    (dict(control_rate=700.0), "control_rate"),
    (dict(switch="later"), "switch"),
    (dict(timestep=0.0), "timestep"),
    (dict(route="gpu"), "route"),
    (dict(transient=-1.0), "transient"),
    (dict(row_correction="torque"), "row_correction"),
    (dict(row_gain=0.0), "row_gain"),
    (dict(row_gain=3.0), "row_gain"),
    (dict(observer_time=-1.0), "observer_time"),
    (dict(adapt_after_steps=-1), "adapt_after_steps"),
    (dict(adapt_after_steps=1.5), "adapt_after_steps"),
    (dict(adapt_after_steps=True), "adapt_after_steps"),
    (dict(adapt_after_steps=2, integrator="RK4"), "adapt_after_steps"),
])
def test_engine_settings_refuse_what_they_cannot_run_naming_the_option(kwargs, option):
    with pytest.raises(OptionError) as info:
        EngineSettings(**kwargs)
    assert info.value.option == option


def test_contact_settings_refuse_an_impedance_outside_0_1():
    with pytest.raises(OptionError) as info:
        ContactSettings(solimp=(0.9, 1.2, 1e-3, 0.5, 2.0))
    assert info.value.option == "solimp"


def test_plant_refuses_a_contact_time_constant_mujoco_would_change(biped):
    """MuJoCo silently raises a time constant below two steps to two steps: refused, naming it."""
    with pytest.raises(OptionError) as info:
        MujocoPlant(biped, timestep=1e-3, contact=ContactSettings(timeconst=1e-3))
    assert info.value.option == "timeconst" and "two MuJoCo steps" in str(info.value)


def test_native_and_reference_laws_command_the_same_torque(plant, gait, walk_start):
    """The loop's native law (MuJoCo's arrays to native coordinates) equals Controller.command."""
    controller = Controller(Biped(), gait)
    laws = {route: MujocoWalk(plant, controller, EngineSettings(route=route)) for route in ("native", "reference")}
    plant.set_state("left", walk_start.q, walk_start.dq)
    for side in SIDES:
        out = {}
        for route, law in laws.items():
            plant.data.ctrl[:] = 0.0
            sddot = law.command(side, 0.2, 1.1)
            out[route] = (plant.data.ctrl.copy(), sddot)
        np.testing.assert_allclose(out["native"][0], out["reference"][0], rtol=1e-10, atol=1e-9)
        assert out["native"][1] == pytest.approx(out["reference"][1], rel=1e-10)


def test_walk_timing_reports_its_median_run(gait):
    timing = mujoco_walk_timing(gait, steps=2, repeats=3)
    assert timing.status == "walking" and timing.steps == 2 and len(timing.samples) == 3
    wall = timing.us_per_step * timing.mujoco_steps * 1e-6
    assert wall == pytest.approx(sorted(timing.samples)[1], rel=1e-12)
    assert timing.rtf == pytest.approx(timing.simulated_time / wall, rel=1e-12)
    assert timing.simulated_time == pytest.approx(timing.mujoco_steps * timing.timestep, rel=1e-12)
    assert math.isfinite(timing.rtf) and timing.rtf > 0.0


def test_a_heavier_plant_walks_when_sdot_plus_is_the_models_impact_factor_not_eq32(gait, tmp_path):
    """The torso 30 % heavier, from the orbit: eq. 32 on MuJoCo's joint rates at the impact's end reads
    the landing's rebound (ṡ⁺ = -1.62 s⁻¹ measured) and the robot falls back at s = 0 of step 1; the
    controller model's δ on the law's own ṡ⁻ walks it (20 steps measured, 0.57 m/s, pitch 6.2 mrad)."""
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    heavy = Biped(perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", mass_scale=1.3)], tmp_path / "heavy.urdf"))
    start = sim.initial_state_on_path(gait, sdot=analyse(Biped(), gait).sdot_after_impact)
    eq32 = mujoco_walk(Controller(Biped(), gait), start, steps=3, plant=heavy)
    assert eq32.status == "fell" and eq32.failure.reason == "fell_back" and eq32.failure.step == 1
    assert eq32.steps[0].sdot_after_impact < 0.0
    model = mujoco_walk(Controller(Biped(), gait), start, steps=3, plant=heavy,
                        settings=EngineSettings(sdot_estimate="impact_factor"))
    assert model.status == "walking" and all(st.sdot_after_impact > 0.0 for st in model.steps)
    delta = analyse(Biped(), gait).delta
    # δ on the law's ṡ at the switch, which the step's ṡ⁻ (read at the touchdown sample) precedes by
    # up to one control period of the old law (measured 3e-4 relative)
    assert model.steps[0].sdot_after_impact == pytest.approx(delta * model.steps[0].sdot_before_impact, rel=1e-3)
    with pytest.raises(OptionError, match="sdot_estimate"):
        EngineSettings(sdot_estimate="guess")


# ------------------------------------------------------------------------------------------------
# Speed regulation and the law's corrections from measurements (docs/mujoco.md, "Speed regulation in
# MuJoCo" and "Authority")
# ------------------------------------------------------------------------------------------------
def _plant(tmp_path, name, **change):
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    return Biped(perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", **change)], tmp_path / f"{name}.urdf"))


def _regulator(gait, schedule):
    from zmp_pathfollow.speed import SpeedRegulator, zmp_family, zmp_line
    family = zmp_family(Biped(), gait)
    return SpeedRegulator(family, zmp_line(family), schedule)


@pytest.fixture(scope="module")
def orbit_start(gait):
    return sim.initial_state_on_path(gait, sdot=analyse(Biped(), gait).sdot_after_impact)


def test_the_regulator_chooses_each_steps_zmp_path_from_the_hand_overs_sdot_plus(gait, orbit_start):
    """From the orbit, 0.42 then 0.5 m/s from step 2: every step walks the path chosen for it, from the ṡ⁺
    its hand-over gave, and records it; step 3 walks 0.5 m/s (measured 0.5013, 0.26 % off; the rigid
    simulator's deadbeat step is exact, MuJoCo's soft impact is not the model's)."""
    regulator = _regulator(gait, ((0, 0.42), (2, 0.5)))
    controller = Controller(Biped(), gait)
    result = mujoco_walk(controller, orbit_start, 4, EngineSettings(sdot_estimate="impact_factor"),
                         regulator=regulator)
    assert result.status == "walking", result.failure
    assert controller.gait is gait  # the regulator's paths were the walk's only
    decisions = regulator.decisions
    assert [d.step for d in decisions] == [0, 1, 2, 3, 4]  # step 4's path: the last hand-over needs one
    assert decisions[0].sdot_after_impact == orbit_start.ds
    for st, d in zip(result.steps, decisions, strict=False):
        assert (st.zmp_start, st.zmp_end, st.target_speed) == (d.zmp_start, d.zmp_end, d.target_speed)
        assert st.speed == st.length / st.duration
    for before, d in zip(result.steps, decisions[1:], strict=True):
        assert d.sdot_after_impact == before.sdot_after_impact
    assert [st.target_speed for st in result.steps] == [0.42, 0.42, 0.5, 0.5]
    assert result.steps[2].zmp_end != gait.zmp_end
    assert result.steps[3].speed == pytest.approx(0.5, rel=5e-3)


def test_an_unregulated_step_records_the_gaits_zmp_path_and_no_target(short_walk, gait):
    result, _ = short_walk
    assert all((st.zmp_start, st.zmp_end, st.target_speed) == (gait.zmp_start, gait.zmp_end, None)
               for st in result.steps)


def test_the_regulator_walks_a_plant_that_falls_back_unregulated(gait, walk_start, tmp_path):
    """The torso CoM 2 cm back falls back in step 3 unregulated (either ṡ⁺ estimate); regulated at
    0.42 m/s it walks, the last 3 of 12 steps within 1 % (measured 0.4211-0.4218 m/s)."""
    back = _plant(tmp_path, "back", com_shift=(-0.02, 0.0))
    settings = EngineSettings(sdot_estimate="impact_factor")
    plain = mujoco_walk(Controller(Biped(), gait), walk_start, 5, settings, plant=back)
    assert plain.status == "fell" and plain.failure.reason == "fell_back", plain.failure
    result = mujoco_walk(Controller(Biped(), gait), walk_start, 12, settings, plant=back,
                         regulator=_regulator(gait, ((0, 0.42),)))
    assert result.status == "walking", result.failure
    np.testing.assert_allclose([st.speed for st in result.steps[-3:]], 0.42, rtol=0.01)


def test_a_speed_regulated_walk_starts_its_step_at_s_zero(gait, walk_start):
    off = sim.InitialState(side="left", q=walk_start.q, dq=walk_start.dq, s=0.1, ds=walk_start.ds)
    with pytest.raises(OptionError, match="s = 0"):
        mujoco_walk(Controller(Biped(), gait), off, 1, regulator=_regulator(gait, ((0, 0.42),)))


def test_the_measured_wrench_puts_a_heavier_plants_cop_on_the_zmp_path(gait, orbit_start, tmp_path):
    """The torso 30 % heavier: the law on its model leaves the CoP 12 mm off l_d (measured 11.6-11.7 mm
    after the transient); with the ZMP row corrected by the stance foot's measured wrench it is within
    0.2 mm (measured 0.12 mm at most, in the first control period after the hand-over)."""
    heavy = _plant(tmp_path, "heavy", mass_scale=1.3)
    runs = {kind: mujoco_walk(Controller(Biped(), gait), orbit_start, 3,
                              EngineSettings(sdot_estimate="impact_factor", row_correction=kind), plant=heavy)
            for kind in ("none", "wrench")}
    assert all(r.status == "walking" for r in runs.values())
    assert min(st.max_cop_error for st in runs["none"].steps[1:]) > 0.01
    assert max(st.max_cop_error for st in runs["wrench"].steps[1:]) < 2e-4
    # the log's CoP against the contact list's: the wrench the correction read is the floor's
    log = runs["wrench"].log
    settled = ~log.transient & (log.step >= 1)
    assert np.nanmax(np.abs(log.zmp - log.zmp_desired)[settled]) < 2e-4


def test_the_observer_recovers_a_constant_model_error_torque_at_its_rate():
    """On samples of M q̈ + h = τ + τ_d with constant M, h and τ_d, the momentum observer's estimate is
    τ_d (1 - (1 - Δ/T)^n) after n trusted samples: the discrete identity is exact, the filter first order."""
    from zmp_pathfollow.mujoco_engine import TorqueObserver
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    M, h, tau_d = A @ A.T + 6.0 * np.eye(6), rng.normal(size=6), rng.normal(size=6)
    period, T = 1e-3, 0.02
    obs = TorqueObserver(T, period)
    dq = np.zeros(6)
    obs.learn(M, h, dq, np.zeros(6), trusted=True)  # the first sample only records
    assert np.all(obs.estimate == 0.0)
    n = 50
    for _ in range(n):
        tau = rng.normal(size=6)
        dq = dq + period * np.linalg.solve(M, tau + tau_d - h)
        obs.learn(M, h, dq, tau, trusted=True)
    expected = tau_d * (1.0 - (1.0 - period / T) ** n)
    np.testing.assert_allclose(obs.estimate, expected, rtol=1e-9, atol=1e-9)
    obs.reset()
    assert np.all(obs.estimate == 0.0)


def test_corrections_refuse_a_clock_driven_law(gait, plant):
    from zmp_pathfollow.controller import TimeTracking
    clock = TimeTracking(Biped(), gait, analyse(Biped(), gait).sdot_after_impact)
    with pytest.raises(OptionError) as info:
        MujocoWalk(plant, clock, EngineSettings(row_correction="wrench"))
    assert info.value.option == "row_correction"


def test_the_measured_wrench_and_the_observer_give_the_regulator_authority_on_the_torso_30_percent_heavier(
        gait, walk_start, tmp_path):
    """Regulated at 0.42 m/s, the torso 30 % heavier settles 16 % fast on the plain law (0.487 m/s: its
    steps start 7 rad/s off the path's rates, so the regulator never trusts them to learn from), with
    its CoP 12 mm off l_d. With the row corrected by the measured wrench and a 0.3 s observer the last
    3 of 12 steps are within 1 % (measured 0.4225-0.4236 m/s) and the CoP within 0.25 mm (0.17-0.22)."""
    heavy = _plant(tmp_path, "heavy", mass_scale=1.3)
    walks = {}
    for name, kw in (("plain", {}), ("corrected", dict(row_correction="wrench", observer_time=0.3))):
        walks[name] = mujoco_walk(Controller(Biped(), gait), walk_start, 12,
                                  EngineSettings(sdot_estimate="impact_factor", **kw), plant=heavy,
                                  regulator=_regulator(gait, ((0, 0.42),)))
        assert walks[name].status == "walking", walks[name].failure
    assert all(st.speed > 1.1 * 0.42 for st in walks["plain"].steps[-3:])
    np.testing.assert_allclose([st.speed for st in walks["corrected"].steps[-3:]], 0.42, rtol=0.01)
    assert max(st.max_cop_error for st in walks["corrected"].steps[1:]) < 2.5e-4


def test_adaptation_fits_the_plants_torso_from_mujocos_measurements_and_walks_on_the_adapted_law(
        gait, walk_start, tmp_path):
    """The torso 30 % heavier, its CoM 5 mm forward and 10 mm up: the fit to step 0's samples (MuJoCo's
    q, q̇, qacc and the stance foot's wrench) is the plant's torso to round-off (measured: 1e-15
    relative; MuJoCo's contact forces and qacc obey the same rigid-body base rows, the soft contact
    does not bias them). From step 1 the law runs on the adapted model: its CoP error after the
    transient falls from 14 mm to within 2 mm, and the caller's controller is back after the walk."""
    from zmp_pathfollow.identification import TorsoParameters
    heavy = _plant(tmp_path, "heavy_fwd", mass_scale=1.3, com_shift=(0.005, 0.01))
    controller = Controller(Biped(), gait)
    walk = MujocoWalk(MujocoPlant(heavy), controller, EngineSettings(sdot_estimate="impact_factor",
                                                                     adapt_after_steps=1))
    result = walk.run(walk_start, 3)
    assert result.status == "walking", result.failure
    a = result.adaptation
    assert a.adapted and a.step == 1 and a.samples > 500, a
    est, truth = a.estimate.estimate, TorsoParameters.of(heavy)
    assert abs(est.mass / truth.mass - 1.0) < 1e-10
    np.testing.assert_allclose(est.com, truth.com, rtol=0.0, atol=1e-10)
    assert abs(est.inertia / truth.inertia - 1.0) < 1e-9
    assert max(a.estimate.residual_rms) < 1e-9 * max(a.estimate.rhs_rms)
    assert a.estimate.model == TorsoParameters.of(Biped())
    assert 0.01 < a.impact_residual < 0.05  # the joint path was designed on the shipped torso
    assert result.steps[0].max_cop_error > 5e-3
    assert max(st.max_cop_error for st in result.steps[1:]) < COP_ERROR_MAX
    assert walk.controller is controller and controller.biped.urdf_path == Biped().urdf_path


def test_a_regulated_adaptation_settles_one_step_on_the_targets_steady_path(gait, walk_start, tmp_path):
    """Regulated, the switch to step 2 rebuilds the regulator on the adapted model (its family waives the
    impact residual, every other condition kept); step 2 walks the adapted line's steady path of the
    target with no decision (its CoP within 2 mm of l_d after the transient) and the regulator chooses
    again from step 3."""
    heavy = _plant(tmp_path, "heavy", mass_scale=1.3)
    regulator = _regulator(gait, ((0, 0.42),))
    result = mujoco_walk(Controller(Biped(), gait), walk_start, 5,
                         EngineSettings(sdot_estimate="impact_factor", adapt_after_steps=2), plant=heavy,
                         regulator=regulator)
    assert result.status == "walking", result.failure
    assert result.adaptation.adapted and result.adaptation.step == 2
    assert [d.step for d in regulator.decisions] == [0, 1, 3, 4, 5]
    settle = result.steps[2]
    assert settle.target_speed == 0.42 and settle.zmp_start == gait.zmp_start  # the line moves l_d(1)
    assert settle.zmp_end > gait.zmp_end  # the heavier torso's 0.42 m/s orbit needs the ZMP further forward
    assert result.steps[3].target_speed == 0.42
    assert settle.max_cop_error < COP_ERROR_MAX


def test_an_adaptation_the_walk_does_not_reach_is_not_recorded(gait, walk_start):
    result = mujoco_walk(Controller(Biped(), gait), walk_start, 1, EngineSettings(adapt_after_steps=3))
    assert result.status == "walking" and result.adaptation is None


def test_adaptation_refuses_a_clock_driven_law(gait, plant):
    from zmp_pathfollow.controller import TimeTracking
    clock = TimeTracking(Biped(), gait, analyse(Biped(), gait).sdot_after_impact)
    with pytest.raises(OptionError) as info:
        MujocoWalk(plant, clock, EngineSettings(adapt_after_steps=1))
    assert info.value.option == "adapt_after_steps"
