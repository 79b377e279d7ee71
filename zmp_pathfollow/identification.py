"""The torso's inertial parameters from the measured ground wrench: least squares on the floating base rows.

On the floating model (PX + PZ + RY root on the torso, `model.Biped.model`) the equation of motion is
M(q) q̈ + h(q, q̇) = Sᵀ τ + Σ J_cᵀ f_c. Its first three rows, those of the base, carry no joint torque:

    Y_b(q, q̇, q̈) π = (F_x, F_z, M_y - (z_b F_x - x_b F_z))                               (1)

with π the links' dynamic parameters (per link m, m c, and the rotational inertia about the link's
joint origin, Pinocchio's `computeJointTorqueRegressor` order), Y_b the regressor's base rows, and on
the right the generalized force of the floor's total wrench on the robot (F_x, F_z [N], M_y [N·m]
about the world origin) on the base coordinates: the two translations, and the pitch about the torso
frame's origin (x_b, z_b) = q_f[:2]. It is Newton-Euler for the whole robot (total momentum rate
= the floor's wrench plus gravity), linear in π, and needs no joint torque and no contact model:
only q, q̇, q̈ and the floor's wrench, which in single support is the stance foot's (a foot force
sensor). With every link but the torso known (the controller's model), (1) is linear in the torso's
four planar parameters θ = (m, m c_x, m c_z, I_o) (I_o its pitch inertia about the torso frame's
origin, = I_yy + m (c_x² + c_z²) about its CoM):

    Y_θ θ = r - Y_known π_known                                                             (2)

three rows per sample, solved by least squares (`estimate_torso`). Gravity makes m observable (it is
in F_z for any motion), the CoM's and the torso's accelerations m c and I_o; along a step of the
shipped gait the column-scaled regressor's condition number is 1.3 (measured on the rigid walk of
tests/test_identification.py), so all four are fitted.
On exact data (the rigid simulator's wrench and q̈) the estimate is the plant's to round-off
(tests/test_identification.py); in MuJoCo, whose qacc and contact forces satisfy the same rigid-body
equation, the soft contact does not enter (1) at all (docs/mujoco.md, "(c) Adapting the model").

`adapted_biped` writes the controller's URDF with the estimated torso (`disturbance.perturbed_urdf`)
and loads it; it checks that the loaded model carries the estimate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .disturbance import LinkChange, perturbed_urdf
from .errors import IdentificationError, ModelError
from .model import Biped

#: The torso's parameters that (2) fits, in the torso frame: mass [kg], m c_x and m c_z [kg·m], the
#: pitch inertia about the torso frame's origin [kg·m²].
TORSO_PARAMETERS: tuple[str, ...] = ("mass", "mass_com_x", "mass_com_z", "inertia_origin")
#: Their columns in Pinocchio's 10 dynamic parameters of a link (m, m c_x, m c_y, m c_z, I_xx, I_xy,
#: I_yy, I_xz, I_yz, I_zz about the joint origin).
_COLUMNS = np.array([0, 1, 3, 6])
#: Pinocchio's dynamic parameters per link [-].
_LINK_PARAMETERS = 10
#: Fewest samples a fit takes: each gives 3 equations for 4 unknowns, and one step's worth of samples
#: (hundreds) is what it is meant for; fewer than this is a mistake, not an estimate.
MIN_SAMPLES = 10
#: Largest condition number [-] of the column-scaled regressor (columns to unit norm) that counts as
#: identifiable: beyond it a parameter is not excited by the motion (a robot at rest, whose wrench is
#: its weight at its CoM, does not show m c_z or I_o).
MAX_CONDITION = 1e6
#: The estimated torso must be a body: mass and CoM-inertia above these [kg, kg·m²].
MIN_MASS = 1e-6
MIN_INERTIA = 1e-9
#: The loaded adapted model matches the estimate to this relative tolerance [-] (URDF text round trip).
ROUND_TRIP_RTOL = 1e-9


@dataclass(frozen=True)
class WrenchSamples:
    """Measurements of a floating robot: per row, the configuration `q_f`, velocity `v_f` and
    acceleration `a_f` in Pinocchio's floating order (PX, PZ, RY, joints; N x nq, N x nv, N x nv) and the
    floor's total `wrench` on the robot (F_x, F_z [N], M_y about the world origin [N·m]; N x 3)."""

    q_f: np.ndarray
    v_f: np.ndarray
    a_f: np.ndarray
    wrench: np.ndarray

    def __post_init__(self) -> None:
        arrays = {name: np.atleast_2d(np.asarray(getattr(self, name), dtype=float))
                  for name in ("q_f", "v_f", "a_f", "wrench")}
        n = {a.shape[0] for a in arrays.values()}
        if len(n) != 1 or arrays["wrench"].shape[1] != 3 or arrays["v_f"].shape != arrays["a_f"].shape:
            raise IdentificationError("the samples' q_f, v_f, a_f and wrench (N x 3) must have one row each "
                                      f"per sample, got shapes {[a.shape for a in arrays.values()]}")
        for name, arr in arrays.items():
            if not np.isfinite(arr).all():
                raise IdentificationError(f"the samples' {name} is not finite", samples=arr.shape[0])
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.q_f.shape[0]


