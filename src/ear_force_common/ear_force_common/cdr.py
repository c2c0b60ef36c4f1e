"""The 1 kHz messages read from (and written as) their CDR bytes: ``sensor_msgs/JointState``,
``geometry_msgs/WrenchStamped`` and ``rosgraph_msgs/Clock``.

Why by hand (issue 9): rclpy turns a received message into Python through the generated message
class, attribute by attribute through its checking property setters. Measured on 2026-12-24 (2
cores, rclpy 7.1.6, one-element JointState): ``deserialize_message`` 38 us, rosbags'
``deserialize_cdr`` 21 us, :func:`decode_joint_state` 7.7 us; a whole take in an EventsExecutor
subscriber, 115 against 87 us of CPU per message (``scripts/message_cost.py``, docs/benchmarks.md).
The graph takes about eight such messages per millisecond (force and encoder to the controller and
the supervisor, the desired force, the command to the actuator, the supervisor and the monitor):
about a fifth of a core. A node subscribes with ``raw=True`` and decodes here
(:func:`ear_force_ros.wiring.subscribe`).

The decoded message is a light object with the message's field names (``msg.header.stamp.sec``,
``msg.header.frame_id``, ``msg.name``, ``msg.position`` (a tuple; rclpy's is an ``array('d')``),
``msg.wrench.force.z``), so a callback does not know which path its message took.

The format is the OMG CDR (XCDR1) that ROS 2's rmw_fastrtps writes: a 4-byte encapsulation header
(``00 01``: little endian, ``00 00``: big endian), then the fields in order, each aligned to its size
counted from the end of that header; strings are a uint32 length with the terminating NUL, then the
bytes; sequences a uint32 count, then the elements. Anything else (another encapsulation, a buffer
that does not parse) raises :class:`CdrError`; the caller then hands the bytes to rclpy's own
deserializer (:func:`ear_force_ros.wiring.subscribe`). Where this reader is more lenient than
rclpy's: a string of length 0 or without its NUL, and text that is not UTF-8 (replaced), are read;
none of them changes a number, a stamp or a count. Pure Python (struct); tested against rclpy's and
rosbags' serializers in ``tests/test_cdr.py``.
"""

from __future__ import annotations

import struct

LITTLE, BIG = b'\x00\x01', b'\x00\x00'
"""The encapsulation ids of plain CDR (XCDR1), the first two bytes of every message."""


class CdrError(ValueError):
    """The bytes are not a plain-CDR message of the expected type (or not one this module reads)."""


class Time:
    """``builtin_interfaces/Time``."""

    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec: int = 0, nanosec: int = 0) -> None:
        self.sec = sec
        self.nanosec = nanosec


class Header:
    """``std_msgs/Header``."""

    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp: Time, frame_id: str) -> None:
        self.stamp = stamp
        self.frame_id = frame_id


class JointState:
    """``sensor_msgs/JointState`` as decoded here (read-only use; position, velocity, effort as tuples)."""

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')

    def __init__(self, header: Header, name: list[str], position: tuple[float, ...], velocity: tuple[float, ...],
                 effort: tuple[float, ...]) -> None:
        self.header = header
        self.name = name
        self.position = position
        self.velocity = velocity
        self.effort = effort


class Vector3:
    """``geometry_msgs/Vector3``."""

    __slots__ = ('x', 'y', 'z')

    def __init__(self, x: float, y: float, z: float) -> None:
        self.x = x
        self.y = y
        self.z = z


class Wrench:
    """``geometry_msgs/Wrench``."""

    __slots__ = ('force', 'torque')

    def __init__(self, force: Vector3, torque: Vector3) -> None:
        self.force = force
        self.torque = torque


class WrenchStamped:
    """``geometry_msgs/WrenchStamped`` as decoded here."""

    __slots__ = ('header', 'wrench')

    def __init__(self, header: Header, wrench: Wrench) -> None:
        self.header = header
        self.wrench = wrench


_I = {LITTLE: struct.Struct('<I').unpack_from, BIG: struct.Struct('>I').unpack_from}
_T = {LITTLE: struct.Struct('<iI').unpack_from, BIG: struct.Struct('>iI').unpack_from}
_W = {LITTLE: struct.Struct('<6d').unpack_from, BIG: struct.Struct('>6d').unpack_from}
_D: dict[tuple[bytes, int], object] = {}
"""float64 sequence readers by (encapsulation, length), for the short lengths the graph sends."""


def _float64s(kind: bytes, n: int):  # noqa: ANN202 - a struct unpack_from
    reader = _D.get((kind, n))
    if reader is None:
        reader = struct.Struct(('<' if kind == LITTLE else '>') + f'{n}d').unpack_from
        if n <= 8:
            _D[kind, n] = reader
    return reader


