"""
``driver``: plays a driver script on the node clock.

``driver --ros-args -p scenario:=FILE`` publishes ``driver/steering`` and
``driver/acceleration`` (std_msgs/Float64) and the same demand stamped on
``driver/input`` (geometry_msgs/Vector3Stamped: x steering rad, y
acceleration m/s^2, stamp = the time it holds from). On sim time it
publishes at every ``/clock`` tick (script time 0 = the first tick it sees),
on wall time at ``publish_rate_hz`` once a ``reference_model`` or ``closed_loop`` node
of its namespace is matched on ``driver/input`` (a recorder or any other listener does
not start it: the car would miss the start of the script). It exits
0 at the last input's time plus ``hold_s``, 2 with one line on a bad file.
"""
from __future__ import annotations

from typing import Any

from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64

from .common import CLOCK_QOS, COMMAND_QOS, DRIVER_INPUT_QOS, spin_node, ValidatedParameters
from .. import topics
from ..core.loop.driver_script import load_driver_script
from ..errors import FourWDError
from ..messages import stamp_to_seconds
from ..params.node_settings import NODE_SPECS


#: The nodes whose listening starts the script on the wall clock (they drive the car).
LOOP_NODES = ('reference_model', 'closed_loop')


class DriverNode(Node):
    """Publishes the script's held demands at each step of the node clock."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('driver', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['driver'], lambda values: None)
        v = self._params.values
        if not v['scenario']:
            raise FourWDError('scenario: give the driver script to play '
                              '(-p scenario:=FILE; inputs: [{t, steering, acceleration}, ...])')
        self._script = load_driver_script(v['scenario'])
        self._end_s = self._script.end_s + v['hold_s']
        self._t0: float | None = None
        self._pub_steer = self.create_publisher(Float64, topics.DRIVER_STEERING, COMMAND_QOS)
        self._pub_accel = self.create_publisher(Float64, topics.DRIVER_ACCELERATION, COMMAND_QOS)
        self._pub_input = self.create_publisher(Vector3Stamped, topics.DRIVER_INPUT,
                                                DRIVER_INPUT_QOS)
        self._msg = Vector3Stamped()
        self._input_topic = self.resolve_topic_name(topics.DRIVER_INPUT)
        if self.get_parameter('use_sim_time').value:
            self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, CLOCK_QOS)
        else:
            self.create_timer(1.0 / v['publish_rate_hz'], self._on_timer)
        self.get_logger().info(f"playing {v['scenario']}: {len(self._script.times)} inputs, "
                               f'{self._end_s:g} s')

    def _on_clock(self, msg: ClockMsg) -> None:
        self._play(stamp_to_seconds(msg.clock), msg.clock)

    def _loop_listens(self) -> bool:
        """Tell whether the car's reference model (or closed_loop) is matched on our input."""
        infos = self.get_subscriptions_info_by_topic(self._input_topic)
        ns = self.get_namespace()
        loop = any(i.node_name in LOOP_NODES and i.node_namespace == ns for i in infos)
        # every listener the graph shows is matched: the one of the loop too
        return loop and self._pub_input.get_subscription_count() >= len(infos)

    def _on_timer(self) -> None:
        if self._t0 is None and not self._loop_listens():
            return   # the car's loop does not listen yet: the script starts when it does
        now = self.get_clock().now()
        self._play(now.nanoseconds * 1e-9, now.to_msg())

    def _play(self, t: float, t_msg) -> None:
        if self._t0 is None:
            self._t0 = t
        steering, accel = self._script.at(t - self._t0)
        self._pub_steer.publish(Float64(data=steering))
        self._pub_accel.publish(Float64(data=accel))
        self._msg.header.stamp = t_msg
        self._msg.vector.x, self._msg.vector.y = steering, accel
        self._pub_input.publish(self._msg)
        if t - self._t0 >= self._end_s - 1e-9:
            self.get_logger().info(f'script done at t = {t - self._t0:.3f} s')
            self.context.try_shutdown()   # spin returns: exit code 0


def main(args: list[str] | None = None) -> None:
    """Console script ``driver``."""
    spin_node(DriverNode, args)


if __name__ == '__main__':
    main()
