"""
Write a run of the model as a real car's recording: commands and sensors, no ground truth.

What a bag from the car holds: the commands it was given (``cmd/steering``,
``cmd/wheel_torques``, no header, at their log time), its IMU and wheel
encoders (through the simulator's one sensor pipeline,
:class:`~fourwd_sim.core.loop.sensors.CarSensors`), the measured steering
angle (``joint_states``, the steering joint alone: no wheel state, no delivered
torque) and, optionally, ``odom`` as from motion capture.
``fourwd-sim validate`` and ``identify`` are tested on such bags, whose true
parameters are known.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .writer import BagWriter
from .. import topics
from ..core.loop.sensors import car_sensors, every_nth
from ..core.loop.stepping import SteppingSession
from ..core.model.vehicle import STEERING
from ..params.model_params import ModelParams
from ..params.sensor_settings import SensorSuite

#: command(t s, state (NX,)) -> (steering rad, [FL, FR, RL, RR] torques N m)
Command = Callable[[float, np.ndarray], tuple[float, np.ndarray]]


@dataclass(frozen=True)
class Recorded:
    """What the bag holds: topic names (relative, under ``namespace``) and the clock."""

    namespace: str = ''
    odom: bool = True
    #: the car's clock at t = 0 (a real car's wall clock: about 1.7e9 s), s
    epoch_s: float = 0.0
    #: log time minus stamp (transport and recorder latency), s
    log_latency_s: float = 0.0
    publish_rate_hz: float = 100.0


def write_sensor_bag(params: ModelParams, suite: SensorSuite, command: Command,
                     duration_s: float, path: str | Path, rec: Recorded = Recorded(),
                     initial_speed_m_s: float = 0.0, command_timeout_s: float = 0.5
                     ) -> Path:
    """Run the model on ``command`` at the publish rate and write what the car would log."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64, Float64MultiArray

    from ..description import STEERING_JOINT, WHEEL_JOINTS
    from ..messages import fill_imu, fill_odometry

    period = 1.0 / rec.publish_rate_hz
    session = SteppingSession(params, 1e-3, initial_speed_m_s, command_timeout_s)
    sensors = car_sensors(params, suite, 0,
                          every_nth(suite.imu.rate_hz, rec.publish_rate_hz, 'imu rate'),
                          every_nth(suite.encoder_rate_hz, rec.publish_rate_hz, 'encoder rate'),
                          period)
    ns = rec.namespace.rstrip('/')
    name = {t: f'{ns}/{t}' for t in (topics.CMD_STEERING, topics.CMD_TORQUES, topics.IMU,
                                     topics.WHEEL_ENCODERS, topics.JOINT_STATES, topics.ODOM)}
    bag = BagWriter(path)
    for t, n in name.items():
        if t != topics.ODOM or rec.odom:
            bag.add_topic(n, topics.TOPIC_TYPES[t])
    imu_msg, enc = Imu(), JointState(name=list(WHEEL_JOINTS))
    imu_msg.header.frame_id = 'imu_link'
    # the car measures its steering angle only: no wheel state, no delivered torque
    js = JointState(name=[STEERING_JOINT])
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = topics.ODOM_FRAME, topics.BASE_FRAME

    from builtin_interfaces.msg import Time

    epoch_ns = int(round(rec.epoch_s * 1e9))     # whole ns: 1.7e9 s in a double is 0.2 us

    def ns_of(t: float) -> int:
        return epoch_ns + int(round(t * 1e9))

    def log(t: float) -> int:
        return ns_of(t + rec.log_latency_s)

    def stamp(t: float) -> Time:
        sec, nsec = divmod(ns_of(t), 1_000_000_000)
        return Time(sec=sec, nanosec=nsec)

    n_steps = int(round(duration_s / period))
    for k in range(n_steps + 1):
        t = k * period
        got = sensors.sample(session, 0, t)
        for sample, _ in got.imu:
            imu_msg.header.stamp = stamp(sample.t)
            fill_imu(imu_msg, sample, suite.imu)
            bag.write(name[topics.IMU], log(t), serialize_message(imu_msg))
        if got.encoder is not None:
            enc.header.stamp = stamp(t)
            enc.position = list(got.encoder.angles)
            enc.velocity = list(got.encoder.speeds)
            bag.write(name[topics.WHEEL_ENCODERS], log(t), serialize_message(enc))
        x = session.state(0)
        js.header.stamp = stamp(t)
        js.position = [float(session.achieved_input(0)[STEERING])]
        bag.write(name[topics.JOINT_STATES], log(t), serialize_message(js))
        if rec.odom:
            odom.header.stamp = stamp(t)
            fill_odometry(odom, x)
            bag.write(name[topics.ODOM], log(t), serialize_message(odom))
        if k == n_steps:
            break
        steering, torques = command(t, x)
        session.set_steering(0, steering)
        applied = session.set_torques(0, torques, t)
        bag.write(name[topics.CMD_STEERING], log(t), serialize_message(Float64(data=steering)))
        bag.write(name[topics.CMD_TORQUES], log(t),
                  serialize_message(Float64MultiArray(data=[float(v) for v in applied])))
        session.advance_to(t + period)
    bag.close()
    return Path(path)


