"""The real-time settings (ear_force_common.realtime): applied where allowed, one warning where refused."""

from __future__ import annotations

import errno
import json
import math
import os
import subprocess
import sys

import pytest

from ear_force_common.params import ParamError
from ear_force_common.realtime import LIMITS_FILE, REALTIME_SCHEMA, LoopStats, RealtimeSettings, System, apply


def _refuse(*_: object) -> None:
    raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))


def _refuse_mem() -> None:
    raise OSError(errno.ENOMEM, os.strerror(errno.ENOMEM))


class Recorder(System):
    """A system that records the calls and refuses what it is told to."""

    def __init__(self, refuse: set[str]) -> None:
        self.calls: list[tuple] = []
        super().__init__(
            set_fifo=_refuse if 'fifo' in refuse else lambda tid, prio, reset: self.calls.append(('fifo', tid, prio)),
            threads=lambda: [11, 12, 13, 14, 15],
            fifo_priority=lambda tid: {13: 55, 15: 50}.get(tid, 0),      # 13: a driver's boosted I/O thread
            thread_name=lambda tid: {14: 'dds.asyn.0.0', 15: 'dds.asyn.1.0'}.get(tid, 'python'),
            set_other=lambda tid: self.calls.append(('other', tid)),
            mlockall=_refuse_mem if 'memlock' in refuse else lambda: self.calls.append(('mlockall',)),
            set_affinity=_refuse if 'cpu' in refuse else lambda cpu: self.calls.append(('cpu', cpu)),
            freeze_gc=lambda: self.calls.append(('gc',)))


ALL = RealtimeSettings(priority=50, lock_memory=True, cpu_affinity=1, freeze_gc=True)


def test_every_setting_is_applied_to_every_thread() -> None:
    sys_, warnings = Recorder(set()), []
    got = apply(ALL, warnings.append, sys_)
    assert warnings == []
    # 13 runs above the node already (a driver's I/O thread, IO_PRIORITY_BOOST): it is not lowered to 50
    assert [c for c in sys_.calls if c[0] == 'fifo'] == [('fifo', 11, 50), ('fifo', 12, 50)]
    # 14, 15: Fast DDS's retransmission sender stays time-shared; 15 was FIFO (started by a FIFO thread): moved
    assert [c for c in sys_.calls if c[0] == 'other'] == [('other', 15)]
    assert ('mlockall',) in sys_.calls and ('cpu', 1) in sys_.calls and ('gc',) in sys_.calls
    assert got == {'sched': 'fifo 50', 'memory_locked': True, 'cpu': 1, 'gc_frozen': True, 'time_shared_threads': 2}


def test_a_hardware_io_thread_goes_above_its_node_or_warns_once() -> None:
    import sys

    from ear_force_common.realtime import IO_SWITCH_INTERVAL_S, boost_io_thread

    before = sys.getswitchinterval()
    try:
        sys_, warnings = Recorder(set()), []
        assert boost_io_thread(4242, 55, warnings.append, sys_) == 55 and warnings == []
        assert ('fifo', 4242, 55) in sys_.calls and sys.getswitchinterval() == pytest.approx(IO_SWITCH_INTERVAL_S)
        assert boost_io_thread(4242, 0, warnings.append, sys_) == 0            # not in real time: nothing
        refused = Recorder({'fifo'})
        assert boost_io_thread(None, 55, warnings.append, refused) == 0
        assert len(warnings) == 1 and 'rtprio' in warnings[0] and LIMITS_FILE in warnings[0]
    finally:
        sys.setswitchinterval(before)


@pytest.mark.parametrize('refused, limit', [('fifo', 'rtprio'), ('memlock', 'memlock')])
def test_a_refused_limit_is_one_warning_naming_the_limits_line_and_the_rest_goes_on(refused: str, limit: str) -> None:
    sys_, warnings = Recorder({refused}), []
    got = apply(ALL, warnings.append, sys_)
    assert len(warnings) == 1
    assert limit in warnings[0] and LIMITS_FILE in warnings[0] and '\n' not in warnings[0]
    assert ('gc',) in sys_.calls and ('cpu', 1) in sys_.calls      # the other settings still applied
    assert got['sched'] == ('other' if refused == 'fifo' else 'fifo 50')
    assert got['memory_locked'] is (refused != 'memlock')


