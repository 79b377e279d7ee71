"""The fast path equals the reference path to round-off: native terms, three forward dynamics (welded
ABA, Cholesky, floating KKT), the extension's copies of the models against Pinocchio's Python ones,
its control law against `Controller.compute`, its grid sample and RK4 step against the reference
route's, the vectorised configurations, and whole simulated steps (native route against reference)."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers_gait import ik_gait
from helpers_native import needs_native

from zmp_pathfollow import native
from zmp_pathfollow.controller import Controller, ControllerParams
from zmp_pathfollow.disturbance import Delay, Force, Push, SensorNoise
from zmp_pathfollow.errors import ControlError, ModelError, OptionError
from zmp_pathfollow.gait import DEFAULT_GAIT, Gait, load_gait
from zmp_pathfollow.model import PLANAR_ROWS, Biped, StanceModel, heel_toe_heights
from zmp_pathfollow.simulate import (
    NativeIntegrator,
    ReferenceIntegrator,
    Run,
    initial_state_on_path,
    sample_passes,
    simulate,
    solve_spd,
)

pytestmark = needs_native

SIDES = ("left", "right")
KNEE_ERROR = np.array([0.0, 0.05, 0.0, 0.0, 0.05, 0.0])
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _state(rng: np.random.Generator):
    return rng.normal(size=6) * 0.3, rng.normal(size=6), rng.normal(size=6) * 30.0


def _native9(v: np.ndarray) -> np.ndarray:
    return np.concatenate((np.zeros(3), StanceModel.to_native(v)))


_native_state = native.native_state


def test_the_native_layers_constants_are_the_extensions():
    """native.py names the state layout and modes without importing the extension (it is optional):
    they must be the numbers the extension was compiled with."""
    from zmp_pathfollow import _stepper
    assert native.STATE_SIZE == _stepper.STATE_SIZE
    assert (native.CONTINUOUS, native.HOLD, native.CONTROL_AND_HOLD) == (
        _stepper.CONTINUOUS, _stepper.HOLD, _stepper.CONTROL_AND_HOLD)
    assert native.Singular is _stepper.Singular


def test_native_map_is_a_signed_permutation_and_an_involution(rng):
    q = rng.normal(size=(4, 6))
    S = StanceModel.to_native(np.eye(6))
    np.testing.assert_array_equal(S, S.T)
    np.testing.assert_array_equal(S @ S, np.eye(6))
    np.testing.assert_array_equal(StanceModel.from_native(StanceModel.to_native(q)), q)
    np.testing.assert_array_equal(StanceModel.to_native(q), q @ S.T)


@pytest.mark.parametrize("side", SIDES)
def test_native_terms_are_the_projected_floating_dynamics_in_native_coordinates(biped, rng, side):
    """M_f[3:, 3:] = S M S, h_f[3:] = S h, M_f[:3, 3:] = W S, h_f[:3] = w against `support_floating`."""
    stance = biped.stance_model(side)
    S = StanceModel.to_native(np.eye(6))
    for _ in range(3):
        q, dq, _ = _state(rng)
        ref = biped.support_floating(side, q, dq)
        Mf, hf = stance.native_terms(_native9(q), _native9(dq))
        np.testing.assert_allclose(Mf[3:, 3:], S @ ref.M @ S, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(hf[3:], S @ ref.h, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(Mf[:3, 3:], ref.W @ S, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(hf[:3], ref.w, rtol=1e-11, atol=1e-10)


def _floating_kkt(biped: Biped, side: str, q, dq, tau) -> tuple[np.ndarray, np.ndarray]:
    """q̈ (role order) and λ from the floating model's KKT system with the stance sole as a bilateral contact:
    [M_f J_cᵀ; J_c 0] [q̈_f; -λ] = [Sᵀτ - h_f; -J̇_c q̇_f]."""
    model, data = biped.model, biped.data
    fs = biped.floating_state(side, q, dq)
    Mf = pin.crba(model, data, fs.q_f).copy()
    hf = pin.nonLinearEffects(model, data, fs.q_f, fs.v_f).copy()
    J = biped.sole_jacobian(side, fs.q_f)
    pin.forwardKinematics(model, data, fs.q_f, fs.v_f, np.zeros(model.nv))
    acc = pin.getFrameClassicalAcceleration(model, data, biped.sole_frame_id(side), _LWA)
    gamma = np.array([acc.linear[0], acc.linear[2], acc.angular[1]])
    idx = biped.joint_indices(side)
    tau_f = np.zeros(model.nv)
    tau_f[idx] = tau
    K = np.block([[Mf, J.T], [J, np.zeros((3, 3))]])
    sol = np.linalg.solve(K, np.concatenate((tau_f - hf, -gamma)))
    # J_cᵀ λ acts on the base; λ at the sole origin in world axes is the contact wrench
    return sol[:model.nv][idx], -sol[model.nv:]


@pytest.mark.parametrize("side", SIDES)
def test_welded_aba_equals_cholesky_and_floating_kkt(biped, rng, side):
    stance = biped.stance_model(side)
    for _ in range(3):
        q, dq, tau = _state(rng)
        ddy = stance.native_forward_dynamics(StanceModel.to_native(q), StanceModel.to_native(dq),
                                             StanceModel.to_native(tau))
        ddq_aba = StanceModel.from_native(ddy)
        support = biped.support(side, q, dq)
        ddq_chol = solve_spd(support.M, tau - support.h)
        ddq_kkt, lam_kkt = _floating_kkt(biped, side, q, dq, tau)
        np.testing.assert_allclose(ddq_aba, ddq_chol, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(ddq_aba, ddq_kkt, rtol=1e-9, atol=1e-8)
        # the plant's ground wrench by RNEA at its own q̈ equals the KKT multiplier and W q̈ + w
        lam = stance.native_wrench(_native9(q), _native9(dq), np.concatenate((np.zeros(3), ddy)))[:3]
        np.testing.assert_allclose(lam, support.wrench(ddq_chol), rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(lam, lam_kkt, rtol=1e-9, atol=1e-7)
        # the KKT route is a real third route only if the sole Jacobian's planar rows are (ẋ, ż, ω_y):
        # they must be the central difference of the sole's planar pose along a random velocity
        q_f = biped.configuration(side, q)
        v_f = rng.normal(size=biped.model.nv)
        eps = 1e-6
        rate = (biped.sole_pose(side, q_f + eps * v_f) - biped.sole_pose(side, q_f - eps * v_f)) / (2 * eps)
        np.testing.assert_allclose(biped.sole_jacobian(side, q_f) @ v_f, rate, rtol=0, atol=1e-8)
        pin.computeJointJacobians(biped.model, biped.data, q_f)
        full = pin.getFrameJacobian(biped.model, biped.data, biped.model.getFrameId(f"{side}_sole"), _LWA)
        out_of_plane = [r for r in range(6) if r not in PLANAR_ROWS]
        np.testing.assert_array_equal(full[out_of_plane], 0.0)


@pytest.mark.parametrize("side", SIDES)
def test_native_swing_pose_equals_the_floating_models(biped, rng, side):
    q, dq, _ = _state(rng)
    np.testing.assert_allclose(biped.stance_model(side).native_swing_pose(StanceModel.to_native(q)),
                               biped.support_floating(side, q, dq).swing_pose, rtol=0, atol=1e-12)


def test_vectorised_configurations_equal_row_by_row(biped, rng):
    for side in SIDES:
        q = rng.normal(size=(40, 6))
        sx = rng.normal(size=40)
        ref = np.array([biped.configuration(side, row, x) for row, x in zip(q, sx, strict=True)])
        np.testing.assert_allclose(biped.configurations(side, q, sx), ref, rtol=0, atol=1e-13)


def test_path_stack_is_the_signed_path_and_its_derivatives(rng):
    gait = ik_gait()
    stack = native.path_stack(gait)
    for s in rng.uniform(0.0, 1.0, size=5):
        powers = s ** np.arange(gait.degree, -1, -1, dtype=float)
        for block, ref in zip(np.split(stack @ powers, 3), gait.path(s), strict=True):
            np.testing.assert_allclose(block, StanceModel.to_native(ref), rtol=1e-13, atol=1e-13)


def test_the_hot_path_test_passes_exactly_the_samples_check_passes(biped, rng):
    """`sample_passes` (the loop's test) against `ContactMonitor.check` on samples scattered across every
    bound: whenever `check` finds a failure the test fails too, and on finite samples they agree both ways."""
    monitor = Run.create(biped, Controller(biped, ik_gait())).monitor
    limits = monitor.limits
    specials = np.array([np.nan, np.inf, -np.inf])
    for trial in range(20000):
        r_x, r_z = rng.normal(0, 300), rng.normal(300, 300)
        zmp, ds, z, pitch = rng.uniform(-0.1, 0.25), rng.normal(0.5, 1.0), rng.normal(0.01, 0.02), rng.normal(0, 0.1)
        s, t = rng.uniform(0.0, 1.2), rng.uniform(0.0, 3.2)
        values = [r_x, r_z, zmp, ds, z, pitch, s]
        if trial % 10 == 0:  # NaN and ±inf in one input (not the pitch: samples come from finite states)
            values[rng.choice([0, 1, 2, 3, 4, 6])] = rng.choice(specials)
        r_x, r_z, zmp, ds, z, pitch, s = values
        ratio = abs(r_x) / r_z if r_z > 0.0 else np.inf
        ok = sample_passes(r_z, zmp, ratio, ds, min(heel_toe_heights(z, pitch, monitor.heel_x, monitor.toe_x)), t, s,
                           limits)
        failure = monitor.check(t, 0, t, s, ds, r_x, r_z, zmp, ratio, z, pitch)
        assert not (ok and failure is not None), (values, failure)
        if np.all(np.isfinite(values)):
            assert ok == (failure is None), (values, failure)


@pytest.mark.parametrize("side", SIDES)
def test_native_law_equals_controller_compute(biped, rng, side):
    gait = ik_gait()
    ctrl = Controller(biped, gait)
    law = ctrl.native(side)
    for s, ds in ((0.0, 1.2), (0.37, 1.5), (0.9, 0.8)):
        qd, dqd, _ = gait.path(s)
        q, dq = qd + rng.normal(size=6) * 0.03, dqd * ds + rng.normal(size=6) * 0.3
        ref = ctrl.compute(side, q, dq, s, ds)
        tau, sddot = law.command(_native_state(q, dq, s, ds))
        assert sddot == pytest.approx(ref.sddot, rel=1e-12, abs=1e-11)
        np.testing.assert_allclose(StanceModel.from_native(tau), ref.tau, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("side", SIDES)
def test_extension_models_are_copies_of_the_pinocchio_models(biped, rng, side):
    """crba, nonLinearEffects, ABA and the swing sole placement of the extension's rebuilt models against
    Pinocchio's Python bindings on the original models, at random states."""
    stance = biped.stance_model(side)
    for model, frame in ((stance.model, stance.swing_sole_id), (stance.welded, stance.welded_swing_sole_id)):
        copy, data = native.native_model(model), model.createData()
        assert (copy.nq, copy.nv) == (model.nq, model.nv)
        for _ in range(3):
            q, v, tau = rng.normal(size=model.nq), rng.normal(size=model.nv), rng.normal(size=model.nv) * 30.0
            np.testing.assert_allclose(copy.crba(q), pin.crba(model, data, q), rtol=1e-14, atol=1e-14)
            np.testing.assert_allclose(copy.nonlinear_effects(q, v), pin.nonLinearEffects(model, data, q, v),
                                       rtol=1e-14, atol=1e-13)
            np.testing.assert_allclose(copy.aba(q, v, tau), pin.aba(model, data, q, v, tau), rtol=1e-12, atol=1e-11)
            pin.forwardKinematics(model, data, q)
            np.testing.assert_allclose(copy.frame_placement(q, frame),
                                       pin.updateFramePlacement(model, data, frame).homogeneous, rtol=0, atol=1e-15)


def test_a_joint_the_extension_cannot_copy_is_refused_by_name():
    model = pin.Model()
    model.addJoint(0, pin.JointModelRevoluteUnaligned(np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)), pin.SE3.Identity(),
                   "tilted")
    with pytest.raises(ModelError, match="'tilted' is a JointModelRevoluteUnaligned"):
        native.native_model(model)


