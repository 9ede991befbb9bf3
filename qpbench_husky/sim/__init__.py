"""PyBullet simulation of the robot (layer: sim)."""

from .world import BEAM_HEIGHT_M, BEAM_WIDTH_M, Push, RobotState, World, WorldConfig

__all__ = ["BEAM_HEIGHT_M", "BEAM_WIDTH_M", "Push", "RobotState", "World", "WorldConfig"]
