"""One commander, and a guard that re-arms only from where it should: the actuator side's pure core.

No rclpy here. membrane_sim and usm_driver run the same two objects in front of
their :class:`ear_force_safety.guard.CommandGuard` (issue 13):

* :class:`CommandGate` decides for every ``stage/command`` message whether it
  is applied. The topic must have exactly one publisher, the commander node
  (``commander``, default :data:`ear_force_common.interfaces.COMMANDER_NODE`,
  in the actuator's own namespace); any other publisher is a trip
  (``foreign_commander``, 0 V). Per message: ``name == ['voltage_v']`` and one
  position; a stamp no newer than the newest force sample the actuator knows
  and at most ``command_max_age_s`` older (lockstep: exactly the current
  sample); in real time, stamped at most ``sample_age_limit_s`` before now
  (the safety parameter the supervisor's ``sample_late`` trip uses: a command
  that answers an old sample comes from a graph that runs behind, and the
  force has moved since; the gate refuses it at the actuator itself, before
  the supervisor, which runs behind too, trips); and, where the executor passes it (:func:`sequence_numbers_available`),
  a publication sequence number that increases (a repeat or a step back means
  a second writer: trip ``command_sequence``). A rejected command is counted
  by reason and treated as no command: the guard's command watchdog gives 0 V.
* :class:`ArmState` decides when the actuator may pass commands. Until the
  supervisor's first latched ``safety/tripped: false`` and ``safety/status: OK``
  have been seen it holds 0 V (fail closed; ``require_supervisor: false`` for a
  bench without one). After any trip the guard is re-armed only when the latest
  ``safety/tripped`` is false and ``safety/status`` is OK, both from the one
  legitimate supervisor (exactly one publisher on each, node
  :data:`~ear_force_common.interfaces.SUPERVISOR_NODE`), the controller is
  disabled (latest ``force_controller/enabled`` false, from the commander), and
  the command topic has its one commander; with ``require_operator`` (the
  hardware) an operator re-arm (:meth:`ArmState.operator_rearm`) is needed on
  top. A second publisher on ``safety/tripped`` or ``safety/status`` is a trip
  (``foreign_supervisor``) and voids the values seen so far; a supervisor that
  vanishes, or is replaced by another writer, is a trip (``supervisor_lost``).

Graph checks are the caller's: it passes the publisher count of the topic on
every message (rclpy's ``count_publishers``, a few us) and a callable that lists
the publishers (``get_publishers_info_by_topic``, ~50 us), which the gate calls
only when the count changes or every ``graph_check_period_s``.

Times: ``now_s`` is any monotonic clock in seconds (the caller's wall clock for
the graph checks); stamps are integer nanoseconds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamSpec, Schema

GATE_SCHEMA = Schema('command_gate', (
    ParamSpec('commander', itf.COMMANDER_NODE, '-', 'command gate: the one node (in this node\'s namespace) allowed '
              'to publish stage/command; any other publisher trips (0 V)', live=False),
    ParamSpec('supervisor', itf.SUPERVISOR_NODE, '-', 'command gate: the one node allowed to publish safety/tripped '
              'and safety/status; any other publisher trips, and only its cleared state re-arms', live=False),
    ParamSpec('require_supervisor', True, '-', 'command gate: hold 0 V until the supervisor\'s latched '
              'safety/tripped false and safety/status OK have been seen; false only for a bench without one',
              live=False),
    ParamSpec('require_operator', False, '-', 'command gate: after a trip, stay at 0 V once the re-arm conditions '
              'hold until an operator re-arm (true on the hardware)', live=False),
    ParamSpec('command_max_age_s', 0.005, 's', 'command gate, real time: a command stamped more than this before the '
              'newest force sample is stale and not applied (lockstep: the current sample exactly)', lo=0.0, hi=1.0,
              live=False),
    ParamSpec('graph_check_period_s', 0.1, 's', 'command gate: list the publishers of the guarded topics (node '
              'names) at least this often, and whenever their count changes', lo=0.001, hi=10.0, live=False),
))
"""The gate's parameters, declared by membrane_sim and usm_driver at top level (read-only)."""

