"""trajectory_server: publishes the desired contact force f_d and its rate from a profile.

The profile and its parameters are ROS parameters (``profile: scurve``,
``scurve.amplitude_n`` ..., see :data:`trajectory_server.profiles.PROFILE_SCHEMA`);
they may be changed while no profile runs. Services ``trajectory_server/start``
and ``trajectory_server/stop`` (std_srvs/Trigger); the latched
``trajectory_server/status`` says ``idle``, ``running``, ``finished`` or
``stopped`` with the profile's kind and, once started, the stamp [ns] of the
profile's t = 0 (``running: scurve @ 1765671234000000000``). Before a start and after a stop the
desired force is 0 N; after the profile ends its final value is held.

Limits (read-only ``limits.max_force_n``, ``limits.max_rate_n_per_s``, see
:data:`trajectory_server.profiles.LIMITS_SCHEMA`; the force limit derives from
``ear_force_safety.core.SAFETY_SCHEMA``): a profile whose desired force or rate
would exceed them is refused with a one-line reason, at construction (ParamError),
when its parameters are set (the profile is built from the new values and
checked before they are accepted) and at ``start``.

Timing (parameter ``sync``): ``clock`` (lockstep) answers every ``/clock``
message t_k with the desired force for t_k and for the next sample t_k+1, so
the desired value is already at the controller when sample k+1's sensor data
arrive and the lockstep round trip is only sim -> controller -> sim (the
controller matches by stamp and ignores repeats); ``timer`` publishes at
``rate_hz`` on the node's clock (real time).
``autostart: true`` starts the profile at the first sample.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ear_force_common import cdr
from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError
from ear_force_ros.wiring import (
    Diagnostics,
    RateMeter,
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

from .profiles import LIMITS_SCHEMA, PROFILE_SCHEMA, Profile, ProfileError, check_limits, make_profile

CLOCK_JUMP_LIMIT_NS = 100 * itf.SAMPLE_TIME_NS
"""How far ahead of the last answered sample a /clock may be (sync: clock) and still be answered: lockstep
advances one sample at a time, so a leap of more than 100 samples (0.1 s) is another writer's clock."""


