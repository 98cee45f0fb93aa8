"""The method, without ROS or PyBullet: robot model, IK step, hand references, the controller.

Section numbers (§3 … §8) are those of the technical note the package implements (see
docs/method.md).
"""
from trajectory_ik.core.collision.avoidance import CollisionAvoidance
from trajectory_ik.core.collision.build import AvoidanceBuild
from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.collision.obstacles import ObstacleSet
from trajectory_ik.core.collision.settings import CollisionSettings
from trajectory_ik.core.command_rate import CommandRate
from trajectory_ik.core.controller_settings import ControllerSettings
from trajectory_ik.core.declarations import Declaration
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.description import KinematicTree
from trajectory_ik.core.differential_ik import DampingMode
from trajectory_ik.core.differential_ik import IKSettings
from trajectory_ik.core.differential_ik import IKStep
from trajectory_ik.core.differential_ik import solve_step
from trajectory_ik.core.differential_ik import step_toward
from trajectory_ik.core.differential_ik import StepToward
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.errors import ObstacleError
from trajectory_ik.core.errors import ParameterError
from trajectory_ik.core.errors import RecordingError
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.core.loop_compensation import LoopCompensation
from trajectory_ik.core.loop_response import LoopResponse
from trajectory_ik.core.loop_response import ResponseEstimate
from trajectory_ik.core.references.hand_reference import HandReference
from trajectory_ik.core.references.hand_reference import Waypoints
from trajectory_ik.core.references.streamed import PoseTargetFollower
from trajectory_ik.core.references.streamed import TwistJog
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.references.trajectory import HandTrajectory
from trajectory_ik.core.robot_model import JointLimits
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.tick_result import TickResult
from trajectory_ik.core.tracking_controller import TrackingController

__all__ = [
    'AvoidanceBuild', 'CollisionAvoidance', 'CollisionSettings', 'CommandRate',
    'ControllerSettings', 'LoopCompensation', 'LoopResponse', 'ResponseEstimate',
    'DampingMode', 'Declaration', 'HandReference', 'HandState', 'HandTrajectory', 'IKSettings',
    'IKStep', 'JointLimits', 'KinematicTree', 'MeshError', 'Obstacle', 'ObstacleError',
    'ObstacleSet', 'ParameterError', 'PoseTargetFollower', 'RecordingError', 'RobotModel',
    'RobotModelError', 'SimulationError', 'StepToward', 'TickResult', 'TrackingController',
    'TrajectoryError', 'TrajectoryIKError', 'TwistJog', 'Waypoints', 'setting', 'solve_step',
    'step_toward',
]
