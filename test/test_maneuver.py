"""
``fourwd-sim maneuver``: ISO 7401's step steer against an independent integration.

The reference here: scipy's Radau on the public model contract ``f(t, x, u, params)``
with the trajectory's own commands (the ideal car: what is commanded is what it gets),
and the step-steer values computed by this file's own code from that solution. The
solution is golden data (``python test/golden.py --radau``, ``golden.step_steer_radau``,
about 40 s): the test holds the run's commands to the ones it was integrated with.
"""
from __future__ import annotations

import json
import math

from cli_run import run_cli
from fourwd_sim.analysis.maneuver import FULL_SIZE_WHEELBASE_M, run_maneuver
from fourwd_sim.core.solver.steady import SteadySolver
import golden
import numpy as np
import pytest


def _own_values(t, steer, r, t_steady):
    d_ss, r_ss = np.mean(steer[t >= t_steady]), np.mean(r[t >= t_steady])
    t50 = t[np.argmax(np.abs(steer) >= 0.5 * abs(d_ss))]
    t90 = t[np.argmax((t >= t50) & (np.abs(r) >= 0.9 * abs(r_ss)))]
    k = np.argmax(np.abs(r) * (t >= t50))
    return r_ss / d_ss, t90 - t50, t[k] - t50, abs(r[k]) / abs(r_ss) - 1


def test_step_steer_matches_an_independent_integration(car, tmp_path) -> None:
    run = run_maneuver(car, 'step-steer', tmp_path)
    cols = run.header.split(',')
    t = run.table[:, 0]
    u_cmd = run.table[:, [cols.index(n) for n in golden.STEP_STEER_COMMANDS]]
    ref = golden.load('radau')
    # the reference was integrated from these commands and this start
    np.testing.assert_array_equal(t, ref['step_steer_t'])
    np.testing.assert_allclose(u_cmd, ref['step_steer_u'], rtol=1e-12, atol=1e-15)
    assert run.metrics['speed_m_s'] == pytest.approx(ref['step_steer_speed'][0], rel=1e-12)
    r_ref = ref['step_steer_yaw_rate']
    t_steady = t[-1] - run.metrics['scale']['time']
    gain, t_resp, t_peak, overshoot = _own_values(t, u_cmd[:, 0], r_ref, t_steady)
    m = run.metrics
    assert m['yaw_rate_steady_gain_1_s'] == pytest.approx(gain, rel=2e-3)
    assert m['yaw_rate_response_time_s'] == pytest.approx(t_resp, abs=2e-3)
    assert m['yaw_rate_peak_response_time_s'] == pytest.approx(t_peak, abs=0.01)
    assert m['yaw_rate_overshoot'] == pytest.approx(overshoot, abs=2e-3)
    # the step aims at a steady 4 m/s^2 (ISO 7401), at 80 km/h scaled by Froude
    assert m['steady_lateral_acceleration_m_s2'] == pytest.approx(4.0, rel=0.03)
    lam = car.vehicle.wheelbase / FULL_SIZE_WHEELBASE_M
    assert m['speed_m_s'] == pytest.approx(80 / 3.6 * math.sqrt(lam))
    assert m['scale'] == {'length': lam, 'time': math.sqrt(lam), 'speed': math.sqrt(lam)}
    assert len(t) == int(round(t[-1] * 1000)) + 1 and cols[-2:] == ['ax', 'ay']   # 1 ms
    # a_y as the IMU measures it: at steady state v r
    ay = run.table[:, cols.index('ay')]
    np.testing.assert_allclose(ay[-1], run.table[-1, cols.index('v')] * r_ref[-1], rtol=1e-2)
    assert np.all(u_cmd[:, 1:] == u_cmd[0, 1:])      # torques held at the pre-steer value
    assert (tmp_path / 'report.md').is_file() and (tmp_path / 'step_steer.png').is_file()
    assert json.loads((tmp_path / 'metrics.json').read_text())['maneuver'] == 'step-steer'


def test_the_steady_gain_is_the_steady_state_solvers(car, tmp_path) -> None:
    """The steady yaw-rate gain against the steady state at the run's final speed."""
    run = run_maneuver(car, 'step-steer', tmp_path)
    cols = run.header.split(',')
    v_end = float(run.table[-1, cols.index('v')])
    delta = run.metrics['steering_amplitude_rad']
    st = SteadySolver(car, v_end).solve(delta, 0.0, SteadySolver(car, v_end).initial())
    assert st is not None
    gain = st.yaw_rate / delta
    assert run.metrics['yaw_rate_steady_gain_1_s'] == pytest.approx(gain, rel=5e-3)


