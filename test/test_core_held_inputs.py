"""One rule for held inputs: scenarios and driver scripts parse their tables alike (no ROS)."""
from __future__ import annotations

from fourwd_sim.core.loop.driver_script import parse_driver_script
from fourwd_sim.core.loop.scenario import parse_scenario
from fourwd_sim.errors import InputError
import numpy as np
import pytest
import yaml

README_SCRIPT = """
inputs:
  - {t: 0.0, steering: 0.0, acceleration: 1.5}    # s, rad, m/s^2
  - {t: 2.0, acceleration: 0.0}                    # steering holds 0.0
  - {t: 4.0, steering: 0.1}
"""


def _held_steering(times, values, t) -> float:
    i = np.searchsorted(times, t + 1e-9, side='right') - 1
    return 0.0 if i < 0 else float(values[i])


def test_the_readmes_driver_script_and_a_scenario_hold_the_same_steering() -> None:
    script = parse_driver_script(yaml.safe_load(README_SCRIPT))
    rows = [{k: v for k, v in row.items() if k in ('t', 'steering')}
            for row in yaml.safe_load(README_SCRIPT)['inputs']]
    scenario = parse_scenario({'duration': 6.0, 'inputs': rows})
    for t in np.arange(-0.5, 6.0, 0.25):
        assert script.at(t)[0] == _held_steering(scenario.times, scenario.inputs[:, 0], t), t
    # the row at t = 2 has no steering: held, in both (a scenario used to set it to 0)
    assert scenario.inputs[1, 0] == 0.0 and scenario.inputs[2, 0] == 0.1


def test_a_field_left_out_holds_its_last_value_in_a_scenario() -> None:
    sc = parse_scenario({'duration': 3.0, 'inputs': [
        {'t': 0.0, 'steering': 0.2, 'torques': [0.1, 0.2, 0.3, 0.4]},
        {'t': 1.0, 'steering': -0.1},
        {'t': 2.0, 'torques': [0.0] * 4}]})
    np.testing.assert_array_equal(sc.inputs, [[0.2, 0.1, 0.2, 0.3, 0.4],
                                              [-0.1, 0.1, 0.2, 0.3, 0.4],
                                              [-0.1, 0.0, 0.0, 0.0, 0.0]])
    first = parse_scenario({'duration': 1.0, 'inputs': [{'t': 0.5, 'steering': 0.1}]})
    np.testing.assert_array_equal(first.inputs, [[0.1, 0.0, 0.0, 0.0, 0.0]])   # 0 before


@pytest.mark.parametrize('rows, needle', [
    ([{'steering': 0.1}], r'inputs\[0\]\.t: missing'),
    ([{'t': 1.0}, {'t': 0.5}], r'inputs\[1\]\.t: times must be in \[0, 1e\+06\] s'),
    ([{'t': 2e6}], r'inputs\[0\]\.t: times must be in \[0, 1e\+06\] s'),
    ([{'t': 0.0, 'steering': 3.0}], r'inputs\[0\]\.steering: 3\.0 rad is beyond \+-pi/2'),
    ([{'t': 0.0, 'steering': 'left'}], r'inputs\[0\]\.steering: must be a finite number'),
    ([{'t': 0.0, 'steering': float('nan')}], r'inputs\[0\]\.steering: must be a finite'),
    ([{'t': 0.0, 'brake': 1}], r"inputs\[0\]: unknown key 'brake' \(known: t, steering, "),
    (['fast'], r'inputs\[0\]: expected a mapping \{t, steering, '),
])
def test_both_tables_refuse_the_same_rows_with_the_same_message(rows, needle) -> None:
    with pytest.raises(InputError, match=needle):
        parse_scenario({'duration': 1.0, 'inputs': rows})
    with pytest.raises(InputError, match=needle):
        parse_driver_script({'inputs': rows})


@pytest.mark.parametrize('row, needle', [
    ({'t': 0.0, 'torques': [1, 2]}, r'torques: expected 4 values \[fl, fr, rl, rr\], got 2'),
    ({'t': 0.0, 'torques': [0, 0, 0, 5e3]}, r'torques\[3\]: 5000\.0 N m is absurd'),
    ({'t': 0.0, 'torques': [0, 0, float('inf'), 0]}, r'torques\[2\]: must be a finite'),
])
def test_a_scenarios_torques_are_refused_where_the_node_refuses_them(row, needle) -> None:
    with pytest.raises(InputError, match=needle):
        parse_scenario({'duration': 1.0, 'inputs': [row]})


def test_a_driver_scripts_acceleration_is_bounded() -> None:
    with pytest.raises(InputError, match=r'acceleration: 2000\.0 m/s\^2 is beyond \+-1000'):
        parse_driver_script({'inputs': [{'t': 0.0, 'acceleration': 2e3}]})
