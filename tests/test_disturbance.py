"""Pushes on the torso, felt by the plant only: the velocity jump against the floating-base impulse
problem and the momentum it adds (round-off), the crossing located where s reaches the push's s, a
zero push changing nothing bit for bit, both routes alike, and bad pushes refused."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers_native import ROUTES, needs_native

from zmp_pathfollow import Biped, Controller
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.disturbance import Delay, Push, SensorNoise, push_jump, torso_com_jacobian
from zmp_pathfollow.errors import OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.simulate import Run, SimulationSettings, initial_state_on_path, simulate, torque_limits

FORWARD = Push(step=1, s=0.5, impulse=(13.0, 0.0))


@pytest.fixture(scope="module")
def gait():
    return load_gait(DEFAULT_GAIT)


@pytest.fixture(scope="module")
def start(gait):
    return initial_state_on_path(gait, sdot=analyse(Biped(), gait).sdot_after_impact)


def _state(gait, rng):
    s = rng.uniform(0.1, 0.9)
    qd, dqd, _ = gait.path(s)
    return qd + rng.normal(size=6) * 0.02, dqd * rng.uniform(1.0, 2.0) + rng.normal(size=6) * 0.1


def _com(biped: Biped, q_f: np.ndarray) -> np.ndarray:
    pin.forwardKinematics(biped.model, biped.data, q_f)
    placement = biped.data.oMi[1]
    return (placement.translation + placement.rotation @ biped.model.inertias[1].lever)[[0, 2]]


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_jump_is_the_floating_base_impulse_problems_with_the_stance_sole_held(biped, gait, rng, side):
    """M_f Δv = J_tᵀ P + J_cᵀ Λ, J_c Δv = 0 solved as one KKT system on the floating model (an
    independent route) gives the reduced model's Δq̇ = M⁻¹ J_tᵀ P and the ground impulse Λ."""
    for _ in range(3):
        q, dq = _state(gait, rng)
        P = rng.normal(size=2) * 10.0
        dq_jump, ground = push_jump(biped, side, q, dq, P)
        q_f = biped.configuration(side, q)
        Mf = pin.crba(biped.model, biped.data, q_f)
        Mf = np.triu(Mf) + np.triu(Mf, 1).T
        Jc, Jt = biped.sole_jacobian(side, q_f), torso_com_jacobian(biped, q_f)
        kkt = np.block([[Mf, -Jc.T], [Jc, np.zeros((3, 3))]])
        solution = np.linalg.solve(kkt, np.r_[Jt.T @ P, np.zeros(3)])
        np.testing.assert_allclose(dq_jump, solution[:9][biped.joint_indices(side)], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ground, solution[9:], rtol=0, atol=1e-11)


def test_the_torso_com_jacobian_is_the_derivative_of_the_torso_com(biped, gait, rng):
    q, _ = _state(gait, rng)
    q_f = biped.configuration("left", q)
    v = rng.normal(size=biped.model.nv)
    eps = 1e-6
    rate = (_com(biped, q_f + eps * v) - _com(biped, q_f - eps * v)) / (2 * eps)
    np.testing.assert_allclose(torso_com_jacobian(biped, q_f) @ v, rate, rtol=0, atol=1e-9)


def test_the_push_adds_its_impulse_and_the_grounds_to_the_robots_momentum(biped, gait, rng):
    """Linear momentum jumps by P + (Λ_x, Λ_z); angular momentum about the stance sole origin by the
    moment of P at the torso CoM plus Λ_My ((r × F)_y = r_z F_x - r_x F_z)."""
    q, dq = _state(gait, rng)
    P = np.array([13.0, -4.0])
    dq_jump, ground = push_jump(biped, "left", q, dq, P)
    fs, after = biped.floating_state("left", q, dq), biped.floating_state("left", q, dq + dq_jump)
    model, data = biped.model, biped.data
    mass = pin.computeTotalMass(model)

    def momenta(v_f):
        pin.computeCentroidalMomentum(model, data, fs.q_f, v_f)
        c, p = data.com[0][[0, 2]], np.array(data.hg.linear)[[0, 2]]
        return p, data.hg.angular[1] + c[1] * p[0] - c[0] * p[1]

    (p0, l0), (p1, l1) = momenta(fs.v_f), momenta(after.v_f)
    np.testing.assert_allclose(p1 - p0, P + ground[:2], rtol=0, atol=1e-11)
    r = _com(biped, fs.q_f)
    assert l1 - l0 == pytest.approx(r[1] * P[0] - r[0] * P[1] + ground[2], abs=1e-11)
    assert mass == pytest.approx(39.0)


