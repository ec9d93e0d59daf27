"""
``closed_loop``: simulator, reference model and controller in one process (report Figure 1).

The three nodes' cores hand their values to each other directly, once per period on sim
time: the reference at t_k from the driver's demands, the controller's command for the
state at t_k, the car integrated to t_k+1. It publishes what the three nodes publish, for
observers and bags (``/clock``, ``odom``, ``joint_states``, ``tyre_states``, ``/tf``,
``reference``, ``tracking_error``, ``cmd/*``, ``model_parameters``), takes the same
parameters, and is deterministic: with a driver script (``scenario``) played in-process,
repeated runs give bit-identical output. ``real_time_factor`` paces it (1 = real time);
0 runs as fast as it can. Without a script it drives from ``driver/*``,
``cmd_vel`` and ``drive`` like the reference model (then as they arrive, not deterministic).
"""
from __future__ import annotations

import math
import time
from typing import Any

from ackermann_msgs.msg import AckermannDriveStamped
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from tf2_msgs.msg import TFMessage

from .common import (CLOCK_QOS, COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, model_from_values,
                     spin_node, STATE_QOS, TF_QOS, ValidatedParameters)
from .controller import config_from_values
from .. import topics
from ..core.control_loop import ControlScheduler
from ..core.controller import TrackingController
from ..core.driver_script import load_driver_script
from ..core.errors import FourWDError
from ..core.flat_keys import parameters_yaml
from ..core.reference import ReferenceGenerator
from ..core.reference_loop import ReferenceRunner
from ..core.session import Session
from ..core.settings import NODE_SPECS
from ..core.vehicle import OMEGA_FL, speed_and_side_slip, VX, VY, YAW_RATE
from ..messages import (CarStateMessages, drive_target, fill_reference, stamp,
                        stamp_to_seconds, twist_target)

#: Wall seconds of stepping between two turns of the executor (services, parameters, Ctrl-C).
SLICE_S = 0.02


