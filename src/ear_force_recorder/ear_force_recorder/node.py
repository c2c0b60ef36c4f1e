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
the end. On SIGINT or SIGTERM the bag is closed with its metadata; after a
SIGKILL see ``python -m ear_force_recorder.recover``.
"""

from __future__ import annotations

import json
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError
from ear_force_common.realtime import OBSERVER_PRIORITY
from ear_force_ros.wiring import declare_realtime, guarded, message_class, qos, run_nodes

from .bag import DEFAULT_FLUSH_PERIOD_S, BagError, BagWriter

STATUS = itf.Topic('recorder/status', 'std_msgs/msg/String', itf.LATCHED, None, 'recorder',
                   'waiting | recording | closed: <bag path>, latched')
_BY_NAME = {t.name.lstrip('/'): t for t in itf.TOPICS}
OPTIONAL = (itf.CLOCK_TOPIC.recorded, itf.DIAGNOSTICS_TOPIC.recorded, itf.SAFETY_TRIPPED.recorded,
            itf.SAFETY_STATUS.recorded)
"""Topics that need not have a publisher before 'recording' is announced (no /clock in real time; the
safety topics are latched, so they are recorded even when their publisher joins later)."""


class RecorderNode(Node):
    """Raw subscriptions -> :class:`BagWriter`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        declare_realtime(self, OBSERVER_PRIORITY)      # keeps up with the loop, never delays it
        ro = ParameterDescriptor(read_only=True)
        path = self.declare_parameter('bag_path', '', ro).value
        if not path:
            raise ParamError('recorder: bag_path must name the bag folder to create')
        names = list(self.declare_parameter('topics', [t.name for t in itf.TOPICS], ro).value)
        compression = self.declare_parameter('compression', 'none', ro).value
        flush_s = float(self.declare_parameter('flush_period_s', DEFAULT_FLUSH_PERIOD_S, ro).value)
        meta_text = self.declare_parameter('run_metadata', '{}', ro).value
        ro_number = ParameterDescriptor(read_only=True, dynamic_typing=True)     # 100 or 100.0
        split_mb = float(self.declare_parameter('split_size_mb', 0.0, ro_number).value)
        split_s = float(self.declare_parameter('split_duration_s', 0.0, ro_number).value)
        for name, value in (('split_size_mb', split_mb), ('split_duration_s', split_s)):
            if not value >= 0.0 or value == float('inf'):
                raise ParamError(f'recorder: {name} = {value} must be a finite number >= 0 (0: no limit)')
        try:
            self.run_metadata = json.loads(meta_text)
        except json.JSONDecodeError as exc:
            raise ParamError(f'recorder: run_metadata is not JSON ({exc})') from None
        unknown = [n for n in names if n.lstrip('/') not in _BY_NAME]
        if unknown:
            raise ParamError(f'recorder: unknown topics {unknown}; known: {", ".join(sorted(_BY_NAME))}')
        try:
            self.bag = BagWriter(path, compression=compression, flush_period_s=flush_s,
                                 run_metadata=self.run_metadata,
                                 split_size_bytes=max(1, round(split_mb * 1e6)) if split_mb > 0 else None,
                                 split_duration_s=split_s if split_s > 0 else None)
        except BagError as exc:
            raise ParamError(str(exc)) from None
        self.subs = []
        for name in names:
            topic = _BY_NAME[name.lstrip('/')]
            recorded = topic.recorded
            self.bag.add_topic(recorded, topic.type, topic.qos)
            reader = qos(topic, reader=True, min_depth=itf.RECORDER_READER_DEPTH)   # a stall loses nothing
            self.subs.append(self.create_subscription(
                message_class(topic.type), topic.name, guarded(self, self._writer_for(recorded)), reader, raw=True))
        self.pub_status = self.create_publisher(String, STATUS.name, qos(STATUS))
        self.recording = False
        # A wall-clock timer: in lockstep sim time does not move until recording has been announced.
        self.create_timer(0.05, guarded(self, self.watch), clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_status('waiting')
        self.get_logger().info(f'recording {len(names)} topics to {path} ({compression})')

    def _writer_for(self, topic: str) -> Any:
        clock = self.get_clock()
        write = self.bag.write

        def on_message(data: bytes) -> None:
            write(topic, clock.now().nanoseconds, data)

        return on_message

    def _publish_status(self, status: str) -> None:
        self.pub_status.publish(String(data=f'{status}: {self.bag.path}'))

    def watch(self) -> None:
        """Announce 'recording' once every reader has found its writer (topics that have one)."""
        if not self.recording and all(s.get_publisher_count() > 0 for s in self.subs
                                      if s.topic_name not in OPTIONAL):
            self.recording = True
            self._publish_status('recording')

    def close(self) -> None:
        """Close the bag with its metadata and receive counts (called on shutdown)."""
        if not self.bag.closed:
            self.bag.close(self.run_metadata)
            parts = f' in {len(self.bag.part_files)} files' if self.bag.split else ''
            self.get_logger().info(f'closed {self.bag.path}{parts}: {self.bag.received}')


def main(args: list[str] | None = None) -> int:
    """``ros2 run ear_force_recorder recorder --ros-args -p bag_path:=bags/run1``."""
    return run_nodes([RecorderNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
