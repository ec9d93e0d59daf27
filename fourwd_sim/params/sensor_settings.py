"""The simulator's sensors as settings: IMU and encoders (the ``sensors.*`` keys)."""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

from ..errors import InputError


@dataclass(frozen=True)
class ImuConfig:
    """IMU settings (SI): noise as the standard deviation of one sample."""

    rate_hz: float
    dead_time_s: float = 0.0
    gyro_noise: float = 0.0          # rad/s
    accel_noise: float = 0.0         # m/s^2
    gyro_bias_walk: float = 0.0      # rad/s per sqrt(s)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'ImuConfig | None':
        """Build from the simulator's ``sensors.imu.*`` keys; None while the IMU is off."""
        if not values['sensors.imu.rate_hz'] > 0.0:
            return None
        return cls(values['sensors.imu.rate_hz'], values['sensors.imu.dead_time'],
                   values['sensors.imu.gyro_noise'], values['sensors.imu.accel_noise'],
                   values['sensors.imu.gyro_bias_walk'])

    def __post_init__(self) -> None:
        for name in ('rate_hz', 'dead_time_s', 'gyro_noise', 'accel_noise', 'gyro_bias_walk'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputError(f'sensors.imu.{name}: must be finite and >= 0, got {value!r}')


@dataclass(frozen=True)
class SensorSuite:
    """The IMU and encoders a controller on the car reads (``sensors.*`` settings)."""

    imu: ImuConfig
    ticks_per_rev: int
    encoder_rate_hz: float
    seed: int = 0

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'SensorSuite | None':
        """Build from the simulator's ``sensors.*`` keys; None unless IMU and encoders are on."""
        imu = ImuConfig.from_values(values)
        if imu is None or not values['sensors.encoder.rate_hz'] > 0.0:
            return None
        return cls(imu, int(values['sensors.encoder.ticks_per_rev']),
                   float(values['sensors.encoder.rate_hz']), int(values['sensors.seed']))