HOLD_REASON = 'no_supervisor'
"""The reason a driver trips its guard with while the arm state waits for the supervisor (not a trip of its own)."""

TRIP_REASONS = ('foreign_commander', 'command_sequence', 'foreign_supervisor', 'supervisor_lost')
"""Trips the gate and the arm state cause (none retracts: the guard holds 0 V)."""

REJECT_REASONS = ('unverified', 'foreign', 'channel', 'shape', 'sequence', 'no_force_sample', 'future', 'stale',
                  'late')
"""Why a command was not applied (counted per reason): publisher not yet known by name, a foreign publisher on the
topic, wrong channel name, not exactly one position, a sequence number that did not increase, no force sample yet,
stamped after the newest force sample, stamped too long before it, stamped too long before now (real time)."""

UNKNOWN_NAMES = frozenset({'', '_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_'})
"""What the ROS graph reports for a writer whose node it does not know yet."""


class Endpoint(Protocol):
    """A publisher as the graph lists it (rclpy's TopicEndpointInfo has these attributes)."""

    node_name: str
    node_namespace: str


class Publishers(Protocol):
    """The publishers of one topic (``ear_force_ros.wiring.TopicPublishers``): a cheap count, the list on demand."""

    def count(self) -> int: ...

    def info(self) -> Sequence[Endpoint]: ...


def fqn(namespace: str, name: str) -> str:
    """A node's fully qualified name: ('/', 'force_controller') -> '/force_controller'."""
    return namespace.rstrip('/') + '/' + name


@dataclass(frozen=True)
class Verdict:
    """What to do with one command: apply it (``voltage_v``), or not (``reason``); ``trip``: trip the guard now."""

    applied: bool
    voltage_v: float = 0.0
    reason: str = ''
    trip: str | None = None


class PublisherWatch:
    """Who publishes one topic: exactly one publisher, the expected node, or a finding.

    ``state`` is 'none' (no publisher), 'unknown' (one, its node not known by name yet), 'ok' or 'foreign'.

    Args:
        node: the expected node's name, or the names of which one may publish it (a sensor stream: the sim or
            the driver); namespace: its namespace.
        period_s: list the publishers at least this often (and whenever their count changes).
    """

    def __init__(self, node: str | Sequence[str], namespace: str = '/', period_s: float = 0.1) -> None:
        nodes = (node,) if isinstance(node, str) else tuple(node)
        self.allowed = frozenset(fqn(namespace, n) for n in nodes)
        self.expected = ' or '.join(fqn(namespace, n) for n in nodes)
        self.period_s = period_s
        self.state = 'none'
        self.count = 0
        self.seen = False
        """The expected publisher has been there at some point."""
        self.gid: bytes | None = None
        self.foreign: set[str] = set()
        """Every foreign publisher seen (fully qualified node names)."""
        self.changes = 0
        """How often the expected publisher was seen replaced by another writer (a new gid)."""
        self._checked_s: float | None = None

    def due(self, count: int, now_s: float) -> bool:
        """Whether the publisher list must be read now."""
        return (count != self.count or self._checked_s is None or now_s - self._checked_s >= self.period_s
                or self.state in ('unknown', 'foreign'))

    def update(self, endpoints: Sequence[Endpoint], now_s: float) -> tuple[str, bool]:
        """Classify ``endpoints``; returns (state, replaced), replaced: the one expected writer is a new one."""
        self._checked_s = now_s
        self.count = len(endpoints)
        names = [fqn(e.node_namespace, e.node_name) for e in endpoints]
        replaced = False
        if not endpoints:
            self.state = 'none'
            self.gid = None                       # whoever comes next is a new writer, not a replacement
        elif any(e.node_name in UNKNOWN_NAMES or e.node_namespace in UNKNOWN_NAMES for e in endpoints) \
                and len(endpoints) == 1:
            self.state = 'unknown'
        elif len(endpoints) > 1 or names[0] not in self.allowed:
            self.state = 'foreign'
            others = [n for n in names if n not in self.allowed]
            self.foreign.update(others or [f'{" + ".join(sorted(set(names)))} (x{len(names)})'])
        else:
            self.state = 'ok'
            gid = bytes(getattr(endpoints[0], 'endpoint_gid', b'') or b'')
            if self.gid is not None and gid and gid != self.gid:
                replaced = True
                self.changes += 1
            self.gid = gid or self.gid
            self.seen = True
        return self.state, replaced

    def refresh(self, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float) -> tuple[str, bool]:
        """Read the publisher list through ``lookup`` if :meth:`due`; returns (state, replaced)."""
        if self.due(count, now_s):
            return self.update(lookup(), now_s)
        return self.state, False