@pytest.mark.parametrize('args, words', [
    (['handbrake-turn'], 'unknown maneuver'),
    (['step-steer', '--amplitude', '0.1', '--amplitude-factor', '2'], 'give one of them'),
    (['step-steer', '--speed', '40'], 'outside'),
    (['step-steer', '--amplitude', '1.0'], 'max_steering_angle'),
    (['step-steer', '--ros'], 'needs --loop closed'),
    (['double-lane-change', '--ros', '--loop', 'closed', '--find-max-speed'],
     '--find-max-speed bisects offline'),
    (['step-steer', '--find-max-speed'], 'double-lane-change only'),
])
def test_refused_options_name_themselves(tmp_path, args, words) -> None:
    res = run_cli('maneuver', *args, '--out', str(tmp_path / 'o'), timeout=120)
    assert res.returncode == 2 and words in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_the_understeer_gradient_is_that_of_the_steady_states(car, tmp_path,
                                                              monkeypatch) -> None:
    """ISO 4138's K from the slow ramp against steady states solved by root finding."""
    from scipy.optimize import brentq

    run = run_maneuver(car, 'slowly-increasing-steer', tmp_path)
    m = run.metrics
    v = m['speed_m_s']
    solver = SteadySolver(car, v)
    guess = [solver.initial()]

    def steady(delta: float):
        st = solver.solve(delta, 0.0, guess[0])
        assert st is not None
        guess[0] = st.z
        return st

    lw = car.vehicle.wheelbase
    # steady states at a_y = 0.5 ... 3 m/s^2: the steering for each by root finding
    ay_pts, excess = [], []
    for ay in np.linspace(0.5, 3.0, 6):
        d = brentq(lambda q: v * steady(q).yaw_rate - ay, 1e-4, 0.02, xtol=1e-12)
        r = steady(d).yaw_rate
        ay_pts.append(v * r)
        excess.append(d - lw * r / v)
    k_ss = np.polyfit(ay_pts, excess, 1)[0]
    # the standard's ramp is not infinitely slow: r lags the steering, and K reads a little
    # high (6e-5 rad per m/s^2 here); at a quarter of the rate a quarter of that
    bias = m['understeer_gradient_rad_s2_per_m'] - k_ss
    assert 0.0 < bias < 1e-4
    import fourwd_sim.analysis.maneuver as maneuver

    monkeypatch.setattr(maneuver, 'RAMP_RATE_RAD_S', maneuver.RAMP_RATE_RAD_S / 4)
    slower = run_maneuver(car, 'slowly-increasing-steer', tmp_path / 'slow').metrics
    slow_bias = slower['understeer_gradient_rad_s2_per_m'] - k_ss
    assert slow_bias == pytest.approx(bias / 4, rel=0.2)
    assert abs(k_ss) < 1e-4                 # the report's car: neutral in its linear range
    assert m['characteristic_speed_m_s'] is None and m['critical_speed_m_s'] is None
    # and it understeers towards the limit (the front saturates first)
    along = m['understeer_gradient_at_lateral_acceleration_rad_s2_per_m']
    assert along[-1] > 10 * abs(along[0])
    assert m['max_lateral_acceleration_m_s2'] == pytest.approx(
        car.tyre.peak_mu * car.vehicle.gravity, rel=0.05)
    # at 0.3 g the same lag: the ramp is ahead of the steady angle by rate x lag
    d03 = brentq(lambda q: v * steady(q).yaw_rate - 0.3 * 9.81, 1e-4, 0.02, xtol=1e-12)
    ahead = m['steering_at_0_3_g_rad'] - d03
    assert 0.0 < ahead < 0.1 * d03
    assert slower['steering_at_0_3_g_rad'] - d03 == pytest.approx(ahead / 4, rel=0.2)


