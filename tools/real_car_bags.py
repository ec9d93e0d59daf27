#!/usr/bin/env python3
"""
Record two runs of a car as its own bags would hold them: commands, IMU, encoders, steering.

    tools/real_car_bags.py PARAMS.yaml OUT_DIR

OUT_DIR/run1_mocap (with odom, as from motion capture): the drive made for identify
(fourwd_sim.bag.sensor_run.identification_drive, its torques sized on the default car,
what the user knows); OUT_DIR/run2 (without odom): another drive (excitation), for
validation. On a wall clock starting at 1.7e9 s, logged 2 ms after their stamps, under
/realcar. docs/validation.md uses them.
"""
from __future__ import annotations

from pathlib import Path
import sys

from fourwd_sim.bag.sensor_run import (excitation, identification_drive, Recorded,
                                       write_sensor_bag)
from fourwd_sim.params.files import default_params, load_params, load_sensors


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    params, out = load_params(argv[0]), Path(argv[1])
    suite = load_sensors(argv[0])
    if suite is None:
        print(f'{argv[0]}: no sensors (sensors.imu and sensors.encoder)', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    ident, ident_s = identification_drive(default_params())
    for name, odom, drive, duration in (('run1_mocap', True, ident, ident_s),
                                        ('run2', False, excitation(params, 2.5, 0.07), 12.0)):
        rec = Recorded('/realcar', odom, epoch_s=1.7e9, log_latency_s=0.002)
        print(write_sensor_bag(params, suite, drive, duration, out / name, rec))
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
