"""
``fourwd-sim``: offline simulation, analysis, the robot description, bring-up and bag tools.

Bad inputs end with a one-line ``fourwd-sim: error: ...`` and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import sys
from typing import Sequence

from .entry import NODE_MODULES
from .errors import FourWDError, InputError


class SimulationFailed(Exception):
    """Integrator steps failed: the trajectory is not a solution (exit code 3)."""


def _cmd_simulate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .core.solver.integrator import S_FAILURES, S_STEPS
    from .params.files import node_setting, read_params_file
    from .params.flat_keys import from_flat
    from .core.loop.scenario import load_scenario, simulate, write_csv

    flat = read_params_file(args.params)
    try:
        params = from_flat(flat)
    except FourWDError as exc:
        raise FourWDError(f'{args.params}: {exc}') from None
    scenario = load_scenario(args.scenario)
    if scenario.initial_speed is None:   # the scenario's own initial speed wins
        scenario = replace(scenario, initial_speed=node_setting(flat, 'initial_speed'))
    tr = simulate(params, scenario, dt_s=args.dt)
    failures = int(tr.stats[S_FAILURES])
    if failures:
        raise SimulationFailed(
            f'{failures} of {int(tr.stats[S_STEPS])} integrator steps did not converge '
            '(parameters or inputs beyond the tested envelope); no CSV written')
    try:
        write_csv(tr, args.out)
    except OSError as exc:
        raise FourWDError(f'{args.out}: cannot write ({exc.strerror})') from None
    return 0


def _cmd_linear_steady_state(args: argparse.Namespace) -> int:
    from .params.files import load_params
    from .core.control.reference import LinearModel

    params = load_params(args.params)
    top = params.reference.max_speed
    if not (math.isfinite(args.speed) and 0.0 < args.speed <= top):
        raise InputError(f'--speed: {args.speed!r} m/s is outside (0, {top:g}] '
                         '(reference.max_speed of the parameters file)')
    if not math.isfinite(args.steering_deg):
        raise InputError(f'--steering-deg: must be finite, got {args.steering_deg!r}')
    ss = LinearModel.from_params(params).steady_state(args.speed, math.radians(args.steering_deg))
    out = {'beta_deg': math.degrees(ss.beta_rad), 'yaw_rate': ss.yaw_rate_rad_s,
           'alpha_front_deg': math.degrees(ss.alpha_front_rad),
           'alpha_rear_deg': math.degrees(ss.alpha_rear_rad)}
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f'{k:16s} {v:.6g}')
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from . import __version__, config_path
    from .core.model import jit
    from .core.solver import aot

    print(json.dumps({'version': __version__, 'package': str(Path(__file__).resolve().parent),
                      'default_params': str(config_path('model_car.yaml')),
                      'numba': jit.JIT_ENABLED, 'kernel_cache': jit.CACHE_DIR,
                      'simulate_kernel': 'ahead-of-time' if aot.load() else 'jit'}))
    return 0


def _cmd_urdf(args: argparse.Namespace) -> int:
    from .params.files import load_params
    from .description import urdf

    print(urdf(load_params(args.params).vehicle, args.prefix), end='')
    return 0


def _cmd_up(args: argparse.Namespace) -> int:
    from .bringup import up

    return up(Path(args.params), args.namespace, args.use_sim_time,
              Path(args.record) if args.record else None, run_for_s=args.run_for)


def _cmd_set_param(args: argparse.Namespace) -> int:
    from .set_param import set_param

    return set_param(args.key, args.value, args.namespace, args.timeout)


def _cmd_node(args: argparse.Namespace) -> int:
    from .bringup import node_main

    return node_main([args.name, *args.ros_args])


def _cmd_bag_info(args: argparse.Namespace) -> int:
    from .bag.info import bag_info

    print(bag_info(args.bag))
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis.maneuver_bag import analyze_maneuver_bag, holds_maneuver
    from .analysis.report import write_report

    if holds_maneuver(args.bag):
        # a procedure's run through the nodes: its values, as fourwd-sim maneuver --ros
        analyze_maneuver_bag(args.bag, args.out)
        print(args.out / 'metrics.json')
        return 0
    path = write_report(args.bag, args.out)
    print(path)
    return 0


#: Names in ``identify --json`` (SI values; ci95 = half-width of the 95 % interval).
JSON_NAMES = {'tyre_initial_slope': 'friction_slope'}


def _identify_data(args: argparse.Namespace, params) -> tuple[dict, dict[str, str]]:
    """
    Run the plant's fits (on a bag) and then the steady-state ones (a bag with odom, a CSV).

    The steady-state fits take the plant's estimates that differ from the assumed car
    (the rolling resistance enters the friction slope's wheel equation).
    """
    from .analysis.identify import CURVE_NOTE, identify_series, TYRE_CURVE
    from .analysis.series import BagError

    notes: dict[str, str] = {}
    rec = None
    plant: dict = {}
    command_logged = refused_why = ''
    run = None          # the steady fits' run as the car measured it (a bag with encoders)
    if args.data.suffix.lower() != '.csv':
        from .analysis.identify_plant import (identify_plant, ideal_servo_note,
                                              steering_is_command)
        from .analysis.validate import (load_topic_map, read_recording, topic_map,
                                        ValidationError)

        sources = load_topic_map(args.topics) if args.topics is not None else topic_map()
        try:
            rec = read_recording(args.data, sources, args.namespace)
        except ValidationError as exc:
            notes['actuators.steering'] = f'no plant fit: {exc}'
        else:
            plant, reasons = identify_plant(rec, params)
            notes.update(reasons)
            command_logged = steering_is_command(rec, params)
            if command_logged:
                print(f'identify: {command_logged}', file=sys.stderr)
            refused_why = ideal_servo_note(rec, params)
            run, no_angle = _measured_run(rec, params)
            command_logged = command_logged or no_angle
    from .analysis.identify_plant import with_estimates

    est: dict = {}
    steady_error = None
    # its own notes: "nothing to identify" names the steady-state fits' reasons only
    steady_notes: dict[str, str] = {}
    try:
        steady_run = run if run is not None else _simulator_run(args.data, rec)
        if steady_run is None:
            # no wheel state where the simulator writes it (a car's bag without encoders,
            # or its odom under another name): the corners from what the car measured
            steady_run, no_angle = _measured_run(rec, params, wheels=False)
            command_logged = command_logged or no_angle
        est = identify_series(steady_run, with_estimates(params, plant),
                              fit_arms=args.lever_arms, notes=steady_notes,
                              steering_is_command=bool(command_logged))
    except (BagError, FourWDError) as exc:
        steady_error = exc
    # a refused C_f (not a missing corner) on an angle that is the command: say why
    if refused_why and steady_notes.get('front_axle_cornering_stiffness', '').startswith(
            'the data cannot identify it'):
        steady_notes['front_axle_cornering_stiffness'] += refused_why
    notes.update(steady_notes)
    if rec is not None and all(k in est for k in TYRE_CURVE):
        from .analysis.identify_plant import refit_on_curve

        plant = refit_on_curve(rec, params, plant, {k: est[k] for k in TYRE_CURVE})
    est.update(plant)
    if steady_error is not None:
        if not est:
            raise steady_error
        if isinstance(steady_error, BagError):      # no ground speed; else each is said
            why = str(steady_error).split(': ', 1)[-1]
            for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
                notes[key] = why
            notes[CURVE_NOTE] = f'needs the ground speed (odom or motion capture): {why}'
    return est, notes


def _simulator_run(data: Path, rec):
    """
    Return the run as the simulator records it (a CSV, or ``joint_states``' wheel state).

    None where a recording read through the topic map has odom but the bag has no wheel
    state in ``joint_states`` or no odom by its default name.
    """
    from .analysis.series import BagError

    try:
        run = _load_run(data)
    except BagError:
        if rec is None or 'odom' not in rec.series:
            raise
        return None
    if rec is not None and 'odom' in rec.series and run.t_joint.size < 10:
        return None
    return run


def _measured_run(rec, params, wheels: bool = True) -> tuple[object | None, str]:
    """
    Return the steady fits' run from the car's encoders, odom and commands, where it has them.

    And '' or why its steering is the command (no measured angle, a servo assumed). A
    bag without encoders is read as the simulator writes it (``joint_states``' wheels).
    """
    from .analysis.measured import measured_series
    from .analysis.validate import default_command_timeout_s

    if 'odom' not in rec.series or (wheels and 'wheel_encoders' not in rec.series):
        return None, ''
    run, no_angle = measured_series(rec, default_command_timeout_s(), params)
    angle = ('the steering command through the assumed servo (no measured angle)'
             if no_angle else 'the measured steering')
    what = 'odom, wheel_encoders' if 'wheel_encoders' in rec.series else 'odom (no wheel speeds)'
    print(f'identify: the steady fits read what the car measured: {what}, '
          f'the torque commands and {angle}', file=sys.stderr)
    servo = 'no measured steering angle' if no_angle and not params.steering_servo.ideal else ''
    return run, servo


def _cmd_identify(args: argparse.Namespace) -> int:
    from .analysis.identify import fit_cornering, MODEL_LIMIT_NOTE, write_params

    params, source = _params_for(args)
    notes: dict[str, str] = {}
    if args.report_tables:
        from .analysis.report_tables import ALL_TABLES
        t = ALL_TABLES[ALL_TABLES[:, 1] != 0]
        est = fit_cornering(t[:, 0], [math.radians(d) for d in t[:, 1]],
                            [math.radians(b) for b in t[:, 2]], t[:, 3], params.vehicle.mass)
    elif args.data is None:
        raise FourWDError('identify: give a bag or CSV, or --report-tables')
    else:
        est, notes = _identify_data(args, params)
    v = params.vehicle
    # what the fit takes as known: a wrong file gives wrong stiffnesses (say so)
    print(f'assumed ({source}): mass {v.mass:g} kg, l_f {v.cog_to_front_axle:g} m, '
          f'l_r {v.cog_to_rear_axle:g} m, wheel loads front {params.front_wheel_load:.4g} N, '
          f'rear {params.rear_wheel_load:.4g} N, rolling resistance {v.rolling_resistance:g}',
          file=sys.stderr)
    for k, e in est.items():
        if not k.startswith('_'):
            print(f'{k:34s} {e.value:12.6g} +- {e.ci95:.3g} (95 %)')
    for k, why in notes.items():
        if k == MODEL_LIMIT_NOTE:
            print(f'identify: model limit: {why}', file=sys.stderr)
        else:
            print(f'identify: {k} not identified: {why}', file=sys.stderr)
    if args.json is not None:
        doc = {JSON_NAMES.get(k, k): {'value': e.value, 'ci95': e.ci95}
               for k, e in est.items() if not k.startswith('_')}
        args.json.write_text(json.dumps(doc, indent=2) + '\n')
    write_params(est, params, args.out)
    print(args.out)
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from .analysis.validate import load_topic_map, print_summary, topic_map, validate

    args.data = args.bag
    params, source = _params_for(args)
    sources = load_topic_map(args.topics) if args.topics is not None else topic_map()
    log = lambda line: print(line, file=sys.stderr)  # noqa: E731
    log(f'validate: the car of {source}')
    doc = validate(args.bag, params, args.out, sources, args.namespace, args.window, log=log)
    print_summary(doc)
    if args.json is not None:
        args.json.write_text((args.out / 'validation.json').read_text())
    print(args.out / 'report.md')
    return 0


def _cmd_limits(args: argparse.Namespace) -> int:
    from .params.files import load_params
    from .params.surfaces import surface
    from .analysis.limits import run_limits

    params = load_params(args.params)
    surfaces = None
    if args.surface:
        surface(args.surface)   # validates the name
        surfaces = [args.surface]
    for f in run_limits(params, args.out, surfaces, args.max_side_slip_deg, args.max_speed,
                        args.speeds):
        print(f)
    return 0


def _cmd_maneuver(args: argparse.Namespace) -> int:
    from .analysis.maneuver import ManeuverError, run_maneuver
    from .params.files import load_params

    if args.surface:
        from .params.surfaces import surface

        surface(args.surface)   # validates the name
    if args.find_max_speed and args.name != 'double-lane-change':
        raise ManeuverError('--find-max-speed: for double-lane-change only')
    if args.max_side_slip_deg is not None and args.name != 'slowly-increasing-steer':
        raise ManeuverError('--max-side-slip-deg: for slowly-increasing-steer only')
    options = (load_params(args.params), args.name, args.speed, args.amplitude,
               args.amplitude_factor, args.loop, args.surface, not args.no_scaling, args.ros,
               args.max_side_slip_deg, args.find_max_speed)
    if args.ros:
        from .analysis.maneuver import maneuver_plan
        from .maneuver_ros import run as run_ros

        params, plan = maneuver_plan(*options)
        named = {k: getattr(args, k) for k in ('params', 'speed', 'amplitude',
                                               'amplitude_factor', 'surface', 'no_scaling',
                                               'max_side_slip_deg')}
        run_ros(params, plan, args.out, {k: (str(v) if isinstance(v, Path) else v)
                                         for k, v in named.items()},
                progress=lambda line: print(line, file=sys.stderr))
    else:
        p, name, *rest = options
        run_maneuver(p, name, args.out, *rest)
    print(args.out / 'metrics.json')
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from .analysis.study.engine import have_engine

    if not have_engine():
        print("fourwd-sim: error: study needs the study extra: pip install -e '.[study]' "
              '(dask[distributed], SALib, pyarrow)', file=sys.stderr)
        return 2
    import json

    from .analysis.study.engine import assemble, connect, prepare, run_tasks
    from .analysis.study.plots import write_report
    from .analysis.study.sensitivity import sobol_indices
    from .analysis.study.spec import load_study, StudyError

    if args.workers is not None and args.workers < 1:
        raise StudyError(f'--workers: must be >= 1, got {args.workers}')
    study = load_study(args.spec)
    # the scheduler answers before anything is written: a wrong address leaves no DIR
    timeout = () if args.connect_timeout is None else (args.connect_timeout,)
    client = connect(args.scheduler, *timeout) if args.scheduler else None
    try:
        todo = prepare(study, args.out, args.force)
        run_tasks(study, args.out, todo, args.workers or os.cpu_count() or 1, args.scheduler,
                  client=client)
    finally:
        if client is not None:
            client.close()
    table = assemble(study, args.out)
    indices = None
    if study.sobol is not None:
        indices = sobol_indices(study, table)
        (args.out / 'sensitivity.json').write_text(json.dumps(indices, indent=2) + '\n')
    print(write_report(study, table, indices, args.out))
    print(args.out / 'results.parquet')
    return 0


def _cmd_bag_repair(args: argparse.Namespace) -> int:
    from .bag.repair import repair_bag

    damaged, n, lost = repair_bag(args.bag)
    print(f'{args.bag}: complete bag with {n} messages (the damaged original: {damaged})')
    for line in lost:
        print(f'  cut short: {line}')
    return 0


def _params_for(args: argparse.Namespace):
    """Return the car to assume: --params, else the bag's own, else the default file."""
    from .params.files import load_params

    if args.params is not None:
        return load_params(args.params), args.params
    if args.data is not None and args.data.suffix.lower() != '.csv':
        from .analysis.series import bag_params

        found = bag_params(args.data)
        if found is not None:
            return found, "the bag's model_parameters"
    return load_params(args.default_params), f'{args.default_params} (default)'


def _load_run(path: Path):
    """Load a bag directory, or a CSV from ``fourwd-sim simulate``."""
    from .analysis.series import load_series, series_from_csv

    if path.suffix.lower() == '.csv':
        return series_from_csv(path)
    return load_series(path)


def parameters_markdown() -> str:
    """Return docs/parameters.md: every parameter of every node, from the schema."""
    from .params.validation import DYNAMIC_INDEX_RANGE, MIN_WHEEL_INERTIA_RATIO
    from .params.node_settings import ALL_SPECS, NODE_SPECS

    lines = ['# Parameters', '',
             'Generated from the schema (`fourwd-sim params --markdown > docs/parameters.md`;',
             'a test keeps it current). Every node reads the `/**` section of a parameters',
             'file and its own section; `fourwd-sim` reads them as the `simulator` does.',
             'A range is the envelope the integrator is tested for; unset optional keys',
             'have no default. Read-only keys are fixed at start.', '',
             '| key | type | unit | default | valid | nodes | meaning |',
             '| --- | --- | --- | --- | --- | --- | --- |']
    short = {'simulator': 'sim', 'reference_model': 'ref', 'controller': 'ctrl',
             'recorder': 'rec', 'driver': 'drv', 'state_publisher': 'state',
             'teleop': 'teleop', 'closed_loop': 'loop', 'path_driver': 'path'}
    for key, s in ALL_SPECS.items():
        nodes = ', '.join(short[n] for n, specs in NODE_SPECS.items() if s in specs)
        default = 'unset' if s.default is None else f'`{s.default!r}`'
        text = s.description + (' (read-only)' if s.read_only else '')
        valid = s.range_text().replace('|', '\\|')
        lines.append(f'| `{key}` | {s.kind} | {s.unit} | {default} | {valid} | {nodes} | '
                     f'{text} |')
    lines += ['', 'Cross-key checks: l_f + l_r >= 0.05 m; J_z / (m l_f l_r) in '
              f'{list(DYNAMIC_INDEX_RANGE)}; J_w / (m_wheel r_0^2) >= {MIN_WHEEL_INERTIA_RATIO} '
              '(m_wheel: the heaviest static wheel load / g); static tyre deflection < r_0 / 2; '
              'c1 c2 - c3 > 0; tyre.c1, c2, c3 together.', '']
    return '\n'.join(lines)


def _cmd_params(args: argparse.Namespace) -> int:
    if args.markdown:
        print(parameters_markdown(), end='')
        return 0
    from .params.files import node_setting, read_params_file
    from .params.node_settings import node_specs

    flat = read_params_file(args.params, args.node)
    values = {k: node_setting(flat, k, args.node) for k in node_specs(args.node)}
    print(json.dumps(values, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser."""
    from . import config_path

    default = str(config_path('model_car.yaml'))
    ap = argparse.ArgumentParser(prog='fourwd-sim', description=__doc__.strip().splitlines()[0])
    sub = ap.add_subparsers(dest='command', required=True)

    s = sub.add_parser('simulate', help='run a scenario offline and write a CSV trajectory',
                       description='Run a scenario offline and write a CSV trajectory. Each '
                       "row of the scenario's inputs holds from its t; a field a row leaves "
                       'out (steering, torques) holds its last value, 0 before the first '
                       '(older versions set it to 0).')
    s.add_argument('--params', default=default, help='ROS 2 parameters file')
    s.add_argument('--scenario', required=True, help='scenario YAML or JSON')
    s.add_argument('--out', required=True, type=Path, help='output CSV')
    s.add_argument('--dt', type=float, default=1e-3, help='fixed step, s (default 1e-3)')
    s.set_defaults(func=_cmd_simulate)

    s = sub.add_parser('info', help='print version, install paths and the default params file')
    s.set_defaults(func=_cmd_info)

    s = sub.add_parser('params', help="print a node's parameters as it reads a file, or "
                       'the schema as markdown')
    s.add_argument('--params', default=default, help='ROS 2 parameters file')
    s.add_argument('--node', default='simulator', choices=list(NODE_MODULES),
                   help=', '.join(NODE_MODULES))
    s.add_argument('--markdown', action='store_true', help='print docs/parameters.md')
    s.set_defaults(func=_cmd_params)

    s = sub.add_parser('linear-steady-state', help='steady cornering of the chapter 3 model')
    s.add_argument('--params', default=default)
    s.add_argument('--speed', type=float, required=True, help='m/s')
    s.add_argument('--steering-deg', type=float, required=True, help='front wheel angle, deg')
    s.add_argument('--json', action='store_true', help='print one JSON object')
    s.set_defaults(func=_cmd_linear_steady_state)

    s = sub.add_parser('urdf', help='print the URDF of the car in a parameters file')
    s.add_argument('--params', default=default, help='ROS 2 parameters file')
    s.add_argument('--prefix', default='', help="link name prefix, e.g. 'car1/'")
    s.set_defaults(func=_cmd_urdf)

    s = sub.add_parser('set-param', help='set a parameter on every node of a car that '
                       'declares it (simulator, reference_model, controller, ...) and print '
                       'each answer')
    s.add_argument('key', help='e.g. tyre.surface')
    s.add_argument('value', help='typed as rcl types -p values: 1 integer, 1.0 double, text')
    s.add_argument('--namespace', default='', help='the car: ROS namespace, e.g. car1')
    s.add_argument('--timeout', type=float, default=5.0, help='s to wait for the nodes')
    s.set_defaults(func=_cmd_set_param)

    s = sub.add_parser('up', help='start simulator, reference model, controller and state '
                       'publisher (what launch/sim.launch.py starts) and wait until connected')
    s.add_argument('--params', default=default, help='ROS 2 parameters file')
    s.add_argument('--namespace', default='', help='ROS namespace of every node, e.g. car1')
    s.add_argument('--use-sim-time', action='store_true',
                   help='the simulator publishes /clock at real time, the others follow it')
    s.add_argument('--record', default='', help='also record a bag into this new directory')
    s.add_argument('--run-for', type=float, default=None, help=argparse.SUPPRESS)
    s.set_defaults(func=_cmd_up)

    s = sub.add_parser('node', help='run one node: fourwd-sim node simulator --ros-args ... '
                       "(the same as the 'simulator' executable, without a name clash)")
    s.add_argument('name', help=', '.join(NODE_MODULES))
    s.add_argument('ros_args', nargs=argparse.REMAINDER, help='--ros-args ...')
    s.set_defaults(func=_cmd_node)

    s = sub.add_parser('analyze', help='plots and report.md from a bag (a maneuver --ros '
                       "bag: the procedure's metrics.json)")
    s.add_argument('bag', type=Path, help='rosbag2 directory (or its .mcap file)')
    s.add_argument('--out', type=Path, required=True, help='output directory')
    s.set_defaults(func=_cmd_analyze)

    s = sub.add_parser('bag', help='bag tools')
    bag_sub = s.add_subparsers(dest='bag_command', required=True)
    r = bag_sub.add_parser('repair', help='make a bag cut short by SIGKILL complete (summary, '
                           'metadata.yaml); the original is kept as DIR.damaged')
    r.add_argument('bag', type=Path, help='bag directory')
    r.set_defaults(func=_cmd_bag_repair)

    s = sub.add_parser('identify', help='fit cornering stiffnesses (and lever arms) and the '
                       'friction slope c from a bag or CSV')
    s.add_argument('data', type=Path, nargs='?', help='bag directory or simulate CSV')
    s.add_argument('--params', default=None,
                   help="the car's parameters file (default: the bag's recorded parameters, "
                        'else config/model_car.yaml)')
    s.set_defaults(default_params=default)
    s.add_argument('--out', type=Path, required=True, help='parameters file to write')
    s.add_argument('--lever-arms', action='store_true', help='also fit l_f and l_r')
    s.add_argument('--json', type=Path, help='also write the estimates as JSON: '
                   '{name: {value, ci95}} in SI units')
    s.add_argument('--report-tables', action='store_true',
                   help="fit the report's Tables 3-5 (stiffnesses and lever arms)")
    s.add_argument('--namespace', help="the car's namespace in the bag (as validate)")
    s.add_argument('--topics', type=Path, help='MAP.yaml: other topics and types (as '
                   'validate)')
    s.set_defaults(func=_cmd_identify)

    s = sub.add_parser('validate', help="replay a bag's commands through the model and "
                       'compare with its measurements: validation.json, report.md')
    s.add_argument('bag', type=Path, help='rosbag2 directory (or its .mcap file)')
    s.add_argument('--out', type=Path, required=True, help='output directory')
    s.add_argument('--params', default=None,
                   help="the car's parameters file (default: the bag's recorded parameters, "
                        'else config/model_car.yaml)')
    s.set_defaults(default_params=default)
    s.add_argument('--namespace', help="the car's namespace in the bag, e.g. /realcar "
                   '(default: the one car the bag holds)')
    s.add_argument('--topics', type=Path, help='MAP.yaml: other topics and types for the '
                   'inputs and measurements (see docs/validation.md)')
    s.add_argument('--window', type=float, default=2.0,
                   help='s: x, y and yaw are re-anchored to the measured pose this often '
                        '(default 2)')
    s.add_argument('--json', type=Path, help='also write a copy of DIR/validation.json here')
    s.set_defaults(func=_cmd_validate)

    s = sub.add_parser('limits', help='cornering limits per surface (batch nonlinear model)')
    s.add_argument('--params', default=default)
    s.add_argument('--surface', help='one Table 2 surface (default: all seven)')
    s.add_argument('--max-side-slip-deg', type=float, default=5.0)
    s.add_argument('--max-speed', type=float, default=10.0, help='m/s (default 10)')
    s.add_argument('--speeds', type=int, default=12, help='number of speeds (default 12)')
    s.add_argument('--out', type=Path, required=True)
    s.set_defaults(func=_cmd_limits)
    s = sub.add_parser('maneuver', help='a standard procedure (ISO 7401 step steer, ...): '
                       'trajectory.csv, metrics.json, report.md')
    s.add_argument('name', help='slowly-increasing-steer | step-steer | swept-sine | '
                   'sine-with-dwell | double-lane-change')
    s.add_argument('--out', type=Path, required=True)
    s.add_argument('--params', default=default)
    s.add_argument('--speed', type=float, help='m/s (default: 80 km/h, scaled)')
    s.add_argument('--amplitude', type=float, help='steering, rad')
    s.add_argument('--amplitude-factor', type=float, help="times the procedure's amplitude")
    s.add_argument('--loop', choices=('open', 'closed'), default='open')
    s.add_argument('--surface', help="a Table 2 surface (default: the file's)")
    s.add_argument('--max-side-slip-deg', type=float,
                   help='slowly-increasing-steer: stop at this |beta| (default 5)')
    s.add_argument('--no-scaling', action='store_true',
                   help="the standards' full-size numbers, unscaled")
    s.add_argument('--find-max-speed', action='store_true')
    s.add_argument('--ros', action='store_true',
                   help='through the nodes in lockstep (with --loop closed): a bag in '
                   'DIR/bag, the values from it')
    s.set_defaults(func=_cmd_maneuver)
    s = sub.add_parser('study', help='parameter study on Dask: limits over varied parameters, '
                       'Sobol indices (needs the study extra)')
    s.add_argument('spec', type=Path, help='SPEC.yaml (see the README)')
    s.add_argument('--out', type=Path, required=True)
    s.add_argument('--workers', type=int, help='local worker processes (default: the cores)')
    s.add_argument('--scheduler', help='tcp://HOST:PORT of a running dask scheduler')
    s.add_argument('--connect-timeout', type=float, metavar='S',
                   help='with --scheduler: give up (one line, exit 2) when the scheduler '
                        'has not answered within S seconds (default: engine.CONNECT_TIMEOUT_S, '
                        '5)')
    s.add_argument('--force', action='store_true', help='start over in a DIR of another spec')
    s.set_defaults(func=_cmd_study)
    r = bag_sub.add_parser('info', help='what `ros2 bag info` prints: duration, counts, types, '
                           'QoS')
    r.add_argument('bag', type=Path, help='bag directory')
    r.set_defaults(func=_cmd_bag_info)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fourwd-sim`` console script."""
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args))
    except FourWDError as exc:
        print(f'fourwd-sim: error: {exc}', file=sys.stderr)
        return 2
    except SimulationFailed as exc:
        print(f'fourwd-sim: error: {exc}', file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
