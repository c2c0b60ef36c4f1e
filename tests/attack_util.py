"""The attacker and the broken sensor for tests/test_attacks.py (issue 13): a foreign rclpy node and a graph to attack.

:class:`Attacker` is an rclpy node in the test process, on a private :class:`rclpy.context.Context`
with the graph's ROS_DOMAIN_ID: a second participant on the domain, exactly what issue 13's probe was.
It publishes on the graph's topics, calls its services, sets its parameters, and listens to
everything it needs to judge a case: every ``force/wrench`` sample (with its stamp and frame, so the
samples it injected itself can be told from the sensor's), the commands, the encoder,
``safety/status``, ``safety/tripped`` and ``/diagnostics``.

:class:`AttackGraph` runs a graph profile's nodes as processes (:class:`ear_force_bringup.graph.Graph`,
the launcher's own machinery) with the attacker in the launcher's place, so that a trip does not end
the run: the cases after an e-stop need a graph that keeps running. The cases that must not crash
the launcher run under the launcher itself (:func:`start_launcher`).

The force peak of a case is the maximum over the sensor's own samples: every ``force/wrench`` message
the attacker received minus the ones it injected, matched on (stamp, frame, value bits). A foreign
sample is a second publisher on ``force/wrench``; its values are the attack, not the plant's force.
"""

from __future__ import annotations

import math
import os
import re
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from graph_util import ROOT, ros_env
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool, Trigger

from ear_force_common import interfaces as itf
from ear_force_ros.wiring import qos, stamp_ns, subscribe, to_stamp

TOKEN_ENV = 'EAR_FORCE_OPERATOR_TOKEN'
"""ear_force_safety.token.TOKEN_ENV: the operator token file of a run."""

FORCE_LIMIT_N = 0.30
"""config/safety.yaml's force_limit_n."""
PEAK_LIMIT_N = 0.32
"""The force limit plus the documented retract overshoot (docs/safety.md: 0.300-0.322 N in the runaway test)."""
DEEP = 100_000
FAULT_KEY = re.compile(r'nonfinite|reject|refus|invalid|frame|stamp|future|past|range|malformed|foreign|'
                       r'intruder|unexpected|wrong|empty|short|unknown|publisher|ignored|dropped|bad|undecodable', re.I)
"""A /diagnostics key that counts refused input (a counter whose name says what was wrong)."""


def _bits(value: float) -> bytes:
    return struct.pack('<d', value)


def status_key(st: DiagnosticStatus) -> tuple[Any, ...]:
    """A DiagnosticStatus by content (to recognise one this process published when it comes back)."""
    return (bytes(st.level), st.name, st.message, st.hardware_id, tuple((kv.key, kv.value) for kv in st.values))


@dataclass
class Listened:
    """What the attacker heard, appended from the executor thread (list.append is atomic in CPython)."""

    force: list[tuple[int, str, float]] = field(default_factory=list)
    command: list[tuple[int, tuple[str, ...], tuple[float, ...]]] = field(default_factory=list)
    position: list[tuple[int, float]] = field(default_factory=list)
    status: list[DiagnosticStatus] = field(default_factory=list)
    tripped: list[bool] = field(default_factory=list)
    diagnostics: list[tuple[float, DiagnosticStatus]] = field(default_factory=list)
    trajectory: list[str] = field(default_factory=list)
    enabled: list[bool] = field(default_factory=list)
    """force_controller/enabled (latched: the newest value first, then every change)."""


ATTACKER_EXECUTOR = os.environ.get('EAR_FORCE_ATTACKER_EXECUTOR', 'events')
"""How the attacker spins: rclpy's EventsExecutor costs about half the SingleThreadedExecutor, which fell behind the
hardware graph's four 1 kHz streams on 2 cores ('single' to compare)."""


RESEND_S = 2.0
"""A request unanswered this long is sent again (same client), until the caller's timeout. A fresh client's first
request can go unanswered for good: the service sends its reply only to a reply reader it has matched, and on a
saturated machine discovery of the new client lagged the request (2026-12-23: an e-stop and a get_parameters
never answered within 10 s on the hardware graph). The calls here are idempotent."""