@pytest.mark.parametrize("route", ROUTES)
def test_a_push_jumps_the_joint_velocities_where_s_crosses_its_s(gait, start, route):
    result = simulate(Biped(), Controller(Biped(), gait), start, steps=3, pushes=(FORWARD,), route=route)
    assert result.status == "walking", result.failure
    (record,) = result.disturbances
    assert record.push is FORWARD and record.stance_side == "right"  # step 1 stands on the right
    assert record.s == pytest.approx(0.5, abs=1e-12)
    t0, t1 = result.steps[1].t_start, result.steps[1].t_start + result.steps[1].duration
    assert t0 < record.time < t1
    dq_jump, ground = push_jump(Biped(), "right", record.q, record.dq, FORWARD.impulse)
    np.testing.assert_allclose(record.dq_jump, dq_jump, rtol=0, atol=1e-12)
    np.testing.assert_allclose(record.ground_impulse, ground, rtol=0, atol=1e-12)
    assert record.ground_impulse[1] == pytest.approx(-1.57, abs=0.01)  # the "about -1.6 N·s"
    # across the push the logged joint rates jump by about Δq̇ (one grid step holds the push)
    log = result.log
    k = int(np.searchsorted(log.t, record.time))
    np.testing.assert_allclose(log.dq[k] - log.dq[k - 1], dq_jump, atol=0.05 * np.abs(dq_jump).max())
    # the push speeds the walk up: the next impact is faster than the orbit's
    assert result.steps[1].sdot_before_impact > result.steps[0].sdot_before_impact + 0.5


@pytest.mark.parametrize("route", ROUTES)
def test_the_jump_changes_the_joint_rates_only_never_s_or_sdot(biped, gait, rng, route):
    """The controller's states do not jump: on both layouts the jump adds Δq̇ (role order) to q̇ alone."""
    integ = Run.create(biped, Controller(biped, gait), SimulationSettings(route=route)).integrator
    q, dq = _state(gait, rng)
    x = integ.enter(q, dq, 0.4, 1.3)
    delta = rng.normal(size=6)
    jumped = integ.jump_velocity(x, delta)
    q1, dq1 = integ.roles(jumped)
    np.testing.assert_array_equal(q1, q)
    np.testing.assert_allclose(dq1, dq + delta, rtol=0, atol=1e-15)
    si = integ.S_INDEX
    assert (jumped[si], jumped[si + 1]) == (0.4, 1.3) and x is not jumped


@needs_native
@pytest.mark.parametrize("control_rate", [None, 500.0])
def test_both_routes_walk_the_same_pushed_walk(gait, start, control_rate):
    fast, ref = (simulate(Biped(), Controller(Biped(), gait), start, steps=3, pushes=(FORWARD,), route=route,
                          control_rate=control_rate) for route in ("native", "reference"))
    assert fast.status == ref.status == "walking"
    assert fast.disturbances[0].time == pytest.approx(ref.disturbances[0].time, abs=1e-13)
    np.testing.assert_allclose(fast.disturbances[0].dq_jump, ref.disturbances[0].dq_jump, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.log.q, ref.log.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.sdot_before_impact, ref.sdot_before_impact, rtol=0, atol=1e-9)


@pytest.mark.parametrize("route", ROUTES)
def test_a_zero_push_is_recorded_and_changes_nothing_bit_for_bit(gait, start, route):
    plain = simulate(Biped(), Controller(Biped(), gait), start, steps=2, route=route)
    zero = simulate(Biped(), Controller(Biped(), gait), start, steps=2, route=route,
                    pushes=(Push(step=0, s=0.3, impulse=(0.0, 0.0)),))
    assert len(zero.disturbances) == 1 and not zero.disturbances[0].dq_jump.any()
    for name in ("t", "q", "dq", "s", "ds", "tau", "zmp", "reaction"):
        np.testing.assert_array_equal(getattr(zero.log, name), getattr(plain.log, name), err_msg=name)


