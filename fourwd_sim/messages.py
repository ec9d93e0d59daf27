"""Message <-> array conversions, in one place for the nodes and the bag tools (no physics)."""
from __future__ import annotations

from collections import deque
import math
import struct

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from .core.loop.procedure_driver import quaternion_yaw, yaw_quaternion
from .core.loop.reference_loop import Target
from .core.model.vehicle import (DIAG_NAMES, OMEGA_FL, STEERING, VX, VY, WHEEL_NAMES, X, Y, YAW,
                                 YAW_RATE)
from .description import JOINT_STATE_NAMES, STEERING_JOINT, WHEEL_JOINTS  # noqa: F401

#: Layout of the ``tyre_states`` Float64MultiArray: 4 wheels x 6 quantities, row-major.
TYRE_LAYOUT = (('wheel', WHEEL_NAMES), ('quantity', DIAG_NAMES))


def stamp(seconds: float) -> Time:
    """builtin_interfaces/Time from seconds."""
    # round to whole nanoseconds first: 2.9999999999999996 s is 3 s, not 2 s + 1e9 ns
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def stamp_to_seconds(t: Time) -> float:
    """Seconds from builtin_interfaces/Time."""
    return t.sec + t.nanosec * 1e-9


# -- the controller's inputs, read from their serialized (CDR) bytes ---------------------
# The controller subscribes raw and reads only the fields it uses: rclpy's conversion to a
# Python message costs 4-20 times what these readers do (an Odometry builds two 36-element
# covariance arrays it never reads; ``benchmarks/bench_messages.py`` measures each, and a
# reader is kept only where it is at least twice as fast), a third of what the controller
# spent per lockstep step. The
# layout is the ROS 2 IDL's in plain CDR (XCDR1): after the 4-byte encapsulation header,
# each primitive aligned to its size counted from there. Any other encapsulation (big
# endian) goes through rclpy's deserialisation: the same values either way.
_CDR_LE = (b'\x00\x01', b'\x00\x03')     # CDR_LE, PL_CDR_LE
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_TWIST_XYZ = struct.Struct('<2d24xd')    # linear.x, linear.y, (linear.z, angular.x, .y), .z


def _align4(o: int) -> int:
    return o + (-(o - 4) % 4)


def _align8(o: int) -> int:
    return o + (-(o - 4) % 8)


def _after_string(raw: bytes, o: int) -> int:
    """Offset after the string at o (aligned to 4: a uint32 length, then the bytes)."""
    o = _align4(o)
    return o + 4 + _U32.unpack_from(raw, o)[0]


def _header(raw: bytes) -> tuple[Time, int]:
    """Return the header's stamp and the offset after its frame_id."""
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    return Time(sec=sec, nanosec=nanosec), _after_string(raw, 12)


def odometry_twist(raw: bytes) -> tuple[Time, float, float, float]:
    """From a serialized nav_msgs/Odometry: (stamp, twist linear.x, linear.y, angular.z)."""
    if raw[:2] not in _CDR_LE:
        m = _deserialize(raw, Odometry)
        t = m.twist.twist
        return m.header.stamp, t.linear.x, t.linear.y, t.angular.z
    t, o = _header(raw)
    o = _align8(_after_string(raw, o)) + 8 * (3 + 4 + 36)    # past child_frame_id, pose
    return (t, *_TWIST_XYZ.unpack_from(raw, o))


def twist_stamped(raw: bytes) -> tuple[Time, float, float, float]:
    """From a serialized geometry_msgs/TwistStamped: (stamp, linear.x, linear.y, angular.z)."""
    if raw[:2] not in _CDR_LE:
        m = _deserialize(raw, TwistStamped)
        return m.header.stamp, m.twist.linear.x, m.twist.linear.y, m.twist.angular.z
    t, o = _header(raw)
    return (t, *_TWIST_XYZ.unpack_from(raw, _align8(o)))


