"""Tracking controller acceptance on the core loop (deterministic), open vs closed."""
from __future__ import annotations

import math

from fourwd_sim.analysis.acceptance import (metric_acceleration, metric_sine_steer,
                                            metric_step_steer, metric_surface_jump,
                                            metric_torque_only)
from fourwd_sim.core.control.reference import LinearModel, ReferenceGenerator, with_understeer
from fourwd_sim.core.control.tracking import TrackingController
from fourwd_sim.core.loop import manoeuvres
from fourwd_sim.errors import InputError
from fourwd_sim.params.controller_gains import ControllerConfig
import numpy as np
import pytest


def test_reference_understeers_and_is_friction_limited(car) -> None:
    gen = ReferenceGenerator(car)
    beta, r = gen.steady(3.0, 0.1)
    k = car.reference.understeer_gradient
    assert k > 0
    assert r == pytest.approx(3.0 * 0.1 / (car.vehicle.wheelbase + k * 9.0), rel=1e-6)
    assert r < 3.0 * 0.1 / car.vehicle.wheelbase        # never oversteers
    lin = with_understeer(LinearModel.from_params(car), k)
    assert lin.understeer_gradient == pytest.approx(k)
    snow = ReferenceGenerator(car.with_surface('snow'))
    beta_s, r_s = snow.steady(3.0, 0.1)
    assert 3.0 * r_s == pytest.approx(car.reference.friction_margin
                                      * car.with_surface('snow').tyre.peak_mu * 9.81, rel=1e-9)
    beta_lin, r_lin = snow.steady(3.0, 0.01)                  # unclamped, linear range
    assert beta_s / r_s == pytest.approx(beta_lin / r_lin, rel=1e-9)   # a steady pair
    gen.set_params(car.with_surface('ice'))                      # follows the surface
    assert abs(gen.steady(3.0, 0.1)[1]) < 0.2


def test_step_steer(car) -> None:
    closed = metric_step_steer(car, 'closed')
    opened = metric_step_steer(car, 'open')
    assert closed['yaw_rms_pct'] <= 5.0
    assert closed['beta_err_max_deg'] <= 0.5
    assert opened['yaw_rms_pct'] > closed['yaw_rms_pct']


def test_acceleration_from_rest(car) -> None:
    m = metric_acceleration(car, 'closed')
    assert m['speed_err_max'] <= 0.05
    assert m['slip_over_peak'] < 1.0
    assert m['v_end'] == pytest.approx(4.0, abs=0.05)
    assert metric_acceleration(car, 'open')['speed_err_max'] > 0.05


def test_sine_steer(car) -> None:
    assert metric_sine_steer(car, 'closed')['yaw_rms_pct_of_amp'] <= 10.0


@pytest.mark.parametrize('surface', ['wet_asphalt', 'snow'])
def test_step_steer_on_low_friction_is_stable_and_limited(car, surface) -> None:
    m = metric_step_steer(car, 'closed', surface)
    assert m['beta_max_deg'] <= 5.0
    peak = car.with_surface(surface).tyre.peak_mu
    assert m['lat_acc_ref'] <= car.reference.friction_margin * peak * 9.81 + 1e-9
    assert m['yaw_rms_pct'] <= 10.0                           # bounded error


def test_torque_only_turns_without_steering(car) -> None:
    m = metric_torque_only(car, 'closed')
    assert m['steer_max'] == 0.0
    assert m['yaw_err_pct'] <= 10.0
    assert m['r'] > 0.1


def test_surface_jump_to_ice_does_not_spin(car) -> None:
    closed = metric_surface_jump(car, 'closed')
    opened = metric_surface_jump(car, 'open')
    assert opened['beta_max_deg'] > 60.0                 # uncontrolled: it spins
    # the friction deficit is caught before beta reaches max_side_slip (5 deg)
    assert closed['beta_max_deg'] <= 5.0
    res = closed['result']
    assert abs(math.degrees(res.beta[-1])) < 5.0 and abs(res.yaw_rate[-1]) < 0.5


