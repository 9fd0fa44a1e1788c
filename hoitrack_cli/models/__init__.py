"""Kinematic models: the generic tree engine, the body40 body, the stick, the hand."""

from .kinematic import KinematicModel, build_model, clamp_to_limits, forward_kinematics, joint_positions, within_limits

__all__ = ["KinematicModel", "build_model", "clamp_to_limits", "forward_kinematics", "joint_positions", "within_limits"]