def test_nothing_asked_nothing_done() -> None:
    sys_, warnings = Recorder(set()), []
    assert apply(RealtimeSettings(), warnings.append, sys_) == {'sched': 'other', 'memory_locked': False,
                                                                 'cpu': -1, 'gc_frozen': False,
                                                                 'time_shared_threads': 0}
    assert sys_.calls == [] and warnings == []


def test_composed_nodes_get_the_strongest_request() -> None:
    a = RealtimeSettings(priority=20, cpu_affinity=-1)
    b = RealtimeSettings(priority=60, lock_memory=True, cpu_affinity=0)
    assert a.merge(b) == RealtimeSettings(priority=60, lock_memory=True, cpu_affinity=0, freeze_gc=False)
    assert not RealtimeSettings().any and a.any


@pytest.mark.parametrize('name, value', [('realtime.priority', 99), ('realtime.priority', -1),
                                         ('realtime.priority', 2.5), ('realtime.cpu_affinity', -2),
                                         ('realtime.lock_memory', 'yes')])
def test_out_of_range_settings_are_refused_by_the_schema(name: str, value: object) -> None:
    with pytest.raises(ParamError):
        REALTIME_SCHEMA[name].check(value)


def test_loop_stats_count_late_ticks_and_latency_per_window() -> None:
    st = LoopStats(1.5e-3)
    st.step(math.nan, 2e-4)                       # the first step has no period: not late
    for _ in range(98):
        st.step(1e-3, 2e-4)
    st.step(3e-3, 4e-3)                           # one late tick, one slow answer
    r = st.report()
    assert r['loop.steps'] == 100 and r['loop.late_ticks'] == 1
    assert r['loop.on_time_fraction'] == pytest.approx(0.99)
    assert r['loop.latency_p50_ms'] == pytest.approx(0.2) and r['loop.latency_max_ms'] == pytest.approx(4.0)
    r2 = st.report()                              # a new window
    assert r2['loop.steps'] == 0 and math.isnan(r2['loop.on_time_fraction'])
    assert r2['loop.late_ticks_total'] == 1


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root or an rtprio line in limits.d')
@pytest.mark.parametrize('reset_on_fork', [False, True])
def test_fifo_really_applies_here_to_threads_started_before_and_after(reset_on_fork: bool) -> None:
    """On this machine (root) SCHED_FIFO is granted: the threads alive at the call and (a node) those started later.

    With reset_on_fork (the launcher, which starts the graph) a thread started later is time-shared, like a child.
    """
    code = r"""
import os, sys, threading, json
from ear_force_common.realtime import RealtimeSettings, apply
ev = threading.Event()
t = threading.Thread(target=ev.wait); t.start()
before = t.native_id
got = apply(RealtimeSettings(priority=10, reset_on_fork=sys.argv[1] == '1'), print)
res = {}
def later(): res['later'] = os.sched_getscheduler(0)
t2 = threading.Thread(target=later); t2.start(); t2.join()
res['main'] = os.sched_getscheduler(0); res['before'] = os.sched_getscheduler(before)
ev.set(); t.join()
print(json.dumps({**res, 'sched': got['sched']}))
"""
    out = subprocess.run([sys.executable, '-c', code, str(int(reset_on_fork))], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if res['sched'] == 'other':
        pytest.fail(f'SCHED_FIFO refused on this machine: {out.stdout}')
    fifo = [r & ~os.SCHED_RESET_ON_FORK for r in (res['main'], res['before'], res['later'])]
    later = os.SCHED_OTHER if reset_on_fork else os.SCHED_FIFO
    assert fifo == [os.SCHED_FIFO, os.SCHED_FIFO, later], res
    assert bool(res['main'] & os.SCHED_RESET_ON_FORK) is reset_on_fork


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root or an rtprio line in limits.d')
def test_leave_fifo_puts_every_thread_back_on_the_default_scheduler() -> None:
    """The teardown after the loop runs time-shared (ear_force_ros.wiring.run_nodes): no FIFO thread is left."""
    code = r"""
import os, threading, json
from ear_force_common.realtime import RealtimeSettings, apply, leave_fifo
ev = threading.Event()
t = threading.Thread(target=ev.wait); t.start()
got = apply(RealtimeSettings(priority=10), print)
before = [os.sched_getscheduler(int(x)) & 0xff for x in os.listdir('/proc/self/task')]
moved = leave_fifo()
after = [os.sched_getscheduler(int(x)) & 0xff for x in os.listdir('/proc/self/task')]
ev.set(); t.join()
print(json.dumps({'sched': got['sched'], 'before': before, 'after': after, 'moved': moved, 'again': leave_fifo()}))
"""
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res['sched'] == 'fifo 10', res
    assert set(res['before']) == {os.SCHED_FIFO} and res['moved'] == len(res['before']) >= 2, res
    assert set(res['after']) == {os.SCHED_OTHER} and res['again'] == 0, res


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root or an rtprio line in limits.d')
def test_a_nodes_dds_retransmission_sender_stays_time_shared() -> None:
    """The real Fast DDS threads of an rclpy node: every one FIFO but ``dds.asyn.*`` (realtime.TIME_SHARED_THREADS).

    The name is Fast DDS's (2.14 in Jazzy): a rename in a later Fast DDS fails here rather than silently putting
    the retransmission sender back at FIFO, where it once pinned two cores (docs/safety.md, "Real-time soak").
    """
    code = r"""
import os, json, rclpy
from rclpy.node import Node
from ear_force_common.realtime import RealtimeSettings, apply, leave_fifo
rclpy.init()
node = Node('rt_probe')
got = apply(RealtimeSettings(priority=10), print)
threads = {}
for t in os.listdir('/proc/self/task'):
    name = open(f'/proc/self/task/{t}/comm').read().strip()
    threads.setdefault(name, set()).add(os.sched_getscheduler(int(t)) & 0xff)
leave_fifo()
node.destroy_node(); rclpy.shutdown()
print(json.dumps({'got': got, 'threads': {k: sorted(v) for k, v in threads.items()}}))
"""
    from graph_util import ros_env

    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60, env=ros_env())
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    threads = res['threads']
    asyn = [k for k in threads if k.startswith('dds.asyn')]
    assert asyn, f'no dds.asyn thread in this Fast DDS: {sorted(threads)}'
    assert all(threads[k] == [os.SCHED_OTHER] for k in asyn), threads
    assert res['got']['time_shared_threads'] == len(asyn)
    others = {k: v for k, v in threads.items() if not k.startswith('dds.asyn')}
    assert len(others) >= 3 and all(v == [os.SCHED_FIFO] for v in others.values()), threads


