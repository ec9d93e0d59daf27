"""
Launch one simulated car: simulator, reference_model, controller, robot_state_publisher,
optionally rviz2 and the recorder.

    ros2 launch fourwd_sim sim.launch.py [params_file:=FILE] [namespace:=car1]
        [use_sim_time:=true] [rviz:=true] [record:=true]

The node set is fourwd_sim.bringup.stack(), the one ``fourwd-sim up`` starts as well
(where ``ros2 launch`` is not installed); the URDF comes from the parameters file
(fourwd_sim.description.urdf, what ``fourwd-sim urdf`` prints).
"""
from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'fourwd_sim'


def _nodes(context, *args, **kwargs):
    from fourwd_sim.bringup import check_namespace, stack
    from fourwd_sim.topics import default_frame_prefix
    from fourwd_sim.params.files import load_params
    from fourwd_sim.description import urdf

    share = get_package_share_directory(PACKAGE)
    params_file = LaunchConfiguration('params_file').perform(context)
    namespace = check_namespace(LaunchConfiguration('namespace').perform(context))
    sim_time = LaunchConfiguration('use_sim_time').perform(context).lower() == 'true'
    record = LaunchConfiguration('record').perform(context).lower() == 'true'
    rviz = LaunchConfiguration('rviz').perform(context).lower() == 'true'
    actions = []
    for node in stack(sim_time, record='' if record else None):
        if node.executable == 'state_publisher':
            # on a ROS install the real robot_state_publisher does this job
            actions.append(Node(
                package='robot_state_publisher', executable='robot_state_publisher',
                namespace=namespace, output='screen',
                parameters=[{'robot_description': urdf(load_params(params_file).vehicle),
                             'frame_prefix': default_frame_prefix(namespace),
                             'use_sim_time': sim_time}]))
            continue
        actions.append(Node(
            package=PACKAGE, executable=node.executable, namespace=namespace, output='screen',
            parameters=[params_file, dict(node.parameters)]))
    if rviz:
        # in the car's namespace, so that its displays' relative topics are the car's;
        # its fixed frame is the car's odom (the simulator prefixes its frames there)
        actions.append(Node(package='rviz2', executable='rviz2', output='screen',
                            namespace=namespace,
                            arguments=['-d', os.path.join(share, 'rviz', 'fourwd_sim.rviz'),
                                       '--fixed-frame', default_frame_prefix(namespace) + 'odom'],
                            parameters=[{'use_sim_time': sim_time}]))
    return actions


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription([
        DeclareLaunchArgument('params_file',
                              default_value=os.path.join(share, 'config', 'model_car.yaml'),
                              description='ROS 2 parameters file of the car'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node (e.g. car1)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='the simulator publishes /clock, the rest follows'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='start rviz2 with rviz/fourwd_sim.rviz'),
        DeclareLaunchArgument('record', default_value='false',
                              description='record a bag (fourwd_<date>_<time> in the working '
                              'directory)'),
        OpaqueFunction(function=_nodes),
    ])
