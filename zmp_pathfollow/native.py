"""The native route: the closed loop's hot path in C++ (`_stepper`, built from `_stepper.cpp`).

The simulator's default route integrates in the native coordinates of the stance models re-rooted at
the stance sole (`model.StanceModel`):

    x = (q9, v9, s, ṡ) = (0, 0, 0, y, 0, 0, 0, ẏ, s, ṡ)     (20 values, y = S q, the root at rest)

so that x[:9] and x[9:18] are Pinocchio configurations as they are. The extension runs, per grid
sample, one Pinocchio `crba` and one `nonLinearEffects` on the stance sole's floating model, and from
them the controller (eqs. 17-29), the plant's ÿ = M_y⁻¹ (τ_y - h_y), the ground wrench
λ = M_f[:3, 3:] ÿ + h_f[:3] and the swing sole (`updateFramePlacement` on crba's kinematics); then
the RK4 step, with the law at every stage (continuous) or held (sampled data). A plant that shares
the controller's model takes, under the continuous law with τ neither clipped nor joined by a
force, the law's commanded ÿ (M_y⁻¹ (τ_y - h_y) for τ_y = M_y ÿ + h_y, `Stepper.exact_cancellation`)
and otherwise solves by Eigen's Cholesky; a plant of other dynamics runs `aba` on its welded model.
`Stepper.advance` is one grid sample and its step; `Loop.run` (`new_loop`) runs them one after the
other with the simulator's per-sample work (statistics, checks, log rows, measurements, the
touchdown's location) until a sample that the Python loop must handle, without the GIL
(`simulate.simulate_many` runs walks on threads).
The touchdown's flat-foot impact has its own call, `flat_impact` (`impact.native_impact`): the Python
route's configuration, sole kinematics, velocity map and Pinocchio's impulseDynamics on copies of the
biped's floating and fixed models (`impact_solver`); and so has the rotation phase's, the stance foot on
its toe edge, `toe_impact` (`impact.native_toe_impact`).

Every dynamic quantity is Pinocchio's own: the extension compiles Pinocchio's algorithms from its
headers and runs them on copies of the Python models (`model_spec` → `_stepper.Model`), so nothing
ties it to the binary of the installed `pin`. `tests/test_fastpath.py` checks the copies, each output
and whole walks against the numpy reference route to round-off.

The extension is optional: a package installed without a C++ compiler has no `_stepper`, and then
`AVAILABLE` is False and `simulate` takes the reference route (`simulate.resolve_route`).
This layer knows models, gaits and numbers, not the controller object: `controller.NativeLaw` builds
its law here (`law`), and `stepper` takes the laws.
"""
from __future__ import annotations

import math
import os
import pickle
import weakref
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .description import SIDES
from .errors import DependencyError, GaitError, ModelError
from .gait import Gait
from .model import Biped, StanceModel

#: Environment variable that, set to "0", makes the package ignore a built extension (the reference
#: route only, as on a machine without a C++ compiler: how the tests check that case).
DISABLE_ENV = "ZMP_PATHFOLLOW_NATIVE"

try:
    if os.environ.get(DISABLE_ENV) == "0":
        raise ImportError(f"disabled by {DISABLE_ENV}=0")
    from . import _stepper
    _UNAVAILABLE = ""
except ImportError as exc:  # not built (no C++ compiler, or its compile failed): the extension is optional
    _stepper = None
    _UNAVAILABLE = str(exc)

#: Whether the C++ extension is built: the native route needs it, the reference route does not.
AVAILABLE = _stepper is not None
#: Size of the native state (q9, v9, s, ṡ).
STATE_SIZE = 20
#: columns of a native log row (`_stepper.Loop`; `simulate.LogRecorder`)
LOG_WIDTH = 38
#: Offsets of y, ẏ, s, ṡ in the native state.
Y0, DY0, S_IDX, DS_IDX = 3, 12, 18, 19
#: `Stepper` modes: the law at every RK4 stage; (τ, s̈) held; the law at the sample, then held.
CONTINUOUS, HOLD, CONTROL_AND_HOLD = 0, 1, 2


class _NeverRaised(ArithmeticError):
    """Stands for `_stepper.Singular` when the extension is absent (nothing can raise it then)."""


