"""
``controller``: makes the simulated car follow the reference (report Figure 1).

Subscribes ``reference`` (TwistStamped), ``odom``, ``joint_states``,
``driver/steering`` and ``driver/acceleration``; publishes ``cmd/steering``,
``cmd/wheel_torques`` and ``tracking_error`` (geometry_msgs/Vector3Stamped:
x = v_r - v (m/s), y = beta_r - beta (rad), z = r_r - r (rad/s)).
The law (:class:`fourwd_sim.core.controller.TrackingController`) runs once
per odometry message, at most at ``control_rate_hz``, so in sim time it is
tied to the simulated clock, not to scheduling.
"""
from __future__ import annotations

import math
import time
from typing import Any

from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from .common import (COMMAND_QOS, model_from_values, RejectionLog, spin_node, STATE_QOS,
                     ValidatedParameters)
from .messages import stamp_to_seconds
from ..core.controller import CONTROLLER_SPECS, ControllerConfig, TrackingController
from ..core.errors import InputError
from ..core.settings import NODE_SPECS


def config_from_values(values: dict[str, Any]) -> ControllerConfig:
    """Build the ControllerConfig from node parameters (``controller.*`` and two settings)."""
    kw = {s.key.partition('.')[2]: values[s.key] for s in CONTROLLER_SPECS}
    return ControllerConfig(steering_mode=values['reference.steering_mode'],
                            control_period_s=1.0 / values['control_rate_hz'], **kw)


class ControllerNode(Node):
    """Thin shell: messages to arrays, one ``update`` per odometry, arrays to messages."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('controller', **kwargs)
        self._params = ValidatedParameters(self, NODE_SPECS['controller'], self._validate,
                                           self._on_params)
        v = self._params.values
        self._law = TrackingController(model_from_values(v), config_from_values(v))
        self._rejections = RejectionLog(self)
        self._ref = np.zeros(3)
        self._ref_time = None
        self._omega = None
        self._driver_steering = 0.0
        self._driver_accel = 0.0
        self._last_control = -math.inf
        self._pub_steer = self.create_publisher(Float64, 'cmd/steering', COMMAND_QOS)
        self._pub_torque = self.create_publisher(Float64MultiArray, 'cmd/wheel_torques',
                                                 COMMAND_QOS)
        self._pub_err = self.create_publisher(Vector3Stamped, 'tracking_error', STATE_QOS)
        self.create_subscription(TwistStamped, 'reference', self._on_reference, STATE_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom, STATE_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joints, STATE_QOS)
        self.create_subscription(Float64, 'driver/steering', self._on_driver_steering,
                                 COMMAND_QOS)
        self.create_subscription(Float64, 'driver/acceleration', self._on_driver_accel,
                                 COMMAND_QOS)
        self._err = Vector3Stamped()
        self._torque_msg = Float64MultiArray()
        # On sim time the reference for an odometry stamp may arrive just after
        # it: the law waits for it (bounded), so the loop is tied to sim time.
        self._ref_stamp = -math.inf
        self._pending = None          # (odom message, steady time it arrived)
        if self.get_parameter('use_sim_time').value:
            # bounds the wait when the reference does not come (wall mode never waits)
            self.create_timer(0.005, self._flush_pending,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    @staticmethod
    def _validate(values: dict[str, Any]) -> None:
        model_from_values(values)
        config_from_values(values)

    def _on_params(self, values: dict[str, Any]) -> None:
        self._law.set_params(model_from_values(values))
        config = config_from_values(values)
        if config != self._law.config:
            self._law.set_config(config)

    def _on_reference(self, msg: TwistStamped) -> None:
        t = msg.twist
        if not all(math.isfinite(x) for x in (t.linear.x, t.linear.y, t.angular.z)):
            self._rejections.reject('reference', 'non-finite reference')
            return
        v_r = math.hypot(t.linear.x, t.linear.y)
        self._ref[:] = (v_r, math.atan2(t.linear.y, t.linear.x) if v_r > 0 else 0.0,
                        t.angular.z)
        self._ref_time = self.get_clock().now()
        self._ref_stamp = stamp_to_seconds(msg.header.stamp)
        self._flush_pending()

    def _on_joints(self, msg: JointState) -> None:
        if len(msg.velocity) >= 4 and all(math.isfinite(w) for w in msg.velocity[:4]):
            self._omega = np.array(msg.velocity[:4])

    def _on_driver_steering(self, msg: Float64) -> None:
        if math.isfinite(msg.data):
            self._driver_steering = msg.data
        else:
            self._rejections.reject('driver/steering', 'non-finite steering')

    def _on_driver_accel(self, msg: Float64) -> None:
        if math.isfinite(msg.data):
            self._driver_accel = msg.data
        else:
            self._rejections.reject('driver/acceleration', 'non-finite acceleration')

    def _reference_fresh(self) -> bool:
        if self._ref_time is None:
            return False
        age = (self.get_clock().now() - self._ref_time).nanoseconds * 1e-9
        return age <= self._params.values['reference_timeout_s']

    def _on_odom(self, msg: Odometry) -> None:
        if self._pending is not None:
            self._control(self._pending[0])   # a newer state: do not wait any longer
        self._pending = (msg, time.monotonic())
        self._flush_pending()

    def _flush_pending(self) -> None:
        if self._pending is None:
            return
        msg, arrived = self._pending
        use_sim = self.get_parameter('use_sim_time').value
        ready = (not use_sim or self._ref_stamp >= stamp_to_seconds(msg.header.stamp) - 1e-6
                 or time.monotonic() - arrived >= self._params.values['reference_wait_s'])
        if ready:
            self._pending = None
            self._control(msg)

    def _control(self, msg: Odometry) -> None:
        t = stamp_to_seconds(msg.header.stamp)
        period = 1.0 / self._params.values['control_rate_hz']
        if t < self._last_control + period - 1e-6:
            return
        dt = min(t - self._last_control, 0.1) if math.isfinite(self._last_control) else period
        self._last_control = t
        tw = msg.twist.twist
        vx, vy, r = tw.linear.x, tw.linear.y, tw.angular.z
        if self._reference_fresh() and self._omega is not None:
            try:
                out = self._law.update(self._ref, self._driver_accel, vx, vy, r, self._omega, dt)
            except InputError as exc:
                self._rejections.reject('odom', str(exc))
                return
            steer, torques, err = out.steering_rad, out.torques_nm, out.error
        else:
            # no reference (or wheel speeds): hold the driver's steering, no torque
            self._law.reset()
            limit = self._law.params.vehicle.max_steering_angle
            steer, torques, err = min(max(self._driver_steering, -limit), limit), np.zeros(4), \
                np.zeros(3)
        self._pub_steer.publish(Float64(data=float(steer)))
        self._torque_msg.data = [float(q) for q in torques]
        self._pub_torque.publish(self._torque_msg)
        self._err.header.stamp = msg.header.stamp
        self._err.vector.x, self._err.vector.y, self._err.vector.z = (float(e) for e in err)
        self._pub_err.publish(self._err)


def main(args: list[str] | None = None) -> None:
    """Console script ``controller``."""
    spin_node(ControllerNode, args)


if __name__ == '__main__':
    main()