def _doubles_at(raw: bytes, o: int) -> tuple[int, int]:
    """Return (count, offset of the first element) of the sequence<double> at o."""
    o = _align4(o)
    n = _U32.unpack_from(raw, o)[0]
    return n, (_align8(o + 4) if n else o + 4)   # no padding before no elements


def joint_velocities(raw: bytes) -> tuple[Time, tuple[float, ...]]:
    """From a serialized sensor_msgs/JointState: (stamp, velocity)."""
    if raw[:2] not in _CDR_LE:
        m = _deserialize(raw, JointState)
        return m.header.stamp, tuple(m.velocity)
    t, o = _header(raw)
    o = _align4(o)
    names = _U32.unpack_from(raw, o)[0]
    o += 4
    for _ in range(names):
        o = _after_string(raw, o)
    n, o = _doubles_at(raw, o)                                # position
    n, o = _doubles_at(raw, o + 8 * n)                        # velocity
    return t, struct.unpack_from(f'<{n}d', raw, o)


def _deserialize(raw: bytes, kind: type):
    from rclpy.serialization import deserialize_message   # rclpy only where needed

    return deserialize_message(raw, kind)


def set_yaw(q, yaw_rad: float) -> None:
    """Set a quaternion message to a rotation by ``yaw_rad`` about z (x and y untouched)."""
    q.z, q.w = yaw_quaternion(yaw_rad)


def yaw_of(q) -> float:
    """Return the yaw (rad, about z) of a quaternion message (ZYX Euler angles)."""
    return quaternion_yaw(q.x, q.y, q.z, q.w)


def diagnostic_array(name: str, level: bytes, message: str, values: dict[str, str],
                     t: Time) -> DiagnosticArray:
    """Return a one-status ``/diagnostics`` message of this package's nodes."""
    st = DiagnosticStatus(name=name, hardware_id='fourwd_sim', level=level, message=message,
                          values=[KeyValue(key=k, value=v) for k, v in values.items()])
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = t
    return arr


def fill_odometry(msg, x: np.ndarray) -> None:
    """Pose of the CoG in odom, twist in base_link (vx, vy, yaw rate)."""
    msg.pose.pose.position.x = float(x[X])
    msg.pose.pose.position.y = float(x[Y])
    set_yaw(msg.pose.pose.orientation, float(x[YAW]))
    msg.twist.twist.linear.x = float(x[VX])
    msg.twist.twist.linear.y = float(x[VY])
    msg.twist.twist.angular.z = float(x[YAW_RATE])


def fill_transform(msg, x: np.ndarray) -> None:
    """Fill the odom -> base_link transform of a state: the pose of :func:`fill_odometry`."""
    msg.transform.translation.x = float(x[X])
    msg.transform.translation.y = float(x[Y])
    set_yaw(msg.transform.rotation, float(x[YAW]))


def fill_reference(msg, sample) -> None:
    """Fill the ``reference`` TwistStamped from a ReferenceSample (velocity in base_link)."""
    msg.header.stamp = stamp(sample.t)
    msg.twist.linear.x = sample.v_r * math.cos(sample.beta_r)
    msg.twist.linear.y = sample.v_r * math.sin(sample.beta_r)
    msg.twist.angular.z = sample.r_r


def twist_target(msg) -> Target | None:
    """Return the speed and yaw-rate target of a Twist or TwistStamped (None: not finite)."""
    twist = msg.twist if hasattr(msg, 'twist') else msg
    speed, yaw_rate = twist.linear.x, twist.angular.z
    if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
        return None
    return Target(speed, yaw_rate_rad_s=yaw_rate)


def drive_target(drive) -> Target | None:
    """Return the target of an AckermannDrive (None: not finite); jerk is ignored."""
    values = (drive.speed, drive.steering_angle, drive.steering_angle_velocity,
              drive.acceleration)
    if not all(math.isfinite(x) for x in values):
        return None
    # 0 = as fast as allowed for both limits (AckermannDrive's convention)
    return Target(drive.speed, accel_limit_m_s2=abs(drive.acceleration) or None,
                  steering_rad=drive.steering_angle,
                  steering_rate_rad_s=abs(drive.steering_angle_velocity) or None)