class ClosedLoopNode(Node):
    """One car's whole loop, one period per step; observers see the three nodes' topics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('closed_loop', **kwargs)
        self._params = ValidatedParameters(self, NODE_SPECS['closed_loop'], self._validate,
                                           self._on_params)
        v = self._params.values
        model = model_from_values(v)
        self._period_s = 1.0 / v['publish_rate_hz']
        self._session = Session(model, 1.0 / v['physics_rate_hz'], v['initial_speed'],
                                v['command_timeout_s'])
        self._runner = ReferenceRunner(ReferenceGenerator(model, v['initial_speed']),
                                       self._period_s, v['driver_timeout_s'],
                                       v['driver_timeout_deceleration'], v['max_acceleration'])
        self._law = TrackingController(model, config_from_values(v))
        self._sched = ControlScheduler(True, v['control_rate_hz'], v['reference_timeout_s'])
        self._script = load_driver_script(v['scenario']) if v['scenario'] else None
        end = v['end_time_s']
        if self._script is not None:
            script_end = self._script.end_s + v['hold_s']
            end = min(end, script_end) if end > 0.0 else script_end
        self._end_s = end
        self._k = 0
        self._done = False
        self._steering = 0.0
        self._pace_start = (time.monotonic(), 0.0)
        name_odom, name_base = v['odom_frame_id'], v['base_frame_id']
        self._state = CarStateMessages(name_odom, name_base)
        self._ref = TwistStamped()
        self._ref.header.frame_id = name_base
        self._err = Vector3Stamped()
        self._torques = Float64MultiArray()
        pub = self.create_publisher
        self._pub = {
            'clock': pub(ClockMsg, topics.CLOCK, CLOCK_QOS),
            'odom': pub(Odometry, topics.ODOM, STATE_QOS),
            'joints': pub(JointState, topics.JOINT_STATES, STATE_QOS),
            'tyres': pub(Float64MultiArray, topics.TYRE_STATES, STATE_QOS),
            'tf': pub(TFMessage, topics.TF, TF_QOS) if v['publish_tf'] else None,
            'ref': pub(TwistStamped, topics.REFERENCE, STATE_QOS),
            'err': pub(Vector3Stamped, topics.TRACKING_ERROR, STATE_QOS),
            'steer': pub(Float64, topics.CMD_STEERING, COMMAND_QOS),
            'torques': pub(Float64MultiArray, topics.CMD_TORQUES, COMMAND_QOS),
            'diag': pub(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS_QOS),
        }
        self._pub_params = pub(String, topics.MODEL_PARAMETERS, LATCHED_QOS)
        self._pub_params.publish(String(data=parameters_yaml(model)))
        if self._script is None:
            self.create_subscription(Float64, topics.DRIVER_STEERING,
                                     lambda m: self._demand(steering=m.data), COMMAND_QOS)
            self.create_subscription(Float64, topics.DRIVER_ACCELERATION,
                                     lambda m: self._demand(accel=m.data), COMMAND_QOS)
            self.create_subscription(TwistStamped if v['cmd_vel_stamped'] else Twist,
                                     topics.CMD_VEL, self._on_cmd_vel, COMMAND_QOS)
            self.create_subscription(AckermannDriveStamped, topics.DRIVE, self._on_drive,
                                     COMMAND_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall0 = time.monotonic()
        self.create_timer(0.002, self._on_timer, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"closed loop at {v['physics_rate_hz']} Hz physics, {v['publish_rate_hz']} Hz loop, "
            f"real_time_factor {v['real_time_factor']:g}"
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

    def _on_params(self, values: dict[str, Any]) -> None:
        model = model_from_values(values)
        if model != self._session.params:
            self._session.set_params(model)
            self._runner.gen.set_params(model)
            self._law.set_params(model)
            self._pub_params.publish(String(data=parameters_yaml(model)))
        config = config_from_values(values)
        if config != self._law.config:
            self._law.set_config(config)
        self._session.command_timeout_s = values['command_timeout_s']
        r = self._runner
        r.timeout_s = values['driver_timeout_s']
        r.decel_m_s2 = values['driver_timeout_deceleration']
        r.max_accel_m_s2 = values['max_acceleration']
        self._sched.reference_timeout_s = values['reference_timeout_s']
        self._pace_start = (time.monotonic(), self._session.time_s)

    # -- driver inputs without a script ----------------------------------------
    def _demand(self, steering: float | None = None, accel: float | None = None) -> None:
        if all(x is None or math.isfinite(x) for x in (steering, accel)):
            self._runner.demand(self._session.time_s, steering=steering, accel=accel)

    def _on_cmd_vel(self, msg: Any) -> None:
        target = twist_target(msg)
        if target is not None:
            self._runner.demand_target(self._session.time_s, target)

    def _on_drive(self, msg: AckermannDriveStamped) -> None:
        target = drive_target(msg.drive)
        if target is not None:
            self._runner.demand_target(self._session.time_s, target)

    # -- the loop -----------------------------------------------------------
    def _on_timer(self) -> None:
        if self._done:
            return
        if self._k == 0 and self._pub['odom'].get_subscription_count() < \
                self._params.values['wait_for_observers']:
            return                      # not everybody who wants the start is there yet
        rtf = self._params.values['real_time_factor']
        start = time.monotonic()
        while not self._done and time.monotonic() - start < SLICE_S:
            if rtf > 0.0:
                w0, t0 = self._pace_start
                if t0 + (time.monotonic() - w0) * rtf < self._k * self._period_s:
                    return              # ahead of the paced clock
            self._step()

    def _step(self) -> None:
        """Publish the state at t_k with its reference and command, then integrate a period."""
        s = self._session
        t = self._k * self._period_s
        t_msg = stamp(t)
        t_s = stamp_to_seconds(t_msg)        # the stamp's time, as the separate nodes see it
        if self._script is not None:
            steering, accel = self._script.at(t_s)
            self._runner.demand_stamped(t_s, steering, accel)
        sample = self._runner.advance(t_s, self._script is not None)
        x = s.state(0)
        self._pub['clock'].publish(ClockMsg(clock=t_msg))
        self._publish_state(t_msg)
        if sample is not None:
            r = self._ref
            fill_reference(r, sample)
            self._pub['ref'].publish(r)
            # what the controller node gets from the message
            v_r, beta_r = speed_and_side_slip(r.twist.linear.x, r.twist.linear.y)
            self._sched.reference(sample.t, (v_r, beta_r, sample.r_r), t_s)
        self._sched.wheels(t_s, [float(w) for w in x[OMEGA_FL:OMEGA_FL + 4]])
        for job in self._sched.odometry(t_s, (float(x[VX]), float(x[VY]), float(x[YAW_RATE])),
                                        t_s, True, t_msg):
            self._answer(job)
        if self._end_s > 0.0 and t >= self._end_s - 1e-9:
            self._done = True
            self.get_logger().info(f'end reached: t = {t:.3f} s, '
                                   f'{t / max(time.monotonic() - self._wall0, 1e-9):.1f}x '
                                   'real time')
            if self._script is not None:
                self.context.try_shutdown()     # a scripted run ends: exit code 0
            return
        s.advance_to((self._k + 1) * self._period_s)
        self._k += 1

    def _answer(self, job: Any) -> None:
        s = self._session
        if job.track:
            vx, vy, r = job.state
            out = self._law.update(job.ref, job.accel_ff, vx, vy, r, job.omega, job.dt)
            steering, torques, err = out.steering_rad, out.torques_nm, out.error
        else:
            self._law.reset()
            steering, torques, err = self._steering, [0.0] * 4, (0.0, 0.0, 0.0)
        self._steering = float(steering)
        self._torques.data = [float(q) for q in torques]
        s.set_steering(0, self._steering)
        s.set_torques(0, self._torques.data, s.time_s)
        self._pub['steer'].publish(Float64(data=self._steering))
        self._pub['torques'].publish(self._torques)
        self._err.header.stamp = job.ident
        self._err.vector.x, self._err.vector.y, self._err.vector.z = (float(e) for e in err)
        self._pub['err'].publish(self._err)

    def _publish_state(self, t_msg: Any) -> None:
        m = self._state
        m.fill(self._session, 0, t_msg)
        self._pub['odom'].publish(m.odom)
        self._pub['joints'].publish(m.joints)
        self._pub['tyres'].publish(m.tyres)
        if self._pub['tf'] is not None:
            self._pub['tf'].publish(TFMessage(transforms=[m.tf]))

    def _publish_diagnostics(self) -> None:
        s = self._session
        wall = max(time.monotonic() - self._wall0, 1e-9)
        st = DiagnosticStatus(name=f'{self.get_name()}: closed loop', hardware_id='fourwd_sim')
        failures = s.failures
        st.level = DiagnosticStatus.ERROR if failures else DiagnosticStatus.OK
        st.message = f'{failures} integrator steps did not converge' if failures else 'ok'
        st.values = [KeyValue(key='sim_time_s', value=f'{s.time_s:.3f}'),
                     KeyValue(key='real_time_factor_achieved', value=f'{s.time_s / wall:.3f}'),
                     KeyValue(key='newton_failures', value=str(failures))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = stamp(s.time_s)
        self._pub['diag'].publish(arr)


def main(args: list[str] | None = None) -> None:
    """Console script ``closed_loop``."""
    spin_node(ClosedLoopNode, args)


if __name__ == '__main__':
    main()
