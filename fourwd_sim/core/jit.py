"""
Optional numba compilation with one source of the physics.

Every kernel is written once in plain Python and decorated with :func:`njit`.
With numba installed it is compiled (and cached on disk); with
``NUMBA_DISABLE_JIT=1`` or without numba the very same Python runs, which is
the "pure path" the tests compare against.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, Callable


def _source_digest() -> str:
    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob('*.py')):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


# An installed (read-only) site-packages has no writable __pycache__, so the
# cache gets a home; and numba only invalidates a cached kernel when its *own*
# file changes, not a kernel it calls in another module, so the directory is
# keyed by a digest of all core sources: any change to the physics recompiles
# everything. NUMBA_CACHE_DIR set by the user wins.
CACHE_DIR = os.environ.get('NUMBA_CACHE_DIR') or os.path.join(
    os.path.expanduser('~'), '.cache', 'fourwd_sim', 'numba', _source_digest())
os.environ.setdefault('NUMBA_CACHE_DIR', CACHE_DIR)   # numba imported after this, children

_numba: Any
try:  # pragma: no cover - exercised by whichever path is installed
    import numba as _numba

    # numba reads NUMBA_CACHE_DIR once, when it is first imported: if something imported
    # it before us, the variable above came too late. Its cache locator reads the config
    # when a kernel is decorated, so setting it here works whoever imported numba first.
    _numba.config.CACHE_DIR = CACHE_DIR
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    _numba = None
    HAVE_NUMBA = False

JIT_ENABLED = HAVE_NUMBA and os.environ.get('NUMBA_DISABLE_JIT', '0') in ('', '0')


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
    if not HAVE_NUMBA:
        if args and callable(args[0]):
            return args[0]
        return lambda f: f
    return _numba.njit(*args, **kwargs)


prange: Any = _numba.prange if HAVE_NUMBA else range
