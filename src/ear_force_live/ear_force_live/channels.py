"""What the live view serves: its channels, their JSON schemas, the decimation, the messages (pure, no rclpy).

The live node (:mod:`ear_force_live.node`) reads one stream of the graph,
``force_controller/view`` (:data:`ear_force_common.interfaces.CONTROLLER_VIEW`: one
message per 20 ms of sample time with everything a step used and made), and the
safety status; it never reads the five 1 kHz streams, so the loop's writers do not
deliver each sample to one more reader. Per channel it logs a JSON message at most
every ``1 / rate_hz`` of sample time (at most the controller's ``view.rate_hz``):
the first sample at or after each multiple of the period, by its stamp (so which
samples go out does not depend on when they arrive: in lockstep every 20th sample
at 50 Hz, stamps 0, 20, 40 ms ...). Safety messages are never decimated. Every
message carries ``header.stamp`` (sec, nsec: what the Foxglove app calls the
header stamp) and is logged with that stamp as its log time, so the app's
plots are on sample time, the same time axis as the bag.

Values are SI as at every ROS interface (N, m, V, s). A non-finite value
(JSON has no NaN) goes out as null; a view message whose names and values
disagree (or an empty one) is skipped and counted, never an exception; a channel
it lacks goes out as null.

Channels, by Foxglove topic (``config/foxglove/ear_force_live.json`` plots them
by these names; ``tests/test_live.py`` checks that every path it plots exists):
"""

from __future__ import annotations

import ipaddress
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ear_force_common import interfaces as itf
from ear_force_common.decimation import Decimator  # noqa: F401 - the live view's, re-exported
from ear_force_common.params import ParamSpec, Schema

LIVE_SCHEMA = Schema('live', (
    ParamSpec('host', '127.0.0.1', '-', 'address to serve on: 127.0.0.1 (loopback) by default; another address '
              'serves the experiment to the network', live=False),
    ParamSpec('port', 8765, '-', 'WebSocket port (0: any free port, named in the log)', lo=0, hi=65535, live=False),
    ParamSpec('rate_hz', 50.0, 'Hz', 'messages per second per channel, decimated by sample stamp from '
              "force_controller/view (the controller's view.rate_hz, 50 Hz by default, is the most it can be; "
              'safety: every message)', lo=0.1, hi=1000.0, live=False),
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

FORCE = LiveChannel('/live/force', itf.CONTROLLER_VIEW, ('force_n',), 'the force sensor: force.z [N]')
DESIRED = LiveChannel('/live/desired', itf.CONTROLLER_VIEW, ('desired_force_n', 'desired_force_rate_n_per_s'),
                      'the desired force [N] and its rate [N/s] (trajectory_server)')
ERROR = LiveChannel('/live/error', itf.CONTROLLER_VIEW, ('error_n',),
                    "the law's force error e_f = desired - measured [N] (force_controller/state e_f_n)")
COMMAND = LiveChannel('/live/command', itf.CONTROLLER_VIEW, ('voltage_v',),
                      'the voltage command [V] (force_controller)')
POSITION = LiveChannel('/live/position', itf.CONTROLLER_VIEW, ('position_m', 'velocity_m_per_s'),
                       'the stage encoder [m], and its velocity [m/s] where the driver gives one')
CONTROLLER = LiveChannel('/live/controller', itf.CONTROLLER_VIEW, itf.STEP_CHANNELS,
                         "the controller's state channels (force_controller/state, ear_force_common.interfaces)")
TIMING = LiveChannel('/live/timing', itf.CONTROLLER_VIEW, TIMING_FIELDS,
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


def view_messages(stamp_ns: int, names: Sequence[str], values: Sequence[float]) -> dict[str, dict[str, Any]] | None:
    """Every decimated channel's message from one force_controller/view (JointState: names VIEW_CHANNELS); None if
    malformed (no values, or names and values that disagree).

    The channels are read by name, so a view with other or fewer channels gives nulls, not shifted values.
    """
    if len(names) != len(values) or not names:
        return None
    v = {str(n): finite(x) for n, x in zip(names, values, strict=True)}
    h = header(stamp_ns)
    return {FORCE.topic: {'header': h, 'force_n': v.get('force_n')},
            DESIRED.topic: {'header': h, 'desired_force_n': v.get('desired_force_n'),
                            'desired_force_rate_n_per_s': v.get('desired_force_rate_n_per_s')},
            COMMAND.topic: {'header': h, 'voltage_v': v.get('u_v')},
            POSITION.topic: {'header': h, 'position_m': v.get('position_m'),
                             'velocity_m_per_s': v.get('velocity_m_per_s')},
            CONTROLLER.topic: {'header': h, **{c: v.get(c) for c in itf.STEP_CHANNELS}},
            ERROR.topic: {'header': h, 'error_n': v.get('e_f_n')},
            TIMING.topic: {'header': h, **{c: v.get(c) for c in TIMING_FIELDS}}}


def safety_message(stamp_ns: int, level: int, message: str, values: Mapping[str, str]) -> dict[str, Any]:
    """/live/safety from safety/status (DiagnosticStatus: level, message, key/values with the reason)."""
    level = int(level)
    return {'header': header(stamp_ns), 'level': level, 'tripped': level >= 2,
            'reason': str(values.get('reason', '')), 'message': str(message)}
