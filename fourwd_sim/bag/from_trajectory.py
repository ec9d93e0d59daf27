"""
Write an offline core trajectory as a bag with the simulator's topics.

Lets analyses and identification be validated on the nonlinear model without
DDS; the messages are the ones the simulator node publishes.
"""
from __future__ import annotations

from pathlib import Path

from .writer import BagWriter
from ..core.params import ModelParams, parameters_yaml
from ..core.scenario import Trajectory


def write_trajectory_bag(tr: Trajectory, path: str | Path,
                         params: ModelParams | None = None) -> Path:
    """Bag with /odom, /joint_states, /tyre_states (and the car's /model_parameters)."""
    import numpy as np
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ..messages import (fill_joint_state, fill_odometry, stamp, STEERING_JOINT,
                            tyre_layout_dims, WHEEL_JOINTS)

    bag = BagWriter(path)
    topics = {'/odom': 'nav_msgs/msg/Odometry', '/joint_states': 'sensor_msgs/msg/JointState',
              '/tyre_states': 'std_msgs/msg/Float64MultiArray'}
    for t, ty in topics.items():
        bag.add_topic(t, ty)
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = 'odom', 'base_link'
    js = JointState(name=list(WHEEL_JOINTS) + [STEERING_JOINT])
    ty_msg = Float64MultiArray()
    ty_msg.layout.dim = tyre_layout_dims()
    zeros = np.zeros(4)
    for k in range(tr.t.size):
        ns = int(round(tr.t[k] * 1e9))
        st = stamp(tr.t[k])
        odom.header.stamp = js.header.stamp = st
        fill_odometry(odom, tr.x[k])
        fill_joint_state(js, tr.x[k], zeros, tr.u[k, 1:], float(tr.u[k, 0]))
        ty_msg.data = tr.diag[k].ravel().tolist()
        bag.write('/odom', ns, serialize_message(odom))
        bag.write('/joint_states', ns, serialize_message(js))
        bag.write('/tyre_states', ns, serialize_message(ty_msg))
    if params is not None:
        from std_msgs.msg import String

        bag.add_topic('/model_parameters', 'std_msgs/msg/String')
        bag.write('/model_parameters', 0, serialize_message(String(data=parameters_yaml(params))))
    bag.close()
    return Path(path)