def _kind(buf: bytes) -> bytes:
    kind = buf[:2]
    if kind != LITTLE and kind != BIG:
        raise CdrError(f'encapsulation {bytes(kind).hex()} is not plain CDR (XCDR1)')
    return kind


def decode_joint_state(buf: bytes) -> JointState:
    """A ``sensor_msgs/JointState`` from its CDR bytes (the sequences of float64 as tuples).

    Written out in one function, offsets absolute (payload offset + 4): each helper call cost about
    1 us here (15.8 us with helpers, 7.7 us like this; rclpy 38 us).

    Raises:
        CdrError: not plain CDR, or the bytes do not hold a whole JointState.
    """
    kind = _kind(buf)
    u32 = _I[kind]
    size = len(buf)
    try:
        sec, nanosec = _T[kind](buf, 4)
        (n,) = u32(buf, 12)
        off = 16 + n
        if off > size:
            raise CdrError(f'frame_id of {n} bytes runs past the end of the message ({size} bytes)')
        frame_id = bytes(buf[16:off - 1]).decode('utf-8', 'replace') if n else ''
        off = (off + 3) & ~3
        (count,) = u32(buf, off)
        off += 4
        if 4 * count > size - off:                # each name takes at least 4 bytes
            raise CdrError(f'{count} names in a message of {size} bytes')
        names = []
        for _ in range(count):
            off = (off + 3) & ~3
            (n,) = u32(buf, off)
            off += 4
            if off + n > size:
                raise CdrError(f'a name of {n} bytes runs past the end of the message ({size} bytes)')
            names.append(bytes(buf[off:off + n - 1]).decode('utf-8', 'replace') if n else '')
            off += n
        seqs = []
        for _ in range(3):                        # position, velocity, effort
            off = (off + 3) & ~3
            (n,) = u32(buf, off)
            off += 4
            if n:
                off = ((off + 3) & ~7) + 4        # 8-aligned in the payload, which starts at byte 4
                if 8 * n > size - off:
                    raise CdrError(f'a sequence of {n} float64 runs past the end of the message ({size} bytes)')
                seqs.append(_float64s(kind, n)(buf, off))
                off += 8 * n
            else:
                seqs.append(())
    except struct.error as exc:                  # a length or a stamp past the end
        raise CdrError(f'the message ends at byte {size}: {exc}') from None
    return JointState(Header(Time(sec, nanosec), frame_id), names, *seqs)


def decode_wrench_stamped(buf: bytes) -> WrenchStamped:
    """A ``geometry_msgs/WrenchStamped`` from its CDR bytes.

    Raises:
        CdrError: not plain CDR, or the bytes do not hold a whole WrenchStamped.
    """
    kind = _kind(buf)
    size = len(buf)
    try:
        sec, nanosec = _T[kind](buf, 4)
        (n,) = _I[kind](buf, 12)
        off = 16 + n
        if off > size:
            raise CdrError(f'frame_id of {n} bytes runs past the end of the message ({size} bytes)')
        frame_id = bytes(buf[16:off - 1]).decode('utf-8', 'replace') if n else ''
        fx, fy, fz, tx, ty, tz = _W[kind](buf, ((off + 3) & ~7) + 4)
    except struct.error as exc:
        raise CdrError(f'the message ends at byte {size}: {exc}') from None
    return WrenchStamped(Header(Time(sec, nanosec), frame_id), Wrench(Vector3(fx, fy, fz), Vector3(tx, ty, tz)))


class Clock:
    """``rosgraph_msgs/Clock`` as decoded here."""

    __slots__ = ('clock',)

    def __init__(self, clock: Time) -> None:
        self.clock = clock


def decode_clock(buf: bytes) -> Clock:
    """A ``rosgraph_msgs/Clock`` from its CDR bytes (lockstep's /clock, 1 kHz of sim time).

    Raises:
        CdrError: not plain CDR, or fewer than its 12 bytes.
    """
    kind = _kind(buf)
    try:
        sec, nanosec = _T[kind](buf, 4)
    except struct.error as exc:
        raise CdrError(f'the message ends at byte {len(buf)}: {exc}') from None
    return Clock(Time(sec, nanosec))


DECODERS = {'sensor_msgs/msg/JointState': decode_joint_state, 'geometry_msgs/msg/WrenchStamped': decode_wrench_stamped,
            'rosgraph_msgs/msg/Clock': decode_clock}
"""The message types read here, by their ROS type name."""


