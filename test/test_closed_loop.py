"""
The one-process closed loop against the three nodes in lockstep: the same car, bit for bit.

Both play the same driver script on sim time; ``closed_loop`` hands the values over
directly, the three processes over DDS. Every odometry message must be equal.
"""
from __future__ import annotations

from fourwd_sim.messages import stamp_to_seconds
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
import pytest

pytestmark = pytest.mark.ros

SCRIPT = ('inputs:\n  - {t: 0.0, acceleration: 2.0}\n  - {t: 1.5, acceleration: 0.0}\n'
          '  - {t: 2.5, steering: 0.1}\n')
END_S = 5.0


def odometry_table(msgs) -> dict:
    out = {}
    for _, m in msgs:
        p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        out[stamp_to_seconds(m.header.stamp)] = (p.x, p.y, q.z, q.w, tw.linear.x, tw.linear.y,
                                                 tw.angular.z)
    return out


def run_closed_loop(ros, script) -> tuple[dict, dict]:
    odom = ros.collect(Odometry, 'odom')
    ref = ros.collect(TwistStamped, 'reference')
    ros.start('closed_loop', '-p', 'real_time_factor:=0.0', '-p', f'scenario:={script}',
              '-p', f'hold_s:={END_S - 2.5}', '-p', 'wait_for_observers:=1')
    assert ros.spin_until(lambda: ros.procs['closed_loop'].poll() is not None, 120), \
        ros.log('closed_loop')
    assert ros.procs['closed_loop'].returncode == 0, ros.log('closed_loop')
    assert ros.spin_until(lambda: odom and stamp_to_seconds(odom[-1][1].header.stamp)
                          >= END_S - 1e-9, 10)
    return odometry_table(odom), {stamp_to_seconds(m.header.stamp): m.twist.linear.x
                                  for _, m in ref}


def test_closed_loop_is_the_three_node_lockstep_loop_bit_for_bit(ros, tmp_path) -> None:
    from ros_harness import Harness

    script = tmp_path / 'drive.yaml'
    script.write_text(SCRIPT)
    one, one_ref = run_closed_loop(ros, script)
    three = Harness()
    try:
        odom = three.collect(Odometry, 'odom')
        three.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
                    '-p', f'end_time_s:={END_S}')
        for exe in ('reference_model', 'controller'):
            three.start(exe, '-p', 'use_sim_time:=true')
        assert three.spin_until(lambda: odom, 60)
        three.wait_for_publishers('odom')
        three.start('driver', '-p', 'use_sim_time:=true', '-p', f'scenario:={script}', '-p',
                    f'hold_s:={END_S - 2.5}', params=None)
        assert three.spin_until(lambda: three.procs['driver'].poll() is not None, 120)
        assert three.spin_until(lambda: stamp_to_seconds(odom[-1][1].header.stamp)
                                >= END_S - 1e-9, 30)
        separate = odometry_table(odom)
    finally:
        three.close()
    assert len(one) == int(END_S * 100) + 1
    assert sorted(one) == sorted(separate)
    assert one == separate                           # every field of every state
    last = one[max(one)]
    assert last[4] == pytest.approx(3.0, abs=0.05) and last[6] > 0.3   # it drove and turned
    assert max(one_ref.values()) == pytest.approx(3.0, abs=1e-9)


def test_closed_loop_runs_are_bit_identical(ros, tmp_path) -> None:
    from ros_harness import Harness

    script = tmp_path / 'drive.yaml'
    script.write_text(SCRIPT)
    first, _ = run_closed_loop(ros, script)
    again = Harness()
    try:
        second, _ = run_closed_loop(again, script)
    finally:
        again.close()
    assert first == second


def test_closed_loop_with_cars_runs_each_car_s_loop_as_the_one_car_loop(ros, tmp_path) -> None:
    from ros_harness import Harness
    from tf2_msgs.msg import TFMessage

    script = tmp_path / 'drive.yaml'
    script.write_text(SCRIPT)
    odom = {car: ros.collect(Odometry, f'{car}/odom') for car in ('car1', 'car2')}
    errors = ros.collect(TwistStamped, 'car2/reference')
    tf = ros.collect(TFMessage, '/tf')
    ros.start('closed_loop', '-p', 'real_time_factor:=0.0', '-p', f'scenario:={script}',
              '-p', f'hold_s:={END_S - 2.5}', '-p', 'wait_for_observers:=1',
              '-p', 'cars:=[car1, car2]', '-p', 'initial_poses:=[0.0, 0.0, 0.0, 0.0, 2.0, 0.0]')
    assert ros.spin_until(lambda: ros.procs['closed_loop'].poll() is not None, 120), \
        ros.log('closed_loop')
    assert ros.procs['closed_loop'].returncode == 0, ros.log('closed_loop')
    assert ros.spin_until(lambda: all(o and stamp_to_seconds(o[-1][1].header.stamp)
                                      >= END_S - 1e-9 for o in odom.values()), 10)
    tables = {car: odometry_table(o) for car, o in odom.items()}
    solo = Harness()
    try:
        alone, _ = run_closed_loop(solo, script)
    finally:
        solo.close()
    assert len(tables['car1']) == len(alone) == int(END_S * 100) + 1
    for t, row in alone.items():
        assert tables['car1'][t] == row                              # bit for bit
        twin = tables['car2'][t]
        assert twin[4:] == row[4:] and twin[1] == pytest.approx(row[1] + 2.0, abs=1e-9)
    assert errors and odom['car2'][-1][1].header.frame_id == 'car2/odom'
    frames = {tr.child_frame_id for _, m in tf for tr in m.transforms}
    assert frames == {'car1/base_link', 'car2/base_link'}
