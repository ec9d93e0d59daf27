"""Three nodes in closed loop over DDS: tracking, faults, sim time."""
from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ros_harness import Harness

from fourwd_sim.nodes.messages import stamp_to_seconds


@pytest.fixture
def ros():
    h = Harness()
    yield h
    h.close()


def speed(m: Odometry) -> float:
    return math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)


def test_loop_tracks_and_survives_killing_controller_and_reference(ros) -> None:
    odom = ros.collect(Odometry, "odom")
    joints = ros.collect(JointState, "joint_states")
    ref = ros.collect(TwistStamped, "reference")
    err = ros.collect(Vector3Stamped, "tracking_error")
    for exe in ("simulator", "reference_model", "controller"):
        ros.start(exe)
    accel = ros.publisher(Float64, "driver/acceleration")
    steer = ros.publisher(Float64, "driver/steering")
    ros.wait_for_subscribers(accel, 2)
    ros.wait_for_subscribers(steer, 2)
    assert ros.spin_until(lambda: odom and ref and err, 30)

    def drive(a: float, s: float, seconds: float) -> None:
        end_n = seconds * 50
        k = 0
        while k < end_n:
            accel.publish(Float64(data=a))
            steer.publish(Float64(data=s))
            ros.spin_for(0.02)
            k += 1

    drive(2.0, 0.0, 1.0)
    drive(0.0, 0.0, 1.0)
    v = speed(odom[-1][1])
    v_r = math.hypot(ref[-1][1].twist.linear.x, ref[-1][1].twist.linear.y)
    assert v == pytest.approx(v_r, abs=0.1) and v > 1.5
    assert abs(err[-1][1].vector.x) < 0.1

    # kill the controller: the simulator keeps publishing, torque times out, it coasts
    ros.stop("controller", signal.SIGKILL)
    n = len(odom)
    drive(0.0, 0.0, 1.5)
    assert len(odom) - n > 100
    np.testing.assert_allclose(joints[-1][1].effort[:4], 0.0)
    # the last torque holds until command_timeout_s (0.5 s), then it coasts down
    vs = [speed(m) for _, m in odom[n + 60:]]
    assert vs[-1] < vs[0] and np.all(np.diff(vs) <= 1e-9)

    # restart it: tracking resumes
    ros.start("controller", key="controller2")
    n_err = len(err)
    assert ros.spin_until(lambda: len(err) > n_err + 20, 30,
                          every=lambda: (accel.publish(Float64(data=0.0)),
                                         steer.publish(Float64(data=0.0))))
    drive(0.0, 0.0, 2.0)
    assert abs(err[-1][1].vector.x) < 0.1

    # kill the reference model: the controller holds a safe command (no torque)
    ros.stop("reference_model", signal.SIGKILL)
    drive(0.0, 0.0, 1.0)
    np.testing.assert_allclose(joints[-1][1].effort[:4], 0.0)
    assert ros.procs["simulator"].poll() is None
    assert ros.procs["controller2"].poll() is None


def test_sim_time_three_node_loop(ros) -> None:
    """/clock from the simulator; the others on use_sim_time; the car follows r_r."""
    odom = ros.collect(Odometry, "odom")
    clock = ros.collect(Clock, "/clock")
    ref = ros.collect(TwistStamped, "reference")
    ros.start("simulator", "-p", "publish_clock:=true", "-p", "real_time_factor:=0.0",
              "-p", "lockstep_timeout_s:=0.05")
    ros.start("reference_model", "-p", "use_sim_time:=true")
    ros.start("controller", "-p", "use_sim_time:=true")
    accel = ros.publisher(Float64, "driver/acceleration")
    steer = ros.publisher(Float64, "driver/steering")
    ros.wait_for_subscribers(accel, 2)
    ros.wait_for_subscribers(steer, 2)
    assert ros.spin_until(lambda: clock and odom and ref, 30)

    def sim_now() -> float:
        return stamp_to_seconds(clock[-1][1].clock)

    t_start = sim_now()       # the simulator ran (slowly) while we connected

    def feed() -> None:
        t = sim_now() - t_start
        accel.publish(Float64(data=2.0 if t < 1.5 else 0.0))
        steer.publish(Float64(data=0.1 if t > 3.0 else 0.0))

    wall0 = time.monotonic()
    assert ros.spin_until(lambda: sim_now() - t_start > 8.0, 120, every=feed)
    print(f"sim-time loop: 8 s simulated in {time.monotonic() - wall0:.2f} s wall")
    # stamps follow /clock, 10 ms apart
    st = np.array([stamp_to_seconds(m.header.stamp) for _, m in odom[-100:]])
    np.testing.assert_allclose(np.diff(st), 0.01, atol=1e-6)
    last = odom[-1][1]
    r_r = ref[-1][1].twist.angular.z
    assert speed(last) > 2.0
    assert last.twist.twist.angular.z == pytest.approx(r_r, rel=0.1)
