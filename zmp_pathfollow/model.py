"""Pinocchio model of a sagittal biped in single support (stance sole flat and fixed on the ground).

The URDF is loaded twice: with its root link fixed (kinematics of the tree) and with a planar root
joint PX + PZ + RY (`JointModelPlanar` is the x-y plane, the wrong one) for dynamics and impacts.
With the stance sole fixed flat, the 6 joint angles q (in role order, `description.ROLES`) fix the
whole floating configuration q_f; the stance sole's constraint J_c q̇_f = 0 (3 rows: x, z, pitch)
fixes the base velocity. Writing q̇_f = T(q) q̇ + 0 and q̈_f = T q̈ + a_0 (a_0 is the base acceleration
that keeps the sole still when q̈ = 0), the constrained dynamics

    M_f q̈_f + h_f = Sᵀ τ + J_cᵀ λ,          J_c q̈_f + J̇_c q̇_f = 0            (docs/method.md, "Single support")

reduce to M q̈ + h = τ with M = Tᵀ M_f T, h = Tᵀ (M_f a_0 + h_f) (Tᵀ J_cᵀ = 0), and the three
unactuated base rows give the ground wrench λ = (F_x, F_z, M_y) on the stance foot at the sole origin,
affine in q̈. Its zero moment point, measured from the point below the stance ankle, is l = -M_y / F_z.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from .description import DEFAULT_URDF, N_JOINTS, SIDES, RobotDescription, other_side
from .errors import ModelError

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Rows of a 6-D spatial quantity that live in the sagittal plane: x, z, pitch (about y).
PLANAR_ROWS = (0, 2, 4)
_AXIS_TOL = 1e-9
#: A collision box counts as the sole if its lowest face lies this close to the sole frame's plane [m].
SOLE_PLANE_TOL = 1e-3


def planar_root_joint() -> pin.JointModelComposite:
    """The sagittal floating root: translation x, translation z, rotation about y (in that order)."""
    joint = pin.JointModelComposite()
    joint.addJoint(pin.JointModelPX())
    joint.addJoint(pin.JointModelPZ())
    joint.addJoint(pin.JointModelRY())
    return joint


def swap_roles(x: np.ndarray) -> np.ndarray:
    """Exchange the stance and swing halves of a role-ordered 6-vector (the leg swap at impact).

    Both legs hang from the torso with the same joint conventions, so the swap is a plain exchange of
    left and right values; it is an involution.
    """
    return np.concatenate((x[3:], x[:3]))


def _numbers(text: str, count: int, what: str, spath: str, element: str) -> np.ndarray:
    """`count` floats from a URDF attribute, or `ModelError` naming the element and the attribute."""
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        values = np.array([])
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise ModelError(f"{what} of '{element}' is '{text}', not {count} finite number(s)",
                         path=spath, element=element)
    return values


def urdf_total_mass(path: Path) -> float:
    """Sum of the <mass> of every link in a URDF [kg] (the reference for Pinocchio's total mass)."""
    root = ET.parse(path).getroot()
    return float(sum(float(m.get("value")) for m in root.findall("link/inertial/mass")))


def validate_urdf(path: Path, description: RobotDescription) -> None:
    """Check the URDF file for what this package needs, before Pinocchio sees it.

    Raises `ModelError` naming the file and the element: missing or unparsable file, a missing joint or
    sole frame, a joint that is not revolute about +y, a non-positive mass or inertia.
    """
    spath = str(path)
    if path.is_dir():
        raise ModelError("is a directory, expected a URDF file", path=spath)
    if not path.is_file():
        raise ModelError("URDF file not found", path=spath)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"URDF is not valid XML ({exc})", path=spath) from None
    if root.tag != "robot":
        raise ModelError(f"root element is <{root.tag}>, expected <robot>", path=spath, element=root.tag)
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {link.get("name"): link for link in root.findall("link")}
    for side in SIDES:
        for name in description.joints(side):
            joint = joints.get(name)
            if joint is None:
                raise ModelError(f"joint '{name}' is missing", path=spath, element=name)
            if joint.get("type") not in ("revolute", "continuous"):
                raise ModelError(f"joint '{name}' is of type '{joint.get('type')}', expected revolute",
                                 path=spath, element=name)
            axis_el = joint.find("axis")
            axis_text = axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0"
            axis = _numbers(axis_text, 3, "axis", spath, name)
            if np.linalg.norm(axis - (0.0, 1.0, 0.0)) > _AXIS_TOL:
                raise ModelError(f"joint '{name}' axis is ({axis_text}), expected (0 1 0) (+y)",
                                 path=spath, element=name)
            origin = joint.find("origin")
            if origin is not None:
                _numbers(origin.get("xyz", "0 0 0"), 3, "origin xyz", spath, name)
                if np.any(np.abs(_numbers(origin.get("rpy", "0 0 0"), 3, "origin rpy", spath, name)) > _AXIS_TOL):
                    raise ModelError(f"joint '{name}' origin is rotated (rpy={origin.get('rpy')}); "
                                     "the sagittal model needs unrotated joint frames", path=spath, element=name)
        sole = description.sole(side)
        if sole not in links and sole not in joints:
            raise ModelError(f"sole frame '{sole}' is missing (no link or joint of that name)",
                             path=spath, element=sole)
    for name, link in links.items():
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass_el = inertial.find("mass")
        if mass_el is None:
            raise ModelError(f"link '{name}' has no <mass>", path=spath, element=name)
        mass = float(_numbers(mass_el.get("value", ""), 1, "mass", spath, name)[0])
        origin = inertial.find("origin")
        if origin is not None:
            _numbers(origin.get("xyz", "0 0 0"), 3, "inertial origin xyz", spath, name)
            _numbers(origin.get("rpy", "0 0 0"), 3, "inertial origin rpy", spath, name)
        if not mass > 0.0:
            raise ModelError(f"link '{name}' has mass {mass}, which is not positive",
                             path=spath, element=name)
        inertia_el = inertial.find("inertia")
        if inertia_el is None:
            raise ModelError(f"link '{name}' has no <inertia>", path=spath, element=name)
        c = {k: float(_numbers(inertia_el.get(k, "0"), 1, k, spath, name)[0])
             for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        tensor = np.array([[c["ixx"], c["ixy"], c["ixz"]],
                           [c["ixy"], c["iyy"], c["iyz"]],
                           [c["ixz"], c["iyz"], c["izz"]]])
        eig = np.linalg.eigvalsh(tensor)
        if not eig.min() > 0.0:
            raise ModelError(f"link '{name}' inertia is not positive definite "
                             f"(ixx={c['ixx']}, iyy={c['iyy']}, izz={c['izz']}, smallest eigenvalue {eig.min():.3g})",
                             path=spath, element=name)


def sole_extent(path: Path, fixed: pin.Model, sole: str) -> tuple[float, float] | None:
    """(heel_x, toe_x) [m] of a sole, read from the URDF's collision boxes; None if it has none.

    The boxes of the links rigidly attached to the sole frame's joint whose lowest face is flat on the
    sole frame's plane (within `SOLE_PLANE_TOL`) make the sole; its extent is the x range of their
    bottom corners, in the sole frame.
    """
    frame = fixed.frames[fixed.getFrameId(sole)]
    to_sole = frame.placement.inverse()
    root = ET.parse(path).getroot()
    xs = []
    for link in root.findall("link"):
        name = link.get("name")
        if not fixed.existFrame(name, pin.FrameType.BODY):
            continue
        body = fixed.frames[fixed.getFrameId(name, pin.FrameType.BODY)]
        if body.parentJoint != frame.parentJoint:
            continue
        for collision in link.findall("collision"):
            box = collision.find("geometry/box")
            if box is None:
                continue
            origin = collision.find("origin")
            xyz = _numbers(origin.get("xyz", "0 0 0") if origin is not None else "0 0 0", 3,
                           "collision origin xyz", str(path), name)
            rpy = _numbers(origin.get("rpy", "0 0 0") if origin is not None else "0 0 0", 3,
                           "collision origin rpy", str(path), name)
            size = _numbers(box.get("size", ""), 3, "box size", str(path), name)
            place = to_sole * body.placement * pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)
            signs = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
            corners = (place.rotation @ (signs * size).T).T + place.translation
            low = corners[:, 2].min()
            bottom = corners[np.abs(corners[:, 2] - low) <= _AXIS_TOL]
            if len(bottom) == 4 and abs(low) <= SOLE_PLANE_TOL:
                xs.extend(bottom[:, 0])
    return (float(min(xs)), float(max(xs))) if xs else None


