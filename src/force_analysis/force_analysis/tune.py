"""A fair comparison: each law's gains tuned with Optuna on a robust objective, then judged on held-out runs.

Usage::

    python -m force_analysis.tune config/tuning/robust.yaml                      # every law of the file
    python -m force_analysis.tune config/tuning/robust.yaml --law aitsmfc --trials 20

A tuning file is a sweep file (:mod:`force_analysis.sweep`, ``design: random``: its ``plant``
dimensions and ``seed`` draw the perturbed plants, its ``seeds`` are the tuning seeds) with a
``tuning:`` section: ``trials``, ``sampler_seed`` (Optuna's TPE sampler), ``eval_seeds`` and
``eval_plant_seed`` (the held-out runs: other seeds *and* another draw of plants; a tuning seed
among the evaluation seeds is refused), and per law the gains to tune with their ranges
(``{range: [lo, hi], log: true}``).

Objective (lower is better), over every tuning run (perturbed plant x seed) of every profile:
the mean of e_rms / A + e_max / (4 A) in the profile's statistics window, A the amplitude; an
unstable run (|e| >= 0.1 N or not finite) counts 1.25. Table I's gains are the first trial, so the
tuned gains are never worse than Table I on the tuning runs. Each trial is one vectorised batch
per profile (:func:`force_analysis.sweep.run_task`).

Out: ``config/tuned/<law>.yaml`` (a ROS 2 parameter file of force_controller with the tuned gains:
``--params-file`` it after ``config/force_controller.yaml``, or ``launch --set``) and
``<out>/<name>/report.md``: Table I against tuned on the held-out runs, per law and profile, the
unit of comparison the run (mean e_rms, e_max, the share within the paper's claim, and the paired
sign of the difference per run).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common.params import ParamError

from .sweep import Dimension, Sweep, Task, _dimension, read_yaml, run_task, sweep_from_doc

UNSTABLE_COST = 1.25
"""The objective's value for an unstable run: as bad as an error of the amplitude."""
TUNING_KEYS = {'trials', 'sampler_seed', 'eval_seeds', 'eval_plant_seed', 'gains'}


@dataclass(frozen=True)
class Tuning:
    """A tuning file, read and checked."""

    sweep: Sweep
    trials: int
    sampler_seed: int
    eval_seeds: tuple[int, ...]
    eval_plant_seed: int
    gains: dict[str, tuple[Dimension, ...]]


def load_tuning(path: str | Path) -> Tuning:
    """Read and check a tuning file; ParamError with one line otherwise."""
    from force_controller.laws import law_schema

    path = Path(path)
    doc, text = read_yaml(path, 'tuning file')
    if not isinstance(doc, dict) or not isinstance(doc.get('tuning'), dict):
        raise ParamError(f'{path}: not a tuning file (a sweep file with a tuning: section)')
    section = doc.pop('tuning')
    unknown = sorted(set(section) - TUNING_KEYS)
    if unknown:
        raise ParamError(f'{path}: tuning: unknown key(s) {unknown}; known: {", ".join(sorted(TUNING_KEYS))}')
    if doc.get('design', 'grid') != 'random':
        raise ParamError(f'{path}: design must be random (the perturbed plants are a random draw)')
    sweep = sweep_from_doc(doc, text, path)
    eval_seeds = tuple(section.get('eval_seeds') or ())
    if not eval_seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in eval_seeds):
        raise ParamError(f'{path}: tuning: eval_seeds must be a list of integers')
    overlap = sorted(set(eval_seeds) & set(sweep.seeds))
    if overlap:
        raise ParamError(f'{path}: tuning: eval_seeds {overlap} are also tuning seeds: never evaluate on the seeds '
                         'you tuned on')
    eval_plant_seed = int(section.get('eval_plant_seed', sweep.seed + 1))
    if eval_plant_seed == sweep.seed:
        raise ParamError(f'{path}: tuning: eval_plant_seed must differ from seed (another draw of plants)')
    gains: dict[str, tuple[Dimension, ...]] = {}
    for law, specs in (section.get('gains') or {}).items():
        if law not in sweep.laws:
            raise ParamError(f'{path}: tuning: gains: {law!r} is not a law of this file ({sweep.laws})')
        schema = law_schema(law)
        dims = []
        for name, spec in (specs or {}).items():
            if name not in schema.names():
                raise ParamError(f'{path}: tuning: gains: {law} has no parameter {name!r}')
            d = _dimension(f'{path}: tuning: gains: {law}', name, spec, float(schema.defaults()[name]))
            if d.lo == d.hi:
                raise ParamError(f'{path}: tuning: gains: {law}.{name}: give a range to tune in')
            dims.append(d)
        gains[law] = tuple(dims)
    missing = [law for law in sweep.laws if not gains.get(law)]
    if missing:
        raise ParamError(f'{path}: tuning: gains: no gains to tune for {missing}')
    trials = int(section.get('trials', 40))
    if trials < 1:
        raise ParamError(f'{path}: tuning: trials must be at least 1')
    return Tuning(sweep, trials, int(section.get('sampler_seed', 0)), eval_seeds, eval_plant_seed, gains)


