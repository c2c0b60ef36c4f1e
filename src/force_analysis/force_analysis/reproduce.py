"""Reproduce the paper's Table II and S-curve results offline: 4 laws x 4 profiles x seeds.

Usage::

    python -m force_analysis.reproduce [--seeds 5] [--out out/reproduction] [--plant config/membrane_sim.yaml]

Prints our statistics beside the paper's, writes ``table.md``, ``table.csv``,
``results.json`` and the figures (``fig4_scurve.png`` ... ``fig11_positions.png``)
to the output folder. Each (law, profile) cell runs all its seeds as one
vectorised batch; cells run in parallel processes (``--jobs``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common.params import ParamError
from force_controller.laws import LAW_LABELS, LAW_NAMES
from membrane_sim.plant import PlantParams

from .cases import CASE_BY_KEY, CASES
from .metrics import ErrorStats, compare_abs_errors, compare_paired, compare_runs, error_stats
from .paper import CLAIM_MAX_FRACTION, CLAIM_RMS_FRACTION, PAPER
from .runner import WORKERS, RunResult, run_batch, run_one

STATS = ('e_rms', 'e_max', 'e_std')


@dataclass
class Cell:
    """All seeds of one law on one case."""

    law: str
    case: str
    seeds: list[int]
    stats: list[ErrorStats]
    first: RunResult          # the first seed's run, kept whole for the figures
    abs_errors: np.ndarray    # pooled |e| in the window over all seeds (for the significance test)
    seconds: float
    window_text: str | None = None   # when the runs' window differs from the case's (runs read from bags)

    def mean(self, key: str) -> float:
        return float(np.mean([getattr(s, key) for s in self.stats]))

    def sd(self, key: str) -> float:
        vals = [getattr(s, key) for s in self.stats]
        return float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0


def run_cell(law: str, case_key: str, seeds: list[int], plant_path: str | None) -> Cell:
    """Run one cell; the unit of work of a worker process."""
    case = CASE_BY_KEY[case_key]
    plant = PlantParams.from_file(plant_path)
    t0 = time.perf_counter()
    profile = case.profile()
    if len(seeds) == 1:
        runs = [run_one(law, profile, plant, seed=seeds[0])]
    else:
        batch = run_batch(law, profile, plant, seeds)
        runs = [batch.run(i) for i in range(len(seeds))]
    stats, pooled = [], []
    for r in runs:
        e = r.error_n
        if not np.all(np.isfinite(e)):
            raise RuntimeError(f'{law} on {case_key}: the run diverged (non-finite force error)')
        st = error_stats(r.t_s, e, case.window_s)
        stats.append(st)
        sel = (r.t_s > case.window_s[0]) & (r.t_s <= case.window_s[1])
        pooled.append(np.abs(e[sel]))
    return Cell(law, case_key, seeds, stats, runs[0], np.concatenate(pooled), time.perf_counter() - t0)


def _fmt_mn(v: float | None) -> str:
    return '—' if v is None else f'{v * 1e3:.2f}'


def build_table(cells: dict[tuple[str, str], Cell]) -> list[dict[str, Any]]:
    """One row per (case, law) present: ours (mean and sd over seeds) beside the paper's."""
    rows = []
    for case in CASES:
        for law in LAW_NAMES:
            cell = cells.get((law, case.key))
            if cell is None:
                continue
            row: dict[str, Any] = {'case': case.key, 'law': law, 'window': cell.window_text or case.window_text,
                                   'seeds': len(cell.seeds)}
            for key in STATS:
                row[f'{key}_n'] = cell.mean(key)
                row[f'{key}_sd_n'] = cell.sd(key)
                row[f'paper_{key}_n'] = PAPER[case.key].get(law, {}).get(key)   # None: not the paper's
            row['e_mean_abs_n'] = cell.mean('e_mean_abs')
            row['e_sem_n'] = cell.mean('e_sem')
            rows.append(row)
    return rows


