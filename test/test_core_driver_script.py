"""Driver scripts (the driver node's scenario file), free of ROS: held fields, refused values."""
from __future__ import annotations

from fourwd_sim.core.loop.driver_script import load_driver_script, parse_driver_script
from fourwd_sim.errors import InputError
import pytest


# -- driver scripts ----------------------------------------------------------------------
def test_a_driver_script_holds_each_field_until_it_changes(tmp_path) -> None:
    f = tmp_path / 'd.yaml'
    f.write_text('inputs:\n  - {t: 0.0, acceleration: 1.5}\n  - {t: 2.0, acceleration: 0}\n'
                 '  - {t: 4.0, steering: 0.1}\n')
    d = load_driver_script(f)
    assert d.at(-1.0) == (0.0, 0.0) and d.at(0.0) == (0.0, 1.5) and d.at(1.99) == (0.0, 1.5)
    assert d.at(2.0) == (0.0, 0.0) and d.at(9.0) == (0.1, 0.0) and d.end_s == 4.0


@pytest.mark.parametrize('doc, needle', [
    ({'inputs': []}, 'non-empty list'),
    ({'inputs': [{'t': 0}], 'speed': 1}, 'the one key inputs'),
    ({'inputs': [{'t': 1.0}, {'t': 0.5}]}, r'inputs\[1\]\.t: times must be'),
    ({'inputs': [{'t': 0, 'steering': 3.0}]}, 'beyond \\+-pi/2'),
    ({'inputs': [{'t': 0, 'acceleration': float('nan')}]}, 'finite'),
    ({'inputs': [{'t': 0, 'brake': 1}]}, "unknown key 'brake'"),
    ({'inputs': [{'steering': 0.1}]}, r'inputs\[0\]\.t: missing'),
])
def test_a_bad_driver_script_is_refused_naming_the_value(doc, needle) -> None:
    with pytest.raises(InputError, match=needle):
        parse_driver_script(doc)
