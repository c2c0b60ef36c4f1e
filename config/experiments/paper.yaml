# The paper's matrix as graph runs: 4 laws x the S-curve and the 0.2/0.5/1 Hz sines.
# Run with: python -m ear_force_bringup.experiment config/experiments/paper.yaml
# (not a ROS parameter file: it lists cells; each cell sets ROS parameters of the nodes).
name: paper
mode: lockstep            # lockstep | realtime
laws: [pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc]   # the paper's four, then ours (docs/fifth-law.md)
# Per-law gain overrides, e.g. {aitsmfc: {sigma2: 400.0}}; Table I otherwise.
gains: {}
profiles:                 # case name -> trajectory_server parameters
  scurve: {profile: scurve, scurve.amplitude_n: 0.2, scurve.start_s: 0.6, scurve.end_s: 1.6,
           scurve.duration_s: 5.0}
  sine_0.2hz: {profile: sine, sine.amplitude_n: 0.2, sine.frequency_hz: 0.2, sine.duration_s: 10.0}
  sine_0.5hz: {profile: sine, sine.amplitude_n: 0.2, sine.frequency_hz: 0.5, sine.duration_s: 10.0}
  sine_1hz: {profile: sine, sine.amplitude_n: 0.2, sine.frequency_hz: 1.0, sine.duration_s: 10.0}
seeds: [0]                # one run per seed per cell (repeats)
