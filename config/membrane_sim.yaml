# ROS 2 parameter file of the membrane_sim node, and the single source of the
# simulated plant's parameters: the offline runner reads this same file
# (ear_force_common.params.load_ros_params). Paper units inside the plant:
# stage position in mm, as eq. (48) was identified; volts; newtons.
# Calibration and sensitivity study: docs/sim-calibration.md.
membrane_sim:
  ros__parameters:
    stage:
      # Eq. (2) with the mass normalised to 1, as in the identified eq. (48).
      mass: 1.0
      # True damping b [1/s]. Identified b_n = 248.4 (48). The truth is taken
      # higher: (48) was identified free-running (no contact, no preload) with a
      # square wave, and the USM's friction drive adds velocity-dependent loss
      # under load. The calibration study (docs/sim-calibration.md) shows the
      # Table I ITSM gains need b > b_n to be stable at all.
      damping: 380.0
      # Stiffness k [1/s^2]: the identified 202 (48); a USM has no physical
      # spring, the term is the identification's low-frequency fit.
      stiffness: 202.0
      # Electromechanical gain T [mm/s^2 per V]: the identified 4940 (48).
      gain: 4940.0
      # c_e [mm/s^2 per N]: how hard the contact force pushes the stage back.
      # A free 0.2 kg slide would give 5000; the C-867/PILine friction drive is
      # barely back-drivable, so only a small fraction reaches the slide.
      force_coupling: 100.0
      # Start position [mm] on the encoder scale.
      initial_position_mm: 0.0
    friction:
      # Karnopp stick-slip with a Stribeck curve, as volts of equivalent drive.
      # Small: the identified linear model (48) already holds the viscous part,
      # and a USM's drive friction is mostly that.
      coulomb_v: 0.005
      static_v: 0.008
      stribeck_velocity_mm_s: 0.05
      # Stick band of the Karnopp model (|v| below it counts as at rest).
      stick_velocity_mm_s: 0.001
    disturbance:
      # f_ud: bounded, slowly varying (heating of the USM, unmodelled
      # dynamics): 0.6 sin(2 pi f1 t) + 0.4 sin(2 pi f2 t) times this amplitude,
      # phases drawn per seed. 2 mV is a tenth of the ~25 mV that holding the
      # stage 0.6 mm out against k = 202 needs.
      amplitude_v: 0.002
      frequency1_hz: 0.13
      frequency2_hz: 0.71
    actuator:
      # The C-867 analog input range.
      voltage_limit_v: 10.0
      # The sampled loop writes its output at the next sample (dSPACE DS1104).
      delay_samples: 1
    membrane:
      # Contact position [mm]: 20 um ahead of the start, with a 5 um spread per
      # seed, unknown to the laws.
      contact_position_mm: 0.02
      contact_spread_mm: 0.005
      # Hunt-Crossley f = K d^n + L d^n d'. A clamped 50-100 um PE film
      # (E = 225 MPa) is stretching-dominated (f ~ d^3) with a linear pretension
      # part: n = 2 sits between. K = 0.2 N / (0.6 mm)^2 = 0.556 N/mm^2 puts the
      # paper's 0.2 N at 0.6 mm penetration (0.5-0.7 mm expected).
      stiffness: 0.556
      exponent: 2.0
      # L [N s/mm^3]: the viscous part. PE's loss tangent near 1 Hz is about
      # 0.05; for a 1 Hz sine of 0.3 mm amplitude (peak rate 1.9 mm/s) that is
      # L/K = 0.05 / 1.9 = 0.026 s/mm, L = 0.015. Hunt-Crossley's L is the same
      # at every frequency while a polymer's tan(delta) is roughly flat, so the
      # model overstates the loss at chatter frequencies (100-300 Hz): if anything
      # pessimistic for the sliding-mode laws. The most influential calibration
      # choice for them (docs/sim-calibration.md).
      damping: 0.015
    sensor:
      # FS1500NS behind an amplifier and the DS1104's 16-bit +-10 V ADC.
      # White noise 0.5 mN rms (about 2 LSB), below the 1 mN rms that bounds it
      # (the paper's AITSMFC S-curve e_rms is 1.0 mN).
      noise_rms_n: 0.0005
      # Residual offset after tare, drawn per seed (null offset is up to +-15 mV
      # raw, i.e. +-1.2 N, before tare).
      offset_spread_n: 0.00005
      # 0.12 mV/g at 5 V excitation = 12.24 mV/N, times an amplifier gain of 100.
      gain_v_per_n: 1.224
      adc_bits: 16
      adc_range_v: 10.0
    encoder:
      # M-663 linear encoder, 0.1 um resolution.
      resolution_mm: 0.0001
    timing:
      # The paper's 1 ms sampling; 10 inner steps = 10 kHz integration.
      sample_time_s: 0.001
      substeps: 10