def test_a_backward_push_at_mid_step_makes_the_robot_fall_back_and_keeps_the_log(gait, start):
    result = simulate(Biped(), Controller(Biped(), gait), start, steps=3,
                      pushes=(Push(step=1, s=0.5, impulse=(-8.0, 0.0)),))
    assert result.status == "fell" and result.failure.reason == "fell_back" and result.failure.step == 1
    assert len(result.disturbances) == 1 and result.log.t[-1] > result.disturbances[0].time


def test_a_push_in_a_step_not_walked_is_not_applied(gait, start):
    result = simulate(Biped(), Controller(Biped(), gait), start, steps=1, pushes=(Push(step=5, s=0.5,
                                                                                      impulse=(10.0, 0.0)),))
    assert result.status == "walking" and result.disturbances == ()


@pytest.mark.parametrize("kwargs, message", [
    (dict(step=-1, s=0.5, impulse=(1.0, 0.0)), "step index must be an integer >= 0"),
    (dict(step=1.5, s=0.5, impulse=(1.0, 0.0)), "step index must be an integer >= 0"),
    (dict(step=0, s=1.5, impulse=(1.0, 0.0)), r"path parameter must lie in \[0, 1\]"),
    (dict(step=0, s=0.5, impulse=(np.nan, 0.0)), "finite"),
    (dict(step=0, s=0.5, impulse=(1.0,)), r"\(P_x, P_z\)"),
])
def test_a_push_that_cannot_happen_is_refused_naming_what(kwargs, message):
    with pytest.raises(OptionError, match=message):
        Push(**kwargs)


def test_pushes_must_be_push_objects():
    with pytest.raises(OptionError, match="pushes: must be a sequence of disturbance.Push"):
        SimulationSettings(pushes=((1, 0.5, (1.0, 0.0)),))


def test_a_perturbed_urdf_changes_the_chosen_links_inertial_and_nothing_else(tmp_path):
    """Read back by yourdfpy (an independent URDF parser) and by Pinocchio: the torso's mass and inertia
    scaled, its CoM moved by (dx, dz) in its frame, every other link as it was."""
    import yourdfpy

    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    out = perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", mass_scale=1.1, com_shift=(0.02, -0.01)),
                                        LinkChange("left_tibia", mass_scale=0.9, inertia_scale=1.2)],
                         tmp_path / "plant.urdf")
    before, after = (yourdfpy.URDF.load(str(p), load_meshes=False) for p in (DEFAULT_URDF, out))
    for name, link in before.link_map.items():
        new = after.link_map[name].inertial
        if link.inertial is None:
            assert new is None
            continue
        mass, inertia, com = link.inertial.mass, link.inertial.inertia, link.inertial.origin[:3, 3]
        if name == "torso":
            assert new.mass == pytest.approx(1.1 * mass, rel=1e-15)
            np.testing.assert_allclose(new.inertia, 1.1 * inertia, rtol=1e-15)
            np.testing.assert_allclose(new.origin[:3, 3], com + [0.02, 0.0, -0.01], rtol=0, atol=1e-15)
        elif name == "left_tibia":
            assert new.mass == pytest.approx(0.9 * mass, rel=1e-15)
            np.testing.assert_allclose(new.inertia, 1.2 * inertia, rtol=1e-15)
        else:
            assert new.mass == mass and np.array_equal(new.inertia, inertia)
            np.testing.assert_array_equal(new.origin, link.inertial.origin)
    plant = Biped(out)
    assert pin.computeTotalMass(plant.model) == pytest.approx(39.0 + 1.7 - 0.68, rel=1e-14)
    np.testing.assert_allclose(plant.model.inertias[1].lever, [0.02, 0.0, 0.3125 - 0.01], rtol=0, atol=1e-15)


def test_a_perturbed_urdf_names_the_link_it_cannot_change(tmp_path):
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    from zmp_pathfollow.errors import ModelError
    with pytest.raises(ModelError, match="link 'tail' is missing") as info:
        perturbed_urdf(DEFAULT_URDF, [LinkChange("tail", mass_scale=2.0)], tmp_path / "x.urdf")
    assert info.value.element == "tail" and str(DEFAULT_URDF) in str(info.value)
    with pytest.raises(OptionError, match="mass_scale of link 'torso' must be positive"):
        LinkChange("torso", mass_scale=0.0)


