"""
Integrator robustness sweep: many cars in the hard corners of the envelope.

1000 cars (batch integrator): wheel inertia log-uniform in [1e-5, 1e-3]
kg m^2, all seven surfaces, speeds from -5 to 15 m/s with up to 50 % wheel
slip at the start, steering +-0.5 rad and torques +-0.6 N m (beyond the
friction limit mu Fz r of about 0.52 N m on dry asphalt), new inputs every
0.1 s for 5 s. Reports the steps that failed to converge (the state is then
frozen for that step), halved sub-steps and Newton iterations, by wheel
inertia and surface. Exit code 1 if any step failed.

    .venv/bin/python benchmarks/robustness.py
"""
from __future__ import annotations

from dataclasses import replace
import sys

from fourwd_sim.core.model.vehicle import free_rolling_state, OMEGA_FL
from fourwd_sim.core.solver.integrator import (BatchIntegrator, S_FAILURES, S_NEWTON_ITERS,
                                               S_STEPS, S_SUBSTEPS)
from fourwd_sim.params.files import default_params
from fourwd_sim.params.surfaces import SURFACES
import numpy as np


def main() -> int:
    rng = np.random.default_rng(1)
    base = default_params()
    n = 1000
    cars = []
    for k in range(n):
        q = base.with_surface(list(SURFACES)[k % len(SURFACES)])
        cars.append(replace(q, vehicle=replace(q.vehicle,
                                               wheel_inertia=float(10 ** rng.uniform(-5, -3)))))
    x0 = np.stack([free_rolling_state(q, v) for q, v in zip(cars, rng.uniform(-5, 15, n))])
    x0[:, OMEGA_FL:OMEGA_FL + 4] *= rng.uniform(0.5, 1.5, (n, 4))
    batch = BatchIntegrator(cars, x0)
    for _ in range(50):
        batch.u[:, 0] = rng.uniform(-0.5, 0.5, n)
        batch.u[:, 1:] = rng.uniform(-0.6, 0.6, (n, 4))
        batch.advance(100)
    s = batch.stats
    fails = s[:, S_FAILURES]
    print(f'{n} cars x 5 s: all finite {bool(np.all(np.isfinite(batch.x)))}, '
          f'failed steps {int(fails.sum())} (cars {int(np.count_nonzero(fails))}), '
          f'halved sub-steps {int(s[:, S_SUBSTEPS].sum())}, '
          f'Newton iterations per step {s[:, S_NEWTON_ITERS].sum() / s[:, S_STEPS].sum():.2f}')
    jw = np.array([q.vehicle.wheel_inertia for q in cars])
    for lo, hi in ((1e-5, 3e-5), (3e-5, 1e-4), (1e-4, 3e-4), (3e-4, 1e-3)):
        sel = (jw >= lo) & (jw < hi)
        print(f'  J_w {lo:.0e}..{hi:.0e}: {int(sel.sum()):4d} cars, failed steps '
              f'{int(fails[sel].sum())}, sub-steps {int(s[sel, S_SUBSTEPS].sum())}')
    surf = np.array([q.tyre.surface for q in cars])
    for name in SURFACES:
        sel = surf == name
        print(f'  {name:16s} failed steps {int(fails[sel].sum())}')
    return 0 if fails.sum() == 0 and np.all(np.isfinite(batch.x)) else 1


if __name__ == '__main__':
    sys.exit(main())
