"""The ``daq`` command path: the paper's wiring, through NI-DAQmx (nidaqmx), supervised over GCS.

The paper's dSPACE DS1104 wrote the controller's voltage to the C-867's analog
input with a DAC and read the stage encoder with a quadrature (QEP) input, at
1 kHz. Here an NI DAQ board does the same:

* an analog output channel (``ao_channel``, +-10 V) wired to the C-867's analog
  input, **hardware-timed single point** at ``rate_hz`` (each write goes out at
  the next sample clock edge);
* a counter (``counter``) in linear-encoder mode (X4 quadrature, counting ticks)
  on the stage encoder's A/B signals, sampled on the analog output's sample clock,
  so a read blocks until the next edge and paces the loop;
* NI's hardware watchdog (``nidaqmx.system.WatchdogTask``): if the PC does not
  reset it within ``watchdog_s``, the board itself forces the analog output to
  0 V, whatever the PC does (armed at activate).

The C-867 itself is still configured and supervised over GCS
(:class:`usm_driver.gcs.GcsController`): identification and travel at configure,
``#24``/servo off on stop. Whether the C-867 takes its analog input as the
control value must be set up on the controller (docs/usm_driver.md).

**Untested on hardware**: written against the nidaqmx 1.7 API and tested with a
fake Task/WatchdogTask at that boundary only. HW-timed single point needs a
board that supports it (PCIe/PXIe M- or X-series, not USB), and the AO watchdog
expiration state needs a device that supports it (e.g. X-series): check both.
"""

from __future__ import annotations

from typing import Any

from .units import ANALOG_FULL_SCALE_V, ENCODER_RESOLUTION_M, m_from_counts


