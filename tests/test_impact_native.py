"""The flat-foot impact in one extension call (`impact.native_impact`) against the Python route
(`impact.impact`): every field of `ImpactResult`, at a walk's touchdowns and on random states near them,
both stance sides, admissible or not, on bipeds of other masses; the impact's own balance on the native
result; the per-model cache; threads. The same for the impact with the stance foot on its toe edge
(`impact.native_toe_impact` against `impact.toe_impact`), at the rotation gait's touchdowns."""
from __future__ import annotations

import copy
import gc
import math
import threading
import weakref
from dataclasses import fields, replace

import numpy as np
import pinocchio as pin
import pytest
from helpers_gait import ik_gait
from helpers_native import needs_native

from zmp_pathfollow import native
from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.description import DEFAULT_URDF, SIDES
from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
from zmp_pathfollow.errors import DependencyError
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.impact import ImpactResult, impact, native_impact, native_toe_impact, toe_impact
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import Run, SimulationSettings, initial_state_on_path, simulate

pytestmark = needs_native

#: Relative tolerance of the two routes' agreement, on each quantity's own scale (positions: |q_f| or
#: 1 m; velocities: |q̇_f|; the impulse: |Λ|; energies: the energy before). Both routes run the same
#: algorithms (Pinocchio's impulseDynamics is the same code), but the base velocity's 3x3 solve and
#: the small products sum in another order (LAPACK and BLAS against Eigen): a few ulp in q̇_f⁻, which the
#: KKT solve amplifies by at most its conditioning, cond(M_f) <= 3.5e3 and cond(J_2 M_f⁻¹ J_2ᵀ) <= 2.2e3
#: over 2000 random states like these: 2.2e-16 x 3.5e3 ≈ 8e-13. Measured differences: <= 3e-14.
TOL = 1e-12
FIELDS = {f.name for f in fields(ImpactResult)}


def _close(name: str, got, want, scale: float) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape and got.dtype == want.dtype == np.float64, name
    np.testing.assert_allclose(got, want, rtol=0.0, atol=TOL * scale, err_msg=name)


def assert_same_impact(got: ImpactResult, want: ImpactResult, gait=None) -> None:
    """Every field of `got` equals `want`'s: the exact ones exactly, the computed ones to `TOL`."""
    assert set(vars(got)) == FIELDS  # none missing, none extra
    for name in ("side", "new_side", "mu", "sole_extent"):
        assert getattr(got, name) == getattr(want, name), name
    assert isinstance(got.stance_x, float) and isinstance(got.kinetic_energy_before, float)
    length = max(1.0, float(np.abs(want.q_f).max()))
    for name in ("q_f", "landing_pose", "q", "stance_x"):
        _close(name, getattr(got, name), getattr(want, name), length)
    speed = float(max(np.abs(want.v_f_before).max(), np.abs(want.v_f_after).max()))
    for name in ("v_f_before", "v_f_after", "landing_velocity", "dq", "lift_velocity"):
        _close(name, getattr(got, name), getattr(want, name), speed)
    lam = float(np.abs(want.impulse).max())
    _close("impulse", got.impulse, want.impulse, lam)
    _close("normal_impulse", got.normal_impulse, want.normal_impulse, lam)
    # -M_y / F_z and |F_x| / F_z: the impulse's round-off over F_z, and the ratio's own share of F_z's
    f_z = abs(want.normal_impulse)
    _close("impulse_cop", got.impulse_cop, want.impulse_cop, lam * (1.0 + abs(want.impulse_cop)) / f_z)
    if want.normal_ok:
        _close("friction_ratio", got.friction_ratio, want.friction_ratio, lam * (1.0 + want.friction_ratio) / f_z)
    else:
        assert got.friction_ratio == want.friction_ratio == math.inf
    for name in ("kinetic_energy_before", "kinetic_energy_after"):
        _close(name, getattr(got, name), getattr(want, name), want.kinetic_energy_before)
    if gait is None:
        assert got.sdot is None and want.sdot is None
    else:  # ṡ⁺ = q_d'(0)ᵀ q̇⁺ / |q_d'(0)|²: q̇⁺'s round-off over |q_d'(0)|
        assert isinstance(got.sdot, float)
        _close("sdot", got.sdot, want.sdot, speed / float(np.linalg.norm(gait.path(0.0)[1])))
    assert got.violations() == want.violations()
    assert (got.normal_ok, got.friction_ok, got.cop_ok, got.lift_ok) == (
        want.normal_ok, want.friction_ok, want.cop_ok, want.lift_ok)


