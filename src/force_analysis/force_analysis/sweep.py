"""Sweeps: a grid or random design over plant parameters, gains, laws, profiles and seeds, on Dask.

Usage::

    python -m force_analysis.sweep config/sweeps/stiffness_damping.yaml              # a LocalCluster, 2 workers
    python -m force_analysis.sweep config/sweeps/NAME.yaml --workers 1 --out out/sweeps
    python -m force_analysis.sweep config/sweeps/NAME.yaml --scheduler tcp://HOST:8786  # a cluster you run

A sweep file (``config/sweeps/*.yaml``) names the laws, the profiles (trajectory_server
parameters), the seeds and the dimensions: plant parameters by their ROS names in
``config/membrane_sim.yaml`` (``membrane.stiffness``) and law gains as ``<law>.<param>``
(``aitsmfc.sigma2``; they vary only the runs of that law). A dimension is a list of
values, ``{scale: [..]}`` (factors of the file's value), or ``{range: [lo, hi], n: N, log:
bool}``. ``design: grid`` runs every combination; ``design: random`` draws ``samples``
points uniformly in each dimension's range (log-uniform with ``log: true``) from the
file's ``seed``. Every point is checked (``PlantParams.validate``, the law's schema)
before anything runs: a bad value is one line naming the file and the dimension.

The runs go to Dask as tasks of up to ``batch_size`` runs of one law on one profile
(and one value of each integer plant parameter, which shapes the simulation), each
task one call of the vectorised runner with the plant and gain values as arrays
(``force_analysis.runner.run_batch``: a member of a batch is bit for bit the run
alone, ``tests/test_sweep.py``). So the numbers depend on nothing but the sweep file:
not on the number of workers, nor on the order tasks finish. Each finished task is
written at once to ``<out>/<name>/parts/<task>.parquet``; a sweep that is stopped and
started again runs only the missing tasks. At the end, ``results.parquet`` (one row
per run: the dimensions, e_rms, e_max and e_std in the profile's statistics window
[N], ``stable``, ``claim``) and ``manifest.json`` (the sweep file, its hash, the git
commit, the library versions, the tasks, the run count and the time).

``stable``: the error stays finite and below ``UNSTABLE_N`` (0.1 N, half the paper's
amplitude: :mod:`force_analysis.sensitivity`'s criterion) over the window. ``claim``:
stable and within the paper's claim for AITSMFC, e_rms <= 2.5 % and e_max <= 9 % of
the profile's amplitude.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ear_force_common.params import ParamError

UNSTABLE_N = 0.1
"""A run whose |error| reaches this in the window is unstable (the sensitivity study's criterion) [N]."""
CLAIM_RMS, CLAIM_MAX = 0.025, 0.09
"""The paper's claim for AITSMFC: e_rms <= 2.5 % and e_max <= 9 % of the amplitude."""
DEFAULT_BATCH = 1024
TOP_KEYS = {'name', 'design', 'samples', 'seed', 'laws', 'profiles', 'seeds', 'plant', 'gains', 'batch_size',
            'plant_file', 'description'}
METRICS = ('e_rms_n', 'e_max_n', 'e_std_n', 'stable', 'claim')


@dataclass(frozen=True)
class Dimension:
    """One swept parameter: its name (``membrane.stiffness``, ``aitsmfc.sigma2``), its grid values, its range."""

    name: str
    values: tuple[float, ...]
    lo: float
    hi: float
    log: bool = False


@dataclass(frozen=True)
class Sweep:
    """A sweep file, read and checked."""

    name: str
    design: str
    laws: tuple[str, ...]
    profiles: dict[str, dict[str, Any]]
    seeds: tuple[int, ...]
    plant: tuple[Dimension, ...]
    gains: tuple[Dimension, ...]
    samples: int
    seed: int
    batch_size: int
    plant_file: str | None
    source: str
    text: str

    @property
    def digest(self) -> str:
        """The sweep file's hash: a resumed sweep must be the same sweep."""
        return hashlib.sha256(self.text.encode()).hexdigest()[:16]

    def gains_of(self, law: str) -> tuple[Dimension, ...]:
        """The gain dimensions that vary ``law``'s runs."""
        return tuple(d for d in self.gains if d.name.split('.', 1)[0] == law)

    def points(self, law: str) -> list[dict[str, float]]:
        """Every design point of ``law``'s runs: dimension name -> value, in a fixed order."""
        dims = (*self.plant, *self.gains_of(law))
        if not dims:
            return [{}]
        if self.design == 'grid':
            return [dict(zip([d.name for d in dims], combo, strict=True))
                    for combo in itertools.product(*(d.values for d in dims))]
        rng = np.random.default_rng(self.seed)          # one draw for the sweep: the same points for every law
        drawn = {d.name: _draw(rng, d, self.samples) for d in self.plant}
        for d in self.gains_of(law):                    # a gain's draw is its own: other laws' gains do not shift it
            drawn[d.name] = _draw(np.random.default_rng([self.seed, _stable_hash(d.name)]), d, self.samples)
        return [{k: v[i] for k, v in drawn.items()} for i in range(self.samples)]


def _stable_hash(text: str) -> int:
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16)


