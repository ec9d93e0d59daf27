"""
``simulator``: the nonlinear car (report chapter 2) as a ROS 2 node, one or several cars.

Per car (relative names; under ``<car>/`` with ``cars``) it subscribes
``cmd/steering`` (std_msgs/Float64, rad) and ``cmd/wheel_torques``
(std_msgs/Float64MultiArray, [FL, FR, RL, RR] N m), publishes ``odom``,
``joint_states`` and ``tyre_states`` and offers ``reset`` (std_srvs/Trigger,
which resets the car's reference model and controller too). ``diagnostics``
once a second; ``/clock`` in sim-time mode, where the simulator is the one
clock of the ROS graph.

Time keeping is :class:`~fourwd_sim.core.loop.timekeeping.Pacer` and
:class:`~fourwd_sim.core.loop.timekeeping.LockstepGate`; this file converts
messages and makes one core call per callback.
"""
from __future__ import annotations

import math
import time
from types import MappingProxyType
from typing import Any, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu as ImuMsg, JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from .common import (CLOCK_OUT_QOS, COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, MARKER_QOS,
                     model_from_values, refuse_second_clock, RejectionLog, spin_node,
                     STATE_OUT_QOS, STATE_QOS, TF_QOS, TopicWatch, ValidatedParameters,
                     watched)
from .. import topics
from ..core.loop.health import ERROR, HealthMonitor, OK, WARN
from ..core.loop.resets import PendingReset, PendingResets
from ..core.loop.sensors import CarSensors, Encoders, every_nth, Imu, noise_generator
from ..core.loop.stepping import check_car_names, poses_from_flat, SteppingSession
from ..core.loop.timekeeping import LOCKSTEP, LockstepGate, PACED, Pacer, Throttle, WALL
from ..core.model.vehicle import D_FX, D_FY, D_FZ, STEERING, WHEEL_NAMES
from ..description import IMU_LINK, tyre_force_geometry
from ..errors import FourWDError, InputError
from ..messages import (CarMarkers, CarStateMessages, diagnostic_array, fill_imu, set_yaw,
                        stamp, stamp_to_seconds, WHEEL_JOINTS, yaw_of)
from ..params.flat_keys import parameters_yaml
from ..params.node_settings import NODE_SPECS
from ..params.sensor_settings import ImuConfig

#: Seconds the simulator looks for another /clock publisher before it starts one.
CLOCK_DISCOVERY_S = 0.5
#: Wall seconds a loop reset may take before the simulator goes on without it.
LOOP_RESET_TIMEOUT_S = 2.0
#: Lockstep, before the first step: re-announce the state this often (late joiners).
ANNOUNCE_PERIOD_S = 0.5


