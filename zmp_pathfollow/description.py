"""Robot description: which URDF joints and frames make a sagittal biped, and its foot extents.

The controller only ever sees roles (stance/swing x hip/knee/ankle); this description maps them to the
URDF's names so another sagittal biped with flat feet can be plugged in without touching the
controller.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

SIDES: tuple[str, str] = ("left", "right")
ROLES: tuple[str, ...] = (
    "stance_hip", "stance_knee", "stance_ankle", "swing_hip", "swing_knee", "swing_ankle",
)
N_JOINTS = 6

_REPOSITORY_URDF = Path(__file__).resolve().parents[1] / "models" / "biped_planar.urdf"
#: The project's own model (the robot of the seed paper's Table I): the repository's top-level file
#: (an editable install, as the README says), or the copy a built package carries (setup.py).
DEFAULT_URDF = (_REPOSITORY_URDF if _REPOSITORY_URDF.is_file()
                else Path(__file__).resolve().parent / "data" / "biped_planar.urdf")


def other_side(side: str) -> str:
    """The leg that is not `side`."""
    return "right" if side == "left" else "left"


@dataclass(frozen=True)
class RobotDescription:
    """Names of a sagittal biped's joints and sole frames, and the sole's extent.

    `heel_x` and `toe_x` [m] are the heel and toe positions along the sole frame's x axis (the sole
    frame sits on the sole, directly below the ankle); the ZMP must stay in [heel_x, toe_x].
    """

    left_joints: tuple[str, str, str] = ("left_hip", "left_knee", "left_ankle")
    right_joints: tuple[str, str, str] = ("right_hip", "right_knee", "right_ankle")
    left_sole: str = "left_sole"
    right_sole: str = "right_sole"
    heel_x: float = -0.06
    toe_x: float = 0.20

    def joints(self, side: str) -> tuple[str, str, str]:
        """Hip, knee and ankle joint names of one leg."""
        return self.left_joints if side == "left" else self.right_joints

    def sole(self, side: str) -> str:
        """Sole frame name of one leg."""
        return self.left_sole if side == "left" else self.right_sole

    @property
    def foot_length(self) -> float:
        """Heel-to-toe length of the sole [m]."""
        return self.toe_x - self.heel_x
