"""
Golden outputs: what the package computes, kept at full precision to catch any change.

Each function returns a dict of float64 arrays. ``python test/golden.py`` writes them to
``test/data/golden/`` (the offline ones; ``--ros`` adds the node runs, inside
``tools/loopback-only``). ``test_golden_outputs.py`` compares today's code with them at
:data:`RTOL` of each column's largest magnitude: they were written on another machine, and
bits are not portable between processors (glibc's libm picks FMA or plain versions of
exp, sin, atan2 ... by the CPU it loads on). Bits are compared where they are a promise:
on one machine, between the offline loop and the nodes, the JIT and the ahead-of-time
kernel, two start orders. Rewrite the goldens only with a behaviour change that the
docs state with numbers before and after.
"""
from __future__ import annotations

import math
from pathlib import Path
import sys

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data' / 'golden'
CONFIG = ROOT / 'config'

SCENARIO = {'duration': 3.0, 'initial_speed': 2.0,
            'inputs': [{'t': 0.0, 'steering': 0.0, 'torques': [0.1, 0.1, 0.1, 0.1]},
                       {'t': 0.5, 'steering': 0.12, 'torques': [0.05, 0.15, 0.05, 0.15]},
                       {'t': 2.0, 'steering': -0.05, 'torques': [-0.1, -0.1, 0.2, 0.2]}]}
#: The driver script of the lockstep and closed_loop runs.
DRIVER_SCRIPT = ('inputs:\n  - {t: 0.0, acceleration: 2.0}\n  - {t: 1.5, acceleration: 0.0}\n'
                 '  - {t: 2.5, steering: 0.1}\n')
DRIVER_END_S = 5.0
#: Goldens of another machine hold to this fraction of each column's largest magnitude.
#: Hiding FMA from glibc (GLIBC_TUNABLES=glibc.cpu.hwcaps=-FMA, the libm of a CPU without
#: it) moves the offline closed loop by 6.7e-13 of a column's scale, simulate by 2e-14,
#: limits by 2e-15 (test_golden_outputs.py, the emulated-CPU test); a change of the
#: physics moves them by many orders more.
RTOL = 1e-11
LIMIT_SPEEDS = (1.0, 3.0, 5.0)


#: The Radau references of test_core_integrator (the chapter 2 car): an in-range
#: manoeuvre (drive torque, a step steer, a counter-steer) and torque vectoring that
#: spins the car up to 110 rad/s.
RADAU_SCENARIOS = {
    'in_range': {'initial_speed': 3.0, 'duration': 5.0, 'output_rate': 100, 'inputs': [
        {'t': 0.0, 'steering': 0.0, 'torques': [0.03, 0.03, 0.03, 0.03]},
        {'t': 1.0, 'steering': 0.1, 'torques': [0.02, 0.04, 0.02, 0.04]},
        {'t': 3.0, 'steering': -0.05, 'torques': [0.0, 0.0, 0.0, 0.0]}]},
    'spinning': {'initial_speed': 2.0, 'duration': 2.0, 'output_rate': 100, 'inputs': [
        {'t': 0.0, 'steering': 0.1, 'torques': [-0.5, 0.5, -0.5, 0.5]}]},
}


def _cars() -> dict:
    from fourwd_sim.core import load_params

    return {'default': load_params(CONFIG / 'model_car.yaml'),
            'realistic': load_params(CONFIG / 'model_car_realistic.yaml')}


def simulate_outputs() -> dict[str, np.ndarray]:
    """Return ``fourwd-sim simulate``'s table (every CSV column), ahead of time and JIT."""
    from fourwd_sim.core.loop.scenario import parse_scenario, simulate, trajectory_table

    out = {}
    scenario = parse_scenario(SCENARIO)
    for name, p in _cars().items():
        for aot in (True, False):
            tr = simulate(p, scenario, use_aot=aot)
            out[f'{name}_{"aot" if aot else "jit"}'] = trajectory_table(tr)
    return out


def closed_loop_outputs() -> dict[str, np.ndarray]:
    """Return the offline closed loop of the acceptance figures (ground truth, sensors)."""
    from fourwd_sim.analysis.acceptance import metric_sine_steer, metric_step_steer
    from fourwd_sim.params.files import load_sensors

    cars = _cars()
    sensors = load_sensors(CONFIG / 'model_car_realistic.yaml')
    runs = {'default_step_closed': metric_step_steer(cars['default'], 'closed'),
            'default_step_open': metric_step_steer(cars['default'], 'open'),
            'default_sine_closed': metric_sine_steer(cars['default'], 'closed'),
            'realistic_step_sensors': metric_step_steer(cars['realistic'], 'closed',
                                                        sensors=sensors)}
    out = {}
    for name, m in runs.items():
        r = m['result']
        out[name] = np.column_stack([r.t, r.v, r.beta, r.yaw_rate, r.x, r.y, r.ref, r.steering,
                                     r.torques, r.slip, r.peak_slip, r.seen])
    return out