def test_frames_keep_their_indices_when_names_repeat_across_types(rng):
    """Pinocchio's addFrame merges frames of one name and type, not of one name: the copy keeps each
    frame's type so that every index means the same frame; a spec that repeats name and type is refused."""
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j")
    for kind, z in ((pin.FrameType.BODY, 0.1), (pin.FrameType.JOINT, 0.2), (pin.FrameType.OP_FRAME, 0.3)):
        model.addFrame(pin.Frame("foo", joint, pin.SE3(np.eye(3), np.array([0.0, 0.0, z])), kind), False)
    copy, data = native.native_model(model), model.createData()
    q = rng.normal(size=1)
    pin.forwardKinematics(model, data, q)
    for frame in range(1, model.nframes):
        np.testing.assert_allclose(copy.frame_placement(q, frame),
                                   pin.updateFramePlacement(model, data, frame).homogeneous, rtol=0, atol=1e-15)
    joints, frames, armature, gravity = native.model_spec(model)
    with pytest.raises(native._stepper.ModelError, match="'foo' repeats the name and type"):
        native._stepper.Model(joints, frames + frames[-1:], armature, gravity)
    with pytest.raises(IndexError):
        copy.frame_placement(q, model.nframes)


def test_armature_is_copied_and_tells_the_dynamics_apart(biped, rng):
    base = biped.stance_model("left").welded
    geared = base.copy()
    geared.armature = np.full(geared.nv, 0.05)
    q = rng.normal(size=geared.nq)
    np.testing.assert_allclose(native.native_model(geared).crba(q), pin.crba(geared, geared.createData(), q),
                               rtol=1e-14, atol=1e-14)
    assert not native.same_dynamics(base, geared)


