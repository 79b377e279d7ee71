"""The simulator's rotation phase (a gait with `foot_rotation`): the toe plant against Pinocchio's
floating model held at its toe point (KKT), the phase against an independent integration of the
closed loop across the switch at s_r, the two routes against each other, the toe impact and the
push on the toe against momentum balance, and the log of the turning foot."""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from helpers_native import needs_native
from scipy.integrate import solve_ivp

from zmp_pathfollow import Controller, poincare
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.description import SIDES
from zmp_pathfollow.disturbance import Delay, Force, Push, toe_push_jump, torso_com_jacobian
from zmp_pathfollow.gait import DEFAULT_GAIT, FootRotation, load_gait
from zmp_pathfollow.impact import toe_impact
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import (
    InitialState,
    ReferenceRotationIntegrator,
    Run,
    SimulationSettings,
    initial_state_on_path,
    simulate,
)

S_R = 0.8
#: The shipped gait with a foot rotation (made by `zmp-design --foot-rotation`, its record beside it).
ROTATION_GAIT = DEFAULT_GAIT.parent / "rotation_gait.json"
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def rotating(biped, gait):
    """The shipped joint path with a rotation from s_r = 0.8 (θ_d = 1.5 σ³ + 0.4 σ²), l_d to the toe at
    s_r: its swing foot does not land flat (the heel's rise tips it toe-down: it scuffs at s = 0.97),
    a path on which the rotation phase runs for about 0.12 s from ṡ = 1.5."""
    return dataclasses.replace(gait, foot_rotation=FootRotation(S_R, (1.5, 0.4)), zmp_end=biped.description.toe_x)


def _toe_point(biped: Biped, side: str, q_f: np.ndarray, v_f: np.ndarray):
    """The stance toe point's Jacobian (x, z rows), its acceleration drift, and the sole's angular
    Jacobian row and drift, from the sole frame on the floating model (not `ToeModel`)."""
    model, data = biped.model, biped.data
    sole = biped.sole_frame_id(side)
    pin.computeJointJacobians(model, data, q_f)
    pin.forwardKinematics(model, data, q_f, v_f, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, sole, LWA)
    r = data.oMf[sole].rotation @ np.array([biped.description.toe_x, 0.0, 0.0])
    skew = pin.skew(r)
    acc = pin.getFrameClassicalAcceleration(model, data, sole, LWA)
    omega = pin.getFrameVelocity(model, data, sole, LWA).angular
    Jp = J[:3] - skew @ J[3:]
    drift = acc.linear + np.cross(acc.angular, r) + np.cross(omega, np.cross(omega, r))
    return Jp[[0, 2]], drift[[0, 2]], J[4], acc.angular[1]


