# ROS 2 parameter file of the trajectory_server node. Defaults are the paper's S-curve
# (51)-(52): a = 0.6 s, b = 1.6 s, A = 0.2 N (src/trajectory_server/trajectory_server/profiles.py).
trajectory_server:
  ros__parameters:
    # scurve | sine | step | ramp | hold | csv | sequence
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
