"""
``state_publisher``: the robot description and the joints' transforms, for plain-pip users.

What Jazzy's ``robot_state_publisher`` does for this car, where it is not installed:
publishes ``robot_description`` (std_msgs/String, transient local), the fixed joints on
``/tf_static`` (transient local) and, for each ``joint_states`` message, the moving joints
on ``/tf`` with its stamp. Joint angles are the achieved ones the simulator publishes; the
right steering hinge mimics ``steering_joint``. Kinematics: :mod:`fourwd_sim.description`.
"""
from __future__ import annotations

from typing import Any

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from .common import LATCHED_QOS, model_from_values, spin_node, STATE_QOS, TF_QOS, \
    ValidatedParameters
from .. import topics
from ..description import DescriptionError, Joint, joint_positions, joint_transform, \
    parse_joints, urdf
from ..errors import FourWDError
from ..params.node_settings import NODE_SPECS


def _fill(msg: TransformStamped, prefix: str, joint: Joint, position: float) -> None:
    t, q = joint_transform(joint, position)
    msg.header.frame_id = prefix + joint.parent
    msg.child_frame_id = prefix + joint.child
    tr = msg.transform
    tr.translation.x, tr.translation.y, tr.translation.z = (float(c) for c in t)
    tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = (float(c) for c in q)


class StatePublisherNode(Node):
    """joint_states in, /tf out; the description and fixed joints latched."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('state_publisher', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['state_publisher'], self._validate)
        v = self._params.values
        self._prefix = v['frame_prefix'] or topics.default_frame_prefix(self.get_namespace())
        text = v['robot_description'] or urdf(model_from_values(v).vehicle)
        self._joints = parse_joints(text)
        self._moving = [j for j in self._joints if j.moving]
        self._by_name = {j.name: j for j in self._moving}
        self._pub_desc = self.create_publisher(String, topics.ROBOT_DESCRIPTION, LATCHED_QOS)
        self._pub_desc.publish(String(data=text))
        self._pub_static = self.create_publisher(TFMessage, topics.TF_STATIC, LATCHED_QOS)
        self._publish_fixed()
        self._pub_tf = self.create_publisher(TFMessage, topics.TF, TF_QOS)
        self._transforms = {j.name: TransformStamped() for j in self._moving}
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joints, STATE_QOS)
        self.get_logger().info(f'{len(self._joints)} joints ({len(self._moving)} moving), '
                               f"frame prefix '{self._prefix}'")

    @staticmethod
    def _validate(values: dict[str, Any]) -> None:
        model_from_values(values)
        prefix = values['frame_prefix']
        if prefix and not prefix.endswith('/'):
            raise FourWDError(f'frame_prefix: {prefix!r} must end with "/" (e.g. car1/)')
        if values['robot_description']:
            try:
                parse_joints(values['robot_description'])
            except DescriptionError as exc:
                raise FourWDError(str(exc)) from None

    def _publish_fixed(self) -> None:
        transforms = []
        now = self.get_clock().now().to_msg()
        for j in self._joints:
            if not j.moving:
                msg = TransformStamped()
                msg.header.stamp = now
                _fill(msg, self._prefix, j, 0.0)
                transforms.append(msg)
        self._pub_static.publish(TFMessage(transforms=transforms))

    def _on_joints(self, msg: JointState) -> None:
        if len(msg.position) != len(msg.name):
            return
        out = []
        for name, position in joint_positions(self._moving, msg.name, msg.position).items():
            tf = self._transforms[name]
            tf.header.stamp = msg.header.stamp
            _fill(tf, self._prefix, self._by_name[name], position)
            out.append(tf)
        if out:
            self._pub_tf.publish(TFMessage(transforms=out))


def main(args: list[str] | None = None) -> None:
    """Console script ``state_publisher``."""
    spin_node(StatePublisherNode, args)


if __name__ == '__main__':
    main()