def test_same_dynamics_tells_identical_models_from_different_masses(tmp_path):
    from zmp_pathfollow.description import DEFAULT_URDF
    path = tmp_path / "heavy.urdf"
    path.write_text(DEFAULT_URDF.read_text().replace('<mass value="17.0"/>', '<mass value="17.000001"/>'))
    a, b, heavy = Biped(), Biped(), Biped(path)
    assert native.same_dynamics(a.stance_model("left").model, b.stance_model("left").model)
    gait = ik_gait()
    assert NativeIntegrator(b, Controller(a, gait)).stepper.shared
    assert not NativeIntegrator(heavy, Controller(a, gait)).stepper.shared
    assert not native.same_dynamics(a.stance_model("left").model, heavy.stance_model("left").model)
    assert not native.same_dynamics(a.stance_model("left").model, a.stance_model("left").welded)


@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("control_rate", [None, 1000.0])
def test_extension_sample_and_rk4_step_equal_the_reference_route(biped, rng, shared, control_rate):
    """One grid sample (τ, wrench, swing sole) and one RK4 step of the extension against the reference
    route's `sample` and `rk4` in role order, with the plant sharing the controller's terms (Cholesky)
    and with its own (ABA), continuous and held."""
    gait = ik_gait()
    ctrl = Controller(biped, gait)
    stepper = NativeIntegrator(biped, ctrl, share=shared).stepper
    assert stepper.shared == shared  # the fixture's biped is the controller's
    ref = ReferenceIntegrator(biped, ctrl)
    for i, side in enumerate(SIDES):
        qd, dqd, _ = gait.path(0.4)
        q, dq = qd + rng.normal(size=6) * 0.03, dqd * 1.3 + rng.normal(size=6) * 0.3
        x = _native_state(q, dq, 0.4, 1.3)
        xr = np.concatenate((q, dq, (0.4, 1.3)))
        sampled = control_rate is not None
        out = stepper.advance(i, x, 1e-3, native.CONTROL_AND_HOLD if sampled else native.CONTINUOUS)
        out_r = ref.advance(side, xr, 1e-3, None, sampled)
        assert out.finite and out_r.finite
        np.testing.assert_allclose(StanceModel.from_native(out.tau), out_r.tau, rtol=1e-12, atol=1e-9)
        assert out.sddot == pytest.approx(out_r.sddot, rel=1e-12, abs=1e-11)
        np.testing.assert_allclose((out.f_x, out.f_z, out.m_y), (out_r.f_x, out_r.f_z, out_r.m_y), rtol=1e-12,
                                   atol=1e-9)
        np.testing.assert_allclose((out.sole_x, out.sole_z, out.pitch), (out_r.sole_x, out_r.sole_z, out_r.pitch),
                                   rtol=0, atol=1e-14)
        x_new, xr_new = out.x, out_r.x
        np.testing.assert_allclose(StanceModel.from_native(x_new[native.Y0:native.Y0 + 6]), xr_new[:6], rtol=0,
                                   atol=1e-14)
        np.testing.assert_allclose(StanceModel.from_native(x_new[native.DY0:native.DY0 + 6]), xr_new[6:12],
                                   rtol=0, atol=1e-11)
        np.testing.assert_allclose(x_new[native.S_IDX:], xr_new[12:], rtol=0, atol=1e-12)
        assert np.all(x_new[:3] == 0.0) and np.all(x_new[9:12] == 0.0)  # the root stays at rest
        # the touchdown search's step recomputes the first stage as the grid sample did: the same bits
        held = (native.HOLD, out.tau, out.sddot) if sampled else (native.CONTINUOUS,)
        np.testing.assert_array_equal(stepper.step(i, x, 1e-3, *held).x, x_new)
        assert stepper.swing_height(i, x_new) == pytest.approx(ref.swing_height(side, xr_new), abs=1e-14)
        bad = x.copy()
        bad[native.DY0] = np.inf
        assert not stepper.advance(i, bad, 1e-3, native.HOLD, out.tau, out.sddot).finite


