"""The generic ZMP and CoM routines on a real humanoid no one here wrote: Talos from example-robot-data."""
from __future__ import annotations

from importlib.metadata import distribution
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from zmp_pathfollow.model import centroidal_zmp, contact_wrench, zmp_from_wrench


@pytest.fixture(scope="module")
def talos() -> tuple[pin.Model, np.ndarray, float]:
    # example-robot-data 6.x ships data only; its URDFs use package://example-robot-data/robots/...
    share = Path(str(distribution("example-robot-data").locate_file("cmeel.prefix/share")))
    robots = share / "example-robot-data" / "robots" / "talos_data"
    model = pin.buildModelFromUrdf(str(robots / "robots" / "talos_reduced.urdf"), pin.JointModelFreeFlyer())
    pin.loadReferenceConfigurations(model, str(robots / "srdf" / "talos.srdf"), False)
    q = model.referenceConfigurations["half_sitting"].copy()
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    ground_z = float(data.oMf[model.getFrameId("left_sole_link")].translation[2])
    return model, q, ground_z


def test_talos_static_zmp_is_com_ground_projection_by_both_routes(talos):
    model, q, ground_z = talos
    data = model.createData()
    zero = np.zeros(model.nv)
    com = pin.centerOfMass(model, data, q)
    force, moment = contact_wrench(model, data, q, zero, zero)
    np.testing.assert_allclose(zmp_from_wrench(force, moment, ground_z), com[:2], atol=1e-12)
    zmp_c, force_c = centroidal_zmp(model, data, q, zero, zero, ground_z)
    np.testing.assert_allclose(zmp_c, com[:2], atol=1e-12)
    assert force[2] == pytest.approx(pin.computeTotalMass(model) * 9.81, rel=1e-13)
    np.testing.assert_allclose(force_c, force, atol=1e-10)


def test_talos_moving_zmp_agrees_between_rnea_and_centroidal_routes(talos, rng):
    model, q0, ground_z = talos
    data = model.createData()
    for _ in range(5):
        q = pin.integrate(model, q0, rng.uniform(-0.1, 0.1, model.nv))
        v = rng.uniform(-0.5, 0.5, model.nv)
        a = rng.uniform(-1.0, 1.0, model.nv)
        force, moment = contact_wrench(model, data, q, v, a)
        zmp_c, force_c = centroidal_zmp(model, data, q, v, a, ground_z)
        np.testing.assert_allclose(force_c, force, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(zmp_c, zmp_from_wrench(force, moment, ground_z), atol=1e-12)
