"""usm_driver: the PI C-867 + M-663 stage as a lifecycle node, behind membrane_sim's stage topics.

Publishes ``stage/joint_states`` (position m, velocity m/s, stamp = sample time)
and takes ``stage/command`` (position[0] = volts) exactly as membrane_sim does,
so swapping sim for hardware changes nothing downstream (the gcs backend
publishes at the rate it reaches, below 1 kHz, and says so in its diagnostics).
The core is :class:`usm_driver.driver.Driver`; this node maps the lifecycle onto it:

* configure: connect, identify (``*IDN?``, ``CSV?``), read the travel (``TMN?``/``TMX?``,
  ``VEL?``), start publishing the position; nothing moves;
* activate: arm the watchdogs, accept commands;
* deactivate: halt, 0 V, keep publishing;
* cleanup / shutdown / error: ``#24``, servo off, 0 V, close.

A fault in the sample loop (link lost, controller silent for ``gcs.timeout_ms``)
takes the node through ErrorProcessing to Unconfigured and says why in its log
and diagnostics (ERROR). With ``autostart`` (default) it configures itself at
start (``ros2 run``, the launcher) and activates once its executor first runs it
(not before the rest of a composed process is built); a failed autostart ends
the process with status 1.

Parameters: :data:`usm_driver.driver.DRIVER_SCHEMA` (config/usm_driver.yaml) and
the safety parameters under ``safety.``, whose defaults are config/safety.yaml's
(the supervisor's file), so that both enforce the same limits.

Safety: ``safety/tripped`` true trips the driver's guard (0 V; a retract when
``safety/status`` names a retracting reason). ``force/wrench`` feeds the guard's
own force limit (a trip and retract on the first sample over it, without the
supervisor's DDS delay) and gives the newest force stamp that commands are
checked against. An ``estop`` on ``safety/status`` (the supervisor's
``safety/estop``) sends ``#24`` to the controller; ``usm_driver/estop`` does so
directly. (One service name served by two nodes is a race: a fresh client that
found the first server sent its call before it had matched the second, and
only one of them stopped.)

The same gate as membrane_sim's (:mod:`ear_force_safety.command_gate`): a
command is applied only from the one commander (``commander``; another
publisher on ``stage/command`` trips), on channel ``voltage_v`` with one value,
stamped no later than the newest force sample and at most
``command_max_age_s`` before it. The guard is held at 0 V until the
supervisor's cleared state has been seen, and after any trip until the one
supervisor says ``safety/tripped: false`` and ``safety/status: OK`` with the
controller disabled; a foreign publisher on those topics, or a supervisor that
vanishes, is a trip. Then, with ``require_operator`` (the default here), it
stays at 0 V until :meth:`UsmDriverNode.operator_rearm`.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ear_force_common import cdr
from ear_force_common import interfaces as itf
from ear_force_common.daq import import_nidaqmx
from ear_force_common.params import ParamError, Schema
from ear_force_common.realtime import io_thread_priority
from ear_force_ros.wiring import (
    FAILURE,
    Diagnostics,
    Spinning,
    TopicPublishers,
    check_parameters,
    declare_realtime,
    declare_schema,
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
    HOLD_REASON,
    ArmState,
    CommandGate,
    Decision,
    late_limit_ns,
    poll_graph,
    sequence_numbers_available,
)
from ear_force_safety.core import GUARD_PREFIX, lab_safety_schema
from ear_force_safety.operator import TokenParameter
from ear_force_safety.status import retract_reason

from .driver import DRIVER_SCHEMA, Driver, DriverError, Sample
from .gcs import GcsBackend, GcsController

SAFETY_PREFIX = GUARD_PREFIX


def safety_schema() -> Schema:
    """SAFETY_SCHEMA with config/safety.yaml's values as defaults (:func:`ear_force_safety.core.lab_safety_schema`).

    Raises:
        ParamError: the file is not found or holds a bad value.
    """
    return lab_safety_schema('usm_driver')


GATE = Schema(GATE_SCHEMA.name, tuple(dataclasses.replace(s, default=True) if s.name == 'require_operator' else s
                                      for s in GATE_SCHEMA.specs))
"""The command gate's parameters; on the hardware a trip also needs the operator's re-arm by default."""
GCS_RATE_NOTE = ('gcs backend: polled over GCS (POS? round trip ~1.65 ms wire time at 115200 baud, doubled by '
                 'errcheck): below 1 kHz, published at the rate reached')


def make_backend(p: dict[str, Any], nidaqmx_module: Any = None) -> Any:
    """The backend the parameters ask for (not opened)."""
    ctl = None
    if p['backend'] == 'gcs' or p['daq.gcs_supervision']:
        tcp = p['gcs.interface'] == 'tcp'
        ctl = GcsController(p['gcs.interface'], str(p['gcs.tcp_port']) if tcp else p['gcs.device'],
                            baud=p['gcs.baud'], host=p['gcs.host'], timeout_ms=p['gcs.timeout_ms'],
                            errcheck=p['gcs.errcheck'], axis=p['gcs.axis'], expect_idn=p['gcs.expect_idn'],
                            wait=p['gcs.wait_read'])
    if p['position_sign'] not in (-1, 1):
        raise ParamError(f'position_sign = {p["position_sign"]} must be +1 or -1')
    if p['backend'] == 'gcs':
        return GcsBackend(ctl, p['gcs.mode'], zero_mm=None if p['zero_at_configure'] else p['gcs.zero_mm'],
                          sign=p['position_sign'], mov_gain_mm_s_per_v=p['gcs.mov_gain_mm_s_per_v'],
                          errcheck_period_s=p['gcs.errcheck_period_s'])
    from .daq import DaqBackend

    if nidaqmx_module is None:
        nidaqmx_module = import_nidaqmx(p['daq.nidaqmx_module'])
    return DaqBackend(ctl, p['daq.device'], p['daq.ao_channel'], p['daq.counter'], p['daq.rate_hz'],
                      p['daq.watchdog_s'], p['daq.encoder_resolution_m'], p['position_sign'],
                      read_timeout_s=p['daq.read_timeout_s'], nidaqmx_module=nidaqmx_module)


class UsmDriverNode(LifecycleNode):
    """The C-867/M-663 driver: lifecycle transitions, topics, e-stop, diagnostics around :class:`Driver`.

    Args:
        nidaqmx_module: for tests, a fake nidaqmx (the daq backend); None imports the real one.
    """

    def __init__(self, nidaqmx_module: Any = None, **kwargs: Any) -> None:
        super().__init__('usm_driver', **kwargs)
        declare_realtime(self)
        self.nidaqmx_module = nidaqmx_module
        self.safety_schema = safety_schema()
        declare_schema(self, DRIVER_SCHEMA)
        declare_schema(self, self.safety_schema, SAFETY_PREFIX)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.token = TokenParameter(self, {'rearm_token': 'the second step after a safety reset: re-arm the '
                                                         "driver's guard (refused while a re-arm condition fails)"})
        self.p = read_schema(self, DRIVER_SCHEMA)
        self.safety = read_schema(self, self.safety_schema, SAFETY_PREFIX)
        declare_schema(self, GATE)
        g = read_schema(self, GATE)
        ns, period = self.get_namespace(), g['graph_check_period_s']
        # Real time: a command answering a sample older than sample_age_limit_s is refused here, at the actuator
        # (the supervisor trips sample_late on the same limit, but it runs behind with the rest of the graph).
        late = late_limit_ns(self.safety['sample_age_limit_s'], not self.get_parameter('use_sim_time').value)
        self.gate = CommandGate(g['commander'], ns, int(round(g['command_max_age_s'] * 1e9)), period, late)
        self.arm = ArmState(g['supervisor'], g['commander'], ns, g['require_supervisor'], g['require_operator'],
                            period)
        self._pubs = {name: TopicPublishers(self, name) for name in ACTUATOR_TOPICS}
        self.newest_force_ns: int | None = None
        self.driver: Driver | None = None
        self.fault: str | None = None
        self.faults = 0
        self._fault_pending = threading.Event()
        self.publish_from_ns = sys.maxsize
        """Encoder samples stamped before this [ns, the node's clock] are not published (dropped_before_spin counts
        them): it is set when an executor first runs this node (Spinning). A composed process spins once all its nodes
        are built, and the loop's samples would wait in its other nodes' queues meanwhile."""
        self.dropped_before_spin = 0
        self.spinning = Spinning(self, self._first_spin)
        # Written as its CDR bytes at 1 kHz (ear_force_common.cdr: half a typed publish's CPU).
        self._js = cdr.joint_state_writer('', (itf.STAGE_JOINT,), n_position=1, n_velocity=1)
        self.pub_joint = self.create_publisher(JointState, itf.JOINT_STATES.name, qos(itf.JOINT_STATES))
        self.pub_armed = self.create_publisher(Bool, itf.GUARD_ARMED.name, qos(itf.GUARD_ARMED))
        self._armed_published = False
        self.pub_armed.publish(Bool(data=False))
        on_command = self.on_command_with_info if sequence_numbers_available() else self.on_command
        subscribe(self, itf.COMMAND, guarded(self, on_command), qos(itf.COMMAND))
        subscribe(self, itf.WRENCH, guarded(self, self.on_wrench), qos(itf.WRENCH))
        self.create_subscription(Bool, itf.SAFETY_TRIPPED.name, guarded(self, self.on_tripped),
                                 qos(itf.SAFETY_TRIPPED, reader=True))
        self.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name, guarded(self, self.on_safety_status),
                                 qos(itf.SAFETY_STATUS, reader=True))
        self.create_subscription(Bool, itf.CONTROLLER_ENABLED.name, guarded(self, self.on_enabled),
                                 qos(itf.CONTROLLER_ENABLED, reader=True))
        self.create_service(Trigger, itf.SRV_DRIVER_ESTOP, guarded(self, self.on_estop))
        self.diag = Diagnostics(self, hardware_id=f'PI C-867 ({self.p["backend"]})')
        self.create_timer(1.0, guarded(self, self.report))
        self.create_timer(0.02, guarded(self, self.watch_fault))
        if self.p['autostart'] and self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ValueError(f'usm_driver: autostart: {self.fault}')

    def _first_spin(self) -> None:
        """The node's first executor callback (Spinning): encoder samples go out from now on, and with ``autostart``
        the driver activates now, arming the watchdogs. Activated in the constructor, a composed process's other
        nodes, built after it, held the sample loop off the GIL for over 100 ms once in 12 starts on the fake NI rig
        (2026-12-24, under load) and the AO watchdog faulted the driver before the graph was up."""
        self.publish_from_ns = self.get_clock().now().nanoseconds
        if not self.p['autostart'] or self._state_machine.current_state[1] != 'inactive':
            return
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            FAILURE.end(f'usm_driver: autostart: {self.fault}')          # one line, and the process exits 1

    HARDWARE_IO = True
    """A hardware I/O thread runs in this node: run_nodes shortens the process's GIL switch interval for it."""
    io_priority = 0
    """SCHED_FIFO priority of the driver's sample loop, once run_nodes applied the node's (0: not in real time)."""

    def realtime_applied(self, priority: int) -> None:
        """run_nodes applied SCHED_FIFO ``priority`` to the process: the sample loop goes IO_PRIORITY_BOOST above."""
        self.io_priority = io_thread_priority(priority)
        if not self.io_priority:
            return
        got = self.driver.set_io_priority(self.io_priority) if self.driver is not None else self.io_priority
        if got:
            self.get_logger().info(f'sample loop at SCHED_FIFO {got} (the node at {priority})')

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        token = TokenParameter.verdict(params, 'rearm_token')
        if token is False:
            return TokenParameter.refused('rearm_token', 'rearm')
        if token:
            ok, why = self.operator_rearm()
            if not ok:
                return SetParametersResult(successful=False, reason=why)
        return check_parameters(params, {'': DRIVER_SCHEMA, SAFETY_PREFIX: self.safety_schema})

    # -- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Connect, identify, read limits, start publishing; nothing moves."""
        try:
            backend = make_backend(self.p, self.nidaqmx_module)
            self.driver = Driver(backend, self.safety, self.p['gcs.poll_rate_hz'], on_sample=self.on_sample,
                                 on_fault=self.on_fault, stamp_clock=lambda: self.get_clock().now().nanoseconds)
            self.driver.io_priority, self.driver.warn = self.io_priority, self.get_logger().warning
            info = self.driver.configure()
        except (DriverError, ParamError, ValueError, ImportError) as exc:
            self.fault = f'configure failed: {exc}'
            self.get_logger().error(self.fault)
            self.driver = None
            return TransitionCallbackReturn.FAILURE
        self.fault = None
        self.get_logger().info('configured: ' + ', '.join(f'{k}={v}' for k, v in info.items()))
        if self.p['backend'] == 'gcs':
            self.get_logger().warning(GCS_RATE_NOTE)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Arm the watchdogs and accept commands."""
        if self.driver is None:
            return TransitionCallbackReturn.FAILURE
        try:
            self.driver.activate()
        except Exception as exc:  # noqa: BLE001 - DriverError or the link failing
            self.fault = f'activate failed: {exc}'
            self.get_logger().error(self.fault)
            return TransitionCallbackReturn.ERROR
        if not self.arm.armed:                    # activate() cleared the guard: the arm state holds it again (0 V)
            self.driver.trip(HOLD_REASON if self.arm.state == 'waiting' else 'external')
        self.get_logger().info('active: accepting commands on ' + itf.COMMAND.name)
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Halt, 0 V, keep publishing (a faulted driver goes to ErrorProcessing instead)."""
        if self.driver is None or self.driver.fault:
            return TransitionCallbackReturn.ERROR
        try:
            self.driver.deactivate()
        except Exception as exc:  # noqa: BLE001
            self.fault = f'deactivate failed: {exc}'
            self.get_logger().error(self.fault)
            return TransitionCallbackReturn.ERROR
        self.get_logger().info('inactive: 0 V, halted, still publishing')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop and close (a faulted driver goes to ErrorProcessing)."""
        faulted = self.driver is not None and self.driver.fault is not None
        self._close()
        return TransitionCallbackReturn.ERROR if faulted else TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """``#24``, servo off, 0 V, close."""
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """``#24``, servo off, 0 V, close; then Unconfigured (the fault stays in the diagnostics)."""
        self._close()
        self.get_logger().error(f'error processing: controller stopped and closed ({self.fault})')
        return TransitionCallbackReturn.SUCCESS

    def _close(self) -> None:
        if self.driver is not None:
            self.driver.shutdown()
            self.driver = None

    def close(self) -> None:
        """Process end (run_nodes): stop and close the controller whatever the state."""
        self._close()

    # -- faults -------------------------------------------------------------------------------
    def on_fault(self, reason: str) -> None:
        """From the I/O thread: the loop died; the executor's timer takes the transition."""
        self.fault = reason
        self.faults += 1
        self._fault_pending.set()

    def watch_fault(self) -> None:
        """Take a faulted driver through ErrorProcessing; check the graph (foreign publishers, the supervisor)."""
        self.watch_graph()
        if not self._fault_pending.is_set():
            return
        self._fault_pending.clear()
        self.get_logger().error(f'fault: {self.fault}; output 0 V, controller stopped and closed')
        label = self._state_machine.current_state[1]
        if label == 'active':
            self.trigger_deactivate()
        elif label == 'inactive':
            self.trigger_cleanup()
        self.report()

    # -- topics and services ------------------------------------------------------------------
    def on_sample(self, sample: Sample) -> None:
        """From the I/O thread: publish one encoder sample (stamp = the node clock right after the read)."""
        if sample.stamp_ns < self.publish_from_ns:
            self.dropped_before_spin += 1
            return
        self.pub_joint.publish(self._js.pack(*divmod(sample.stamp_ns, 1_000_000_000), sample.position_m,
                                             sample.velocity_m_per_s))

    def on_command_with_info(self, msg: JointState, info: dict) -> None:
        """stage/command with its message info (SingleThreadedExecutor): the sequence number is checked too."""
        self.on_command(msg, info.get('publication_sequence_number'))

    def on_command(self, msg: JointState, seq: int | None = None) -> None:
        """stage/command: to the driver only if the gate admits it (the one commander, channel, shape, stamp)."""
        name = itf.COMMAND.name
        v = self.gate.admit(self._pubs[name].count(), self._pubs[name].info, time.monotonic(),
                            msg.name, msg.position, stamp_ns(msg.header.stamp), self.newest_force_ns, seq,
                            time.time_ns())
        if v.trip is not None:
            self.get_logger().error(f'stage/command: {v.trip} (publishers: '
                                    f'{", ".join(sorted(self.gate.watch.foreign)) or "?"}); holding 0 V')
            self._decide(self.arm.note_trip(v.trip))
        driver = self.driver
        if v.applied and driver is not None:
            driver.command(v.voltage_v)

    def _decide(self, d: Decision) -> None:
        """Apply the arm state's decision to the driver's guard: a trip (0 V, or a retract), or a re-arm."""
        driver = self.driver
        if driver is None:
            self._publish_armed()
            return                                # on_activate applies the arm state
        if d.trip is not None:
            first = driver.guard.tripped is None
            driver.trip(d.trip)
            if first:
                self.get_logger().warning(f'guard tripped ({d.trip}): holding 0 V / retracting; '
                                          f'{self.arm.describe()}')
        if d.rearm:
            driver.reset_trip()
            self.get_logger().info('guard armed: commands from the controller pass')
        self._publish_armed()

    def _publish_armed(self) -> None:
        """stage/armed (latched) on every change: whether the guard passes the controller's commands."""
        driver = self.driver
        armed = driver is not None and self.arm.armed and driver.guard.tripped is None and not driver.estopped
        if armed != self._armed_published:
            self._armed_published = armed
            self.pub_armed.publish(Bool(data=armed))

    def operator_rearm(self) -> tuple[bool, str]:
        """The operator's re-arm after a trip (require_operator): accepted only while every re-arm condition holds.

        Returns:
            (re-armed, why): the reason names what still blocks it when refused.
        """
        self._sync_guard()
        d, why = self.arm.operator_rearm(self.gate.clear)
        self._decide(d)
        if d.rearm:
            self.get_logger().warning(why)
        else:
            self.get_logger().error(why)
        return d.rearm, why

    def on_tripped(self, msg: Bool) -> None:
        """safety/tripped: true holds 0 V (or retracts); false may re-arm (ArmState)."""
        self._sync_guard()
        name = itf.SAFETY_TRIPPED.name
        self._decide(self.arm.on_tripped(bool(msg.data), self._pubs[name].count(),
                                         self._pubs[name].info, time.monotonic(), self.gate.clear))

    def on_enabled(self, msg: Bool) -> None:
        """force_controller/enabled: the guard re-arms after a trip only while the controller is disabled."""
        self._sync_guard()
        name = itf.CONTROLLER_ENABLED.name
        self._decide(self.arm.on_enabled(bool(msg.data), self._pubs[name].count(),
                                         self._pubs[name].info, time.monotonic(), self.gate.clear))

    def _sync_guard(self) -> None:
        """A trip the guard found itself (force limit, non-finite inputs) needs a re-arm too."""
        driver = self.driver
        tripped = driver.guard.tripped if driver is not None else None
        self.arm.sync(tripped.reason if tripped is not None else None)

    def watch_graph(self) -> None:
        """Who publishes the command and the safety topics: foreign publishers and a vanished supervisor trip."""
        self._sync_guard()
        lost = self.arm.counters['supervisor_lost']
        for decision in poll_graph(self.gate, self.arm, self._pubs, time.monotonic()):
            self._decide(decision)
        if self.arm.counters['supervisor_lost'] > lost:
            self.get_logger().error('safety/tripped has no publisher any more, or another one (the supervisor is '
                                    'gone): tripped, holding 0 V')

    @property
    def supervisor_lost(self) -> int:
        """How often the supervisor vanished (or was replaced by another writer)."""
        return self.arm.counters['supervisor_lost']

    def on_wrench(self, msg: WrenchStamped) -> None:
        """The measured force: the guard checks the force limit on every sample; its stamp bounds the commands'."""
        ns = stamp_ns(msg.header.stamp)
        if self.newest_force_ns is None or ns > self.newest_force_ns:
            self.newest_force_ns = ns
        if self.driver is not None:
            self.driver.force(msg.wrench.force.z)

    def on_safety_status(self, msg: DiagnosticStatus) -> None:
        """A retracting trip reason on safety/status (key 'reason') starts the guard's retract; OK may re-arm."""
        self._sync_guard()
        reason = retract_reason(msg)
        if reason is not None:
            self._decide(self.arm.note_trip(reason))
        if reason == 'estop' and self.driver is not None and not self.driver.estopped:
            self._estop('safety/status')           # the supervisor's e-stop: #24 at the controller too
        name = itf.SAFETY_STATUS.name
        self._decide(self.arm.on_status(msg.level == DiagnosticStatus.OK, self._pubs[name].count(),
                                        self._pubs[name].info, time.monotonic(), self.gate.clear))

    def on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """usm_driver/estop: ``#24`` now (anyone may stop the stage)."""
        response.success, response.message = self._estop(itf.SRV_DRIVER_ESTOP)
        return response

    def _estop(self, source: str) -> tuple[bool, str]:
        """``#24`` to the controller, 0 V but the guard's retract until the next activate; (done, what)."""
        if self.driver is None:
            return False, f'usm_driver not configured ({self.fault or "no link"})'
        try:
            message = self.driver.estop()
        except Exception as exc:  # noqa: BLE001 - the link may be dead: say so
            self.get_logger().error(f'E-STOP ({source}) failed: {exc}')
            return False, f'e-stop failed: {exc}'
        self.get_logger().error(f'E-STOP ({source}): {message}')
        return True, message

    # -- diagnostics --------------------------------------------------------------------------
    def report(self) -> None:
        driver = self.driver
        values: dict[str, Any] = {'backend': self.p['backend'], 'faults': self.faults,
                                  'dropped_before_spin': self.dropped_before_spin,
                                  'supervisor_lost': self.supervisor_lost,
                                  'lifecycle': self._state_machine.current_state[1],
                                  **self.gate.counters(), **self.arm.values()}
        if driver is None:
            level = DiagnosticStatus.ERROR if self.fault else DiagnosticStatus.WARN
            self.diag.publish(level, f'fault: {self.fault}' if self.fault else 'unconfigured', values)
            return
        rate, worst = driver.rate_report()
        g = driver.guard
        values.update(rate_hz=rate, cycle_max_s=worst, samples=driver.samples, state=driver.state,
                      tripped=g.tripped.describe() if g.tripped else 'no', estopped=driver.estopped,
                      ignored_commands=driver.ignored_commands, position_min_m=driver.limits_m[0],
                      position_max_m=driver.limits_m[1], **g.counters)
        level, message = DiagnosticStatus.OK, driver.state
        if self.p['backend'] == 'gcs':
            values['target_rate_hz'] = self.p['gcs.poll_rate_hz'] or 'max'
            values['rate_note'] = GCS_RATE_NOTE
            level, message = DiagnosticStatus.WARN, f'{driver.state}: gcs path at {rate:.0f} Hz (not 1 kHz)'
        if driver.fault:
            level, message = DiagnosticStatus.ERROR, f'fault: {driver.fault}'
        elif g.tripped or driver.estopped:
            reason = g.tripped.reason if g.tripped else 'estop'
            level, message = DiagnosticStatus.ERROR, f'{driver.state}: tripped ({reason}); {self.arm.describe()}'
        self.diag.publish(level, message, values)


def main(args: list[str] | None = None) -> int:
    """``ros2 run usm_driver usm_driver``."""
    return run_nodes([UsmDriverNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