def _swd_own(tmp_path, scale_t):
    d = np.genfromtxt(tmp_path / 'trajectory.csv', delimiter=',', names=True)
    t, steer, r = d['t'], d['steering_cmd'], d['yaw_rate']
    nz = np.nonzero(steer != 0.0)[0]
    t_bos, t_cos = t[nz[0]] - 1e-3, t[nz[-1]] + 1e-3
    flip = nz[np.nonzero(np.sign(steer[nz]) != np.sign(steer[nz[0]]))[0][0]]
    s = -np.sign(steer[nz[0]]) * r
    k = next(j for j in range(flip + 1, len(t) - 1) if s[j] >= s[j - 1] and s[j] > s[j + 1]
             and s[j] > 0)
    ratios = [np.interp(t_cos + q * scale_t, t, r) / r[k] for q in (1.0, 1.75)]
    t_d = t_bos + 1.07 * scale_t
    return ratios, abs(np.interp(t_d, t, d['y']) - d['y'][0]), r[k]


def test_sine_with_dwell_values_recomputed_from_the_trajectory(car, tmp_path) -> None:
    ramp = run_maneuver(car, 'slowly-increasing-steer', tmp_path / 'ramp').metrics
    out = {}
    for factor in (3.0, 6.5):
        m = run_maneuver(car, 'sine-with-dwell', tmp_path / str(factor),
                         factor=factor).metrics
        assert m['steering_amplitude_rad'] == pytest.approx(
            factor * ramp['steering_at_0_3_g_rad'], rel=1e-12)
        ratios, disp, peak = _swd_own(tmp_path / str(factor), m['scale']['time'])
        assert m['first_yaw_rate_peak_rad_s'] == pytest.approx(peak, rel=1e-9)   # CSV digits
        np.testing.assert_allclose([m['yaw_rate_ratio_at_1_00_s'],
                                    m['yaw_rate_ratio_at_1_75_s']], ratios, atol=5e-3)
        # the beginning of steer is known to the sample (1 ms) from the CSV: at up to
        # 3 m/s of lateral speed, 3 mm
        assert m['lateral_displacement_m'] == pytest.approx(disp, abs=5e-3)
        out[factor] = m
    # 3 x the 0.3 g steering: moved over enough and stable; 6.5 x (FMVSS): this car,
    # coasting and unaided, spins (the yaw rate a second after the steer exceeds its peak)
    assert out[3.0]['passed'] and abs(out[3.0]['yaw_rate_ratio_at_1_00_s']) < 0.35
    assert not out[6.5]['passed'] and out[6.5]['yaw_rate_ratio_at_1_00_s'] > 1.0
    assert out[6.5]['lateral_displacement_m'] >= out[6.5]['lateral_displacement_required_m']


def test_sine_with_dwell_refuses_a_road_without_0_3_g(car, tmp_path) -> None:
    from fourwd_sim.analysis.maneuver import ManeuverError

    with pytest.raises(ManeuverError, match='cannot give the 0.3 g'):
        run_maneuver(car, 'sine-with-dwell', tmp_path, surface='ice')


def test_swept_sine_low_frequency_gain_is_the_steady_and_the_analytic_one(
        car, tmp_path) -> None:
    from fourwd_sim.core.control.reference import LinearModel

    m = run_maneuver(car, 'swept-sine', tmp_path).metrics
    v = m['speed_m_s']
    f_hz = np.array(m['frequency_hz'])
    assert len(f_hz) >= 8 and f_hz[0] < 1.0                      # coherent points, scaled
    delta = m['steering_amplitude_rad']
    st = SteadySolver(car, v).solve(delta, 0.0, SteadySolver(car, v).initial())
    steady_gain = st.yaw_rate / delta
    assert m['yaw_rate_gain_1_s'][0] == pytest.approx(steady_gain, rel=0.05)
    # the chapter 3 model's transfer function, written out here: r/delta at s = j w
    a, b = LinearModel.of_plant(car).lateral_matrices(v)
    for k in (0, 1):
        s_ = 2j * np.pi * f_hz[k]
        h = np.linalg.solve(s_ * np.eye(2) - a, b[:, 0])[1]
        assert m['linear_model_yaw_rate_gain_1_s'][k] == pytest.approx(abs(h), rel=1e-9)
        assert m['yaw_rate_gain_1_s'][k] == pytest.approx(abs(h), rel=0.05)
        assert m['yaw_rate_phase_deg'][k] == pytest.approx(np.degrees(np.angle(h)), abs=3.0)
    # the gain falls with frequency and the phase lags
    assert m['yaw_rate_gain_1_s'][-1] < m['yaw_rate_gain_1_s'][0]
    assert m['yaw_rate_phase_deg'][-1] < m['yaw_rate_phase_deg'][0]
    assert (tmp_path / 'swept_sine_bode.png').is_file()


