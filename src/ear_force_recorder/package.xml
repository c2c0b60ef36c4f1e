<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ear_force_recorder</name>
  <version>0.1.0</version>
  <description>Records every topic of the force-control graph, raw, to rosbag2 bags with MCAP storage (rosbags writer), with the run metadata and per-topic receive counts.</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>ear_force_ros</exec_depend>
  <exec_depend>ear_force_safety</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>force_analysis</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <!-- No rosdep key (rosdistro has none): pip install mcap==1.6.0 -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
