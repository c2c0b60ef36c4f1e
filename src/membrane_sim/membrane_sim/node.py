"""membrane_sim: the simulated stage + membrane + sensor, behind the hardware nodes' topics.

Publishes ``stage/joint_states`` and ``force/wrench`` exactly as usm_driver and
force_sensor will, and takes ``stage/command``, so swapping sim for hardware
changes nothing downstream. The plant is :mod:`membrane_sim.plant`; this node
only wires it to topics and time.

Modes (parameter ``mode``):

* ``lockstep``: the node owns ``/clock`` (every other node runs with
  use_sim_time). It publishes sample k (clock, encoder, force, all stamped
  t_k) and advances to k + 1 only when the command stamped t_k has arrived.
  It starts when the controller is matched (and, with ``autostart: false``,
  once the ``membrane_sim/start`` service has been called: the launcher does
  that when its own readers are matched, so nothing is missed).
  Until the first command it re-publishes sample 0 every ``resend_period_s``
  (late joiners). If no command arrives within ``lockstep_timeout_s`` it logs
  a warning, counts a timeout (diagnostics: ERROR) and advances with 0 V.
  ``membrane_sim/reset`` (std_srvs/Trigger) puts a fresh plant at rest, drawn
  from the ``seed`` parameter (settable), and pauses; ``membrane_sim/start``
  resumes, once ``min_subscribers`` readers are matched again, two samples on
  (sim time never goes back, and the trajectory_server's pre-published next
  sample belongs to the old run). A run on a running graph then starts exactly
  like one on a fresh graph: the experiment runner uses this for its cells.
* ``realtime``: a 1 kHz wall-clock timer; each tick integrates one sample with
  the latest command and publishes. A command that has not arrived for the
  previous sample counts as a deadline miss (the plant then sees the older
  command one sample longer). ``membrane_sim/reset`` replaces the plant at
  once; time goes on.

Safety, as a driver enforces it: every command passes through
:class:`ear_force_safety.guard.CommandGuard` (parameters ``safety.*``, the
defaults of ``config/safety.yaml``) before it reaches the plant: voltage
clamp, a stale command gives 0 V, position and velocity limits, the force
limit on the measured force, and while ``safety/tripped`` is true 0 V or a
retract. Times are sim time in lockstep (so a run stays
deterministic) and the monotonic clock in real time.

Before it, :class:`ear_force_safety.command_gate.CommandGate` admits a command
only from the one commander (parameter ``commander``; any other publisher on
``stage/command`` trips), with the channel ``voltage_v``, one value, and the
stamp of the current sample (lockstep) or of one at most ``command_max_age_s``
before the newest (real time); anything else is counted in /diagnostics and
not applied (lockstep still advances on a refused answer to the current
sample, with the guard's output without it). :class:`ear_force_safety.command_gate.ArmState` holds 0 V until
the supervisor's cleared state has been seen (lockstep does not start before;
``require_supervisor: false`` for a bench without one), and after any trip
re-arms the guard only from the one supervisor's ``safety/tripped: false`` and
``safety/status: OK`` with the controller disabled; a foreign publisher on those
topics, or a supervisor that vanishes, is a trip.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ear_force_common import cdr
from ear_force_common import interfaces as itf
from ear_force_common.params import find_config
from ear_force_ros.wiring import (
    Diagnostics,
    RateMeter,
    TopicPublishers,
    declare_realtime,
    declare_schema,
    flush,
    guarded,
    qos,
    read_schema,
    run_nodes,
    stamp_ns,
    subscribe,
)
from ear_force_safety.command_gate import (
    ACTUATOR_TOPICS,
    GATE_SCHEMA,
    ArmState,
    CommandGate,
    Decision,
    late_limit_ns,
    poll_graph,
    sequence_numbers_available,
)
from ear_force_safety.core import GUARD_PREFIX, lab_safety_schema
from ear_force_safety.guard import CommandGuard
from ear_force_safety.status import retract_reason

from .plant import CONFIG_FILE, Plant, PlantParams

MODES = ('lockstep', 'realtime')


def rclpy_ok(node: Node) -> bool:
    """The node's context is still up."""
    return node.context.ok()
