"""Offline scenarios: zero-order-held inputs, fixed-step simulation, sampled output."""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import numpy as np

from .held_inputs import HeldField, parse_held_inputs
from ..model.commands import clamp_inputs, refuse_absurd_steering, refuse_absurd_torque
from ..model.kernel_layout import param_array
from ..model.vehicle import (D_FZ, DIAG_NAMES, free_rolling_state, INPUT_NAMES, motor_limit,
                             ND, NU, NX, OMEGA_FL, speed_and_side_slip, STATE_NAMES, STEERING,
                             TAU_FL, VX, VY, WHEEL_NAMES, X, Y, YAW, YAW_RATE)
from ..solver import aot
from ..solver.actuators import A_STEER, Actuators, is_ideal
from ..solver.integrator import check_step, Workspace
from ..solver.simulate_kernel import simulate_kernel
from ...checks import finite
from ...errors import InputError
from ...params.model_params import ModelParams
from ...params.rcl_yaml import load_document


#: A scenario's held fields: steering (rad) and the four wheel torques (N m), refused
#: where the simulator node refuses them (beyond the car's limits they are clamped).
SCENARIO_FIELDS = (HeldField('steering', check=refuse_absurd_steering),
                   HeldField('torques', 4, 'fl, fr, rl, rr', check=refuse_absurd_torque))


@dataclass(frozen=True)
class Scenario:
    """A driving scenario: inputs are held from each ``t`` until the next one."""

    initial_speed: float | None   # m/s along +x; None: the parameters file's initial_speed
    duration: float               # s
    output_rate: float            # Hz
    times: np.ndarray             # s, strictly increasing, first 0 if given
    inputs: np.ndarray            # (len(times), NU): steering rad, torques N m


def parse_scenario(doc: Any, where: str = 'scenario') -> Scenario:
    """Validate a scenario mapping (from YAML or JSON)."""
    if not isinstance(doc, dict):
        raise InputError(f'{where}: expected a mapping with initial_speed, duration, '
                         'output_rate, inputs')
    known = {'initial_speed', 'duration', 'output_rate', 'inputs'}
    for k in doc:
        if k not in known:
            raise InputError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(known))})")
    v0 = doc.get('initial_speed')
    if v0 is not None:
        v0 = finite(f'{where}.initial_speed', v0)
        if abs(v0) > 50.0:
            raise InputError(f'{where}.initial_speed: |v| must be <= 50 m/s, got {v0!r}')
    if 'duration' not in doc:
        raise InputError(f'{where}.duration: missing')
    duration = finite(f'{where}.duration', doc['duration'])
    if not 0.0 < duration <= 3600.0:
        raise InputError(f'{where}.duration: must be in (0, 3600] s, got {duration!r}')
    rate = finite(f'{where}.output_rate', doc.get('output_rate', 100.0))
    if not 0.0 < rate <= 1000.0:
        raise InputError(f'{where}.output_rate: must be in (0, 1000] Hz, got {rate!r}')
    times, rows = parse_held_inputs(doc.get('inputs', []), f'{where}.inputs', SCENARIO_FIELDS)
    return Scenario(v0, duration, rate, times, rows.reshape(-1, NU))