# -- writing ----------------------------------------------------------------------------------------------------
# Why by hand (issue 9), like the reading above: rclpy publishes a message by converting it to C through the
# generated class (and assigning a list to a float64[] field runs the class's checking setter over every
# element first). Measured 2026-12-24: a one-joint JointState published typed 23.8 us of CPU, its bytes packed
# with struct 12.1 us. The graph's 1 kHz writers (membrane_sim's /clock, encoder and force; the controller's
# command and state; the desired force) publish the bytes of a fixed layout: frame, names and sequence lengths
# are set once, so a message is one ``struct.pack`` of the stamp and the numbers (little endian, as rmw_fastrtps
# writes on these machines; rclpy's readers take either byte order). Measured again 2026-12-25 (no reader): the
# controller's 15-channel state 12.9 us typed, 6.4 us as bytes. Tested in tests/test_cdr.py byte for byte against
# rosbags' serializer and read back through rclpy's deserializer (rclpy's own ``serialize_message`` leaves its
# padding bytes as its buffer held them).

def _string(text: str) -> tuple[str, list[bytes]]:
    """A CDR string's format and constant arguments: uint32 length (with the NUL), the bytes, the NUL."""
    raw = text.encode('utf-8') + b'\x00'
    return f'I{len(raw)}s', [len(raw), raw]


class _Layout:
    """A struct format built field by field, its offsets counted from the end of the encapsulation header."""

    def __init__(self) -> None:
        self.fmt = ['<4s']
        self.args: list[object] = [LITTLE + b'\x00\x00']
        self.slots: list[int] = []
        """Where each variable value goes in ``args``."""
        self.size = 0

    def align(self, n: int) -> None:
        pad = -self.size % n
        if pad:
            self.fmt.append(f'{pad}x')
            self.size += pad

    def const(self, fmt: str, values: list[object], size: int, align: int) -> None:
        self.align(align)
        self.fmt.append(fmt)
        self.args.extend(values)
        self.size += size

    def string(self, text: str) -> None:
        fmt, values = _string(text)
        self.const(fmt, values, 4 + len(values[1]), 4)

    def var(self, code: str, n: int, size: int) -> None:
        """``n`` variable values of struct code ``code`` (``size`` bytes each, aligned to it)."""
        if n:
            self.align(size)
            self.fmt.append(f'{n}{code}')
            self.slots.extend(range(len(self.args), len(self.args) + n))
            self.args.extend([0] * n)
            self.size += n * size

    def writer(self) -> tuple[struct.Struct, list[object], list[int]]:
        return struct.Struct(''.join(self.fmt)), self.args, self.slots


class Writer:
    """The CDR bytes of one fixed-layout message: ``pack(values)`` fills the stamp (or the time) and the numbers."""

    __slots__ = ('_pack', '_args', '_slots', 'fields')

    def __init__(self, layout: _Layout, fields: tuple[str, ...]) -> None:
        s, self._args, self._slots = layout.writer()
        self._pack = s.pack
        self.fields = fields
        """The values ``pack`` takes, in order."""

    def pack(self, *values: float | int) -> bytes:
        """The message's bytes with these values (as many as :attr:`fields`; struct raises on a wrong type)."""
        if len(values) != len(self._slots):
            raise TypeError(f'{len(self._slots)} values ({", ".join(self.fields)}), got {len(values)}')
        args = self._args
        for slot, value in zip(self._slots, values, strict=True):
            args[slot] = value
        return self._pack(*args)


def joint_state_writer(frame_id: str = '', names: tuple[str, ...] = (), n_position: int = 0, n_velocity: int = 0,
                       n_effort: int = 0) -> Writer:
    """``sensor_msgs/JointState`` with this frame, these names and sequence lengths.

    ``pack(sec, nanosec, *position, *velocity, *effort)``.
    """
    lay = _Layout()
    lay.var('i', 1, 4)
    lay.var('I', 1, 4)
    lay.string(frame_id)
    lay.const('I', [len(names)], 4, 4)
    for name in names:
        lay.string(name)
    fields = ['sec', 'nanosec']
    for label, n in (('position', n_position), ('velocity', n_velocity), ('effort', n_effort)):
        lay.const('I', [n], 4, 4)
        lay.var('d', n, 8)
        fields += [f'{label}[{i}]' for i in range(n)]
    return Writer(lay, tuple(fields))


def wrench_stamped_writer(frame_id: str = '') -> Writer:
    """``geometry_msgs/WrenchStamped`` with this frame: ``pack(sec, nanosec, fx, fy, fz, tx, ty, tz)``."""
    lay = _Layout()
    lay.var('i', 1, 4)
    lay.var('I', 1, 4)
    lay.string(frame_id)
    lay.var('d', 6, 8)
    return Writer(lay, ('sec', 'nanosec', 'force.x', 'force.y', 'force.z', 'torque.x', 'torque.y', 'torque.z'))


def clock_writer() -> Writer:
    """``rosgraph_msgs/Clock``: ``pack(sec, nanosec)``."""
    lay = _Layout()
    lay.var('i', 1, 4)
    lay.var('I', 1, 4)
    return Writer(lay, ('sec', 'nanosec'))