def excitation(params: ModelParams, speed_m_s: float = 2.0, steering_rad: float = 0.1,
               gain: float = 0.05) -> Command:
    """
    Return a driver for identification and validation: a P law on speed, steering steps, sines.

    0-2 s accelerate to ``speed_m_s``; then steps of +-``steering_rad`` (2 s each), a 1 Hz
    sine and a coast (zero torque) at the end. Torque = gain (v_target - v_x) per wheel
    within the car's bound.
    """
    import math

    limit = params.vehicle.max_wheel_torque

    def command(t: float, x: np.ndarray) -> tuple[float, np.ndarray]:
        if t < 2.0:
            steer = 0.0
        elif t < 4.0:
            steer = steering_rad
        elif t < 6.0:
            steer = -steering_rad
        elif t < 9.0:
            steer = steering_rad * math.sin(2.0 * math.pi * (t - 6.0))
        else:
            steer = 0.0
        if t >= 10.0:
            return steer, np.zeros(4)       # coasting
        tau = min(max(gain * (speed_m_s - float(x[0])) * 4.0, -limit), limit)
        return steer, np.full(4, tau)
    return command


#: Spin-and-lock cycles of :func:`identification_drive` (3 s each): the tyre curve's
#: fall-off past the peak needs them; encoders' quantised speeds need many.
SPIN_CYCLES = 4


def identification_drive(params: ModelParams, speed_m_s: float = 2.5, gain: float = 0.05
                         ) -> tuple[Command, float]:
    """
    Return a driver made for ``identify`` on a car, and its duration (s).

    Each phase gives one fit its data: torque steps going straight (the motor lag, the
    friction slope), steady corners at ``speed_m_s`` left and right (the axle
    stiffnesses), steering steps (the servo, J_z), a coast (rolling resistance), then
    wheels spun and locked past the friction peak (the tyre curve): :data:`SPIN_CYCLES`
    times torque 1.3, 1.6 and 1.1 times the peak's (mu_peak F_z r of ``params``, the
    car the driver is designed on) for 0.5 s, each followed by a brake as hard for
    0.5 s. Between phases a P law holds the speed (torque = gain (v_target - v_x) per
    wheel); torques within the car's bound.
    """
    limit = params.vehicle.max_wheel_torque
    peak = params.tyre.peak_mu * min(params.wheel_loads) * min(params.static_radii)
    # (start s, steering rad, torque N m per wheel or None for the P law, speed target)
    phases = [(0.0, 0.0, None, 2.0),
              (3.0, 0.0, 0.02, 0.0), (3.5, 0.0, 0.08, 0.0), (4.0, 0.0, 0.02, 0.0),
              (4.5, 0.0, -0.04, 0.0), (5.0, 0.0, 0.06, 0.0), (5.5, 0.0, 0.0, 0.0),
              (6.0, 0.0, None, speed_m_s),
              (8.0, 0.03, None, speed_m_s), (11.0, -0.06, None, speed_m_s),
              (14.0, 0.09, None, speed_m_s), (17.0, 0.0, None, speed_m_s),
              (18.0, 0.1, None, speed_m_s), (19.0, -0.1, None, speed_m_s),
              (20.0, 0.0, None, speed_m_s),
              (21.0, 0.0, 0.0, 0.0),                              # coast
              (23.0, 0.0, None, 2.0)]
    spins = (1.3, -1.3, 1.6, -1.6, 1.1, -1.1)
    phases += [(25.0 + 3.0 * k + 0.5 * j, 0.0, f * peak, 0.0) for k in range(SPIN_CYCLES)
               for j, f in enumerate(spins)]
    phases.append((25.0 + 3.0 * SPIN_CYCLES, 0.0, None, 0.0))         # stop
    starts = np.array([p[0] for p in phases])

    def command(t: float, x: np.ndarray) -> tuple[float, np.ndarray]:
        _, steer, tau, target = phases[int(np.searchsorted(starts, t + 1e-9, side='right')) - 1]
        if tau is None:
            tau = gain * (target - float(x[0])) * 4.0
        return steer, np.full(4, min(max(tau, -limit), limit))
    return command, 28.0 + 3.0 * SPIN_CYCLES
