"""
``reference_model``: the linearised model of report chapter 3 as a ROS 2 node.

Subscribes ``driver/steering`` (std_msgs/Float64, rad) and
``driver/acceleration`` (std_msgs/Float64, m/s^2); publishes ``reference``
(geometry_msgs/TwistStamped: linear.x = v_r cos(beta_r), linear.y = v_r
sin(beta_r), angular.z = r_r) at ``publish_rate_hz`` on the node clock.
"""
from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from std_msgs.msg import Float64

from .common import (COMMAND_QOS, model_from_values, RejectionLog, spin_node, STATE_QOS,
                     ValidatedParameters)
from ..core.errors import InputError
from ..core.reference import ReferenceGenerator
from ..core.settings import NODE_SPECS


class ReferenceModelNode(Node):
    """Integrates the chapter 3 model from the driver's inputs."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('reference_model', **kwargs)
        self._params = ValidatedParameters(self, NODE_SPECS['reference_model'],
                                           lambda v: model_from_values(v), self._on_params)
        v = self._params.values
        self._gen = ReferenceGenerator(model_from_values(v), v['initial_speed'])
        self._steering = 0.0
        self._accel = 0.0
        self._rejections = RejectionLog(self)
        self._msg = TwistStamped()
        self._msg.header.frame_id = 'base_link'
        self._pub = self.create_publisher(TwistStamped, 'reference', STATE_QOS)
        self.create_subscription(Float64, 'driver/steering', self._on_steering, COMMAND_QOS)
        self.create_subscription(Float64, 'driver/acceleration', self._on_accel, COMMAND_QOS)
        self._dt = 1.0 / v['publish_rate_hz']
        self._last = None
        self.create_timer(self._dt, self._on_timer)

    def _on_params(self, values: dict[str, Any]) -> None:
        self._gen.set_params(model_from_values(values))

    def _on_steering(self, msg: Float64) -> None:
        if not math.isfinite(msg.data) or abs(msg.data) > math.pi / 2:
            self._rejections.reject('driver/steering', f'steering {msg.data!r} rad is not '
                                    'a finite angle within +-pi/2')
            return
        limit = self._gen.params.vehicle.max_steering_angle
        self._steering = min(max(msg.data, -limit), limit)

    def _on_accel(self, msg: Float64) -> None:
        if not math.isfinite(msg.data) or abs(msg.data) > 1e3:
            self._rejections.reject('driver/acceleration',
                                    f'acceleration {msg.data!r} m/s^2 is not finite/sane')
            return
        limit = self._params.values['max_acceleration']
        self._accel = min(max(msg.data, -limit), limit)

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        elapsed = self._dt if self._last is None else (now - self._last).nanoseconds * 1e-9
        self._last = now
        if elapsed <= 0.0:
            return    # clock went back (sim reset) or did not move: just re-base
        # integrate exactly the elapsed node-clock time (sim or wall), in steps
        # of at most one period, so a late timer never loses reference time
        n = min(max(int(math.ceil(elapsed / self._dt - 1e-9)), 1), 1000)
        try:
            for _ in range(n):
                v, beta, r = self._gen.step(elapsed / n, self._steering, self._accel)
        except InputError as exc:   # cannot happen with validated inputs; never crash
            self.get_logger().error(f'reference step failed: {exc}')
            return
        self._msg.header.stamp = now.to_msg()
        self._msg.twist.linear.x = v * math.cos(beta)
        self._msg.twist.linear.y = v * math.sin(beta)
        self._msg.twist.angular.z = r
        self._pub.publish(self._msg)


def main(args: list[str] | None = None) -> None:
    """Console script ``reference_model``."""
    spin_node(ReferenceModelNode, args)


if __name__ == '__main__':
    main()
