"""DAQ backend: an NI DAQ analog input read with nidaqmx, hardware-timed at the sample rate.

A continuous task on one channel: a voltage channel (the amplifier's output) or a bridge
channel (the FS1500NS bridge directly, excited by the DAQ; values in V/V times the
excitation = bridge volts, so the calibration's amplifier gain must be 1). The sample
clock is the DAQ's own, so sample k's device time is ``k / rate`` from the task start
and :class:`~force_sensor.pipeline.StampMapper` maps it to ROS time like the serial
device's timestamps. A reading within 0.1 % of the configured range's ends is flagged
OVERRANGE (DAQmx clips there). A buffer overrun (DAQmx error -200279) is raised: samples
were lost and the stream cannot tell how many.

Tested only against a fake ``nidaqmx.Task`` at the API boundary (no NI driver or device
here); untested on hardware.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .frame import OVERRANGE
from .pipeline import Batch
from .serial_backend import BackendError

TIMEOUT_ERROR = -200284      # DAQmx: some or all requested samples were not acquired in time
OVERRUN_ERROR = -200279      # DAQmx: samples no longer available (input buffer overrun)
TERMINALS = {'diff': 'DIFF', 'rse': 'RSE', 'nrse': 'NRSE', 'pseudo_diff': 'PSEUDO_DIFF', 'default': 'DEFAULT'}


class DaqBackend:
    """nidaqmx continuous analog input.

    Args:
        channel: physical channel, e.g. ``Dev1/ai0``.
        channel_type: 'voltage' or 'bridge'.
        min_v, max_v: input range [V] (bridge: bridge output volts).
        terminal: voltage channel terminal configuration (``TERMINALS``).
        excitation_v, bridge_resistance_ohm: bridge channel only.
        sample_rate_hz: the hardware sample clock.
        buffer_s: DAQmx input buffer length.
        read_timeout_s: how long one read waits for the next sample.
        now_ns: the host (ROS) clock.
        task_factory: builds the task; ``nidaqmx.Task`` by default (tests pass a fake).
    """

    raw_unit = 'V'

    def __init__(self, channel: str, channel_type: str = 'voltage', min_v: float = -10.0, max_v: float = 10.0,
                 terminal: str = 'diff', excitation_v: float = 5.0, bridge_resistance_ohm: float = 5000.0,
                 sample_rate_hz: float = 1000.0, buffer_s: float = 1.0, read_timeout_s: float = 0.01,
                 now_ns: Callable[[], int] = time.time_ns, task_factory: Callable[[], Any] | None = None) -> None:
        if channel_type not in ('voltage', 'bridge'):
            raise ValueError(f'daq.channel_type = {channel_type!r}; allowed: voltage, bridge')
        if terminal not in TERMINALS:
            raise ValueError(f'daq.terminal = {terminal!r}; allowed: {", ".join(TERMINALS)}')
        if not min_v < max_v:
            raise ValueError(f'daq.min_v = {min_v:g} must be below daq.max_v = {max_v:g}')
        self.channel, self.channel_type, self.terminal = channel, channel_type, terminal
        self.min_v, self.max_v = min_v, max_v
        self.excitation_v, self.bridge_resistance_ohm = excitation_v, bridge_resistance_ohm
        self.rate = sample_rate_hz
        self.period_ns = round(1e9 / sample_rate_hz)
        self.buffer = max(int(sample_rate_hz * buffer_s), 2)
        self.read_timeout_s = read_timeout_s
        self.now_ns = now_ns
        self.task_factory = task_factory
        self.task: Any = None
        self.k = 0
        self.timeouts = 0
        margin = 1e-3 * (max_v - min_v)
        self.lo_flag, self.hi_flag = min_v + margin, max_v - margin

    @property
    def name(self) -> str:
        """What the diagnostics and messages call the device."""
        return f'daq {self.channel} ({self.channel_type})'

    def open(self) -> None:
        """Create, configure and start the task (raises :class:`BackendError`)."""
        import nidaqmx
        from nidaqmx import constants as c

        factory = self.task_factory or nidaqmx.Task
        try:
            task = factory()
        except Exception as exc:  # noqa: BLE001 - DaqNotFoundError, DaqError, OSError: all mean "no device"
            raise BackendError(f'{self.name}: cannot create a DAQmx task: {exc}') from None
        try:
            if self.channel_type == 'voltage':
                task.ai_channels.add_ai_voltage_chan(
                    self.channel, terminal_config=getattr(c.TerminalConfiguration, TERMINALS[self.terminal]),
                    min_val=self.min_v, max_val=self.max_v, units=c.VoltageUnits.VOLTS)
            else:
                task.ai_channels.add_ai_bridge_chan(
                    self.channel, min_val=self.min_v / self.excitation_v, max_val=self.max_v / self.excitation_v,
                    units=c.BridgeUnits.VOLTS_PER_VOLT, bridge_config=c.BridgeConfiguration.FULL_BRIDGE,
                    voltage_excit_source=c.ExcitationSource.INTERNAL, voltage_excit_val=self.excitation_v,
                    nominal_bridge_resistance=self.bridge_resistance_ohm)
            task.timing.cfg_samp_clk_timing(self.rate, sample_mode=c.AcquisitionType.CONTINUOUS,
                                            samps_per_chan=self.buffer)
            task.start()
        except Exception as exc:  # noqa: BLE001
            task.close()
            raise BackendError(f'{self.name}: cannot configure the task: {exc}') from None
        self.task = task
        self.k = 0

    def read(self) -> Batch:
        """The samples acquired so far (waits up to read_timeout_s for the next one)."""
        import nidaqmx

        if self.task is None:
            raise BackendError(f'{self.name} is not open')
        try:
            values = list(self.task.read(number_of_samples_per_channel=1, timeout=self.read_timeout_s))
            more = int(self.task.in_stream.avail_samp_per_chan)     # explicit: READ_ALL_AVAILABLE's meaning
            if more > 0:                                            # depends on the driver version
                values += list(self.task.read(number_of_samples_per_channel=more, timeout=0.0))
        except nidaqmx.errors.DaqError as exc:
            if exc.error_code == TIMEOUT_ERROR:
                self.timeouts += 1
                return Batch.empty(self.now_ns())
            if exc.error_code == OVERRUN_ERROR:
                raise BackendError(f'{self.name}: DAQmx input buffer overrun, samples lost ({exc.error_code})') \
                    from None
            raise BackendError(f'{self.name}: read failed: {exc}') from None
        host = self.now_ns()
        v = np.asarray(values, dtype=float)
        if self.channel_type == 'bridge':
            v = v * self.excitation_v
        flags = np.where((v <= self.lo_flag) | (v >= self.hi_flag), OVERRANGE, 0).astype(np.uint8)
        dev = (self.k + np.arange(len(v), dtype=np.int64)) * self.period_ns
        self.k += len(v)
        return Batch(dev, v, flags, host)

    def counters(self) -> dict[str, Any]:
        """Counters for diagnostics."""
        return {'samples': self.k, 'read_timeouts': self.timeouts}

    def close(self) -> None:
        """Stop and release the task (idempotent)."""
        task, self.task = self.task, None
        if task is not None:
            try:
                task.stop()
            finally:
                task.close()
