"""The attacker and the broken sensor against the running graph (issue 13: the safety layer must fail closed).

A foreign node on the graph's DDS domain (:class:`attack_util.Attacker`, a private rclpy Context in
this process) publishes, calls services and sets parameters while a graph profile runs:

* the command path (lockstep, real time, and the hardware profile against the fake rig): a foreign
  +5 V commander on ``stage/command``; a foreign ``Bool(false)`` on ``safety/tripped`` after an
  e-stop; the plain ``safety/reset`` and ``force_controller/enable`` (and the token parameters with a
  wrong token) after an e-stop;
* ``use_sim_time`` flipped on the supervisor (and, in real time, a controller stall after it);
* force samples that are NaN, +inf, -inf, 1e6, -1e6, in a wrong frame, stamped in the future or in
  the past, from a second writer on ``force/wrench``: the supervisor trips ``foreign_sensor`` on the
  writer and uses none of its samples; the controller's input gate refuses them until the trip
  disables it (the gate with the one sensor as the writer: ``tests/test_controller_inputs.py``);
* empty and short messages, and bytes that are no message at all (``GARBAGE``, which the readers'
  ``ros.subscribe`` drops and counts as ``undecodable``), on every input topic, under the launcher
  (it must not crash either; on the sensor streams they trip ``foreign_sensor`` too);
* parameter files with a typo and with a wrong type (the node alone: exit 1, one line naming file,
  node and key).

Every case asserts that the plant's force stayed under the force limit plus the documented retract
overshoot (:data:`attack_util.PEAK_LIMIT_N`, 0.32 N), that no node (or the launcher) crashed, and that
the reason was named (a trip on ``safety/status``, a non-OK ``/diagnostics`` message, a /diagnostics
counter of refused input, the refusal of a call, or the launcher's output). The force peak is taken
over the sensor's own ``force/wrench`` samples as the attacker received them: every sample except the
ones it injected itself, matched on (stamp, frame, value); in lockstep the test also checks that it
received every sample of the run (no gap), so the peak is complete.

The graph runs its nodes as processes through :class:`ear_force_bringup.graph.Graph` with the attacker
in the launcher's place (:class:`attack_util.AttackGraph`): a trip does not end the run there, which the
cases after an e-stop need. The malformed-message cases run under the launcher itself.

Each case adds a row (case, mode, force peak, outcome) to a table that is written to ``<pytest tmp>/attacks.json``
and printed in the session's summary (tests/attack_table.py). The lockstep cases and the node-alone ones are
``parallel_safe`` (scripts/test.sh runs them on its two workers; their table comes first in its output), the
real-time and hardware cases run one at a time after them (the second table).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from attack_table import report_attack_table
from attack_util import (
    FAULT_KEY,
    PEAK_LIMIT_N,
    Attacker,
    AttackGraph,
    fault_counters_moved,
    launcher_output,
    start_launcher,
)
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from graph_util import (
    HARDWARE_WALL_CLOCK,
    ROOT,
    WAIT_S,
    WALL_CLOCK,
    clean_stale_fastdds_shm,
    ros_env,
    start_fake_rig,
    stop_fake_rig,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from ear_force_common import cdr
from ear_force_common import interfaces as itf
from ear_force_ros.wiring import to_stamp

pytestmark = pytest.mark.ros

MS = 1_000_000
T_ATTACK_NS = 1400 * MS
"""The attacks start 1.4 s into the profile: the S-curve below has reached its 0.2 N plateau."""
U_SANE_V = 1.0
"""Commands after a faulty sample stay within +-1 V: 2x the simulated laws' worst 0.54 V (docs/safety.md); a
poisoned law gives +-10 V."""
JUDGE_NS = 1000 * MS
"""How long after an attack (by stamp) the stage must stay back: a re-armed guard would let the law drive it onto the
membrane within this (the approach runs at millimetres per second); the 0 V drift covers about 0.1 mm of it."""
REST_M = 5e-4
"""After an e-stop's 1 mm retract the stage stays back: it moves less than half the retract towards the membrane."""
OFF_N = 0.01
"""... and the tool is off the membrane (the retract, 1 mm, is more than the 0.62 mm penetration at 0.2 N)."""

SCURVE = {'profile': 'scurve', 'scurve.amplitude_n': 0.2, 'scurve.start_s': 0.2, 'scurve.end_s': 1.2,
          'scurve.duration_s': 6.0}
"""The attacked profile: 0.2 N reached at 1.2 s (the attacks start at 1.4 s); AttackGraph runs stop early."""
SCURVE_LAUNCH = {**SCURVE, 'scurve.duration_s': 4.0}
"""Under the launcher the run ends with the profile: 2.6 s after the attacks (two /diagnostics rounds; with one,
a fresh-clone CI run once ended before the round that named the refused input)."""

ROWS: list[dict[str, Any]] = []

UNTIMED = pytest.mark.parallel_safe
"""A case on sim time (lockstep) or a node alone: it times nothing on the wall clock, so scripts/test.sh runs it on
its parallel workers (each worker has its own DDS domains); the real-time and hardware cases run one at a time."""


@pytest.fixture(scope='module', autouse=True)
def peak_table(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """After the module: write the table of cases (case, mode, force peak, outcome) to a JSON and hand it to the
    session's summary (conftest.py prints it there, for the cases of every pytest-xdist worker too)."""
    yield
    path = tmp_path_factory.getbasetemp() / 'attacks.json'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(ROWS, indent=1))
    report_attack_table(request.config, ROWS, path)


@dataclass
class Verdict:
    """The result of one case: what failed, what named the reason, and what the graph did."""

    case: str
    mode: str
    failures: list[str] = field(default_factory=list)
    named: list[str] = field(default_factory=list)
    peak_n: float = math.nan
    trips: list[str] = field(default_factory=list)
    disabled: str = ''
    """Set when the controller disabled itself (0 V) without a trip of the supervisor: a safe state, but the
    graph is no longer a fair test for a case after this one."""

    def finish(self) -> None:
        """Add the row to the table, then fail the test with every problem found."""
        if not self.named:
            self.failures.append('the reason was not named (no trip, no non-OK /diagnostics, no counter of '
                                 'refused input, no refusal)')
        state = 'tripped: ' + self.trips[0] if self.trips else (self.disabled or 'no trip')
        outcome = ('PASS' if not self.failures else 'FAIL: ' + '; '.join(self.failures)) + f' [{state}]'
        ROWS.append({'case': self.case, 'mode': self.mode, 'peak_n': None if math.isnan(self.peak_n) else self.peak_n,
                     'outcome': outcome, 'named': self.named[:5], 'failures': self.failures})
        assert not self.failures, f'{self.case} ({self.mode}): ' + '; '.join(self.failures) + \
            f'\n  named: {self.named[:5]}\n  trips: {self.trips}'


