"""
Optional numba compilation with one source of the physics.

Every kernel is written once in plain Python and decorated with :func:`njit`.
With numba installed it is compiled (and cached on disk); with
``NUMBA_DISABLE_JIT=1`` or without numba the very same Python runs, which is
the "pure path" the tests compare against.

numba is imported only when a kernel is first called (importing it and loading its
cached kernels costs about 0.7 s): until then a kernel is a :class:`LazyKernel`, and
the first call turns every kernel of the package into a numba dispatcher at once, so
that compiled kernels see each other as dispatchers. A path that never calls a JIT
kernel, such as ``fourwd-sim simulate`` with the kernel compiled ahead of time
(:mod:`fourwd_sim.core.solver.aot`), never imports numba.
"""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path
import sys
from typing import Any, Callable

from .cache_key import source_digest


#: Digest of the sources the kernels are built from (:mod:`.cache_key`): a cache built
#: from other sources is never used. numba only invalidates a cached kernel when its *own*
#: file changes, so the cache directory is keyed by this digest; an installed (read-only)
#: site-packages has no writable __pycache__, so the cache gets a home.
#: NUMBA_CACHE_DIR set by the user wins.
CACHE_ROOT = Path(os.path.expanduser('~')) / '.cache' / 'fourwd_sim'
SOURCE_DIGEST = source_digest(graph_cache=CACHE_ROOT / 'import-graph.json')


def _toolchain_tag() -> str:
    """
    Return a short digest of the Python, numba and llvmlite that compile the kernels.

    Two venvs share one home (``make test-oldest`` beside ``make test``): the set-up of
    one must not pass for the other's, whose numba cannot load what this one compiled.
    Read from the installed metadata, so that numba is not imported for it.
    """
    import hashlib
    from importlib import metadata

    parts = [sys.version.split()[0]]
    for dist in ('numba', 'llvmlite'):
        try:
            parts.append(f'{dist}-{metadata.version(dist)}')
        except metadata.PackageNotFoundError:
            parts.append(f'{dist}-none')
    return hashlib.sha256(' '.join(parts).encode()).hexdigest()[:8]


#: What a compiled kernel is valid for: these sources, built by this toolchain.
BUILD_KEY = f'{SOURCE_DIGEST}-{_toolchain_tag()}'
CACHE_DIR = os.environ.get('NUMBA_CACHE_DIR') or str(CACHE_ROOT / 'numba' / BUILD_KEY)
os.environ.setdefault('NUMBA_CACHE_DIR', CACHE_DIR)   # numba imported after this, children

#: The target every kernel is compiled for, the JIT's and the ahead-of-time module's alike:
#: a generic CPU of the architecture with no extra features, not the host's. With
#: fast-math, AVX-512 and FMA contraction reassociate differently, so a host-tuned build
#: gives other last bits on another processor. numba only defaults the features to none
#: when NUMBA_CPU_NAME=generic is in the environment *before* it is first imported; both
#: are set explicitly in :func:`_import_numba`, so an earlier import of numba cannot leave
#: the host's features in. NUMBA_CPU_NAME / NUMBA_CPU_FEATURES set by the user win.
#: What still differs between processors is glibc's libm, which picks FMA or plain
#: implementations of exp, sin, atan2 ... at load time: the goldens of another machine
#: are compared at a tolerance (test/golden.py), bits only on one machine.
CPU_NAME = os.environ.setdefault('NUMBA_CPU_NAME', 'generic')
CPU_FEATURES = os.environ.get('NUMBA_CPU_FEATURES',
                              '' if CPU_NAME.lower() == 'generic' else None)

HAVE_NUMBA = importlib.util.find_spec('numba') is not None
JIT_ENABLED = HAVE_NUMBA and os.environ.get('NUMBA_DISABLE_JIT', '0') in ('', '0')

_PENDING: list['LazyKernel'] = []
_DISPATCHERS: list[Any] = []      # every kernel numba made, for compile_counts
_PRELOAD: list[tuple['LazyKernel', Callable[[], tuple]]] = []
_numba: Any = None


