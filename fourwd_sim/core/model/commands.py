"""
Validation and limiting of actuator commands (shared by nodes and tests).

A command is *rejected* (``InputError`` with the reason) when it is malformed
or absurd, and *clamped* when it is merely beyond the actuator's limits.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .vehicle import STEERING, TAU_FL
from ...checks import finite, vector
from ...errors import InputError
from ...params.groups import VehicleParams

#: Above this magnitude a torque command is taken for garbage, not saturation.
ABSURD_TORQUE_NM = 1.0e3
#: A front-wheel angle beyond +-90 deg is not a steering command.
ABSURD_STEERING_RAD = math.pi / 2


def refuse_absurd_steering(where: str, value: float) -> None:
    """Raise InputError naming ``where`` for a finite angle beyond +-pi/2 rad."""
    if abs(value) > ABSURD_STEERING_RAD:
        raise InputError(f'{where}: {value!r} rad is beyond +-pi/2')


def refuse_absurd_torque(where: str, value: float) -> None:
    """Raise InputError naming ``where`` for a finite torque beyond +-ABSURD_TORQUE_NM."""
    if abs(value) > ABSURD_TORQUE_NM:
        raise InputError(f'{where}: {value!r} N m is absurd (beyond +-{ABSURD_TORQUE_NM:g})')


def check_steering(value: float, max_steering_angle_rad: float,
                   where: str = 'steering') -> float:
    """Validate a steering angle (rad) and clamp it to +-max_steering_angle_rad."""
    x = finite(where, value)
    refuse_absurd_steering(where, x)
    return min(max(x, -max_steering_angle_rad), max_steering_angle_rad)


def check_torques(values: Sequence[float] | np.ndarray, max_wheel_torque_nm: float,
                  where: str = 'wheel torques') -> np.ndarray:
    """Validate [FL, FR, RL, RR] torques (N m) and clamp each to +-max_wheel_torque_nm."""
    listed = values.tolist() if isinstance(values, np.ndarray) else values
    arr = np.array(vector(where, listed, 4, 'FL, FR, RL, RR'), dtype=np.float64)
    for j, q in enumerate(arr):
        refuse_absurd_torque(f'{where}[{j}]', float(q))
    return np.clip(arr, -max_wheel_torque_nm, max_wheel_torque_nm)


def clamp_inputs(inputs: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """
    Rows [steering, FL, FR, RL, RR] clamped to the car's command limits (a new array).

    The simulator node clamps each command the same way (:func:`check_steering`,
    :func:`check_torques`), so a file and its inputs give the same car offline.
    """
    out = np.array(inputs, dtype=np.float64, order='C', copy=True)
    np.clip(out[:, STEERING], -vehicle.max_steering_angle, vehicle.max_steering_angle,
            out=out[:, STEERING])
    np.clip(out[:, TAU_FL:], -vehicle.max_wheel_torque, vehicle.max_wheel_torque,
            out=out[:, TAU_FL:])
    return out
