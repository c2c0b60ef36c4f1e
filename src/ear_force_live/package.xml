<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ear_force_live</name>
  <version>0.1.0</version>
  <description>The live view: force, desired force, error, command, position, the controller's state, its timing and the safety status, decimated from 1 kHz and served to the Foxglove app over the Foxglove WebSocket protocol (foxglove-sdk), loopback by default.</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>ear_force_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <!-- No rosdep key (rosdistro has none): pip install foxglove-sdk==0.30.3 -->
  <!-- For ear_force_live.client (tests, benchmark): pip install websockets==17.4 (python3-websockets on Ubuntu 24.04 is 10.x, without the sync client) -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
