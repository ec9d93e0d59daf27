"""SteppingSession, N cars on one time line (no ROS): warm-up, catch-up, timeouts, resets."""
from __future__ import annotations

import math

from fourwd_sim.core.loop.stepping import check_car_names, poses_from_flat, SteppingSession
from fourwd_sim.core.model.vehicle import VX, X, Y, YAW
from fourwd_sim.errors import InputError
from fourwd_sim.params.files import default_params
import numpy as np
import pytest


CAR = default_params()


# -- SteppingSession: warm-up, catch-up across the command timeout -----------------------
def test_warm_up_leaves_the_session_as_it_was() -> None:
    """The kernels run on a spare car: same time, state and outputs as without it."""
    from dataclasses import replace

    for params in (CAR, replace(CAR, motor=replace(CAR.motor, time_constant=0.02))):
        warmed = SteppingSession(params, 1e-3, 1.5, poses=[(0.0, 0.0, 0.0), (2.0, 1.0, 0.3)])
        plain = SteppingSession(params, 1e-3, 1.5, poses=[(0.0, 0.0, 0.0), (2.0, 1.0, 0.3)])
        warmed.set_torques(1, [0.2] * 4, 0.0)
        plain.set_torques(1, [0.2] * 4, 0.0)
        warmed.warm_up()
        assert warmed.time_s == 0.0 and warmed.steps == 0
        for s in (warmed, plain):
            s.advance_to(0.3)
        for k in range(2):
            np.testing.assert_array_equal(warmed.state(k), plain.state(k))
            np.testing.assert_array_equal(warmed.achieved_torques(k), plain.achieved_torques(k))
        np.testing.assert_array_equal(warmed.wheel_travel, plain.wheel_travel)


def test_a_catch_up_applies_the_held_torque_only_until_its_timeout() -> None:
    """3 s stall after a torque command: the car gets 0.5 s of torque, not 3 s."""
    stalled = SteppingSession(CAR, 1e-3, 0.0, command_timeout_s=0.5)
    stalled.set_torques(0, [0.3] * 4, 0.0)
    stalled.advance_to(3.0)                     # one tick after a 3 s stall
    ticked = SteppingSession(CAR, 1e-3, 0.0, command_timeout_s=0.5)
    ticked.set_torques(0, [0.3] * 4, 0.0)
    for k in range(1, 301):                     # the same 3 s in 10 ms ticks
        ticked.advance_to(k * 0.01)
    np.testing.assert_allclose(stalled.state(0), ticked.state(0), rtol=1e-9, atol=1e-12)
    explicit = SteppingSession(CAR, 1e-3, 0.0, command_timeout_s=100.0)
    explicit.set_torques(0, [0.3] * 4, 0.0)
    explicit.advance_to(0.501)                  # steps starting at t <= 0.5 have torque
    explicit.set_torques(0, [0.0] * 4, 0.501)
    explicit.advance_to(3.0)
    np.testing.assert_allclose(stalled.state(0), explicit.state(0), rtol=1e-9, atol=1e-12)
    held = SteppingSession(CAR, 1e-3, 0.0, command_timeout_s=100.0)
    held.set_torques(0, [0.3] * 4, 0.0)
    held.advance_to(3.0)
    assert held.state(0)[VX] > 2.0 * stalled.state(0)[VX]    # what the old catch-up did
    assert stalled.timed_out(0, stalled.time_s)


def test_the_timeout_boundary_is_the_same_in_one_chunk_and_in_steps() -> None:
    for timeout in (0.0105, 0.25, 0.5004):
        a = SteppingSession(CAR, 1e-3, 1.0, command_timeout_s=timeout)
        b = SteppingSession(CAR, 1e-3, 1.0, command_timeout_s=timeout)
        for s in (a, b):
            s.advance_to(0.0123)
            s.set_torques(0, [0.2, 0.1, 0.2, 0.1], s.time_s)
        a.advance_to(1.0)
        while b.time_s < 1.0 - 1e-12:
            b.advance_to(b.time_s + 1e-3)
        np.testing.assert_array_equal(a.state(0), b.state(0))


def test_several_cars_on_one_time_line_and_a_reset_of_one() -> None:
    poses = poses_from_flat([0.0, 0.0, 0.0, 2.0, -1.0, math.pi / 2], 2)
    s = SteppingSession(CAR, 1e-3, 0.0, 0.5, poses)
    s.set_torques(0, [0.3] * 4, 0.0)
    s.advance_to(0.4)
    assert s.state(0)[VX] > 0.2 and s.state(1)[VX] == 0.0          # nobody drives car 2
    np.testing.assert_allclose(s.state(1)[[X, Y, YAW]], [2.0, -1.0, math.pi / 2])
    one = SteppingSession(CAR, 1e-3, 0.0, 0.5)
    one.set_torques(0, [0.3] * 4, 0.0)
    one.advance_to(0.4)
    np.testing.assert_array_equal(s.state(0), one.state(0))        # the batch = one car
    s.reset(0)
    assert s.time_s == pytest.approx(0.4)                          # time never goes back
    np.testing.assert_array_equal(s.state(0), s.initial_state(0))
    assert s.timed_out(0, s.time_s)


def test_car_names_and_poses_are_checked() -> None:
    assert check_car_names(['car1', 'car_2']) == ['car1', 'car_2']
    with pytest.raises(InputError, match="'2car' is not a valid car name"):
        check_car_names(['2car'])
    with pytest.raises(InputError, match="'a' is given twice"):
        check_car_names(['a', 'b', 'a'])
    with pytest.raises(InputError, match='3 values .* 6 for 2 car'):
        poses_from_flat([0.0, 1.0], 2)
    assert poses_from_flat([], 3) == [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 2.0, 0.0)]


def test_new_parameters_reach_the_kernels_as_if_the_car_had_them_from_the_start() -> None:
    from dataclasses import replace

    new = replace(CAR, tyre=replace(CAR.tyre, c1=0.6, c2=25.0, c3=0.1),
                  vehicle=replace(CAR.vehicle, cog_height=0.05),
                  steering_servo=replace(CAR.steering_servo, time_constant=0.05,
                                         dead_time=0.03))
    changed = SteppingSession(CAR, 1e-3, 2.0)
    changed.set_params(new)
    fresh = SteppingSession(new, 1e-3, 2.0)
    for s in (changed, fresh):
        s.set_steering(0, 0.2)
        s.set_torques(0, [0.2] * 4, 0.0)
        s.advance_to(0.02)
        assert s.achieved_input(0)[0] == 0.0       # the new servo: still in its dead time
        s.advance_to(0.5)
    np.testing.assert_array_equal(changed.state(0), fresh.state(0))
    old = SteppingSession(CAR, 1e-3, 2.0)
    old.set_steering(0, 0.2)
    old.set_torques(0, [0.2] * 4, 0.0)
    old.advance_to(0.5)
    assert not np.array_equal(old.state(0), fresh.state(0))   # and it is another car
