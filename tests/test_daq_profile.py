"""The hardware graph profile on the daq path, against the fake NI rig (issue 14): the paper's wiring closes a loop.

usm_driver (``backend: daq``) and force_sensor (``backend: daq``) run unchanged through
``ear_force_bringup.fake_nidaqmx`` to ``python -m ear_force_bringup.fake_ni_rig``, which plays the board
(1 kHz sample clock, AO, encoder counter, AI, watchdog) around membrane_sim's plant and a C-867 for GCS
supervision. AITSMFC at Table I gains on the 0.2 N S-curve, recorded and analysed like a sim run.

The rig plays hardware, so it runs at SCHED_FIFO 60 above the graph's 50: on the lab PC the board's
clock does not share the CPU. The stale-stream timeouts and the AO watchdog are relaxed for this shared
2-core machine as in tests/test_hardware_profile.py (the bench values: config/safety.yaml, 10 ms watchdog);
the watchdog's own reaction at 10 ms is tested in tests/test_fake_ni_rig.py and below with the driver stopped.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, ros_env

from force_analysis.bags import read_run
from force_analysis.metrics import error_stats
from force_analysis.runner import run_one
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import SCurve

pytestmark = pytest.mark.ros

DURATION_S = 5.0
E_RMS_FACTOR = 15.0
"""The daq graph's e_rms may be this many times the offline runner's (= lockstep's) for the same case.

Measured 2026-12-15 on the 2-core CI machine: 10.4 mN against 1.3 mN offline (8x) with other jobs running;
the real-time graph adds a sample of transport delay, scheduling jitter and the AI's 16-bit quantisation
(1.6 mN per LSB with the example calibration's gain of 16). docs/benchmarks.md has the numbers."""
DAQ = ['--set', 'usm_driver.backend=daq', '--set', 'usm_driver.daq.nidaqmx_module=ear_force_bringup.fake_nidaqmx',
       '--set', 'force_sensor.backend=daq', '--set', 'force_sensor.daq.nidaqmx_module=ear_force_bringup.fake_nidaqmx']
SHARED_MACHINE = ['--set', 'force_sensor.stale_timeout_s=0.5', '--set', 'safety_supervisor.force_timeout_s=0.5',
                  '--set', 'safety_supervisor.position_timeout_s=0.5',
                  '--set', 'safety_supervisor.command_trip_timeout_s=0.5',
                  '--set', 'usm_driver.safety.command_timeout_s=0.1', '--set', 'usm_driver.command_max_age_s=0.1',
                  '--set', 'force_controller.inputs.max_age_s=0.1']


def _start_rig(tmp_path: Path) -> tuple[subprocess.Popen, str, int]:
    sock = str(tmp_path / 'rig.sock')
    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_bringup.fake_ni_rig', '--socket', sock, '--priority',
                             '60'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=ros_env())
    line = proc.stdout.readline()
    assert line.startswith('fake NI rig ready: socket'), line + proc.stderr.read()
    return proc, sock, int(line.rsplit(':', 1)[1])


def _launch(tmp_path: Path, sock: str, port: int, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--root', str(ROOT), '--run-dir', str(tmp_path / 'run'),
           '--graph', 'config/graph_hardware.yaml', '--mode', 'realtime', '--law', 'aitsmfc', '--record',
           '--bag-dir', str(tmp_path / 'bags'), '--set', 'usm_driver.gcs.interface=tcp',
           '--set', f'usm_driver.gcs.tcp_port={port}', '--set', f'trajectory_server.scurve.duration_s={DURATION_S}',
           *DAQ, *SHARED_MACHINE, *extra]
    env = dict(ros_env(), EAR_FORCE_FAKE_NI=sock)
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _stop_rig(proc: subprocess.Popen) -> tuple[str, str]:
    proc.terminate()
    return proc.communicate(timeout=10)


def test_the_paper_wiring_tracks_the_s_curve_at_table_i_gains(tmp_path: Path) -> None:
    """AITSMFC, Table I gains, 0.2 N S-curve, through both daq drivers: to the end without a trip, e_rms bounded."""
    clean_stale_fastdds_shm()
    rig, sock, port = _start_rig(tmp_path)
    try:
        proc = _launch(tmp_path, sock, port, '--set', 'usm_driver.daq.watchdog_s=0.1')
        out, err = proc.communicate(timeout=240)
    finally:
        rig_out, rig_err = _stop_rig(rig)
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert (proc.returncode, summary.get('end')) == (0, 'finished'), out + err + rig_out + rig_err
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    assert 'watchdog expired' not in rig_out, rig_out
    run = read_run(summary['bag'])
    assert run.meta['graph'] == 'hardware' and run.meta['law'] == 'aitsmfc'
    from force_analysis.analyze import analyse_run

    row, _ = analyse_run(run)
    ref = run_one('aitsmfc', SCurve(duration_s=DURATION_S), PlantParams.from_file(), seed=0)
    offline = error_stats(ref.t_s, ref.error_n, (1.6, DURATION_S))
    print(f'\ndaq path, AITSMFC 0.2 N S-curve: e_rms {row["e_rms"] * 1e3:.2f} mN, e_max {row["e_max"] * 1e3:.2f} mN '
          f'over {row["n"]} samples; offline {offline.e_rms * 1e3:.2f} / {offline.e_max * 1e3:.2f} mN '
          f'(x{row["e_rms"] / offline.e_rms:.1f}); on time {summary["timing"].get("on_time_fraction")}')
    assert row['n'] > 1000, row                       # the window is covered, not a handful of samples
    assert row['e_rms'] < E_RMS_FACTOR * offline.e_rms, (row, offline)
    assert max(run.force.values) < 0.3 + 0.02          # the force limit held
    assert "'#24': 1" in rig_err and 'last output 0 V' in rig_err, rig_err   # stopped, the stage left at 0 V


def test_a_driver_that_stops_writing_is_cut_off_by_the_board_watchdog(tmp_path: Path) -> None:
    """Daq fault 1 in the graph: usm_driver frozen (SIGSTOP) mid-profile; the board puts 0 V out within its 10 ms
    watchdog, whatever the host does; the supervisor then trips position_stale."""
    clean_stale_fastdds_shm()
    rig, sock, port = _start_rig(tmp_path)
    try:
        proc = _launch(tmp_path, sock, port)
        for line in proc.stdout:
            if 'trajectory_server: running' in line or 'every topic flows' in line:
                break
        time.sleep(2.0)                               # mid-profile, the tool on the membrane
        found = subprocess.run(['pgrep', '-f', f'lib/usm_driver/usm_driver .*{tmp_path / "run"}'],
                               capture_output=True, text=True).stdout.split()
        assert found, 'usm_driver is not running'
        pid = int(found[0])
        os.kill(pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            out, err = proc.communicate(timeout=60)
        finally:
            os.kill(pid, signal.SIGCONT)
    finally:
        rig_out, rig_err = _stop_rig(rig)
    expiries = [line for line in rig_out.splitlines() if 'watchdog expired' in line]
    assert expiries, rig_out + rig_err
    since_reset_ms = float(expiries[0].split('since_reset_ms=')[1].split()[0])
    t_exp = float(expiries[0].rsplit('t=', 1)[1])
    print(f'\nusm_driver stopped: the board put 0 V out {since_reset_ms:.2f} ms after its last write '
          f'({(t_exp - t_stop) * 1e3:.1f} ms after the SIGSTOP)')
    assert 10.0 <= since_reset_ms < 10.0 + 50.0
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert proc.returncode == 1 and 'position_stale' in summary['end'], summary['end']
