"""force_sensor: frame format, calibration, tare, filter, checks, stamps, the backends, and the lifecycle node."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from ear_force_common.params import find_config, load_ros_params
from ear_force_fakes.fake_sensor import FakeSerialSensor
from force_sensor import frame as fr
from force_sensor.calibration import (
    FS1500NS_FULL_SCALE_N,
    N_PER_GRAM_FORCE,
    Calibration,
    CalibrationError,
)
from force_sensor.daq_backend import OVERRUN_ERROR, TIMEOUT_ERROR, DaqBackend
from force_sensor.pipeline import SCHEMA, Batch, ForcePipeline, LowPass, PipelineConfig, StampMapper
from force_sensor.serial_backend import BackendError, SerialBackend

pytestmark = pytest.mark.serial     # fake devices timed on wall time: not beside another worker

EXAMPLE = find_config('calibration/fs1500ns_example.yaml')
# The DS1104-style chain of the simulation: datasheet sensor, amplifier gain 100, 16-bit +-10 V ADC.
DS1104 = Calibration('DATASHEET', '2026-12-14', amplifier_gain=100.0, adc_volts_per_count=20.0 / 65536,
                     adc_min_count=-32768, adc_max_count=32767)


def frames_bytes(seqs: list[int], raw: int = 1000) -> bytes:
    return b''.join(fr.encode(fr.Frame(s, s * 1000, raw + s)) for s in seqs)


# -- frame ------------------------------------------------------------------------------------------

def test_crc_is_ccitt_false() -> None:
    assert fr.crc16(b'123456789') == 0x29B1
    assert fr.FRAME_SIZE == 16


def test_frame_round_trip_with_wraps() -> None:
    sent = [fr.Frame(65534, 2**32 - 1500, -(2**23), 0), fr.Frame(65535, 2**32 - 500, 2**23 - 1, fr.OVERRANGE),
            fr.Frame(0, 500, 12345, fr.TX_OVERFLOW), fr.Frame(1, 1500, -7, 0)]
    dec = fr.StreamDecoder()
    got, times = dec.feed(b''.join(fr.encode(f) for f in sent))
    assert got == sent
    assert np.diff(times).tolist() == [1000, 1000, 1000]       # device time unwrapped across 2^32 us
    assert dec.stats.lost == 0 and dec.stats.corrupt == 0 and dec.stats.garbage_bytes == 0
    assert dec.stats.device_overflows == 1


def test_partial_feeds_byte_by_byte() -> None:
    dec = fr.StreamDecoder()
    out = []
    for b in frames_bytes(list(range(5))):
        out += dec.feed(bytes([b]))[0]
    assert [f.seq for f in out] == [0, 1, 2, 3, 4]
    assert dec.stats.garbage_bytes == 0


def test_bad_crc_counted_and_resynced() -> None:
    data = bytearray(frames_bytes([0, 1, 2, 3]))
    data[16 + 9] ^= 0x40                       # flip a bit in frame 1's raw value
    dec = fr.StreamDecoder()
    got, _ = dec.feed(bytes(data))
    assert [f.seq for f in got] == [0, 2, 3]
    assert dec.stats.corrupt == 1
    assert dec.stats.lost == 1 and dec.stats.gaps == 1       # its sample is lost, and said so


def test_resync_after_garbage_with_false_sync() -> None:
    junk = b'\x00\xff\xa5\x5a\x01\x02\x03garbage\xa5'       # holds a false sync
    dec = fr.StreamDecoder()
    got, _ = dec.feed(junk + frames_bytes([7, 8]) + b'\x13\x37' + frames_bytes([9]))
    assert [f.seq for f in got] == [7, 8, 9]
    assert dec.stats.corrupt == 1                            # the false sync failed its CRC
    assert dec.stats.garbage_bytes == len(junk) + 2
    assert dec.stats.lost == 0


def test_gaps_counted() -> None:
    dec = fr.StreamDecoder()
    dec.feed(frames_bytes([0, 1, 2, 5, 6, 65535]))
    dec.feed(frames_bytes([0, 1]))                           # 65535 -> 0 is no gap
    assert dec.stats.lost == 2 + (65535 - 7) and dec.stats.gaps == 2
    assert dec.stats.frames == 8


# -- calibration ------------------------------------------------------------------------------------

def test_counts_to_newtons_with_datasheet_numbers() -> None:
    # 300 g at 0.12 mV/g = 36 mV; x100 = 3.6 V; on a 16-bit +-10 V ADC = 3.6 / 305.18 uV = 11796.5 codes.
    counts = 0.036 * 100 / (20 / 65536)
    assert counts == pytest.approx(11796.48, abs=0.01)
    assert DS1104.newtons_from_counts(counts) == pytest.approx(300 * 9.80665e-3, rel=1e-12)
    lsb_n = DS1104.newtons_from_counts(1) - DS1104.newtons_from_counts(0)
    assert lsb_n == pytest.approx(0.2494e-3, rel=1e-3)                  # 0.25 mN per code
    assert FS1500NS_FULL_SCALE_N == pytest.approx(14.709975)
    # Null offset +15 mV (the datasheet's limit) reads as 125 g until the file's offset removes it.
    with_offset = Calibration('U1', '2026-01-02', offset_mv=15.0, amplifier_gain=100.0,
                              adc_volts_per_count=20.0 / 65536)
    assert with_offset.offset_n == pytest.approx(125 * N_PER_GRAM_FORCE)
    assert with_offset.newtons_from_volts((36 + 15) * 1e-3 * 100) == pytest.approx(300 * N_PER_GRAM_FORCE)
    # The same chain as the simulated sensor (config/membrane_sim.yaml's sensor.gain_v_per_n).
    sim = load_ros_params(find_config('membrane_sim.yaml'), 'membrane_sim')
    assert 1.0 / DS1104.newtons_per_volt == pytest.approx(sim['sensor.gain_v_per_n'], rel=1e-3)
    # Gain 100 on +-10 V rails at 8.17 N (833 g), below the sensor's 1500 g: clipped there.
    assert DS1104.newtons_from_counts(32767) == pytest.approx(8.1719, abs=1e-4)
    assert DS1104.counts_from_newtons(9.0) == 32767 and DS1104.at_rail(DS1104.counts_from_newtons(9.0))
    # Round trip through codes within half an LSB.
    f = np.linspace(-1.0, 8.0, 101)
    assert np.abs(DS1104.newtons_from_counts(DS1104.counts_from_newtons(f)) - f).max() <= lsb_n / 2 + 1e-12


def test_calibration_file_loaded(tmp_path: Path) -> None:
    ex = Calibration.from_file(EXAMPLE)
    assert ex.serial_number.startswith('EXAMPLE') and ex.adc_max_count == 2**23 - 1
    p = tmp_path / 'unit.yaml'
    p.write_text('serial_number: 4711\ndate: 2026-11-30\nsensor: {sensitivity_mv_per_g: 0.118, offset_mv: -4.5, '
                 'excitation_v: 5.0, polarity: -1}\namplifier: {gain: 100}\n'
                 'adc: {volts_per_count: 0.00030517578125, min_count: -32768, max_count: 32767}\n')
    cal = Calibration.from_file(p)
    assert (cal.serial_number, cal.date, cal.polarity, cal.amplifier_gain) == ('4711', '2026-11-30', -1, 100.0)
    # -4.5 mV offset, inverted: a bridge output of -(36 mV) - 4.5 mV... reads +36 mV / 0.118 mV/g.
    v_adc = (-0.036 - 0.0045) * 100
    assert cal.newtons_from_volts(v_adc) == pytest.approx(0.036 / 0.118e-3 * N_PER_GRAM_FORCE * 1e-3 * 1e3)


@pytest.mark.parametrize('text, expect', [
    ('serial_number: [unclosed\n', 'not valid YAML'),
    ('- a list\n', 'not a calibration file'),
    ('date: 2026-01-01\nsensor: {sensitivity_mv_per_g: 0.12, offset_mv: 0}\namplifier: {gain: 1}\n'
     'adc: {volts_per_count: 1.0e-6}\n', 'serial_number is missing'),
    ('serial_number: A\ndate: 2026-01-01\nsensor: {offset_mv: 0}\namplifier: {gain: 1}\n'
     'adc: {volts_per_count: 1.0e-6}\n', 'sensitivity_mv_per_g is missing'),
    ('serial_number: A\ndate: 2026-01-01\nsensor: {sensitivity_mv_per_g: 1.2, offset_mv: 0}\n'
     'amplifier: {gain: 1}\nadc: {volts_per_count: 1.0e-6}\n', 'not within 50 %'),
    ('serial_number: A\ndate: yesterday\nsensor: {sensitivity_mv_per_g: 0.12, offset_mv: 0}\n'
     'amplifier: {gain: 1}\nadc: {volts_per_count: 1.0e-6}\n', 'not an ISO date'),
    ('serial_number: A\ndate: 2026-01-01\nsensor: {sensitivity_mv_per_g: 0.12, offset_mv: 0, gain: 3}\n'
     'amplifier: {gain: 1}\nadc: {volts_per_count: 1.0e-6}\n', 'unknown key sensor.gain'),
    ('serial_number: A\ndate: 2026-01-01\nsensor: {sensitivity_mv_per_g: 0.12, offset_mv: 0}\n'
     'amplifier: {gain: -2}\nadc: {volts_per_count: 1.0e-6}\n', 'amplifier_gain = -2.0 must be a positive'),
])
def test_bad_calibration_file_one_line_error(tmp_path: Path, text: str, expect: str) -> None:
    p = tmp_path / 'bad.yaml'
    p.write_text(text)
    with pytest.raises(CalibrationError) as err:
        Calibration.from_file(p)
    msg = str(err.value)
    assert expect in msg and str(p) in msg and '\n' not in msg
    with pytest.raises(CalibrationError, match='cannot read calibration file'):
        Calibration.from_file(tmp_path / 'missing.yaml')


# -- pipeline: tare, filter, checks, stamps ---------------------------------------------------------

def make_pipeline(**cfg: object) -> ForcePipeline:
    return ForcePipeline(DS1104, 'V', PipelineConfig(**cfg))


def batch_of(force_n: np.ndarray, k0: int = 0, cal: Calibration = DS1104, host_ns: int | None = None) -> Batch:
    dev = (k0 + np.arange(len(force_n), dtype=np.int64)) * 1_000_000
    host = int(dev[-1]) + 10**9 + 200_000 if host_ns is None else host_ns
    return Batch(dev, np.asarray(cal.volts_from_newtons(force_n)), np.zeros(len(force_n), np.uint8), host)


def test_tare_accepted_at_rest_refused_in_contact_and_moving() -> None:
    rng = np.random.default_rng(1)
    pl = make_pipeline(tare_samples=500)
    pl.process(batch_of(0.03 + 0.0005 * rng.standard_normal(300)), 0)
    res = pl.tare()
    assert not res.accepted and 'only 300 of 500' in res.message
    pl.process(batch_of(0.03 + 0.0005 * rng.standard_normal(500), 300), 0)
    res = pl.tare()
    assert res.accepted and res.offset_n == pytest.approx(0.03, abs=1e-4)
    out = pl.process(batch_of(np.full(10, 0.03), 800), 0)
    assert out.force_n == pytest.approx(np.full(10, 0.03 - res.offset_n), abs=1e-12)   # minus the tare
    assert np.abs(out.force_n).max() < 1e-4                                  # ~0 (the mean of 500 noisy samples)
    # In contact: 0.25 N against the tool, quite still: refused, tare unchanged.
    pl.process(batch_of(0.28 + 0.0005 * rng.standard_normal(500), 810), 0)
    res = pl.tare()
    assert not res.accepted and 'in contact' in res.message and pl.offset_n == pytest.approx(0.03, abs=1e-4)
    # Moving: a 0.05 N, 5 Hz wobble around the rest value: refused as moving.
    t = np.arange(500) * 1e-3
    pl.process(batch_of(0.03 + 0.05 * np.sin(2 * np.pi * 5 * t), 1310), 0)
    res = pl.tare()
    assert not res.accepted and 'moving' in res.message
    assert pl.stats.tares == 1 and pl.stats.tares_refused == 3


@pytest.mark.parametrize('kind, expect_gain', [('first_order', 0.0995), ('biquad', 0.01)])
def test_low_pass(kind: str, expect_gain: float) -> None:
    fs, fc = 1000.0, 10.0
    lp = LowPass(kind, fc, fs)
    t = np.arange(4000) / fs
    x = 1.0 + np.sin(2 * np.pi * 100.0 * t)                 # DC + a decade above the cut-off
    y = np.concatenate([lp(x[i:i + 7]) for i in range(0, len(x), 7)])     # in chunks, state carried
    assert y[0] == pytest.approx(1.0, abs=0.05)              # starts at the first value: no transient
    tail = y[2000:]
    assert tail.mean() == pytest.approx(1.0, abs=1e-3)       # unity DC gain
    gain = (tail.max() - tail.min()) / 2
    assert gain == pytest.approx(expect_gain, rel=0.1)       # -20 dB/decade, -40 dB/decade
    assert LowPass('none', fc, fs)(x) is x
    with pytest.raises(ValueError, match='half the sample rate'):
        LowPass('biquad', 600.0, fs)


def test_overrange_rail_flag_and_full_scale() -> None:
    pl = ForcePipeline(DS1104, 'counts', PipelineConfig())
    counts = np.array([100, 200, 32767, 300], float)
    out = pl.process(Batch(np.arange(4) * 10**6, counts, np.zeros(4, np.uint8), 10**9), 0)
    assert len(out.force_n) == 2 and 'ADC overrange' in out.fault       # the samples before it go out
    assert len(pl.process(batch_of(np.zeros(3), 4), 0).force_n) == 0    # latched
    pl = ForcePipeline(DS1104, 'counts', PipelineConfig())
    flags = np.array([0, fr.OVERRANGE, 0], np.uint8)
    assert 'ADC overrange' in pl.process(Batch(np.arange(3) * 10**6, np.ones(3), flags, 10**9), 0).fault
    pl = make_pipeline(overrange_fraction=0.5)                             # 7.35 N
    out = pl.process(batch_of(np.array([1.0, 7.0, 7.5, 1.0])), 0)
    assert len(out.force_n) == 2 and 'beyond 7.355 N' in out.fault and pl.stats.overrange == 1


def test_stale_and_frozen_detection() -> None:
    rng = np.random.default_rng(2)
    pl = make_pipeline(stale_timeout_s=0.05)
    pl.process(batch_of(0.01 * rng.standard_normal(10)), host_mono_ns=1_000_000_000)
    assert pl.check_stale(1_040_000_000) is None
    assert 'no sample for 60 ms' in pl.check_stale(1_060_000_000)
    # Frozen: a value that repeats for 0.2 s of device time, arriving over several batches.
    pl = make_pipeline(frozen_timeout_s=0.2)
    pl.process(batch_of(0.01 * rng.standard_normal(50)), 0)
    outs = [pl.process(batch_of(np.full(64, 0.02), 50 + 64 * i), 0) for i in range(4)]
    published = sum(len(o.force_n) for o in outs)
    assert published == 200 and outs[3].fault.startswith('frozen signal')    # 200 equal samples = 0.2 s


def test_stamp_mapper_tracks_latency_and_drift() -> None:
    rng = np.random.default_rng(3)
    m = StampMapper(max_drift_ppm=200)
    true_offset = 5_000_000_000
    stamps_all, errors = [], []
    for i in range(2000):                                   # 2000 batches of 5 samples: 10 s
        dev = (5 * i + np.arange(5, dtype=np.int64)) * 1_000_000
        drift = int(dev[-1] * 100e-6)                       # the device clock 100 ppm slow
        host = true_offset + int(dev[-1]) + drift + 100_000 + int(rng.exponential(400_000))
        s = m.map(dev, host)
        assert s[-1] <= host                                 # never later than the sample's arrival
        stamps_all.append(s)
        errors.append(s[-1] - (true_offset + dev[-1] + drift))
    stamps = np.concatenate(stamps_all)
    assert (np.diff(stamps) >= 0).all()
    err = np.asarray(errors[200:])
    assert 0 <= err.min() and err.max() < 400_000            # within 0.4 ms of the true sample time
    # A 300 ms hiccup (late batch, then on time again) moves nothing: no resync, stamps stay on the grid.
    k = 10_000
    late = m.map(np.array([k * 1_000_000], np.int64), true_offset + k * 1_000_000 + int(k * 1e6 * 100e-6) + 300_000_000)
    assert m.resyncs == 0 and late[0] - (true_offset + k * 1_000_000) < 2_000_000
    # A host clock step of 1 s forwards: followed after resync_hold_s (1 s), not at 200 ppm (5000 s).
    for i in range(1, 1200):
        dev = np.array([(k + i) * 1_000_000], np.int64)
        s = m.map(dev, true_offset + 10**9 + int(dev[0]) + int(dev[0] * 100e-6) + 200_000)
    assert m.resyncs == 1 and abs(s[0] - (true_offset + 10**9 + int(dev[0] * 1.0001))) < 1_000_000


def test_docs_parameter_table_current() -> None:
    from force_sensor.pipeline import markdown

    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'force_sensor.md').read_text()
    assert markdown() in doc, 'regenerate the table: python -m force_sensor.pipeline'


def test_schema_and_config_file_agree() -> None:
    values = load_ros_params(find_config('force_sensor.yaml'), 'force_sensor')
    resolved = SCHEMA.resolve(values)                      # every key known, every value in range
    assert resolved['autostart'] is True and resolved['backend'] == 'serial'


# -- serial backend against the fake pty ------------------------------------------------------------

def read_for(backend: SerialBackend, seconds: float) -> list[Batch]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        b = backend.read()
        if len(b):
            out.append(b)
    return out


def test_serial_backend_clean_1khz() -> None:
    cal = Calibration.from_file(EXAMPLE)
    with FakeSerialSensor(cal, force_n=0.2, noise_n=0.0, fifo_frames=100_000) as fake:
        be = SerialBackend(fake.path, read_timeout_s=0.002)
        be.open()
        try:
            t0 = time.monotonic()
            batches = read_for(be, 1.0)
            elapsed = time.monotonic() - t0
        finally:
            be.close()
    dev = np.concatenate([b.device_ns for b in batches])
    raw = np.concatenate([b.raw for b in batches])
    c = be.counters()
    assert c['lost_samples'] == 0 and c['corrupt_frames'] == 0 and c['garbage_bytes'] == 0
    assert len(dev) == c['frames'] >= 0.85 * 1000 * elapsed                 # ~1 kHz, none lost
    assert (np.diff(dev) == 1_000_000).all()                               # consecutive 1 ms samples
    assert cal.newtons_from_counts(raw) == pytest.approx(np.full(len(raw), 0.2), abs=1e-5)


def test_serial_backend_counts_faults() -> None:
    cal = Calibration.from_file(EXAMPLE)
    with FakeSerialSensor(cal, force_n=0.1, noise_n=0.001, seed=4, fifo_frames=100_000) as fake:
        be = SerialBackend(fake.path)
        be.open()
        try:
            read_for(be, 0.2)
            fake.corrupt(5)
            read_for(be, 0.1)
            fake.drop(7)
            read_for(be, 0.1)
            fake.garbage(33)
            read_for(be, 0.1)
            fake.stall(0.1)
            read_for(be, 0.3)
            fake.overrange(2)
            batches = read_for(be, 0.1)
        finally:
            be.close()
    c = be.counters()
    assert fake.injected['corrupt'] == 5 and fake.injected['drop'] == 7
    assert c['corrupt_frames'] == 5
    stall_lost = c['lost_samples'] - 5 - 7
    assert 99 <= stall_lost <= 101                                          # 0.1 s stall at 1 kHz
    assert c['garbage_bytes'] >= 33 + 5 * 16 - 5
    flags = np.concatenate([b.flags for b in batches])
    raw = np.concatenate([b.raw for b in batches])
    assert (flags & fr.OVERRANGE).sum() == 2 and (raw == cal.adc_max_count).sum() == 2
    assert fake.overflowed == 0


class BackloggedPort:
    """A serial port whose device queued ``backlog`` samples while nobody read; then it streams at 1 kHz."""

    def __init__(self, backlog: int) -> None:
        self.t0 = time.monotonic()
        self.k0 = backlog                 # samples 0..backlog-1 were queued before the open
        self.k = 0                        # next sample to deliver
        self.timeout = 0.002

    def _available(self) -> int:
        due = self.k0 + int((time.monotonic() - self.t0) * 1000)
        return max(due - self.k, 0)

    @property
    def in_waiting(self) -> int:
        return min(self._available(), 64) * fr.FRAME_SIZE     # the backlog arrives 64 frames per USB read

    def reset_input_buffer(self) -> None:
        pass                              # the host buffer is empty; the backlog is in the device

    def read(self, n: int) -> bytes:
        if not self._available():
            time.sleep(self.timeout)
        m = min(self._available(), max(n // fr.FRAME_SIZE, 1), 64)
        out = b''.join(fr.encode(fr.Frame(k % 65536, k * 1000, 100)) for k in range(self.k, self.k + m))
        self.k += m
        return out

    def close(self) -> None:
        pass


def test_serial_backend_discards_the_device_backlog_at_open(monkeypatch: pytest.MonkeyPatch) -> None:
    import serial

    port = BackloggedPort(backlog=600)
    monkeypatch.setattr(serial, 'Serial', lambda *a, **k: port)
    be = SerialBackend('/dev/backlogged')
    be.open()
    batch = be.read()
    while not len(batch):
        batch = be.read()
    now_k = 600 + (time.monotonic() - port.t0) * 1000                   # the device's current sample
    assert be.discarded_at_open >= 600
    assert now_k - batch.device_ns[-1] / 1e6 < 30, 'the first sample read after open is not live'
    assert be.counters()['lost_samples'] == 0


def test_serial_backend_open_error() -> None:
    be = SerialBackend('/dev/does-not-exist-fs1500ns')
    with pytest.raises(BackendError, match='cannot open /dev/does-not-exist-fs1500ns'):
        be.open()


# -- daq backend against a fake nidaqmx Task --------------------------------------------------------

class FakeChannels:
    def __init__(self) -> None:
        self.added: list[tuple[str, str, dict]] = []

    def add_ai_voltage_chan(self, physical_channel: str, **kw: object) -> None:
        self.added.append(('voltage', physical_channel, kw))

    def add_ai_bridge_chan(self, physical_channel: str, **kw: object) -> None:
        self.added.append(('bridge', physical_channel, kw))


class FakeTiming:
    def __init__(self) -> None:
        self.cfg: tuple | None = None

    def cfg_samp_clk_timing(self, rate: float, **kw: object) -> None:
        self.cfg = (rate, kw)


class FakeTask:
    """What DaqBackend uses of nidaqmx.Task: channels, timing, start/stop/close, read."""

    def __init__(self, values: list[float], chunk: int = 3) -> None:
        self.ai_channels, self.timing = FakeChannels(), FakeTiming()
        self.values, self.chunk, self.pos = list(values), chunk, 0
        self.started = self.closed = False
        self.error: int | None = None

    def start(self) -> None:
        self.started = True

    def stop(self) -> None:
        self.started = False

    def close(self) -> None:
        self.closed = True

    @property
    def in_stream(self) -> FakeTask:
        return self                           # in_stream.avail_samp_per_chan

    @property
    def avail_samp_per_chan(self) -> int:
        return min(self.chunk, len(self.values) - self.pos)   # acquired so far (chunk at a time)

    def read(self, number_of_samples_per_channel: int, timeout: float) -> list[float]:
        import nidaqmx

        if self.error is not None:
            raise nidaqmx.errors.DaqReadError('fake error', self.error, 0)
        n = number_of_samples_per_channel
        assert n >= 1, 'the backend asks for a definite number of samples'
        got = self.values[self.pos:self.pos + n]
        if len(got) < n:
            raise nidaqmx.errors.DaqReadError('timeout', TIMEOUT_ERROR, len(got))
        self.pos += len(got)
        return got


def test_daq_backend_voltage_channel() -> None:
    from nidaqmx import constants as c

    volts = [0.0, 1.0, -2.5, 9.995, 3.0, 0.5]
    task = FakeTask(volts)
    be = DaqBackend('Dev1/ai3', 'voltage', -10.0, 10.0, 'diff', sample_rate_hz=1000.0, task_factory=lambda: task)
    be.open()
    kind, chan, kw = task.ai_channels.added[0]
    assert (kind, chan, kw['min_val'], kw['max_val']) == ('voltage', 'Dev1/ai3', -10.0, 10.0)
    assert kw['terminal_config'] == c.TerminalConfiguration.DIFF
    rate, tkw = task.timing.cfg
    assert rate == 1000.0 and tkw['sample_mode'] == c.AcquisitionType.CONTINUOUS and task.started
    b1, b2 = be.read(), be.read()
    assert b1.raw.tolist() == volts[:4] and b2.raw.tolist() == volts[4:]
    assert np.concatenate([b1.device_ns, b2.device_ns]).tolist() == [k * 1_000_000 for k in range(6)]
    assert b1.flags.tolist() == [0, 0, 0, fr.OVERRANGE]                   # 9.995 V is within 0.1 % of 10 V
    assert len(be.read()) == 0 and be.timeouts == 1                       # nothing acquired: a timeout, no error
    pl = ForcePipeline(DS1104, be.raw_unit, PipelineConfig())
    out = pl.process(b2, 0)
    assert out.force_n == pytest.approx(DS1104.newtons_from_volts(np.array(volts[4:])))
    task.error = OVERRUN_ERROR
    with pytest.raises(BackendError, match='overrun'):
        be.read()
    be.close()
    assert task.closed and not task.started


def test_daq_backend_bridge_channel_and_no_driver() -> None:
    from nidaqmx import constants as c

    ratio = [0.0072, 0.0]                                    # V/V: 36 mV at 5 V excitation = 300 g
    task = FakeTask(ratio)
    be = DaqBackend('Dev1/ai0', 'bridge', -0.25, 0.25, excitation_v=5.0, bridge_resistance_ohm=5000.0,
                    task_factory=lambda: task)
    be.open()
    kind, _, kw = task.ai_channels.added[0]
    assert kind == 'bridge' and kw['units'] == c.BridgeUnits.VOLTS_PER_VOLT
    assert kw['voltage_excit_val'] == 5.0 and kw['max_val'] == pytest.approx(0.05)
    b = be.read()
    direct = Calibration('U', '2026-01-01', amplifier_gain=1.0)
    assert direct.newtons_from_volts(b.raw[0]) == pytest.approx(300 * N_PER_GRAM_FORCE)
    # Without the NI driver (this machine), nidaqmx.Task() itself fails: a BackendError naming the channel.
    with pytest.raises(BackendError, match=r'daq Dev1/ai0 \(voltage\): cannot create a DAQmx task'):
        DaqBackend('Dev1/ai0').open()


# -- the lifecycle node over DDS ----------------------------------------------------------------------

STALE_S = 1.0
"""The lifecycle test's stale timeout: 0.05 s (the default) stalls spuriously on this shared 2-core machine
(load 8-12 at times: gaps of 0.1-0.84 s were seen with fake, node and client in one process)."""

@pytest.mark.ros
def test_lifecycle_node_on_fake_pty() -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from force_sensor.node import ForceSensorNode

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = 210 + os.getpid() % 20
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    fake = FakeSerialSensor(force_n=0.05, noise_n=0.0005, seed=5, fifo_frames=2000).start()
    ex = SingleThreadedExecutor(context=ctx)
    node = None
    try:
        node = ForceSensorNode(context=ctx, parameter_overrides=[
            Parameter('serial.port', value=fake.path), Parameter('autostart', value=False),
            Parameter('tare.samples', value=200), Parameter('stale_timeout_s', value=STALE_S)])
        cli = rclpy.create_node('fs_test_client', context=ctx)
        msgs: list[tuple[int, float, str]] = []
        diags: list[DiagnosticStatus] = []
        cli.create_subscription(WrenchStamped, itf.WRENCH.name,
                                lambda m: msgs.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                       m.wrench.force.z, m.header.frame_id)), qos(itf.WRENCH))
        cli.create_subscription(DiagnosticArray, '/diagnostics',
                                lambda m: diags.extend(s for s in m.status if 'force_sensor' in s.name), 10)
        change = cli.create_client(ChangeState, '/force_sensor/change_state')
        get_state = cli.create_client(GetState, '/force_sensor/get_state')
        tare = cli.create_client(Trigger, '/' + itf.SRV_TARE)
        ex.add_node(node)
        ex.add_node(cli)

        def call(client, request, timeout=5.0):
            assert client.wait_for_service(timeout_sec=5.0)
            fut = client.call_async(request)
            ex.spin_until_future_complete(fut, timeout_sec=timeout)
            assert fut.done()
            return fut.result()

        def spin_for(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)

        def state() -> int:
            return call(get_state, GetState.Request()).current_state.id

        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        # tare.at_configure with the tool pressing 0.3 N: configure fails, nothing is published.
        fake.set_force(0.3)
        assert node.set_parameters([Parameter('tare.at_configure', value=True)])[0].successful
        assert not call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))).success
        assert 'tare at configure refused: in contact?' in node.last_error
        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        fake.set_force(0.05)
        assert node.set_parameters([Parameter('tare.at_configure', value=False)])[0].successful
        assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))).success
        spin_for(0.5)
        assert state() == State.PRIMARY_STATE_INACTIVE and not msgs           # configured: nothing published
        t_activate = time.time_ns()
        assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE))).success
        spin_for(0.3)
        # Nothing taken before the activation goes out (the reader's buffer while inactive is no current force).
        assert msgs and t_activate <= node.publish_from_ns <= time.time_ns()
        assert min(m[0] for m in msgs) >= node.publish_from_ns, (min(m[0] for m in msgs), node.publish_from_ns)
        msgs.clear()
        t0 = time.monotonic()
        spin_for(1.0)
        rate = len(msgs) / (time.monotonic() - t0)
        stamps = np.array([m[0] for m in msgs])
        forces = np.array([m[1] for m in msgs])
        # 1 kHz as sampled: the node lost nothing, and (nearly) every 1 ms stamp arrived here. The wall rate
        # is only a sanity bound: fake, node and client share one process (one GIL) here, and on the shared
        # 2-core machine (load 8 at times) it was measured from 357 to 1026 Hz, catching up in bursts.
        span = round((stamps[-1] - stamps[0]) / 1e6) + 1
        assert node.state == 'active', node.fault
        link = node.backend.counters()
        assert link['lost_samples'] == 0 and link['corrupt_frames'] == 0, link
        assert len(msgs) >= 0.5 * span and rate > 200, f'{rate:.0f} Hz, {len(msgs)} of {span}'
        assert {m[2] for m in msgs} == {itf.TOOL_FRAME}
        assert (np.diff(stamps) > 0).all()
        assert np.median(np.diff(stamps)) == pytest.approx(1e6, rel=0.01)   # device sample spacing, 1 ms
        assert abs(time.time_ns() - stamps[-1]) < 5e9     # ROS (system) time, behind by this client's backlog
        assert forces.mean() == pytest.approx(0.05, abs=0.002)              # newtons
        # Tare at rest: accepted; then in contact: refused.
        res = call(tare, Trigger.Request())
        assert res.success, res.message
        t_tare = time.time_ns()
        end = time.monotonic() + 5.0
        while time.monotonic() < end and sum(m[0] > t_tare for m in msgs[-200:]) < 100:
            ex.spin_once(timeout_sec=0.01)
        after = [m[1] for m in msgs if m[0] > t_tare]
        assert len(after) >= 100 and np.mean(after) == pytest.approx(0.0, abs=0.002)
        fake.set_force(0.35)
        spin_for(0.4)
        res = call(tare, Trigger.Request())
        assert not res.success and 'in contact' in res.message
        # A changed non-live parameter is refused while configured.
        assert not node.set_parameters([Parameter('filter.type', value='biquad')])[0].successful
        # Stall: error state within stale_timeout_s + watchdog period (+ scheduling).
        fake.stall()
        t_stall = time.monotonic()
        while time.monotonic() - t_stall < 2.0 and node.state != 'unconfigured':
            ex.spin_once(timeout_sec=0.005)
        t_error = time.monotonic() - t_stall
        # Stated: stale_timeout_s + the 5 ms watchdog; 0.25 s more allowed for this shared machine.
        assert node.state == 'unconfigured' and STALE_S < t_error < STALE_S + 0.25, f'{t_error:.3f} s'
        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        spin_for(1.2)
        errors = [d for d in diags if d.level == DiagnosticStatus.ERROR]
        assert errors and 'stale signal' in errors[-1].message
        # The fake resumes; configure and activate again work; an overrange sample -> error state.
        fake.resume()
        n_second = len(msgs)
        assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))).success
        assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE))).success
        spin_for(0.2)
        n_active = len(msgs)
        assert n_active > n_second + 50
        fake.overrange(1)
        end = time.monotonic() + 2.0
        while time.monotonic() < end and node.state != 'unconfigured':
            ex.spin_once(timeout_sec=0.005)
        assert node.state == 'unconfigured' and 'ADC overrange' in node.fault
        p_after = node.published
        spin_for(0.3)
        assert node.published == p_after and max(m[1] for m in msgs[n_second:]) < 1.0   # the rail sample never went out
        # A fault while inactive (configured, not publishing) also ends in the error transition.
        assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))).success
        fake.stall(STALE_S + 0.5)
        end = time.monotonic() + STALE_S + 2.0
        while time.monotonic() < end and node.state != 'unconfigured':
            ex.spin_once(timeout_sec=0.005)
        assert node.state == 'unconfigured' and 'stale signal' in node.fault
        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        print(f'lifecycle test: {rate:.0f} Hz published, stall -> unconfigured in {t_error * 1e3:.0f} ms')
    finally:
        if node is not None:
            node.close()
        fake.stop()
        ex.shutdown()
        rclpy.shutdown(context=ctx)


@pytest.mark.ros
def test_an_autostarted_sensor_publishes_nothing_read_before_an_executor_runs_it() -> None:
    """Composed (ear_force_bringup.compose), the sensor starts reading at construction and the executor spins only once
    the process's other nodes are built: what the reader took meanwhile must not reach the process's own readers (the
    supervisor, the controller) as a late burst (it tripped sample_late on the fake NI rig). Held back until the
    node's first executor callback (ear_force_ros.wiring.Spinning), counted as dropped."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from force_sensor.node import ForceSensorNode

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=210 + (os.getpid() + 7) % 20)
    fake = FakeSerialSensor(force_n=0.0, noise_n=0.0005, seed=6, fifo_frames=2000).start()
    ex = SingleThreadedExecutor(context=ctx)
    node = None
    try:
        node = ForceSensorNode(context=ctx, parameter_overrides=[
            Parameter('serial.port', value=fake.path), Parameter('autostart', value=True),
            Parameter('tare.samples', value=100), Parameter('stale_timeout_s', value=STALE_S)])
        assert node.state == 'active'
        cli = rclpy.create_node('fs_spin_client', context=ctx)
        stamps: list[int] = []
        cli.create_subscription(WrenchStamped, itf.WRENCH.name,
                                lambda m: stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                                qos(itf.WRENCH))
        end = time.monotonic() + 10.0
        while node.dropped_before_active < 200 and time.monotonic() < end:   # active, read, not spun: held back
            time.sleep(0.01)
        assert node.dropped_before_active >= 200 and node.published == 0, (node.dropped_before_active, node.published)
        t_spin = time.time_ns()
        ex.add_node(node)
        ex.add_node(cli)
        end = time.monotonic() + 10.0
        while len(stamps) < 100 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert len(stamps) >= 100 and node.spinning.started
        assert t_spin <= node.publish_from_ns <= min(stamps), (t_spin, node.publish_from_ns, min(stamps))
    finally:
        if node is not None:
            node.close()
        fake.stop()
        ex.shutdown()
        rclpy.shutdown(context=ctx)


