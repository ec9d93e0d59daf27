"""Steering servo and hub motors: exact responses, the envelope, one car offline and live."""
from __future__ import annotations

from dataclasses import replace
import math

from fourwd_sim.core.loop.scenario import parse_scenario, simulate
from fourwd_sim.core.loop.stepping import SteppingSession
from fourwd_sim.core.model.vehicle import motor_limit, OMEGA_FL, STEERING, TAU_FL
from fourwd_sim.core.solver.actuators import is_ideal
from fourwd_sim.errors import ParameterError
from fourwd_sim.params.flat_keys import from_flat, to_flat
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

DEAD, LAG, RATE = 0.03, 0.05, 3.0     # s, s, rad/s


def servo(car, **kw):
    return replace(car, steering_servo=replace(car.steering_servo, **kw))


def motor(car, **kw):
    return replace(car, motor=replace(car.motor, **kw))


def servo_step_analytic(t: float, step: float) -> float:
    """Dead time, then the rate-limited ramp until |e| = rate * lag, then the exponential."""
    t -= DEAD
    if t <= 0.0:
        return 0.0
    ramp_end = (step - RATE * LAG) / RATE
    if t <= ramp_end:
        return RATE * t
    return step - RATE * LAG * math.exp(-(t - ramp_end) / LAG)


@pytest.mark.parametrize('dt_s', [1e-3, 5e-4, 2e-3])
def test_the_servo_follows_dead_time_rate_limit_and_lag_exactly_at_any_physics_rate(
        car, dt_s) -> None:
    s = SteppingSession(servo(car, dead_time=DEAD, time_constant=LAG, rate_limit=RATE), dt_s, 2.0)
    s.set_steering(0, 0.3)
    got, want = [], []
    for k in range(1, 41):
        s.advance_to(k * 0.01)
        got.append(s.achieved_input(0)[STEERING])
        want.append(servo_step_analytic(k * 0.01, 0.3))
    # the delay is in seconds: the same curve at every rate, to rounding
    assert_allclose(got, want, atol=1e-12)
    assert got[2] == 0.0 and got[3] > 0.0          # still at 30 ms, moving at 40 ms
    # the rate reported at the end: the exponential's slope
    assert_allclose(s.achieved_steering_rate(0), (0.3 - got[-1]) / LAG, rtol=1e-9)
    assert s.steering[0] == 0.3                     # the command stays the command


def test_a_rate_limited_servo_without_lag_ramps_and_stops_on_the_target(car) -> None:
    s = SteppingSession(servo(car, rate_limit=2.0), 1e-3, 2.0)
    s.set_steering(0, -0.1)
    s.advance_to(0.03)
    assert_allclose(s.achieved_input(0)[STEERING], -0.06, atol=1e-12)
    assert_allclose(s.achieved_steering_rate(0), -2.0)
    s.advance_to(0.2)
    assert s.achieved_input(0)[STEERING] == -0.1
    assert s.achieved_steering_rate(0) == 0.0


def test_dead_band_holds_small_changes_and_bias_offsets_the_angle(car) -> None:
    s = SteppingSession(servo(car, dead_band=0.01, bias=0.005, time_constant=0.01), 1e-3, 2.0)
    assert s.achieved_input(0)[STEERING] == 0.005      # centred on its bias at start
    s.set_steering(0, 0.008)                           # inside the band: stays
    s.advance_to(0.3)
    assert_allclose(s.achieved_input(0)[STEERING], 0.005, atol=1e-12)
    s.set_steering(0, 0.1)                             # beyond: to 0.1 - band, plus bias
    s.advance_to(0.6)
    assert_allclose(s.achieved_input(0)[STEERING], 0.1 - 0.01 + 0.005, atol=1e-9)
    s.set_steering(0, 0.095)                           # back by less than 2 bands: holds
    s.advance_to(0.9)
    assert_allclose(s.achieved_input(0)[STEERING], 0.095, atol=1e-9)


