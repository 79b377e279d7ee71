"""zmp_pathfollow: ZMP path-following control of a planar biped with feet, on Pinocchio."""
from .analysis import OrbitAnalysis, analyse
from .controller import Controller, ControllerParams, TimeTracking
from .description import DEFAULT_URDF, ROLES, SIDES, RobotDescription
from .errors import ControlError, DependencyError, GaitError, ModelError, OptionError, ZmpPathfollowError
from .gait import DEFAULT_GAIT, Gait, load_gait, save_gait
from .model import Biped, swap_roles

# `simulate` and `impact` stay module names here (`zmp_pathfollow.simulate.simulate`): exporting the
# functions would shadow the submodules of the same name.
from .simulate import InitialState, SimulationResult, SimulationSettings, initial_state_on_path

__all__ = [
    "DEFAULT_GAIT", "DEFAULT_URDF", "ROLES", "SIDES", "Biped", "ControlError", "Controller",
    "ControllerParams", "DependencyError", "Gait", "GaitError", "InitialState", "ModelError", "OptionError",
    "OrbitAnalysis", "RobotDescription", "SimulationResult", "SimulationSettings", "TimeTracking",
    "ZmpPathfollowError", "analyse",
    "initial_state_on_path", "load_gait", "save_gait", "swap_roles",
]