def test_native_law_raises_where_compute_raises(biped):
    base = ik_gait()
    q = base.path(0.0)[0]
    a, _ = biped.support("left", q, np.zeros(6)).zmp_row(base.zmp(0.0))
    tangent = np.ones(6) - a * (a @ np.ones(6)) / (a @ a)  # ⟂ the ZMP row at this state
    for gait in (Gait(coefficients=np.column_stack((tangent, q)), zmp_start=base.zmp_start, zmp_end=base.zmp_end),
                 Gait(coefficients=np.column_stack((np.zeros(6), q)), zmp_start=0.0, zmp_end=0.0)):
        ctrl = Controller(biped, gait)
        with pytest.raises(ControlError) as ref:
            ctrl.compute("left", q, np.zeros(6), 0.0, 1.0)
        with pytest.raises(ControlError) as fast:
            ctrl.native("left").command(_native_state(q, np.zeros(6), 0.0, 1.0))
        assert fast.value.s == ref.value.s == 0.0
        assert abs(fast.value.value) < 1e-9 and "denominator" in str(fast.value)


def test_native_law_reports_a_singular_law_as_compute_does_away_from_s_0(biped):
    """A path through q at s = 0.3 whose tangent is ⟂ to the ZMP row there: both routes name s and den."""
    base = ik_gait()
    s0 = 0.3
    q = base.path(s0)[0]
    a, _ = biped.support("left", q, np.zeros(6)).zmp_row(base.zmp(s0))
    tangent = np.ones(6) - a * (a @ np.ones(6)) / (a @ a)
    gait = Gait(coefficients=np.column_stack((tangent, q - s0 * tangent)), zmp_start=base.zmp_start,
                zmp_end=base.zmp_end)
    ctrl = Controller(biped, gait)
    with pytest.raises(ControlError) as ref:
        ctrl.compute("left", q, np.zeros(6), s0, 1.0)
    with pytest.raises(ControlError) as fast:
        ctrl.native("left").command(_native_state(q, np.zeros(6), s0, 1.0))
    assert fast.value.s == ref.value.s == s0
    assert "at s = 0.300000" in str(fast.value) and abs(fast.value.value) < 1e-12
    assert fast.value.value == pytest.approx(ref.value.value, abs=1e-12)