def late_limit_ns(sample_age_limit_s: float, wall_clock_stamps: bool) -> int:
    """The gate's ``max_late_ns`` for the safety layer's ``sample_age_limit_s``: checked only where the stamps are
    the wall clock's (real time); 0, off, in lockstep and on sim time, where they are the /clock's."""
    return int(round(sample_age_limit_s * 1e9)) if wall_clock_stamps else 0


class CommandGate:
    """The per-message checks on stage/command (see the module doc).

    Args:
        commander: the commander node's name; namespace: the actuator's (and the commander's) namespace.
        max_age_ns: how much older than the newest force sample a command may be stamped (0: the same sample).
        period_s: the publisher list's refresh period.
        max_late_ns: how long before now a command may be stamped (0: not checked; lockstep and sim time).
        clock_owner: lockstep: the node that owns ``/clock`` (the sim itself, in ``namespace``); a second
            writer there moves every node's sim time under the loop (the watchdogs, the desired force, the
            stamps the commands are matched by): a trip (``foreign_clock``, :meth:`poll_clock`), and no
            re-arm while it is there. None: not watched (real time, the hardware: no /clock).
    """

    def __init__(self, commander: str = itf.COMMANDER_NODE, namespace: str = '/', max_age_ns: int = 5_000_000,
                 period_s: float = 0.1, max_late_ns: int = 0, clock_owner: str | None = None) -> None:
        self.watch = PublisherWatch(commander, namespace, period_s)
        self.clock_watch = PublisherWatch(clock_owner, namespace, period_s) if clock_owner else None
        self.max_age_ns = int(max_age_ns)
        self.max_late_ns = int(max_late_ns)
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        self.applied = 0
        self.trips: dict[str, int] = {'foreign_commander': 0, 'command_sequence': 0, 'foreign_clock': 0}
        self._last_seq: int | None = None
        self._now_s: float | None = None
        self._anomaly_s: float | None = None

    @property
    def clear(self) -> bool:
        """The command topic has its one commander and nobody else, and no second writer's message came for
        ``period_s`` (a departed writer's queued messages still arrive: no re-arm while they do). A re-arm
        condition."""
        if self.watch.state != 'ok' or (self.clock_watch is not None and self.clock_watch.state == 'foreign'):
            return False
        return self._anomaly_s is None or self._now_s is None or self._now_s - self._anomaly_s >= self.watch.period_s

    def admit(self, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float, names: Sequence[str],
              positions: Sequence[float], stamp_ns: int, newest_ns: int | None, seq: int | None = None,
              now_ns: int | None = None) -> Verdict:
        """Decide one command.

        Args:
            count: the topic's publisher count now; lookup: lists its publishers (called only when needed).
            now_s: monotonic time [s] for the refresh period.
            names, positions: the JointState's ``name`` and ``position``.
            stamp_ns: its stamp; newest_ns: the newest force sample's stamp the actuator knows (None: none yet).
            seq: the message's publication sequence number (None or 0: not available).
            now_ns: now on the stamps' clock (the ROS system clock in real time); None: not checked.
        """
        self._now_s = now_s
        was = self.watch.state
        state, replaced = self.watch.refresh(count, lookup, now_s)
        if replaced:
            self._last_seq = None                 # the commander restarted: its numbers start again
        if state == 'foreign':
            self._anomaly_s = now_s
            return self._reject('foreign', 'foreign_commander' if was != 'foreign' else None)
        if state != 'ok':
            return self._reject('unverified')
        if len(names) != 1 or names[0] != itf.COMMAND_CHANNEL:
            return self._reject('channel' if len(names) == 1 else 'shape')
        if len(positions) != 1:
            return self._reject('shape')
        if newest_ns is None:
            return self._reject('no_force_sample')
        if stamp_ns > newest_ns:
            return self._reject('future')
        if newest_ns - stamp_ns > self.max_age_ns:
            return self._reject('stale')
        if self.max_late_ns and now_ns is not None and now_ns - stamp_ns > self.max_late_ns:
            return self._reject('late')
        # Only a command that would be applied takes part: a departed writer's queued (stale) messages are
        # refused above without a trip; two live writers interleave their numbers here.
        if seq:
            if self._last_seq is not None and seq <= self._last_seq:
                self._last_seq = seq
                self._anomaly_s = now_s
                return self._reject('sequence', 'command_sequence')
            self._last_seq = seq
        self.applied += 1
        return Verdict(True, float(positions[0]))

    def poll(self, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float) -> str | None:
        """The periodic graph check without a message: a foreign publisher that does not publish trips too."""
        self._now_s = now_s
        was = self.watch.state
        state, replaced = self.watch.refresh(count, lookup, now_s)
        if replaced:
            self._last_seq = None
        if state == 'foreign':
            self._anomaly_s = now_s
            if was != 'foreign':
                self.trips['foreign_commander'] += 1
                return 'foreign_commander'
        return None

    def poll_clock(self, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float) -> str | None:
        """The periodic check of ``/clock`` (lockstep): 'foreign_clock' when a writer other than its owner
        appears (once per appearance), else None; nothing without a ``clock_owner``."""
        if self.clock_watch is None:
            return None
        was = self.clock_watch.state
        state, _ = self.clock_watch.refresh(count, lookup, now_s)
        if state == 'foreign':
            self._anomaly_s = now_s               # no re-arm until it has been gone for a period
            if was != 'foreign':
                self.trips['foreign_clock'] += 1
                return 'foreign_clock'
        return None

    def counters(self) -> dict[str, Any]:
        """For /diagnostics: rejected commands by reason, applied, trips, the foreign publishers seen."""
        out: dict[str, Any] = {f'rejected_{k}': v for k, v in self.rejected.items()}
        out.update(commands_applied=self.applied, commander=self.watch.state,
                   foreign_commanders=', '.join(sorted(self.watch.foreign)) or 'none',
                   **{f'trips_{k}': v for k, v in self.trips.items()})
        if self.clock_watch is not None:
            out.update(clock=self.clock_watch.state,
                       foreign_clock_writers=', '.join(sorted(self.clock_watch.foreign)) or 'none')
        return out

    def _reject(self, reason: str, trip: str | None = None) -> Verdict:
        self.rejected[reason] += 1
        if trip is not None:
            self.trips[trip] += 1
        return Verdict(False, 0.0, reason, trip)


