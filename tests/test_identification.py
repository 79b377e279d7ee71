"""The torso's inertial parameters from the ground wrench (`zmp_pathfollow.identification`), checked on
the rigid simulator's logs of a plant off the controller's model: its wrench and q̈ are exact, so the
least squares on the floating base rows must give the plant's torso to round-off."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from zmp_pathfollow.analysis import analyse
from zmp_pathfollow.controller import Controller
from zmp_pathfollow.description import DEFAULT_URDF, SIDES
from zmp_pathfollow.disturbance import LinkChange, perturbed_urdf
from zmp_pathfollow.gait import DEFAULT_GAIT, load_gait
from zmp_pathfollow.identification import (
    IdentificationError,
    TorsoParameters,
    WrenchSamples,
    adapted_biped,
    estimate_torso,
)
from zmp_pathfollow.model import Biped
from zmp_pathfollow.simulate import initial_state_on_path, simulate

#: The plant's torso: 20 % heavier (inertia too), its CoM 1 cm back and 5 mm up.
PLANT_TORSO = LinkChange("torso", mass_scale=1.2, com_shift=(-0.01, 0.005))


def log_samples(plant: Biped, log) -> WrenchSamples:
    """The rigid walk's samples: q_f, v_f = T q̇ and a_f = T q̈ + a0 with q̈ the plant's own response to
    the logged torque (its single-support M q̈ + h = τ), and the logged ground wrench (R_x, R_z, and the
    moment -l R_z at the stance sole) taken to the world origin, -(l + x_sole) R_z."""
    q_f, v_f, a_f, wrench = [], [], [], []
    for k in range(len(log.t)):
        side = SIDES[int(log.stance_side[k])]
        support = plant.support(side, log.q[k], log.dq[k], float(log.stance_x[k]))
        ddq = support.forward_dynamics(log.tau[k])
        fs = support.floating
        q_f.append(fs.q_f)
        v_f.append(fs.v_f)
        a_f.append(fs.T @ ddq + fs.a0)
        r_x, r_z = log.reaction[k]
        wrench.append((r_x, r_z, -(log.zmp[k] + log.stance_x[k]) * r_z))
    return WrenchSamples(np.array(q_f), np.array(v_f), np.array(a_f), np.array(wrench))


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """(model, plant, samples of a 2-step rigid walk of the plant under the model's controller)."""
    model = Biped()
    plant = Biped(perturbed_urdf(DEFAULT_URDF, [PLANT_TORSO], tmp_path_factory.mktemp("id") / "plant.urdf"))
    gait = load_gait(DEFAULT_GAIT, model.description)
    start = initial_state_on_path(gait, sdot=analyse(model, gait).sdot_after_impact)
    run = simulate(plant, Controller(model, gait), start, steps=2)
    assert run.status == "walking"
    return model, plant, log_samples(plant, run.log)


def test_the_fit_recovers_a_perturbed_plants_torso_from_the_rigid_walks_exact_wrench(perturbed):
    model, plant, samples = perturbed
    est = estimate_torso(model, samples)
    truth = TorsoParameters.of(plant)
    assert est.model == TorsoParameters.of(model)
    # measured: mass 2e-16, CoM 4e-16 m, inertia 5e-15 relative, residual 1e-15 of the forces' RMS
    assert abs(est.estimate.mass / truth.mass - 1.0) < 1e-13
    assert np.allclose(est.estimate.com, truth.com, rtol=0.0, atol=1e-13)
    assert abs(est.estimate.inertia / truth.inertia - 1.0) < 1e-12
    # the residual is round-off of forces of hundreds of newtons
    assert max(est.residual_rms) < 1e-13 * max(est.rhs_rms)
    assert est.condition < 10.0


def test_the_adapted_model_is_the_plant(perturbed, tmp_path):
    """The controller's URDF rebuilt with the estimate has the plant's mass matrix and bias forces."""
    model, plant, samples = perturbed
    adapted = adapted_biped(model, estimate_torso(model, samples), tmp_path / "adapted.urdf")
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = pin.neutral(plant.model) + 0.3 * rng.standard_normal(plant.model.nq)
        v = rng.standard_normal(plant.model.nv)
        M_a, M_p = pin.crba(adapted.model, adapted.data, q), pin.crba(plant.model, plant.data, q)
        h_a = pin.nonLinearEffects(adapted.model, adapted.data, q, v)
        h_p = pin.nonLinearEffects(plant.model, plant.data, q, v)
        assert np.abs(M_a - M_p).max() < 1e-10 * np.abs(M_p).max()
        assert np.abs(h_a - h_p).max() < 1e-10 * np.abs(h_p).max()


def test_the_fit_refuses_too_few_samples(perturbed):
    model, _, samples = perturbed
    few = WrenchSamples(samples.q_f[:5], samples.v_f[:5], samples.a_f[:5], samples.wrench[:5])
    with pytest.raises(IdentificationError, match="5 samples are too few") as info:
        estimate_torso(model, few)
    assert info.value.samples == 5


def test_the_fit_refuses_one_state_repeated_as_unidentifiable(perturbed):
    """Twenty copies of one sample give rank 3 for 4 parameters: a singular regressor, named."""
    model, _, samples = perturbed
    k = len(samples) // 2
    one = WrenchSamples(*(np.repeat(a[k:k + 1], 20, axis=0) for a in
                          (samples.q_f, samples.v_f, samples.a_f, samples.wrench)))
    with pytest.raises(IdentificationError, match="unidentifiable") as info:
        estimate_torso(model, one)
    assert info.value.condition > 1e6


def test_the_fit_refuses_a_robot_at_rest_whose_motion_shows_no_inertia(perturbed):
    """At rest (q̇ = q̈ = 0) only gravity is in the regressor: the pitch inertia's column vanishes,
    whatever the wrench."""
    model, _, samples = perturbed
    n = len(samples)
    rest = WrenchSamples(samples.q_f, np.zeros_like(samples.v_f), np.zeros_like(samples.a_f), samples.wrench)
    assert len(rest) == n
    with pytest.raises(IdentificationError, match="do not excite the torso's inertia_origin"):
        estimate_torso(model, rest)


def test_samples_refuse_mismatched_or_non_finite_rows(perturbed):
    _, _, samples = perturbed
    with pytest.raises(IdentificationError, match="one row each"):
        WrenchSamples(samples.q_f, samples.v_f, samples.a_f, samples.wrench[:-1])
    bad = samples.a_f.copy()
    bad[3, 4] = np.nan
    with pytest.raises(IdentificationError, match="a_f is not finite"):
        WrenchSamples(samples.q_f, samples.v_f, bad, samples.wrench)