#: Raised by the extension's law when eq. 28's denominator vanishes (`Law.last_den`, `last_scale`).
Singular = _stepper.Singular if AVAILABLE else _NeverRaised


def require() -> None:
    """Raise `DependencyError` (one line) when the extension is not built."""
    if not AVAILABLE:
        raise DependencyError(f"the native route needs the C++ extension zmp_pathfollow._stepper, which is not "
                              f"available ({_UNAVAILABLE}); reinstall with a C++17 compiler (pip install -v shows "
                              f"why a build left it out), or simulate on route='reference'",
                              dependency="zmp_pathfollow._stepper")


_AXES = {"JointModelRX": "RX", "JointModelRY": "RY", "JointModelRZ": "RZ",
         "JointModelPX": "PX", "JointModelPY": "PY", "JointModelPZ": "PZ"}


def _joint_kind(joint: pin.JointModel, name: str) -> str:
    short = joint.shortname()
    if short == "JointModelComposite":
        return "+".join(_joint_kind(j, name) for j in joint.extract().joints)
    try:
        return _AXES[short]
    except KeyError:
        raise ModelError(f"joint '{name}' is a {short}: the native route takes axis-aligned revolute and "
                         f"prismatic joints and composites of them", element=name) from None


def model_spec(model: pin.Model) -> tuple[list, list, np.ndarray, np.ndarray]:
    """(joints, frames, armature, gravity) describing `model` for `_stepper.Model`: per joint its type,
    parent, placement and inertia; per frame after the universe its name, type, parent joint and
    placement; everything `crba`, `nonLinearEffects`, `aba` and the frame placements read."""
    joints = []
    for i in range(1, model.njoints):
        place, inertia = model.jointPlacements[i], model.inertias[i]
        joints.append((_joint_kind(model.joints[i], model.names[i]), int(model.parents[i]),
                       np.array(place.rotation), np.array(place.translation), float(inertia.mass),
                       np.array(inertia.lever), np.array(inertia.inertia)))
    frames = [(f.name, int(f.type), int(f.parentJoint), np.array(f.placement.rotation),
               np.array(f.placement.translation)) for f in list(model.frames)[1:]]
    return joints, frames, np.array(model.armature, dtype=float), np.array(model.gravity.vector)


#: per Pinocchio model, read once (a run builds its extension objects from the same models every
#: time): its `model_spec` as bytes, and its extension copy. A model is not changed in place after it
#: is built (`model.Biped` builds new models for new parameters).
_SPEC_BYTES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_NATIVE_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def native_model(model: pin.Model) -> "_stepper.Model":
    """The extension's copy of `model` (same joints, placements, inertias, frames, armature, gravity),
    made once per model; the extension's objects copy it in, so one serves every run."""
    require()
    copy = _NATIVE_MODELS.get(model)
    if copy is None:
        try:
            copy = _NATIVE_MODELS[model] = _stepper.Model(*model_spec(model))
        except _stepper.ModelError as exc:
            raise ModelError(f"model '{model.name}': {exc}", element=model.name) from None
    return copy


def _spec_bytes(model: pin.Model) -> bytes:
    key = _SPEC_BYTES.get(model)
    if key is None:
        key = _SPEC_BYTES[model] = pickle.dumps(model_spec(model), protocol=pickle.HIGHEST_PROTOCOL)
    return key


def same_dynamics(a: pin.Model, b: pin.Model) -> bool:
    """Whether two models have identical joints, placements, inertias, frames and gravity, bit for bit
    (their `model_spec`s' bytes): then every Pinocchio algorithm returns the same numbers on both, so
    one evaluation serves both."""
    return a is b or _spec_bytes(a) == _spec_bytes(b)


#: per floating model (`Biped.model`), by id: a weak reference to it (whose callback drops the entry when
#: the model dies, so an id is never met again by a stale entry), a weak reference to the fixed model and
#: the description the extension's impact was made from, and that impact (`impact_solver`). Not a
#: WeakKeyDictionary: its lookups compare models with `pin.Model.__eq__`, a whole-model comparison
#: (0.9 of its 1.1 us); this one costs 0.2 us.
_IMPACTS: dict[int, tuple] = {}
_SIDE_INDEX = {side: i for i, side in enumerate(SIDES)}