def planar_pose(placement: pin.SE3) -> np.ndarray:
    """(x, z, pitch) of a frame whose rotation is about y only: R = R_y(pitch), R[0,2] = sin(pitch)."""
    r = placement.rotation
    return np.array([placement.translation[0], placement.translation[2], math.atan2(r[0, 2], r[0, 0])])


def zmp_row(W: np.ndarray, w: np.ndarray, l: float) -> tuple[np.ndarray, float]:
    """(a, b) with a·q̈ + b = M_y + l F_z for the ground wrench λ = W q̈ + w (rows F_x, F_z, M_y).

    It vanishes iff the ZMP -M_y / F_z is at l: the row (N_0 + l N_L) q̈ + h_0 + l h_l of eq. 10
    (docs/method.md, "Single support"), which the control law sets to zero through s̈ (eq. 28).
    """
    return W[2] + l * W[1], float(w[2] + l * w[1])


def heel_toe_heights(z, pitch, heel_x: float, toe_x: float):
    """Heights [m] of the heel and toe of a sole at height z [m] and pitch [rad] (floats or arrays).

    The sole point at x = d in the sole frame sits at z - sin(pitch) d, since R_y(pitch) (d, 0, 0) has
    z-component -sin(pitch) d (`Biped.foot_points` gives the full points and velocities).
    """
    sn = math.sin(pitch) if isinstance(pitch, float) else np.sin(pitch)
    return z - sn * heel_x, z - sn * toe_x


