"""What the live view serves: its channels, their JSON schemas, the decimation, the messages (pure, no rclpy).

The live node (:mod:`ear_force_live.node`) reads the graph's topics and logs, per
channel, a JSON message at most every ``1 / rate_hz`` of sample time: the first
sample at or after each multiple of the period, by its stamp (so which samples
go out does not depend on when they arrive: in lockstep every 20th sample at
50 Hz, stamps 0, 20, 40 ms ...). Safety messages are never decimated. Every
message carries ``header.stamp`` (sec, nsec: what the Foxglove app calls the
header stamp) and is logged with that stamp as its log time, so the app's
plots are on sample time, the same time axis as the bag.

Values are SI as at every ROS interface (N, m, V, s). A non-finite value
(JSON has no NaN) goes out as null; a message too short to hold the value
(an empty JointState) is skipped and counted, never an exception.

Channels, by Foxglove topic (``config/foxglove/ear_force_live.json`` plots them
by these names; ``tests/test_live.py`` checks that every path it plots exists):
"""

from __future__ import annotations

import ipaddress
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamSpec, Schema

LIVE_SCHEMA = Schema('live', (
    ParamSpec('host', '127.0.0.1', '-', 'address to serve on: 127.0.0.1 (loopback) by default; another address '
              'serves the experiment to the network', live=False),
    ParamSpec('port', 8765, '-', 'WebSocket port (0: any free port, named in the log)', lo=0, hi=65535, live=False),
    ParamSpec('rate_hz', 50.0, 'Hz', 'messages per second per channel, decimated from 1 kHz by sample stamp '
              '(safety: every message)', lo=0.1, hi=1000.0, live=False),
))
"""The live node's parameters."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (or 'localhost')."""
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False

NUMBER = {'type': ['number', 'null']}


@dataclass(frozen=True)
class LiveChannel:
    """One channel of the live view: its Foxglove topic, the graph topic it comes from, its fields."""

    topic: str
    source: itf.Topic
    fields: tuple[str, ...]
    description: str
    decimated: bool = True

    def schema(self) -> dict[str, Any]:
        """The channel's JSON schema (Foxglove shows the fields by name; numbers may be null)."""
        props: dict[str, Any] = {'header': {'type': 'object', 'properties': {'stamp': {
            'type': 'object', 'properties': {'sec': {'type': 'integer'}, 'nsec': {'type': 'integer'}}}}}}
        for f in self.fields:
            props[f] = SAFETY_FIELD_TYPES.get(f, NUMBER) if self.source is itf.SAFETY_STATUS else NUMBER
        return {'type': 'object', 'title': self.topic, 'description': self.description, 'properties': props}


SAFETY_FIELD_TYPES: dict[str, dict[str, Any]] = {
    'level': {'type': 'integer'}, 'tripped': {'type': 'boolean'}, 'reason': {'type': 'string'},
    'message': {'type': 'string'}}
TIMING_FIELDS = ('period_s', 'compute_s', 'lateness_s')

FORCE = LiveChannel('/live/force', itf.WRENCH, ('force_n',), 'the force sensor: force.z [N]')
DESIRED = LiveChannel('/live/desired', itf.DESIRED, ('desired_force_n', 'desired_force_rate_n_per_s'),
                      'the desired force [N] and its rate [N/s] (trajectory_server)')
ERROR = LiveChannel('/live/error', itf.CONTROLLER_STATE, ('error_n',),
                    "the law's force error e_f = desired - measured [N] (force_controller/state e_f_n)")
COMMAND = LiveChannel('/live/command', itf.COMMAND, ('voltage_v',), 'the voltage command [V] (force_controller)')
POSITION = LiveChannel('/live/position', itf.JOINT_STATES, ('position_m', 'velocity_m_per_s'),
                       'the stage encoder [m], and its velocity [m/s] where the driver gives one')
CONTROLLER = LiveChannel('/live/controller', itf.CONTROLLER_STATE, itf.STATE_CHANNELS,
                         "the controller's state channels (force_controller/state, ear_force_common.interfaces)")
TIMING = LiveChannel('/live/timing', itf.CONTROLLER_STATE, TIMING_FIELDS,
                     "the loop's timing per step [s]: period, the law's compute time, stamp-to-command lateness")
SAFETY = LiveChannel('/live/safety', itf.SAFETY_STATUS, ('level', 'tripped', 'reason', 'message'),
                     'the safety supervisor: level (0 OK, 2 ERROR: tripped), the reason and message', decimated=False)

CHANNELS: tuple[LiveChannel, ...] = (FORCE, DESIRED, ERROR, COMMAND, POSITION, CONTROLLER, TIMING, SAFETY)
"""Every channel the live view serves."""

