<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>usm_driver</name>
  <version>0.1.0</version>
  <description>Driver node for the PI C-867 controller and PILine M-663 ultrasonic motor stage (publishes sensor_msgs/JointState, takes voltage commands).</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>ear_force_ros</exec_depend>
  <exec_depend>ear_force_safety</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-pipython-pip</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- No rosdep key (rosdistro has none): pip install nidaqmx==1.7.0 -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