@pytest.mark.parametrize("control_rate", [None, 1000.0, 250.0])
def test_a_singular_law_ends_both_routes_with_the_same_failure(biped, control_rate):
    """q_d' = 0: eq. 28 has no solution anywhere; a start at s = 0.3 fails at once, named the same way."""
    q = ik_gait().path(0.3)[0]
    still = Controller(biped, Gait(coefficients=np.column_stack((np.zeros(6), q)), zmp_start=0.0, zmp_end=0.0))
    init = initial_state_on_path(still.gait, sdot=1.0, s=0.3)
    fast = simulate(biped, still, init, steps=1, control_rate=control_rate)
    ref = simulate(biped, still, init, steps=1, control_rate=control_rate, route="reference")
    assert fast.failure == ref.failure
    assert fast.failure.reason == "control_singular" and "at s = 0.300000" in fast.failure.message


def test_native_route_follows_a_controller_changed_between_steps(biped):
    """New gains from `on_step` take effect at the next step on both routes."""
    gait = ik_gait()
    runs = []
    for route in ("native", "reference"):
        ctrl = Controller(biped, gait)

        def retune(record, ctrl=ctrl):
            ctrl.params = ControllerParams(nu=0.6)

        init = initial_state_on_path(gait, sdot=1.5, joint_error=KNEE_ERROR)
        runs.append(simulate(biped, ctrl, init, steps=2, on_step=retune, route=route))
    fast, ref = runs
    assert fast.status == ref.status == "walking"
    assert fast.steps[1].sdot_before_impact == pytest.approx(ref.steps[1].sdot_before_impact, abs=1e-11)