__doc__ += '\n'.join(f'\n* ``{c.topic}`` ({", ".join(c.fields)}): {c.description}.' for c in CHANNELS)


def finite(value: float) -> float | None:
    """``value`` as a JSON number, or None (null) when it is NaN or infinite."""
    value = float(value)
    return value if math.isfinite(value) else None


def header(stamp_ns: int) -> dict[str, Any]:
    """The ``header.stamp`` of a live message."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {'stamp': {'sec': sec, 'nsec': nsec}}


class Decimator:
    """Pass the first stamp at or after each multiple of ``period_ns``; a stamp that goes back restarts it.

    Args:
        period_ns: the output period [ns] (0: pass every stamp).
    """

    def __init__(self, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        self.next_ns: int | None = None
        self.passed = 0
        self.dropped = 0

    def take(self, stamp_ns: int) -> bool:
        """Whether the sample stamped ``stamp_ns`` goes out."""
        if self.next_ns is not None and stamp_ns < self.next_ns - self.period_ns:
            self.next_ns = None                  # a new run (a reset sim, a replayed bag): start again
        if self.next_ns is not None and stamp_ns < self.next_ns:
            self.dropped += 1
            return False
        self.next_ns = (stamp_ns // self.period_ns + 1) * self.period_ns if self.period_ns > 0 else stamp_ns + 1
        self.passed += 1
        return True


def peek_stamp_ns(cdr: bytes) -> int | None:
    """The ``header.stamp`` [ns] of a serialized message whose first field is a std_msgs/Header (WrenchStamped,
    JointState), read from the CDR bytes without deserializing the message; None if too short or not CDR.

    Written by hand (6 bytes of a fixed layout: the 4-byte encapsulation header, then int32 sec and uint32
    nanosec) because it runs for every 1 kHz message the view drops: rclpy's deserialization of a JointState
    costs tens of microseconds, and 49 of 50 messages are dropped by the decimation.
    """
    if len(cdr) < 12 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from('<iI' if cdr[1] == 1 else '>iI', cdr, 4)
    return sec * 1_000_000_000 + nsec


def force_message(stamp_ns: int, force_z_n: float) -> dict[str, Any]:
    """/live/force from a WrenchStamped's stamp and force.z."""
    return {'header': header(stamp_ns), 'force_n': finite(force_z_n)}


def desired_message(stamp_ns: int, position: Sequence[float], velocity: Sequence[float]) -> dict[str, Any] | None:
    """/live/desired from force/desired (JointState: position = force [N], velocity = its rate); None if empty."""
    if len(position) < 1:
        return None
    rate = finite(velocity[0]) if len(velocity) >= 1 else None
    return {'header': header(stamp_ns), 'desired_force_n': finite(position[0]), 'desired_force_rate_n_per_s': rate}


def command_message(stamp_ns: int, position: Sequence[float]) -> dict[str, Any] | None:
    """/live/command from stage/command (JointState, position = voltage [V]); None if empty."""
    if len(position) < 1:
        return None
    return {'header': header(stamp_ns), 'voltage_v': finite(position[0])}


def position_message(stamp_ns: int, position: Sequence[float], velocity: Sequence[float]) -> dict[str, Any] | None:
    """/live/position from stage/joint_states; None if it holds no position."""
    if len(position) < 1:
        return None
    v = finite(velocity[0]) if len(velocity) >= 1 else None
    return {'header': header(stamp_ns), 'position_m': finite(position[0]), 'velocity_m_per_s': v}


def state_messages(stamp_ns: int, names: Sequence[str], values: Sequence[float]) -> dict[str, dict[str, Any]] | None:
    """/live/controller, /live/error and /live/timing from one force_controller/state; None if malformed.

    The channels are read by name (``names``), so a state with other or fewer channels gives nulls, not
    shifted values.
    """
    if len(names) != len(values) or not names:
        return None
    by_name = {str(n): finite(v) for n, v in zip(names, values, strict=True)}
    h = header(stamp_ns)
    return {CONTROLLER.topic: {'header': h, **{c: by_name.get(c) for c in itf.STATE_CHANNELS}},
            ERROR.topic: {'header': h, 'error_n': by_name.get('e_f_n')},
            TIMING.topic: {'header': h, **{c: by_name.get(c) for c in TIMING_FIELDS}}}


def safety_message(stamp_ns: int, level: int, message: str, values: Mapping[str, str]) -> dict[str, Any]:
    """/live/safety from safety/status (DiagnosticStatus: level, message, key/values with the reason)."""
    level = int(level)
    return {'header': header(stamp_ns), 'level': level, 'tripped': level >= 2,
            'reason': str(values.get('reason', '')), 'message': str(message)}
