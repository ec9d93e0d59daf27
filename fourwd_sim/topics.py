"""
Every topic and service name of the package, with its message type, defined once.

Names are relative: a node pushed into a namespace (``-r __ns:=/car1``) or a
simulator with ``cars`` puts them under the car's name. No ROS import here,
so the recorder, the bag reader and the analysis use the same table.
"""
from __future__ import annotations

from .errors import InputError

# simulator outputs
ODOM = 'odom'
JOINT_STATES = 'joint_states'
TYRE_STATES = 'tyre_states'
#: absolute: where diagnostic aggregators and rqt listen (one status per node and task,
#: named by :func:`diagnostic_name`)
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
#: absolute, as tf2 listens: odom -> base_link of every car (REP 105)
TF = '/tf'
TF_STATIC = '/tf_static'
#: sensor_msgs/Imu (frame imu_link) and the wheel encoders (sensor_msgs/JointState), when on
IMU = 'imu'
WHEEL_ENCODERS = 'wheel_encoders'
#: nav_msgs/Odometry from encoders and IMU (dead reckoning), frame odom_estimated, no TF
ODOM_ESTIMATED = 'odom/estimated'
ESTIMATED_FRAME = 'odom_estimated'
#: MarkerArray: tyre forces, friction circles, velocity, reference velocity, path
VISUALIZATION = 'visualization'
#: the URDF (std_msgs/String, transient local), as robot_state_publisher publishes it
ROBOT_DESCRIPTION = 'robot_description'
#: geometry_msgs/PoseWithCovarianceStamped (RViz's 2D Pose Estimate): place the car there
INITIAL_POSE = 'initialpose'
# commands the simulator takes
CMD_STEERING = 'cmd/steering'
CMD_TORQUES = 'cmd/wheel_torques'
# driver demands the reference model takes
DRIVER_STEERING = 'driver/steering'
DRIVER_ACCELERATION = 'driver/acceleration'
#: Standard commands the reference model takes: geometry_msgs/TwistStamped (or Twist,
#: cmd_vel_type) and ackermann_msgs/AckermannDriveStamped.
CMD_VEL = 'cmd_vel'
DRIVE = 'drive'
#: Stamped demands of the ``driver`` executable: header.stamp = the time the
#: demand holds from, vector.x = steering (rad), vector.y = acceleration (m/s^2).
DRIVER_INPUT = 'driver/input'
# reference model and controller outputs
REFERENCE = 'reference'
TRACKING_ERROR = 'tracking_error'
#: The simulator's resolved model parameters (std_msgs/String, YAML of the flat
#: keys, transient local: a recorder started later still gets them).
MODEL_PARAMETERS = 'model_parameters'
#: The procedure ``path_driver`` drives (std_msgs/String, JSON of ``fourwd-sim maneuver``'s
#: options and plan, transient local): ``fourwd-sim analyze`` takes a maneuver bag by it.
MANEUVER = 'maneuver'

#: The simulator's reset of one car (std_srvs/Trigger).
RESET = 'reset'
#: Private reset of the reference model and the controller (``~/reset``); the
#: simulator calls these, under its car's name, when its car is reset.
NODE_RESET = '~/reset'
LOOP_RESET_SERVICES = ('reference_model/reset', 'controller/reset')
#: The reference model's reset to standstill (``~/reset_at_rest``): the simulator calls it
#: (with the controller's reset) when the car is placed at a pose at rest (initialpose).
NODE_RESET_AT_REST = '~/reset_at_rest'
LOOP_RESET_AT_REST_SERVICES = ('reference_model/reset_at_rest', 'controller/reset')

#: Default frames (REP 105): the simulator's odom_frame_id, base_frame_id, map_frame_id.
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
MAP_FRAME = 'map'

#: Message type of every topic the recorder records by default.
TOPIC_TYPES = {
    ODOM: 'nav_msgs/msg/Odometry',
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    TYRE_STATES: 'std_msgs/msg/Float64MultiArray',
    REFERENCE: 'geometry_msgs/msg/TwistStamped',
    TRACKING_ERROR: 'geometry_msgs/msg/Vector3Stamped',
    CMD_STEERING: 'std_msgs/msg/Float64',
    CMD_TORQUES: 'std_msgs/msg/Float64MultiArray',
    DRIVER_STEERING: 'std_msgs/msg/Float64',
    DRIVER_ACCELERATION: 'std_msgs/msg/Float64',
    DRIVER_INPUT: 'geometry_msgs/msg/Vector3Stamped',
    MODEL_PARAMETERS: 'std_msgs/msg/String',
    MANEUVER: 'std_msgs/msg/String',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    CMD_VEL: 'geometry_msgs/msg/TwistStamped',
    DRIVE: 'ackermann_msgs/msg/AckermannDriveStamped',
    TF: 'tf2_msgs/msg/TFMessage',
    TF_STATIC: 'tf2_msgs/msg/TFMessage',
    ROBOT_DESCRIPTION: 'std_msgs/msg/String',
    VISUALIZATION: 'visualization_msgs/msg/MarkerArray',
    IMU: 'sensor_msgs/msg/Imu',
    WHEEL_ENCODERS: 'sensor_msgs/msg/JointState',
    ODOM_ESTIMATED: 'nav_msgs/msg/Odometry',
}


#: Topics published transient local (latched): recorded with that durability.
LATCHED_TOPICS = frozenset((MODEL_PARAMETERS, MANEUVER, TF_STATIC, ROBOT_DESCRIPTION))


def car_name(car: str, name: str) -> str:
    """Return a relative topic, service or frame name under a car (``''``: as it is)."""
    return f'{car}/{name}' if car else name


def diagnostic_name(node_fqn: str, task: str) -> str:
    """
    Return the ``DiagnosticStatus.name`` of a node's task, e.g. ``'car1/simulator: simulation'``.

    diagnostic_updater's ``'<node>: <task>'``, with the node's namespace: the statuses of
    two cars share ``/diagnostics`` and must not be taken for one another.
    """
    return f"{node_fqn.lstrip('/')}: {task}"


def check_frame_prefix(prefix: str) -> None:
    """Refuse a frame prefix that does not end with '/' (empty: the namespace's)."""
    if prefix and not prefix.endswith('/'):
        raise InputError(f'frame_prefix: {prefix!r} must end with "/" (e.g. car1/)')


def default_frame_prefix(namespace: str) -> str:
    """Return the frame prefix of a car in ``namespace``: 'car1/' in /car1, '' at the root."""
    ns = namespace.strip('/')
    return f'{ns}/' if ns else ''
