"""Message <-> array conversions, in one place for the nodes and the bag tools (no physics)."""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time
import numpy as np
from std_msgs.msg import MultiArrayDimension

from .core.vehicle import DIAG_NAMES, OMEGA_FL, VX, VY, WHEEL_NAMES, X, Y, YAW, YAW_RATE

WHEEL_JOINTS = tuple(f'wheel_{w}_joint' for w in WHEEL_NAMES)
STEERING_JOINT = 'steering_joint'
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


def fill_odometry(msg, x: np.ndarray) -> None:
    """Pose of the CoG in odom, twist in base_link (vx, vy, yaw rate)."""
    msg.pose.pose.position.x = float(x[X])
    msg.pose.pose.position.y = float(x[Y])
    half = 0.5 * float(x[YAW])
    msg.pose.pose.orientation.z = math.sin(half)
    msg.pose.pose.orientation.w = math.cos(half)
    msg.twist.twist.linear.x = float(x[VX])
    msg.twist.twist.linear.y = float(x[VY])
    msg.twist.twist.angular.z = float(x[YAW_RATE])


def fill_joint_state(msg, x: np.ndarray, wheel_angle: np.ndarray, torques: np.ndarray,
                     steering: float) -> None:
    """Wheel joints (angle, speed, applied torque) then the steering joint."""
    msg.position = [float(a) for a in wheel_angle] + [float(steering)]
    msg.velocity = [float(w) for w in x[OMEGA_FL:OMEGA_FL + 4]] + [0.0]
    msg.effort = [float(t) for t in torques] + [0.0]


def tyre_layout_dims() -> list[MultiArrayDimension]:
    """Return the MultiArray layout of ``tyre_states`` (labels carry the names)."""
    (n0, l0), (n1, l1) = TYRE_LAYOUT
    return [MultiArrayDimension(label=f"{n0}:{','.join(l0)}", size=len(l0),
                                stride=len(l0) * len(l1)),
            MultiArrayDimension(label=f"{n1}:{','.join(l1)}", size=len(l1), stride=len(l1))]
