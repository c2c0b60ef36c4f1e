"""force_controller: one node, the ``law`` parameter selects PI+DOB, MBITSMFC, MFITSMFC or AITSMFC.

Event driven, like the paper's sampled dSPACE loop: it steps the law once per
force sample, with the latest encoder position and desired force, and
publishes the voltage command stamped with that force sample's stamp. With
``sync: stamp`` (lockstep) it waits until the encoder sample and the desired
force for that same stamp have arrived too, so runs are deterministic.

Parameters: ``law``, ``enabled``, ``sync``, and every law's gains under its own
prefix (``aitsmfc.sigma2`` ...), declared from the law's schema with
descriptors. Invalid values are rejected with the schema's reason; parameters
that may not change while running are read-only. Switching law or changing
gains is bumpless (see :class:`force_controller.core.ForceLaw`).

Inputs are checked before any law sees them (:mod:`force_controller.inputs`,
parameters ``inputs.*``, read only):

* ``inputs.sensor_range_n`` (15 N): a force sample beyond +-this is a fault;
* ``inputs.future_tolerance_s`` (0.01 s): a sample stamped further ahead of the
  node clock is a fault; ``inputs.max_age_s`` (0.05 s): an older one is
  dropped (a backlog after a stall is never stepped);
* ``inputs.fault_limit`` (5): that many faulty force or encoder samples in a
  row disable the controller (0 V, ERROR in /diagnostics, the reason logged);
* ``inputs.force_limit_n`` (the supervisor's 0.30 N) and
  ``inputs.desired_margin_n`` (0.05 N): the desired force is clamped to
  [0, 0.25 N]; ``inputs.desired_rate_max_n_per_s`` (2 N/s) limits its rise.

A faulty force or encoder sample is never stepped: the node holds its last
command and answers the sample's stamp with it (lockstep time goes on). A law
output that is not finite gives 0 V and a reset law. The counters, by stream
and reason, are in /diagnostics (``inputs.force.nonfinite`` ...).

Service ``force_controller/enable`` (std_srvs/SetBool): false (anyone) means
0 V and a law that is reset when enabled again; true is refused. Enabling
needs the operator token (:mod:`ear_force_safety.operator`): ``enable_token``
set to it together with ``enabled: true`` in one atomic parameter set
(``python -m ear_force_safety.operator enable``), refused while
``safety/tripped`` is true. ``enabled`` from a parameter file at start needs no
token (whoever starts the node is the operator). The latched ``force_controller/enabled``
(std_msgs/Bool) says which, at start and on every change.
"""

from __future__ import annotations

import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool, Trigger

