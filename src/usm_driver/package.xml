<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>usm_driver</name>
  <version>0.1.0</version>
  <description>Driver node for the PI C-867 controller and PILine M-663 ultrasonic motor stage (publishes sensor_msgs/JointState, takes voltage commands).</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
