"""player: republish a bag's messages on their topics, raw, on the bag's time (/clock from its stamps).

Usage::

    python -m ear_force_recorder.player <bag> [--rate 1.0] [--loop] [--topics T ...] [--prefix /replay]
        [--clock | --no-clock] [--start S] [--duration S] [--wait-for-subscribers N] [--delay S]
    ros2 run ear_force_recorder player <bag> ...

Every message goes out as the serialized CDR bytes the bag holds (read with
``rosbags``, never deserialised), so what a subscriber receives is byte for
byte what was recorded. Messages go out at their bag timestamps, scaled by
``--rate`` (2.0: twice as fast). Each topic is published with the QoS its live
publisher offers (:mod:`ear_force_common.interfaces`; for a topic the graph
does not know, the QoS the bag recorded), but streams and /clock get a deeper
writer queue (1000 samples, not 100). Measured with the live depth at rate 2
on a loaded machine: in about one run of three, a reader that was busy when
playback started lost the first 9 to 193 messages of a topic (the writer drops
its oldest unacknowledged samples). With 1000: none in 14 runs.

With ``--clock`` (the default) the player owns ``/clock``
(rosgraph_msgs/Clock): before the messages of bag time t it publishes t, at
most once per ``--clock-period-s`` of bag time (1 ms, the graph's sample
time) and always at the last message, so the clock ends at the bag's last
stamp. A recorded ``/clock`` is then not republished (there is one clock).
Viewers (Foxglove/Lichtblick, PlotJuggler) and nodes with ``use_sim_time``
see the recording's time. ``--no-clock`` republishes a recorded ``/clock``
like any other topic.

``--prefix /replay`` moves every topic, ``/clock`` included, under that
namespace (``/replay/force/wrench``, ``/replay/clock``), so a replay never
collides with a live graph. A node that should follow the replay's clock then
remaps it: ``--ros-args -r __ns:=/replay -r /clock:=/replay/clock``.

``--start S`` and ``--duration S`` pick a window (seconds from the bag's first
message); ``--loop`` starts again at its end (the clock jumps back).
``--wait-for-subscribers N`` holds playback until every topic has N readers
(a recorder or a test that must see the first message), then ``--delay`` S
more. At the end the player waits until reliable readers have acknowledged
everything. SIGINT/SIGTERM stop it cleanly (exit status 0); bad arguments or a
bag that cannot be read give one line and exit status 2.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.task import Future
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock as ClockMsg

from ear_force_common import interfaces as itf
from ear_force_common.interfaces import QosSpec
from ear_force_common.params import ParamError
from ear_force_ros.wiring import (
    guarded,
    handle_sigterm,
    message_class,
    qos,
    spin,
    start_checks,
    to_stamp,
    use_discovery_profile,
)

CLOCK = itf.CLOCK_TOPIC.recorded
_KNOWN = {t.recorded: t for t in itf.TOPICS}
PLAY_DEPTH = 1000
"""Writer history of a played stream: 1 s at 1 kHz (the live graph keeps 100 ms)."""
BATCH_BUDGET_S = 0.05
"""At most this long in one timer callback (a fast --rate catches up in slices; signals stay responsive)."""


class PlayerError(ValueError):
    """Bad arguments or a bag that cannot be played; the message names the file or value."""


# -- pure helpers -----------------------------------------------------------------------------------

def remap(topic: str, prefix: str) -> str:
    """The topic a recorded topic is played on: ``remap('/force/wrench', '/replay') == '/replay/force/wrench'``."""
    return (prefix.rstrip('/') + '/' + topic.lstrip('/')) if prefix else '/' + topic.lstrip('/')


def check_prefix(prefix: str) -> str:
    """'' or an absolute namespace ('/replay'); raises PlayerError otherwise."""
    if not prefix:
        return ''
    p = '/' + prefix.strip('/')
    if not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', p):
        raise PlayerError(f'--prefix {prefix!r}: not a ROS namespace (letters, digits, _ and /; no leading digit)')
    return p


def topic_qos(topic: str, offered: Sequence[Any] = ()) -> QosSpec:
    """The QoS to publish a recorded topic with: the graph's (interfaces), else the bag's offered QoS.

    A volatile stream gets a history of at least :data:`PLAY_DEPTH` samples: a reader that
    falls behind a replay (faster than real time, a loaded machine) catches up instead of
    losing the oldest samples. Depth is the writer's own queue, not part of QoS matching,
    so every reader the live publisher matches still matches. A latched topic keeps its
    depth: a late joiner gets the last message, as from the live publisher.
    """
    spec = None
    known = _KNOWN.get('/' + topic.lstrip('/'))
    if known is not None:
        spec = known.qos
    for q in () if spec else offered:
        rel = 'best_effort' if getattr(q.reliability, 'name', '') == 'BEST_EFFORT' else 'reliable'
        dur = 'transient_local' if getattr(q.durability, 'name', '') == 'TRANSIENT_LOCAL' else 'volatile'
        spec = QosSpec(rel, dur, max(int(q.depth), 1))
        break
    spec = spec or itf.STREAM
    if spec.durability == 'volatile' and spec.depth < PLAY_DEPTH:
        spec = QosSpec(spec.reliability, spec.durability, PLAY_DEPTH)
    return spec


@dataclass
class Pacer:
    """Maps bag time to wall time at ``rate``: message t is due at ``wall0 + (t - bag0) / rate``."""

    rate: float
    bag0_ns: int
    wall0_s: float

    def due_s(self, stamp_ns: int) -> float:
        """Wall time (time.monotonic) at which a message of bag time ``stamp_ns`` goes out."""
        return self.wall0_s + (stamp_ns - self.bag0_ns) * 1e-9 / self.rate


@dataclass
class Options:
    """What to play and how (the command line, parsed)."""

    bag: Path
    rate: float = 1.0
    loop: bool = False
    topics: tuple[str, ...] = ()
    prefix: str = ''
    clock: bool = True
    clock_period_s: float = itf.SAMPLE_TIME_NS * 1e-9
    start_s: float = 0.0
    duration_s: float | None = None
    wait_for_subscribers: int = 0
    delay_s: float = 0.0


# -- the node --------------------------------------------------------------------------------------

class PlayerNode(Node):
    """Reads the bag lazily and publishes each message when it is due; ``done`` completes at the end."""

    def __init__(self, opts: Options, **kwargs: Any) -> None:
        super().__init__('player', **kwargs)
        self.opts = opts
        self.done = Future()
        try:
            self.reader = AnyReader([opts.bag])
            self.reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds for a damaged file
            raise PlayerError(f'{opts.bag}: cannot read the bag ({_first_line(exc)})') from None
        wanted = {'/' + t.lstrip('/') for t in opts.topics}
        present = {c.topic for c in self.reader.connections}
        unknown = sorted(wanted - present)
        if unknown:
            self.reader.close()
            raise PlayerError(f'{opts.bag}: no topic {", ".join(unknown)} in the bag; it has '
                              f'{", ".join(sorted(present))}')
        self.pubs: dict[int, Any] = {}            # connection id -> publisher
        by_topic: dict[str, Any] = {}
        for conn in self.reader.connections:
            if (wanted and conn.topic not in wanted) or (opts.clock and conn.topic == CLOCK):
                continue
            if conn.topic not in by_topic:
                try:
                    cls = message_class(conn.msgtype)
                except (ImportError, AttributeError, ValueError):
                    self.get_logger().warning(f'{conn.topic}: type {conn.msgtype} is not installed; skipped')
                    continue
                offered = getattr(conn.ext, 'offered_qos_profiles', ()) or ()
                by_topic[conn.topic] = self.create_publisher(
                    cls, remap(conn.topic, opts.prefix), qos(topic_qos(conn.topic, offered)))
            self.pubs[conn.id] = by_topic[conn.topic]
        self.by_topic = by_topic
        self.clock_pub = (self.create_publisher(ClockMsg, remap(CLOCK, opts.prefix), qos(topic_qos(CLOCK)))
                          if opts.clock else None)
        self.clock_msg = ClockMsg()
        self.connections = [c for c in self.reader.connections if c.id in self.pubs]
        first = self.reader.start_time
        self.window_ns = (first + round(opts.start_s * 1e9),
                          None if opts.duration_s is None else first + round((opts.start_s + opts.duration_s)
                                                                              * 1e9) + 1)
        self.published = 0
        self.loops = 0
        self.max_late_s = 0.0
        self.last_clock_ns: int | None = None
        self.last_ns: int | None = None
        self._messages: Iterator[tuple[Any, int, bytes]] | None = None
        self._pending: tuple[Any, int, bytes] | None = None
        self.pacer: Pacer | None = None
        self._ready_at: float | None = None
        self.create_timer(0.001, guarded(self, self.tick), clock=Clock(clock_type=ClockType.STEADY_TIME))
        names = ', '.join(f'{t} -> {remap(t, opts.prefix)}' for t in sorted(by_topic))
        self.get_logger().info(f'{opts.bag}: {len(by_topic)} topics ({names}); rate {opts.rate:g}'
                               f'{", clock on " + remap(CLOCK, opts.prefix) if opts.clock else ", no clock"}'
                               f'{", looping" if opts.loop else ""}')

    def _ready(self) -> bool:
        n = self.opts.wait_for_subscribers
        pubs = [*self.by_topic.values(), *([self.clock_pub] if self.clock_pub else [])]
        return all(p.get_subscription_count() >= n for p in pubs)

    def _restart(self) -> None:
        start, stop = self.window_ns
        # No connection selected: play nothing (rosbags reads every connection for an empty list).
        self._messages = iter(self.reader.messages(connections=self.connections, start=start, stop=stop)
                              if self.connections else ())
        self._pending = next(self._messages, None)
        bag0 = self._pending[1] if self._pending else start
        self.pacer = Pacer(self.opts.rate, bag0, time.monotonic())
        self.last_clock_ns = None

    @property
    def finished(self) -> bool:
        """True once the whole window was played (a stop signal completes ``done`` with None)."""
        return self.done.done() and self.done.result() is True

    def tick(self) -> None:
        """Publish every message that is due (within a time budget); finish or loop at the end."""
        if self.done.done():
            return
        if self.pacer is None:
            if not self._ready():
                return
            self.get_logger().info('playing')
            self._restart()
        pacer, budget_end = self.pacer, time.monotonic() + BATCH_BUDGET_S
        while self._pending is not None:
            conn, ns, raw = self._pending
            now = time.monotonic()
            due = pacer.due_s(ns)
            if due > now or now > budget_end:
                return
            self.max_late_s = max(self.max_late_s, now - due)
            self._publish_clock(ns, force=False)
            self.pubs[conn.id].publish(raw if isinstance(raw, bytes) else bytes(raw))
            self.published += 1
            self.last_ns = ns
            self._pending = next(self._messages, None)
        if self.last_ns is not None:
            self._publish_clock(self.last_ns, force=True)     # the clock ends at the last stamp
        if self.opts.loop and self.last_ns is not None:
            self.loops += 1
            self.get_logger().info(f'loop {self.loops} done ({self.published} messages so far); again from the start')
            self._restart()
            return
        self._finish()

    def _publish_clock(self, ns: int, force: bool) -> None:
        if self.clock_pub is None or ns == self.last_clock_ns:
            return
        if not force and self.last_clock_ns is not None and \
                ns - self.last_clock_ns < self.opts.clock_period_s * 1e9:
            return
        self.clock_msg.clock = to_stamp(ns)
        self.clock_pub.publish(self.clock_msg)
        self.last_clock_ns = ns

    def _finish(self) -> None:
        # Reliable readers get everything before the player goes away.
        for pub in [*self.by_topic.values(), *([self.clock_pub] if self.clock_pub else [])]:
            pub.wait_for_all_acked(Duration(seconds=5.0))
        self.get_logger().info(f'done: {self.published} messages, last stamp {self.last_ns} ns, '
                               f'max lateness {self.max_late_s * 1e3:.2f} ms')
        self.done.set_result(True)

    def close(self) -> None:
        """Close the bag."""
        self.reader.close()



def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    ap = argparse.ArgumentParser(prog='player', description=__doc__.split('\n')[0])
    ap.add_argument('bag', help='a rosbag2 bag folder (MCAP or SQLite) or an .mcap file')
    ap.add_argument('--rate', type=float, default=1.0, help='playback speed factor (2.0: twice as fast)')
    ap.add_argument('--loop', action='store_true', help='start again at the end')
    ap.add_argument('--topics', nargs='+', default=[], metavar='TOPIC', help='only these recorded topics')
    ap.add_argument('--prefix', default='', help='namespace for every played topic, /clock included (/replay)')
    ap.add_argument('--clock', action=argparse.BooleanOptionalAction, default=True,
                    help='publish /clock from the bag timestamps (default: on)')
    ap.add_argument('--clock-period-s', type=float, default=itf.SAMPLE_TIME_NS * 1e-9,
                    help='at most one /clock message per this much bag time')
    ap.add_argument('--start', type=float, default=0.0, metavar='S', help='start S seconds after the first message')
    ap.add_argument('--duration', type=float, default=None, metavar='S', help='play S seconds')
    ap.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                    help='start only once every topic has N readers')
    ap.add_argument('--delay', type=float, default=0.0, metavar='S',
                    help='wait S seconds (wall) after that before the first message')
    return ap


def parse_options(argv: Sequence[str]) -> Options:
    """Options from the command line (ROS arguments removed); raises PlayerError for bad values."""
    a = build_parser().parse_args(list(argv))
    bag = Path(a.bag)
    if not bag.exists():
        raise PlayerError(f'{bag}: no such file or folder')
    if bag.is_dir() and not (bag / 'metadata.yaml').is_file():
        raise PlayerError(f'{bag}: not a rosbag2 bag (no metadata.yaml)')
    if not a.rate > 0.0 or a.rate == float('inf'):
        raise PlayerError(f'--rate {a.rate}: must be a finite number > 0')
    if not a.start >= 0.0 or (a.duration is not None and not a.duration > 0.0):
        raise PlayerError(f'--start {a.start} / --duration {a.duration}: need start >= 0 and duration > 0')
    if not a.clock_period_s >= 0.0:
        raise PlayerError(f'--clock-period-s {a.clock_period_s}: must be >= 0')
    if a.wait_for_subscribers < 0 or not a.delay >= 0.0:
        raise PlayerError(f'--wait-for-subscribers {a.wait_for_subscribers} / --delay {a.delay}: must be >= 0')
    return Options(bag, a.rate, a.loop, tuple(a.topics), check_prefix(a.prefix), a.clock, a.clock_period_s,
                   a.start, a.duration, a.wait_for_subscribers, a.delay)


def main(args: list[str] | None = None) -> int:
    """``ros2 run ear_force_recorder player <bag> ...``; returns the exit status (2 on bad input).

    Args:
        args: the command line without the program name (default ``sys.argv[1:]``), ROS
            arguments (``--ros-args ...``) included.
    """
    import rclpy
    from rclpy.utilities import remove_ros_args

    argv = ['player', *(sys.argv[1:] if args is None else args)]
    try:
        opts = parse_options(remove_ros_args(argv)[1:])
    except PlayerError as exc:
        print(f'player: {exc}', file=sys.stderr)
        return 2
    use_discovery_profile()
    rclpy.init(args=argv)
    handle_sigterm()
    node = None
    status = 1
    try:
        node = PlayerNode(opts)
        start_checks([node], argv[1:])           # a typo in a -p / params file: one line, exit 2
        status = 0 if spin([node], done=node.done) else 1
        if not node.finished:
            print(f'player: stopped after {node.published} messages (last stamp {node.last_ns} ns)', file=sys.stderr)
    except (PlayerError, ParamError) as exc:
        print(f'player: {exc}', file=sys.stderr)
        status = 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    raise SystemExit(main())