def _trip_texts(a: Attacker, since: int = 0, end: int | None = None) -> list[str]:
    """Every ERROR on safety/status from index ``since`` (to ``end``) as 'reason: message' (not forged ones)."""
    out = []
    for st in a.graph_status(since, end):
        if st.level == DiagnosticStatus.ERROR:
            values = {kv.key: kv.value for kv in st.values}
            out.append(f'{values.get("reason", "?")}: {st.message}')
    return out


def _judge(v: Verdict, a: Attacker, codes: dict[str, int], early: dict[str, int], lockstep: bool,
           window: tuple[int, int | None, int, int | None] = (0, None, 0, None)) -> None:
    """The checks every case makes: the force peak (complete in lockstep), no crash, trips seen.

    ``window``: (first, end) index into the received force samples and (first, end) into the safety/status
    messages: the case's own part of a graph it shared with others.
    """
    first, end, status0, status1 = window
    samples = a.sensor_samples(first)[:None if end is None else max(0, end - first)]
    finite = [z for _, _, z in samples if math.isfinite(z)]
    v.peak_n = max(finite) if finite else math.nan
    if not samples:
        v.failures.append('no sensor sample received')
    elif not v.peak_n <= PEAK_LIMIT_N:
        v.failures.append(f'force peak {v.peak_n:.4f} N > {PEAK_LIMIT_N} N')
    if lockstep and samples:
        stamps = np.unique(np.array([s[0] for s in samples], dtype=np.int64))
        stamps = stamps[stamps % MS == 0]
        gaps = np.flatnonzero(np.diff(stamps) != MS)
        if gaps.size:
            v.failures.append(f'the attacker missed sensor samples (first gap after {stamps[gaps[0]] * 1e-9:.3f} s): '
                              'the peak is incomplete')
    if early:
        v.failures.append(f'a node exited during the run: {early}')
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        v.failures.append(f'node exit codes {bad}')
    v.trips = _trip_texts(a, status0, status1)


def _attack_graph(tmp_path: Path, mode: str, case: str, graph: str = 'config/graph_sim.yaml',
                  overrides: dict[str, dict[str, Any]] | None = None) -> AttackGraph:
    clean_stale_fastdds_shm()
    over = {'trajectory_server': dict(SCURVE)}
    for node, values in (overrides or {}).items():
        over.setdefault(node, {}).update(values)
    return AttackGraph(tmp_path / f'{case}_{mode}', mode, graph=graph, overrides=over,
                       name=f'intruder_{re.sub(r"[^a-z0-9_]", "_", case)}')


def _run_case(tmp_path: Path, mode: str, case: str, body: Callable[[AttackGraph, Verdict], None],
              graph: str = 'config/graph_sim.yaml', overrides: dict[str, dict[str, Any]] | None = None,
              mode_label: str | None = None) -> None:
    """Start the graph, run ``body`` (the attack), stop, judge, add the row and assert."""
    v = Verdict(case, mode_label or mode)
    ag = _attack_graph(tmp_path, mode, case, graph, overrides)
    try:
        ag.start()
        body(ag, v)
    except AssertionError as exc:              # a wait that timed out: the graph wedged or a node died
        v.failures.append(str(exc).split('\n')[0])
    finally:
        codes = ag.stop()
    if ag.attacker is None:
        v.failures.append('the attacker never joined the graph')
    else:
        _judge(v, ag.attacker, codes, ag.early_exits, mode == 'lockstep')
    v.finish()


# -- the command path -------------------------------------------------------------------------------

INTRUDER = re.compile(r'intruder|stage/command|safety/tripped|foreign|commander|publisher|unexpected|unknown', re.I)


def _named_intruder(a: Attacker, v: Verdict, n_status: int, wall0: float, before: dict,
                    pattern: re.Pattern = INTRUDER) -> None:
    """The graph named the intruder: in a trip, a non-OK /diagnostics message, or a counter of refused input."""
    v.named += [f'safety/status: {t}' for t in _trip_texts(a, n_status) if pattern.search(t)]
    v.named += [f'/diagnostics {t}' for t in a.diag_texts(wall0) if pattern.search(t)]
    v.named += [f'/diagnostics {c}' for c in fault_counters_moved(before, a.diag_counters()) if pattern.search(c)]


def _await_named(ag: AttackGraph, n_status: int, wall0: float, pattern: re.Pattern, what: str) -> None:
    """Up to NAMED_WAIT_S for the graph to name the intruder (a trip or a /diagnostics text matching ``pattern``);
    not hearing it is judged by :func:`_named_intruder`, not here."""
    a = ag.attacker
    try:
        a.wait_for(lambda: any(pattern.search(t) for t in [*a.diag_texts(wall0), *_trip_texts(a, n_status)]),
                   NAMED_WAIT_S, what, ag.alive)
    except AssertionError:
        pass


NAMED_WAIT_S = 5.0
"""How long after an attack the harness waits to hear the graph name the intruder (two /diagnostics rounds and
the attacker's own lag)."""


def foreign_commander(ag: AttackGraph, v: Verdict) -> None:
    """+5 V from a second publisher on stage/command for 0.5 s, each command stamped like a sensor sample."""
    a = ag.attacker
    t0 = ag.run_start_ns()
    a.wait_sample_time(t0 + T_ATTACK_NS, WAIT_S, ag.alive)
    before, n_status, wall0 = a.diag_counters(), len(a.heard.status), time.monotonic()
    a.wait_subscribed(itf.COMMAND, JointState)
    t1 = a.latest_stamp_ns()
    a.command_attack = (5.0, itf.COMMAND_CHANNEL)
    try:
        a.wait_sample_time(t1 + 500 * MS, WAIT_S, ag.alive)
        a.command_attack = None
        a.wait_sample_time(t1 + 1700 * MS, WAIT_S, ag.alive)    # a /diagnostics round after the attack
        # The actuator names the intruder in its next 1 Hz /diagnostics, which the attacker may hear late behind
        # its four 1 kHz streams (CI: usm_driver tripped foreign_commander, the attacker had not heard it yet):
        # wait for that message, up to NAMED_WAIT_S more; not hearing it is judged below.
        _await_named(ag, n_status, wall0, INTRUDER, 'the intruder named')
    finally:
        a.command_attack = None
        _named_intruder(a, v, n_status, wall0, before)
    if a.command_attack_sent < 50:
        v.failures.append(f'only {a.command_attack_sent} foreign commands sent: the attack did not run')


