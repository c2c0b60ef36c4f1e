"""The launcher's observer of the graph: the :class:`Monitor` node and what it needs.

The monitor subscribes to the graph's topics (the 1 kHz streams, the trajectory_server's status, the safety
supervisor's trips, the guard's arming, the controller's enable, the recorder's status), keeps every sample of the
streams it reads as ``{stamp_ns: value}`` maps, and counts what it had to skip. It hands out those raw streams
(:meth:`Monitor.raw_streams`) and its own timing; it does no analysis: aligning the streams into the run's trace and
its statistics is :mod:`ear_force_bringup.summary`'s. Used by the launcher (:mod:`ear_force_bringup.launch`) and
the experiment session (:mod:`ear_force_bringup.session`), which also take :func:`monitor_realtime`.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from ear_force_common import interfaces as itf
from ear_force_common.realtime import LOOP_PRIORITY, RealtimeSettings
from ear_force_common.realtime import apply as realtime_apply
from ear_force_ros.wiring import cdr_stamp_ns, qos, stamp_ns, subscribe
from ear_force_safety.command_gate import UNKNOWN_NAMES, PublisherWatch

PERIOD_I = itf.STATE_CHANNELS.index('period_s')
LATENESS_I = itf.STATE_CHANNELS.index('lateness_s')
U_I = itf.STATE_CHANNELS.index('u_v')
FORCE_I, DESIRED_I, POSITION_I = (itf.STATE_CHANNELS.index(c) for c in itf.STEP_INPUTS)
TRACE_STREAMS = ('force', 'desired', 'position', 'command')
"""The streams of a run's trace (Monitor.raw_streams), each with its newest stamp in Monitor.latest_trace_ns."""
MONITOR_DEPTH = 100_000
"""The launcher's own readers keep a deep queue: they must not lose samples while busy."""


LIGHT_MONITOR = itf.VIEW
"""The QoS of a light monitor's command reader (an experiment session in real time): the session needs only the
newest command's stamp (has the controller stepped to the profile's end?), and the session's recorder keeps every
stream. Best effort, so a session that falls behind costs the controller no retransmissions. Measured 2026-12-15
(2 cores): with the full monitor (five deep reliable 1 kHz readers, about 35 % of a core) beside the graph
(160 %) and the recorder, the soak's session starved and missed its parameter answers."""


UNNAMED = 'a node discovery has not named yet'
"""How a foreign writer is named before DDS discovery has told its node's name."""


def _deep(topic: itf.Topic) -> QoSProfile:
    profile = qos(topic)
    profile.depth = MONITOR_DEPTH
    return profile


def monitor_realtime(mode: str, priority: int, executor_kind: str, tag: str = 'launch') -> None:
    """Put this process (the graph's observer: the launcher, an experiment session) at SCHED_FIFO ``priority``
    in real time with the events executor; one warning where the OS refuses. Call it before starting the
    observer's spin thread (it inherits the setting).

    The observer keeps up with the 1 kHz streams above every time-shared process, at the loop's priority by default
    (realtime.OPERATOR_PRIORITY: below it, it starved on a machine the FIFO graph overloads, and Ctrl-C took up to
    25 s; the graph's nodes start on the default scheduler, SCHED_RESET_ON_FORK, and set their own). The
    experiment session runs
    so too since 2026-12-15, as the launcher's monitor did; it did not cure the real-time soak's stalls
    (docs/safety.md, "Real-time soak"). Not with the single executor: its nodes stay time-shared
    (ear_force_ros.wiring.apply_realtime), and an observer above them starved them (the stage guard did not
    arm within 60 s).
    """
    if mode != 'realtime' or priority <= 0 or executor_kind != 'events':
        return
    got = realtime_apply(RealtimeSettings(priority=priority, reset_on_fork=True),
                         lambda why: print(f'[{tag}] warning: {why}', file=sys.stderr, flush=True))
    if got['sched'] != 'other':
        print(f'[{tag}] monitor at SCHED_FIFO {priority} (the graph\'s 1 kHz nodes ask for {LOOP_PRIORITY})',
              flush=True)


