"""Parameter files, validation and Table 2."""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from fourwd_sim.errors import ParameterError
from fourwd_sim.params.files import load_params, read_params_file
from fourwd_sim.params.flat_keys import from_flat, to_flat
from fourwd_sim.params.surfaces import SURFACES
from numpy.testing import assert_allclose
import pytest


def test_core_import_loads_no_rclpy() -> None:
    code = ('import sys; import fourwd_sim.core, fourwd_sim.core.solver.integrator, '
            'fourwd_sim.core.control.reference, fourwd_sim.core.loop.scenario, '
            'fourwd_sim.core.model.vehicle; '
            'import fourwd_sim.cli; '
            "bad = [m for m in sys.modules if m.startswith(('rclpy', 'rosidl', 'std_msgs'))]; "
            'print(bad); sys.exit(1 if bad else 0)')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_default_car_values(car) -> None:
    v = car.vehicle
    assert (v.mass, v.yaw_inertia, v.cog_to_front_axle, v.cog_to_rear_axle) == (
        3.5, 0.047, 0.16, 0.17)
    assert (v.track_width, v.wheel_radius, v.wheel_inertia) == (0.24, 0.05, 1e-4)
    # static loads m g l_r / 2L and m g l_f / 2L add up to the weight
    assert_allclose(2 * car.front_wheel_load + 2 * car.rear_wheel_load, 3.5 * 9.81)
    assert_allclose(car.front_wheel_load, 3.5 * 9.81 * 0.17 / 0.66)
    assert_allclose(car.front_static_radius, 0.05 - car.front_wheel_load / 2e4)  # Eq. 2.12
    assert car.tyre.surface == 'dry_asphalt'


def test_table2_uses_burckhardts_published_values() -> None:
    assert SURFACES['dry_concrete'].c3 == 0.5373   # printed .05373
    assert SURFACES['snow'].c1 == 0.1946           # printed 0.11946
    assert len(SURFACES) == 7
    for t in SURFACES.values():
        assert t.mu(1.0) > 0.0, t.surface            # full sliding keeps friction
        assert 0.0 < t.peak_slip <= 1.0
    assert_allclose(SURFACES['dry_asphalt'].peak_mu, 1.1695, rtol=1e-3)


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / 'p.yaml'
    p.write_text(body)
    return p


BASE = """/**:
  ros__parameters:
    vehicle:
      mass: {mass}
      yaw_inertia: 0.047
      cog_to_front_axle: {lf}
      cog_to_rear_axle: {lr}
      track_width: 0.24
      wheel_radius: 0.05
      tyre_vertical_stiffness: 20000.0
      wheel_inertia: 0.0001
    tyre:
      surface: {surface}
"""


@pytest.mark.parametrize('kw, match', [
    ({'mass': -1.0}, r'vehicle\.mass: must be >= 0\.5, got -1\.0'),
    ({'mass': '.nan'}, r'vehicle\.mass: must be finite'),
    ({'mass': '"heavy"'}, r'vehicle\.mass: must be a number'),
    ({'lf': 0.02, 'lr': 0.02},
     r'cog_to_front_axle \+ vehicle\.cog_to_rear_axle: must be >= 0\.05'),
    ({'lf': -0.1}, r'vehicle\.cog_to_front_axle: must be >= 0'),
    ({'surface': 'lava'}, r"tyre\.surface: unknown value 'lava'; known: dry_asphalt"),
])
def test_bad_parameter_files_are_rejected_naming_the_key(tmp_path, kw, match) -> None:
    args = {'mass': 3.5, 'lf': 0.16, 'lr': 0.17, 'surface': 'dry_asphalt'} | kw
    with pytest.raises(ParameterError, match=match):
        load_params(_write(tmp_path, BASE.format(**args)))


def test_unknown_and_missing_keys(tmp_path, car) -> None:
    body = BASE.format(mass=3.5, lf=0.16, lr=0.17, surface='ice') + '      c9: 1.0\n'
    with pytest.raises(ParameterError, match=r"tyre\.c9: unknown parameter \(did you mean 'tyre"):
        load_params(_write(tmp_path, body))
    # an absent key is the schema's default: the default car's value
    body = BASE.format(mass=3.5, lf=0.16, lr=0.17, surface='ice').replace(
        '      wheel_inertia: 0.0001\n', '').replace('      mass: 3.5\n', '')
    p = load_params(_write(tmp_path, body))
    assert (p.vehicle.wheel_inertia, p.vehicle.mass) == (car.vehicle.wheel_inertia, 3.5)
    with pytest.raises(ParameterError, match="no '/\\*\\*' or 'simulator' section"):
        load_params(_write(tmp_path, 'sim:\n  ros__parameters: {}\n'))
    with pytest.raises(ParameterError, match='cannot read'):
        load_params(tmp_path / 'absent.yaml')


def test_explicit_friction_coefficients_and_round_trip(car) -> None:
    flat = to_flat(car)
    flat.pop('tyre.surface')
    flat['tyre.c1'], flat['tyre.c2'], flat['tyre.c3'] = 1.0, 20.0, 0.3
    p = from_flat(flat)
    assert (p.tyre.c1, p.tyre.c2, p.tyre.c3) == (1.0, 20.0, 0.3)
    assert_allclose(p.tyre.initial_slope, 19.7)
    del flat['tyre.c3']
    with pytest.raises(ParameterError, match=r'tyre\.c3: missing'):
        from_flat(flat)
    assert from_flat(to_flat(car)) == car


def test_cornering_stiffness_defaults_and_overrides(car) -> None:
    c = car.tyre.c1 * car.tyre.c2 - car.tyre.c3
    assert_allclose(car.front_axle_cornering_stiffness, 2 * c * car.front_wheel_load)
    assert_allclose(car.rear_axle_cornering_stiffness, 2 * c * car.rear_wheel_load)
    flat = to_flat(car) | {'reference.front_axle_cornering_stiffness': 100.0}
    assert from_flat(flat).front_axle_cornering_stiffness == 100.0
    with pytest.raises(ParameterError, match='reference.rear_axle_cornering_stiffness'):
        from_flat(to_flat(car) | {'reference.rear_axle_cornering_stiffness': -5.0})


def test_node_sections_override_wildcard(tmp_path) -> None:
    body = BASE.format(mass=3.5, lf=0.16, lr=0.17, surface='ice') + (
        'simulator:\n  ros__parameters:\n    vehicle:\n      mass: 4.0\n')
    p = _write(tmp_path, body)
    assert read_params_file(p, 'reference_model')['vehicle.mass'] == 3.5
    assert read_params_file(p, 'simulator')['vehicle.mass'] == 4.0
    assert load_params(p).vehicle.mass == 4.0       # the CLI stands for the simulator
