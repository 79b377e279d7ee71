"""zmp_pathfollow: ZMP path-following control of a planar biped with feet, on Pinocchio."""
from .analysis import OrbitAnalysis, analyse
from .controller import Controller, ControllerParams
from .description import DEFAULT_URDF, ROLES, SIDES, RobotDescription
from .errors import ControlError, GaitError, ModelError, OptionError, ZmpPathfollowError
from .gait import DEFAULT_GAIT, Gait, load_gait, save_gait
from .impact import ImpactResult, impact
from .model import Biped, swap_roles
from .simulate import InitialState, SimulationResult, initial_state_on_path, simulate

__all__ = [
    "DEFAULT_GAIT", "DEFAULT_URDF", "ROLES", "SIDES", "Biped", "ControlError", "Controller",
    "ControllerParams", "Gait", "GaitError", "ImpactResult", "InitialState", "ModelError", "OptionError",
    "OrbitAnalysis", "RobotDescription", "SimulationResult", "ZmpPathfollowError", "analyse", "impact",
    "initial_state_on_path", "load_gait", "save_gait", "simulate", "swap_roles",
]