def _near(q, dq, rng, spread=0.05):
    return q + rng.normal(size=6) * spread, dq * rng.uniform(0.7, 1.6) + rng.normal(size=6) * 0.3


def test_native_impact_equals_impact_at_every_touchdown_of_a_default_gait_walk(biped, gait):
    """Two steps of the shipped gait: each touchdown's pre-impact state, both sides, gives the walk's own
    ImpactResult by either route."""
    run = simulate(biped, Controller(biped, gait), initial_state_on_path(gait, sdot=1.3), steps=2)
    assert run.status == "walking" and [s.stance_side for s in run.steps] == ["left", "right"]
    stance_x = 0.0
    for step in run.steps:
        walked = step.impact
        idx = biped.joint_indices(walked.side)
        q, dq = walked.q_f[idx], walked.v_f_before[idx]
        want = impact(biped, walked.side, q, dq, stance_x, gait=gait)
        np.testing.assert_array_equal(want.q_f, walked.q_f)  # the pre-impact state is the walk's
        assert want.admissible
        assert_same_impact(native_impact(biped, walked.side, q, dq, stance_x, gait=gait), want, gait)
        stance_x = walked.stance_x


@pytest.mark.parametrize("side", SIDES)
def test_native_impact_equals_impact_on_random_states_near_the_touchdown(biped, gait, rng, side):
    """Joint states around the shipped gait's landing posture, stance soles away from the origin."""
    q0, dq0, _ = gait.path(1.0)
    for _ in range(40):
        q, dq = _near(q0, dq0, rng)
        stance_x = float(rng.uniform(-2.0, 5.0))
        assert_same_impact(native_impact(biped, side, q, dq, stance_x, gait=gait),
                           impact(biped, side, q, dq, stance_x, gait=gait), gait)


def test_without_a_gait_sdot_is_none_and_mu_is_taken_as_given(biped, gait):
    q, dq, _ = gait.path(1.0)
    got = native_impact(biped, "right", list(q), list(dq * 1.5), 0.25, mu=1)  # lists, an int mu: as impact()
    assert got.sdot is None and got.mu == 1.0 and isinstance(got.mu, float)
    assert_same_impact(got, impact(biped, "right", q, dq * 1.5, 0.25, mu=1))


def test_inadmissible_impacts_report_the_same_violations():
    """Each admissibility condition broken (tests/test_impact.py's cases): the same flags and messages."""
    biped, gait = Biped(), ik_gait()
    q, dq, _ = gait.path(1.0)
    spin = dq * 1.5
    spin[5] -= 10.0
    cases = {"pulled": (q, -dq * 1.5, {}), "slippery": (q, dq * 1.5, {"mu": 0.01}), "tipped": (q, spin, {})}
    bent = ik_gait(step_length=0.25, hip_height=0.84, hip_lead=0.0)
    qb, dqb, _ = bent.path(1.0)
    cases["trailing foot down"] = (qb, dqb, {})
    seen = set()
    for name, (qc, dqc, kw) in cases.items():
        for side in SIDES:
            want = impact(biped, side, qc, dqc, 0.5, gait=gait, **kw)
            got = native_impact(biped, side, qc, dqc, 0.5, gait=gait, **kw)
            assert not want.admissible, name
            assert_same_impact(got, want, gait)
            seen |= {v.split(" ")[0] + " " + v.split(" ")[1] for v in got.violations()}
    assert seen == {"normal impulse", "impulse friction", "impulse centre", "old stance"}