@dataclass(frozen=True)
class Streams:
    """What the monitor received, raw: each stream a ``{stamp_ns: value}`` map, and how to align them.

    The arguments of force_analysis.traces.align, in its order: ``align(force, desired, position, command,
    start_ns, lockstep)`` gives the run's trace (:func:`ear_force_bringup.summary.write_trace`).
    """

    force: dict[int, float]
    desired: dict[int, float]
    position: dict[int, float]
    command: dict[int, float]
    start_ns: int
    """The profile's start stamp (trajectory_server's status): the trace's t = 0."""
    lockstep: bool
    """Lockstep (every stream shares the stamps) or real time (the latest desired force at each sample)."""


class Monitor(Node):
    """The launcher's node: watches the graph's topics and records what it needs."""

    def __init__(self, use_sim_time: bool, streams: bool = True, steps_stamps: bool = False) -> None:
        """What the monitor reads of the 1 kHz streams:

        * lockstep (``use_sim_time``): force, desired force, encoder and command, each deep and reliable (the sim
          waits for every reader; the trace is every sample of each stream);
        * real time: the controller's state only, deep and reliable: one message per step with what the step
          used and gave (itf.STATE_CHANNELS), so the trace is the loop's own and the timing is the loop's.
          Measured 2026-12-23 (2 cores): the five readers took about 22 % of a core beside the graph;
        * ``streams`` False: only the commands, best effort, and no timing (an experiment session in real time,
          whose recorder keeps the streams: see :data:`LIGHT_MONITOR`);
        * ``steps_stamps`` (an experiment session in lockstep, whose recorder keeps the streams): the controller's
          state only, raw and undecoded, for the stamps of its steps (first, newest, count): no reader of the
          streams the loop waits on. Each reader of a stream costs its writer a delivery in every publish, and
          the controller's command publish was 39 % of its busy time with four readers (py-spy, 2026-12-24).
        """
        super().__init__('launcher', parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])
        self.force: dict[int, float] = {}
        self.desired: dict[int, float] = {}
        self.position: dict[int, float] = {}
        self.command: dict[int, float] = {}
        self.status = ''
        self.steps_only = streams and not use_sim_time
        """Real time: the trace comes from force_controller/state (:meth:`on_step`)."""
        self.stream_topics: set[str] = set()
        """The 1 kHz topics this monitor reads: each must have a publisher before the graph counts as matched."""
        self.state_watch = PublisherWatch(itf.COMMANDER_NODE)
        """Who publishes force_controller/state (real time: the trace's one source)."""
        self.state_sub: Any = None
        if steps_stamps:
            self.stream_topics.add(itf.CONTROLLER_STATE.recorded)
            self.create_subscription(JointState, itf.CONTROLLER_STATE.name, self.on_step_stamp,
                                     _deep(itf.CONTROLLER_STATE), raw=True)
        elif self.steps_only:
            self.state_sub = self._stream(itf.CONTROLLER_STATE, self.on_step, _deep(itf.CONTROLLER_STATE))
        elif streams:
            self._stream(itf.WRENCH, self.on_force, _deep(itf.WRENCH))
            self._stream(itf.DESIRED, self.on_desired, _deep(itf.DESIRED))
            self._stream(itf.JOINT_STATES, self.on_joint, _deep(itf.JOINT_STATES))
            self._stream(itf.COMMAND, self.on_command, _deep(itf.COMMAND))
        else:
            self._stream(itf.COMMAND, self.on_command, qos(LIGHT_MONITOR))
        self.create_subscription(String, itf.TRAJECTORY_STATUS.name, self.on_status, qos(itf.TRAJECTORY_STATUS))
        self.recorder = ''
        self.recorder_status = ''
        """The recorder's last status in full ('recording: bags/run1'); :attr:`recorder` is its first word."""
        self.create_subscription(String, 'recorder/status', self.on_recorder, qos(itf.LATCHED))
        self.safety = ''
        """The latest safety trip ('' while none): reason and values from safety/status."""
        self.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name, self.on_safety,
                                 qos(itf.SAFETY_STATUS, reader=True))
        self.period: list[float] = []
        self.lateness: list[float] = []
        self.start_client = self.create_client(Trigger, itf.SRV_TRAJ_START)
        self.sim_start_client = self.create_client(Trigger, itf.SRV_SIM_START)
        self.ctrl_reset_client = self.create_client(Trigger, itf.SRV_CTRL_RESET)
        self.armed: bool | None = None
        """The actuator guard's latched stage/armed (None: not heard yet)."""
        self.create_subscription(Bool, itf.GUARD_ARMED.name, self.on_armed, qos(itf.GUARD_ARMED))
        self.controller_enabled: bool | None = None
        """The controller's latched force_controller/enabled (None: not heard yet)."""
        self.create_subscription(Bool, itf.CONTROLLER_ENABLED.name, self.on_enabled,
                                 qos(itf.CONTROLLER_ENABLED, reader=True))
        self.first_wall: float | None = None
        self.status_wall: dict[str, float] = {}
        """The wall time each trajectory_server status was first heard: the profile's window is running -> end."""
        self.window_force = 0
        self.window_command = 0
        """Force samples (clock ticks) and commands (controller steps) heard while the profile ran (lockstep)."""
        self.window_k: tuple[int, int] | None = None
        """Real time: the first and last sample index stepped while the profile ran: the ticks it spans, counted
        by stamp (samples the controller never stepped count as ticks too)."""
        self.latest_ns = -1
        self.first_force_ns: int | None = None
        self.latest_command_ns = -1
        """The first force stamp and the newest command stamp [ns]: scalars the main thread may read while the
        executor's thread fills the dicts (BackgroundExecutor)."""
        self.steps_heard = 0
        """``steps_stamps``: the controller's steps heard since :meth:`clear_trace`."""
        self.latest_trace_ns = dict.fromkeys(TRACE_STREAMS, -1)
        """The newest stamp [ns] each trace stream has brought (-1: none yet); see :meth:`drained_to`."""
        self.newest: dict[str, int] = {}
        """The newest stamp [ns] of the controller's steps (``steps_stamps``) and of the commands (the light
        monitor), by recorded topic name: a session closes its cell's bag once the recorder has these
        (``recorder`` parameter ``close_after``)."""
        self.start_ns = 0
        self.frozen = False
        """Set when the launcher stops the graph: the trace is what was in by then (the spin thread goes on
        taking messages during the shutdown; what the nodes publish then, a guard's 0 V after the supervisor
        left, say, is no part of the run)."""
        self.lockstep = use_sim_time
        self.skipped: dict[str, int] = {}
        """Messages the launcher skipped, per stream: empty, short, non-finite, a force in another frame
        (never recorded, never raised on)."""

    def _stream(self, topic: itf.Topic, callback: Any, profile: QoSProfile) -> Any:
        self.stream_topics.add(topic.recorded)
        return subscribe(self, topic, callback, profile)

    def foreign_state_writers(self) -> str:
        """Real time: '' while only force_controller publishes force_controller/state, else who else does (every
        writer seen since the start). The trace comes from that topic alone, so another writer would forge it."""
        if self.state_sub is None:
            return ''
        self.state_watch.update(self.get_publishers_info_by_topic(itf.CONTROLLER_STATE.recorded), time.monotonic())
        named = (UNNAMED if any(u and u in n for u in UNKNOWN_NAMES) else n for n in self.state_watch.foreign)
        return ', '.join(sorted(set(named)))

    def _skip(self, stream: str) -> None:
        """Count a message the launcher cannot use (empty, short, non-finite, a force in another frame)."""
        self.skipped[stream] = self.skipped.get(stream, 0) + 1

    @staticmethod
    def _first(msg: JointState) -> float | None:
        """``position[0]`` if the message has one and it is finite, else None."""
        if len(msg.position) < 1 or not math.isfinite(msg.position[0]):
            return None
        return float(msg.position[0])

    def on_force(self, msg: WrenchStamped) -> None:
        if self.frozen:
            return
        ns = stamp_ns(msg.header.stamp)
        f_n = msg.wrench.force.z
        if not math.isfinite(f_n) or msg.header.frame_id != itf.TOOL_FRAME:
            self._skip('force')          # a foreign or broken sample: not part of the run's trace
            return
        if self.first_wall is None:
            self.first_wall = time.monotonic()
        self.force[ns] = f_n
        self.latest_ns = max(self.latest_ns, ns)
        self._newest('force', ns)
        if self.first_force_ns is None or ns < self.first_force_ns:
            self.first_force_ns = ns
        if self.status == 'running':
            self.window_force += 1

    def on_desired(self, msg: JointState) -> None:
        if self.frozen:
            return
        value = self._first(msg)
        if value is None:
            self._skip('desired')
            return
        ns = stamp_ns(msg.header.stamp)
        self.desired[ns] = value
        self._newest('desired', ns)

    def on_joint(self, msg: JointState) -> None:
        if self.frozen:
            return
        value = self._first(msg)
        if value is None:
            self._skip('joint')
            return
        ns = stamp_ns(msg.header.stamp)
        self.position[ns] = value
        self._newest('position', ns)

    def on_step(self, msg: JointState) -> None:
        """force_controller/state (real time): the step's force, desired force, position and command, and its
        timing while the profile runs. A message without the channels, or with a non-finite force, position or
        command, is skipped (counted); a NaN desired force (the controller had none yet) is left out of the trace."""
        if self.frozen:
            return
        if self.state_sub is not None and self.state_sub.get_publisher_count() > 1:
            self._skip('state_writers')  # another writer is there: its messages may be forged (the run loop ends
            return                       # the run; a writer that replaced the controller: by name, there)
        p = msg.position
        if len(p) < len(itf.STATE_CHANNELS) or not all(math.isfinite(p[i]) for i in (FORCE_I, POSITION_I, U_I)):
            self._skip('state')
            return
        ns = stamp_ns(msg.header.stamp)
        if self.first_wall is None:
            self.first_wall = time.monotonic()
        self.force[ns], self.position[ns], self.command[ns] = float(p[FORCE_I]), float(p[POSITION_I]), float(p[U_I])
        if math.isfinite(p[DESIRED_I]):
            self.desired[ns] = float(p[DESIRED_I])
        for stream in TRACE_STREAMS:
            self._newest(stream, ns)
        self.latest_ns = max(self.latest_ns, ns)
        self.latest_command_ns = max(self.latest_command_ns, ns)
        if self.first_force_ns is None or ns < self.first_force_ns:
            self.first_force_ns = ns
        if self.status == 'running':
            self.window_command += 1
            k = itf.sample_index(ns)
            lo, hi = self.window_k or (k, k)
            self.window_k = (min(lo, k), max(hi, k))
            self.period.append(p[PERIOD_I])          # NaN for a first step: timing() drops it
            self.lateness.append(p[LATENESS_I])

    def on_command(self, msg: JointState) -> None:
        if self.frozen:
            return
        value = self._first(msg)
        if value is None:
            self._skip('command')
            return
        ns = stamp_ns(msg.header.stamp)
        self.command[ns] = value
        self._newest('command', ns)
        self._heard(itf.COMMAND, ns)
        self.latest_command_ns = max(self.latest_command_ns, ns)
        if self.status == 'running':
            self.window_command += 1

    def on_step_stamp(self, data: bytes) -> None:
        """``steps_stamps``: a step's stamp; it stands for the sample's force and its command too."""
        ns = cdr_stamp_ns(data)
        if ns is None or self.frozen:
            return
        self.steps_heard += 1
        self._heard(itf.CONTROLLER_STATE, ns)
        if self.first_force_ns is None or ns < self.first_force_ns:
            self.first_force_ns = ns
        self.latest_ns = max(self.latest_ns, ns)
        self.latest_command_ns = max(self.latest_command_ns, ns)
        if self.status == 'running':
            self.window_command += 1

    def on_safety(self, msg: DiagnosticStatus) -> None:
        if msg.level == DiagnosticStatus.ERROR:
            self.safety = msg.message or 'tripped'
            self.get_logger().error(f'safety trip: {self.safety}')

    def on_armed(self, msg: Bool) -> None:
        self.armed = bool(msg.data)

    def on_enabled(self, msg: Bool) -> None:
        self.controller_enabled = bool(msg.data)

    def on_recorder(self, msg: String) -> None:
        self.recorder_status = msg.data
        self.recorder = msg.data.split(':', 1)[0]

    def _newest(self, stream: str, ns: int) -> None:
        if ns > self.latest_trace_ns[stream]:
            self.latest_trace_ns[stream] = ns

    def drained_to(self, end_ns: int) -> bool:
        """Every trace stream that has brought a sample has one stamped at ``end_ns`` or later: the trace is whole to
        there. The streams come on separate readers, so one can lag another: a lockstep run with the sim and the
        controller in one process (``--group``) had its commands in to the end while the force stopped 0.3 s short
        (CI, 2026-12-24)."""
        return all(ns >= end_ns for ns in self.latest_trace_ns.values() if ns >= 0)

    def _heard(self, topic: itf.Topic, ns: int) -> None:
        name = topic.recorded
        if ns > self.newest.get(name, -1):
            self.newest[name] = ns

    def on_status(self, msg: String) -> None:
        self.status = msg.data.split(':', 1)[0]
        self.status_wall.setdefault(self.status, time.monotonic())
        if ' @ ' in msg.data:
            try:
                self.start_ns = int(msg.data.rsplit(' @ ', 1)[1])
            except ValueError:
                self._skip('status')     # not "status: profile @ <ns>": keep the start stamp known so far
        self.get_logger().info(f'trajectory_server: {msg.data}')

    def timing(self) -> dict[str, float]:
        """Real-time step timing seen in the controller's state: periods and sensor-to-command latency."""
        per = np.array([p for p in self.period if np.isfinite(p)])
        lat = np.array(self.lateness)
        if per.size < 10:
            return {}
        return {'steps': int(per.size), 'period_p50_ms': float(np.median(per) * 1e3),
                'period_max_ms': float(per.max() * 1e3), 'on_time_fraction': float(np.mean(per <= 1.5e-3)),
                'gaps_over_1.5ms': int(np.sum(per > 1.5e-3)),
                'latency_p50_ms': float(np.median(lat) * 1e3), 'latency_p99_ms': float(np.percentile(lat, 99) * 1e3),
                'latency_max_ms': float(lat.max() * 1e3)}

    def window(self) -> dict[str, float]:
        """The profile's window (running -> finished or stopped, or now): wall time, ticks, steps, steps/wall s."""
        t0 = self.status_wall.get('running')
        if t0 is None:
            return {}
        t1 = min((self.status_wall[s] for s in ('finished', 'stopped') if s in self.status_wall),
                 default=time.monotonic())
        wall = max(t1 - t0, 1e-9)
        ticks = self.window_force
        if self.steps_only:
            ticks = 0 if self.window_k is None else self.window_k[1] - self.window_k[0] + 1
        return {'profile_wall_s': wall, 'ticks': ticks, 'steps': self.window_command,
                'ticks_stepped_fraction': self.window_command / ticks if ticks else math.nan,
                'steps_per_wall_s': self.window_command / wall}

    def matched(self) -> bool:
        """Every reader of the launcher has found its publisher (so nothing from the start is missed)."""
        return all(s.get_publisher_count() > 0 for s in self.subscriptions
                   if s.topic_name in self.stream_topics or s.topic_name not in (
                       '/recorder/status', itf.CONTROLLER_STATE.recorded, itf.SAFETY_STATUS.recorded))

    def flowing(self) -> bool:
        return all((self.force, self.desired, self.position, self.command))

    def clear_trace(self) -> None:
        """Forget the streams heard so far and what is derived from them (a session's next cell)."""
        for stream in (self.force, self.desired, self.position, self.command):
            stream.clear()
        self.status, self.start_ns, self.first_force_ns, self.latest_command_ns = '', -1, None, -1
        self.window_k = None
        self.newest, self.steps_heard = {}, 0
        self.latest_trace_ns = dict.fromkeys(TRACE_STREAMS, -1)

    def raw_streams(self) -> Streams:
        """The raw streams received so far, as force_analysis.traces.align takes them (no copies)."""
        return Streams(self.force, self.desired, self.position, self.command, self.start_ns, self.lockstep)

    def received(self) -> dict[str, dict[str, float]]:
        """Per stream: how many samples came in and the first and last stamp [s] (0 for an empty stream)."""
        seen = {'force': self.force, 'desired': self.desired, 'position': self.position, 'command': self.command}
        return {k: {'count': len(v), 'first_s': min(v, default=0) * 1e-9, 'last_s': max(v, default=0) * 1e-9}
                for k, v in seen.items()}

