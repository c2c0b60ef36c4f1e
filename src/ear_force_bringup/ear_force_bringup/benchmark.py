"""Graph timing benchmark: real time and lockstep, both process layouts, both executors.

Usage::

    python -m ear_force_bringup.benchmark [--seconds 10] [--out docs/benchmarks-graph.md] [--live [--pairs N]]

First the machine's floor (a bare Python 1 kHz loop on absolute deadlines, with the default
scheduler and with SCHED_FIFO + a frozen gc; for the lockstep rows also a bare rclpy ping-pong,
:mod:`ear_force_bringup.pingpong`, in one process and in two), then the launcher for every combination; prints
(and with ``--out`` writes) a Markdown table: in real time the share of controller steps on time (gap
<= 1.5 ms), sensor-to-command latency p50/p99, CPU of the whole graph; in
lockstep the steps per wall second. ``--live``: each graph row once more with the live view serving
(``launch --live``) and a Foxglove client subscribed to every channel (``ear_force_live.client``), right
after the row without it, so the two read against each other. ``--live --pairs N``: N such pairs per
graph row, in alternated order (the view first in every second pair), then the paired differences (with
the view minus without; the run is the unit) with their 95 % Student-t intervals: two rows of the same
kind differ on a shared machine by more than the effect asked about. A benchmark, not a test: it asserts
nothing, its numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(mode: str, compose: bool, executor: str, seconds: float, extra: list[str], live: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--mode', mode, '--executor', executor,
               '--run-dir', tmp, '--set', f'trajectory_server.scurve.duration_s={seconds}', *extra]
        if compose:
            cmd.append('--compose')
        client = None
        if live:
            from ear_force_live.channels import CHANNELS
            from ear_force_live.client import FoxgloveClient, free_port

            port = free_port()
            cmd += ['--live', '--set', f'live.port={port}']
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if live:
            client = FoxgloveClient(f'ws://127.0.0.1:{port}', [c.topic for c in CHANNELS])
        try:
            _, err = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        summary = Path(tmp) / 'summary.json'
        if not summary.is_file():
            return {'error': err[-500:]}
        out = json.loads(summary.read_text())
        out['exit'] = proc.returncode
        if client is not None:
            client.thread.join(timeout=10)
            out['live_messages'] = sum(len(v) for v in client.received.values())
            out['live_error'] = repr(client.error) if client.error else ''
        return out


FLOOR_LOOP = r"""
import gc, json, os, sys, time
seconds, rt = float(sys.argv[1]), sys.argv[2] == 'rt'
note = ''
if rt:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        gc.collect(); gc.freeze(); gc.disable()
    except (PermissionError, OSError) as exc:
        note = f'SCHED_FIFO refused ({exc}); rtprio in /etc/security/limits.d'
period = 1_000_000
n = int(seconds * 1000)
wake, gaps = [], []
deadline = time.monotonic_ns() + period
last = None
for _ in range(n):
    delay = deadline - time.monotonic_ns()
    if delay > 0:
        time.sleep(delay * 1e-9)
    now = time.monotonic_ns()
    wake.append(now - deadline)
    if last is not None:
        gaps.append(now - last)
    last = now
    deadline += period
