"""Arm descriptions, the robot registry, the arm's kinematics (Pinocchio), drivers and the safety layer."""

from robots.kinematics import pinocchio_model
from robots.spec import RobotSpec, load, names
from robots.trajectory import JointState, JointTrajectory

__all__ = ["JointState", "JointTrajectory", "RobotSpec", "load", "names", "pinocchio_model"]
