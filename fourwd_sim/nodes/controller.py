"""
``controller``: makes the simulated car follow the reference (report Figure 1).

Subscribes ``reference`` (TwistStamped), ``odom`` and ``joint_states`` (ground truth);
with ``feedback: sensors`` instead ``imu`` and ``wheel_encoders``, what the real car has,
from which a :class:`~fourwd_sim.core.control.observer.SideSlipObserver` estimates v and beta.
Publishes ``cmd/steering``, ``cmd/wheel_torques`` and ``tracking_error``
(geometry_msgs/Vector3Stamped, the state's stamp: x = v_r - v (m/s),
y = beta_r - beta (rad), z = r_r - r (rad/s), of the state the law used). Offers
``~/reset``.

The law (:class:`fourwd_sim.core.control.tracking.TrackingController`) answers
every odometry message once; which reference goes with it, and when, is
:class:`fourwd_sim.core.loop.control_loop.ControlScheduler` (on sim time: the
reference of the same stamp, however long it takes). The acceleration
feed-forward comes from the reference alone.
"""
from __future__ import annotations

import math
import time
from types import MappingProxyType
from typing import Any, Mapping

from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from .common import (COMMAND_OUT_QOS, model_from_values, note_torque_only_map, REFERENCE_QOS,
                     RejectionLog, spin_node, STATE_QOS, TopicWatch, ValidatedParameters,
                     watched)
from .. import topics
from ..core.control.observer import SideSlipObserver
from ..core.control.tracking import TrackingController
from ..core.loop.control_loop import ControlScheduler, Job
from ..core.loop.observer_feed import Estimate, ObserverFeed
from ..core.loop.timekeeping import arrival_time
from ..core.model.vehicle import speed_and_side_slip
from ..errors import InputError
from ..messages import (imu_reading, joint_velocities, odometry_twist, stamp_to_seconds,
                        twist_stamped)
from ..params.controller_gains import CONTROLLER_SPECS, ControllerConfig
from ..params.node_settings import NODE_SPECS


def config_from_values(values: dict[str, Any]) -> ControllerConfig:
    """Build the ControllerConfig from node parameters (``controller.*``, control_rate_hz)."""
    kw = {s.key.partition('.')[2]: values[s.key] for s in CONTROLLER_SPECS}
    return ControllerConfig(control_period_s=1.0 / values['control_rate_hz'], **kw)