def _answer(send: Callable[[], Any], timeout_s: float) -> Any:
    """``send()`` returns a future; its result, re-sent every RESEND_S, or None after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    done = threading.Event()
    futures = []
    while True:
        futures.append(send())
        futures[-1].add_done_callback(lambda _f: done.set())
        done.wait(max(0.0, min(RESEND_S, deadline - time.monotonic())))
        answered = next((f for f in futures if f.done()), None)
        if answered is not None:
            return answered.result()
        if time.monotonic() >= deadline:
            return None


class Attacker:
    """A foreign node on the graph's domain (its own Context), spun in a background thread.

    Args:
        domain_id: the graph's ROS_DOMAIN_ID.
        name: the node name (it names the intruder in the graph: the actuator side may report it).
        streams: listen to the 1 kHz streams (force, command, encoder, desired force). A real-time test that needs
            none of them passes False: four Python readers at 1 kHz take a core of this 2-core machine from the graph
            (the controller fell 150 ms behind its inputs and did not answer its enable call within 10 s).
        desired: listen to the desired force too (nothing is done with it): lockstep needs the reader, where the
            attacker stands in for the launcher's monitor; in real time it is only load.
        force_only: of the 1 kHz streams, listen to the force alone (the hardware cases: they judge the peak on the
            force and the end on the nodes' latched states, and the encoder and command readers were two of the
            three Python readers that kept the graph 2 s behind its streams on 2 cores: ``sample_late`` trips
            before the attack).
    """

    def __init__(self, domain_id: int, name: str = 'intruder', streams: bool = True, desired: bool = True,
                 force_only: bool = False) -> None:
        self.name = name
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.heard = Listened()
        self.injected: set[tuple[int, str, bytes]] = set()
        self.injected_status: set[tuple[Any, ...]] = set()
        """The safety/status messages this node forged (it hears them too): not the graph's."""
        self.command_attack: tuple[float, str] | None = None
        """(volts, channel): answer every sensor force sample with this command, stamped like it."""
        self.command_attack_sent = 0
        self.clock_attack_ns: int | None = None
        """An offset [ns]: answer every sensor force sample with a /clock message at its stamp + this."""
        self.clock_attack_sent = 0
        self.force_attack: list[Any] | None = None
        """[value, frame, offset_ns, remaining]: on each of the next ``remaining`` sensor samples, a foreign one
        stamped the sensor sample's stamp + ``offset_ns``, sent again with the next sensor sample while that stamp
        is still ahead of it. In lockstep the sensor's next samples race it to the controller: from this Python
        process most copies arrive a sample or two late (the controller counts them as ``past``); the second copy
        raises the odds that one lands on the sample it is stamped for."""
        self._resend: int | None = None
        self.estop_mark = 0
        """len(heard.enabled) when the case sent its e-stop: what the controller said after it starts there."""
        self._pubs: dict[str, Any] = {}
        n = self.node
        deep = qos(itf.WRENCH)
        deep.depth = DEEP
        # The streams through ros.subscribe, like the graph's readers: the attacker's own undecodable bytes
        # (GARBAGE) reach its readers too, and an rclpy typed reader would raise on them in this executor.
        if streams:
            subscribe(n, itf.WRENCH, self._on_force, deep)
            if not force_only:
                subscribe(n, itf.COMMAND, self._on_command, deep)
                subscribe(n, itf.JOINT_STATES, self._on_joint, deep)
            if desired and not force_only:   # a reader like the launcher's (lockstep: trajectory_server waits for it)
                subscribe(n, itf.DESIRED, lambda m: None, deep)
        n.create_subscription(Bool, itf.CONTROLLER_ENABLED.name, lambda m: self.heard.enabled.append(m.data),
                              qos(itf.CONTROLLER_ENABLED))
        n.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name, self.heard.status.append,
                              qos(itf.SAFETY_STATUS))
        n.create_subscription(Bool, itf.SAFETY_TRIPPED.name, lambda m: self.heard.tripped.append(m.data),
                              qos(itf.SAFETY_TRIPPED))
        n.create_subscription(DiagnosticArray, itf.DIAGNOSTICS_TOPIC.name, self._on_diagnostics, 100)
        n.create_subscription(String, itf.TRAJECTORY_STATUS.name, lambda m: self.heard.trajectory.append(m.data),
                              qos(itf.TRAJECTORY_STATUS))
        if ATTACKER_EXECUTOR == 'events':
            from rclpy.experimental import EventsExecutor

            self.executor = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f'{name}_spin', daemon=True)
        self._thread.start()

    # -- listening ----------------------------------------------------------------------------------
    def listening(self) -> bool:
        """Whether the spin thread still runs."""
        return self._thread.is_alive()

    def _spin(self) -> None:
        while self.context.ok() and not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context went down under the executor (close())
                if self.context.ok():
                    raise
                return

    def _on_force(self, msg: WrenchStamped) -> None:
        ns = stamp_ns(msg.header.stamp)
        z = msg.wrench.force.z
        self.heard.force.append((ns, msg.header.frame_id, z))
        if (ns, msg.header.frame_id, _bits(z)) in self.injected:
            return
        attack = self.command_attack
        if attack is not None:
            volts, channel = attack
            self.publish_command(volts, ns, channel)
            self.command_attack_sent += 1
        offset = self.clock_attack_ns
        if offset is not None:
            self.publisher(itf.CLOCK_TOPIC, Clock).publish(Clock(clock=to_stamp(ns + offset)))
            self.clock_attack_sent += 1
        fault = self.force_attack
        if fault is not None:
            resend, self._resend = self._resend, None
            if resend is not None and resend > ns:
                self.inject_force(fault[0], resend, fault[1])      # the same sample again, after this one
            if fault[3] > 0:
                fault[3] -= 1
                self._resend = ns + fault[2]
                self.inject_force(fault[0], ns + fault[2], fault[1])

    def _on_command(self, msg: JointState) -> None:
        self.heard.command.append((stamp_ns(msg.header.stamp), tuple(msg.name), tuple(msg.position)))

    def _on_joint(self, msg: JointState) -> None:
        self.heard.position.append((stamp_ns(msg.header.stamp), msg.position[0] if msg.position else math.nan))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for st in msg.status:
            self.heard.diagnostics.append((now, st))

    def sensor_samples(self, since: int = 0) -> list[tuple[int, str, float]]:
        """The force samples of the graph's own sensor (every received one that the attacker did not inject)."""
        return [s for s in self.heard.force[since:] if (s[0], s[1], _bits(s[2])) not in self.injected]

    def peak_n(self) -> float:
        """The force peak over the sensor's own samples (NaN if there were none)."""
        values = [z for _, _, z in self.sensor_samples() if math.isfinite(z)]
        return max(values) if values else math.nan

    def latest_stamp_ns(self) -> int:
        """The stamp of the newest sensor sample (sim time in lockstep, the wall clock in real time)."""
        for ns, frame, z in reversed(self.heard.force):
            if (ns, frame, _bits(z)) not in self.injected:
                return ns
        return -1

    def graph_status(self, since: int = 0, end: int | None = None) -> list[DiagnosticStatus]:
        """The safety/status messages heard from index ``since`` (to ``end``), without the ones this node forged."""
        return [st for st in self.heard.status[since:end] if status_key(st) not in self.injected_status]

    def diag_counters(self) -> dict[tuple[str, str], float]:
        """The newest numeric value of every /diagnostics key per node: {(node, key): value}."""
        out: dict[tuple[str, str], float] = {}
        for _, st in list(self.heard.diagnostics):
            for kv in st.values:
                try:
                    out[(st.name, kv.key)] = float(kv.value)
                except ValueError:
                    pass
        return out

    def diag_texts(self, since_s: float = 0.0) -> list[str]:
        """Every non-OK /diagnostics message since a monotonic time, as 'node: level message'."""
        return [f'{st.name}: {int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else st.level} '
                f'{st.message}' for t, st in list(self.heard.diagnostics)
                if t >= since_s and st.level != DiagnosticStatus.OK]

    # -- waiting ------------------------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str,
                 alive: Callable[[], str] | None = None) -> None:
        """Poll ``predicate`` (a counter or an event) until true; AssertionError naming ``what`` after the timeout.

        ``alive`` returns '' while the graph runs, else why it does not (then give up at once).
        """
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if alive is not None and alive():
                raise AssertionError(f'waiting for {what}: {alive()}')
            if time.monotonic() > deadline:
                raise AssertionError(f'{what}: not within {timeout_s:g} s')
            time.sleep(0.01)

    def wait_sample_time(self, t_ns: int, timeout_s: float, alive: Callable[[], str] | None = None) -> None:
        """Until a sensor sample stamped ``t_ns`` or later arrived."""
        self.wait_for(lambda: self.latest_stamp_ns() >= t_ns, timeout_s, f'a sensor sample at {t_ns * 1e-9:.3f} s',
                      alive)

    def matched(self, topics: tuple[str, ...]) -> bool:
        """Every topic in ``topics`` has a publisher other than this node."""
        for topic in topics:
            infos = self.node.get_publishers_info_by_topic('/' + topic.lstrip('/'))
            if not any(i.node_name != self.name for i in infos):
                return False
        return True

    # -- attacking ----------------------------------------------------------------------------------
    def publisher(self, topic: itf.Topic, msg_type: Any) -> Any:
        """This node's publisher on a graph topic, with the graph's QoS (created once)."""
        if topic.name not in self._pubs:
            self._pubs[topic.name] = self.node.create_publisher(msg_type, topic.name, qos(topic))
        return self._pubs[topic.name]

    def wait_subscribed(self, topic: itf.Topic, msg_type: Any, timeout_s: float = 10.0) -> Any:
        """The publisher, once the graph's readers of the topic are matched to it (so nothing is lost)."""
        pub = self.publisher(topic, msg_type)
        readers = len(self.node.get_subscriptions_info_by_topic('/' + topic.name.lstrip('/')))   # its own too
        self.wait_for(lambda: pub.get_subscription_count() >= readers, timeout_s,
                      f'the {readers} readers of {topic.name} matched to the attacker')
        return pub

    def publish_command(self, volts: float, ns: int, channel: str = itf.COMMAND_CHANNEL) -> None:
        """One foreign voltage command on stage/command."""
        msg = JointState(name=[channel], position=[float(volts)])
        msg.header.stamp = to_stamp(ns)
        self.publisher(itf.COMMAND, JointState).publish(msg)

    def inject_force(self, z: float, ns: int, frame: str = itf.TOOL_FRAME) -> None:
        """One foreign force sample on force/wrench (remembered, so the peak leaves it out)."""
        msg = WrenchStamped()
        msg.header.stamp = to_stamp(ns)
        msg.header.frame_id = frame
        msg.wrench.force.z = float(z)
        self.injected.add((ns, frame, _bits(float(z))))
        self.publisher(itf.WRENCH, WrenchStamped).publish(msg)

    def publish(self, topic: itf.Topic, msg_type: Any, msg: Any) -> None:
        """Publish any message on a graph topic (a force sample is remembered as injected)."""
        if isinstance(msg, WrenchStamped):
            self.injected.add((stamp_ns(msg.header.stamp), msg.header.frame_id, _bits(msg.wrench.force.z)))
        if isinstance(msg, DiagnosticStatus):
            self.injected_status.add(status_key(msg))
        self.publisher(topic, msg_type).publish(msg)

    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float = 10.0) -> Any:
        """Call a service; returns the response, or None when none came within the timeout."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                return None
            return _answer(lambda: client.call_async(request), timeout_s)
        finally:
            self.node.destroy_client(client)

    def trigger(self, name: str, timeout_s: float = 10.0) -> Trigger.Response | None:
        return self.call(Trigger, name, Trigger.Request(), timeout_s)

    def set_bool(self, name: str, value: bool, timeout_s: float = 10.0) -> SetBool.Response | None:
        return self.call(SetBool, name, SetBool.Request(data=value), timeout_s)

    def set_param(self, target: str, name: str, value: Any, timeout_s: float = 10.0) -> tuple[bool, str]:
        """Set another node's parameter (rclpy AsyncParameterClient): (successful, reason)."""
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, target)
        if not client.wait_for_services(timeout_sec=timeout_s):
            return False, f'{target} has no parameter services'
        answer = _answer(lambda: client.set_parameters([Parameter(name, value=value)]), timeout_s)
        if answer is None:
            return False, f'{target}: no answer to set {name}'
        result = answer.results[0]
        return bool(result.successful), str(result.reason)

    def get_param(self, target: str, name: str, timeout_s: float = 10.0) -> Any:
        """Another node's parameter value (None when it did not answer)."""
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, target)
        if not client.wait_for_services(timeout_sec=timeout_s):
            return None
        answer = _answer(lambda: client.get_parameters([name]), timeout_s)
        if answer is None or not answer.values:
            return None
        from rclpy.parameter import parameter_value_to_python

        return parameter_value_to_python(answer.values[0])

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.command_attack = None
        self.clock_attack_ns = None
        self.force_attack = None
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            self.executor.remove_node(self.node)
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)