@pytest.mark.parametrize("control_rate", [None, 250.0])
def test_simulated_steps_native_equal_reference(biped, control_rate):
    """Two steps with the impact between, from 0.05 rad knee errors (every term of ψ active). Round-off
    differences of the two routes (1e-15) stay at round-off in q; τ and the wrench (about 1e2) agree to
    ~1e-8, the finite-time feedback's amplification of round-off near e = 0."""
    gait = ik_gait()
    ctrl = Controller(Biped(), gait)
    init = initial_state_on_path(gait, sdot=1.5, joint_error=KNEE_ERROR)
    fast = simulate(biped, ctrl, init, steps=2, control_rate=control_rate)
    ref = simulate(biped, ctrl, init, steps=2, control_rate=control_rate, route="reference")
    assert fast.status == ref.status == "walking", (fast.failure, ref.failure)
    assert len(fast.log) == len(ref.log)
    lf, lr = fast.log, ref.log
    np.testing.assert_array_equal(lf.stance_side, lr.stance_side)
    np.testing.assert_array_equal(lf.step, lr.step)
    for name, atol in (("t", 1e-13), ("q", 1e-12), ("s", 1e-12), ("swing_pose", 1e-12), ("q_f", 1e-12),
                       ("zmp", 1e-12), ("zmp_desired", 1e-12), ("stance_x", 1e-12), ("dq", 1e-9),
                       ("ds", 1e-9), ("tau", 1e-6), ("reaction", 1e-6)):
        np.testing.assert_allclose(getattr(lf, name), getattr(lr, name), rtol=0, atol=atol, err_msg=name)
    for a, b in zip(fast.steps, ref.steps, strict=True):
        assert a.duration == pytest.approx(b.duration, abs=1e-13)
        assert a.sdot_before_impact == pytest.approx(b.sdot_before_impact, abs=1e-11)
        assert a.sdot_after_impact == pytest.approx(b.sdot_after_impact, abs=1e-11)
        np.testing.assert_allclose(a.impulse, b.impulse, rtol=0, atol=1e-10)
        assert a.max_zmp_error == pytest.approx(b.max_zmp_error, abs=1e-12)
    np.testing.assert_allclose(fast.final.q, ref.final.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.final.dq, ref.final.dq, rtol=0, atol=1e-9)


@pytest.mark.parametrize("control_rate", [None, 1000.0, 250.0])
def test_plant_with_other_masses_runs_the_same_on_both_routes(tmp_path, control_rate):
    """The plant's own models carry its own masses: a 20 kg torso under the 17 kg controller model."""
    from zmp_pathfollow.description import DEFAULT_URDF
    text = DEFAULT_URDF.read_text()
    path = tmp_path / "heavy.urdf"
    path.write_text(text.replace('<mass value="17.0"/>', '<mass value="20.0"/>'))
    heavy, gait = Biped(path), ik_gait()
    ctrl = Controller(Biped(), gait)
    init = initial_state_on_path(gait, sdot=1.5)
    fast = simulate(heavy, ctrl, init, steps=1, control_rate=control_rate)
    ref = simulate(heavy, ctrl, init, steps=1, control_rate=control_rate, route="reference")
    assert fast.status == ref.status == "walking"
    assert fast.steps[0].max_zmp_error > 1e-4  # the model error is there...
    assert fast.steps[0].max_zmp_error == pytest.approx(ref.steps[0].max_zmp_error, rel=1e-9)  # ...on both
    np.testing.assert_allclose(fast.log.q, ref.log.q, rtol=0, atol=1e-12)


def test_unknown_route_is_refused(biped):
    gait = ik_gait()
    with pytest.raises(OptionError, match="route"):
        simulate(biped, Controller(biped, gait), initial_state_on_path(gait, sdot=1.5), steps=1, route="fast")


