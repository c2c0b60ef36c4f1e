"""The safety layer's pure core: the parameter schema, the trips and the supervisor's trip logic.

No rclpy here. Two objects share one parameter schema, :data:`SAFETY_SCHEMA`:

* :class:`Supervisor` sees every stream of the graph (force, encoder, command)
  and decides trips: force over the limit (or far below zero: an untared or
  failing sensor), encoder outside the soft limits or faster than the velocity
  limit, a stream gone stale, too many NaN/inf values, an e-stop. A trip is
  latched until :meth:`Supervisor.reset`, which is refused while its cause
  persists. The ``safety_supervisor`` node (:mod:`ear_force_safety.node`) wires
  it to topics and services.
* :class:`ear_force_safety.guard.CommandGuard` (its own module) runs inside each driver (membrane_sim, usm_driver),
  between the command topic and the actuator, and enforces on its own what it
  can see: the voltage clamp, the command watchdog (0 V when the last command
  is older than ``command_timeout_s``), the position and velocity soft limits,
  the force limit when the driver has the force, and, once tripped (by itself,
  by the supervisor's topic or by an e-stop), 0 V or a bounded retract.

Times are seconds on the caller's clock: sim time in lockstep, a monotonic (or
the node's) clock in real time. Values are SI: m, m/s, N, V. Positive position
and positive voltage are towards the membrane; pushing force is positive.
Defaults and their justification: docs/safety.md.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from ear_force_common.interfaces import SUPERVISOR_NODE
from ear_force_common.params import ParamError, ParamSpec, Schema, find_config, load_ros_params

_S = 'safety: '

SAFETY_SCHEMA = Schema('safety', (
    ParamSpec('force_limit_n', 0.30, 'N', _S + 'trip (latched, retract) when the measured force exceeds this; '
              'the paper tracks 0.2 N, human eardrums broke at 0.011-0.443 N', lo=0.0, hi=1.0, lo_open=True,
              live=False),
    ParamSpec('force_min_n', -0.05, 'N', _S + 'trip (latched, 0 V) below this: a negative reading means an '
              'untared or failing sensor, and the controller would push harder than it thinks', lo=-10.0, hi=0.0,
              live=False),
    ParamSpec('force_timeout_s', 0.05, 's', _S + 'supervisor: trip when no finite force sample arrived for this '
              'long (once armed)', lo=0.0, hi=10.0, lo_open=True, live=False),
    ParamSpec('position_timeout_s', 0.05, 's', _S + 'supervisor: trip when no finite encoder sample arrived for '
              'this long (once armed)', lo=0.0, hi=10.0, lo_open=True, live=False),
    ParamSpec('sample_age_limit_s', 0.05, 's', _S + 'supervisor: trip sample_late (latched, 0 V) when a force or '
              'encoder sample is checked this long after its stamp (0: off; off on sim time): a supervisor that runs '
              'behind checks the force limit late, and the force rises meanwhile; the actuators\' command gate, in '
              'real time: a command answering a sample older than this is not applied (0 V after command_timeout_s)',
              lo=0.0, hi=10.0, live=False),
    ParamSpec('command_timeout_s', 0.005, 's', _S + 'driver guard: 0 V while the last finite command is older than '
              'this (not latched: commands resume the output)', lo=0.0, hi=10.0, lo_open=True, live=False),
    ParamSpec('command_trip_timeout_s', 0.05, 's', _S + 'supervisor: trip (latched) when no finite command arrived '
              'for this long (once armed)', lo=0.0, hi=10.0, lo_open=True, live=False),
    ParamSpec('voltage_limit_v', 5.0, 'V', _S + 'driver guard: clamp the command to +-this (the C-867 analog input '
              'takes +-10 V; the paper commanded -1.6 to +3.5 V)', lo=0.0, hi=10.0, lo_open=True, live=False),
    ParamSpec('position_min_m', -0.005, 'm', _S + 'encoder soft limit away from the membrane: the guard does not '
              'drive further back, the supervisor trips (0 V)', lo=-0.02, hi=0.02, live=False),
    ParamSpec('position_max_m', 0.0009, 'm', _S + 'encoder soft limit towards the membrane: the guard does not push '
              'further, the supervisor trips (retract); set it per setup from the contact position', lo=-0.02,
              hi=0.02, live=False),
    ParamSpec('retreat_margin_m', 0.0005, 'm', _S + 'driver guard: the stage is not driven back (nor retracted) '
              'beyond position_min_m + this, so that it comes to rest inside the limit the supervisor trips on: an '
              'enabled law at 0 N desired off the membrane winds the stage back, and blocked only at '
              'position_min_m it coasted 5-29 um over it (a spontaneous position_min trip)', lo=0.0, hi=0.005,
              live=False),
    ParamSpec('velocity_limit_m_per_s', 0.01, 'm/s', _S + 'stage speed limit (encoder velocity): the guard does not '
              'drive faster in that direction, the supervisor trips (0 V)', lo=0.0, hi=0.5, lo_open=True,
              live=False),
    ParamSpec('nonfinite_limit', 5, '-', _S + 'NaN/inf values are ignored and counted per stream; more than this '
              'many since the last reset trip', lo=0, hi=1000000, live=False),
    ParamSpec('retract_distance_m', 0.001, 'm', _S + 'after a force-limit, position-max or e-stop trip the guard '
              'retracts this far behind the position at the trip, then holds 0 V', lo=0.0, hi=0.01, live=False),
    ParamSpec('retract_voltage_v', 0.5, 'V', _S + 'magnitude of the retract command (applied as -this, away from '
              'the membrane); bounds the retract speed (about 13 mm/s per V in the sim)', lo=0.0, hi=10.0,
              live=False),
    ParamSpec('retract_timeout_s', 0.5, 's', _S + 'the retract ends after this long even if the distance was not '
              'reached (or the position is unknown), then 0 V', lo=0.0, hi=10.0, live=False),
    ParamSpec('contact_force_n', 0.02, 'N', _S + 'supervisor: a force above this is contact; the encoder position '
              'where the force last rose through it is the contact position of the force_lost check', lo=0.0,
              hi=0.3, lo_open=True, live=False),
    ParamSpec('force_lost_margin_m', 5e-6, 'm', _S + 'supervisor: trip force_lost (retract) when the force falls '
              'below half contact_force_n while the encoder is more than this beyond the contact position: the '
              'sensor lost its signal (an open bridge reads 0 N) or the membrane gave way', lo=0.0, hi=0.001,
              live=False),
    ParamSpec('encoder_frozen_window_s', 0.1, 's', _S + 'supervisor: trip encoder_frozen (0 V) when the encoder has '
              'read one value for at least this long while the force spanned more than encoder_frozen_force_n: '
              'the membrane cannot change its force without the stage moving (0: off)', lo=0.0, hi=10.0,
              live=False),
    ParamSpec('encoder_frozen_force_n', 0.03, 'N', _S + 'supervisor: the force span of the encoder_frozen check '
              '(in the sim 0.03 N is about 40 um of membrane, 400 encoder counts)', lo=0.0, hi=1.0, lo_open=True,
              live=False),
    ParamSpec('arm_on_first_sample', True, '-', _S + 'supervisor: a stream\'s watchdog arms at its first sample (a '
              'graph that has not started is not a trip); false: armed from the first call', live=False),
))
"""Every safety parameter, once: default, range, unit, description (config/safety.yaml mirrors the defaults)."""

NODE_SCHEMA = Schema('safety_supervisor', (
    ParamSpec('check_period_s', 0.001, 's', 'safety_supervisor: period of the watchdogs (real time: a timer on the '
              'monotonic clock; sim time: every period of the /clock it reads itself)', lo=0.0, hi=1.0, lo_open=True,
              live=False),
))
"""The supervisor node's own parameters (not used by the guard)."""