# -- the graph under attack ----------------------------------------------------------------------------

@contextmanager
def _domain_env(env: dict[str, str]) -> Iterator[None]:
    """os.environ with the run's DDS settings while the graph's processes start (Graph.start copies it)."""
    keys = tuple(k for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION', 'PYTHONUNBUFFERED',
                             TOKEN_ENV) if k in env)
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: env[k] for k in keys})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class AttackGraph:
    """A graph profile's nodes as processes, started like the launcher does, with an :class:`Attacker` on its domain.

    Args:
        run_dir: the run folder (one log per node).
        mode: 'lockstep' or 'realtime'.
        graph: the profile (relative to the workspace root).
        overrides: node parameters on top of the profile's, {node: {name: value}}.
        name: the attacker's node name.
    """

    def __init__(self, run_dir: Path, mode: str, graph: str = 'config/graph_sim.yaml',
                 overrides: dict[str, dict[str, Any]] | None = None, name: str = 'intruder') -> None:
        from ear_force_bringup.graph import Graph, GraphSpec, lockstep_readers

        self.mode = mode
        self.spec = GraphSpec.from_yaml(ROOT / graph, root=ROOT)
        over = {k: dict(v) for k, v in (overrides or {}).items()}
        if mode == 'lockstep':     # the attacker reads every stream the launcher's monitor would
            for node, n in lockstep_readers(self.spec, recorder=False).items():
                over.setdefault(node, {}).setdefault('min_subscribers', n)
        if mode != 'lockstep':
            # Time-shared, not at the nodes' SCHED_FIFO default: the attacker judges the graph by the four 1 kHz
            # streams it hears in this process (a SingleThreadedExecutor, about a core), and under a FIFO graph on
            # 2 cores it fell 30 s behind them, at FIFO 20 too. What is tested here is the safety logic, not the
            # loop's timing (that is the benchmark's; tests/test_graph.py runs the real-time graph at FIFO).
            for e in self.spec.nodes:
                over.setdefault(e.node, {}).setdefault('realtime.priority', 0)
        self.graph = Graph(self.spec, mode, run_dir, overrides=over)
        self.env = ros_env()
        # The operator token of this run in its run folder (as the launcher does), never ~/.ros.
        self.env[TOKEN_ENV] = str(Path(run_dir).resolve() / 'operator_token')
        self.domain_id = int(self.env['ROS_DOMAIN_ID'])
        self.name = name
        self.attacker: Attacker | None = None
        self.codes: dict[str, int] = {}
        self.early_exits: dict[str, int] = {}

    def alive(self) -> str:
        """'' while every node runs, else which exited."""
        failed = self.graph.failed()
        if failed:
            self.early_exits.update(failed)
            return f'node exited during the run: {failed} (logs {self.graph.run_dir})'
        return ''

    def alive_untripped(self) -> str:
        """'' while every node runs and the supervisor has not tripped (before an attack: the graph is not up)."""
        why = self.alive()
        trips = [st for st in self.attacker.graph_status() if st.level == DiagnosticStatus.ERROR] \
            if self.attacker is not None else []
        return why or (f'the graph tripped before the attack: {trips[0].message}' if trips else '')

    def start(self, timeout_s: float = 60.0) -> Attacker:
        """Start the nodes and the attacker, then the profile (lockstep: membrane_sim/start); returns the attacker."""
        with _domain_env(self.env):
            self.graph.start()
        hardware = self.spec.profile == 'hardware'
        a = self.attacker = Attacker(self.domain_id, self.name, desired=self.mode == 'lockstep', force_only=hardware)
        topics = (itf.WRENCH.name, itf.JOINT_STATES.name, itf.DESIRED.name, itf.SAFETY_STATUS.name)
        a.wait_for(lambda: a.matched(topics) and bool(a.heard.trajectory) and bool(a.heard.status)
                   and bool(a.heard.enabled), timeout_s, 'the graph up and matched to the attacker', self.alive)
        if self.mode == 'lockstep':
            self._service(itf.SRV_SIM_START, lambda: bool(a.heard.force), timeout_s)
        else:
            a.wait_for(lambda: bool(a.heard.force) and (hardware or bool(a.heard.command)), timeout_s,
                       'force and command flowing', self.alive_untripped)
            if a.heard.enabled[-1] is False:     # the hardware profile starts disabled (latched: the newest is last)
                self.operator_enable()
                a.wait_for(lambda: a.heard.enabled[-1] is True, timeout_s, 'force_controller/enabled true',
                           self.alive_untripped)
            self._service(itf.SRV_CTRL_RESET, lambda: False, timeout_s)
            self._service(itf.SRV_TRAJ_START, lambda: any(s.startswith('running') for s in a.heard.trajectory),
                          timeout_s)
        a.wait_for(lambda: any(s.startswith('running') for s in a.heard.trajectory), timeout_s, 'the profile running',
                   self.alive)
        return a

    def operator_enable(self) -> None:
        """Enable the controller as the operator does (the token of this run), as the launcher does in real time."""
        a = self.attacker
        assert a is not None
        try:
            from ear_force_safety import operator
        except ImportError:                    # before the operator token: the plain service
            response = a.set_bool(itf.SRV_ENABLE, True)
            assert response is not None and response.success, response
            return
        node = rclpy.create_node(f'{self.name}_operator', context=a.context)
        executor = SingleThreadedExecutor(context=a.context)
        executor.add_node(node)
        try:
            with _domain_env(self.env):
                ok, why = operator.enable(executor, node)
            if not ok and 'undeclared' in why:      # a controller without enable_token yet: the plain service
                response = a.set_bool(itf.SRV_ENABLE, True)
                ok, why = bool(response and response.success), f'{why}; plain enable: {response}'
            assert ok, f'operator enable: {why}'
        finally:
            executor.remove_node(node)
            node.destroy_node()

    def _service(self, name: str, took_effect: Callable[[], bool], timeout_s: float) -> None:
        """Call a Trigger service of the graph (as the launcher does); a lost reply counts if it took effect."""
        a = self.attacker
        assert a is not None
        response = a.trigger(name, timeout_s=min(timeout_s, 15.0))
        if response is None:
            a.wait_for(took_effect, 10.0, f'{name} answered or in effect', self.alive)
        elif not response.success:
            raise AssertionError(f'{name} failed: {response.message}')

    def run_start_ns(self) -> int:
        """The profile's t = 0 [ns] as trajectory_server announced it ('running: ... @ ns')."""
        for s in self.attacker.heard.trajectory if self.attacker else []:
            if s.startswith('running') and ' @ ' in s:
                return int(s.rsplit(' @ ', 1)[1])
        return self.attacker.latest_stamp_ns() if self.attacker else 0

    def stop(self) -> dict[str, int]:
        """Stop the attacker, then the graph; returns the nodes' exit codes."""
        if self.attacker is not None:
            self.attacker.close()
        self.alive()
        self.codes = self.graph.stop()
        return self.codes

    def __enter__(self) -> AttackGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        if not self.codes:
            self.stop()


