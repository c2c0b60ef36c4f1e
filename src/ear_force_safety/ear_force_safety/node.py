"""safety_supervisor: the graph's safety supervisor, a thin node around :class:`ear_force_safety.core.Supervisor`.

Subscribes ``force/wrench``, ``stage/joint_states`` and ``stage/command``; the two
sensor streams must have one publisher each, a node their :mod:`interfaces` entry names
(membrane_sim, force_sensor, usm_driver): any other writer trips ``foreign_sensor``
and its samples are not used;
runs the watchdogs every ``check_period_s``: in real time on a timer, its
times from the monotonic clock; on sim time (``use_sim_time``, lockstep) on
the /clock messages it reads itself (all its readers as deep as the writers' sim-time
histories), and its times are theirs. Not the node clock: rclpy's /clock reader keeps
only the newest message, so a supervisor behind its queues judged force samples half
a second old against the newest /clock and tripped force_stale (CI 2026-12-25). Its
readers are not in order with each other after a stop, though (each writer repairs
its own losses): a stream that still delivers, by the wall clock, is not stale
however far /clock has gone, and one that stops trips once it has been silent for
its timeout on both clocks (:meth:`SafetySupervisorNode.delivering`). The lockstep
supervisor is not in the loop; it judges the world as its readers deliver it.
A trip is logged as an error and published latched on ``safety/tripped`` (Bool, false at start) and ``safety/status``
(DiagnosticStatus: reason and values). ``safety/estop`` (std_srvs/Trigger)
trips at once, for anyone; it is served by a node of its own
(``safety_supervisor_estop``) on an executor in its own thread, so that a
supervisor whose stream executor is seconds behind its 1 kHz queues still
answers it at once (:class:`EstopServer`). A reset needs the operator token
(:mod:`ear_force_safety.operator`): the parameter ``reset_token`` set to it
clears the trip unless its cause persists; the ``safety/reset`` Trigger is
refused with a line saying so.

Parameters: every key of :data:`ear_force_safety.core.SAFETY_SCHEMA` and
``check_period_s``, read-only (config/safety.yaml). What is enforced where:
docs/safety.md.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RclpyClock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ear_force_common import interfaces as itf
from ear_force_ros.wiring import (
    FAILURE,
    Diagnostics,
    TopicPublishers,
    declare_realtime,
    declare_schema,
    guarded,
    qos,
    read_schema,
    run_nodes,
    stamp_ns,
    subscribe,
)

from .command_gate import PublisherWatch
from .core import NODE_SCHEMA, SAFETY_SCHEMA, STREAMS, Supervisor, Trip, resolve
from .operator import CONSOLE, TokenParameter
from .status import status_message

NAMES_PERIOD_S = 0.02
"""How often the sensor streams' publishers are listed by name (~50 us each; 5 ms of CPU per second for both) besides
every change of their count (read on every sample, a few us). A writer that takes the sensor's place between two
listings, the count unchanged, has its samples used for at most this long."""


SIM_RECHECK_S = 0.05
"""On sim time, how often (wall time) the watchdogs run again at the newest /clock besides every ``check_period_s`` of
it: a stream exempt while it was still delivering (:meth:`SafetySupervisorNode.delivering`) trips once it has been
silent for its timeout on both clocks, even if /clock stopped meanwhile."""


ESTOP_NODE_SUFFIX = '_estop'
"""The e-stop server's node name: the supervisor's name with this suffix (same namespace)."""


class EstopServer:
    """``safety/estop`` on a node and a SingleThreadedExecutor of its own, spun in a thread.

    The supervisor's stream callbacks (three 1 kHz topics) and its services share one executor, which serves events
    in arrival order: an e-stop that arrives behind a backlog of samples waits for all of them (seen on this 2-core
    machine: the supervisor 2 s behind its streams, ``sample_late`` trips, and an e-stop unanswered for seconds).
    Here it waits only for the callback that holds ``lock`` (one sample's work). The thread is started at once, so
    the node's real-time settings (applied to every thread of the process after the nodes are built) reach it.
    """

    def __init__(self, owner: Node, handler: Callable[[Trigger.Request, Trigger.Response], Trigger.Response]) -> None:
        self.owner = owner
        self.node = rclpy.create_node(owner.get_name() + ESTOP_NODE_SUFFIX, namespace=owner.get_namespace(),
                                      context=owner.context, start_parameter_services=False)
        self.node.create_service(Trigger, itf.SRV_SAFETY_ESTOP, handler)
        self.executor = SingleThreadedExecutor(context=owner.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name='estop', daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.node.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception as exc:  # noqa: BLE001 - a dead e-stop thread must end the supervisor (fail closed)
                stopping = self._stop.is_set() or not self.node.context.ok()
                if not stopping and not isinstance(exc, ExternalShutdownException):
                    FAILURE.fail(self.owner, 'safety/estop server', exc)   # logged; the supervisor's spin ends
                return

    def destroy(self) -> None:
        """Stop the thread (within one 0.1 s wait), then the executor and the node."""
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.executor.remove_node(self.node)
        self.executor.shutdown(timeout_sec=0.5)
        self.node.destroy_node()


class SafetySupervisorNode(Node):
    """Watches force, encoder and command; latches and publishes trips; reset and e-stop services."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('safety_supervisor', **kwargs)
        declare_realtime(self)
        declare_schema(self, SAFETY_SCHEMA)
        declare_schema(self, NODE_SCHEMA)
        self.params = resolve(read_schema(self, SAFETY_SCHEMA))
        self.check_period_s = read_schema(self, NODE_SCHEMA)['check_period_s']
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        self.sup = Supervisor(self.params)
        self.lock = threading.RLock()
        """Held by every callback that reads or changes ``sup``: the e-stop runs in its own thread (EstopServer)."""
        self.token = TokenParameter(self, {'reset_token': 'clear a latched trip (refused while its cause persists)'})
        self.add_on_set_parameters_callback(self.locked(self.on_set_parameters))

        self.pub_tripped = self.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        self.pub_status = self.create_publisher(DiagnosticStatus, itf.SAFETY_STATUS.name, qos(itf.SAFETY_STATUS))
        # One sensor per stream (issue 13): the publisher count on every sample, the names on a change or every
        # check period; a sample that arrives while another writer is listed is not used.
        # On sim time (lockstep) /clock is watched the same way at every check: a second writer moves the
        # watchdogs' time and trips foreign_clock here (and at membrane_sim, its owner).
        watched = ((itf.WRENCH, 'force'), (itf.JOINT_STATES, 'position'))
        if self.sim_time:
            watched += ((itf.CLOCK_TOPIC, 'clock'),)
        self.sources = {topic.name: (stream, PublisherWatch(topic.publishers, self.get_namespace(), NAMES_PERIOD_S))
                        for topic, stream in watched}
        self._pubs = {name: TopicPublishers(self, name) for name in self.sources}
        # On sim time the readers keep what the writers keep (Topic.writer_depth: 30 s), /clock's too, so that a
        # supervisor seconds behind loses nothing and judges every sample against the /clock of its moment.
        def depth(topic: itf.Topic) -> int:
            return topic.writer_depth(self.sim_time)

        subscribe(self, itf.WRENCH, guarded(self, self.locked(self.on_force)),
                  qos(itf.WRENCH, min_depth=depth(itf.WRENCH)))
        subscribe(self, itf.JOINT_STATES, guarded(self, self.locked(self.on_joint)),
                  qos(itf.JOINT_STATES, min_depth=depth(itf.JOINT_STATES)))
        subscribe(self, itf.COMMAND, guarded(self, self.locked(self.on_command)),
                  qos(itf.COMMAND, min_depth=depth(itf.COMMAND)))
        self.clock_ns: int | None = None
        """On sim time: the newest /clock read in order with the streams (None: none yet, the node clock's)."""
        self._next_check_ns: int | None = None
        self.clocks_behind = 0
        """/clock messages older than the newest one read, ignored (in /diagnostics as ``clocks_behind``)."""
        self._delivered: dict[str, tuple[int, float | None]] = {s: (0, None) for s in STREAMS}
        """On sim time, per stream: (finite samples taken, when their count last grew on :attr:`wall_clock`)."""
        self.wall_clock: Callable[[], float] = time.monotonic
        """The wall clock of :meth:`delivering` [s] (monotonic; a test can hold it still)."""
        if self.sim_time:
            # The watchdogs run on that /clock (every check_period_s of it), not on a timer of the node clock, and
            # again every SIM_RECHECK_S of wall time (a steady timer) for the streams held as still delivering.
            subscribe(self, itf.CLOCK_TOPIC, guarded(self, self.locked(self.on_clock)),
                      qos(itf.CLOCK_TOPIC, min_depth=depth(itf.CLOCK_TOPIC)))      # raw, decoded (cdr)
            self.create_timer(SIM_RECHECK_S, guarded(self, self.locked(self.on_recheck)),
                              clock=RclpyClock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_timer(self.check_period_s, guarded(self, self.locked(self.on_check)))
        self.controller_enabled: bool | None = None
        """The controller's latched force_controller/enabled (None: not heard yet); a reset needs it false."""
        self.create_subscription(Bool, itf.CONTROLLER_ENABLED.name, guarded(self, self.on_controller_enabled),
                                 qos(itf.CONTROLLER_ENABLED, reader=True))
        self.create_service(Trigger, itf.SRV_SAFETY_RESET, guarded(self, self.locked(self.on_reset)))
        self.diag = Diagnostics(self, hardware_id='safety_supervisor')
        self.create_timer(1.0, guarded(self, self.locked(self.report)))
        self.publish_state('ok: not tripped')
        self.estop_server: EstopServer | None = EstopServer(self, guarded(self, self.locked(self.on_estop)))
        p = self.params
        self.get_logger().info(
            f'force limit {p["force_limit_n"]:g} N, voltage limit {p["voltage_limit_v"]:g} V, position '
            f'[{p["position_min_m"]:g}, {p["position_max_m"]:g}] m, velocity {p["velocity_limit_m_per_s"]:g} m/s, '
            f'timeouts force {p["force_timeout_s"]:g} s / command {p["command_trip_timeout_s"]:g} s, checks every '
            f'{self.check_period_s:g} s on {"sim" if self.sim_time else "monotonic"} time')

    def locked(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` run under :attr:`lock` (the supervisor's state is shared with the e-stop thread)."""
        @functools.wraps(fn)
        def run(*args: Any) -> Any:
            with self.lock:
                return fn(*args)
        return run

    def destroy_node(self) -> None:
        """The e-stop server first (its thread calls into this node), then the node."""
        estop = getattr(self, 'estop_server', None)
        if estop is not None:
            estop.destroy()
            self.estop_server = None
        super().destroy_node()

    def now_s(self) -> float:
        """The supervisor's clock [s]: with use_sim_time the newest /clock its own reader has delivered (in order with
        the streams; before the first, the node clock), else the monotonic clock."""
        if self.sim_time:
            return (self.get_clock().now().nanoseconds if self.clock_ns is None else self.clock_ns) * 1e-9
        return time.monotonic()

    def on_clock(self, msg: Clock) -> None:
        """A /clock message (sim time), in the order its reader delivers them: the supervisor's time (never back: an
        older one is ignored), and the watchdogs every ``check_period_s`` of it."""
        ns = stamp_ns(msg.clock)
        if self.clock_ns is not None and ns <= self.clock_ns:
            self.clocks_behind += ns < self.clock_ns
            return
        self.clock_ns = ns
        if self._next_check_ns is None or ns >= self._next_check_ns:
            self._next_check_ns = ns + round(self.check_period_s * 1e9)
            self.on_check()

    # -- inputs -------------------------------------------------------------------------------------
    def source(self, topic: str) -> str:
        """Who publishes ``topic`` now (:class:`PublisherWatch` state); a foreign writer trips foreign_sensor."""
        stream, watch = self.sources[topic]
        pubs = self._pubs[topic]
        name = pubs.name
        state, _ = watch.refresh(pubs.count(), pubs.info, time.monotonic())
        if state == 'foreign':
            others = ', '.join(sorted(watch.foreign)) or 'unknown'
            self.on_trip(self.sup.on_sources(stream, f'{others} ({watch.count} publishers on {name})', watch.count,
                                             self.now_s()))
        elif state == 'ok':
            self.sup.on_sources(stream, None, watch.count, self.now_s())
        return state

    def sensor_alone(self, topic: str) -> bool:
        """Whether a sample on ``topic`` may be used: its one sensor node is its only publisher, by name. A
        sample from a foreign writer, one the graph cannot name yet, or one with no writer listed (in flight from
        a writer just gone) is counted and not used."""
        state = self.source(topic)
        if state == 'ok':
            return True
        self.sup.counters['foreign_sensor_samples' if state == 'foreign' else 'unverified_sensor_samples'] += 1
        return False

    def age_s(self, stamp: Any) -> float | None:
        """How long after its stamp a sample is checked, on the ROS system clock (None on sim time: the stamps are
        the /clock's, and the supervisor is not in the lockstep loop)."""
        if self.sim_time:
            return None
        return (time.time_ns() - stamp_ns(stamp)) * 1e-9

    def on_force(self, msg: WrenchStamped) -> None:
        if not self.sensor_alone(itf.WRENCH.name):
            return
        self.on_trip(self.sup.on_force(msg.wrench.force.z, self.now_s(), self.age_s(msg.header.stamp)))

    def on_joint(self, msg: JointState) -> None:
        if not self.sensor_alone(itf.JOINT_STATES.name):
            return
        x = msg.position[0] if msg.position else math.nan      # an empty sample counts as non-finite
        v = msg.velocity[0] if msg.velocity else 0.0           # no velocity channel: not checked
        self.on_trip(self.sup.on_position(x, v, self.now_s(), self.age_s(msg.header.stamp)))

    def on_command(self, msg: JointState) -> None:
        self.on_trip(self.sup.on_command(msg.position[0] if msg.position else math.nan, self.now_s()))

    def on_controller_enabled(self, msg: Bool) -> None:
        self.controller_enabled = bool(msg.data)

    def on_check(self) -> None:
        for topic in self.sources:              # a foreign writer that has not published yet trips too
            self.source(topic)
        self.on_trip(self.sup.check(self.now_s(), self.delivering()))

    def on_recheck(self) -> None:
        """Sim time, on the wall clock: the watchdogs at the newest /clock (nothing before the first)."""
        if self.clock_ns is not None:
            self.on_check()

    def delivering(self) -> set[str]:
        """On sim time: the streams that took a finite sample within their timeout of wall time, which the watchdogs
        do not trip however far /clock has gone (empty in real time, where the one clock is the wall's).

        Each writer repairs the samples a reader lost (a full shared-memory port behind a supervisor stopped 0.8 s)
        on its own heartbeat, so /clock's backlog can be read before the force stream's: the supervisor saw /clock
        0.5 s past its last force sample while they were still coming and tripped force_stale (CI 2026-12-25). A
        stream that stops trips once it has been silent for its timeout on both clocks."""
        if not self.sim_time:
            return set()
        wall = self.wall_clock()
        out = set()
        for stream, (seen, at) in self._delivered.items():
            n = self.sup.fresh_samples[stream]
            if n != seen:
                self._delivered[stream] = (n, wall)
                at = wall
            if at is not None and wall - at <= self.sup.timeout_s(stream):
                out.add(stream)
        return out

    # -- trips --------------------------------------------------------------------------------------
    def on_trip(self, trip: Trip | None) -> None:
        """A new trip: log it as an error and publish it (latched)."""
        if trip is None:
            return
        self.get_logger().error(f'SAFETY TRIP {trip.describe()}: 0 V, controller off'
                                + (', retract' if trip.retracts else ''))
        self.publish_state(f'tripped: {trip.describe()}')

    def publish_state(self, message: str) -> None:
        """Publish safety/tripped and safety/status from the supervisor's state."""
        self.pub_tripped.publish(Bool(data=self.sup.tripped is not None))
        self.pub_status.publish(status_message(self.sup.tripped, message))

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """The plain Trigger: refused (anyone on the domain could call it); the operator resets with the token."""
        self.sup.counters['resets_refused'] += 1
        response.success = False
        response.message = (f'{itf.SRV_SAFETY_RESET} needs the operator token: `{CONSOLE} reset` as the lab user '
                            '(or set the parameter reset_token to the token)')
        self.get_logger().warning(f'{response.message} (a tokenless reset was refused)')
        return response

    def on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """``reset_token``: the token (checked by the pre-set callback) resets, unless a cause persists."""
        verdict = TokenParameter.verdict(params, 'reset_token')
        if verdict is None:
            return SetParametersResult(successful=True)
        if not verdict:
            self.sup.counters['resets_refused'] += 1
            return TokenParameter.refused('reset_token', 'reset')
        was = self.sup.tripped
        if was is not None and self.controller_enabled:
            self.sup.counters['resets_refused'] += 1
            why = (f'reset refused ({was.reason} latched): the controller is enabled; disable it first '
                   f'(`{CONSOLE} disable`)')
            self.get_logger().warning(why)
            return SetParametersResult(successful=False, reason=why)
        ok, why = self.sup.reset(self.now_s())
        self.get_logger().warning(why)
        if was is not None and ok:
            self.publish_state(why)
        return SetParametersResult(successful=ok, reason=why)

    def on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        already = self.sup.tripped is not None and self.sup.tripped.reason == 'estop'
        trip = self.sup.estop(self.now_s())
        if not already:
            self.on_trip(trip)
        response.success, response.message = True, f'e-stop: {trip.describe()}'
        return response

    def report(self) -> None:
        trip = self.sup.tripped
        level = DiagnosticStatus.OK if trip is None else DiagnosticStatus.ERROR
        values: dict[str, Any] = {'tripped': trip is not None, 'reason': trip.reason if trip else ''}
        values.update(self.sup.counters)
        values.update({f'max_gap_{k}_s': v for k, v in self.sup.max_gap_s.items()})
        if self.sim_time:
            values['clocks_behind'] = self.clocks_behind
        values['foreign_sensors'] = ', '.join(sorted(set().union(*(w.foreign for _, w in self.sources.values())))) \
            or 'none'
        self.diag.publish(level, 'ok' if trip is None else f'tripped: {trip.describe()}', values)


def main(args: list[str] | None = None) -> int:
    """``ros2 run ear_force_safety safety_supervisor``."""
    return run_nodes([SafetySupervisorNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