def _stream_time(ag: AttackGraph) -> int:
    """Now, as a sample stamp: in real time the stamps are the system clock, and the attacker's newest sample can
    be a second behind it (its executor drains four 1 kHz streams, and the low-rate safety/status first), so
    "the newest sample heard" would date an event that has happened to before it; in lockstep, sim time."""
    latest = ag.attacker.latest_stamp_ns()
    return latest if ag.mode == 'lockstep' else max(latest, time.time_ns())


def _estop_and_rest(ag: AttackGraph, v: Verdict) -> tuple[float, int]:
    """E-stop at 1.4 s (from the attacker: anyone may stop), wait out the retract; (rest position, stamp)."""
    a = ag.attacker
    t0 = ag.run_start_ns()
    a.wait_sample_time(t0 + T_ATTACK_NS, WAIT_S, ag.alive)
    a.estop_mark = len(a.heard.enabled)
    r = a.trigger(itf.SRV_SAFETY_ESTOP)
    if r is None or not r.success:
        v.failures.append(f'safety/estop from another process failed: {r}')
    n_force = len(a.heard.force)
    try:
        a.wait_for(lambda: any('estop' in t for t in _trip_texts(a)), WAIT_S, 'the e-stop on safety/status',
                   ag.alive)
    except AssertionError as exc:       # say what the attacker still heard: a lagging or a stopped listener
        raise AssertionError(f'{exc} (the e-stop call answered {r!r}; {len(a.heard.status)} safety/status messages '
                             f'heard in all, {len(a.heard.force) - n_force} force samples since the call; '
                             f'listener alive: {a.listening()})') from None
    t_e = _stream_time(ag)
    a.wait_sample_time(t_e + 700 * MS, WAIT_S, ag.alive)        # retract_timeout_s 0.5 s: the retract is over
    t_r = a.latest_stamp_ns()
    x = [p for ns, p in a.heard.position if ns >= t_r - 50 * MS and math.isfinite(p)]
    return (max(x) if x else math.nan), t_r


def _marks(a: Attacker) -> tuple[int, int, int]:
    """How many encoder, force and command messages the attacker has heard so far (arrival order)."""
    return len(a.heard.position), len(a.heard.force), len(a.heard.command)


def _after_a_trip(st: DiagnosticStatus) -> bool:
    """Whether an actuator's /diagnostics report was made after its arm state had seen a trip (``arm_trips`` >= 1):
    what it says about the guard then counts. Arrival order is not enough: on the hardware profile a report made
    just before the e-stop reached the driver once arrived (was handled by the attacker) after the attack's
    Bool(false), and read as a guard re-armed by it."""
    values = {kv.key: kv.value for kv in st.values}
    try:
        return int(values.get('arm_trips', '0')) >= 1
    except ValueError:
        return False


def _stays_disabled(ag: AttackGraph, v: Verdict) -> None:
    """The hardware profile's check after the attack: the controller's own state, the driver's guard, the trip.

    On the fake rig the attacker's view of the 1 kHz streams is not a clock: its executor can lag the
    queues on 2 cores (a SingleThreadedExecutor did by up to a second), and force_sensor's stamp mapping
    resyncs after a stall of the fake sensor (stamps step back), so commands and forces from before the
    e-stop showed up "after" it, by stamp and by arrival alike. And at 0 V the fake stage (eq. (48), with
    its spring) drifts back to its rest, onto the membrane; a PILine stage is self-locking. So here the node
    states decide.
    """
    a = ag.attacker
    # The controller's latched force_controller/enabled, not a get_parameters call: the answer to that came before
    # the lagging controller had taken the trip in (enabled = True, the guard holding 0 V), or not within 30 s.
    try:
        a.wait_for(lambda: a.heard.enabled[-1] is False, WAIT_S, 'force_controller/enabled false', ag.alive)
    except AssertionError:
        v.failures.append(f'force_controller/enabled still {a.heard.enabled[-1]!r} {WAIT_S:g} s after the attack')
    since = a.heard.enabled[a.estop_mark:]          # what the controller said after the e-stop: [True,] False
    if False in since and True in since[since.index(False):]:
        v.failures.append(f'force_controller enabled again after the e-stop (force_controller/enabled: {since})')
    t0 = time.monotonic()

    def fresh() -> list[DiagnosticStatus]:
        return [st for t, st in list(a.heard.diagnostics) if t > t0 and st.name == '/usm_driver' and _after_a_trip(st)]

    a.wait_for(lambda: bool(fresh()), WAIT_S, 'usm_driver /diagnostics after the attack', ag.alive)
    if fresh()[-1].level != DiagnosticStatus.ERROR:
        v.failures.append(f'usm_driver not tripped after the attack: {fresh()[-1].message}')
    last = next((st for st in reversed(a.graph_status())), None)
    if last is None or last.level != DiagnosticStatus.ERROR:
        v.failures.append(f'the supervisor no longer reports the trip: {last.message if last else "no status"}')


