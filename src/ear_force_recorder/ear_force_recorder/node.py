"""recorder: subscribes raw (serialized CDR, no decode) to the graph's topics and writes one MCAP bag.

Parameters: ``bag_path`` (the bag folder to create; required), ``topics``
(names; default every topic of :data:`ear_force_common.interfaces.TOPICS`),
``compression`` (none | zstd), ``flush_period_s``, ``run_metadata`` (JSON
stored in the bag's custom_data), ``split_size_mb`` and ``split_duration_s``
(start a new file of the bag at this size [MB, 10^6 bytes] or message time
span [s]; 0: no limit, the default; see :class:`ear_force_recorder.bag.BagWriter`).
Each subscription uses the QoS of its publisher as ``interfaces`` records it
(a reliable reader receives nothing from a best-effort writer), with a history of
:data:`ear_force_common.interfaces.RECORDER_READER_DEPTH` samples (30 s at 1 kHz): a
recorder that stalls that long behind a lockstep graph loses nothing. The latched
``recorder/status`` says ``recording`` once every subscription has found its
publisher (the launcher starts a lockstep run only then), and ``closed`` at
the end. On SIGINT or SIGTERM it writes what its readers still hold (up to ``DRAIN_S``), then closes the bag
with its metadata; after a SIGKILL see ``python -m ear_force_recorder.recover``.

``switchable: true`` (read-only; the experiment session's recorder, one for all its cells): ``bag_path`` may
be empty at start and the operator opens and closes bags on the running node, each a complete bag of its own:

* open: ``bag_token`` (the operator token, :mod:`ear_force_safety.operator`), ``run_metadata`` and a new
  ``bag_path`` in one atomic set; the bag starts with the newest message of every latched topic (what a
  recorder started then would have received first); status ``recording: <path>``;
* close: ``bag_token``, ``close_after`` (JSON ``{"/recorded/topic": stamp_ns, ...}``) and ``bag_path: ''``:
  the bag is closed once each named topic has delivered a message whose header stamp (a /clock's time) is at
  least the one given, or once no message has come for ``close_timeout_s`` (a recorder still catching up on a
  backlog keeps waiting), with what is missing logged and stored in the bag
  (``incomplete`` in its custom_data); status ``closed: <path>``, or ``closed: <path> (incomplete: ...)``.
  The bag closes on the message that completes the list, so a topic published *after* the named ones in the
  same step is not waited for: name, for each publishing node, the stream it publishes last in a step
  (membrane_sim: force/wrench after /clock and the encoder; force_controller: its state after the command),
  as the session does with the newest stamps its own readers heard (an event, not a wait). Messages a node
  publishes before a named one reach the recorder first (one participant's messages arrive in order, and the
  events executor takes them in arrival order; ``tests/test_recorder_switch.py``).

Anything else is refused with its reason: a set without the token (a foreign node cannot end a bag or start one
elsewhere), an open bag while one is open, a close with none open, a ``close_after`` that is not such a map.
Messages that arrive while no bag is open are counted (``between_bags`` in the log at the end), not written.
Opening a bag costs a parameter set (milliseconds), starting a recorder process 1.6-3.5 s (2 cores, 2026-12-24).
"""

from __future__ import annotations

import json
import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError
from ear_force_common.realtime import OBSERVER_PRIORITY
from ear_force_ros.wiring import (
    cdr_stamp_ns,
    declare_realtime,
    guarded,
    message_class,
    qos,
    run_nodes,
    starts_with_stamp,
)
from ear_force_safety.operator import TokenParameter

from .bag import DEFAULT_FLUSH_PERIOD_S, BagError, BagWriter

STATUS = itf.Topic('recorder/status', 'std_msgs/msg/String', itf.LATCHED, None, 'recorder',
                   'waiting | recording | closed: <bag path>, latched')