def test_native_result_balances_momentum_and_stops_the_landing_sole(biped, gait, rng):
    """Independent of the Python route: M_f (q̇⁺ - q̇⁻) = J_2ᵀ Λ, J_2 q̇⁺ = 0, J_1 q̇⁻ = 0 (the stance sole
    at rest before), q̇⁻ = T q̇, and the Carnot loss ½ Δq̇ᵀ M_f Δq̇, on Python Pinocchio's M_f and J."""
    q0, dq0, _ = gait.path(1.0)
    data = biped.model.createData()
    for side in SIDES:
        for _ in range(5):
            q, dq = _near(q0, dq0, rng)
            r = native_impact(biped, side, q, dq, 0.7, gait=gait)
            J1, speed = _assert_balanced(biped, data, r)
            np.testing.assert_allclose(J1 @ r.v_f_before, 0.0, atol=1e-13 * speed)
            np.testing.assert_allclose(r.v_f_before, biped.velocity_map(side, r.q_f) @ dq, rtol=0, atol=1e-13 * speed)
            np.testing.assert_allclose(r.q_f, biped.configuration(side, q, 0.7), rtol=0, atol=1e-13)


def _assert_balanced(biped: Biped, data, r: ImpactResult) -> tuple[np.ndarray, float]:
    """The impact's own balance on Python Pinocchio's M_f and J: M_f (q̇⁺ - q̇⁻) = J_2ᵀ Λ, J_2 q̇⁺ = 0,
    and the energies (the loss ½ Δq̇ᵀ M_f Δq̇); returns the old stance sole's J_1 and the speed scale."""
    M = pin.crba(biped.model, data, r.q_f)
    J2, J1 = biped.sole_jacobian(r.new_side, r.q_f), biped.sole_jacobian(r.side, r.q_f)
    dv = r.v_f_after - r.v_f_before
    scale = np.abs(M @ r.v_f_before).max()
    np.testing.assert_allclose(M @ dv, J2.T @ r.impulse, rtol=0, atol=1e-13 * scale)
    speed = float(np.abs(r.v_f_before).max())
    np.testing.assert_allclose(J2 @ r.v_f_after, 0.0, atol=1e-13 * speed)
    loss = 0.5 * dv @ M @ dv
    assert r.kinetic_energy_before - r.kinetic_energy_after == pytest.approx(loss, rel=1e-10)
    assert r.kinetic_energy_before == pytest.approx(0.5 * r.v_f_before @ M @ r.v_f_before, rel=1e-13)
    return J1, speed


def test_bipeds_of_other_masses_each_get_their_own_models_not_a_stale_cache(tmp_path, biped, gait, rng):
    """Heavier torso, lighter and stiffer tibia, heavier femur: bipeds made and dropped in turn with the
    default one in between; every impact equals that biped's own Python one (a cache that handed out
    another biped's copies would not), and a dropped biped's model dies (the cache holds it weakly, so no
    entry outlives its model to meet a successor at the same address)."""
    q0, dq0, _ = gait.path(1.0)
    changes = ([LinkChange("torso", mass_scale=1.3, com_shift=(0.02, -0.01))],
               [LinkChange("left_tibia", mass_scale=0.7, inertia_scale=1.5)],
               [LinkChange("right_femur", mass_scale=1.6, inertia_scale=0.6)])
    q, dq = _near(q0, dq0, rng)
    default = native_impact(biped, "left", q, dq, 0.1, gait=gait)
    for k, change in enumerate(changes):
        other = Biped(perturbed_urdf(DEFAULT_URDF, change, tmp_path / f"b{k}.urdf"))
        for side in SIDES:
            got = native_impact(other, side, q, dq, 0.1, gait=gait)
            assert_same_impact(got, impact(other, side, q, dq, 0.1, gait=gait), gait)
            # the masses matter: the default biped's impulse is not this one's
            assert np.abs(got.impulse - impact(biped, side, q, dq, 0.1, gait=gait).impulse).max() > 1e-3
        model = weakref.ref(other.model)
        del other, got
        gc.collect()
        assert model() is None  # the cache does not keep a dropped biped's model alive
        assert_same_impact(native_impact(biped, "left", q, dq, 0.1, gait=gait), default, gait)


