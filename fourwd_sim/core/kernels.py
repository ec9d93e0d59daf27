"""
The kernels' set-up: ``python -m fourwd_sim.core.kernels`` (``make kernels``).

Calls every JIT kernel the nodes and commands use once, so that numba's cache holds them,
and compiles the simulate kernel ahead of time (:mod:`.solver.aot`). Nothing compiles when
a user first runs a node or a command.
"""
from __future__ import annotations

from pathlib import Path
import sys
import time

from .model.jit import CACHE_ROOT, JIT_ENABLED, SOURCE_DIGEST
from .solver.aot import aot_dir, build


def warm_jit_cache() -> None:
    """Call every JIT kernel the nodes and commands use once (numba caches each)."""
    from dataclasses import replace

    import numpy as np

    from ..params.files import default_params
    from .loop.scenario import parse_scenario, simulate
    from .loop.stepping import SteppingSession
    from .model.vehicle import diagnostics, f, free_rolling_state
    from .solver.integrator import BatchIntegrator, Integrator

    p = default_params()
    x = free_rolling_state(p, 2.0)
    u = np.array([0.1, 0.1, 0.1, 0.1, 0.1])
    f(0.0, x, u, p)
    diagnostics(x, u, p)
    integ = Integrator(p, x)
    integ.set_input(u)
    integ.advance(5)
    for parallel in (False, True):
        batch = BatchIntegrator([p, p], np.stack([x, x]), parallel=parallel)
        batch.advance(5)
    actuated = replace(p, motor=replace(p.motor, time_constant=0.01, stall_torque=0.6,
                                        no_load_speed=250.0, max_power=30.0))
    for q in (p, actuated):
        s = SteppingSession(q, 1e-3, 1.0, 0.5)
        s.set_torques(0, [0.1] * 4, 0.0)
        s.advance_to(0.01)
        s.tyre_diagnostics(0)
        s.achieved_torques(0)
    simulate(p, parse_scenario({'duration': 0.05, 'inputs': [{'t': 0.0, 'steering': 0.1}]}),
             use_aot=False)
    from .solver.actuators import actuator_settings, servo_response
    servo_response(np.zeros(3), actuator_settings(actuated, 1e-3), 1e-3, 0.0, np.zeros(4))


def warm_torque_only_maps() -> int:
    """
    Store the torque-only maps of the shipped cars on every surface; return how many.

    A millisecond each when stored: a node in torque-only mode on them starts without
    computing one.
    """
    from .. import config_path
    from ..params.files import load_params
    from ..params.surfaces import SURFACES
    from .control.torque_only import torque_only_map

    n = 0
    for name in ('model_car.yaml', 'model_car_realistic.yaml'):
        p = load_params(config_path(name))
        for road in SURFACES:
            torque_only_map(p.with_surface(road))
            n += 1
    return n


def main() -> int:
    """Build the ahead-of-time module and warm numba's cache (set-up; once per sources)."""
    if not JIT_ENABLED:
        print('kernels: numba off (NUMBA_DISABLE_JIT or not installed): nothing to compile')
        return 0
    t0 = time.monotonic()
    n_maps = warm_torque_only_maps()
    print(f'kernels: {n_maps} torque-only maps ready in {time.monotonic() - t0:.1f} s')
    done = aot_dir() / 'set-up-done'
    if done.is_file():
        print(f'kernels: 0 compiled, up to date for kernel sources {SOURCE_DIGEST} '
              f'({CACHE_ROOT})')
        return 0
    import shutil

    from .model.jit import CACHE_DIR, compile_counts

    numba_root = CACHE_ROOT / 'numba'
    if Path(CACHE_DIR).parent == numba_root:        # our own cache: drop other sources'
        for old in numba_root.glob('*'):            # (another venv's toolchain stays)
            if old.is_dir() and not old.name.startswith(SOURCE_DIGEST):
                shutil.rmtree(old, ignore_errors=True)
    t0 = time.monotonic()
    warm_jit_cache()
    compiled, loaded = compile_counts()
    print(f'kernels: {compiled} compiled, {loaded} loaded from the cache in '
          f'{time.monotonic() - t0:.1f} s (kernel sources {SOURCE_DIGEST}, {CACHE_ROOT})')
    t0 = time.monotonic()
    try:
        path = build()
    except Exception as exc:  # noqa: BLE001 - no compiler, no pycc: simulate uses the JIT
        reason = (str(exc).strip().splitlines() or [''])[0]    # pycc adds conda advice
        print(f'kernels: simulate kernel not compiled ahead of time ({type(exc).__name__}: '
              f'{reason}); fourwd-sim simulate uses the JIT kernel', file=sys.stderr)
        aot_dir().mkdir(parents=True, exist_ok=True)
        done.write_text(SOURCE_DIGEST + '\n')
        return 0
    print(f'kernels: simulate kernel compiled ahead of time in {time.monotonic() - t0:.1f} s: '
          f'{path}')
    done.write_text(SOURCE_DIGEST + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
