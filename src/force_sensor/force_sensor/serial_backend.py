"""Serial backend: the microcontroller's frame stream (:mod:`force_sensor.frame`) read with pyserial.

``open()`` opens the port and discards what was buffered before (stale samples would get
wrong stamps); ``read()`` returns whatever frames have arrived, decoded and counted, as a
:class:`~force_sensor.pipeline.Batch` of ADC codes. Works the same on a USB CDC device
(``/dev/ttyACM0``), a UART adapter and the fake sensor's pty.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import serial

from .frame import StreamDecoder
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

    @property
    def name(self) -> str:
        """What the diagnostics and messages call the device."""
        return f'serial {self.port}'

    def open(self) -> None:
        """Open the port (raises :class:`BackendError` with the reason)."""
        try:
            self.ser = serial.Serial(self.port, self.baudrate, timeout=self.read_timeout_s)
            self.ser.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BackendError(f'cannot open {self.port}: {exc}') from None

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
                'unknown_flags': st.unknown_flags, 'bytes_read': self.bytes_read}

    def close(self) -> None:
        """Close the port (idempotent)."""
        if self.ser is not None:
            try:
                self.ser.close()
            finally:
                self.ser = None