def impact_solver(biped: Biped) -> "_stepper.Impact":
    """The extension's flat-foot impact (`_stepper.Impact`) on copies of `biped`'s floating and fixed models
    (`native_model`), with its sole frames, role-ordered joint indices and sole extent. Made once per
    floating model (the entry dies with the model, so a biped of other parameters, whose models are new
    objects, never meets a stale copy), and again if the biped's fixed model or description is not the one
    it was made from."""
    model = biped.model
    entry = _IMPACTS.get(id(model))
    if (entry is not None and entry[0]() is model and entry[1]() is biped.fixed_model
            and entry[2] is biped.description):
        return entry[3]
    require()
    fixed, desc = biped.fixed_model, biped.description
    solver = _stepper.Impact(native_model(model), native_model(fixed),
                             [biped.sole_frame_id(side) for side in SIDES],
                             [int(biped.fixed_sole_frame_id(side)) for side in SIDES],
                             [biped.fixed_joint_indices(side).tolist() for side in SIDES],
                             [biped.joint_indices(side).tolist() for side in SIDES],
                             float(desc.heel_x), float(desc.toe_x))
    key = id(model)
    _IMPACTS[key] = (weakref.ref(model, lambda _, key=key: _IMPACTS.pop(key, None)), weakref.ref(fixed), desc,
                     solver)
    return solver


def flat_impact(biped: Biped, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float, gait: Gait | None) -> tuple:
    """The swing sole of stance `side` landing flat at (q, q̇) (role order), the stance sole at (stance_x, 0),
    in one call of the extension (`impact_solver`; without the GIL): (q_f, v_f_before, v_f_after,
    landing_pose, landing_velocity, impulse, q, dq, stance_x, normal_impulse, friction_ratio, impulse_cop,
    lift_velocity, kinetic_energy_before, kinetic_energy_after, sdot) as `impact.impact` computes them
    (`impact.native_impact` makes its `ImpactResult` of them); sdot is eq. 32's ṡ⁺ for `gait`, None without."""
    return impact_solver(biped).solve(_SIDE_INDEX[side], q, dq, stance_x,
                                      None if gait is None else gait.derivative_stack)


def toe_impact(biped: Biped, side: str, theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray, stance_x: float,
               gait: Gait | None) -> tuple:
    """`flat_impact`'s tuple for the impact with the `side` foot on its toe edge, pitched θ [rad] (heel up)
    and turning at θ̇ [rad/s], the edge at (stance_x + toe_x, 0), as `impact.toe_impact` computes it
    (q_f = `Biped.toe_configuration`, q̇_f⁻ = `Biped.toe_velocity_map` (θ̇, q̇)), in one call of the
    extension (`impact_solver`; without the GIL)."""
    return impact_solver(biped).solve_toe(_SIDE_INDEX[side], theta, q, dtheta, dq, stance_x,
                                          None if gait is None else gait.derivative_stack)


