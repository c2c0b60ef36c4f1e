"""Graph timing benchmark: real time and lockstep, both process layouts, both executors.

Usage::

    python -m ear_force_bringup.benchmark [--seconds 10] [--out docs/benchmarks-graph.md]

Runs the launcher for every combination and prints (and with ``--out`` writes)
a Markdown table: in real time the share of controller steps on time (gap
<= 1.5 ms), sensor-to-command latency p50/p99, CPU of the whole graph; in
lockstep the steps per wall second. A benchmark, not a test: it asserts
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


def _run(mode: str, compose: bool, executor: str, seconds: float, extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--mode', mode, '--executor', executor,
               '--run-dir', tmp, '--set', f'trajectory_server.scurve.duration_s={seconds}', *extra]
        if compose:
            cmd.append('--compose')
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        summary = Path(tmp) / 'summary.json'
        if not summary.is_file():
            return {'error': proc.stderr[-500:]}
        out = json.loads(summary.read_text())
        out['exit'] = proc.returncode
        return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='graph_benchmark', description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='S-curve length per run')
    ap.add_argument('--out', default=None)
    ap.add_argument('--realtime-clock', default='timer', choices=('timer', 'thread'))
    args = ap.parse_args(argv)
    rows = [f'{time.strftime("%Y-%m-%d")}, {os.cpu_count()} cores, AITSMFC on a {args.seconds:g} s S-curve, '
            f'membrane_sim realtime_clock = {args.realtime_clock}.', '',
            '| mode | layout | executor | steps on time (gap <= 1.5 ms) | gaps > 1.5 ms | latency p50 / p99 / max [ms] '
            '| graph CPU [% of a core] | steps per wall s | exit |', '|---|---|---|---|---|---|---|---|---|']
    extra = ['--set', f'membrane_sim.realtime_clock={args.realtime_clock}']
    for mode in ('realtime', 'lockstep'):
        for compose in (True, False):
            for executor in ('events', 'single'):
                s = _run(mode, compose, executor, args.seconds, extra)
                layout = 'one process' if compose else '3 processes'
                if 'error' in s:
                    rows.append(f'| {mode} | {layout} | {executor} | failed: {s["error"][-120:]!r} | | | | | |')
                    print(rows[-1], flush=True)
                    continue
                t = s.get('timing') or {}
                on_time = f'{100 * t["on_time_fraction"]:.2f} %' if t else '—'
                gaps = str(t.get('gaps_over_1.5ms', '—')) if t else '—'
                lat = (f'{t["latency_p50_ms"]:.2f} / {t["latency_p99_ms"]:.2f} / {t["latency_max_ms"]:.1f}'
                       if t else '—')
                cpu = f'{s.get("cpu_percent_graph", float("nan")):.0f}'
                rows.append(f'| {mode} | {layout} | {executor} | {on_time} | {gaps} | {lat} | {cpu} | '
                            f'{s.get("steps_per_wall_s", 0):.0f} | {s["exit"]} |')
                print(rows[-1], flush=True)
    text = '\n'.join(rows) + '\n'
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
