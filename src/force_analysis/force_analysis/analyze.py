"""Analyse recorded runs: the paper's statistics per bag, a table across bags, and the figures.

Usage::

    python -m force_analysis.analyze <bag or folder of bags> [...] [--out out/analysis]

For every bag: e_rms, e_max, e_std, e_sem and mean |e| over the paper's window
(the S-curve after b, sines over the whole run; read from the run metadata the
recorder stored), beside the paper's numbers where the paper ran that case;
a table of the runs (``analysis.md``, ``analysis.csv``, ``analysis.json``).
Across the runs of the paper's cases, the paper's Table II layout (ours, mean
± sd over repeats, beside the paper's), its claim check, the ranking and
Fig. 9's significance tests (``table_ii.csv``, ``table_ii.json``, and in
``analysis.md``), with the paper's figures drawn from the bags (Figs. 4-11).
Figures per bag: force and error, the controller's s, λ̂, m̂, b̂, k̂ (Fig. 5),
command (Fig. 10), position (Fig. 11), and in real time a timing panel
(period histogram with the deadline, sensor-to-command latency). Everything
also goes into one self-contained ``report.html``. Bad input gives one line
naming the file and the problem, exit status 2; a bag missing a topic gives
what can be computed and says what is missing.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common import interfaces as itf

from .bags import BagReadError, RunData, find_bags, read_run
from .metrics import error_stats
from .paper import PAPER
from .traces import align, paper_case, stats_window


def analyse_run(run: RunData) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Statistics of one run and its aligned trace."""
    meta = run.meta
    lockstep = meta.get('mode', 'lockstep') == 'lockstep'
    trace = align(run.force, run.desired, run.position, run.command, run.start_ns, lockstep,
                  extra={'desired_rate_n_per_s': run.desired_rate, 'velocity_m_per_s': run.velocity})
    row: dict[str, Any] = {'bag': str(run.path), 'law': meta.get('law', '?'), 'mode': meta.get('mode', '?'),
                           'seed': meta.get('seed'), 'samples': int(trace['t_s'].size),
                           'missing_topics': run.missing, 'git_commit': meta.get('git_commit', '?')}
    profile = meta.get('profile') or {}
    try:
        row['paper_case'] = paper_case(profile) if profile else None
    except ValueError:
        row['paper_case'] = None
    row['profile'] = row['paper_case'] or str(profile.get('profile', '?'))
    lost = {t: run.received[t] - run.counts.get(t, 0) for t in run.received if t in run.counts}
    row['lost_messages'] = sum(max(v, 0) for v in lost.values())
    if lockstep and len(run.force) > 1:
        # In lockstep every sample exists: a gap in the force stamps is a sample the bag never got.
        k = itf.sample_index(run.force.stamps)
        row['missing_samples'] = int(k[-1] - k[0] + 1 - np.unique(k).size)
    try:
        lo, hi, text = stats_window(profile) if profile else (-1.0, np.inf, 'whole run (no profile metadata)')
    except ValueError as exc:
        lo, hi, text = -1.0, np.inf, f'whole run (profile metadata unusable: {exc})'
    row['window'] = text
    if trace['t_s'].size < 2:
        row['stats_error'] = 'no aligned samples: ' + (', '.join(run.missing) + ' missing' if run.missing else
                                                       'force, encoder and command stamps never coincide')
        return row, trace
    try:
        st = error_stats(trace['t_s'], trace['desired_force_n'] - trace['measured_force_n'], (lo, hi))
        row.update({k: v for k, v in st.as_dict().items()})
    except ValueError as exc:
        row['stats_error'] = str(exc)
    case = row['paper_case']
    if case and row['law'] in PAPER[case]:
        row.update({f'paper_{k}': v for k, v in PAPER[case][row['law']].items()})
    per = run.state.get('period_s')
    if per is not None and not lockstep:
        per = per[np.isfinite(per)]
        lat = run.state['lateness_s']
        row.update(on_time_fraction=float(np.mean(per <= 1.5e-3)), deadline_misses=int(np.sum(per > 1.5e-3)),
                   latency_p99_ms=float(np.percentile(lat, 99) * 1e3))
    return row, trace