RETRACT_REASONS = frozenset({'force_limit', 'position_max', 'estop', 'force_lost'})
"""Trips after which the guard retracts; every other trip holds 0 V."""

REASONS = ('force_limit', 'force_low', 'force_lost', 'encoder_frozen', 'position_max', 'position_min',
           'velocity_limit', 'force_stale', 'sample_late',
           'position_stale', 'command_stale', 'nonfinite_force', 'nonfinite_position', 'nonfinite_command',
           'foreign_sensor', 'foreign_clock', 'estop', 'external', 'foreign_commander', 'command_sequence',
           'foreign_supervisor', 'supervisor_lost', 'no_supervisor')
"""Every trip reason, as it appears in ``Trip.reason`` and on safety/status; the last five are the actuator side's
(:mod:`ear_force_safety.command_gate`: a foreign publisher, a lost supervisor, none seen yet); ``foreign_clock``
is both sides' (a second /clock writer in lockstep)."""

STREAMS = ('force', 'position', 'command')

TIME_EPS_S = 1e-9
"""Ages are compared with a 1 ns tolerance (the resolution of a ROS stamp): in lockstep, times are exact
multiples of the sample time, and 1.020 - 1.000 > 0.020 in floating point must not trip a sample early."""


@dataclass(frozen=True)
class Trip:
    """A latched safety trip: why, when (caller's clock) and the values that caused it."""

    reason: str
    time_s: float
    values: dict[str, float] = field(default_factory=dict)

    @property
    def retracts(self) -> bool:
        """Whether the guard retracts after this trip (else it holds 0 V)."""
        return self.reason in RETRACT_REASONS

    def describe(self) -> str:
        """One line for a log: ``force_limit at 1.234 s: force_n=0.34, limit_n=0.3``."""
        vals = ', '.join(f'{k}={v:.6g}' for k, v in self.values.items())
        return f'{self.reason} at {self.time_s:.6f} s' + (f': {vals}' if vals else '')