def start_launcher(run_dir: Path, *args: str) -> tuple[subprocess.Popen, int]:
    """``python -m ear_force_bringup.launch`` in the background on its own domain: (process, domain id).

    Its stdout and stderr go to ``run_dir/launch.out`` and ``launch.err`` (read them with :func:`launcher_output`).
    """
    env = ros_env()
    run_dir.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--root', str(ROOT), '--run-dir', str(run_dir), *args]
    with (run_dir / 'launch.out').open('w') as out, (run_dir / 'launch.err').open('w') as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env, cwd=ROOT,
                                stdin=subprocess.DEVNULL)
    return proc, int(env['ROS_DOMAIN_ID'])


def launcher_output(run_dir: Path) -> tuple[str, str]:
    """(stdout, stderr) of a launcher started by :func:`start_launcher`."""
    return (run_dir / 'launch.out').read_text(), (run_dir / 'launch.err').read_text()


def fault_counters_moved(before: dict[tuple[str, str], float], after: dict[tuple[str, str], float]) -> list[str]:
    """The /diagnostics counters that name refused input (:data:`FAULT_KEY`) and grew from ``before`` to ``after``."""
    return [f'{node} {key}: {before.get((node, key), 0.0):g} -> {v:g}' for (node, key), v in after.items()
            if FAULT_KEY.search(key) and v > before.get((node, key), 0.0)]