class ControllerNode(Node):
    """Thin shell: messages to arrays, one law update per scheduled job, arrays to messages."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('controller', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['controller'], self._validate,
                                           self._on_params)
        v = self._params.values
        self._law = TrackingController(model_from_values(v), config_from_values(v))
        self._map = note_torque_only_map(self, self._law.torque_only_map)
        self._sim = bool(self.get_parameter('use_sim_time').value)
        self._sched = ControlScheduler(self._sim, v['control_rate_hz'], v['reference_timeout_s'])
        self._rejections = RejectionLog(self)
        self._steering = 0.0
        self._ref_topic = self.resolve_topic_name(topics.REFERENCE)
        self._pub_steer = self.create_publisher(Float64, topics.CMD_STEERING, COMMAND_OUT_QOS)
        self._pub_torque = self.create_publisher(Float64MultiArray, topics.CMD_TORQUES,
                                                 COMMAND_OUT_QOS)
        self._pub_err = self.create_publisher(Vector3Stamped, topics.TRACKING_ERROR, STATE_QOS)
        # raw: the callbacks read the few fields they use from the bytes (messages.py)
        self.topic_watch = watch = TopicWatch(self)
        watch.expect(topics.REFERENCE, TwistStamped)
        self.create_subscription(
            TwistStamped, topics.REFERENCE, self._on_reference,
            REFERENCE_QOS if self._sim else STATE_QOS, raw=True,
            event_callbacks=watch.events(topics.REFERENCE, offer='reliable, transient local'
                                         if self._sim else 'reliable, volatile'))
        self._feed: ObserverFeed | None = None
        if v['feedback'] == 'sensors':
            self._feed = ObserverFeed(SideSlipObserver(self._law.params), self._sim)
            self.create_subscription(Imu, topics.IMU, self._on_imu, STATE_QOS)
            self.create_subscription(JointState, topics.WHEEL_ENCODERS, self._on_encoders,
                                     STATE_QOS)
            self.get_logger().info(f'feedback from {topics.IMU} and {topics.WHEEL_ENCODERS} '
                                   'through the side-slip observer')
        else:
            self.create_subscription(Odometry, topics.ODOM, self._on_odom, STATE_QOS, raw=True)
            self.create_subscription(JointState, topics.JOINT_STATES, self._on_joints,
                                     STATE_QOS, raw=True)
        self.create_service(Trigger, topics.NODE_RESET, self._on_reset)
        self._err = Vector3Stamped()
        self._torque_msg = Float64MultiArray()
        if self._sim:
            # a state waiting for its reference is answered once the reference
            # model is gone from the graph: re-check now and then
            self.create_timer(0.02, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    @staticmethod
    def _validate(values: dict[str, Any]) -> None:
        model_from_values(values)
        config_from_values(values)

    @property
    def applied(self) -> Mapping[str, Any]:
        """Return what the node applies now, by name (read-only); ``model``, ``config``."""
        return MappingProxyType({
            'model': self._law.params, 'config': self._law.config,
            'control_rate_hz': self._sched.rate.rate_hz,
            'reference_timeout_s': self._sched.reference_timeout_s})

    def _on_params(self, values: dict[str, Any]) -> None:
        params = model_from_values(values)
        if params != self._law.params:
            self._law.set_params(params)
            self._map = note_torque_only_map(self, self._law.torque_only_map, self._map)
            if self._feed is not None:
                self._feed.observer.set_params(params)
        config = config_from_values(values)
        if config != self._law.config:
            self._law.set_config(config)
        self._sched.configure(values['control_rate_hz'], values['reference_timeout_s'])

    # -- inputs -------------------------------------------------------------
    def _now(self) -> float:
        return time.monotonic()

    def _reference_present(self) -> bool:
        return not self._sim or self.count_publishers(self._ref_topic) > 0

    def _on_reference(self, raw: bytes, info: dict[str, int]) -> None:
        stamp, vx, vy, r = twist_stamped(raw)
        if not all(math.isfinite(x) for x in (vx, vy, r)):
            self._rejections.reject(topics.REFERENCE, 'non-finite reference')
            return
        v_r, beta_r = speed_and_side_slip(vx, vy)
        # its age counts from its arrival: a backlog of references queued while
        # this process was held up must not look fresh (wall-clock timeout)
        arrived = arrival_time(self._now(), time.time(),
                               info.get('received_timestamp', 0) * 1e-9)
        self._sched.reference(stamp_to_seconds(stamp), (v_r, beta_r, r), arrived)
        self._run(self._sched.poll(self._now(), self._reference_present()))

    def _on_joints(self, raw: bytes) -> None:
        stamp, velocity = joint_velocities(raw)
        if len(velocity) >= 4 and all(math.isfinite(w) for w in velocity[:4]):
            self._sched.wheels(stamp_to_seconds(stamp), velocity[:4])
            self._run(self._sched.poll(self._now(), self._reference_present()))
        else:
            self._rejections.reject(topics.JOINT_STATES, 'fewer than 4 finite wheel speeds')

    def _on_odom(self, raw: bytes) -> None:
        stamp, vx, vy, r = odometry_twist(raw)
        state = (vx, vy, r)
        if not all(math.isfinite(q) for q in state):
            self._rejections.reject(topics.ODOM, 'non-finite odometry twist')
            return
        self._run(self._sched.odometry(stamp_to_seconds(stamp), state, self._now(),
                                       self._reference_present(), ident=stamp))

    def _on_encoders(self, msg: JointState) -> None:
        if not (len(msg.velocity) >= 4 and all(math.isfinite(w) for w in msg.velocity[:4])):
            self._rejections.reject(topics.WHEEL_ENCODERS, 'fewer than 4 finite wheel speeds')
            return
        assert self._feed is not None
        if not self._sim and not self._feed.started:
            # the IMU's first sample is on its way (its dead time): the safe command
            # meanwhile. In lockstep the simulator does not wait on states without an IMU
            # sample for a controller on sensors: each IMU sample is answered, nothing else
            self._answer(Job(stamp_to_seconds(msg.header.stamp), False, (0.0, 0.0, 0.0), None,
                             None, 0.0, 0.0, ident=msg.header.stamp))
        self._estimates(self._feed.encoders(stamp_to_seconds(msg.header.stamp),
                                            msg.velocity[:4]))

    def _on_imu(self, msg: Imu) -> None:
        reading = imu_reading(msg)
        if not all(math.isfinite(q) for q in reading):
            self._rejections.reject(topics.IMU, 'non-finite IMU reading')
            return
        assert self._feed is not None
        self._estimates(self._feed.imu(stamp_to_seconds(msg.header.stamp), *reading,
                                       ident=msg.header.stamp))

    def _estimates(self, estimates: list[Estimate]) -> None:
        for e in estimates:
            self._sched.wheels(e.t, e.omega)
            self._run(self._sched.odometry(e.t, e.state, self._now(),
                                           self._reference_present(), e.ident, e.accel))

    def _poll(self) -> None:
        if self._sched.waiting:
            self._run(self._sched.poll(self._now(), self._reference_present()))

    # -- outputs ------------------------------------------------------------
    def _run(self, jobs: list[Job]) -> None:
        for job in jobs:
            self._answer(job)

    def _answer(self, job: Job) -> None:
        vx, vy, r = job.state
        if job.track:
            try:
                out = self._law.update(job.ref, job.accel_ff, vx, vy, r, job.omega, job.dt,
                                       job.accel)
            except InputError as exc:
                self._rejections.reject(topics.ODOM, str(exc))
                return
            steer, torques, err = out.steering_rad, out.torques_nm, out.error
        else:
            # no (fresh) reference: hold the steering, no torque
            self._law.reset()
            steer, torques, err = self._steering, np.zeros(4), np.zeros(3)
        self._steering = float(steer)
        if self._feed is not None:
            self._feed.commanded(self._steering, torques)
        self._pub_steer.publish(Float64(data=self._steering))
        self._torque_msg.data = [float(q) for q in torques]
        self._pub_torque.publish(self._torque_msg)
        if watched(self._pub_err):
            self._err.header.stamp = job.ident     # the odometry's own stamp, exactly
            self._err.vector.x, self._err.vector.y, self._err.vector.z = (float(e) for e in err)
            self._pub_err.publish(self._err)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._sched.reset()
        self._law.reset()
        self._steering = 0.0
        if self._feed is not None:
            self._feed.reset()
        response.success = True
        response.message = 'controller reset'
        return response


def main(args: list[str] | None = None) -> None:
    """Console script ``controller``."""
    spin_node(ControllerNode, args)


if __name__ == '__main__':
    main()
