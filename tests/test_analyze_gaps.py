"""analyze in lockstep: a sample any stream lacks is reported, per stream (not only a gap in the force stamps).

A lost command or encoder message drops its sample from the aligned trace, so the statistics quietly differ
from the offline run's (2026-12-24: a CI run's split-bag session differed by 2.8e-7 N in e_rms with
``missing_samples == 0``, which then looked at the force stamps only).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ear_force_common import interfaces as itf
from force_analysis.analyze import analyse_run
from force_analysis.bags import RunData, Series

N = 200


def _run(drop: dict[str, list[int]]) -> RunData:
    k = np.arange(N)

    def series(role: str, values: np.ndarray, extra: int = 0) -> Series:
        keep = ~np.isin(np.arange(N + extra), drop.get(role, []))
        s = np.arange(N + extra) * itf.SAMPLE_TIME_NS
        v = np.resize(values, N + extra)
        return Series(s[keep], v[keep])

    desired = 0.1 + 0.05 * np.sin(k / 30)
    force = desired - 1e-3 * np.cos(k / 7)
    return RunData(path=Path('synthetic'), force=series('force', force),
                   desired=series('desired', desired, extra=1),     # the trajectory_server is one sample ahead
                   position=series('position', 1e-3 + 0 * k), command=series('command', 0.5 + 0 * k),
                   meta={'mode': 'lockstep', 'law': 'pi_dob'}, counts={}, received={})


def test_a_complete_lockstep_bag_reports_no_gap() -> None:
    row, trace = analyse_run(_run({}))
    assert row['missing_by_stream'] == {'force': 0, 'position': 0, 'desired': 0, 'command': 0}
    assert row['missing_samples'] == 0 and trace['t_s'].size == N
    assert not any('missing from the bag' in n for n in row['notes'])


@pytest.mark.parametrize('role', ['command', 'position', 'force'])
def test_a_sample_one_stream_lacks_is_counted_for_that_stream(role: str) -> None:
    row, trace = analyse_run(_run({role: [50, 51, 120]}))
    assert row['missing_by_stream'][role] == 3
    assert sum(row['missing_by_stream'].values()) == 3 and row['missing_samples'] == 3
    assert trace['t_s'].size == N - 3                       # the rows the trace lost, now explained
    assert any('missing from the bag' in n and f'{role} 3' in n for n in row['notes']), row['notes']


def test_the_streams_ends_do_not_count_as_gaps() -> None:
    """The recorder stops after the last command; the desired force runs one sample ahead: no gap there."""
    row, _ = analyse_run(_run({'command': [N - 1], 'position': [N - 1]}))
    assert row['missing_samples'] == 0, row['missing_by_stream']


def test_a_stream_that_stops_early_is_counted_to_the_others_end() -> None:
    """One writer's stream lost for good after sample 19 (the recorder's shared-memory port, test_lockstep_stall):
    the samples after it are missing, not a shorter run."""
    row, _ = analyse_run(_run({'desired': list(range(20, N + 1))}))
    # Counted to two samples before the newest stamp: the force's last, N - 1 (samples 20 .. N - 3).
    assert row['missing_by_stream'] == {'force': 0, 'position': 0, 'desired': N - 22, 'command': 0}
    assert row['missing_samples'] == N - 22
    assert any('missing from the bag' in n and f'desired {N - 22}' in n for n in row['notes']), row['notes']
