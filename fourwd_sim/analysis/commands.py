"""Analysis subcommands of ``fourwd-sim``: analyze (identify and limits follow)."""
from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .report import write_report

    path = write_report(args.bag, args.out)
    print(path)
    return 0


#: Names in ``identify --json`` (SI values; ci95 = half-width of the 95 % interval).
JSON_NAMES = {'tyre_initial_slope': 'friction_slope'}


def _cmd_identify(args: argparse.Namespace) -> int:
    import json
    import math
    import sys

    from ..core.errors import FourWDError
    from .identify import fit_cornering, identify_series, write_params

    params, source = _params_for(args)
    notes: dict[str, str] = {}
    if args.report_tables:
        from .report_tables import ALL_TABLES
        t = ALL_TABLES[ALL_TABLES[:, 1] != 0]
        est = fit_cornering(t[:, 0], [math.radians(d) for d in t[:, 1]],
                            [math.radians(b) for b in t[:, 2]], t[:, 3], params.vehicle.mass)
    elif args.data is None:
        raise FourWDError('identify: give a bag or CSV, or --report-tables')
    else:
        est = identify_series(_load_run(args.data), params, fit_arms=args.lever_arms,
                              notes=notes)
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
        print(f'identify: {k} not identified: {why}', file=sys.stderr)
    if args.json is not None:
        doc = {JSON_NAMES.get(k, k): {'value': e.value, 'ci95': e.ci95}
               for k, e in est.items() if not k.startswith('_')}
        args.json.write_text(json.dumps(doc, indent=2) + '\n')
    write_params(est, params, args.out)
    print(args.out)
    return 0


def _cmd_limits(args: argparse.Namespace) -> int:
    from ..core.paramfile import load_params
    from ..core.surfaces import surface
    from .limits import run_limits

    params = load_params(args.params)
    surfaces = None
    if args.surface:
        surface(args.surface)   # validates the name
        surfaces = [args.surface]
    for f in run_limits(params, args.out, surfaces, args.max_side_slip_deg, args.max_speed,
                        args.speeds):
        print(f)
    return 0


def _cmd_bag_repair(args: argparse.Namespace) -> int:
    from ..bag.repair import repair_bag

    damaged, n = repair_bag(args.bag)
    print(f'{args.bag}: complete bag with {n} messages (the damaged original: {damaged})')
    return 0


def _params_for(args: argparse.Namespace):
    """Return the car to assume: --params, else the bag's own, else the default file."""
    from ..core.paramfile import load_params

    if args.params is not None:
        return load_params(args.params), args.params
    if args.data is not None and args.data.suffix.lower() != '.csv':
        from .series import bag_params

        found = bag_params(args.data)
        if found is not None:
            return found, "the bag's model_parameters"
    return load_params(args.default_params), f'{args.default_params} (default)'


def _load_run(path: Path):
    """Load a bag directory, or a CSV from ``fourwd-sim simulate``."""
    from .series import load_series, series_from_csv

    if path.suffix.lower() == '.csv':
        return series_from_csv(path)
    return load_series(path)


def add_subcommands(sub: 'argparse._SubParsersAction[argparse.ArgumentParser]',
                    default_params: str) -> 'argparse._SubParsersAction[argparse.ArgumentParser]':
    """Register analysis subcommands on the CLI parser; return the ``bag`` subparsers."""
    s = sub.add_parser('analyze', help='plots and report.md from a bag')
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
    s.set_defaults(default_params=default_params)
    s.add_argument('--out', type=Path, required=True, help='parameters file to write')
    s.add_argument('--lever-arms', action='store_true', help='also fit l_f and l_r')
    s.add_argument('--json', type=Path, help='also write the estimates as JSON: '
                   '{name: {value, ci95}} in SI units')
    s.add_argument('--report-tables', action='store_true',
                   help="fit the report's Tables 3-5 (stiffnesses and lever arms)")
    s.set_defaults(func=_cmd_identify)

    s = sub.add_parser('limits', help='cornering limits per surface (batch nonlinear model)')
    s.add_argument('--params', default=default_params)
    s.add_argument('--surface', help='one Table 2 surface (default: all seven)')
    s.add_argument('--max-side-slip-deg', type=float, default=5.0)
    s.add_argument('--max-speed', type=float, default=10.0, help='m/s (default 10)')
    s.add_argument('--speeds', type=int, default=12, help='number of speeds (default 12)')
    s.add_argument('--out', type=Path, required=True)
    s.set_defaults(func=_cmd_limits)
    return bag_sub
