#!/usr/bin/env python3
"""Build the interface packages fourwd_sim needs that PyPI has no wheel of.

``tf2_msgs`` and ``ackermann_msgs`` come from apt on a ROS 2 Jazzy install. In a plain venv
with the Jazzy wheels (requirements-ros.txt) they are built here from the definitions in
``fourwd_sim/interfaces/`` with the wheels' own rosidl generators and installed into the venv prefix,
so nothing has to be set in the environment at run time. Run with the venv's interpreter;
does nothing when a ROS distro is sourced or when the installed build is up to date.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig
import tempfile

ROOT = Path(__file__).resolve().parent.parent
INTERFACES = ROOT / 'fourwd_sim' / 'interfaces'
PACKAGES = ('tf2_msgs', 'ackermann_msgs')
# The wheels were built in a manylinux container: their exported CMake files name that
# container's Python and numpy include directories, which CMake refuses when they are missing.
BUILD_PYTHON_INCLUDE = '/opt/python/cp311-cp311/include/python3.11'
BUILD_NUMPY_INCLUDE = '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include'


def source_digest(package: str) -> str:
    """Hash every file of one interface package: a changed definition is rebuilt."""
    h = hashlib.sha256()
    for path in sorted((INTERFACES / package).rglob('*')):
        if path.is_file():
            h.update(path.relative_to(INTERFACES).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def stamp_path(prefix: Path, package: str) -> Path:
    return prefix / 'share' / package / 'fourwd_sim_build.sha256'


def retarget_include_paths(prefix: Path) -> int:
    """Point the wheels' hard-coded include directories at this interpreter's; return the count."""
    import numpy
    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    changed = 0
    for path in (prefix / 'share').glob('*/cmake/*.cmake'):
        text = path.read_text()
        if BUILD_PYTHON_INCLUDE not in text and BUILD_NUMPY_INCLUDE not in text:
            continue
        text = text.replace(BUILD_NUMPY_INCLUDE, numpy_include)
        text = text.replace(BUILD_PYTHON_INCLUDE, python_include)
        path.write_text(text)
        changed += 1
    return changed


def build(prefix: Path, package: str, work: Path) -> None:
    """Configure, build and install one interface package into ``prefix``."""
    build_dir = work / package
    env = dict(os.environ)
    env['PATH'] = f'{prefix / "bin"}{os.pathsep}{env.get("PATH", "")}'
    common = dict(check=True, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                  text=True)
    steps = (
        ['cmake', '-S', str(INTERFACES / package), '-B', str(build_dir),
         f'-DCMAKE_INSTALL_PREFIX={prefix}', f'-DCMAKE_PREFIX_PATH={prefix}',
         f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF',
         '-DCMAKE_BUILD_TYPE=Release'],
        ['cmake', '--build', str(build_dir), '--parallel', str(os.cpu_count() or 1)],
        ['cmake', '--install', str(build_dir)],
    )
    for cmd in steps:
        try:
            subprocess.run(cmd, **common)
        except subprocess.CalledProcessError as exc:
            sys.stderr.write(exc.stdout[-6000:])
            raise SystemExit(f'error: building {package} failed at: {" ".join(cmd[:2])}')
    stamp_path(prefix, package).write_text(source_digest(package) + '\n')


def main() -> int:
    if os.environ.get('ROS_DISTRO'):
        print(f'build_interfaces: ROS {os.environ["ROS_DISTRO"]} is sourced; its '
              f'{", ".join(PACKAGES)} are used')
        return 0
    if shutil.which('cmake') is None:
        raise SystemExit('error: cmake is needed to build ' + ', '.join(PACKAGES))
    prefix = Path(sys.prefix)
    todo = [p for p in PACKAGES if not stamp_path(prefix, p).is_file()
            or stamp_path(prefix, p).read_text().strip() != source_digest(p)]
    if not todo:
        print('build_interfaces: up to date')
        return 0
    print(f'build_interfaces: retargeted {retarget_include_paths(prefix)} CMake files')
    with tempfile.TemporaryDirectory(prefix='fourwd_interfaces_') as work:
        for package in todo:
            build(prefix, package, Path(work))
            print(f'build_interfaces: built and installed {package} into {prefix}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