def test_the_solver_is_made_once_per_model_and_again_for_another_description(biped, gait):
    solver = native.impact_solver(biped)
    assert native.impact_solver(biped) is solver
    other = Biped()
    assert native.impact_solver(other) is not solver
    assert native.impact_solver(other) is native.impact_solver(other)
    # the same models under another sole extent (a shallow copy): the heel's lift and the extent follow it
    clone = copy.copy(biped)
    clone.description = replace(biped.description, heel_x=-0.09, toe_x=0.25)
    assert native.impact_solver(clone) is not solver
    q, dq, _ = gait.path(1.0)
    got = native_impact(clone, "left", q, dq * 1.5, gait=gait)
    assert got.sole_extent == (-0.09, 0.25)
    assert_same_impact(got, impact(clone, "left", q, dq * 1.5, gait=gait), gait)
    assert not np.array_equal(got.lift_velocity, native_impact(biped, "left", q, dq * 1.5, gait=gait).lift_velocity)


def test_threads_share_one_biped_and_get_the_serial_results(biped, gait, rng):
    """The call runs without the GIL, its work arrays behind a lock: two threads on one biped."""
    q0, dq0, _ = gait.path(1.0)
    states = [(side, *_near(q0, dq0, rng)) for side in SIDES for _ in range(50)]
    serial = [native_impact(biped, side, q, dq, 0.3, gait=gait) for side, q, dq in states]
    out: list[list[ImpactResult]] = [[], []]

    def work(k: int) -> None:
        for _ in range(5):
            out[k] = [native_impact(biped, side, q, dq, 0.3, gait=gait) for side, q, dq in states]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for results in out:
        for a, b in zip(results, serial, strict=True):
            for name in ("q_f", "v_f_after", "impulse", "dq", "lift_velocity"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
            assert a.sdot == b.sdot and a.kinetic_energy_after == b.kinetic_energy_after


def test_bad_arguments_are_refused_and_a_missing_extension_is_named(biped, monkeypatch):
    q = np.zeros(6)
    with pytest.raises(KeyError):
        native_impact(biped, "middle", q, q)
    with pytest.raises(ValueError, match="6-vectors"):
        native_impact(biped, "left", np.zeros(5), q)
    monkeypatch.setattr(native, "AVAILABLE", False)  # as without a C++ compiler (a biped not yet cached)
    with pytest.raises(DependencyError, match="zmp_pathfollow._stepper"):
        native_impact(Biped(), "left", q, q)


# -- the impact on the toe (the rotation gait's touchdown) -------------------------------------------------

@pytest.fixture(scope="module")
def rotation(biped):
    """The shipped rotation gait and the pre-impact states (side, θ, q, θ̇, q̇, stance_x) of its first two
    touchdowns on its orbit, as the native route's walk hands them to `native_toe_impact`, with the walk's
    ImpactResults."""
    import zmp_pathfollow.simulate as sim
    gait = load_gait(DEFAULT_GAIT.parent / "rotation_gait.json")
    calls = []

    def recorded(*args, **kwargs):
        calls.append((args[1:7], kwargs))
        return native_toe_impact(*args, **kwargs)

    mp = pytest.MonkeyPatch()
    mp.setattr(sim, "native_toe_impact", recorded)
    try:
        run = simulate(biped, Controller(biped, gait),
                       initial_state_on_path(gait, sdot=analyse(biped, gait).sdot_after_impact), steps=2)
    finally:
        mp.undo()
    assert run.status == "walking" and [s.stance_side for s in run.steps] == ["left", "right"]
    assert len(calls) == 2 and all(kwargs == {"mu": 0.7, "gait": gait} for _, kwargs in calls)
    return gait, [args for args, _ in calls], [step.impact for step in run.steps]


def test_native_toe_impact_equals_toe_impact_at_every_touchdown_of_the_rotation_gait_walk(biped, rotation):
    """Two steps of the shipped rotation gait (the foot at θ ≈ 0.1 rad, turning at 2.5 rad/s): the walk's
    ImpactResult is the native call's, bit for bit, and every field equals `toe_impact`'s."""
    gait, states, walked = rotation
    for (side, theta, q, dtheta, dq, stance_x), result in zip(states, walked, strict=True):
        assert isinstance(theta, float) and theta > 0.05 and dtheta > 1.0
        want = toe_impact(biped, side, theta, q, dtheta, dq, stance_x, gait=gait)
        assert want.admissible
        assert_same_impact(result, want, gait)
        again = native_toe_impact(biped, side, theta, q, dtheta, dq, stance_x, gait=gait)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(again, name), getattr(result, name), err_msg=name)


