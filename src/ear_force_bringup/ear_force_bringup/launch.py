"""Start the graph, wait until every topic flows, run one experiment to its end, shut down.

Usage::

    python -m ear_force_bringup.launch [--graph config/graph_sim.yaml] [--mode lockstep|realtime]
        [--law aitsmfc] [--set node.param=value ...] [--at T:node.param=value ...]
        [--compose] [--executor events|single] [--seed N] [--run-dir DIR]

Exit status: 0 when the profile finished and every node exited cleanly; 1 when
a node failed, the graph did not come up, or the experiment timed out; 130 on
Ctrl-C (after a clean shutdown). The run folder (default
``log/graph/<date>_<law>_<profile>/``) holds one log per process, the
parameter overrides, ``trace.npz`` (what the launcher saw: stamps, desired
and measured force, position, command) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError, load_ros_params
from ear_force_common.realtime import LOOP_PRIORITY, OPERATOR_PRIORITY, RealtimeSettings
from ear_force_common.realtime import apply as realtime_apply
from ear_force_common.ros import STOP, BackgroundExecutor, handle_sigterm, qos, stamp_ns, subscribe
from ear_force_safety import operator
from ear_force_safety.command_gate import UNKNOWN_NAMES, PublisherWatch
from ear_force_safety.token import TOKEN_ENV, token_path
from force_analysis.traces import align, paper_case, stats_window

from .graph import LIVE, MODES, RECORDER, Graph, GraphSpec, lockstep_readers, lockstep_view_readers, resolve_profile

PERIOD_I = itf.STATE_CHANNELS.index('period_s')
LATENESS_I = itf.STATE_CHANNELS.index('lateness_s')
U_I = itf.STATE_CHANNELS.index('u_v')
FORCE_I, DESIRED_I, POSITION_I = (itf.STATE_CHANNELS.index(c) for c in itf.STEP_INPUTS)
MONITOR_DEPTH = 100_000
"""The launcher's own readers keep a deep queue: they must not lose samples while busy."""


LIGHT_MONITOR = itf.VIEW
"""The QoS of a light monitor's command reader (an experiment session in real time): the session needs only the
newest command's stamp (has the controller stepped to the profile's end?), and its cell's recorder keeps every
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
    (ear_force_common.ros.apply_realtime), and an observer above them starved them (the stage guard did not
    arm within 60 s).
    """
    if mode != 'realtime' or priority <= 0 or executor_kind != 'events':
        return
    got = realtime_apply(RealtimeSettings(priority=priority, reset_on_fork=True),
                         lambda why: print(f'[{tag}] warning: {why}', file=sys.stderr, flush=True))
    if got['sched'] != 'other':
        print(f'[{tag}] monitor at SCHED_FIFO {priority} (the graph\'s 1 kHz nodes ask for {LOOP_PRIORITY})',
              flush=True)


