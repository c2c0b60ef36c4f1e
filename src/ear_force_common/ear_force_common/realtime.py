"""Real-time settings of a 1 kHz process: SCHED_FIFO, locked memory, CPU affinity, a frozen gc.

What ros2_control's controller_manager does for its update loop (``thread_priority``,
``lock_memory``, ``cpu_affinity``), for the Python processes of this graph:

* ``realtime.priority``: every thread of the process, and every thread it starts later, runs
  under ``SCHED_FIFO`` at this priority (1-98; 0 leaves the default scheduler). The DDS
  receive threads are included on purpose: a force sample reaches the controller's callback
  through them, so a FIFO executor behind a time-shared receive thread would still wait
  (measured: 93 % of the steps on time with the executor thread alone at FIFO, 99.5 % with all).
  Except Fast DDS's flow-controller sender (``dds.asyn.*``, :data:`TIME_SHARED_THREADS`), which stays
  on the default scheduler: it sends the retransmissions to a reader that fell behind, and at FIFO
  it spun on them at a full core per writer process, which starved that reader further, then the
  launcher and the supervisor (docs/safety.md, "Real-time soak").
  The recorder runs at the lower :data:`OBSERVER_PRIORITY`: on two cores a FIFO graph leaves a
  time-shared observer too little CPU to keep up at 1 kHz. The launcher's and the session's monitor
  run at :data:`OPERATOR_PRIORITY`, the loop's own.
* ``realtime.lock_memory``: ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault in the loop
  (off by default, see its description).
* ``realtime.cpu_affinity``: pin the process to one CPU (-1: any CPU).
* ``realtime.freeze_gc``: ``gc.freeze()`` once the nodes are built: the start-up objects (rclpy,
  numpy, the messages) move to a permanent generation that no collection walks again, so a
  full collection in the loop costs microseconds, not milliseconds. The collector stays on: a
  reference cycle made per message would otherwise grow the process without bound. No
  ``gc.collect()`` first: with rclpy loaded it holds the GIL for 16-25 ms here, and a node's
  threads are already running (usm_driver's daq loop missed its 10 ms hardware watchdog on
  it); the start-up garbage is frozen with the rest, a few MB at most.

Only in real time: a lockstep process never idles (it answers the next sample at once), and a
FIFO process that never idles starves every time-shared process on the machine (the recorder).
Where the OS refuses a setting (no ``rtprio`` or ``memlock`` limit for the user), one warning
names the limit and the ``/etc/security/limits.d`` line that grants it, and the process runs on
with what it got. Plain Python (no rclpy): a node hands in its parameters and its logger.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ear_force_common.params import ParamSpec, Schema

LIMITS_FILE = '/etc/security/limits.d/99-ear-force.conf'
"""Where docs/graph.md ("Real-time settings") tells a lab to grant the limits (any file in limits.d will do)."""
LIMITS_LINES = {'rtprio': '@realtime - rtprio 98', 'memlock': '@realtime - memlock unlimited'}
"""The limits.d lines (for members of the group ``realtime``; log in again after adding them)."""

LOOP_PRIORITY = 50
"""SCHED_FIFO priority of the 1 kHz nodes (ros2_control's controller_manager uses 50 too)."""
OBSERVER_PRIORITY = 20
"""SCHED_FIFO priority of the processes that must keep up with the loop without delaying it: the recorder. Above every
time-shared process, below the loop."""
OPERATOR_PRIORITY = LOOP_PRIORITY
"""SCHED_FIFO priority of the launcher's (and the session's) monitor: the operator's process, which starts the
profile, ends the run on a trip and stops the graph on Ctrl-C. At the loop's priority, not below it: on a machine
that the FIFO graph overloads, a monitor at OBSERVER_PRIORITY starved (2026-12-24, 2 cores: "every topic flows"
36 s after the start while the idle law wound the stage into position_min; SIGINT to the launcher took 5.4-24.6 s
to stop the graph, and twice not within 30 s; at 50 it took 3.5-5.9 s, 3 runs of each). At equal priority a
monitor callback never preempts a node's; it can delay one by its own length."""


def realtime_schema(priority: int = LOOP_PRIORITY) -> Schema:
    """The ``realtime.*`` parameters, with ``priority`` as the default SCHED_FIFO priority."""
    return Schema('realtime', (
        ParamSpec('realtime.priority', priority, '-', 'SCHED_FIFO priority of every thread of this process in real '
                  'time (1-98; 0: the default scheduler); never in lockstep', lo=0, hi=98, live=False,
                  per_run=False),
        ParamSpec('realtime.lock_memory', False, '-', 'mlockall(MCL_CURRENT | MCL_FUTURE) in real time: no page '
                  'fault in the loop (off by default: it faults in ~240 MB per process at start, a stall that '
                  'delays the running nodes, and measured no gain on a machine that does not swap)', live=False),
        ParamSpec('realtime.cpu_affinity', -1, '-', 'pin this process to one CPU in real time (-1: any CPU)',
                  lo=-1, hi=1023, live=False, per_run=False),
        ParamSpec('realtime.freeze_gc', True, '-', "gc.freeze() once the nodes are built, in real time (the "
                  "start-up objects are never walked again; the collector stays on)", live=False),
    ))


REALTIME_SCHEMA = realtime_schema()
"""The real-time parameters of every node that runs a 1 kHz loop (see the module docstring)."""


@dataclass(frozen=True)
class RealtimeSettings:
    """What a process asks for; :meth:`from_params` reads it from ``realtime.*`` values."""

    priority: int = 0
    lock_memory: bool = False
    cpu_affinity: int = -1
    freeze_gc: bool = False
    reset_on_fork: bool = False
    """Processes and threads started later begin on the default scheduler (see :class:`System`)."""

    @classmethod
    def from_params(cls, values: dict[str, Any]) -> RealtimeSettings:
        """From a ``{'realtime.priority': ..., ...}`` mapping (missing keys: off)."""
        return cls(int(values.get('realtime.priority', 0)), bool(values.get('realtime.lock_memory', False)),
                   int(values.get('realtime.cpu_affinity', -1)), bool(values.get('realtime.freeze_gc', False)))

    def merge(self, other: RealtimeSettings) -> RealtimeSettings:
        """The stronger of two requests (several nodes in one process: the process gets the most asked)."""
        return RealtimeSettings(max(self.priority, other.priority), self.lock_memory or other.lock_memory,
                                self.cpu_affinity if self.cpu_affinity >= 0 else other.cpu_affinity,
                                self.freeze_gc or other.freeze_gc, self.reset_on_fork or other.reset_on_fork)

    @property
    def any(self) -> bool:
        """Whether anything is asked for."""
        return self.priority > 0 or self.lock_memory or self.cpu_affinity >= 0 or self.freeze_gc


MCL_CURRENT, MCL_FUTURE = 1, 2
IO_PRIORITY_BOOST = 5
"""A driver's hardware I/O thread (usm_driver's sample loop, force_sensor's reader) runs this many SCHED_FIFO
levels above its node: the loop that keeps NI's 10 ms hardware watchdog alive must not queue behind the
executors of the graph at the same priority (measured on the fake NI rig: start-up stalls of 47-100 ms at 50)."""
IO_SWITCH_INTERVAL_S = 0.0005
"""sys.setswitchinterval in a process with a hardware I/O thread: a thread that asks for the GIL gets it within
0.5 ms instead of Python's 5 ms (the executor thread of the same process holds it otherwise)."""


def _mlockall() -> None:
    libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


TIME_SHARED_THREADS = ('dds.asyn',)
"""Thread-name prefixes that :func:`apply` leaves on the default scheduler. Fast DDS 2.14's ``dds.asyn.<p>.<i>``
is the participant's flow-controller sender: the new samples of Jazzy's synchronous writers go out in the
publishing thread, the retransmissions that a reader NACKs go out here. Reproduced 2026-12-15 on the sim's
real-time graph (one process per node, 2 cores): a reliable observer of force and encoder stopped for 3 s
(SIGSTOP) left membrane_sim's and force_controller's ``dds.asyn.0.0`` at SCHED_FIFO 50 spinning at 97 % of a
core each, for good (55 s of CPU each in a minute); the launcher's monitor (FIFO 20) starved and the run
never ended. Time-shared, a spinning sender takes only what the FIFO threads leave."""


def _thread_name(tid: int) -> str:
    try:
        with open(f'/proc/self/task/{tid}/comm') as f:
            return f.read().strip()
    except OSError:
        return ''


def _threads() -> list[int]:
    """Thread ids of this process (Linux: /proc/self/task); just this thread where that is unreadable."""
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


@dataclass
class System:
    """The OS calls :func:`apply` makes (replaced in the tests, to play a lab PC that refuses them)."""

    set_fifo: Callable[[int, int, bool], None] = lambda tid, prio, reset: os.sched_setscheduler(
        tid, os.SCHED_FIFO | (os.SCHED_RESET_ON_FORK if reset else 0), os.sched_param(prio))
    """``reset``: SCHED_RESET_ON_FORK, for a process that starts others (the launcher starts the graph): they begin
    on the default scheduler and ask for their own priority, or for none. Not for a node: the flag also puts
    the threads it starts later (the executor's timer thread) on the default scheduler."""
    threads: Callable[[], list[int]] = _threads
    fifo_priority: Callable[[int], int] = lambda tid: (os.sched_getparam(tid).sched_priority
                                                       if os.sched_getscheduler(tid) & 0xff == os.SCHED_FIFO else 0)
    """A thread's SCHED_FIFO priority (0: another policy)."""
    set_other: Callable[[int], None] = lambda tid: os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    thread_name: Callable[[int], str] = _thread_name
    """A thread's name (Linux: /proc/self/task/<tid>/comm; '' where unreadable)."""
    mlockall: Callable[[], None] = _mlockall
    set_affinity: Callable[[int], None] = lambda cpu: os.sched_setaffinity(0, {cpu})
    freeze_gc: Callable[[], None] = gc.freeze


def apply(settings: RealtimeSettings, warn: Callable[[str], None], system: System | None = None) -> dict[str, Any]:
    """Apply ``settings`` to this process; one ``warn`` line per refused setting, then go on.

    Returns:
        What was applied, for /diagnostics and the launcher: ``{'sched': 'fifo 50' | 'other',
        'memory_locked': bool, 'cpu': int, 'gc_frozen': bool, 'time_shared_threads': int}`` (the last: the
        threads left on the default scheduler by name, :data:`TIME_SHARED_THREADS`).
    """
    sys_ = system or System()
    got: dict[str, Any] = {'sched': 'other', 'memory_locked': False, 'cpu': -1, 'gc_frozen': False,
                           'time_shared_threads': 0}
    if settings.priority > 0:
        try:
            for tid in sys_.threads():
                try:
                    if sys_.fifo_priority(tid) > settings.priority:
                        continue              # a hardware I/O thread that runs above its node (IO_PRIORITY_BOOST)
                    if sys_.thread_name(tid).startswith(TIME_SHARED_THREADS):
                        if sys_.fifo_priority(tid) > 0:
                            sys_.set_other(tid)   # started by a FIFO thread, and so FIFO itself
                        got['time_shared_threads'] += 1
                        continue              # the DDS retransmission sender (TIME_SHARED_THREADS)
                    sys_.set_fifo(tid, settings.priority, settings.reset_on_fork)
                except ProcessLookupError:
                    pass                      # a thread that ended since the listing
            got['sched'] = f'fifo {settings.priority}'
        except (PermissionError, OSError) as exc:
            warn(f'realtime.priority {settings.priority}: SCHED_FIFO refused ({exc.strerror or exc}); running on '
                 f'the default scheduler. Grant it with the line "{LIMITS_LINES["rtprio"]}" in {LIMITS_FILE} '
                 '(docs/graph.md)')
    if settings.lock_memory:
        try:
            sys_.mlockall()
            got['memory_locked'] = True
        except OSError as exc:
            warn(f'realtime.lock_memory: mlockall refused ({exc.strerror or exc}); memory may page. Grant it with '
                 f'the line "{LIMITS_LINES["memlock"]}" in {LIMITS_FILE} (docs/graph.md)')
    if settings.cpu_affinity >= 0:
        try:
            sys_.set_affinity(settings.cpu_affinity)
            got['cpu'] = settings.cpu_affinity
        except OSError as exc:
            warn(f'realtime.cpu_affinity {settings.cpu_affinity}: refused ({exc.strerror or exc}); running on any '
                 f'CPU (this machine has {os.cpu_count()})')
    if settings.freeze_gc:
        sys_.freeze_gc()
        got['gc_frozen'] = True
    return got


def leave_fifo(system: System | None = None) -> int:
    """Put every SCHED_FIFO thread of this process back on the default scheduler; returns how many moved.

    For the teardown after the loop, which has no deadline: a middleware teardown that polls (Fast DDS
    2.14.5's ``set_listener`` under ``destroy_node`` was seen spinning for over 10 s, ear_force_bringup.graph)
    must not do it at SCHED_FIFO, where it would take a whole core from every time-shared process of the
    machine (the launcher, the recorder, the other nodes' teardown). Never raises.
    """
    sys_ = system or System()
    moved = 0
    for tid in sys_.threads():
        try:
            if sys_.fifo_priority(tid) > 0:
                sys_.set_other(tid)
                moved += 1
        except OSError:
            pass                           # a thread that ended since the listing, or a refusal
    return moved


class LoopStats:
    """Per-step timing of a 1 kHz loop, reported per window (/diagnostics) and in total.

    ``step(period_s, latency_s)`` once a step: the wall time since the previous step (NaN for the
    first) and from the sample's stamp to the command. A step is on time when its period is at most
    ``limit_s`` (1.5 periods, as the benchmark counts). Plain Python; the window's latencies are a
    list cleared at every :meth:`report` (1000 floats a second).
    """

    def __init__(self, limit_s: float = 1.5e-3) -> None:
        self.limit_s = limit_s
        self._lat: list[float] = []
        self._steps = self._late = 0
        self.total_steps = self.total_late = 0

    def step(self, period_s: float, latency_s: float) -> None:
        """Record one step."""
        self._steps += 1
        if period_s > self.limit_s:              # NaN (the first step) compares False: not late
            self._late += 1
        self._lat.append(latency_s)

    def report(self) -> dict[str, float]:
        """The window since the previous report: steps, late ticks, on-time share, latency p50/p99/max [ms]."""
        lat = sorted(x for x in self._lat if x == x)
        n, late = self._steps, self._late
        self.total_steps += n
        self.total_late += late
        self._lat, self._steps, self._late = [], 0, 0

        def pct(q: float) -> float:
            return lat[min(len(lat) - 1, int(q * len(lat)))] * 1e3 if lat else float('nan')

        return {'loop.steps': n, 'loop.late_ticks': late, 'loop.late_ticks_total': self.total_late,
                'loop.on_time_fraction': (n - late) / n if n else float('nan'),
                'loop.latency_p50_ms': pct(0.5), 'loop.latency_p99_ms': pct(0.99),
                'loop.latency_max_ms': lat[-1] * 1e3 if lat else float('nan')}



def io_thread_priority(node_priority: int) -> int:
    """The SCHED_FIFO priority of a hardware I/O thread whose node runs at ``node_priority`` (0: none)."""
    return min(node_priority + IO_PRIORITY_BOOST, 98) if node_priority > 0 else 0


def boost_io_thread(native_id: int | None, priority: int, warn: Callable[[str], None],
                    system: System | None = None) -> int:
    """Put a hardware I/O thread at SCHED_FIFO ``priority`` (0: leave it); returns the priority it got (0: refused).

    ``native_id``: ``threading.Thread.native_id`` (None: the calling thread). Also shortens the GIL's switch
    interval (:data:`IO_SWITCH_INTERVAL_S`). One warning where the OS refuses, then on.
    """
    import sys

    if priority <= 0:
        return 0
    sys_ = system or System()
    try:
        sys_.set_fifo(0 if native_id is None else native_id, priority, False)
    except ProcessLookupError:
        return 0
    except (PermissionError, OSError) as exc:
        warn(f'I/O thread at SCHED_FIFO {priority}: refused ({exc.strerror or exc}); it shares the default '
             f'scheduler. Grant it with the line "{LIMITS_LINES["rtprio"]}" in {LIMITS_FILE} (docs/graph.md)')
        return 0
    sys.setswitchinterval(IO_SWITCH_INTERVAL_S)
    return priority
