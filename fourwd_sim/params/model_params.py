"""
The car model's parameters as one frozen dataclass, validated on construction.

:class:`ModelParams` groups the key groups of :mod:`.groups` (vehicle, tyre, reference,
actuators); :mod:`.validation` checks across keys what no single key's range can say.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from .groups import MotorParams, ReferenceParams, SteeringServoParams, VehicleParams
from .surfaces import surface, SURFACES, TyreParams
from .validation import validate


@dataclass(frozen=True)
class ModelParams:
    """Everything the core needs: vehicle, tyre, reference and actuator settings."""

    vehicle: VehicleParams
    tyre: TyreParams = field(default_factory=lambda: SURFACES['dry_asphalt'])
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    steering_servo: SteeringServoParams = field(default_factory=SteeringServoParams)
    motor: MotorParams = field(default_factory=MotorParams)

    def __post_init__(self) -> None:
        validate(self)

    # Static loads (the report's assumption: no load transfer).
    @property
    def front_wheel_load(self) -> float:
        """Fz per front wheel, N: m g l_r / (2 L)."""
        v = self.vehicle
        return v.mass * v.gravity * v.cog_to_rear_axle / (2.0 * v.wheelbase)

    @property
    def rear_wheel_load(self) -> float:
        """Fz per rear wheel, N: m g l_f / (2 L)."""
        v = self.vehicle
        return v.mass * v.gravity * v.cog_to_front_axle / (2.0 * v.wheelbase)

    @property
    def front_static_radius(self) -> float:
        """r_stat = r_0 - Fz / k_w of a front wheel, m (Eq. 2.12)."""
        v = self.vehicle
        return v.wheel_radius - self.front_wheel_load / v.tyre_vertical_stiffness

    @property
    def rear_static_radius(self) -> float:
        """r_stat of a rear wheel, m (Eq. 2.12)."""
        v = self.vehicle
        return v.wheel_radius - self.rear_wheel_load / v.tyre_vertical_stiffness

    @property
    def wheel_loads(self) -> tuple[float, float, float, float]:
        """Return the static Fz of the wheels FL, FR, RL, RR, N (the kernels' order)."""
        return (self.front_wheel_load,) * 2 + (self.rear_wheel_load,) * 2

    @property
    def static_radii(self) -> tuple[float, float, float, float]:
        """Return r_stat of the wheels FL, FR, RL, RR, m (Eq. 2.12)."""
        return (self.front_static_radius,) * 2 + (self.rear_static_radius,) * 2

    @property
    def front_axle_cornering_stiffness(self) -> float:
        """C_f, N/rad: explicit value or 2 c Fz_f."""
        c = self.reference.front_axle_cornering_stiffness
        return c if c is not None else 2.0 * self.tyre.initial_slope * self.front_wheel_load

    @property
    def rear_axle_cornering_stiffness(self) -> float:
        """C_r, N/rad: explicit value or 2 c Fz_r."""
        c = self.reference.rear_axle_cornering_stiffness
        return c if c is not None else 2.0 * self.tyre.initial_slope * self.rear_wheel_load

    def with_surface(self, name: str) -> 'ModelParams':
        """Return the same car on another Table 2 surface."""
        return replace(self, tyre=surface(name))
