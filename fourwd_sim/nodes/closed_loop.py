"""
``closed_loop``: simulator, reference model and controller in one process (report Figure 1).

With ``cars`` (e.g. ``[car1, car2]``) every car has its own loop, its topics and frames
under its name as the simulator names them, all on one clock and one batch integrator;
the driver script (``scenario``) drives every car.

The three nodes' cores hand their values to each other directly, once per period on sim
time: the reference at t_k from the driver's demands, the controller's command for the
state at t_k, the car integrated to t_k+1. It publishes what the three nodes publish, for
observers and bags (``/clock``, ``odom``, ``joint_states``, ``tyre_states``, ``/tf``,
``reference``, ``tracking_error``, ``cmd/*``, ``model_parameters``), takes the same
parameters, and is deterministic: with a driver script (``scenario``) played in-process,
repeated runs give bit-identical output. With ``feedback: sensors`` the controller reads
the car's IMU and encoders (``sensors.*``, as the simulator samples them, published on
``imu`` and ``wheel_encoders``) through the side-slip observer, as the ``controller``
node does: the same states as the three nodes in lockstep, bit for bit.
``real_time_factor`` paces it (1 = real time);
0 runs as fast as it can. Without a script it drives from ``driver/*``,
``cmd_vel`` and ``drive`` like the reference model (then as they arrive, not deterministic).
"""
from __future__ import annotations

import time
from typing import Any

from ackermann_msgs.msg import AckermannDriveStamped
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu as ImuMsg, JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from tf2_msgs.msg import TFMessage

from .common import (CLOCK_QOS, cmd_vel_mode, CmdVelSubscriber, COMMAND_OUT_QOS, COMMAND_QOS,
                     DIAGNOSTICS_QOS, LATCHED_QOS, model_from_values, REFERENCE_QOS,
                     RejectionLog, spin_node, STATE_QOS, TF_QOS, ValidatedParameters,
                     warn_throttled, watched)
from .controller import config_from_values
from .. import topics
from ..core.loop.driver_inputs import (acceleration_problem, demand_problem,
                                       steering_problem, target_clamp_note, target_problem)
from ..core.loop.driver_script import load_driver_script
from ..core.loop.figure1 import Figure1Loop, LoopCar
from ..core.loop.sensors import car_sensors, CarSensors, every_nth
from ..core.loop.stepping import check_car_names, poses_from_flat, SteppingSession
from ..core.loop.timekeeping import Throttle
from ..description import IMU_LINK, WHEEL_JOINTS
from ..errors import FourWDError
from ..messages import (CarStateMessages, diagnostic_array, drive_target, fill_imu,
                        fill_reference, stamp, twist_target)
from ..params.flat_keys import parameters_yaml
from ..params.node_settings import NODE_SPECS
from ..params.sensor_settings import SensorSuite

#: Wall seconds of stepping between two turns of the executor (services, parameters, Ctrl-C).
SLICE_S = 0.02
#: How long (wall s) a scripted run's end waits for its reliable readers to have it all.
FLUSH_TIMEOUT_S = 5.0


