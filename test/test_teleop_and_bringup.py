"""Teleop's key bindings and the stack of one car (fourwd-sim up, the launch file), free of ROS."""
from __future__ import annotations

from fourwd_sim.bringup import check_namespace, stack
from fourwd_sim.errors import FourWDError
from fourwd_sim.nodes.teleop_keys import apply_key, split_keys, TeleopCommand, TeleopLimits
import pytest


# -- teleop and bring-up -------------------------------------------------------------------
def test_teleop_keys_step_and_clamp_the_command() -> None:
    lim = TeleopLimits(speed_step=0.5, steering_step=0.1, max_speed=1.0, max_steering=0.15)
    cmd = TeleopCommand()
    for key in split_keys('www\x1b[D\x1b[Dx'):
        cmd = apply_key(cmd, key, lim)
    assert cmd == TeleopCommand(1.0, 0.15)              # clamped; unknown 'x' ignored
    assert apply_key(cmd, 's', lim).speed_m_s == 0.5
    assert apply_key(cmd, ' ', lim) == TeleopCommand()
    assert apply_key(cmd, 'S', lim).speed_m_s == 0.5     # caps lock
    assert apply_key(cmd, 'q', lim) is None


def test_namespaces_and_the_stack() -> None:
    assert check_namespace('car1') == '/car1' and check_namespace('/a/b/') == '/a/b'
    assert check_namespace('') == ''
    with pytest.raises(FourWDError, match="'1car' is not a ROS namespace"):
        check_namespace('1car')
    names = [n.executable for n in stack(True, record='')]
    assert names == ['simulator', 'reference_model', 'controller', 'state_publisher',
                     'recorder']
    args = stack(True)[0].ros_args('p.yaml', '/car1')
    assert args == ['--params-file', 'p.yaml', '-r', '__ns:=/car1', '-p', 'publish_clock:=true']
