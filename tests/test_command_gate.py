"""One commander, and a guard that re-arms only from where it should (issue 13): the pure core, then membrane_sim.

The core (:mod:`ear_force_safety.command_gate`) on every rule with a fake graph; then membrane_sim in real
time in-process over DDS (a private Context), against stand-ins for the controller and the supervisor and
an attacker on the same domain: a foreign publisher on stage/command trips and holds 0 V (the force never
rises), a wrong channel and an empty JointState are not applied, a foreign ``Bool(false)`` on
safety/tripped re-arms nothing and trips, and re-arming needs tripped false, status OK and the controller
disabled.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from graph_util import WALL_CLOCK

from ear_force_common import interfaces as itf
from ear_force_safety.command_gate import (
    GATE_SCHEMA,
    HOLD_REASON,
    ArmState,
    CommandGate,
    PublisherWatch,
    poll_graph,
)

TRIPPED, STATUS, ENABLED = itf.SAFETY_TRIPPED.name, itf.SAFETY_STATUS.name, itf.CONTROLLER_ENABLED.name
V = [itf.COMMAND_CHANNEL]


@dataclass
class Ep:
    """A publisher as rclpy's TopicEndpointInfo lists it."""

    node_name: str
    node_namespace: str = '/'
    endpoint_gid: bytes = b'\x01'


class Graph:
    """A fake ROS graph: the publishers of each topic, and how often they were listed."""

    def __init__(self) -> None:
        self.pubs: dict[str, list[Ep]] = {}
        self.lookups = 0

    def count(self, topic: str) -> int:
        return len(self.pubs.get(topic, []))

    def lookup(self, topic: str) -> Callable[[], list[Ep]]:
        def f() -> list[Ep]:
            self.lookups += 1
            return list(self.pubs.get(topic, []))
        return f


# -- the command gate -----------------------------------------------------------------------------------

def _admit(gate: CommandGate, graph: Graph, now_s: float = 0.0, names=V, positions=(1.0,), stamp_ns: int = 10_000_000,
           newest_ns: int | None = 10_000_000, seq: int | None = None):
    topic = itf.COMMAND.name
    return gate.admit(graph.count(topic), graph.lookup(topic), now_s, names, positions, stamp_ns, newest_ns, seq)


def test_the_gate_applies_the_commanders_command_and_lists_the_graph_only_when_needed() -> None:
    graph, gate = Graph(), CommandGate(period_s=0.1)
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    v = _admit(gate, graph, positions=(1.25,))
    assert v.applied and v.voltage_v == 1.25 and v.trip is None and gate.clear
    for k in range(1, 50):                                      # 49 ms: the count is unchanged, no listing
        assert _admit(gate, graph, now_s=k * 1e-3).applied
    assert graph.lookups == 1
    assert _admit(gate, graph, now_s=0.1).applied and graph.lookups == 2     # the period elapsed
    assert gate.applied == 51 and sum(gate.rejected.values()) == 0


@pytest.mark.parametrize('pubs', [[Ep('force_controller'), Ep('intruder')],
                                  [Ep('force_controller'), Ep('force_controller', endpoint_gid=b'\x02')],
                                  [Ep('intruder')], [Ep('force_controller', '/attacker')]],
                         ids=['second_node', 'same_name_twice', 'other_node', 'other_namespace'])
def test_any_other_publisher_on_the_command_topic_trips_once_and_blocks(pubs: list[Ep]) -> None:
    graph, gate = Graph(), CommandGate()
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    assert _admit(gate, graph).applied
    graph.pubs[itf.COMMAND.name] = pubs
    # A second publisher changes the count: found on the next message. One writer swapped for another
    # between two listings keeps the count: found at the next listing (graph_check_period_s; the node's
    # 20 ms poll also sees the count drop to 0 in between), or at once by its sequence numbers.
    now_s = 0.001 if len(pubs) > 1 else 0.1
    v = _admit(gate, graph, now_s=now_s)
    assert not v.applied and v.trip == 'foreign_commander' and v.reason == 'foreign'
    v = _admit(gate, graph, now_s=now_s + 0.001)
    assert not v.applied and v.trip is None and not gate.clear      # still refused; the trip is latched
    assert gate.rejected['foreign'] == 2 and gate.trips['foreign_commander'] == 1
    assert gate.watch.foreign and gate.counters()['foreign_commanders'] != 'none'
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]         # the intruder left: commands pass again
    assert _admit(gate, graph, now_s=now_s + 0.002).applied and not gate.clear
    assert gate.poll(1, graph.lookup(itf.COMMAND.name), now_s + 0.2) is None and gate.clear   # clear for re-arming


