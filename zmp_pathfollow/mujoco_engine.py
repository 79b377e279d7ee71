"""The package's controller walking in MuJoCo, on unilateral foot contact that can lift, rotate and slip.

The rigid simulator (`simulate`) holds the stance sole by a bilateral constraint and makes every impact
instantaneous. Here the same `Controller`, unchanged, runs on MuJoCo's measured state, and the feet
only push on the floor (docs/mujoco.md has the measurements and the commands that made them).

Plant (`MujocoPlant`). The URDF as it is, with a planar root on the torso (slide x, slide z, hinge y:
Pinocchio's PX + PZ + RY), the URDF's inertias untouched (`inertiafromgeom="false"`, no
`balanceinertia`, no armature): MuJoCo's mass matrix and bias forces equal Pinocchio's `crba` and
`nonLinearEffects` to round-off (tests). Each sole is a box from heel_x to toe_x of
`Biped.description` and from the sole plane up to the ankle; femurs, tibias and torso carry capsules,
so that a fall hits the floor; only robot-floor pairs collide. A `<motor>` per joint takes τ [N·m].

Contact. Coulomb friction μ = 0.7 on an elliptic cone (condim 3). MuJoCo's soft contact drives each
contact's penetration r towards r̈ = -b ṙ - k r with b = 2/(d tc), k = 1/(d² tc² ζ²) (solref
(tc, ζ), impedance d from solimp). The rigid model's impact is perfectly inelastic, so the contact is
made stiff and overdamped: tc = 1 ms, the smallest MuJoCo admits at its 0.5 ms step, and ζ = 4. A
critically damped contact (ζ = 1) makes the landing foot rebound off the floor and the centre of
pressure (CoP) leave l_d by tens of millimetres for 30-40 ms; ζ = 4 stops the landing sole in about
1/b = 0.5 ms without rebound. Penetration: 0.07 mm standing on both feet, 0.2-0.6 mm at a
landing (1.1 mm where a hard landing comes down heel first).

Loop (`MujocoWalk`). Sampled data: at every control instant (`control_rate`, default 1 kHz, a whole
number of MuJoCo steps) the law is evaluated on MuJoCo's joint state in role order and the
controller's own (s, ṡ); τ is held over the period, and s, ṡ advance at every MuJoCo step under the
held s̈ (exact for a constant s̈), as in the rigid simulator's sampled-data mode. The law's switch
to the new stance leg (and a re-estimate of ṡ) is a control instant at the next MuJoCo step after
the event that asks for it: the control clock restarts there.
The law is the extension's (`Controller.native`, fed straight from MuJoCo's arrays in native
coordinates) when it is built, `Controller.command` otherwise; they agree to round-off (tests).

Touchdown and hand-over (`EngineSettings`; the alternatives and what they do are measured in
docs/mujoco.md). A touchdown is the swing foot's normal force reaching `touchdown_force` (20 N), once
its sole has risen `lift_height` above the floor. The soft impact follows: for about 2 ms the landing
foot carries kilonewtons while the joint rates jump. Eq. 32 read in the middle of it is wrong (it
even comes out negative), so by default (`switch="impact"`, `hold`) the old law's last torque is held
and s, ṡ are frozen until the impact is over, i.e. until the landing foot is back below
`impact_end_ratio` (1.5) robot weights after its peak; then the law takes the new stance leg with s = 0 and ṡ⁺ of
eq. 32 (`Gait.path_sdot`, through `Controller.sdot_after_impact`) on MuJoCo's joint rates in the new
role order at that instant. The new law's swing path lifts the old stance foot, which leaves the floor
1.5-7.5 ms after the touchdown: that is the double support. Keeping the old law past the touchdown
("liftoff") falls back (its s̈ reverses ṡ once the new foot carries the robot).

Transient. A step's transient runs from its touchdown until the impact is over, the law has
switched and the old foot has left the floor, plus `transient` (10 ms): in those 10 ms the landing's
excess penetration relaxes towards the standing one with the contact's slow time constant
b/k = 2 d tc ζ² ≈ 30 ms, and the robot riding on it shifts the CoP by up to about 3 mm (less than
1.2 mm after the 10 ms). The start puts the first stance foot on the floor at rest, at zero
penetration: its first `transient` is a transient too. `max_cop_error` is the CoP error after the
transient; `max_zmp_error` includes it (the impact's own centre of pressure is 50-80 mm off l_d).

Speed regulation (`mujoco_walk(..., regulator=)`). A `speed.SpeedRegulator` chooses each step's ZMP
path at the law's switch, from the hand-over's ṡ⁺ and MuJoCo's joint errors there, after learning from
the step just ended, as `speed.simulate_regulated` does at the rigid simulator's impacts.

Corrections from measurements (`EngineSettings.row_correction`, `observer_time`; docs/mujoco.md,
"Authority"). `RowCorrection` adds to the law's ZMP row the bias the stance foot's measured wrench
shows, which puts the measured CoP on l_d (a foot force sensor); `TorqueObserver` estimates the joints'
model error torque by a momentum observer and takes it off τ, which puts the joints on the commanded
q̈. Each changes the command the law wrote (the law is affine in the row's b), so the native law stays.

Adapting the model (`EngineSettings.adapt_after_steps` N; docs/mujoco.md, "(c) Adapting the model").
Over the law's first N steps, in single support beyond each transient, every MuJoCo step keeps the
state it started from, its qacc and the floor's wrench (both of that state); at the switch to step N
`identification.estimate_torso` fits the torso's mass, CoM and pitch inertia to them (the floating
base rows of the rigid-body dynamics, which MuJoCo's constraint forces obey exactly: the estimate is
the plant's to round-off), `identification.adapted_biped` rebuilds the controller's model, and the walk
goes on with a `Controller` on it (and its impact factor for ṡ⁺). Under a regulator a new
`SpeedRegulator` on the adapted model's family (`adapted_family`) takes over, sharing the old one's
`decisions`; step N itself walks the steady path of its target speed on the adapted line with no
decision (it starts 7-10 rad/s off the path's rates, left by the old law, which neither the
prediction nor the learning gate accept), and the regulator chooses again from step N + 1.
`EngineResult.adaptation` records the fit.

Results (`EngineResult`): `EngineStep` per step (the rigid `StepRecord`'s fields where they mean the
same, with the foot's pitch and slip, the CoP error, the hand-over's timing and the penetration), an
`EngineLog` (a `simulate.SimulationLog` with MuJoCo's own fields, for the figures and the viewer), and a status
"walking" or "fell" with an `EngineFailure` whose reason is one of `ENGINE_FAILURE_REASONS`:
"body_contact" (the floor touches the torso or a leg segment), "foot_rotation" (the stance foot
pitches beyond `foot_rotation_limit`), "foot_lift" (neither foot on the floor for `MAX_FLIGHT_TIME`),
"no_touchdown" (no landing within `max_step_time` or by s = 1 + `touchdown_window`), "no_liftoff"
(the old foot still loaded `max_double_support` after the touchdown), "scuffing" (the swing foot
lands at s < 1 - `touchdown_window`), "fell_back" (ṡ <= 0), "control_singular", "non_finite".

`mujoco_walk_timing` times a walk for the benchmark (µs per MuJoCo step, real-time factor).
"""
from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import native
from .analysis import analyse, return_map
from .controller import Controller
from .description import SIDES, other_side
from .errors import ControlError, DependencyError, GaitError, ModelError, OptionError
from .gait import Gait
from .identification import IdentificationError, TorsoEstimate, WrenchSamples, adapted_biped, estimate_torso
from .model import Biped, StanceModel, heel_toe_heights
from .simulate import DEFAULT_LIFT_HEIGHT, Failure, InitialState, SimulationLog, initial_state_on_path
from .speed import DEFAULT_ZMP_SPACING_M, SpeedRegulator, ZmpFamily, ZmpLine, zmp_family, zmp_line

#: MuJoCo's time step [s].
DEFAULT_TIMESTEP = 5e-4
#: Rate of the sampled-data controller [Hz].
DEFAULT_CONTROL_RATE = 1000.0
#: Coulomb friction coefficient of sole and floor [-] (the rigid simulator's `impact.DEFAULT_MU`).
DEFAULT_MU = 0.7
#: Time constant [s] of MuJoCo's soft contact (geom `solref`): the smallest MuJoCo admits at
#: `DEFAULT_TIMESTEP` (two steps), the stiffest contact there.
DEFAULT_CONTACT_TIMECONST = 1e-3
#: Damping ratio [-] of the soft contact: overdamped, so that a landing foot stops without rebounding
#: (the rigid model's impact is perfectly inelastic; docs/mujoco.md compares 1, 2, 4 and 6).
DEFAULT_CONTACT_DAMPRATIO = 4.0
#: MuJoCo's contact impedance (geom `solimp`: d0, d_width, width [m], midpoint, power).
DEFAULT_CONTACT_SOLIMP = (0.9, 0.95, 1e-3, 0.5, 2.0)
#: Ratio of frictional to normal constraint impedance (MuJoCo `impratio`) [-].
DEFAULT_IMPRATIO = 1.0
#: Normal force on the swing foot that counts as its touchdown [N].
DEFAULT_TOUCHDOWN_FORCE = 20.0
#: Width of the foot boxes across the sagittal plane [m] (no effect on the sagittal dynamics).
FOOT_WIDTH = 0.09
#: Radius of the leg segments' collision capsules [m] and of the torso's [m].
LEG_RADIUS = 0.03
TORSO_RADIUS = 0.06
#: Stance-foot pitch beyond which the foot counts as rotating over its edge [rad].
DEFAULT_FOOT_ROTATION_LIMIT = 0.1
#: Longest step [s] before "no_touchdown" (the rigid simulator's default).
DEFAULT_MAX_STEP_TIME = 3.0
#: Touchdown counts as the planned one for |s - 1| <= this [-] (the rigid simulator's default).
DEFAULT_TOUCHDOWN_WINDOW = 0.1
#: Longest time with neither foot on the floor [s] before "foot_lift" (a fall, not a bounce).
MAX_FLIGHT_TIME = 0.02
#: Longest double support [s] before "no_liftoff".
DEFAULT_MAX_DOUBLE_SUPPORT = 0.2

