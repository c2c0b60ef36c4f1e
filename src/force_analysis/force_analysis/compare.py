"""Compare two sets of recorded runs (e.g. before and after a gain change), law by law and case by case.

Usage::

    python -m force_analysis.compare --a bags/before --b bags/after [--out out/compare]

For every (law, case) present in both sets: mean e_rms and e_max of A and of
B, their difference (B - A) and a two-sided Welch t-test. With at least two
runs per side the test is across runs (per-run e_rms, runs as the unit);
otherwise it is on the per-sample |e_f| in the window (autocorrelated, so its
p-value is optimistic; the table says which).

When at least two noise seeds ran on both sides (the bags' run metadata), the runs are also
paired by seed (:func:`force_analysis.metrics.compare_paired`): for e_rms and e_max the mean
difference B - A over the paired runs with its 95 % interval, the effect size d_z, a paired
t-test and a Wilcoxon signed-rank test. Same-seed runs share their noise, so the paired test
sees a difference the unpaired one cannot. Writes ``compare.md`` and ``compare.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from .analyze import analyse_run
from .bags import BagReadError, find_bags, read_run, require_streams
from .metrics import compare_abs_errors, compare_paired, compare_runs, significance_stars
from .runopts import RunOptions, add_profile_options, add_topic_option, run_options


def _collect(paths: list[str], options: RunOptions) -> dict[tuple[str, str], list[tuple[dict[str, Any], np.ndarray]]]:
    groups: dict[tuple[str, str], list[tuple[dict[str, Any], np.ndarray]]] = defaultdict(list)
    for p in paths:
        for bag in find_bags(p):
            run = read_run(bag, topics=options.topics)
            require_streams(run)
            row, trace = analyse_run(run, options)
            if 'e_rms' not in row:
                continue
            sel = (trace['t_s'] > row['t_start_s'] - 1e-9) & (trace['t_s'] <= row['t_end_s'] + 1e-9)
            err = (trace['desired_force_n'] - trace['measured_force_n'])[sel]
            groups[(row['law'], row['profile'])].append((row, err))
    return groups


def compare(a_paths: list[str], b_paths: list[str], options: RunOptions | None = None) -> list[dict[str, Any]]:
    """One entry per (law, case) in both sets; ``options``: topic remaps, profile and law for bags without metadata."""
    options = options or RunOptions()
    a, b = _collect(a_paths, options), _collect(b_paths, options)
    out = []
    for key in sorted(set(a) & set(b)):
        ra, rb = a[key], b[key]
        entry: dict[str, Any] = {'law': key[0], 'case': key[1], 'runs_a': len(ra), 'runs_b': len(rb)}
        for stat in ('e_rms', 'e_max'):
            va = float(np.mean([r[stat] for r, _ in ra]))
            vb = float(np.mean([r[stat] for r, _ in rb]))
            entry.update({f'{stat}_a': va, f'{stat}_b': vb, f'{stat}_diff': vb - va})
        if len(ra) >= 2 and len(rb) >= 2:
            test = compare_runs([r['e_rms'] for r, _ in ra], [r['e_rms'] for r, _ in rb])
        else:
            test = compare_abs_errors(np.concatenate([e for _, e in ra]), np.concatenate([e for _, e in rb]))
        entry.update(p_value=test.p_value, stars=significance_stars(test.p_value), test=test.test)
        entry.update(_paired(ra, rb))
        out.append(entry)
    return out


def _paired(ra: list[tuple[dict[str, Any], np.ndarray]], rb: list[tuple[dict[str, Any], np.ndarray]]) -> dict[str, Any]:
    """B against A paired by seed (runs whose seed both sides have, one run per seed and side); {} if < 2 pairs."""
    by_a = _by_seed(ra)
    by_b = _by_seed(rb)
    seeds = sorted(set(by_a) & set(by_b))
    if len(seeds) < 2:
        return {}
    out: dict[str, Any] = {'paired_seeds': seeds}
    for stat in ('e_rms', 'e_max'):
        pair = compare_paired([by_b[s][stat] for s in seeds], [by_a[s][stat] for s in seeds])
        out.update({f'{stat}_paired_diff': pair.mean_diff, f'{stat}_paired_ci95': list(pair.ci95),
                    f'{stat}_paired_d_z': pair.d_z, f'{stat}_p_paired_t': pair.p_t,
                    f'{stat}_p_wilcoxon': pair.p_wilcoxon})
    return out


def _by_seed(runs: list[tuple[dict[str, Any], np.ndarray]]) -> dict[int, dict[str, Any]]:
    """Seed -> run; a seed with two runs on one side is left out (which one to pair would be a guess)."""
    seen: dict[int, list[dict[str, Any]]] = defaultdict(list)
    for row, _ in runs:
        if isinstance(row.get('seed'), int):
            seen[row['seed']].append(row)
    return {seed: rows[0] for seed, rows in seen.items() if len(rows) == 1}


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns 2 on unreadable input, 1 when the sets share no (law, case)."""
    ap = argparse.ArgumentParser(prog='compare', description=__doc__.split('\n')[0])
    ap.add_argument('--a', nargs='+', required=True, help='bags or folders of set A')
    ap.add_argument('--b', nargs='+', required=True, help='bags or folders of set B')
    ap.add_argument('--out', default='out/compare')
    add_topic_option(ap)
    add_profile_options(ap)
    args = ap.parse_args(argv)
    try:
        entries = compare(args.a, args.b, run_options(args))
    except (BagReadError, ValueError) as exc:
        print(f'compare: {exc}', file=sys.stderr)
        return 2
    if not entries:
        print('compare: the two sets share no (law, case) with statistics', file=sys.stderr)
        return 1
    lines = ['| law | case | runs A / B | e_rms A | e_rms B | B - A | e_max A | e_max B | p | test |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for e in entries:
        lines.append(f'| {e["law"]} | {e["case"]} | {e["runs_a"]} / {e["runs_b"]} | {e["e_rms_a"] * 1e3:.3f} | '
                     f'{e["e_rms_b"] * 1e3:.3f} | {e["e_rms_diff"] * 1e3:+.3f} | {e["e_max_a"] * 1e3:.2f} | '
                     f'{e["e_max_b"] * 1e3:.2f} | {e["p_value"]:.2g} {e["stars"]} | {e["test"]} |')
    paired = [e for e in entries if 'paired_seeds' in e]
    if paired:
        lines += ['', 'Paired by seed (B - A, the run as the unit):', '',
                  '| law | case | seeds | Δ e_rms (95 % CI) | d_z | p paired t / Wilcoxon | Δ e_max (95 % CI) | d_z '
                  '| p paired t / Wilcoxon |', '|---|---|---|---|---|---|---|---|---|']
        for e in paired:
            cells = []
            for stat in ('e_rms', 'e_max'):
                lo, hi = e[f'{stat}_paired_ci95']
                cells.append(f'{e[f"{stat}_paired_diff"] * 1e3:+.3f} ({lo * 1e3:+.3f}, {hi * 1e3:+.3f}) | '
                             f'{e[f"{stat}_paired_d_z"]:.2f} | {e[f"{stat}_p_paired_t"]:.2g} / '
                             f'{e[f"{stat}_p_wilcoxon"]:.2g}')
            lines.append(f'| {e["law"]} | {e["case"]} | {len(e["paired_seeds"])} | ' + ' | '.join(cells) + ' |')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = '# Comparison of two sets of runs (mN)\n\n' + '\n'.join(lines) + '\n'
    (out / 'compare.md').write_text(text)
    (out / 'compare.json').write_text(json.dumps(entries, indent=1))
    print('\n'.join(lines))
    print(f'wrote {out / "compare.md"}, {out / "compare.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