from ear_force_common import cdr
from ear_force_common import interfaces as itf
from ear_force_common.decimation import Decimator
from ear_force_common.params import ParamError, ParamSpec, Schema
from ear_force_common.realtime import LoopStats
from ear_force_ros.wiring import (
    Diagnostics,
    RateMeter,
    Throttled,
    check_parameters,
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
from ear_force_safety.operator import CONSOLE, TokenParameter

from .core import ForceLaw, Measurement
from .excitation import ExcitationPlayer, load_excitation
from .inputs import ANSWERED, INPUTS_SCHEMA, SampleGate
from .laws import LAW_NAMES, LAWS, make_law

SYNC_MODES = ('latest', 'stamp')
NAN = math.nan
N_STEP = len(itf.STEP_CHANNELS)
"""The state's step channels (then its inputs, itf.STEP_INPUTS): the view repeats these after its own inputs."""
VIEW_SCHEMA = Schema('view', (
    ParamSpec('view.rate_hz', 50.0, 'Hz', 'force_controller/view: one message per this much sample time, by stamp, '
              "with the step's inputs and outputs, for viewers (the live view) that should not read five 1 kHz "
              'streams; 0: off', lo=0.0, hi=1000.0, live=False),
    ParamSpec('view.min_subscribers', 0, '-', 'stamp sync: take the first step only once this many readers are '
              'matched to force_controller/view too (lockstep with a recorder or the live view: the whole run in '
              'it)', lo=0, hi=100, live=False),
))
"""The view stream's parameters (ear_force_common.interfaces.CONTROLLER_VIEW)."""


class ForceControllerNode(Node):
    """Wires a force law to the encoder, force and desired-force topics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('force_controller', **kwargs)
        declare_realtime(self)
        self.declare_parameter('law', 'aitsmfc', ParameterDescriptor(
            description='active force law', additional_constraints='allowed: ' + ', '.join(LAW_NAMES)))
        self.declare_parameter('enabled', True, ParameterDescriptor(description='false: command 0 V'))
        self.declare_parameter('sync', 'latest', ParameterDescriptor(
            read_only=True, description='latest: step on each force sample with the latest position and '
            'desired force; stamp: wait until all three share the stamp (lockstep)'))
        for name, cls in LAWS.items():
            declare_schema(self, cls.schema, prefix=name + '.')
        declare_schema(self, INPUTS_SCHEMA, prefix='inputs.')
        declare_schema(self, VIEW_SCHEMA)
        view = read_schema(self, VIEW_SCHEMA)
        self.view_min_subscribers = int(view['view.min_subscribers'])
        self.view = Decimator.at(view['view.rate_hz']) if view['view.rate_hz'] > 0 else None
        """Which steps go out on force_controller/view (None: no view stream)."""
        self.schemas = {name + '.': cls.schema for name, cls in LAWS.items()}
        self.schemas['inputs.'] = INPUTS_SCHEMA
        self.schemas[''] = VIEW_SCHEMA
        self.gate = SampleGate(read_schema(self, INPUTS_SCHEMA, 'inputs.'))
        self.min_subscribers = int(self.declare_parameter('min_subscribers', 1, ParameterDescriptor(
            read_only=True, description='stamp sync: take the first step only once this many readers are matched '
            'to stage/command (lockstep re-sends the first sample until then)')).value)
        excitation_file = self.declare_parameter('excitation_file', '', ParameterDescriptor(
            read_only=True, description='an identification run: play this voltage file (force_controller.'
            'excitation) instead of the law while enabled, 0 V after its end; empty: the law')).value
        self.excitation = (ExcitationPlayer(load_excitation(excitation_file)) if excitation_file else None)
        self.sync = self.get_parameter('sync').value
        if self.sync not in SYNC_MODES:
            raise ParamError(f'force_controller: sync = {self.sync!r} is unknown; allowed: {", ".join(SYNC_MODES)}')
        law_name = self.get_parameter('law').value
        if law_name not in LAWS:
            raise ParamError(f'force_controller: law = {law_name!r} is unknown; allowed: {", ".join(LAW_NAMES)}')
        self.enabled = bool(self.get_parameter('enabled').value)
        self.law: ForceLaw = make_law(law_name, read_schema(self, LAWS[law_name].schema, law_name + '.'))
        self.token = TokenParameter(self, {'enable_token': 'enable the controller, with enabled: true in the same '
                                                           'atomic set (refused while a safety trip is latched)'})
        self.safety_tripped: bool | None = None
        """The latest safety/tripped (None: not heard yet)."""
        self.add_on_set_parameters_callback(self.validate_parameters)
        self.add_post_set_parameters_callback(guarded(self, self.apply_parameters))

        self.joint: tuple[int, float | None] | None = None
        """(stamp, position), position None when that stamp's encoder sample was faulty."""
        self.joint_velocity = NAN
        """The newest sound encoder sample's velocity [m/s] (NaN: the driver gives none); for the view only."""
        self.desired: tuple[int, float, float] | None = None
        self.force: tuple[int, float] | None = None
        self.desired_by_stamp: dict[int, tuple[int, float, float]] = {}
        self.last_step_ns = -1
        self.steps = 0
        self.last_step_wall: float | None = None
        self.meas = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
        self.rate = RateMeter(itf.SAMPLE_TIME_NS * 1e-9)
        self.loop = LoopStats(1.5 * itf.SAMPLE_TIME_NS * 1e-9)
        self.realtime_loop = not self.get_parameter('use_sim_time').value
        """Timing is only meaningful on the wall clock: on sim time a step's period is the graph's speed."""
        self.realtime: dict[str, Any] = {}
        """What run_nodes applied of the realtime.* settings (SCHED_FIFO, mlockall, ...)."""
        self.max_compute_s = 0.0
        self.last_u = 0.0
        """The last command published: what a faulty sample is answered with."""
        self.held = 0
        self.input_fault: str | None = None
        """Why the controller disabled itself on its inputs (None: it did not)."""
        self.faults_reported = 0

        # The 1 kHz messages are written as their CDR bytes (ear_force_common.cdr: half a typed publish's CPU).
        self.cmd_writer = cdr.joint_state_writer('', (itf.COMMAND_CHANNEL,), n_position=1)
        self.state_writer = cdr.joint_state_writer('', itf.STATE_CHANNELS, n_position=len(itf.STATE_CHANNELS))
        sim_time = bool(self.get_parameter('use_sim_time').value)         # lockstep: deep histories (writer_depth)
        self.pub_cmd = self.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND, sim_time=sim_time))
        self.pub_state = self.create_publisher(JointState, itf.CONTROLLER_STATE.name,
                                               qos(itf.CONTROLLER_STATE, sim_time=sim_time))
        self.view_writer = cdr.joint_state_writer('', itf.VIEW_CHANNELS, n_position=len(itf.VIEW_CHANNELS))
        self.pub_view = (self.create_publisher(JointState, itf.CONTROLLER_VIEW.name,
                                               qos(itf.CONTROLLER_VIEW, sim_time=sim_time))
                         if self.view is not None else None)
        self.pub_law = self.create_publisher(String, itf.CONTROLLER_LAW.name, qos(itf.CONTROLLER_LAW))
        self.pub_enabled = self.create_publisher(Bool, itf.CONTROLLER_ENABLED.name, qos(itf.CONTROLLER_ENABLED))
        subscribe(self, itf.WRENCH, guarded(self, self.on_force), qos(itf.WRENCH))
        subscribe(self, itf.JOINT_STATES, guarded(self, self.on_joint),
                                 qos(itf.JOINT_STATES))
        subscribe(self, itf.DESIRED, guarded(self, self.on_desired), qos(itf.DESIRED))
        self.create_service(SetBool, itf.SRV_ENABLE, guarded(self, self.on_enable))
        self.create_service(Trigger, itf.SRV_CTRL_RESET, guarded(self, self.on_reset))
        self.create_subscription(Bool, itf.SAFETY_TRIPPED.name, guarded(self, self.on_tripped),
                                 qos(itf.SAFETY_TRIPPED, reader=True))
        self.throttled = Throttled(self)
        self.diag = Diagnostics(self)
        self.create_timer(1.0, guarded(self, self.report))
        self.pub_law.publish(String(data=self.law.name))
        self.pub_enabled.publish(Bool(data=self.enabled))
        self.get_logger().info(f'law {self.law.name}, sync {self.sync}, {"enabled" if self.enabled else "disabled"}')

    def close(self) -> None:
        """Let the readers acknowledge the last commands, states and views (wiring.flush; called by run_nodes before
        the node is destroyed)."""
        flush(self, (self.pub_cmd, self.pub_state, self.pub_view))

    # -- parameters ---------------------------------------------------------------------------------
    def validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Reject invalid values with the schema's reason (the node keeps running)."""
        for p in params:
            if p.name == 'law' and p.value not in LAWS:
                return SetParametersResult(successful=False,
                                           reason=f'law = {p.value!r} is unknown; allowed: {", ".join(LAW_NAMES)}')
            if p.name == 'enabled' and not isinstance(p.value, bool):
                return SetParametersResult(successful=False, reason='enabled must be true or false')
        token = TokenParameter.verdict(params, 'enable_token')
        if token is False:
            return TokenParameter.refused('enable_token', 'enable')
        if any(p.name == 'enabled' and p.value is True for p in params) and not self.enabled:
            if token is None:
                return SetParametersResult(successful=False, reason=f'enabling needs the operator token: '
                                           f'`{CONSOLE} enable` as the lab user')
            if self.safety_tripped:
                return SetParametersResult(successful=False, reason='enable refused: a safety trip is latched '
                                           f'(safety/tripped true); reset it first: `{CONSOLE} reset`')
        return check_parameters(params, self.schemas)

    def apply_parameters(self, params: list[Parameter]) -> None:
        """Apply accepted changes: a law switch or gain change hands over bumplessly."""
        names = {p.name for p in params}
        if 'enabled' in names:
            self._set_enabled(bool(self.get_parameter('enabled').value))
        current = self.law.name
        if 'law' in names and self.get_parameter('law').value != current:
            self._switch(self.get_parameter('law').value)
            return
        prefix = current + '.'
        gains = {p.name[len(prefix):]: p.value for p in params if p.name.startswith(prefix)}
        if gains:
            self.law.set_params(gains)
            self.get_logger().info(f'{current}: {gains}')

    def _switch(self, name: str) -> None:
        new = make_law(name, read_schema(self, LAWS[name].schema, name + '.'))
        new.reset(u_start=self.law.u if self.enabled else None)
        self.get_logger().info(f'law {self.law.name} -> {name} (bumpless) after the sample stamped '
                               f'{self.last_step_ns} ns, at u = {float(self.law.u):.6f} V')
        self.law = new
        self.pub_law.publish(String(data=name))

    def _set_enabled(self, on: bool) -> None:
        if on and not self.enabled:
            self.law.reset(u_start=0.0)
            if self.excitation is not None:
                self.excitation.start()
                self.get_logger().info(f'excitation: {len(self.excitation.u)} samples from the next step')
            self.gate.clear_runs()
            self.input_fault = None
        changed = on != self.enabled
        self.enabled = on
        if not on:
            self.last_u = 0.0
        if changed:
            self.pub_enabled.publish(Bool(data=on))

    def on_tripped(self, msg: Bool) -> None:
        """A safety trip disables the controller (0 V); it stays disabled until enabled again."""
        self.safety_tripped = bool(msg.data)
        if msg.data and self.enabled:
            self.set_parameters([Parameter('enabled', value=False)])
            self.get_logger().error('safety/tripped: disabled (0 V); enable again after safety/reset')

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """The active law from scratch with the current parameters: a new run, no handover."""
        name = self.law.name
        self.law = make_law(name, read_schema(self, LAWS[name].schema, name + '.'))
        self.desired_by_stamp = {k: v for k, v in self.desired_by_stamp.items() if k > self.last_step_ns}
        self.get_logger().info(f'{name}: reset after the sample stamped {self.last_step_ns} ns')
        # Nothing of the old run can block the new one: no stamp to be newer than (a clock that went
        # back, or a sample stamped ahead), no desired force to ramp from, no run of faults.
        self.last_step_ns = -1
        self.force = self.joint = self.desired = None
        self.last_u = 0.0
        self.gate.reset()
        response.success, response.message = True, f'{name}: reset'
        return response

    def on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """false: disable (anyone may); true: refused unless already enabled (enabling needs the token)."""
        if request.data and not self.enabled:
            response.success = False
            response.message = (f'{itf.SRV_ENABLE}(true) needs the operator token: `{CONSOLE} enable` as the lab '
                                'user (enable_token with enabled: true)')
            self.get_logger().warning(f'{response.message} (a tokenless enable was refused)')
            return response
        if not request.data:
            self.set_parameters([Parameter('enabled', value=False)])
        response.success = True
        response.message = f'{"enabled" if self.enabled else "disabled (0 V)"}: {self.law.name}'
        return response

    # -- samples ------------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        """The node clock [ns]. Without sim time (fixed at start) that is the system clock, read directly:
        rclpy's ``Clock.now`` builds a Time object per call (9 % of the controller's py-spy samples in real time,
        three calls per step)."""
        if self.realtime_loop:
            return time.time_ns()
        return self.get_clock().now().nanoseconds

    def _check_now_ns(self) -> int:
        """The 'now' the input gate checks a sample's stamp against (future, stale): the node clock, and in
        lockstep (sync: stamp) no later than one sample after the newest force sample. Lockstep's /clock is
        published right before each sample, so in a sound run the two are the same; but the node clock follows
        any writer of /clock (membrane_sim trips foreign_clock on a second one), and a clock moved 10 s ahead
        made every true sample stale and a desired force stamped for that time the 'newest used': the loop
        stood still. The newest force sample is the loop's own time."""
        now = self._now_ns()
        if self.sync == 'stamp' and self.force is not None:
            return min(now, self.force[0] + itf.SAMPLE_TIME_NS)
        return now

    def on_joint(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        reason = self.gate.encoder(msg.name, msg.position, ns, self._check_now_ns())
        if reason is None:
            self.joint = (ns, msg.position[0])
            self.joint_velocity = float(msg.velocity[0]) if len(msg.velocity) else NAN
        elif reason in ANSWERED:
            self.joint = (ns, None)          # this stamp's force sample is answered with the held command
            self._refused('encoder')
        else:
            self._refused('encoder')
            return
        if self.sync == 'stamp':
            self._try_step()

    def on_desired(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        reason, fd, fd_dot = self.gate.desired(msg.name, msg.position, msg.velocity, ns, self._check_now_ns())
        if reason is not None:
            self.throttled.log('warning', 'desired', lambda: f'desired force refused ({self.gate.last["desired"]})')
            return
        d = (ns, fd, fd_dot)
        if self.sync == 'stamp':
            self.desired_by_stamp[ns] = d
            self._try_step()
        else:
            self.desired = d

    def on_force(self, msg: WrenchStamped) -> None:
        ns = stamp_ns(msg.header.stamp)
        f_n = msg.wrench.force.z
        reason = self.gate.force(msg.header.frame_id, ns, f_n, self._check_now_ns(), self.last_step_ns)
        if reason is None:
            self.force = (ns, f_n)
            self._try_step()
            return
        if reason in ANSWERED and ns > self.last_step_ns:
            # Answered (lockstep time goes on) but not used up: the stamp may still be the sensor's own
            # good sample behind a foreign faulty one (which would else make it a 'duplicate'/'past').
            self._hold(ns, consume=False)
        self._refused('force')

    def _refused(self, stream: str) -> None:
        """A sample was refused: say so (throttled); disable after ``inputs.fault_limit`` faults in a row."""
        self.throttled.log('warning', stream, lambda: f'{stream} sample refused ({self.gate.last[stream]})')
        why = self.gate.exhausted
        if why is None or self.input_fault is not None:
            return
        self.input_fault = why
        if self.enabled:
            self.set_parameters([Parameter('enabled', value=False)])
        self.get_logger().error(f'inputs: {why}: disabled (0 V); enable again once the input is sound')
        self.report()

    def _try_step(self) -> None:
        force, joint, desired = self.force, self.joint, self.desired
        if force is None or joint is None or force[0] <= self.last_step_ns:
            return
        if self.sync == 'stamp':
            if force[0] != joint[0]:
                return
            if joint[1] is not None:
                desired = self.desired_by_stamp.get(force[0])
                if desired is None:
                    return
                if self.steps == 0 and (self.pub_cmd.get_subscription_count() < self.min_subscribers or (
                        self.pub_view is not None
                        and self.pub_view.get_subscription_count() < self.view_min_subscribers)):
                    return                # not every reader of the command (and the view) is matched yet
            for ns in [ns for ns in self.desired_by_stamp if ns <= force[0]]:
                del self.desired_by_stamp[ns]
        if joint[1] is None:
            self._hold(force[0])          # this sample's encoder reading was faulty: not stepped
            return
        self._step(force[0], force[1], joint[1], desired)

    def _hold(self, ns: int, consume: bool = True) -> None:
        """Answer the sample stamped ``ns`` with the last command, without stepping the law.

        ``consume``: the stamp counts as answered (later samples must be newer); False for a faulty force
        sample, which may come from another publisher than the sensor's.
        """
        if consume:
            self.last_step_ns = ns
        self.held += 1
        self.pub_cmd.publish(self.cmd_writer.pack(*divmod(ns, 1_000_000_000), self.last_u if self.enabled else 0.0))

    def _step(self, ns: int, f_n: float, x_m: float, desired: tuple[int, float, float] | None) -> None:
        period = self.rate.tick()
        m = self.meas
        k = itf.sample_index(ns)
        m.time_s, m.position_m, m.force_n = itf.sample_time_s(k), x_m, f_n
        m.desired_force_n, m.desired_force_rate_n_per_s = (desired[1], desired[2]) if desired else (0.0, 0.0)
        t0 = time.perf_counter()
        if self.excitation is None:
            u = self.law.step(m) if self.enabled else 0.0
        elif self.enabled:                 # an identification run: the file's voltage, not the law's
            u = self.excitation.next()
            if self.excitation.just_finished:   # once: a disabled controller does not step the player
                self.get_logger().info('excitation: finished, 0 V from now on')
        else:
            u = 0.0
        compute = time.perf_counter() - t0
        if not self.gate.output(u):       # belt and braces: the inputs are checked, the law should not do this
            self.throttled.log('error', 'output', f'{self.law.name}: command {u!r} V at {ns} ns: 0 V and the law '
                               'reset')
            self.law.reset()
            u = 0.0
        self.last_u = float(u)
        self.max_compute_s = max(self.max_compute_s, compute)
        self.last_step_ns = ns
        self.steps += 1
        sec, nsec = divmod(ns, 1_000_000_000)
        self.pub_cmd.publish(self.cmd_writer.pack(sec, nsec, float(u)))
        lateness = (self.get_clock().now().nanoseconds - ns) * 1e-9
        st = self.law.state()
        values = [
            float(st.get('e_f', m.desired_force_n - f_n)), float(st.get('e_f_dot', NAN)), float(st.get('s', NAN)),
            float(st.get('lambda_hat', NAN)), float(st.get('m_hat', NAN)), float(st.get('b_hat', NAN)),
            float(st.get('k_hat', NAN)), float(u), 1.0 if self.enabled else 0.0, period, compute, lateness,
            f_n, desired[1] if desired else NAN, x_m]                   # itf.STEP_INPUTS
        self.pub_state.publish(self.state_writer.pack(sec, nsec, *values))
        if self.view is not None and self.view.take(ns):
            # After the command and the state: the loop's latency does not wait for the viewers' message.
            self.pub_view.publish(self.view_writer.pack(
                sec, nsec, f_n, m.desired_force_n, m.desired_force_rate_n_per_s, x_m, self.joint_velocity,
                *values[:N_STEP]))
        if self.realtime_loop:
            self.loop.step(period, lateness)

    def report(self) -> None:
        rate, misses = self.rate.report()
        level, msg = DiagnosticStatus.OK, f'{self.law.name} {"enabled" if self.enabled else "disabled"}'
        refused = self.gate.refused()
        if (self.steps and misses) or refused > self.faults_reported:
            level = DiagnosticStatus.WARN
        self.faults_reported = refused
        if self.input_fault is not None:
            level, msg = DiagnosticStatus.ERROR, f'disabled on its inputs: {self.input_fault}'
        values: dict[str, Any] = {'law': self.law.name, 'enabled': self.enabled, 'rate_hz': rate,
                                  'gaps_over_1.5_periods': misses, 'steps': self.steps,
                                  'max_compute_s': self.max_compute_s, 'sync': self.sync, 'held': self.held,
                                  'input_fault': self.input_fault or ''}
        values.update({'inputs.' + k: n for k, n in self.gate.counts.items()})
        if self.realtime_loop:
            loop = self.loop.report()
            values.update(loop)
            values.update({'realtime.' + k: v for k, v in self.realtime.items()})
            if loop['loop.steps'] and loop['loop.on_time_fraction'] < ON_TIME_WARN and level == DiagnosticStatus.OK:
                level = DiagnosticStatus.WARN
                msg += (f'; loop degraded: {100 * loop["loop.on_time_fraction"]:.1f} % of steps on time, '
                        f'latency p99 {loop["loop.latency_p99_ms"]:.2f} ms')
        self.diag.publish(level, msg, values)
        self.max_compute_s = 0.0


ON_TIME_WARN = 0.995
"""Below this share of steps on time in a /diagnostics window the controller reports WARN (a degraded loop)."""


def main(args: list[str] | None = None) -> int:
    """``ros2 run force_controller force_controller``."""
    return run_nodes([ForceControllerNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
