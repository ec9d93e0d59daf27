"""
``path_driver``: the driver of a standard procedure, answering each state of the car.

``path_driver --ros-args -p maneuver:=FILE`` (the JSON ``fourwd-sim maneuver --ros``
writes) subscribes ``odom`` and answers each state with the driver's inputs on
``driver/input`` (geometry_msgs/Vector3Stamped: x steering rad, y acceleration m/s^2,
stamped with the state's own stamp): the procedure's steering (the ISO 3888-2 lanes by
pure pursuit, or its steering profile over time) and a speed controller's acceleration
demand before the steer. In lockstep the reference model steps only once that answer
is in, so the loop is deterministic. The file's text goes out on the latched
``maneuver`` topic (std_msgs/String), which ``fourwd-sim analyze BAG`` reads.

It answers nothing until every subscription the graph shows on its two topics is
matched, the car's ``reference_model`` listens and ``wait_for_listeners`` subscriptions
are matched on ``driver/input`` (the graph may show a recorder started first only after
the reference model; with it counted the bag misses nothing); then it answers the newest
state it holds. It exits 0 once it has answered
the state at the plan's ``duration_s`` (the lane change: the first state past the
course), 2 with one line on a bad file.
"""
from __future__ import annotations

from typing import Any

from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from .common import DRIVER_INPUT_QOS, LATCHED_QOS, spin_node, STATE_QOS, ValidatedParameters
from .driver import LOOP_NODES
from .. import topics
from ..core.loop.procedure_driver import load_maneuver_file, OdomView, ProcedureDriver
from ..errors import FourWDError
from ..messages import stamp_to_seconds, yaw_of
from ..params.node_settings import NODE_SPECS

#: Seconds between checks of whether every listener is matched (before the first answer).
MATCH_CHECK_S = 0.05


class PathDriverNode(Node):
    """Answers each ``odom`` state with the procedure driver's demands."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('path_driver', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['path_driver'], lambda values: None)
        path = self._params.values['maneuver']
        if not path:
            raise FourWDError('maneuver: give the procedure to drive (-p maneuver:=FILE, '
                              'the JSON fourwd-sim maneuver --ros writes)')
        text, spec, self._end_s = load_maneuver_file(path)
        self._listeners = self._params.values['wait_for_listeners']
        self._driver = ProcedureDriver(spec)
        self._pub_input = self.create_publisher(Vector3Stamped, topics.DRIVER_INPUT,
                                                DRIVER_INPUT_QOS)
        self._pub_maneuver = self.create_publisher(String, topics.MANEUVER, LATCHED_QOS)
        self._pub_maneuver.publish(String(data=text))
        self._msg = Vector3Stamped()
        self._names = {self.resolve_topic_name(topics.DRIVER_INPUT): self._pub_input,
                       self.resolve_topic_name(topics.MANEUVER): self._pub_maneuver}
        self._ready = False
        self._held: Odometry | None = None         # the newest state before we were ready
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, STATE_QOS)
        self._check = self.create_timer(MATCH_CHECK_S, self._on_check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'driving {spec.maneuver} at {spec.speed_m_s:g} m/s for '
                               f'{self._end_s:g} s ({path})')

    def _all_listen(self) -> bool:
        """Tell whether the car's loop listens and every listener shown is matched."""
        ns = self.get_namespace()
        loop = False
        for name, pub in self._names.items():
            infos = self.get_subscriptions_info_by_topic(name)
            if pub is self._pub_input:
                loop = any(i.node_name in LOOP_NODES and i.node_namespace == ns for i in infos)
            if pub.get_subscription_count() < len(infos):
                return False
        return loop and self._pub_input.get_subscription_count() >= self._listeners

    def _on_check(self) -> None:
        if not self._all_listen():
            return
        self._ready = True
        self._check.cancel()
        if self._held is not None:
            self._answer(self._held)

    def _on_odom(self, msg: Odometry) -> None:
        if not self._ready:
            self._held = msg
            return
        self._answer(msg)

    def _answer(self, msg: Odometry) -> None:
        p, t = msg.pose.pose, msg.twist.twist
        stamp = stamp_to_seconds(msg.header.stamp)
        view = OdomView(stamp, p.position.x, p.position.y, yaw_of(p.orientation),
                        t.linear.x, t.linear.y, t.angular.z)
        steering, accel = self._driver.at(view)
        self._msg.header.stamp = msg.header.stamp
        self._msg.vector.x, self._msg.vector.y = steering, accel
        self._pub_input.publish(self._msg)
        if stamp >= self._end_s - 1e-9 or self._driver.done(view):
            self.get_logger().info(f'procedure done at t = {stamp:.3f} s')
            self.context.try_shutdown()   # spin returns: exit code 0


def main(args: list[str] | None = None) -> None:
    """Console script ``path_driver``."""
    spin_node(PathDriverNode, args)


if __name__ == '__main__':
    main()
