"""Run an experiment matrix (laws x profiles x seeds) on the simulated graph, one bag per run.

Usage::

    python -m ear_force_bringup.experiment config/experiments/paper.yaml [--mode lockstep|realtime]
        [--bag-dir bags] [--out out/experiments] [--compose] [--only LAW/CASE ...] [--fresh-graph]

By default every cell runs against ONE running graph
(:mod:`ear_force_bringup.session`): for each cell the runner sets the
controller's law and gains and the profile through the nodes' parameters,
resets the controller and the simulated plant (seed) through their services,
opens a bag on the session's recorder, starts the profile, waits for it to
end and closes the bag. One bag per run, named ``<date>_<law>_<case>_s<seed>_<mode>``, under
``bags/``. In lockstep a cell is the offline runner's run for that seed, bit
for bit. ``--fresh-graph`` instead starts a whole new graph per cell with
``ear_force_bringup.launch --record`` (slower; each cell then also gets the
launcher's own summary). A progress bar shows the cell and the elapsed time;
at the end every bag is analysed (``force_analysis.analyze``) into
``<out>/<name>/`` with the Table II layout and ``report.html``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from ear_force_common.params import ParamError

if TYPE_CHECKING:
    from .graph import GraphSpec


@dataclass(frozen=True)
class Cell:
    """One run of the matrix."""

    law: str
    case: str
    seed: int
    profile: dict[str, Any]
    gains: dict[str, Any]

    @property
    def key(self) -> str:
        return f'{self.law}/{self.case}/s{self.seed}'


def load_matrix(path: str | Path) -> tuple[str, str, list[Cell]]:
    """(name, mode, cells) from an experiment file; raises ParamError naming the problem."""
    from force_controller.laws import LAWS, law_schema
    from trajectory_server.profiles import make_profile

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ParamError(f'{path}: cannot read the experiment ({exc})') from None
    if not isinstance(doc, dict):
        raise ParamError(f'{path}: not an experiment file')
    for key in ('laws', 'profiles'):
        if not doc.get(key):
            raise ParamError(f'{path}: "{key}" is missing or empty')
    cells = []
    for law in doc['laws']:
        if law not in LAWS:
            raise ParamError(f'{path}: law {law!r} is unknown; allowed: {", ".join(LAWS)}')
        gains = dict((doc.get('gains') or {}).get(law, {}))
        law_schema(law).resolve(gains)                    # fail before the first run, not in the middle
        for case, profile in doc['profiles'].items():
            try:
                make_profile(profile)
            except ParamError as exc:
                raise ParamError(f'{path}: profile {case}: {exc}') from None
            for seed in doc.get('seeds', [0]):
                cells.append(Cell(law, case, int(seed), dict(profile), gains))
    return str(doc.get('name', path.stem)), str(doc.get('mode', 'lockstep')), cells


def _launch_args(cell: Cell, mode: str, name: str, bag_dir: Path, run_dir: Path, compose: bool) -> list[str]:
    args = ['--mode', mode, '--law', cell.law, '--seed', str(cell.seed), '--record', '--bag-dir', str(bag_dir),
            '--run-dir', str(run_dir), '--name', name]
    for k, v in cell.profile.items():
        args += ['--set', f'trajectory_server.{k}={v}']
    for k, v in cell.gains.items():
        args += ['--set', f'force_controller.{cell.law}.{k}={v}']
    if compose:
        args.append('--compose')
    return args


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns 0 when every cell finished, 1 otherwise."""
    ap = argparse.ArgumentParser(prog='experiment', description=__doc__.split('\n')[0])
    ap.add_argument('matrix', help='experiment file (config/experiments/*.yaml)')
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), help='override the file\'s mode')
    ap.add_argument('--bag-dir', default='bags')
    ap.add_argument('--out', default='out/experiments')
    ap.add_argument('--compose', action='store_true')
    ap.add_argument('--only', action='append', metavar='LAW/CASE', help='run only these cells')
    ap.add_argument('--fresh-graph', action='store_true', help='a new graph per cell instead of one running graph')
    ap.add_argument('--graph', default='config/graph_sim.yaml', help='graph profile (one running graph)')
    ap.add_argument('--set', action='append', metavar='NODE.PARAM=VALUE',
                    help='a node parameter for the whole session, e.g. usm_driver.gcs.device=/dev/ttyUSB1')
    ap.add_argument('--live', action='store_true',
                    help='serve the runs to the Foxglove app on ws://127.0.0.1:8765 (ear_force_live; '
                         '--set live.port=N)')
    args = ap.parse_args(argv)
    try:
        name, mode, cells = load_matrix(args.matrix)
    except ParamError as exc:
        print(f'experiment: {exc}', file=sys.stderr)
        return 2
    mode = args.mode or mode
    if args.only:
        cells = [c for c in cells if f'{c.law}/{c.case}' in args.only or c.key in args.only]
    stamp = time.strftime('%Y%m%d-%H%M%S')
    logs = Path('log') / 'experiments' / f'{stamp}_{name}'
    bags: list[Path] = []
    failed: list[str] = []
    t0 = time.monotonic()
    try:
        spec, base = _session_sets(args)
    except ParamError as exc:                     # a --set for a node the graph does not run: before any run
        print(f'experiment: {exc}', file=sys.stderr)
        return 2
    if not args.fresh_graph:
        failed += _run_live(args, mode, cells, stamp, logs, bags, name, spec, base)
    else:
        failed += _run_fresh(args, mode, cells, stamp, logs, bags, name)
    print(f'{len(bags)} of {len(cells)} runs recorded in {time.monotonic() - t0:.0f} s under {args.bag_dir}/')
    for f in failed:
        print(f'FAILED {f}', file=sys.stderr)
    if bags:
        from force_analysis import analyze

        out = Path(args.out) / f'{stamp}_{name}'
        analyze.main([*map(str, bags), '--out', str(out)])
        short = lockstep_bags_short(out / 'analysis.json')
        for f in short:
            print(f'FAILED {f}', file=sys.stderr)
        failed += short
    return 0 if not failed else 1


