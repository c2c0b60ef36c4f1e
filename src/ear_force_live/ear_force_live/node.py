"""live: the experiment in the Foxglove app while it runs, over the Foxglove WebSocket protocol (foxglove-sdk).

``ros2 run ear_force_live live`` (or ``launch --live``) serves the channels of
:mod:`ear_force_live.channels` on ``ws://127.0.0.1:8765``: force, desired force,
error, command, stage position, the controller's state channels, its timing and
the safety status, decimated from 1 kHz to ``rate_hz`` (50 Hz by default) by
sample stamp. Open the Foxglove app, "Open connection", Foxglove WebSocket,
``ws://127.0.0.1:8765``, then import the layout ``config/foxglove/ear_force_live.json``.

Parameters (read-only, :data:`LIVE_SCHEMA`): ``host`` (127.0.0.1: loopback only;
another address serves the experiment to the network, with a warning), ``port``
(0: any free port; the line ``live view: ws://HOST:PORT`` names it), ``rate_hz``.

It cannot disturb the loop: it reads none of the 1 kHz streams, only the controller's
``force_controller/view`` (50 Hz: one message per 20 ms of sample time with the step's
inputs and outputs, :data:`ear_force_common.interfaces.CONTROLLER_VIEW`), best effort
(:data:`ear_force_common.interfaces.VIEW`: the writer never waits for it or resends to
it), and the safety status. It runs time-shared (no ``realtime.*``), in its own process,
and never publishes on the graph's topics. A viewer that falls behind loses samples of
the view, not of the loop or the bag. Malformed messages are skipped and counted
(``/diagnostics``), never an exception. A graph whose controller runs with
``view.rate_hz: 0`` has nothing to show but the safety status.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError
from ear_force_ros.wiring import Diagnostics, declare_schema, guarded, qos, read_schema, run_nodes, stamp_ns

from . import channels as ch
from .channels import LIVE_SCHEMA, Decimator, is_loopback


class LiveNode(Node):
    """Graph topics -> decimated JSON messages on Foxglove channels (:mod:`ear_force_live.channels`)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('live', **kwargs)
        import foxglove

        declare_schema(self, LIVE_SCHEMA)
        p = read_schema(self, LIVE_SCHEMA)
        host, port = str(p['host']), int(p['port'])
        self.foxglove_context = foxglove.Context()     # this node's own channels and server (several in one process)
        try:
            self.server = foxglove.start_server(name='ear_force live view', host=host, port=port,
                                                context=self.foxglove_context)
        except RuntimeError as exc:
            raise ParamError(f'live: cannot serve on ws://{host}:{port} ({exc}); set live.port (0: any free '
                             'port)') from None
        self.port = int(self.server.port)
        self.url = f'ws://{host}:{self.port}'
        if not is_loopback(host):
            self.get_logger().warning(f'live view on {host}, not loopback: anyone who reaches this address sees '
                                      'the experiment (no authentication)')
        self.channels = {c.topic: foxglove.Channel(c.topic, schema=c.schema(), context=self.foxglove_context)
                         for c in ch.CHANNELS}
        self.decimator = Decimator.at(p['rate_hz'])
        """The view's messages by stamp at rate_hz (the controller sends at most its view.rate_hz)."""
        self.logged = dict.fromkeys(self.channels, 0)
        self.skipped = 0
        """Malformed messages (no values, names and values that disagree) not served."""
        self.subs = [self.create_subscription(JointState, itf.CONTROLLER_VIEW.name, guarded(self, self.on_view),
                                              qos(itf.VIEW))]
        self.subs.append(self.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name,
                                                  guarded(self, self.on_safety), qos(itf.SAFETY_STATUS, reader=True)))
        self.safety: tuple[int, str, dict[str, str]] | None = None
        """The latest safety/status (level, message, values), repeated every second (report)."""
        self.diag = Diagnostics(self)
        self.create_timer(1.0, guarded(self, self.report))
        self.get_logger().info(f'live view: {self.url} ({len(self.channels)} channels at {p["rate_hz"]:g} Hz; '
                               'layout config/foxglove/ear_force_live.json)')

    def _log(self, topic: str, stamp: int, msg: dict[str, Any]) -> None:
        """Log a message on its channel at its sample stamp."""
        self.channels[topic].log(msg, log_time=max(stamp, 0))
        self.logged[topic] += 1

    def on_view(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        out = ch.view_messages(ns, msg.name, msg.position)
        if out is None:
            self.skipped += 1            # malformed: skipped before the decimation, so it takes no good one's slot
            return
        if not self.decimator.take(ns):
            return
        for topic, m in out.items():
            self._log(topic, ns, m)

    def on_safety(self, msg: DiagnosticStatus) -> None:
        ns = self.get_clock().now().nanoseconds
        level = msg.level[0] if isinstance(msg.level, bytes) else int(msg.level)
        values = {kv.key: kv.value for kv in msg.values}
        self.safety = (level, msg.message, values)
        self._log(ch.SAFETY.topic, ns, ch.safety_message(ns, level, msg.message, values))

    def report(self) -> None:
        """/diagnostics: the URL, messages served per channel, malformed ones skipped. And the safety state again:
        safety/status is latched and comes once, often before a viewer has connected (seen in CI: a client that
        subscribed after it got no safety message at all), so the view repeats the latest state every second."""
        if self.safety is not None:
            ns = self.get_clock().now().nanoseconds
            self._log(ch.SAFETY.topic, ns, ch.safety_message(ns, *self.safety))
        self.diag.publish(DiagnosticStatus.OK, f'serving {self.url}',
                          {'url': self.url, 'skipped': self.skipped,
                           **{f'served{t.replace("/", "_")}': n for t, n in self.logged.items()}})

    def close(self) -> None:
        """Stop the WebSocket server (on shutdown)."""
        server, self.server = getattr(self, 'server', None), None
        if server is not None:
            server.stop()


def main(args: list[str] | None = None) -> int:
    """``ros2 run ear_force_live live --ros-args -p port:=8765``."""
    import os

    try:
        os.nice(10)          # a viewer: below every time-shared process of the graph (FIFO ones it never preempts)
    except OSError:
        pass
    return run_nodes([LiveNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
