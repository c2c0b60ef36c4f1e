# Per-unit calibration of one Honeywell FS1500NS with its ADC, read by force_sensor
# (force_sensor.calibration.Calibration.from_file). EXAMPLE VALUES: the datasheet's typical
# sensitivity and a zero offset, not a measured unit. Copy this file per sensor, fill in the
# measured values (docs/force_sensor.md, "Calibration") and point the node's
# calibration_file parameter at the copy.
serial_number: EXAMPLE-FS1500NS-0000
date: 2026-12-14
sensor:
  model: FS1500NS
  # Bridge excitation the sensitivity and offset below hold for (the output is ratiometric).
  excitation_v: 5.0
  # mV of bridge output per gram-force at excitation_v. Datasheet: 0.12 typical.
  sensitivity_mv_per_g: 0.12
  # Bridge output at no load [mV]. Datasheet: within +-15 mV; the tare service removes what remains.
  offset_mv: 0.0
  # +1: pushing the tool onto the membrane raises the reading; -1 if the wiring inverts it.
  polarity: 1
  # Rated range [g]; overrange is reported beyond it (overrange_fraction).
  full_scale_g: 1500.0
amplifier:
  # Voltage gain between the bridge and the ADC input; a bridge ADC's PGA counts here.
  # The serial example: a 24-bit bridge ADC (ADS1220 class) at PGA 16, ratiometric to the 5 V
  # excitation: +-312.5 mV input range = +-2604 g, beyond the sensor's 1500 g.
  gain: 16.0
adc:
  # Volts at the ADC input (after the gain) per code: Vref / 2^23 = 5 V / 8388608.
  volts_per_count: 5.9604644775390625e-07
  # The ADC's rails (24-bit two's complement): a code there is saturation, never a measurement.
  min_count: -8388608
  max_count: 8388607