def _tasks(sweep: Sweep, law: str, gains: Mapping[str, float], seeds: Sequence[int], plant_seed: int) -> list[Task]:
    """One task per profile: every perturbed plant (drawn from ``plant_seed``) x ``seeds``, with ``gains``."""
    plants = replace(sweep, seed=plant_seed).points(law)
    members = [({**p, **{f'{law}.{k}': float(v) for k, v in gains.items()}}, s) for p in plants for s in seeds]
    return [Task(f'{law}-{prof}', law, prof, params, tuple(range(len(members))), tuple(m[0] for m in members),
                 tuple(m[1] for m in members), sweep.plant_file)
            for prof, params in sweep.profiles.items()]


def cost(cols: Mapping[str, Sequence[Any]], amplitude_n: float) -> list[float]:
    """The objective's value per run (:data:`UNSTABLE_COST` for an unstable one)."""
    out = []
    for rms, mx, ok in zip(cols['e_rms_n'], cols['e_max_n'], cols['stable'], strict=True):
        out.append(rms / amplitude_n + mx / (4 * amplitude_n) if ok else UNSTABLE_COST)
    return out


def _amplitude(params: Mapping[str, Any]) -> float:
    from trajectory_server.profiles import make_profile

    return float(make_profile(dict(params)).describe().get('amplitude_n', 0.2))


def evaluate(sweep: Sweep, law: str, gains: Mapping[str, float], seeds: Sequence[int],
             plant_seed: int) -> dict[str, dict[str, list[Any]]]:
    """Per profile the columns of run_task for ``gains`` on (plants from ``plant_seed``) x ``seeds``."""
    return {t.profile: run_task(t) for t in _tasks(sweep, law, gains, seeds, plant_seed)}


def tune_law(tuning: Tuning, law: str, trials: int | None = None) -> dict[str, Any]:
    """Tune ``law``'s gains; returns the study's best gains and value, and Table I's value."""
    import optuna

    from force_controller.laws import law_schema

    sweep = tuning.sweep
    dims = tuning.gains[law]
    defaults = law_schema(law).defaults()
    amp = {prof: _amplitude(params) for prof, params in sweep.profiles.items()}

    def value(gains: Mapping[str, float]) -> float:
        runs = evaluate(sweep, law, gains, sweep.seeds, sweep.seed)
        return float(np.mean([c for prof, cols in runs.items() for c in cost(cols, amp[prof])]))

    def objective(trial: Any) -> float:
        gains = {d.name: (trial.suggest_float(d.name, d.lo, d.hi, log=d.log)) for d in dims}
        return value(gains)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction='minimize', sampler=optuna.samplers.TPESampler(seed=tuning.sampler_seed))
    table_i = {d.name: float(defaults[d.name]) for d in dims}
    clipped = {k: min(max(v, d.lo), d.hi) for (k, v), d in zip(table_i.items(), dims, strict=True)}
    study.enqueue_trial(clipped)                        # Table I first: the tuned gains are never worse here
    study.optimize(objective, n_trials=trials or tuning.trials)
    return {'law': law, 'best': dict(study.best_params), 'best_value': float(study.best_value),
            'table_i': table_i, 'table_i_value': float(study.trials[0].value), 'trials': len(study.trials)}


def write_params(law: str, result: Mapping[str, Any], path: Path, source: str) -> None:
    """config/tuned/<law>.yaml: a force_controller parameter file with the tuned gains."""
    lines = [f'# {law} gains tuned by python -m force_analysis.tune {source} ({time.strftime("%Y-%m-%d")}):',
             f'# robust objective {result["best_value"]:.5f} (Table I {result["table_i_value"]:.5f}) over '
             f'{result["trials"]} trials. Use after config/force_controller.yaml; the defaults stay the schema\'s '
             '(Table I for the paper\'s laws).',
             '# Screen them before the rig: python -m force_analysis.safety_screen.',
             'force_controller:', '  ros__parameters:']
    lines += [f'    {law}.{k}: {float(v)!r}' for k, v in sorted(result['best'].items())]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(lines) + '\n')


