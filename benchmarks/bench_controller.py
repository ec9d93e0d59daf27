"""
Tracking controller acceptance table: open loop vs closed loop, one run.

Run: ``.venv/bin/python benchmarks/bench_controller.py``.
"""
from __future__ import annotations

from fourwd_sim.analysis.acceptance import (metric_acceleration, metric_sine_steer,
                                            metric_step_steer, metric_surface_jump,
                                            metric_torque_only)
from fourwd_sim.core.paramfile import default_params


def main() -> None:
    p = default_params()
    rows = []
    for mode in ('open', 'closed'):
        m1 = metric_step_steer(p, mode)
        m2 = metric_acceleration(p, mode)
        m3 = metric_sine_steer(p, mode)
        m4w = metric_step_steer(p, mode, 'wet_asphalt')
        m4s = metric_step_steer(p, mode, 'snow')
        m5 = metric_torque_only(p, mode)
        m6 = metric_surface_jump(p, mode)
        rows.append((mode, [
            ('1 step steer: yaw RMS after 0.5 s (% of r_ss)', m1['yaw_rms_pct'], '<= 5'),
            ('1 step steer: max |beta - beta_r| (deg)', m1['beta_err_max_deg'], '<= 0.5'),
            ('2 accel 0->4 m/s: max speed error after 0.3 s (m/s)', m2['speed_err_max'],
             '<= 0.05'),
            ('2 accel: max slip / peak slip', m2['slip_over_peak'], '< 1'),
            ('3 sine 0.5 Hz: yaw RMS (% of amplitude)', m3['yaw_rms_pct_of_amp'], '<= 10'),
            ('4 wet: max |beta| (deg)', m4w['beta_max_deg'], '<= 5'),
            ('4 wet: yaw RMS (% of r_ss)', m4w['yaw_rms_pct'], 'bounded'),
            ('4 snow: max |beta| (deg)', m4s['beta_max_deg'], '<= 5'),
            ('4 snow: yaw RMS (% of r_ss)', m4s['yaw_rms_pct'], 'bounded'),
            ('5 torque only: |r - r_r| steady (% of r_r)', m5['yaw_err_pct'], '<= 10'),
            ('6 dry -> ice mid-corner: max |beta| (deg)', m6['beta_max_deg'], 'no spin'),
            ('6 dry -> ice: heading change (deg)', m6['heading_change_deg'], ''),
        ]))
    print(f"{'metric':55s} {'open loop':>10s} {'closed':>10s}  target")
    for (name, a, target), (_, b, _) in zip(rows[0][1], rows[1][1]):
        print(f'{name:55s} {a:10.3f} {b:10.3f}  {target}')
    print('open loop = driver steering passed through, equal torques m a_x r / 4')
    print('torque-only open loop: driver steering 0.1 rad applied (it may steer)')


if __name__ == '__main__':
    main()