SRV_SIM_START = itf.SRV_SIM_START


class MembraneSimNode(Node):
    """The plant core behind the usm_driver/force_sensor topics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('membrane_sim', **kwargs)
        declare_realtime(self)
        ro = ParameterDescriptor(read_only=True)
        self.mode = self.declare_parameter(
            'mode', 'lockstep', ParameterDescriptor(read_only=True, description='lockstep | realtime')).value
        if self.mode not in MODES:
            raise ValueError(f'membrane_sim: mode = {self.mode!r} is unknown; allowed: {", ".join(MODES)}')
        self.declare_parameter('seed', 0, ParameterDescriptor(
            description='noise and per-run unknowns; read at start and at every membrane_sim/reset'))
        self.seed = int(self.get_parameter('seed').value)
        self.timeout_s = float(self.declare_parameter('lockstep_timeout_s', 2.0, ro).value)
        self.resend_s = float(self.declare_parameter('resend_period_s', 0.1, ro).value)
        self.autostart = bool(self.declare_parameter('autostart', True, ParameterDescriptor(
            read_only=True, description='lockstep: start as soon as the graph is matched; false: wait for '
            'the membrane_sim/start service (the launcher starts once its own readers are matched)')).value)
        self.go = self.autostart
        self.min_subscribers = int(self.declare_parameter('min_subscribers', 1, ParameterDescriptor(
            read_only=True, description='lockstep starts when this many readers of force/wrench are matched '
            '(the controller, plus the launcher and a recorder if they must see sample 0)')).value)
        # Plant parameters: config/membrane_sim.yaml's values are the defaults; a params file overrides.
        defaults = PlantParams.from_file(find_config(CONFIG_FILE)).as_flat()
        flat = {}
        for name, value in defaults.items():
            desc = ParameterDescriptor(read_only=True, dynamic_typing=True,
                                       description='plant parameter, see config/membrane_sim.yaml')
            flat[name] = self.declare_parameter(name, value, desc).value
        self.params = PlantParams.from_flat(flat)
        self.plant = Plant(self.params, seed=self.seed)
        self.ts_ns = int(round(self.params.timing_sample_time_s * 1e9))
        self.k = 0
        self.prev_x_m: float | None = None
        self.u_latest = 0.0
        self.u_stamp_ns = -1
        self.timeouts = 0
        self.misses = 0
        self.stale = 0
        self.overruns = 0
        self.started = False
        self.paused = False
        self.run_first_k = 0
        self.resets = 0
        self.last_publish = 0.0
        self.last_sample_ns = -1
        # The 1 kHz messages are written as their CDR bytes (ear_force_common.cdr: half a typed publish's CPU).
        self._w_clock = cdr.clock_writer()
        self._w_joint = cdr.joint_state_writer('', (itf.STAGE_JOINT,), n_position=1, n_velocity=1)
        self._w_wrench = cdr.wrench_stamped_writer(itf.TOOL_FRAME)
        self._meas: tuple[float, float, float] = (0.0, 0.0, 0.0)
        """The last published sample's encoder position [m], velocity [m/s] and force [N] (what the guard sees)."""
        self._sample: tuple[bytes, bytes, bytes] = self._pack(0, 0)

        # Lockstep: 30 s of history per writer, so a reader stopped for seconds loses nothing (Topic.writer_depth).
        lockstep = self.mode == 'lockstep'
        self.pub_joint = self.create_publisher(JointState, itf.JOINT_STATES.name,
                                               qos(itf.JOINT_STATES, sim_time=lockstep))
        self.pub_armed = self.create_publisher(Bool, itf.GUARD_ARMED.name, qos(itf.GUARD_ARMED))
        self._armed_published = False
        self.pub_armed.publish(Bool(data=False))
        self.pub_wrench = self.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH, sim_time=lockstep))
        self.pub_clock = (self.create_publisher(Clock, itf.CLOCK_TOPIC.name, qos(itf.CLOCK_TOPIC, sim_time=True))
                          if lockstep else None)
        # The guard's parameters: SAFETY_SCHEMA under 'safety.', config/safety.yaml's values the defaults (the lab's
        # limits, as usm_driver reads them), read once. The launcher adds the supervisor's own (guard_overrides).
        safety_schema = lab_safety_schema('membrane_sim')
        declare_schema(self, safety_schema, prefix=GUARD_PREFIX)
        guard_params = read_schema(self, safety_schema, GUARD_PREFIX)
        self.guard = CommandGuard(guard_params)
        # One commander, and re-arming only from the supervisor (ear_force_safety.command_gate).
        declare_schema(self, GATE_SCHEMA)
        g = read_schema(self, GATE_SCHEMA)
        ns, period = self.get_namespace(), g['graph_check_period_s']
        # Real time: a command answering a sample older than sample_age_limit_s is refused (the gate's 'late'); off in
        # lockstep and on sim time, where the stamps are the /clock's.
        wall_clock = self.mode != 'lockstep' and not self.get_parameter('use_sim_time').value
        self.gate = CommandGate(g['commander'], ns, 0 if self.mode == 'lockstep' else
                                int(round(g['command_max_age_s'] * 1e9)), period,
                                late_limit_ns(guard_params['sample_age_limit_s'], wall_clock),
                                clock_owner=self.get_name() if self.mode == 'lockstep' else None)
        self.arm = ArmState(g['supervisor'], g['commander'], ns, g['require_supervisor'], g['require_operator'],
                            period)
        watched = ACTUATOR_TOPICS + ((itf.CLOCK_TOPIC.name,) if self.mode == 'lockstep' else ())
        self._pubs = {name: TopicPublishers(self, name) for name in watched}
        on_command = self.on_command_with_info if sequence_numbers_available() else self.on_command
        subscribe(self, itf.COMMAND, guarded(self, on_command), qos(itf.COMMAND))
        self.create_subscription(Bool, itf.SAFETY_TRIPPED.name, guarded(self, self.on_tripped),
                                 qos(itf.SAFETY_TRIPPED, reader=True))
        self.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name, guarded(self, self.on_safety_status),
                                 qos(itf.SAFETY_STATUS, reader=True))
        self.create_subscription(Bool, itf.CONTROLLER_ENABLED.name, guarded(self, self.on_enabled),
                                 qos(itf.CONTROLLER_ENABLED, reader=True))
        self.create_timer(0.02, guarded(self, self.watch_graph))
        self.create_service(Trigger, SRV_SIM_START, guarded(self, self.on_start))
        self.create_service(Trigger, itf.SRV_SIM_RESET, guarded(self, self.on_reset))
        self.diag = Diagnostics(self)
        self.rate = RateMeter(self.ts_ns * 1e-9)
        self.create_timer(1.0, guarded(self, self.report))
        if self.mode == 'lockstep':
            self.create_timer(min(self.resend_s, 0.05), guarded(self, self.watch_lockstep))
        elif self.declare_parameter('realtime_clock', 'timer', ParameterDescriptor(
                read_only=True, description='timer: an rclpy wall timer; thread: a thread with absolute '
                'deadlines (see docs/benchmarks.md for which keeps time better)')).value == 'timer':
            self.create_timer(self.ts_ns * 1e-9, guarded(self, self.tick_realtime))
        else:
            # A dedicated thread with absolute deadlines; commands are still taken in the executor.
            self._stop = threading.Event()
            self._thread = threading.Thread(target=guarded(self, self._realtime_loop), name='membrane_sim_1khz',
                                            daemon=True)
            self._thread.start()
        self.get_logger().info(f'{self.mode}, seed {self.seed}, contact at {self.plant.contact_mm:.4f} mm')

    # -- sample publication -------------------------------------------------------------------------
    def publish_sample(self, stamp_ns_: int) -> None:
        """Read the sensors (one noise draw) and publish clock (lockstep), encoder and force at a stamp."""
        x_m, f_n = self.plant.measure()
        v = 0.0 if self.prev_x_m is None else (x_m - self.prev_x_m) / self.params.timing_sample_time_s
        self.prev_x_m = x_m
        self._meas = (x_m, v, f_n)
        self._sample = self._pack(*divmod(stamp_ns_, 1_000_000_000))
        self.rate.tick()
        self._send()

    def _pack(self, sec: int, nsec: int) -> tuple[bytes, bytes, bytes]:
        """The bytes of /clock, the encoder and the force sample at this stamp, from :attr:`_meas`."""
        x_m, v, f_n = self._meas
        return (self._w_clock.pack(sec, nsec), self._w_joint.pack(sec, nsec, x_m, v),
                self._w_wrench.pack(sec, nsec, 0.0, 0.0, f_n, 0.0, 0.0, 0.0))

    def _send(self) -> None:
        """Publish the current sample's messages (again, for a late joiner at start-up)."""
        clock, js, w = self._sample
        if self.pub_clock is not None:
            self.pub_clock.publish(clock)
        self.pub_joint.publish(js)
        self.pub_wrench.publish(w)
        self.last_publish = time.monotonic()

    # -- lockstep -----------------------------------------------------------------------------------
    def _ready(self) -> bool:
        # Writer-side matches (what delivery depends on), not graph discovery.
        # Also: the supervisor's cleared state seen, and the command topic's one publisher named the commander.
        n = self.min_subscribers
        return (self.pub_wrench.get_subscription_count() >= n and self.pub_joint.get_subscription_count() >= n
                and self.count_publishers(itf.COMMAND.name) > 0 and self.pub_clock.get_subscription_count() > 0
                and self.arm.armed and self.gate.clear)

    def watch_lockstep(self) -> None:
        """Start when the controller is there; re-send sample 0 until answered; time out, loudly."""
        if not self.started or self.paused:
            if self.go and self._ready():
                self.started, self.paused = True, False
                self.run_first_k = self.k
                self.publish_sample(self.k * self.ts_ns)
            return
        waited = time.monotonic() - self.last_publish
        if self.k == self.run_first_k and waited > self.resend_s:
            self._send()
        elif self.k > 0 and waited > self.timeout_s:
            self.timeouts += 1
            self.get_logger().warning(
                f'lockstep: no command for t = {self.k * self.ts_ns * 1e-9:.3f} s within {self.timeout_s} s; '
                f'advancing with 0 V (timeout {self.timeouts})')
            self._advance(self._guarded())     # no fresh command: the guard gives 0 V (or a retract)

    def _guard_time(self) -> float:
        """The guard's clock: the current sample's time in lockstep, monotonic in real time."""
        return self.k * self.ts_ns * 1e-9 if self.mode == 'lockstep' else time.monotonic()

    def _guarded(self) -> float:
        """The voltage the guard lets through now, from the last published sample's measurements.

        0 V while the arm state holds the guard (before the supervisor's cleared state was seen).
        """
        x_m, v, f_n = self._meas
        u = self.guard.output(self._guard_time(), x_m, v, f_n)
        tripped = self.guard.tripped
        if tripped is not None:
            self.arm.sync(tripped.reason)         # the guard's own trip needs a re-arm too
            return u
        return u if self.arm.armed else 0.0

    def _decide(self, d: Decision) -> None:
        """Apply the arm state's decision to the guard: a trip (0 V, or a retract), or a re-arm."""
        if d.trip is not None:
            first = self.guard.tripped is None
            self.guard.trip(d.trip, self._guard_time(), self._meas[0])
            if first:
                self.get_logger().warning(f'guard tripped ({d.trip}): holding 0 V; {self.arm.describe()}')
        if d.rearm:
            self.guard.reset()
            self.get_logger().info('guard armed: commands from the controller pass')
        self._publish_armed()

    def _publish_armed(self) -> None:
        """stage/armed (latched) on every change: whether the guard passes the controller's commands."""
        armed = self.arm.armed and self.guard.tripped is None
        if armed != self._armed_published:
            self._armed_published = armed
            self.pub_armed.publish(Bool(data=armed))

    def on_tripped(self, msg: Bool) -> None:
        """safety/tripped: true holds 0 V (or retracts, see on_safety_status); false may re-arm (ArmState)."""
        name = itf.SAFETY_TRIPPED.name
        self._decide(self.arm.on_tripped(bool(msg.data), self._pubs[name].count(),
                                         self._pubs[name].info, time.monotonic(), self.gate.clear))

    def on_safety_status(self, msg: DiagnosticStatus) -> None:
        """A retracting trip reason on safety/status starts the guard's retract; level OK may re-arm."""
        reason = retract_reason(msg)
        if reason is not None:
            self._decide(self.arm.note_trip(reason))
        name = itf.SAFETY_STATUS.name
        self._decide(self.arm.on_status(msg.level == DiagnosticStatus.OK, self._pubs[name].count(),
                                        self._pubs[name].info, time.monotonic(), self.gate.clear))

    def on_enabled(self, msg: Bool) -> None:
        """force_controller/enabled: the guard re-arms after a trip only while the controller is disabled."""
        name = itf.CONTROLLER_ENABLED.name
        self._decide(self.arm.on_enabled(bool(msg.data), self._pubs[name].count(),
                                         self._pubs[name].info, time.monotonic(), self.gate.clear))

    def watch_graph(self) -> None:
        """Who publishes the command and the safety topics: foreign publishers and a vanished supervisor trip."""
        clock_trips = self.gate.trips['foreign_clock']
        for decision in poll_graph(self.gate, self.arm, self._pubs, time.monotonic()):
            self._decide(decision)
        if self.gate.trips['foreign_clock'] > clock_trips:
            self.get_logger().error(f'/clock has another writer ({", ".join(sorted(self.gate.clock_watch.foreign))}'
                                    '): every node\'s sim time is no longer this loop\'s; tripped, holding 0 V')

    def _advance(self, u: float) -> None:
        self.plant.step(u)
        self.k += 1
        self.publish_sample(self.k * self.ts_ns)

    def on_command_with_info(self, msg: JointState, info: dict) -> None:
        """stage/command with its message info (SingleThreadedExecutor): the sequence number is checked too."""
        self.on_command(msg, info.get('publication_sequence_number'))

    def on_command(self, msg: JointState, seq: int | None = None) -> None:
        """stage/command: applied only if the gate admits it (the one commander, channel, shape, stamp)."""
        ns = stamp_ns(msg.header.stamp)
        if self.mode == 'lockstep':
            if not self.started or self.paused:
                self.stale += 1          # before start, or paused after a reset
                return
            newest: int | None = self.k * self.ts_ns     # lockstep: the answer to the current sample, exactly
        else:
            newest = self.last_sample_ns if self.last_sample_ns >= 0 else None
        name = itf.COMMAND.name
        v = self.gate.admit(self._pubs[name].count(), self._pubs[name].info, time.monotonic(),
                            msg.name, msg.position, ns, newest, seq, time.time_ns())
        if v.trip is not None:
            self.get_logger().error(f'stage/command: {v.trip} (publishers: '
                                    f'{", ".join(sorted(self.gate.watch.foreign)) or "?"}); holding 0 V')
            self._decide(self.arm.note_trip(v.trip))
        if not v.applied:
            # Counted by reason; no command: the guard's watchdog gives 0 V. Lockstep still advances on a refused
            # answer to the current sample, with what the guard gives without it (0 V or the retract once tripped):
            # a foreign writer on the topic then does not stop sim time (2 s lockstep timeouts per sample).
            if self.mode == 'lockstep' and ns == self.k * self.ts_ns:
                self._advance(self._guarded())
            return
        if self.mode == 'lockstep':
            self.guard.command(v.voltage_v, self._guard_time())
            self._advance(self._guarded())
        else:
            self.guard.command(v.voltage_v, time.monotonic())
            self.u_latest, self.u_stamp_ns = v.voltage_v, ns

    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.go = True
        response.success = True
        response.message = 'started' if self.started and not self.paused else 'starting when the graph is matched'
        return response

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """A fresh plant from the seed parameter; lockstep: pause until the next start (see the module doc)."""
        self.seed = int(self.get_parameter('seed').value)
        self.plant = Plant(self.params, seed=self.seed)
        self.prev_x_m = None
        self.resets += 1
        self.guard.command(0.0, self._guard_time())     # nothing of the old run's command survives
        if self.mode == 'lockstep':
            if self.started:
                self.k += 2           # the answer to sample k, when it comes, is stale; time goes on
                self.paused = True
            self.go = False
            response.message = f'fresh plant (seed {self.seed}); paused until membrane_sim/start, next sample ' \
                               f't = {self.k * self.ts_ns * 1e-9:.3f} s'
        else:
            response.message = f'fresh plant (seed {self.seed})'
        self.get_logger().info(f'reset: {response.message}')
        response.success = True
        return response

    # -- real time ----------------------------------------------------------------------------------
    def _realtime_loop(self) -> None:
        period = self.ts_ns
        deadline = time.monotonic_ns()
        while not self._stop.is_set():
            deadline += period
            delay = deadline - time.monotonic_ns()
            if delay > 0:
                time.sleep(delay * 1e-9)
            elif delay < -period:
                self.overruns += 1           # more than a period late: skip ahead, do not burst
                deadline = time.monotonic_ns()
            if not rclpy_ok(self):
                break
            self.tick_realtime()

    def close(self) -> None:
        """Stop the real-time thread, then let the readers acknowledge the last samples (wiring.flush; called by
        run_nodes before the node is destroyed)."""
        stop = getattr(self, '_stop', None)
        if stop is not None:
            stop.set()
            self._thread.join(timeout=1.0)
        flush(self, (self.pub_clock, self.pub_joint, self.pub_wrench))

    def tick_realtime(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if self.started:
            if self.u_stamp_ns != self.last_sample_ns:
                self.misses += 1         # the answer to the previous sample is not here yet
            self.plant.step(self._guarded())
        self.started = True
        self.last_sample_ns = now_ns
        self.publish_sample(now_ns)

    # -- diagnostics --------------------------------------------------------------------------------
    def report(self) -> None:
        rate, gaps = self.rate.report()
        level = DiagnosticStatus.OK
        msg = 'paused (reset)' if self.paused else ('running' if self.started else 'waiting for the controller')
        if self.guard.tripped is not None:
            level, msg = DiagnosticStatus.ERROR, f'safety trip: {self.guard.tripped.describe()}; {self.arm.describe()}'
        elif not self.arm.armed:
            level, msg = DiagnosticStatus.WARN, self.arm.describe()
        elif self.timeouts:
            level, msg = DiagnosticStatus.ERROR, f'{self.timeouts} lockstep timeouts'
        elif self.mode == 'realtime' and (gaps or self.misses):
            level, msg = DiagnosticStatus.WARN, 'deadline misses'
        self.diag.publish(level, msg, {
            'mode': self.mode, 'sample': self.k, 'sim_time_s': self.k * self.ts_ns * 1e-9,
            'rate_hz': rate, 'gaps_over_1.5_periods': gaps, 'late_commands': self.misses,
            'lockstep_timeouts': self.timeouts, 'stale_commands': self.stale, 'overruns': self.overruns,
            'seed': self.seed, 'resets': self.resets,
            **{f'guard_{k}': v for k, v in self.guard.counters.items()},
            **self.gate.counters(), **self.arm.values()})


def main(args: list[str] | None = None) -> int:
    """``ros2 run membrane_sim membrane_sim``."""
    return run_nodes([MembraneSimNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
