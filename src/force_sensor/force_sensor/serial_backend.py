"""Serial backend: the microcontroller's frame stream (:mod:`force_sensor.frame`) read with pyserial.

``open()`` opens the port and discards what was queued before (on the host and, by reading
until the stream runs in real time, in the device: old samples with late stamps);
``read()`` returns whatever frames have arrived, decoded and counted, as a
:class:`~force_sensor.pipeline.Batch` of ADC codes. Works the same on a USB CDC device
(``/dev/ttyACM0``), a UART adapter and the fake sensor's pty.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import serial

from .frame import DecoderStats, StreamDecoder
from .pipeline import Batch


class BackendError(RuntimeError):
    """The device cannot be opened or read; the message names it."""


class SerialBackend:
    """pyserial + :class:`~force_sensor.frame.StreamDecoder`.

    Args:
        port: the serial device.
        baudrate: UART rate (nominal on USB CDC and ptys).
        read_timeout_s: how long one ``read()`` waits for the first byte.
        now_ns: the host (ROS) clock, called once per read.
    """

    raw_unit = 'counts'

    def __init__(self, port: str, baudrate: int = 921600, read_timeout_s: float = 0.002,
                 now_ns: Callable[[], int] = time.time_ns) -> None:
        self.port = port
        self.baudrate = baudrate
        self.read_timeout_s = read_timeout_s
        self.now_ns = now_ns
        self.decoder = StreamDecoder()
        self.ser: serial.Serial | None = None
        self.bytes_read = 0
        self.discarded_at_open = 0

    @property
    def name(self) -> str:
        """What the diagnostics and messages call the device."""
        return f'serial {self.port}'

    def open(self) -> None:
        """Open the port (raises :class:`BackendError` with the reason)."""
        try:
            self.ser = serial.Serial(self.port, self.baudrate, timeout=self.read_timeout_s)
            self.ser.reset_input_buffer()
            self._drain_backlog()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BackendError(f'cannot open {self.port}: {exc}') from None

    def _drain_backlog(self, max_s: float = 1.0, window_s: float = 0.02) -> None:
        """Discard what the device queued before the port was opened.

        ``reset_input_buffer`` empties the host's buffer only; a device that kept sampling
        while nobody read holds older samples in its transmit FIFO, and they would arrive
        first: old forces, and stamps computed from a late arrival. A backlog arrives faster
        than real time, so frames are read and discarded until the device time advances no
        faster than the host's (within 20 % + 2 ms over a 20 ms window), for at most max_s.
        The decoder's counters then start from zero; ``discarded_at_open`` says how many.
        """
        start = last = None
        end = time.monotonic() + max_s
        while time.monotonic() < end:
            data = self.ser.read(max(self.ser.in_waiting, 1))
            now = time.monotonic()
            if not data:
                if start is None and now > end - max_s + 0.1:
                    break                 # nothing streams: configure's first-sample wait reports it
                continue
            _, times = self.decoder.feed(data)
            if not times:
                continue
            if last is None:
                start = last = (now, times[-1])
            elif now - last[0] >= window_s:
                device_s, host_s = (times[-1] - last[1]) * 1e-6, now - last[0]
                if device_s <= 1.2 * host_s + 0.002:
                    break                 # live
                last = (now, times[-1])
        self.discarded_at_open = self.decoder.stats.frames
        self.decoder.stats = DecoderStats()

    def read(self) -> Batch:
        """The frames that have arrived (waits up to read_timeout_s for the first byte)."""
        if self.ser is None:
            raise BackendError(f'{self.port} is not open')
        try:
            data = self.ser.read(max(self.ser.in_waiting, 1))
        except (serial.SerialException, OSError) as exc:
            raise BackendError(f'reading {self.port} failed: {exc}') from None
        host = self.now_ns()
        if not data:
            return Batch.empty(host)
        self.bytes_read += len(data)
        frames, times_us = self.decoder.feed(data)
        if not frames:
            return Batch.empty(host)
        return Batch(device_ns=np.asarray(times_us, np.int64) * 1000,
                     raw=np.fromiter((f.raw for f in frames), float, len(frames)),
                     flags=np.fromiter((f.status for f in frames), np.uint8, len(frames)),
                     host_ns=host)

    def counters(self) -> dict[str, Any]:
        """Link counters for diagnostics (cumulative since open)."""
        st = self.decoder.stats
        return {'frames': st.frames, 'lost_samples': st.lost, 'gaps': st.gaps, 'corrupt_frames': st.corrupt,
                'garbage_bytes': st.garbage_bytes, 'device_overflows': st.device_overflows,
                'unknown_flags': st.unknown_flags, 'bytes_read': self.bytes_read,
                'discarded_at_open': self.discarded_at_open}

    def close(self) -> None:
        """Close the port (idempotent)."""
        if self.ser is not None:
            try:
                self.ser.close()
            finally:
                self.ser = None