_BY_NAME = {t.name.lstrip('/'): t for t in itf.TOPICS}
OPTIONAL = (itf.CLOCK_TOPIC.recorded, itf.DIAGNOSTICS_TOPIC.recorded, itf.SAFETY_TRIPPED.recorded,
            itf.SAFETY_STATUS.recorded)
"""Topics that need not have a publisher before 'recording' is announced (no /clock in real time; the
safety topics are latched, so they are recorded even when their publisher joins later)."""
DEFAULT_CLOSE_TIMEOUT_S = 10.0
"""How long a closing bag of a switchable recorder waits with no message at all before it closes incomplete."""
DRAIN_S = 5.0
"""How long a stopped recorder goes on writing what its readers still hold (:meth:`RecorderNode.drain`): half the
launcher's wait for a node to end after SIGINT (ear_force_bringup.graph.Graph.stop)."""


class RecorderNode(Node):
    """Raw subscriptions -> :class:`BagWriter`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        declare_realtime(self, OBSERVER_PRIORITY)      # keeps up with the loop, never delays it
        ro = ParameterDescriptor(read_only=True)
        self.switchable = bool(self.declare_parameter('switchable', False, ParameterDescriptor(
            read_only=True, description='bags opened and closed on the running node (bag_token)')).value)
        live = ParameterDescriptor(read_only=not self.switchable)
        path = self.declare_parameter('bag_path', '', live).value
        if not path and not self.switchable:
            raise ParamError('recorder: bag_path must name the bag folder to create')
        names = list(self.declare_parameter('topics', [t.name for t in itf.TOPICS], ro).value)
        self.compression = self.declare_parameter('compression', 'none', ro).value
        self.flush_s = float(self.declare_parameter('flush_period_s', DEFAULT_FLUSH_PERIOD_S, ro).value)
        meta_text = self.declare_parameter('run_metadata', '{}', live).value
        ro_number = ParameterDescriptor(read_only=True, dynamic_typing=True)     # 100 or 100.0
        split_mb = float(self.declare_parameter('split_size_mb', 0.0, ro_number).value)
        split_s = float(self.declare_parameter('split_duration_s', 0.0, ro_number).value)
        self.close_timeout_s = float(self.declare_parameter('close_timeout_s', DEFAULT_CLOSE_TIMEOUT_S,
                                                            ro_number).value)
        for name, value in (('split_size_mb', split_mb), ('split_duration_s', split_s)):
            if not value >= 0.0 or value == float('inf'):
                raise ParamError(f'recorder: {name} = {value} must be a finite number >= 0 (0: no limit)')
        if not 0.0 < self.close_timeout_s < float('inf'):
            raise ParamError(f'recorder: close_timeout_s = {self.close_timeout_s} must be a finite number > 0')
        self.split_bytes = max(1, round(split_mb * 1e6)) if split_mb > 0 else None
        self.split_s = split_s if split_s > 0 else None
        self.run_metadata = self._metadata(meta_text)
        unknown = [n for n in names if n.lstrip('/') not in _BY_NAME]
        if unknown:
            raise ParamError(f'recorder: unknown topics {unknown}; known: {", ".join(sorted(_BY_NAME))}')
        self.topics = [_BY_NAME[name.lstrip('/')] for name in names]
        self.stamped = {t.recorded for t in self.topics if starts_with_stamp(t.type)}
        self.latched: dict[str, bytes] = {}            # switchable: the newest message of each latched topic
        self.newest: dict[str, int] = {}               # the newest header stamp of each stamped topic in this bag
        self.closing: dict[str, int] | None = None     # switchable: the stamps the open bag waits for to close
        self.last_message = 0.0                        # monotonic time of the newest message written
        self.between_bags = 0
        self.bag: BagWriter | None = None
        if path:
            self.bag = self._open(path)
        if self.switchable:
            self.tokens = TokenParameter(self, {'bag_token': 'open or close a bag (switchable recorder)'})
            self.declare_parameter('close_after', '{}', live)
            self.add_on_set_parameters_callback(self._on_set)
        self.subs = []
        for topic in self.topics:
            reader = qos(topic, reader=True, min_depth=itf.RECORDER_READER_DEPTH)   # a stall loses nothing
            self.subs.append(self.create_subscription(
                message_class(topic.type), topic.name, guarded(self, self._writer_for(topic)), reader, raw=True))
        self.pub_status = self.create_publisher(String, STATUS.name, qos(STATUS))
        self.recording = False
        # A wall-clock timer: in lockstep sim time does not move until recording has been announced.
        self.create_timer(0.05, guarded(self, self.watch), clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_status('waiting')
        self.get_logger().info(f'recording {len(names)} topics to {path or "bags opened on request"} '
                               f'({self.compression})')

    @staticmethod
    def _metadata(text: str) -> dict[str, Any]:
        try:
            meta = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParamError(f'recorder: run_metadata is not JSON ({exc})') from None
        if not isinstance(meta, dict):
            raise ParamError('recorder: run_metadata is not a JSON object')
        return meta

    def _open(self, path: str) -> BagWriter:
        """A new bag at ``path`` with every topic declared (ParamError naming the problem)."""
        try:
            bag = BagWriter(path, compression=self.compression, flush_period_s=self.flush_s,
                            run_metadata=self.run_metadata, split_size_bytes=self.split_bytes,
                            split_duration_s=self.split_s)
            for topic in self.topics:
                bag.add_topic(topic.recorded, topic.type, topic.qos)
        except BagError as exc:
            raise ParamError(str(exc)) from None
        self.newest = {}
        return bag

    def _writer_for(self, topic: itf.Topic) -> Any:
        clock = self.get_clock()
        name = topic.recorded
        latched = self.switchable and topic.qos.durability == 'transient_local'
        has_stamp = self.switchable and name in self.stamped    # only a switchable recorder closes on stamps

        def on_message(data: bytes) -> None:
            if latched:
                self.latched[name] = bytes(data)
            bag = self.bag
            if bag is None:
                self.between_bags += 1
                return
            bag.write(name, clock.now().nanoseconds, data)
            self.last_message = time.monotonic()
            if has_stamp:
                ns = cdr_stamp_ns(data)
                if ns is not None and ns > self.newest.get(name, -1):
                    self.newest[name] = ns
                if self.closing is not None:
                    self._close_if_complete()

        return on_message

    # -- switchable: bags opened and closed by the operator -----------------------------------------
    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        """Open (a new ``bag_path``) or close (``bag_path: ''`` with ``close_after``), with the operator token."""
        mine = {p.name: p.value for p in params if p.name in ('bag_path', 'run_metadata', 'close_after')}
        if not mine:
            return SetParametersResult(successful=True)
        verdict = TokenParameter.verdict(params, 'bag_token')
        if verdict is not True:
            return TokenParameter.refused('bag_token', 'open or close a bag') if verdict is False else \
                SetParametersResult(successful=False, reason='bag_path, run_metadata and close_after change only '
                                                             'with bag_token (the operator token) in the same set')
        try:
            meta = self._metadata(mine['run_metadata']) if 'run_metadata' in mine else None
            if 'bag_path' not in mine:
                raise ParamError('recorder: run_metadata and close_after go with a bag_path')
            if mine['bag_path']:
                if self.bag is not None:
                    raise ParamError(f'recorder: {self.bag.path} is open; close it first (bag_path: "")')
                if meta is not None:
                    self.run_metadata = meta
                self.bag = self._open(mine['bag_path'])
                now = self.get_clock().now().nanoseconds
                for name, data in self.latched.items():    # what a recorder started now would get first
                    self.bag.write(name, now, data)
                self._publish_status('recording' if self.recording else 'waiting')   # watch() announces it
                return SetParametersResult(successful=True)
            if self.bag is None:
                raise ParamError('recorder: no bag is open')
            after = self._close_after(mine.get('close_after', '{}'))
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.closing, self.last_message = after, time.monotonic()
        self._publish_status('closing')
        self._close_if_complete()
        return SetParametersResult(successful=True)

    def _close_after(self, text: str) -> dict[str, int]:
        try:
            after = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParamError(f'recorder: close_after is not JSON ({exc})') from None
        if not isinstance(after, dict) or not all(isinstance(v, int) and not isinstance(v, bool)
                                                  for v in after.values()):
            raise ParamError('recorder: close_after must map recorded topic names to integer stamps [ns]')
        unknown = [k for k in after if k not in self.stamped]
        if unknown:
            raise ParamError(f'recorder: close_after names {unknown}, not stamped topics of this recorder '
                             f'({", ".join(sorted(self.stamped))})')
        return after

    def _missing(self) -> dict[str, str]:
        return {name: f'{self.newest.get(name, "none")} < {ns}' for name, ns in (self.closing or {}).items()
                if self.newest.get(name, -1) < ns}

    def _close_if_complete(self, timed_out: bool = False) -> None:
        missing = self._missing()
        if missing and not timed_out:
            return
        assert self.bag is not None
        note = ''
        if missing:
            what = ', '.join(f'{k} {v}' for k, v in sorted(missing.items()))
            note = f' (incomplete: {what})'
            self.bag.set_custom_data('incomplete', json.dumps(missing, sort_keys=True))
            self.get_logger().error(f'{self.bag.path}: closed without the stamps asked for ({what}): no message '
                                    f'for {self.close_timeout_s:g} s')
        self._close_bag()
        self.closing = None
        self._publish_status('closed', note)
        self.bag = None

    def _publish_status(self, status: str, note: str = '') -> None:
        path = self.bag.path if self.bag is not None else ''
        self.pub_status.publish(String(data=f'{status}: {path}{note}'))

    def watch(self) -> None:
        """Announce 'recording' (switchable: 'ready' with no bag open) once every reader has found its writer
        (topics that have one); a closing bag that waits too long is closed incomplete."""
        if self.closing is not None and time.monotonic() - self.last_message > self.close_timeout_s:
            self._close_if_complete(timed_out=True)
        if not self.recording and all(s.get_publisher_count() > 0 for s in self.subs
                                      if s.topic_name not in OPTIONAL):
            self.recording = True
            self._publish_status('recording' if self.bag is not None else 'ready')

    def _close_bag(self) -> None:
        if self.bag is not None and not self.bag.closed:
            self.bag.close(self.run_metadata)
            parts = f' in {len(self.bag.part_files)} files' if self.bag.split else ''
            self.get_logger().info(f'closed {self.bag.path}{parts}: {self.bag.received}')

    def drain(self, timeout_s: float = DRAIN_S) -> int:
        """Write what the readers still hold when the recorder is stopped (one behind its streams: a lockstep graph
        runs ahead of it and the writers keep 30 s, interfaces.SIM_TIME_WRITER_HISTORY_S), taking one message of each
        reader in turn, as the executor would, until all are empty or ``timeout_s`` has passed; returns how many.
        Before it, a stop while the executor was behind ended the bag where the executor was, the rest still in the
        readers (tests/test_recorder_stall.py)."""
        n = 0
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            took = 0
            for sub in self.subs:
                try:
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, True)
                except Exception:  # noqa: BLE001 - a reader already destroyed, a context gone: nothing to take
                    got = None
                if got is not None:
                    sub.callback(got[0])
                    took += 1
            if not took:
                break
            n += took
        if n:
            self.get_logger().info(f'wrote {n} messages still queued at the stop')
        return n

    def close(self) -> None:
        """Write what the readers still hold (:meth:`drain`), close the open bag with its metadata and receive counts
        (called on shutdown)."""
        self.drain()
        self._close_bag()
        if self.between_bags:
            self.get_logger().info(f'{self.between_bags} messages arrived while no bag was open (not recorded)')


def main(args: list[str] | None = None) -> int:
    """``ros2 run ear_force_recorder recorder --ros-args -p bag_path:=bags/run1``."""
    return run_nodes([RecorderNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