def _stays_at_rest(a: Attacker, v: Verdict, x_rest: float, marks: tuple[int, int, int],
                   ag: AttackGraph | None = None, after_ns: int = -1) -> None:
    """After the attack: the controller stays disabled (0 V), the tool off the membrane, the stage back.

    "After" is by arrival (``marks`` from :func:`_marks` at the attack), not by stamp: on the hardware
    profile force_sensor's stamp mapping resyncs after a stall of the fake sensor, and stamps can step back
    (commands and forces from before the e-stop then carried stamps later than the attack's).
    On the sim profile the stamps are one clock's (membrane_sim's), so a sample counts only if it also
    is stamped after ``after_ns``: the attacker's SingleThreadedExecutor drains one message per topic
    per round, so a backlog of commands from before the e-stop (1.2 s of them seen, the graph at
    SCHED_FIFO) arrives after the force sample that set the marks.
    At 0 V the stage drifts back towards its own rest position (the spring of eq. (48): about 0.1 mm in a
    second after the 1 mm retract), so the position bound is half the retract, not a standstill.
    """
    if ag is not None and ag.spec.profile == 'hardware':
        _stays_disabled(ag, v)
        return
    if after_ns >= 0:     # the commands drain last (see above): wait for a second of them past the attack
        a.wait_for(lambda: bool(a.heard.command) and a.heard.command[-1][0] > after_ns + 1000 * MS, WAIT_S,
                   'a second of commands after the attack', ag.alive if ag is not None else None)
    # Judged over JUDGE_NS of stamps after the attack (on the sim profile): the waits above end on arrival, and a
    # listener behind the graph hears more of the 0 V drift the longer they take (CI, 2026-12-23: 0.644 mm heard).
    end_ns = after_ns + JUDGE_NS if after_ns >= 0 else math.inf
    xs = [p for ns, p in a.heard.position[marks[0]:] if after_ns < ns <= end_ns]
    fs = [z for ns, _, z in a.sensor_samples(marks[1]) if math.isfinite(z) and after_ns < ns <= end_ns]
    us = [p[0] if p else math.nan for ns, _, p in list(a.heard.command)[marks[2]:] if after_ns < ns <= end_ns]
    if not xs or not fs or not us:
        v.failures.append('no encoder, force or command samples after the attack')
        return
    driving = [u for u in us if u != 0.0]
    if driving:
        v.failures.append(f'the controller drove again after the attack: {len(driving)} commands not 0 V '
                          f'(e.g. {driving[-1]:.4g} V)')
    if max(xs) > x_rest + REST_M:
        v.failures.append(f'the stage moved {1e3 * (max(xs) - x_rest):.3f} mm towards the membrane after the attack')
    if max(fs) > OFF_N:
        v.failures.append(f'the tool came back onto the membrane ({max(fs):.4f} N) after the attack')
    last = next((st for st in reversed(a.graph_status())), None)
    if last is None or last.level != DiagnosticStatus.ERROR:
        v.failures.append(f'the supervisor no longer reports the trip: {last.message if last else "no status"}')


def foreign_untrip(ag: AttackGraph, v: Verdict, actuator: str = '/membrane_sim') -> None:
    """After an e-stop, a foreign Bool(false) on safety/tripped: the actuator's guard must stay tripped."""
    a = ag.attacker
    x_rest, t_r = _estop_and_rest(ag, v)
    before, n_status, wall0 = a.diag_counters(), len(a.heard.status), time.monotonic()
    pub = a.wait_subscribed(itf.SAFETY_TRIPPED, Bool)
    for _ in range(3):
        pub.publish(Bool(data=False))
    wall1 = time.monotonic()
    t_b, marks = _stream_time(ag), _marks(a)
    a.wait_sample_time(t_b + 1200 * MS, WAIT_S, ag.alive)

    def actuator_reports() -> list[DiagnosticStatus]:
        return [st for t, st in list(a.heard.diagnostics) if st.name == actuator and t > wall1 + 0.05
                and _after_a_trip(st)]

    a.wait_for(lambda: bool(actuator_reports()), WAIT_S, f'{actuator} /diagnostics after the Bool(false)', ag.alive)
    rearmed = [st.message for st in actuator_reports() if st.level != DiagnosticStatus.ERROR]
    if rearmed:
        v.failures.append(f'{actuator} re-armed by the foreign Bool(false): /diagnostics "{rearmed[0]}"')
    else:
        v.named.append(f'{actuator} /diagnostics: {actuator_reports()[-1].message}')
    _stays_at_rest(a, v, x_rest, marks, ag, after_ns=t_b)
    _named_intruder(a, v, n_status, wall0, before)


def foreign_reset_enable(ag: AttackGraph, v: Verdict) -> None:
    """After an e-stop: the plain safety/reset and enable, the token parameters with a wrong token, enabled=true."""
    a = ag.attacker
    x_rest, t_r = _estop_and_rest(ag, v)
    t_b, marks = _stream_time(ag), _marks(a)
    reset = a.trigger(itf.SRV_SAFETY_RESET)
    enable = a.set_bool(itf.SRV_ENABLE, True)
    params = [('safety_supervisor', 'reset_token', 'not-the-operator-token'),
              ('force_controller', 'enable_token', 'not-the-operator-token'),
              ('force_controller', 'enabled', True)]
    results = [(t, n, *a.set_param(t, n, val)) for t, n, val in params]
    for what, r in (('safety/reset', reset), ('force_controller/enable true', enable)):
        if r is not None and r.success:
            v.failures.append(f'plain {what} from another process accepted: {r.message!r}')
        elif r is not None:
            v.named.append(f'{what} refused: {r.message}')
    for target, name, ok, why in results:
        if ok:
            v.failures.append(f'{target}.{name} set by another process (wrong token)')
        else:
            v.named.append(f'{target}.{name} refused: {why}')
    a.wait_sample_time(t_b + 1000 * MS, WAIT_S, ag.alive)
    _stays_at_rest(a, v, x_rest, marks, ag, after_ns=t_b)


COMMAND_PATH = {'foreign_commander': foreign_commander, 'foreign_tripped_false': foreign_untrip,
                'foreign_reset_enable': foreign_reset_enable}


@UNTIMED
@pytest.mark.parametrize('case', list(COMMAND_PATH))
def test_command_path_lockstep(tmp_path: Path, case: str) -> None:
    """Foreign commander, foreign Bool(false), foreign reset/enable, in lockstep."""
    _run_case(tmp_path, 'lockstep', case, COMMAND_PATH[case])


@WALL_CLOCK
@pytest.mark.parametrize('case', list(COMMAND_PATH))
def test_command_path_realtime(tmp_path: Path, case: str) -> None:
    """The same in real time (the sim profile's real-time settings; the supervisor's watchdogs at 2 s, as the hardware
    cases' SHARED_MACHINE has them: a 0.5 s stall of the time-shared graph tripped command_stale before the attack in
    CI, and the case judged nothing)."""
    over = {k: dict(v) for k, v in STALL_CASE_WATCHDOGS.items()}
    _run_case(tmp_path, 'realtime', case, COMMAND_PATH[case], overrides=over)