def _draw(rng: np.random.Generator, d: Dimension, n: int) -> list[float]:
    u = rng.random(n)
    if d.log:
        return [float(v) for v in np.exp(np.log(d.lo) + u * (np.log(d.hi) - np.log(d.lo)))]
    return [float(v) for v in d.lo + u * (d.hi - d.lo)]


def _dimension(where: str, name: str, spec: Any, base: float | None) -> Dimension:
    def bad(why: str) -> ParamError:
        return ParamError(f'{where}: {name}: {why}')

    def number(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise bad(f'{v!r} is not a finite number')
        return float(v)

    if isinstance(spec, list):
        values = tuple(number(v) for v in spec)
        log = False
    elif isinstance(spec, dict) and set(spec) == {'scale'}:
        if base is None:
            raise bad('scale needs a value in the plant file to scale; give values or a range')
        values = tuple(base * number(v) for v in spec['scale'])
        log = False
    elif isinstance(spec, dict) and 'range' in spec and set(spec) <= {'range', 'n', 'log'}:
        r = spec['range']
        if not (isinstance(r, list) and len(r) == 2):
            raise bad(f'range must be [lo, hi], got {r!r}')
        lo, hi = number(r[0]), number(r[1])
        log = bool(spec.get('log', False))
        n = spec.get('n', 5)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise bad(f'n must be a positive integer, got {n!r}')
        if not lo < hi or (log and lo <= 0):
            raise bad(f'range [{lo:g}, {hi:g}] must rise{" and be positive (log)" if log else ""}')
        values = tuple(float(v) for v in (np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)))
    else:
        raise bad(f'expected a list of values, {{scale: [...]}} or {{range: [lo, hi], n: N, log: bool}}, got {spec!r}')
    if not values:
        raise bad('no values')
    return Dimension(name, values, min(values), max(values), log)


