"""A fake force-sensor microcontroller on a pty: frames at 1 kHz from a settable force, with fault injection.

It writes exactly what the real device is specified to write (:mod:`force_sensor.frame`):
one frame per sample on its own sample clock (absolute deadlines; if the writing thread
falls behind it sends the missed samples in a burst, as a USB device flushes its queue),
the force turned into ADC codes through a :class:`~force_sensor.calibration.Calibration`
(white noise added, rounded, clipped at the rails). Frames the pty cannot take yet (the
reader is slow, or not there) wait in a transmit FIFO of ``fifo_frames``; when that is
full, samples are dropped (their sequence numbers skipped) and the next frame carries
TX_OVERFLOW, as on a device whose transmit buffer overflows.

Faults, each counted in :attr:`FakeSerialSensor.injected`:

* ``corrupt(n)``: the next n frames go out with a wrong CRC;
* ``drop(n)``: the next n sequence numbers are skipped (a gap);
* ``overrange(n)``: the next n frames carry a rail code and the OVERRANGE flag;
* ``stall(s)``: send nothing for s seconds (``stall()``: until ``resume()``); samples of a
  stall are skipped, as a hung device would (the seq gap shows them after a resume);
* ``garbage(n)``: n random bytes (never 0xA5, so they cannot fake a sync) before the next frame;
* ``freeze(s)``: repeat the same code for s seconds (a frozen ADC).

Standalone, for end-to-end tests::

    python -m ear_force_fakes.fake_sensor --pty [--link /tmp/fs1500ns] [--force-n 0.05]
        [--sine-amplitude-n 0.1 --sine-frequency-hz 1] [--at 2.0:stall=1.0 --at 3.5:corrupt=5]

prints the device path (the pty's slave, or the link) on its first stdout line, then streams
until SIGINT/SIGTERM and prints what it sent and injected on stderr. SIGUSR1 toggles a stall
(stop sending / resume), for a test that wants to stall at a moment of its choosing.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common.params import find_config
from force_sensor.calibration import Calibration
from force_sensor.frame import OVERRANGE, TX_OVERFLOW, Frame, encode

FAULTS = ('corrupt', 'drop', 'overrange', 'stall', 'garbage', 'freeze')
DEFAULT_CALIBRATION = 'calibration/fs1500ns_example.yaml'


class FakeSerialSensor:
    """The fake device. Use as a context manager, or ``start()`` / ``stop()``.

    Args:
        calibration: how force becomes ADC codes (default: config/calibration/fs1500ns_example.yaml).
        force_n: the true force, a number or a function of time since start [s] -> N.
        noise_n: white noise rms [N] added before quantisation (a live ADC is never constant).
        rate_hz: samples per second.
        seed: noise and garbage RNG seed.
        fifo_frames: the device's transmit FIFO: frames waiting while the pty is full (nobody reads).
            When it is full, further samples are dropped and the next frame carries TX_OVERFLOW.
    """

    def __init__(self, calibration: Calibration | None = None, force_n: float | Callable[[float], float] = 0.0,
                 noise_n: float = 0.0005, rate_hz: float = 1000.0, seed: int = 0, fifo_frames: int = 256) -> None:
        self.cal = calibration or Calibration.from_file(find_config(DEFAULT_CALIBRATION))
        self.force = force_n
        self.noise_n = noise_n
        self.period_s = 1.0 / rate_hz
        self.rng = np.random.default_rng(seed)
        self.master: int | None = None
        self.slave: int | None = None
        self.path = ''
        self.sent = 0                 # frames written
        self.overflowed = 0           # samples dropped because the FIFO was full
        self.fifo_frames = fifo_frames
        self._fifo: deque[bytes] = deque()
        self.injected = dict.fromkeys(FAULTS, 0)
        self._pending = dict.fromkeys(FAULTS, 0)
        self._stall_from = self._stall_until = 0.0
        self._freeze_until = 0.0
        self._frozen_code: int | None = None
        self._overflow_flag = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = 0.0
        self.k = 0

    # -- pty ------------------------------------------------------------------------------------
    def open_pty(self) -> str:
        """Create the pty (raw mode, non-blocking master); returns the slave's path for the reader."""
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)                # no line discipline: bytes pass unchanged
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        return self.path

    def start(self) -> FakeSerialSensor:
        """Open the pty if needed and start streaming."""
        if self.master is None:
            self.open_pty()
        self.t0 = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='fake_fs1500ns', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop streaming and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None

    def __enter__(self) -> FakeSerialSensor:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # -- signal and faults ----------------------------------------------------------------------
    def set_force(self, force_n: float | Callable[[float], float]) -> None:
        """Change the true force (a number, or a function of time since start)."""
        self.force = force_n

    def inject(self, fault: str, amount: float = 1) -> None:
        """Inject a fault by name (``FAULTS``); amount is a count, or seconds for stall/freeze."""
        if fault not in FAULTS:
            raise ValueError(f'fault {fault!r} is unknown; allowed: {", ".join(FAULTS)}')
        with self._lock:
            now = time.monotonic()
            if fault == 'stall':
                self._stall_from = now
                self._stall_until = now + (math.inf if amount is None or amount <= 0 else amount)
                self.injected['stall'] += 1
            elif fault == 'freeze':
                self._freeze_until = now + amount
                self.injected['freeze'] += 1
            else:
                self._pending[fault] += int(amount)

    def corrupt(self, n: int = 1) -> None:
        """The next n frames with a bad CRC."""
        self.inject('corrupt', n)

    def drop(self, n: int = 1) -> None:
        """Skip the next n sequence numbers."""
        self.inject('drop', n)

    def overrange(self, n: int = 1) -> None:
        """The next n frames at the ADC rail with the OVERRANGE flag."""
        self.inject('overrange', n)

    def stall(self, seconds: float = 0.0) -> None:
        """Send nothing for ``seconds`` (0: until :meth:`resume`)."""
        self.inject('stall', seconds)

    @property
    def stalled(self) -> bool:
        """True while a stall is under way."""
        return self._stall_from <= time.monotonic() < self._stall_until

    def resume(self) -> None:
        """End a stall now."""
        with self._lock:
            self._stall_until = 0.0

    def garbage(self, n: int = 16) -> None:
        """n random bytes (without 0xA5) before the next frame."""
        self.inject('garbage', n)

    def freeze(self, seconds: float) -> None:
        """Repeat the current ADC code for ``seconds``."""
        self.inject('freeze', seconds)

    # -- streaming ------------------------------------------------------------------------------
    def _force_at(self, t: float) -> float:
        f = self.force
        return float(f(t)) if callable(f) else float(f)

    def _frame_bytes(self, k: int) -> bytes:
        """The bytes for sample k (empty if a fault swallows it).

        A stall or freeze covers the samples *scheduled* in its window (t0 + k / rate), not
        those the thread happens to produce then: a starved thread must not stretch a fault.
        """
        t = k * self.period_s
        t_k = self.t0 + t
        with self._lock:
            if self._stall_from <= t_k < self._stall_until:
                return b''
            if self._pending['drop'] > 0:
                self._pending['drop'] -= 1
                self.injected['drop'] += 1
                return b''
            status = 0
            if self._overflow_flag:
                status |= TX_OVERFLOW
                self._overflow_flag = False
            if self._pending['overrange'] > 0:
                self._pending['overrange'] -= 1
                self.injected['overrange'] += 1
                code = self.cal.adc_max_count
                status |= OVERRANGE
            elif t_k < self._freeze_until and self._frozen_code is not None:
                code = self._frozen_code
            else:
                f = self._force_at(t) + self.noise_n * float(self.rng.standard_normal())
                code = int(self.cal.counts_from_newtons(f))
                if self.cal.at_rail(code):
                    status |= OVERRANGE
            self._frozen_code = code
            data = encode(Frame(k % 65536, int(round(t * 1e6)), code, status))
            if self._pending['corrupt'] > 0:
                self._pending['corrupt'] -= 1
                self.injected['corrupt'] += 1
                data = data[:-1] + bytes([data[-1] ^ 0xFF])
            if self._pending['garbage'] > 0:
                n, self._pending['garbage'] = self._pending['garbage'], 0
                self.injected['garbage'] += n
                junk = self.rng.integers(0, 255, n, dtype=np.uint8)
                junk[junk >= 0xA5] += 1               # 0..255 without 0xA5
                data = junk.tobytes() + data
        return data

    def _run(self) -> None:
        k = 0
        while not self._stop.is_set():
            now = time.monotonic()
            due = int((now - self.t0) / self.period_s)     # samples whose time has come
            while k <= due:
                if len(self._fifo) >= self.fifo_frames:
                    self.overflowed += 1                   # the device's FIFO is full: this sample is lost
                    self._overflow_flag = True
                else:
                    chunk = self._frame_bytes(k)
                    if chunk:
                        self._fifo.append(chunk)
                k += 1
            self.k = k
            self._flush()
            next_t = self.t0 + k * self.period_s
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def _flush(self) -> None:
        """Write what the pty takes; keep the rest (frames stay whole: a partly written one is finished first)."""
        while self._fifo:
            data = b''.join(self._fifo)
            try:
                n = os.write(self.master, data)
            except BlockingIOError:
                return
            except OSError:
                self._fifo.clear()           # the pty is closing
                return
            while n > 0 and self._fifo:
                head = self._fifo[0]
                if n >= len(head):
                    n -= len(head)
                    self._fifo.popleft()
                    self.sent += 1
                else:
                    self._fifo[0] = head[n:]
                    n = 0
            if self._fifo:
                return                       # the pty is full


