"""
``reference_model``: the linearised model of report chapter 3 as a ROS 2 node.

Takes the driver's demands from ``driver/steering`` and
``driver/acceleration`` (std_msgs/Float64, rad and m/s^2), stamped from
``driver/input`` (geometry_msgs/Vector3Stamped, what the ``driver``
executable publishes), or as targets from ``cmd_vel`` (geometry_msgs/TwistStamped:
linear.x target speed, angular.z target yaw rate) and ``drive``
(ackermann_msgs/AckermannDriveStamped: speed, steering_angle, steering_angle_velocity,
acceleration; jerk is ignored). The newest source is in charge. Publishes
``reference`` (geometry_msgs/TwistStamped: linear.x = v_r cos(beta_r), linear.y =
v_r sin(beta_r), angular.z = r_r) at ``publish_rate_hz`` of the node clock; on sim time
at every ``/clock`` tick.
Offers ``~/reset`` (std_srvs/Trigger). Time keeping and the driver timeout
are :class:`~fourwd_sim.core.loop.reference_loop.ReferenceRunner`. It starts from the
speed of the first ``odom`` message it receives before its first step (a reference model
restarted under a moving car takes over at the car's speed), else from
``initial_speed``; ``odom`` is not read after that.
"""
from __future__ import annotations

import math
import time
from types import MappingProxyType
from typing import Any, Mapping

from ackermann_msgs.msg import AckermannDriveStamped
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from .common import (CLOCK_QOS, cmd_vel_mode, CmdVelSubscriber, COMMAND_QOS, DIAGNOSTICS_QOS,
                     DRIVER_INPUT_QOS, DRIVER_LEASE_S, model_from_values, note_torque_only_map,
                     REFERENCE_QOS, RejectionLog, spin_node, STATE_QOS, TopicWatch,
                     ValidatedParameters, warn_throttled)
from .. import topics
from ..core.control.reference import ReferenceGenerator
from ..core.loop.driver_inputs import (acceleration_problem, demand_problem, steering_problem,
                                       target_clamp_note, target_problem)
from ..core.loop.reference_loop import ReferenceRunner, STAMP_EPS_S
from ..core.loop.timekeeping import Throttle
from ..errors import InputError
from ..messages import (diagnostic_array, drive_target, fill_reference, odometry_twist,
                        stamp_to_seconds, twist_target)
from ..params.node_settings import NODE_SPECS


#: The plain driver topics are one source (steering and acceleration from one driver).
#: driver/steering, driver/acceleration and driver/input: one source (the driver)
DRIVER_SOURCE = 'driver/*'