def test_a_foreign_publisher_that_never_publishes_trips_at_the_periodic_check() -> None:
    graph, gate = Graph(), CommandGate()
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    assert gate.poll(1, graph.lookup(itf.COMMAND.name), 0.0) is None and gate.clear
    graph.pubs[itf.COMMAND.name].append(Ep('intruder'))
    assert gate.poll(2, graph.lookup(itf.COMMAND.name), 0.01) == 'foreign_commander'
    assert gate.poll(2, graph.lookup(itf.COMMAND.name), 0.2) is None          # once
    assert gate.watch.foreign == {'/intruder'}


def test_a_publisher_not_yet_named_is_unverified_not_a_trip() -> None:
    graph, gate = Graph(), CommandGate()
    graph.pubs[itf.COMMAND.name] = [Ep('_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_')]
    v = _admit(gate, graph)
    assert not v.applied and v.reason == 'unverified' and v.trip is None
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]      # discovery caught up: listed again at once
    assert _admit(gate, graph, now_s=0.001).applied and graph.lookups == 2
    graph.pubs[itf.COMMAND.name] = []
    assert _admit(gate, graph, now_s=0.002).reason == 'unverified'         # a message whose writer is gone


@pytest.mark.parametrize('names, positions, reason', [
    (['not_voltage'], (2.0,), 'channel'), ([], (), 'shape'), (V, (), 'shape'), (V, (1.0, 2.0), 'shape'),
    (V + ['voltage_v'], (1.0, 1.0), 'shape')], ids=['wrong_channel', 'empty', 'no_value', 'two_values', 'two_names'])
def test_a_malformed_command_is_rejected_counted_and_never_applied(names, positions, reason: str) -> None:
    graph, gate = Graph(), CommandGate()
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    v = _admit(gate, graph, names=names, positions=positions)
    assert (v.applied, v.reason, v.trip, v.voltage_v) == (False, reason, None, 0.0)
    assert gate.rejected[reason] == 1 and gate.counters()[f'rejected_{reason}'] == 1


def test_the_stamp_must_be_fresh_against_the_newest_force_sample() -> None:
    graph, gate = Graph(), CommandGate(max_age_ns=5_000_000)
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    newest = 100_000_000
    assert _admit(gate, graph, stamp_ns=newest, newest_ns=newest).applied
    assert _admit(gate, graph, stamp_ns=newest - 5_000_000, newest_ns=newest).applied       # 5 samples: still fresh
    assert _admit(gate, graph, stamp_ns=newest - 5_000_001, newest_ns=newest).reason == 'stale'
    assert _admit(gate, graph, stamp_ns=newest + 1, newest_ns=newest).reason == 'future'
    assert _admit(gate, graph, stamp_ns=0, newest_ns=None).reason == 'no_force_sample'
    lockstep = CommandGate(max_age_ns=0)                         # lockstep: the current sample exactly
    assert _admit(lockstep, graph, stamp_ns=newest, newest_ns=newest).applied
    assert _admit(lockstep, graph, stamp_ns=newest - 1_000_000, newest_ns=newest).reason == 'stale'


def test_in_real_time_a_command_answering_an_old_sample_is_refused_however_fresh_against_the_force() -> None:
    """A graph that runs behind: the command answers the newest force sample the actuator knows (fresh against it),
    but that sample is 60 ms old on the wall clock (docs/safety.md, "A late supervisor"): refused as 'late', so the
    guard's watchdog gives 0 V at the actuator before the supervisor, itself behind, trips sample_late."""
    graph = Graph()
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    gate = CommandGate(max_age_ns=5_000_000, max_late_ns=50_000_000)
    stamp = 1_000_000_000_000
    topic = itf.COMMAND.name
    def admit(g: CommandGate, now_ns: int | None):
        return g.admit(graph.count(topic), graph.lookup(topic), 0.0, V, (1.0,), stamp, stamp, None, now_ns)
    assert admit(gate, stamp + 50_000_000).applied                                 # at the limit: applied
    v = admit(gate, stamp + 60_000_000)
    assert not v.applied and v.reason == 'late' and v.trip is None and gate.rejected['late'] == 1
    assert gate.counters()['rejected_late'] == 1
    assert admit(gate, None).applied                                               # no clock given: not checked
    assert admit(CommandGate(max_late_ns=0), stamp + 10_000_000_000).applied      # 0: off (lockstep, sim time)