def contact_wrench(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                   a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total wrench the environment exerts on a floating robot moving with (q, v, a), world frame.

    RNEA's backward pass leaves in `data.f[1]` the spatial force the root joint transmits to its
    subtree, i.e. the whole robot's momentum rate minus gravity (in the root's frame). Returns the
    force f and the moment n about the world origin. Works for any root joint (planar or free-flyer).
    RNEA does not update `data.oMi`; the root's placement is its `liMi` (its parent is the universe).
    """
    pin.rnea(model, data, q, v, a)
    wrench = data.liMi[1].act(data.f[1])
    return np.array(wrench.linear), np.array(wrench.angular)


def zmp_from_wrench(force: np.ndarray, moment: np.ndarray, ground_z: float = 0.0) -> np.ndarray:
    """ZMP (x, y) on the plane z = ground_z of a wrench (f, n about the world origin).

    The moment about p = (p_x, p_y, z_0) is n - p × f; its horizontal part vanishes at
    p_x = (-n_y + z_0 f_x) / f_z, p_y = (n_x + z_0 f_y) / f_z. In the sagittal plane, about the sole
    origin, this is l = -M_y / F_z.
    """
    f, n = force, moment
    return np.array([(-n[1] + ground_z * f[0]) / f[2], (n[0] + ground_z * f[1]) / f[2]])


def centroidal_zmp(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                   ground_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """ZMP (x, y) and ground force from the centre of mass and the centroidal angular momentum.

    f = m (c̈ - g), n_O = L̇_G + c × f (L_G about the CoM), then the ZMP of (f, n_O): the paper's
    route (eq. 10 in the plane), independent of RNEA's joint forces. Returns (zmp, f).
    """
    mass = pin.computeTotalMass(model)
    c = pin.centerOfMass(model, data, q, v, a)
    force = mass * (data.acom[0] - model.gravity.linear)
    pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
    moment = np.array(data.dhg.angular) + np.cross(c, force)
    return zmp_from_wrench(force, moment, ground_z), force


@dataclass(frozen=True)
class FootPoints:
    """Heel and toe of one sole in the world: positions (x, z) and velocities (ẋ, ż) [m, m/s]."""

    heel: np.ndarray
    toe: np.ndarray
    heel_velocity: np.ndarray
    toe_velocity: np.ndarray


@dataclass(frozen=True)
class FloatingState:
    """A single-support state on the floating model: q_f, v_f = T q̇, and q̈_f = T q̈ + a0."""

    q_f: np.ndarray
    v_f: np.ndarray
    T: np.ndarray
    a0: np.ndarray


@dataclass(frozen=True)
class SingleSupport:
    """Dynamics of one single-support state, in role order (stance hip, knee, ankle, swing ...).

    M q̈ + h = τ; ground wrench on the stance foot λ = (F_x, F_z, M_y) = W q̈ + w at the stance sole
    origin, world axes; the swing sole's pose (x, z, pitch) and velocity in the world. The floating
    state (q_f, v_f, T, a0) is computed on first use.
    """

    side: str
    q: np.ndarray
    dq: np.ndarray
    stance_x: float
    M: np.ndarray
    h: np.ndarray
    W: np.ndarray
    w: np.ndarray
    swing_pose: np.ndarray
    swing_velocity: np.ndarray
    biped: "Biped" = field(repr=False, compare=False)

    @cached_property
    def floating(self) -> FloatingState:
        """The same state on the floating model (the URDF with its planar root joint)."""
        return self.biped.floating_state(self.side, self.q, self.dq, self.stance_x)

    @property
    def q_f(self) -> np.ndarray:
        """Floating configuration (9) of the state."""
        return self.floating.q_f

    @property
    def v_f(self) -> np.ndarray:
        """Floating velocity (9) of the state."""
        return self.floating.v_f

    @property
    def T(self) -> np.ndarray:
        """q̇_f = T q̇ + 0: the map from joint rates to floating rates with the sole still."""
        return self.floating.T

    @property
    def a0(self) -> np.ndarray:
        """Base acceleration that keeps the sole still when q̈ = 0 (q̈_f = T q̈ + a0)."""
        return self.floating.a0

    def wrench(self, ddq: np.ndarray) -> np.ndarray:
        """Ground wrench (F_x, F_z, M_y) on the stance foot for joint accelerations q̈ [N, N, N·m]."""
        return self.W @ ddq + self.w

    def zmp(self, ddq: np.ndarray) -> float:
        """ZMP l = -M_y / F_z [m] from the point below the stance ankle, forward positive."""
        lam = self.wrench(ddq)
        return -lam[2] / lam[1]

    def zmp_row(self, l: float) -> tuple[np.ndarray, float]:
        """(a, b) with a·q̈ + b = M_y + l F_z, which vanishes iff the ZMP is at l (eq. 10 form)."""
        return zmp_row(self.W, self.w, l)

    def forward_dynamics(self, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations q̈ = M⁻¹ (τ - h) of the constrained plant."""
        return np.linalg.solve(self.M, tau - self.h)

    def inverse_dynamics(self, ddq: np.ndarray) -> np.ndarray:
        """Torques τ = M q̈ + h (eq. 29)."""
        return self.M @ ddq + self.h


#: Name of the stance models' frame at the torso's centre of mass (where pushes and forces act).
TORSO_COM_FRAME = "torso_com"
#: the floating base's frame (the torso link's origin) on the re-rooted models
BASE_FRAME = "floating_base"


def _reversed_tree(fixed: pin.Model, description: RobotDescription, side: str,
                   floating: bool, pivot_x: float = 0.0) -> tuple[pin.Model, int, int, int]:
    """The URDF tree re-rooted at the `side` sole, and the frame ids of the other (swing) sole, of
    the torso's centre of mass (`TORSO_COM_FRAME`, axes parallel to the torso's) and of the torso link's
    origin (`BASE_FRAME`: the floating model's base, whose pose is q_f[:3]).

    `pivot_x` [m]: the root sits at that point of the sole's x axis (the toe edge for the rotation
    phase, `ToeModel`) instead of the sole origin.

    `floating`: a planar root joint (PX, PZ, RY) sits at the stance sole; otherwise the stance foot is
    welded to the universe (its inertia then lies in `model.inertias[0]`, out of every algorithm), so the
    model's 6 coordinates are the joints alone. After the root come the stance ankle, knee and hip in
    reverse (each reversed joint's angle is minus the URDF angle), the torso, and the swing leg as in
    the URDF.
    """
    ids = [fixed.getJointId(n) for n in description.joints(side)]
    swing_ids = [fixed.getJointId(n) for n in description.joints(other_side(side))]
    hip, knee, ankle = ids
    sole = fixed.frames[fixed.getFrameId(description.sole(side))]
    if sole.parentJoint != ankle:
        raise ModelError(f"sole frame '{sole.name}' is not attached to joint "
                         f"'{description.joints(side)[2]}'", element=sole.name)
    place = fixed.jointPlacements
    model = pin.Model()
    model.name = f"{fixed.name}_{side}_stance" + ("" if floating else "_welded")
    model.gravity = fixed.gravity
    # each body's inertia is re-expressed in the frame of the reversed joint that now carries it
    root = model.addJoint(0, planar_root_joint(), pin.SE3.Identity(), "stance_sole_root") if floating else 0
    sole_inv = sole.placement.inverse()
    if pivot_x != 0.0:  # root_M_ankle = pivot_M_sole sole_M_ankle
        sole_inv = pin.SE3(np.eye(3), np.array([-pivot_x, 0.0, 0.0])) * sole_inv
    model.appendBodyToJoint(root, sole_inv.act(fixed.inertias[ankle]), pin.SE3.Identity())
    j_ankle = model.addJoint(root, pin.JointModelRY(), sole_inv, "reversed_" + fixed.names[ankle])
    model.appendBodyToJoint(j_ankle, place[ankle].inverse().act(fixed.inertias[knee]), pin.SE3.Identity())
    j_knee = model.addJoint(j_ankle, pin.JointModelRY(), place[ankle].inverse(), "reversed_" + fixed.names[knee])
    model.appendBodyToJoint(j_knee, place[knee].inverse().act(fixed.inertias[hip]), pin.SE3.Identity())
    j_hip = model.addJoint(j_knee, pin.JointModelRY(), place[knee].inverse(), "reversed_" + fixed.names[hip])
    torso_parent = fixed.parents[hip]
    torso = place[hip].inverse().act(fixed.inertias[torso_parent])
    model.appendBodyToJoint(j_hip, torso, pin.SE3.Identity())
    parent, offset = j_hip, place[hip].inverse()
    for jid in swing_ids:
        parent = model.addJoint(parent, pin.JointModelRY(), offset * place[jid], fixed.names[jid])
        model.appendBodyToJoint(parent, fixed.inertias[jid], pin.SE3.Identity())
        offset = pin.SE3.Identity()
    swing_sole = fixed.frames[fixed.getFrameId(description.sole(other_side(side)))]
    frame = model.addFrame(pin.Frame(swing_sole.name, parent, swing_sole.placement, pin.FrameType.OP_FRAME))
    com = model.addFrame(pin.Frame(TORSO_COM_FRAME, j_hip, pin.SE3(place[hip].rotation.T, torso.lever),
                                   pin.FrameType.OP_FRAME))
    base = model.addFrame(pin.Frame(BASE_FRAME, j_hip, place[hip].inverse(), pin.FrameType.OP_FRAME))
    return model, frame, com, base


