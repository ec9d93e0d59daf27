"""
Steering servo and hub-motor current loops between the commands and the car (no ROS).

The report's car takes its commands as they are. With ``actuators.*`` keys the simulator
and ``simulate`` put the real car's actuators in between, per physics step:

* dead times (seconds, quantised to the nearest physics step, independent of the rate)
  on the steering command and on the torque commands: a ring buffer of past commands;
* the servo: a play operator of width ``dead_band`` on the delayed command, ``bias``
  added, then a first-order lag ``time_constant`` whose rate is limited to ``rate_limit``,
  solved exactly over each step (rate-limited ramp, then the exponential);
* each motor: a first-order lag ``time_constant`` on the delayed torque, exact per step.
  The torque-speed envelope (stall torque, back-EMF, power) is not here: it acts inside
  the physics (:func:`fourwd_sim.core.model.vehicle.motor_limit`), implicitly, at every stage.

The actuator state at the end of a step is the input of that step: BDF2 evaluates the
forces there, and :func:`~fourwd_sim.core.solver.integrator.mark_input_smooth` tells the
integrator that an input which moves continuously is no reason to restart.
"""
from __future__ import annotations

import math

import numpy as np

from .integrator import mark_input_smooth, run
from ..model.jit import njit
from ..model.vehicle import NU, STEERING, TAU_FL
from ...params.model_params import ModelParams

# Actuator state of one car (row of the ``act`` array).
A_STEER, A_STEER_RATE, A_PLAY, A_HEAD = 0, 1, 2, 3     # rad, rad/s, rad, ring-buffer index
A_TAU = 4                                               # 4 lagged torques, N m
NA = 8
# Settings vector (``actuator_settings``).
(C_STEER_DELAY, C_STEER_T, C_STEER_RATE, C_STEER_BAND, C_STEER_BIAS, C_TAU_DELAY,
 C_TAU_T) = range(7)
NC = 7


def is_ideal(params: ModelParams) -> bool:
    """Tell whether the commands reach the car as they are (no per-step actuator stage)."""
    m = params.motor
    return params.steering_servo.ideal and m.time_constant == 0.0 and m.dead_time == 0.0


def delay_steps(dead_time_s: float, dt_s: float) -> int:
    """Return a dead time in whole physics steps (the nearest)."""
    return int(math.floor(dead_time_s / dt_s + 0.5))


def actuator_settings(params: ModelParams, dt_s: float) -> np.ndarray:
    """Return the kernel's settings vector (``C_*`` slots) for a physics step ``dt_s``."""
    s, m = params.steering_servo, params.motor
    out = np.zeros(NC)
    out[C_STEER_DELAY] = delay_steps(s.dead_time, dt_s)
    out[C_STEER_T] = s.time_constant
    out[C_STEER_RATE] = s.rate_limit
    out[C_STEER_BAND] = s.dead_band
    out[C_STEER_BIAS] = s.bias
    out[C_TAU_DELAY] = delay_steps(m.dead_time, dt_s)
    out[C_TAU_T] = m.time_constant
    return out


def buffer_length(settings: np.ndarray) -> int:
    """Return the ring buffer's length: the longer dead time plus the current command."""
    return int(max(settings[C_STEER_DELAY], settings[C_TAU_DELAY])) + 1


@njit(inline='always')
def servo_step(angle: float, target: float, h: float, tau: float, rate: float) -> tuple:
    """
    Exact step of d(angle)/dt = clip((target - angle) / tau, -rate, rate) over h seconds.

    Returns (angle, its rate) at the step's end; tau = 0 is a pure rate limit (and with an
    infinite rate the angle jumps to the target).
    """
    e = target - angle
    sign = 1.0 if e >= 0.0 else -1.0
    if tau <= 0.0:
        move = abs(e)
        if move > rate * h:
            return angle + sign * rate * h, sign * rate
        return target, (e / h if rate < math.inf else 0.0)
    band = rate * tau       # beyond this error the rate limit binds
    if abs(e) > band:
        t_ramp = (abs(e) - band) / rate
        if t_ramp >= h:
            return angle + sign * rate * h, sign * rate
        rest = sign * band * math.exp(-(h - t_ramp) / tau)
        return target - rest, rest / tau
    rest = e * math.exp(-h / tau)
    return target - rest, rest / tau