@pytest.mark.ros
def test_node_process_autostart_and_exit_on_stall(tmp_path: Path) -> None:
    """What a launcher does: the fake's CLI, then the node on config/force_sensor.yaml (autostart, exit_on_error)."""
    import signal
    import subprocess
    import sys
    import threading

    from graph_util import ROOT, ros_env

    env = ros_env()
    fake = subprocess.Popen([sys.executable, '-m', 'ear_force_fakes.fake_sensor', '--pty', '--link',
                             str(tmp_path / 'fs'), '--force-n', '0.05'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    node = None
    try:
        port = fake.stdout.readline().strip()
        assert port == str(tmp_path / 'fs')
        node = subprocess.Popen([sys.executable, '-m', 'force_sensor.node', '--ros-args', '--params-file',
                                 str(ROOT / 'config/force_sensor.yaml'), '-p', f'serial.port:={port}',
                                 '-p', 'stale_timeout_s:=1.0'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env=env, cwd=ROOT)
        lines: list[str] = []
        active = threading.Event()

        def pump() -> None:
            for line in node.stdout:
                lines.append(line)
                if 'active: publishing' in line:
                    active.set()

        threading.Thread(target=pump, daemon=True).start()
        assert active.wait(30.0), ''.join(lines)
        time.sleep(0.5)
        assert node.poll() is None, ''.join(lines)              # running on the fake
        fake.send_signal(signal.SIGUSR1)                         # stall
        t0 = time.monotonic()
        rc = node.wait(timeout=10.0)
        elapsed = time.monotonic() - t0
        text = ''.join(lines)
        assert rc == 1 and 'stale signal' in text, text
        assert 1.0 < elapsed < 4.0, f'{elapsed:.2f} s'
    finally:
        for p in (node, fake):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