def _plots(run: RunData, trace: dict[str, np.ndarray], out: Path, name: str) -> list[Path]:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    t = trace['t_s']
    if t.size:
        fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
        ax[0].plot(t, trace['desired_force_n'], 'k--', lw=1.2, label='desired')
        ax[0].plot(t, trace['measured_force_n'], lw=0.8, label='measured')
        ax[0].set_ylabel('force [N]')
        ax[0].legend(fontsize=8)
        ax[1].plot(t, (trace['desired_force_n'] - trace['measured_force_n']) * 1e3, lw=0.6)
        ax[1].set_ylabel('error e_f [mN]')
        ax[2].plot(t, trace['command_v'], lw=0.6)
        ax[2].set_ylabel('command [V]')
        ax[3].plot(t, trace['position_m'] * 1e3, lw=0.8)
        ax[3].set_ylabel('position [mm]')
        ax[3].set_xlabel('time since the profile start [s]')
        ax[0].set_title(f'{run.meta.get("law", "?")} on {(run.meta.get("profile") or {}).get("profile", "?")} '
                        f'({run.meta.get("mode", "?")}): {name}', fontsize=10)
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / f'{name}_force.png')
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    keys = [k for k in ('s', 'lambda_hat', 'm_hat', 'b_hat', 'k_hat') if k in run.state
            and np.any(np.isfinite(run.state[k]))]
    if keys:
        ts = (run.state_stamps - run.start_ns) * 1e-9
        fig, axes = plt.subplots(len(keys), 1, figsize=(8, 1.8 * len(keys) + 1), sharex=True, squeeze=False)
        for a, k in zip(axes[:, 0], keys, strict=True):
            a.plot(ts, run.state[k], lw=0.8)
            a.set_ylabel(k)
            a.grid(alpha=0.3)
        axes[0, 0].set_title('controller state (Fig. 5)', fontsize=10)
        axes[-1, 0].set_xlabel('time [s]')
        fig.tight_layout()
        paths.append(out / f'{name}_state.png')
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    per = run.state.get('period_s')
    if per is not None and run.meta.get('mode') == 'realtime':
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.5))
        a1.hist(per[np.isfinite(per)] * 1e3, bins=100)
        a1.axvline(1.5, color='r', lw=0.8)
        a1.set_xlabel('controller step period [ms]')
        a1.set_yscale('log')
        a2.hist(run.state['lateness_s'] * 1e3, bins=100)
        a2.set_xlabel('sensor-to-command latency [ms]')
        a2.set_yscale('log')
        fig.tight_layout()
        paths.append(out / f'{name}_timing.png')
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths


def _lost(r: dict[str, Any]) -> str:
    """Messages the recorder received but did not store, and (lockstep) sample stamps the bag lacks."""
    missing = r.get('missing_samples')
    return f'{r["lost_messages"]}' + (f' ({missing})' if missing is not None else '')


