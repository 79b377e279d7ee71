"""Disturbances that only the plant feels (the controller never sees them): pushes and forces on the torso.

`Push`: an impulse P = (P_x, P_z) [N·s] on the torso at its centre of mass, at the instant the path
parameter of step k crosses s. It is impulsive with the stance foot held: on the single-support
model the joint velocities jump by

    Δq̇ = M⁻¹ J_tᵀ P,

M the 6×6 single-support mass matrix and J_t = J_t,f T the planar position Jacobian of the torso
CoM (J_t,f on the floating model, T the map q̇ ↦ q̇_f that keeps the stance sole still), and the
ground takes the impulse Λ = (Λ_x, Λ_z, Λ_My) that keeps the foot still: the base rows of
M_f T Δq̇ = J_t,fᵀ P + J_cᵀ Λ. Λ may pull (Λ_z < 0): a real push lasts tens of milliseconds, over
which the foot's weight-bearing force absorbs it, so that is no failure in itself; the contact checks
after the push judge the foot. The controller's s and ṡ do not jump.

`Force`: a constant force on the torso CoM over a time window, in the plant's dynamics (RK4 sees it
at every stage, the ground wrench includes it); a `Push` with a duration is the same force P / duration
from the instant its step reaches s.

Sensor noise and delay: the controller measures q and q̇ with seeded Gaussian noise (`SensorNoise`)
or acts on measurements `Delay.periods` control periods old. Both act at the control instants of
the sampled-data mode, where a measurement happens; the controller's own s and ṡ are exact.

Model mismatch: a plant with its own URDF (the controller keeps its own); `perturbed_urdf` writes one
from another with chosen links' masses, inertias and CoM positions scaled or moved (`LinkChange`).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import ModelError, OptionError
from .model import Biped

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: The shortest force window [s]: shorter ones would fall inside the simulator's edge tolerance; a
#: shorter push is an impulse (duration 0).
MIN_DURATION = 1e-6
#: The floating model's root joint carries the torso (the URDF's root link).
_TORSO_JOINT = 1


@dataclass(frozen=True)
class Push:
    """An impulse `impulse` = (P_x, P_z) [N·s] on the torso CoM when step `step` (0-based) reaches s.

    `duration` [s] 0 makes it impulsive (the joint velocities jump, `push_jump`); a positive duration
    spreads it as the constant force P / duration on the torso CoM from that instant (`Force`).
    """

    step: int
    s: float
    impulse: tuple[float, float]
    duration: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.step, (int, np.integer)) and self.step >= 0):
            raise OptionError(f"a push's step index must be an integer >= 0, got {self.step!r}", option="push",
                              value=self.step)
        if not 0.0 <= self.s <= 1.0:
            raise OptionError(f"a push's path parameter must lie in [0, 1], got {self.s}", option="push",
                              value=self.s)
        impulse = tuple(float(v) for v in self.impulse)
        if len(impulse) != 2 or not all(np.isfinite(impulse)):
            raise OptionError(f"a push's impulse is (P_x, P_z) in N·s, finite, got {self.impulse!r}", option="push",
                              value=self.impulse)
        object.__setattr__(self, "impulse", impulse)
        if not (np.isfinite(self.duration) and (self.duration == 0.0 or self.duration >= MIN_DURATION)):
            raise OptionError(f"a push's duration must be 0 (impulsive) or at least {MIN_DURATION:g} s, got "
                              f"{self.duration}", option="push_duration", value=self.duration)

    @property
    def force(self) -> tuple[float, float]:
        """The constant force P / duration [N] of a finite push (`duration` > 0)."""
        return (self.impulse[0] / self.duration, self.impulse[1] / self.duration)


@dataclass(frozen=True)
class Force:
    """A constant force `force` = (F_x, F_z) [N] on the torso CoM from time `t0` [s] (of the run's clock)
    for `duration` [s], in the plant's dynamics: on single support

        M q̈ + h = τ + J_tᵀ F,

    J_t the planar position Jacobian of the torso CoM, so that every RK4 stage sees it; the ground
    wrench the stance foot takes changes by the base rows of J_t,fᵀ F on the floating model. The
    integrator splits its steps at t0 and t0 + duration, so that each piece is smooth."""

    t0: float
    duration: float
    force: tuple[float, float]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.t0) and self.t0 >= 0.0):
            raise OptionError(f"a force's start time must be >= 0 s, got {self.t0}", option="force", value=self.t0)
        if not (np.isfinite(self.duration) and self.duration >= MIN_DURATION):
            raise OptionError(f"a force's duration must be at least {MIN_DURATION:g} s, got {self.duration} s",
                              option="force", value=self.duration)
        force = tuple(float(v) for v in self.force)
        if len(force) != 2 or not all(np.isfinite(force)):
            raise OptionError(f"a force is (F_x, F_z) in N, finite, got {self.force!r}", option="force",
                              value=self.force)
        object.__setattr__(self, "force", force)


@dataclass(frozen=True)
class ForceRecord:
    """A force on the torso as it began: its `source` (a `Force`, or a `Push` with a duration), the
    constant `force` [N], its start `time` and `duration` [s], the `step` and path parameter `s` there,
    and the state at its start (`q`, `dq`, role order, `stance_side`)."""

    source: Force | Push
    force: tuple[float, float]
    time: float
    duration: float
    step: int
    s: float
    stance_side: str
    q: np.ndarray
    dq: np.ndarray

    #: it acted over a time window (a `PushRecord` jumped the velocities instead)
    impulsive = False

    @property
    def kind(self) -> str:
        """"push" for a finite push, "force" for a `Force`."""
        return "push" if isinstance(self.source, Push) else "force"


@dataclass(frozen=True)
class PushRecord:
    """A push as it happened: `push`, its `time` [s] and the path parameter `s` there (the crossing),
    the state just before it (`q`, `dq`, role order, `stance_side`), the joint-velocity jump `dq_jump`
    [rad/s] (role order) and the `ground_impulse` (Λ_x, Λ_z, Λ_My) [N·s, N·s, N·m·s] the stance foot
    took to stay still."""

    push: Push
    time: float
    s: float
    stance_side: str
    q: np.ndarray
    dq: np.ndarray
    dq_jump: np.ndarray
    ground_impulse: np.ndarray
    #: the stance foot's pitch-rate jump [rad/s] of a push in the rotation phase (0 with the foot flat)
    foot_pitch_rate_jump: float = 0.0

    #: an impulsive push (`ForceRecord.kind` tells a finite push from a force)
    kind = "push"
    #: the velocities jumped (a `ForceRecord` acted over a time window instead)
    impulsive = True

    @property
    def step(self) -> int:
        """The step it happened in."""
        return self.push.step


def torso_com_jacobian(biped: Biped, q_f: np.ndarray) -> np.ndarray:
    """2×9 Jacobian of the torso CoM's world (x, z) on the floating model at q_f.

    The CoM c sits at r = R c from the torso joint's origin; its velocity is v + ω × r, whose x and z
    components are v_x + ω_y r_z and v_z - ω_y r_x in the sagittal plane.
    """
    model, data = biped.model, biped.data
    pin.computeJointJacobians(model, data, q_f)
    J = pin.getJointJacobian(model, data, _TORSO_JOINT, _LWA)
    r = data.oMi[_TORSO_JOINT].rotation @ model.inertias[_TORSO_JOINT].lever
    return np.vstack((J[0] + r[2] * J[4], J[2] - r[0] * J[4]))


def push_jump(biped: Biped, side: str, q: np.ndarray, dq: np.ndarray, impulse: tuple[float, float]
              ) -> tuple[np.ndarray, np.ndarray]:
    """(Δq̇, Λ) of an impulse P on the torso CoM with the `side` sole held (module docstring).

    Δq̇ = M⁻¹ J_tᵀ P on the single-support model; Λ from the floating model's base rows.
    """
    P = np.asarray(impulse, dtype=float)
    fs = biped.floating_state(side, q, dq)
    Jt_f = torso_com_jacobian(biped, fs.q_f)
    support = biped.support(side, q, dq)
    dq_jump = np.linalg.solve(support.M, (Jt_f @ fs.T).T @ P)
    Mf = pin.crba(biped.model, biped.data, fs.q_f)
    Mf = np.triu(Mf) + np.triu(Mf, 1).T
    Jc = biped.sole_jacobian(side, fs.q_f)
    base = slice(0, 3)
    rhs = (Mf @ (fs.T @ dq_jump) - Jt_f.T @ P)[base]
    ground = np.linalg.solve(Jc[:, base].T, rhs)
    return dq_jump, ground


def toe_push_jump(biped: Biped, side: str, theta: float, q: np.ndarray, impulse: tuple[float, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(ΔQ̇, Λ) of an impulse P on the torso CoM in the rotation phase, the `side` foot pivoting on its
    toe edge at pitch θ (`model.ToeModel`): M₇ ΔQ̇ = J_tᵀ P on Q = (θ_f, q) (the pivot transmits no
    moment, so the foot's rate jumps too), and the toe's impulse Λ = (W ΔQ̇ - (J_t,fᵀ P)[:2], -toe_x Λ_z)
    at the flat sole's origin (the force through the toe)."""
    toe = biped.toe_model(side)
    q = np.asarray(q, dtype=float)
    M7, _, W, _ = toe.terms(theta, q, 0.0, np.zeros(len(q)))
    g7, g_root = toe.torso_force(theta, q, impulse)
    dQ_jump = np.linalg.solve(M7, g7)
    ground = W @ dQ_jump - g_root
    return dQ_jump, np.array([ground[0], ground[1], -toe.toe_x * ground[1]])


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise of standard deviation `q_std` [rad] and `dq_std` [rad/s] on every joint angle and
    rate the controller measures, from `numpy.random.default_rng(seed)`: at each control instant one
    draw of 6 for q, then one of 6 for q̇ (role order), so that a seed gives one run."""

    q_std: float = 0.0
    dq_std: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("q_std", "dq_std"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise OptionError(f"must be a standard deviation >= 0, got {value}", option=name, value=value)
        if not (isinstance(self.seed, (int, np.integer)) and self.seed >= 0):  # numpy's generators need >= 0
            raise OptionError(f"must be an integer >= 0, got {self.seed!r}", option="seed", value=self.seed)

    def generator(self) -> np.random.Generator:
        """The run's generator, fresh for each run."""
        return np.random.default_rng(self.seed)


@dataclass(frozen=True)
class Delay:
    """The controller acts on measurements `periods` control periods old. Measurements do not cross an
    impact (the stance leg and the roles change there): for the first `periods` instants of a step the
    controller uses the step's first measurement."""

    periods: int

    def __post_init__(self) -> None:
        if not (isinstance(self.periods, (int, np.integer)) and self.periods >= 0):
            raise OptionError(f"must be an integer >= 0, got {self.periods!r}", option="delay", value=self.periods)


@dataclass(frozen=True)
class LinkChange:
    """How one link of the plant differs from the URDF: its mass times `mass_scale`, its inertia tensor
    times `inertia_scale` (None: the mass's scale, a denser link of the same shape), its CoM moved by
    `com_shift` = (dx, dz) [m] in the link's frame."""

    link: str
    mass_scale: float = 1.0
    inertia_scale: float | None = None
    com_shift: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("mass_scale", "inertia_scale"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0.0):
                raise OptionError(f"{name} of link '{self.link}' must be positive, got {value}", option=name,
                                  value=value)
        shift = tuple(float(v) for v in self.com_shift)
        if len(shift) != 2 or not all(np.isfinite(shift)):
            raise OptionError(f"com_shift of link '{self.link}' is (dx, dz) in m, got {self.com_shift!r}",
                              option="com_shift", value=self.com_shift)
        object.__setattr__(self, "com_shift", shift)


def _numbers(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def perturbed_urdf(source: str | Path, changes: Sequence[LinkChange], out: str | Path) -> Path:
    """Write to `out` the URDF `source` with each `LinkChange` applied to its link's <inertial>.

    `ModelError` names the file and the link if a link is missing or has no <inertial> to change.
    """
    source, out = Path(source), Path(out)
    try:
        tree = ET.parse(source)
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"cannot read the URDF to perturb ({exc})", path=str(source)) from None
    links = {link.get("name"): link for link in tree.getroot().iter("link")}
    for change in changes:
        link = links.get(change.link)
        inertial = link.find("inertial") if link is not None else None
        if inertial is None:
            raise ModelError(f"link '{change.link}' {'is missing' if link is None else 'has no <inertial>'}",
                             path=str(source), element=change.link)
        mass = inertial.find("mass")
        mass.set("value", repr(float(mass.get("value")) * change.mass_scale))
        scale = change.mass_scale if change.inertia_scale is None else change.inertia_scale
        inertia = inertial.find("inertia")
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            inertia.set(key, repr(float(inertia.get(key, "0")) * scale))
        origin = inertial.find("origin")
        if origin is None:
            origin = ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
        x, y, z = _numbers(origin.get("xyz", "0 0 0"))
        dx, dz = change.com_shift
        origin.set("xyz", f"{x + dx!r} {y!r} {z + dz!r}")
    tree.write(out, encoding="unicode", xml_declaration=True)
    return out


__all__ = ["Delay", "Force", "ForceRecord", "LinkChange", "Push", "PushRecord", "SensorNoise", "perturbed_urdf",
           "push_jump", "torso_com_jacobian"]