def test_a_double_lane_change_passes_on_dry_and_fails_on_ice(car, tmp_path) -> None:
    dry = run_maneuver(car, 'double-lane-change', tmp_path / 'dry', speed=2.0).metrics
    ice = run_maneuver(car, 'double-lane-change', tmp_path / 'ice', speed=2.0,
                       surface='ice').metrics
    assert dry['passed'] and not ice['passed']
    # the failure is the car's: on ice it slides (the driver stays on its line on dry)
    assert ice['max_lateral_deviation_m'] > 3 * dry['max_lateral_deviation_m']
    assert (tmp_path / 'dry' / 'double_lane_change.png').is_file()


def test_the_highest_passing_speed_is_found_and_fails_by_saturation(car, tmp_path) -> None:
    from fourwd_sim.analysis.maneuver import double_lane_change_run, Scale

    m = run_maneuver(car, 'double-lane-change', tmp_path, speed=2.0,
                     find_max_speed=True).metrics
    v_max = m['max_passed_speed_m_s']
    assert 3.0 < v_max < car.reference.max_speed
    scale = Scale.of(car)
    assert double_lane_change_run(car, v_max, scale)['metrics']['passed']
    above = double_lane_change_run(car, v_max + 1.0, scale)['metrics']
    assert not above['passed']


def test_closed_loop_step_steer_follows_the_reference(car, tmp_path) -> None:
    """The driver's step through the reference model and controller (report Figure 1)."""
    from fourwd_sim.core.control.reference import ReferenceGenerator

    run = run_maneuver(car, 'step-steer', tmp_path, loop='closed')
    cols = run.header.split(',')
    assert cols[-3:] == ['v_r', 'beta_r', 'r_r'] and run.metrics['loop'] == 'closed'
    t = run.table[:, 0]
    assert np.all(np.diff(t) == pytest.approx(1e-3))           # every physics step
    tail = t >= t[-1] - run.metrics['scale']['time']
    r, r_r = run.table[tail, cols.index('yaw_rate')], run.table[tail, cols.index('r_r')]
    np.testing.assert_allclose(r, r_r, rtol=0.01)
    delta = run.metrics['steering_amplitude_rad']
    v_end = float(np.mean(run.table[tail, cols.index('v_r')]))
    _, r_ss = ReferenceGenerator(car).steady(v_end, delta)
    assert run.metrics['yaw_rate_steady_gain_1_s'] == pytest.approx(r_ss / delta, rel=0.01)


def test_closed_loop_sine_with_dwell_passes_where_the_open_car_spins(car, tmp_path) -> None:
    open_ = run_maneuver(car, 'sine-with-dwell', tmp_path / 'open').metrics
    closed = run_maneuver(car, 'sine-with-dwell', tmp_path / 'closed', loop='closed').metrics
    assert not open_['passed'] and open_['yaw_rate_ratio_at_1_00_s'] > 1.0
    assert closed['passed'] and abs(closed['yaw_rate_ratio_at_1_00_s']) < 0.35
    assert closed['steering_amplitude_rad'] == open_['steering_amplitude_rad']


def test_closed_loop_handling_is_the_references(car, tmp_path) -> None:
    """Through the controller the car has the reference's understeer and its grip bound."""
    from fourwd_sim.core.control.reference import ReferenceGenerator

    ramp = run_maneuver(car, 'slowly-increasing-steer', tmp_path / 'ramp', loop='closed')
    k = car.reference.understeer_gradient
    assert ramp.metrics['understeer_gradient_rad_s2_per_m'] == pytest.approx(k, rel=0.05)
    bound = car.reference.friction_margin * car.tyre.peak_mu * car.vehicle.gravity
    assert ramp.metrics['max_lateral_acceleration_m_s2'] == pytest.approx(bound, rel=0.02)
    sweep = run_maneuver(car, 'swept-sine', tmp_path / 'sweep', loop='closed').metrics
    delta = sweep['steering_amplitude_rad']
    _, r_ss = ReferenceGenerator(car).steady(sweep['speed_m_s'], delta)
    assert sweep['yaw_rate_gain_1_s'][0] == pytest.approx(r_ss / delta, rel=0.05)
    dlc = run_maneuver(car, 'double-lane-change', tmp_path / 'dlc', speed=2.0,
                       loop='closed').metrics
    assert dlc['passed'] and dlc['loop'] == 'closed'