#: Largest scenario file read, bytes (about 250 000 inputs; documented in the README).
MAX_SCENARIO_BYTES = 16 * 1024 ** 2


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file (YAML with rcl's number rules, or JSON by extension)."""
    doc = load_document(path, 'scenario', MAX_SCENARIO_BYTES, InputError)
    return parse_scenario(doc, str(path))


@dataclass(frozen=True)
class Trajectory:
    """Sampled simulation output."""

    t: np.ndarray        # (n,) s
    x: np.ndarray        # (n, NX) states
    u: np.ndarray        # (n, NU) the input the car sees: after the servo and motor lag
    diag: np.ndarray     # (n, 4, ND) per-wheel diagnostics
    stats: np.ndarray    # integrator counters
    u_cmd: np.ndarray    # (n, NU) the command held at each sample (clamped to the car)
    params: ModelParams  # the car (its motor envelope gives the delivered torques)


def simulate(params: ModelParams, scenario: Scenario, dt_s: float = 1e-3,
             x0: np.ndarray | None = None, use_aot: bool = True) -> Trajectory:
    """
    Run a scenario with the fixed-step integrator.

    The kernel compiled ahead of time at set-up (:mod:`.aot`) runs when it exists for these
    sources (``use_aot``), without importing numba; else the JIT kernel, the same physics.
    """
    h = check_step(dt_s)
    ratio = 1.0 / (scenario.output_rate * h)
    steps_per_out = int(round(ratio))
    if steps_per_out < 1 or abs(ratio - steps_per_out) > 1e-6 * ratio:
        raise InputError(f'output_rate: {scenario.output_rate!r} Hz is not a whole divisor '
                         f'of the physics rate {1.0 / h:g} Hz')
    n_out = int(math.floor(scenario.duration * scenario.output_rate + 1e-9)) + 1
    v0 = 0.0 if scenario.initial_speed is None else scenario.initial_speed
    x = free_rolling_state(params, v0) if x0 is None else np.array(x0, dtype=float)
    # an input given at t acts from the first step starting at or after t
    change_steps = np.ceil(scenario.times / h - 1e-9).astype(np.int64)
    work = Workspace()
    actuators = Actuators(params, h, 1)
    actuated = not is_ideal(params)
    ua = np.zeros(NU)
    ua[STEERING] = actuators.act[0, A_STEER]      # the servo at its bias
    out_x = np.empty((n_out, NX))
    out_u = np.empty((n_out, NU))
    out_d = np.empty((n_out, 4, ND))
    module = aot.load() if use_aot else None
    kernel = module.simulate_kernel if module is not None else simulate_kernel
    kernel(np.ascontiguousarray(x, dtype=np.float64), param_array(params), h, change_steps,
           np.ascontiguousarray(clamp_inputs(scenario.inputs, params.vehicle), dtype=np.float64),
           steps_per_out, n_out, out_x, out_u, out_d, work.ws, work.jac, work.m, work.piv,
           work.stats, np.zeros(NU), np.empty(NX), actuators.settings, actuators.act[0],
           actuators.buf[0], ua, actuated)
    t = np.arange(n_out) * steps_per_out * h
    # the command in force at each sample: the newest change at or before its step
    held = np.searchsorted(change_steps, np.arange(n_out) * steps_per_out, side='right') - 1
    commands = np.asarray(clamp_inputs(scenario.inputs, params.vehicle), dtype=np.float64)
    u_cmd = np.zeros((n_out, NU))
    if len(commands):                       # no inputs: nothing commanded, all 0
        u_cmd = np.where(held[:, None] >= 0, commands[np.maximum(held, 0)], 0.0)
    return Trajectory(t, out_x, out_u, out_d, work.stats.copy(), u_cmd, params)


#: Columns of the CSV of ``fourwd-sim simulate``: names from the state, input and
#: diagnostics layouts of :mod:`fourwd_sim.core.model.vehicle`. ``steering`` and
#: ``tau_*`` are what the car gets (the servo's angle, the torques the motors deliver
#: within their envelope, as joint_states reports them); the commands follow at the end,
#: then which wheels are off the ground (0/1). New columns are appended, never inserted.
CSV_HEADER = ','.join(('t', 'x', 'y', 'yaw', 'v', 'beta', 'yaw_rate')
                      + STATE_NAMES[OMEGA_FL:OMEGA_FL + 4] + ('vx', 'vy') + INPUT_NAMES
                      + tuple(f'{q}_{w}' for q in DIAG_NAMES for w in WHEEL_NAMES)
                      + tuple(f'{n}_cmd' if n == 'steering' else n.replace('tau_', 'tau_cmd_')
                              for n in INPUT_NAMES)
                      + tuple(f'lifted_{w}' for w in WHEEL_NAMES))

#: The motor envelope without numba (``simulate`` never imports it).
_motor_limit = np.vectorize(getattr(motor_limit, 'py_func', motor_limit), otypes=[float])


def delivered_torques(tr: Trajectory) -> np.ndarray:
    """Return the wheel torques the motors deliver at each sample, (n, 4), N m."""
    tau = tr.u[:, TAU_FL:TAU_FL + 4]
    m = tr.params.motor
    if m.stall_torque == math.inf and m.max_power == math.inf:
        return tau
    return _motor_limit(tau, tr.x[:, OMEGA_FL:OMEGA_FL + 4], m.stall_torque, m.no_load_speed,
                        m.max_power)


def trajectory_table(tr: Trajectory) -> np.ndarray:
    """Columns of :data:`CSV_HEADER`."""
    x = tr.x
    v, beta = speed_and_side_slip(x[:, VX], x[:, VY])
    tau = delivered_torques(tr)
    cols = [tr.t, x[:, X], x[:, Y], x[:, YAW], v, beta, x[:, YAW_RATE],
            *(x[:, OMEGA_FL + i] for i in range(4)), x[:, VX], x[:, VY],
            tr.u[:, STEERING], *(tau[:, i] for i in range(4))]
    for q in range(ND):
        for w in range(4):
            cols.append(tr.diag[:, w, q])
    cols += [tr.u_cmd[:, j] for j in range(NU)]
    cols += [(tr.diag[:, w, D_FZ] <= 0.0).astype(float) for w in range(4)]
    return np.column_stack(cols)


def write_csv(tr: Trajectory, path: str | Path) -> None:
    """Write the trajectory as CSV with :data:`CSV_HEADER`."""
    np.savetxt(path, trajectory_table(tr), delimiter=',', header=CSV_HEADER, comments='',
               fmt='%.10g')
