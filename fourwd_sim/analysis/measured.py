"""
The steady-state fits' run from what a car measures: odom, encoders, commands.

A bag from the car holds no ground-truth wheel state: its wheel speeds are the
encoders' (ticks over a sample period), its torques the commands it was given, its
steering the measured angle (or only the command). :func:`measured_series` builds the
:class:`~fourwd_sim.analysis.series.RunSeries` of ``identify``'s steady fits from a
:class:`~fourwd_sim.analysis.validate.Recording` read through the topic map, so
``--topics`` and ``--namespace`` reach them as they reach the plant's fits.
"""
from __future__ import annotations

import numpy as np

from .identify_plant import held
from .series import BagError, RunSeries
from .validate import Recording
from ..core.model.vehicle import motor_limit
from ..params.model_params import ModelParams


def measured_series(rec: Recording, command_timeout_s: float, params: ModelParams | None = None
                    ) -> tuple[RunSeries, bool]:
    """
    Return the run as the car measured it, and whether its steering is the command.

    Times are the recording's (s). ``omega`` (n, 4) rad/s are the encoders' speeds at
    their samples; ``torque[k]`` (N m) the command that held over [t_k-1, t_k], zero
    once older than ``command_timeout_s`` (as the simulator holds it), within the
    motors' envelope of ``params`` at the encoders' speed (their lag not applied);
    ``steering`` (rad) the measured angle interpolated
    at the encoder samples, else the command held (then the flag is True). Without
    encoders the samples are odom's and ``omega`` is empty (the corners only). Raises
    :class:`~fourwd_sim.analysis.series.BagError` without odom.
    """
    odom, enc = rec.series.get('odom'), rec.series.get('wheel_encoders')
    if odom is None or odom.t.size < 2:
        raise BagError('bag has no odom messages (the steady fits need the ground speed)')
    wheels = enc is not None and enc.t.size >= 2
    # without encoders the corners still are (odom, steering, torques); no wheel speeds
    t = enc.t if wheels else odom.t
    cmd = rec.series['torques']
    torque, age = held(cmd.t, cmd.y, np.concatenate([t[:1], t[:-1]]))
    torque = np.where((age <= command_timeout_s)[:, None], torque, 0.0)
    omega = np.asarray(enc.y, dtype=float).reshape(-1, 4) if wheels else np.zeros((0, 4))
    if params is not None and wheels:
        # the motors' envelope at the wheel speed (a spinning wheel gets less than its
        # command: at 100 rad/s 0.3 of 0.58 N m for the docs' car)
        m = params.motor
        torque = np.array([[motor_limit(float(q), float(w), m.stall_torque, m.no_load_speed,
                                        m.max_power) for q, w in zip(row, speeds)]
                           for row, speeds in zip(torque, omega)]).reshape(-1, 4)
    meas = rec.series.get('steering_measured')
    if meas is not None and meas.t.size >= 2:
        steering = np.interp(t, meas.t, meas.y[:, 0])
        is_command = False
    else:
        steer = rec.series['steering']
        steering, _ = held(steer.t, steer.y[:, 0], t)
        is_command = True
    o = odom.y
    series = RunSeries(t_odom=odom.t, x=o[:, 0], y=o[:, 1], yaw=np.unwrap(o[:, 2]),
                       vx=o[:, 3], vy=o[:, 4], yaw_rate=o[:, 5], t_joint=t,
                       omega=omega,
                       torque=np.asarray(torque, dtype=float).reshape(-1, 4),
                       steering=np.asarray(steering, dtype=float))
    return series, is_command