def test_the_lockstep_clock_owner_asks_for_no_real_time_settings(monkeypatch) -> None:
    """membrane_sim in lockstep publishes /clock on the wall clock (use_sim_time false) but steps on sim time: like
    every lockstep node it asks for nothing (it ran at SCHED_FIFO 50 in lockstep until 2026-12-25, against
    docs/graph.md "Real-time settings"); in real time it is a real-time node like the controller."""
    from graph_util import private_rclpy
    from rclpy.parameter import Parameter

    from ear_force_ros.wiring import apply_realtime, on_sim_time
    from force_controller.node import ForceControllerNode
    from membrane_sim.node import MembraneSimNode

    with private_rclpy(monkeypatch) as (ctx, _):
        nodes = [MembraneSimNode(context=ctx, parameter_overrides=[Parameter('mode', value=mode)])
                 for mode in ('lockstep', 'realtime')]
        nodes += [ForceControllerNode(context=ctx, parameter_overrides=[Parameter('use_sim_time', value=sim)])
                  for sim in (True, False)]
        try:
            assert [on_sim_time(n) for n in nodes] == [True, False, True, False]
            assert apply_realtime([nodes[0], nodes[2]]) == {}        # nothing asked: the OS is not touched
            assert not hasattr(nodes[0], 'realtime')
        finally:
            for n in nodes:
                n.destroy_node()
