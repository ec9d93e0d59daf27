"""The URDF from the parameters, its joint kinematics and the tyre-force drawing, free of ROS."""
from __future__ import annotations

import math

from fourwd_sim.description import (DescriptionError, joint_positions, joint_transform,
                                    parse_joints, quaternion_from_rpy, tyre_force_geometry, urdf)
from fourwd_sim.params.files import default_params
import numpy as np
import pytest


CAR = default_params()


# -- robot description ---------------------------------------------------------------------
def test_joint_transforms_rotate_about_their_axes_and_mimic_their_leader() -> None:
    joints = {j.name: j for j in parse_joints(urdf(CAR.vehicle))}
    t, q = joint_transform(joints['steering_joint'], 0.3)
    np.testing.assert_allclose(t, [CAR.vehicle.cog_to_front_axle, CAR.vehicle.half_track,
                                   CAR.vehicle.wheel_radius])
    np.testing.assert_allclose(q, [0.0, 0.0, math.sin(0.15), math.cos(0.15)], atol=1e-15)
    _, q = joint_transform(joints['wheel_rr_joint'], 1.0)
    np.testing.assert_allclose(q, [0.0, math.sin(0.5), 0.0, math.cos(0.5)], atol=1e-15)
    pos = joint_positions(list(joints.values()), ['steering_joint', 'wheel_fl_joint'],
                          [0.2, 3.0])
    assert pos == {'steering_joint': 0.2, 'steering_fr_joint': 0.2, 'wheel_fl_joint': 3.0}
    # URDF rpy is fixed-axis roll, pitch, yaw: a pure yaw is a rotation about z
    np.testing.assert_allclose(quaternion_from_rpy(0.0, 0.0, 1.0),
                               [0.0, 0.0, math.sin(0.5), math.cos(0.5)])


@pytest.mark.parametrize('doc, needle', [
    ('not xml', 'not XML'), ('<robots/>', 'not <robot>'),
    ('<robot><joint name="j" type="ball"/></robot>', "joint 'j'"),
    ('<robot><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
     '<origin xyz="1 2"/></joint></robot>', 'is not three'),
])
def test_a_bad_robot_description_is_refused_naming_what(doc, needle) -> None:
    with pytest.raises(DescriptionError, match=needle):
        parse_joints(doc)


def test_tyre_force_arrows_turn_with_the_front_wheels() -> None:
    fx, fy = np.array([1.0, 1.0, 1.0, 1.0]), np.zeros(4)
    arrows, circles = tyre_force_geometry(CAR.vehicle, 0.5, fx, fy, np.full(4, 10.0), scale=1.0)
    d = arrows[:, 1] - arrows[:, 0]
    np.testing.assert_allclose(d[0, :2], [math.cos(0.5), math.sin(0.5)])
    np.testing.assert_allclose(d[2, :2], [1.0, 0.0])
    r = np.hypot(circles[1, :, 0] - arrows[1, 0, 0], circles[1, :, 1] - arrows[1, 0, 1])
    np.testing.assert_allclose(r, 10.0)


def test_the_urdf_has_the_models_inertias_and_mass() -> None:
    import xml.etree.ElementTree as ET

    from fourwd_sim.description import urdf
    from fourwd_sim.params.files import default_params

    v = default_params().vehicle
    root = ET.fromstring(urdf(v))
    inertials = {link.get('name'): link.find('inertial') for link in root.iter('link')
                 if link.find('inertial') is not None}
    body = inertials['base_link'].find('inertia')
    assert float(body.get('izz')) == pytest.approx(v.yaw_inertia)        # J_z, not 3 x J_z
    assert float(body.get('ixx')) < float(body.get('iyy')) < 2 * v.yaw_inertia   # a box
    wheels = [k for k in inertials if k.startswith('wheel_')]
    assert len(wheels) == 4
    for k in wheels:
        i = inertials[k].find('inertia')
        assert float(i.get('iyy')) == pytest.approx(v.wheel_inertia)      # the spin axis
        assert float(i.get('ixx')) == float(i.get('izz')) < v.wheel_inertia
    total = sum(float(el.find('mass').get('value')) for el in inertials.values())
    assert total == pytest.approx(v.mass, rel=1e-9)
