# ROS 2 parameter file of the force_sensor node (FS1500NS behind an ADC). The parameters,
# their units, ranges and descriptions are declared once in force_sensor.pipeline.SCHEMA;
# docs/force_sensor.md explains them. Values not given here take the schema's default.
force_sensor:
  ros__parameters:
    # serial: the microcontroller's frame stream (docs/force_sensor.md, "Frame format"); daq: NI DAQ.
    backend: serial
    # Our launcher has no lifecycle manager: configure and activate at start.
    autostart: true
    # A launcher sees a node that dies; one that sits unconfigured it would not.
    exit_on_error: true
    # The unit's calibration file (relative: under config/). Replace the example with the unit's own.
    calibration_file: calibration/fs1500ns_example.yaml
    sample_rate_hz: 1000.0
    configure_timeout_s: 1.0
    serial:
      port: /dev/ttyACM0
      baudrate: 921600
      read_timeout_s: 0.002
    daq:
      channel: Dev1/ai0
      channel_type: voltage
      terminal: diff
      min_v: -10.0
      max_v: 10.0
      # nidaqmx: NI's driver; ear_force_fakes.fake_nidaqmx: the fake NI rig (CI, no hardware).
      nidaqmx_module: nidaqmx
    filter:
      # The controllers differentiate the force themselves (RED, eq. 45): no filter by default.
      type: none
      cutoff_hz: 100.0
    tare:
      # Start tared (the tool is retracted at start): configure fails if the tare is refused
      # (in contact, moving, or the calibration file's offset more than max_contact_n off).
      at_configure: true
      # 0.5 s at rest; the std bound is 20x the 0.5 mN noise of the simulated sensor.
      samples: 500
      max_std_n: 0.01
      # About the FS1500NS repeatability (+-10 g = 0.098 N); the paper's membrane is cut by 0.13 N.
      max_contact_n: 0.1
    # 50 missed samples at 1 kHz: the controller must not run on that.
    stale_timeout_s: 0.05
    frozen_timeout_s: 0.2
    overrange_fraction: 1.0
    max_loss_fraction: 0.001
