"""Checks of a whole car across keys: what no single key's range can say."""
from __future__ import annotations

from typing import Protocol

from .groups import (group_specs, GROUPS, MotorParams, ReferenceParams, SteeringServoParams,
                     TYRE_SPECS, VehicleParams)
from .surfaces import TyreParams
from ..errors import ParameterError


class CarGroups(Protocol):
    """What the checks read of a car: its groups (``ModelParams`` is one, and imports this)."""

    @property
    def vehicle(self) -> VehicleParams: ...

    @property
    def tyre(self) -> TyreParams: ...

    @property
    def reference(self) -> ReferenceParams: ...

    @property
    def steering_servo(self) -> SteeringServoParams: ...

    @property
    def motor(self) -> MotorParams: ...


#: Valid J_z / (m l_f l_r) (the tested envelope; checked across keys).
DYNAMIC_INDEX_RANGE = (0.1, 10.0)
#: Largest CoG height against min(wheelbase, track width): above it a grippy tyre tips the
#: car over or onto its rear axle, which a model on four wheels does not represent.
MAX_COG_HEIGHT_RATIO = 0.25
#: Smallest J_w / (m_wheel r_0^2), m_wheel = the heaviest static wheel load / g
#: (the default car: 0.046; the tested envelope's edge).
MIN_WHEEL_INERTIA_RATIO = 2e-3


def validate(p: CarGroups) -> None:
    """Raise :class:`ParameterError` naming the first invalid key (ranges: the schema)."""
    for name, _, prefix in GROUPS:
        group = getattr(p, name)
        for s in group_specs(prefix):
            s.check(getattr(group, s.key[len(prefix):]))
    v, t = p.vehicle, p.tyre
    if not v.wheelbase >= 0.05:
        raise ParameterError(
            'vehicle.cog_to_front_axle + vehicle.cog_to_rear_axle: must be >= 0.05, '
            f'got {v.wheelbase!r}')
    # J_z / (m l_f l_r), the dynamic index (cars: 0.5..1.2): far outside it the
    # yaw mode is so fast against the tyre forces that no tested car is there
    index = v.yaw_inertia / (v.mass * v.cog_to_front_axle * v.cog_to_rear_axle)
    if not DYNAMIC_INDEX_RANGE[0] <= index <= DYNAMIC_INDEX_RANGE[1]:
        raise ParameterError(
            f'vehicle.yaw_inertia: J_z / (m l_f l_r) = {index:.3g} is outside '
            f'{list(DYNAMIC_INDEX_RANGE)} (yaw_inertia {v.yaw_inertia!r} kg m^2 against mass '
            f'{v.mass!r} kg and lever arms {v.cog_to_front_axle!r}, {v.cog_to_rear_axle!r} m)')
    # J_w against the heaviest wheel's share of the mass times r_0^2: a wheel far
    # lighter than that makes the wheel-spin mode too stiff for the tested steps
    fz_max = v.mass * v.gravity * max(v.cog_to_front_axle, v.cog_to_rear_axle) / (
        2.0 * v.wheelbase)
    ratio = v.wheel_inertia / (fz_max / v.gravity * v.wheel_radius ** 2)
    if ratio < MIN_WHEEL_INERTIA_RATIO:
        raise ParameterError(
            f'vehicle.wheel_inertia: J_w / (m_wheel r_0^2) = {ratio:.3g} is below '
            f'{MIN_WHEEL_INERTIA_RATIO} (wheel_inertia {v.wheel_inertia!r} kg m^2 against '
            f'wheel_radius {v.wheel_radius!r} m and a wheel load of {fz_max:.4g} N)')
    h_max = MAX_COG_HEIGHT_RATIO * min(v.wheelbase, v.track_width)
    if v.cog_height > h_max:
        raise ParameterError(
            f'vehicle.cog_height: {v.cog_height!r} m is above {MAX_COG_HEIGHT_RATIO} x '
            f'min(wheelbase, track_width) = {h_max:.4g} m (the car would tip over)')
    for s, value in zip(TYRE_SPECS[1:], (t.c1, t.c2, t.c3)):
        s.check(value)
    if t.initial_slope <= 0.0:
        raise ParameterError(
            f'tyre.c1*tyre.c2 - tyre.c3: initial slope must be > 0, got {t.initial_slope!r}')
    fz = v.mass * v.gravity * max(v.cog_to_front_axle, v.cog_to_rear_axle) / (2.0 * v.wheelbase)
    if fz / v.tyre_vertical_stiffness >= 0.5 * v.wheel_radius:
        raise ParameterError(
            'vehicle.tyre_vertical_stiffness: static tyre deflection '
            f'{fz / v.tyre_vertical_stiffness:.4g} m is more than half of '
            f'vehicle.wheel_radius {v.wheel_radius!r} m')
