# Robustness map: membrane stiffness x true stage damping, every law at Table I gains, on the S-curve and the
# 1 Hz sine (python -m force_analysis.sweep config/sweeps/stiffness_damping.yaml). The identified membrane is
# K = membrane.stiffness of config/membrane_sim.yaml; a human eardrum may be several times softer or stiffer.
# The sensitivity table (docs/sim-calibration.md) found the gains hold only for a true damping near 350-420.
name: stiffness_damping
design: grid
laws: [pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc]
profiles:
  scurve: {profile: scurve}
  sine_1hz: {profile: sine, sine.frequency_hz: 1.0, sine.duration_s: 5.0}
seeds: [0, 1]
plant:
  membrane.stiffness: {scale: [0.25, 0.5, 1.0, 2.0, 4.0]}
  stage.damping: {range: [250.0, 500.0], n: 6}
batch_size: 512