class _CarLoop:
    """One car's reference model, controller and messages inside :class:`ClosedLoopNode`."""

    def __init__(self, node: 'ClosedLoopNode', index: int, car: str, v: dict[str, Any],
                 model: Any, scripted: bool) -> None:
        self.index = index
        self._node = node
        name = lambda n: topics.car_name(car, n)  # noqa: E731
        sensed = v['feedback'] == 'sensors'
        self.loop = LoopCar(model, config_from_values(v), index, v['initial_speed'],
                            1.0 / v['publish_rate_hz'], v['driver_timeout_s'],
                            v['driver_timeout_deceleration'], v['max_acceleration'],
                            v['control_rate_hz'], v['reference_timeout_s'], sensors=sensed)
        self.runner, self.law, self.sched = self.loop.runner, self.loop.law, self.loop.sched
        odom_frame, base_frame = v['odom_frame_id'], v['base_frame_id']
        prefix = (v['frame_prefix'] or topics.default_frame_prefix(node.get_namespace())) + (
            f'{car}/' if car else '')
        self.state = CarStateMessages(prefix + odom_frame, prefix + base_frame)
        self.ref = TwistStamped()
        self.ref.header.frame_id = self.state.odom.child_frame_id
        self.err = Vector3Stamped()
        self.torques = Float64MultiArray()
        pub = node.create_publisher
        self.pub = {
            'odom': pub(Odometry, name(topics.ODOM), STATE_QOS),
            'joints': pub(JointState, name(topics.JOINT_STATES), STATE_QOS),
            'tyres': pub(Float64MultiArray, name(topics.TYRE_STATES), STATE_QOS),
            'ref': pub(TwistStamped, name(topics.REFERENCE), REFERENCE_QOS),
            'err': pub(Vector3Stamped, name(topics.TRACKING_ERROR), STATE_QOS),
            'steer': pub(Float64, name(topics.CMD_STEERING), COMMAND_OUT_QOS),
            'torques': pub(Float64MultiArray, name(topics.CMD_TORQUES), COMMAND_OUT_QOS),
        }
        self.sensors: CarSensors | None = None
        if sensed:
            suite = SensorSuite.from_values(v)
            assert suite is not None                  # _validate refused it otherwise
            rate = v['publish_rate_hz']
            self.sensors = car_sensors(model, suite, index,
                                       every_nth(suite.imu.rate_hz, rate, 'sensors.imu.rate_hz'),
                                       every_nth(suite.encoder_rate_hz, rate,
                                                 'sensors.encoder.rate_hz'), 1.0 / rate)
            self.imu_msg = ImuMsg()
            self.imu_msg.header.frame_id = prefix + IMU_LINK
            self.enc_msg = JointState(name=list(WHEEL_JOINTS))
            self.pub['imu'] = pub(ImuMsg, name(topics.IMU), STATE_QOS)
            self.pub['encoders'] = pub(JointState, name(topics.WHEEL_ENCODERS), STATE_QOS)
        self._names = {k: name(k) for k in (topics.DRIVER_STEERING, topics.DRIVER_ACCELERATION,
                                            topics.DRIVER_INPUT, topics.CMD_VEL, topics.DRIVE)}
        if not scripted:
            sub = node.create_subscription
            sub(Float64, name(topics.DRIVER_STEERING), self._on_steering, COMMAND_QOS)
            sub(Float64, name(topics.DRIVER_ACCELERATION), self._on_accel, COMMAND_QOS)
            # the driver executable's demands (their stamps are another clock's: held as
            # they arrive); a driver on the wall clock starts when this is matched
            sub(Vector3Stamped, name(topics.DRIVER_INPUT), self._on_input, STATE_QOS)
            self.cmd_vel = CmdVelSubscriber(node, name(topics.CMD_VEL), self._on_cmd_vel,
                                            COMMAND_QOS, cmd_vel_mode(node, v), None)
            sub(AckermannDriveStamped, name(topics.DRIVE), self._on_drive, COMMAND_QOS)

    # the reference model's checks (core.loop.driver_inputs), counted in diagnostics
    def _refused(self, topic: str, problem: str | None) -> bool:
        if problem:
            self._node.rejections.reject(self._names[topic], problem)
        return bool(problem)

    def _note_clamp(self, topic: str, target: Any) -> None:
        note = target_clamp_note(target, self.runner.gen.params.reference.max_speed)
        if note:
            warn_throttled(self._node, self._node.notices, self._names[topic], note)

    def _on_steering(self, msg: Float64) -> None:
        if not self._refused(topics.DRIVER_STEERING, steering_problem(msg.data)):
            self.runner.demand(self._node.session.time_s, steering=msg.data)

    def _on_input(self, msg: Vector3Stamped) -> None:
        s, a = msg.vector.x, msg.vector.y
        if not self._refused(topics.DRIVER_INPUT, demand_problem(s, a)):
            self.runner.demand(self._node.session.time_s, steering=s, accel=a)

    def _on_accel(self, msg: Float64) -> None:
        if not self._refused(topics.DRIVER_ACCELERATION, acceleration_problem(msg.data)):
            self.runner.demand(self._node.session.time_s, accel=msg.data)

    def _on_cmd_vel(self, msg: Any) -> None:
        target = twist_target(msg)
        t = msg.twist if hasattr(msg, 'twist') else msg
        if not self._refused(topics.CMD_VEL, target_problem(
                target, f'target ({t.linear.x!r} m/s, {t.angular.z!r} rad/s)')):
            self._note_clamp(topics.CMD_VEL, target)
            self.runner.demand_target(self._node.session.time_s, target)

    def _on_drive(self, msg: AckermannDriveStamped) -> None:
        d = msg.drive
        target = drive_target(d)
        if not self._refused(topics.DRIVE, target_problem(
                target, f'drive (speed {d.speed!r} m/s, steering {d.steering_angle!r} rad, '
                '...)', d.steering_angle)):
            self._note_clamp(topics.DRIVE, target)
            self.runner.demand_target(self._node.session.time_s, target)

    def set_params(self, model: Any, values: dict[str, Any]) -> None:
        """Apply changed parameters to this car's reference model and controller."""
        if model != self.law.params:
            self.runner.gen.set_params(model)
            self.law.set_params(model)
        config = config_from_values(values)
        if config != self.law.config:
            self.law.set_config(config)
        self.runner.configure(values['driver_timeout_s'], values['driver_timeout_deceleration'],
                              values['max_acceleration'])
        self.sched.configure(values['control_rate_hz'], values['reference_timeout_s'])

    def publish_state(self, session: SteppingSession, t_msg: Any) -> Any:
        """Publish odom, joint_states, tyre_states; return the odom -> base_link transform."""
        m = self.state
        tyres = watched(self.pub['tyres'])
        m.fill(session, self.index, t_msg, tyres)
        self.pub['odom'].publish(m.odom)
        self.pub['joints'].publish(m.joints)
        if tyres:
            self.pub['tyres'].publish(m.tyres)
        return m.tf

    def close_loop(self, session: SteppingSession, sample: Any, t_s: float, t_msg: Any) -> None:
        """Publish the reference of t_s and the answer to the state at t_s (core.loop.figure1)."""
        if sample is not None:
            fill_reference(self.ref, sample)
            self.pub['ref'].publish(self.ref)
        if self.sensors is None:
            answers = self.loop.close(session, sample, t_s, ident=t_msg)
        else:
            answers = self.loop.close_on_sensors(session, sample, t_s,
                                                 self._sense(session, t_s, t_msg))
        for answer in answers:
            self.torques.data = list(answer.torques_nm)
            self.pub['steer'].publish(Float64(data=answer.steering_rad))
            self.pub['torques'].publish(self.torques)
            if watched(self.pub['err']):
                self.err.header.stamp = answer.ident
                self.err.vector.x, self.err.vector.y, self.err.vector.z = answer.error
                self.pub['err'].publish(self.err)

    def _sense(self, session: SteppingSession, t_s: float, t_msg: Any) -> Any:
        """Sample the sensors at the state stamped t_msg and publish what they deliver."""
        assert self.sensors is not None and self.sensors.imu is not None
        got = self.sensors.sample(session, self.index, t_s, t_msg)
        for sample, taken in got.imu:
            fill_imu(self.imu_msg, sample, self.sensors.imu.config)
            self.imu_msg.header.stamp = taken
            self.pub['imu'].publish(self.imu_msg)
        if got.encoder is not None:
            self.enc_msg.header.stamp = t_msg
            self.enc_msg.position = list(got.encoder.angles)
            self.enc_msg.velocity = list(got.encoder.speeds)
            self.pub['encoders'].publish(self.enc_msg)
        return got


