"""``controller``: makes the simulated car follow the reference (report Figure 1).

Subscribes ``reference`` (TwistStamped), ``odom``, ``joint_states``,
``driver/steering`` and ``driver/acceleration``; publishes ``cmd/steering``,
``cmd/wheel_torques`` and ``tracking_error`` (geometry_msgs/Vector3Stamped:
x = v_r - v (m/s), y = beta_r - beta (rad), z = r_r - r (rad/s)).
The law runs once per odometry message (at most ``control_rate_hz``), so in
sim time it is tied to the simulated clock, not to scheduling.
"""
from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from ..core.controller import ControllerGains, SpeedController
from .common import (COMMAND_QOS, MODEL_SPECS, STATE_QOS, RejectionLog, Spec,
                     ValidatedParameters, model_from_values, spin_node)
from .messages import stamp_to_seconds

CTRL_SPECS = (
    Spec("control_rate_hz", 100.0, "control law rate (at most the odom rate), Hz", 1.0, 1000.0),
    Spec("reference_timeout_s", 0.3, "without a fresh reference for this long: coast safely, s",
         0.01, 60.0),
    Spec("speed_kp", 8.0, "speed loop proportional gain, N/(m/s)", 0.0, 1e4),
    Spec("speed_ki", 10.0, "speed loop integral gain, N/m", 0.0, 1e4),
)


class ControllerNode(Node):
    """Thin shell around :class:`fourwd_sim.core.controller.SpeedController`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        self._params = ValidatedParameters(self, MODEL_SPECS + CTRL_SPECS, self._validate,
                                           self._on_params)
        self._law = SpeedController(model_from_values(self._params.values),
                                    self._gains(self._params.values))
        self._rejections = RejectionLog(self)
        self._ref = None            # (stamp s, v_r, beta_r, r_r)
        self._ref_wall = None
        self._driver_steering = 0.0
        self._driver_accel = 0.0
        self._last_control = -math.inf
        self._pub_steer = self.create_publisher(Float64, "cmd/steering", COMMAND_QOS)
        self._pub_torque = self.create_publisher(Float64MultiArray, "cmd/wheel_torques",
                                                 COMMAND_QOS)
        self._pub_err = self.create_publisher(Vector3Stamped, "tracking_error", STATE_QOS)
        self.create_subscription(TwistStamped, "reference", self._on_reference, STATE_QOS)
        self.create_subscription(Odometry, "odom", self._on_odom, STATE_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joints, STATE_QOS)
        self.create_subscription(Float64, "driver/steering", self._on_driver_steering,
                                 COMMAND_QOS)
        self.create_subscription(Float64, "driver/acceleration", self._on_driver_accel,
                                 COMMAND_QOS)
        self._err = Vector3Stamped()
        self._torque_msg = Float64MultiArray()

    @staticmethod
    def _gains(values: dict[str, Any]) -> ControllerGains:
        return ControllerGains(speed_kp=values["speed_kp"], speed_ki=values["speed_ki"])

    def _validate(self, values: dict[str, Any]) -> None:
        model_from_values(values)
        self._gains(values)

    def _on_params(self, values: dict[str, Any]) -> None:
        self._law.params = model_from_values(values)
        self._law.gains = self._gains(values)

    def _on_reference(self, msg: TwistStamped) -> None:
        t = msg.twist
        vals = (t.linear.x, t.linear.y, t.angular.z)
        if not all(math.isfinite(v) for v in vals):
            self._rejections.reject("reference", "non-finite reference")
            return
        self._ref = (stamp_to_seconds(msg.header.stamp), math.hypot(t.linear.x, t.linear.y),
                     math.atan2(t.linear.y, t.linear.x) if t.linear.x or t.linear.y else 0.0,
                     t.angular.z)
        self._ref_wall = self.get_clock().now()

    def _on_joints(self, msg: JointState) -> None:
        self._joints = msg   # wheel speeds for traction control (tracking controller)

    def _on_driver_steering(self, msg: Float64) -> None:
        if math.isfinite(msg.data):
            self._driver_steering = msg.data

    def _on_driver_accel(self, msg: Float64) -> None:
        if math.isfinite(msg.data):
            self._driver_accel = msg.data

    def _on_odom(self, msg: Odometry) -> None:
        t = stamp_to_seconds(msg.header.stamp)
        period = 1.0 / self._params.values["control_rate_hz"]
        if t < self._last_control + period - 1e-6:
            return
        dt = min(t - self._last_control, 0.1) if math.isfinite(self._last_control) else period
        self._last_control = t
        vx, vy = msg.twist.twist.linear.x, msg.twist.twist.linear.y
        v = math.hypot(vx, vy)
        beta = math.atan2(vy, vx) if v > 1e-3 else 0.0
        r = msg.twist.twist.angular.z
        fresh = (self._ref is not None and self._ref_wall is not None
                 and (self.get_clock().now() - self._ref_wall).nanoseconds * 1e-9
                 <= self._params.values["reference_timeout_s"])
        if fresh:
            _, v_r, beta_r, r_r = self._ref
            steer, torques = self._law.command(dt, v_r, v, self._driver_accel,
                                               self._driver_steering)
        else:
            # no reference: hold the driver's steering, no drive torque (coast)
            v_r, beta_r, r_r = v, beta, r
            self._law.reset()
            steer, torques = self._driver_steering, [0.0] * 4
            limit = self._law.params.vehicle.max_steering_angle
            steer = min(max(steer, -limit), limit)
        self._pub_steer.publish(Float64(data=float(steer)))
        self._torque_msg.data = [float(q) for q in torques]
        self._pub_torque.publish(self._torque_msg)
        self._err.header.stamp = msg.header.stamp
        self._err.vector.x, self._err.vector.y, self._err.vector.z = (
            v_r - v, beta_r - beta, r_r - r)
        self._pub_err.publish(self._err)


def main(args: list[str] | None = None) -> None:
    """Console script ``controller``."""
    spin_node(ControllerNode, args)


if __name__ == "__main__":
    main()