def test_a_plant_heavier_than_the_controllers_model_walks_off_its_orbit_with_a_real_zmp_error(gait, start,
                                                                                              tmp_path):
    """The controller keeps its 17 kg torso; the plant's is 10 % heavier with its CoM 2 cm forward: the
    ZMP leaves l_d(s) by millimetres (the model error, not round-off) and the walk speeds up."""
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    plant = Biped(perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", mass_scale=1.1, com_shift=(0.02, 0.0))],
                                 tmp_path / "plant.urdf"))
    same = simulate(Biped(), Controller(Biped(), gait), start, steps=2)
    other = simulate(plant, Controller(Biped(), gait), start, steps=2)
    assert same.status == other.status == "walking"
    assert max(r.max_zmp_error for r in same.steps) < 1e-12 < 1e-3 < max(r.max_zmp_error for r in other.steps)
    assert other.steps[1].sdot_before_impact > same.steps[1].sdot_before_impact


# -- sensor noise and delay ----------------------------------------------------------------------
def _control_rows(result) -> np.ndarray:
    """Rows of the first step's control instants at 1 kHz with dt = 1 ms: every grid sample of step 0
    but its touchdown sample (the last)."""
    rows = np.flatnonzero(result.log.step == 0)
    return rows[:-1]


@pytest.mark.parametrize("route", ROUTES)
def test_noise_and_delay_of_zero_change_nothing_bit_for_bit(gait, start, route):
    plain = simulate(Biped(), Controller(Biped(), gait), start, steps=2, control_rate=500.0, route=route)
    for kwargs in (dict(noise=SensorNoise(0.0, 0.0, seed=3)), dict(delay=Delay(0))):
        quiet = simulate(Biped(), Controller(Biped(), gait), start, steps=2, control_rate=500.0, route=route,
                         **kwargs)
        for name in ("q", "dq", "tau", "zmp"):
            np.testing.assert_array_equal(getattr(quiet.log, name), getattr(plain.log, name), err_msg=name)


@pytest.mark.parametrize("route", ROUTES)
def test_the_law_acts_on_the_noisy_measurement_drawn_from_the_seed(gait, start, route):
    """At each control instant the command is the law at q + n_q, q̇ + n_q̇ with the seed's draws in
    order (6 for q, then 6 for q̇), s and ṡ exact: recomputed here from the log and a fresh generator."""
    noise = SensorNoise(q_std=1e-3, dq_std=1e-2, seed=7)
    ctrl = Controller(Biped(), gait)
    result = simulate(Biped(), ctrl, start, steps=1, control_rate=1000.0, noise=noise, route=route)
    rng, log = noise.generator(), result.log
    for k in _control_rows(result):
        n_q, n_dq = noise.q_std * rng.standard_normal(6), noise.dq_std * rng.standard_normal(6)
        tau, _ = ctrl.command("left", log.q[k] + n_q, log.dq[k] + n_dq, log.s[k], log.ds[k])
        np.testing.assert_allclose(log.tau[k], tau, rtol=1e-12, atol=1e-9)


def test_a_seed_gives_one_noisy_run_and_another_seed_another(gait, start):
    runs = [simulate(Biped(), Controller(Biped(), gait), start, steps=1, control_rate=500.0,
                     noise=SensorNoise(1e-3, 1e-2, seed=seed)) for seed in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0].log.q, runs[1].log.q)
    assert not np.array_equal(runs[0].log.q, runs[2].log.q)