@pytest.mark.parametrize('speed, steer', [(2.0, 0.1), (3.0, 0.05), (5.0, 0.05), (5.0, 0.1)])
def test_friction_deficit_detection_limits_side_slip_on_ice(car, speed, steer) -> None:
    """Dry -> ice in a steady corner: the slide stays small; wet and snow are untouched."""
    def ice_run(surface: str):
        man = manoeuvres.Manoeuvre(5.0, speed, manoeuvres.step_input(0.5, steer),
                                   manoeuvres.constant_input(0.0),
                                   surface_switch=(2.0, surface))
        return manoeuvres.run(car, man)

    res = ice_run('ice')
    assert math.degrees(np.max(np.abs(res.beta))) <= 7.5
    assert abs(res.yaw_rate[-1]) < 0.5 and abs(res.beta[-1]) < 0.1
    # a road that still carries the corner never triggers it: the car keeps turning
    wet = ice_run('wet_asphalt')
    assert wet.yaw_rate[-1] > 0.8 * wet.ref[-1, 2]


def test_controller_rejects_bad_config_and_input(car) -> None:
    with pytest.raises(InputError, match='control_period_s'):
        ControllerConfig(control_period_s=0.0)
    with pytest.raises(InputError, match='speed_kp'):
        ControllerConfig(speed_kp=-1.0)
    ctrl = TrackingController(car)
    with pytest.raises(InputError, match='finite'):
        ctrl.update(np.array([1.0, 0.0, np.nan]), 0.0, 1.0, 0.0, 0.0, np.zeros(4))
    out = ctrl.update(np.array([3.0, 0.0, 0.5]), 0.0, 3.0, 0.0, 0.0, np.full(4, 60.0))
    assert np.all(np.abs(out.torques_nm) <= car.vehicle.max_wheel_torque)
    assert abs(out.steering_rad) <= 8.0 * 0.01 + 1e-12          # rate limited


@pytest.mark.parametrize('speed, steer', [(1.0, 0.3), (1.5, 0.25), (2.0, 0.2)])
def test_low_speed_kinematic_side_slip_does_not_start_the_stabiliser(car, speed, steer) -> None:
    """At low speed and large steering |beta| > max_side_slip is normal: keep tracking r_r."""
    res = manoeuvres.run(car, manoeuvres.Manoeuvre(
        6.0, speed, manoeuvres.step_input(0.5, steer), manoeuvres.constant_input(0.0)))
    assert math.degrees(abs(res.beta[-1])) > 5.0           # beyond max_side_slip
    late = res.t > 3.0
    rms = np.sqrt(np.mean((res.yaw_rate[late] - res.ref[late, 2]) ** 2))
    assert rms <= 0.05 * abs(res.ref[-1, 2])


def test_side_slip_bound_keeps_the_reference_a_steady_pair(car) -> None:
    """Bounding beta_r scales r_r with it: the pair stays one the linear model can hold."""
    gen = ReferenceGenerator(car)
    free = with_understeer(LinearModel.from_params(car), car.reference.understeer_gradient)
    ss = free.steady_state(1.0, 0.3)
    assert ss.beta_rad > car.reference.max_side_slip          # the bound is active here
    beta, r = gen.steady(1.0, 0.3)
    assert beta == pytest.approx(car.reference.max_side_slip)
    assert r / beta == pytest.approx(ss.yaw_rate_rad_s / ss.beta_rad, rel=1e-9)


def test_hard_braking_to_standstill_never_drives_backwards(car) -> None:
    """
    Brake v_r to 0 faster than the road allows: the car stops, it does not reverse.

    (The speed error once used |v|: a car rolling backwards looked fast, and braking it
    drove it backwards at 5-6 m/s.)
    """
    from fourwd_sim.core.loop.manoeuvres import constant_input, Manoeuvre

    res = manoeuvres.run(car, Manoeuvre(4.0, 2.0, constant_input(0.0), constant_input(-20.0)))
    assert res.ref[-1, 0] == 0.0
    assert np.max(res.x) - res.x[-1] < 0.02          # it never rolls back more than 2 cm
    assert abs(res.v[-1]) < 0.02


def test_the_lqr_schedule_is_rebuilt_only_when_what_it_depends_on_changes(car) -> None:
    from dataclasses import replace

    law = TrackingController(car)
    assert law.schedule_builds == 1
    law.set_params(car)                                          # the same car
    law.set_config(replace(law.config, speed_kp=40.0))           # not an LQR input
    assert law.schedule_builds == 1
    gains = law.gains.copy()
    law.set_config(replace(law.config, steering_scale=0.1))      # an LQR weight
    assert law.schedule_builds == 2 and not np.allclose(law.gains, gains)
    law.set_params(car.with_surface('snow'))                     # the plant's stiffness
    assert law.schedule_builds == 3