class CarPort:
    """One car's topics, service and loop-reset clients in the simulator."""

    def __init__(self, node: 'SimulatorNode', index: int, car: str, v: dict[str, Any]) -> None:
        self.index = index
        self.car = car
        name = lambda n: topics.car_name(car, n)  # noqa: E731
        # every frame of this car: the namespace's prefix, then the car's name (cars)
        prefix = node.frame_prefix + (f'{car}/' if car else '')
        frame = lambda f: prefix + f  # noqa: E731
        odom_frame, base_frame = v['odom_frame_id'], v['base_frame_id']
        #: (torques, steering) as the user names them, and resolved (graph queries)
        self.cmd_names = (name(topics.CMD_TORQUES), name(topics.CMD_STEERING))
        self.cmd_topics = tuple(node.resolve_topic_name(n) for n in self.cmd_names)
        #: odom and imu resolved: who listens tells a controller on sensors (lockstep)
        self.state_topics = (node.resolve_topic_name(name(topics.ODOM)),
                             node.resolve_topic_name(name(topics.IMU)))
        #: the sensor messages of the current state, to announce it again unchanged
        self.sensor_msgs: list[tuple[Any, Any]] = []
        self.delivered_imu = False      #: an IMU sample was delivered with the current state
        self.lifted: set[str] = set()   #: wheels off the ground since the last diagnostics
        self.state = CarStateMessages(frame(odom_frame), frame(base_frame))
        self.odom = self.state.odom
        self.markers = (CarMarkers(self.odom.child_frame_id, self.odom.header.frame_id)
                        if v['publish_markers'] else None)
        self.reference_xy: tuple[float, float] | None = None
        self._sensor_setup(node, name, frame, v)
        self.pub_odom = node.create_publisher(Odometry, name(topics.ODOM), STATE_OUT_QOS)
        self.pub_joints = node.create_publisher(JointState, name(topics.JOINT_STATES),
                                                STATE_OUT_QOS)
        self.pub_tyres = node.create_publisher(Float64MultiArray, name(topics.TYRE_STATES),
                                               STATE_OUT_QOS)
        watch = node.topic_watch
        for topic, kind, callback in (
                (topics.CMD_STEERING, Float64, lambda m: node.on_steering(index, m)),
                (topics.CMD_TORQUES, Float64MultiArray, lambda m: node.on_torques(index, m)),
                (topics.INITIAL_POSE, PoseWithCovarianceStamped,
                 lambda m: node.on_initial_pose(index, m))):
            watch.expect(name(topic), kind)
            node.create_subscription(kind, name(topic), callback, COMMAND_QOS,
                                     event_callbacks=watch.events(name(topic)))
        node.create_service(Trigger, name(topics.RESET),
                            lambda req, res: node.on_reset(index, req, res))
        self._node = node
        self._reference_topic = name(topics.REFERENCE)
        self._sub_reference = None
        self.reference_seen = False     #: its reference model published (lockstep, sensors)
        if v['publish_clock'] and v['real_time_factor'] == 0.0 and self.imu is not None:
            node.create_subscription(TwistStamped, self._reference_topic, self._seen_reference,
                                     STATE_QOS, raw=True)
        if self.markers is not None:
            self.pub_markers = node.create_publisher(MarkerArray, name(topics.VISUALIZATION),
                                                     MARKER_QOS)
        self.loop_reset = [node.create_client(Trigger, name(s))
                           for s in topics.LOOP_RESET_SERVICES]
        self.loop_reset_at_rest = [node.create_client(Trigger, name(s))
                                   for s in topics.LOOP_RESET_AT_REST_SERVICES]
        self.received = {topics.CMD_STEERING: 0, topics.CMD_TORQUES: 0}

    def _sensor_setup(self, node: 'SimulatorNode', name: Any, frame: Any,
                      v: dict[str, Any]) -> None:
        """Set up the IMU and encoders of this car, when configured (off by default)."""
        rate = v['publish_rate_hz']
        self.imu: Imu | None = None
        self.encoders: Encoders | None = None
        imu_every = encoder_every = 1
        cfg = ImuConfig.from_values(v)
        if cfg is not None:
            self.imu = Imu(cfg, node.session_gravity, noise_generator(v['sensors.seed'],
                                                                      self.index))
            imu_every = every_nth(cfg.rate_hz, rate, 'sensors.imu.rate_hz')
            self.imu_msg = ImuMsg()
            self.imu_msg.header.frame_id = frame(IMU_LINK)
            self.imu_msgs = [self.imu_msg]
            self.pub_imu = node.create_publisher(ImuMsg, name(topics.IMU), STATE_OUT_QOS)
        if v['sensors.encoder.rate_hz'] > 0.0:
            self.encoders = Encoders(v['sensors.encoder.ticks_per_rev'])
            encoder_every = every_nth(v['sensors.encoder.rate_hz'], rate,
                                      'sensors.encoder.rate_hz')
            self.enc_msg = JointState(name=list(WHEEL_JOINTS))
            self.pub_enc = node.create_publisher(JointState, name(topics.WHEEL_ENCODERS),
                                                 STATE_OUT_QOS)
        if self.imu is not None and self.encoders is not None:
            self.est_msg = Odometry()
            self.est_msg.header.frame_id = frame(topics.ESTIMATED_FRAME)
            self.est_msg.child_frame_id = self.odom.child_frame_id
            self.pub_est = node.create_publisher(Odometry, name(topics.ODOM_ESTIMATED),
                                                 STATE_OUT_QOS)
        self._sensor_pubs = [pub for pub in (getattr(self, 'pub_imu', None),
                                             getattr(self, 'pub_enc', None)) if pub is not None]
        self.sensors_heard = False      #: every subscriber had the current state's samples
        p = model_from_values(v)
        self._sim_stamps = bool(v['publish_clock'])      # stamps are the simulated time
        self.sensors = CarSensors(self.imu, imu_every, self.encoders, encoder_every,
                                  0.5 * (p.front_static_radius + p.rear_static_radius),
                                  1.0 / rate)

    def publish_sensors(self, session: SteppingSession, t) -> None:
        """Sample and deliver this car's sensors at the published state stamped t."""
        # the sensors keep time on the simulated clock (on the wall clock a late tick would
        # turn into a wrong encoder speed); each message carries the stamp of the state it
        # read, exactly (wall stamps do not survive floats)
        t_s = stamp_to_seconds(t) if self._sim_stamps else session.time_s
        got = self.sensors.sample(session, self.index, t_s, t)
        out: list[tuple[Any, Any]] = []
        for i, (sample, taken) in enumerate(got.imu):
            if i == len(self.imu_msgs):         # kept: one message per sample due at once
                self.imu_msgs.append(ImuMsg())
                self.imu_msgs[i].header.frame_id = self.imu_msg.header.frame_id
            m = self.imu_msgs[i]
            fill_imu(m, sample, self.imu.config)
            m.header.stamp = taken
            out.append((self.pub_imu, m))
        if got.encoder is not None:
            self.enc_msg.header.stamp = t
            self.enc_msg.position = list(got.encoder.angles)
            self.enc_msg.velocity = list(got.encoder.speeds)
            out.append((self.pub_enc, self.enc_msg))
        if got.estimate is not None:
            est, m = got.estimate, self.est_msg
            m.header.stamp = t
            m.pose.pose.position.x, m.pose.pose.position.y = est.x, est.y
            set_yaw(m.pose.pose.orientation, est.yaw)
            m.twist.twist.linear.x = est.speed
            m.twist.twist.angular.z = est.yaw_rate
            out.append((self.pub_est, m))
        self.sensor_msgs = out
        self.delivered_imu = bool(got.imu)
        self.announce_sensors()

    def announce_sensors(self) -> None:
        """Publish the sensor messages of the current state (again: the same messages)."""
        for pub, msg in self.sensor_msgs:
            pub.publish(msg)
        # who got them: a node in the graph but not matched yet missed them
        self.sensors_heard = all(pub.get_subscription_count() >= self._node.count_subscribers(
            pub.topic_name) for pub in self._sensor_pubs)

    def reset_sensors(self) -> None:
        """Forget the estimate (the car was reset or placed): it restarts at the new pose."""
        self.sensors.reset_estimate()

    def on_sensors_only(self) -> bool:
        """
        Tell whether this car's torque command comes from nodes that read its IMU, not odom.

        Such a source (``controller`` with ``feedback: sensors``) answers the states that
        deliver an IMU sample; in lockstep the other states are not waited on.
        """
        node = self._node
        who = lambda infos: {(i.node_namespace, i.node_name) for i in infos}  # noqa: E731
        sources = who(node.get_publishers_info_by_topic(self.cmd_topics[0]))
        odom, imu = (who(node.get_subscriptions_info_by_topic(t)) for t in self.state_topics)
        return bool(sources) and sources <= imu and not sources & odom

    def _seen_reference(self, raw: bytes) -> None:
        self.reference_seen = True

    def _on_reference(self, msg: TwistStamped) -> None:
        self.reference_xy = (msg.twist.linear.x, msg.twist.linear.y)

    def publish(self, session: SteppingSession, t, tf: list | None) -> None:
        """Publish this car's state stamped t; its odom -> base_link goes into ``tf``."""
        m = self.state
        tyres = watched(self.pub_tyres)
        m.fill(session, self.index, t, tyres)
        if tf is not None:
            tf.append(m.tf)
        self.pub_odom.publish(m.odom)
        self.pub_joints.publish(m.joints)
        if tyres:
            self.pub_tyres.publish(m.tyres)

    def publish_markers(self, session: SteppingSession, t) -> None:
        """
        Publish the visualization of the current state (tyre forces from tyre_states).

        Only while something subscribes to it: building the markers and taking the
        reference (for its arrow) cost more than the rest of a lockstep step together. The
        path trail is kept meanwhile, so a viewer that comes later sees the whole path.
        """
        k = self.index
        seen = watched(self.pub_markers)
        if seen != (self._sub_reference is not None):
            if seen:
                self._sub_reference = self._node.create_subscription(
                    TwistStamped, self._reference_topic, self._on_reference, STATE_QOS)
            else:
                self._node.destroy_subscription(self._sub_reference)
                self._sub_reference, self.reference_xy = None, None
        if not seen:
            self.markers.record(session.state(k))
            return
        d = session.tyre_diagnostics(k)
        p = session.params
        mu_peak = p.tyre.peak_mu
        steering = float(session.achieved_input(k)[STEERING])   # the wheels drawn where they are
        arrows, circles = tyre_force_geometry(p.vehicle, steering, d[:, D_FX], d[:, D_FY],
                                              mu_peak * d[:, D_FZ])
        self.markers.fill(t, arrows, circles, session.state(k), self.reference_xy)
        self.pub_markers.publish(self.markers.array)