@pytest.mark.parametrize("route", ROUTES)
def test_a_delayed_law_acts_on_the_measurement_n_periods_old(gait, start, route):
    """Delay(3) at 1 kHz: the command at instant k is the law at the joints of instant k - 3 (the
    step's first for k < 3) with the current s and ṡ."""
    ctrl = Controller(Biped(), gait)
    result = simulate(Biped(), ctrl, start, steps=1, control_rate=1000.0, delay=Delay(3), route=route)
    log, rows = result.log, _control_rows(result)
    for i, k in enumerate(rows):
        j = rows[max(0, i - 3)]
        tau, _ = ctrl.command("left", log.q[j], log.dq[j], log.s[k], log.ds[k])
        np.testing.assert_allclose(log.tau[k], tau, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("kwargs, message", [
    (dict(noise=SensorNoise(1e-3)), "noise: acts on the controller's measurements"),
    (dict(delay=Delay(1)), "delay: acts on the controller's measurements"),
])
def test_noise_or_delay_in_continuous_mode_is_refused(kwargs, message):
    with pytest.raises(OptionError, match=message):
        SimulationSettings(**kwargs)


@pytest.mark.parametrize("build, message", [
    (lambda: SensorNoise(q_std=-1.0), "q_std: must be a standard deviation >= 0"),
    (lambda: SensorNoise(seed=1.5), "seed: must be an integer"),
    (lambda: SensorNoise(seed=-1), "seed: must be an integer >= 0"),
    (lambda: Delay(-1), "delay: must be an integer >= 0"),
])
def test_bad_noise_or_delay_is_refused_naming_it(build, message):
    with pytest.raises(OptionError, match=message):
        build()


# -- torque limits -------------------------------------------------------------------------------
@pytest.mark.parametrize("route", ROUTES)
def test_an_unreachable_torque_limit_changes_nothing_bit_for_bit(gait, start, route):
    plain = simulate(Biped(), Controller(Biped(), gait), start, steps=2, route=route)
    for limit in (1e6, "urdf"):  # the URDF's efforts are 400 N m; this walk needs 37
        capped = simulate(Biped(), Controller(Biped(), gait), start, steps=2, route=route, torque_limit=limit)
        assert capped.saturated_samples == 0
        for name in ("q", "dq", "tau", "zmp"):
            np.testing.assert_array_equal(getattr(capped.log, name), getattr(plain.log, name), err_msg=name)
        assert [s.max_abs_torque for s in capped.steps] == [s.max_abs_torque for s in plain.steps]


@pytest.mark.parametrize("route", ROUTES)
def test_the_plant_receives_the_law_clipped_to_the_limit_and_the_clipped_samples_are_counted(gait, route):
    """From 0.03 rad joint errors the law asks up to 142 N m; clipped to 130 N m (the walk survives it;
    120 N m lets the ZMP leave the sole) the plant gets clip(law, ±130) at every logged sample (the law
    recomputed at the logged state, continuous mode), the step's peak is 130 N m, and the count is the
    number of samples where clipping changed the command."""
    start = initial_state_on_path(gait, sdot=analyse(Biped(), gait).sdot_after_impact, joint_error=0.03)
    ctrl = Controller(Biped(), gait)
    result = simulate(Biped(), ctrl, start, steps=1, route=route, torque_limit=130.0)
    assert result.status == "walking"
    log, clipped = result.log, 0
    for k in range(len(log) - 1):  # the grid samples (the last row is the touchdown or the failure)
        law, _ = ctrl.command("left", log.q[k], log.dq[k], log.s[k], log.ds[k])
        # the C++ law and numpy's agree to 1e-8 N m here, not round-off: ψ amplifies it near e = 0 (as in
        # test_fastpath); clipping changes the command by up to 12 N m
        np.testing.assert_allclose(log.tau[k], np.clip(law, -130.0, 130.0), rtol=0, atol=1e-6)
        clipped += bool(np.any(np.abs(law) > 130.0))
    assert clipped > 0 and result.steps[0].max_abs_torque == pytest.approx(130.0, rel=1e-12)
    assert result.saturated_samples == result.steps[0].saturated_samples == clipped


@needs_native
def test_both_routes_clip_alike_and_count_the_same_samples(gait):
    start = initial_state_on_path(gait, sdot=analyse(Biped(), gait).sdot_after_impact, joint_error=0.03)
    fast, ref = (simulate(Biped(), Controller(Biped(), gait), start, steps=1, route=route, torque_limit=130.0)
                 for route in ("native", "reference"))
    assert fast.saturated_samples == ref.saturated_samples > 0
    assert fast.steps[0].max_abs_torque == pytest.approx(ref.steps[0].max_abs_torque, rel=1e-12)
    np.testing.assert_allclose(fast.log.tau, ref.log.tau, rtol=0, atol=1e-6)


#: Six limits in role order [N m]: from 0.03 rad errors the law asks up to 142, 65 and 79 N m of the
#: stance hip, stance knee and swing hip; these bind on those three and leave the others free
SIX_LIMITS = (135.0, 62.0, 1000.0, 60.0, 1000.0, 1000.0)


@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("side", ["left", "right"])
def test_six_limits_clip_each_role_to_its_own_with_either_leg_standing(gait, route, side):
    """Per joint, not one value: the plant gets clip(law_j, ±limit_j) in role order at every logged
    sample (the law recomputed at the logged state), each binding joint peaks at its own limit and
    the others at what the law asked. The native route takes the limits through its signed
    permutation of the joints, the reference route in role order."""
    start = initial_state_on_path(gait, side, sdot=analyse(Biped(), gait).sdot_after_impact, joint_error=0.03)
    ctrl, limit = Controller(Biped(), gait), np.array(SIX_LIMITS)
    result = simulate(Biped(), ctrl, start, steps=1, route=route, torque_limit=SIX_LIMITS)
    assert result.status == "walking"
    log, asked = result.log, []
    for k in range(len(log) - 1):  # the grid samples (the last row is the touchdown)
        law, _ = ctrl.command(side, log.q[k], log.dq[k], log.s[k], log.ds[k])
        np.testing.assert_allclose(log.tau[k], np.clip(law, -limit, limit), rtol=0, atol=1e-6)  # ψ: 1e-8
        asked.append(np.abs(law))
    asked, got = np.max(asked, axis=0), np.abs(log.tau[:-1]).max(axis=0)
    binding = asked > limit
    assert list(np.flatnonzero(binding)) == [0, 1, 3]
    np.testing.assert_allclose(got[binding], limit[binding], rtol=1e-12)
    np.testing.assert_array_less(got[~binding], limit[~binding])


@needs_native
@pytest.mark.parametrize("side", ["left", "right"])
def test_urdf_efforts_limit_each_joint_by_name_on_both_routes(tmp_path, gait, side):
    """"urdf" reads each joint's own effort: with the left hip's at 135 N m and every other at 400
    (read back by yourdfpy), the left hip clips while it stands (the law asks 142 N m) and not while
    it swings; the right-standing walk, whose stance hip is the right one, is not clipped at all.
    Both routes give the same walk."""
    import yourdfpy

    from zmp_pathfollow.description import DEFAULT_URDF
    path = tmp_path / "weak_left_hip.urdf"
    text = DEFAULT_URDF.read_text()
    hip = text.index('<joint name="left_hip"')
    limit_at = text.index('effort="400"', hip)
    path.write_text(text[:limit_at] + 'effort="135"' + text[limit_at + len('effort="400"'):])
    efforts = {j.name: j.limit.effort for j in yourdfpy.URDF.load(str(path), load_meshes=False).robot.joints
               if j.limit is not None}
    plant = Biped(path)
    names = plant.description.joints(side) + plant.description.joints("right" if side == "left" else "left")
    np.testing.assert_array_equal(torque_limits(plant, "urdf")[side], [efforts[n] for n in names])
    start = initial_state_on_path(gait, side, sdot=analyse(Biped(), gait).sdot_after_impact, joint_error=0.03)
    fast, ref = (simulate(Biped(path), Controller(Biped(), gait), start, steps=1, route=route, torque_limit="urdf")
                 for route in ("native", "reference"))
    assert fast.status == ref.status == "walking"
    assert fast.saturated_samples == ref.saturated_samples
    np.testing.assert_allclose(fast.log.tau, ref.log.tau, rtol=0, atol=1e-6)
    stance_hip_peak = np.abs(fast.log.tau[:, 0]).max()
    if side == "left":
        assert fast.saturated_samples > 0 and stance_hip_peak == pytest.approx(135.0, rel=1e-12)
    else:
        assert fast.saturated_samples == 0 and stance_hip_peak > 140.0

@pytest.mark.parametrize("limit, message", [(-1.0, "positive torque"), ((1.0, 2.0), "six of them"),
                                            ("max", "'urdf'")])
def test_a_torque_limit_that_cannot_be_is_refused(limit, message):
    with pytest.raises(OptionError, match=message):
        SimulationSettings(torque_limit=limit)
