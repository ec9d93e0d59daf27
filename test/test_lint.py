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
    # in a process of its own: flake8 forks a pool of workers, and a fork of this test
    # process (numba, DDS and pyarrow threads by now) segfaulted in the child
    code = ('import sys\nfrom ament_flake8.main import main_with_errors\n'
            'rc, errors = main_with_errors(argv=sys.argv[1:])\n'
            "print('\\n'.join(errors[:30]))\nsys.exit(rc)")
    res = subprocess.run([sys.executable, '-c', code, *PATHS], capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_ament_pep257() -> None:
    from ament_pep257.main import main

    assert main(argv=PATHS) == 0, 'pep257 errors (see output)'


def test_mypy_core() -> None:
    res = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                          str(ROOT / 'setup.cfg'), str(ROOT / 'fourwd_sim' / 'core'),
                          str(ROOT / 'fourwd_sim' / 'params')],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_package_xml_lists_every_ros_package_the_code_imports() -> None:
    """`rosdep install` installs from package.xml: an import missing there fails on a robot."""
    import ast
    import xml.etree.ElementTree as ET

    declared = {e.text for e in ET.parse(ROOT / 'package.xml').getroot()
                if e.tag in ('depend', 'exec_depend')}
    ros = set()
    for path in (ROOT / 'fourwd_sim').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and node.module
                     and node.level == 0 else [])
            for name in names:
                top = name.split('.')[0]
                if top.endswith(('_msgs', '_srvs', '_interfaces')) or top in (
                        'rclpy', 'ament_index_python'):
                    ros.add(top)
    assert ros, 'no ROS import found: the scan is broken'
    assert ros <= declared, sorted(ros - declared)
