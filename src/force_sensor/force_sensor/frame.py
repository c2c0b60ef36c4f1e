"""The serial frame of the force-sensor microcontroller, and a stream decoder that resynchronises.

A microcontroller with a bridge ADC samples the FS1500NS at 1 kHz on its own
sample clock and streams one fixed-size frame per sample over USB serial (CDC;
the baud rate is nominal on USB, 921600 on a real UART: 16 bytes x 10 bits x
1 kHz = 160 kbit/s). All fields are little-endian:

====== ==== ============ ================================================================
offset size field        meaning
====== ==== ============ ================================================================
0      2    sync         0xA5 0x5A
2      1    version      1 (this layout)
3      2    seq          uint16 sample counter, +1 per sample, wraps at 65536
5      4    device_us    uint32 device time of the sample [us], wraps every 71.6 min
9      4    raw          int32 ADC code, sign-extended (a 24-bit ADC: -2^23 .. 2^23 - 1)
13     1    status       bit 0 OVERRANGE (ADC saturated), bit 1 EXCITATION_FAULT,
                         bit 2 TX_OVERFLOW (the device dropped frames: the seq gap says how
                         many); bits 3-7 reserved, 0
14     2    crc          CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected,
                         xorout 0) over bytes 2..13, i.e. everything after the sync
====== ==== ============ ================================================================

The CRC is the standard library's :func:`binascii.crc_hqx` with initial value
0xFFFF (check value: ``crc_hqx(b'123456789', 0xFFFF) == 0x29B1``).

:class:`StreamDecoder` hunts for the sync, checks version and CRC, and on a bad
frame skips one byte and hunts again (resync), so garbage before a frame and a
false sync inside a payload cost only that frame. It counts everything it does
not pass on: corrupt frames (CRC or version failures), garbage bytes skipped
while hunting, and lost samples (every missing sequence number, whatever the
cause: dropped by the device, corrupted on the line, or eaten by garbage).
Nothing is passed on silently wrong: a frame is returned only if its CRC holds.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

SYNC = b'\xa5\x5a'
VERSION = 1
FRAME = struct.Struct('<2sBHIiBH')
FRAME_SIZE = FRAME.size               # 16 bytes
_BODY = struct.Struct('<BHIiB')       # the CRC-covered part: version .. status
_CRC_START, _CRC_END = 2, 14

OVERRANGE = 0x01
"""status bit 0: the ADC saturated (its code is at a rail); the sample is not a measurement."""
EXCITATION_FAULT = 0x02
"""status bit 1: the bridge excitation is out of tolerance; the sample is not a measurement."""
TX_OVERFLOW = 0x04
"""status bit 2: the device's transmit buffer overflowed and it dropped frames (seen as a seq gap)."""
KNOWN_FLAGS = OVERRANGE | EXCITATION_FAULT | TX_OVERFLOW

SEQ_MOD = 1 << 16
TIME_MOD = 1 << 32


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF, no reflection, xorout 0)."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True)
class Frame:
    """One decoded sample frame (see the module docstring for the fields)."""

    seq: int
    device_us: int
    raw: int
    status: int = 0


def encode(frame: Frame) -> bytes:
    """The 16 bytes of ``frame`` on the wire, CRC included.

    Raises:
        struct.error: a field does not fit its width (seq >= 65536, raw outside int32 ...).
    """
    body = _BODY.pack(VERSION, frame.seq % SEQ_MOD, frame.device_us % TIME_MOD, frame.raw, frame.status)
    return SYNC + body + struct.pack('<H', crc16(body))


@dataclass
class DecoderStats:
    """What the decoder saw; none of it is reset by reading."""

    frames: int = 0           # valid frames returned
    corrupt: int = 0          # candidates with a sync but a bad CRC or version (each resyncs)
    garbage_bytes: int = 0    # bytes skipped while hunting for a sync
    lost: int = 0             # missing sequence numbers (all causes)
    gaps: int = 0             # number of seq discontinuities (a gap of 5 counts 1 here, 5 in lost)
    device_overflows: int = 0  # frames with TX_OVERFLOW set
    unknown_flags: int = 0    # frames with reserved status bits set


class StreamDecoder:
    """Turns a byte stream into :class:`Frame` objects, counting what it cannot use.

    ``feed()`` takes any chunk (partial frames are kept for the next call).
    Sequence numbers and device time are unwrapped: :attr:`Frame.seq` and
    :attr:`Frame.device_us` of returned frames are the wire values; the
    unwrapped device time of each returned frame is in :meth:`feed`'s second list.
    """

    def __init__(self) -> None:
        self.buf = bytearray()
        self.stats = DecoderStats()
        self.last_seq: int | None = None
        self.last_us: int | None = None
        self.device_us_unwrapped = 0

    def feed(self, data: bytes | bytearray) -> tuple[list[Frame], list[int]]:
        """Decode what ``data`` completes.

        Returns:
            (frames, unwrapped device times in us), one entry per valid frame, in order.
        """
        buf = self.buf
        buf += data
        frames: list[Frame] = []
        times: list[int] = []
        pos = 0
        n = len(buf)
        st = self.stats
        while True:
            i = buf.find(SYNC, pos)
            if i < 0:
                # Keep a trailing 0xA5: it may be the first half of the next sync.
                keep = 1 if n > pos and buf[n - 1] == SYNC[0] else 0
                st.garbage_bytes += n - pos - keep
                pos = n - keep
                break
            st.garbage_bytes += i - pos
            if n - i < FRAME_SIZE:
                pos = i
                break
            _, version, seq, dev_us, raw, status, crc = FRAME.unpack_from(buf, i)
            if version != VERSION or crc != crc16(memoryview(buf)[i + _CRC_START:i + _CRC_END]):
                st.corrupt += 1
                st.garbage_bytes += 1          # the false sync's first byte; hunt again from the next
                pos = i + 1
                continue
            pos = i + FRAME_SIZE
            self._account(seq, dev_us, status)
            frames.append(Frame(seq, dev_us, raw, status))
            times.append(self.device_us_unwrapped)
        del buf[:pos]
        return frames, times

    def _account(self, seq: int, dev_us: int, status: int) -> None:
        st = self.stats
        st.frames += 1
        if self.last_seq is not None:
            missing = (seq - self.last_seq - 1) % SEQ_MOD
            if missing:
                st.gaps += 1
                st.lost += missing
        if self.last_us is None:
            self.device_us_unwrapped = dev_us
        else:
            self.device_us_unwrapped += (dev_us - self.last_us) % TIME_MOD
        self.last_seq, self.last_us = seq, dev_us
        if status & TX_OVERFLOW:
            st.device_overflows += 1
        if status & ~KNOWN_FLAGS:
            st.unknown_flags += 1
