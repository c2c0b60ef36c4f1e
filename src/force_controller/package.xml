<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>force_controller</name>
  <version>0.1.0</version>
  <description>Force-tracking control laws of Ding et al. (PI+DOB, MBITSMFC eq. 49, MFITSMFC eq. 50, AITSMFC eq. 47/34 with the robust exact differentiator eq. 45) as pure cores, and the force_controller node.</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>ear_force_ros</exec_depend>
  <exec_depend>ear_force_safety</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