@dataclass(frozen=True)
class Decision:
    """What the actuator does after an input to :class:`ArmState`: trip the guard (reason), re-arm it, or nothing."""

    trip: str | None = None
    rearm: bool = False


NOTHING = Decision()


def sequence_numbers_available(executor_kind: str | None = None) -> bool:
    """Whether a node may take its messages with their message info (the publication sequence number).

    rclpy 7.1.6's EventsExecutor fails on a subscription callback that takes ``(msg, info)``
    (``SystemError: null argument to internal routine``, measured here); the SingleThreadedExecutor
    passes the info. ``executor_kind`` defaults to ``$EAR_FORCE_EXECUTOR`` (what
    ``ear_force_ros.wiring.run_nodes`` spins with, ``events`` if unset). Without the numbers the
    command path still has the publisher count on every message and the node names.
    """
    import os

    return (executor_kind or os.environ.get('EAR_FORCE_EXECUTOR', 'events')) == 'single'

ARM_STATES = ('waiting', 'armed', 'tripped', 'operator')
"""waiting: the supervisor's cleared state not seen yet (0 V); armed; tripped: held until the re-arm conditions
hold; operator: they hold, waiting for the operator's re-arm (require_operator)."""


class ArmState:
    """When the guard passes commands, and who may clear a trip (see the module doc).

    Feed it every safety/tripped, safety/status and force_controller/enabled message, the periodic
    graph check (:meth:`poll`), and every trip of the guard (:meth:`note_trip`); apply each
    :class:`Decision` it returns to the guard (``trip``: ``CommandGuard.trip``; ``rearm``: ``reset``).

    Args:
        supervisor, commander: the legitimate nodes' names; namespace: theirs (the actuator's).
        require_supervisor: hold 0 V until the supervisor's cleared state was seen (else armed at once).
        require_operator: after a trip, an operator re-arm is needed once the conditions hold.
        period_s: the publisher lists' refresh period.
    """

    def __init__(self, supervisor: str = itf.SUPERVISOR_NODE, commander: str = itf.COMMANDER_NODE,
                 namespace: str = '/', require_supervisor: bool = True, require_operator: bool = False,
                 period_s: float = 0.1) -> None:
        self.require_supervisor = require_supervisor
        self.require_operator = require_operator
        self.watch = {itf.SAFETY_TRIPPED.name: PublisherWatch(supervisor, namespace, period_s),
                      itf.SAFETY_STATUS.name: PublisherWatch(supervisor, namespace, period_s),
                      itf.CONTROLLER_ENABLED.name: PublisherWatch(commander, namespace, period_s)}
        self.state = 'waiting' if require_supervisor else 'armed'
        self.tripped: bool | None = None
        """The latest safety/tripped from the supervisor (None: none since it appeared, or voided)."""
        self.status_ok: bool | None = None
        """The latest safety/status from the supervisor was level OK."""
        self.controller_enabled: bool | None = None
        self.reason: str | None = None
        """Why the guard is held (the first trip since the last re-arm), None while armed."""
        self.counters: dict[str, int] = {'trips': 0, 'rearms': 0, 'operator_rearms': 0, 'operator_refused': 0,
                                         'supervisor_lost': 0, 'foreign_supervisor': 0, 'voided_values': 0}

    # -- inputs --------------------------------------------------------------------------------
    def on_tripped(self, value: bool, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float,
                   command_path_clear: bool = True) -> Decision:
        """A safety/tripped message. True trips at once ('external', whoever sent it: fail safe)."""
        finding = self._topology(itf.SAFETY_TRIPPED.name, count, lookup, now_s, force=True)
        if self._storable(itf.SAFETY_TRIPPED.name, finding):
            self.tripped = bool(value)            # the one writer's (named at the next check if not yet)
        if finding is not None:
            return self._trip(finding)
        if value:
            return self._trip('external')
        return self.evaluate(command_path_clear)

    def on_status(self, ok: bool, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float,
                  command_path_clear: bool = True) -> Decision:
        """A safety/status message (``ok``: level OK)."""
        finding = self._topology(itf.SAFETY_STATUS.name, count, lookup, now_s, force=True)
        if self._storable(itf.SAFETY_STATUS.name, finding):
            self.status_ok = bool(ok)
        if finding is not None:
            return self._trip(finding)
        return self.evaluate(command_path_clear)

    def on_enabled(self, value: bool, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float,
                   command_path_clear: bool = True) -> Decision:
        """A force_controller/enabled message; only the commander's counts (else: unknown)."""
        self.watch[itf.CONTROLLER_ENABLED.name].update(lookup(), now_s)
        self.controller_enabled = bool(value) if self._storable(itf.CONTROLLER_ENABLED.name, None) else None
        return self.evaluate(command_path_clear)

    def poll(self, counts: dict[str, int], lookups: dict[str, Callable[[], Sequence[Endpoint]]], now_s: float,
             command_path_clear: bool = True) -> Decision:
        """The periodic graph check of safety/tripped, safety/status and force_controller/enabled."""
        findings = [self._topology(topic, counts[topic], lookups[topic], now_s, count_it=False)
                    for topic in (itf.SAFETY_TRIPPED.name, itf.SAFETY_STATUS.name)]
        finding = next((f for f in findings if f is not None), None)
        if finding is not None:
            self.counters[finding] += 1           # one event, whichever topic showed it
            return self._trip(finding)
        watch = self.watch[itf.CONTROLLER_ENABLED.name]
        state, replaced = watch.refresh(counts[itf.CONTROLLER_ENABLED.name], lookups[itf.CONTROLLER_ENABLED.name],
                                        now_s)
        if state in ('foreign', 'none') or replaced:
            self.controller_enabled = None
        return self.evaluate(command_path_clear)

    def note_trip(self, reason: str) -> Decision:
        """A trip the caller found (the gate's, a retracting reason on safety/status): it needs a re-arm."""
        return self._trip(reason)

    def sync(self, guard_reason: str | None) -> None:
        """The guard's own trip state (``CommandGuard.tripped.reason`` or None): a trip it found itself (force
        limit, non-finite inputs) needs a re-arm too, also one from before the first arming."""
        if guard_reason is not None and guard_reason != HOLD_REASON and self.state in ('armed', 'waiting'):
            self._trip(guard_reason)

    def operator_rearm(self, command_path_clear: bool = True) -> tuple[Decision, str]:
        """The operator's re-arm (require_operator): accepted only while the conditions hold after a trip."""
        if self.state == 'armed':
            return NOTHING, 'armed already'
        blockers = self.blockers(command_path_clear)
        if self.state == 'waiting' or blockers:
            self.counters['operator_refused'] += 1
            why = '; '.join(blockers) if blockers else "the supervisor's cleared state has not been seen yet"
            return NOTHING, f're-arm refused ({self.reason or "not armed"}): {why}'
        self.counters['operator_rearms'] += 1
        reason = self.reason
        return self._rearm(), f're-armed by the operator after {reason}'

    # -- state ---------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """Commands may pass (the guard is not held by this state)."""
        return self.state == 'armed'

    def blockers(self, command_path_clear: bool = True) -> list[str]:
        """What keeps a tripped guard from re-arming now, as sentences (empty: it may re-arm)."""
        out = []
        sup_ok = all(self.watch[t].state == 'ok' for t in (itf.SAFETY_TRIPPED.name, itf.SAFETY_STATUS.name))
        tripped_w, status_w = self.watch[itf.SAFETY_TRIPPED.name], self.watch[itf.SAFETY_STATUS.name]
        if not sup_ok and not (not self.require_supervisor and not self._supervisor_seen()):
            out.append('safety/tripped and safety/status need exactly one publisher, the supervisor '
                       f'({tripped_w.expected}); now: tripped {tripped_w.state}, status {status_w.state}')
        elif sup_ok:
            if self.tripped is not False:
                out.append('safety/tripped is not false' + (' (not seen from the supervisor)'
                                                            if self.tripped is None else ''))
            if self.status_ok is not True:
                out.append('safety/status is not OK' + (' (not seen from the supervisor)'
                                                        if self.status_ok is None else ''))
        if self.controller_enabled is not False:
            out.append('the controller is not disabled' + (' (force_controller/enabled not seen from '
                                                          f'{self.watch[itf.CONTROLLER_ENABLED.name].expected})'
                                                          if self.controller_enabled is None else ''))
        if not command_path_clear:
            out.append('stage/command has a publisher other than the commander, or none (or, in lockstep, '
                       '/clock one other than the sim)')
        return out

    def evaluate(self, command_path_clear: bool = True) -> Decision:
        """Arm or re-arm if the conditions hold now (called after every input)."""
        if self.state == 'waiting':
            if self._cleared():
                self.state = 'armed'
                return Decision(rearm=True)
            return NOTHING
        if self.state in ('tripped', 'operator'):
            if self.blockers(command_path_clear):
                self.state = 'tripped'
                return NOTHING
            if self.require_operator:
                self.state = 'operator'
                return NOTHING
            return self._rearm()
        return NOTHING

    def describe(self) -> str:
        """One line for the diagnostics: the state, and why it is held."""
        if self.state == 'armed':
            return 'armed'
        if self.state == 'waiting':
            return "waiting for the supervisor's cleared state (0 V)"
        if self.state == 'operator':
            return f'held after {self.reason}: waiting for the operator re-arm (0 V)'
        return f'held after {self.reason} (0 V)'

    def values(self) -> dict[str, Any]:
        """For /diagnostics."""
        foreign = set().union(*(w.foreign for w in self.watch.values()))
        return {'arm_state': self.state, 'arm_reason': self.reason or '', 'require_operator': self.require_operator,
                'foreign_safety_publishers': ', '.join(sorted(foreign)) or 'none',
                **{f'arm_{k}': v for k, v in self.counters.items()}}

    # -- internals -----------------------------------------------------------------------------
    def _storable(self, topic: str, finding: str | None) -> bool:
        """Whether a message on ``topic`` may count: not while a foreign writer is listed, nor from a writer that
        just vanished. A latched message can arrive before the graph lists (or names) its writer: it is kept,
        and counts only once the next listing shows the expected node alone."""
        state = self.watch[topic].state
        return state in ('ok', 'unknown') or (state == 'none' and finding is None)

    def _supervisor_seen(self) -> bool:
        return any(self.watch[t].seen for t in (itf.SAFETY_TRIPPED.name, itf.SAFETY_STATUS.name))

    def _cleared(self) -> bool:
        sup_ok = all(self.watch[t].state == 'ok' for t in (itf.SAFETY_TRIPPED.name, itf.SAFETY_STATUS.name))
        return sup_ok and self.tripped is False and self.status_ok is True

    def _topology(self, topic: str, count: int, lookup: Callable[[], Sequence[Endpoint]], now_s: float,
                  force: bool = False, count_it: bool = True) -> str | None:
        """Refresh one supervisor topic's publishers; returns a trip reason on a finding (counted if count_it)."""
        watch = self.watch[topic]
        was, seen = watch.state, watch.seen
        if force or watch.due(count, now_s):
            state, replaced = watch.update(lookup(), now_s)
        else:
            state, replaced = watch.state, False
        if state == 'foreign':
            self._void()
            if was != 'foreign':
                self.counters['foreign_supervisor'] += count_it
                return 'foreign_supervisor'
            return None
        if replaced or (state == 'none' and seen and was != 'none'):
            self._void()
            self.counters['supervisor_lost'] += count_it
            return 'supervisor_lost'
        return None

    def _void(self) -> None:
        """Values seen so far may be a foreign writer's: only the supervisor's next messages count."""
        if self.tripped is not None or self.status_ok is not None:
            self.counters['voided_values'] += 1
        self.tripped = self.status_ok = None

    def _trip(self, reason: str) -> Decision:
        if self.state in ('armed', 'waiting', 'operator'):
            self.counters['trips'] += 1
            if self.state != 'operator' or self.reason is None:
                self.reason = reason
            self.state = 'tripped'
        return Decision(trip=reason)

    def _rearm(self) -> Decision:
        self.state = 'armed'
        self.reason = None
        self.counters['rearms'] += 1
        return Decision(rearm=True)