class TrajectoryServerNode(Node):
    """Desired-force profiles on ``force/desired``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('trajectory_server', **kwargs)
        declare_realtime(self)
        ro = ParameterDescriptor(read_only=True)
        self.sync = self.declare_parameter('sync', 'timer', ro).value
        if self.sync not in ('clock', 'timer'):
            raise ParamError(f'trajectory_server: sync = {self.sync!r} is unknown; allowed: clock, timer')
        self.autostart = bool(self.declare_parameter('autostart', False, ro).value)
        rate_hz = float(self.declare_parameter('rate_hz', 1000.0, ro).value)
        self.min_subscribers = int(self.declare_parameter('min_subscribers', 1, ParameterDescriptor(
            read_only=True, description='clock sync: answer /clock only once this many readers are matched to '
            'force/desired (lockstep re-sends the first sample until then)')).value)
        declare_schema(self, PROFILE_SCHEMA, read_only=False)
        declare_schema(self, LIMITS_SCHEMA)                                       # read-only
        self.add_on_set_parameters_callback(self.validate_parameters)
        try:                                                                      # fail early on bad params
            self.limits = read_schema(self, LIMITS_SCHEMA)
            self.profile: Profile = make_profile(read_schema(self, PROFILE_SCHEMA))
            self.peak = check_limits(self.profile, self.limits)
        except ParamError as exc:
            self.destroy_node()
            raise ParamError(f'trajectory_server: {exc}') from None
        self.status = 'idle'
        self.start_k: int | None = None
        self.start_ns = 0
        self.pending_start = self.autostart
        self.samples = 0
        # Written as its CDR bytes at 1 kHz (ear_force_common.cdr: half a typed publish's CPU).
        self.writer = cdr.joint_state_writer('', (itf.DESIRED_CHANNEL,), n_position=1, n_velocity=1)
        self.period_ns = itf.SAMPLE_TIME_NS
        self.last_ns = -1
        self.resent = 0
        """Desired samples published again on a re-sent /clock (lockstep start-up, :meth:`on_clock`)."""
        self.clock_jumps = 0
        """/clock messages not answered: more than CLOCK_JUMP_LIMIT_NS ahead of the last sample."""
        self.rate = RateMeter(1.0 / rate_hz)
        sim_time = bool(self.get_parameter('use_sim_time').value)         # lockstep: a deep history (writer_depth)
        self.pub = self.create_publisher(JointState, itf.DESIRED.name, qos(itf.DESIRED, sim_time=sim_time))
        self.pub_status = self.create_publisher(String, itf.TRAJECTORY_STATUS.name, qos(itf.TRAJECTORY_STATUS))
        self.create_service(Trigger, itf.SRV_TRAJ_START, guarded(self, self.on_start))
        self.create_service(Trigger, itf.SRV_TRAJ_STOP, guarded(self, self.on_stop))
        if self.sync == 'clock':
            subscribe(self, itf.CLOCK_TOPIC, guarded(self, self.on_clock), qos(itf.CLOCK_TOPIC))   # raw, decoded
        else:
            self.create_timer(1.0 / rate_hz, guarded(self, self.on_timer))
        self.diag = Diagnostics(self)
        self.create_timer(1.0, guarded(self, self.report))
        self._set_status('idle')

    def close(self) -> None:
        """Let the readers acknowledge the last desired samples (wiring.flush; called by run_nodes before the node
        is destroyed)."""
        flush(self, (self.pub,))

    def validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Each value in its schema range; then the profile built from the new values within the limits."""
        if not any(p.name in PROFILE_SCHEMA for p in params):
            return check_parameters(params, {'': LIMITS_SCHEMA})
        if self.status == 'running':
            return SetParametersResult(successful=False, reason='cannot change the profile while it runs; stop first')
        result = check_parameters(params, {'': PROFILE_SCHEMA})
        if not result.successful:
            return result
        values = {name: self.get_parameter(name).value for name in PROFILE_SCHEMA.names()}
        values.update({p.name: p.value for p in params if p.name in PROFILE_SCHEMA})
        try:
            profile = make_profile(values)
        except ProfileError:
            # Values that do not fit together yet (end_s before start_s while a caller sets them one by
            # one, a CSV file still to be written): accepted here, refused by start if they still do not.
            return result
        try:
            check_limits(profile, self.limits)
        except ProfileError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return result

    def _set_status(self, status: str) -> None:
        self.status = status
        start = '' if self.start_k is None else f' @ {self.start_ns}'
        self.pub_status.publish(String(data=f'{status}: {self.profile.describe().get("kind", "?")}{start}'))
        self.get_logger().info(f'{status} ({self.profile.describe()})')

    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.status == 'running':
            response.success, response.message = False, 'already running'
            return response
        try:
            profile = make_profile(read_schema(self, PROFILE_SCHEMA))
            self.peak = check_limits(profile, self.limits)
        except ParamError as exc:
            response.success, response.message = False, str(exc)
            return response
        self.profile = profile
        self.pending_start = True
        response.success = True
        response.message = f'starting {self.profile.describe()["kind"]} ({self.profile.duration_s:g} s)'
        return response

    def on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.status
        self.pending_start = False
        if was == 'running':
            self._set_status('stopped')
        response.success, response.message = True, f'stopped (was {was})'
        return response

    def on_clock(self, msg: Clock) -> None:
        ns = stamp_ns(msg.clock)
        if self.last_ns < 0 and self.pub.get_subscription_count() < self.min_subscribers:
            return                                     # not every reader is matched yet: wait for a re-send
        if self.last_ns >= 0 and ns - self.last_ns > CLOCK_JUMP_LIMIT_NS:
            # Lockstep advances /clock one sample at a time: a leap ahead is not this loop's clock (a second
            # writer on /clock; membrane_sim trips foreign_clock on it). Not answered: it would finish the profile.
            self.clock_jumps += 1
            self.get_logger().warning(f'/clock leapt {(ns - self.last_ns) * 1e-9:.3f} s ahead of the last sample '
                                      f'({self.clock_jumps} so far): not answered (another /clock writer?)',
                                      throttle_duration_sec=1.0)
            return
        if ns < self.last_ns:
            # membrane_sim re-sends its first sample (and /clock) while no command answers it: a reader of the
            # desired force that was not matched yet (the count above can be met by a reader outside the graph,
            # a plot or an attacker) gets this sample and the next again, else the controller never steps.
            for target in (ns, ns + self.period_ns):
                if target <= self.last_ns:
                    self._publish(target, resend=True)
            return
        for target in (ns, ns + self.period_ns):       # this sample (if not sent yet) and the next one
            if target > self.last_ns:
                self._publish(target)

    def on_timer(self) -> None:
        self._publish(self.get_clock().now().nanoseconds)

    def _publish(self, ns: int, resend: bool = False) -> None:
        """The desired force at stamp ``ns``; ``resend``: again (not counted, no start, no status change)."""
        k = itf.sample_index(ns)
        if self.pending_start and not resend:
            self.pending_start = False
            self.start_k = k
            self.start_ns = ns
            self._set_status('running')
        fd, fd_dot = 0.0, 0.0
        if self.status in ('running', 'finished') and self.start_k is not None:
            t = itf.sample_time_s(k - self.start_k)
            fd, fd_dot = self.profile.evaluate(t)
            if self.status == 'running' and t >= self.profile.duration_s and not resend:
                self._set_status('finished')
        self.pub.publish(self.writer.pack(*divmod(ns, 1_000_000_000), fd, fd_dot))
        if resend:
            self.resent += 1
            return
        self.last_ns = ns
        self.samples += 1
        self.rate.tick()

    def report(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        rate, misses = self.rate.report()
        self.diag.publish(DiagnosticStatus.OK, self.status, {
            'status': self.status, 'profile': self.profile.describe().get('kind', '?'),
            'duration_s': self.profile.duration_s, 'rate_hz': rate, 'gaps_over_1.5_periods': misses,
            'samples': self.samples, 'resent': self.resent, 'clock_jumps_refused': self.clock_jumps,
            'sync': self.sync, 'peak_force_n': self.peak[0],
            'peak_rate_n_per_s': self.peak[1], **self.limits})


def main(args: list[str] | None = None) -> int:
    """``ros2 run trajectory_server trajectory_server``."""
    return run_nodes([TrajectoryServerNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
