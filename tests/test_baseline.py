"""The time-tracking baseline: its clock is the analytic orbit's zero dynamics (against `analysis`, to
round-off) whatever the robot does, it restarts at the orbit's ṡ⁺, its native law equals the reference
one, from the orbit on the nominal model it walks the ZMP law's gait, and under a push or another
plant it leaves the ZMP where the dynamics put it."""
from __future__ import annotations

import numpy as np
import pytest
from helpers_native import ROUTES, needs_native

from zmp_pathfollow import Biped, Controller, TimeTracking, native
from zmp_pathfollow.analysis import path_dynamics
from zmp_pathfollow.description import DEFAULT_URDF
from zmp_pathfollow.disturbance import LinkChange, Push, perturbed_urdf
from zmp_pathfollow.errors import ControlError
from zmp_pathfollow.simulate import initial_state_on_path, simulate


@pytest.fixture(scope="module")
def baseline(gait, orbit):
    return TimeTracking(Biped(), gait, orbit.sdot_after_impact)


@pytest.fixture(scope="module")
def start(gait, orbit):
    return initial_state_on_path(gait, sdot=orbit.sdot_after_impact)


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_clock_is_the_zero_dynamics_of_the_path_whatever_the_state(gait, baseline, rng, side):
    """s̈ = α(s) ṡ² + β(s) of `analysis.path_dynamics` (its own route through eq. 28's parts) at any
    q, q̇: the clock reads s and ṡ only; the torque is eq. 29 at the state."""
    s = np.linspace(0.05, 0.95, 7)
    pd = path_dynamics(baseline.biped, gait, side, s)
    for i, si in enumerate(s):
        ds = rng.uniform(0.5, 2.0)
        qd, dqd, _ = gait.path(si)
        on_path = baseline.compute(side, qd, dqd * ds, si, ds)
        off_path = baseline.compute(side, qd + rng.normal(size=6) * 0.05, dqd * ds + rng.normal(size=6), si, ds)
        expected = pd.alpha[i] * ds * ds + pd.beta[i]
        assert on_path.sddot == pytest.approx(expected, rel=1e-11, abs=1e-11)
        assert off_path.sddot == on_path.sddot
        zmp_law = Controller(baseline.biped, gait).compute(side, qd, dqd * ds, si, ds)
        assert on_path.sddot == pytest.approx(zmp_law.sddot, rel=1e-11, abs=1e-11)  # on the path, the same law
        np.testing.assert_allclose(on_path.tau, zmp_law.tau, rtol=0, atol=1e-9)


@needs_native
@pytest.mark.parametrize("side", ["left", "right"])
def test_the_native_clock_law_equals_the_reference_one(gait, baseline, rng, side):
    law = baseline.native(side)
    for _ in range(5):
        s, ds = rng.uniform(0.05, 0.95), rng.uniform(0.5, 2.0)
        qd, dqd, _ = gait.path(s)
        q, dq = qd + rng.normal(size=6) * 0.05, dqd * ds + rng.normal(size=6) * 0.5
        tau, sddot = baseline.command(side, q, dq, s, ds)
        tau_y, sddot_native = law.command(native.native_state(q, dq, s, ds))
        assert sddot_native == pytest.approx(sddot, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(native.StanceModel.from_native(tau_y), tau, rtol=0, atol=1e-10)


@pytest.mark.parametrize("route", ROUTES)
def test_from_the_orbit_on_the_nominal_model_it_walks_the_zmp_laws_gait(gait, orbit, baseline, start, route):
    """Measured: ṡ⁻ 4e-6 from the ZMP law's (whose RK4 error it is: the baseline's own ṡ⁻ is the analytic
    orbit's to 4e-8), joints within 3.3e-6 rad; the ZMP leaves l_d by 5.5e-4 m at most, where ψ
    (not Lipschitz at 0) amplifies the 1e-8 rad integration errors the ZMP law absorbs in s̈."""
    zmp_law = simulate(Biped(), Controller(Biped(), gait), start, steps=3, route=route)
    walk = simulate(Biped(), baseline, start, steps=3, route=route)
    assert walk.status == zmp_law.status == "walking"
    np.testing.assert_allclose(walk.sdot_before_impact, zmp_law.sdot_before_impact, rtol=0, atol=1e-5)
    np.testing.assert_allclose(walk.sdot_before_impact, orbit.sdot_before_impact, rtol=0, atol=1e-6)
    np.testing.assert_allclose(walk.log.q, zmp_law.log.q, rtol=0, atol=1e-5)
    assert [st.sdot_after_impact for st in walk.steps] == [orbit.sdot_after_impact] * 3
    assert max(st.max_zmp_error for st in walk.steps) < 1e-3


def test_the_clock_restarts_at_the_orbits_sdot_plus_on_another_plant(gait, orbit, baseline, start, tmp_path):
    """A torso 10 % heavier: the ZMP law's ṡ drifts off the orbit (eq. 32 on the plant's state), the
    baseline keeps the orbit's timing step after step (ṡ² = w*(s) wherever the plant lands) and pays
    for it in the ZMP (measured 0.129 m from l_d at the first sample after each impact, against
    4.3e-3 m for the ZMP law)."""
    plant = Biped(perturbed_urdf(DEFAULT_URDF, [LinkChange("torso", mass_scale=1.1)], tmp_path / "heavy.urdf"))
    zmp_law = simulate(plant, Controller(Biped(), gait), start, steps=3)
    walk = simulate(plant, baseline, start, steps=3)
    assert walk.status == zmp_law.status == "walking"
    # the plant lands where its own swing foot meets the ground, the clock at ṡ² = w*(s) there
    at = np.array([st.s_at_touchdown for st in walk.steps])
    w_star = orbit.return_map.w_at(orbit.sdot_after_impact ** 2, at)
    np.testing.assert_allclose(walk.sdot_before_impact ** 2, w_star, rtol=1e-10, atol=0)  # 5.5e-12 measured
    assert np.all(np.abs(at - 1.0) > 1e-4)
    assert np.all(np.abs(zmp_law.sdot_before_impact[1:] - orbit.sdot_before_impact) > 1e-2)
    assert walk.steps[-1].max_zmp_error > 0.1 > 0.01 > zmp_law.steps[-1].max_zmp_error


@pytest.mark.parametrize("route", ROUTES)
def test_under_a_push_the_baselines_zmp_goes_where_the_dynamics_put_it(gait, baseline, start, route):
    """A 3 N·s forward push at mid-step 1: the ZMP law absorbs it in s̈ with the ZMP on l_d (round-off)
    and walks on; the baseline's clock does not move, its feedback drives the joints back on time, and
    the ZMP leaves the sole (measured the same for ±3, 5 and 10 N·s)."""
    push = (Push(1, 0.5, (3.0, 0.0)),)
    zmp_law = simulate(Biped(), Controller(Biped(), gait), start, steps=3, route=route, pushes=push)
    walk = simulate(Biped(), baseline, start, steps=3, route=route, pushes=push)
    assert zmp_law.status == "walking" and max(st.max_zmp_error for st in zmp_law.steps) < 1e-12
    assert walk.status == "fell" and walk.failure.reason == "zmp_off_sole" and walk.failure.step == 1


def test_a_clock_without_a_positive_sdot_plus_is_refused(gait):
    with pytest.raises(ControlError, match="must be positive"):
        TimeTracking(Biped(), gait, 0.0)