def significance(cells: dict[tuple[str, str], Cell]) -> list[dict[str, Any]]:
    """AITSMFC against each other law per case, as Fig. 9 does (two tests, see metrics); cells present only."""
    out = []
    for case in CASES:
        ait = cells.get(('aitsmfc', case.key))
        for law in LAW_NAMES:
            other = cells.get((law, case.key))
            if law == 'aitsmfc' or ait is None or other is None:
                continue
            per_sample = compare_abs_errors(ait.abs_errors, other.abs_errors)
            entry = {'case': case.key, 'law': law, 'mean_abs_aitsmfc_n': per_sample.mean_a,
                     'mean_abs_other_n': per_sample.mean_b, 'p_per_sample': per_sample.p_value,
                     'stars_per_sample': per_sample.stars}
            if len(ait.seeds) > 1:
                runs = compare_runs([s.e_rms for s in ait.stats], [s.e_rms for s in other.stats])
                entry.update(p_across_runs=runs.p_value, stars_across_runs=runs.stars)
            if len(ait.seeds) > 1 and list(ait.seeds) == list(other.seeds):    # the same seeds: paired by seed
                pair = compare_paired([s.e_rms for s in ait.stats], [s.e_rms for s in other.stats])
                entry.update(paired_n=pair.n, paired_mean_diff_n=pair.mean_diff, paired_ci95_n=list(pair.ci95),
                             paired_d_z=pair.d_z, p_paired_t=pair.p_t, p_wilcoxon=pair.p_wilcoxon)
            out.append(entry)
    return out