wake.sort()
on_time = sum(g <= 1_500_000 for g in gaps) / len(gaps)
print(json.dumps({'on_time_fraction': on_time, 'wake_p50_ms': wake[len(wake) // 2] * 1e-6,
                  'wake_p99_ms': wake[int(len(wake) * 0.99)] * 1e-6, 'wake_max_ms': wake[-1] * 1e-6,
                  'gaps': sum(g > 1_500_000 for g in gaps), 'note': note}))
"""
"""The machine's floor: a bare Python loop on absolute 1 ms deadlines (no ROS), in its own process;
``rt``: SCHED_FIFO priority 50 and the garbage collector frozen, as a real-time node would."""


def floor(seconds: float, rt: bool) -> dict:
    """Run :data:`FLOOR_LOOP` for ``seconds``; its on-time share and wake-up lateness."""
    proc = subprocess.run([sys.executable, '-c', FLOOR_LOOP, str(seconds), 'rt' if rt else 'default'],
                          capture_output=True, text=True, timeout=seconds + 60)
    return json.loads(proc.stdout) if proc.returncode == 0 else {'error': proc.stderr[-300:]}


def pingpong_floor(seconds: float, processes: int) -> dict:
    """:mod:`ear_force_bringup.pingpong` for ``seconds``, both ends in one process or in two; its round trips per
    wall second (lockstep's floor: a step is a round trip)."""
    cmd = [sys.executable, '-m', 'ear_force_bringup.pingpong', f'{seconds:g}']
    echo = subprocess.Popen([*cmd, 'echo'], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True) if processes == 2 else None
    try:
        proc = subprocess.run([*cmd, 'ping' if echo else 'one'], capture_output=True, text=True,
                              timeout=seconds + 60)
    finally:
        if echo is not None:
            echo.terminate()
            try:
                echo.wait(timeout=10)
            except subprocess.TimeoutExpired:
                echo.kill()
                echo.wait()
    try:
        return json.loads(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {'error': (proc.stderr or proc.stdout)[-300:] or f'exit {proc.returncode}'}


PAIRED = (('steps on time [points]', lambda s: 100 * s['timing']['on_time_fraction']),
          ('latency p99 [ms]', lambda s: s['timing']['latency_p99_ms']),
          ('graph CPU [% of a core]', lambda s: s['cpu_percent_graph']))
"""The figures ``--pairs`` compares, each read from a run's summary."""


def paired_differences(pairs: list[dict[bool, dict]]) -> list[str]:
    """Lines for N pairs of summaries ({False: without the view, True: with it}): for each figure of
    :data:`PAIRED`, the mean difference (with - without) and its 95 % Student-t interval
    (``scipy.stats.ttest_rel``), over the pairs in which both runs exited 0 with their figures."""
    import numpy as np
    from scipy import stats

    ok = [p for p in pairs if all(p[v].get('exit') == 0 and p[v].get('timing') and 'cpu_percent_graph' in p[v]
                                  for v in (False, True))]
    lines = [f'{len(ok)} of {len(pairs)} pairs complete (both runs exit 0)']
    if len(ok) < 2:
        return lines + ['fewer than 2 complete pairs: no interval']
    for label, get in PAIRED:
        with_view, without = [get(p[True]) for p in ok], [get(p[False]) for p in ok]
        diff = np.subtract(with_view, without)
        ci = stats.ttest_rel(with_view, without).confidence_interval(0.95)
        mean, sd = float(diff.mean()), float(diff.std(ddof=1))
        lines.append(f'{label}: with the view - without = {mean:+.3f} (sd {sd:.3f}; 95 % t interval '
                     f'{ci.low:+.3f} .. {ci.high:+.3f}); without {min(without):.2f}-{max(without):.2f}')
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='graph_benchmark', description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='S-curve length per run')
    ap.add_argument('--out', default=None)
    ap.add_argument('--realtime-clock', default='timer', choices=('timer', 'thread'),
                    help="membrane_sim's realtime_clock (its default: timer)")
    ap.add_argument('--only', action='append', default=None, metavar='MODE:LAYOUT:EXECUTOR',
                    help='run only these graph rows, e.g. realtime:nodes:events or lockstep:one:single '
                    '(repeatable; the floor rows always run)')
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='passed to the launcher for every graph row (e.g. force_controller.realtime.priority=0)')
    ap.add_argument('--live', action='store_true',
                    help='each graph row also with the live view serving a subscribed Foxglove client')
    ap.add_argument('--pairs', type=int, default=0, metavar='N',
                    help='with --live: N pairs per graph row in alternated order, then the paired differences '
                    'with their 95 %% t intervals (N >= 2)')
    ap.add_argument('--monitor-priority', type=int, default=None, choices=range(0, 99), metavar='0-98',
                    help="the launcher's --monitor-priority for every real-time row (default: the launcher's)")
    args = ap.parse_args(argv)
    if args.pairs and (not args.live or args.pairs < 2):
        ap.error('--pairs N needs --live and N >= 2')
    only = None if args.only is None else {tuple(o.split(':')) for o in args.only}
    rows = [f'{time.strftime("%Y-%m-%d")}, {os.cpu_count()} cores, AITSMFC on a {args.seconds:g} s S-curve, '
            f'membrane_sim realtime_clock = {args.realtime_clock}'
            + (f', {" ".join(args.set)}' if args.set else '')
            + (f', monitor at priority {args.monitor_priority}' if args.monitor_priority is not None else '') + '.',
            '',
            '| mode | layout | executor | steps on time (gap <= 1.5 ms) | gaps > 1.5 ms | latency p50 / p99 / max [ms] '
            '| graph CPU [% of a core] | steps per wall s | exit |', '|---|---|---|---|---|---|---|---|---|']
    extra = ['--set', f'membrane_sim.realtime_clock={args.realtime_clock}']
    if args.monitor_priority is not None:
        extra += ['--monitor-priority', str(args.monitor_priority)]
    for rt in (False, True):                  # the floor first: every graph row reads against it
        f = floor(args.seconds, rt)
        label = 'SCHED_FIFO 50, gc frozen' if rt else 'default scheduler'
        if 'error' in f:
            rows.append(f'| floor | bare 1 kHz loop, {label} | — | failed: {f["error"][-100:]!r} | | | | | |')
        else:
            rows.append(f'| floor | bare 1 kHz loop, {label}{" (" + f["note"] + ")" if f["note"] else ""} | — | '
                        f'{100 * f["on_time_fraction"]:.2f} % | {f["gaps"]} | wake-up {f["wake_p50_ms"]:.3f} / '
                        f'{f["wake_p99_ms"]:.3f} / {f["wake_max_ms"]:.1f} | — | — | 0 |')
        print(rows[-1], flush=True)
    floors: dict[bool, float] = {}
    """Lockstep's floor, round trips per wall second, by layout (True: one process)."""
    if only is None or any(o[0] == 'lockstep' for o in only):
        for compose in (True, False):
            f = pingpong_floor(args.seconds, 1 if compose else 2)
            label = f'lockstep: bare rclpy ping-pong, {"one process" if compose else "two processes"}'
            if 'error' in f:
                rows.append(f'| floor | {label} | events | failed: {f["error"][-100:]!r} | | | | | |')
            else:
                floors[compose] = f['round_trips_per_s']
                rows.append(f'| floor | {label} | events | — | — | — | — | {f["round_trips_per_s"]:.0f} | 0 |')
            print(rows[-1], flush=True)
    summary: dict[str, list[str]] = {}
    for mode in ('realtime', 'lockstep'):
        for compose in (True, False):
            for executor in ('events', 'single'):
                # realtime_clock is a real-time parameter: membrane_sim in lockstep does not declare it, and a
                # node refuses an override it does not declare (one line, exit 1).
                if only is not None and (mode, 'one' if compose else 'nodes', executor) not in only:
                    continue
                pairs: list[dict[bool, dict]] = []
                for i in range(max(1, args.pairs)):
                    order = (True, False) if i % 2 else (False, True)      # the view first in every second pair
                    pair: dict[bool, dict] = {}
                    for live in order if args.live else (False,):
                        sets = [a for kv in args.set for a in ('--set', kv)]
                        s = pair[live] = _run(mode, compose, executor, args.seconds,
                                              (extra if mode == 'realtime' else []) + sets, live)
                        layout = 'one process' if compose else 'one process per node'
                        if live:
                            layout += (f' + live view ({s.get("live_messages", 0)} messages to the client'
                                       f'{", " + s["live_error"][:60] if s.get("live_error") else ""})')
                        if args.pairs:
                            layout += f', pair {i + 1}'
                        rows.append(_row(mode, layout, executor, s, floors.get(compose)))
                        print(rows[-1], flush=True)
                    pairs.append(pair)
                if args.pairs:
                    name = f'{mode}, {"one process" if compose else "one process per node"}, {executor}'
                    summary[name] = paired_differences(pairs)
    for name, lines in summary.items():
        rows += ['', f'**The live view, {name}:** ' + '; '.join(lines) + '.']
        print(rows[-1], flush=True)
    text = '\n'.join(rows) + '\n'
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


def _row(mode: str, layout: str, executor: str, s: dict, floor_steps: float | None = None) -> str:
    """One graph row of the table from a run's summary; ``floor_steps``: lockstep's floor for its layout (round
    trips per wall second), the steps read as a share of it."""
    if 'error' in s:
        return f'| {mode} | {layout} | {executor} | failed: {s["error"][-120:]!r} | | | | | |'
    t = s.get('timing') or {}
    on_time = f'{100 * t["on_time_fraction"]:.2f} %' if t else '—'
    gaps = str(t.get('gaps_over_1.5ms', '—')) if t else '—'
    lat = f'{t["latency_p50_ms"]:.2f} / {t["latency_p99_ms"]:.2f} / {t["latency_max_ms"]:.1f}' if t else '—'
    cpu = f'{s.get("cpu_percent_graph", float("nan")):.0f}'
    steps = s.get('steps_per_wall_s', 0)
    share = f' ({100 * steps / floor_steps:.0f} % of the floor)' if mode == 'lockstep' and floor_steps else ''
    return (f'| {mode} | {layout} | {executor} | {on_time} | {gaps} | {lat} | {cpu} | '
            f'{steps:.0f}{share} | {s["exit"]}'
            + (f' ({str(s.get("end", ""))[:90]})' if s['exit'] else '') + ' |')


if __name__ == '__main__':
    raise SystemExit(main())