def test_a_sequence_number_that_does_not_increase_means_a_second_writer() -> None:
    graph, gate = Graph(), CommandGate()
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller', endpoint_gid=b'\x01')]
    assert _admit(gate, graph, seq=1).applied and _admit(gate, graph, seq=2).applied
    assert _admit(gate, graph, seq=4).applied                    # a gap (a lost sample) is no finding
    v = _admit(gate, graph, seq=1)                               # a short-lived writer's first message
    assert not v.applied and v.reason == 'sequence' and v.trip == 'command_sequence'
    assert _admit(gate, graph, seq=1).trip == 'command_sequence'                  # a repeat too
    assert not gate.clear                                        # no re-arm while a second writer's messages come
    assert _admit(gate, graph, seq=None).applied and _admit(gate, graph, seq=0).applied   # not available: skipped
    assert _admit(gate, graph, now_s=0.1, seq=2).applied and gate.clear      # quiet for graph_check_period_s
    graph.pubs[itf.COMMAND.name] = [Ep('force_controller', endpoint_gid=b'\x09')]  # the commander restarted
    assert _admit(gate, graph, now_s=1.0, seq=1).applied


# -- the arm state --------------------------------------------------------------------------------------

class Rig:
    """An ArmState fed from a fake graph with the supervisor, the controller and the commander in it."""

    def __init__(self, **kwargs) -> None:
        self.graph = Graph()
        self.graph.pubs = {TRIPPED: [Ep('safety_supervisor')], STATUS: [Ep('safety_supervisor')],
                           ENABLED: [Ep('force_controller')]}
        self.arm = ArmState(**kwargs)
        self.t = 0.0

    def _step(self) -> float:
        self.t += 0.001
        return self.t

    def tripped(self, value: bool, clear: bool = True):
        return self.arm.on_tripped(value, self.graph.count(TRIPPED), self.graph.lookup(TRIPPED), self._step(), clear)

    def status(self, ok: bool, clear: bool = True):
        return self.arm.on_status(ok, self.graph.count(STATUS), self.graph.lookup(STATUS), self._step(), clear)

    def enabled(self, value: bool, clear: bool = True):
        return self.arm.on_enabled(value, self.graph.count(ENABLED), self.graph.lookup(ENABLED), self._step(), clear)

    def poll(self, clear: bool = True):
        self.t += 0.2                                            # past the listing period
        topics = (TRIPPED, STATUS, ENABLED)
        return self.arm.poll({t: self.graph.count(t) for t in topics}, {t: self.graph.lookup(t) for t in topics},
                             self.t, clear)

    def up(self) -> None:
        """The supervisor's latched start state and an enabled controller: armed."""
        assert not self.arm.armed and self.arm.state == 'waiting'
        self.enabled(True)
        assert self.tripped(False).rearm is False and not self.arm.armed      # status not seen yet: still 0 V
        d = self.status(True)
        assert d.rearm and self.arm.armed


def test_nothing_passes_before_the_supervisors_cleared_state_and_a_bench_may_waive_it() -> None:
    rig = Rig()
    rig.up()
    bench = ArmState(require_supervisor=False)
    assert bench.armed


def test_rearm_needs_tripped_false_status_ok_and_the_controller_disabled_all_from_their_own_nodes() -> None:
    rig = Rig()
    rig.up()
    d = rig.tripped(True)
    assert d.trip == 'external' and rig.arm.state == 'tripped' and rig.arm.reason == 'external'
    rig.status(False)
    assert not rig.tripped(False).rearm                          # status still ERROR, controller enabled
    assert not rig.status(True).rearm                            # the controller is still enabled
    assert rig.arm.blockers() == ['the controller is not disabled']
    assert not rig.enabled(False, clear=False).rearm             # a foreign command publisher blocks it
    assert 'stage/command' in rig.arm.blockers(False)[0]
    rig.graph.pubs[ENABLED] = [Ep('intruder')]                   # only the commander's 'disabled' counts
    assert not rig.enabled(False).rearm and rig.arm.controller_enabled is None
    rig.graph.pubs[ENABLED] = [Ep('force_controller')]
    d = rig.enabled(False)
    assert d.rearm and rig.arm.armed and rig.arm.counters['rearms'] == 1


def test_a_foreign_false_on_safety_tripped_rearms_nothing_and_trips() -> None:
    rig = Rig()
    rig.up()
    rig.tripped(True)
    rig.status(False)
    rig.enabled(False)                                           # the controller disabled itself on the trip
    rig.graph.pubs[TRIPPED].append(Ep('intruder'))               # an attacker's Bool(false) beside the supervisor
    d = rig.tripped(False)
    assert d.trip == 'foreign_supervisor' and not d.rearm and not rig.arm.armed
    assert rig.arm.tripped is None and rig.arm.counters['foreign_supervisor'] == 1
    rig.graph.pubs[STATUS] = [Ep('intruder')]                    # it forges the status too, then leaves
    assert not rig.status(True).rearm and rig.arm.status_ok is None
    rig.graph.pubs = {TRIPPED: [Ep('safety_supervisor')], STATUS: [Ep('safety_supervisor')],
                      ENABLED: [Ep('force_controller')]}
    assert not rig.poll().rearm and not rig.arm.armed            # what it said was voided: nothing re-arms
    assert rig.arm.values()['foreign_safety_publishers'] == '/intruder'
    rig.tripped(False)                                           # the supervisor's own reset
    assert rig.status(True).rearm and rig.arm.armed