def limits_outputs() -> dict[str, np.ndarray]:
    """``fourwd-sim limits``'s numeric columns, default car, dry and ice."""
    from fourwd_sim.analysis.limits import compute_limits

    out = {}
    p = _cars()['default']
    for surface in ('dry_asphalt', 'ice'):
        lim = compute_limits(p.with_surface(surface), math.radians(5.0),
                             np.array(LIMIT_SPEEDS), show_progress=False)
        out[surface] = np.column_stack([
            lim.speed, lim.max_steering, lim.max_lateral_accel, lim.beta_at_max,
            lim.max_longitudinal_accel, lim.max_torque_only_yaw_rate, lim.departure_steering,
            lim.max_longitudinal_accel_split, lim.best_front_torque, lim.best_rear_torque,
            lim.lateral_accel_at_max_steering, lim.max_steering_uncertain])
        out[surface + '_limited_by'] = np.array(
            [f'{a}|{b}' for a, b in zip(lim.steering_limited_by, lim.torque_only_limited_by)])
    return out


def radau_reference(params, sc, t_out: np.ndarray) -> np.ndarray:
    """Integrate the model's right-hand side with scipy's Radau (rtol, atol 1e-10)."""
    from fourwd_sim.core.model.kernel_layout import param_array
    from fourwd_sim.core.model.vehicle import dynamics, free_rolling_state, ND, NX
    from scipy.integrate import solve_ivp

    p = param_array(params)
    diag = np.empty((4, ND))

    def rhs_for(u):
        def rhs(t, x):
            xd = np.empty(NX)
            dynamics(x, u, p, xd, diag, False)
            return xd
        return rhs

    x = free_rolling_state(params, sc.initial_speed)
    bounds = list(sc.times) + [sc.duration]
    out = []
    for k in range(len(sc.times)):
        t0, t1 = bounds[k], bounds[k + 1]
        sel = t_out[(t_out >= t0 - 1e-12) & (t_out < t1 - 1e-12)]
        if k == len(sc.times) - 1:
            sel = t_out[t_out >= t0 - 1e-12]
        sol = solve_ivp(rhs_for(sc.inputs[k].copy()), (t0, t1), x, method='Radau',
                        rtol=1e-10, atol=1e-10, t_eval=sel, dense_output=False)
        assert sol.success
        out.append(sol.y.T)
        x = solve_ivp(rhs_for(sc.inputs[k].copy()), (t0, t1), x, method='Radau',
                      rtol=1e-10, atol=1e-10).y[:, -1] if sel.size == 0 or sel[-1] != t1 \
            else sol.y[:, -1]
    return np.vstack(out)


def radau_outputs() -> dict[str, np.ndarray]:
    """Return the Radau references of :data:`RADAU_SCENARIOS` at their output rate."""
    from dataclasses import replace

    from fourwd_sim.core.loop.scenario import parse_scenario

    car = _cars()['default']
    car = replace(car, vehicle=replace(car.vehicle, rolling_resistance=0.0))   # chapter 2
    out = {}
    for name, doc in RADAU_SCENARIOS.items():
        n = int(round(doc['duration'] * doc['output_rate']))
        out[name] = radau_reference(car, parse_scenario(doc), np.arange(n + 1) * 0.01)
    return out


#: The commands of the step steer's trajectory (steering, then the wheels' torques).
STEP_STEER_COMMANDS = ('steering_cmd', 'tau_cmd_fl', 'tau_cmd_fr', 'tau_cmd_rl', 'tau_cmd_rr')


def step_steer_radau(tmp: Path) -> dict[str, np.ndarray]:
    """
    Return the default car's step steer and its Radau solution on the same commands.

    scipy's Radau on the public model contract ``f(t, x, u, params)`` (rtol 1e-8, steps
    of at most 1 ms, each command held from its step on); test_maneuver.py computes the
    step-steer values from it with its own code.
    """
    from fourwd_sim.analysis.maneuver import run_maneuver
    from fourwd_sim.core.model.vehicle import f, free_rolling_state, YAW_RATE
    from scipy.integrate import solve_ivp

    car = _cars()['default']
    run = run_maneuver(car, 'step-steer', tmp)
    cols = run.header.split(',')
    t = run.table[:, 0]
    u_cmd = run.table[:, [cols.index(n) for n in STEP_STEER_COMMANDS]]
    v = run.metrics['speed_m_s']

    def u_at(time: float) -> np.ndarray:
        # the command in force: the newest at or before the step that starts at `time`
        k = min(int(math.floor(time * 1000.0 + 1e-9)), len(t) - 1)
        return u_cmd[k]

    sol = solve_ivp(lambda time, x: f(time, x, u_at(time), car), (0.0, t[-1]),
                    free_rolling_state(car, v), method='Radau', t_eval=t, rtol=1e-8,
                    atol=1e-10, max_step=1e-3)
    assert sol.success
    return {'step_steer_t': t, 'step_steer_u': u_cmd, 'step_steer_speed': np.array([v]),
            'step_steer_yaw_rate': sol.y[YAW_RATE]}


