"""
Which node reads which parameter: the nodes' own settings and the full key set.

Model keys (``vehicle.*``, ``tyre.*``, ``reference.*``) come from
:mod:`fourwd_sim.params.groups`, the controller's gains (``controller.*``) from
:mod:`fourwd_sim.core.control.tracking`; the settings below belong to the nodes. A
key shared by two nodes is one :class:`~fourwd_sim.params.schema.Spec` object:
same name, same meaning, type and range everywhere.
"""
from __future__ import annotations

from .controller_gains import CONTROLLER_SPECS
from .flat_keys import did_you_mean
from .groups import MODEL_SPECS
from .schema import BOOL, by_key, DOUBLE, DOUBLE_ARRAY, INTEGER, Spec, STRING, STRING_ARRAY
from .. import topics
from ..errors import ParameterError

PUBLISH_RATE = Spec('publish_rate_hz', INTEGER, 100, 'Hz',
                    'rate of the state outputs (simulator: odom, joint_states, tyre_states; '
                    'reference_model: reference; driver: inputs on wall time); the simulator '
                    'needs it to divide physics_rate_hz', low=1, high=1000, read_only=True)
INITIAL_SPEED = Spec('initial_speed', DOUBLE, 0.0, 'm/s',
                     'speed along +x at start and after reset (simulator: the car; '
                     'reference_model: v_r; fourwd-sim simulate unless the scenario gives one)',
                     low=0.0, high=30.0)

#: One key in the simulator, closed_loop and the state publisher: the same prefix.
FRAME_PREFIX = Spec(
    'frame_prefix', STRING, '', '', "prefix of every frame the node publishes (e.g. 'car1/': "
    "car1/odom, car1/base_link, car1/imu_link, the URDF links), as robot_state_publisher's "
    "frame_prefix; empty: the node's namespace and '/' (nothing at the root), so that two "
    "namespaced cars share no frame but map; with cars each car's name follows it",
    read_only=True)

SIMULATOR_SPECS = (
    Spec('physics_rate_hz', INTEGER, 1000, 'Hz', 'fixed integration rate', low=10, high=20000,
         read_only=True),
    PUBLISH_RATE,
    Spec('command_timeout_s', DOUBLE, 0.5, 's',
         'zero torque when no valid torque command arrived for this long', low=1e-3,
         high=3600.0),
    INITIAL_SPEED,
    Spec('publish_clock', BOOL, False, '',
         'sim-time mode: the simulator is the clock, publishes /clock and runs at '
         'real_time_factor (it refuses to start when another node publishes /clock)',
         read_only=True),
    Spec('real_time_factor', DOUBLE, 1.0, '1',
         'sim-time speed (publish_clock true; wall-clock mode runs at 1); 0 = lockstep: '
         'each step waits until every command source has answered the last state',
         low=0.0, high=1000.0),
    Spec('end_time_s', DOUBLE, 0.0, 's',
         'sim time: simulated time stops here (the loop holds, a batch run ends at an exact '
         'time); 0 = never', low=0.0, high=1e6),
    Spec('cars', STRING_ARRAY, [], '',
         'names of the cars this simulator steps on one clock (e.g. [car1, car2]: topics '
         'car1/odom, ..., frames car1/odom, car1/base_link); empty: one car, relative names',
         read_only=True),
    Spec('initial_poses', DOUBLE_ARRAY, [], 'm, m, rad',
         'x, y, yaw of each car in the shared map frame, flat (3 per car); empty: side by '
         'side 1 m apart in y; applied at start and reset'),
    Spec('odom_frame_id', STRING, topics.ODOM_FRAME, '', 'frame of the odometry pose (a car '
         'name is prefixed with several cars)', read_only=True),
    Spec('base_frame_id', STRING, topics.BASE_FRAME, '', 'child frame of the odometry',
         read_only=True),
    Spec('publish_tf', BOOL, True, '', 'publish /tf odom -> base_link with each odometry '
         'message (same stamp, same pose; REP 105)', read_only=True),
    Spec('publish_map_odom_tf', BOOL, False, '', 'publish a static identity map -> odom on '
         '/tf_static (one per car; for tools that want a map frame)', read_only=True),
    Spec('map_frame_id', STRING, topics.MAP_FRAME, '', 'parent frame of publish_map_odom_tf',
         read_only=True),
    Spec('publish_markers', BOOL, True, '', 'publish visualization (MarkerArray): tyre forces '
         'and friction circles, velocity and reference velocity, path trail', read_only=True),
    Spec('markers_rate_hz', DOUBLE, 20.0, 'Hz', 'rate of the visualization markers',
         low=1.0, high=20.0, read_only=True),
    FRAME_PREFIX,
    Spec('sensors.imu.rate_hz', DOUBLE, 0.0, 'Hz', 'IMU (imu, sensor_msgs/Imu, REP 145) '
         'sampling rate, a divisor of publish_rate_hz; 0 = no IMU', low=0.0, high=1000.0,
         read_only=True),
    Spec('sensors.imu.dead_time', DOUBLE, 0.0, 's', 'IMU delivery delay (stamped when '
         'taken)', low=0.0, high=1.0, read_only=True),
    Spec('sensors.imu.gyro_noise', DOUBLE, 0.0, 'rad/s', 'IMU angular-velocity white noise '
         '(standard deviation per sample)', low=0.0, high=10.0, read_only=True),
    Spec('sensors.imu.accel_noise', DOUBLE, 0.0, 'm/s^2', 'IMU acceleration white noise '
         '(standard deviation per sample)', low=0.0, high=100.0, read_only=True),
    Spec('sensors.imu.gyro_bias_walk', DOUBLE, 0.0, 'rad/s/sqrt(s)', 'IMU gyro bias random '
         'walk', low=0.0, high=10.0, read_only=True),
    Spec('sensors.encoder.rate_hz', DOUBLE, 0.0, 'Hz', 'wheel encoders (wheel_encoders, '
         'sensor_msgs/JointState) rate, a divisor of publish_rate_hz; 0 = none', low=0.0,
         high=1000.0, read_only=True),
    Spec('sensors.encoder.ticks_per_rev', INTEGER, 1024, '', 'encoder resolution', low=1,
         high=1 << 20, read_only=True),
    Spec('sensors.seed', INTEGER, 0, '', 'seed of the sensor noise: the same seed, the same '
         'noise bit for bit', low=0, high=2 ** 31 - 1, read_only=True),
)