def finite(*values: float | None) -> bool:
    for v in values:                 # a loop, not all(generator): this runs several times per sample
        if v is not None and not math.isfinite(v):
            return False
    return True


SAFETY_FILE = 'safety.yaml'
"""The lab's safety limits: config/safety.yaml, the supervisor's (SUPERVISOR_NODE's) section."""

GUARD_NODES = ('membrane_sim', 'usm_driver')
"""The nodes whose :class:`CommandGuard` declares SAFETY_SCHEMA under :data:`GUARD_PREFIX`; the launcher gives them
the supervisor's values (:func:`guard_overrides`)."""
GUARD_PREFIX = 'safety.'
"""The prefix of a guard's SAFETY_SCHEMA parameters: ``safety.force_limit_n``."""


def lab_safety_schema(who: str) -> Schema:
    """SAFETY_SCHEMA with config/safety.yaml's values as defaults: the guards and the supervisor read one file.

    Raises:
        ParamError: the file is not found (find_config: the workspace, or the installed copy through the ament
            index) or holds a bad value. No fallback to the schema's own defaults: the limits that guard the
            stage are the lab's file or nothing.
    """
    try:
        path = find_config(SAFETY_FILE)
    except ParamError as exc:
        raise ParamError(f'{who}: its safety limits: {exc}') from None
    values = SAFETY_SCHEMA.resolve(load_ros_params(path, SUPERVISOR_NODE), strict=False)   # a bad value raises
    return Schema(SAFETY_SCHEMA.name, tuple(dataclasses.replace(s, default=values[s.name])
                                            for s in SAFETY_SCHEMA.specs))


def guard_overrides(supervisor: Mapping[str, Any], guard: Mapping[str, Any]) -> dict[str, Any]:
    """The ``safety.<key>`` values a guard gets from the supervisor's: every SAFETY_SCHEMA key the supervisor is
    given (its parameter files, the profile's mode entry, ``--set``) that the guard is not given itself.

    One limit for the graph: ``--set safety_supervisor.force_limit_n=0.1`` is enforced by the driver's guard on
    the first sample over it too, not only by the supervisor a topic hop (and, in lockstep, an unbounded stretch
    of sim time) later. A guard's own ``safety.<key>`` wins (a stricter guard, or a hold only the guard has).
    """
    names = set(SAFETY_SCHEMA.names())
    return {GUARD_PREFIX + k: v for k, v in supervisor.items() if k in names and GUARD_PREFIX + k not in guard}