@dataclass(frozen=True)
class TorsoParameters:
    """A torso's planar inertial parameters in its frame: `mass` [kg], `com` (x, z) [m], `inertia` the
    pitch inertia about its CoM [kg·m²]."""

    mass: float
    com: tuple[float, float]
    inertia: float

    @classmethod
    def of(cls, biped: Biped) -> TorsoParameters:
        """The torso's parameters in `biped`'s model (the floating root joint's inertia)."""
        inertia = biped.model.inertias[1]
        lever = np.asarray(inertia.lever)
        return cls(mass=float(inertia.mass), com=(float(lever[0]), float(lever[2])),
                   inertia=float(np.asarray(inertia.inertia)[1, 1]))

    @classmethod
    def from_vector(cls, theta: np.ndarray) -> TorsoParameters:
        """From θ = (m, m c_x, m c_z, I_o) (`TORSO_PARAMETERS`): c = (m c) / m, I = I_o - m |c|²."""
        m, mcx, mcz, i_o = (float(v) for v in theta)
        cx, cz = mcx / m, mcz / m
        return cls(mass=m, com=(cx, cz), inertia=i_o - m * (cx * cx + cz * cz))

    def vector(self) -> np.ndarray:
        """θ = (m, m c_x, m c_z, I_o)."""
        m, (cx, cz) = self.mass, self.com
        return np.array([m, m * cx, m * cz, self.inertia + m * (cx * cx + cz * cz)])


@dataclass(frozen=True)
class TorsoEstimate:
    """The least-squares fit of (2): the `estimate` against the controller model's torso (`model`), the
    number of `samples`, the residual's RMS per row (`residual_rms`: F_x [N], F_z [N], the pitch row
    [N·m]) and the right-hand side's RMS per row (`rhs_rms`, the same units: the residual's scale), the
    column-scaled regressor's `condition` number [-]."""

    estimate: TorsoParameters
    model: TorsoParameters
    samples: int
    residual_rms: tuple[float, float, float]
    rhs_rms: tuple[float, float, float]
    condition: float

    def link_change(self, link: str) -> LinkChange:
        """The `LinkChange` that turns the model's torso link `link` into the estimate (mass and inertia
        scales, the CoM's shift in the link frame)."""
        e, m = self.estimate, self.model
        return LinkChange(link, mass_scale=e.mass / m.mass, inertia_scale=e.inertia / m.inertia,
                          com_shift=(e.com[0] - m.com[0], e.com[1] - m.com[1]))


def torso_link(biped: Biped) -> str:
    """The URDF link the floating root joint carries (the torso): its body frame's name."""
    model = biped.model
    for frame in model.frames:
        if frame.parentJoint == 1 and frame.type == pin.FrameType.BODY:
            return frame.name
    raise ModelError("no link is attached to the floating root joint", path=str(biped.urdf_path))


def base_rows(biped: Biped, samples: WrenchSamples) -> tuple[np.ndarray, np.ndarray]:
    """(Y, r) of (1) stacked over the samples: Y (3N x 10 (njoints - 1)) the regressor's base rows, r (3N)
    the floor's wrench on the base coordinates (F_x, F_z, M_y - (z_b F_x - x_b F_z))."""
    model, data = biped.model, biped.model.createData()
    n = len(samples)
    Y = np.empty((3 * n, _LINK_PARAMETERS * (model.njoints - 1)))
    r = np.empty(3 * n)
    for k in range(n):
        q, f = samples.q_f[k], samples.wrench[k]
        Y[3 * k:3 * k + 3] = pin.computeJointTorqueRegressor(model, data, q, samples.v_f[k], samples.a_f[k])[:3]
        r[3 * k:3 * k + 3] = (f[0], f[1], f[2] - (q[1] * f[0] - q[0] * f[1]))
    return Y, r