class DaqBackend:
    """AO + encoder counter + hardware watchdog through nidaqmx, the C-867 over GCS.

    Args:
        controller: a :class:`usm_driver.gcs.GcsController` (or None: no GCS supervision,
            e.g. a bench test without the controller's serial link; not for use on a patient).
        device: DAQ device name ('Dev1').
        ao_channel: physical analog output ('Dev1/ao0').
        counter: physical counter ('Dev1/ctr0').
        rate_hz: sample clock of AO and counter.
        watchdog_s: hardware watchdog timeout.
        resolution_m: encoder resolution per count (X4).
        sign: +1 or -1 so that positive is towards the membrane (flips the encoder and the output).
        read_timeout_s: how long a counter read may wait for its sample clock edge.
        nidaqmx_module: the nidaqmx package (tests pass a fake).
    """

    name = 'daq'
    self_paced = True

    def __init__(self, controller: Any, device: str = 'Dev1', ao_channel: str = 'Dev1/ao0',
                 counter: str = 'Dev1/ctr0', rate_hz: float = 1000.0, watchdog_s: float = 0.01,
                 resolution_m: float = ENCODER_RESOLUTION_M, sign: int = 1, read_timeout_s: float = 0.05,
                 nidaqmx_module: Any = None) -> None:
        if nidaqmx_module is None:
            import nidaqmx as nidaqmx_module  # noqa: N813
        self.nidaqmx = nidaqmx_module
        self.ctl = controller
        self.device, self.ao_channel, self.counter = device, ao_channel, counter
        self.rate_hz, self.watchdog_s, self.resolution_m, self.sign = rate_hz, watchdog_s, resolution_m, sign
        self.read_timeout_s = read_timeout_s
        self.ao: Any = None
        self.ci: Any = None
        self.wd: Any = None
        self._zero_counts = 0.0
        self._enabled = False

    def open(self) -> dict[str, Any]:
        """Identify the C-867 over GCS, create and start the AO and counter tasks at 0 V. Nothing moves."""
        info: dict[str, Any] = {}
        if self.ctl is not None:
            info.update(self.ctl.connect().as_dict())
        nd = self.nidaqmx
        from nidaqmx.constants import AcquisitionType, EncoderType, LengthUnits

        try:
            self.ao = nd.Task('usm_driver_ao')
            self.ao.ao_channels.add_ao_voltage_chan(self.ao_channel, min_val=-ANALOG_FULL_SCALE_V,
                                                    max_val=ANALOG_FULL_SCALE_V)
            self.ao.timing.cfg_samp_clk_timing(self.rate_hz, sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
            self.ci = nd.Task('usm_driver_encoder')
            self.ci.ci_channels.add_ci_lin_encoder_chan(self.counter, decoding_type=EncoderType.X_4,
                                                        units=LengthUnits.TICKS, initial_pos=0.0)
            self.ci.timing.cfg_samp_clk_timing(self.rate_hz, source=f'/{self.device}/ao/SampleClock',
                                               sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
            self.ao.write(0.0)
            self.ci.start()              # armed: samples on the AO clock once that runs
            self.ao.start()
            self._zero_counts = float(self.ci.read(timeout=self.read_timeout_s))
        except Exception:
            self._close_tasks()
            if self.ctl is not None:
                self.ctl.close()
            raise
        info.update(device=self.device, ao_channel=self.ao_channel, counter=self.counter, rate_hz=self.rate_hz,
                    watchdog_s=self.watchdog_s, zero_counts=self._zero_counts)
        return info

    def travel_m(self) -> tuple[float, float] | None:
        """The controller's travel in ROS metres (from TMN?/TMX?, relative to the encoder's zero at open).

        The encoder counter starts at the position at open, the GCS position is absolute: the
        travel is shifted by the GCS position at open. None without a controller.
        """
        if self.ctl is None or self.ctl.info is None:
            return None
        here = self.ctl.position_mm()
        from .units import m_from_gcs

        a, b = (m_from_gcs(v, here, self.sign) for v in (self.ctl.info.tmn_mm, self.ctl.info.tmx_mm))
        return min(a, b), max(a, b)

    def read(self) -> float:
        """Wait for the next sample clock edge and return the encoder position [m]."""
        counts = float(self.ci.read(timeout=self.read_timeout_s))
        return m_from_counts(counts, self.resolution_m, self._zero_counts, self.sign)

    def enable(self) -> None:
        """Arm the hardware watchdog: from now on the board forces 0 V if the PC stops writing."""
        from nidaqmx.constants import WatchdogAOExpirState
        from nidaqmx.system.watchdog import AOExpirationState

        self.ao.write(0.0)
        if self.wd is None:
            self.wd = self.nidaqmx.system.WatchdogTask(self.device, task_name='usm_driver_watchdog',
                                                       timeout=self.watchdog_s)
            self.wd.cfg_watchdog_ao_expir_states(
                [AOExpirationState(self.ao_channel, 0.0, WatchdogAOExpirState.VOLTAGE)])
            self.wd.start()
        self._enabled = True

    def write(self, voltage_v: float) -> None:
        """Write the output for the next sample clock edge and reset the watchdog."""
        self.ao.write(self.sign * float(voltage_v) if self._enabled else 0.0)
        if self.wd is not None:
            self.wd.reset_timer()

    def disable(self) -> None:
        """0 V out (deactivate); the tasks keep running and the watchdog stays armed while they do."""
        self._enabled = False
        self.ao.write(0.0)
        if self.wd is not None:
            self.wd.reset_timer()
        if self.ctl is not None:
            self.ctl.halt()

    def estop(self) -> None:
        """0 V on the analog output, ``#24`` to the C-867 (which also disconnects its analog input)."""
        self.ao.write(0.0)
        if self.ctl is not None:
            self.ctl.stop_all()

    def stop(self) -> None:
        """Error/shutdown: 0 V, ``#24`` and servo off on the C-867, tasks stopped (each step best effort)."""
        self._enabled = False
        steps = [lambda: self.ao.write(0.0)]
        if self.ctl is not None:
            if self.ctl.dev is not None:
                self.ctl.dev.errcheck = False      # send-only: a dead link does not hold the stop up
            steps += [self.ctl.stop_all, lambda: self.ctl.servo(False)]
        for step in steps:
            try:
                step()
            except Exception:  # noqa: BLE001
                pass
        self._close_tasks()

    def _close_tasks(self) -> None:
        for name in ('wd', 'ci', 'ao'):
            task = getattr(self, name)
            if task is None:
                continue
            for method in ('stop', 'close'):
                try:
                    getattr(task, method)()
                except Exception:  # noqa: BLE001
                    pass
            setattr(self, name, None)

    def close(self) -> None:
        """Close the tasks and the GCS connection."""
        self._close_tasks()
        if self.ctl is not None:
            self.ctl.close()