class ReferenceModelNode(Node):
    """Integrates the chapter 3 model from the driver's demands."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('reference_model', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['reference_model'],
                                           lambda v: model_from_values(v), self._on_params)
        v = self._params.values
        self._sim = bool(self.get_parameter('use_sim_time').value)
        self._runner = ReferenceRunner(
            ReferenceGenerator(model_from_values(v), v['initial_speed']),
            1.0 / v['publish_rate_hz'], v['driver_timeout_s'], v['driver_timeout_deceleration'],
            v['max_acceleration'], wait_for_first_demand=self._sim and v['wait_for_driver'])
        self._gen = self._runner.gen
        self._map = note_torque_only_map(self, self._gen.torque_only_map)
        self._rejections = RejectionLog(self)
        self._target = None                  # newest node-clock time to advance to (s)
        self._was_stale = False
        self._msg = TwistStamped()
        self._msg.header.frame_id = topics.BASE_FRAME   # the reference is in the car frame
        self._pub = self.create_publisher(TwistStamped, topics.REFERENCE, REFERENCE_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        self._input_topic = self.resolve_topic_name(topics.DRIVER_INPUT)
        self._drivers_alive: int | None = None     # None: no liveliness news yet
        self._source = ''
        self._switch_log = Throttle(5.0)
        self.topic_watch = watch = TopicWatch(self)
        self._cmd_vel = CmdVelSubscriber(self, topics.CMD_VEL, self._on_cmd_vel, COMMAND_QOS,
                                         cmd_vel_mode(self, v), watch)
        for topic, kind, callback, qos in (
                (topics.DRIVER_STEERING, Float64, self._on_steering, COMMAND_QOS),
                (topics.DRIVER_ACCELERATION, Float64, self._on_accel, COMMAND_QOS),
                (topics.DRIVER_INPUT, Vector3Stamped, self._on_input, DRIVER_INPUT_QOS),
                (topics.DRIVE, AckermannDriveStamped, self._on_drive, COMMAND_QOS)):
            watch.expect(topic, kind)
            events = watch.events(topic)
            if topic == topics.DRIVER_INPUT:
                events.liveliness = self._on_driver_liveliness
            self.create_subscription(kind, topic, callback, qos, event_callbacks=events)
        self.create_service(Trigger, topics.NODE_RESET, self._on_reset)
        self.create_service(Trigger, topics.NODE_RESET_AT_REST, self._on_reset_at_rest)
        self._odom_speed: float | None = None      # the car's speed before the first step
        self._odom_t = -math.inf                    # and its stamp
        self._odom_topic = self.resolve_topic_name(topics.ODOM)
        self._odom_wanted = True                    # until the first step
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, STATE_QOS, raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self._sim:
            # one step per /clock tick, from the tick itself (not from a timer
            # on the node clock, whose firing depends on scheduling)
            self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, CLOCK_QOS)
            # re-checks a step that waits for a stamped demand (its source may have gone)
            self.create_timer(0.02, self._advance, clock=steady)
        else:
            self.create_timer(self._runner.period_s, self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)

    @property
    def applied(self) -> Mapping[str, Any]:
        """Return what the node applies now, by parameter name (read-only); ``model``: the car."""
        r = self._runner
        return MappingProxyType({
            'model': self._gen.params, 'initial_speed': self._gen.initial_speed_m_s,
            'max_acceleration': r.max_accel_m_s2, 'driver_timeout_s': r.timeout_s,
            'driver_timeout_deceleration': r.decel_m_s2})

    def _on_params(self, values: dict[str, Any]) -> None:
        r = self._runner
        self._gen.set_params(model_from_values(values))
        self._map = note_torque_only_map(self, self._gen.torque_only_map, self._map)
        self._gen.initial_speed_m_s = values['initial_speed']     # from the next reset on
        r.configure(values['driver_timeout_s'], values['driver_timeout_deceleration'],
                    values['max_acceleration'])

    # -- demands ------------------------------------------------------------
    def _now(self) -> float:
        if self._sim:
            return self._target if self._target is not None else 0.0
        return self.get_clock().now().nanoseconds * 1e-9

    def _note_clamp(self, topic: str, target: Any) -> None:
        note = target_clamp_note(target, self._gen.params.reference.max_speed)
        if note:
            warn_throttled(self, self._switch_log, topic, note)

    def _in_charge(self, source: str) -> None:
        """Log a switch of the source the reference follows (once per switch, throttled)."""
        if source != self._source:
            if self._source and self._switch_log.should_log('source', source, time.monotonic()):
                self.get_logger().info(f"now following '{source}' (was '{self._source}')")
            self._source = source

    def _on_cmd_vel(self, msg: Any) -> None:
        target = twist_target(msg)
        t = msg.twist if hasattr(msg, 'twist') else msg
        problem = target_problem(target, f'target ({t.linear.x!r} m/s, {t.angular.z!r} rad/s)')
        if problem:
            self._rejections.reject(topics.CMD_VEL, problem)
            return
        self._note_clamp(topics.CMD_VEL, target)
        self._in_charge(topics.CMD_VEL)
        self._runner.demand_target(self._now(), target)
        self._advance()

    def _on_drive(self, msg: AckermannDriveStamped) -> None:
        d = msg.drive
        target = drive_target(d)
        problem = target_problem(target, f'drive (speed {d.speed!r} m/s, steering '
                                 f'{d.steering_angle!r} rad, ...)', d.steering_angle)
        if problem:
            self._rejections.reject(topics.DRIVE, problem)
            return
        self._note_clamp(topics.DRIVE, target)
        self._in_charge(topics.DRIVE)
        self._runner.demand_target(self._now(), target)
        self._advance()

    def _on_steering(self, msg: Float64) -> None:
        problem = steering_problem(msg.data)
        if problem:
            self._rejections.reject(topics.DRIVER_STEERING, problem)
            return
        self._in_charge(DRIVER_SOURCE)
        self._runner.demand(self._now(), steering=msg.data)
        self._advance()

    def _on_accel(self, msg: Float64) -> None:
        problem = acceleration_problem(msg.data)
        if problem:
            self._rejections.reject(topics.DRIVER_ACCELERATION, problem)
            return
        self._in_charge(DRIVER_SOURCE)
        self._runner.demand(self._now(), accel=msg.data)
        self._advance()

    def _on_input(self, msg: Vector3Stamped) -> None:
        s, a = msg.vector.x, msg.vector.y
        problem = demand_problem(s, a)
        if problem:
            self._rejections.reject(topics.DRIVER_INPUT, problem)
            return
        self._in_charge(DRIVER_SOURCE)
        self._runner.demand_stamped(stamp_to_seconds(msg.header.stamp), s, a)
        self._advance()

    def _on_driver_liveliness(self, event: Any) -> None:
        alive = int(event.alive_count)
        if alive == 0 and self._drivers_alive:
            self.get_logger().warning(
                f'the driver on {self._input_topic} is gone (its {DRIVER_LEASE_S:g} s '
                'liveliness lease ran out): stepping on under the driver timeout')
        self._drivers_alive = alive
        self._advance()

    def _on_odom(self, raw: bytes) -> None:
        if not self._odom_wanted:
            return                      # raw bytes, not read: almost free
        t, vx, vy, _ = odometry_twist(raw)
        if math.isfinite(vx) and math.isfinite(vy):
            self._odom_speed, self._odom_t = math.hypot(vx, vy), stamp_to_seconds(t)
            self._advance()

    # -- time ---------------------------------------------------------------
    def _on_clock(self, msg: ClockMsg) -> None:
        # a repeated tick (the loop re-announces its state) publishes again
        self._target = stamp_to_seconds(msg.clock)
        self._advance(force_publish=True)

    def _on_timer(self) -> None:
        self._target = self.get_clock().now().nanoseconds * 1e-9
        self._advance()

    def _advance(self, force_publish: bool = False) -> None:
        if self._target is None:
            return
        r = self._runner
        # a stamped source holds each step until its demand is in; a driver whose lease
        # ran out (killed) is gone though the graph still lists it (the one wall-clock
        # decision of lockstep: the reference then steps on under the driver timeout)
        stamped = self._sim and self.count_publishers(self._input_topic) > 0 and \
            self._drivers_alive != 0
        if r.t is None and self._odom_wanted and r.can_start(stamped):
            # the first step starts from the car's speed (a restart mid-run); on sim time
            # from the car's state of that very tick, so the start is deterministic. An
            # odom received proves its publisher: the graph can list it only later, and
            # meanwhile the states sent before the match (transient local) are old ones
            # (a restart took over 0.045 m/s off the coasting car's speed)
            if self._sim and self._odom_t < self._target - STAMP_EPS_S and (
                    self._odom_speed is not None
                    or self.count_publishers(self._odom_topic) > 0):
                return                  # its odom is on its way (this tick's)
            if self._odom_speed is not None:
                r.gen.reset(self._odom_speed)
            self._odom_wanted = False
        before = r.t
        try:
            sample = r.advance(self._target, stamped)
        except InputError as exc:   # cannot happen with validated inputs; never crash
            self.get_logger().error(f'reference step failed: {exc}')
            return
        if sample is None or (sample.t == before and not force_publish):
            return
        self._log_staleness()
        fill_reference(self._msg, sample)
        self._pub.publish(self._msg)

    def _log_staleness(self) -> None:
        r = self._runner
        stale = r.stale(r.t) and math.isfinite(r.accel_time)
        if stale != self._was_stale:
            self._was_stale = stale
            if stale:
                self.get_logger().warning(
                    f'no acceleration demand for {r.timeout_s:g} s: braking to standstill at '
                    f'{r.decel_m_s2:g} m/s^2 until a fresh demand arrives')
            else:
                self.get_logger().info('driver demands again: following them')

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._runner.reset()
        response.success = True
        response.message = f'reference reset to {self._gen.initial_speed_m_s:g} m/s, straight'
        return response

    def _on_reset_at_rest(self, request: Trigger.Request,
                          response: Trigger.Response) -> Trigger.Response:
        self._runner.reset(0.0)
        response.success = True
        response.message = 'reference reset to standstill, straight'
        return response

    def _publish_diagnostics(self) -> None:
        r = self._runner
        t = r.t if r.t is not None else self._now()
        watch = getattr(self, 'clock_watch', None)
        if watch is not None and watch.missing:
            level, message = DiagnosticStatus.WARN, 'use_sim_time: no /clock yet'
        elif not math.isfinite(r.accel_time):
            level, message = DiagnosticStatus.WARN, 'no driver demand yet'
        elif r.stale(t):
            level = DiagnosticStatus.WARN
            message = f'driver timeout: braking at {r.decel_m_s2:g} m/s^2'
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        kv = {'v_r': f'{r.gen.state[0]:.3f}', 'steering_demand': f'{r.steering:.4f}',
              'acceleration_demand': f'{r.accel:.3f}',
              'rejected_total': str(self._rejections.total)}
        kv.update({f'rejected[{k}]': str(n) for k, n in self._rejections.counts.items()})
        self._pub_diag.publish(diagnostic_array(
            topics.diagnostic_name(self.get_fully_qualified_name(), 'reference'), level,
            message, kv, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Console script ``reference_model``."""
    spin_node(ReferenceModelNode, args)


if __name__ == '__main__':
    main()
