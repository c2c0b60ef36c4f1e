<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ear_force_fakes</name>
  <version>0.1.0</version>
  <description>Fakes of the device's hardware for CI and a bench without it: the PI C-867 with an M-663 stage model (GCS 2.0 over pty or TCP), the FS1500NS on a pty, both coupled by the simulated membrane, and the NI board of the daq path behind the nidaqmx API. No driver package imports them.</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>force_sensor</exec_depend>
  <exec_depend>membrane_sim</exec_depend>
  <exec_depend>usm_driver</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- No rosdep key (rosdistro has none): pip install nidaqmx==1.7.0 -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
