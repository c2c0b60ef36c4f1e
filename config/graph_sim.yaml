# The `sim` profile of the graph, for `python -m ear_force_bringup.launch` (not a ROS parameter
# file: it lists the nodes and, per mode, the parameters that make them run together).
# Relative paths are relative to the workspace root.
profile: sim
nodes:
  # The safety supervisor runs in every profile (docs/safety.md); it is stopped first, so a
  # shutdown is never taken for a stalled stream.
  - {package: ear_force_safety, executable: safety_supervisor, node: safety_supervisor,
     class: ear_force_safety.node:SafetySupervisorNode, params: [config/safety.yaml], stop_first: true}
  - {package: membrane_sim, executable: membrane_sim, node: membrane_sim,
     class: membrane_sim.node:MembraneSimNode, params: [config/membrane_sim.yaml]}
  - {package: trajectory_server, executable: trajectory_server, node: trajectory_server,
     class: trajectory_server.node:TrajectoryServerNode, params: [config/trajectory_server.yaml]}
  - {package: force_controller, executable: force_controller, node: force_controller,
     class: force_controller.node:ForceControllerNode, params: [config/force_controller.yaml]}
modes:
  # Deterministic: membrane_sim owns /clock and advances a sample only when its command is in.
  lockstep:
    # Stale-stream trips after 0.5 s of sim time, not 50 ms: the supervisor is not in the lockstep loop,
    # and sim time runs at 1.5-2x real time, so a supervisor whose command queue lags the /clock by
    # 30 ms of wall time saw a 'stale' command stream (tripped once in the 16-run matrix). A stream that
    # really stops also stops sim time here; membrane_sim's own guard still acts on every sample.
    safety_supervisor: {use_sim_time: true, force_timeout_s: 0.5, position_timeout_s: 0.5,
                        command_trip_timeout_s: 0.5}
    membrane_sim: {mode: lockstep, autostart: false, use_sim_time: false}
    trajectory_server: {sync: clock, autostart: true, use_sim_time: true}
    force_controller: {sync: stamp, use_sim_time: true}
  # Wall clock at 1 kHz; the launcher starts the profile once every topic flows.
  realtime:
    # Stale-stream trips after 0.5 s, not the 50 ms of config/safety.yaml: on a shared machine the
    # simulated streams stall for 50-70 ms under load (measured on this 2-core box with other jobs
    # running), and in simulation a stall is a scheduling artefact, not a hazard. The hardware
    # profile keeps 50 ms. The age at which a sample is checked (sample_age_limit_s) at 2 s: a backlog of
    # 0.69 s without a gap tripped it at 0.5 s in CI (the attack suite's real-time graph, time-shared).
    safety_supervisor: {use_sim_time: false, force_timeout_s: 0.5, position_timeout_s: 0.5,
                        command_trip_timeout_s: 0.5, sample_age_limit_s: 2.0}
    # Likewise the sim's own guard holds the last command for up to 0.1 s (5 ms on hardware): with 0 V
    # after 5 ms a stalled controller's law winds up and overshoots (MBITSMFC hit 0.30 N after a 53 ms
    # stall in a loaded real-time run).
    # And it applies a command answering a force sample up to 50 ms old (5 ms on hardware), for the same
    # stalls; an older one is refused (counted in its diagnostics) and the hold above applies. A command
    # stamped more than sample_age_limit_s before now is refused too: 2 s, as the supervisor's above.
    membrane_sim: {mode: realtime, use_sim_time: false, safety.command_timeout_s: 0.1, command_max_age_s: 0.05,
                   safety.sample_age_limit_s: 2.0}
    trajectory_server: {sync: timer, autostart: false, use_sim_time: false}
    # The controller steps on samples up to 0.1 s old (50 ms by default), the same allowance as the sim's
    # command hold; an older backlog after a stall is still dropped, never stepped.
    force_controller: {sync: latest, use_sim_time: false, inputs.max_age_s: 0.1}