def _fmt(v: Any) -> str:
    return '—' if v is None else (f'{v * 1e3:.2f}' if isinstance(v, float) else str(v))


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 on unreadable input)."""
    ap = argparse.ArgumentParser(prog='analyze', description=__doc__.split('\n')[0])
    ap.add_argument('paths', nargs='+', help='bags (rosbag2 folders or .mcap files) or folders of bags')
    ap.add_argument('--out', default='out/analysis')
    ap.add_argument('--no-plots', action='store_true')
    ap.add_argument('--no-html', action='store_true', help='no report.html')
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        bags = [b for p in args.paths for b in find_bags(p)]
        runs = [read_run(b) for b in bags]
    except BagReadError as exc:
        print(f'analyze: {exc}', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    figures = []
    results = []
    for run in runs:
        row, trace = analyse_run(run)
        rows.append(row)
        results.append((run, row, trace))
        name = run.path.stem if run.path.is_file() else run.path.name
        if not args.no_plots:
            figures += _plots(run, trace, out, name)
        if run.missing:
            print(f'analyze: {run.path}: missing topics {", ".join(run.missing)}; computed what the rest allows',
                  file=sys.stderr)
    lines = ['# Analysis of recorded runs', '',
             'All errors in mN; the paper\'s value beside ours where the paper ran that case.', '',
             '| bag | law | profile | mode | window | samples | e_rms | paper | e_max | paper | e_std | e_sem '
             '| lost msgs (samples missing) |', '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        if 'e_rms' not in r:
            lines.append(f'| {Path(r["bag"]).name} | {r["law"]} | {r["profile"]} | {r["mode"]} | {r["window"]} | '
                         f'{r["samples"]} | {r.get("stats_error", "?")} | | | | | | {_lost(r)} |')
            continue
        lines.append(f'| {Path(r["bag"]).name} | {r["law"]} | {r["profile"]} | {r["mode"]} | {r["window"]} | '
                     f'{r["samples"]} | {_fmt(r["e_rms"])} | {_fmt(r.get("paper_e_rms"))} | {_fmt(r["e_max"])} | '
                     f'{_fmt(r.get("paper_e_max"))} | {_fmt(r["e_std"])} | {r["e_sem"] * 1e3:.4f} | '
                     f'{_lost(r)} |')
    lines += _paper_layout(results, out, not args.no_plots)
    lines += ['', '## Figures per run', '', *[f'![{p.stem}]({p.name})' for p in figures]]
    (out / 'analysis.md').write_text('\n'.join(lines) + '\n')
    (out / 'analysis.json').write_text(json.dumps(rows, indent=1, default=str))
    keys = sorted({k for r in rows for k in r})
    with (out / 'analysis.csv').open('w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print('\n'.join(lines[4:6 + len(rows)]))
    if not args.no_html:
        from .report import write_html

        pngs = sorted(out.glob('*.png'))
        html = write_html(out / 'report.html', 'Analysis of recorded runs', '\n'.join(lines), pngs)
        print(f'wrote {out / "analysis.md"} (+ .csv, .json, {len(pngs)} figures); report: {html.resolve()}')
    else:
        print(f'wrote {out / "analysis.md"} (+ .csv, .json, {len(figures)} figures)')
    return 0


def _paper_layout(results: list[tuple[RunData, dict[str, Any], dict[str, np.ndarray]]], out: Path,
                  plots: bool) -> list[str]:
    """The Table II section over the runs of the paper's cases (nothing if there are none)."""
    from .report import paper_cells
    from .reproduce import build_table, markdown, significance

    cells = paper_cells(results)
    if not cells:
        return []
    table = build_table(cells)
    sig = significance(cells)
    n_runs = sum(len(c.seeds) for c in cells.values())
    intro = (f'{n_runs} recorded runs in {len(cells)} cells (law x case). Ours: mean over the runs of a cell '
             '(± sd across runs where a cell has more than one); paper: its reported value; all in mN. '
             '"—": not reported by the paper.')
    text = markdown(table, sig, sorted({s for c in cells.values() for s in c.seeds if isinstance(s, int)}) or [0],
                    0.0, title='Table II layout over the recorded runs', intro=intro)
    (out / 'table_ii.json').write_text(json.dumps({'table': table, 'significance': sig}, indent=1, default=str))
    for name, data in (('table_ii.csv', table), ('significance.csv', sig)):
        if data:
            with (out / name).open('w', newline='') as fh:
                w = csv.DictWriter(fh, fieldnames=sorted({k for r in data for k in r}))
                w.writeheader()
                w.writerows(data)
    lines = ['', *[('#' + ln if ln.startswith('#') else ln) for ln in text.splitlines()]]
    if plots:
        from .plots import draw_all

        lines += ['', '### The paper\'s figures, from the recorded runs', '',
                  *[f'![{p.stem}]({p.name})' for p in draw_all(cells, out)]]
    return lines


if __name__ == '__main__':
    sys.exit(main())
