<?xml version="1.0"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.0.0</version>
  <description>
    The tf2_msgs message definitions, built from the PyPI ROS 2 Jazzy wheels for fourwd_sim on a
    machine without a ROS distro (tools/build_interfaces). Never used when a distro is sourced.
  </description>
  <maintainer email="fourwd_sim@example.com">fourwd_sim</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