def native_state(q: np.ndarray, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
    """The native state of role-ordered (q, q̇) and (s, ṡ)."""
    x = np.zeros(STATE_SIZE)
    x[Y0:Y0 + 6] = StanceModel.to_native(q)
    x[DY0:DY0 + 6] = StanceModel.to_native(dq)
    x[S_IDX], x[DS_IDX] = s, ds
    return x


def path_stack(gait: Gait) -> np.ndarray:
    """Rows of y_d = S q_d, y_d' = S q_d', y_d'' = S q_d'' (18 x (d+1), highest power first).

    `Gait.derivative_stack` in the native joint order and signs: S (`StanceModel.to_native`) applied
    once to the coefficients instead of at every evaluation.
    """
    blocks = gait.derivative_stack.reshape(3, 6, -1)
    native = StanceModel.to_native(blocks.transpose(0, 2, 1)).transpose(0, 2, 1)
    return np.ascontiguousarray(native.reshape(18, -1))


def law(model: pin.Model, gait: Gait, nu: float, epsilon: float, singular_tol: float,
        clock: bool = False) -> "_stepper.Law":
    """The extension's eqs. 17-29 on its copy of a stance `model`, for `gait` and the feedback gains;
    `clock`: s̈ of eq. 28 on the path's state (`controller.TimeTracking`) instead of the actual one.
    For a rotation gait, the flat phase's law: l_d(s) stops at the toe from s_r on (`Gait.zmp`), where
    the simulator hands over to `rotation_law`."""
    require()
    s_max = gait.foot_rotation.start if gait.foot_rotation is not None else math.inf
    return _stepper.Law(native_model(model), path_stack(gait), gait.zmp_start, gait.zmp_slope, nu, epsilon,
                        singular_tol, clock, s_max)


def rotation_law(model: pin.Model, gait: Gait, nu: float, epsilon: float, singular_tol: float
                 ) -> "_stepper.RotationLaw":
    """The extension's rotation-phase law (`Controller.compute_rotation`) on its copy of a `ToeModel`'s
    floating `model`, for a gait with `foot_rotation`."""
    require()
    rotation = gait.foot_rotation
    if rotation is None:
        raise GaitError("the gait has no foot-rotation phase", path=gait.source, key="foot_rotation")
    pitch = np.array(rotation.coefficients + (0.0, 0.0))  # the sigma^1 and sigma^0 terms are zero
    return _stepper.RotationLaw(native_model(model), path_stack(gait), pitch, rotation.start, nu, epsilon,
                                singular_tol)


def rotation_state(theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray, s: float, ds: float) -> np.ndarray:
    """The native state of the rotation phase: `native_state` with the foot's pitch and rate in the
    root's pitch slots (2 and 11)."""
    x = native_state(q, dq, s, ds)
    x[2], x[11] = theta, dtheta
    return x


def rotation_stepper(laws: Sequence["_stepper.RotationLaw | _stepper.Law"], plant: Biped,
                     law_models: Sequence[pin.Model], share: bool = True
                     ) -> "_stepper.RotationStepper | _stepper.EarlyRotationStepper":
    """The extension's closed loop of the plant on its toe models (`Biped.toe_model`) under `laws` (one
    per stance side, `SIDES` order): the rotation phase's `RotationLaw`s, whose terms an identical plant
    takes (`law_models`, `share`, as `stepper`), or the flat phase's `Law`s (`EarlyRotationStepper`: the
    foot turned before s_r), whose flat-foot terms it never takes."""
    require()
    early = isinstance(laws[0], _stepper.Law)
    plants = []
    shared = share and not early
    for side, law_model in zip(SIDES, law_models, strict=True):
        toe = plant.toe_model(side)
        shared = shared and same_dynamics(toe.model, law_model)
        plants += [native_model(toe.model), toe.swing_sole_id, toe.torso_com_id, toe.base_frame_id]
    kind = _stepper.EarlyRotationStepper if early else _stepper.RotationStepper
    return kind(*laws, *plants, shared, plant.description.toe_x)


def new_loop() -> "_stepper.Loop":
    """The extension's single-support loop (`_stepper.Loop`, configured by `simulate.Run.native_loop`):
    grid samples and RK4 steps with `simulate.Run.single_support`'s statistics, checks, log rows and
    arming, in C++ without the GIL, until a sample that the Python loop must handle."""
    require()
    loop = _stepper.Loop()
    loop.set_roles([int(i) for i in StanceModel.ORDER], [float(v) for v in StanceModel.SIGN])
    return loop


def stepper(laws: Sequence["_stepper.Law"], plant: Biped, law_models: Sequence[pin.Model],
            share: bool = True) -> "_stepper.Stepper":
    """The extension's closed loop of the `laws` (one per stance side, `SIDES` order) on `plant`.

    The plant's ÿ comes from the laws' own crba and nonLinearEffects when each of the plant's stance
    models is identical to the model its side's law was built on (`law_models`; `same_dynamics`: the
    numbers are the same) and `share`, and from the plant's own models otherwise (`share=False` forces
    that route, for tests).
    """
    require()
    plants = []
    shared = share
    for side, law_model in zip(SIDES, law_models, strict=True):
        st = plant.stance_model(side)
        shared = shared and same_dynamics(st.model, law_model)
        plants += [native_model(st.model), native_model(st.welded), st.swing_sole_id, st.welded_swing_sole_id,
                   st.torso_com_id, st.base_frame_id]
    return _stepper.Stepper(*laws, *plants, shared)