class SimulatorNode(Node):
    """Thin shell: messages in, one core call per tick, messages out."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('simulator', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['simulator'], self._validate,
                                           self._on_params)
        v = self._params.values
        self.session_gravity = model_from_values(v).vehicle.gravity
        self._sim_mode = bool(v['publish_clock'])
        if self.get_parameter('use_sim_time').value and not self._sim_mode:
            raise FourWDError('use_sim_time: true needs publish_clock: true on the simulator '
                              '(it is the clock; nothing else publishes /clock)')
        cars = v['cars']
        self._period_s = 1.0 / v['publish_rate_hz']
        self._session = SteppingSession(model_from_values(v), 1.0 / v['physics_rate_hz'],
                                        v['initial_speed'], v['command_timeout_s'],
                                        poses_from_flat(v['initial_poses'], max(len(cars), 1)))
        # loaded before time is anchored: the first tick is then not 0.4 s late
        self._session.warm_up()
        self._pacer = Pacer(self._period_s, self._sim_mode, v['real_time_factor'],
                            time.monotonic())
        self._gate = LockstepGate(self._session.n_cars)
        self._rejections = RejectionLog(self)
        self._warn = Throttle(5.0)
        self._health = HealthMonitor(time.monotonic())
        self._resets = PendingResets(LOOP_RESET_TIMEOUT_S)
        self._announced = -1.0          # steady time of the last publish (or announcement)
        self._stepped_at = -1.0         # and of the last new state
        self._sensors_only = [False] * self._session.n_cars   # cars commanded from sensors
        self._sources_checked = -1.0
        self._ended = False
        self._pub_clock = None
        if self._sim_mode:
            refuse_second_clock(self, topics.CLOCK, CLOCK_DISCOVERY_S, own_publisher=False)
            self._pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, CLOCK_OUT_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        self.topic_watch = TopicWatch(self)
        self.frame_prefix = v['frame_prefix'] or topics.default_frame_prefix(
            self.get_namespace())
        self._ports = [CarPort(self, k, car, v) for k, car in enumerate(cars or [''])]
        self._pub_tf = (self.create_publisher(TFMessage, topics.TF, TF_QOS)
                        if v['publish_tf'] else None)
        # markers every n-th publish, the cars spread over the n publishes: 16 cars' markers
        # at once would delay that tick's odometry by milliseconds
        self._markers_every = max(1, round(v['publish_rate_hz'] / v['markers_rate_hz']))
        self._publishes = 0
        if v['publish_map_odom_tf']:
            self._publish_map_odom(v['map_frame_id'])

        # what the cars are, for bags: identify and analyze read it from there
        self._pub_params = self.create_publisher(String, topics.MODEL_PARAMETERS, LATCHED_QOS)
        self._pub_params.publish(String(data=parameters_yaml(self._session.params)))
        # Pacing runs on the steady clock: wall-time jumps must not move physics.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(self._pacer.timer_period_s(), self._on_timer,
                                        clock=self._steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)
        self._publish()  # the initial state (and /clock = 0) right away
        rtf = self._pacer.real_time_factor
        mode = {WALL: 'wall clock', PACED: f'sim time, real_time_factor {rtf:g}',
                LOCKSTEP: 'sim time, lockstep'}[self._pacer.mode]
        self.get_logger().info(
            f"simulating {len(self._ports)} car(s) at {v['physics_rate_hz']} Hz, publishing "
            f"at {v['publish_rate_hz']} Hz, {mode}, surface {self._session.params.tyre.surface}")

    # -- parameters ---------------------------------------------------------
    @property
    def applied(self) -> Mapping[str, Any]:
        """Return what the node applies now, by parameter name (read-only); ``model``: the car."""
        s = self._session
        return MappingProxyType({
            'model': s.params, 'command_timeout_s': s.command_timeout_s,
            'initial_speed': s.initial_speed_m_s,
            'real_time_factor': self._pacer.real_time_factor,
            'end_time_s': self._params.values['end_time_s'],
            'initial_poses': [float(c) for pose in s.poses for c in pose]})

    @staticmethod
    def _validate(values: dict[str, Any]) -> None:
        model_from_values(values)
        topics.check_frame_prefix(values['frame_prefix'])
        ratio = values['physics_rate_hz'] / values['publish_rate_hz']
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise FourWDError(
                f"publish_rate_hz: {values['publish_rate_hz']} must divide physics_rate_hz "
                f"{values['physics_rate_hz']}")
        if not values['publish_clock'] and values['end_time_s'] > 0.0:
            raise FourWDError('end_time_s: needs publish_clock: true (wall-clock time cannot '
                              'stop)')
        if not values['publish_clock'] and values['real_time_factor'] != 1.0:
            raise FourWDError(f"real_time_factor: {values['real_time_factor']:g} needs "
                              'publish_clock: true (wall-clock mode runs at 1)')
        check_car_names(values['cars'])
        for key in ('sensors.imu.rate_hz', 'sensors.encoder.rate_hz'):
            if values[key] > 0.0:
                every_nth(values[key], values['publish_rate_hz'], key)
        poses_from_flat(values['initial_poses'], max(len(values['cars']), 1))

    def _on_params(self, values: dict[str, Any]) -> None:
        s = self._session
        params = model_from_values(values)
        if params != s.params:
            s.set_params(params)
            s.warm_up()         # actuators switched on or off: another kernel
            self._pub_params.publish(String(data=parameters_yaml(params)))
            self.get_logger().info(f'parameters changed; surface {params.tyre.surface}')
        s.command_timeout_s = values['command_timeout_s']
        s.initial_speed_m_s = values['initial_speed']            # from the next reset on
        s.poses = poses_from_flat(values['initial_poses'], s.n_cars)
        if values['real_time_factor'] != self._pacer.real_time_factor:
            self._pacer.set_real_time_factor(values['real_time_factor'], s.time_s,
                                             time.monotonic())
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(self._pacer.timer_period_s(), self._on_timer,
                                            clock=self._steady)
            self.get_logger().info(f'real_time_factor {self._pacer.real_time_factor:g}')

    # -- commands -----------------------------------------------------------
    def on_steering(self, car: int, msg: Float64) -> None:
        """Take a steering command for a car."""
        port = self._ports[car]
        port.received[topics.CMD_STEERING] += 1
        try:
            self._session.set_steering(car, msg.data)
        except InputError as exc:
            self._rejections.reject(port.cmd_names[1], str(exc))
            return
        self._gate.steering(car)
        self._maybe_step()

    def on_torques(self, car: int, msg: Float64MultiArray) -> None:
        """Take a torque command for a car."""
        port = self._ports[car]
        port.received[topics.CMD_TORQUES] += 1
        try:
            self._session.set_torques(car, msg.data, self._session.time_s)
        except InputError as exc:
            self._rejections.reject(port.cmd_names[0], str(exc))
            return
        self._gate.torques(car)
        self._maybe_step()

    # -- time ---------------------------------------------------------------
    def _publisher_counts(self) -> tuple[list[int], list[int]]:
        tq = [self.count_publishers(p.cmd_topics[0]) for p in self._ports]
        st = [self.count_publishers(p.cmd_topics[1]) for p in self._ports]
        return tq, st

    def _maybe_step(self) -> None:
        if self._pacer.mode != LOCKSTEP or self._resets:
            return
        ready = self._gate.decided()
        if ready is None:
            ready = self._gate.ready(*self._publisher_counts())
        if ready:
            self._step_one_period()

    def _at_end(self) -> bool:
        end = self._params.values['end_time_s']
        if end > 0.0 and self._session.time_s >= end - 1e-9:
            if not self._ended:
                self._ended = True
                self.get_logger().info(f'end_time_s reached: holding at t = '
                                       f'{self._session.time_s:.3f} s')
            return True
        return False

    def _step_one_period(self) -> None:
        if self._at_end():
            return
        self._session.advance_to(self._session.time_s + self._period_s)
        self._gate.stepped()
        self._publish()
        self._excuse_sensor_states()

    def _excuse_sensor_states(self) -> None:
        """
        Lockstep: a car commanded from its sensors owes no answer to a state without IMU.

        Its controller answers each IMU sample; the states in between (the IMU's dead time
        at the start, a slower IMU) step on with the held command once the car's reference
        model has published (so that the loop does not start without it) and every node in
        the graph on its imu and wheel_encoders was matched when they went out (one that
        missed them gets them when the state is announced again).
        """
        for k, port in enumerate(self._ports):
            if self._sensors_only[k] and port.reference_seen and not port.delivered_imu \
                    and port.sensors_heard:
                self._gate.forgive(k)

    def _on_timer(self) -> None:
        now = time.monotonic()
        mode = self._pacer.mode
        if mode == WALL:
            # whole steps up to the wall clock: simulated time never drifts
            self._session.advance_to(self._pacer.target(now))
            self._publish()
        elif mode == PACED:
            if self._resets:
                self._pacer.rebase(self._session.time_s, now)   # held until the loop reset
            for _ in range(self._pacer.periods_due(self._session.time_s, now)):
                self._step_one_period()
        else:
            self._lockstep_housekeeping(now)
        self._finish_resets(now)

    def _lockstep_housekeeping(self, now: float) -> None:
        """Wait in lockstep: a command source may have gone, late joiners need the state."""
        if self._resets or self._at_end():
            return
        if any(p.imu is not None for p in self._ports) and now - self._stepped_at >= 0.1 and \
                now - self._sources_checked >= ANNOUNCE_PERIOD_S:
            # who commands which car from its sensors (a graph query: only while waiting)
            self._sources_checked = now
            self._sensors_only = [p.on_sensors_only() for p in self._ports]
            self._excuse_sensor_states()
        tq, st = self._publisher_counts()
        if self._gate.ready(tq, st):
            self._step_one_period()     # the one that had not answered is gone
            return
        if now - self._announced >= ANNOUNCE_PERIOD_S:
            # show the state waited on again, unchanged: a node started late (or again)
            # receives it and answers; the others know its stamp and ignore it
            self._publish(again=True)
        if now - self._stepped_at < 1.0:
            return                      # stepping normally
        waiting = self._gate.waiting_for(tq, st)
        if self._warn.should_log('lockstep', 'waiting', now):
            who = (', '.join(self._ports[k].cmd_topics[0] for k in waiting) if waiting
                   else f'a publisher on {self._ports[0].cmd_topics[0]}')
            hint = ''
            if waiting and self._gate.steps == 0:
                # the usual reason at the start: a reference model waits for its driver
                hint = (' (its controller waits for its reference; a reference model waits '
                        'for its driver unless wait_for_driver:=false)')
            self.get_logger().info(f'lockstep at t = {self._session.time_s:.3f} s: waiting '
                                   f'for {who}{hint}')

    def _publish(self, again: bool = False) -> None:
        """Publish the current state (``again``: the same messages, sensors not sampled)."""
        s = self._session
        if self._sim_mode:
            t = stamp(s.time_s)
            self._pub_clock.publish(ClockMsg(clock=t))
        else:
            t = self.get_clock().now().to_msg()
        tf: list | None = [] if self._pub_tf is not None and watched(self._pub_tf) else None
        for port in self._ports:
            port.publish(s, t, tf)
            if not again:
                self._note_lift_off(port)
            if again:
                port.announce_sensors()
            elif port.imu is not None or port.encoders is not None:
                port.publish_sensors(s, t)
        if tf:
            self._pub_tf.publish(TFMessage(transforms=tf))
        for port in self._ports:
            if port.markers is not None and (self._publishes + port.index) % \
                    self._markers_every == 0:
                port.publish_markers(s, t)
        self._publishes += 1
        self._announced = time.monotonic()
        if not again:
            self._stepped_at = self._announced

    def _note_lift_off(self, port: CarPort) -> None:
        """Remember (and say, throttled) which wheels of a car are off the ground now."""
        up = [w.upper() for w, off in zip(WHEEL_NAMES, self._session.lifted(port.index)) if off]
        if up:
            who = f"{port.car + ' ' if port.car else ''}"
            if not port.lifted and self._warn.should_log('lift-off', port.car, time.monotonic()):
                self.get_logger().warning(
                    f"{who}{', '.join(up)} off the ground at t = {self._session.time_s:.3f} s "
                    '(load transfer: the loads are clamped at 0; no pitch or roll over)')
            port.lifted.update(f'{who}{w}' for w in up)

    def _publish_map_odom(self, map_frame: str) -> None:
        """Publish a static identity map -> odom of every car, latched on /tf_static."""
        self._pub_tf_static = self.create_publisher(TFMessage, topics.TF_STATIC, LATCHED_QOS)
        transforms = []
        for port in self._ports:
            tr = TransformStamped()
            tr.header.stamp = stamp(0.0) if self._sim_mode else self.get_clock().now().to_msg()
            tr.header.frame_id = map_frame
            tr.child_frame_id = port.odom.header.frame_id
            tr.transform.rotation.w = 1.0
            transforms.append(tr)
        self._pub_tf_static.publish(TFMessage(transforms=transforms))

    # -- reset ------------------------------------------------------------
    def on_reset(self, car: int, request: Trigger.Request,
                 response: Trigger.Response) -> Trigger.Response:
        """Reset a car and its loop (reference model, controller)."""
        names = self._begin_reset(car, None)
        response.success = True
        response.message = ('car reset to its initial state'
                            + (f"; reset {', '.join(names)}" if names else ''))
        return response

    def on_initial_pose(self, car: int, msg: PoseWithCovarianceStamped) -> None:
        """Place a car at a pose (RViz's 2D Pose Estimate), at rest; the loop restarts."""
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = yaw_of(q)
        port = self._ports[car]
        frame = msg.header.frame_id
        allowed = {'', port.odom.header.frame_id, self._params.values['map_frame_id']}
        if not all(math.isfinite(c) for c in (p.x, p.y, yaw)) or frame not in allowed:
            self._rejections.reject(topics.car_name(port.car, topics.INITIAL_POSE),
                                    f'pose ({p.x!r}, {p.y!r}, yaw {yaw!r}) in frame {frame!r}: '
                                    f'needs finite values in one of {sorted(allowed)}')
            return
        self._begin_reset(car, (p.x, p.y, yaw))
        self.get_logger().info(f'{port.car or "car"} placed at x {p.x:.3f} m, y {p.y:.3f} m, '
                               f'yaw {yaw:.3f} rad, at rest')

    def _begin_reset(self, car: int, pose) -> list[str]:
        """Reset a car's loop, then the car (at ``pose`` at rest, or its initial state)."""
        port = self._ports[car]
        clients = port.loop_reset if pose is None else port.loop_reset_at_rest
        ready = [c for c in clients if c.service_is_ready()]
        futures = [c.call_async(Trigger.Request()) for c in ready]
        speed = None if pose is None else 0.0
        if self._pacer.mode == WALL:
            self._session.reset(car, pose, speed)
            port.reset_sensors()
            self._publish()                 # wall stamps: the reset state at once
        else:
            # sim time: the loop is reset, then one period on, the reset state is
            # published at the new stamp; in lockstep nothing steps before that
            self._resets.add(car, PendingReset(futures, time.monotonic(), pose, speed))
            for f in futures:
                f.add_done_callback(lambda _f: self._finish_resets(time.monotonic()))
            self._finish_resets(time.monotonic())
        self._health.forget_failures()
        return [c.srv_name for c in ready]

    def _finish_resets(self, now: float) -> None:
        """Lockstep: once every loop reset answered, one step puts the car(s) at rest."""
        resets = self._resets.take_due(now)
        if not resets:
            return
        # a new stamp for the reset state: time moves on one period, never back
        self._session.advance_to(self._session.time_s + self._period_s)
        for car, r in resets.items():
            self._session.reset(car, r.pose, r.speed_m_s)
            self._ports[car].reset_sensors()
        self._gate.stepped()
        self._pacer.rebase(self._session.time_s, now)
        self._publish()

    # -- diagnostics --------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        if self._sim_mode:
            refuse_second_clock(self, topics.CLOCK, 0.0, own_publisher=True)
        s = self._session
        counters = {f'received[{topics.car_name(p.car, k)}]': n
                    for p in self._ports for k, n in p.received.items()}
        counters.update({f'rejected[{k}]': n for k, n in self._rejections.counts.items()})
        h = self._health.report(
            time.monotonic(), s.time_s, s.steps, s.failures,
            [p.car or 'car' for p in self._ports if s.timed_out(p.index, s.time_s)],
            s.params.tyre.surface, self._rejections.total, counters,
            sorted(w for p in self._ports for w in p.lifted))
        for p in self._ports:
            p.lifted.clear()
        if h.log_error:
            self.get_logger().error(h.log_error)
        self._pub_diag.publish(diagnostic_array(
            topics.diagnostic_name(self.get_fully_qualified_name(), 'simulation'),
            _LEVELS[h.level], h.message, h.values,
            stamp(s.time_s) if self._sim_mode else self.get_clock().now().to_msg()))


_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}


def main(args: list[str] | None = None) -> None:
    """Console script ``simulator``."""
    spin_node(SimulatorNode, args)


if __name__ == '__main__':
    main()
