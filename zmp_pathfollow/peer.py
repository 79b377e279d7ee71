"""MuJoCo as the peer a user would pick instead: the same URDF, stepped at 1 kHz under a joint PD loop.

MuJoCo (the optional `bench` extra) loads the package's URDF as it is, with a planar root (slide x,
slide z, hinge y) added to the torso, a ground plane, and the feet's collision boxes. A PD controller
in Python follows the same joint motion as the walking simulation, q_d(s(t)) with s advancing at the
gait's analytic rate and the legs swapping roles every step, so that the cost compared is that of a
user's loop: control law + `mj_step`, per simulated second. A joint PD loop does not balance the
biped: the robot falls within the first steps (`PeerTiming.fell`) and goes on with 2 to 6 foot
contacts; what is compared is the cost of the loop, not the walk.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .description import RobotDescription, other_side
from .errors import OptionError
from .gait import Gait
from .model import Biped
from .simulate import DEFAULT_DT

#: PD gains of the peer's joint loop [N·m/rad, N·m·s/rad].
PEER_KP = 200.0
PEER_KD = 5.0
_MUJOCO_COMPILER = ('<mujoco><compiler discardvisual="false" fusestatic="false" angle="radian"/>'
                    '</mujoco>')


@dataclass(frozen=True)
class PeerTiming:
    """Cost of the MuJoCo PD loop: wall time per step [µs], steps, simulated time [s], integrator;
    the torso's height at the start and the end [m] and whether it fell below half its start height."""

    us_per_step: float
    steps: int
    simulated_time: float
    integrator: str
    version: str
    start_height: float
    final_height: float

    @property
    def fell(self) -> bool:
        """Whether the torso ended below half its starting height."""
        return self.final_height < 0.5 * self.start_height


def require_mujoco():
    """The `mujoco` module; `OptionError` naming the `bench` extra if it is not installed."""
    try:
        import mujoco
    except ImportError:
        raise OptionError("the MuJoCo peer needs the 'mujoco' package: pip install zmp_pathfollow[bench]",
                          option="peer") from None
    return mujoco


def mujoco_model(urdf: str | Path, dt: float, integrator: str = "RK4"):
    """Compile the URDF in MuJoCo with a planar root joint on the torso and a ground plane."""
    mujoco = require_mujoco()

    text = Path(urdf).read_text()
    # MuJoCo reads its compiler options from a <mujoco> element inside <robot>
    end = text.index(">", text.index("<robot")) + 1
    text = text[:end] + "\n  " + _MUJOCO_COMPILER + text[end:]
    spec = mujoco.MjSpec.from_string(text)
    torso = spec.worldbody.first_body()
    torso.add_joint(name="root_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    torso.add_joint(name="root_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    torso.add_joint(name="root_pitch", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1])
    spec.option.timestep = dt
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    return spec.compile()


def mujoco_pd_walk(gait: Gait, step_duration: float, urdf: str | Path | None = None,
                   description: RobotDescription | None = None, steps: int = 10, dt: float = DEFAULT_DT,
                   integrator: str = "RK4") -> PeerTiming:
    """Time MuJoCo stepping the biped at 1/dt Hz under a PD loop that follows the gait's joint path."""
    mujoco = require_mujoco()

    biped = Biped(urdf, description) if urdf is not None else Biped(description=description)
    model = mujoco_model(biped.urdf_path, dt, integrator)
    data = mujoco.MjData(model)
    # MuJoCo qpos/qvel addresses of each side's joints, in role order for that stance side
    desc = biped.description
    adr = {}
    for side in ("left", "right"):
        names = desc.joints(side) + desc.joints(other_side(side))
        adr[side] = np.array([model.joint(n).qposadr[0] for n in names])
    vadr = {side: np.array([model.jnt_dofadr[model.joint(n).id] for n in desc.joints(side) +
                            desc.joints(other_side(side))]) for side in ("left", "right")}
    q0, dq0, _ = gait.path(0.0)
    q_f = biped.configuration("left", q0)
    data.qpos[:3] = q_f[:3]
    data.qpos[adr["left"]] = q0
    mujoco.mj_forward(model, data)
    start_height = float(data.qpos[1])
    rate = 1.0 / step_duration  # ds/dt on average
    n = int(round(steps * step_duration / dt))
    t0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        step = int(t * rate)
        side = "left" if step % 2 == 0 else "right"
        qd, dqd, _ = gait.path(t * rate - step)
        a, va = adr[side], vadr[side]
        data.qfrc_applied[va] = PEER_KP * (qd - data.qpos[a]) + PEER_KD * (dqd * rate - data.qvel[va])
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    return PeerTiming(us_per_step=wall / n * 1e6, steps=n, simulated_time=n * dt, integrator=integrator,
                      version=mujoco.__version__, start_height=start_height, final_height=float(data.qpos[1]))