def _odometry_array(msgs) -> np.ndarray:
    from fourwd_sim.messages import stamp_to_seconds

    seen: dict[float, tuple] = {}
    for _, m in msgs:
        p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        seen.setdefault(stamp_to_seconds(m.header.stamp),
                        (stamp_to_seconds(m.header.stamp), p.x, p.y, q.z, q.w, tw.linear.x,
                         tw.linear.y, tw.angular.z))
    return np.array([seen[t] for t in sorted(seen)])


#: The car of the sensor runs: its controller reads the IMU and encoders.
REALISTIC = CONFIG / 'model_car_realistic.yaml'


def closed_loop_node_odometry(h, script: Path, params: Path = CONFIG / 'model_car.yaml'
                              ) -> np.ndarray:
    """Return every odometry message of the ``closed_loop`` node on the driver script."""
    from nav_msgs.msg import Odometry

    odom = h.collect(Odometry, 'odom')
    h.start('closed_loop', '-p', 'real_time_factor:=0.0', '-p', f'scenario:={script}',
            '-p', f'hold_s:={DRIVER_END_S - 2.5}', '-p', 'wait_for_observers:=1',
            params=params)
    assert h.spin_until(lambda: h.procs['closed_loop'].poll() is not None, 120), \
        h.log('closed_loop')
    assert h.procs['closed_loop'].returncode == 0, h.log('closed_loop')
    assert h.spin_until(lambda: odom and _odometry_array(odom)[-1, 0] >= DRIVER_END_S - 1e-9, 10)
    return _odometry_array(odom)


def lockstep_odometry(h, script: Path, params: Path = CONFIG / 'model_car.yaml') -> np.ndarray:
    """Return every odometry of simulator, reference model, controller and driver in lockstep."""
    from nav_msgs.msg import Odometry

    odom = h.collect(Odometry, 'odom')
    h.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
            '-p', f'end_time_s:={DRIVER_END_S}', params=params)
    for exe in ('reference_model', 'controller'):
        h.start(exe, '-p', 'use_sim_time:=true', params=params)
    assert h.spin_until(lambda: odom, 60), h.log('simulator')
    h.wait_for_publishers('odom')
    h.start('driver', '-p', 'use_sim_time:=true', '-p', f'scenario:={script}', '-p',
            f'hold_s:={DRIVER_END_S - 2.5}', params=None)
    assert h.spin_until(lambda: h.procs['driver'].poll() is not None, 120), h.log('driver')
    assert h.spin_until(lambda: _odometry_array(odom)[-1, 0] >= DRIVER_END_S - 1e-9, 30)
    return _odometry_array(odom)


def ros_outputs(tmp: Path) -> dict[str, np.ndarray]:
    from ros_harness import Harness

    script = tmp / 'drive.yaml'
    script.write_text(DRIVER_SCRIPT)
    out = {}
    for name, run, params in (
            ('closed_loop_node', closed_loop_node_odometry, CONFIG / 'model_car.yaml'),
            ('lockstep', lockstep_odometry, CONFIG / 'model_car.yaml'),
            ('closed_loop_node_sensors', closed_loop_node_odometry, REALISTIC),
            ('lockstep_sensors', lockstep_odometry, REALISTIC)):
        h = Harness()
        try:
            out[name] = run(h, script, params)
        finally:
            h.close()
    return out


def load(name: str) -> dict[str, np.ndarray]:
    with np.load(DATA / f'{name}.npz') as z:
        return {k: z[k] for k in z.files}


def write(name: str, arrays: dict[str, np.ndarray]) -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(DATA / f'{name}.npz', **arrays)
    print(f'wrote {DATA / name}.npz: ' + ', '.join(f'{k} {v.shape}' for k, v in arrays.items()))


if __name__ == '__main__':
    import tempfile

    sys.path.insert(0, str(ROOT / 'test'))
    write('simulate', simulate_outputs())
    write('closed_loop', closed_loop_outputs())
    write('limits', limits_outputs())
    if '--radau' in sys.argv:       # the independent integrations (about 80 s)
        with tempfile.TemporaryDirectory() as d:
            write('radau', radau_outputs() | step_steer_radau(Path(d)))
    if '--ros' in sys.argv:
        with tempfile.TemporaryDirectory() as d:
            write('nodes', ros_outputs(Path(d)))