ENGINE_FAILURE_REASONS: tuple[str, ...] = (
    "body_contact", "foot_rotation", "foot_lift", "no_touchdown", "no_liftoff", "scuffing", "fell_back",
    "control_singular", "non_finite",
)
#: contype/conaffinity bits: robot geoms collide with the ground only, never with each other
_CONTACT_COLLIDES, _GROUND_COLLIDES = 2, 1


def require_mujoco():
    """The `mujoco` module; `DependencyError` naming the extra if it is not installed."""
    try:
        import mujoco
    except ImportError:
        raise DependencyError("the MuJoCo engine needs the 'mujoco' package: pip install zmp_pathfollow[bench]",
                              dependency="mujoco") from None
    return mujoco


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo's contact model for sole and floor: friction `mu` [-] on an elliptic cone, the soft
    contact's time constant `timeconst` [s] and damping ratio `dampratio` [-] (`solref`), its
    impedance `solimp` (d0, d_width, width [m], midpoint, power) and `impratio` [-]."""

    mu: float = DEFAULT_MU
    timeconst: float = DEFAULT_CONTACT_TIMECONST
    dampratio: float = DEFAULT_CONTACT_DAMPRATIO
    solimp: tuple[float, float, float, float, float] = DEFAULT_CONTACT_SOLIMP
    impratio: float = DEFAULT_IMPRATIO

    def __post_init__(self) -> None:
        for name in ("mu", "timeconst", "dampratio", "impratio"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise OptionError(f"must be positive, got {value}", option=name, value=value)
        imp = tuple(float(v) for v in self.solimp)
        if len(imp) != 5 or not (0.0 < imp[0] < 1.0 and 0.0 < imp[1] < 1.0 and imp[2] >= 0.0):
            raise OptionError(f"must be (d0, d_width, width, midpoint, power) with 0 < d < 1, got {self.solimp}",
                              option="solimp", value=self.solimp)
        object.__setattr__(self, "solimp", imp)


_COMPILER = ('<mujoco><compiler discardvisual="true" fusestatic="false" angle="radian" '
             'inertiafromgeom="false"/></mujoco>')
#: MuJoCo integrators by the names `MujocoPlant` takes.
INTEGRATORS = ("Euler", "implicitfast", "RK4")


def _joint_body_frames(biped: Biped, side: str) -> list[tuple[str, np.ndarray]]:
    """(joint, child joint origin in the joint's frame) for the hip and the knee of one leg: the
    segment each of them moves runs from its origin to that point (femur: hip to knee; tibia: knee
    to ankle)."""
    fixed = biped.fixed_model
    names = biped.description.joints(side)
    return [(parent, np.array(fixed.jointPlacements[fixed.getJointId(child)].translation))
            for parent, child in zip(names[:-1], names[1:], strict=True)]


class MujocoPlant:
    """The biped of a `Biped`'s URDF in MuJoCo, with unilateral contact on a ground plane.

    Built from the URDF as it is (inertias untouched: `inertiafromgeom="false"` keeps the URDF's, and
    no `balanceinertia`), then: a planar root on the torso (slide x, slide z, hinge y: Pinocchio's
    PX + PZ + RY), a box on each sole spanning [heel_x, toe_x] of `Biped.description` along the sole
    frame's x, from the sole plane up to the ankle, `FOOT_WIDTH` across; a capsule on each femur and
    tibia (joint to joint, `LEG_RADIUS`) and on the torso (`TORSO_RADIUS`, from the hips to twice its
    centre of mass height), so that a fall hits the floor; a ground plane at z = 0. Only robot-floor
    pairs collide (contype/conaffinity), with `ContactSettings` on every geom (condim 3, elliptic
    cone). A `<motor>` actuator per joint (gear 1, unlimited) takes the torque [N·m].

    Index maps: `q_index[side]` / `v_index[side]` / `ctrl_index[side]` address qpos, qvel and ctrl
    in role order for that stance side (`Biped.joint_indices`' order); `pin_q_index` the qpos of each
    coordinate of Pinocchio's floating q_f (the same for qvel).
    """

    def __init__(self, biped: Biped, timestep: float = DEFAULT_TIMESTEP, contact: ContactSettings | None = None,
                 integrator: str = "Euler"):
        mujoco = require_mujoco()
        if not (math.isfinite(timestep) and timestep > 0.0):
            raise OptionError(f"must be a positive time step in seconds, got {timestep}", option="timestep",
                              value=timestep)
        if integrator not in INTEGRATORS:
            raise OptionError(f"must be one of {INTEGRATORS}, got {integrator!r}", option="integrator",
                              value=integrator)
        c = contact or ContactSettings()
        if c.timeconst < 2.0 * timestep * (1.0 - 1e-12):  # MuJoCo would raise it to 2 steps without a word
            raise OptionError(f"the contact time constant {c.timeconst:g} s is below two MuJoCo steps of "
                              f"{timestep:g} s", option="timeconst", value=c.timeconst)
        self.mujoco = mujoco
        self.biped = biped
        self.contact = c
        self.timestep = float(timestep)
        self.integrator = integrator
        self.model = mujoco.MjSpec.compile(self._spec())
        self.data = mujoco.MjData(self.model)
        m = self.model
        desc = biped.description
        qadr = {n: int(m.jnt_qposadr[m.joint(n).id]) for s in SIDES for n in desc.joints(s)}
        vadr = {n: int(m.jnt_dofadr[m.joint(n).id]) for s in SIDES for n in desc.joints(s)}
        act = {m.actuator(i).name: i for i in range(m.nu)}
        roles = {side: desc.joints(side) + desc.joints(other_side(side)) for side in SIDES}
        self.q_index = {side: np.array([qadr[n] for n in roles[side]]) for side in SIDES}
        self.v_index = {side: np.array([vadr[n] for n in roles[side]]) for side in SIDES}
        self.ctrl_index = {side: np.array([act[n] for n in roles[side]]) for side in SIDES}
        pm = biped.model
        pin_q = np.empty(pm.nq, dtype=int)
        pin_q[:3] = [m.jnt_qposadr[m.joint(n).id] for n in ("root_x", "root_z", "root_pitch")]
        for jid in range(2, pm.njoints):
            pin_q[pm.joints[jid].idx_q] = qadr[pm.names[jid]]
        self.pin_q_index = pin_q
        self.foot_geom = {side: m.geom(f"{side}_foot").id for side in SIDES}
        self.sole_body = {side: m.body(desc.sole(side)).id for side in SIDES}
        self.ground_geom = m.geom("ground").id
        #: per geom: 0 left foot, 1 right foot, 2 any other robot geom, 3 the ground
        slot = np.full(m.ngeom, 2, dtype=int)
        slot[self.foot_geom["left"]], slot[self.foot_geom["right"]], slot[self.ground_geom] = 0, 1, 3
        self.geom_slot = slot
        self._soles = np.array([self.sole_body[side] for side in SIDES])
        self._tree_root = int(m.body_rootid[self._soles[0]])
        self._segments = np.array(sorted({int(m.geom_bodyid[g]) for g in range(m.ngeom) if slot[g] == 2}))
        self._heel_x, self._toe_x = desc.heel_x, desc.toe_x

    def _spec(self):
        mujoco, biped, c = self.mujoco, self.biped, self.contact
        text = Path(biped.urdf_path).read_text()
        end = text.index(">", text.index("<robot")) + 1  # MuJoCo reads <mujoco> inside <robot>
        spec = mujoco.MjSpec.from_string(text[:end] + "\n  " + _COMPILER + text[end:])
        for body in spec.bodies:  # the URDF's collision geometry is replaced by the boxes and capsules below
            for geom in list(body.geoms):
                spec.delete(geom)
        desc = biped.description
        torso = spec.worldbody.first_body()
        torso.add_joint(name="root_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        torso.add_joint(name="root_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
        torso.add_joint(name="root_pitch", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])

        def contact_geom(body, **kwargs):
            geom = body.add_geom(**kwargs)
            geom.friction = [c.mu, 0.0, 0.0]
            geom.solref = [c.timeconst, c.dampratio]
            geom.solimp = list(c.solimp)
            geom.condim = 3
            geom.contype, geom.conaffinity = _CONTACT_COLLIDES, _GROUND_COLLIDES
            return geom

        fixed = biped.fixed_model
        for side in SIDES:
            sole = spec.body(desc.sole(side))
            ankle_height = -float(fixed.frames[fixed.getFrameId(desc.sole(side))].placement.translation[2])
            contact_geom(sole, name=f"{side}_foot", type=mujoco.mjtGeom.mjGEOM_BOX,
                         size=[0.5 * (desc.toe_x - desc.heel_x), 0.5 * FOOT_WIDTH, 0.5 * ankle_height],
                         pos=[0.5 * (desc.toe_x + desc.heel_x), 0.0, 0.5 * ankle_height])
            for joint, end in _joint_body_frames(biped, side):
                body = spec.joint(joint).parent
                length = float(np.linalg.norm(end))
                tip = end * (1.0 - LEG_RADIUS / length) if body.name == spec.joint(desc.joints(side)[1]).parent.name \
                    else end
                contact_geom(body, name=f"{body.name}_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                             fromto=[0.0, 0.0, 0.0, *tip], size=[LEG_RADIUS, 0.0, 0.0])
        top = 2.0 * np.array(torso.ipos)
        contact_geom(torso, name="torso_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0.0, 0.0, 0.0, *top],
                     size=[TORSO_RADIUS, 0.0, 0.0])
        ground = spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50.0, 50.0, 0.1])
        ground.friction = [c.mu, 0.0, 0.0]
        ground.solref = [c.timeconst, c.dampratio]
        ground.solimp = list(c.solimp)
        ground.condim = 3
        ground.contype, ground.conaffinity = _GROUND_COLLIDES, _CONTACT_COLLIDES
        for side in SIDES:
            for name in desc.joints(side):
                actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
                actuator.set_to_motor()
        opt = spec.option
        opt.timestep = self.timestep
        opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        opt.impratio = c.impratio
        opt.integrator = {"Euler": mujoco.mjtIntegrator.mjINT_EULER,
                          "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                          "RK4": mujoco.mjtIntegrator.mjINT_RK4}[self.integrator]
        return spec

    # -- state --------------------------------------------------------------------------------
    def set_state(self, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float = 0.0) -> None:
        """Put the robot at (q, q̇) (role order) with the `side` sole flat at (stance_x, 0) and still."""
        biped = self.biped
        q_f = biped.configuration(side, np.asarray(q, dtype=float), stance_x)
        v_f = biped.velocity_map(side, q_f) @ np.asarray(dq, dtype=float)
        self.data.qpos[self.pin_q_index] = q_f
        self.data.qvel[self.pin_q_index] = v_f
        self.mujoco.mj_forward(self.model, self.data)

    def floating(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_f, v_f) in Pinocchio's floating order (PX, PZ, RY, then the joints)."""
        return self.data.qpos[self.pin_q_index].copy(), self.data.qvel[self.pin_q_index].copy()

    def joints(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in role order for stance `side`."""
        return self.data.qpos[self.q_index[side]], self.data.qvel[self.v_index[side]]

    def sole_pose(self, side: str) -> tuple[float, float, float]:
        """World (x, z, pitch) of a sole frame; pitch from R = R_y(pitch), R[0, 2] = sin(pitch)."""
        b = self.sole_body[side]
        pos, r = self.data.xpos[b], self.data.xmat[b]
        return float(pos[0]), float(pos[2]), math.atan2(r[2], r[0])

    def floor_wrenches(self) -> np.ndarray:
        """(F_x, F_z, M_y) of the floor on the left foot (row 0) and the right foot (row 1), world axes,
        M_y about the world origin [N, N, N·m], in MuJoCo's last time step.

        From `mj_rnePostConstraint`'s `cfrc_ext`: the external wrench (torque, force) on each sole body
        about the subtree centre of mass c of the robot, so M_O = n_c + (c × f) and
        M_y = n_y + c_z f_x - c_x f_z. `wrenches_from_contacts` sums the same from the contact list.
        """
        d = self.data
        self.mujoco.mj_rnePostConstraint(self.model, d)
        ext = d.cfrc_ext[self._soles]
        c = d.subtree_com[self._tree_root]
        out = np.empty((2, 3))
        out[:, 0] = ext[:, 3]
        out[:, 1] = ext[:, 5]
        out[:, 2] = ext[:, 1] + c[2] * ext[:, 3] - c[0] * ext[:, 5]
        return out

    def body_touches(self) -> bool:
        """Whether the floor pushes on the torso or a leg segment (after `floor_wrenches`)."""
        return bool(self.data.cfrc_ext[self._segments].any())

    def wrenches_from_contacts(self) -> np.ndarray:
        """`floor_wrenches` by another route, with a third row for every other robot geom: each
        contact's force from `mj_contactForce` (in the contact frame, on geom2 from geom1), turned into
        the world by the contact frame and summed per foot with its moment r × f about the world origin."""
        mujoco, m, d = self.mujoco, self.model, self.data
        out = np.zeros((3, 3))
        f6 = np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            if con.efc_address < 0:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            force = con.frame.reshape(3, 3).T @ f6[:3]
            g1, g2 = int(con.geom[0]), int(con.geom[1])
            robot, sign = (g2, 1.0) if g1 == self.ground_geom else (g1, -1.0)
            force *= sign
            row = self.geom_slot[robot]
            out[row] += (force[0], force[2], con.pos[2] * force[0] - con.pos[0] * force[2])
        return out

    def penetration(self) -> float:
        """The deepest point of either foot box below the floor [m] (0 if none is), from the sole poses:
        the box's bottom edges are the heel and toe, at z - sin(pitch) x."""
        deepest = 0.0
        for side in SIDES:
            _, z, pitch = self.sole_pose(side)
            deepest = min(deepest, *heel_toe_heights(z, pitch, self._heel_x, self._toe_x))
        return -deepest


# ------------------------------------------------------------------------------------------------
# The walk
# ------------------------------------------------------------------------------------------------
#: When the law takes the new stance leg after a touchdown (`EngineSettings.switch`).
SWITCH_RULES = ("impact", "touchdown", "weight", "liftoff")
#: How the law's ṡ⁺ is taken at the switch: eq. 32 on MuJoCo's joint rates ("eq32"), or the controller
#: model's impact factor δ on the law's own ṡ⁻ ("impact_factor", which does not read the rebound of the
#: landing in the joint rates).
SDOT_ESTIMATES = ("eq32", "impact_factor")
#: The impact is over once the landing foot's normal force is back below this many robot weights [-].
DEFAULT_IMPACT_END_RATIO = 1.5
#: Centre-of-pressure samples this long after a hand-over still belong to its transient [s].
DEFAULT_TRANSIENT = 0.01
#: Routes of the law: the C++ extension's (`Controller.native`) or the numpy reference (`Controller.command`).
ROUTES = ("native", "reference")
#: What corrects the law's ZMP row from MuJoCo's measurements (`EngineSettings.row_correction`): nothing,
#: or the measured ground wrench of the stance foot (a foot force sensor): `RowCorrection`.
ROW_CORRECTIONS = ("none", "wrench")
#: MuJoCo integrators whose step leaves in qacc the acceleration at the state the step started from,
#: consistent with that step's contact forces (semi-implicit Euler: q̇ₖ₊₁ = q̇ₖ + h qaccₖ), which the
#: model's adaptation reads.
ADAPT_INTEGRATORS = ("Euler", "implicitfast")
#: Largest impact residual [-] (`analysis.ReturnMap.impact_residual`, |Δ q_d'(1) - δ q_d'(0)| relative) of
#: the adapted model that its regulator's family accepts. A joint path is designed impact-compatible on
#: its model (residual ~1e-14 on the shipped one); on another torso the rigid impact leaves the joints
#: off the path's tangent by this fraction (measured: 1.0-2.9 % for the torso x1.1-x1.3 and its CoM
#: 1-2 cm back or forward), which the finite-time feedback takes back in the step, so the adapted
#: family waives "impact_compatible" up to this residual and keeps every other condition.
ADAPT_IMPACT_RESIDUAL_MAX = 0.05


def adapted_family(biped: Biped, gait: Gait) -> tuple[ZmpFamily, ZmpLine, float]:
    """The regulator's family and line on an adapted model (`EngineSettings.adapt_after_steps`), and
    the model's impact residual: `speed.zmp_family` of `gait`'s joint path on `biped` with the
    "impact_compatible" condition waived up to `ADAPT_IMPACT_RESIDUAL_MAX`, and its `speed.zmp_line`
    through the gait's own ZMP path or, where that path has no admissible orbit on this model (a torso
    CoM behind the model's: the plant falls back on it), through the admissible path nearest it on the
    sole's grid (`speed.DEFAULT_ZMP_SPACING_M`). `OptionError` if another joint-path condition fails,
    the residual is larger, or no path is admissible."""
    family = zmp_family(biped, gait)
    residual = float(return_map(biped, gait).impact_residual)
    others = tuple(f for f in family.joint_path_failures if f != "impact_compatible")
    if others or residual > ADAPT_IMPACT_RESIDUAL_MAX:
        why = ", ".join(others) if others else f"impact residual {residual:.3g} > {ADAPT_IMPACT_RESIDUAL_MAX}"
        raise OptionError(f"the gait's joint path fails on the adapted model ({why})", option="adapt_after_steps",
                          value=gait.source)
    family = replace(family, joint_path_failures=())
    own = family.orbits(gait.zmp_start, gait.zmp_end)
    if not own.admissible[0]:
        lo, hi = family.zmp_bounds
        ends = np.arange(lo, hi + 0.5 * DEFAULT_ZMP_SPACING_M, DEFAULT_ZMP_SPACING_M)
        l0, l1 = (v.ravel() for v in np.meshgrid(ends, ends, indexing="ij"))
        ok = np.flatnonzero(family.orbits(l0, l1).admissible)
        if not ok.size:
            raise OptionError(f"no linear ZMP path in [{lo:.3f}, {hi:.3f}] m gives an admissible orbit on the "
                              "adapted model", option="adapt_after_steps", value=gait.source)
        i = ok[np.argmin(np.hypot(l0[ok] - gait.zmp_start, l1[ok] - gait.zmp_end))]
        family = replace(family, gait=replace(gait, zmp_start=float(l0[i]), zmp_end=float(l1[i])))
    return family, zmp_line(family), residual


def _positive(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0.0


@dataclass(frozen=True)
class EngineSettings:
    """How `mujoco_walk` runs (module docstring, "Touchdown").

    `timestep` MuJoCo's step [s]; `control_rate` [Hz], whose period must be a whole number of time
    steps; `contact` the floor's contact model; `integrator` MuJoCo's (`INTEGRATORS`);
    `touchdown_force` [N] the swing foot's normal force that is its touchdown; `impact_end_ratio` [-]
    the impact is over once the landing foot's force, past its peak, is down to this many robot
    weights; `switch`
    (`SWITCH_RULES`) when the law takes the new stance leg: at the impact's end ("impact"), at the
    touchdown, once the new foot carries at least as much as the old ("weight"), or once the old foot
    has left the floor ("liftoff"); `hold`: until the switch the old law's last torque is held (False:
    the old law goes on); `reestimate`: a switch before the impact's end takes eq. 32 again there;
    `sdot_estimate` (`SDOT_ESTIMATES`) how ṡ⁺ is taken at the switch: eq. 32 on MuJoCo's joint rates,
    or the controller model's impact factor on the old law's ṡ⁻ (a plant off the model whose
    landing rebounds through the joints: eq. 32 reads that rebound);
    `transient` [s] after the hand-over (impact over, law switched, old foot lifted) still left out
    of `max_cop_error`; `foot_rotation_limit` [rad]; `max_step_time` [s], `touchdown_window` [-] and
    `max_double_support` [s] bound a step, where its touchdown may fall and its double support; a
    touchdown counts once the swing sole has risen above `lift_height` [m] (the rigid simulator's);
    `route` the law's (`ROUTES`; None: native when the extension is built).

    Corrections of the law from measurements (docs/mujoco.md, "Authority"), both off by default:
    `row_correction` "wrench" adds to the ZMP row the bias that the stance foot's measured wrench
    shows (`RowCorrection`, integral gain `row_gain` [-] per control instant); `observer_time` [s] > 0
    subtracts from τ the model error torque of a momentum observer on the joints with that time
    constant (`TorqueObserver`; 0: off).

    Adaptation of the controller's model (docs/mujoco.md, "(c) Adapting the model"), off by default:
    `adapt_after_steps` N >= 1 fits the torso's mass, CoM and pitch inertia to the samples of the law's
    first N steps (`identification.estimate_torso` on MuJoCo's q, q̇, qacc and the stance foot's wrench,
    in single support beyond each hand-over's transient) and, at the switch to step N, rebuilds the
    controller's `Biped` with that torso, its `Controller` and the regulator's family and line
    (`EngineResult.adaptation`); 0: off. It reads the qacc of an explicit step, so it takes the
    "Euler" or "implicitfast" integrator."""

    timestep: float = DEFAULT_TIMESTEP
    control_rate: float = DEFAULT_CONTROL_RATE
    contact: ContactSettings = field(default_factory=ContactSettings)
    integrator: str = "Euler"
    touchdown_force: float = DEFAULT_TOUCHDOWN_FORCE
    impact_end_ratio: float = DEFAULT_IMPACT_END_RATIO
    switch: str = "impact"
    hold: bool = True
    reestimate: bool = False
    sdot_estimate: str = "eq32"
    transient: float = DEFAULT_TRANSIENT
    foot_rotation_limit: float = DEFAULT_FOOT_ROTATION_LIMIT
    max_step_time: float = DEFAULT_MAX_STEP_TIME
    touchdown_window: float = DEFAULT_TOUCHDOWN_WINDOW
    max_double_support: float = DEFAULT_MAX_DOUBLE_SUPPORT
    lift_height: float = DEFAULT_LIFT_HEIGHT
    route: str | None = None
    row_correction: str = "none"
    row_gain: float = 1.0
    observer_time: float = 0.0
    adapt_after_steps: int = 0

    def __post_init__(self) -> None:
        for name in ("timestep", "control_rate", "touchdown_force", "impact_end_ratio", "foot_rotation_limit",
                     "max_step_time", "max_double_support"):
            value = getattr(self, name)
            if not _positive(value):
                raise OptionError(f"must be positive, got {value!r}", option=name, value=value)
        for name in ("transient", "touchdown_window", "lift_height", "observer_time"):
            value = getattr(self, name)
            if not (_positive(value) or value == 0.0):
                raise OptionError(f"must be >= 0, got {value!r}", option=name, value=value)
        ratio = 1.0 / (self.control_rate * self.timestep)
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise OptionError(f"the control period 1/{self.control_rate:g} s is not a whole number of MuJoCo "
                              f"time steps of {self.timestep:g} s", option="control_rate", value=self.control_rate)
        for name, allowed in (("switch", SWITCH_RULES), ("integrator", INTEGRATORS),
                              ("sdot_estimate", SDOT_ESTIMATES), ("row_correction", ROW_CORRECTIONS)):
            if getattr(self, name) not in allowed:
                raise OptionError(f"must be one of {allowed}, got {getattr(self, name)!r}", option=name,
                                  value=getattr(self, name))
        if not (_positive(self.row_gain) and self.row_gain <= 2.0):
            raise OptionError(f"must lie in (0, 2] (an integral gain per control instant), got {self.row_gain!r}",
                              option="row_gain", value=self.row_gain)
        if self.route is not None and self.route not in ROUTES:
            raise OptionError(f"must be one of {ROUTES}, got {self.route!r}", option="route", value=self.route)
        if not isinstance(self.contact, ContactSettings):
            raise OptionError("must be a ContactSettings", option="contact", value=self.contact)
        n = self.adapt_after_steps
        if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 0):
            raise OptionError(f"must be a whole number of steps >= 0 (0: off), got {n!r}", option="adapt_after_steps",
                              value=n)
        if n > 0 and self.integrator not in ADAPT_INTEGRATORS:
            raise OptionError(f"adapting the model reads the qacc of an explicit MuJoCo step: integrator "
                              f"{self.integrator!r} is not one of {ADAPT_INTEGRATORS}", option="adapt_after_steps",
                              value=n)

    @property
    def substeps(self) -> int:
        """MuJoCo steps per control period."""
        return int(round(1.0 / (self.control_rate * self.timestep)))

    @property
    def corrects(self) -> bool:
        """Whether a measurement corrects the law (`row_correction` or `observer_time`)."""
        return self.row_correction != "none" or self.observer_time > 0.0


class RowCorrection:
    """The ZMP row's bias from the stance foot's measured ground wrench, as a foot force sensor gives it.

    The law zeroes the row of its model, a·q̈ + b + Δ = 0 (eq. 28 with b + Δ). The plant's row, measured,
    is r = M_y + l_d F_z (moment about the stance sole origin, `MujocoPlant.floor_wrenches`), which
    vanishes iff the centre of pressure is at l_d; with the model's row at -Δ it is r = E - Δ for the
    model's error E. The integral Δ ← Δ + g r (gain g = `EngineSettings.row_gain`) has the fixed point
    Δ = E: the measured CoP on l_d. It learns only in single support beyond the hand-over's transient
    (the impact's and the double support's wrenches are no model error) and restarts at 0 at each
    switch (a new stance model; the bias at s = 1 is not the one at s = 0)."""

    def __init__(self, gain: float):
        self.gain, self.bias = float(gain), 0.0

    def learn(self, wrench: np.ndarray, sole_x: float, sole_z: float, l_d: float) -> None:
        """One update from the stance foot's (F_x, F_z, M_y about the world origin) and its sole's x, z [m]."""
        f_x, f_z, m_y = wrench
        self.bias += self.gain * (m_y + sole_x * f_z - sole_z * f_x + l_d * f_z)


class TorqueObserver:
    """The joints' model error torque τ_d (plant: M q̈ + h = τ + τ_d on the controller's model M, h) by a
    momentum observer: with p = M q̇, ṗ = M q̈ + Ṁ q̇, so τ_d = ṗ - Ṁ q̇ + h - τ; over a control period Δ,
    τ_d ≈ M̄ (q̇ₖ - q̇ₖ₋₁) / Δ + h̄ - τₖ₋₁ (M̄, h̄ the period's means, τₖ₋₁ the torque held over it), filtered
    to first order with the time constant T (`EngineSettings.observer_time`): τ̂ ← τ̂ + (Δ / T)(τ_d - τ̂).
    The law subtracts τ̂ from its torque. It learns only in single support beyond the hand-over's
    transient (a foot's impact and the double support are external forces) and restarts at 0 at each
    switch (a new role order)."""

    def __init__(self, time_constant: float, period: float):
        self.rate = min(1.0, period / time_constant)
        self.period = period
        self.estimate = np.zeros(6)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the estimate and the last sample (a switch)."""
        self.estimate[:] = 0.0
        self._last = None

    def learn(self, M: np.ndarray, h: np.ndarray, dq: np.ndarray, tau_held: np.ndarray, trusted: bool) -> None:
        """One sample at a control instant: the model's M, h at the state, the joint rates and the torque
        held since the last instant; `trusted` False only records the sample."""
        if trusted and self._last is not None:
            M0, h0, dq0 = self._last
            tau_d = 0.5 * (M + M0) @ (dq - dq0) / self.period + 0.5 * (h + h0) - tau_held
            self.estimate += self.rate * (tau_d - self.estimate)
        self._last = (M, h, dq.copy())


@dataclass(frozen=True)
class EngineFailure(Failure):
    """Why a MuJoCo walk ended early: `simulate.Failure` with a reason of `ENGINE_FAILURE_REASONS`."""

    REASONS = ENGINE_FAILURE_REASONS


@dataclass(frozen=True)
class EngineStep:
    """One step in MuJoCo, from the touchdown of its stance foot (t = 0 for the first step) to the
    touchdown of the other, and the hand-over that follows; `simulate.StepRecord`'s fields where they
    mean the same.

    `s_at_touchdown` and `sdot_before_impact` [1/s] are the controller's at the touchdown (the swing
    foot's normal force reaches `touchdown_force`), `sdot_after_impact` the ṡ⁺ the next step starts
    from (eq. 32 at the switch, or at the impact's end with `reestimate`); `length` the landing sole's
    x at touchdown minus the stance sole's at its own [m]. Over the step, of its stance foot:
    `max_zmp_error` max |CoP - l_d(s)| [m] from its touchdown (impact included; s = 0 until the law
    takes this foot), `max_cop_error` the same after the transient (the impact, the switch and the old
    foot's lift-off all past, plus `EngineSettings.transient`), `min_normal_force` [N] and
    `max_friction_ratio` [-] after the transient, `max_foot_pitch` [rad] and `max_foot_slip` [m] (|x -
    x at touchdown| of the sole origin) while it carries weight; `max_abs_torque` [N·m] the largest
    commanded |τ|; `max_penetration` [m] the deepest contact. Of the touchdown that ends the step [s,
    from it]: `impact_time` (until the landing foot is back below `impact_end_ratio` weights),
    `switch_delay` (the law's switch), `double_support_time` (the old stance foot's lift-off),
    `transient_time` (the end of the next step's transient). `impact_admissible` True (the hand-over
    happened: the rigid walk's report reads it), `saturated_samples` 0 (MuJoCo's motors are not
    limited). The step's ZMP path l_d(s) = `zmp_start` + (`zmp_end` - `zmp_start`) s [m] (the gait's,
    or under a speed regulator its choice) and the regulator's `target_speed` [m/s] (None without);
    `speed` = length / duration [m/s]."""

    index: int
    stance_side: str
    t_start: float
    duration: float
    length: float
    s_at_touchdown: float
    sdot_before_impact: float
    sdot_after_impact: float
    max_zmp_error: float
    min_normal_force: float
    max_friction_ratio: float
    max_abs_torque: float
    max_foot_pitch: float
    max_foot_slip: float
    max_cop_error: float
    double_support_time: float
    switch_delay: float
    impact_time: float
    transient_time: float
    max_penetration: float
    impact_admissible: bool = True
    saturated_samples: int = 0
    zmp_start: float = math.nan
    zmp_end: float = math.nan
    target_speed: float | None = None

    @property
    def speed(self) -> float:
        """Step length over step duration [m/s]."""
        return self.length / self.duration if self.duration > 0.0 else math.nan


@dataclass(frozen=True)
class EngineLog(SimulationLog):
    """One row per control instant, measured in the MuJoCo step that applies its command (contact
    forces of that step, poses at its start): a `simulate.SimulationLog` (its figures and the viewer
    read it as it is), whose fields mean here: `q`, `dq`, `tau` in the law's role order; `s`, `ds` the
    controller's; `zmp` the centre of pressure of the law's stance foot's contact forces from its sole
    origin along the ground [m] (NaN without force); `reaction` (F_x, F_z) on that foot [N];
    `swing_pose` world (x, z, pitch) of the other sole; `stance_x` the stance sole's x at its
    touchdown [m]; `step` the law's step; `q_f` MuJoCo's floating configuration in Pinocchio's order.
    Besides: `stance_pose` world (x, z, pitch) of the stance sole, `swing_force` the normal force on
    the other foot [N], `penetration` the deepest contact [m], `transient` whether the sample lies in
    a touchdown's transient (or its hand-over)."""

    stance_pose: np.ndarray
    swing_force: np.ndarray
    penetration: np.ndarray
    transient: np.ndarray


@dataclass(frozen=True)
class Adaptation:
    """The controller's model adapted during a MuJoCo walk (`EngineSettings.adapt_after_steps`): at the
    law's switch to step `step` (time `time` [s]) from `samples` samples of the steps before it, the
    torso's `estimate` (`identification.TorsoEstimate`: the fit against the model's torso, its residual
    and condition number) and the adapted model's URDF text (`urdf`). `error` says why the model was
    kept instead (the fit refused, or the adapted model's orbit not admissible for the regulator); then
    `estimate` and `urdf` may be None. `impact_residual` [-] is the adapted model's rigid impact off the
    joint path's tangent (`ADAPT_IMPACT_RESIDUAL_MAX`)."""

    step: int
    time: float
    samples: int
    estimate: TorsoEstimate | None
    urdf: str | None = None
    error: str | None = None
    impact_residual: float = math.nan

    @property
    def adapted(self) -> bool:
        """Whether the walk went on with the adapted model."""
        return self.error is None


@dataclass(frozen=True)
class EngineResult:
    """A MuJoCo walk: `status` "walking" (every step done) or "fell" (`failure` says why), the steps,
    the log, `wall_time` [s] of the loop, the `mujoco_steps` it took and the `settings`; `adaptation`
    the model's adaptation (None when off, or when the walk ended before it)."""

    status: str
    failure: EngineFailure | None
    steps: tuple[EngineStep, ...]
    log: EngineLog
    wall_time: float
    mujoco_steps: int
    settings: EngineSettings
    adaptation: Adaptation | None = None

    @property
    def sdot_before_impact(self) -> np.ndarray:
        """ṡ⁻ of every completed step [1/s]."""
        return np.array([r.sdot_before_impact for r in self.steps])

    @property
    def simulated_time(self) -> float:
        """Simulated time [s]."""
        return self.mujoco_steps * self.settings.timestep

    @property
    def timestep(self) -> float:
        """MuJoCo's time step [s]."""
        return self.settings.timestep

    @property
    def control_rate(self) -> float:
        """The controller's rate [Hz]."""
        return self.settings.control_rate


class _Failed(Exception):
    def __init__(self, failure: EngineFailure):
        self.failure = failure


_SIDE_INDEX = {side: i for i, side in enumerate(SIDES)}
#: y = S q with y[ORDER[i]] = SIGN[i] q[i]: y[j] = SIGN[INV[j]] q[INV[j]]
_INV = np.argsort(StanceModel.ORDER)


class _StepStats:
    """The running statistics of one step (`EngineStep`), from its stance foot's touchdown."""

    def __init__(self, index: int, side: str, t_start: float, stance_x: float, zmp: tuple[float, float]):
        self.index, self.side, self.t_start, self.stance_x = index, side, t_start, stance_x
        #: the step's ZMP path (l_d(0), l_d(1)) [m] and the regulator's target speed [m/s] (None: unregulated)
        self.zmp, self.target_speed = zmp, None
        self.max_zmp_error = self.max_cop_error = self.max_friction_ratio = 0.0
        self.max_abs_torque = self.max_foot_pitch = self.max_foot_slip = self.max_penetration = 0.0
        self.min_normal_force = math.inf
        #: (t, s, ṡ, landing sole x) of the touchdown that ends the step
        self.touchdown: tuple[float, float, float, float] | None = None
        self.sdot_after: float | None = None
        self.impact_time: float | None = None
        self.switch_time: float | None = None
        self.liftoff_time: float | None = None
        #: the landing foot's largest normal force since the touchdown [N]
        self.peak_force = 0.0
        self.reestimated = False

    def handed_over(self, reestimate: bool) -> bool:
        """Whether the hand-over after the touchdown is complete: impact over, law switched (and ṡ
        estimated again at the impact's end, if asked), old foot lifted."""
        return (self.impact_time is not None and self.switch_time is not None and self.liftoff_time is not None
                and (self.reestimated or not reestimate or self.switch_time >= self.impact_time))

    def record(self, transient: float) -> EngineStep:
        t_td, s_td, sd_td, x_land = self.touchdown
        end = max(self.impact_time, self.switch_time, self.liftoff_time) + transient
        return EngineStep(
            index=self.index, stance_side=self.side, t_start=self.t_start, duration=t_td - self.t_start,
            length=x_land - self.stance_x, s_at_touchdown=s_td, sdot_before_impact=sd_td,
            sdot_after_impact=float(self.sdot_after), max_zmp_error=self.max_zmp_error,
            min_normal_force=self.min_normal_force, max_friction_ratio=self.max_friction_ratio,
            max_abs_torque=self.max_abs_torque, max_foot_pitch=self.max_foot_pitch,
            max_foot_slip=self.max_foot_slip, max_cop_error=self.max_cop_error,
            double_support_time=self.liftoff_time - t_td, switch_delay=self.switch_time - t_td,
            impact_time=self.impact_time - t_td, transient_time=end - t_td, max_penetration=self.max_penetration,
            zmp_start=float(self.zmp[0]), zmp_end=float(self.zmp[1]), target_speed=self.target_speed)


class MujocoWalk:
    """One walk of `controller` on a `MujocoPlant` (module docstring): the sampled-data loop, the
    touchdown and hand-over, the failure checks, the statistics and the log."""

    def __init__(self, plant: MujocoPlant, controller: Controller, settings: EngineSettings | None = None):
        self.plant = plant
        self.controller = controller
        self.settings = settings or EngineSettings()
        route = self.settings.route or ("native" if native.AVAILABLE else "reference")
        self.route = route
        if route == "native":
            native.require()
        self._refresh_laws()
        self._delta: float | None = None  # the controller model's impact factor, when first asked
        p = plant
        self._y_q = {side: p.q_index[side][_INV] for side in SIDES}
        self._y_v = {side: p.v_index[side][_INV] for side in SIDES}
        self._y_ctrl = {side: p.ctrl_index[side][_INV] for side in SIDES}
        self._y_sign = StanceModel.SIGN[_INV]
        self._x = np.zeros(native.STATE_SIZE)
        self._weight = plant.biped.mass * plant.biped.gravity
        s = self.settings
        if s.corrects and controller.tracks_time:
            raise OptionError("corrects the ZMP law; a clock-driven law has no ZMP row to correct",
                              option="row_correction" if s.row_correction != "none" else "observer_time",
                              value=type(controller).__name__)
        if s.adapt_after_steps and controller.tracks_time:
            raise OptionError("rebuilds the ZMP law on the adapted model; a clock-driven law is not one",
                              option="adapt_after_steps", value=type(controller).__name__)
        self.row = RowCorrection(s.row_gain) if s.row_correction == "wrench" else None
        self.observer = TorqueObserver(s.observer_time, 1.0 / s.control_rate) if s.observer_time > 0.0 else None
        self._tau_held = np.zeros(6)

    def correct(self, side: str, s: float, sddot: float, trusted: bool) -> float:
        """Apply the measurements' corrections to the command just written into `ctrl` (law s̈ `sddot`
        at path parameter s): the row bias moves s̈ by -Δ / den and τ by M q_d' (its change), since the law
        is affine in the row's b (eq. 28, then eq. 29); the observer's τ̂ is subtracted from τ. `trusted`:
        the samples may teach (single support beyond the transient). Returns the corrected s̈."""
        d, idx = self.plant.data, self.plant.ctrl_index[side]
        q, dq = self.plant.joints(side)
        c = self.controller
        M, h, W, _ = c.biped.stance_model(side).terms(q, dq)
        if self.row is not None:
            _, dqd, _ = c.gait.path(s)
            den = float((W[2] + c.gait.zmp(s) * W[1]) @ dqd)
            change = -self.row.bias / den
            d.ctrl[idx] += M @ dqd * change
            sddot += change
        if self.observer is not None:
            self.observer.learn(M, h, dq, self._tau_held, trusted)
            d.ctrl[idx] -= self.observer.estimate
        self._tau_held = d.ctrl[idx].copy()  # held over the coming period: what the observer's next sample saw
        return sddot

    def _refresh_laws(self) -> None:
        """The extension's laws for the controller's current gait (a regulator replaces its ZMP path)."""
        if self.route == "native":
            self._laws = {side: self.controller.native(side) for side in SIDES}

    def use_gait(self, gait: Gait) -> None:
        """Let the law follow `gait` from its next evaluation on (the regulator's ZMP path of a step)."""
        self.controller.gait = gait
        self._refresh_laws()

    def start_error(self, side: str, gait: Gait, sdot: float) -> tuple[float, float]:
        """The largest joint error [rad] and rate error [rad/s] against `gait`'s path at s = 0 and ṡ
        `sdot`, on MuJoCo's joints in role order for stance `side` (what `SpeedRegulator.choose` reads)."""
        qd, dqd, _ = gait.path(0.0)
        q, dq = self.plant.joints(side)
        return float(np.max(np.abs(qd - q))), float(np.max(np.abs(dqd * sdot - dq)))

    def command(self, side: str, s: float, ds: float) -> float:
        """The law at MuJoCo's joint state (role order for stance `side`) and the controller's (s, ṡ):
        τ into MuJoCo's `ctrl`, s̈ returned. `ControlError` where eq. 28 is singular."""
        d = self.plant.data
        if self.route == "native":  # native coordinates straight from MuJoCo's arrays, y = S q
            x, sign = self._x, self._y_sign
            x[native.Y0:native.Y0 + 6] = sign * d.qpos[self._y_q[side]]
            x[native.DY0:native.DY0 + 6] = sign * d.qvel[self._y_v[side]]
            x[native.S_IDX], x[native.DS_IDX] = s, ds
            tau_y, sddot = self._laws[side].command(x)
            d.ctrl[self._y_ctrl[side]] = sign * tau_y
            return float(sddot)
        q, dq = self.plant.joints(side)
        tau, sddot = self.controller.command(side, q, dq, s, ds)
        d.ctrl[self.plant.ctrl_index[side]] = tau
        return float(sddot)

    def sdot_after_switch(self, side: str, sdot_before: float) -> float:
        """The new step's ṡ⁺ at the switch (`EngineSettings.sdot_estimate`): eq. 32 on MuJoCo's joint
        rates, or δ ṡ⁻ with δ the controller model's impact factor (`analysis.return_map`) and ṡ⁻ the
        old law's last path rate; through `Controller.sdot_after_impact` (a clock keeps its own)."""
        if self.settings.sdot_estimate == "eq32":
            return self.sdot_estimate(side, 0.0)
        if self._delta is None:
            self._delta = return_map(self.controller.biped, self.controller.gait).delta
        return float(self.controller.sdot_after_impact(self._delta * sdot_before))

    def sdot_estimate(self, side: str, s: float) -> float:
        """ṡ by eq. 32 on MuJoCo's joint rates in role order for stance `side`, at path parameter s."""
        return float(self.controller.sdot_after_impact(self.controller.gait.path_sdot(self.plant.joints(side)[1], s)))

    def run(self, initial: InitialState, steps: int, on_step: Callable[[EngineStep], None] | None = None,
            regulator: SpeedRegulator | None = None) -> EngineResult:
        """Walk `steps` steps from `initial` (its stance sole flat on the floor at its x, still).

        With a `regulator` each step's ZMP path is its choice (`SpeedRegulator.choose`) from the step's
        ṡ⁺ (the initial ṡ, then the hand-over's at each switch) and MuJoCo's joint errors there, after it
        has learnt from the step just ended (`SpeedRegulator.learn`: the law's (s, ṡ) at the control
        instants up to the touchdown, the step's length and duration), as `speed.simulate_regulated`
        does in the rigid simulator. With `EngineSettings.adapt_after_steps` the model is adapted during
        the walk (module docstring); the caller's controller and gait are restored afterwards."""
        if not (isinstance(steps, int) and steps >= 1):
            raise OptionError(f"must be a positive integer, got {steps}", option="steps", value=steps)
        if regulator is not None and initial.s != 0.0:
            raise OptionError(f"speed regulation starts a step at s = 0, not at s = {initial.s}", option="initial",
                              value=initial.s)
        controller = self.controller
        base = controller.gait
        try:
            return self._run(initial, steps, on_step, regulator)
        finally:
            if self.controller is not controller:  # the walk adapted the model: the caller's law again
                self.controller, self._delta = controller, None
                self._refresh_laws()
            if self.controller.gait is not base:
                self.use_gait(base)

    def _adapt(self, rows: list[tuple], step: int, t: float, base: Gait, regulator: SpeedRegulator | None
               ) -> tuple[Adaptation, SpeedRegulator | None]:
        """Fit the torso to the samples `rows` ((q_f, v_f, a_f, floor wrench) each) and, if the fit and the
        adapted model's regulator line exist, go on from step `step` on the adapted model: the law
        rebuilt on it (`Controller` with the gait `base` and the same gains) and, under a regulator, a new
        `SpeedRegulator` on its family and line with the same schedule and gains, appending to the same
        `decisions` (it starts without the old model's learnt corrections: they were that model's
        errors). Otherwise the walk keeps its model and the record says why. Returns the record and the
        regulator to go on with."""
        old = self.controller
        nq, nv = self.plant.biped.model.nq, self.plant.biped.model.nv
        columns = list(zip(*rows, strict=True)) if rows else [np.empty((0, k)) for k in (nq, nv, nv, 3)]
        estimate = None
        try:
            estimate = estimate_torso(old.biped, WrenchSamples(*(np.array(c) for c in columns)))
            with tempfile.TemporaryDirectory() as folder:  # the Biped reads its URDF once, when built
                biped = adapted_biped(old.biped, estimate, Path(folder) / f"adapted_step{step}.urdf")
                urdf = biped.urdf_path.read_text()
            adapted_regulator, residual = regulator, float(return_map(biped, base).impact_residual)
            if regulator is not None:
                family, line, residual = adapted_family(biped, base)
                adapted_regulator = SpeedRegulator(family, line, regulator.schedule, regulator.prediction_gain,
                                                   regulator.speed_gain)
                adapted_regulator.decisions = regulator.decisions
        except (IdentificationError, ModelError, OptionError) as exc:
            return Adaptation(step=step, time=t, samples=len(rows), estimate=estimate, error=str(exc)), regulator
        self.controller = Controller(biped, base, old.params)
        self._delta = None
        self._refresh_laws()
        record = Adaptation(step=step, time=t, samples=len(rows), estimate=estimate, urdf=urdf,
                            impact_residual=residual)
        return record, adapted_regulator

    def _regulate(self, regulator: SpeedRegulator, base: Gait, step: _StepStats, side: str, sdot: float) -> Gait:
        """The regulator's gait for `step` (stance `side`, starting at ṡ⁺ = `sdot`), used by the law."""
        decision = regulator.choose(step.index, sdot, self.start_error(side, base, sdot))
        gait = replace(base, zmp_start=decision.zmp_start, zmp_end=decision.zmp_end)
        self.use_gait(gait)
        step.zmp, step.target_speed = (decision.zmp_start, decision.zmp_end), decision.target_speed
        return gait

    def _run(self, initial: InitialState, steps: int, on_step: Callable[[EngineStep], None] | None,
             regulator: SpeedRegulator | None) -> EngineResult:
        mujoco = self.plant.mujoco
        plant, settings, gait = self.plant, self.settings, self.controller.gait
        base = gait
        m, d = plant.model, plant.data
        mujoco.mj_resetData(m, d)
        plant.set_state(initial.side, initial.q, initial.dq, initial.stance_x)
        dt, n_sub = settings.timestep, settings.substeps
        f_touchdown, f_impact_end = settings.touchdown_force, settings.impact_end_ratio * self._weight
        s_low, s_high = 1.0 - settings.touchdown_window, 1.0 + settings.touchdown_window
        rule, hold, reestimate = settings.switch, settings.hold, settings.reestimate
        side, s, ds, sddot = initial.side, float(initial.s), float(initial.ds), 0.0
        law_step = 0
        x0 = plant.sole_pose(side)[0]
        stats = _StepStats(0, side, 0.0, x0, (gait.zmp_start, gait.zmp_end))  # the step whose foot landed last
        if regulator is not None:
            gait = self._regulate(regulator, base, stats, side, ds)
        path_s: list[float] = []   # the law's (s, ṡ) at the control instants of its step, for the regulator
        path_ds: list[float] = []
        # the corrections learn from the last MuJoCo step's wrench, at the ZMP the law last aimed at
        correcting, in_transient, l_commanded = settings.corrects, True, gait.zmp(s)
        w = plant.floor_wrenches()
        prev: _StepStats | None = None        # the step whose hand-over is under way
        stance_x = {side: x0, other_side(side): math.nan}
        armed = False                         # the swing foot has risen off the floor since the switch
        pending_switch = pending_estimate = False
        # the start puts the stance foot on the floor at rest: its contact settles as after a touchdown
        transient_end, last_support = settings.transient, 0.0
        records: list[EngineStep] = []
        rows: list[tuple] = []
        failure = None
        # the model's adaptation: samples (q_f, v_f, qacc, floor wrench) of the law's steps before it
        adapt_at, adaptation = settings.adapt_after_steps, None
        collecting, id_rows, pin_q = adapt_at > 0, [], plant.pin_q_index
        settling = -1  # the step walked on the adapted line's own path before the regulator acts again
        countdown = 0
        j = 0
        wall = time.perf_counter()
        try:
            while True:
                t = j * dt
                control = countdown == 0
                if control:
                    if pending_switch:  # the law takes the new stance leg, s = 0, ṡ⁺ now
                        side, s, law_step = stats.side, 0.0, law_step + 1
                        adapted_now = collecting and law_step == adapt_at
                        if adapted_now:  # before ṡ⁺: the adapted model's impact factor takes it
                            adaptation, regulator = self._adapt(id_rows, law_step, t, base, regulator)
                            collecting = False
                            id_rows.clear()
                        ds = prev.sdot_after = self.sdot_after_switch(side, ds)
                        if regulator is not None and adapted_now and adaptation.adapted:
                            # the settling step: the target's steady path, no decision (module docstring)
                            settling, target = stats.index, regulator.target(stats.index)
                            path = regulator.line.path(regulator.steady(target)[0])
                            gait = replace(base, zmp_start=float(path[0]), zmp_end=float(path[1]))
                            self.use_gait(gait)
                            stats.zmp, stats.target_speed = (gait.zmp_start, gait.zmp_end), target
                        elif regulator is not None:
                            t_td, s_td, ds_td, x_td = prev.touchdown
                            if prev.index != settling:  # the settling step was no decision of the regulator
                                regulator.learn(prev.index, np.array([*path_s, s_td]), np.array([*path_ds, ds_td]),
                                                x_td - prev.stance_x, t_td - prev.t_start)
                            gait = self._regulate(regulator, base, stats, side, ds)
                        path_s.clear()
                        path_ds.clear()
                        if self.row is not None:
                            self.row.bias = 0.0
                        if self.observer is not None:
                            self.observer.reset()
                        prev.switch_time, prev.reestimated = t, prev.impact_time is not None
                        pending_switch, armed = False, False
                    elif pending_estimate:  # eq. 32 again now that the impact is over
                        ds = prev.sdot_after = self.sdot_estimate(side, s)
                        prev.reestimated, pending_estimate = True, False
                    if stats.side == side and stats.touchdown is None:
                        path_s.append(s)
                        path_ds.append(ds)
                    if hold and prev is not None and prev.switch_time is None:
                        sddot = 0.0  # the impact: the old law's last torque held, the path state frozen
                    else:
                        # the last MuJoCo step's wrench may teach in single support once the hand-over is
                        # over (the start: once the first foot has settled on the floor)
                        trusted = (prev is None and w[_SIDE_INDEX[other_side(side)], 1] == 0.0
                                   and (law_step > 0 or t > settings.transient))
                        if self.row is not None and trusted:
                            pose = plant.sole_pose(side)
                            self.row.learn(w[_SIDE_INDEX[side]], pose[0], pose[1], l_commanded)
                        try:
                            sddot = self.command(side, s, ds)
                            if correcting:
                                sddot = self.correct(side, s, sddot, trusted)
                        except ControlError as exc:
                            raise _Failed(EngineFailure("control_singular", str(exc), t, law_step)) from None
                        l_commanded = gait.zmp(s)
                    countdown = n_sub
                if collecting:
                    q_pre, v_pre = d.qpos[pin_q], d.qvel[pin_q]  # the state the step starts from (copies)
                mujoco.mj_step(m, d)
                countdown -= 1
                w = plant.floor_wrenches()
                swing = other_side(side)
                f_swing = w[_SIDE_INDEX[swing], 1]
                # -- touchdown of the swing foot: the step ends, the next one's stance foot has landed
                if stats.side == side and stats.touchdown is None:
                    if not armed and f_swing == 0.0 and plant.sole_pose(swing)[1] > settings.lift_height:
                        armed = True  # a foot that bounces back while it leaves the floor is not landing
                    if armed and f_swing >= f_touchdown:
                        if s < s_low:
                            raise _Failed(EngineFailure("scuffing", f"the {swing} foot carries {f_swing:.4g} N at "
                                                        f"s = {s:.4f} < {s_low}", t, law_step))
                        x_land = plant.sole_pose(swing)[0]
                        stats.touchdown = (t, s, ds, x_land)
                        prev, stats = stats, _StepStats(stats.index + 1, swing, t, x_land,
                                                        (gait.zmp_start, gait.zmp_end))
                        stance_x[swing] = x_land
                        if rule == "touchdown":
                            pending_switch, countdown = True, 0
                    elif t - stats.t_start > settings.max_step_time:
                        raise _Failed(EngineFailure("no_touchdown", f"no touchdown within {settings.max_step_time} s "
                                                    f"(s = {s:.4f})", t, law_step))
                    elif s > s_high:
                        raise _Failed(EngineFailure("no_touchdown", f"s = {s:.4f} > {s_high} without touchdown",
                                                    t, law_step))
                # -- the hand-over: the impact's end, the old foot's lift-off, the law's switch
                if prev is not None:
                    f_new, f_old = w[_SIDE_INDEX[stats.side], 1], w[_SIDE_INDEX[prev.side], 1]
                    prev.peak_force = max(prev.peak_force, f_new)
                    if prev.impact_time is None and f_new < prev.peak_force and f_new <= f_impact_end:
                        prev.impact_time = t  # past the landing force's peak and back near the weight
                        if reestimate and prev.switch_time is not None:
                            pending_estimate, countdown = True, 0
                    if prev.liftoff_time is None and f_old == 0.0:
                        prev.liftoff_time = t
                    if prev.switch_time is None and not pending_switch and (
                            (rule == "impact" and prev.impact_time is not None)
                            or (rule == "weight" and f_new >= f_old)
                            or (rule == "liftoff" and prev.liftoff_time is not None)):
                        pending_switch, countdown = True, 0
                    if prev.liftoff_time is None and t - prev.touchdown[0] > settings.max_double_support:
                        raise _Failed(EngineFailure(
                            "no_liftoff", f"the {prev.side} foot still carries {f_old:.4g} N "
                            f"{settings.max_double_support} s after the touchdown", t, law_step))
                    if prev.handed_over(reestimate):
                        record = prev.record(settings.transient)
                        records.append(record)
                        transient_end = record.t_start + record.duration + record.transient_time
                        prev = None
                        if on_step is not None:
                            on_step(record)
                        if len(records) == steps:
                            break
                in_transient = prev is not None or t <= transient_end
                if collecting and not in_transient and f_swing == 0.0 and w[_SIDE_INDEX[side], 1] > 0.0:
                    # the step's qacc and floor wrench both belong to the state it started from
                    id_rows.append((q_pre, v_pre, d.qacc[pin_q], w.sum(axis=0)))
                # -- the statistics of the step whose stance foot is stats.side
                foot = stats.side
                pose = plant.sole_pose(foot)
                f_x, f_z, m_y = w[_SIDE_INDEX[foot]]
                l_d = gait.zmp(s if foot == side else 0.0)
                cop = -m_y / f_z - pose[0] if f_z > 0.0 else math.nan
                if f_z > 0.0:
                    err = abs(cop - l_d)
                    stats.max_zmp_error = max(stats.max_zmp_error, err)
                    stats.max_foot_pitch = max(stats.max_foot_pitch, abs(pose[2]))
                    stats.max_foot_slip = max(stats.max_foot_slip, abs(pose[0] - stance_x[foot]))
                    if not in_transient:
                        stats.max_cop_error = max(stats.max_cop_error, err)
                        stats.min_normal_force = min(stats.min_normal_force, f_z)
                        stats.max_friction_ratio = max(stats.max_friction_ratio, abs(f_x) / f_z)
                penetration = plant.penetration()
                stats.max_penetration = max(stats.max_penetration, penetration)
                stance_pose = pose if foot == side else plant.sole_pose(side)
                if control:
                    stats.max_abs_torque = max(stats.max_abs_torque, float(np.max(np.abs(d.ctrl))))
                    f_law = w[_SIDE_INDEX[side]]
                    rows.append((t, side, law_step, s, ds, gait.zmp(s),
                                 -f_law[2] / f_law[1] - stance_pose[0] if f_law[1] > 0.0 else math.nan,
                                 f_law[0], f_law[1], plant.sole_pose(swing), stance_pose, stance_x[side], f_swing,
                                 penetration, in_transient, d.qpos.copy(), d.qvel.copy(), d.ctrl.copy()))
                    if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
                        raise _Failed(EngineFailure("non_finite", "MuJoCo's state is not finite", t, law_step))
                # -- failures
                if plant.body_touches():
                    raise _Failed(self.body_contact(t, law_step))
                if abs(stance_pose[2]) > settings.foot_rotation_limit:
                    raise _Failed(EngineFailure("foot_rotation", f"the {side} stance foot pitched {stance_pose[2]:.4g} "
                                                f"rad (limit {settings.foot_rotation_limit} rad)", t, law_step))
                if w[0, 1] > 0.0 or w[1, 1] > 0.0:
                    last_support = t
                elif t - last_support > MAX_FLIGHT_TIME:
                    raise _Failed(EngineFailure("foot_lift", f"neither foot has touched the floor for "
                                                f"{t - last_support:.4g} s", t, law_step))
                if not ds > 0.0:
                    raise _Failed(EngineFailure("fell_back", f"sdot = {ds:.4g} 1/s <= 0 at s = {s:.4f}", t, law_step))
                # -- the controller's path state under the held s̈ (exact for a constant s̈)
                s += ds * dt + 0.5 * sddot * dt * dt
                ds += sddot * dt
                j += 1
            j += 1
        except _Failed as exc:
            failure = exc.failure
        wall = time.perf_counter() - wall
        return EngineResult(status="walking" if failure is None else "fell", failure=failure, steps=tuple(records),
                            log=self.freeze(rows), wall_time=wall, mujoco_steps=j, settings=settings,
                            adaptation=adaptation)

    def body_contact(self, t: float, step: int) -> EngineFailure:
        """The failure of a floor contact on the torso or a leg segment, naming the bodies."""
        m, d = self.plant.model, self.plant.data
        names = sorted({m.body(m.geom_bodyid[g]).name for pair in d.contact.geom for g in pair
                        if self.plant.geom_slot[g] == 2})
        return EngineFailure("body_contact", f"the floor touches the {', '.join(names)}", t, step)

    def freeze(self, rows: list[tuple]) -> EngineLog:
        """The log's arrays (read-only) from the rows the loop kept."""
        p = self.plant
        n = len(rows)
        if n:
            (t, side, step, s, ds, l_d, cop, f_x, f_z, swing_pose, stance_pose, stance_x, f_swing, pen, tr,
             qpos, qvel, ctrl) = zip(*rows, strict=True)
            side_idx = np.array([_SIDE_INDEX[v] for v in side], dtype=int)
            qpos, qvel, ctrl = np.array(qpos), np.array(qvel), np.array(ctrl)
            q, dq, tau = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
            for i, sd in enumerate(SIDES):
                r = side_idx == i
                q[r] = qpos[r][:, p.q_index[sd]]
                dq[r] = qvel[r][:, p.v_index[sd]]
                tau[r] = ctrl[r][:, p.ctrl_index[sd]]
            fields = dict(t=np.array(t), q=q, dq=dq, s=np.array(s), ds=np.array(ds), tau=tau, zmp=np.array(cop),
                          zmp_desired=np.array(l_d), reaction=np.column_stack((f_x, f_z)),
                          swing_pose=np.array(swing_pose), stance_side=side_idx, stance_x=np.array(stance_x),
                          step=np.array(step, dtype=int), q_f=qpos[:, p.pin_q_index],
                          stance_pose=np.array(stance_pose), swing_force=np.array(f_swing),
                          penetration=np.array(pen), transient=np.array(tr, dtype=bool))
        else:
            e6, e3 = np.empty((0, 6)), np.empty((0, 3))
            fields = dict(t=np.empty(0), q=e6, dq=e6, s=np.empty(0), ds=np.empty(0), tau=e6, zmp=np.empty(0),
                          zmp_desired=np.empty(0), reaction=np.empty((0, 2)), swing_pose=e3,
                          stance_side=np.empty(0, dtype=int), stance_x=np.empty(0), step=np.empty(0, dtype=int),
                          q_f=np.empty((0, p.biped.model.nq)), stance_pose=e3, swing_force=np.empty(0),
                          penetration=np.empty(0), transient=np.empty(0, dtype=bool))
        for arr in fields.values():
            arr.setflags(write=False)
        return EngineLog(**fields)


def mujoco_walk(controller: Controller, initial: InitialState, steps: int = 10,
                settings: EngineSettings | None = None, plant: Biped | None = None,
                on_step: Callable[[EngineStep], None] | None = None,
                regulator: SpeedRegulator | None = None) -> EngineResult:
    """Walk `steps` steps of the controller's gait in MuJoCo from `initial` (module docstring).

    `plant` is the robot MuJoCo simulates (its own `Biped`; default: a fresh one from the controller's
    URDF and description); `on_step` is called with each step as soon as its hand-over is complete;
    `regulator` chooses each step's ZMP path (`MujocoWalk.run`; its `decisions` say what it chose)."""
    settings = settings or EngineSettings()
    biped = plant or Biped(controller.biped.urdf_path, controller.biped.description)
    mj_plant = MujocoPlant(biped, settings.timestep, settings.contact, settings.integrator)
    return MujocoWalk(mj_plant, controller, settings).run(initial, steps, on_step, regulator)


# ------------------------------------------------------------------------------------------------
# Timing (the benchmark's fair peer)
# ------------------------------------------------------------------------------------------------
#: Walking steps of `mujoco_walk_timing` [-].
TIMING_STEPS = 10


@dataclass(frozen=True)
class MujocoWalkTiming:
    """Cost of the controller walking in MuJoCo (`mujoco_walk_timing`): `us_per_step` wall time per
    MuJoCo time step [µs] (the whole loop: the law, `mj_step`, the contact wrenches, the hand-over,
    the checks, the statistics and the log), `rtf` simulated seconds per wall second, of the median
    of `samples` (each run's wall time [s]); the walk's `status`, `steps` walked, `mujoco_steps`,
    `simulated_time` [s], MuJoCo's `timestep` [s], the `control_rate` [Hz] and MuJoCo's `version`."""

    us_per_step: float
    rtf: float
    status: str
    steps: int
    mujoco_steps: int
    simulated_time: float
    timestep: float
    control_rate: float
    version: str
    samples: tuple[float, ...]


def mujoco_walk_timing(gait: Gait, steps: int = TIMING_STEPS, urdf: str | Path | None = None,
                       settings: EngineSettings | None = None, repeats: int = 1,
                       initial: InitialState | None = None) -> MujocoWalkTiming:
    """Time `steps` steps of `gait` walked in MuJoCo by the package's controller, the median of
    `repeats` runs on one compiled model (the compile is not timed). The walk starts as the
    benchmark's rigid walks do, on the analytic orbit at s = 0 with its ṡ⁺ (or from `initial`)."""
    if not (isinstance(repeats, int) and repeats >= 1):
        raise OptionError(f"must be a positive integer, got {repeats}", option="repeats", value=repeats)
    settings = settings or EngineSettings()
    mujoco = require_mujoco()
    biped = Biped(urdf) if urdf is not None else Biped()
    controller = Controller(Biped(biped.urdf_path, biped.description), gait)
    if initial is None:
        orbit = analyse(biped, gait)
        if not (math.isfinite(orbit.sdot_after_impact) and orbit.sdot_after_impact > 0.0):
            raise GaitError("the gait has no periodic orbit to start the timed walk on", path=gait.source)
        initial = initial_state_on_path(gait, sdot=orbit.sdot_after_impact)
    walk = MujocoWalk(MujocoPlant(biped, settings.timestep, settings.contact, settings.integrator), controller,
                      settings)
    runs = [walk.run(initial, steps) for _ in range(repeats)]
    samples = tuple(r.wall_time for r in runs)
    run = sorted(runs, key=lambda r: r.wall_time)[len(runs) // 2]
    return MujocoWalkTiming(us_per_step=run.wall_time / run.mujoco_steps * 1e6,
                            rtf=run.simulated_time / run.wall_time, status=run.status, steps=len(run.steps),
                            mujoco_steps=run.mujoco_steps, simulated_time=run.simulated_time,
                            timestep=settings.timestep, control_rate=settings.control_rate,
                            version=mujoco.__version__, samples=samples)