def lockstep_bags_short(analysis_json: Path) -> list[str]:
    """The lockstep runs whose bag lacks samples on a 1 kHz stream (analyze's ``missing_by_stream``), one line each:
    in lockstep every stream holds every sample, so those are samples the recorder never got and the run is not the
    offline one (as the launcher fails such a run, ear_force_bringup.summary.bag_lost_in_lockstep)."""
    if not analysis_json.is_file():
        return []
    out = []
    for row in json.loads(analysis_json.read_text()):
        gaps = {k: n for k, n in (row.get('missing_by_stream') or {}).items() if n}
        if row.get('mode') == 'lockstep' and gaps:
            out.append(f'{row["bag"]}: the bag lacks samples ({", ".join(f"{k} {n}" for k, n in gaps.items())}): '
                       'the recorder never got them')
    return out


def _session_sets(args: argparse.Namespace) -> tuple[GraphSpec, dict[str, dict[str, object]]]:
    """The graph profile and the session's ``--set`` items by node, each checked against it (ParamError naming it)."""
    from .graph import GraphSpec
    from .launch import _parse_set, check_set_node

    spec = GraphSpec.from_yaml(args.graph, root=Path.cwd())
    base: dict[str, dict[str, object]] = {}
    for item in args.set or []:
        node, key, value = _parse_set(item)
        check_set_node(spec, node, f'--set {item}', True, bool(args.live))   # every cell is recorded
        base.setdefault(node, {})[key] = value
    return spec, base


def _run_live(args: argparse.Namespace, mode: str, cells: list[Cell], stamp: str, logs: Path, bags: list[Path],
              name: str, spec: GraphSpec, base: dict[str, dict[str, object]]) -> list[str]:
    """Every cell on one running graph (see ear_force_bringup.session), of the graph profile ``spec``."""
    from tqdm import tqdm

    from .session import run_cells

    failed: list[str] = []
    t0 = time.monotonic()
    with tqdm(total=len(cells), unit='run', file=sys.stderr, desc=name) as bar:
        def done(cell: Cell, bag: Path | None, why: str) -> None:
            if bag is not None:
                bags.append(bag)
            else:
                failed.append(f'{cell.key}: {why} (logs {logs})')
            bar.update()
            bar.set_postfix_str(f'{cell.key} done, {time.monotonic() - t0:.0f} s')

        codes = run_cells(spec, mode, cells,
                          lambda c: Path(args.bag_dir) / f'{stamp}_{c.law}_{c.case}_s{c.seed}_{mode}',
                          logs, args.compose, done, base, live=bool(args.live))
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        failed.append(f'graph node exit codes {bad} (logs {logs / "graph"})')
    return failed


def _run_fresh(args: argparse.Namespace, mode: str, cells: list[Cell], stamp: str, logs: Path, bags: list[Path],
               name: str) -> list[str]:
    """A new graph per cell, through the launcher."""
    from tqdm import tqdm

    failed: list[str] = []
    t0 = time.monotonic()
    with tqdm(total=len(cells), unit='run', file=sys.stderr, desc=name) as bar:
        for cell in cells:
            run_name = f'{stamp}_{cell.law}_{cell.case}_s{cell.seed}_{mode}'
            bar.set_postfix_str(f'{cell.key}, {time.monotonic() - t0:.0f} s')
            run_dir = logs / run_name
            run_dir.mkdir(parents=True, exist_ok=True)
            # The session's graph profile and --set items (checked before the first cell), then the cell's own
            # parameters, which the launcher applies last.
            session = [a for item in args.set or [] for a in ('--set', item)]
            cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--graph', args.graph, *session,
                   *_launch_args(cell, mode, run_name, Path(args.bag_dir), run_dir, args.compose)]
            if args.live:                              # a new view per cell, with the session's live.* settings
                cmd.append('--live')
            with (run_dir / 'launch.out').open('w') as out:
                rc = subprocess.call(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            bag = Path(args.bag_dir) / run_name
            if rc == 0 and bag.is_dir():
                bags.append(bag)
            else:
                failed.append(f'{cell.key} (exit {rc}, log {run_dir / "launch.out"})')
            bar.update()
    return failed


if __name__ == '__main__':
    raise SystemExit(main())
