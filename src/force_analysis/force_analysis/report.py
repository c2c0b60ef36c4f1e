"""Across recorded runs: the paper's Table II layout, Fig. 9's tests and figures, and one HTML report.

The recorded runs of the paper's matrix are grouped by law and case (the
profile in each bag's run metadata names the case) into the same
:class:`force_analysis.reproduce.Cell` the offline reproduction builds, so the
table, the significance tests and the figures of the bags are drawn by the
same code as the offline ones (``reproduce.build_table``, ``significance``,
``markdown``, ``plots.draw_all``).

:func:`write_html` turns a Markdown report and its PNG figures into one
self-contained HTML file (the figures embedded as data URIs) that opens in any
browser, offline, and can be mailed as it is. Markdown to HTML is the
``markdown`` package's (with its ``tables`` extension).
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from force_controller.laws import LAW_NAMES

from .bags import RunData
from .cases import CASE_BY_KEY
from .metrics import error_stats
from .reproduce import Cell
from .runner import RunResult
from .traces import stats_window


def _state_on(trace: dict[str, np.ndarray], run: RunData) -> dict[str, np.ndarray]:
    """The controller state at the trace's stamps (NaN where it has none)."""
    if not run.state or run.state_stamps.size == 0:
        return {}
    order = np.argsort(run.state_stamps, kind='stable')
    stamps = run.state_stamps[order]
    idx = np.clip(np.searchsorted(stamps, trace['stamp_ns']), 0, stamps.size - 1)
    hit = stamps[idx] == trace['stamp_ns']
    return {k: np.where(hit, v[order][idx], np.nan) for k, v in run.state.items()}


Result = tuple[RunData, dict[str, Any], dict[str, np.ndarray]]
"""A read bag, its statistics row and its aligned trace (``analyze.analyse_run``)."""


def paper_cells(results: Sequence[Result]) -> dict[tuple[str, str], Cell]:
    """(law, case) -> Cell over the runs of the paper's cases; runs without statistics are left out."""
    groups: dict[tuple[str, str], list[Result]] = {}
    for run, row, trace in results:
        if row.get('paper_case') in CASE_BY_KEY and row.get('law') in LAW_NAMES and 'e_rms' in row:
            groups.setdefault((row['law'], row['paper_case']), []).append((run, row, trace))
    cells = {}
    for (law, case), members in groups.items():
        stats, pooled, seeds, windows = [], [], [], set()
        first = None
        for run, row, trace in sorted(members, key=lambda m: (m[1].get('seed') is None, m[1].get('seed') or 0)):
            lo, hi, text = stats_window(row.get('profile_params') or run.meta['profile'])
            windows.add(text)
            t = trace['t_s']
            e = trace['desired_force_n'] - trace['measured_force_n']
            stats.append(error_stats(t, e, (lo, hi)))
            sel = (t > lo) & (t <= hi) & np.isfinite(e)
            pooled.append(np.abs(e[sel]))
            seeds.append(row.get('seed') if row.get('seed') is not None else len(seeds))
            if first is None:
                first = RunResult(t, trace['desired_force_n'], trace['measured_force_n'], trace['measured_force_n'],
                                  trace['position_m'], trace['command_v'], _state_on(trace, run), dict(run.meta))
        assert first is not None
        cells[(law, case)] = Cell(law, case, seeds, stats, first, np.concatenate(pooled), 0.0,
                                  window_text=' / '.join(sorted(windows)))
    return cells


def write_html(path: Path, title: str, markdown_text: str, figures: Sequence[Path]) -> Path:
    """One self-contained HTML page: the Markdown report, then every figure embedded."""
    import markdown

    body = markdown.markdown(markdown_text, extensions=['tables'])
    unlinked = [f for f in figures if f'src="{f.name}"' not in body]
    for fig in figures:                                   # figures the Markdown links to: embedded in place
        body = body.replace(f'src="{fig.name}"', f'src="{_data_uri(fig)}"')
    gallery = ''.join(f'<figure><img src="{_data_uri(f)}" alt="{html.escape(f.stem)}">'
                      f'<figcaption>{html.escape(f.stem)}</figcaption></figure>' for f in unlinked)
    page = f'''<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }}
th, td {{ border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }}
th {{ background: #f2f2f2; }} td:first-child, th:first-child {{ text-align: left; }}
img {{ max-width: 100%; }} figure {{ margin: 1.5em 0; }} figcaption {{ color: #666; font-size: 0.85em; }}
code {{ background: #f6f6f6; padding: 0 0.2em; }}
</style></head><body>
{body}
{gallery}
</body></html>
'''
    path.write_text(page)
    return path


def _data_uri(png: Path) -> str:
    return 'data:image/png;base64,' + base64.b64encode(png.read_bytes()).decode('ascii')