def test_a_latched_state_that_arrives_before_the_graph_lists_its_writer_counts_once_listed() -> None:
    rig = Rig()
    listed = rig.graph.pubs
    rig.graph.pubs = {}
    rig.enabled(True)
    rig.tripped(False)
    assert not rig.status(True).rearm and not rig.arm.armed       # not listed yet: kept, not trusted
    rig.graph.pubs = listed
    assert rig.poll().rearm and rig.arm.armed


def test_a_lone_foreign_false_with_no_supervisor_rearms_nothing() -> None:
    rig = Rig()
    rig.graph.pubs[TRIPPED] = [Ep('intruder')]
    rig.graph.pubs[STATUS] = [Ep('intruder')]
    assert rig.tripped(False).trip == 'foreign_supervisor'
    rig.status(True)
    assert not rig.arm.armed and rig.arm.state == 'tripped'


def test_a_vanished_or_replaced_supervisor_is_a_trip() -> None:
    rig = Rig()
    rig.up()
    rig.graph.pubs[TRIPPED] = []
    rig.graph.pubs[STATUS] = []
    d = rig.poll()
    assert d.trip == 'supervisor_lost' and not rig.arm.armed and rig.arm.counters['supervisor_lost'] == 1
    rig.graph.pubs[TRIPPED] = [Ep('safety_supervisor', endpoint_gid=b'\x07')]   # it comes back: a new writer
    rig.graph.pubs[STATUS] = [Ep('safety_supervisor', endpoint_gid=b'\x07')]
    rig.enabled(False)
    rig.tripped(False)
    assert rig.status(True).rearm and rig.arm.armed and rig.arm.counters['supervisor_lost'] == 1
    rig.graph.pubs[TRIPPED] = [Ep('safety_supervisor', endpoint_gid=b'\x08')]   # swapped between two checks
    assert rig.poll().trip == 'supervisor_lost' and not rig.arm.armed


class TopicView:
    """One topic of a :class:`Graph` as ``ear_force_ros.wiring.TopicPublishers`` shows it."""

    def __init__(self, graph: Graph, topic: str) -> None:
        self.count = lambda: graph.count(topic)
        self.info = graph.lookup(topic)


def test_the_periodic_graph_check_trips_on_a_silent_foreign_commander_and_a_vanished_supervisor() -> None:
    """poll_graph, the 20 ms check both actuator nodes run: no message needed for either finding."""
    rig = Rig()
    rig.up()
    rig.graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    gate = CommandGate()
    views = {t: TopicView(rig.graph, t) for t in (itf.COMMAND.name, TRIPPED, STATUS, ENABLED)}
    assert [d.trip for d in poll_graph(gate, rig.arm, views, 1.0)] == [None] and rig.arm.armed
    rig.graph.pubs[itf.COMMAND.name].append(Ep('intruder'))      # publishes nothing, only matches
    decisions = poll_graph(gate, rig.arm, views, 1.2)
    assert decisions[0].trip == 'foreign_commander' and not rig.arm.armed and rig.arm.reason == 'foreign_commander'
    rig.graph.pubs[itf.COMMAND.name].pop()
    rig.graph.pubs[TRIPPED] = rig.graph.pubs[STATUS] = []
    assert [d.trip for d in poll_graph(gate, rig.arm, views, 1.4)] == ['supervisor_lost']


def test_in_lockstep_a_second_clock_writer_trips_and_blocks_the_rearm_until_it_is_gone() -> None:
    """The gate's clock_owner (membrane_sim in lockstep): a foreign /clock writer trips foreign_clock once; the
    guard does not re-arm while it is there, nor for a period after; then the usual conditions re-arm it."""
    rig = Rig()
    rig.up()
    clock = itf.CLOCK_TOPIC.name
    rig.graph.pubs[itf.COMMAND.name] = [Ep('force_controller')]
    rig.graph.pubs[clock] = [Ep('membrane_sim')]
    gate = CommandGate(clock_owner='membrane_sim')
    views = {t: TopicView(rig.graph, t) for t in (itf.COMMAND.name, clock, TRIPPED, STATUS, ENABLED)}
    assert [d.trip for d in poll_graph(gate, rig.arm, views, 1.0)] == [None] and gate.clear
    rig.graph.pubs[clock].append(Ep('intruder'))
    assert [d.trip for d in poll_graph(gate, rig.arm, views, 1.2)] == ['foreign_clock', None]
    assert rig.arm.reason == 'foreign_clock' and not gate.clear and gate.trips['foreign_clock'] == 1
    assert gate.counters()['foreign_clock_writers'] == '/intruder'
    rig.enabled(False, clear=gate.clear)                         # the controller off, the supervisor clear
    assert not rig.arm.armed and 'clock' in ' '.join(rig.arm.blockers(gate.clear))
    assert [d.trip for d in poll_graph(gate, rig.arm, views, 1.4)][0] is None   # counted once
    rig.graph.pubs[clock].pop()
    poll_graph(gate, rig.arm, views, 1.45)
    assert not gate.clear                                        # gone, but not for a period yet
    decisions = poll_graph(gate, rig.arm, views, 1.6)
    assert gate.clear and decisions[-1].rearm and rig.arm.armed
    assert CommandGate().counters().get('clock') is None         # real time: /clock not watched


