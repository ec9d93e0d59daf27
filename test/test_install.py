"""Both install paths: colcon (the `ros2 run` layout) and a plain `pip install .`."""
from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from nav_msgs.msg import Odometry
import pytest
from ros_harness import Harness

pytestmark = [pytest.mark.install, pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', 'demo_output',
                                '__pycache__', '*.egg-info', '.pytest_cache', '.mypy_cache')
PYVER = f'python{sys.version_info.major}.{sys.version_info.minor}'


@pytest.fixture(scope='module')
def colcon_ws(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(ROOT, ws / 'src' / 'fourwd_sim', ignore=IGNORE)
    colcon = Path(sys.executable).parent / 'colcon'
    res = subprocess.run([str(colcon), 'build'], cwd=ws, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return ws


def sourced_env(ws: Path) -> dict[str, str]:
    """Return the environment `source install/setup.bash` sets for this package."""
    prefix = ws / 'install' / 'fourwd_sim'
    env = dict(os.environ)
    ament = [str(prefix)] + [p for p in [env.get('AMENT_PREFIX_PATH')] if p]
    pypath = [str(prefix / 'lib' / PYVER / 'site-packages')]
    pypath += [p for p in [env.get('PYTHONPATH')] if p]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(ament)
    env['PYTHONPATH'] = os.pathsep.join(pypath)
    return env


def test_colcon_install_layout_and_config_by_installed_path(colcon_ws) -> None:
    prefix = colcon_ws / 'install' / 'fourwd_sim'
    lib = prefix / 'lib' / 'fourwd_sim'
    for exe in ('simulator', 'reference_model', 'controller', 'recorder', 'driver', 'fourwd-sim'):
        assert os.access(lib / exe, os.X_OK), exe
    share = prefix / 'share' / 'fourwd_sim'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'model_car.yaml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'fourwd_sim').is_file()
    out = subprocess.run([str(lib / 'fourwd-sim'), 'info'], env=sourced_env(colcon_ws),
                         capture_output=True, text=True, timeout=120, check=True).stdout
    info = json.loads(out)
    assert info['default_params'] == str(share / 'config' / 'model_car.yaml')
    assert info['package'].startswith(str(prefix))


@pytest.mark.ros
def test_colcon_installed_simulator_runs_like_ros2_run(colcon_ws) -> None:
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        prefix = colcon_ws / 'install' / 'fourwd_sim'
        params = prefix / 'share' / 'fourwd_sim' / 'config' / 'model_car.yaml'
        env = sourced_env(colcon_ws) | {'ROS_DOMAIN_ID': str(h.domain_id)}
        proc = subprocess.Popen([str(prefix / 'lib' / 'fourwd_sim' / 'simulator'), '--ros-args',
                                 '--params-file', str(params)], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            assert h.spin_until(lambda: len(odom) > 20, 60), 'no odometry from installed node'
        finally:
            proc.terminate()
            out, _ = proc.communicate(timeout=20)
        assert 'simulating 1 car(s) at 1000 Hz' in out
    finally:
        h.close()


def test_pip_install_into_a_fresh_venv(tmp_path) -> None:
    """`pip install .` (not editable) into a new venv; dependencies come from ours (offline)."""
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', str(venv)], check=True, timeout=120)
    site = venv / 'lib' / PYVER / 'site-packages'
    ours = [p for p in sys.path if p.endswith('site-packages')]
    # make our installed dependencies (numpy, rclpy wheels, ...) visible, not fourwd_sim
    (site / 'deps.pth').write_text('\n'.join(ours) + '\n')
    src = tmp_path / 'src'
    shutil.copytree(ROOT, src, ignore=IGNORE)
    py = venv / 'bin' / 'python'
    # what `pip install .` does, offline: build the wheel, install it (no network here)
    res = subprocess.run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '--no-index',
                          '--no-build-isolation', '-w', str(tmp_path / 'dist'), str(src)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    wheel = next((tmp_path / 'dist').glob('fourwd_sim-*.whl'))
    res = subprocess.run([str(py), '-m', 'pip', 'install', '--no-deps', '--no-index', str(wheel)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    shutil.rmtree(src)   # the installed copy must not need the source tree
    env = {k: v for k, v in os.environ.items() if k not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')}
    info = json.loads(subprocess.run([str(venv / 'bin' / 'fourwd-sim'), 'info'], env=env,
                                     capture_output=True, text=True, check=True,
                                     timeout=120).stdout)
    assert info['package'] == str(site / 'fourwd_sim')
    assert Path(info['default_params']).is_file()
    assert info['default_params'].startswith(str(venv))
    for exe in ('simulator', 'reference_model', 'controller', 'recorder'):
        assert os.access(venv / 'bin' / exe, os.X_OK), exe
    scen = tmp_path / 's.yaml'
    scen.write_text('duration: 1.0\ninitial_speed: 2.0\noutput_rate: 10\n')
    subprocess.run([str(venv / 'bin' / 'fourwd-sim'), 'simulate', '--scenario', str(scen),
                    '--out', str(tmp_path / 'o.csv')], env=env, check=True, timeout=300)
    assert (tmp_path / 'o.csv').read_text().startswith('t,x,y,yaw,v,beta')
