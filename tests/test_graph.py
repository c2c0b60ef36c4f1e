"""The node graph over real Fast DDS: separate processes and composed, lockstep and real time.

Each run starts the real nodes with the real launcher in its own DDS domain with discovery
limited to localhost. Stale Fast DDS files in /dev/shm are removed before the runs.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from graph_util import ROOT, WALL_CLOCK, alive, clean_stale_fastdds_shm, launch, ros_env, trace

from ear_force_common import interfaces as itf
from force_analysis.runner import run_one
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import SCurve

pytestmark = pytest.mark.ros

SHORT = ('--set', 'trajectory_server.scurve.duration_s=2.0')
SEED = 5
LOCKSTEP = pytest.mark.parallel_safe
"""A lockstep run that times nothing on the wall clock: scripts/test.sh runs it in its parallel phase (the real-time
tests and the start-up failure, timed, in the serial one)."""


@pytest.fixture(scope='module', autouse=True)
def _clean_shm() -> None:
    clean_stale_fastdds_shm()


@pytest.fixture(scope='module')
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess, dict]:
    run_dir = tmp_path_factory.mktemp('lockstep')
    proc, summary = launch(run_dir, '--mode', 'lockstep', '--law', 'aitsmfc', '--seed', str(SEED), *SHORT)
    return run_dir, proc, summary


@LOCKSTEP
def test_lockstep_run_finishes_cleanly(lockstep_run) -> None:
    run_dir, proc, summary = lockstep_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert summary['end'] == 'finished'
    assert summary['exit_codes'] == {'safety_supervisor': 0, 'membrane_sim': 0, 'trajectory_server': 0,
                                     'force_controller': 0}
    assert 'e_rms' in proc.stdout and 'paper' in proc.stdout
    for name in ('membrane_sim', 'trajectory_server', 'force_controller'):
        assert (run_dir / f'{name}.log').stat().st_size > 0


@LOCKSTEP
def test_lockstep_reproduces_the_offline_runner_bit_for_bit(lockstep_run) -> None:
    run_dir, _, _ = lockstep_run
    got = trace(run_dir)
    ref = run_one('aitsmfc', SCurve(duration_s=2.0), PlantParams.from_file(), seed=SEED)
    n = ref.t_s.size
    assert got['t_s'].size >= n
    np.testing.assert_array_equal(got['t_s'][:n], ref.t_s)
    for key in ('desired_force_n', 'measured_force_n', 'position_m', 'command_v'):
        np.testing.assert_array_equal(got[key][:n], getattr(ref, key), err_msg=key)


@LOCKSTEP
def test_topics_types_and_lockstep_rates(lockstep_run) -> None:
    _, _, summary = lockstep_run
    topics = summary['topics']
    for t in itf.TOPICS:
        name = t.name if t.name.startswith('/') else '/' + t.name
        assert name in topics, f'{name} missing; graph has {sorted(topics)}'
        assert topics[name] == [t.type], name
    # Lockstep: exactly one sample per simulated millisecond on every stream, none missing.
    assert summary['missing_samples'] == 0
    for stream in ('force', 'desired', 'position', 'command'):
        r = summary['received'][stream]
        span = r['last_s'] - r['first_s']
        assert r['count'] == pytest.approx(span * 1000 + 1, abs=1), stream
        assert span >= 2.0


@LOCKSTEP
def test_two_lockstep_runs_are_identical_and_composition_changes_nothing(lockstep_run, tmp_path: Path) -> None:
    first = trace(lockstep_run[0])
    proc, _ = launch(tmp_path, '--mode', 'lockstep', '--law', 'aitsmfc', '--seed', str(SEED), '--compose', *SHORT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    second = trace(tmp_path)
    n = min(first['t_s'].size, second['t_s'].size)
    assert n > 2000
    for key in ('measured_force_n', 'position_m', 'command_v'):
        np.testing.assert_array_equal(first[key][:n], second[key][:n], err_msg=key)


@LOCKSTEP          # its supervisor tripped force_stale beside a worker before it read /clock itself (2026-12-25)
def test_a_group_of_nodes_shares_one_process_and_changes_nothing(lockstep_run, tmp_path: Path) -> None:
    """--group: the named nodes in one process (a log named by them), the others one per process; lockstep still
    gives the per-node run's trace to the bit."""
    proc, summary = launch(tmp_path, '--mode', 'lockstep', '--law', 'aitsmfc', '--seed', str(SEED),
                           '--group', 'force_controller,membrane_sim', *SHORT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'processes membrane_sim+force_controller, the others one per node' in proc.stdout
    assert summary['processes'] == {'membrane_sim+force_controller': ['membrane_sim', 'force_controller'],
                                    'trajectory_server': ['trajectory_server'],
                                    'safety_supervisor': ['safety_supervisor']}, summary['processes']
    assert set(summary['exit_codes']) == set(summary['processes']) and not any(summary['exit_codes'].values())
    assert (tmp_path / 'membrane_sim+force_controller.log').is_file()
    assert not (tmp_path / 'force_controller.log').exists()
    first, second = trace(lockstep_run[0]), trace(tmp_path)
    n = min(first['t_s'].size, second['t_s'].size)
    assert n > 1900
    for key in ('measured_force_n', 'position_m', 'command_v'):
        np.testing.assert_array_equal(first[key][:n], second[key][:n], err_msg=key)


@LOCKSTEP
def test_invalid_parameters_are_rejected_with_a_reason_and_the_run_goes_on(tmp_path: Path) -> None:
    proc, summary = launch(tmp_path, '--mode', 'lockstep', '--law', 'aitsmfc', '--seed', '1', *SHORT,
                           '--at', '0.5:force_controller.aitsmfc.rho=1.5',
                           '--at', '0.7:force_controller.law=pid',
                           '--at', '0.9:force_controller.aitsmfc.sigma2=-3.0')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert re.search(r'aitsmfc\.rho = 1\.5 rejected: rho = 1\.5 is outside \(0, 1\)', out), out
    assert "law = 'pid' rejected: law = 'pid' is unknown; allowed: pi, mb_itsmfc, mf_itsmfc, aitsmfc" in out
    assert 'sigma2 = -3.0 rejected: sigma2 = -3 is outside' in out
    assert summary['missing_samples'] == 0 and summary['samples'] >= 2001


@LOCKSTEP
def test_law_switch_mid_run_keeps_the_voltage_continuous(tmp_path: Path) -> None:
    proc, _ = launch(tmp_path, '--mode', 'lockstep', '--law', 'aitsmfc', '--seed', '2', *SHORT,
                     '--at', '1.0:force_controller.law=mb_itsmfc')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    log = (tmp_path / 'force_controller.log').read_text()
    m = re.search(r'law aitsmfc -> mb_itsmfc \(bumpless\) after the sample stamped (\d+) ns', log)
    assert m, log
    got = trace(tmp_path)
    k = int(np.searchsorted(got['stamp_ns'], int(m.group(1))))
    assert got['stamp_ns'][k] == int(m.group(1)) and 900 < k < 1300
    # The new law's first command equals the old law's last one exactly; afterwards it moves on.
    assert got['command_v'][k + 1] == got['command_v'][k]
    assert not np.all(got['command_v'][k + 1:k + 200] == got['command_v'][k])


@WALL_CLOCK
def test_realtime_run_composed(tmp_path: Path) -> None:
    """The composed graph in real time, with our fifth law (the paper's AITSMFC runs in the other graph tests)."""
    proc, _ = launch(tmp_path, '--mode', 'realtime', '--law', 'cs_itsmfc', '--compose', *SHORT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = trace(tmp_path)
    assert np.all(np.diff(got['stamp_ns']) > 0)
    # Real time: the trace spans the profile. How many ticks the loop stepped per second is timing, for the benchmark
    # (CI, 2026-12-23: 858 steps in 2.38 s on a loaded machine, where this asserted more than 500 per s; then 723
    # steps where it asserted more than 1000 in all).
    span = (got['stamp_ns'][-1] - got['stamp_ns'][0]) * 1e-9
    assert span >= 2.0 and got['t_s'].size > 500
    assert float(np.sqrt(np.mean((got['desired_force_n'] - got['measured_force_n'])[got['t_s'] > 1.6] ** 2))) < 0.01


def test_a_node_that_fails_at_start_fails_the_launch(tmp_path: Path) -> None:
    proc, summary = launch(tmp_path, '--mode', 'lockstep', '--set', 'force_controller.sync=sometimes', *SHORT,
                           timeout_s=120)
    assert proc.returncode == 1
    assert 'node exited during start-up' in proc.stderr
    assert "sync = 'sometimes' is unknown" in (tmp_path / 'force_controller.log').read_text()
    assert not any(alive(p) for p in summary['pids'])


SIGNAL_CASE_WATCHDOGS = ('--set', 'safety_supervisor.command_trip_timeout_s=2.0',
                         '--set', 'safety_supervisor.force_timeout_s=2.0',
                         '--set', 'safety_supervisor.position_timeout_s=2.0')
"""The Ctrl-C case tests the stop, not the timing: its supervisor's stale-stream trips at 2 s, not the sim
profile's 0.5 s. On 2 cores a 0.5 s stall of the per-node real-time graph right after it came up once tripped
command_stale before the SIGINT (CI, 2026-12-15: exit 1, not 130), as in the attack suite's real-time cases."""


@WALL_CLOCK
def test_ctrl_c_stops_everything_and_leaves_no_process(tmp_path: Path) -> None:
    cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--root', str(ROOT), '--run-dir', str(tmp_path),
           '--mode', 'realtime', '--set', 'trajectory_server.scurve.duration_s=60', *SIGNAL_CASE_WATCHDOGS]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ros_env(),
                            cwd=ROOT)
    lines = []
    deadline = time.monotonic() + 60
    for line in proc.stdout:
        lines.append(line)
        if 'every topic flows' in line or time.monotonic() > deadline:
            break
    time.sleep(1.0)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 20
    assert proc.returncode == 130, ''.join(lines) + rest
    import json

    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['end'] == 'interrupted'
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    assert not any(alive(p) for p in summary['pids'])