def _rms(x: np.ndarray) -> tuple[float, float, float]:
    rows = x.reshape(-1, 3)
    return tuple(float(v) for v in np.sqrt(np.mean(rows * rows, axis=0)))


def estimate_torso(biped: Biped, samples: WrenchSamples) -> TorsoEstimate:
    """The torso's (m, c, I) of the robot that produced `samples`, every other link as in `biped` (the
    controller's model): least squares on (2) (module docstring). `IdentificationError` with fewer
    than `MIN_SAMPLES` samples, a regressor whose column-scaled condition number exceeds
    `MAX_CONDITION` (a motion that does not excite a parameter), or an estimate that is no body."""
    n = len(samples)
    if n < MIN_SAMPLES:
        raise IdentificationError(f"{n} samples are too few to fit the torso's {len(TORSO_PARAMETERS)} "
                                  f"parameters (at least {MIN_SAMPLES})", samples=n)
    Y, r = base_rows(biped, samples)
    torso_cols = _COLUMNS
    known = np.concatenate([np.asarray(biped.model.inertias[j].toDynamicParameters())
                            for j in range(2, biped.model.njoints)])
    A = Y[:, torso_cols]
    b = r - Y[:, _LINK_PARAMETERS:] @ known
    scale = np.linalg.norm(A, axis=0)
    if not (scale > 0.0).all():
        raise IdentificationError("the samples do not excite the torso's "
                                  f"{TORSO_PARAMETERS[int(np.argmin(scale))]} at all", samples=n,
                                  condition=math.inf)
    sv = np.linalg.svd(A / scale, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if not condition <= MAX_CONDITION:
        raise IdentificationError(f"the samples leave the torso's parameters unidentifiable (condition number "
                                  f"{condition:.3g} > {MAX_CONDITION:g}: the motion does not excite them)",
                                  samples=n, condition=condition)
    theta = np.linalg.lstsq(A / scale, b, rcond=None)[0] / scale
    if not theta[0] > MIN_MASS:
        raise IdentificationError(f"the fitted torso mass {theta[0]:.4g} kg is not positive", samples=n,
                                  condition=condition)
    estimate = TorsoParameters.from_vector(theta)
    if not estimate.inertia > MIN_INERTIA:
        raise IdentificationError(f"the fitted torso inertia about its CoM {estimate.inertia:.4g} kg·m² is not "
                                  "positive", samples=n, condition=condition)
    return TorsoEstimate(estimate=estimate, model=TorsoParameters.of(biped), samples=n,
                         residual_rms=_rms(A @ theta - b), rhs_rms=_rms(b), condition=condition)


def adapted_biped(biped: Biped, estimate: TorsoEstimate, out: str | Path) -> Biped:
    """`biped`'s robot with the estimated torso: its URDF with `TorsoEstimate.link_change` applied,
    written to `out` and loaded with `biped`'s description. `ModelError` if the loaded torso is not the
    estimate (a torso link carrying other links' masses fixed to it)."""
    link = torso_link(biped)
    path = perturbed_urdf(biped.urdf_path, [estimate.link_change(link)], out)
    adapted = Biped(path, biped.description)
    got, want = TorsoParameters.of(adapted).vector(), estimate.estimate.vector()
    if not np.allclose(got, want, rtol=ROUND_TRIP_RTOL, atol=ROUND_TRIP_RTOL * float(np.abs(want).max())):
        raise ModelError(f"the adapted model's torso {got} is not the estimate {want} (link '{link}' is not "
                         "the root joint's only mass)", path=str(path), element=link)
    return adapted


__all__ = ["MAX_CONDITION", "MIN_SAMPLES", "TORSO_PARAMETERS", "IdentificationError", "TorsoEstimate",
           "TorsoParameters", "WrenchSamples", "adapted_biped", "base_rows", "estimate_torso", "torso_link"]