class StanceModel:
    """The biped re-rooted at one stance sole, so that single support needs no constraint projection.

    Built from the URDF's own Pinocchio model: a planar root joint (PX, PZ, RY) sits at the stance
    sole, then the stance foot, the stance ankle, knee and hip in reverse (each reversed joint's angle
    is minus the URDF angle), the torso, and the swing leg as in the URDF. With the root at rest at
    the origin (the sole held flat), one `crba` and one `nonLinearEffects` on this model give

        M = M_f[3:, 3:],  h = h_f[3:]            (reduced dynamics M q̈ + h = τ)
        λ = M_f[:3, 3:] q̈ + h_f[:3]              (the ground wrench the root must receive)

    i.e. the same M, h, W, w as the projection of the floating model (tests check round-off
    agreement), at a fraction of the cost. Requires unrotated joint frames (`validate_urdf`).

    Native coordinates. The model's own joint coordinates are y = S q, with S the signed permutation
    y[ORDER[i]] = SIGN[i] q[i] (an involution: S = Sᵀ = S⁻¹). In them the dynamics are
    M_y ÿ + h_y = τ_y with M_y = S M S, h_y = S h, τ_y = S τ, and λ = M_f[:3, 3:] ÿ + h_f[:3]: the
    `native_*` methods work there with no sign flip or permutation: they are the Python statements of
    what the extension (`native`) computes on copies of these models, which tests hold it to.
    `welded` is the same tree with the stance foot fixed to the universe (6 coordinates y), whose ABA
    returns ÿ = M_y⁻¹ (τ_y - h_y) in one call.
    """

    #: reversed-model joint index of each role: stance ankle, knee, hip come first, reversed
    ORDER = np.array([2, 1, 0, 3, 4, 5])
    SIGN = np.array([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0])

    def __init__(self, fixed: pin.Model, description: RobotDescription, side: str):
        self.side = side
        self.model, self.swing_sole_id, self.torso_com_id, self.base_frame_id = _reversed_tree(
            fixed, description, side, floating=True)
        self.data = self.model.createData()
        self.welded, self.welded_swing_sole_id, _, _ = _reversed_tree(fixed, description, side, floating=False)
        self.welded_data = self.welded.createData()
        self._q = np.zeros(self.model.nq)
        self._v = np.zeros(self.model.nv)
        self._sel = 3 + self.ORDER
        nv = self.model.nv
        # flat indices into M_f of the role-ordered blocks M (6x6) then W (3x6), and into h_f of h then
        # w, with their signs: one np.take and one product per matrix (np.take beats fancy indexing)
        m_idx = self._sel[:, None] * nv + self._sel[None, :]
        w_idx = np.arange(3)[:, None] * nv + self._sel[None, :]
        self._mw_idx = np.concatenate((m_idx.ravel(), w_idx.ravel()))
        self._mw_sign = np.concatenate((np.outer(self.SIGN, self.SIGN).ravel(), np.tile(self.SIGN, 3)))
        self._hw_idx = np.concatenate((self._sel, np.arange(3)))
        self._hw_sign = np.concatenate((self.SIGN, np.ones(3)))

    def terms(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(M, h, W, w) in role order at (q, q̇): M q̈ + h = τ and λ = W q̈ + w."""
        sel, sign = self._sel, self.SIGN
        self._q[sel] = sign * q
        self._v[sel] = sign * dq
        Mf = pin.crba(self.model, self.data, self._q)
        hf = pin.nonLinearEffects(self.model, self.data, self._q, self._v)
        mw = Mf.take(self._mw_idx) * self._mw_sign
        hw = hf.take(self._hw_idx) * self._hw_sign
        return mw[:36].reshape(6, 6), hw[:6], mw[36:].reshape(3, 6), hw[6:]

    def swing_sole(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Swing sole (x, z, pitch) relative to the stance sole, and its (ẋ, ż, ω_y)."""
        self._q[self._sel] = self.SIGN * q
        self._v[self._sel] = self.SIGN * dq
        pin.forwardKinematics(self.model, self.data, self._q, self._v)
        pose = planar_pose(pin.updateFramePlacement(self.model, self.data, self.swing_sole_id))
        vel = pin.getFrameVelocity(self.model, self.data, self.swing_sole_id, _LWA)
        return pose, np.array([vel.linear[0], vel.linear[2], vel.angular[1]])

    # -- native coordinates (the extension's terms, in Python) ---------------------------------
    @classmethod
    def to_native(cls, q: np.ndarray) -> np.ndarray:
        """y = S q along the last axis (role order to the model's own coordinates)."""
        q = np.asarray(q, dtype=float)
        y = np.empty_like(q)
        y[..., cls.ORDER] = cls.SIGN * q
        return y

    @classmethod
    def from_native(cls, y: np.ndarray) -> np.ndarray:
        """q = S y along the last axis (S is an involution)."""
        return cls.SIGN * np.asarray(y, dtype=float)[..., cls.ORDER]

    def native_terms(self, q9: np.ndarray, v9: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M_f, h_f) of the re-rooted floating model at q9 = (0, 0, 0, y), v9 = (0, 0, 0, ẏ).

        M_y = M_f[3:, 3:], h_y = h_f[3:]; the ground wrench is λ = M_f[:3, 3:] ÿ + h_f[:3].
        """
        return pin.crba(self.model, self.data, q9), pin.nonLinearEffects(self.model, self.data, q9, v9)

    def native_wrench(self, q9: np.ndarray, v9: np.ndarray, a9: np.ndarray) -> np.ndarray:
        """RNEA on the floating model with the root at rest: (λ, τ_y) = M_f a9 + h_f, with a9 = (0, 0, 0, ÿ)."""
        return pin.rnea(self.model, self.data, q9, v9, a9)

    def torso_force(self, q: np.ndarray, force: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """A force F = (F_x, F_z) [N] on the torso CoM at q (role order): its generalized force J_tᵀ F on
        the joints (role order, added to τ in M q̈ + h = τ + J_tᵀ F) and on the root (3), which the ground
        wrench loses: λ = W q̈ + w - (J_t,fᵀ F)[:3]."""
        self._q[self._sel] = self.SIGN * q
        g = self.native_torso_force(self._q, force)
        return self.SIGN * g[self._sel], g[:3]

    def native_torso_force(self, q9: np.ndarray, force: tuple[float, float]) -> np.ndarray:
        """J_t,fᵀ F on the floating model at q9: the x and z rows of the torso CoM frame's Jacobian
        (LOCAL_WORLD_ALIGNED) weighted by (F_x, F_z); the extension's `Stepper.set_force` computes this."""
        J = pin.computeFrameJacobian(self.model, self.data, q9, self.torso_com_id, _LWA)
        return J[0] * force[0] + J[2] * force[1]

    def native_forward_dynamics(self, y: np.ndarray, dy: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """ÿ = M_y⁻¹ (τ_y - h_y) by Pinocchio's ABA on the welded model (stance foot fixed)."""
        return pin.aba(self.welded, self.welded_data, y, dy, tau)

    def native_swing_pose(self, y: np.ndarray) -> np.ndarray:
        """Swing sole (x, z, pitch) relative to the stance sole at native coordinates y."""
        pin.forwardKinematics(self.welded, self.welded_data, y)
        return planar_pose(pin.updateFramePlacement(self.welded, self.welded_data, self.welded_swing_sole_id))


class ToeModel:
    """The rotation phase: the biped pivoting on the stance foot's toe edge (7 DOF).

    The tree of `StanceModel` re-rooted at the toe edge (x = toe_x on the stance sole) instead of the
    sole origin: a planar root (PX, PZ, RY) whose translation is held at rest at the toe and whose
    rotation is the stance foot's absolute pitch θ_f (positive: heel up), then the six joints. With
    Q = (θ_f, q) (q in role order) one `crba` and one `nonLinearEffects` give

        M₇ Q̈ + h₇ = (0, τ)        (the pivot transmits no moment: row 0 is the angular momentum
                                     balance about the toe, dL_toe/dt = moment of gravity about it)
        R = W Q̈ + w                (the toe reaction (R_x, R_z) [N], world axes)

    with M₇ = M_f[2:, 2:] and W = M_f[:2, 2:] (signs and order of the joints as `StanceModel`).
    """

    def __init__(self, fixed: pin.Model, description: RobotDescription, side: str):
        self.side = side
        #: the toe edge's x on the stance sole [m], where the root sits
        self.toe_x = float(description.toe_x)
        self.model, self.swing_sole_id, self.torso_com_id, self.base_frame_id = _reversed_tree(
            fixed, description, side, floating=True, pivot_x=description.toe_x)
        self.data = self.model.createData()
        self._q = np.zeros(self.model.nq)
        self._v = np.zeros(self.model.nv)
        self._sel = np.concatenate(([2], 3 + StanceModel.ORDER))
        self._sign = np.concatenate(([1.0], StanceModel.SIGN))

    def _load(self, theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray) -> None:
        self._q[self._sel] = self._sign * np.concatenate(([theta], q))
        self._v[self._sel] = self._sign * np.concatenate(([dtheta], dq))

    def terms(self, theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(M₇, h₇, W, w) at the foot pitch θ_f [rad] and joints q (role order) and their rates."""
        self._load(theta, q, dtheta, dq)
        Mf = pin.crba(self.model, self.data, self._q)
        Mf = np.triu(Mf) + np.triu(Mf, 1).T
        hf = pin.nonLinearEffects(self.model, self.data, self._q, self._v)
        sel, sign = self._sel, self._sign
        M7 = Mf[np.ix_(sel, sel)] * np.outer(sign, sign)
        return M7, hf[sel] * sign, Mf[:2][:, sel] * sign, hf[:2].copy()

    def swing_pose(self, theta: float, q: np.ndarray) -> np.ndarray:
        """Swing sole (x, z, pitch) in the world relative to the stance sole's flat origin (the toe edge at
        (toe_x, 0)) with the stance foot pitched θ [rad] and joints q (role order)."""
        self._load(theta, q, 0.0, np.zeros(len(q)))
        pin.forwardKinematics(self.model, self.data, self._q)
        pose = planar_pose(pin.updateFramePlacement(self.model, self.data, self.swing_sole_id))
        pose[0] += self.toe_x
        return pose

    def torso_force(self, theta: float, q: np.ndarray, force: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """A force F = (F_x, F_z) [N] on the torso CoM: its generalized force on Q = (θ_f, q) (7, added to
        (0, τ) in M₇ Q̈ + h₇ = (0, τ) + J_tᵀ F) and on the root's translation (2), which the toe reaction
        loses: R = W Q̈ + w - (J_t,fᵀ F)[:2]."""
        self._load(theta, q, 0.0, np.zeros(len(q)))
        J = pin.computeFrameJacobian(self.model, self.data, self._q, self.torso_com_id, _LWA)
        g = J[0] * force[0] + J[2] * force[1]
        return self._sign * g[self._sel], g[:2]


@dataclass(frozen=True)
class Centroidal:
    """Centre of mass and angular momentum about the point A0 below the stance ankle (the paper's route).

    x_G, z_G; J_G (2x6) and drift (J̇_G q̇, 2) so that (ẍ_G, z̈_G) = J_G q̈ + drift; L = N q̇ about A0
    and L̇ = N q̈ + Ṅq̇ (`N_drift`). Ground reaction R = m (J_G q̈ + drift) + m g e_z; ZMP from
    l R_z = m g x_G - L̇, i.e. eq. 10 (N_0 + l N_L) q̈ + h_0 + l h_l = 0 with
    N_0 = N, N_L = m ∂z_G/∂q, h_0 = Ṅq̇ - m g x_G, h_l = m (q̇ᵀ ∂²z_G/∂q² q̇ + g).
    """

    mass: float
    gravity: float
    com: np.ndarray
    com_jacobian: np.ndarray
    com_drift: np.ndarray
    N: np.ndarray
    N_drift: float

    def reaction(self, ddq: np.ndarray) -> np.ndarray:
        """Ground reaction force (R_x, R_z) = m (G̈ + g e_z) [N] (the paper's eqs. 5-6)."""
        acc = self.com_jacobian @ ddq + self.com_drift
        return self.mass * (acc + np.array([0.0, self.gravity]))

    def zmp_equation(self, l: float) -> tuple[np.ndarray, float]:
        """(N_0 + l N_L, h_0 + l h_l) of eq. 10 (corrected)."""
        m, g = self.mass, self.gravity
        a = self.N + l * m * self.com_jacobian[1]
        b = self.N_drift - m * g * self.com[0] + l * m * (self.com_drift[1] + g)
        return a, b

    def zmp(self, ddq: np.ndarray) -> float:
        """l = (m g x_G - L̇) / R_z [m]."""
        r_z = self.reaction(ddq)[1]
        return (self.mass * self.gravity * self.com[0] - (self.N @ ddq + self.N_drift)) / r_z


class Biped:
    """A sagittal biped from a URDF, in single support on either leg.

    `q`, `dq`, `ddq` are always the 6 joint values in role order for the given stance `side`.
    """

    def __init__(self, urdf: str | Path = DEFAULT_URDF, description: RobotDescription | None = None):
        """`description` None: the default names, with the heel and toe read from the URDF's sole
        collision boxes (`sole_extent`; `RobotDescription`'s values if the URDF has none). A given
        description is used as it is."""
        self.urdf_path = Path(urdf)
        self.description = description or RobotDescription()
        validate_urdf(self.urdf_path, self.description)
        try:
            self.model = pin.buildModelFromUrdf(str(self.urdf_path), planar_root_joint())
            self.fixed_model = pin.buildModelFromUrdf(str(self.urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"Pinocchio cannot load the URDF ({exc})", path=str(self.urdf_path)) from None
        self.data = self.model.createData()
        self.fixed_data = self.fixed_model.createData()
        self.mass = float(pin.computeTotalMass(self.model))
        expected = urdf_total_mass(self.urdf_path)
        if not abs(self.mass - expected) <= 1e-9 * max(1.0, expected):
            # urdfdom drops what it cannot parse (it only prints a warning): never simulate that
            raise ModelError(f"Pinocchio loaded {self.mass:.6g} kg of the URDF's {expected:.6g} kg "
                             "(an element urdfdom could not read was dropped)", path=str(self.urdf_path))
        self.gravity = float(-self.model.gravity.linear[2])
        self._v_idx = {side: self._role_indices(side) for side in SIDES}
        self._sole_id = {}
        for side in SIDES:
            name = self.description.sole(side)
            if not self.model.existFrame(name):
                raise ModelError(f"sole frame '{name}' is not in the Pinocchio model",
                                 path=str(self.urdf_path), element=name)
            self._sole_id[side] = self.model.getFrameId(name)
        self._fixed_sole_id = {side: self.fixed_model.getFrameId(self.description.sole(side)) for side in SIDES}
        self._fixed_q_idx = {
            side: np.array([self.fixed_model.joints[self.fixed_model.getJointId(n)].idx_q
                            for n in self._role_names(side)])
            for side in SIDES
        }
        self._zero_v = np.zeros(self.model.nv)
        if self.fixed_model.nq != N_JOINTS:
            raise ModelError(f"the URDF has {self.fixed_model.nq} joint coordinates; a sagittal biped "
                             f"of this package has exactly {N_JOINTS}", path=str(self.urdf_path))
        if description is None:
            self.description = self._description_from_soles()
        self._stance = {side: StanceModel(self.fixed_model, self.description, side) for side in SIDES}
        self._toe: dict[str, ToeModel] = {}
        self._stance_chain = {side: self._planar_chain(side) for side in SIDES}

    def _description_from_soles(self) -> RobotDescription:
        d = self.description
        extents = {side: sole_extent(self.urdf_path, self.fixed_model, d.sole(side)) for side in SIDES}
        if None in extents.values():
            return d
        left, right = extents["left"], extents["right"]
        if not np.allclose(left, right, rtol=0.0, atol=1e-9):
            raise ModelError(f"the soles differ: left heel/toe {left}, right {right} m (from the collision "
                             "boxes); pass a RobotDescription with the extent to use", path=str(self.urdf_path))
        return replace(d, heel_x=left[0], toe_x=left[1])

    def _planar_chain(self, side: str) -> tuple[tuple[float, float, float], ...] | None:
        """(x, z, pitch) of the hip, knee and ankle placements and the sole frame's, on the fixed model;
        None if one of them is rotated about another axis than y (then `configurations` goes row by row)."""
        fm = self.fixed_model
        ids = [fm.getJointId(n) for n in self.description.joints(side)]
        placements = [fm.jointPlacements[j] for j in ids] + [fm.frames[self._fixed_sole_id[side]].placement]
        chain = []
        for pl in placements:
            pose = planar_pose(pl)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            # the lateral offset (legs at y = ±0.1 m) does not enter the sagittal pose
            if not np.allclose(pl.rotation, [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], rtol=0.0, atol=1e-12):
                return None
            chain.append((float(pose[0]), float(pose[1]), float(pose[2])))
        return tuple(chain)

    # -- role map -----------------------------------------------------------------------------
    def _role_names(self, side: str) -> tuple[str, ...]:
        return self.description.joints(side) + self.description.joints(other_side(side))

    def _role_indices(self, side: str) -> np.ndarray:
        idx = []
        for name in self._role_names(side):
            jid = self.model.getJointId(name)
            joint = self.model.joints[jid]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelError(f"joint '{name}' is not a 1-dof revolute joint",
                                 path=str(self.urdf_path), element=name)
            idx.append(joint.idx_v)
        return np.array(idx)

    def joint_indices(self, side: str) -> np.ndarray:
        """Indices into q_f (and v_f) of the 6 joints in role order, for stance `side`."""
        return self._v_idx[side]

    def sole_frame_id(self, side: str) -> int:
        """Pinocchio frame id (floating model) of a leg's sole."""
        return self._sole_id[side]

    def fixed_joint_indices(self, side: str) -> np.ndarray:
        """Indices into the fixed model's q of the 6 joints in role order, for stance `side`
        (`configuration`)."""
        return self._fixed_q_idx[side]

    def fixed_sole_frame_id(self, side: str) -> int:
        """Pinocchio frame id (fixed model) of a leg's sole."""
        return self._fixed_sole_id[side]

    # -- kinematics ---------------------------------------------------------------------------
    def configuration(self, side: str, q: np.ndarray, stance_x: float = 0.0) -> np.ndarray:
        """Floating configuration q_f with the `side` sole flat on the ground at (stance_x, 0)."""
        fq = np.zeros(self.fixed_model.nq)
        fq[self._fixed_q_idx[side]] = q
        pin.forwardKinematics(self.fixed_model, self.fixed_data, fq)
        rel = planar_pose(pin.updateFramePlacement(self.fixed_model, self.fixed_data,
                                                   self._fixed_sole_id[side]))
        # base ∘ rel = (stance_x, 0, 0): pitch_b = -pitch_rel, p_b = p - R_y(pitch_b) p_rel
        th = -rel[2]
        c, s = math.cos(th), math.sin(th)
        q_f = np.empty(self.model.nq)
        q_f[0] = stance_x - (c * rel[0] + s * rel[1])
        q_f[1] = -(-s * rel[0] + c * rel[1])
        q_f[2] = th
        q_f[self._v_idx[side]] = q
        return q_f

    def configurations(self, side: str, q: np.ndarray, stance_x: np.ndarray | float = 0.0) -> np.ndarray:
        """`configuration` for every row of q (N x 6, role order) and stance_x (N), vectorised over rows.

        The stance sole's pose relative to the torso is the planar chain
        rel = P_hip R(q_hip) P_knee R(q_knee) P_ankle R(q_ankle) P_sole of the fixed model's placements
        (unrotated joint frames, `validate_urdf`), composed as (p, θ)(p', θ') = (p + R_y(θ) p', θ + θ')
        with R_y(θ)(x, z) = (c x + s z, -s x + c z); then the base as in `configuration`.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = q.shape[0]
        stance_x = np.broadcast_to(np.asarray(stance_x, dtype=float), (n,))
        chain = self._stance_chain.get(side)
        if chain is None:  # a sole frame rotated off the sagittal plane: no planar chain, row by row
            rows = [self.configuration(side, row, sx) for row, sx in zip(q, stance_x, strict=True)]
            return np.array(rows).reshape(n, -1)
        (px, pz, p_th), links = chain[0], chain[1:]
        # the hip's placement on the unturned torso (θ = 0), then each link turned by the angles before it
        x, z, th = np.full(n, px), np.full(n, pz), p_th + q[:, 0]
        for k, (px, pz, p_th) in enumerate(links, start=1):
            c, s = np.cos(th), np.sin(th)
            x, z = x + c * px + s * pz, z - s * px + c * pz
            th = th + p_th
            if k < 3:
                th = th + q[:, k]
        # the base's pitch -rel_th, rel_th the chain's wrapped to (-π, π]: its cosine and sine are th's
        c, s = np.cos(th), np.sin(th)
        base_th = -np.arctan2(s, c)
        s = -s
        q_f = np.empty((n, self.model.nq))
        q_f[:, 0] = stance_x - (c * x + s * z)
        q_f[:, 1] = -(-s * x + c * z)
        q_f[:, 2] = base_th
        q_f[:, self._v_idx[side]] = q
        return q_f

    def sole_jacobian(self, side: str, q_f: np.ndarray) -> np.ndarray:
        """3x9 Jacobian of a sole's (ẋ, ż, ω_y) at its origin, world axes, at configuration q_f."""
        pin.computeJointJacobians(self.model, self.data, q_f)
        return pin.getFrameJacobian(self.model, self.data, self._sole_id[side], _LWA)[PLANAR_ROWS, :]

    def soles(self, q_f: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per side, the sole's (x, z, pitch) in the world and its 3x9 Jacobian (`sole_pose`,
        `sole_jacobian`) at q_f, from one kinematics pass (`computeJointJacobians` places the joints)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q_f)
        return {side: (planar_pose(pin.updateFramePlacement(model, data, self._sole_id[side])),
                       pin.getFrameJacobian(model, data, self._sole_id[side], _LWA)[PLANAR_ROWS, :])
                for side in SIDES}

    def toe_configuration(self, side: str, theta: float, q: np.ndarray, stance_x: float = 0.0) -> np.ndarray:
        """Floating configuration with the `side` sole pitched by θ [rad] (heel up) about its toe edge,
        which rests at (stance_x + toe_x, 0): the flat configuration turned about that edge."""
        q_f = self.configuration(side, q, stance_x).copy()
        toe = stance_x + self.description.toe_x
        px, pz = q_f[0] - toe, q_f[1]
        c, s = math.cos(theta), math.sin(theta)  # R_y(θ)(x, z) = (c x + s z, -s x + c z)
        q_f[0], q_f[1], q_f[2] = toe + c * px + s * pz, -s * px + c * pz, q_f[2] + theta
        return q_f

    def toe_velocity_map(self, side: str, q_f: np.ndarray, stance_x: float = 0.0) -> np.ndarray:
        """T₇ (9x7) with q̇_f = T₇ (θ̇_f, q̇) for the `side` foot pivoting about its toe edge at
        (stance_x + toe_x, 0): the base turns about the edge with θ̇_f (v = ω × r), the joints move it as
        with the sole held (`velocity_map`)."""
        T = np.zeros((self.model.nv, N_JOINTS + 1))
        rx, rz = q_f[0] - (stance_x + self.description.toe_x), q_f[1]
        T[:3, 0] = (rz, -rx, 1.0)  # (ω × r)_x = ω r_z, (ω × r)_z = -ω r_x
        T[:, 1:] = self.velocity_map(side, q_f)
        return T

    def velocity_map(self, side: str, q_f: np.ndarray, J: np.ndarray | None = None) -> np.ndarray:
        """T (9x6) with q̇_f = T q̇ for the `side` sole held still: base rows -J_b⁻¹ J_q (J: that sole's
        Jacobian at q_f, if known)."""
        J = self.sole_jacobian(side, q_f) if J is None else J
        idx = self._v_idx[side]
        T = np.zeros((self.model.nv, N_JOINTS))
        T[:3] = -np.linalg.solve(J[:, :3], J[:, idx])
        T[idx, np.arange(N_JOINTS)] = 1.0
        return T

    def sole_pose(self, side: str, q_f: np.ndarray) -> np.ndarray:
        """(x, z, pitch) of a leg's sole in the world."""
        pin.framesForwardKinematics(self.model, self.data, q_f)
        return planar_pose(self.data.oMf[self._sole_id[side]])

    def sole_velocity(self, side: str, q_f: np.ndarray, v_f: np.ndarray) -> np.ndarray:
        """(ẋ, ż, ω_y) of a leg's sole origin in the world."""
        pin.forwardKinematics(self.model, self.data, q_f, v_f)
        vel = pin.getFrameVelocity(self.model, self.data, self._sole_id[side], _LWA)
        return np.array([vel.linear[0], vel.linear[2], vel.angular[1]])

    def foot_points(self, pose: np.ndarray, velocity: np.ndarray) -> FootPoints:
        """Heel and toe of a sole with planar pose (x, z, pitch) and velocity (ẋ, ż, ω)."""
        x, z, th = pose
        c, s = math.cos(th), math.sin(th)
        pts = []
        for d in (self.description.heel_x, self.description.toe_x):
            r = np.array([c * d, -s * d])  # R_y(th) (d, 0, 0) in (x, z)
            # ω e_y × r = (ω r_z, -ω r_x)
            pts.append((pose[:2] + r, velocity[:2] + velocity[2] * np.array([r[1], -r[0]])))
        return FootPoints(heel=pts[0][0], toe=pts[1][0], heel_velocity=pts[0][1], toe_velocity=pts[1][1])

    # -- dynamics -----------------------------------------------------------------------------
    def toe_model(self, side: str) -> ToeModel:
        """The rotation phase's model on the `side` foot's toe edge (`ToeModel`), built when first asked."""
        if side not in self._toe:
            self._toe[side] = ToeModel(self.fixed_model, self.description, side)
        return self._toe[side]

    def stance_model(self, side: str) -> StanceModel:
        """The model re-rooted at the `side` sole (the fast route to single-support dynamics)."""
        return self._stance[side]

    def support(self, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float = 0.0) -> SingleSupport:
        """Constrained single-support dynamics at (q, q̇) with the `side` sole flat at (stance_x, 0)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        stance = self._stance[side]
        M, h, W, w = stance.terms(q, dq)
        pose, vel = stance.swing_sole(q, dq)
        pose[0] += stance_x
        return SingleSupport(side=side, q=q, dq=dq, stance_x=stance_x, M=M, h=h, W=W, w=w,
                             swing_pose=pose, swing_velocity=vel, biped=self)

    def floating_state(self, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float = 0.0) -> FloatingState:
        """q_f, v_f = T q̇ and the base drift a0 (q̈_f = T q̈ + a0) with the `side` sole held flat."""
        model, data = self.model, self.data
        sole = self._sole_id[side]
        q_f = self.configuration(side, q, stance_x)
        T = self.velocity_map(side, q_f)
        Jb = pin.getFrameJacobian(model, data, sole, _LWA)[PLANAR_ROWS, :3]
        v_f = T @ dq
        # J̇_c q̇_f: the sole's acceleration with every q̈_f = 0 (its velocity is zero, so the spatial
        # and classical accelerations coincide).
        pin.forwardKinematics(model, data, q_f, v_f, self._zero_v)
        gamma = pin.getFrameClassicalAcceleration(model, data, sole, _LWA)
        a0 = np.zeros(model.nv)
        a0[:3] = -np.linalg.solve(Jb, np.array([gamma.linear[0], gamma.linear[2], gamma.angular[1]]))
        return FloatingState(q_f=q_f, v_f=v_f, T=T, a0=a0)

    def support_floating(self, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float = 0.0) -> SingleSupport:
        """The same as `support`, by projecting the floating model's dynamics (the reference route).

        M = Tᵀ M_f T, h = Tᵀ (M_f a0 + h_f); the base rows M_f[b] q̈_f + h_f[b] = J_bᵀ λ give λ.
        """
        model, data = self.model, self.data
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        fs = self.floating_state(side, q, dq, stance_x)
        Jb = self.sole_jacobian(side, fs.q_f)[:, :3]
        swing = other_side(side)
        pose = self.sole_pose(swing, fs.q_f)
        vel = self.sole_velocity(swing, fs.q_f, fs.v_f)
        Mf = pin.crba(model, data, fs.q_f)
        hf = pin.nonLinearEffects(model, data, fs.q_f, fs.v_f)
        bias = Mf @ fs.a0 + hf
        support = SingleSupport(side=side, q=q, dq=dq, stance_x=stance_x, M=fs.T.T @ Mf @ fs.T,
                                h=fs.T.T @ bias, W=np.linalg.solve(Jb.T, Mf[:3] @ fs.T),
                                w=np.linalg.solve(Jb.T, bias[:3]), swing_pose=pose, swing_velocity=vel,
                                biped=self)
        support.__dict__["floating"] = fs  # seed the cache: computed above already
        return support

    def centroidal(self, support: SingleSupport) -> Centroidal:
        """CoM and angular momentum about A0 for a single-support state (the paper's route, eq. 10)."""
        model, data = self.model, self.data
        q_f, v_f, T, a0 = support.q_f, support.v_f, support.T, support.a0
        stance_x = support.stance_x
        pin.centerOfMass(model, data, q_f, v_f, a0)
        com = np.array([data.com[0][0] - stance_x, data.com[0][2]])
        acom = np.array([data.acom[0][0], data.acom[0][2]])
        Jcom = pin.jacobianCenterOfMass(model, data, q_f)
        Ag = pin.computeCentroidalMap(model, data, q_f)
        pin.computeCentroidalMomentumTimeVariation(model, data, q_f, v_f, a0)
        m = self.mass
        x_g, z_g = com
        # L_A0 = L_G + (r_G × m v_G)_y, (r × f)_y = r_z f_x - r_x f_z
        N_f = Ag[4] + m * (z_g * Jcom[0] - x_g * Jcom[2])
        # d/dt (r_G × m v_G) = r_G × m a_G, since v_G × m v_G = 0
        N_drift = float(data.dhg.angular[1] + m * (z_g * acom[0] - x_g * acom[1]))
        return Centroidal(mass=m, gravity=self.gravity, com=com, com_jacobian=Jcom[[0, 2]] @ T,
                          com_drift=acom, N=N_f @ T, N_drift=N_drift)