ACTUATOR_TOPICS = (itf.COMMAND.name, itf.SAFETY_TRIPPED.name, itf.SAFETY_STATUS.name, itf.CONTROLLER_ENABLED.name)
"""The topics whose publishers the actuator side watches (the command, and the three the re-arm rests on)."""


def poll_graph(gate: CommandGate, arm: ArmState, publishers: dict[str, Publishers], now_s: float) -> list[Decision]:
    """The actuator side's periodic graph check (membrane_sim and usm_driver, every 20 ms): a foreign commander
    trips (the gate), a foreign /clock writer too where ``publishers`` has /clock (lockstep, the gate's
    ``clock_owner``), a foreign or vanished supervisor or a foreign enable writer (the arm state).
    ``publishers``: a :class:`Publishers` per topic of :data:`ACTUATOR_TOPICS`. Returns the decisions in order."""
    command = publishers[itf.COMMAND.name]
    decisions = []
    trip = gate.poll(command.count(), command.info, now_s)
    if trip is not None:
        decisions.append(arm.note_trip(trip))
    clock = publishers.get(itf.CLOCK_TOPIC.name)
    if clock is not None:
        trip = gate.poll_clock(clock.count(), clock.info, now_s)
        if trip is not None:
            decisions.append(arm.note_trip(trip))
    safety = ACTUATOR_TOPICS[1:]
    decisions.append(arm.poll({t: publishers[t].count() for t in safety}, {t: publishers[t].info for t in safety},
                              now_s, gate.clear))
    return decisions
