# ROS 2 parameter file of the safety_supervisor node (ros2 run ear_force_safety safety_supervisor
# --ros-args --params-file config/safety.yaml). The same values are the defaults of
# ear_force_safety.core.SAFETY_SCHEMA, which the drivers' CommandGuard reads too; tests/test_safety.py
# checks that this file equals the schema. Every value is justified in docs/safety.md. SI units;
# positive position and voltage are towards the membrane.
safety_supervisor:
  ros__parameters:
    # Trip (latched, retract) above this measured force [N]. The paper's profiles peak at 0.2 N
    # (sim peak 0.204 N, the paper's worst max error 9 % = 0.218 N); human eardrums broke at
    # 0.011-0.443 N, the mock PE membrane cuts at 0.13 +- 0.04 N.
    force_limit_n: 0.30
    # Trip (0 V) below this [N]: an untared or failing sensor reads negative, and the controller
    # would then push harder than it measures (sim minimum -0.002 N).
    force_min_n: -0.05
    # Supervisor watchdogs [s]: trip (latched) when a stream has had no finite sample for this
    # long. The immediate 0 V is the guard's command_timeout_s; 50 ms is 4x the worst sample
    # latency of the real-time graph in docs/benchmarks.md (12.4 ms).
    force_timeout_s: 0.05
    position_timeout_s: 0.05
    command_trip_timeout_s: 0.05
    # Supervisor [s]: trip sample_late (latched, 0 V) when a force or encoder sample is checked this
    # long after its stamp: a supervisor that runs behind checks the force limit late (docs/safety.md,
    # "A late supervisor": 60-100 ms behind, 0.53 N). The same budget as the watchdogs: a sample this
    # old is as good as none. Off on sim time.
    sample_age_limit_s: 0.05
    # Driver guard [s]: 0 V while the last command is older than this (not latched).
    command_timeout_s: 0.005
    # Driver guard clamp [V]: the C-867 takes +-10 V; the paper's laws commanded -1.6..+3.5 V,
    # the simulated ones at most 0.54 V.
    voltage_limit_v: 5.0
    # Encoder soft limits [m] (sim: contact at 0.02 mm, 0.2 N at 0.62 mm, 0.30 N at 0.75 mm).
    # Set position_max_m per setup from the measured contact position.
    position_min_m: -0.005
    position_max_m: 0.0009
    # The guard stops driving the stage back this far [m] inside position_min_m, so that the stage comes
    # to rest before the supervisor's limit (an enabled law at 0 N off the membrane winds it back).
    retreat_margin_m: 0.0005
    # Stage speed limit [m/s] (sim peak in normal operation 6.8 mm/s, MFITSMFC at 1 Hz).
    velocity_limit_m_per_s: 0.01
    # NaN/inf values per stream tolerated (ignored, counted) before a trip.
    nonfinite_limit: 5
    # Retract after a force-limit, position-max or e-stop trip: this far [m] behind the position
    # at the trip, at -retract_voltage_v [V], for at most retract_timeout_s [s]; then 0 V.
    retract_distance_m: 0.001
    retract_voltage_v: 0.5
    retract_timeout_s: 0.5
    # Force against encoder, through the membrane that couples them (docs/safety.md, "Force and encoder
    # agree"). force_lost (retract): the force falls below half contact_force_n [N] while the encoder
    # is more than force_lost_margin_m [m] beyond where the force last rose through contact_force_n
    # (an open bridge reads 0 N while the tool presses; or the membrane gave way). encoder_frozen
    # (0 V): the encoder reads one value for encoder_frozen_window_s [s] while the force spans more
    # than encoder_frozen_force_n [N] (sim: 0.03 N is about 40 um of membrane, 400 counts).
    contact_force_n: 0.02
    force_lost_margin_m: 5.0e-6
    encoder_frozen_window_s: 0.1
    encoder_frozen_force_n: 0.03
    # A stream's watchdog arms at its first sample (a graph that has not started is no trip).
    arm_on_first_sample: true
    # Watchdog timer period on the node clock [s] (sim time in lockstep).
    check_period_s: 0.001
