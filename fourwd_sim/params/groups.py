"""
Model parameters: the frozen dataclasses of the car and their schema.

Keys (SI units throughout): ``vehicle.*``, ``tyre.*`` and ``reference.*``; each is defined
once, on its dataclass field (:func:`~fourwd_sim.params.schema.spec_field`). The other jobs
have a module each: the friction curves of Table 2 (:mod:`.surfaces`), the checks across
keys (:mod:`.validation`), the kernels' flat array (:mod:`.kernel_layout`), dotted keys
and YAML (:mod:`.flat_keys`), parameters files (:mod:`.paramfile`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .schema import dataclass_specs, DOUBLE, Spec, spec_field, STRING
from .surfaces import SURFACES

GRAVITY_M_S2 = 9.81


#: Valid values of ``reference.steering_mode`` (read by the reference model and the controller).
STEERING_MODES = ('steer', 'torque_only')

#: Tyre keys of a parameters file: a Table 2 surface, or an explicit curve.
TYRE_SPECS = (
    Spec('tyre.surface', STRING, 'dry_asphalt', '',
         'Table 2 surface (changeable at run time); ignored when tyre.c1, c2, c3 are given',
         choices=tuple(SURFACES)),
    Spec('tyre.c1', DOUBLE, None, '1', 'Burckhardt c1 (Eq. 2.23; give c1, c2, c3 together)',
         low=0.0, high=2.0, low_open=True),
    Spec('tyre.c2', DOUBLE, None, '1', 'Burckhardt c2 (Eq. 2.23)', low=5.0, high=500.0),
    Spec('tyre.c3', DOUBLE, None, '1', 'Burckhardt c3 (Eq. 2.23)', low=0.0, high=1.0),
)


@dataclass(frozen=True)
class VehicleParams:
    """
    Rigid-body and wheel parameters of the car (all SI); the defaults are the default car.

    The report gives no numbers; the defaults are F1TENTH-class 1:10 values.
    ``track_width`` is the report's "l_w", which the report calls the
    wheelbase but uses as the track width (Eq. 2.6-2.10). Each range is the
    envelope the integrator is tested for (``test_envelope``).
    """

    mass: float = spec_field(3.5, 'kg', 'vehicle mass m', low=0.5, high=20.0)
    yaw_inertia: float = spec_field(0.047, 'kg m^2', 'yaw moment of inertia J_z',
                                    low=1e-3, high=5.0)
    cog_to_front_axle: float = spec_field(0.16, 'm', 'l_f, CoG to front axle', low=0.01, high=1.0)
    cog_to_rear_axle: float = spec_field(0.17, 'm', 'l_r, CoG to rear axle', low=0.01, high=1.0)
    track_width: float = spec_field(0.24, 'm', "track width (the report's l_w)",
                                    low=0.05, high=1.0)
    wheel_radius: float = spec_field(0.05, 'm', 'unloaded wheel radius r_0', low=0.01, high=0.2)
    tyre_vertical_stiffness: float = spec_field(2e4, 'N/m', 'tyre vertical stiffness k_w',
                                                low=1e3, high=1e7)
    wheel_inertia: float = spec_field(1e-4, 'kg m^2', 'wheel spin inertia J_w (per wheel)',
                                      low=1e-5, high=1e-2)
    gravity: float = spec_field(GRAVITY_M_S2, 'm/s^2', 'gravitational acceleration g',
                                low=1.0, high=30.0)
    max_steering_angle: float = spec_field(
        0.4, 'rad', 'steering commands are clamped to +-this (.inf: no limit)',
        low=0.0, high=math.pi / 2, low_open=True, allow_inf=True)
    max_wheel_torque: float = spec_field(
        0.6, 'N m', 'per-wheel torque commands are clamped to +-this (.inf: no limit)',
        low=0.0, high=20.0, low_open=True, allow_inf=True)
    rolling_resistance: float = spec_field(0.015, '1', 'rolling resistance coefficient f_r '
                                           '(wheel torque -f_r Fz r_stat)', low=0.0, high=0.1)
    low_speed_regularisation: float = spec_field(
        0.5, 'm/s', 'below this speed the slip is regularised (standstill)',
        low=0.1, high=2.0)
    cog_height: float = spec_field(
        0.0, 'm', 'CoG height h for quasi-static load transfer (0: the static loads of the '
        'report)', low=0.0, high=0.5)
    roll_stiffness_front_share: float = spec_field(
        0.5, '1', 'share of the lateral load transfer the front axle takes', low=0.0, high=1.0)

    @property
    def wheelbase(self) -> float:
        """L = l_f + l_r, m."""
        return self.cog_to_front_axle + self.cog_to_rear_axle

    @property
    def half_track(self) -> float:
        """Half the track width (the report's l_w / 2), m."""
        return 0.5 * self.track_width

    def wheel_positions(self) -> np.ndarray:
        """(4, 2) x, y of the wheel centres from the CoG (FL, FR, RL, RR), m; Eq. 2.7-2.10."""
        h, lf, lr = self.half_track, self.cog_to_front_axle, self.cog_to_rear_axle
        return np.array([[lf, h], [lf, -h], [-lr, h], [-lr, -h]])


@dataclass(frozen=True)
class ReferenceParams:
    """
    Chapter 3 reference model settings.

    Axle cornering stiffnesses (N/rad) default to 2 c Fz of the axle, with
    c = dmu/ds at 0 of the current surface, as the report derives them.
    """

    front_axle_cornering_stiffness: float | None = spec_field(
        None, 'N/rad', 'C_f of the reference model (unset: 2 c Fz_f of the surface)',
        low=0.0, high=1e7, low_open=True, kind=DOUBLE)
    rear_axle_cornering_stiffness: float | None = spec_field(
        None, 'N/rad', 'C_r of the reference model (unset: 2 c Fz_r of the surface)',
        low=0.0, high=1e7, low_open=True, kind=DOUBLE)
    # The printed model is exactly neutral (K = 0); the reference is made
    # understeering by design: r_r = v delta / (L + K v^2).
    understeer_gradient: float = spec_field(
        0.005, 'rad/(m/s^2)', 'understeer gradient K of the reference (0: the printed, '
        'neutral-steer model)', low=0.0, high=1.0)
    friction_margin: float = spec_field(
        0.85, '1', 'fraction of mu_peak g the reference may ask for (|v_r r_r|)',
        low=0.05, high=1.0)
    max_side_slip: float = spec_field(math.radians(6.0), 'rad', 'bound on |beta_r|',
                                      low=1e-3, high=math.pi / 4)
    steering_mode: str = spec_field(
        'steer', '', 'steer: steering and torque vectoring; torque_only: steering held at 0, '
        'the car turns by wheel torques alone (the reference is bounded to match)',
        choices=STEERING_MODES)
    torque_only_margin: float = spec_field(
        0.85, '1', 'with steering_mode torque_only: fraction of the nonlinear steady '
        'torque-only yaw-rate limit (limits: max_torque_only_yaw_rate) the reference may ask',
        low=0.05, high=1.0)
    max_speed: float = spec_field(
        30.0, 'm/s', 'speed targets (cmd_vel, drive) are clamped to this, with a warning '
        "(not teleop's max_speed)", low=0.1, high=1000.0)


@dataclass(frozen=True)
class SteeringServoParams:
    """
    The steering servo between the command and the front wheels (defaults: ideal).

    Dead time, then a dead band (a play operator on the command), then a first-order lag
    whose rate is limited; ``bias`` offsets the achieved angle (a mis-centred servo).
    """

    dead_time: float = spec_field(0.0, 's', 'steering dead time (in seconds at any physics '
                                  'rate)', low=0.0, high=1.0)
    time_constant: float = spec_field(0.0, 's', 'steering first-order lag time constant',
                                      low=0.0, high=2.0)
    rate_limit: float = spec_field(math.inf, 'rad/s', 'largest steering rate (.inf: none)',
                                   low=0.0, high=100.0, low_open=True, allow_inf=True)
    dead_band: float = spec_field(0.0, 'rad', 'commands that move less than this from where '
                                  'the servo stands are not followed (play)', low=0.0, high=0.1)
    bias: float = spec_field(0.0, 'rad', 'offset of the achieved angle', low=-0.1, high=0.1)

    @property
    def ideal(self) -> bool:
        """Tell whether the achieved angle is the command (the report's model)."""
        return self == SteeringServoParams()


@dataclass(frozen=True)
class MotorParams:
    """
    The four hub motors (the same each), torques at the wheel; defaults: ideal.

    The available drive torque is min(stall (1 - |omega| / no_load_speed), max_power /
    |omega|) (back-EMF and the power limit); braking (against the rotation, regenerating) is
    limited by min(stall, max_power / |omega|) alone. The command reaches it after a dead
    time and a first-order lag (the current loop).
    """

    stall_torque: float = spec_field(math.inf, 'N m', 'torque at standstill (at the wheel; '
                                     '.inf: no limit)', low=0.0, high=20.0, low_open=True,
                                     allow_inf=True)
    no_load_speed: float = spec_field(math.inf, 'rad/s', 'wheel speed where the drive '
                                      'torque reaches 0 (.inf: no back-EMF); braking is '
                                      'not cut off by it', low=0.0,
                                      high=1e4, low_open=True, allow_inf=True)
    max_power: float = spec_field(math.inf, 'W', 'mechanical power limit per motor '
                                  '(.inf: none)', low=0.0, high=1e4, low_open=True,
                                  allow_inf=True)
    time_constant: float = spec_field(0.0, 's', 'torque first-order lag time constant',
                                      low=0.0, high=1.0)
    dead_time: float = spec_field(0.0, 's', 'torque dead time', low=0.0, high=1.0)

    @property
    def ideal(self) -> bool:
        """Tell whether the achieved torque is the command (the report's model)."""
        return self == MotorParams()


#: The dataclass groups of :class:`ModelParams` with keys: (field, class, key prefix).
GROUPS: tuple[tuple[str, type, str], ...] = (
    ('vehicle', VehicleParams, 'vehicle.'),
    ('reference', ReferenceParams, 'reference.'),
    ('steering_servo', SteeringServoParams, 'actuators.steering.'),
    ('motor', MotorParams, 'actuators.motor.'),
)
VEHICLE_SPECS = dataclass_specs(VehicleParams, 'vehicle.')
REFERENCE_SPECS = dataclass_specs(ReferenceParams, 'reference.')
ACTUATOR_SPECS = (dataclass_specs(SteeringServoParams, 'actuators.steering.')
                  + dataclass_specs(MotorParams, 'actuators.motor.'))
#: Every key of the car model (what the CLI reads and every node declares).
MODEL_SPECS: tuple[Spec, ...] = VEHICLE_SPECS + TYRE_SPECS + REFERENCE_SPECS + ACTUATOR_SPECS


def group_specs(prefix: str) -> tuple[Spec, ...]:
    """Return the specs of one :data:`GROUPS` prefix."""
    return tuple(s for s in MODEL_SPECS if s.key.startswith(prefix) and s not in TYRE_SPECS)