def test_on_the_hardware_an_operator_rearm_is_needed_after_the_conditions() -> None:
    rig = Rig(require_operator=True)
    rig.up()                                                     # the first arming needs no operator
    rig.tripped(True)
    rig.status(False)
    d, why = rig.arm.operator_rearm()
    assert not d.rearm and why.startswith('re-arm refused (external):') and 'safety/tripped is not false' in why
    rig.tripped(False)
    rig.status(True)
    assert not rig.enabled(False).rearm and rig.arm.state == 'operator' and not rig.arm.armed
    assert 'operator' in rig.arm.describe()
    d, why = rig.arm.operator_rearm()
    assert d.rearm and rig.arm.armed and why == 're-armed by the operator after external'
    assert rig.arm.operator_rearm()[1] == 'armed already'
    assert rig.arm.counters['operator_rearms'] == 1 and rig.arm.counters['operator_refused'] == 1


def test_a_trip_the_guard_found_itself_needs_a_rearm_also_before_the_first_arming() -> None:
    rig = Rig()
    rig.arm.sync('force_limit')                                  # the guard's own force limit, still waiting
    rig.enabled(True)
    rig.tripped(False)
    assert not rig.status(True).rearm and rig.arm.reason == 'force_limit'
    assert rig.enabled(False).rearm and rig.arm.armed
    rig.arm.sync(None)
    assert rig.arm.armed
    hold = Rig()
    hold.arm.sync(HOLD_REASON)                                   # the driver's own hold while waiting: no trip
    hold.up()


def test_publisher_watch_and_schema_defaults() -> None:
    w = PublisherWatch('safety_supervisor', '/lab')
    assert w.update([Ep('safety_supervisor', '/lab')], 0.0) == ('ok', False) and w.expected == '/lab/safety_supervisor'
    assert w.update([Ep('safety_supervisor', '/')], 1.0)[0] == 'foreign'
    defaults = GATE_SCHEMA.defaults()
    assert defaults['commander'] == itf.COMMANDER_NODE and defaults['supervisor'] == itf.SUPERVISOR_NODE
    assert defaults['require_supervisor'] is True and defaults['require_operator'] is False


# -- membrane_sim in real time, in-process over DDS ----------------------------------------------------

