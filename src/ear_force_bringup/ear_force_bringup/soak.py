"""A real-time soak of the simulated graph: the paper's profiles and ``hold``, over and over, counting trips.

Usage::

    python -m ear_force_bringup.soak [--minutes 30] [--matrix config/experiments/paper.yaml]
        [--laws pi,aitsmfc] [--keep-bags] [--out log/soak] [--compose]

Issue 13's "zero spontaneous trips with the defaults" on the running graph: one
real-time sim graph (``config/graph_sim.yaml``, mode ``realtime``) runs cell
after cell through :class:`ear_force_bringup.session.Session`, the experiment
runner's machinery. The cells are every law of the matrix on each of its
profiles (the paper's S-curve and 0.2/0.5/1 Hz sines) and on ``hold`` (the
trajectory_server's defaults: 0.2 N, reached by its ramp), cycled until
``--minutes`` have passed (the cell running then is finished). Every parameter
is the default: nothing is relaxed for the soak.

A cell that trips ends with the session's "safety trip: <reason>"; the
session then clears the trip and enables the controller with the operator
token (:mod:`ear_force_safety.operator`, through ``Session.run_cell``) before
the next cell, so one trip does not end the soak. A trip while the graph
stands idle between cells counts too (row "(between cells)"). Three cells in a
row that cannot run at all (a refused reset, a refused enable) end the soak.

Each cell is recorded (the session always records); the bag
is deleted after a clean cell and kept after a trip or another failure
(``--keep-bags`` keeps all), under ``<out>/<date>/bags``.

It prints one line per cell (elapsed time, cell, result), a summary per
profile, and a final line::

    soak: 0 trips in 212 cells (30.1 min, real time); Intel(R) Xeon(R) ...; 2 cores; 2026-12-14 21:03 UTC

Exit status: 0 with no trip and no failed cell, 1 otherwise, 130 on Ctrl-C.
Not part of CI (it is meant to run for half an hour); its result goes in
docs/safety.md with date and machine.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ear_force_common.params import ParamError, load_ros_params

HOLD_CASE = 'hold'
BETWEEN = '(between cells)'
"""The row of trips that happened while the graph stood idle between two cells."""
MAX_FAILURES_IN_A_ROW = 3
"""Cells that could not run (not trips: a refused reset, a recorder that did not start) before the soak gives up."""


@dataclass(frozen=True)
class SoakCell:
    """One cell of the soak: what :meth:`Session.run_cell` needs."""

    law: str
    case: str
    profile: dict[str, Any]
    gains: dict[str, Any]
    seed: int = 0


def soak_cells(matrix: Path, laws: list[str] | None, root: Path) -> list[SoakCell]:
    """Every law of the matrix on each of its profiles and on ``hold`` (the trajectory_server file's hold).

    Raises:
        ParamError: the matrix or the trajectory_server file cannot be read, or a law is unknown.
    """
    from .experiment import load_matrix

    _, _, cells = load_matrix(matrix)
    traj = load_ros_params(root / 'config' / 'trajectory_server.yaml', 'trajectory_server')
    hold = {'profile': 'hold', **{k: v for k, v in traj.items() if k.startswith('hold.')}}
    chosen = laws or list(dict.fromkeys(c.law for c in cells))
    known = {c.law for c in cells}
    unknown = [law for law in chosen if law not in known]
    if unknown:
        raise ParamError(f'{matrix}: --laws {",".join(unknown)} not in the matrix (it has {", ".join(sorted(known))})')
    out: list[SoakCell] = []
    for law in chosen:
        law_cells = [c for c in cells if c.law == law]
        gains = law_cells[0].gains if law_cells else {}
        out += [SoakCell(c.law, c.case, dict(c.profile), dict(c.gains)) for c in law_cells]
        out.append(SoakCell(law, HOLD_CASE, dict(hold), dict(gains)))
    return out


def machine() -> str:
    """The CPU model and core count."""
    from ear_force_common.machine import cpu_model

    return f'{cpu_model()}; {os.cpu_count()} cores'


def run(args: argparse.Namespace) -> int:
    """The soak; returns the exit status."""
    from .graph import GraphSpec
    from .session import Session

    root = Path(args.root).resolve()
    cells = soak_cells(Path(args.matrix), args.laws.split(',') if args.laws else None, root)
    stamp = time.strftime('%Y%m%d-%H%M%S')
    out = Path(args.out) / stamp
    bag_dir = out / 'bags'
    bag_dir.mkdir(parents=True, exist_ok=True)
    spec = GraphSpec.from_yaml(root / args.graph, root=root)
    session = Session(spec, 'realtime', out / 'graph', compose=args.compose)
    trips: Counter[str] = Counter()
    runs: Counter[str] = Counter()
    failures: list[str] = []
    reasons: list[str] = []
    limit_s = args.minutes * 60.0
    t0 = time.monotonic()
    n = 0
    status = 0
    layout = 'one process' if args.compose else 'one process per node'
    print(f'soak: {len(cells)} cells per cycle ({", ".join(sorted({c.case for c in cells}))}; laws '
          f'{", ".join(dict.fromkeys(c.law for c in cells))}), real time, '
          f'{layout}, for {args.minutes:g} min; logs in {out}',
          flush=True)
    in_a_row = 0
    counted = ''           # the latched trip already counted (a refused reset leaves it latched)
    try:
        session.start()
        while time.monotonic() - t0 < limit_s:
            cell = cells[n % len(cells)]
            n += 1
            key = f'{cell.law}/{cell.case}'
            bag = bag_dir / f'{n:04d}_{cell.law}_{cell.case}'
            latched = session.monitor.safety if session.monitor is not None else ''
            if latched and latched != counted:
                # A trip while no cell ran (the idle graph between cells): spontaneous too. run_cell resets it.
                counted = latched
                trips[BETWEEN] += 1
                reasons.append(f'{BETWEEN}: safety trip: {session.monitor.safety}')
                print(f'[{_elapsed(t0)}]      {BETWEEN:<22} TRIP: {session.monitor.safety}', flush=True)
            runs[cell.case] += 1
            result = 'ok'
            try:
                info = session.run_cell(cell.law, cell.gains, cell.profile, cell.seed, bag)
                result = f'ok ({info["commands"]} commands, {info["wall_s"]:.1f} s)'
                in_a_row = 0
                if not args.keep_bags:
                    shutil.rmtree(bag, ignore_errors=True)
            except RuntimeError as exc:
                why = str(exc)
                if why.startswith('safety trip'):
                    counted = session.monitor.safety if session.monitor is not None else ''
                    trips[cell.case] += 1
                    reasons.append(f'{key}: {why}')
                    result = f'TRIP: {why} (bag {bag})'
                    in_a_row = 0                  # the session stopped the tripped cell's profile
                else:
                    failures.append(f'{key}: {why}')
                    result = f'FAILED: {why}'
                    in_a_row += 1
            print(f'[{_elapsed(t0)}] {n:4d} {key:<22} {result}', flush=True)
            if session.graph.failed():
                failures.append(f'graph node exited: {session.graph.failed()}')
                break
            if in_a_row >= MAX_FAILURES_IN_A_ROW:
                failures.append(f'{in_a_row} cells in a row could not run: the soak stops')
                break
            if in_a_row:
                session._spin(1.0)              # a refused reset: give the cause a second to go
    except KeyboardInterrupt:
        status = 130
    except RuntimeError as exc:
        failures.append(f'session: {exc}')
    finally:
        codes = session.stop()
    bad = {k: c for k, c in codes.items() if c != 0}
    if bad:
        failures.append(f'graph node exit codes {bad}')
    minutes = (time.monotonic() - t0) / 60.0
    rows = [f'{case} {trips[case]} trips in {runs[case]}' for case in sorted(runs)]
    if trips[BETWEEN]:
        rows.append(f'{BETWEEN} {trips[BETWEEN]} trips')
    print('soak: per profile: ' + ', '.join(rows), flush=True)
    for r in reasons:
        print(f'  trip  {r}', flush=True)
    for f in failures:
        print(f'  FAILED {f}', flush=True)
    if session.recorder_teardown:
        print(f'  the recorder closed every bag, then hung in its teardown (stopped, exit {session.recorder_teardown}; '
              'not a failure)', flush=True)
    total = sum(trips.values())
    print(f'soak: {total} trips in {n} cells{f", {len(failures)} failures" if failures else ""} '
          f'({minutes:.1f} min, real time, {layout}); '
          f'{machine()}; '
          f'{time.strftime("%Y-%m-%d %H:%M %Z")}', flush=True)
    if status:
        return status
    return 0 if total == 0 and not failures else 1


def _elapsed(t0: float) -> str:
    s = int(time.monotonic() - t0)
    return f'{s // 60:3d}:{s % 60:02d}'


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='soak', description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=30.0, help='how long to cycle (default 30)')
    ap.add_argument('--matrix', default='config/experiments/paper.yaml', help='laws and profiles to cycle through')
    ap.add_argument('--laws', help='comma-separated subset of the matrix\'s laws (default: all)')
    ap.add_argument('--graph', default='config/graph_sim.yaml', help='graph profile (real time)')
    ap.add_argument('--root', default='.', help='workspace root')
    ap.add_argument('--out', default='log/soak', help='logs and the bags of tripped cells go to OUT/<date>/')
    ap.add_argument('--keep-bags', action='store_true', help='keep every cell\'s bag, not only the tripped ones')
    ap.add_argument('--compose', action='store_true',
                    help="the graph's nodes in one process (the launcher's --compose), not one process per node")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.minutes <= 0:
        print('soak: --minutes must be > 0', file=sys.stderr)
        return 2
    try:
        return run(args)
    except ParamError as exc:
        print(f'soak: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
