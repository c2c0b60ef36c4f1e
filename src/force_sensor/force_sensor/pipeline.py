"""From backend samples to published force: calibration, checks, filter, tare, stamps. No rclpy.

Per batch of samples (:class:`Batch`, what a backend's ``read()`` returns):

1. **calibrate**: counts (serial) or volts (DAQ) to newtons, :mod:`force_sensor.calibration`;
2. **check**, sample by sample, and latch the first fault (the node then makes an error
   transition and publishes nothing more): ADC overrange (a code at a rail, or the device's
   OVERRANGE flag), beyond the sensor's full scale (``|F| > overrange_fraction * 1500 g``,
   before tare), excitation fault, frozen signal (the raw value unchanged for
   ``frozen_timeout_s`` of device time). A faulty sample and everything after it is dropped;
   :meth:`ForcePipeline.check_stale` adds "no sample for ``stale_timeout_s``";
3. **filter** (optional): a Butterworth low-pass from :func:`scipy.signal.butter`, order 1
   (``first_order``) or 2 (``biquad``), run with :func:`scipy.signal.sosfilt` and its state
   across batches; started at the first sample's value (no start transient);
4. **tare**: subtract the tare offset (after the filter, so a tare causes no filter
   transient). :meth:`ForcePipeline.tare` averages the last ``tare.samples`` unfiltered
   forces and refuses while the tool is in contact (mean more than ``tare.max_contact_n``
   away from the current tare) or while the signal moves (std above ``tare.max_std_n``);
5. **stamp**: device time to ROS time, :class:`StampMapper`.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ear_force_common.daq import NIDAQMX_MODULE_SPEC
from ear_force_common.params import ParamSpec, Schema

from .calibration import N_PER_GRAM_FORCE, Calibration
from .frame import EXCITATION_FAULT, OVERRANGE

FILTERS = ('none', 'first_order', 'biquad')
BACKENDS = ('serial', 'daq')

SCHEMA = Schema('force_sensor', (
    ParamSpec('backend', 'serial', '-', 'serial: a microcontroller streaming frames over USB serial (pyserial); '
              'daq: an NI DAQ analog input (nidaqmx)', choices=BACKENDS, live=False),
    ParamSpec('autostart', False, '-', 'configure and activate at start (ros2 run and the launcher, which have no '
              'lifecycle manager); false: wait for lifecycle transitions', live=False),
    ParamSpec('exit_on_error', False, '-', 'end the process (status 1) after an error transition, so a launcher '
              'without a lifecycle manager sees the failure; false: stay up, unconfigured', live=False),
    ParamSpec('calibration_file', 'calibration/fs1500ns_example.yaml', '-', "the unit's calibration file; "
              'relative paths are looked up under config/ (ear_force_common.params.find_config)', live=False),
    ParamSpec('sample_rate_hz', 1000.0, 'Hz', 'sample rate of the ADC (serial: what the device sends; daq: the '
              'hardware sample clock)', lo=1.0, hi=20000.0, live=False),
    ParamSpec('configure_timeout_s', 1.0, 's', 'configure fails unless a valid sample arrives within this time',
              lo=0.01, hi=30.0, live=False),
    ParamSpec('serial.port', '/dev/ttyACM0', '-', 'serial device of the microcontroller (or the fake pty)',
              live=False),
    ParamSpec('serial.baudrate', 921600, 'Bd', 'UART baud rate (nominal on USB CDC)', lo=9600, hi=12_000_000,
              live=False),
    ParamSpec('serial.read_timeout_s', 0.002, 's', 'pyserial read timeout: how long one read waits for bytes',
              lo=0.0001, hi=0.1, live=False),
    ParamSpec('daq.channel', 'Dev1/ai0', '-', 'NI-DAQmx physical channel', live=False),
    ParamSpec('daq.channel_type', 'voltage', '-', 'voltage: amplifier output on an AI voltage channel; bridge: '
              'the FS1500NS bridge on a bridge input (amplifier.gain must be 1)', choices=('voltage', 'bridge'),
              live=False),
    ParamSpec('daq.terminal', 'diff', '-', 'voltage channel terminal configuration',
              choices=('diff', 'rse', 'nrse', 'pseudo_diff', 'default'), live=False),
    ParamSpec('daq.min_v', -10.0, 'V', 'input range, lower end (bridge: bridge output volts)', live=False),
    ParamSpec('daq.max_v', 10.0, 'V', 'input range, upper end; a reading within 0.1 % of either end counts as '
              'overrange', live=False),
    ParamSpec('daq.excitation_v', 5.0, 'V', 'bridge channel: internal excitation voltage', lo=0.1, hi=10.0,
              live=False),
    ParamSpec('daq.bridge_resistance_ohm', 5000.0, 'ohm', 'bridge channel: nominal bridge resistance',
              lo=1.0, live=False),
    NIDAQMX_MODULE_SPEC,
    ParamSpec('daq.buffer_s', 1.0, 's', 'DAQmx input buffer length', lo=0.01, hi=60.0, live=False),
    ParamSpec('filter.type', 'none', '-', 'low-pass on the force: none, first_order (Butterworth order 1) or '
              'biquad (Butterworth order 2)', choices=FILTERS, live=False),
    ParamSpec('filter.cutoff_hz', 100.0, 'Hz', 'low-pass cut-off (below half the sample rate)', lo=0.01,
              live=False),
    ParamSpec('tare.samples', 500, 'samples', 'tare averages this many of the latest samples', lo=10,
              hi=100_000),
    ParamSpec('tare.max_std_n', 0.01, 'N', 'tare is refused while the std over the window exceeds this (the '
              'signal moves)', lo=0.0, lo_open=True),
    ParamSpec('tare.max_contact_n', 0.1, 'N', 'tare is refused while |force| relative to the current tare '
              'exceeds this (in contact; about the FS1500NS repeatability of +-10 g)', lo=0.0, lo_open=True),
    ParamSpec('tare.at_configure', False, '-', 'configure ends with a tare (waiting for tare.samples samples) and '
              'fails if it is refused: the node never starts untared, in contact or moving', live=False),
    ParamSpec('stale_timeout_s', 0.05, 's', 'no new sample for this long: fault (error transition)', lo=0.002,
              hi=10.0, live=False),
    ParamSpec('frozen_timeout_s', 0.2, 's', 'the raw value unchanged for this long of device time: fault '
              '(a live ADC always has noise)', lo=0.002, hi=60.0, live=False),
    ParamSpec('overrange_fraction', 1.0, '-', 'fault when |force| before tare exceeds this fraction of the '
              "sensor's full scale (1500 g)", lo=0.0, hi=1.5, lo_open=True, live=False),
    ParamSpec('max_loss_fraction', 0.001, '-', 'diagnostics ERROR (no transition) when more than this fraction '
              'of samples was lost or corrupt in the last second; any loss is WARN', lo=0.0, hi=1.0),
))
"""force_sensor's parameters: one source for the node's descriptors, config/force_sensor.yaml and the docs."""


@dataclass
class Batch:
    """Samples from a backend, in order.

    Attributes:
        device_ns: device sample times [ns] (unwrapped, the device's own clock).
        raw: ADC codes (serial) or volts at the ADC input (DAQ).
        flags: per-sample status bits (:mod:`force_sensor.frame`'s OVERRANGE, EXCITATION_FAULT).
        host_ns: the host (ROS) time when the batch was read: every sample arrived at or before it.
    """

    device_ns: np.ndarray
    raw: np.ndarray
    flags: np.ndarray
    host_ns: int

    def __len__(self) -> int:
        return len(self.raw)

    @classmethod
    def empty(cls, host_ns: int = 0) -> Batch:
        """A batch with no samples."""
        return cls(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.uint8), host_ns)


class LowPass:
    """Butterworth low-pass of order 1 or 2 (scipy), state kept across calls; 'none' passes through."""

    def __init__(self, kind: str, cutoff_hz: float, sample_rate_hz: float) -> None:
        if kind not in FILTERS:
            raise ValueError(f'filter.type = {kind!r} is unknown; allowed: {", ".join(FILTERS)}')
        if kind != 'none' and not 0 < cutoff_hz < sample_rate_hz / 2:
            raise ValueError(f'filter.cutoff_hz = {cutoff_hz:g} must be in (0, {sample_rate_hz / 2:g}) '
                             f'(half the sample rate {sample_rate_hz:g} Hz)')
        self.kind = kind
        self.sos = None if kind == 'none' else signal.butter(
            1 if kind == 'first_order' else 2, cutoff_hz, btype='low', fs=sample_rate_hz, output='sos')
        self.zi: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter the next samples."""
        if self.sos is None or len(x) == 0:
            return x
        if self.zi is None:
            self.zi = signal.sosfilt_zi(self.sos) * x[0]
        y, self.zi = signal.sosfilt(self.sos, x, zi=self.zi)
        return y


class StampMapper:
    """Device sample time to host (ROS) time: ``stamp = device_time + offset``.

    Every sample reached the host at or before the host time of the read that returned
    it, so ``host_read_ns - device_ns`` of a batch's last sample is an upper bound of the
    true offset plus the transport latency. The offset is the running minimum of that
    bound (the read with the least latency wins), allowed to rise by at most
    ``max_drift_ppm`` of elapsed device time so that it follows a device clock slower
    than the host's. A bound that stays more than ``resync_s`` above the estimate for
    ``resync_hold_s`` of device time (the host clock was stepped, or the device
    restarted) resets it; a transient delay (a USB or scheduling hiccup: the batches
    after it are on time again) does not. So stamps are never later than the arrival of
    the sample, track clock drift, and are kept non-decreasing.
    """

    def __init__(self, max_drift_ppm: float = 200.0, resync_s: float = 0.05, resync_hold_s: float = 1.0) -> None:
        self.max_drift = max_drift_ppm * 1e-6
        self.resync_ns = int(resync_s * 1e9)
        self.hold_ns = int(resync_hold_s * 1e9)
        self.above_since_ns: int | None = None
        self.offset_ns: int | None = None
        self.last_device_ns = 0
        self.last_stamp_ns = -1
        self.resyncs = 0
        self.latency_ns = 0        # host_read - stamp of the latest batch's last sample

    def map(self, device_ns: np.ndarray, host_ns: int) -> np.ndarray:
        """Stamps [ns, int64] for one batch's device times, read at ``host_ns``."""
        if len(device_ns) == 0:
            return np.zeros(0, np.int64)
        bound = host_ns - int(device_ns[-1])
        if self.offset_ns is None:
            self.offset_ns = bound
        else:
            last = int(device_ns[-1])
            allowed = self.offset_ns + int(self.max_drift * max(last - self.last_device_ns, 0))
            if bound - allowed <= self.resync_ns:
                self.above_since_ns = None
            elif self.above_since_ns is None:
                self.above_since_ns = last
            if self.above_since_ns is not None and last - self.above_since_ns >= self.hold_ns:
                self.resyncs += 1
                self.above_since_ns = None
                self.offset_ns = bound
            else:
                self.offset_ns = min(allowed, bound)
        self.last_device_ns = int(device_ns[-1])
        stamps = device_ns.astype(np.int64) + self.offset_ns
        stamps = np.maximum(stamps, self.last_stamp_ns)       # non-decreasing
        self.last_stamp_ns = int(stamps[-1])
        self.latency_ns = host_ns - self.last_stamp_ns
        return stamps


@dataclass
class TareResult:
    """The answer to a tare request."""

    accepted: bool
    message: str
    offset_n: float


@dataclass
class Output:
    """The samples of one batch that may be published (those before a fault, if one occurred)."""

    stamps_ns: np.ndarray
    force_n: np.ndarray
    fault: str | None = None


@dataclass
class PipelineStats:
    """Counts since configure."""

    samples: int = 0
    passed: int = 0            # samples that passed the checks (published if the node is active)
    overrange: int = 0
    tares: int = 0
    tares_refused: int = 0
    last_raw: float = float('nan')
    last_force_n: float = float('nan')


@dataclass
class PipelineConfig:
    """The pipeline's settings (from :data:`SCHEMA`)."""

    sample_rate_hz: float = 1000.0
    filter_type: str = 'none'
    cutoff_hz: float = 100.0
    tare_samples: int = 500
    tare_max_std_n: float = 0.01
    tare_max_contact_n: float = 0.1
    stale_timeout_s: float = 0.05
    frozen_timeout_s: float = 0.2
    overrange_fraction: float = 1.0

    @classmethod
    def from_params(cls, p: dict) -> PipelineConfig:
        """From resolved :data:`SCHEMA` values."""
        return cls(p['sample_rate_hz'], p['filter.type'], p['filter.cutoff_hz'], p['tare.samples'],
                   p['tare.max_std_n'], p['tare.max_contact_n'], p['stale_timeout_s'], p['frozen_timeout_s'],
                   p['overrange_fraction'])


class ForcePipeline:
    """Calibrated, checked, filtered, tared and stamped force from backend batches.

    Thread-safe between one caller of :meth:`process` (the reader thread) and callers of
    :meth:`tare` / :meth:`check_stale` (the executor).

    Args:
        cal: the unit's calibration.
        raw_unit: 'counts' (serial backend) or 'V' (DAQ).
        cfg: settings.
    """

    def __init__(self, cal: Calibration, raw_unit: str, cfg: PipelineConfig) -> None:
        if raw_unit not in ('counts', 'V'):
            raise ValueError(f'raw_unit = {raw_unit!r}; allowed: counts, V')
        self.cal = cal
        self.raw_unit = raw_unit
        self.cfg = cfg
        self.filter = LowPass(cfg.filter_type, cfg.cutoff_hz, cfg.sample_rate_hz)
        self.mapper = StampMapper()
        self.stats = PipelineStats()
        self.limit_n = cfg.overrange_fraction * cal.full_scale_n
        self.offset_n = 0.0
        self.window: deque[float] = deque(maxlen=cfg.tare_samples)
        self.fault: str | None = None
        self.last_host_mono_ns: int | None = None
        self.frozen_since_ns: int | None = None
        self.frozen_value: float | None = None
        self.lock = threading.Lock()

    # -- per batch ----------------------------------------------------------------------------------
    def process(self, batch: Batch, host_mono_ns: int) -> Output:
        """Run one batch; ``host_mono_ns`` is the monotonic time of the read (for stale detection)."""
        if self.fault is not None:
            return Output(np.zeros(0, np.int64), np.zeros(0), self.fault)
        n = len(batch)
        if n == 0:
            return Output(np.zeros(0, np.int64), np.zeros(0))
        raw = np.asarray(batch.raw, dtype=float)
        force = self.cal.newtons_from_counts(raw) if self.raw_unit == 'counts' else self.cal.newtons_from_volts(raw)
        bad_at, reason = self._first_fault(batch, raw, force)
        good = n if bad_at is None else bad_at
        with self.lock:
            self.last_host_mono_ns = host_mono_ns
            self.stats.samples += n
            if good:
                self.window.extend(force[:good].tolist())
                self.stats.last_raw = float(raw[good - 1])
            if reason is not None:
                self.fault = reason
            offset = self.offset_n
        out = self.filter(force[:good]) - offset
        stamps = self.mapper.map(np.asarray(batch.device_ns[:good], dtype=np.int64), batch.host_ns)
        self.stats.passed += good
        if good:
            self.stats.last_force_n = float(out[-1])
        return Output(stamps, out, reason)

    def _first_fault(self, batch: Batch, raw: np.ndarray, force: np.ndarray) -> tuple[int | None, str | None]:
        flags = np.asarray(batch.flags)
        over = (flags & OVERRANGE) != 0
        if self.raw_unit == 'counts':
            over |= self.cal.at_rail(raw)
        beyond = np.abs(force) > self.limit_n
        excitation = (flags & EXCITATION_FAULT) != 0
        frozen_at = self._frozen(raw, np.asarray(batch.device_ns, dtype=np.int64))
        candidates = []
        if over.any():
            i = int(np.argmax(over))
            candidates.append((i, f'ADC overrange at raw {raw[i]:g} {self.raw_unit} (a rail or the device flag): '
                                  'the force is not measurable'))
        if beyond.any():
            i = int(np.argmax(beyond))
            candidates.append((i, f'force {force[i]:.3f} N beyond {self.limit_n:.3f} N '
                                  f'({self.cfg.overrange_fraction:g} x full scale {self.cal.full_scale_g:g} g)'))
        if excitation.any():
            i = int(np.argmax(excitation))
            candidates.append((i, 'bridge excitation fault reported by the device'))
        if frozen_at is not None:
            candidates.append((frozen_at, f'frozen signal: raw value {raw[frozen_at]:g} unchanged for '
                                          f'{self.cfg.frozen_timeout_s:g} s'))
        if not candidates:
            return None, None
        i, reason = min(candidates)
        self.stats.overrange += int((over | beyond).sum())
        return i, reason

    def _frozen(self, raw: np.ndarray, dev_ns: np.ndarray) -> int | None:
        """Index of the first sample at which the raw value has been constant for frozen_timeout_s."""
        n = len(raw)
        changed = np.empty(n, bool)
        changed[0] = self.frozen_value is None or raw[0] != self.frozen_value
        changed[1:] = raw[1:] != raw[:-1]
        last_change = np.where(changed, np.arange(n), -1)
        np.maximum.accumulate(last_change, out=last_change)
        since = self.frozen_since_ns if self.frozen_since_ns is not None else int(dev_ns[0])
        run_start = np.where(last_change >= 0, dev_ns[np.maximum(last_change, 0)], since)
        self.frozen_value = float(raw[-1])
        self.frozen_since_ns = int(run_start[-1])
        late = (dev_ns - run_start) >= int(self.cfg.frozen_timeout_s * 1e9)
        return int(np.argmax(late)) if late.any() else None

    def check_stale(self, host_mono_ns: int) -> str | None:
        """Latch and return a stale fault if no sample has been read for stale_timeout_s (else the current fault)."""
        with self.lock:
            if self.fault is None and self.last_host_mono_ns is not None:
                age = (host_mono_ns - self.last_host_mono_ns) * 1e-9
                if age > self.cfg.stale_timeout_s:
                    self.fault = (f'stale signal: no sample for {age * 1e3:.0f} ms '
                                  f'(stale_timeout_s {self.cfg.stale_timeout_s:g})')
            return self.fault

    # -- tare ---------------------------------------------------------------------------------------
    def tare(self, samples: int | None = None, max_std_n: float | None = None,
             max_contact_n: float | None = None) -> TareResult:
        """Zero the force on the mean of the latest samples, if the tool is at rest and free.

        Args default to the configuration; the node passes the live parameter values.
        """
        samples = samples or self.cfg.tare_samples
        max_std_n = max_std_n or self.cfg.tare_max_std_n
        max_contact_n = max_contact_n or self.cfg.tare_max_contact_n
        with self.lock:
            if self.fault is not None:
                self.stats.tares_refused += 1
                return TareResult(False, f'refused: sensor fault ({self.fault})', self.offset_n)
            if self.window.maxlen != samples:
                self.window = deque(self.window, maxlen=samples)
            if len(self.window) < samples:
                self.stats.tares_refused += 1
                return TareResult(False, f'refused: only {len(self.window)} of {samples} samples collected yet',
                                  self.offset_n)
            w = np.fromiter(self.window, float, len(self.window))
            mean, std = float(w.mean()), float(w.std())
            if abs(mean - self.offset_n) > max_contact_n:
                self.stats.tares_refused += 1
                return TareResult(False, f'refused: in contact? force {mean - self.offset_n:+.4f} N relative to '
                                  f'the current tare exceeds {max_contact_n:g} N (retract the tool; '
                                  f'{max_contact_n / N_PER_GRAM_FORCE:.0f} g)', self.offset_n)
            if std > max_std_n:
                self.stats.tares_refused += 1
                return TareResult(False, f'refused: signal moving, std {std:.4f} N over {samples} samples exceeds '
                                  f'{max_std_n:g} N', self.offset_n)
            old, self.offset_n = self.offset_n, mean
            self.stats.tares += 1
        return TareResult(True, f'tared: offset {mean:+.5f} N (was {old:+.5f} N), std {std:.5f} N over {samples} '
                          'samples', mean)


def markdown() -> str:
    """The parameter table of docs/force_sensor.md, generated from :data:`SCHEMA`."""
    lines = ['| parameter | default | unit | allowed | live | description |', '|---|---|---|---|---|---|']
    for spec in SCHEMA.specs:
        if isinstance(spec.default, bool):
            default, allowed = str(spec.default).lower(), 'true, false'
        elif isinstance(spec.default, str) and not spec.choices:
            default, allowed = spec.default, 'text'
        else:
            default, allowed = spec.default, spec.range_text()
        desc = spec.description.replace('|', '\\|')
        lines.append(f'| `{spec.name}` | `{default}` | {spec.unit} | {allowed} | '
                     f'{"yes" if spec.live else "unconfigured only"} | {desc} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(markdown(), end='')
