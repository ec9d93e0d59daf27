"""
Write an offline core trajectory as a bag with the simulator's topics.

Lets analyses and identification be validated on the nonlinear model without
DDS; the messages are the ones the simulator node publishes.
"""
from __future__ import annotations

from pathlib import Path

from .writer import BagWriter
from .. import topics
from ..core.loop.scenario import Trajectory
from ..core.model.vehicle import STEERING, TAU_FL
from ..params.flat_keys import parameters_yaml
from ..params.model_params import ModelParams


def write_trajectory_bag(tr: Trajectory, path: str | Path,
                         params: ModelParams | None = None) -> Path:
    """Bag with /odom, /joint_states, /tyre_states (and the car's /model_parameters)."""
    import numpy as np
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from ..messages import (fill_joint_state, fill_odometry, JOINT_STATE_NAMES, stamp,
                            tyre_layout_dims)

    bag = BagWriter(path)
    names = {t: f'/{t}' for t in (topics.ODOM, topics.JOINT_STATES, topics.TYRE_STATES,
                                  topics.MODEL_PARAMETERS)}
    for t in (topics.ODOM, topics.JOINT_STATES, topics.TYRE_STATES):
        bag.add_topic(names[t], topics.TOPIC_TYPES[t])
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = topics.ODOM_FRAME, topics.BASE_FRAME
    js = JointState(name=list(JOINT_STATE_NAMES))
    ty_msg = Float64MultiArray()
    ty_msg.layout.dim = tyre_layout_dims()
    zeros = np.zeros(4)
    for k in range(tr.t.size):
        ns = int(round(tr.t[k] * 1e9))
        st = stamp(tr.t[k])
        odom.header.stamp = js.header.stamp = st
        fill_odometry(odom, tr.x[k])
        fill_joint_state(js, tr.x[k], zeros, tr.u[k, TAU_FL:TAU_FL + 4], float(tr.u[k, STEERING]))
        ty_msg.data = tr.diag[k].ravel().tolist()
        bag.write(names[topics.ODOM], ns, serialize_message(odom))
        bag.write(names[topics.JOINT_STATES], ns, serialize_message(js))
        bag.write(names[topics.TYRE_STATES], ns, serialize_message(ty_msg))
    if params is not None:
        name = names[topics.MODEL_PARAMETERS]
        bag.add_topic(name, topics.TOPIC_TYPES[topics.MODEL_PARAMETERS])
        bag.write(name, 0, serialize_message(String(data=parameters_yaml(params))))
    bag.close()
    return Path(path)