def _toe_kkt(biped: Biped, side: str, theta, q, dtheta, dq, tau, force=(0.0, 0.0)):
    """(θ̈_f, q̈, R) of the floating model with the stance toe point held (2 constraints): M a + h = τ_f +
    J_tᵀ F + J_pᵀ R, J_p a + J̇_p v = 0."""
    model, data = biped.model, biped.data
    q_f = biped.toe_configuration(side, theta, q)
    v_f = biped.toe_velocity_map(side, q_f) @ np.r_[dtheta, dq]
    Jp, drift, Jw, w_drift = _toe_point(biped, side, q_f, v_f)
    M = pin.crba(model, data, q_f)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(model, data, q_f, v_f)
    gen = np.zeros(model.nv)
    gen[biped.joint_indices(side)] = tau
    gen += torso_com_jacobian(biped, q_f).T @ np.asarray(force)
    nv = model.nv
    K = np.block([[M, -Jp.T], [Jp, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.r_[gen - h, -drift])
    a, R = sol[:nv], sol[nv:]
    return float(Jw @ a + w_drift), a[biped.joint_indices(side)], R


@pytest.mark.parametrize("side", SIDES)
def test_the_toe_plant_is_the_floating_model_held_at_its_toe_point(biped, rotating, rng, side):
    """The reference route's rotation plant (`ToeModel` terms, (0, τ) + J_tᵀ F, the toe reaction) against
    the floating model with the toe point's two constraints (KKT), with and without a torso force: the
    foot's and joints' accelerations and the reaction to round-off, the ZMP at the toe."""
    integ = ReferenceRotationIntegrator(biped, Controller(biped, rotating))
    for force in ((0.0, 0.0), (35.0, -20.0)):
        integ.set_force(force)
        for _ in range(3):
            s = rng.uniform(S_R, 1.0)
            qd, dqd, _ = rotating.path(s)
            q, dq = qd + rng.normal(size=6) * 0.03, dqd * 1.4 + rng.normal(size=6) * 0.2
            theta, dtheta = rng.uniform(0.0, 0.1), rng.normal() * 0.3
            x = np.r_[q, dq, s, 1.4, theta, dtheta]
            tau = rng.normal(size=6) * 30.0
            out = integ.sample(side, x, (tau, 0.0))
            ddtheta, ddq, R = _toe_kkt(biped, side, theta, q, dtheta, dq, tau, force)
            k1 = integ.derivative(side, x, (tau, 0.0))[0]
            np.testing.assert_allclose(k1[6:12], ddq, rtol=1e-10, atol=1e-9)
            assert k1[15] == pytest.approx(ddtheta, rel=1e-10, abs=1e-9)
            np.testing.assert_allclose((out.f_x, out.f_z), R, rtol=1e-10, atol=1e-8)
            assert -out.m_y / out.f_z == pytest.approx(biped.description.toe_x, rel=1e-14)


def _closed_loop(biped: Biped, controller: Controller, side: str):
    """dx/dt of the closed loop on (θ_f, q, θ̇_f, q̇, s, ṡ), each phase's plant independent of the
    simulator's: the flat phase by projecting the floating model (`Biped.support_floating`), the
    rotation phase by the toe-point KKT."""
    gait = controller.gait

    def flat(t, x):
        q, dq, s, ds = x[1:7], x[8:14], x[14], x[15]
        tau, sddot = controller.command(side, q, dq, s, ds)
        support = biped.support_floating(side, q, dq)
        ddq = np.linalg.solve(support.M, tau - support.h)
        return np.r_[0.0, dq, 0.0, ddq, ds, sddot]

    def rotation(t, x):
        theta, q, dtheta, dq, s, ds = x[0], x[1:7], x[7], x[8:14], x[14], x[15]
        out = controller.compute_rotation(side, theta, q, dtheta, dq, s, ds)
        ddtheta, ddq, _ = _toe_kkt(biped, side, theta, q, dtheta, dq, out.tau)
        return np.r_[dtheta, dq, ddtheta, ddq, ds, out.sddot]

    def at_s_r(t, x):
        return x[14] - gait.foot_rotation.start
    at_s_r.terminal = True
    return flat, rotation, at_s_r


@pytest.fixture(scope="module")
def independent(biped, rotating):
    """The closed loop from s = 0.75 on the path (ṡ = 1.5) by DOP853 (1e-9) with independent plants,
    switched at its own s = s_r event, for 0.06 s of the rotation phase: (start, t_r, flat, rotation)."""
    controller = Controller(Biped(), rotating)
    init = initial_state_on_path(rotating, s=0.75, sdot=1.5)
    flat, rotation, at_s_r = _closed_loop(biped, controller, "left")
    x0 = np.r_[0.0, init.q, 0.0, init.dq, init.s, init.ds]
    first = solve_ivp(flat, (0.0, 1.0), x0, method="DOP853", rtol=1e-9, atol=1e-9, events=at_s_r, dense_output=True)
    t_r = float(first.t_events[0][0])
    second = solve_ivp(rotation, (t_r, t_r + 0.06), first.y_events[0][0], method="DOP853", rtol=1e-9, atol=1e-9,
                       dense_output=True)
    return init, t_r, first.sol, second.sol


@pytest.mark.parametrize("route", [pytest.param("native", marks=needs_native), "reference"])
def test_the_rotation_phase_is_the_closed_loop_integrated_independently_across_s_r(rotating, independent, route):
    """The simulated walk against `independent`: the switch time, and θ_f, q, s, ṡ at every logged sample
    of both phases within RK4's error, which falls at least 3x as dt halves (measured from s = 0.7: q
    3.9e-8, 1.0e-8, 2.1e-9 rad and ṡ 1.2e-5, 2.3e-6, 4.4e-7 1/s at 1, 0.5, 0.25 ms: the finite-time
    feedback, not Lipschitz at e = 0, costs RK4 its order)."""
    init, t_r, flat, rotation = independent
    controller = Controller(Biped(), rotating)
    errors = {}
    for dt in (1e-3, 5e-4):
        run = Run.create(Biped(), controller, SimulationSettings(dt=dt, route=route))
        result = run.walk(init, 1)
        assert result.failure.reason == "scuffing" and result.failure.step == 0  # the fixture's end
        log = result.log
        rot = log.foot_pitch > 0.0
        assert np.all(log.s[rot] >= S_R) and np.all(log.s[~rot] < S_R)
        keep = log.t <= t_r + 0.06
        assert rot[keep].sum() > 0.05 / dt
        ref = np.array([(flat if t < t_r else rotation)(t) for t in log.t[keep]])
        errors[dt] = (abs(run.rotation_time - t_r),
                      max(np.max(np.abs(log.q[keep] - ref[:, 1:7])), np.max(np.abs(log.foot_pitch[keep] - ref[:, 0]))),
                      np.max(np.abs(log.ds[keep] - ref[:, 15])))
    coarse, fine = np.array(errors[1e-3]), np.array(errors[5e-4])
    assert np.all(coarse < (5e-9, 1e-7, 3e-5)) and np.all(fine < coarse / 3.0), errors


@needs_native
@pytest.mark.parametrize("case", ["continuous", "sampled", "disturbed"])
def test_both_routes_walk_the_rotation_phase_alike_sample_by_sample(biped, rotating, case):
    """The native route (`RotationStepper`) against the reference route over both phases of a step from
    5 mrad joint errors: continuous, sampled at 500 Hz with a torque limit that clips, and with a torso force and
    an impulsive push inside the rotation phase; tolerances as the flat phase's (`test_fastpath`)."""
    kwargs = {"continuous": {}, "sampled": dict(control_rate=500.0, torque_limit=140.0),
              "disturbed": dict(forces=(Force(0.35, 0.03, (30.0, -10.0)),), pushes=(Push(0, 0.9, (1.5, 0.0)),))}[case]
    controller = Controller(Biped(), rotating)
    init = initial_state_on_path(rotating, sdot=1.5, joint_error=0.005)
    runs = [Run.create(Biped(), controller, SimulationSettings(route=r, **kwargs)) for r in ("native", "reference")]
    fast, ref = (run.walk(init, 1) for run in runs)
    assert fast.failure.reason == ref.failure.reason == "scuffing", (fast.failure, ref.failure)
    assert fast.failure.time == pytest.approx(ref.failure.time, abs=1e-12)
    assert runs[0].rotation_time == pytest.approx(runs[1].rotation_time, abs=1e-13)
    lf, lr = fast.log, ref.log
    assert len(lf) == len(lr) and (lf.foot_pitch > 0).sum() > 80
    for name, atol in (("t", 1e-13), ("q", 1e-12), ("s", 1e-12), ("foot_pitch", 1e-12), ("swing_pose", 1e-12),
                       ("q_f", 1e-12), ("zmp", 1e-12), ("dq", 1e-9), ("ds", 1e-9), ("tau", 1e-6),
                       ("reaction", 1e-6)):
        np.testing.assert_allclose(getattr(lf, name), getattr(lr, name), rtol=0, atol=atol, err_msg=name)
    assert fast.saturated_samples == ref.saturated_samples == (25 if case == "sampled" else 0)
    assert len(fast.disturbances) == len(ref.disturbances) == (2 if case == "disturbed" else 0)
    for a, b in zip(fast.disturbances, ref.disturbances, strict=True):
        assert a.time == pytest.approx(b.time, abs=1e-12) and a.s == pytest.approx(b.s, abs=1e-12)
    if case == "disturbed":
        push = next(r for r in fast.disturbances if r.kind == "push")
        assert push.s == pytest.approx(0.9, abs=1e-12) and push.foot_pitch_rate_jump != 0.0


def test_the_log_of_the_rotation_phase_turns_the_foot_about_its_toe(biped, rotating):
    """Every sample after s_r: the ZMP is the toe's x, the floating configuration puts the stance sole at
    the logged pitch with its toe edge on the ground at (stance_x + toe_x, 0), and the toe reaction
    holds (R_z > 0); before s_r the foot is flat."""
    run = Run.create(Biped(), Controller(Biped(), rotating), SimulationSettings(route="reference"))
    log = run.walk(initial_state_on_path(rotating, sdot=1.5), 1).log
    toe_x = biped.description.toe_x
    rot = np.flatnonzero(log.foot_pitch > 0.0)
    assert np.all(log.foot_pitch[: rot[0]] == 0.0) and np.all(log.zmp[rot] == toe_x)
    assert np.all(log.reaction[rot, 1] > 0.0)
    for i in rot[::20]:
        x, z, pitch = biped.sole_pose("left", log.q_f[i])
        assert pitch == pytest.approx(log.foot_pitch[i], abs=1e-14)
        toe = np.array([x, z]) + toe_x * np.array([np.cos(pitch), -np.sin(pitch)])
        np.testing.assert_allclose(toe, (log.stance_x[i] + toe_x, 0.0), rtol=0, atol=1e-14)


@pytest.mark.parametrize("side", SIDES)
def test_the_impact_on_the_toe_balances_momentum_and_stops_the_landing_sole(biped, rotating, rng, side):
    """`toe_impact`: q̇_f⁻ keeps the stance toe point still, M_f (q̇_f⁺ - q̇_f⁻) = J₂ᵀ Λ and J₂ q̇_f⁺ = 0
    (Pinocchio's impulse dynamics checked against the KKT's rows), the old foot's lift speeds measured."""
    qd, dqd, _ = rotating.path(1.0)
    q, dq = qd + rng.normal(size=6) * 0.01, dqd * 1.3
    theta, dtheta = 0.05, 0.4
    result = toe_impact(biped, side, theta, q, dtheta, dq, stance_x=0.3, gait=rotating)
    model, data = biped.model, biped.data
    Jp, *_ = _toe_point(biped, side, result.q_f, result.v_f_before)
    np.testing.assert_allclose(Jp @ result.v_f_before, 0.0, atol=1e-13)
    landing = "right" if side == "left" else "left"
    J2 = biped.sole_jacobian(landing, result.q_f)
    M = pin.crba(model, data, result.q_f)
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(M @ (result.v_f_after - result.v_f_before), J2.T @ result.impulse, atol=1e-11)
    np.testing.assert_allclose(J2 @ result.v_f_after, 0.0, atol=1e-12)
    assert result.new_side == landing and result.sdot == pytest.approx(rotating.path_sdot(result.dq), rel=1e-15)


def test_a_push_on_the_toe_changes_the_momentum_by_the_impulses(biped, rotating, rng):
    """`toe_push_jump`: with P on the torso CoM and Λ at the toe, the linear momentum jumps by P + Λ and
    the angular momentum about the toe by (c_t - toe) × P (Pinocchio's centroidal momentum before and
    after), and the toe point stays still."""
    model, data = biped.model, biped.data
    qd, dqd, _ = rotating.path(0.9)
    q, dq, theta, dtheta = qd, dqd * 1.4, 0.02, 0.3
    P = np.array([12.0, -4.0])
    dQ, ground = toe_push_jump(biped, "left", theta, q, tuple(P))
    q_f = biped.toe_configuration("left", theta, q)
    T = biped.toe_velocity_map("left", q_f)
    toe = np.array([biped.description.toe_x, 0.0])

    def momentum(v):
        h = pin.computeCentroidalMomentum(model, data, q_f, v)
        c = data.com[0][[0, 2]]
        lin = h.linear[[0, 2]]
        return lin, h.angular[1] + ((c - toe)[1] * lin[0] - (c - toe)[0] * lin[1])  # L_toe = L_G + (c - toe) × p

    before = momentum(T @ np.r_[dtheta, dq])
    after = momentum(T @ (np.r_[dtheta, dq] + dQ))
    np.testing.assert_allclose(after[0] - before[0], P + ground[:2], rtol=0, atol=1e-11)
    pin.forwardKinematics(model, data, q_f)
    torso = 1  # the floating model's root joint carries the torso (the URDF's root link)
    lever = data.oMi[torso].act(model.inertias[torso].lever)[[0, 2]] - toe
    assert after[1] - before[1] == pytest.approx(lever[1] * P[0] - lever[0] * P[1], abs=1e-11)
    assert ground[2] == pytest.approx(-biped.description.toe_x * ground[1], rel=1e-15)


@pytest.fixture(scope="module")
def shipped_rotation(biped):
    """The shipped rotation gait (zmp_pathfollow/data/rotation_gait.json) and its two-phase analysis."""
    gait = load_gait(ROTATION_GAIT)
    return gait, analyse(biped, gait)


def test_the_rotation_gait_walks_its_analytic_two_phase_orbit(biped, shipped_rotation):
    """On the orbit (ṡ⁺*, no error) each simulated step ends at ṡ⁻* and lasts the analytic period; off
    it by 2 %, w⁻ - w* contracts by λ = δ² Φ₁ Φ₂ (measured at dt = 1 ms: ṡ⁻ 2.7e-5, durations 4.7e-7,
    λ 4.0e-5 and 1.7e-4 apart; the bounds are the issue's)."""
    gait, orbit = shipped_rotation
    assert orbit.admissible and orbit.foot_rotation is not None
    on = simulate(biped, Controller(Biped(), gait), initial_state_on_path(gait, sdot=orbit.sdot_after_impact), steps=3)
    assert on.status == "walking", on.failure
    for st in on.steps:
        assert st.sdot_before_impact == pytest.approx(orbit.sdot_before_impact, abs=1e-4)
        assert st.duration == pytest.approx(orbit.step_duration, abs=1e-4)
        assert st.rotation_start_time - st.t_start == pytest.approx(orbit.foot_rotation.start_time, abs=1e-4)
    off = simulate(biped, Controller(Biped(), gait),
                   initial_state_on_path(gait, sdot=1.02 * orbit.sdot_after_impact), steps=3)
    w = np.array([st.sdot_before_impact ** 2 for st in off.steps]) - orbit.sdot_before_impact ** 2
    np.testing.assert_allclose(w[1:] / w[:-1], orbit.eigenvalue, atol=1e-3)


def test_the_full_order_poincare_map_of_the_rotation_gait_has_lambda_as_its_only_eigenvalue(shipped_rotation):
    """The simulated step map (13 states after the impact) across both phases and the toe impact: its
    fixed point by Newton, its leading eigenvalue λ's to the integrator's error (measured 3.0e-4 at
    1 ms), the others an order below (measured 2.35e-4)."""
    gait, orbit = shipped_rotation
    result = poincare.analyse_poincare(Biped(), Controller(Biped(), gait), orbit, step_sizes=(1e-6,))
    assert result.fixed_point_residual <= poincare.FIXED_POINT_TOL
    mags = np.sort(np.abs(result.eigenvalues))[::-1]
    assert mags[0] == pytest.approx(orbit.eigenvalue, abs=1e-3) and mags[1] < 5e-4


def test_the_zmp_path_family_refuses_a_rotation_gait_naming_it(biped, shipped_rotation):
    """The speed regulator's family moves the whole linear ZMP path, which a rotation gait holds at the toe."""
    from zmp_pathfollow.errors import GaitError
    from zmp_pathfollow.speed import zmp_family
    with pytest.raises(GaitError, match="which the ZMP-path family does not take"):
        zmp_family(biped, shipped_rotation[0])


@pytest.mark.parametrize("route", [pytest.param("native", marks=needs_native), "reference"])
def test_a_measurement_delay_runs_on_across_the_switch_to_the_rotation_phase(rotating, route):
    """Delay(2) at 1 kHz: at every control instant, the switch at s_r among them, the law acts on the
    joints measured two instants before, the delay line carried into the rotation phase's layout (the
    joints are continuous there); the foot's pitch reaches the law exact."""
    run = Run.create(Biped(), Controller(Biped(), rotating),
                     SimulationSettings(control_rate=1000.0, delay=Delay(2), route=route))
    true, acted, pitch = [], [], []
    measure = run.measure

    def recording(side, x, measurements):
        out = measure(side, x, measurements)
        integ = run.integrator
        true.append(integ.roles(x)[0])
        acted.append(integ.roles(out)[0])
        pi = integ.PITCH_INDEX  # the reference route's flat state has no pitch slot
        pitch.append(tuple(float(v[pi]) if len(v) > pi else 0.0 for v in (x, out)))
        return out

    run.measure = recording
    result = run.walk(initial_state_on_path(rotating, sdot=1.5), 1)
    assert result.failure.reason == "scuffing" and (result.log.foot_pitch > 0).sum() > 100  # the fixture's end
    switch = next(i for i, (theta, _) in enumerate(pitch) if theta != 0.0) - 1  # the last flat-foot measurement
    assert switch > 100 and len(true) - switch > 100
    for i in range(2, len(true)):
        np.testing.assert_array_equal(acted[i], true[i - 2])
    assert all(theta == measured for theta, measured in pitch)


@pytest.mark.parametrize("route", [pytest.param("native", marks=needs_native), "reference"])
def test_the_grazing_search_takes_each_piece_of_the_switch_step_on_its_own_phase(rotating, route):
    """The grid step of the switch is made of flat pieces up to s_r and rotation pieces after it; the
    grazing search over it (and the step before) integrates each on its own phase's integrator and
    finds the swing foot above the ground, as the samples say."""
    run = Run.create(Biped(), Controller(Biped(), rotating), SimulationSettings(route=route))
    rotate, searched = run.rotate, []

    def switching(side, pieces, x_end, s_r, measurements):
        out = rotate(side, pieces, x_end, s_r, measurements)
        kept = out[1]
        phases = [run.integrator_at(p[2]) for p in kept]
        assert phases[0] is run.flat and phases[-1] is run.integrator is not run.flat
        assert float(kept[-1][0][run.flat.S_INDEX]) >= s_r > float(kept[0][0][run.flat.S_INDEX])
        searched.append(run.graze(side, kept))
        return out

    run.rotate = switching
    run.walk(initial_state_on_path(rotating, sdot=1.5), 1)
    assert searched == [None]


@pytest.fixture(scope="module")
def lighter(tmp_path_factory):
    """A plant whose torso is 10 % lighter than the controller's model: on the shipped rotation gait its
    ZMP runs ahead of l_d and reaches the toe before s_r (at s = 0.72 from the orbit)."""
    from zmp_pathfollow.description import DEFAULT_URDF
    from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
    return Biped(perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", 0.9)], tmp_path_factory.mktemp("rot") / "p.urdf"))


def test_a_plant_whose_zmp_reaches_the_toe_early_turns_its_foot_there_and_walks(lighter, shipped_rotation):
    """Where the plant's ZMP passes the toe before s_r, its foot turns about the toe under the flat
    phase's law (which wanted the ZMP on l_d, behind the toe) and the rotation law takes over at s_r:
    the torso 10 % lighter walks the shipped rotation gait (it failed "zmp_off_sole" at s = 0.723 when
    the foot could turn only at s_r), the same on both routes."""
    gait, orbit = shipped_rotation
    start = initial_state_on_path(gait, sdot=orbit.sdot_after_impact)
    runs = {route: Run.create(lighter, Controller(Biped(), gait), SimulationSettings(route=route))
            for route in ("native", "reference")}
    results = {route: run.walk(start, 2) for route, run in runs.items()}
    for result in results.values():
        assert result.status == "walking", result.failure
        log, s_r = result.log, gait.foot_rotation.start
        for st in result.steps:
            turned = (log.step == st.index) & (log.foot_pitch != 0.0)
            first = np.flatnonzero(turned)[0]
            assert log.s[first] < s_r and log.t[first] >= st.rotation_start_time  # before s_r
            assert np.all(log.zmp[turned] == lighter.description.toe_x)
            early = turned & (log.s < s_r)
            assert np.all(log.zmp_desired[early] < lighter.description.toe_x)  # the flat law's l_d, behind it
    fast, ref = results["native"].log, results["reference"].log
    assert len(fast) == len(ref)
    for name, atol in (("q", 1e-11), ("foot_pitch", 1e-11), ("s", 1e-11), ("zmp", 1e-12), ("reaction", 1e-6)):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=atol, err_msg=name)


def test_the_early_turn_is_the_closed_loop_integrated_independently(lighter, shipped_rotation):
    """From the lighter plant's own state at s = 0.6: DOP853 (1e-9) of the closed loop with independent
    plants, the flat foot until its ZMP (from the projected floating model's wrench) reaches the toe,
    the toe-point KKT under the flat law until s = s_r, then under the rotation law; the simulated tip
    time within 1e-7 s and θ_f, q, ṡ within RK4's error (measured 9.0e-8 rad and 1.1e-5 1/s at dt = 1 ms,
    1.5e-8 and 4.8e-7 at 0.5 ms)."""
    gait, orbit = shipped_rotation
    controller = Controller(Biped(), gait)
    toe_x = lighter.description.toe_x
    lead = simulate(lighter, controller, initial_state_on_path(gait, sdot=orbit.sdot_after_impact), steps=1).log
    k = int(np.searchsorted(lead.s, 0.6))
    start = InitialState("left", lead.q[k], lead.dq[k], float(lead.s[k]), float(lead.ds[k]))
    flat, rotation, at_s_r = _closed_loop(lighter, controller, "left")

    def early(t, x):
        theta, q, dtheta, dq, s, ds = x[0], x[1:7], x[7], x[8:14], x[14], x[15]
        tau, sddot = controller.command("left", q, dq, s, ds)
        ddtheta, ddq, _ = _toe_kkt(lighter, "left", theta, q, dtheta, dq, tau)
        return np.r_[dtheta, dq, ddtheta, ddq, ds, sddot]

    def at_toe(t, x):
        q, dq, s, ds = x[1:7], x[8:14], x[14], x[15]
        tau, _ = controller.command("left", q, dq, s, ds)
        support = lighter.support_floating("left", q, dq)
        _, f_z, m_y = support.wrench(np.linalg.solve(support.M, tau - support.h))
        return -m_y / f_z - toe_x
    at_toe.terminal = True

    x0 = np.r_[0.0, start.q, 0.0, start.dq, start.s, start.ds]
    tol = dict(method="DOP853", rtol=1e-9, atol=1e-9, dense_output=True)
    one = solve_ivp(flat, (0.0, 1.0), x0, events=at_toe, **tol)
    t_c = float(one.t_events[0][0])
    two = solve_ivp(early, (t_c, 1.0), one.y_events[0][0], events=at_s_r, **tol)
    t_r = float(two.t_events[0][0])
    three = solve_ivp(rotation, (t_r, t_r + 0.03), two.y_events[0][0], **tol)
    errors = {}
    for dt in (1e-3, 5e-4):
        run = Run.create(lighter, controller, SimulationSettings(dt=dt))
        log = run.walk(start, 1).log
        assert run.rotation_time == pytest.approx(t_c, abs=1e-7)
        keep = log.t <= t_r + 0.03
        ref = np.array([(one.sol if t < t_c else two.sol if t < t_r else three.sol)(t) for t in log.t[keep]])
        errors[dt] = np.array((max(np.max(np.abs(log.q[keep] - ref[:, 1:7])),
                                   np.max(np.abs(log.foot_pitch[keep] - ref[:, 0]))),
                               np.max(np.abs(log.ds[keep] - ref[:, 15]))))
    assert np.all(errors[1e-3] < (2e-7, 3e-5)) and np.all(errors[5e-4] < errors[1e-3] / 3.0), errors


def test_a_delayed_controller_turns_the_foot_early_the_same_on_both_routes(shipped_rotation):
    """A one-period measurement delay at 1 kHz from the walk's start (0.03 rad errors, ṡ off the orbit)
    brings the ZMP to the toe just before s_r in six of eight steps: the foot turns there, inside a grid step or
    (steps 4, 6, 7) at the control instant whose new command moved the ZMP, the instant that saw it redone
    on the turned foot with its measurement (no second draw), and the walk goes on, equal on both routes
    (it failed `zmp_off_sole` at s = 0.7483 when the foot could turn only at s_r)."""
    from zmp_pathfollow import walk
    gait, orbit = shipped_rotation
    controller = Controller(Biped(), gait)
    sdot0 = walk.default_sdot0(Biped(), gait, orbit, 0.7)
    start = initial_state_on_path(gait, sdot=sdot0, joint_error=walk.initial_joint_error(controller, "left", 0.03,
                                                                                         sdot0))
    logs = []
    for route in ("native", "reference"):
        result = Run.create(Biped(), controller, SimulationSettings(control_rate=1000.0, delay=Delay(1),
                                                                    route=route)).walk(start, 8)
        assert result.status == "walking", result.failure
        log = result.log
        early = [st.index for st in result.steps  # s where the foot began to turn, below s_r
                 if np.interp(st.rotation_start_time, log.t[log.step == st.index], log.s[log.step == st.index])
                 < gait.foot_rotation.start]
        assert early == [0, 1, 2, 4, 6, 7]  # steps 3 and 5 reach s_r first
        at_sample = [st.index for st in result.steps if st.rotation_start_time in set(log.t.tolist())]
        assert at_sample == [4, 6, 7]
        logs.append(log)
    for name in ("q", "foot_pitch", "s"):
        np.testing.assert_allclose(getattr(logs[0], name), getattr(logs[1], name), rtol=0, atol=1e-11, err_msg=name)
