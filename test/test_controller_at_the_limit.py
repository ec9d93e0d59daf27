"""
The controller on the realistic car at the limit: on its sensors as on the truth.

A sine-steer lane change at 4 m/s up to 0.8 of the road's grip, offline (the loop the
nodes run, bit for bit) and one case through the nodes; a real loss of grip is still
caught.
"""
from __future__ import annotations

from dataclasses import replace
import math

from fourwd_sim.analysis.acceptance import metric_surface_jump
from fourwd_sim.core.loop.manoeuvres import lane_change, run
from fourwd_sim.params.controller_gains import ControllerConfig
from fourwd_sim.params.files import load_params, load_sensors
from fourwd_sim.params.surfaces import surface
import numpy as np
import pytest

FRACTIONS = (0.4, 0.5, 0.6, 0.7, 0.8)


@pytest.fixture(scope='module')
def realistic(config_dir):
    path = config_dir / 'model_car_realistic.yaml'
    return load_params(path), load_sensors(path)


@pytest.mark.parametrize('road', ['dry_asphalt', 'wet_asphalt', 'snow'])
def test_a_lane_change_on_sensors_ends_where_the_one_on_the_truth_does(realistic, road) -> None:
    # the friction-deficit detector read a_y from differences of the observer's estimate
    # and took the reference's own reversal for a loss of grip: at 0.7 of dry grip the car
    # turned -190 deg under the stabiliser, at 0.5 it ended 27 deg and 5.8 m off
    params, sensors = realistic
    p = replace(params, tyre=surface(road))
    for f in FRACTIONS:
        man = lane_change(p, f)
        truth, sensed = run(p, man), run(p, man, sensors=sensors)
        heading = math.degrees(sensed.yaw[-1] - truth.yaw[-1])
        lateral = sensed.y[-1] - truth.y[-1]
        assert abs(heading) < 2.0 and abs(lateral) < 0.3, (road, f, heading, lateral)
        assert abs(math.degrees(truth.yaw[-1])) < 2.0        # the lane change itself: straight on
        assert np.ptp(truth.y) > 0.1                          # ... after moving over


def test_on_sensors_a_real_loss_of_grip_is_still_caught(realistic) -> None:
    params, sensors = realistic
    limit = math.degrees(ControllerConfig().max_side_slip)
    for feed in (None, sensors):
        m = metric_surface_jump(params, 'closed', sensors=feed)
        assert m['beta_max_deg'] < limit, (feed is not None, m['beta_max_deg'])
        assert abs(m['heading_change_deg']) < 150.0           # it did not spin


@pytest.mark.ros
def test_the_lane_change_through_the_nodes_on_sensors(realistic, config_dir, tmp_path) -> None:
    """The three nodes in lockstep on the IMU and encoders, at 0.7 of dry grip."""
    from fourwd_sim.core.loop.driver_script import parse_driver_script
    from fourwd_sim.core.loop.figure1 import run_script
    from fourwd_sim.core.model.vehicle import Y, YAW
    from fourwd_sim.messages import stamp_to_seconds, yaw_of
    from nav_msgs.msg import Odometry
    from ros_harness import Harness
    import yaml

    params, sensors = realistic
    man = lane_change(params, 0.7)
    rows = [{'t': round(0.01 * k, 2), 'steering': man.steering(0.01 * k), 'acceleration': 0.0}
            for k in range(451)]
    drive = tmp_path / 'lane_change.yaml'
    drive.write_text(yaml.safe_dump({'inputs': rows}))
    script = parse_driver_script(yaml.safe_load(drive.read_text()))
    truth = run_script(params, script, 4.5, initial_speed_m_s=4.0)
    sensed = run_script(params, script, 4.5, initial_speed_m_s=4.0, sensors=sensors)
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        path = config_dir / 'model_car_realistic.yaml'
        fast = ('-p', 'initial_speed:=4.0')
        h.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
                '-p', 'end_time_s:=4.5', *fast, params=path)
        for exe in ('reference_model', 'controller'):
            h.start(exe, '-p', 'use_sim_time:=true', *fast, params=path)
        assert h.spin_until(lambda: odom, 60), h.log('simulator')
        h.start('driver', '-p', 'use_sim_time:=true', '-p', f'scenario:={drive}', '-p',
                'hold_s:=0.0', params=None)
        done = lambda: odom and stamp_to_seconds(odom[-1][1].header.stamp) >= 4.5 - 1e-9  # noqa
        assert h.spin_until(done, 120), h.log('simulator')
    finally:
        h.close()
    last = odom[-1][1]
    # the nodes are the offline loop on sensors, bit for bit ...
    assert last.pose.pose.position.y == sensed[-1, Y]
    # ... which ends where the car on the truth does
    assert abs(math.degrees(yaw_of(last.pose.pose.orientation) - truth[-1, YAW])) < 2.0
    assert abs(last.pose.pose.position.y - truth[-1, Y]) < 0.3