def test_the_steering_leads_a_lagging_servo_and_leaves_an_ideal_one_alone(car) -> None:
    from dataclasses import replace

    servo = replace(car, steering_servo=replace(car.steering_servo, dead_time=0.02,
                                                time_constant=0.03, rate_limit=3.2))
    lead = metric_sine_steer(servo, 'closed')['yaw_rms_pct_of_amp']
    none = metric_sine_steer(servo, 'closed', ControllerConfig(servo_lead=0.0))
    ideal = metric_sine_steer(car, 'closed')['yaw_rms_pct_of_amp']
    assert lead < 0.6 * none['yaw_rms_pct_of_amp']
    assert lead < 10.0
    # an ideal servo: the lead is nothing, bit for bit
    assert ideal == metric_sine_steer(car, 'closed',
                                      ControllerConfig(servo_lead=0.0))['yaw_rms_pct_of_amp']


def test_the_torques_lead_lagging_motors_and_leave_ideal_ones_alone(car) -> None:
    from dataclasses import replace

    lagging = replace(car, motor=replace(car.motor, time_constant=0.005, dead_time=0.005))
    lead = metric_acceleration(lagging, 'closed')['speed_err_max']
    none = metric_acceleration(lagging, 'closed', ControllerConfig(motor_lead=0.0))
    assert lead < 0.95 * none['speed_err_max']
    ideal = metric_acceleration(car, 'closed')['result']
    same = metric_acceleration(car, 'closed', ControllerConfig(motor_lead=0.0))['result']
    assert np.array_equal(ideal.torques, same.torques)


def test_a_car_crawling_round_a_corner_behind_its_reference_is_not_sliding(car) -> None:
    """
    Starting up, v_r runs ahead: beta_r is a fast car's, the slow car's is kinematic.

    At 0.6 m/s and 0.6 rad/s the gripping car's beta is ~9 deg, beyond max_side_slip and
    far from beta_r at 2 m/s: that is no slide. It drives on (it used to coast there
    with drive withheld while the speed integral wound up: 24 % overshoot once it went).
    """
    law = TrackingController(car)
    v, r = 0.6, 0.6
    beta = math.atan(car.vehicle.cog_to_rear_axle * r / v)          # kinematic
    assert math.degrees(beta) > 5.0
    assert law.gripping_side_slip(v, r) == pytest.approx(beta, rel=0.1)
    omega = np.full(4, v / car.front_static_radius)
    for _ in range(50):
        law.update(np.array([2.0, math.radians(2.0), 0.6]), 0.0, v * math.cos(beta),
                   v * math.sin(beta), r, omega, 0.01)
        assert not law.stabilising


def test_the_speed_integral_does_not_wind_up_while_drive_is_withheld(car) -> None:
    law = TrackingController(car)
    omega = np.full(4, 3.0 / car.front_static_radius)
    # sliding at 3 m/s: beta 12 deg against a reference of 1 deg, the stabiliser takes over
    for _ in range(100):
        law.update(np.array([4.0, math.radians(1.0), 0.3]), 0.0, 3.0 * math.cos(0.21),
                   3.0 * math.sin(0.21), 0.3, omega, 0.01)
    assert law.stabilising
    assert law.speed_integral == 0.0


def test_a_car_behind_its_reference_steers_for_the_path_not_the_yaw_rate(car) -> None:
    # cmd_vel takes the reference to 2 m/s in 0.2 s: a car still at rest asked r_r = 0.6
    # steered 0.31 rad for it (a 0.8 m radius where the reference's path has 3.3 m), and
    # the wall-clock loop that held that command spun the car
    law = TrackingController(car)
    v_r, r_r = 2.0, 0.6
    ref = np.array([v_r, ReferenceGenerator(car).steady(v_r, 0.08)[0], r_r])
    for v in (0.05, 0.3, 1.0):
        law.reset()
        for _ in range(20):                       # past the steering rate limit
            out = law.update(ref, 0.0, v, 0.0, 0.0, np.full(4, v / car.static_radii[0]), 0.01)
        kinematic = car.vehicle.wheelbase * r_r / v_r            # L kappa of the path
        assert abs(out.steering_rad) <= 1.5 * kinematic, (v, out.steering_rad, kinematic)