def _spin_until(executor, cond: Callable[[], bool], timeout_s: float, what: str,
                tick: Callable[[], None] | None = None) -> None:
    """Spin until ``cond()``; ``tick()`` runs every turn (an attacker's stream flows meanwhile)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        if tick is not None:
            tick()
        executor.spin_once(timeout_sec=0.002)


@WALL_CLOCK
@pytest.mark.ros
def test_membrane_sim_in_real_time_admits_one_commander_and_rearms_only_from_the_supervisor(monkeypatch) -> None:
    """One running sim: bad channel and empty commands, a foreign commander, a foreign Bool(false), the re-arm."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from graph_util import clean_stale_fastdds_shm, ros_env
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool

    from ear_force_ros.wiring import qos
    from membrane_sim.node import MembraneSimNode

    clean_stale_fastdds_shm()
    env = ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    monkeypatch.setenv('EAR_FORCE_EXECUTOR', 'single')      # this test spins a SingleThreadedExecutor: seq numbers on
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    sim = None
    try:
        sim = MembraneSimNode(context=ctx, parameter_overrides=[
            Parameter('mode', value='realtime'), Parameter('safety.command_timeout_s', value=0.05),
            Parameter('command_max_age_s', value=0.02)])        # one Python thread runs every node here
        ctl = rclpy.create_node(itf.COMMANDER_NODE, context=ctx)     # stand-ins with the legitimate names
        sup = rclpy.create_node(itf.SUPERVISOR_NODE, context=ctx)
        obs = rclpy.create_node('observer', context=ctx)
        for n in (sim, ctl, sup, obs):
            executor.add_node(n)
        forces: list[float] = []                                     # every force sample, as the controller saw it
        diags: list[DiagnosticStatus] = []
        obs.create_subscription(DiagnosticArray, itf.DIAGNOSTICS_TOPIC.name,
                                lambda m: diags.extend(s for s in m.status if 'membrane_sim' in s.name),
                                qos(itf.DIAGNOSTICS_TOPIC))
        # The controller stand-in answers every force sample with its stamp (0 V: the stage rests off the membrane).
        cmd = JointState(name=[itf.COMMAND_CHANNEL], position=[0.0])
        pub_cmd = ctl.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND))
        latest = {'stamp': None, 'malformed': False, 'mute': False, 'n': 0}

        def answer(m: WrenchStamped) -> None:
            forces.append(m.wrench.force.z)
            latest['stamp'] = m.header.stamp
            if latest['mute']:
                return
            msg = cmd
            if latest['malformed']:               # the commander's own bad commands: wrong channel at 2 V, empty
                latest['n'] += 1
                msg = JointState(name=['not_voltage'], position=[2.0]) if latest['n'] % 2 else JointState()
            msg.header.stamp = m.header.stamp
            pub_cmd.publish(msg)

        ctl.create_subscription(WrenchStamped, itf.WRENCH.name, answer, qos(itf.WRENCH))
        pub_enabled = ctl.create_publisher(Bool, itf.CONTROLLER_ENABLED.name, qos(itf.CONTROLLER_ENABLED))
        pub_tripped = sup.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        pub_status = sup.create_publisher(DiagnosticStatus, itf.SAFETY_STATUS.name, qos(itf.SAFETY_STATUS))

        def supervisor(tripped: bool) -> None:
            pub_tripped.publish(Bool(data=tripped))
            level = DiagnosticStatus.ERROR if tripped else DiagnosticStatus.OK
            pub_status.publish(DiagnosticStatus(level=level, name='safety', message='stand-in'))

        assert not sim.arm.armed
        cmd.position[0] = -1.0                                         # away from the membrane: safe to see
        _spin_until(executor, lambda: sim.gate.applied > 200, 20.0, 'commands reaching the plant gate')
        assert abs(sim.plant.measure()[0]) < 1e-6, 'moved before the supervisor was seen'   # held at 0 V
        cmd.position[0] = 0.0
        pub_enabled.publish(Bool(data=True))
        supervisor(False)
        _spin_until(executor, lambda: sim.arm.armed, 10.0, "the supervisor's cleared state")
        n = sim.guard.counters['commands']
        _spin_until(executor, lambda: sim.guard.counters['commands'] > n + 100, 10.0, 'applied commands')

        # The commander's own malformed commands: a wrong channel at 2 V and an empty JointState.
        latest['malformed'] = True
        bad0 = sim.gate.rejected['channel'] + sim.gate.rejected['shape']
        _spin_until(executor, lambda: sim.gate.rejected['channel'] + sim.gate.rejected['shape'] > bad0, 10.0,
                    'the first malformed command')       # every good one published before it is in (one writer)
        n, x0 = sim.guard.counters['commands'], sim.plant.measure()[0]
        _spin_until(executor, lambda: sim.gate.rejected['channel'] >= 50 and sim.gate.rejected['shape'] >= 50, 10.0,
                    'rejected malformed commands')
        assert sim.guard.counters['commands'] == n, 'a malformed command reached the guard'
        assert sim.guard.tripped is None and sim.arm.armed               # the commander's own fault: no command, 0 V
        assert sim.plant.measure()[0] - x0 < 1e-6                        # 2 V would have moved it 26 um per ms
        latest['malformed'] = False
        n = sim.guard.counters['commands']
        _spin_until(executor, lambda: sim.guard.counters['commands'] > n + 100, 10.0, 'commands again')

        # A graph that runs behind: commands stamped longer ago than sample_age_limit_s (50 ms by default, read from
        # the guard's safety.* parameters; the commands above, on the wall clock, passed it) are refused as 'late',
        # not applied: the guard's watchdog gives 0 V. Here the limit is shrunk to 1 us, so every command is late.
        assert sim.gate.max_late_ns == 50_000_000
        sim.gate.max_late_ns = 1_000
        late0, n = sim.gate.rejected['late'], sim.guard.counters['commands']
        _spin_until(executor, lambda: sim.gate.rejected['late'] >= late0 + 50, 10.0, 'late commands refused')
        assert sim.guard.counters['commands'] == n, 'a late command reached the guard'
        assert sim.guard.tripped is None and sim.arm.armed               # no command (0 V), not a trip
        sim.gate.max_late_ns = 50_000_000
        _spin_until(executor, lambda: sim.guard.counters['commands'] > n + 100, 10.0, 'commands after the lag')

        # A foreign commander beside the legitimate one: +5 V stamped like the real commands.
        pre_peak = max(forces[-200:])
        intruder = rclpy.create_node('intruder', context=ctx)
        executor.add_node(intruder)
        pub_attack = intruder.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND))
        attack = JointState(name=[itf.COMMAND_CHANNEL], position=[5.0])
        k0 = len(forces)

        def fire() -> None:                       # a 1 kHz stream: once per force sample, stamped like the real one
            if latest['stamp'] is not None and latest['stamp'] != attack.header.stamp:
                attack.header.stamp = latest['stamp']
                pub_attack.publish(attack)

        _spin_until(executor, lambda: sim.guard.tripped is not None, 10.0, 'the foreign-commander trip', fire)
        k_trip = len(forces)
        _spin_until(executor, lambda: len(forces) > k_trip + 300, 10.0, '0.3 s of attack after the trip', fire)
        peak = max(forces[k0:])
        print(f'\nforeign commander at +5 V: force peak {peak:.4f} N (before the attack {pre_peak:.4f} N); '
              f'rejected {sim.gate.rejected}')
        assert sim.guard.tripped.reason == 'foreign_commander' and sim.arm.state == 'tripped'
        assert '/intruder' in sim.gate.watch.foreign
        assert peak <= pre_peak + 0.01, (peak, pre_peak)
        assert sim.gate.rejected['foreign'] > 100            # both streams refused while the intruder is there
        _spin_until(executor, lambda: any('/intruder' in {kv.key: kv.value for kv in d.values}
                                          .get('foreign_commanders', '') for d in diags), 5.0,
                    'the foreign commander in /diagnostics')
        last = {kv.key: kv.value for kv in diags[-1].values}
        assert int(last['rejected_channel']) >= 50 and int(last['rejected_shape']) >= 50
        assert last['arm_state'] == 'tripped' and diags[-1].level == DiagnosticStatus.ERROR

        # It leaves; the path is clear again, but the guard stays held while the controller is enabled.
        intruder.destroy_publisher(pub_attack)
        # Two writers filled the sim's command queue faster than this one saturated thread takes from it (one
        # message per subscription per wait); with one writer again in and out balance, so that backlog would
        # stay: every later command older than command_max_age_s, refused 'stale' (CI, 2026-12-23: 5452 in 10 s
        # after the re-arm). Like a controller that drops stale samples, the stand-in is silent until the sim
        # has taken its backlog (no command taken for 50 force samples).
        latest['mute'] = True
        taken = {'n': -1, 'k': 0}

        def drained() -> bool:
            n = sim.gate.applied + sum(sim.gate.rejected.values())
            if n != taken['n']:
                taken['n'], taken['k'] = n, len(forces)
            return len(forces) - taken['k'] >= 50

        _spin_until(executor, drained, 10.0, "the sim's command backlog taken")
        latest['mute'] = False
        _spin_until(executor, lambda: sim.gate.clear, 10.0, 'the command path clear again')
        sim.watch_graph()
        assert not sim.arm.armed and sim.guard.tripped is not None

        # The supervisor trips; a foreign Bool(false) on safety/tripped re-arms nothing and is itself a trip.
        supervisor(True)
        _spin_until(executor, lambda: sim.arm.tripped is True and sim.arm.status_ok is False, 5.0,
                    "the supervisor's trip")
        pub_enabled.publish(Bool(data=False))                      # the controller disabled itself on the trip
        _spin_until(executor, lambda: sim.arm.controller_enabled is False, 5.0, 'the controller disabled')
        forged = intruder.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        forged.publish(Bool(data=False))
        _spin_until(executor, lambda: sim.arm.counters['foreign_supervisor'] == 1, 5.0, 'the foreign-supervisor trip')
        assert not sim.arm.armed and sim.guard.tripped is not None and sim.arm.tripped is None
        intruder.destroy_publisher(forged)
        _spin_until(executor, lambda: sim.arm.watch[TRIPPED].state == 'ok', 5.0, 'the forger gone')
        sim.watch_graph()
        assert not sim.arm.armed                                     # what it said was voided

        # Re-arm: tripped false and status OK from the supervisor, with the controller disabled; not before.
        pub_enabled.publish(Bool(data=True))
        _spin_until(executor, lambda: sim.arm.controller_enabled is True, 5.0, 'the controller enabled')
        supervisor(False)
        _spin_until(executor, lambda: sim.arm.tripped is False and sim.arm.status_ok is True, 5.0,
                    "the supervisor's reset")
        assert not sim.arm.armed and 'the controller is not disabled' in sim.arm.blockers(sim.gate.clear)
        pub_enabled.publish(Bool(data=False))
        _spin_until(executor, lambda: sim.arm.armed, 5.0, 'the re-arm')
        assert sim.guard.tripped is None and sim.arm.counters['rearms'] == 1
        n = sim.guard.counters['commands']
        try:
            _spin_until(executor, lambda: sim.guard.counters['commands'] > n + 50, 10.0, 'commands after the re-arm')
        except AssertionError as exc:
            raise AssertionError(f'{exc}; gate refused {dict(sim.gate.rejected)}, guard {dict(sim.guard.counters)}, '
                                 f'tripped {sim.guard.tripped}, armed {sim.arm.armed}') from None
        assert max(forces) <= pre_peak + 0.01
    finally:
        if sim is not None:
            sim.close()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