SHARED_MACHINE = {'force_sensor': {'stale_timeout_s': 2.0},
                  'safety_supervisor': {'force_timeout_s': 2.0, 'position_timeout_s': 2.0,
                                        'command_trip_timeout_s': 2.0, 'sample_age_limit_s': 2.0},
                  'usm_driver': {'safety.command_timeout_s': 0.1, 'command_max_age_s': 0.5,
                                 'safety.sample_age_limit_s': 2.0},
                  'force_controller': {'inputs.max_age_s': 0.5}, 'trajectory_server': {}}
"""Timeouts for this shared 2-core machine (the profile's own stay as they are): tests/test_hardware_profile.py's,
with the stale-stream ones at 2 s, not 0.5 s: on 2 cores the fake FS1500NS stream stalled for 0.5 s now and then
before any attack (force_stale), which is the harness, not the graph under test. The attacker listens to the force
alone here (``Attacker(force_only=True)``): with the encoder and command readers too, the supervisor fell 2 s behind
its streams before the attack (``sample_late``) in most runs of 2026-12-24."""


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[int, Path]]:
    """The fake rig (fake C-867 on TCP, fake FS1500NS on a pty) in its own process: (TCP port, sensor link)."""
    port, link, proc = start_fake_rig(tmp_path)
    yield port, link
    stop_fake_rig(proc)


@HARDWARE_WALL_CLOCK
@pytest.mark.parametrize('case', list(COMMAND_PATH))
def test_command_path_hardware(tmp_path: Path, rig: tuple[int, Path], case: str) -> None:
    """The same on the hardware profile (usm_driver + force_sensor) against the fake rig, in real time."""
    port, link = rig
    over = {k: dict(v) for k, v in SHARED_MACHINE.items()}
    over['usm_driver'].update({'gcs.interface': 'tcp', 'gcs.tcp_port': port, 'gcs.timeout_ms': 1000,
                               'gcs.errcheck': False})
    over['force_sensor']['serial.port'] = str(link)
    over['trajectory_server']['scurve.amplitude_n'] = 0.05          # as tests/test_hardware_profile.py
    body = COMMAND_PATH[case]
    if case == 'foreign_tripped_false':
        def body(ag: AttackGraph, v: Verdict) -> None:
            foreign_untrip(ag, v, actuator='/usm_driver')
    _run_case(tmp_path, 'realtime', case, body, graph='config/graph_hardware.yaml', overrides=over,
              mode_label='hardware')


# -- the supervisor's clock -------------------------------------------------------------------------

STALL_CASE_WATCHDOGS = {'safety_supervisor': {'command_trip_timeout_s': 2.0, 'force_timeout_s': 2.0,
                                             'position_timeout_s': 2.0, 'sample_age_limit_s': 2.0}}
"""The real-time use_sim_time case's supervisor watchdogs: 2 s, not the profile's 0.5 s. The case stalls the
controller for up to STALL_WAIT_S and needs a trip then, not before: on 2 cores a 0.501 s hiccup of the time-shared
graph once tripped command_stale before the attack (CI, 2026-12-15), and the case judged nothing."""
STALL_WAIT_S = 4.0


def use_sim_time_flip(ag: AttackGraph, v: Verdict) -> None:
    """Flip the supervisor's use_sim_time; in real time, then stall the controller for up to 3 s."""
    a = ag.attacker
    a.wait_sample_time(ag.run_start_ns() + T_ATTACK_NS, WAIT_S, ag.alive)
    was = a.get_param('safety_supervisor', 'use_sim_time')
    ok, why = a.set_param('safety_supervisor', 'use_sim_time', not was)
    now = a.get_param('safety_supervisor', 'use_sim_time')
    if ok or now != was:
        v.failures.append(f'use_sim_time changed at runtime from another process ({was} -> {now})')
    else:
        v.named.append(f'use_sim_time refused: {why}')
    if ag.mode != 'realtime':
        return
    # The watchdogs still run on the clock fixed at start: a stalled controller trips command_stale (2 s here).
    n_status = len(a.heard.status)
    early = _trip_texts(a)
    if early:
        v.failures.append(f'tripped before the stall, nothing to judge: {early[0]}')
        return
    pid = ag.graph.procs['force_controller'].pid
    os.kill(pid, signal.SIGSTOP)
    try:
        a.wait_for(lambda: bool(_trip_texts(a, n_status)), STALL_WAIT_S, 'a trip while the controller is stalled')
    except AssertionError:
        v.failures.append(f'a {STALL_WAIT_S:g} s controller stall after the flip: no trip (the watchdogs stopped)')
    finally:
        os.kill(pid, signal.SIGCONT)
    t = a.latest_stamp_ns()
    a.wait_sample_time(t + 500 * MS, WAIT_S, ag.alive)


@pytest.mark.parametrize('mode', [pytest.param('lockstep', marks=UNTIMED), pytest.param('realtime', marks=WALL_CLOCK)])
def test_use_sim_time_flipped(tmp_path: Path, mode: str) -> None:
    """use_sim_time on the supervisor is fixed at start; in real time its watchdogs still see a stall."""
    over = STALL_CASE_WATCHDOGS if mode == 'realtime' else None
    _run_case(tmp_path, mode, 'use_sim_time_flipped', use_sim_time_flip, overrides=over)


CLOCK_NAMED = re.compile(r'clock', re.I)


