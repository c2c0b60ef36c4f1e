# Robustness map: Coulomb friction x force-sensor noise, every law at Table I gains, on the S-curve and the
# 1 Hz sine (python -m force_analysis.sweep config/sweeps/friction_noise.yaml). The identified stage has
# friction.coulomb_v = 0.005 V under a static level of 0.008 V (the Coulomb level may not exceed it: the
# plant refuses that point), and the FS1500NS chain about 0.5 mN rms of noise.
name: friction_noise
design: grid
laws: [pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc]
profiles:
  scurve: {profile: scurve}
  sine_1hz: {profile: sine, sine.frequency_hz: 1.0, sine.duration_s: 5.0}
seeds: [0, 1]
plant:
  friction.coulomb_v: [0.0, 0.002, 0.004, 0.006, 0.008]
  sensor.noise_rms_n: {range: [0.0001, 0.008], n: 6, log: true}
batch_size: 512
