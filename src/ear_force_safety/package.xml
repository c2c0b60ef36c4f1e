<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ear_force_safety</name>
  <version>0.1.0</version>
  <description>Safety supervisor for the ear force-control graph: force limit with latched trip and retract, watchdogs, NaN guards, voltage/position/velocity limits, e-stop.</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>ear_force_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
