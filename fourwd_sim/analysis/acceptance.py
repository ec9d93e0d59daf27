"""The tracking controller's acceptance manoeuvres and metrics (open vs closed loop)."""
from __future__ import annotations

from dataclasses import replace
import math

import numpy as np

from ..core.loop.manoeuvres import constant_input, LoopResult, Manoeuvre, run, step_input
from ..params.controller_gains import ControllerConfig
from ..params.model_params import ModelParams
from ..params.sensor_settings import SensorSuite


STEP_T = 0.5


def yaw_rms_after(res: LoopResult, t_from: float) -> float:
    m = res.t >= t_from
    return float(np.sqrt(np.mean((res.yaw_rate[m] - res.ref[m, 2]) ** 2)))


def metric_step_steer(params: ModelParams, mode: str, surface_name: str = 'dry_asphalt',
                      config: ControllerConfig | None = None,
                      sensors: SensorSuite | None = None) -> dict:
    """1./4. Step steer 0 -> 0.1 rad at 3 m/s."""
    p = params.with_surface(surface_name)
    res = run(p, Manoeuvre(4.0, 3.0, step_input(STEP_T, 0.1), constant_input(0.0)), mode, config,
              sensors=sensors)
    r_ss = float(res.ref[-1, 2])
    m = res.t >= STEP_T + 0.5
    return {'yaw_rms_pct': 100 * yaw_rms_after(res, STEP_T + 0.5) / abs(r_ss),
            'beta_err_max_deg': math.degrees(float(np.max(np.abs(res.beta[m] - res.ref[m, 1])))),
            'beta_max_deg': math.degrees(float(np.max(np.abs(res.beta)))),
            'r_ref_ss': r_ss, 'r_ss': float(res.yaw_rate[-1]),
            'lat_acc_ref': float(res.ref[-1, 0] * r_ss), 'result': res}


def metric_acceleration(params: ModelParams, mode: str,
                        config: ControllerConfig | None = None,
                        sensors: SensorSuite | None = None) -> dict:
    """2. 0 -> 4 m/s at 2 m/s^2 from rest, straight."""
    res = run(params, Manoeuvre(3.0, 0.0, constant_input(0.0), lambda t: 2.0 if t < 2.0 else 0.0),
              mode, config, sensors=sensors)
    m = res.t >= 0.3
    return {'speed_err_max': float(np.max(np.abs(res.v[m] - res.ref[m, 0]))),
            'slip_over_peak': float(np.max(res.slip / res.peak_slip[:, None])),
            'v_end': float(res.v[-1]), 'result': res}


def metric_sine_steer(params: ModelParams, mode: str,
                      config: ControllerConfig | None = None,
                      sensors: SensorSuite | None = None) -> dict:
    """3. Sine steer 0.5 Hz, 0.1 rad at 3 m/s."""
    amp = 0.1
    res = run(params, Manoeuvre(6.0, 3.0, lambda t: amp * math.sin(math.pi * t),
                                constant_input(0.0)), mode, config, sensors=sensors)
    m = res.t >= 1.0
    r_amp = float(np.max(np.abs(res.ref[m, 2])))
    return {'yaw_rms_pct_of_amp': 100 * yaw_rms_after(res, 1.0) / r_amp, 'r_ref_amp': r_amp,
            'result': res}


def metric_torque_only(params: ModelParams, mode: str,
                       config: ControllerConfig | None = None,
                       sensors: SensorSuite | None = None) -> dict:
    """5. Driver steering 0.1 rad at 2 m/s; the car may not steer."""
    p = replace(params, reference=replace(params.reference, steering_mode='torque_only'))
    res = run(p, Manoeuvre(5.0, 2.0, step_input(STEP_T, 0.1), constant_input(0.0)), mode, config,
              sensors=sensors)
    r_ref = float(res.ref[-1, 2])
    tail = res.t >= 4.0
    return {'yaw_err_pct': 100 * abs(float(np.mean(res.yaw_rate[tail])) - r_ref) / abs(r_ref),
            'steer_max': float(np.max(np.abs(res.steering))) if mode == 'closed' else float('nan'),
            'r_ref': r_ref, 'r': float(np.mean(res.yaw_rate[tail])), 'result': res}


def metric_surface_jump(params: ModelParams, mode: str,
                        config: ControllerConfig | None = None,
                        sensors: SensorSuite | None = None) -> dict:
    """6. Dry asphalt -> ice mid-corner (the controller is not told)."""
    res = run(params, Manoeuvre(5.0, 3.0, step_input(STEP_T, 0.1), constant_input(0.0),
                                surface_switch=(2.0, 'ice')), mode, config, sensors=sensors)
    yaw = np.unwrap(np.cumsum(res.yaw_rate) * 0.01)
    return {'beta_max_deg': math.degrees(float(np.max(np.abs(res.beta)))),
            'heading_change_deg': math.degrees(float(yaw[-1] - yaw[0])),
            'r_max': float(np.max(np.abs(res.yaw_rate))), 'result': res}