REFERENCE_MODEL_SPECS = (
    PUBLISH_RATE,
    INITIAL_SPEED,
    Spec('max_acceleration', DOUBLE, 20.0, 'm/s^2',
         'driver acceleration demands are clamped to +-this', low=0.1, high=100.0),
    Spec('driver_timeout_s', DOUBLE, 0.5, 's',
         'no valid acceleration demand (from any source) for this long, on the node clock: '
         'the reference brakes to standstill until a fresh demand arrives', low=0.01,
         high=3600.0),
    Spec('driver_timeout_deceleration', DOUBLE, 2.0, 'm/s^2',
         'deceleration of the reference after the driver timeout', low=0.1, high=100.0),
    Spec('wait_for_driver', BOOL, True, '',
         'on sim time: publish nothing before the first driver demand (a lockstep loop then '
         'starts with its driver, in any start order); false: step from the first tick '
         'under the driver timeout, so a car nobody drives brakes to rest and never holds '
         'the other cars of a lockstep simulator', read_only=True),
    Spec('cmd_vel_type', STRING, 'auto', '',
         'type of cmd_vel: stamped (geometry_msgs/TwistStamped, Jazzy ros2_control and Nav2), '
         'plain (geometry_msgs/Twist, teleop_twist_keyboard without stamped:=true), auto '
         '(the type of the first publisher seen; a publisher of the other type is warned '
         'about)', choices=('auto', 'stamped', 'plain'), read_only=True),
    Spec('cmd_vel_stamped', BOOL, True, '',
         'deprecated alias of cmd_vel_type (true: stamped, false: plain), used only when '
         'given and cmd_vel_type is auto', read_only=True),
)

#: Valid values of the controller's ``feedback``.
FEEDBACK_MODES = ('ground_truth', 'sensors')

CONTROLLER_NODE_SPECS = (
    Spec('control_rate_hz', DOUBLE, 100.0, 'Hz',
         'cap on the control law rate (it answers each odometry message, at most this often '
         'on average)', low=1.0, high=1000.0),
    Spec('reference_timeout_s', DOUBLE, 0.3, 's',
         'without a fresh reference for this long: coast safely', low=0.01, high=60.0),
    Spec('feedback', STRING, 'ground_truth', '',
         "ground_truth: the simulator's odom and joint_states; sensors: what the real car "
         'has, imu and wheel_encoders through a side-slip observer (the simulator needs '
         'sensors.imu.rate_hz and sensors.encoder.rate_hz)', choices=FEEDBACK_MODES,
         read_only=True),
) + CONTROLLER_SPECS

RECORDER_SPECS = (
    Spec('output', STRING, '', '', 'bag directory to create (default: fourwd_<date>_<time>); '
         'it must not exist yet', read_only=True),
    Spec('topics', STRING_ARRAY, [''], '', "topics to record; [''] = all project topics",
         read_only=True),
    Spec('storage', STRING, 'mcap', '', 'rosbag2 storage plugin', choices=('mcap', 'sqlite3'),
         read_only=True),
    Spec('flush_period_s', DOUBLE, 1.0, 's',
         'write to disk this often (bounds what a SIGKILL loses)', low=0.05, high=60.0),
)

