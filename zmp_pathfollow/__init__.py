"""zmp_pathfollow: ZMP path-following control of a planar biped with feet, on Pinocchio."""
from .description import DEFAULT_URDF, ROLES, SIDES, RobotDescription
from .errors import ControlError, GaitError, ModelError, ZmpPathfollowError
from .gait import DEFAULT_GAIT, Gait, load_gait, save_gait
from .model import Biped, swap_roles

__all__ = [
    "DEFAULT_GAIT", "DEFAULT_URDF", "ROLES", "SIDES", "Biped", "ControlError", "Gait", "GaitError",
    "ModelError", "RobotDescription", "ZmpPathfollowError", "load_gait", "save_gait", "swap_roles",
]