class Monitor(Node):
    """The launcher's node: watches the graph's topics and records what it needs."""

    def __init__(self, use_sim_time: bool, streams: bool = True) -> None:
        """What the monitor reads of the 1 kHz streams:

        * lockstep (``use_sim_time``): force, desired force, encoder and command, each deep and reliable (the sim
          waits for every reader; the trace is every sample of each stream);
        * real time: the controller's state only, deep and reliable: one message per step with what the step
          used and gave (itf.STATE_CHANNELS), so the trace is the loop's own and the timing is the loop's.
          Measured 2026-12-23 (2 cores): the five readers took about 22 % of a core beside the graph;
        * ``streams`` False: only the commands, best effort, and no timing (an experiment session in real time,
          whose recorder keeps the streams: see :data:`LIGHT_MONITOR`).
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
        if self.steps_only:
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
        self.desired[stamp_ns(msg.header.stamp)] = value

    def on_joint(self, msg: JointState) -> None:
        if self.frozen:
            return
        value = self._first(msg)
        if value is None:
            self._skip('joint')
            return
        self.position[stamp_ns(msg.header.stamp)] = value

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
        self.recorder = msg.data.split(':', 1)[0]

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

    def trace(self) -> dict[str, np.ndarray]:
        """The aligned trace of what the launcher received (see force_analysis.traces.align)."""
        return align(self.force, self.desired, self.position, self.command, self.start_ns, self.lockstep)


@dataclass
class Scheduled:
    """A parameter change at a time (seconds since the first sample)."""

    at_s: float
    node: str
    name: str
    value: Any
    done: bool = False


def _parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def _parse_set(item: str) -> tuple[str, str, Any]:
    """'node.param=value' -> (node, param, value)."""
    key, sep, value = item.partition('=')
    node, dot, name = key.partition('.')
    if not sep or not dot or not name:
        raise ParamError(f'--set {item!r}: expected node.param=value, e.g. force_controller.law=pi')
    return node, name, _parse_value(value)


def check_set_node(spec: GraphSpec, node: str, what: str, record: bool, live: bool = False) -> None:
    """Refuse (ParamError naming ``what``) an override for a node the graph will not run.

    The parameter names themselves are checked by each node at its start (run_nodes); the
    launcher then reports that node's one-line error as the option it came from.
    """
    spec.check_node(node, what)
    if node == RECORDER.node and not record:
        raise ParamError(f'{what}: the recorder runs only with --record')
    if node == LIVE.node and not live:
        raise ParamError(f'{what}: the live view runs only with --live')


def _parse_at(item: str) -> Scheduled:
    """'T:node.param=value' -> Scheduled."""
    at, sep, rest = item.partition(':')
    try:
        t = float(at)
    except ValueError:
        raise ParamError(f'--at {item!r}: expected T:node.param=value with T in seconds') from None
    node, name, value = _parse_set(rest)
    return Scheduled(t, node, name, value)


def _set_remote(executor: Any, node: Node, target: str, name: str, value: Any, timeout_s: float = 5.0) -> str:
    """Set a parameter on another node (spinning the launcher's own executor); '' or the reason."""
    from rclpy.parameter_client import AsyncParameterClient

    clients = _PARAM_CLIENTS.setdefault(id(node), {})
    client = clients.get(target) or clients.setdefault(target, AsyncParameterClient(node, target))
    if not client.wait_for_services(timeout_sec=timeout_s):
        return f'{target} has no parameter services'
    future = client.set_parameters([Parameter(name, value=value)])
    executor.spin_until_future_complete(future, timeout_sec=timeout_s)
    if not future.done():
        return f'{target}: no answer to set {name}'
    result = future.result().results[0]
    return '' if result.successful else result.reason


_PARAM_CLIENTS: dict[int, dict[str, Any]] = {}


def use_run_token(run_dir: Path) -> Path:
    """The operator token file of this run: ``$EAR_FORCE_OPERATOR_TOKEN`` if set, else ``run_dir/operator_token``.

    Sets the variable for this process and every node it starts; the nodes create the file (mode 0600).
    """
    os.environ.setdefault(TOKEN_ENV, str(Path(run_dir).resolve() / 'operator_token'))
    return token_path()


def operator_call(executor: Any, node: Node, action: Any, graph: Graph | None = None, attempts: int = 3) -> str:
    """An operator action (``operator.enable``, ``operator.reset``) with retries (a dropped DDS answer).

    Raises:
        RuntimeError: refused (the reason), or a node exited.
    """
    why = ''
    for _ in range(attempts):
        ok, why = action(executor, node)
        if ok:
            return why
        if graph is not None and graph.failed():
            raise RuntimeError(f'node exited: {graph.failure_report()}')
        if 'no answer' not in why:
            break
    raise RuntimeError(f'{getattr(action, "__name__", "operator action")} refused: {why}')


def run(args: argparse.Namespace) -> int:
    """Run one experiment; returns the exit status."""
    graph_file, root = resolve_profile(args.graph, args.root)
    spec = GraphSpec.from_yaml(graph_file, root=root)
    overrides: dict[str, dict[str, Any]] = {}
    origins: dict[tuple[str, str], str] = {}       # where each override came from, for a node's error
    for item in args.set or []:
        node, name, value = _parse_set(item)
        check_set_node(spec, node, f'--set {item}', bool(args.record), bool(args.live))
        overrides.setdefault(node, {})[name] = value
        origins[(node, name)] = f'--set {item}'
    if args.law:
        overrides.setdefault('force_controller', {})['law'] = args.law
        origins[('force_controller', 'law')] = f'--law {args.law}'
    if args.seed is not None:
        overrides.setdefault('membrane_sim', {})['seed'] = args.seed
        origins[('membrane_sim', 'seed')] = f'--seed {args.seed}'
    schedule = [_parse_at(a) for a in args.at or []]
    for item, sched in zip(args.at or [], schedule, strict=True):
        check_set_node(spec, sched.node, f'--at {item}', bool(args.record), bool(args.live))
    if args.mode == 'lockstep':
        # Every writer waits for all its readers (node, launcher, recorder, supervisor) before the first sample.
        for node, n in lockstep_readers(spec, bool(args.record)).items():
            overrides.setdefault(node, {}).setdefault('min_subscribers', n)
        for node, values in lockstep_view_readers(bool(args.record), bool(args.live)).items():
            for key, n in values.items():
                overrides.setdefault(node, {}).setdefault(key, n)
    # The profile the trajectory_server will run: its parameter file plus our overrides.
    traj_files = [e for e in spec.nodes if e.node == 'trajectory_server']
    profile_params: dict[str, Any] = {}
    for f in spec.param_files(traj_files[0]) if traj_files else []:
        profile_params.update(load_ros_params(f, 'trajectory_server'))
    from trajectory_server.profiles import PROFILE_SCHEMA

    profile_params.update(overrides.get('trajectory_server', {}))
    profile_params = {k: v for k, v in profile_params.items() if k in PROFILE_SCHEMA}
    lo, hi, window_text = stats_window(profile_params)
    law = overrides.get('force_controller', {}).get('law') or _law_from_files(spec)
    stamp = time.strftime('%Y%m%d-%H%M%S')
    run_name = args.name or f'{stamp}_{law}_{profile_params.get("profile", "scurve")}_{args.mode}'
    run_dir = Path(args.run_dir) if args.run_dir else root / 'log' / 'graph' / run_name
    bag_path = None
    standalone = []
    if args.record:
        bag_path = (Path(args.bag_dir) if args.bag_dir else root / 'bags') / run_name
        meta = run_metadata(spec, root, overrides, profile_params, law, args)
        # --compression and --split-* are defaults that a --set recorder.* overrides (an experiment's session
        # settings arrive as --set); the bag's path, metadata and clock are the launcher's own.
        overrides['recorder'] = {'compression': args.compression, 'split_size_mb': float(args.split_size_mb),
                                 'split_duration_s': float(args.split_duration_s),
                                 **overrides.get('recorder', {}),
                                 'bag_path': str(bag_path),
                                 'run_metadata': json.dumps(meta, sort_keys=True, default=str),
                                 'use_sim_time': args.mode == 'lockstep'}
        standalone.append(RECORDER)
    if args.live:
        standalone.append(LIVE)
        overrides['live'] = {'use_sim_time': args.mode == 'lockstep', **overrides.get('live', {})}
        from ear_force_live.channels import LIVE_SCHEMA

        live = {**LIVE_SCHEMA.defaults(), **overrides['live']}
        print(f'[launch] live view: ws://{live["host"]}:{live["port"]} (Foxglove app: '
              'Open connection, Foxglove WebSocket; layout config/foxglove/ear_force_live.json)', flush=True)
    token_file = use_run_token(run_dir)
    graph = Graph(spec, args.mode, run_dir, compose=args.compose, executor=args.executor, overrides=overrides,
                  standalone=standalone, origins=origins)
    print(f'[launch] operator token: {token_file} (reset, enable: python -m ear_force_safety.operator --help)',
          flush=True)
    print(f'[launch] {spec.profile} graph, {args.mode}, law {law}, '
          f'{"composed in one process" if args.compose else "one process per node"}, '
          f'{args.executor} executor; logs in {run_dir}', flush=True)
    rclpy.init()
    handle_sigterm()
    monitor = Monitor(use_sim_time=(args.mode == 'lockstep'))
    from rclpy.experimental import EventsExecutor

    executor = BackgroundExecutor(EventsExecutor())
    executor.add_node(monitor)
    monitor_realtime(args.mode, args.monitor_priority, args.executor)
    executor.start()       # after the real-time settings: the spin thread inherits them
    status, reason = 1, ''
    t_wall0 = time.monotonic()
    cpu_start: dict[str, float] = {}
    cpu_wall0 = t_wall0
    try:
        graph.start()
        deadline = time.monotonic() + args.startup_timeout_s
        idle = Future()
        ready = (lambda: monitor.matched() and monitor.recorder == 'recording') if args.record else monitor.matched
        if args.mode == 'lockstep':
            _call(executor, monitor, monitor.sim_start_client, 'membrane_sim/start', args.startup_timeout_s,
                  ready, graph, took_effect=lambda: bool(monitor.force))
        while rclpy.ok() and not STOP['requested'] and not monitor.flowing():
            executor.spin_until_future_complete(idle, timeout_sec=0.1)
            if graph.failed():
                raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the graph did not come up within {args.startup_timeout_s:g} s')
        if STOP['requested']:
            raise KeyboardInterrupt
        print(f'[launch] every topic flows ({time.monotonic() - t_wall0:.1f} s)', flush=True)
        if args.mode == 'realtime':
            # The law from scratch and enabled right at the start: whatever it did to an idle plant while
            # the graph came up (a law with 0 N desired and no contact drifts) is gone. The hardware
            # profile starts the controller disabled, so nothing moves before this point.
            # The actuator's guard passes commands only once it has seen the supervisor's cleared state
            # (stage/armed); a profile started before that ran against 0 V (seen once on the hardware profile).
            while not monitor.armed:
                executor.spin_until_future_complete(idle, timeout_sec=0.05)
                if graph.failed():
                    raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
                if monitor.safety:               # tripped before the run: latched, the guard cannot arm without a reset
                    raise RuntimeError(f'safety trip: {monitor.safety}')
                if time.monotonic() > deadline:
                    raise RuntimeError(f'the stage guard did not arm within {args.startup_timeout_s:g} s (see '
                                       'membrane_sim/usm_driver diagnostics: arm_state)')
            operator_call(executor, monitor, operator.enable, graph)
            _call(executor, monitor, monitor.ctrl_reset_client, 'force_controller/reset', args.startup_timeout_s,
                  ready, graph, took_effect=lambda: False)     # after enable: fresh, not a handover from 0 V
            _call(executor, monitor, monitor.start_client, 'trajectory_server/start', args.startup_timeout_s,
                  ready, graph, took_effect=lambda: monitor.status == 'running')
        first_ns = None
        deadline = time.monotonic() + args.timeout_s
        while rclpy.ok() and not STOP['requested']:
            executor.spin_until_future_complete(idle, timeout_sec=0.05)
            if first_ns is None and monitor.first_force_ns is not None:
                first_ns = monitor.first_force_ns
                cpu_start, cpu_wall0 = graph.cpu_seconds(), time.monotonic()
            for item in schedule:
                if not item.done and first_ns is not None and (monitor.latest_ns - first_ns) * 1e-9 >= item.at_s:
                    item.done = True
                    if (item.node, item.name, item.value) == (itf.COMMANDER_NODE, 'enabled', True):
                        ok, why = operator.enable(executor, monitor)      # enabling needs the operator token
                        why = '' if ok else why
                    else:
                        why = _set_remote(executor, monitor, item.node, item.name, item.value)
                    print(f'[launch] t = {item.at_s:g} s: {item.node}.{item.name} = {item.value!r}'
                          f'{" rejected: " + why if why else ""}', flush=True)
            if monitor.safety:
                raise RuntimeError(f'safety trip: {monitor.safety}')
            foreign = monitor.foreign_state_writers()
            if foreign:
                raise RuntimeError(f'another writer on {itf.CONTROLLER_STATE.recorded} ({foreign}): the run\'s trace '
                                   'would not be the controller\'s; stopped')
            if monitor.status in ('finished', 'stopped'):
                status = 0 if monitor.status == 'finished' else 1
                reason = monitor.status
                _drain_to(executor, monitor, first_ns, hi)
                if monitor.safety:        # a trip while the graph still ran (2026-12-23: force_limit 0.3 s after)
                    raise RuntimeError(f'safety trip: {monitor.safety} (after the profile was {monitor.status})')
                break
            if graph.failed():
                raise RuntimeError(f'node exited during the run: {graph.failure_report()}')
            if not executor.running():
                raise RuntimeError(f'the launcher\'s executor stopped: {executor.error!r}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the experiment did not finish within {args.timeout_s:g} s')
        else:
            status, reason = 130, 'interrupted'
    except (KeyboardInterrupt, ExternalShutdownException):
        status, reason = 130, 'interrupted'
    except Exception as exc:  # noqa: BLE001 - whatever happens, the graph is stopped below
        if STOP['requested']:      # an interrupt that surfaced through pybind11
            status, reason = 130, 'interrupted'
        else:
            status, reason = 1, str(exc)
            if not isinstance(exc, (RuntimeError, ParamError)):
                import traceback

                traceback.print_exc()
            print(f'[launch] ERROR: {exc}', file=sys.stderr, flush=True)
    off_after_trip_s = _await_controller_off(executor, monitor) if monitor.safety and status != 130 else None
    cpu_end = graph.cpu_seconds()
    try:
        topics = {name: types for name, types in monitor.get_topic_names_and_types()}
    except Exception:  # noqa: BLE001 - after Ctrl-C the context may be gone already
        topics = {}
    wall = time.monotonic() - t_wall0
    run_wall = time.monotonic() - monitor.first_wall if monitor.first_wall is not None else wall
    # Drain what is still queued (not after Ctrl-C), then stop the graph.
    with contextlib.suppress(KeyboardInterrupt):
        executor.spin_until_future_complete(Future(), timeout_sec=0.2)
    monitor.frozen = True
    codes = graph.stop()
    if not executor.stop():
        print('[launch] warning: the monitor was still reading its backlog 5 s after the graph stopped; '
              'its trace may end early', file=sys.stderr, flush=True)
    executor.remove_node(monitor)
    trace = monitor.trace()
    monitor_timing = monitor.timing()
    window = monitor.window()
    seen = {'force': monitor.force, 'desired': monitor.desired, 'position': monitor.position,
            'command': monitor.command}
    received = {k: {'count': len(v), 'first_s': min(v, default=0) * 1e-9, 'last_s': max(v, default=0) * 1e-9}
                for k, v in seen.items()}
    monitor.destroy_node()
    rclpy.try_shutdown()
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad and status == 0:
        status, reason = 1, f'node exit codes {bad}'
    if bad:
        print(f'[launch] node exit codes: {codes} (logs: {run_dir})', file=sys.stderr, flush=True)
    np.savez(run_dir / 'trace.npz', **trace)
    summary = _summarise(trace, lo, hi, window_text, law, profile_params, args, run_wall, reason, codes)
    summary['total_wall_time_s'] = wall
    summary['topics'] = topics
    summary['bag'] = str(bag_path) if bag_path else None
    summary['pids'] = graph.pids()
    span = max(time.monotonic() - cpu_wall0, 1e-9) if cpu_start else 0.0
    if cpu_start and span:
        summary['cpu_percent'] = {n: 100.0 * (cpu_end.get(n, 0.0) - cpu_start.get(n, 0.0)) / span for n in cpu_start}
        summary['cpu_percent_graph'] = sum(summary['cpu_percent'].values())
    summary['timing'] = monitor_timing
    if window:
        # Counted over the profile's window (running -> end), not from the first sample: the idle time
        # before the start is no part of the loop's speed. samples_per_wall_s keeps the old measure.
        summary['samples_per_wall_s'] = summary.get('steps_per_wall_s')
        summary['steps_per_wall_s'] = window['steps_per_wall_s']
        summary['profile_window'] = window
        if monitor_timing:
            monitor_timing['ticks_stepped_fraction'] = window['ticks_stepped_fraction']
    summary['received'] = received
    summary['skipped'] = dict(monitor.skipped)      # messages left out of the trace, by reason
    if off_after_trip_s is not None:
        summary['controller_off_after_trip_s'] = off_after_trip_s
    (run_dir / 'summary.json').write_text(json.dumps(summary, indent=1))
    _print_summary(summary)
    if bag_path:
        print(f'[launch] bag: {bag_path}', flush=True)
    print(f'[launch] {reason or "done"}; exit {status}; run folder {run_dir}', flush=True)
    return status


def _call(executor: Any, monitor: Monitor, client: Any, what: str, timeout_s: float, ready: Any,
          graph: Graph, took_effect: Any, request: Any = None) -> None:
    """Wait for ``ready()`` and the service, call it (std_srvs/Trigger, or ``request``), and insist on success.

    A DDS service can drop its response when the client's reply reader is not matched yet
    ("failed to send response (timeout)", seen once in 50 runs), so the call also counts as
    answered once ``took_effect()`` shows its effect (data flowing, a status change).
    """
    idle = Future()
    deadline = time.monotonic() + timeout_s
    while not (ready() and client.service_is_ready()):
        if STOP['requested']:
            raise KeyboardInterrupt
        executor.spin_until_future_complete(idle, timeout_sec=0.05)
        if graph.failed():
            raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
        if time.monotonic() > deadline:
            raise RuntimeError(f'{what}: the graph was not matched within {timeout_s:g} s')
    future = client.call_async(request if request is not None else Trigger.Request())
    deadline = time.monotonic() + 10.0
    while not future.done() and not took_effect() and time.monotonic() < deadline:
        executor.spin_until_future_complete(future, timeout_sec=0.05)
    failed = ''
    if future.done() and not future.result().success:
        failed = f'{what} failed: {future.result().message}'
    elif not future.done() and not took_effect():
        failed = f'{what} failed: no answer and no effect within 10 s'
    if failed:
        # A node that refused its start (a parameter typo, say) may have answered on its way out: its own
        # one-line error is the reason, not the failed call.
        deadline = time.monotonic() + 2.0
        while not graph.failed() and time.monotonic() < deadline:
            executor.spin_until_future_complete(idle, timeout_sec=0.05)
        if graph.failed():
            raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
        raise RuntimeError(failed)


TRIP_OFF_WAIT_S = 5.0
"""After a safety trip the graph is stopped once the controller has said it is disabled (force_controller/enabled
false), or after this long. The actuator's guard holds 0 V from the trip on whatever the controller does; the
controller's own disable is the second layer, and stopping it first left it unsaid: on a saturated machine its
executor reached the trip 0.5 s after the supervisor, behind its input backlog (CI, 2026-12-23)."""


def _await_controller_off(executor: Any, monitor: Monitor, limit_s: float = TRIP_OFF_WAIT_S) -> float | None:
    """Spin until the controller reports disabled; the wait [s], or None (warned) if it did not within ``limit_s``."""
    t0 = time.monotonic()
    idle = Future()
    with contextlib.suppress(KeyboardInterrupt):
        while monitor.controller_enabled is not False and time.monotonic() - t0 < limit_s and rclpy.ok():
            if STOP['requested'] or not executor.running():
                break
            executor.spin_until_future_complete(idle, timeout_sec=0.05)
    if monitor.controller_enabled is False:
        return time.monotonic() - t0
    print(f'[launch] warning: the controller had not reported disabled {time.monotonic() - t0:.1f} s after the '
          'safety trip (the guard holds 0 V regardless); stopping the graph', file=sys.stderr, flush=True)
    return None


def _drain_to(executor: Any, monitor: Monitor, first_ns: int | None, end_s: float, limit_s: float = 2.0) -> None:
    """After 'finished', keep reading until the command for the profile's last sample is in."""
    if first_ns is None:
        return
    end_ns = first_ns + int(round(end_s * 1e9))
    deadline = time.monotonic() + limit_s
    idle = Future()
    while time.monotonic() < deadline and rclpy.ok() and monitor.latest_command_ns < end_ns:
        executor.spin_until_future_complete(idle, timeout_sec=0.02)


def run_metadata(spec: GraphSpec, root: Path, overrides: dict[str, dict[str, Any]],
                 profile_params: dict[str, Any], law: str, args: argparse.Namespace) -> dict[str, Any]:
    """What a bag needs to be read without the lab notebook: law and parameters, profile, plant, commit."""
    import subprocess

    from force_controller.laws import law_params_from_ros, law_schema
    from membrane_sim.plant import PLANT_GROUPS, PlantParams

    def files_of(node: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for e in spec.nodes:
            if e.node == node:
                for f in spec.param_files(e):
                    out.update(load_ros_params(f, node))
        out.update(overrides.get(node, {}))
        return out

    ctrl = files_of('force_controller')
    law_params = law_schema(law).resolve(law_params_from_ros(ctrl, law))
    nodes = {e.node for e in spec.nodes}
    sim = files_of('membrane_sim')
    if 'membrane_sim' in nodes:
        plant_over = {k: v for k, v in sim.items() if k.split('.', 1)[0] in PLANT_GROUPS}
        plant: dict[str, Any] | None = PlantParams.from_file(overrides=plant_over).as_flat()
        hardware: Any = 'simulation (membrane_sim)'
    else:
        # The hardware's identity as configured: the drivers' parameters (backend, device, axis,
        # calibration file) and the calibration itself. The drivers log *IDN? and the unit's serial.
        plant = None
        hardware = {n: files_of(n) for n in ('usm_driver', 'force_sensor') if n in nodes}
        cal = hardware.get('force_sensor', {}).get('calibration_file')
        if cal:
            try:
                from ear_force_common.params import find_config

                hardware['force_sensor_calibration'] = yaml.safe_load(find_config(cal).read_text())
            except (OSError, ParamError, yaml.YAMLError) as exc:
                hardware['force_sensor_calibration'] = f'unreadable: {exc}'
    try:
        commit = subprocess.run(['git', '-C', str(root), 'rev-parse', 'HEAD'], capture_output=True, text=True,
                                timeout=5).stdout.strip() or 'unknown'
        dirty = bool(subprocess.run(['git', '-C', str(root), 'status', '--porcelain', '--untracked-files=no'],
                                    capture_output=True, text=True, timeout=5).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = 'unknown', False
    return {'law': law, 'law_params': law_params, 'profile': profile_params, 'plant': plant,
            'seed': sim.get('seed', 0), 'mode': args.mode, 'compose': args.compose, 'executor': args.executor,
            'graph': spec.profile, 'git_commit': commit, 'git_dirty': dirty,
            'start_time': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'hardware': hardware}


def _law_from_files(spec: GraphSpec) -> str:
    for e in spec.nodes:
        if e.node == 'force_controller':
            for f in spec.param_files(e):
                law = load_ros_params(f, 'force_controller').get('law')
                if law:
                    return str(law)
    return 'aitsmfc'


def _summarise(trace: dict[str, np.ndarray], lo: float, hi: float, window_text: str, law: str,
               profile_params: dict[str, Any], args: argparse.Namespace, wall: float, reason: str,
               codes: dict[str, int]) -> dict[str, Any]:
    from force_analysis.metrics import error_stats
    from force_analysis.paper import PAPER

    t = trace['t_s']
    out: dict[str, Any] = {'law': law, 'mode': args.mode, 'compose': args.compose, 'executor': args.executor,
                           'profile': profile_params, 'samples': int(t.size), 'wall_time_s': wall,
                           'end': reason, 'exit_codes': codes, 'window': window_text}
    if t.size:
        out['steps_per_wall_s'] = t.size / max(wall, 1e-9)
        k = np.rint(t / (itf.SAMPLE_TIME_NS / 1e9)).astype(np.int64)
        out['missing_samples'] = int(k[-1] - k[0] + 1 - k.size)
    try:
        st = error_stats(t, trace['desired_force_n'] - trace['measured_force_n'], (lo, hi))
        out['stats'] = st.as_dict()
    except ValueError as exc:
        out['stats_error'] = str(exc)
    case = paper_case(profile_params)
    if case:
        out['paper'] = {'case': case, **PAPER[case].get(law, {})}
    return out


def _print_summary(s: dict[str, Any]) -> None:
    if 'stats' not in s:
        print(f'[launch] no statistics: {s.get("stats_error", "no samples")}', flush=True)
        return
    st = s['stats']
    paper = s.get('paper', {})

    def mn(v: float | None) -> str:
        return '—' if v is None else f'{v * 1e3:.2f} mN'

    print(f'[launch] {s["law"]} on {s["profile"].get("profile", "scurve")} ({s["window"]}), '
          f'{s["samples"]} samples, {s.get("steps_per_wall_s", 0):.0f} steps per wall second', flush=True)
    print(f'         e_rms {mn(st["e_rms"])} (paper {mn(paper.get("e_rms"))}), '
          f'e_max {mn(st["e_max"])} (paper {mn(paper.get("e_max"))})', flush=True)
    tm = s.get('timing') or {}
    if tm:
        print(f'         steps on time (<= 1.5 ms) {100 * tm["on_time_fraction"]:.2f} %, sensor-to-command latency '
              f'p50 {tm["latency_p50_ms"]:.3f} ms, p99 {tm["latency_p99_ms"]:.3f} ms, '
              f'{tm.get("gaps_over_1.5ms", 0)} late ticks, {100 * tm.get("ticks_stepped_fraction", math.nan):.2f} % '
              'of the clock\'s ticks stepped', flush=True)
    if 'cpu_percent_graph' in s:
        print(f'         graph CPU {s["cpu_percent_graph"]:.0f} % of one core', flush=True)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='launch_graph', description=__doc__.split('\n')[0])
    ap.add_argument('--graph', default='config/graph_sim.yaml', help='graph profile (default: sim)')
    ap.add_argument('--root', help='workspace root (relative paths in the profile; default: the current directory, '
                    'or for a profile found in the installed share/ear_force_common/config, that share folder)')
    ap.add_argument('--mode', choices=MODES, default='lockstep')
    ap.add_argument('--law', help='force_controller law (pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc)')
    ap.add_argument('--seed', type=int, help='membrane_sim noise seed')
    ap.add_argument('--monitor-priority', type=int, default=OPERATOR_PRIORITY, choices=range(0, 99), metavar='0-98',
                    help=f'SCHED_FIFO priority of the launcher\'s monitor in real time (default {OPERATOR_PRIORITY}, '
                    f'the 1 kHz nodes\' {LOOP_PRIORITY}: Ctrl-C and a trip end the run on a loaded machine too; 0: '
                    'the default scheduler, for a graph run with realtime.priority 0)')
    ap.add_argument('--set', action='append', metavar='NODE.PARAM=VALUE', help='a parameter override')
    ap.add_argument('--at', action='append', metavar='T:NODE.PARAM=VALUE',
                    help='change a parameter T seconds into the run (e.g. 2.0:force_controller.law=pi)')
    ap.add_argument('--compose', action='store_true', help='all nodes in one process, one executor')
    ap.add_argument('--executor', choices=('events', 'single'), default='events')
    ap.add_argument('--run-dir', help='run folder (default log/graph/<date>_<law>_<profile>_<mode>)')
    ap.add_argument('--record', action='store_true', help='record every topic to an MCAP bag')
    ap.add_argument('--live', action='store_true',
                    help='serve the run to the Foxglove app on ws://127.0.0.1:8765 (ear_force_live; --set '
                         'live.port=N, live.rate_hz=R, live.host=ADDR)')
    ap.add_argument('--name', help='run name: the bag and the run folder (default <date>_<law>_<profile>_<mode>)')
    ap.add_argument('--bag-dir', help='where bags go (default bags/); the bag is named like the run folder')
    ap.add_argument('--compression', choices=('none', 'zstd'), default='none', help='MCAP chunk compression')
    ap.add_argument('--split-size-mb', type=float, default=0.0, help='with --record: a new bag file every N MB')
    ap.add_argument('--split-duration-s', type=float, default=0.0, help='with --record: a new bag file every N s')
    ap.add_argument('--startup-timeout-s', type=float, default=60.0)
    ap.add_argument('--timeout-s', type=float, default=600.0, help='wall-time limit of the experiment')
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except ParamError as exc:
        print(f'launch_graph: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
