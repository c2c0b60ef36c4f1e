"""Beyond the paper: the robustness maps and Table I against tuned gains, as one report section.

Usage::

    python -m force_analysis.beyond                                   # out/beyond/beyond.md + report.html
    python -m force_analysis.beyond --report out/experiments/<date>_paper   # ... and into that report.html

Two parts, both from files the repository ships:

1. **Robustness maps.** The sweeps of :data:`MAP_SWEEPS` (``config/sweeps/*.yaml``) run through
   :func:`force_analysis.sweep.run_sweep` into ``<sweeps>/<name>`` (default ``out/beyond/sweeps``; a sweep
   already there resumes, so a second call costs only the maps; one of an older sweep file runs again),
   and :func:`force_analysis.maps.make_maps` draws them. The section gives every law's share of each grid
   that is stable and within the paper's claim.
2. **Table I against tuned gains.** For each law with a parameter file in ``config/tuned/`` (written by
   :mod:`force_analysis.tune`), both gain sets are run on the tuning file's held-out runs (its
   evaluation seeds on its second draw of plants) and compared run by run (:func:`force_analysis.tune.compare`).
   Nothing is tuned here.

With ``--report DIR`` (an analysis folder with ``analysis.md``, as ``ear_force_bringup.experiment``
writes) the section and its figures are added to ``DIR/report.html``, after the recorded runs.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ear_force_common.params import ParamError, find_config, load_ros_params

MAP_SWEEPS: tuple[str, ...] = ('stiffness_damping', 'friction_noise', 'delay_coupling')
"""The shipped robustness maps (config/sweeps/<name>.yaml): docs/sim-calibration.md, "Robustness maps"."""
TUNING_FILE = 'tuning/robust.yaml'
TUNED_DIR = 'tuned'


def tuned_results(tuned_dir: Path, laws: Sequence[str]) -> list[dict[str, Any]]:
    """For each of ``laws`` with ``<tuned_dir>/<law>.yaml``: its tuned gains and the schema defaults of the same gains.

    Raises:
        ParamError: a tuned file that names a gain the law does not have, or a value outside its schema.
    """
    from force_controller.laws import law_params_from_ros, law_schema

    out = []
    for law in laws:
        path = tuned_dir / f'{law}.yaml'
        if not path.is_file():
            continue
        gains = law_params_from_ros(load_ros_params(path, 'force_controller'), law)
        if not gains:
            raise ParamError(f'{path}: no {law}.* parameter for force_controller')
        schema = law_schema(law)
        checked = schema.resolve(gains)              # one line naming the gain on a typo or a bad value
        defaults = schema.defaults()
        out.append({'law': law, 'best': {k: float(checked[k]) for k in gains},
                    'table_i': {k: float(defaults[k]) for k in gains}, 'source': f'config/{TUNED_DIR}/{law}.yaml'})
    return out


def map_sweep_files() -> list[Path]:
    """The shipped map sweeps' files (config/sweeps/<name>.yaml for :data:`MAP_SWEEPS`)."""
    return [find_config(f'sweeps/{name}.yaml') for name in MAP_SWEEPS]


def robustness_section(sweep_files: Sequence[Path], sweeps_dir: Path, workers: int,
                       progress: Callable[[str, int, int], None] | None = None) -> tuple[list[str], list[Path]]:
    """Run (or resume) the map sweeps of ``sweep_files`` and draw them; Markdown lines and the figures."""
    from .maps import make_maps
    from .sweep import load_sweep, run_sweep

    lines = ['## Robustness maps', '',
             'Each law at its default gains (Table I for the paper\'s four) as the plant moves, over three pairs '
             'of plant parameters (`config/sweeps/`). Each cell is judged over all its seeds: stable if |e| < '
             '0.1 N in every seed, within the claim if every seed meets the paper\'s e_rms ≤ 2.5 % and e_max ≤ '
             '9 %. The shares are shares of the cells. docs/sim-calibration.md reads them.', '']
    figures: list[Path] = []
    rows: list[tuple[str, str, dict[str, tuple[float, float]]]] = []
    laws: list[str] = []
    for path in sweep_files:
        sweep = load_sweep(path)
        name = sweep.name
        if len(sweep.plant) < 2:
            raise ParamError(f'{path}: a map needs two plant dimensions; this sweep has {len(sweep.plant)}')
        out = sweeps_dir / name
        _drop_if_stale(out, sweep.digest)
        run_sweep(sweep, out, workers, None, (lambda d, t, n=name: progress(n, d, t)) if progress else None)
        maps = make_maps(out)
        for profile, fig in maps.figures.items():
            rows.append((f'{maps.y} × {maps.x}', profile, maps.shares[profile]))
            named = fig.with_name(f'map_{name}_{profile}.png')
            shutil.copyfile(fig, named)
            figures.append(named)
        laws += [law for law in sweep.laws if law not in laws]
    from force_controller.laws import LAW_LABELS

    lines += ['| map | profile | ' + ' | '.join(LAW_LABELS[law] for law in laws) + ' |',
              '|---|---|' + '---|' * len(laws)]
    for label, profile, shares in rows:
        cells = [f'{100 * shares[law][0]:.0f} % / {100 * shares[law][1]:.0f} %' if law in shares else '—'
                 for law in laws]
        lines.append(f'| {label} | {profile} | ' + ' | '.join(cells) + ' |')
    lines += ['', '(stable cells / cells within the claim)', '']
    lines += [f'![{f.stem}]({f.name})' for f in figures]
    return lines, figures