@pytest.mark.parametrize("route", ["native", "reference"])
def test_the_rotation_gaits_touchdown_takes_its_routes_toe_impact(biped, route, monkeypatch):
    """`Run.touchdown` on the toe: `native_toe_impact` on the native route, `toe_impact` on the reference
    route, one call per step (and no flat impact)."""
    import zmp_pathfollow.simulate as sim
    gait = load_gait(DEFAULT_GAIT.parent / "rotation_gait.json")
    called = []

    def counting(name):
        real = getattr(sim, name)

        def counted(*args, **kwargs):
            called.append(name)
            return real(*args, **kwargs)
        return counted

    for name in ("impact", "native_impact", "toe_impact", "native_toe_impact"):
        monkeypatch.setattr(sim, name, counting(name))
    run = Run.create(biped, Controller(biped, gait), SimulationSettings(route=route))
    result = run.walk(initial_state_on_path(gait, sdot=analyse(biped, gait).sdot_after_impact), 2)
    assert result.status == "walking"
    assert called == ["native_toe_impact" if route == "native" else "toe_impact"] * 2


def _near_toe(theta, dtheta, rng):
    return theta + rng.normal() * 0.05, dtheta * rng.uniform(0.5, 1.5) + rng.normal() * 0.3


@pytest.mark.parametrize("side", SIDES)
def test_native_toe_impact_equals_toe_impact_on_random_states_near_the_touchdown(biped, rotation, rng, side):
    """Joint states, pitches and rates around the rotation gait's touchdowns, stance soles away from the
    origin; the pitch also exactly 0 and negative (the heel below the toe edge), the rate also 0."""
    gait, states, _ = rotation
    for _, theta0, q0, dtheta0, dq0, _ in states:
        for k in range(20):
            q, dq = _near(q0, dq0, rng)
            theta, dtheta = _near_toe(theta0, dtheta0, rng)
            theta = {0: 0.0, 1: -abs(theta), 2: -0.2}.get(k, theta)
            dtheta = 0.0 if k == 3 else dtheta
            stance_x = float(rng.uniform(-2.0, 5.0))
            assert_same_impact(native_toe_impact(biped, side, theta, q, dtheta, dq, stance_x, gait=gait),
                               toe_impact(biped, side, theta, q, dtheta, dq, stance_x, gait=gait), gait)


def test_the_toe_impact_at_zero_pitch_and_rate_is_the_flat_impact(biped, rotation, rng):
    """θ = θ̇ = 0: the foot flat on the floor, so the same impact as `native_impact` (to round-off: the
    turn about the toe edge adds and subtracts its x); without a gait, sdot is None and mu as given."""
    gait, states, _ = rotation
    for side, _, q0, _, dq0, _ in states:
        q, dq = _near(q0, dq0, rng)
        assert_same_impact(native_toe_impact(biped, side, 0.0, q, 0.0, dq, 1.5, gait=gait),
                           native_impact(biped, side, q, dq, 1.5, gait=gait), gait)
        got = native_toe_impact(biped, side, 0.1, list(q), 2, list(dq), 0.25, mu=1)  # lists, an int: as toe_impact
        assert got.sdot is None and got.mu == 1.0 and isinstance(got.mu, float)
        assert_same_impact(got, toe_impact(biped, side, 0.1, q, 2, dq, 0.25, mu=1))


