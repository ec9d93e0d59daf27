<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fourwd_sim</name>
  <version>0.1.0</version>
  <description>Real-time simulator of a 1:10 four-wheel-drive electric model car: nonlinear two-track model with Burckhardt tyres and wheel dynamics, linear reference model and tracking controller.</description>
  <maintainer email="fourwd-sim@example.com">fourwd_sim developers</maintainer>
  <license>Apache-2.0</license>

  <!-- executables (setup.py console_scripts): simulator, reference_model, controller,
       closed_loop, driver, path_driver (the standard procedures' driver through the
       nodes), recorder, state_publisher, teleop, and the fourwd-sim CLI -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>ackermann_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- launch/sim.launch.py: robot_state_publisher for the URDF, rviz2 when rviz:=true -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags is on PyPI (pip install rosbags); if your rosdep database has
       no key for it, install it with pip before running the recorder. -->
  <exec_depend>python3-rosbags</exec_depend>
  <!-- mcap reads the MCAP bags (pip install mcap where rosdep has no key for it) -->
  <exec_depend>python3-mcap</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
