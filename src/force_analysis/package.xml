<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>force_analysis</name>
  <version>0.1.0</version>
  <description>Offline tools: closed-loop runner, batch sweeps, the paper's error metrics and significance tests, the Table II reproduction and its plots.</description>
  <maintainer email="maintainer@earforce.dev">Ear force-control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ear_force_common</exec_depend>
  <exec_depend>ear_force_safety</exec_depend>
  <exec_depend>force_controller</exec_depend>
  <exec_depend>membrane_sim</exec_depend>
  <exec_depend>trajectory_server</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-markdown</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- No rosdep key (rosdistro has none): pip install mcap==1.6.0 -->
  <!-- Sweeps (force_analysis.sweep), from PyPI at the versions tested (Ubuntu 24.04's python3-dask is 2023.x, and
       it has no pyarrow): pip install dask==2026.11.0 distributed==2026.11.0 pyarrow==26.0.1 -->
  <!-- Tuning (force_analysis.tune), from PyPI: pip install optuna==5.1.0 -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
