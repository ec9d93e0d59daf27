"""
``simulator``: the nonlinear car (report chapter 2) as a ROS 2 node.

Subscribes ``cmd/steering`` (std_msgs/Float64, rad) and ``cmd/wheel_torques``
(std_msgs/Float64MultiArray, [FL, FR, RL, RR] N m). Publishes ``odom``,
``joint_states``, ``tyre_states`` and ``diagnostics``; ``/clock`` in sim-time
mode. Service ``reset`` (std_srvs/Trigger).
"""
from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from .common import (CLOCK_QOS, COMMAND_QOS, DIAGNOSTICS_QOS, model_from_values, RejectionLog,
                     spin_node, STATE_QOS, ValidatedParameters)
from .messages import (fill_joint_state, fill_odometry, stamp, STEERING_JOINT, tyre_layout_dims,
                       WHEEL_JOINTS)
from ..core.errors import FourWDError, InputError
from ..core.integrator import S_FAILURES
from ..core.session import Session
from ..core.settings import NODE_SPECS


class SimulatorNode(Node):
    """Thin shell: messages in, one core call per tick, messages out."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('simulator', **kwargs)
        self._params = ValidatedParameters(self, NODE_SPECS['simulator'], self._validate,
                                           self._on_params)
        v = self._params.values
        self._period_s = 1.0 / v['publish_rate_hz']
        self._session = Session(model_from_values(v), 1.0 / v['physics_rate_hz'],
                                v['initial_speed'], v['command_timeout_s'])
        self._rejections = RejectionLog(self)
        self._failures_reported = 0
        self._received = {'cmd/steering': 0, 'cmd/wheel_torques': 0}
        self._sim_mode = bool(v['publish_clock'])
        self._time_offset_s = 0.0        # keeps /clock monotonic across resets
        self._fresh_steering = self._fresh_torques = False
        # lockstep (real_time_factor 0) starts with the first command: until
        # then the initial state is re-published, so a command source that
        # connects late still sees the run from t = 0 (determinism)
        self._lockstep_started = False

        self._odom = Odometry()
        self._odom.header.frame_id = v['odom_frame_id']
        self._odom.child_frame_id = v['base_frame_id']
        self._joints = JointState(name=list(WHEEL_JOINTS) + [STEERING_JOINT])
        self._tyres = Float64MultiArray()
        self._tyres.layout.dim = tyre_layout_dims()
        self._pub_odom = self.create_publisher(Odometry, 'odom', STATE_QOS)
        self._pub_joints = self.create_publisher(JointState, 'joint_states', STATE_QOS)
        self._pub_tyres = self.create_publisher(Float64MultiArray, 'tyre_states', STATE_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_QOS)
        self._pub_clock = (self.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
                           if self._sim_mode else None)
        self.create_subscription(Float64, 'cmd/steering', self._on_steering, COMMAND_QOS)
        self.create_subscription(Float64MultiArray, 'cmd/wheel_torques', self._on_torques,
                                 COMMAND_QOS)
        self.create_service(Trigger, 'reset', self._on_reset)

        # Pacing runs on the steady clock: wall-time jumps must not move physics.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall0 = time.monotonic()
        self._last_tick_wall = self._wall0
        rtf = v['real_time_factor']
        if not self._sim_mode:
            tick = self._period_s
        elif rtf > 0.0:
            tick = self._period_s / rtf
        else:
            tick = v['lockstep_timeout_s']
        self.create_timer(tick, self._on_timer, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._publish()  # the initial state (and /clock = 0) right away
        mode = ('wall clock' if not self._sim_mode else
                f'sim time, real_time_factor {rtf:g}' + (' (lockstep)' if rtf == 0 else ''))
        self.get_logger().info(
            f"simulating at {v['physics_rate_hz']} Hz, publishing at {v['publish_rate_hz']} Hz, "
            f'{mode}, surface {self._session.params.tyre.surface}')

    # -- parameters ---------------------------------------------------------
    @staticmethod
    def _validate(values: dict[str, Any]) -> None:
        model_from_values(values)
        ratio = values['physics_rate_hz'] / values['publish_rate_hz']
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise FourWDError(
                f"publish_rate_hz: {values['publish_rate_hz']} must divide physics_rate_hz "
                f"{values['physics_rate_hz']}")

    def _on_params(self, values: dict[str, Any]) -> None:
        params = model_from_values(values)
        if params != self._session.params:
            self._session.set_params(params)
            self.get_logger().info(f'parameters changed; surface {params.tyre.surface}')
        self._session.command_timeout_s = values['command_timeout_s']

    # -- commands -----------------------------------------------------------
    def _on_steering(self, msg: Float64) -> None:
        self._received['cmd/steering'] += 1
        try:
            self._session.set_steering(msg.data)
        except InputError as exc:
            self._rejections.reject('cmd/steering', str(exc))
            return
        self._fresh_steering = True
        self._maybe_lockstep()

    def _on_torques(self, msg: Float64MultiArray) -> None:
        self._received['cmd/wheel_torques'] += 1
        try:
            self._session.set_torques(msg.data, self._session.time_s)
        except InputError as exc:
            self._rejections.reject('cmd/wheel_torques', str(exc))
            return
        self._fresh_torques = True
        self._maybe_lockstep()

    def _maybe_lockstep(self) -> None:
        if (self._sim_mode and self._params.values['real_time_factor'] == 0.0
                and self._fresh_steering and self._fresh_torques):
            self._lockstep_started = True
            self._tick_one_period()

    # -- time ---------------------------------------------------------------
    def _on_timer(self) -> None:
        now = time.monotonic()
        if not self._sim_mode:
            # whole steps up to the wall clock: simulated time never drifts
            self._session.advance_to(now - self._wall0)
            self._publish()
            return
        rtf = self._params.values['real_time_factor']
        if rtf == 0.0:
            if now - self._last_tick_wall >= self._params.values['lockstep_timeout_s']:
                if self._lockstep_started:
                    self._tick_one_period()   # no fresh command in time: go on without
                else:
                    self._last_tick_wall = now
                    self._publish()           # not started: show the initial state again
            return
        self._tick_one_period()

    def _tick_one_period(self) -> None:
        self._session.advance_to(self._session.time_s + self._period_s)
        self._fresh_steering = self._fresh_torques = False
        self._last_tick_wall = time.monotonic()
        self._publish()

    def _publish(self) -> None:
        s = self._session
        if self._sim_mode:
            t = stamp(self._time_offset_s + s.time_s)
            self._pub_clock.publish(ClockMsg(clock=t))
        else:
            t = self.get_clock().now().to_msg()
        u = s.applied_input(s.time_s)
        self._odom.header.stamp = t
        fill_odometry(self._odom, s.state)
        self._joints.header.stamp = t
        fill_joint_state(self._joints, s.state, s.wheel_angle, u[1:], s.steering)
        self._tyres.data = s.tyre_diagnostics().ravel().tolist()
        self._pub_odom.publish(self._odom)
        self._pub_joints.publish(self._joints)
        self._pub_tyres.publish(self._tyres)

    def _publish_diagnostics(self) -> None:
        s = self._session
        st = DiagnosticStatus(name=f'{self.get_name()}: simulation', hardware_id='fourwd_sim')
        failures = int(s.integ.stats[S_FAILURES])
        if failures:
            # a step that did not converge left the state as it was: not a solution
            st.level = DiagnosticStatus.ERROR
            st.message = f'{failures} integrator steps did not converge'
            if failures > self._failures_reported:
                self.get_logger().error(f'{failures - self._failures_reported} integrator steps '
                                        f'did not converge (total {failures}): the state is '
                                        'not a solution of the model')
                self._failures_reported = failures
        else:
            st.level = DiagnosticStatus.WARN if s.timed_out else DiagnosticStatus.OK
            st.message = 'command timeout: zero torque' if s.timed_out else 'ok'
        kv = {'sim_time_s': f'{s.time_s:.3f}', 'steps': str(s.integ.steps),
              'newton_failures': str(int(s.integ.stats[S_FAILURES])),
              'rejected_total': str(self._rejections.total),
              'surface': s.params.tyre.surface}
        kv.update({f'received[{k}]': str(n) for k, n in self._received.items()})
        kv.update({f'rejected[{k}]': str(n) for k, n in self._rejections.counts.items()})
        st.values = [KeyValue(key=k, value=val) for k, val in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(arr)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._time_offset_s += self._session.time_s
        self._session.reset()
        self._failures_reported = 0
        self._lockstep_started = False
        self._wall0 = time.monotonic()
        self._publish()
        response.success = True
        response.message = 'simulation reset to the initial state'
        return response


def main(args: list[str] | None = None) -> None:
    """Console script ``simulator``."""
    spin_node(SimulatorNode, args)


if __name__ == '__main__':
    main()