def test_inadmissible_toe_impacts_report_the_same_violations(biped, rotation):
    """Each admissibility condition broken at the rotation gait's touchdown: the same flags and messages."""
    gait, states, _ = rotation
    _, theta, q, dtheta, dq, _ = states[0]
    tipped, dragging = dq.copy(), dq.copy()
    tipped[5] -= 40.0  # the landing ankle: the impulse's centre of pressure behind the heel
    dragging[4] += 20.0  # the landing knee: it slides, and the old stance toe stays down
    cases = {"pulled": (-dtheta, -dq, {}), "slippery": (dtheta, dq, {"mu": 0.01}), "tipped": (dtheta, tipped, {}),
             "dragging": (dtheta, dragging, {})}
    seen = set()
    for name, (dthetac, dqc, kw) in cases.items():
        for side in SIDES:
            want = toe_impact(biped, side, theta, q, dthetac, dqc, 0.5, gait=gait, **kw)
            got = native_toe_impact(biped, side, theta, q, dthetac, dqc, 0.5, gait=gait, **kw)
            assert not want.admissible, name
            assert_same_impact(got, want, gait)
            seen |= {v.split(" ")[0] + " " + v.split(" ")[1] for v in got.violations()}
    assert seen == {"normal impulse", "impulse friction", "impulse centre", "old stance"}


def test_native_toe_result_balances_momentum_and_stops_the_landing_sole(biped, rotation, rng):
    """Independent of the Python route: M_f (q̇⁺ - q̇⁻) = J_2ᵀ Λ, J_2 q̇⁺ = 0, the stance toe edge at rest
    before and on the floor at (stance_x + toe_x, 0) with the sole pitched θ, q̇⁻ = T₇ (θ̇, q̇), and the
    Carnot loss ½ Δq̇ᵀ M_f Δq̇, on Python Pinocchio's M_f and J."""
    gait, states, _ = rotation
    data = biped.model.createData()
    toe_x = biped.description.toe_x
    for side, theta0, q0, dtheta0, dq0, _ in states:
        for _ in range(5):
            q, dq = _near(q0, dq0, rng)
            theta, dtheta = _near_toe(theta0, dtheta0, rng)
            r = native_toe_impact(biped, side, theta, q, dtheta, dq, 0.7, gait=gait)
            J1, speed = _assert_balanced(biped, data, r)
            pose = biped.sole_pose(side, r.q_f)
            feet = biped.foot_points(pose, J1 @ r.v_f_before)
            assert pose[2] == pytest.approx(theta, abs=1e-13)
            np.testing.assert_allclose(feet.toe, (0.7 + toe_x, 0.0), rtol=0, atol=1e-13)
            np.testing.assert_allclose(feet.toe_velocity, 0.0, atol=1e-13 * speed)
            assert (J1 @ r.v_f_before)[2] == pytest.approx(dtheta, abs=1e-13 * speed)
            T7 = biped.toe_velocity_map(side, r.q_f, 0.7)
            np.testing.assert_allclose(r.v_f_before, T7 @ np.r_[dtheta, dq], rtol=0, atol=1e-13 * speed)
            np.testing.assert_allclose(r.q_f, biped.toe_configuration(side, theta, q, 0.7), rtol=0, atol=1e-13)


def test_bad_toe_arguments_are_refused(biped):
    q = np.zeros(6)
    with pytest.raises(KeyError):
        native_toe_impact(biped, "middle", 0.1, q, 0.0, q)
    with pytest.raises(ValueError, match="6-vectors"):
        native_toe_impact(biped, "left", 0.1, q, 0.0, np.zeros(7))
    with pytest.raises(TypeError):
        native_toe_impact(biped, "left", np.zeros(2), q, 0.0, q)  # θ is one number