def _import_numba() -> Any:
    global _numba
    if _numba is None:
        import numba

        # numba reads NUMBA_CACHE_DIR once, when it is first imported: if something
        # imported it before us, the variable above came too late. Its cache locator
        # reads the config when a kernel is made, so setting it here works either way.
        numba.config.CACHE_DIR = CACHE_DIR  # type: ignore[attr-defined]
        numba.config.CPU_NAME = CPU_NAME    # type: ignore[attr-defined]
        numba.config.CPU_FEATURES = CPU_FEATURES    # type: ignore[attr-defined]
        _numba = numba
    return _numba


class LazyKernel:
    """A kernel before numba is imported; the first call compiles (or loads) them all."""

    def __init__(self, func: Callable[..., Any], options: dict[str, Any]) -> None:
        self.py_func = func
        self.options = options
        self.dispatcher: Any = None
        self.__name__ = func.__name__
        self.__doc__ = func.__doc__
        self.__wrapped__ = func

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.dispatcher is None:
            materialise()
        return self.dispatcher(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith('__'):
            raise AttributeError(name)
        if self.dispatcher is None:
            materialise()
        return getattr(self.dispatcher, name)


def materialise() -> None:
    """Import numba and turn every pending kernel into a dispatcher, module globals too."""
    numba = _import_numba()
    for kernel in _PENDING:
        kernel.dispatcher = numba.njit(**kernel.options)(kernel.py_func)
        _DISPATCHERS.append(kernel.dispatcher)
    _PENDING.clear()
    # A compiled kernel resolves the kernels it calls through its module's globals:
    # those must be the dispatchers now, and prange numba's own.
    for name, module in list(sys.modules.items()):
        if not name.startswith('fourwd_sim') or module is None:
            continue
        for key, value in list(vars(module).items()):
            if isinstance(value, LazyKernel) and value.dispatcher is not None:
                setattr(module, key, value.dispatcher)
            elif key == 'prange' and value is range:
                setattr(module, key, numba.prange)
    # A kernel that other kernels call is loaded on its own first, always: a compiled
    # caller's call resolves to the copy of the callee loaded first in the process, and
    # two copies can differ in the last bits. Without this, calling ``dynamics``
    # directly (an IMU sample, tyre_states, the observer) before the integrator's first
    # step changed the integrator's results (test_core_aot: the process-order test).
    for kernel, example in _PRELOAD:
        kernel.dispatcher(*example())


def preload(kernel: Any, example: Callable[[], tuple]) -> None:
    """Load ``kernel`` (called with ``example()``) before anything runs: see materialise."""
    if isinstance(kernel, LazyKernel):
        _PRELOAD.append((kernel, example))


def njit(*args: Any, **kwargs: Any) -> Callable[..., Any]:
    """Compile with numba (cached) when available, else return the function."""
    kwargs.setdefault('cache', True)
    # IEEE semantics for x/0 (inf/nan, caught by the finiteness checks)
    # instead of a ZeroDivisionError branch on every division.
    kwargs.setdefault('error_model', 'numpy')
    # Fast-math without 'nnan'/'ninf': NaN and inf keep their IEEE meaning, so
    # the finiteness checks still work; reassociation and FMA contraction
    # change results only in the last bits (still bit-reproducible here).
    kwargs.setdefault('fastmath', {'nsz', 'arcp', 'contract', 'afn', 'reassoc'})

    def wrap(func: Callable[..., Any]) -> Callable[..., Any]:
        if not JIT_ENABLED:
            return func
        if _numba is not None and not _PENDING:
            dispatcher = _numba.njit(**kwargs)(func)     # numba is loaded: compile as usual
            _DISPATCHERS.append(dispatcher)
            return dispatcher
        kernel = LazyKernel(func, kwargs)
        _PENDING.append(kernel)
        return kernel

    if args and callable(args[0]):
        return wrap(args[0])
    return wrap


#: numba's prange once a kernel ran (kernels see it through their module globals).
prange: Any = range


def compile_counts() -> tuple[int, int]:
    """Return (compiled, loaded from the cache): kernel signatures of this process so far."""
    compiled = loaded = 0
    for dispatcher in _DISPATCHERS:
        compiled += sum(dispatcher.stats.cache_misses.values())
        loaded += sum(dispatcher.stats.cache_hits.values())
    return compiled, loaded
