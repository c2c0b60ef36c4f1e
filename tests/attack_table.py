"""The attack suite's table of cases (tests/test_attacks.py), printed in the session's summary.

The table used to be printed when the module ended. The lockstep cases now run on pytest-xdist workers
(scripts/test.sh's parallel phase), whose output pytest does not show, so a worker hands its rows to the
controller (xdist's ``workeroutput``) and the controller prints them after the run, as a plain run does.
No rclpy here: conftest.py imports this in every test session.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

TABLES = pytest.StashKey[list[tuple[list[dict[str, Any]], str]]]()
"""The tables this session prints: (rows, where their JSON is), one per process that ran attack cases."""
WORKER_KEY = 'attack_table'


def report_attack_table(config: pytest.Config, rows: list[dict[str, Any]], path: Path) -> None:
    """Hand a module's rows (written to ``path``) to the session summary: the controller's, under xdist."""
    table = ([dict(r) for r in rows], str(path))
    workeroutput = getattr(config, 'workeroutput', None)      # set on an xdist worker only
    if workeroutput is not None:
        workeroutput[WORKER_KEY] = table
    else:
        config.stash.setdefault(TABLES, []).append(table)


def collect_worker_table(config: pytest.Config, workeroutput: dict[str, Any]) -> None:
    """On the controller, when a worker ends: keep its table, if it ran attack cases."""
    table = workeroutput.get(WORKER_KEY)
    if table:
        rows, path = table
        config.stash.setdefault(TABLES, []).append((list(rows), str(path)))


def table_lines(rows: list[dict[str, Any]], path: str) -> list[str]:
    """case, mode, force peak and outcome, a line each, then where the JSON is."""
    lines = [f'{"case":<34} {"mode":<9} {"peak N":>8}  outcome']
    for r in rows:
        peak = r['peak_n']
        shown = '—' if peak is None or (isinstance(peak, float) and math.isnan(peak)) else f'{peak:.4f}'
        lines.append(f'{r["case"]:<34} {r["mode"]:<9} {shown:>8}  {r["outcome"]}')
    lines.append(f'(table written to {path})')
    return lines


def print_tables(config: pytest.Config, write_line: Any) -> None:
    """Every table the session gathered, each after a blank line."""
    for rows, path in config.stash.get(TABLES, []):
        write_line('')
        for line in table_lines(rows, path):
            write_line(line)