def fill_imu(msg, sample, config) -> None:
    """Fill sensor_msgs/Imu from a reading (REP 145; covariances from the noise settings)."""
    set_yaw(msg.orientation, sample.yaw)
    (msg.angular_velocity.x, msg.angular_velocity.y,
     msg.angular_velocity.z) = sample.angular_velocity
    (msg.linear_acceleration.x, msg.linear_acceleration.y,
     msg.linear_acceleration.z) = sample.linear_acceleration
    # orientation: the yaw on flat ground, taken as known to a small variance
    msg.orientation_covariance = [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6]
    g2 = max(config.gyro_noise ** 2, 1e-12)
    a2 = max(config.accel_noise ** 2, 1e-12)
    msg.angular_velocity_covariance = [g2, 0.0, 0.0, 0.0, g2, 0.0, 0.0, 0.0, g2]
    msg.linear_acceleration_covariance = [a2, 0.0, 0.0, 0.0, a2, 0.0, 0.0, 0.0, a2]


def imu_reading(msg) -> tuple[float, float, float]:
    """Return (yaw rate rad/s, a_x, a_y m/s^2) of a sensor_msgs/Imu in imu_link."""
    return (float(msg.angular_velocity.z), float(msg.linear_acceleration.x),
            float(msg.linear_acceleration.y))


def fill_joint_state(msg, x: np.ndarray, wheel_travel: np.ndarray, torques: np.ndarray,
                     steering: float, steering_rate: float = 0.0) -> None:
    """Wheel joints (angle accumulated, not wrapped; speed; delivered torque), then steering."""
    msg.position = [float(a) for a in wheel_travel] + [float(steering)]
    msg.velocity = [float(w) for w in x[OMEGA_FL:OMEGA_FL + 4]] + [float(steering_rate)]
    msg.effort = [float(t) for t in torques] + [0.0]


def tyre_layout_dims() -> list[MultiArrayDimension]:
    """Return the MultiArray layout of ``tyre_states`` (labels carry the names)."""
    (n0, l0), (n1, l1) = TYRE_LAYOUT
    return [MultiArrayDimension(label=f"{n0}:{','.join(l0)}", size=len(l0),
                                stride=len(l0) * len(l1)),
            MultiArrayDimension(label=f"{n1}:{','.join(l1)}", size=len(l1), stride=len(l1))]


#: Variance on the diagonal of the ground-truth odometry's covariances (m^2, rad^2,
#: (m/s)^2, (rad/s)^2): small, not zero.
GROUND_TRUTH_VARIANCE = 1e-9


class CarStateMessages:
    """
    One car's state messages (odom, odom -> base_link, joint_states, tyre_states).

    Built once with their frames and filled per published state from a core
    :class:`~fourwd_sim.core.loop.stepping.SteppingSession`: the simulator and ``closed_loop``
    publish the same messages for the same state.
    """

    def __init__(self, odom_frame: str, base_frame: str) -> None:
        self.odom = Odometry()
        self.odom.header.frame_id, self.odom.child_frame_id = odom_frame, base_frame
        # ground truth: exact up to the integrator, but never a zero covariance (a filter
        # that fuses odom inverts it)
        diagonal = [GROUND_TRUTH_VARIANCE if i % 7 == 0 else 0.0 for i in range(36)]
        self.odom.pose.covariance = diagonal
        self.odom.twist.covariance = diagonal
        self.tf = TransformStamped()
        self.tf.header.frame_id, self.tf.child_frame_id = odom_frame, base_frame
        self.joints = JointState(name=list(JOINT_STATE_NAMES))
        self.tyres = Float64MultiArray()
        self.tyres.layout.dim = tyre_layout_dims()

    def fill(self, session, car: int, t: Time, tyres: bool = True) -> None:
        """Fill the messages with car ``car``'s current state, stamped t (``tyres``: those too)."""
        x = session.state(car)
        self.odom.header.stamp = self.tf.header.stamp = self.joints.header.stamp = t
        fill_odometry(self.odom, x)
        fill_transform(self.tf, x)
        fill_joint_state(self.joints, x, session.wheel_travel[car], session.achieved_torques(car),
                         float(session.achieved_input(car)[STEERING]),
                         session.achieved_steering_rate(car))
        if tyres:
            self.tyres.data = session.tyre_diagnostics(car).ravel().tolist()


