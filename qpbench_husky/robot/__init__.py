"""Robot model: parameters, URDF and Pinocchio kinematics (layer: robot)."""

from .kinematics import IKError, Kinematics
from .params import DEFAULT_PARAMS, LEG_NAMES, RobotParams
from .urdf import FOOT_FRAMES, JOINT_NAMES, THRUSTER_FRAMES, default_urdf_path, urdf_text

__all__ = ["DEFAULT_PARAMS", "FOOT_FRAMES", "IKError", "JOINT_NAMES", "Kinematics", "LEG_NAMES",
           "RobotParams", "THRUSTER_FRAMES", "default_urdf_path", "urdf_text"]