def test_motor_envelope_points() -> None:
    stall, w0, pmax = 0.6, 200.0, 20.0
    # stall line 0.6 (1 - w / 200) meets the power hyperbola 20 / w at w = 50 and w = 150
    assert motor_limit(1.0, 0.0, stall, w0, pmax) == stall
    assert_allclose(motor_limit(1.0, 20.0, stall, w0, pmax), 0.6 * 0.9)
    assert_allclose(motor_limit(1.0, 100.0, stall, w0, pmax), 0.2)          # power bound
    assert_allclose(motor_limit(-1.0, 100.0, stall, w0, pmax), -0.2)        # braking too
    assert_allclose(motor_limit(-1.0, -180.0, stall, w0, pmax), -0.6 * 0.1)  # reverse
    assert motor_limit(1.0, 250.0, stall, w0, pmax) == 0.0                  # past no-load
    # braking regenerates: the back-EMF line does not cut it, the stall and power limits do
    assert_allclose(motor_limit(1.0, -180.0, stall, w0, pmax), pmax / 180.0)
    assert_allclose(motor_limit(-1.0, 250.0, stall, w0, pmax), -pmax / 250.0)
    assert motor_limit(-1.0, 20.0, stall, w0, pmax) == -stall
    assert motor_limit(0.1, 100.0, stall, w0, pmax) == 0.1                  # inside
    assert motor_limit(5.0, 1e3, math.inf, math.inf, math.inf) == 5.0       # ideal


def test_motor_lag_and_dead_time_are_exact_and_the_effort_is_the_envelope(car) -> None:
    p = motor(car, time_constant=0.02, dead_time=0.01)
    s = SteppingSession(p, 1e-3, 2.0, command_timeout_s=10.0)
    s.set_torques(0, [0.4] * 4, 0.0)
    for t in (0.005, 0.01, 0.03, 0.05):
        s.advance_to(t)
        want = 0.4 * (1.0 - math.exp(-max(t - 0.01, 0.0) / 0.02))
        assert_allclose(s.achieved_input(0)[TAU_FL:], [want] * 4, atol=1e-12)
    # a motor with a low no-load speed delivers less than is asked at speed
    q = motor(car, stall_torque=0.6, no_load_speed=60.0)
    s = SteppingSession(q, 1e-3, 2.0, command_timeout_s=10.0)
    s.set_torques(0, [0.5] * 4, 0.0)
    s.advance_to(0.2)
    w = s.state(0)[OMEGA_FL:OMEGA_FL + 4]
    assert_allclose(s.achieved_torques(0), 0.6 * (1.0 - np.abs(w) / 60.0), rtol=1e-12)


def test_the_motors_cap_the_wheel_speed_at_no_load(car) -> None:
    q = motor(car, stall_torque=0.6, no_load_speed=80.0)
    s = SteppingSession(q, 1e-3, 0.0, command_timeout_s=100.0)
    s.set_torques(0, [0.6] * 4, 0.0)
    s.advance_to(8.0)
    w = s.state(0)[OMEGA_FL:OMEGA_FL + 4]
    assert np.all(w < 80.0) and np.all(w > 60.0)         # near, never past no-load
    ideal = SteppingSession(car, 1e-3, 0.0, command_timeout_s=100.0)
    ideal.set_torques(0, [0.6] * 4, 0.0)
    ideal.advance_to(2.0)
    assert np.all(ideal.state(0)[OMEGA_FL:OMEGA_FL + 4] > 100.0)   # no limit: it goes on


