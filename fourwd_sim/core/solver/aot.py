"""
Kernels compiled at set-up: ahead of time for ``simulate``, into numba's cache for the rest.

``python -m fourwd_sim.core.kernels`` (the Makefile's set-up) does two things, so that
nothing compiles when a user first runs a node or a command:

1. compiles :func:`.simulate_kernel.simulate_kernel` ahead of time with numba's ``pycc``
   into an extension module in the cache (keyed, like numba's cache, by the digest of the
   kernels' sources, :mod:`..model.cache_key`). ``fourwd-sim simulate`` calls it without
   importing numba, which alone costs more than the whole run of a 2-minute scenario; the
   physics stays one copy (the same Python source, the same compiled callees);
2. calls every JIT kernel the nodes and commands use once, so numba's cache holds them.

Without a C compiler (or with ``pycc`` gone from a future numba) step 1 reports why and
``simulate`` runs the JIT kernel: slower to start, the same numbers.
"""
from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.util
import os
from pathlib import Path
from types import ModuleType
from typing import Any, Iterator

from .simulate_kernel import simulate_kernel
from ..model.jit import (BUILD_KEY, CACHE_ROOT, CPU_FEATURES, CPU_NAME, JIT_ENABLED,
                         SOURCE_DIGEST)

MODULE_NAME = '_fourwd_aot'
#: The exported simulate kernel's signature (C-contiguous arrays, as ``simulate`` makes them).
SIMULATE_SIGNATURE = (
    'void(f8[::1], f8[::1], f8, i8[::1], f8[:, ::1], i8, i8, f8[:, ::1], f8[:, ::1], '
    'f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], i8[::1], i8[::1], f8[::1], f8[::1], '
    'f8[::1], f8[::1], f8[:, ::1], f8[::1], b1)')

_loaded: dict[str, Any] = {}


def _cpu_key() -> str:
    """
    Return a short digest of this CPU as the JIT sees it (without importing numba).

    The module is compiled for the JIT's target (:func:`jit_target`), the host's own CPU
    when the user asks for it (``NUMBA_CPU_NAME=host``): a home directory shared by
    machines with other CPUs must then not load it (an illegal instruction).
    """
    import hashlib
    import platform

    flags = ''
    try:
        with open('/proc/cpuinfo', encoding='utf-8', errors='replace') as fh:
            for line in fh:
                if line.startswith(('flags', 'Features', 'model name')):
                    flags += line
                if line.strip() == '':
                    break       # the first processor's block is enough
    except OSError:
        pass
    seen = '\n'.join([platform.machine(), flags, os.environ.get('NUMBA_CPU_NAME', ''),
                      os.environ.get('NUMBA_CPU_FEATURES', '')])
    return hashlib.sha256(seen.encode()).hexdigest()[:12]


def aot_dir() -> Path:
    """Return the directory of the ahead-of-time module for these sources and this CPU."""
    return CACHE_ROOT / 'aot' / f'{BUILD_KEY}-{_cpu_key()}'


def load() -> ModuleType | None:
    """Return the ahead-of-time module for these sources, or None (never imports numba)."""
    if 'module' in _loaded:
        return _loaded['module']
    module = None
    if JIT_ENABLED:     # NUMBA_DISABLE_JIT=1 asks for the pure-Python path
        for path in sorted(aot_dir().glob(f'{MODULE_NAME}*.so')):
            spec = importlib.util.spec_from_file_location(
                MODULE_NAME, path, loader=importlib.machinery.ExtensionFileLoader(
                    MODULE_NAME, str(path)))
            if spec is None or spec.loader is None:
                continue
            try:
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
            except ImportError:
                module = None       # a broken or foreign file: the JIT kernel does the job
                continue
            break
    _loaded['module'] = module
    return module


def jit_target() -> tuple[str, str]:
    """
    Return the (CPU name, feature list) the JIT compiles for; pycc gets the same.

    The host's, resolved as numba's JIT resolves them, when the user named no generic CPU.
    """
    from numba.core import codegen

    if CPU_FEATURES is not None:
        return CPU_NAME, CPU_FEATURES
    return CPU_NAME, codegen.get_host_cpu_features()


@contextlib.contextmanager
def _jit_features(features: str) -> Iterator[None]:
    """Give pycc's code generator the JIT's CPU features while it compiles."""
    from numba.core import codegen

    cls: Any = codegen.AOTCPUCodegen
    saved = cls._customize_tm_features
    cls._customize_tm_features = lambda self: features
    try:
        yield
    finally:
        cls._customize_tm_features = saved


def build() -> Path:
    """Compile the simulate kernel ahead of time into :func:`aot_dir`; return the file."""
    import shutil

    from numba.pycc import CC

    out = aot_dir()
    for old in out.parent.glob('*'):
        if not old.name.startswith(SOURCE_DIGEST) and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)     # built from other sources
    out.mkdir(parents=True, exist_ok=True)
    cc = CC(MODULE_NAME)
    cc.output_dir = str(out)
    cc.verbose = False
    # pycc takes a CPU name and that name's default features; the JIT takes the name and
    # an explicit feature list. Both get the JIT's pair (core/model/jit.py: generic, no
    # features), so that the two give the same numbers bit for bit on any host.
    cpu_name, features = jit_target()
    cc.target_cpu = cpu_name
    kernel: Any = simulate_kernel
    cc.export('simulate_kernel', SIMULATE_SIGNATURE)(kernel.py_func)
    with _jit_features(features):
        cc.compile()
    _loaded.clear()
    return next(out.glob(f'{MODULE_NAME}*.so'))