def _drop_if_stale(out: Path, digest: str) -> None:
    """This command's sweep folders are its cache: one left by another version of the sweep file is run again."""
    import json

    manifest = out / 'manifest.json'
    if manifest.is_file() and json.loads(manifest.read_text()).get('sweep_hash') != digest:
        print(f'beyond: {out} holds another version of its sweep file; running it again', file=sys.stderr)
        shutil.rmtree(out)


def tuned_section() -> list[str]:
    """Table I against the shipped tuned gains on the tuning file's held-out runs."""
    from .tune import compare, load_tuning

    tuning_path = find_config(TUNING_FILE)
    tuning = load_tuning(tuning_path)
    results = tuned_results(tuning_path.parent.parent / TUNED_DIR, tuning.sweep.laws)
    if not results:
        return ['## Table I against tuned gains', '', f'No tuned parameter files in config/{TUNED_DIR}/.']
    text, _ = compare(tuning, results)
    body = text.split('\n', 1)[1]                    # compare's own title is replaced by the section's
    return ['## Table I against tuned gains', '',
            f'The gains of `config/{TUNED_DIR}/*.yaml` (tuned by `python -m force_analysis.tune '
            f'config/{TUNING_FILE}` on other seeds and other plants) against the defaults, on the held-out runs. '
            'For CS-ITSMFC, ours, "Table I" is its own defaults. docs/sim-calibration.md reads the table.',
            *body.rstrip('\n').split('\n')]


def write_into_report(report_dir: Path, section: Sequence[str], figures: Sequence[Path]) -> Path:
    """Add the section after ``report_dir/analysis.md`` in ``report_dir/report.html`` (and beyond.md beside it)."""
    from .report import write_html

    analysis = report_dir / 'analysis.md'
    if not analysis.is_file():
        raise FileNotFoundError(f'{report_dir}: no analysis.md (an analysis folder, as the experiment writes)')
    for fig in figures:
        shutil.copyfile(fig, report_dir / fig.name)
    (report_dir / 'beyond.md').write_text('\n'.join(section) + '\n')
    text = analysis.read_text() + '\n# Beyond the paper\n\n' + '\n'.join(section) + '\n'
    return write_html(report_dir / 'report.html', 'Analysis of recorded runs', text, sorted(report_dir.glob('*.png')))


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(prog='beyond', description=__doc__.split('\n')[0])
    ap.add_argument('--out', default='out/beyond', help='where beyond.md and report.html go (default out/beyond)')
    ap.add_argument('--sweeps', default='out/beyond/sweeps',
                    help='where the map sweeps run or resume (default out/beyond/sweeps; this command\'s cache: a '
                         'folder of another version of the sweep file is run again)')
    ap.add_argument('--workers', type=int, default=2, help='Dask LocalCluster workers for the sweeps (default 2)')
    ap.add_argument('--report', type=Path, help='also add the section to this analysis folder\'s report.html')
    ap.add_argument('--no-maps', action='store_true', help='only the tuned comparison')
    args = ap.parse_args(argv)
    if args.workers < 1:
        print('beyond: --workers must be at least 1', file=sys.stderr)
        return 2
    if args.report is not None and not (args.report / 'analysis.md').is_file():
        print(f'beyond: --report {args.report}: no analysis.md there', file=sys.stderr)
        return 2
    from tqdm import tqdm

    t0 = time.monotonic()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    section: list[str] = []
    figures: list[Path] = []
    try:
        if not args.no_maps:
            bar = tqdm(total=1, unit='run', file=sys.stderr, desc='maps')

            def progress(name: str, done: int, total: int) -> None:
                bar.set_postfix_str(name)
                bar.total = total
                bar.n = done
                bar.refresh()

            try:
                lines, figures = robustness_section(map_sweep_files(), Path(args.sweeps), args.workers, progress)
            finally:
                bar.close()
            section += lines + ['']
        section += tuned_section()
    except ParamError as exc:
        print(f'beyond: {exc}', file=sys.stderr)
        return 2
    for fig in figures:
        shutil.copyfile(fig, out / fig.name)
    (out / 'beyond.md').write_text('\n'.join(section) + '\n')
    from .report import write_html

    html = write_html(out / 'report.html', 'Beyond the paper', '# Beyond the paper\n\n' + '\n'.join(section),
                      [out / f.name for f in figures])
    print('\n'.join(line for line in section if line.startswith('|')))
    print(f'wrote {out / "beyond.md"}, {html} ({time.monotonic() - t0:.1f} s)')
    if args.report is not None:
        print(f'added to {write_into_report(args.report, section, figures)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