def compare(tuning: Tuning, results: Sequence[Mapping[str, Any]]) -> tuple[str, list[dict[str, Any]]]:
    """Table I against tuned on the held-out runs (eval seeds, another plant draw): Markdown and rows."""
    sweep = tuning.sweep
    rows: list[dict[str, Any]] = []
    for res in results:
        law = res['law']
        base = evaluate(sweep, law, res['table_i'], tuning.eval_seeds, tuning.eval_plant_seed)
        tuned = evaluate(sweep, law, res['best'], tuning.eval_seeds, tuning.eval_plant_seed)
        for prof in sweep.profiles:
            a, b = base[prof], tuned[prof]
            n = len(a['run'])

            def mean(cols: Mapping[str, Sequence[Any]], key: str) -> float:
                vals = [v for v, ok in zip(cols[key], cols['stable'], strict=True) if ok]
                return float(np.mean(vals)) if vals else math.nan

            better = sum(1 for i in range(n) if b['stable'][i] and (not a['stable'][i]
                                                                 or b['e_rms_n'][i] < a['e_rms_n'][i]))
            rows.append({'law': law, 'profile': prof, 'runs': n,
                         'table_i_rms_mn': 1e3 * mean(a, 'e_rms_n'), 'tuned_rms_mn': 1e3 * mean(b, 'e_rms_n'),
                         'table_i_max_mn': 1e3 * mean(a, 'e_max_n'), 'tuned_max_mn': 1e3 * mean(b, 'e_max_n'),
                         'table_i_stable': sum(a['stable']) / n, 'tuned_stable': sum(b['stable']) / n,
                         'table_i_claim': sum(a['claim']) / n, 'tuned_claim': sum(b['claim']) / n,
                         'tuned_better_runs': better})
    lines = [f'# Table I against tuned gains: {sweep.name}', '',
             f'Held-out runs: seeds {list(tuning.eval_seeds)} on {sweep.samples} plants drawn from seed '
             f'{tuning.eval_plant_seed} (tuned on seeds {list(sweep.seeds)}, plants from seed {sweep.seed}). '
             'e_rms and e_max: means over the stable runs [mN]; stable and claim: shares of the runs; '
             '"tuned better": runs where the tuned gains gave the lower e_rms (or stayed stable where Table I '
             'did not), out of all runs, paired run by run.', '',
             '| law | profile | e_rms Table I | e_rms tuned | e_max Table I | e_max tuned | stable Table I | '
             'stable tuned | claim Table I | claim tuned | tuned better |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f'| {r["law"]} | {r["profile"]} | {r["table_i_rms_mn"]:.2f} | {r["tuned_rms_mn"]:.2f} | '
                     f'{r["table_i_max_mn"]:.2f} | {r["tuned_max_mn"]:.2f} | {100 * r["table_i_stable"]:.0f} % | '
                     f'{100 * r["tuned_stable"]:.0f} % | {100 * r["table_i_claim"]:.0f} % | '
                     f'{100 * r["tuned_claim"]:.0f} % | {r["tuned_better_runs"]} of {r["runs"]} |')
    lines += ['', '| law | Table I gains | tuned gains | objective Table I / tuned (tuning runs) |',
              '|---|---|---|---|']
    for res in results:
        fmt = ', '.join
        objective = (f'{res["table_i_value"]:.4f} / {res["best_value"]:.4f}' if 'best_value' in res
                     else '— (read from ' + res.get('source', 'a file') + ')')
        lines.append(f'| {res["law"]} | {fmt(f"{k} {v:.4g}" for k, v in res["table_i"].items())} | '
                     f'{fmt(f"{k} {v:.4g}" for k, v in res["best"].items())} | {objective} |')
    return '\n'.join(lines) + '\n', rows


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(prog='tune', description=__doc__.split('\n')[0])
    ap.add_argument('tuning', help='tuning file (config/tuning/*.yaml)')
    ap.add_argument('--law', action='append', help='tune only this law (repeatable)')
    ap.add_argument('--trials', type=int, help="override the file's trials")
    ap.add_argument('--params-dir', default='config/tuned', help='where the tuned parameter files go')
    ap.add_argument('--out', default='out/tuning', help='where the report goes')
    ap.add_argument('--workers', type=int, default=2, help='laws tuned at once, one process each (default 2)')
    args = ap.parse_args(argv)
    try:
        tuning = load_tuning(args.tuning)
    except ParamError as exc:
        print(f'tune: {exc}', file=sys.stderr)
        return 2
    laws = args.law or list(tuning.sweep.laws)
    bad = [law for law in laws if law not in tuning.gains]
    if bad:
        print(f'tune: {bad} not in {args.tuning} (its laws: {", ".join(tuning.sweep.laws)})', file=sys.stderr)
        return 2
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    t0 = time.monotonic()
    # One process per law (each study is sequential and seeded: the result does not depend on --workers).
    with ProcessPoolExecutor(max_workers=max(1, min(args.workers, len(laws)))) as pool:
        futures = [pool.submit(tune_law, tuning, law, args.trials) for law in laws]
        results = [f.result() for f in tqdm(futures, unit='law', file=sys.stderr, desc='tuning')]
    for law, res in zip(laws, results, strict=True):
        write_params(law, res, Path(args.params_dir) / f'{law}.yaml', args.tuning)
    text, _ = compare(tuning, results)
    out = Path(args.out) / tuning.sweep.name
    out.mkdir(parents=True, exist_ok=True)
    (out / 'report.md').write_text(text)
    print(text, end='')
    print(f'\n{len(laws)} laws tuned in {time.monotonic() - t0:.0f} s; parameter files in {args.params_dir}/, '
          f'report {out / "report.md"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