def markdown(rows: list[dict[str, Any]], sig: list[dict[str, Any]], seeds: list[int], seconds: float,
             title: str = 'Offline reproduction of Table II and the S-curve results', intro: str | None = None) -> str:
    """The report: Table II layout, ours beside the paper's, in mN."""
    lines = [
        f'# {title}',
        '',
        intro or (f'Simulated plant `config/membrane_sim.yaml`, Table I gains (CS-ITSMFC, ours, at its own '
                  f'defaults: docs/fifth-law.md), seeds {seeds[0]}..{seeds[-1]} '
                  f'({len(seeds)} per cell), {seconds:.1f} s wall time. Ours: mean over seeds (± sd across seeds); '
                  'paper: its reported value; all in mN. "—": not reported by the paper.'),
        '',
        '| case | window | law | e_rms ours | e_rms paper | e_max ours | e_max paper '
        '| e_std ours | e_std paper |',
        '|---|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        cells = []
        for key in STATS:
            sd = f' ± {r[key + "_sd_n"] * 1e3:.2f}' if r['seeds'] > 1 else ''
            cells.append(f'{r[key + "_n"] * 1e3:.2f}{sd}')
            cells.append(_fmt_mn(r[f'paper_{key}_n']))
        lines.append(f'| {r["case"]} | {r["window"]} | {LAW_LABELS[r["law"]]} | ' + ' | '.join(cells) + ' |')
    lines += ['', '## The paper\'s claim for AITSMFC', '',
              f'e_rms ≤ {CLAIM_RMS_FRACTION:.1%} and e_max ≤ {CLAIM_MAX_FRACTION:.0%} of the 0.2 N amplitude '
              f'(≤ {0.2 * CLAIM_RMS_FRACTION * 1e3:.1f} mN and '
              f'≤ {0.2 * CLAIM_MAX_FRACTION * 1e3:.1f} mN):', '']
    for r in rows:
        if r['law'] != 'aitsmfc':
            continue
        ok_rms = r['e_rms_n'] <= 0.2 * CLAIM_RMS_FRACTION
        ok_max = r['e_max_n'] <= 0.2 * CLAIM_MAX_FRACTION
        lines.append(f'- {r["case"]}: e_rms {r["e_rms_n"] * 1e3:.2f} mN ({"met" if ok_rms else "NOT met"}), '
                     f'e_max {r["e_max_n"] * 1e3:.2f} mN ({"met" if ok_max else "NOT met"})')
    lines += ['', '## Ranking by e_rms (best first)', '']
    for case in CASES:
        case_rows = sorted((r for r in rows if r['case'] == case.key), key=lambda r: r['e_rms_n'])
        ours = ' < '.join(LAW_LABELS[r['law']] for r in case_rows)
        if ours:
            lines.append(f'- {case.key}: {ours}')
    lines += ['', '## Significance, AITSMFC against each law (Fig. 9)', '',
              'Welch t-test on per-sample |e_f| pooled over seeds (what a mean ± SEM chart compares; '
              'samples are autocorrelated, so p is optimistic), and Welch t-test on per-run e_rms '
              'across seeds (runs as the unit). Paired by seed (the same plant draw and noise for both '
              'laws), the unit the run: the mean difference of e_rms, AITSMFC minus the law, with its 95 % '
              'confidence interval, the effect size d_z, and the paired t-test and Wilcoxon signed-rank p.', '',
              '| case | law | mean abs e AITSMFC [mN] | mean abs e law [mN] | lower | p per sample '
              '| p across runs | Δ e_rms [mN] (95 % CI) | d_z | p paired t / Wilcoxon |',
              '|---|---|---|---|---|---|---|---|---|---|']
    for s in sig:
        across = (f'{s["p_across_runs"]:.2g} {s["stars_across_runs"]}' if 'p_across_runs' in s else '—')
        if 'p_paired_t' in s:
            lo, hi = s['paired_ci95_n']
            paired = (f'{s["paired_mean_diff_n"] * 1e3:+.3f} ({lo * 1e3:+.3f}, {hi * 1e3:+.3f}) | '
                      f'{s["paired_d_z"]:.2f} | {s["p_paired_t"]:.2g} / {s["p_wilcoxon"]:.2g}')
        else:
            paired = '— | — | —'
        lower = ('AITSMFC' if s['mean_abs_aitsmfc_n'] < s['mean_abs_other_n']
                 else LAW_LABELS[s['law']].split(' ')[0])
        lines.append(f'| {s["case"]} | {LAW_LABELS[s["law"]]} | {s["mean_abs_aitsmfc_n"] * 1e3:.2f} | '
                     f'{s["mean_abs_other_n"] * 1e3:.2f} | {lower} | '
                     f'{s["p_per_sample"]:.2g} {s["stars_per_sample"]} | '
                     f'{across} | {paired} |')
    return '\n'.join(lines) + '\n'


def print_table(rows: list[dict[str, Any]]) -> None:
    """The console version: ours / paper, e_rms and e_max in mN."""
    print(f'{"case":<12} {"law":<16} {"e_rms ours":>10} {"paper":>6}   {"e_max ours":>10} {"paper":>6}')
    for r in rows:
        print(f'{r["case"]:<12} {LAW_LABELS[r["law"]]:<16} {r["e_rms_n"] * 1e3:>10.2f} '
              f'{_fmt_mn(r["paper_e_rms_n"]):>6}   {r["e_max_n"] * 1e3:>10.2f} '
              f'{_fmt_mn(r["paper_e_max_n"]):>6}')


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    ap = argparse.ArgumentParser(prog='reproduce_paper', description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=5, help='noise seeds per cell (default 5)')
    ap.add_argument('--first-seed', type=int, default=0)
    ap.add_argument('--out', default='out/reproduction', help='output folder (default out/reproduction)')
    ap.add_argument('--plant', default=None, help='plant parameter file (default config/membrane_sim.yaml)')
    ap.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1), help='worker processes')
    ap.add_argument('--no-plots', action='store_true', help='skip the figures')
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error('--seeds must be at least 1')
    try:
        PlantParams.from_file(args.plant)          # fail fast on a bad parameter file
    except ParamError as exc:
        print(f'reproduce_paper: {exc}', file=sys.stderr)
        return 2
    from tqdm import tqdm

    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(law, case.key) for case in CASES for law in LAW_NAMES]
    cells: dict[tuple[str, str], Cell] = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=WORKERS) as pool, \
            tqdm(total=len(jobs), desc='law x profile', unit='cell', file=sys.stderr) as bar:
        futures = {pool.submit(run_cell, law, key, seeds, args.plant): (law, key) for law, key in jobs}
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            law, key = futures[fut]
            cells[(law, key)] = fut.result()
            bar.set_postfix_str(f'{law} on {key}')
            bar.update()
    seconds = time.perf_counter() - t0
    rows = build_table(cells)
    sig = significance(cells)
    print_table(rows)
    (out / 'table.md').write_text(markdown(rows, sig, seeds, seconds))
    with (out / 'table.csv').open('w', newline='') as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    per_run = [{'law': c.law, 'case': c.case, 'seed': seed, **st.as_dict()}
               for c in cells.values() for seed, st in zip(c.seeds, c.stats, strict=True)]
    (out / 'results.json').write_text(json.dumps(
        {'seeds': seeds, 'table': rows, 'significance': sig, 'runs': per_run,
         'plant': PlantParams.from_file(args.plant).as_flat(), 'wall_time_s': seconds}, indent=1))
    if not args.no_plots:
        from .plots import draw_all

        for path in draw_all(cells, out):
            print(f'wrote {path}')
    print(f'wrote {out / "table.md"}, {out / "table.csv"}, {out / "results.json"} ({seconds:.1f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