def test_native_law_follows_a_replaced_gait_or_gains(biped, rng):
    gait = ik_gait()
    ctrl = Controller(biped, gait)
    first = ctrl.native("left")
    assert ctrl.native("left") is first
    ctrl.params = ControllerParams(nu=0.5, epsilon=0.2)
    ctrl.gait = ik_gait(zmp_start=-0.02, zmp_end=0.03)
    law = ctrl.native("left")
    assert law is not first
    qd, dqd, _ = ctrl.gait.path(0.4)
    q, dq = qd + rng.normal(size=6) * 0.03, dqd * 1.3 + rng.normal(size=6) * 0.3
    tau, sddot = law.command(_native_state(q, dq, 0.4, 1.3))
    ref = ctrl.compute("left", q, dq, 0.4, 1.3)
    assert sddot == pytest.approx(ref.sddot, rel=1e-12, abs=1e-11)
    np.testing.assert_allclose(StanceModel.from_native(tau), ref.tau, rtol=1e-12, atol=1e-10)


def _rotation_gait():
    return load_gait(DEFAULT_GAIT.parent / "rotation_gait.json")


_LOOP_CASES = {
    # name: (gait maker, initial state's ṡ and joint error, steps, settings)
    "continuous": ("ik", 1.5, KNEE_ERROR, 2, {}),
    "sampled 500 Hz, clipped torques, log every 3": ("ik", 1.5, KNEE_ERROR, 2,
                                                  dict(control_rate=500.0, torque_limit=140.0, log_every=3)),
    "pushes and forces": ("ik", 1.5, 0.003, 2, dict(
        pushes=(Push(0, 0.4, (3.0, 0.0)), Push(1, 0.3, (2.0, 0.0), duration=0.01)),
        forces=(Force(0.3505, 0.03, (30.0, -10.0)),))),
    "noise and delay at 250 Hz": ("ik", 1.5, 0.003, 2, dict(
        control_rate=250.0, noise=SensorNoise(q_std=1e-4, dq_std=1e-3, seed=3), delay=Delay(1))),
    "noise and delay at 1 kHz, measured at every sample": ("ik", 1.5, 0.003, 2, dict(
        control_rate=1000.0, noise=SensorNoise(q_std=1e-4, dq_std=1e-3, seed=4), delay=Delay(2))),
    "rotation gait, sampled, pushed": ("rotation", None, 0.002, 2, dict(
        control_rate=500.0, pushes=(Push(0, 0.9, (1.5, 0.0)),))),
    "rotation gait, noise and delay": ("rotation", None, 0.002, 2, dict(
        control_rate=500.0, noise=SensorNoise(q_std=1e-4, dq_std=1e-3, seed=5), delay=Delay(2))),
    "falls back (fell_back)": ("ik", 0.3, 0.0, 1, {}),
    "slips (slip), sampled": ("ik", 1.5, 0.0, 1, dict(mu=0.2, control_rate=1000.0)),
}


def _assert_same_walk(fast, slow) -> None:
    """Two walks are the same bit for bit: status, failure, counts, every logged array, step record and
    its `ImpactResult`, disturbance and the final state."""
    assert (fast.status, fast.failure, fast.rhs_evaluations, fast.saturated_samples) == (
        slow.status, slow.failure, slow.rhs_evaluations, slow.saturated_samples)
    for name in fast.log.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(fast.log, name), getattr(slow.log, name), err_msg=name)
    assert len(fast.steps) == len(slow.steps)
    for a, b in zip(fast.steps, slow.steps, strict=True):
        for name in a.__dataclass_fields__:
            if name != "impact":
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        for name in a.impact.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(a.impact, name), getattr(b.impact, name), err_msg=name)
    assert [(d.time, d.s) for d in fast.disturbances] == [(d.time, d.s) for d in slow.disturbances]
    if fast.final is not None:
        np.testing.assert_array_equal(fast.final.dq, slow.final.dq)


@pytest.mark.parametrize("case", list(_LOOP_CASES))
def test_the_native_loop_walks_bit_for_bit_as_one_call_per_sample(biped, case):
    """`SimulationSettings.native_loop`: the grid samples run in one extension call per stretch between
    the samples Python handles give every logged array, step record, disturbance, failure and count
    exactly (np.array_equal) as one extension call per sample; and the loop ran most samples."""
    from zmp_pathfollow import analysis
    from zmp_pathfollow.simulate import SimulationSettings
    kind, sdot, error, steps, kwargs = _LOOP_CASES[case]
    gait = ik_gait() if kind == "ik" else _rotation_gait()
    if sdot is None:
        sdot = analysis.analyse(Biped(), gait).sdot_after_impact
    init = initial_state_on_path(gait, sdot=sdot, joint_error=error)
    runs, results = [], []
    for native_loop in (True, False):
        run = Run.create(biped, Controller(Biped(), gait), SimulationSettings(native_loop=native_loop, **kwargs))
        runs.append(run)
        results.append(run.walk(init, steps))
    fast, slow = results
    _assert_same_walk(fast, slow)
    if "torque_limit" in kwargs:
        assert fast.saturated_samples > 0  # the limit clipped commands inside the loop's stretches
    # every grid sample but the events' is the loop's, the control instants under noise and delay too
    grid = len(fast.log) * kwargs.get("log_every", 1)
    assert runs[1].native_samples == 0 and runs[0].native_samples > 0.9 * grid, (runs[0].native_samples, grid)


