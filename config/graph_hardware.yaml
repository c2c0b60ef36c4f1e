# The `hardware` profile of the graph, for `python -m ear_force_bringup.launch --graph
# config/graph_hardware.yaml --mode realtime` (not a ROS parameter file). usm_driver and
# force_sensor replace membrane_sim: same topics, types, units and rates, nothing else changes.
# Bring-up, wiring and the first-contact checklist: docs/hardware.md. Without hardware, run it
# against `python -m ear_force_fakes.fake_rig` (tests/test_hardware_profile.py shows how).
profile: hardware
nodes:
  - {package: ear_force_safety, executable: safety_supervisor, node: safety_supervisor,
     class: ear_force_safety.node:SafetySupervisorNode, params: [config/safety.yaml], stop_first: true}
  - {package: usm_driver, executable: usm_driver, node: usm_driver,
     class: usm_driver.node:UsmDriverNode, params: [config/usm_driver.yaml]}
  - {package: force_sensor, executable: force_sensor, node: force_sensor,
     class: force_sensor.node:ForceSensorNode, params: [config/force_sensor.yaml]}
  - {package: trajectory_server, executable: trajectory_server, node: trajectory_server,
     class: trajectory_server.node:TrajectoryServerNode, params: [config/trajectory_server.yaml]}
  - {package: force_controller, executable: force_controller, node: force_controller,
     class: force_controller.node:ForceControllerNode, params: [config/force_controller.yaml]}
modes:
  # Hardware runs on the wall clock only; the launcher starts the profile once every topic flows.
  realtime:
    safety_supervisor: {use_sim_time: false}
    usm_driver: {use_sim_time: false}
    force_sensor: {use_sim_time: false}
    trajectory_server: {sync: timer, autostart: false, use_sim_time: false}
    # Disabled (0 V) until the launcher enables it at the profile's start: nothing moves before.
    force_controller: {sync: latest, use_sim_time: false, enabled: false}
