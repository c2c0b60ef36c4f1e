"""Offline simulation speed: simulated seconds per wall second, single runs and batches.

Usage::

    python -m force_analysis.benchmark [--out docs/benchmarks-offline.md]

Prints (and with ``--out`` writes) a Markdown table with the machine it ran
on. A benchmark, not a test: it asserts nothing and its numbers depend on the
machine and its load. Aims (issue 2): a single run at least 50x real time, a
batch at least 2000 run-seconds per wall second on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ear_force_common.machine import cpu_model
from force_controller.laws import LAW_LABELS, LAW_NAMES
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import SCurve

from .runner import WORKERS, run_batch, run_one


def _single(law: str, seconds: float, repeats: int) -> float:
    plant = PlantParams.from_file()
    profile = SCurve(duration_s=seconds)
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_one(law, profile, plant, seed=0)
        best = min(best, time.perf_counter() - t0)
    return seconds / best


def _batch(n: int, seconds: float, first_seed: int = 0) -> float:
    """Wall time of one vectorised batch of n AITSMFC runs (the most expensive law)."""
    plant = PlantParams.from_file()
    profile = SCurve(duration_s=seconds)
    t0 = time.perf_counter()
    run_batch('aitsmfc', profile, plant, list(range(first_seed, first_seed + n)))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(prog='benchmark', description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0, help='simulated seconds per run (S-curve)')
    ap.add_argument('--out', default=None, help='also write the Markdown here')
    args = ap.parse_args(argv)
    lines = [f'Machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, '
             f'numpy {np.__version__}; {time.strftime("%Y-%m-%d")}. Runs: S-curve, {args.seconds:g} s '
             'simulated, 1 kHz control, 10 kHz plant.', '',
             '| what | result |', '|---|---|']
    for law in LAW_NAMES:
        speed = _single(law, args.seconds, repeats=3)
        lines.append(f'| single run, {LAW_LABELS[law]}, one process | {speed:.0f}x real time |')
        print(lines[-1], flush=True)
    for n in (256, 1024):
        wall = _batch(n, args.seconds)
        lines.append(f'| batch of {n} AITSMFC runs, one process | '
                     f'{n * args.seconds / wall:.0f} run-s per wall-s |')
        print(lines[-1], flush=True)
    cores = os.cpu_count() or 1
    for n in (256, 1024):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=cores, mp_context=WORKERS) as pool:
            list(pool.map(_batch, [n] * cores, [args.seconds] * cores, [i * n for i in range(cores)]))
        wall = time.perf_counter() - t0
        lines.append(f'| {cores} processes x batch of {n} AITSMFC runs | '
                     f'{cores * n * args.seconds / wall:.0f} run-s per wall-s |')
        print(lines[-1], flush=True)
    text = '\n'.join(lines) + '\n'
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