def read_yaml(path: str | Path, what: str) -> tuple[Any, str]:
    """(parsed document, text) of a YAML file; ParamError in one line naming the file and ``what`` it is."""
    path = Path(path)
    try:
        text = path.read_text()
        return yaml.safe_load(text), text
    except (OSError, yaml.YAMLError) as exc:
        raise ParamError(f'{path}: cannot read the {what} ({exc})') from None


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file (every design point is validated); ParamError with one line otherwise."""
    doc, text = read_yaml(path, 'sweep file')
    return sweep_from_doc(doc, text, Path(path))


def sweep_from_doc(doc: Any, text: str, path: Path) -> Sweep:
    """A sweep from a parsed file (``text``: its text, for the hash; ``path``: for messages). See :func:`load_sweep`."""
    from force_controller.laws import LAW_NAMES, law_schema
    from membrane_sim.plant import PlantParams
    from trajectory_server.profiles import make_profile

    if not isinstance(doc, dict):
        raise ParamError(f'{path}: not a sweep file (expected a mapping)')
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise ParamError(f'{path}: unknown key(s) {unknown}; known: {", ".join(sorted(TOP_KEYS))}')
    design = doc.get('design', 'grid')
    if design not in ('grid', 'random'):
        raise ParamError(f'{path}: design {design!r}: grid or random')
    laws = tuple(doc.get('laws') or ('aitsmfc',))
    for law in laws:
        if law not in LAW_NAMES:
            raise ParamError(f'{path}: laws: unknown law {law!r}; known: {", ".join(LAW_NAMES)}')
    profiles = doc.get('profiles') or {'scurve': {'profile': 'scurve'}}
    if not isinstance(profiles, dict):
        raise ParamError(f'{path}: profiles: expected name -> trajectory_server parameters')
    for key, params in profiles.items():
        try:
            make_profile(dict(params))
        except (ParamError, TypeError, ValueError) as exc:
            raise ParamError(f'{path}: profiles: {key}: {exc}') from None
    seeds = doc.get('seeds', [0])
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)):
        raise ParamError(f'{path}: seeds: expected a list of integers, got {seeds!r}')
    plant_file = doc.get('plant_file')
    base = PlantParams.from_file(plant_file)
    flat = base.as_flat()
    plant = []
    for name, spec in (doc.get('plant') or {}).items():
        if name not in flat:
            import difflib

            close = difflib.get_close_matches(name, list(flat), n=1)
            raise ParamError(f'{path}: plant: unknown plant parameter {name!r}'
                             + (f' (did you mean {close[0]!r}?)' if close else ''))
        plant.append(_dimension(f'{path}: plant', name, spec, float(flat[name])))
    gains = []
    for name, spec in (doc.get('gains') or {}).items():
        law, _, param = name.partition('.')
        if law not in laws:
            raise ParamError(f'{path}: gains: {name!r} must be <law>.<param> with a law of this sweep ({laws})')
        schema = law_schema(law)
        if param not in schema.names():
            raise ParamError(f'{path}: gains: {law} has no parameter {param!r}; it has {", ".join(schema.names())}')
        gains.append(_dimension(f'{path}: gains', name, spec, float(schema.defaults()[param])))
    samples = int(doc.get('samples', 64))
    batch = doc.get('batch_size', DEFAULT_BATCH)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ParamError(f'{path}: batch_size must be a positive integer, got {batch!r}')
    sweep = Sweep(str(doc.get('name') or path.stem), design, laws, {k: dict(v) for k, v in profiles.items()},
                  tuple(seeds), tuple(plant), tuple(gains), samples, int(doc.get('seed', 0)), batch,
                  plant_file, str(path), text)
    for law in laws:                                   # every point valid before anything runs
        schema = law_schema(law)
        for point in sweep.points(law):
            try:
                plant_of(base, point)
                schema.resolve({k.split('.', 1)[1]: v for k, v in point.items() if k.startswith(law + '.')})
            except (ParamError, ValueError) as exc:
                raise ParamError(f'{path}: the point {point} is not valid: {exc}') from None
    return sweep


def plant_of(base: Any, point: Mapping[str, float]) -> Any:
    """The PlantParams of one design point (validated)."""
    flat = base.as_flat()
    changes = {k: v for k, v in point.items() if k in flat}
    if not changes:
        return base
    return type(base).from_flat({**flat, **changes})


INTEGER_FIELDS = ('actuator.delay_samples', 'sensor.adc_bits', 'timing.substeps', 'timing.sample_time_s')
"""Plant parameters that shape the simulation itself (buffer lengths, loop counts): one value per batch."""


@dataclass(frozen=True)
class Task:
    """One batch: runs ``first`` .. of one law on one profile; each member a design point and a seed."""

    key: str
    law: str
    profile: str
    profile_params: dict[str, Any]
    runs: tuple[int, ...]
    points: tuple[dict[str, float], ...]
    seeds: tuple[int, ...]
    plant_file: str | None


def tasks(sweep: Sweep) -> list[Task]:
    """Every run of the sweep, numbered in a fixed order (law, profile, point, seed), cut into tasks."""
    out: list[Task] = []
    run = 0
    for law in sweep.laws:
        points = sweep.points(law)
        for prof, params in sweep.profiles.items():
            members = [(run + i, p, s) for i, (p, s) in enumerate(itertools.product(points, sweep.seeds))]
            run += len(members)
            groups: dict[tuple[float, ...], list[tuple[int, dict[str, float], int]]] = {}
            for m in members:
                groups.setdefault(tuple(m[1].get(k, math.nan) for k in INTEGER_FIELDS), []).append(m)
            for gi, group in enumerate(groups.values()):
                for ci in range(0, len(group), sweep.batch_size):
                    chunk = group[ci:ci + sweep.batch_size]
                    out.append(Task(f'{law}-{prof}-{gi:02d}-{ci // sweep.batch_size:04d}', law, prof, params,
                                    tuple(m[0] for m in chunk), tuple(m[1] for m in chunk),
                                    tuple(m[2] for m in chunk), sweep.plant_file))
    return out


def run_task(task: Task) -> dict[str, list[Any]]:
    """Run one task (one call of the vectorised runner); returns its columns: run, law, profile, seed, the
    dimensions and the metrics."""
    from membrane_sim.plant import PlantParams
    from trajectory_server.profiles import make_profile

    from .metrics import error_stats
    from .runner import run_batch
    from .traces import stats_window

    base = PlantParams.from_file(task.plant_file)
    n = len(task.runs)
    names = sorted({k for p in task.points for k in p})
    flat = base.as_flat()
    plant_changes: dict[str, Any] = {}
    gains: dict[str, Any] = {}
    for name in names:
        values = np.array([p[name] for p in task.points], dtype=float)
        if name in flat:
            field = name.replace('.', '_')
            if name in INTEGER_FIELDS:
                plant_changes[field] = type(getattr(base, field))(values[0])     # one per task (tasks())
            else:
                plant_changes[field] = values
        else:
            gains[name.split('.', 1)[1]] = values
    plant = dataclasses.replace(base, **plant_changes) if plant_changes else base   # arrays: validated per point
    profile = make_profile(dict(task.profile_params))
    res = run_batch(task.law, profile, plant, list(task.seeds), law_params=gains or None)
    window = stats_window(task.profile_params)[:2]
    err = res.error_n if res.error_n.ndim == 2 else res.error_n[:, None]
    amp = float(profile.describe().get('amplitude_n', 0.2))
    nan = float('nan')
    stats: dict[str, list[Any]] = {m: [] for m in METRICS}
    for j in range(n):
        try:                                         # the paper tool's statistics, on this run's 1-D error
            st = error_stats(res.t_s, np.ascontiguousarray(err[:, j]), window)
        except ValueError:                           # not finite in the window: diverged
            st = None
        stable = st is not None and st.e_max < UNSTABLE_N
        stats['e_rms_n'].append(st.e_rms if st else nan)
        stats['e_max_n'].append(st.e_max if st else nan)
        stats['e_std_n'].append(st.e_std if st else nan)
        stats['stable'].append(bool(stable))
        stats['claim'].append(bool(stable and st.e_rms <= CLAIM_RMS * amp and st.e_max <= CLAIM_MAX * amp))
    nan = float('nan')
    cols: dict[str, list[Any]] = {'run': list(task.runs), 'task': [task.key] * n, 'law': [task.law] * n,
                                  'profile': [task.profile] * n, 'seed': list(task.seeds)}
    for name in names:
        cols[name] = [p.get(name, nan) for p in task.points]
    cols.update(stats)
    return cols


def _write_part(path: Path, cols: dict[str, list[Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = path.with_suffix('.tmp')
    pq.write_table(pa.table(cols), tmp)
    tmp.replace(path)                                  # a part is there whole or not at all (resume)


def _git_commit() -> str:
    try:
        return subprocess.run(['git', 'rev-parse', 'HEAD'], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parent).stdout.strip() or 'unknown'
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {'python': sys.version.split()[0]}
    for name in ('numpy', 'dask', 'distributed', 'pyarrow'):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = 'not installed'
    return out


def run_sweep(sweep: Sweep, out_dir: Path, workers: int = 2, scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run the sweep's missing tasks on Dask; write results.parquet and manifest.json; returns the manifest.

    Args:
        out_dir: the sweep's folder (``parts/`` inside holds one file per finished task).
        workers: LocalCluster worker processes (one thread each) when no ``scheduler`` is given.
        scheduler: a running Dask scheduler's address (``tcp://HOST:8786``).
        progress: called as ``progress(runs_done, runs_total)``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = out_dir / 'parts'
    parts.mkdir(parents=True, exist_ok=True)
    manifest_path = out_dir / 'manifest.json'
    if manifest_path.is_file():
        old = json.loads(manifest_path.read_text())
        if old.get('sweep_hash') != sweep.digest:
            raise ParamError(f'{out_dir} holds another sweep (hash {old.get("sweep_hash")}, this file '
                             f'{sweep.digest}): give another --out, or delete it to start over')
    all_tasks = tasks(sweep)
    total = sum(len(t.runs) for t in all_tasks)
    todo = [t for t in all_tasks if not (parts / f'{t.key}.parquet').is_file()]
    done_runs = total - sum(len(t.runs) for t in todo)
    t0 = time.monotonic()
    manifest: dict[str, Any] = {
        'sweep': sweep.name, 'sweep_file': sweep.source, 'sweep_hash': sweep.digest, 'sweep_text': sweep.text,
        'git_commit': _git_commit(), 'versions': _versions(), 'runs': total, 'tasks': len(all_tasks),
        'batch_size': sweep.batch_size, 'resumed_tasks': len(all_tasks) - len(todo), 'ran_tasks': len(todo),
        'scheduler': scheduler or f'LocalCluster({workers} workers)', 'status': 'running'}
    manifest_path.write_text(json.dumps(manifest, indent=2) + '\n')
    if progress is not None:
        progress(done_runs, total)
    if todo:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host='127.0.0.1',
                                   dashboard_address=None)
        client = Client(scheduler or cluster)
        try:
            futures = client.map(run_task, todo, key=[f'sweep-{sweep.digest}-{t.key}' for t in todo], pure=False)
            for fut in as_completed(futures):
                cols = fut.result()
                key = cols['task'][0]
                _write_part(parts / f'{key}.parquet', cols)
                done_runs += len(cols['run'])
                if progress is not None:
                    progress(done_runs, total)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    tables = [pq.read_table(parts / f'{t.key}.parquet') for t in all_tasks]
    table = pa.concat_tables(tables, promote_options='default')
    table = table.sort_by('run')
    if table.num_rows != total or table.column('run').to_pylist() != list(range(total)):
        raise RuntimeError(f'{out_dir}: the parts hold {table.num_rows} runs, the sweep has {total}')
    pq.write_table(table, out_dir / 'results.parquet')
    manifest.update(status='complete', seconds=round(time.monotonic() - t0, 1),
                    summary=summary(table.to_pydict()))
    manifest_path.write_text(json.dumps(manifest, indent=2) + '\n')
    return manifest


def summary(cols: Mapping[str, Sequence[Any]]) -> dict[str, dict[str, float]]:
    """Per law and profile: the share of runs that stay stable and that meet the paper's claim."""
    out: dict[str, dict[str, float]] = {}
    keys = sorted(set(zip(cols['law'], cols['profile'], strict=True)))
    for law, prof in keys:
        idx = [i for i, (a, b) in enumerate(zip(cols['law'], cols['profile'], strict=True)) if (a, b) == (law, prof)]
        out[f'{law}/{prof}'] = {'runs': len(idx),
                                'stable_share': sum(bool(cols['stable'][i]) for i in idx) / len(idx),
                                'claim_share': sum(bool(cols['claim'][i]) for i in idx) / len(idx)}
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns 0 when the sweep completed."""
    ap = argparse.ArgumentParser(prog='sweep', description=__doc__.split('\n')[0])
    ap.add_argument('sweep', help='sweep file (config/sweeps/*.yaml)')
    ap.add_argument('--out', default='out/sweeps', help='where the sweep folder goes (default out/sweeps)')
    ap.add_argument('--workers', type=int, default=2, help='LocalCluster worker processes (default 2)')
    ap.add_argument('--scheduler', help='a running Dask scheduler (tcp://HOST:8786) instead of a LocalCluster')
    args = ap.parse_args(argv)
    if args.workers < 1:
        print('sweep: --workers must be at least 1', file=sys.stderr)
        return 2
    try:
        sweep = load_sweep(args.sweep)
    except ParamError as exc:
        print(f'sweep: {exc}', file=sys.stderr)
        return 2
    from tqdm import tqdm

    out_dir = Path(args.out) / sweep.name
    bar = tqdm(total=1, unit='run', file=sys.stderr, desc=sweep.name)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        manifest = run_sweep(sweep, out_dir, args.workers, args.scheduler, progress)
    except ParamError as exc:
        bar.close()
        print(f'sweep: {exc}', file=sys.stderr)
        return 2
    bar.close()
    print(f'{manifest["runs"]} runs in {manifest["tasks"]} tasks ({manifest["resumed_tasks"]} resumed) in '
          f'{manifest["seconds"]:g} s: {out_dir / "results.parquet"}')
    for key, s in manifest['summary'].items():
        print(f'  {key}: stable {100 * s["stable_share"]:.0f} %, within the paper\'s claim '
              f'{100 * s["claim_share"]:.0f} % of {s["runs"]} runs')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
