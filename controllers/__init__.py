"""Arm kinematics and motion for hsim: mink IK, ruckig trajectories, computed-torque
tracking, gripper, pick / place primitives, over the robot's own sensors and
actuators (:class:`RobotIO`).

Knows nothing of cameras, networks or logging; targets come from the caller in
world coordinates. Own exceptions under :class:`ControllerError`.
"""

from controllers.errors import (
    ControllerError,
    GraspFailed,
    InvalidConfig,
    InvalidTarget,
    SimulationDiverged,
    TargetUnreachable,
    TrackingAborted,
)
from controllers.gripper import GraspCheckConfig, GraspState, check_grasp
from controllers.ik import IKConfig, IKResult, IKSolver, Workspace
from controllers.impedance import (
    CartesianImpedance,
    ImpedanceConfig,
    ImpedanceOutcome,
    ImpedanceResult,
    LimitAction,
    WristSensorMissing,
    WristWrench,
    hand_over_to_tracker,
)
from controllers.primitives import GraspRecord, MotionPrimitives, PrimitiveConfig, PrimitiveResult
from controllers.robot import BoundRobot, RobotConfig, bind
from controllers.sensors import RobotIO, StepHook, TruthUnavailable
from controllers.tracking import Tracker, TrackingConfig, TrackingResult
from controllers.trajectory import (
    PANDA_QD_MAX_RAD_S,
    PANDA_QDD_MAX_RAD_S2,
    PANDA_QDDD_MAX_RAD_S3,
    JointTrajectory,
    TrajectoryConfig,
    plan,
    plan_chain,
)

__all__ = [
    "BoundRobot", "ControllerError", "GraspCheckConfig", "GraspFailed", "GraspRecord", "GraspState", "IKConfig",
    "IKResult", "MotionPrimitives", "PrimitiveConfig", "PrimitiveResult",
    "IKSolver", "InvalidConfig", "InvalidTarget", "Workspace", "JointTrajectory", "PANDA_QDDD_MAX_RAD_S3", "PANDA_QDD_MAX_RAD_S2",
    "PANDA_QD_MAX_RAD_S", "RobotConfig", "RobotIO", "TruthUnavailable", "SimulationDiverged", "StepHook", "TargetUnreachable", "Tracker",
    "TrackingAborted", "TrackingConfig", "TrackingResult", "TrajectoryConfig", "bind", "check_grasp",
    "plan", "plan_chain",
    "CartesianImpedance", "ImpedanceConfig", "ImpedanceOutcome", "ImpedanceResult", "LimitAction", "WristSensorMissing",
    "WristWrench", "hand_over_to_tracker",
]
