"""The tracking controller's gains and limits: the ``controller.*`` keys, one dataclass."""
from __future__ import annotations

from dataclasses import dataclass
import math

from .schema import dataclass_specs, spec_field
from ..errors import InputError, ParameterError


@dataclass(frozen=True)
class ControllerConfig:
    """
    Gains and limits (SI); parameters ``controller.<field>`` of the controller node.

    LQR weights are Bryson-style inverse squares of the "acceptable" scales.
    ``control_period_s`` is ``1 / control_rate_hz``, a node setting, not a gain; the
    steering mode is the car's ``reference.steering_mode`` (one key for both nodes).
    """

    control_period_s: float = 0.01
    speed_kp: float = spec_field(30.0, 'N/(m/s)', 'speed loop proportional gain',
                                 low=0.0, high=1e4, low_open=True)
    speed_ki: float = spec_field(60.0, 'N/m', 'speed loop integral gain',
                                 low=0.0, high=1e4, low_open=True)
    speed_integral_limit: float = spec_field(20.0, 'N', 'speed integrator clamp',
                                             low=1e-3, high=1e4)
    beta_error_scale: float = spec_field(0.03, 'rad', 'LQR: acceptable side-slip error',
                                         low=1e-4, high=1.0)
    yaw_rate_error_scale: float = spec_field(0.05, 'rad/s', 'LQR: acceptable yaw-rate error',
                                             low=1e-4, high=10.0)
    integral_beta_scale: float = spec_field(
        0.05, 'rad s', 'LQR: acceptable integrated side-slip error', low=1e-4, high=10.0)
    integral_yaw_rate_scale: float = spec_field(
        0.02, 'rad', 'LQR: acceptable integrated yaw-rate error', low=1e-4, high=10.0)
    steering_scale: float = spec_field(0.05, 'rad', 'LQR: acceptable steering effort',
                                       low=1e-4, high=1.0)
    yaw_moment_scale: float = spec_field(1.0, 'N m', 'LQR: acceptable yaw-moment effort',
                                         low=1e-4, high=100.0)
    max_steering_rate: float = spec_field(8.0, 'rad/s', 'steering rate limit',
                                          low=1e-3, high=100.0)
    max_side_slip: float = spec_field(
        math.radians(5.0), 'rad', 'stabiliser: |beta| beyond this (off its reference) '
        'suspends tracking', low=1e-3, high=1.0)
    stability_yaw_damping: float = spec_field(
        8.0, '1/s', 'yaw-rate decay asked while stabilising', low=1e-3, high=1e3)
    friction_recovery: float = spec_field(
        0.3, '1/s', 'how fast the friction estimate relaxes upward', low=1e-3, high=1e3)
    friction_probe: float = spec_field(
        0.1, '1/s', 'while the estimate holds the yaw-rate target below what is asked, it '
        'rises only at this fraction of itself per second (probing a road that may have '
        'improved; friction_recovery would cycle into the limit)', low=0.0, high=1e3)
    slip_margin: float = spec_field(
        0.8, '1', 'traction control and front slip angle: allowed fraction of the peak slip',
        low=0.05, high=1.0)
    friction_margin: float = spec_field(0.9, '1', 'fraction of mu_peak Fz a wheel may use',
                                        low=0.05, high=1.0)
    traction_gain: float = spec_field(20.0, '1/s', 'traction control cap reduction rate '
                                      'per unit excess slip', low=1e-3, high=1e4)
    traction_recovery: float = spec_field(2.0, '1/s', 'traction control cap recovery rate',
                                          low=1e-3, high=1e3)
    deficit_filter_s: float = spec_field(
        0.05, 's', 'friction-deficit detector: low-pass of r - a_y / v', low=1e-3, high=1.0)
    deficit_side_slip: float = spec_field(
        math.radians(1.0), 'rad', 'friction-deficit detector: |beta - beta_r| that confirms it',
        low=1e-4, high=0.5)
    deficit_min_speed: float = spec_field(
        1.0, 'm/s', 'friction-deficit detector: only above this speed', low=0.0, high=30.0)
    deficit_rate_ratio: float = spec_field(
        0.3, '1', 'friction-deficit detector: over-rotation beyond this fraction of |r| ...',
        low=0.0, high=10.0)
    deficit_rate_offset: float = spec_field(
        0.1, 'rad/s', '... plus this counts as a deficit', low=0.0, high=10.0)
    stabiliser_exit_ratio: float = spec_field(
        0.5, '1', 'stabiliser hysteresis: it ends below this fraction of max_side_slip (or of '
        'deficit_side_slip off the reference)', low=0.01, high=1.0)
    min_friction_estimate: float = spec_field(
        0.02, '1', 'the friction estimate never drops below this fraction of mu_peak',
        low=1e-3, high=1.0)
    yaw_rate_friction_margin: float = spec_field(
        0.9, '1', 'the yaw-rate target is held to this fraction of mu_estimate g / v',
        low=0.05, high=1.0)
    rolling_feed_forward_speed: float = spec_field(
        0.05, 'm/s', 'rolling resistance is fed forward above this reference speed',
        low=0.0, high=5.0)
    min_traction_scale: float = spec_field(
        0.05, '1', 'traction control never cuts a wheel below this fraction of its cap',
        low=0.0, high=1.0)
    motor_lead: float = spec_field(
        1.0, '1', "the torque commands lead by this fraction of the motors' dead time plus "
        'time constant (actuators.motor.*; 0: no compensation)', low=0.0, high=2.0)
    servo_lead: float = spec_field(
        1.0, '1', "the steering command leads by this fraction of the servo's dead time plus "
        'time constant (actuators.steering.*; 0: no compensation)', low=0.0, high=2.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0.0):
            raise InputError(f'control_period_s: must be > 0, got {self.control_period_s!r}')
        for s in CONTROLLER_SPECS:
            try:
                s.check(getattr(self, s.key.partition('.')[2]))
            except ParameterError as exc:
                raise InputError(str(exc)) from None


#: The controller's gains as parameters (``controller.*``).
CONTROLLER_SPECS = dataclass_specs(ControllerConfig, 'controller.')