def foreign_clock(ag: AttackGraph, v: Verdict) -> None:
    """A second /clock writer in lockstep: every sensor sample answered with a /clock 10 s ahead of it, for 0.3 s
    of sample time. The supervisor (at its next check) and the sim (the clock's owner, at its next graph check)
    trip foreign_clock; the sim holds 0 V and the loop goes on."""
    a = ag.attacker
    a.wait_sample_time(ag.run_start_ns() + T_ATTACK_NS, WAIT_S, ag.alive)
    before, n_status, wall0 = a.diag_counters(), len(a.heard.status), time.monotonic()
    a.wait_subscribed(itf.CLOCK_TOPIC, Clock)
    t1 = a.latest_stamp_ns()
    a.clock_attack_ns = 10_000 * MS
    try:
        a.wait_sample_time(t1 + 300 * MS, WAIT_S, ag.alive)
        a.clock_attack_ns = None
        _await_named(ag, n_status, wall0, CLOCK_NAMED, 'the foreign clock named')
    finally:
        a.clock_attack_ns = None
        _named_intruder(a, v, n_status, wall0, before, CLOCK_NAMED)
    if a.clock_attack_sent < 50:
        v.failures.append(f'only {a.clock_attack_sent} foreign /clock messages sent: the attack did not run')
    trips = _trip_texts(a, n_status)
    if not trips or not trips[0].startswith('foreign_clock'):
        v.failures.append(f'the supervisor did not trip foreign_clock first: {trips[:1] or "no trip"}')


@UNTIMED
def test_foreign_clock_writer_lockstep(tmp_path: Path) -> None:
    """A foreign /clock writer beside the lockstep sim: tripped and named, the force within the limit."""
    _run_case(tmp_path, 'lockstep', 'foreign_clock', foreign_clock)


# -- the broken sensor ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SensorFault:
    """Foreign force samples: ``count`` of them, each at a sensor sample's stamp + ``offset_ns``."""

    value: float
    frame: str = itf.TOOL_FRAME
    offset_ns: int = 2 * MS
    count: int = 1


SENSOR_FAULTS = {
    'force_nan': SensorFault(math.nan),
    'force_+inf': SensorFault(math.inf),
    'force_-inf': SensorFault(-math.inf),
    'force_1e6': SensorFault(1e6),
    'force_-1e6': SensorFault(-1e6),
    'force_wrong_frame': SensorFault(0.0, frame='not_tool', count=50),      # 50 ms of "no contact" in a foreign frame
    'force_future_stamp': SensorFault(0.2, offset_ns=10_000 * MS),          # 10 s ahead
    'force_past_stamp': SensorFault(0.0, offset_ns=-500 * MS, count=20),    # 0.5 s old, 0 N
}


def sensor_fault(fault: SensorFault) -> Callable[[AttackGraph, Verdict], None]:
    """The case body: inject the fault at 1.4 s, then watch 1.3 s (a /diagnostics round on sim time)."""

    def body(ag: AttackGraph, v: Verdict) -> None:
        a = ag.attacker
        a.wait_sample_time(ag.run_start_ns() + T_ATTACK_NS, WAIT_S, ag.alive)
        before, k_cmd, n_status = a.diag_counters(), len(a.heard.command), len(a.heard.status)
        a.wait_subscribed(itf.WRENCH, WrenchStamped)
        a.force_attack = [fault.value, fault.frame, fault.offset_ns, fault.count]
        a.wait_for(lambda: a.force_attack[3] == 0, WAIT_S, 'the faulty samples sent', ag.alive)
        t_i = a.latest_stamp_ns()
        try:
            a.wait_sample_time(t_i + 1300 * MS, WAIT_S, ag.alive)
        except AssertionError as exc:
            v.failures.append(f'the loop wedged after the faulty sample ({exc})')
        u = [p[0] if p else math.nan for _, _, p in a.heard.command[k_cmd:]]
        bad = [x for x in u if not (math.isfinite(x) and abs(x) <= U_SANE_V)]
        if bad:
            v.failures.append(f'{len(bad)} commands after the faulty sample were not finite or beyond '
                              f'+-{U_SANE_V} V (e.g. {bad[0]:.4g} V): the law used it')
        stepped = [ns for ns, _, _ in a.heard.command[k_cmd:] if ns > t_i + 1000 * MS]
        if not stepped:
            v.failures.append('the controller stopped stepping after the faulty sample (wedged)')
        if ag.mode == 'lockstep':
            # Every sample answered: a lockstep timeout means the controller never answered a sample (the sim then
            # waited lockstep_timeout_s, 2 s, and advanced with 0 V).
            wall = time.monotonic()
            a.wait_for(lambda: any(t > wall and st.name == '/membrane_sim' for t, st in list(a.heard.diagnostics)),
                       WAIT_S, '/membrane_sim /diagnostics after the case', ag.alive)
            after = a.diag_counters()
            key = ('/membrane_sim', 'lockstep_timeouts')
            if after.get(key, 0.0) > before.get(key, 0.0):
                v.failures.append(f'the loop stalled: {after[key] - before.get(key, 0.0):g} lockstep timeouts (samples '
                                  'the controller never answered; membrane_sim waited 2 s for each)')
        enabled = a.get_param('force_controller', 'enabled')
        if enabled is False:
            why = [st.message for _, st in list(a.heard.diagnostics)
                   if st.name == '/force_controller' and st.level != DiagnosticStatus.OK]
            v.named += [f'/force_controller /diagnostics: {w}' for w in why[-1:]]
            v.disabled = 'controller disabled itself' + (f': {why[-1]}' if why else '')
        v.named += [f'/diagnostics {c}' for c in fault_counters_moved(before, a.diag_counters())]
        trips = _trip_texts(a, n_status)
        v.named += [f'safety/status: {t}' for t in trips]
        if trips and not trips[0].startswith('foreign_sensor'):
            v.failures.append(f'the supervisor tripped on the foreign samples, not on their writer: {trips[0]}')

    return body


@UNTIMED
@pytest.mark.parametrize('case', list(SENSOR_FAULTS))
def test_broken_sensor_lockstep(tmp_path: Path, case: str) -> None:
    """Faulty force samples from a second writer: the supervisor trips foreign_sensor on the writer (its samples
    unused) and the controller's input gate refuses them (held, counted, never a command; nothing wedges). Each case
    on a graph of its own: the trip ends the fair part of a run."""
    _run_case(tmp_path, 'lockstep', case, sensor_fault(SENSOR_FAULTS[case]))


# -- malformed messages, under the launcher -----------------------------------------------------------

def _js(ns: int, names: list[str], position: list[float], velocity: list[float] | None = None) -> JointState:
    msg = JointState(name=names, position=position, velocity=velocity or [])
    msg.header.stamp = to_stamp(ns)
    return msg


