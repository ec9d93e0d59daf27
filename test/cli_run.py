"""
Run ``fourwd-sim`` in this process through :func:`fourwd_sim.cli.main` (or as a process).

A refusal ("one line, exit 2") or a small command costs a Python start and the package's
imports as a process; in this process it costs the command. Each command still has
tests through its entry point (``process=True``, or the installed console script).
"""
from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path
import subprocess
import sys
from typing import Any
import warnings


def _show_on_stderr(message: Any, category: Any, filename: str, lineno: int,
                    file: Any = None, line: str | None = None) -> None:
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def run_cli(*args: Any, process: bool = False, timeout: float = 300.0,
            cwd: str | Path | None = None, env: dict[str, str] | None = None
            ) -> subprocess.CompletedProcess:
    """
    Run ``fourwd-sim ARGS``; return what a process would (exit code, stdout, stderr).

    In this process unless ``process`` (or ``env``, which only a process can take).
    """
    argv = [str(a) for a in args]
    if process or env is not None:
        return subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', *argv],
                              capture_output=True, text=True, timeout=timeout, cwd=cwd,
                              env=None if env is None else dict(os.environ, **env))
    from fourwd_sim import cli

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        # warnings as a process shows them (printed to stderr once), not pytest's errors
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                warnings.catch_warnings():
            warnings.resetwarnings()
            warnings.simplefilter('default')
            warnings.showwarning = _show_on_stderr
            try:
                code = cli.main(argv)
            except SystemExit as exc:       # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None
                                                                   else 1)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(['fourwd-sim', *argv], code, out.getvalue(),
                                       err.getvalue())