class ClosedLoopNode(Node):
    """Every car's whole loop, one period per step; observers see the three nodes' topics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('closed_loop', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['closed_loop'], self._validate,
                                           self._on_params)
        v = self._params.values
        model = model_from_values(v)
        names = list(v['cars']) or ['']
        self._period_s = 1.0 / v['publish_rate_hz']
        self.session = SteppingSession(model, 1.0 / v['physics_rate_hz'], v['initial_speed'],
                                       v['command_timeout_s'],
                                       poses_from_flat(v['initial_poses'], len(names)))
        self.session.warm_up()      # before the pace is anchored (a cached kernel loads)
        self._script = load_driver_script(v['scenario']) if v['scenario'] else None
        end = v['end_time_s']
        if self._script is not None:
            script_end = self._script.end_s + v['hold_s']
            end = min(end, script_end) if end > 0.0 else script_end
        self._end_s = end
        self._done = False
        self._pace_start = (time.monotonic(), 0.0)
        self.rejections = RejectionLog(self)
        self.notices = Throttle(5.0)
        self._cars = [_CarLoop(self, k, car, v, model, self._script is not None)
                      for k, car in enumerate(names)]
        self._loop = Figure1Loop(self.session, [c.loop for c in self._cars], self._period_s,
                                 self._script)
        pub = self.create_publisher
        self._pub = {
            'clock': pub(ClockMsg, topics.CLOCK, CLOCK_QOS),
            'tf': pub(TFMessage, topics.TF, TF_QOS) if v['publish_tf'] else None,
            'diag': pub(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS_QOS),
        }
        self._pub_params = pub(String, topics.MODEL_PARAMETERS, LATCHED_QOS)
        self._pub_params.publish(String(data=parameters_yaml(model)))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall0 = time.monotonic()
        self.create_timer(0.002, self._on_timer, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"closed loop of {len(names)} car(s) at {v['physics_rate_hz']} Hz physics, "
            f"{v['publish_rate_hz']} Hz loop, real_time_factor {v['real_time_factor']:g}"
            + (f", script {v['scenario']} ({self._end_s:g} s)" if self._script else ''))

    # -- parameters ---------------------------------------------------------
    @staticmethod
    def _validate(values: dict[str, Any]) -> None:
        model_from_values(values)
        config_from_values(values)
        ratio = values['physics_rate_hz'] / values['publish_rate_hz']
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise FourWDError(f"publish_rate_hz: {values['publish_rate_hz']} must divide "
                              f"physics_rate_hz {values['physics_rate_hz']}")
        check_car_names(values['cars'])
        topics.check_frame_prefix(values['frame_prefix'])
        if values['feedback'] == 'sensors' and SensorSuite.from_values(values) is None:
            raise FourWDError('feedback: sensors needs the IMU and the encoders: set '
                              'sensors.imu.rate_hz and sensors.encoder.rate_hz (> 0)')
        poses_from_flat(values['initial_poses'], max(len(values['cars']), 1))

    def _on_params(self, values: dict[str, Any]) -> None:
        model = model_from_values(values)
        if model != self.session.params:
            self.session.set_params(model)
            self.session.warm_up()
            self._pub_params.publish(String(data=parameters_yaml(model)))
        for car in self._cars:
            car.set_params(model, values)
        self.session.command_timeout_s = values['command_timeout_s']
        self._pace_start = (time.monotonic(), self.session.time_s)

    # -- the loop -----------------------------------------------------------
    def _on_timer(self) -> None:
        if self._done:
            return
        if self._loop.k == 0 and self._cars[0].pub['odom'].get_subscription_count() < \
                self._params.values['wait_for_observers']:
            return                      # not everybody who wants the start is there yet
        rtf = self._params.values['real_time_factor']
        start = time.monotonic()
        while not self._done and time.monotonic() - start < SLICE_S:
            if rtf > 0.0:
                w0, t0 = self._pace_start
                if t0 + (time.monotonic() - w0) * rtf < self._loop.t:
                    return              # ahead of the paced clock
            self._step()

    def _step(self) -> None:
        """Publish the states at t_k with their references and commands, then integrate."""
        s, loop = self.session, self._loop
        t = loop.t
        t_s, samples = loop.references()
        t_msg = stamp(t)
        self._pub['clock'].publish(ClockMsg(clock=t_msg))
        transforms = [car.publish_state(s, t_msg) for car in self._cars]
        if self._pub['tf'] is not None and watched(self._pub['tf']):
            self._pub['tf'].publish(TFMessage(transforms=transforms))
        for car, sample in zip(self._cars, samples):
            car.close_loop(s, sample, t_s, t_msg)
        if self._end_s > 0.0 and t >= self._end_s - 1e-9:
            self._done = True
            self.get_logger().info(f'end reached: t = {t:.3f} s, '
                                   f'{t / max(time.monotonic() - self._wall0, 1e-9):.1f}x '
                                   'real time')
            if self._script is not None:
                self._flush()
                self.context.try_shutdown()     # a scripted run ends: exit code 0
            return
        loop.advance()

    def _flush(self) -> None:
        """
        Wait (at most FLUSH_TIMEOUT_S) until every reader has acknowledged what was sent.

        A process that exits takes its unacknowledged samples with it: an observer
        (a recorder, a test's probe) of a run at 35x real time missed the last states.
        """
        from rclpy.duration import Duration

        deadline = time.monotonic() + FLUSH_TIMEOUT_S
        pubs = [self._pub['clock'], *(p for car in self._cars for p in car.pub.values())]
        for pub in pubs:
            left = deadline - time.monotonic()
            if left <= 0.0 or not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.get_logger().warning(
                    f'{pub.topic_name}: not every reader had the last messages '
                    f'{FLUSH_TIMEOUT_S:g} s after the end')
                return

    def _publish_diagnostics(self) -> None:
        s = self.session
        wall = max(time.monotonic() - self._wall0, 1e-9)
        failures = s.failures
        self._pub['diag'].publish(diagnostic_array(
            topics.diagnostic_name(self.get_fully_qualified_name(), 'closed loop'),
            DiagnosticStatus.ERROR if failures else DiagnosticStatus.OK,
            f'{failures} integrator steps did not converge' if failures else 'ok',
            {'sim_time_s': f'{s.time_s:.3f}',
             'real_time_factor_achieved': f'{s.time_s / wall:.3f}',
             'newton_failures': str(failures),
             'rejected_total': str(self.rejections.total),
             **{f'rejected[{k}]': str(n) for k, n in self.rejections.counts.items()}},
            stamp(s.time_s)))


def main(args: list[str] | None = None) -> None:
    """Console script ``closed_loop``."""
    spin_node(ClosedLoopNode, args)


if __name__ == '__main__':
    main()
