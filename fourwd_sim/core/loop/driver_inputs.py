"""
The driver's inputs, checked once for every node and file that takes them (no ROS).

Steering angles beyond +-pi/2 rad, accelerations beyond +-1000 m/s^2, speed targets
beyond +-1000 m/s and yaw-rate targets beyond +-100 rad/s are not demands but garbage
(the reference clamps sane ones to the car's limits); every value must be finite.
``reference_model``, ``closed_loop`` and driver scripts refuse the same inputs with the
same reason, and the nodes count and report them in their diagnostics.
"""
from __future__ import annotations

import math

from .reference_loop import Target
from ..model.commands import ABSURD_STEERING_RAD
from ...errors import InputError

#: A demand beyond this is not an acceleration (the reference clamps to max_acceleration).
ABSURD_ACCELERATION_M_S2 = 1.0e3
#: A speed target beyond this is not a speed (a 1:10 car; sane ones the reference bounds).
ABSURD_SPEED_M_S = 1.0e3
#: A yaw-rate target beyond this is not a yaw rate.
ABSURD_YAW_RATE_RAD_S = 100.0


def refuse_absurd_acceleration(where: str, value: float) -> None:
    """Raise InputError naming ``where`` for a finite acceleration beyond +-1000 m/s^2."""
    if abs(value) > ABSURD_ACCELERATION_M_S2:
        raise InputError(f'{where}: {value!r} m/s^2 is beyond '
                         f'+-{ABSURD_ACCELERATION_M_S2:g}')


def steering_problem(value: float) -> str | None:
    """Why a driver's steering demand (rad) is refused, or None."""
    if not (math.isfinite(value) and abs(value) <= ABSURD_STEERING_RAD):
        return f'steering {value!r} rad is not a finite angle within +-pi/2'
    return None


def acceleration_problem(value: float) -> str | None:
    """Why a driver's acceleration demand (m/s^2) is refused, or None."""
    if not (math.isfinite(value) and abs(value) <= ABSURD_ACCELERATION_M_S2):
        return (f'acceleration {value!r} m/s^2 is not finite or beyond '
                f'+-{ABSURD_ACCELERATION_M_S2:g}')
    return None


def demand_problem(steering: float, accel: float) -> str | None:
    """Why a (steering rad, acceleration m/s^2) demand is refused, or None."""
    return steering_problem(steering) or acceleration_problem(accel)


def target_problem(target: Target | None, what: str, steering: float | None = None) -> \
        str | None:
    """
    Why a speed target (cmd_vel, drive) is refused, or None.

    ``target`` is None where its numbers were not finite; ``what`` describes the message
    for the reason; ``steering`` is a drive's steering angle, checked as a demand's.
    """
    if target is None:
        return f'{what} is not finite'
    if abs(target.speed_m_s) > ABSURD_SPEED_M_S:
        return f'{what}: speed {target.speed_m_s!r} m/s is beyond +-{ABSURD_SPEED_M_S:g}'
    if target.yaw_rate_rad_s is not None and abs(target.yaw_rate_rad_s) > ABSURD_YAW_RATE_RAD_S:
        return (f'{what}: yaw rate {target.yaw_rate_rad_s!r} rad/s is beyond '
                f'+-{ABSURD_YAW_RATE_RAD_S:g}')
    if steering is not None:
        return steering_problem(steering)
    return None


def target_clamp_note(target: Target, max_speed_m_s: float) -> str | None:
    """Say that a sane speed target beyond ``reference.max_speed`` is clamped, or None."""
    if abs(target.speed_m_s) > max_speed_m_s:
        return (f'speed target {target.speed_m_s!r} m/s clamped to reference.max_speed '
                f'{max_speed_m_s:g} m/s')
    return None