#: Visualisation: arrow length per m/s of velocity, m/(m/s); path points kept.
VELOCITY_SCALE_S = 0.1
PATH_POINTS = 400
MARKER_NAMESPACES = ('tyre_force', 'friction_circle', 'velocity', 'reference_velocity', 'path')


class CarMarkers:
    """The ``visualization`` MarkerArray of one car, built once and refilled."""

    def __init__(self, base_frame: str, odom_frame: str) -> None:
        def marker(ns: str, k: int, kind: int, frame: str, rgba: tuple, width: float):
            m = Marker(ns=ns, id=k, type=kind, action=Marker.ADD)
            m.header.frame_id = frame
            m.pose.orientation.w = 1.0
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            m.scale.x, m.scale.y, m.scale.z = width, 2.5 * width, 2.5 * width
            if kind == Marker.LINE_STRIP:
                m.scale.y = m.scale.z = 0.0
            return m

        self.forces = [marker('tyre_force', k, Marker.ARROW, base_frame, (1.0, 0.3, 0.0, 1.0),
                              0.008) for k in range(4)]
        self.circles = [marker('friction_circle', k, Marker.LINE_STRIP, base_frame,
                               (0.9, 0.9, 0.9, 0.8), 0.003) for k in range(4)]
        self.velocity = marker('velocity', 0, Marker.ARROW, base_frame, (0.1, 0.9, 0.1, 1.0),
                               0.01)
        self.reference = marker('reference_velocity', 0, Marker.ARROW, base_frame,
                                (0.2, 0.5, 1.0, 1.0), 0.01)
        self.path = marker('path', 0, Marker.LINE_STRIP, odom_frame, (1.0, 1.0, 0.2, 1.0),
                           0.01)
        self._trail: deque = deque(maxlen=PATH_POINTS)
        self.array = MarkerArray(markers=self.forces + self.circles
                                 + [self.velocity, self.reference, self.path])

    def record(self, x: np.ndarray) -> None:
        """Add the state's position to the path trail (also when nobody is watching)."""
        self._trail.append(Point(x=float(x[X]), y=float(x[Y])))   # each point made once

    @staticmethod
    def _points(xyz) -> list:
        return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in xyz]

    def fill(self, t: Time, arrows: np.ndarray, circles: np.ndarray, x: np.ndarray,
             reference_xy: tuple[float, float] | None) -> None:
        """Refill every marker for the state x at stamp t (reference velocity in base_link)."""
        for k in range(4):
            self.forces[k].points = self._points(arrows[k])
            self.circles[k].points = self._points(circles[k])
        z = 0.12
        self.velocity.points = self._points(((0.0, 0.0, z), (VELOCITY_SCALE_S * x[VX],
                                                             VELOCITY_SCALE_S * x[VY], z)))
        rx, ry = reference_xy if reference_xy is not None else (0.0, 0.0)
        self.reference.points = self._points(((0.0, 0.0, z), (VELOCITY_SCALE_S * rx,
                                                              VELOCITY_SCALE_S * ry, z)))
        self.reference.color.a = 1.0 if reference_xy is not None else 0.0
        self.record(x)
        self.path.points = list(self._trail)
        for m in self.array.markers:
            m.header.stamp = t
