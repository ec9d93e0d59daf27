"""
Throughput of ``fourwd-sim study`` on this machine: 1 against 2 workers, and its growth.

Cars x conditions per second with 1 and 2 LocalCluster workers (127.0.0.1, one thread
each), 3 runs each on one cluster (its start-up not counted), the ratio and its spread;
the cost at 4, 8 and 16 cars (linear); and what a 10^5-car Sobol study would take on a
64-core cluster at the measured per-core rate.
"""
from __future__ import annotations

import io
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SPEC = """params: {root}/config/model_car_realistic.yaml
vary:
  front_axle_load_share: {{from: 0.4, to: 0.6, steps: {n}}}
surfaces: [dry_asphalt]
speeds: [2.0, 4.0]
measures: [limits]
"""


def _study(tmp: Path, n: int):
    from fourwd_sim.analysis.study.spec import load_study

    path = tmp / f'spec_{n}.yaml'
    path.write_text(SPEC.format(root=ROOT, n=n))
    return load_study(path)


def _timed(study, client, tmp: Path, tag: str) -> float:
    from fourwd_sim.analysis.study.engine import prepare, run_tasks

    out = tmp / tag
    todo = prepare(study, out, True)
    t0 = time.perf_counter()
    run_tasks(study, out, todo, 0, None, io.StringIO(), client=client)
    return time.perf_counter() - t0


def main() -> None:
    from distributed import Client, LocalCluster

    os.environ['NUMBA_NUM_THREADS'] = '1'
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        study = _study(tmp, 16)
        conditions = len(study.surfaces) * len(study.speeds)
        rates: dict[int, list[float]] = {}
        growth: dict[int, float] = {}
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, host='127.0.0.1',
                              dashboard_address=None, silence_logs=40) as cluster, \
                    Client(cluster) as client:
                _timed(_study(tmp, 2), client, tmp, f'warm{workers}')
                rates[workers] = [study.n_cars * conditions
                                  / _timed(study, client, tmp, f'r{workers}_{k}')
                                  for k in range(3)]
                if workers == 1:
                    for n in (4, 8, 16):
                        growth[n] = _timed(_study(tmp, n), client, tmp, f'g{n}')
    r1, r2 = statistics.mean(rates[1]), statistics.mean(rates[2])
    ratios = [b / a for a, b in zip(rates[1], rates[2])]
    print(f'1 worker:  {r1:6.2f} car-conditions/s  (runs: '
          + ', '.join(f'{r:.2f}' for r in rates[1]) + ')')
    print(f'2 workers: {r2:6.2f} car-conditions/s  (runs: '
          + ', '.join(f'{r:.2f}' for r in rates[2]) + ')')
    print(f'speed-up 2/1: {statistics.mean(ratios):.2f}x (spread {min(ratios):.2f}-'
          f'{max(ratios):.2f}; >= 1.5 expected on 2 cores)')
    cost = ', '.join(f'{n} cars {t:.1f} s ({t / n:.2f} s/car)' for n, t in growth.items())
    print(f'cost with cars, 1 worker: {cost}')
    cars, cond = 100_000, 6
    hours = cars * cond / (r1 * 64) / 3600
    print(f'a 10^5-car Sobol study x {cond} conditions on 64 cores at {r1:.2f} per core: '
          f'{hours:.1f} h')


if __name__ == '__main__':
    main()