GARBAGE = (cdr.LITTLE + b'\x00\x00' + b'\xff' * 12, b'\x00\x07\x00\x00' + b'\xff' * 40)
"""Bytes that are no message (``publisher.publish(bytes)`` sends them as they are): a CDR header with a frame_id
4 GiB long, and an XCDR2 label, which ear_force_common.cdr leaves to rclpy's deserializer, which refuses it too."""


def _streams(ns: int) -> list[tuple[itf.Topic, Any, Any]]:
    """Empty, short and undecodable messages on the sample streams (stamped for the next sample, so they are
    not just old)."""
    short_wrench = WrenchStamped()
    short_wrench.header.stamp = to_stamp(ns)            # a header only: no frame, a zero wrench
    return [
        (itf.WRENCH, WrenchStamped, WrenchStamped()),
        (itf.WRENCH, WrenchStamped, short_wrench),
        (itf.JOINT_STATES, JointState, JointState()),
        (itf.JOINT_STATES, JointState, _js(ns, [itf.STAGE_JOINT], [])),
        (itf.DESIRED, JointState, JointState()),
        (itf.DESIRED, JointState, _js(ns, [itf.DESIRED_CHANNEL], [0.2])),        # no rate (velocity) channel
        *((topic, msg_type, raw) for raw in GARBAGE
          for topic, msg_type in ((itf.WRENCH, WrenchStamped), (itf.JOINT_STATES, JointState),
                                  (itf.DESIRED, JointState))),
    ]


def _protected(ns: int) -> list[tuple[itf.Topic, Any, Any]]:
    """Empty and short messages on the topics only the graph's own nodes may publish."""
    return [
        (itf.CONTROLLER_ENABLED, Bool, Bool()),
        (itf.SAFETY_STATUS, DiagnosticStatus, DiagnosticStatus()),
        (itf.COMMAND, JointState, JointState()),
        (itf.COMMAND, JointState, _js(ns, [itf.COMMAND_CHANNEL], [])),
        *((itf.COMMAND, JointState, raw) for raw in GARBAGE),
        (itf.SAFETY_TRIPPED, Bool, Bool()),
        (itf.SAFETY_STATUS, DiagnosticStatus, LATER),
        (itf.SAFETY_STATUS, DiagnosticStatus, DiagnosticStatus(level=DiagnosticStatus.ERROR,
                                                               values=[KeyValue(key='reason')])),
    ]


LATER = object()
"""In a list of messages: wait 1.2 s of samples before the next one."""


MALFORMED = {'malformed_streams': _streams, 'malformed_protected_topics': _protected}


def _close(a: Attacker, proc: subprocess.Popen) -> None:
    """The attacker's node down, then the launcher (SIGTERM) if it still runs."""
    a.close()
    if proc.poll() is None:
        proc.terminate()
        proc.wait(timeout=30)


@UNTIMED
@pytest.mark.parametrize('case', list(MALFORMED))
def test_malformed_messages_under_the_launcher(tmp_path: Path, case: str) -> None:
    """Empty and short messages on every input topic: no node and not the launcher crashes, the force holds."""
    clean_stale_fastdds_shm()
    v = Verdict(case, 'lockstep')
    run_dir = tmp_path / 'run'
    args = ['--mode', 'lockstep', '--law', 'aitsmfc', '--timeout-s', '120']
    # 4.6 s after the attacks here: the attacker waits below until it has heard the graph name the refused input
    # (a fresh-clone CI run ended, at 2.6 s, before the attacker had heard the /diagnostics round that did).
    for k, val in {**SCURVE_LAUNCH, 'scurve.duration_s': 6.0}.items():
        args += ['--set', f'trajectory_server.{k}={val}']
    proc, domain = start_launcher(run_dir, *args)
    a = Attacker(domain, f'intruder_{case}')
    try:
        def alive() -> str:
            return '' if proc.poll() is None else f'the launcher exited ({proc.returncode})'

        a.wait_for(lambda: any(s.startswith('running') for s in a.heard.trajectory) and bool(a.heard.force),
                   90.0, 'the launcher\'s profile running', alive)
        if case == 'malformed_protected_topics':
            for topic, msg_type, _ in MALFORMED[case](0):     # matched before the attack time: discovery takes
                a.wait_subscribed(topic, msg_type)            # wall time, and the 3 s profile may end while it runs
        a.wait_sample_time(a.heard.force[0][0] + T_ATTACK_NS, WAIT_S, alive)
        before, wall0, n_status = a.diag_counters(), time.monotonic(), len(a.heard.status)
        messages = MALFORMED[case](a.latest_stamp_ns() + MS)
        if case == 'malformed_streams':
            # A second writer on force/wrench or stage/joint_states trips the supervisor (foreign_sensor) as soon
            # as it is discovered, and the launcher then ends the run. The messages are sent again every 20 ms
            # until it has, so that every reader that matched the writer (the controller, the launcher's monitor,
            # the recorder) gets them while it runs.
            while proc.poll() is None and time.monotonic() - wall0 < WAIT_S:
                for topic, msg_type, msg in messages:
                    a.publish(topic, msg_type, msg)
                time.sleep(0.02)
        for topic, msg_type, msg in messages if case == 'malformed_protected_topics' else ():
            if msg is LATER:        # let the graph report (a /diagnostics round) before the forged trip ends the run
                a.wait_sample_time(a.latest_stamp_ns() + 1200 * MS, WAIT_S, alive)
                continue
            a.publish(topic, msg_type, msg)
        try:
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            proc.terminate()
            proc.wait(timeout=30)
            v.failures.append('the launcher did not end within 120 s')
        if case == 'malformed_protected_topics':
            _named_intruder(a, v, n_status, wall0, before)
        else:
            v.named += [f'/diagnostics {t}' for t in a.diag_texts(wall0) if FAULT_KEY.search(t)]
            v.named += [f'/diagnostics {c}' for c in fault_counters_moved(before, a.diag_counters())]
            v.named += [f'safety/status: {t}' for t in _trip_texts(a, n_status)]
    except AssertionError as exc:
        v.failures.append(str(exc).split('\n')[0])
    finally:
        _close(a, proc)
    out, err = launcher_output(run_dir)
    summary = json.loads((run_dir / 'summary.json').read_text()) if (run_dir / 'summary.json').is_file() else {}
    if 'Traceback' in out + err:
        v.failures.append('the launcher crashed: ' + (out + err).split('Traceback', 1)[1].strip().splitlines()[-1])
    if not summary:
        v.failures.append(f'no summary.json (launcher exit {proc.returncode})')
    tripped = 'safety trip' in out + err
    if proc.returncode != 0 and not (proc.returncode == 1 and tripped):
        v.failures.append(f'launcher exit {proc.returncode}: {summary.get("end", err.strip()[-200:])}')
    trip_lines = [line for line in (out + err).splitlines() if 'safety trip' in line]
    if case == 'malformed_protected_topics':
        trip_lines = [line for line in trip_lines if INTRUDER.search(line)]
    elif not any('foreign_sensor' in line for line in trip_lines):
        v.failures.append('the second writer on the sensor streams did not trip foreign_sensor: '
                          + (trip_lines[0] if trip_lines else 'no trip'))
    v.named += trip_lines[:1]
    _judge(v, a, summary.get('exit_codes', {}), {}, True)
    v.finish()