DRIVER_SPECS = (
    Spec('scenario', STRING, '', '', 'driver script to play (YAML or JSON: inputs: [{t, '
         'steering, acceleration}, ...], s, rad, m/s^2, zero-order hold)', read_only=True),
    Spec('hold_s', DOUBLE, 1.0, 's', 'keep publishing the last input this long after its '
         'time, then exit 0', low=0.0, high=3600.0, read_only=True),
    PUBLISH_RATE,
)

PATH_DRIVER_SPECS = (
    Spec('maneuver', STRING, '', '', 'the procedure to drive: the JSON file fourwd-sim '
         'maneuver --ros writes (its options and plan)', read_only=True),
    Spec('wait_for_listeners', INTEGER, 0, '', 'answer no state before this many '
         'subscriptions are matched on driver/input (the reference model, a recorder, a '
         'test): the graph can show a listener late, and it would miss the start',
         low=0, high=100, read_only=True),
)

STATE_PUBLISHER_SPECS = (
    Spec('robot_description', STRING, '', '', 'the URDF to publish; empty: the car generated '
         'from the model parameters (fourwd-sim urdf)', read_only=True),
    FRAME_PREFIX,
)

TELEOP_SPECS = (
    Spec('speed_step', DOUBLE, 0.25, 'm/s', 'speed change per key press', low=0.01, high=5.0),
    Spec('steering_step', DOUBLE, 0.05, 'rad', 'steering change per key press', low=0.001,
         high=0.5),
    Spec('max_speed', DOUBLE, 5.0, 'm/s', 'largest speed teleop asks for', low=0.1,
         high=30.0),
    Spec('max_steering', DOUBLE, 0.4, 'rad', 'largest steering teleop asks for', low=0.01,
         high=1.5),
    Spec('rate_hz', DOUBLE, 10.0, 'Hz', 'the command is repeated this often (the reference '
         "model's driver timeout needs a fresh one)", low=1.0, high=100.0, read_only=True),
)

#: Simulator settings that have no meaning in the one-process loop (one car, on sim time).
_NOT_IN_CLOSED_LOOP = ('publish_clock', 'publish_map_odom_tf', 'map_frame_id',
                       'publish_markers', 'markers_rate_hz', 'wait_for_driver')
CLOSED_LOOP_SPECS = (tuple(s for s in SIMULATOR_SPECS if s.key not in _NOT_IN_CLOSED_LOOP)
                     + tuple(s for s in REFERENCE_MODEL_SPECS if s.key not in _NOT_IN_CLOSED_LOOP)
                     + tuple(
                         s for s in CONTROLLER_NODE_SPECS if s.key not in _NOT_IN_CLOSED_LOOP)
                     + DRIVER_SPECS + (
    Spec('wait_for_observers', INTEGER, 0, '', 'start the loop once this many subscriptions '
         'listen to odom (a recorder, a test): a fast run starts without them otherwise',
         low=0, high=100, read_only=True),))

#: The parameters each node declares, by node name.
NODE_SPECS: dict[str, tuple[Spec, ...]] = {
    'simulator': MODEL_SPECS + SIMULATOR_SPECS,
    'reference_model': MODEL_SPECS + REFERENCE_MODEL_SPECS,
    'controller': MODEL_SPECS + CONTROLLER_NODE_SPECS,
    'recorder': RECORDER_SPECS,
    'driver': DRIVER_SPECS,
    'path_driver': PATH_DRIVER_SPECS,
    'state_publisher': MODEL_SPECS + STATE_PUBLISHER_SPECS,
    'teleop': TELEOP_SPECS,
    'closed_loop': MODEL_SPECS + tuple(by_key(CLOSED_LOOP_SPECS).values()),
}

#: Every key some fourwd_sim node declares.
ALL_SPECS: dict[str, Spec] = by_key(s for specs in NODE_SPECS.values() for s in specs)
#: Parameters rclpy itself declares or reads (not ours, never unknown).
ROS_KEYS = frozenset(('use_sim_time', 'start_type_description_service'))
ROS_PREFIXES = ('qos_overrides.',)


def node_specs(node_name: str) -> dict[str, Spec]:
    """Return the specs of one node, by key."""
    try:
        return by_key(NODE_SPECS[node_name])
    except KeyError:
        raise ParameterError(f'unknown node {node_name!r}; known: {", ".join(NODE_SPECS)}') \
            from None


def is_known_key(key: str) -> bool:
    """Tell whether some fourwd_sim node (or rclpy itself) reads the key."""
    return key in ALL_SPECS or key in ROS_KEYS or key.startswith(ROS_PREFIXES)


def check_known_key(key: str) -> None:
    """Raise :class:`ParameterError` for a key no fourwd_sim node knows, with the closest."""
    if not is_known_key(key):
        raise ParameterError(f'{key}: unknown parameter{did_you_mean(key, ALL_SPECS)}')


def unknown_key_message(key: str) -> str:
    """Return the warning for an unknown key (names the closest known key)."""
    return f"unknown parameter '{key}' ignored{did_you_mean(key, ALL_SPECS)}"
