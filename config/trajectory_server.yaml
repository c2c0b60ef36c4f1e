# ROS 2 parameter file of the trajectory_server node. Defaults are the paper's S-curve
# (51)-(52): a = 0.6 s, b = 1.6 s, A = 0.2 N (src/trajectory_server/trajectory_server/profiles/scurve.py).
trajectory_server:
  ros__parameters:
    # scurve | sine | step | hold | ramp | csv | sequence
    profile: scurve
    scurve:
      amplitude_n: 0.2
      start_s: 0.6
      end_s: 1.6
      duration_s: 5.0
    sine:
      amplitude_n: 0.2
      frequency_hz: 0.5
      duration_s: 10.0
    # step and hold never jump: they ramp to their level at ramp_rate_n_per_s [N/s]. 0.1 N/s
    # (0.2 N in 2 s) keeps every simulated law's default step and hold below 0.23 N over 200
    # seeds; MF-ITSMFC tripped a 0.25 N/s step (profiles.DEFAULT_RAMP_RATE_N_PER_S).
    step:
      level_n: 0.2
      at_s: 0.6
      duration_s: 5.0
      ramp_rate_n_per_s: 0.1
    hold:
      level_n: 0.2
      duration_s: 5.0
      ramp_rate_n_per_s: 0.1
    # Desired-force limits, read-only (set them here or at start, lower only): a profile whose
    # desired force peaks above max_force_n [N] or changes faster than max_rate_n_per_s [N/s] is
    # refused at start and when its parameters are set. max_force_n is at most the safety
    # force_limit_n (config/safety.yaml, 0.30 N) minus a 0.05 N margin; the paper's fastest
    # profile, the 1 Hz sine, changes at up to 0.63 N/s; a jump counts as its size over 1 ms.
    limits:
      max_force_n: 0.25
      max_rate_n_per_s: 1.0