@njit
def actuate(cmd: np.ndarray, c: np.ndarray, act: np.ndarray, buf: np.ndarray, h: float,
            u: np.ndarray) -> bool:
    """
    Take the actuators one step: command ``cmd`` in, the input at the step's end into ``u``.

    Returns whether ``u`` moved continuously (no jump the integrator must restart for).
    """
    n_buf = buf.shape[0]
    head = int(act[A_HEAD])
    for j in range(NU):
        buf[head, j] = cmd[j]
    steer_cmd = buf[(head - int(c[C_STEER_DELAY])) % n_buf, STEERING]
    tau_row = (head - int(c[C_TAU_DELAY])) % n_buf
    act[A_HEAD] = float((head + 1) % n_buf)
    # play (dead band): the servo stands still until the command leaves the band around it
    band = c[C_STEER_BAND]
    if steer_cmd > act[A_PLAY] + band:
        act[A_PLAY] = steer_cmd - band
    elif steer_cmd < act[A_PLAY] - band:
        act[A_PLAY] = steer_cmd + band
    before = act[A_STEER]
    act[A_STEER], act[A_STEER_RATE] = servo_step(before, act[A_PLAY] + c[C_STEER_BIAS], h,
                                                 c[C_STEER_T], c[C_STEER_RATE])
    smooth = (c[C_STEER_T] > 0.0 or c[C_STEER_RATE] < math.inf or act[A_STEER] == before)
    u[STEERING] = act[A_STEER]
    t_m = c[C_TAU_T]
    decay = math.exp(-h / t_m) if t_m > 0.0 else 0.0
    for i in range(4):
        target = buf[tau_row, TAU_FL + i]
        old = act[A_TAU + i]
        new = target + (old - target) * decay
        act[A_TAU + i] = new
        u[TAU_FL + i] = new
        if t_m <= 0.0 and new != old:
            smooth = False
    return smooth


@njit
def run_actuated(x: np.ndarray, cmd: np.ndarray, p: np.ndarray, c: np.ndarray,
                 act: np.ndarray, buf: np.ndarray, h: float, n_steps: int, ws: np.ndarray,
                 jac: np.ndarray, m: np.ndarray, piv: np.ndarray, stats: np.ndarray,
                 u: np.ndarray) -> bool:
    """:func:`~.integrator.run` with the actuators stepped before each step."""
    ok = True
    for _ in range(n_steps):
        mark_input_smooth(ws, actuate(cmd, c, act, buf, h, u))
        if not run(x, u, p, h, 1, ws, jac, m, piv, stats):
            ok = False
    return ok


class Actuators:
    """The actuator states of N cars with their ring buffers (a stepping session holds one)."""

    def __init__(self, params: ModelParams, dt_s: float, n_cars: int) -> None:
        self.settings = actuator_settings(params, dt_s)
        self.act = np.zeros((n_cars, NA))
        self.buf = np.zeros((n_cars, buffer_length(self.settings), NU))
        for k in range(n_cars):
            self.reset(k)

    def reset(self, car: int) -> None:
        """Forget a car's actuator history: at rest, servo at its bias, no command pending."""
        self.act[car] = 0.0
        self.act[car, A_STEER] = self.settings[C_STEER_BIAS]
        self.buf[car] = 0.0

    def hold(self, car: int, command: np.ndarray, angle_rad: float) -> None:
        """
        Settle a car's actuators on a command (NU,) held long: its queue full of it.

        The servo stands at ``angle_rad`` (its play around it), the motors deliver the
        command's torques. A replay that starts mid-run from a measured state starts so.
        """
        self.act[car] = 0.0
        self.buf[car] = command
        self.act[car, A_STEER] = angle_rad
        self.act[car, A_PLAY] = angle_rad - self.settings[C_STEER_BIAS]
        self.act[car, A_TAU:A_TAU + 4] = command[TAU_FL:TAU_FL + 4]

    def reconfigure(self, params: ModelParams, dt_s: float) -> None:
        """Take new settings, keeping the states (the buffer grows or shrinks as needed)."""
        self.settings = actuator_settings(params, dt_s)
        n = buffer_length(self.settings)
        if n != self.buf.shape[1]:
            self.buf = np.zeros((self.buf.shape[0], n, NU))
            self.act[:, A_HEAD] = 0.0


@njit
def servo_response(steer_cmd: np.ndarray, c: np.ndarray, h: float, start_angle: float,
                   out: np.ndarray) -> None:
    """
    Run the steering servo alone on a command sampled per physics step (the same kernel).

    ``steer_cmd`` (n,) rad, the command held over each step of ``h`` s; ``out`` (n + 1,)
    rad receives the angle at the start and at each step's end. Before the first step the
    command ``steer_cmd[0]`` has held long enough to fill the dead time and the servo
    stands at ``start_angle`` (the play around it). Identification fits ``c`` by this.
    """
    n_buf = int(c[C_STEER_DELAY]) + 1
    buf = np.zeros((n_buf, NU))
    for k in range(n_buf):
        buf[k, STEERING] = steer_cmd[0]
    act = np.zeros(NA)
    act[A_STEER] = start_angle
    act[A_PLAY] = start_angle - c[C_STEER_BIAS]
    cmd = np.zeros(NU)
    u = np.zeros(NU)
    cc = c.copy()
    cc[C_TAU_DELAY] = 0.0
    out[0] = start_angle
    for k in range(steer_cmd.shape[0]):
        cmd[STEERING] = steer_cmd[k]
        actuate(cmd, cc, act, buf, h, u)
        out[k + 1] = u[STEERING]
