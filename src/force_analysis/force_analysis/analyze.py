"""Analyse recorded runs: the paper's statistics per bag, a table across bags, and the figures.

Usage::

    python -m force_analysis.analyze <bag or folder of bags> [...] [--out out/analysis]
    python -m force_analysis.analyze lab.mcap --topic force=/ft/wrench --topic desired=/ref/wrench \
        --profile scurve --law aitsmfc             # a bag of another tool (force_analysis.runopts)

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
what can be computed and says what is missing, and a bag with none of the
streams' topics is bad input (one line listing the topics it has).

Bags from anywhere: ``--topic ROLE=/TOPIC`` names the topics of another tool's
bag, whose streams may come on other types (``bags.ACCEPTED``); without a
command the force tracking is still judged (the command figure is skipped);
without the trajectory_server's status time counts from the first force sample;
without run metadata ``--profile`` and ``--law`` say what ran. Every such
assumption is printed and listed under "Notes" in ``analysis.md``.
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

from .bags import ROLES, BagReadError, RunData, find_bags, read_run, require_streams
from .metrics import error_stats
from .paper import PAPER
from .runopts import RunOptions, add_profile_options, add_topic_option, run_options
from .traces import align, paper_case, stats_window


def _profile(run: RunData, options: RunOptions, t_last: float | None) -> tuple[dict[str, Any], list[str]]:
    """The profile parameters the run is judged by ({} if none is known) and what was assumed."""
    recorded = dict(run.meta.get('profile') or {})
    if options.profile is None:
        if recorded:
            return recorded, []
        return {}, ['no profile in the run metadata: statistics over the whole run, no paper case '
                    '(give --profile scurve or --profile sine --frequency-hz F)']
    params = dict(options.profile)
    notes = []
    if recorded and recorded != params:
        notes.append(f'the run metadata names profile {recorded.get("profile", "?")!r}: --profile replaces it')
    kind = params['profile']
    if f'{kind}.duration_s' not in params:
        from trajectory_server.profiles import PROFILE_SCHEMA

        end = float(params.get(f'{kind}.end_s', PROFILE_SCHEMA.defaults()['scurve.end_s'])) if kind == 'scurve' else 0.0
        length = max(t_last if t_last is not None else 0.0, end, itf.SAMPLE_TIME_NS * 1e-9)
        params[f'{kind}.duration_s'] = length
        notes.append(f'--profile {kind} without --duration-s: it lasts as long as the recording, {length:g} s')
    return params, notes


def missing_by_stream(run: RunData) -> dict[str, int]:
    """Lockstep: per sample stream, the sample stamps it lacks from the first sample every stream holds to two
    samples before the newest any stream reached.

    In lockstep every sample has its force, encoder, desired-force and command message, so a gap in any
    of them is a message the recorder never received (a stall longer than the stream history). A missing
    force or encoder sample or command drops the sample from the trace (the statistics then differ
    from the offline run's without any NaN to show it): it must be reported per stream, not only for force.
    The span ends at the newest stamp of any stream less two (the desired force runs a sample ahead, and
    the last sample may have no command yet), not at the stream that ends first: a stream that stopped
    early for the recorder (a writer's shared-memory port lost after a reader froze for a second,
    tests/test_lockstep_stall.py) is a loss, and the span every stream covers would have hidden it.
    """
    streams = {role: getattr(run, role) for role in ('force', 'position', 'desired', 'command')}
    ks = {role: np.unique(itf.sample_index(np.asarray(s.stamps))) for role, s in streams.items() if len(s)}
    lo = max(int(k[0]) for k in ks.values())
    hi = max(int(k[-1]) for k in ks.values()) - 2
    return {role: missing_in_span(k, lo, hi) for role, k in ks.items()}


def missing_in_span(k: np.ndarray, lo: int, hi: int) -> int:
    """How many of the sample numbers ``lo`` .. ``hi`` (inclusive; 0 if ``hi < lo``) are not among the unique, sorted
    sample numbers ``k`` (:func:`ear_force_common.interfaces.sample_index` of a stream's stamps)."""
    if hi < lo:
        return 0
    return int(hi - lo + 1 - np.count_nonzero((k >= lo) & (k <= hi)))


def analyse_run(run: RunData, options: RunOptions | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Statistics of one run and its aligned trace.

    Streams the bag lacks degrade the result instead of failing it: without a command (or an encoder)
    the rows are the force samples and that column is NaN; without the trajectory_server's start, time
    counts from the first force sample; without run metadata the profile and the law come from
    ``options`` (the command line), and the streams are aligned as in real time (the latest desired
    force at or before each force sample). ``row['notes']`` says what was assumed, one line each.
    """
    options = options or RunOptions()
    meta = run.meta
    notes = list(run.notes)
    lockstep = meta.get('mode', 'lockstep') == 'lockstep'
    if not meta:
        lockstep = False
        notes.append('no run metadata: aligned as a real-time run (the latest desired force at or before '
                     'each force sample)')
    start_ns, origin = run.time_origin()
    if origin:
        notes.append(origin)
    absent = {role: getattr(run, role) if len(getattr(run, role)) else None for role in ('position', 'command')}
    for role, stream in absent.items():
        if stream is None:
            notes.append(f'no {role} samples ({run.topics.get(role, ROLES[role])}): '
                         f'the {role} column is empty and its figure is skipped')
    extra = {'velocity_m_per_s': run.velocity}
    if len(run.desired_rate):
        extra['desired_rate_n_per_s'] = run.desired_rate
    trace = align(run.force, run.desired, absent['position'], absent['command'], start_ns, lockstep, extra=extra)
    law = options.law or meta.get('law', '?')
    if options.law and meta.get('law') not in (None, options.law):
        notes.append(f'the run metadata names law {meta["law"]!r}: --law replaces it')
    row: dict[str, Any] = {'bag': str(run.path), 'law': law, 'mode': meta.get('mode', '?'),
                           'seed': meta.get('seed'), 'samples': int(trace['t_s'].size),
                           'missing_topics': run.missing, 'git_commit': meta.get('git_commit', '?'),
                           'topics': run.topics, 'types': run.types, 'time_origin_ns': start_ns}
    profile, more = _profile(run, options, float(trace['t_s'][-1]) if trace['t_s'].size else None)
    notes += more
    row['profile_params'] = profile
    try:
        row['paper_case'] = paper_case(profile) if profile else None
    except ValueError:
        row['paper_case'] = None
    row['profile'] = row['paper_case'] or str(profile.get('profile', '?'))
    lost = {t: run.received[t] - run.counts.get(t, 0) for t in run.received if t in run.counts}
    row['lost_messages'] = sum(max(v, 0) for v in lost.values())
    if lockstep and len(run.force) > 1:
        row['missing_by_stream'] = missing_by_stream(run)
        row['missing_samples'] = max(row['missing_by_stream'].values())
        gaps = {r: n for r, n in row['missing_by_stream'].items() if n}
        if gaps:
            notes.append('samples missing from the bag (the recorder never received them; the trace leaves those '
                         'samples out): ' + ', '.join(f'{r} {n}' for r, n in gaps.items()))
    try:
        lo, hi, text = stats_window(profile) if profile else (-1.0, np.inf, 'whole run (no profile metadata)')
    except ValueError as exc:
        lo, hi, text = -1.0, np.inf, f'whole run (profile metadata unusable: {exc})'
    row['window'] = text
    row['notes'] = notes
    if trace['t_s'].size < 2:
        row['stats_error'] = 'no aligned samples: ' + (', '.join(run.missing) + ' missing' if run.missing else
                                                       'force, encoder and command stamps never coincide')
        return row, trace
    try:
        st = error_stats(trace['t_s'], trace['desired_force_n'] - trace['measured_force_n'], (lo, hi))
        row.update({k: v for k, v in st.as_dict().items()})
    except ValueError as exc:
        t = trace['t_s']
        row['stats_error'] = (f'{exc} ({text}; the samples span t = {t[0]:.6g} to {t[-1]:.6g} s, '
                              f't = 0 at stamp {start_ns} ns{", the first force sample" if origin else ""})')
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


def _plots(run: RunData, row: dict[str, Any], trace: dict[str, np.ndarray], out: Path, name: str) -> list[Path]:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    t = trace['t_s']
    panels = [(k, label, scale) for k, label, scale in (('command_v', 'command [V]', 1.0),
                                                        ('position_m', 'position [mm]', 1e3))
              if np.any(np.isfinite(trace[k]))]          # a stream the bag lacks: no panel (a note says so)
    if t.size:
        fig, ax = plt.subplots(2 + len(panels), 1, figsize=(9, 5 + 2.5 * len(panels)), sharex=True)
        ax[0].plot(t, trace['desired_force_n'], 'k--', lw=1.2, label='desired')
        ax[0].plot(t, trace['measured_force_n'], lw=0.8, label='measured')
        ax[0].set_ylabel('force [N]')
        ax[0].legend(fontsize=8)
        ax[1].plot(t, (trace['desired_force_n'] - trace['measured_force_n']) * 1e3, lw=0.6)
        ax[1].set_ylabel('error e_f [mN]')
        for a, (k, label, scale) in zip(ax[2:], panels, strict=True):
            a.plot(t, trace[k] * scale, lw=0.6)
            a.set_ylabel(label)
        ax[-1].set_xlabel('time since the profile start [s]' if run.profile_start_ns is not None
                          else 'time since the first force sample [s]')
        ax[0].set_title(f'{row["law"]} on {row["profile"]} ({run.meta.get("mode", "?")}): {name}', fontsize=10)
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / f'{name}_force.png')
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    keys = [k for k in ('s', 'lambda_hat', 'm_hat', 'b_hat', 'k_hat') if k in run.state
            and np.any(np.isfinite(run.state[k]))]
    if keys:
        ts = (run.state_stamps - row['time_origin_ns']) / 1e9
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
    add_topic_option(ap)
    add_profile_options(ap)
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        options = run_options(args)
    except ValueError as exc:
        print(f'analyze: {exc}', file=sys.stderr)
        return 2
    try:
        bags = [b for p in args.paths for b in find_bags(p)]
        runs = [read_run(b, topics=options.topics) for b in bags]
        for run in runs:
            require_streams(run)
    except BagReadError as exc:
        print(f'analyze: {exc}', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    figures = []
    results = []
    for run in runs:
        row, trace = analyse_run(run, options)
        rows.append(row)
        results.append((run, row, trace))
        name = run.path.stem if run.path.is_file() else run.path.name
        if not args.no_plots:
            figures += _plots(run, row, trace, out, name)
        if run.missing:
            print(f'analyze: {run.path}: missing topics {", ".join(run.missing)}; computed what the rest allows',
                  file=sys.stderr)
        for note in row['notes']:
            print(f'analyze: {run.path}: {note}', file=sys.stderr)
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
    noted = [(Path(r['bag']).name, n) for r in rows for n in r['notes']]
    if noted:
        lines += ['', '## Notes', '', 'What the analysis had to assume, per bag:', '',
                  *[f'- {name}: {n}' for name, n in noted]]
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
