# Robustness map: actuator delay x force coupling c_e (eq. 2's reaction of the contact force on the stage),
# every law at Table I gains, on the S-curve and the 1 Hz sine
# (python -m force_analysis.sweep config/sweeps/delay_coupling.yaml). The identified plant has one sample of
# delay and c_e = 100; the sensitivity table found the gains lost above c_e of about 300.
name: delay_coupling
design: grid
laws: [pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc]
profiles:
  scurve: {profile: scurve}
  sine_1hz: {profile: sine, sine.frequency_hz: 1.0, sine.duration_s: 5.0}
seeds: [0, 1]
plant:
  actuator.delay_samples: [0, 1, 2, 3, 4]
  stage.force_coupling: [0.0, 100.0, 300.0, 1000.0, 3000.0]
batch_size: 512
