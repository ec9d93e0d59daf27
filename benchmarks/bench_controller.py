"""
Tracking controller acceptance table, one run: open vs closed loop, ideal vs realistic car.

Columns: the open loop and the closed loop on the report's ideal car (ground truth);
the closed loop on ``config/model_car_realistic.yaml`` (servo, hub motors, load transfer)
with ground truth, and with ``feedback: sensors`` (IMU and encoders with their noise and
dead times, through the side-slip observer). A second table adds each effect alone to the
ideal car: what it costs in tracking error.

Run: ``.venv/bin/python benchmarks/bench_controller.py``.
"""
from __future__ import annotations

from dataclasses import replace

from fourwd_sim import config_path
from fourwd_sim.analysis.acceptance import (metric_acceleration, metric_sine_steer,
                                            metric_step_steer, metric_surface_jump,
                                            metric_torque_only)
from fourwd_sim.params.files import default_params, load_params, load_sensors
from fourwd_sim.params.model_params import ModelParams
from fourwd_sim.params.sensor_settings import SensorSuite


def rows_for(p: ModelParams, mode: str, sensors: SensorSuite | None = None) -> list:
    """Return (metric, value, target) rows of the six manoeuvres."""
    kw = {'sensors': sensors}
    m1 = metric_step_steer(p, mode, **kw)
    m2 = metric_acceleration(p, mode, **kw)
    m3 = metric_sine_steer(p, mode, **kw)
    m4w = metric_step_steer(p, mode, 'wet_asphalt', **kw)
    m4s = metric_step_steer(p, mode, 'snow', **kw)
    m5 = metric_torque_only(p, mode, **kw)
    m6 = metric_surface_jump(p, mode, **kw)
    return [
        ('1 step steer: yaw RMS after 0.5 s (% of r_ss)', m1['yaw_rms_pct'], '<= 5'),
        ('1 step steer: max |beta - beta_r| (deg)', m1['beta_err_max_deg'], '<= 0.5'),
        ('2 accel 0->4 m/s: max speed error after 0.3 s (m/s)', m2['speed_err_max'], '<= 0.05'),
        ('2 accel: max slip / peak slip', m2['slip_over_peak'], '< 1'),
        ('3 sine 0.5 Hz: yaw RMS (% of amplitude)', m3['yaw_rms_pct_of_amp'], '<= 10'),
        ('4 wet: max |beta| (deg)', m4w['beta_max_deg'], '<= 5'),
        ('4 wet: yaw RMS (% of r_ss)', m4w['yaw_rms_pct'], 'bounded'),
        ('4 snow: max |beta| (deg)', m4s['beta_max_deg'], '<= 5'),
        ('4 snow: yaw RMS (% of r_ss)', m4s['yaw_rms_pct'], 'bounded'),
        ('5 torque only: |r - r_r| steady (% of r_r)', m5['yaw_err_pct'], '<= 10'),
        ('6 dry -> ice mid-corner: max |beta| (deg)', m6['beta_max_deg'], 'no spin'),
        ('6 dry -> ice: heading change (deg)', m6['heading_change_deg'], ''),
    ]


def table(columns: list[tuple[str, list]]) -> None:
    """Print rows side by side, one column per configuration."""
    print(f"{'metric':53s}" + ''.join(f' {name:>10s}' for name, _ in columns) + '  target')
    for i, (name, _, target) in enumerate(columns[0][1]):
        print(f'{name:53s}' + ''.join(f' {rows[i][1]:10.3f}' for _, rows in columns)
              + f'  {target}')


def main() -> None:
    ideal = default_params()
    path = config_path('model_car_realistic.yaml')
    real, sensors = load_params(path), load_sensors(path)
    assert sensors is not None
    table([('open', rows_for(ideal, 'open')), ('closed', rows_for(ideal, 'closed')),
           ('real', rows_for(real, 'closed')), ('real+sens', rows_for(real, 'closed', sensors))])
    print('open = driver steering passed through, equal torques m a_x r / 4 (ideal car); '
          'closed = the controller on ground truth; real = config/model_car_realistic.yaml '
          '(servo, motors, load transfer); real+sens = the same on its IMU and encoders')
    print('torque-only open loop: driver steering 0.1 rad applied (it may steer)')
    print()
    print('Each effect alone on the ideal car, closed loop (what it costs):')
    effects = [
        ('ideal', ideal, None),
        ('servo', replace(ideal, steering_servo=real.steering_servo), None),
        ('motors', replace(ideal, motor=real.motor), None),
        ('load', replace(ideal, vehicle=real.vehicle), None),
        ('sensors', ideal, sensors),
        ('all', real, sensors),
    ]
    table([(name, rows_for(p, 'closed', s)) for name, p, s in effects])


if __name__ == '__main__':
    main()
