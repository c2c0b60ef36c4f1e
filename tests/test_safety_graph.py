"""The safety layer in the simulated graph: a force over the limit ends in the safe state (issue 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from graph_util import clean_stale_fastdds_shm, launch

from force_analysis.bags import read_run

pytestmark = pytest.mark.ros


def test_a_force_over_the_limit_trips_retracts_and_fails_the_run(tmp_path: Path) -> None:
    """Supervisor limit 0.1 N under a 0.2 N S-curve: trip on the first sample over it, retract, 0 N, exit 1."""
    clean_stale_fastdds_shm()
    proc, summary = launch(tmp_path / 'run', '--mode', 'lockstep', '--law', 'aitsmfc', '--record', '--bag-dir',
                           str(tmp_path / 'bags'), '--set', 'safety_supervisor.force_limit_n=0.1',
                           '--set', 'trajectory_server.scurve.duration_s=2.5')
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'safety trip' in proc.stdout + proc.stderr and 'force_limit' in proc.stdout + proc.stderr
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    run = read_run(summary['bag'])
    assert run.counts['/safety/tripped'] >= 2 and run.counts['/safety/status'] >= 2   # false at start, then true
    f = run.force.values
    over = np.flatnonzero(f > 0.1)
    assert over.size, 'the force never passed the limit'
    k_trip = over[0]
    # The trip reaches the plant through safety/status within a few samples (lockstep: sim time stands while
    # the message travels); from then on the command is the guard's retract and the force falls to 0.
    assert f.max() < 0.13, f.max()
    assert np.all(f[k_trip + 100:] < 0.01), 'the tool did not come off the membrane within 0.1 s'
    x = run.position.values
    assert x[k_trip] - x[-1] > 0.9e-3, (x[k_trip], x[-1])        # retracted by about retract_distance_m (1 mm)