def resolve(params: Mapping[str, Any] | None) -> dict[str, Any]:
    """``params`` checked against :data:`SAFETY_SCHEMA` (missing keys take the defaults; unknown keys are ignored).

    Raises:
        ParamError: a value out of range, or ``position_min_m (+ retreat_margin_m) >= position_max_m``.
    """
    from ear_force_common.params import ParamError

    p = SAFETY_SCHEMA.resolve(params or {}, strict=False)
    if p['position_min_m'] >= p['position_max_m']:
        raise ParamError(f'safety: position_min_m = {p["position_min_m"]:g} m must be below position_max_m = '
                         f'{p["position_max_m"]:g} m')
    if p['position_min_m'] + p['retreat_margin_m'] >= p['position_max_m']:
        raise ParamError(f'safety: position_min_m + retreat_margin_m = '
                         f'{p["position_min_m"] + p["retreat_margin_m"]:g} m must be below position_max_m = '
                         f'{p["position_max_m"]:g} m')
    return p


class Supervisor:
    """Decides trips from everything the graph says; latched until :meth:`reset`.

    Each ``on_*`` call and :meth:`check` returns the :class:`Trip` it caused, or
    None (also None while already tripped: the first trip stays latched).

    Args:
        params: safety parameters (a resolved :data:`SAFETY_SCHEMA` dict; missing keys take the defaults).
    """

    def __init__(self, params: Mapping[str, Any] | None = None) -> None:
        self.p = resolve(params)
        self.tripped: Trip | None = None
        self.counters: dict[str, int] = {f'{s}_samples': 0 for s in STREAMS}
        self.counters.update({f'nonfinite_{s}': 0 for s in STREAMS})
        self.counters.update(trips=0, resets=0, resets_refused=0, commands_over_limit=0, stale_while_delivering=0)
        self._nonfinite_since_reset = dict.fromkeys(STREAMS, 0)
        self._last_s: dict[str, float | None] = dict.fromkeys(STREAMS)      # last finite sample's time
        self._last_finite = dict.fromkeys(STREAMS, True)                     # the latest sample was finite
        self.fresh_samples = dict.fromkeys(STREAMS, 0)
        """Per stream, the finite samples taken (a sim-time caller tells from it when a stream last delivered)."""
        self._start_s: float | None = None
        self.max_gap_s = dict.fromkeys(STREAMS, 0.0)
        """Per stream, the longest time between two finite samples (to size the timeouts on a given machine)."""
        self.force_n: float | None = None
        self.position_m: float | None = None
        self.velocity_m_per_s: float | None = None
        self.voltage_v: float | None = None
        self.contact_m: float | None = None
        """The encoder position where the force last rose through contact_force_n (None: not in contact)."""
        self._x_since_s: float | None = None       # when the encoder last changed its value
        self._f_span = (math.inf, -math.inf)       # the force's min and max since then
        self.foreign_sources: dict[str, str] = {}
        """Per sensor stream with a publisher other than its one sensor node now: who (see :meth:`on_sources`)."""
        self.counters.update(foreign_sensor_samples=0, unverified_sensor_samples=0, late_samples_before_current=0)
        self._current: set[str] = set()
        """The sensor streams that have had a sample within sample_age_limit_s: their age check is armed."""

    # -- inputs ------------------------------------------------------------------------------------
    def on_force(self, force_n: float, now_s: float, age_s: float | None = None) -> Trip | None:
        """A force sample [N], checked ``age_s`` after its stamp (None: unknown): non-finite values are counted and
        ignored; outside the limits, or checked later than ``sample_age_limit_s``: trip."""
        self._seen(now_s)
        self.counters['force_samples'] += 1
        if not finite(force_n):
            return self._nonfinite('force', now_s, {'force_n': force_n})
        self._fresh('force', now_s)
        previous, self.force_n = self.force_n, float(force_n)
        p = self.p
        if force_n > p['force_limit_n']:
            return self._trip('force_limit', now_s, {'force_n': force_n, 'limit_n': p['force_limit_n']})
        if force_n < p['force_min_n']:
            return self._trip('force_low', now_s, {'force_n': force_n, 'min_n': p['force_min_n']})
        return self._late('force', age_s, now_s) or self._consistency(self.force_n, previous, now_s)

    def _late(self, stream: str, age_s: float | None, now_s: float) -> Trip | None:
        """Trip sample_late when this sample was checked later than sample_age_limit_s after its stamp, once the
        stream has been current (a sample within the limit): a sensor's start-up backlog (force_sensor publishes the
        samples its ADC buffered during the tare, up to 0.5 s old on the fake NI rig) is not a lagging supervisor."""
        limit = self.p['sample_age_limit_s']
        if limit <= 0 or age_s is None or not finite(age_s):
            return None
        if age_s <= limit + TIME_EPS_S:
            self._current.add(stream)
            return None
        if stream not in self._current:
            self.counters['late_samples_before_current'] += 1
            return None
        return self._trip('sample_late', now_s, {f'{stream}_age_s': age_s, 'limit_s': limit})

    def _consistency(self, f: float, previous: float | None, now_s: float) -> Trip | None:
        """Force against encoder, through the membrane that couples them (the two checks' descriptions)."""
        p, x = self.p, self.position_m
        if x is None:
            return None
        contact = p['contact_force_n']
        if f >= contact and (previous is None or previous < contact or self.contact_m is None):
            self.contact_m = x                       # the force rose through contact here
        elif f < 0.5 * contact:
            if self.contact_m is not None and x > self.contact_m + p['force_lost_margin_m']:
                return self._trip('force_lost', now_s, {'force_n': f, 'position_m': x, 'contact_m': self.contact_m,
                                                        'margin_m': p['force_lost_margin_m']})
            self.contact_m = None                    # off the membrane: the next contact sets it again
        lo, hi = self._f_span
        self._f_span = (min(lo, f), max(hi, f))
        window, last_x_s = p['encoder_frozen_window_s'], self._last_s['position']
        # Unchanged over the samples that kept coming, not since the last one: a stalled stream (or a
        # backlog of force samples handled before the encoder's) is the position watchdog's case.
        unchanged = last_x_s - self._x_since_s if self._x_since_s is not None and last_x_s is not None else 0.0
        if (window > 0 and unchanged >= window - TIME_EPS_S
                and self._f_span[1] - self._f_span[0] > p['encoder_frozen_force_n']):
            return self._trip('encoder_frozen', now_s, {'position_m': x, 'unchanged_s': unchanged,
                                                        'force_span_n': self._f_span[1] - self._f_span[0],
                                                        'span_limit_n': p['encoder_frozen_force_n']})
        return None

    def on_position(self, position_m: float, velocity_m_per_s: float, now_s: float,
                    age_s: float | None = None) -> Trip | None:
        """An encoder sample [m, m/s], checked ``age_s`` after its stamp (None: unknown): non-finite samples are
        counted and ignored; outside the soft limits, or checked later than ``sample_age_limit_s``: trip."""
        self._seen(now_s)
        self.counters['position_samples'] += 1
        if not finite(position_m, velocity_m_per_s):
            return self._nonfinite('position', now_s, {'position_m': position_m, 'velocity_m_per_s': velocity_m_per_s})
        self._fresh('position', now_s)
        if position_m != self.position_m or self._x_since_s is None:
            self._x_since_s = now_s                  # the encoder moved: the frozen check starts again
            self._f_span = (math.inf, -math.inf)
        self.position_m, self.velocity_m_per_s = float(position_m), float(velocity_m_per_s)
        p = self.p
        if position_m > p['position_max_m']:
            return self._trip('position_max', now_s, {'position_m': position_m, 'max_m': p['position_max_m']})
        if position_m < p['position_min_m']:
            return self._trip('position_min', now_s, {'position_m': position_m, 'min_m': p['position_min_m']})
        if abs(velocity_m_per_s) > p['velocity_limit_m_per_s']:
            return self._trip('velocity_limit', now_s, {'velocity_m_per_s': velocity_m_per_s,
                                                        'limit_m_per_s': p['velocity_limit_m_per_s']})
        return self._late('position', age_s, now_s)

    def on_sources(self, stream: str, foreign: str | None, publishers: int, now_s: float) -> Trip | None:
        """Who publishes a sensor stream (``force`` or ``position``, or ``clock``: /clock on sim time), from the
        graph: ``foreign`` names the publishers other than the graph's one sensor node (None: only the sensor).
        A foreign writer trips ``foreign_sensor`` (``foreign_clock`` on /clock; 0 V): its samples may be
        anything (a forged 0 N reads as a lost force, a forged plausible one hides a dead sensor from the
        watchdog), so the caller does not pass them on, and a reset is refused while it is there."""
        self._seen(now_s)
        if foreign is None:
            self.foreign_sources.pop(stream, None)
            return None
        self.foreign_sources[stream] = foreign
        reason = 'foreign_clock' if stream == 'clock' else 'foreign_sensor'
        return self._trip(reason, now_s, {f'{stream}_publishers': float(publishers)})

    def on_command(self, voltage_v: float, now_s: float) -> Trip | None:
        """A voltage command [V]: non-finite values are counted and ignored (the guards clamp the rest)."""
        self._seen(now_s)
        self.counters['command_samples'] += 1
        if not finite(voltage_v):
            return self._nonfinite('command', now_s, {'voltage_v': voltage_v})
        self._fresh('command', now_s)
        self.voltage_v = float(voltage_v)
        if abs(voltage_v) > self.p['voltage_limit_v']:
            self.counters['commands_over_limit'] += 1
        return None

    def check(self, now_s: float, delivering: Collection[str] = ()) -> Trip | None:
        """The watchdogs at ``now_s``: a stream without a finite sample for longer than its timeout trips.

        ``delivering``: streams whose samples the caller knows to be still arriving, exempt for this check (on sim
        time, those with a finite sample within their timeout of wall time: a reader's backlog can be delivered
        after /clock's, each writer repairing its own losses, docs/safety.md "Watchdogs on sim time"); counted in
        ``stale_while_delivering``."""
        self._seen(now_s)
        if self.tripped is not None:
            return None
        stale = self._stale(now_s)
        judged = {s: a for s, a in stale.items() if s not in delivering}
        self.counters['stale_while_delivering'] += len(judged) < len(stale)
        stale = judged
        if not stale:
            return None
        stream, age = next(iter(stale.items()))
        return self._trip(f'{stream}_stale', now_s, {'age_s': age, 'timeout_s': self.timeout_s(stream)})

    def estop(self, now_s: float) -> Trip:
        """Trip at once (the e-stop service): the guards retract, then hold 0 V. Returns the latched trip."""
        self._seen(now_s)
        if self.tripped is not None and self.tripped.reason == 'estop':
            return self.tripped
        # An e-stop overrides an earlier, non-retracting trip: the drivers must see 'estop'.
        return self._trip('estop', now_s, {}, override=True)

    def reset(self, now_s: float) -> tuple[bool, str]:
        """Clear the latched trip unless a cause persists; returns (accepted, why)."""
        self._seen(now_s)
        if self.tripped is None:
            return True, 'not tripped'
        causes = self.persisting(now_s)
        if causes:
            self.counters['resets_refused'] += 1
            return False, f'reset refused ({self.tripped.reason} latched): ' + '; '.join(causes)
        cleared = self.tripped
        self.tripped = None
        self._nonfinite_since_reset = dict.fromkeys(STREAMS, 0)
        self.contact_m, self._x_since_s, self._f_span = None, now_s, (math.inf, -math.inf)
        self.counters['resets'] += 1
        return True, f'reset: {cleared.reason} cleared'

    def persisting(self, now_s: float) -> list[str]:
        """The trip causes that hold at ``now_s`` (what a reset would be refused for), as sentences."""
        p, out = self.p, []
        for stream, age in self._stale(now_s).items():
            out.append(f'{stream} stream stale ({age:.4g} s > {self.timeout_s(stream):g} s)')
        for stream in STREAMS:
            if not self._last_finite[stream]:
                out.append(f'the last {stream} sample was not finite')
        for stream, who in self.foreign_sources.items():
            out.append(f'the {stream} stream has a publisher other than its sensor: {who}')
        if self.force_n is not None:
            if self.force_n > p['force_limit_n']:
                out.append(f'force {self.force_n:.4g} N still above the limit {p["force_limit_n"]:g} N')
            elif self.force_n < p['force_min_n']:
                out.append(f'force {self.force_n:.4g} N still below {p["force_min_n"]:g} N (tare the sensor)')
        if self.position_m is not None:
            if self.position_m > p['position_max_m']:
                out.append(f'position {self.position_m:.6g} m still beyond position_max_m {p["position_max_m"]:g} m')
            elif self.position_m < p['position_min_m']:
                out.append(f'position {self.position_m:.6g} m still below position_min_m {p["position_min_m"]:g} m')
        if self.velocity_m_per_s is not None and abs(self.velocity_m_per_s) > p['velocity_limit_m_per_s']:
            out.append(f'velocity {self.velocity_m_per_s:.4g} m/s still over {p["velocity_limit_m_per_s"]:g} m/s')
        return out

    # -- internals ---------------------------------------------------------------------------------
    def _seen(self, now_s: float) -> None:
        if self._start_s is None:
            self._start_s = now_s

    def _fresh(self, stream: str, now_s: float) -> None:
        last = self._last_s[stream]
        if last is not None and now_s - last > self.max_gap_s[stream]:
            self.max_gap_s[stream] = now_s - last
        self._last_s[stream] = now_s
        self._last_finite[stream] = True
        self.fresh_samples[stream] += 1

    def timeout_s(self, stream: str) -> float:
        """The watchdog timeout of ``stream`` ('force', 'position' or 'command') [s]."""
        key = {'force': 'force_timeout_s', 'position': 'position_timeout_s', 'command': 'command_trip_timeout_s'}
        return self.p[key[stream]]

    def _stale(self, now_s: float) -> dict[str, float]:
        out = {}
        for stream in STREAMS:
            last = self._last_s[stream]
            if last is None:
                if self.p['arm_on_first_sample'] or self._start_s is None:
                    continue             # not armed: no finite sample of this stream yet
                last = self._start_s
            age = now_s - last
            if age > self.timeout_s(stream) + TIME_EPS_S:
                out[stream] = age
        return out

    def _nonfinite(self, stream: str, now_s: float, values: dict[str, float]) -> Trip | None:
        self.counters[f'nonfinite_{stream}'] += 1
        self._last_finite[stream] = False
        self._nonfinite_since_reset[stream] += 1
        n = self._nonfinite_since_reset[stream]
        if n > self.p['nonfinite_limit']:
            return self._trip(f'nonfinite_{stream}', now_s, {**values, 'count': float(n),
                                                             'limit': float(self.p['nonfinite_limit'])})
        return None

    def _trip(self, reason: str, now_s: float, values: dict[str, float], override: bool = False) -> Trip | None:
        if self.tripped is not None and not override:
            return None
        self.tripped = Trip(reason, float(now_s), {k: float(v) for k, v in values.items()})
        self.counters['trips'] += 1
        return self.tripped


def parameter_table() -> str:
    """The parameter table of docs/safety.md, generated from the schemas (``python -m ear_force_safety.core``)."""
    lines = ['| parameter | default | unit | allowed | what |', '|---|---|---|---|---|']
    for spec in (*SAFETY_SCHEMA.specs, *NODE_SCHEMA.specs):
        flag = isinstance(spec.default, bool)
        default = str(spec.default).lower() if flag else f'{spec.default:g}'
        allowed = 'true, false' if flag else spec.range_text()
        what = spec.description.removeprefix(_S)
        lines.append(f'| `{spec.name}` | {default} | {spec.unit} | {allowed} | {what} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(parameter_table(), end='')