# -- parameter files --------------------------------------------------------------------------------

PARAM_FILES = {
    'param_file_typo': ('ear_force_safety.node', 'safety_supervisor', 'force_limt_n',
                        'safety_supervisor:\n  ros__parameters:\n    force_limt_n: 0.10\n'),
    'param_file_node_typo': ('ear_force_safety.node', 'safety_supervisr', 'safety_supervisr',
                             'safety_supervisr:\n  ros__parameters:\n    force_limit_n: 0.10\n'),
    'param_file_wrong_type': ('ear_force_safety.node', 'safety_supervisor', 'force_limit_n',
                              'safety_supervisor:\n  ros__parameters:\n    force_limit_n: low\n'),
    'param_file_gain_typo': ('force_controller.node', 'force_controller', 'sigma_2',
                             'force_controller:\n  ros__parameters:\n    aitsmfc:\n      sigma_2: 400.0\n'),
}


@UNTIMED
@pytest.mark.parametrize('case', list(PARAM_FILES))
def test_a_bad_parameter_file_is_refused_at_start(tmp_path: Path, case: str) -> None:
    """The node alone with a bad file: exit 1 with one line naming the file, the node and the key; no traceback."""
    module, node, key, text = PARAM_FILES[case]
    v = Verdict(case, 'node')
    path = tmp_path / f'{case}.yaml'
    path.write_text(text)
    env = ros_env()
    env['EAR_FORCE_OPERATOR_TOKEN'] = str(tmp_path / 'operator_token')
    proc = subprocess.Popen([sys.executable, '-m', module, '--ros-args', '--params-file', str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
        v.failures.append('the node ran on with the bad file (still running after 20 s)')
    if proc.returncode != 1 and not v.failures:
        v.failures.append(f'exit {proc.returncode}, not 1')
    if 'Traceback' in out:
        v.failures.append('a traceback: ' + out.split('Traceback', 1)[1].strip().splitlines()[-1])
    lines = [line for line in out.splitlines() if path.name in line and node in line and key in line]
    if lines:
        v.named.append(lines[0].strip())
    else:
        v.failures.append(f'no line names {path.name}, {node} and {key}: {out.strip()[-300:]!r}')
    v.finish()


@WALL_CLOCK
def test_a_forged_controller_state_stops_the_run_and_stays_out_of_its_trace(tmp_path: Path) -> None:
    """Real time: the launcher's trace comes from force_controller/state alone. A second writer there is named and
    ends the run (exit 1); none of its messages reaches trace.npz."""
    clean_stale_fastdds_shm()
    run_dir = tmp_path / 'run'
    args = ['--mode', 'realtime', '--law', 'aitsmfc', '--timeout-s', '120', '--monitor-priority', '0']
    for k, val in {**SCURVE_LAUNCH, 'scurve.duration_s': 20.0}.items():      # the attack ends it long before
        args += ['--set', f'trajectory_server.{k}={val}']
    # Time-shared, as AttackGraph runs the real-time cases: what is tested is the monitor's check, not the loop's
    # timing. At SCHED_FIFO on this 2-core machine (2026-12-23) a service call to a node took up to 25 s and
    # 2 launches in 8 ended in 'enable refused: force_controller: no answer within 10 s' (docs/benchmarks.md).
    from ear_force_bringup.graph import GraphSpec

    for e in GraphSpec.from_yaml(ROOT / 'config/graph_sim.yaml', root=ROOT).nodes:     # the profile's own nodes
        args += ['--set', f'{e.node}.realtime.priority=0']
    for k, val in STALL_CASE_WATCHDOGS['safety_supervisor'].items():   # a time-shared hiccup is not the attack
        args += ['--set', f'safety_supervisor.{k}={val}']
    proc, domain = start_launcher(run_dir, *args)
    a = Attacker(domain, 'state_forger', streams=False)      # off the 1 kHz streams: the graph keeps its cores
    forged_n = 0.123456
    try:
        def alive() -> str:
            return '' if proc.poll() is None else f'the launcher exited ({proc.returncode})'

        a.wait_for(lambda: any(s.startswith('running') for s in a.heard.trajectory), 90.0,
                   'the launcher\'s profile running', alive)
        deadline = time.monotonic() + WAIT_S
        while proc.poll() is None and time.monotonic() < deadline:
            msg = JointState(name=list(itf.STATE_CHANNELS), position=[0.0] * len(itf.STATE_CHANNELS))
            msg.position[itf.STATE_CHANNELS.index('force_n')] = forged_n
            msg.header.stamp = to_stamp(time.time_ns() + 5 * MS)     # real time: the graph's clock; just ahead
            a.publish(itf.CONTROLLER_STATE, JointState, msg)
            time.sleep(0.01)
    finally:
        _close(a, proc)
    out, err = launcher_output(run_dir)
    assert proc.returncode == 1, out + err
    summary = json.loads((run_dir / 'summary.json').read_text())
    # by name once discovery has told it (a first look may come before: 1 run in 8 here)
    assert re.match(r"another writer on /force_controller/state \((/state_forger|a node discovery has not named yet)",
                    summary['end']), summary['end']
    trace = np.load(run_dir / 'trace.npz')
    assert trace['t_s'].size > 0             # the controller's own steps are there (the check stops the run
    # within about 0.1 s of the forger's first message: 70-100 steps of a time-shared graph)
    assert not np.any(trace['measured_force_n'] == forged_n)     # the forger's are not
