"""Fakes of the device's hardware, for CI and for a bench without it; nothing in a driver package imports them.

* :mod:`ear_force_fakes.fake_c867`: a PI C-867 (GCS 2.0 over a pty or TCP) with an M-663 stage model;
* :mod:`ear_force_fakes.fake_sensor`: a Honeywell FS1500NS streaming frames on a pty;
* :mod:`ear_force_fakes.fake_rig`: both, coupled by the simulated membrane (the gcs path's bench);
* :mod:`ear_force_fakes.fake_ni_rig` and :mod:`ear_force_fakes.fake_nidaqmx`: the daq path's NI board (analog
  output, encoder counter, force input, hardware watchdog) and the ``nidaqmx`` API the drivers' daq backends
  select by module name (``daq.module: ear_force_fakes.fake_nidaqmx``).

Test and demonstration tools: their numbers say nothing about the real device.
"""
