"""
Cornering by torque distribution alone (the report's second question), steady and nonlinear.

The largest steady yaw rate at delta = 0 and the yaw moment that holds each yaw rate below
it, per speed, from the nonlinear model's steady states (:mod:`..solver.steady`, the solver
``fourwd-sim limits`` reports ``max_torque_only_yaw_rate`` with). The reference model caps
r_r with it, the controller takes its feed-forward moment from it: towards the limit the
car needs far less moment per yaw rate than the linear model says (the yaw rate rises
steeply before the fold), and a linear feed-forward drove the car past the fold.
"""
from __future__ import annotations

import bisect
import dataclasses
from dataclasses import dataclass, field
import functools
import hashlib
import json
import math
import os
from pathlib import Path
import time

from ...params.groups import ReferenceParams
from ...params.model_params import ModelParams

#: Speeds (m/s) of the table: dense where the limit turns over.
SPEEDS_M_S = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0, 15.0,
              20.0, 25.0, 30.0)


def _interp(xs: tuple[float, ...], ys: tuple[float, ...], x: float) -> float:
    """Linear between the points, held beyond the ends; plain floats, nothing allocated."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x)
    w = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
    return ys[i - 1] + w * (ys[i] - ys[i - 1])


@dataclass(frozen=True)
class TorqueOnlyMap:
    """
    Steady torque-only cornering of one car on one surface.

    ``yaw_rates[i]`` (rad/s, increasing from 0) and ``moments[i]`` (N m, the yaw moment of
    the wheels' longitudinal forces, half track times sum of side F) are the steady states
    at ``speeds[i]`` (m/s) up to where the branch ends (fold, instability, side slip, torque
    limit); ``limits[i]`` is the largest of those yaw rates (0: none admissible).
    ``origin`` says where the numbers came from (read from the store or computed, how
    long it took), for the nodes' start-up log; it takes no part in equality.
    """

    speeds: tuple[float, ...]
    limits: tuple[float, ...]
    yaw_rates: tuple[tuple[float, ...], ...]
    moments: tuple[tuple[float, ...], ...]
    origin: str = field(default='computed', compare=False)

    def limit(self, speed_m_s: float) -> float:
        """Return the largest steady |r| at delta = 0 (rad/s) at a speed (m/s); 0 at rest."""
        v = max(speed_m_s, 0.0)
        if v <= self.speeds[0]:
            return self.limits[0] * v / self.speeds[0]   # the same a_y per r down to rest
        return _interp(self.speeds, self.limits, v)

    def moment(self, speed_m_s: float, yaw_rate_rad_s: float) -> float:
        """Return the steady yaw moment, N m, holding r at the speed (beyond the limit: its)."""
        v = min(max(speed_m_s, self.speeds[0]), self.speeds[-1])
        r = abs(yaw_rate_rad_s)
        i = min(max(bisect.bisect_right(self.speeds, v), 1), len(self.speeds) - 1)
        w = (v - self.speeds[i - 1]) / (self.speeds[i] - self.speeds[i - 1])
        m0 = _interp(self.yaw_rates[i - 1], self.moments[i - 1], r)
        m1 = _interp(self.yaw_rates[i], self.moments[i], r)
        return math.copysign(m0 + w * (m1 - m0), yaw_rate_rad_s)


def _cache_file(params: ModelParams) -> Path:
    """Return the map's file, keyed by the parameters and the sources of its numbers."""
    from ..model.jit import CACHE_ROOT, SOURCE_DIGEST

    here = Path(__file__).resolve()
    sources = (here.read_bytes() + (here.parent.parent / 'solver' / 'steady.py').read_bytes())
    # of the reference only its side-slip bound shapes the map: one file for both modes
    car = dataclasses.replace(params, reference=ReferenceParams(
        max_side_slip=params.reference.max_side_slip))
    key = hashlib.sha256(repr(car).encode() + sources + SOURCE_DIGEST.encode()).hexdigest()
    return CACHE_ROOT / 'torque_only' / f'{key[:32]}.json'


@functools.lru_cache(maxsize=32)
def torque_only_map(params: ModelParams) -> TorqueOnlyMap:
    """
    Return the map of a car on its surface: from the disk cache, else computed, stored.

    Computing it loads the compiled model and takes about 0.25 s per car and surface
    (``benchmarks/bench_core.py``); a node in torque-only mode that starts on a car
    it has seen before reads it in a millisecond. The numbers are the same either way
    (JSON keeps every float exactly). In a process, cached by the parameters.
    """
    path = _cache_file(params)
    try:
        d = json.loads(path.read_text())
        return TorqueOnlyMap(tuple(d['speeds']), tuple(d['limits']),
                             tuple(tuple(r) for r in d['yaw_rates']),
                             tuple(tuple(m) for m in d['moments']), origin=f'read from {path}')
    except (OSError, ValueError, KeyError, TypeError):
        pass                      # none yet, or unreadable: compute it
    t0 = time.monotonic()
    table = compute_torque_only_map(params)
    took = f'computed in {time.monotonic() - t0:.2f} s'
    d = dataclasses.asdict(table)
    del d['origin']
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(json.dumps(d))
        os.replace(tmp, path)     # whole or not at all: nodes start side by side
    except OSError as exc:        # a read-only home: compute it each time
        return dataclasses.replace(table, origin=f'{took}, not stored ({exc.strerror})')
    return dataclasses.replace(table, origin=f'{took}, stored in {path}')


def compute_torque_only_map(params: ModelParams) -> TorqueOnlyMap:
    """
    Compute the map by continuation in the left/right torque difference.

    Within the torque limits and ``reference.max_side_slip``, at each of
    :data:`SPEEDS_M_S`.
    """
    # here, not at the top: the reference and controller import this module in every mode,
    # the compiled model only in this one
    from ..solver.steady import branch_limit, SIDE, SteadySolver, torque_resolution

    veh = params.vehicle
    tau_max = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else 1.0
    radii = params.static_radii
    limits, rates, moments = [], [], []
    for v in SPEEDS_M_S:
        *_, path = branch_limit(SteadySolver(params, v), 'diff', tau_max,
                                params.reference.max_side_slip, tol=torque_resolution)
        r_pts, m_pts = [0.0], [0.0]
        for _, st in path:
            r = abs(st.yaw_rate)
            if r > r_pts[-1]:
                m = veh.half_track * sum(float(SIDE[k]) * float(st.torques[k]) / radii[k]
                                         for k in range(4))
                r_pts.append(r)
                m_pts.append(abs(m))
        limits.append(r_pts[-1])
        rates.append(tuple(r_pts))
        moments.append(tuple(m_pts))
    return TorqueOnlyMap(SPEEDS_M_S, tuple(limits), tuple(rates), tuple(moments))