def test_simulate_and_the_session_give_the_same_actuated_car_bit_for_bit(car) -> None:
    p = motor(servo(car, dead_time=0.02, time_constant=0.04, rate_limit=4.0, dead_band=0.002,
                    bias=0.01),
              time_constant=0.02, dead_time=0.005, stall_torque=0.6, no_load_speed=250.0,
              max_power=40.0)
    inputs = [{'t': 0.01 * k, 'steering': 0.2 * math.sin(0.03 * k),
               'torques': [0.3 + 0.2 * math.sin(0.05 * k)] * 4} for k in range(200)]
    tr = simulate(p, parse_scenario({'duration': 2.0, 'initial_speed': 2.0,
                                     'output_rate': 100, 'inputs': inputs}))
    s = SteppingSession(p, 1e-3, 2.0)
    xs = []
    for k, step in enumerate(inputs):
        s.set_steering(0, step['steering'])
        s.set_torques(0, step['torques'], s.time_s)
        s.advance_to(0.01 * (k + 1))
        xs.append(s.state(0).copy())
    assert_array_equal(tr.x[1:], np.array(xs))
    assert_array_equal(tr.u[-1], s.achieved_input(0))
    # and the actuators acted: the car saw less steering than it was told
    ideal = simulate(car, parse_scenario({'duration': 2.0, 'initial_speed': 2.0,
                                          'output_rate': 100, 'inputs': inputs}))
    assert np.max(np.abs(tr.u[:, STEERING] - ideal.u[:, STEERING])) > 0.02


def test_actuated_integration_converges_with_the_step(car) -> None:
    p = motor(servo(car, dead_time=0.02, time_constant=0.04, rate_limit=4.0),
              time_constant=0.02, dead_time=0.005)
    end = {}
    for dt in (1e-3, 1e-4):
        s = SteppingSession(p, dt, 2.0)
        for k in range(1, 201):
            s.set_steering(0, 0.15 * math.sin(0.03 * k))
            s.set_torques(0, [0.2 + 0.1 * math.sin(0.05 * k)] * 4, s.time_s)
            s.advance_to(0.01 * k)
        end[dt] = s.state(0).copy()
    scale = np.maximum(np.abs(end[1e-4]), 1.0)
    assert np.max(np.abs(end[1e-3] - end[1e-4]) / scale) < 2e-3


def test_actuator_keys_are_validated_and_round_trip(car) -> None:
    with pytest.raises(ParameterError, match=r'actuators\.steering\.time_constant: must be >= 0'):
        from_flat({'actuators.steering.time_constant': -0.1})
    with pytest.raises(ParameterError, match=r'actuators\.motor\.stall_torque: must be > 0'):
        from_flat({'actuators.motor.stall_torque': 0.0})
    with pytest.raises(ParameterError, match="did you mean 'actuators.motor.dead_time'"):
        from_flat({'actuators.motor.deadtime': 0.01})
    assert is_ideal(car)
    p = from_flat({**to_flat(car), 'actuators.motor.time_constant': 0.02})
    assert not is_ideal(p) and to_flat(p)['actuators.motor.time_constant'] == 0.02
    assert from_flat(to_flat(p)) == p


@pytest.mark.parametrize('v0', [10.0, 13.0])
def test_the_realistic_car_brakes_above_its_no_load_speed_at_its_power_limit(config_dir,
                                                                             v0) -> None:
    # 250 rad/s no-load speed at r = 0.05 m is 12.5 m/s: a back-EMF line for braking left
    # the car at 13 m/s without brakes and braked it at 2.9 m/s^2 from 10 m/s
    from fourwd_sim.core.loop.scenario import parse_scenario, simulate
    from fourwd_sim.core.model.vehicle import VX
    from fourwd_sim.params.files import load_params

    p = load_params(config_dir / 'model_car_realistic.yaml')
    scenario = parse_scenario({'duration': 0.5, 'initial_speed': v0,
                               'inputs': [{'t': 0.0, 'steering': 0.0, 'torques': [-0.6] * 4}]})
    tr = simulate(p, scenario)
    m = (tr.t >= 0.1) & (tr.t <= 0.4)           # after the current loop's lag
    decel = -np.polyfit(tr.t[m], tr.x[m, VX], 1)[0]
    # four motors at 30 W each, less the wheels' own share, plus rolling resistance
    v = float(np.mean(tr.x[m, VX]))
    power_bound = 4 * p.motor.max_power / (p.vehicle.mass * v) + \
        p.vehicle.rolling_resistance * p.vehicle.gravity
    assert 0.9 * power_bound < decel <= power_bound, (decel, power_bound)