def test_a_log_table_that_fills_mid_step_grows_and_the_walk_stays_the_same(biped, monkeypatch):
    """A run that reserves 10 rows of the log's table and grows it by 64 (`LOG_MAX_ROWS`, `LOG_CHUNK`):
    the native loop stops where the table is full (STOP_FULL), Python runs that sample and the next
    call has room, so the walk is one call per sample's bit for bit, its log every row of it, and the
    loop still ran most samples."""
    from zmp_pathfollow import simulate as sim
    monkeypatch.setattr(sim, "LOG_MAX_ROWS", 10)
    monkeypatch.setattr(sim, "LOG_CHUNK", 64)
    gait = ik_gait()
    init = initial_state_on_path(gait, sdot=1.5, joint_error=KNEE_ERROR)
    runs = [Run.create(biped, Controller(Biped(), gait), sim.SimulationSettings(native_loop=flag, control_rate=500.0))
            for flag in (True, False)]
    fast, slow = (run.walk(init, 2) for run in runs)
    _assert_same_walk(fast, slow)
    grown = runs[0].log
    assert grown.used > 8 * 64 and len(grown.table) <= 2 * grown.used + 64  # grown often, to twice at most
    assert any(not isinstance(seg, sim._NativeBlock) for seg in grown.segments)  # the samples Python ran
    assert runs[0].native_samples > 0.9 * len(fast.log)


def test_a_walk_all_in_the_loop_keeps_its_table_as_its_log_cut_to_its_rows(biped):
    """Every row the native loop's: the log's arrays are views of the run's own table (no conversion,
    no copy), which keeps exactly the rows used, not the steps' reservation up to `max_step_time`."""
    gait = ik_gait()
    from zmp_pathfollow.simulate import SimulationSettings
    run = Run.create(biped, Controller(Biped(), gait), SimulationSettings())
    result = run.walk(initial_state_on_path(gait, sdot=1.5), 2)
    assert result.status == "walking" and run.log_rows(2) > 2 * len(result.log)
    table = run.log.table
    assert table.shape == (len(result.log), native.LOG_WIDTH)
    for name in ("q", "dq", "tau", "q_f", "t"):
        assert np.shares_memory(getattr(result.log, name), table), name


def test_the_native_loop_hands_a_grazing_candidate_to_python(monkeypatch):
    """A heel 0.125 m behind the ankle dips to a local minimum within the scuff band in mid-swing: the
    native loop stops there, the Python loop runs the grazing search at the same instants as with one
    call per sample, and the walks are the same bit for bit."""
    from zmp_pathfollow import analysis
    from zmp_pathfollow.description import RobotDescription
    from zmp_pathfollow.simulate import SimulationSettings
    gait = load_gait(DEFAULT_GAIT)
    init = initial_state_on_path(gait, sdot=analysis.analyse(Biped(), gait).sdot_after_impact)
    plant, controller = Biped(description=RobotDescription(heel_x=-0.125)), Controller(Biped(), gait)
    searched: list[float] = []
    graze = Run.graze

    def counted(self, side, pieces):
        searched.append(self.t)
        return graze(self, side, pieces)

    monkeypatch.setattr(Run, "graze", counted)
    results, times = [], []
    for native_loop in (True, False):
        searched.clear()
        results.append(Run.create(plant, controller, SimulationSettings(native_loop=native_loop)).walk(init, 2))
        times.append(list(searched))
    assert len(times[0]) == 2 and times[0] == times[1]  # one search per step, at the same sample
    fast, slow = results
    assert fast.status == slow.status == "walking" and fast.rhs_evaluations == slow.rhs_evaluations
    for name in fast.log.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(fast.log, name), getattr(slow.log, name), err_msg=name)