@pytest.mark.ros
def test_membrane_sim_in_lockstep_trips_on_a_foreign_commander_and_sim_time_goes_on(monkeypatch) -> None:
    """Lockstep: no start before the supervisor; a foreign +5 V commander trips; the sim advances at 0 V."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from graph_util import clean_stale_fastdds_shm, ros_env
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool

    from ear_force_ros.wiring import qos
    from membrane_sim.node import MembraneSimNode

    clean_stale_fastdds_shm()
    env = ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    sim = None
    try:
        sim = MembraneSimNode(context=ctx, parameter_overrides=[Parameter('mode', value='lockstep')])
        ctl = rclpy.create_node(itf.COMMANDER_NODE, context=ctx)
        sup = rclpy.create_node(itf.SUPERVISOR_NODE, context=ctx)
        intruder = rclpy.create_node('intruder', context=ctx)
        for n in (sim, ctl, sup, intruder):
            executor.add_node(n)
        forces: list[float] = []
        cmd = JointState(name=[itf.COMMAND_CHANNEL], position=[0.0])
        attack = JointState(name=[itf.COMMAND_CHANNEL], position=[5.0])
        pub_cmd = ctl.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND))
        pub_attack: list = []

        def answer(m: WrenchStamped) -> None:                    # the controller answers every sample (0 V)
            forces.append(m.wrench.force.z)
            cmd.header.stamp = attack.header.stamp = m.header.stamp
            if pub_attack:
                pub_attack[0].publish(attack)                    # the intruder answers first, at +5 V
            pub_cmd.publish(cmd)

        ctl.create_subscription(WrenchStamped, itf.WRENCH.name, answer, qos(itf.WRENCH))
        ctl.create_subscription(JointState, itf.JOINT_STATES.name, lambda m: None, qos(itf.JOINT_STATES))
        ctl.create_subscription(Clock, itf.CLOCK_TOPIC.name, lambda m: None, qos(itf.CLOCK_TOPIC))
        pub_tripped = sup.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        pub_status = sup.create_publisher(DiagnosticStatus, itf.SAFETY_STATUS.name, qos(itf.SAFETY_STATUS))
        _spin_until(executor, lambda: sim.gate.clear and pub_cmd.get_subscription_count() > 0, 10.0,
                    'the commander listed')
        for _ in range(50):
            executor.spin_once(timeout_sec=0.002)
        assert not sim.started and sim.k == 0                    # no supervisor seen: lockstep does not start
        pub_tripped.publish(Bool(data=False))
        pub_status.publish(DiagnosticStatus(level=DiagnosticStatus.OK, name='safety'))
        _spin_until(executor, lambda: sim.k >= 300, 20.0, '300 lockstep samples')
        pre_peak = max(forces)
        pub_attack.append(intruder.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND)))
        _spin_until(executor, lambda: sim.guard.tripped is not None, 10.0, 'the foreign-commander trip')
        k_trip = sim.k
        _spin_until(executor, lambda: sim.k >= k_trip + 300, 20.0, 'sim time going on after the trip')
        print(f'\nlockstep, foreign commander at +5 V: force peak {max(forces):.4f} N (before {pre_peak:.4f} N), '
              f'{sim.timeouts} lockstep timeouts, rejected foreign {sim.gate.rejected["foreign"]}')
        assert sim.guard.tripped.reason == 'foreign_commander' and sim.timeouts == 0
        assert max(forces) <= pre_peak + 0.01
        assert sim.gate.rejected['foreign'] >= 300
    finally:
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


def test_every_actuator_side_reason_is_a_known_trip_reason() -> None:
    """safety/status readers and the docs list REASONS: the gate's trips and hold are among them."""
    from ear_force_safety.command_gate import HOLD_REASON, TRIP_REASONS
    from ear_force_safety.core import REASONS, RETRACT_REASONS

    assert {*TRIP_REASONS, HOLD_REASON} <= set(REASONS)
    assert not {*TRIP_REASONS, HOLD_REASON} & RETRACT_REASONS     # a foreign publisher holds 0 V, never retracts


def test_the_late_limit_is_checked_only_on_wall_clock_stamps() -> None:
    from ear_force_safety.command_gate import late_limit_ns

    assert late_limit_ns(0.05, True) == 50_000_000          # real time: the safety layer's sample_age_limit_s
    assert late_limit_ns(2.0, True) == 2_000_000_000
    assert late_limit_ns(0.05, False) == 0                  # lockstep, sim time: stamps of the /clock, off
