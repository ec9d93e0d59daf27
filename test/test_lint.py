"""Linters that can fail: ament_flake8 (with its plugins), ament_pep257, mypy on the core."""
from __future__ import annotations

import importlib
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent
PATHS = [str(ROOT / p) for p in ('fourwd_sim', 'test', 'benchmarks', 'setup.py')]


@pytest.mark.parametrize('plugin', ['flake8_quotes', 'flake8_import_order', 'flake8_docstrings',
                                    'flake8_builtins', 'flake8_comprehensions'])
def test_flake8_plugins_of_a_jazzy_install_are_present(plugin) -> None:
    importlib.import_module(plugin)


def test_ament_flake8() -> None:
    from ament_flake8.main import main_with_errors

    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors[:30])


def test_ament_pep257() -> None:
    from ament_pep257.main import main

    assert main(argv=PATHS) == 0, 'pep257 errors (see output)'


def test_mypy_core() -> None:
    res = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                          str(ROOT / 'setup.cfg'), str(ROOT / 'fourwd_sim' / 'core')],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