def _parse_at(spec: str) -> tuple[float, str, float]:
    """'T:fault[=amount]' -> (T, fault, amount)."""
    try:
        t, rest = spec.split(':', 1)
        fault, _, amount = rest.partition('=')
        return float(t), fault, float(amount) if amount else (1.0 if fault not in ('stall',) else 0.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--at {spec!r}: expected T:fault[=amount], e.g. 2.0:stall=0.5') from None


def main(argv: list[str] | None = None) -> int:
    """``python -m ear_force_fakes.fake_sensor --pty``: stream until SIGINT/SIGTERM."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument('--pty', action='store_true', required=True, help='create a pty and print its path')
    ap.add_argument('--link', type=Path, help='also make this symlink to the pty (a stable serial.port)')
    ap.add_argument('--calibration', type=Path, help='calibration file (default: config/' + DEFAULT_CALIBRATION + ')')
    ap.add_argument('--rate-hz', type=float, default=1000.0)
    ap.add_argument('--force-n', type=float, default=0.0, help='constant force [N]')
    ap.add_argument('--sine-amplitude-n', type=float, default=0.0, help='plus a sine of this amplitude [N]')
    ap.add_argument('--sine-frequency-hz', type=float, default=1.0)
    ap.add_argument('--noise-n', type=float, default=0.0005, help='white noise rms [N]')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--fifo-frames', type=int, default=256, help='transmit FIFO while the reader is slow')
    ap.add_argument('--duration-s', type=float, default=0.0, help='stop after this long (0: run until signalled)')
    ap.add_argument('--at', type=_parse_at, action='append', default=[], metavar='T:FAULT[=N]',
                    help=f'inject a fault T seconds after start; faults: {", ".join(FAULTS)} (stall/freeze: seconds)')
    args = ap.parse_args(argv)
    cal = Calibration.from_file(args.calibration) if args.calibration else None
    a, fhz, f0 = args.sine_amplitude_n, args.sine_frequency_hz, args.force_n
    force: float | Callable[[float], float] = (lambda t: f0 + a * math.sin(2 * math.pi * fhz * t)) if a else f0
    fake = FakeSerialSensor(cal, force, args.noise_n, args.rate_hz, args.seed, args.fifo_frames)
    path = fake.open_pty()
    if args.link:
        if args.link.is_symlink():
            args.link.unlink()
        args.link.symlink_to(path)
        path = str(args.link)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    toggles = []
    signal.signal(signal.SIGUSR1, lambda *_: toggles.append(1))
    print(path, flush=True)
    fake.start()
    schedule = sorted(args.at)
    t_end = math.inf if args.duration_s <= 0 else args.duration_s
    while not stop.is_set():
        t = time.monotonic() - fake.t0
        while schedule and schedule[0][0] <= t:
            _, fault, amount = schedule.pop(0)
            fake.inject(fault, amount)
            print(f'{t:.3f} s: {fault} {amount:g}', file=sys.stderr, flush=True)
        while toggles:
            toggles.pop()
            stalled = fake.stalled
            if stalled:
                fake.resume()
            else:
                fake.stall()
            print(f'{t:.3f} s: SIGUSR1: {"resumed" if stalled else "stalled"}', file=sys.stderr, flush=True)
        if t >= t_end:
            break
        stop.wait(0.005)
    fake.stop()
    if args.link and args.link.is_symlink():
        args.link.unlink()
    print(f'sent {fake.sent} frames, {fake.overflowed} dropped (FIFO full), injected {fake.injected}',
          file=sys.stderr, flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
