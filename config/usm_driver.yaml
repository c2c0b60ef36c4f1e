# ROS 2 parameter file of the usm_driver node (ros2 run usm_driver usm_driver --ros-args --params-file
# config/usm_driver.yaml). Every parameter, its unit, range and description: usm_driver.driver.DRIVER_SCHEMA
# and docs/usm_driver.md. The safety limits (safety.*) default to config/safety.yaml, the supervisor's
# file, so that driver and supervisor enforce the same limits; override one here as safety.<name>.
usm_driver:
  ros__parameters:
    # gcs: GCS only (SMO open loop, or streamed MOV), polled as fast as the serial line allows
    # (about 150-300 Hz at 115200 baud, not 1 kHz). daq: the paper's wiring, an NI AO into the
    # C-867 analog input and an encoder counter at 1 kHz with NI's hardware watchdog
    # (untested on hardware).
    backend: gcs
    # Configure and activate at start: the launcher has no lifecycle manager. false: drive it with
    # `ros2 lifecycle set /usm_driver configure|activate|deactivate|cleanup|shutdown`.
    autostart: true
    # +1 if the controller's positive direction is towards the membrane, else -1 (flips the
    # published position and the drive). Check by hand at low voltage before any contact.
    position_sign: 1
    # 0 m is the position at configure (the graph's convention: membrane_sim starts at 0).
    zero_at_configure: true
    gcs:
      # serial: RS-232, or the C-867's USB port as a virtual serial port; tcp: a TCP link.
      interface: serial
      device: /dev/ttyUSB0
      baud: 115200
      host: 127.0.0.1
      tcp_port: 50000
      # A controller silent for this long is a fault: #24, servo off, 0 V, close, ErrorProcessing.
      timeout_ms: 100
      # pipython's ERR? after every command: keeps GCS errors visible at once, halves the rate.
      errcheck: true
      # With errcheck false: ERR? at least this often in the sample loop [s] (0: every poll), so a
      # controller error still faults the loop and stops the stage.
      errcheck_period_s: 0.1
      # Wait for answers blocking in the OS (true) instead of pipython's spinning read loop: at
      # 115200 baud on a loaded 2-core PC 164 Hz instead of 42 Hz (docs/usm_driver.md).
      wait_read: true
      axis: ''
      expect_idn: C-867
      # smo: servo off, the voltage as open-loop control value (+-10 V -> +-32767);
      # mov: servo on, the voltage integrated into MOV targets at mov_gain_mm_s_per_v.
      mode: smo
      # 0: as fast as the link allows (the rate reached is in /diagnostics).
      poll_rate_hz: 0.0
      mov_gain_mm_s_per_v: 19.9
      zero_mm: 0.0
    daq:
      device: Dev1
      ao_channel: Dev1/ao0
      counter: Dev1/ctr0
      rate_hz: 1000.0
      # The board forces 0 V on ao_channel when the PC has not written for this long.
      watchdog_s: 0.01
      # A counter read that waits longer than this for its sample clock edge is a fault of the loop.
      read_timeout_s: 0.05
      # M-663 linear encoder: 0.1 um per count after X4 decoding (check the stage's data sheet).
      encoder_resolution_m: 1.0e-7
      # Also supervise the C-867 over GCS (identify, travel, #24 on stop). Keep true.
      gcs_supervision: true
      # nidaqmx: NI's driver and the real board. ear_force_fakes.fake_nidaqmx: the fake NI rig
      # (python -m ear_force_fakes.fake_ni_rig), for CI and a bench without hardware.
      nidaqmx_module: nidaqmx
