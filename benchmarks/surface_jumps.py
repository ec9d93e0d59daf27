"""
Surface jumps mid-corner, closed loop: how far the car slides.

Dry asphalt -> wet asphalt / snow / ice at t = 2 s (the controller is not
told) in a steady corner: speeds 2, 3, 5 m/s, steering steps 0.05, 0.1,
0.2 rad at t = 0.5 s, 5 s each (``core.closed_loop``, deterministic).
Prints max |beta| and the final |beta| and |r| of every case.

    .venv/bin/python benchmarks/surface_jumps.py
"""
from __future__ import annotations

import math
import sys

from fourwd_sim.core.loop.manoeuvres import constant_input, Manoeuvre, run, step_input
from fourwd_sim.params.files import default_params
import numpy as np


def main() -> int:
    params = default_params()
    print(f"{'speed':>6s} {'steer':>6s} {'to':12s} {'max|beta|':>10s} {'end|beta|':>10s} "
          f"{'end|r|':>7s}")
    for speed in (2.0, 3.0, 5.0):
        for steer in (0.05, 0.1, 0.2):
            for surface in ('wet_asphalt', 'snow', 'ice'):
                man = Manoeuvre(5.0, speed, step_input(0.5, steer), constant_input(0.0),
                                surface_switch=(2.0, surface))
                res = run(params, man)
                print(f'{speed:6.1f} {steer:6.2f} {surface:12s} '
                      f'{math.degrees(float(np.max(np.abs(res.beta)))):9.2f}° '
                      f'{math.degrees(abs(float(res.beta[-1]))):9.2f}° '
                      f'{abs(float(res.yaw_rate[-1])):7.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
