"""The safety layer in the simulated graph: a force over the limit ends in the safe state (issue 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from graph_util import clean_stale_fastdds_shm, launch

from force_analysis.bags import read_run

# A lockstep run, nothing timed on the wall clock: scripts/test.sh runs it in its parallel phase.
pytestmark = [pytest.mark.ros, pytest.mark.parallel_safe]


def test_a_force_over_the_limit_trips_retracts_and_fails_the_run(tmp_path: Path) -> None:
    """Supervisor limit 0.1 N under a 0.2 N S-curve: the guard trips on the first sample over it (the launcher hands
    it the supervisor's limit), retracts, 0 N; the supervisor trips too and the run exits 1."""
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
    # The supervisor's limit is the graph's: the launcher hands it to membrane_sim's guard (safety.force_limit_n),
    # which trips on the first sample over it and retracts from the next command on, in sim time, as
    # deterministic as the loop. (Before, the guard kept 0.30 N and only the supervisor, outside the lockstep
    # loop, caught it: 24 samples later on a quiet machine, 85 in a loaded CI run, peak 0.157 N.)
    # The plant's momentum and the sensor's noise carry it a little past the sample that tripped.
    assert f.max() < f[k_trip] + 0.002, (f.max(), f[k_trip])
    x = run.position.values
    backing = np.flatnonzero(x[k_trip:] < x[k_trip] - 5e-5)           # 0.05 mm back from where it tripped
    assert backing.size, 'the stage never retracted'
    k_back = k_trip + int(backing[0])
    print(f'\nretract from sample {k_trip} + {k_back - k_trip}; peak {f.max():.4f} N')
    assert k_back - k_trip < 30, 'the retract took more than 30 ms of sim time to move the stage back 0.05 mm'
    assert np.all(f[k_back + 100:] < 0.01), 'the tool did not come off the membrane within 0.1 s of the retract'
    # Retracted by about retract_distance_m (1 mm). Judged at the retract's deepest point, not the bag's last
    # sample: at 0 V the simulated stage relaxes back towards x = 0 (the k x term of eq. (2), b/k about 1.9 s),
    # so the last sample depends on how long the graph ran after the trip (859 samples on 2026-12-24: 0.88 mm).
    assert x[k_trip] - x[k_trip:].min() > 0.9e-3, (x[k_trip], x[k_trip:].min())
