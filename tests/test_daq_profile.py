"""The hardware graph profile on the daq path, against the fake NI rig (issue 14): the paper's wiring closes a loop.

usm_driver (``backend: daq``) and force_sensor (``backend: daq``) run unchanged through
``ear_force_fakes.fake_nidaqmx`` to ``python -m ear_force_fakes.fake_ni_rig``, which plays the board
(1 kHz sample clock, AO, encoder counter, AI, watchdog) around membrane_sim's plant and a C-867 for GCS
supervision. AITSMFC at Table I gains on the 0.2 N S-curve, recorded and analysed like a sim run.

The rig plays hardware, so it runs at SCHED_FIFO 60: on the lab PC the board's clock does not share the
CPU. The graph runs time-shared here, as in tests/test_hardware_profile.py, and with the stale-stream
timeouts and the AO watchdog relaxed (bench values: config/safety.yaml, 10 ms watchdog). The watchdog's own
reaction at 10 ms is tested in tests/test_fake_ni_rig.py.

The nodes run in two processes (LAYOUT): the drivers (usm_driver, force_sensor) in one, the supervisor, the
trajectory server and the controller in the other, as a lab would put them in a component container each. One
process per node, as ``ros2 run`` starts them, does not fit this 2-core machine: measured 2026-12-15 (top), the six
1 kHz processes, the rig, the recorder and the launcher's monitor take both cores (15-35 % each); the controller's
input queue then backs up to its depth, the sensor-to-command latency is 38-83 ms at p50 and about 100 ms at
p99, the loop oscillates by +-0.1 N around the 0.2 N S-curve and trips force_limit in 3 runs out of 3, once
with a peak of 0.338 N before the trip took (CI). All in one process (``--compose``, this test's layout until
2026-12-24) the graph's one GIL was at about 0.9 of a core (its main thread 47 %, the drivers' I/O threads 23 % and
15 %): a busy moment of the machine made it lag past the supervisor's 50 ms sample_late limit, and 8 of 12 runs
finished (2026-12-24, 18:28-18:31). In two processes (40-45 % of a core each) 12 of 12 finished right after
(18:37-18:40): e_rms 1.92-3.12 mN, latency p99 1.5-12 ms. At SCHED_FIFO, either layout stalls for 50-100 ms (RT
throttling, and the GIL handed between FIFO threads of one process) and misses the 10 ms watchdog.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from graph_util import HARDWARE_WALL_CLOCK, ROOT, OutputLines, clean_stale_fastdds_shm, ros_env

from force_analysis.bags import read_run
from force_analysis.metrics import error_stats
from force_analysis.runner import run_one
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import SCurve

pytestmark = pytest.mark.ros

DURATION_S = 5.0
E_RMS_FACTOR = 6.0
"""The daq graph's e_rms may be this many times the offline runner's (= lockstep's) for the same case (1.28 mN).

Measured 2026-12-24, in LAYOUT: 1.92 to 3.12 mN in 12 runs of 12 (x1.5 to x2.4); all in one process, the 8 runs of 12
that finished 2.45 to 4.20 mN. The laws are not the cause: offline, a second sample of delay and the AI's 16-bit
quantisation at the example calibration's gain (1.6 mN per LSB) give 1.77 mN. It is the latency of a time-shared
graph on two cores. (Before 2026-12-24 the bound was 40: runs whose law had driven the stage off the membrane before
the profile started reached x54, see START_DRIFT_M.)"""
LAYOUT = ('--compose', '--group', 'usm_driver,force_sensor')
"""The drivers in one process, the rest in another (see the module's docstring)."""
START_DRIFT_M = 1e-4
"""How far the stage may be from where the rig started it (0 m) at the bag's first sample, right before the profile
starts: 0.0 in the runs of 2026-12-24 since the enable-reset-start sequence waits for nothing; -0.2 to -1.6 mm in 9 of
18 runs before."""
STOP_S = 0.05
"""A tripped run's force peaks at most this long after its last command: the stage stops pushing once the trip
acts (0 V at the board's next edge, #24 to the C-867), and the sim's stage and membrane settle within it."""
DAQ = ['--set', 'usm_driver.backend=daq', '--set', 'usm_driver.daq.nidaqmx_module=ear_force_fakes.fake_nidaqmx',
       '--set', 'force_sensor.backend=daq', '--set', 'force_sensor.daq.nidaqmx_module=ear_force_fakes.fake_nidaqmx']
SHARED_MACHINE = ['--set', 'force_sensor.stale_timeout_s=0.5', '--set', 'safety_supervisor.force_timeout_s=0.5',
                  '--set', 'safety_supervisor.position_timeout_s=0.5',
                  '--set', 'safety_supervisor.command_trip_timeout_s=0.5',
                  '--set', 'usm_driver.safety.command_timeout_s=0.1', '--set', 'usm_driver.command_max_age_s=0.1',
                  '--set', 'force_controller.inputs.max_age_s=0.1', '--set', 'usm_driver.daq.watchdog_s=0.1',
                  '--set', 'usm_driver.daq.read_timeout_s=0.5',
                  '--monitor-priority', '0',
                  *[a for n in ('force_sensor', 'usm_driver', 'force_controller', 'trajectory_server',
                                'safety_supervisor', 'recorder') for a in ('--set', f'{n}.realtime.priority=0')]]


def _start_rig(tmp_path: Path) -> tuple[subprocess.Popen, str, int]:
    sock = str(tmp_path / 'rig.sock')
    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_fakes.fake_ni_rig', '--socket', sock, '--priority',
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


def _assert_safe_end(run, end: str) -> None:  # noqa: ANN001 - a force_analysis.bags run
    """A run that ended in a trip: the safety layer stopped the stage once it acted (the force peaks within STOP_S of
    the last command and never rises again)."""
    if not run.force.values.size or not run.command.values.size:
        return                                         # tripped before the run: nothing was driven
    t = (run.force.stamps - run.start_ns) * 1e-9
    t_cmd = (run.command.stamps - run.start_ns) * 1e-9
    i = int(np.argmax(run.force.values))
    assert t[i] <= t_cmd[-1] + STOP_S, (end, t[i], t_cmd[-1])
    assert run.force.values[t > t_cmd[-1] + STOP_S].max(initial=0.0) <= run.force.values[i], end


@HARDWARE_WALL_CLOCK
def test_the_paper_wiring_tracks_the_s_curve_at_table_i_gains(tmp_path: Path) -> None:
    """AITSMFC, Table I gains, 0.2 N S-curve, through both daq drivers: the run goes to its end without a trip, the
    force follows the S-curve and its e_rms is within E_RMS_FACTOR of the offline runner's (= lockstep's).

    Whatever the end, the board was left at 0 V and the C-867 stopped (#24); a run that tripped must also have
    stopped the stage once the trip acted (STOP_S) before it fails the test. A busy moment of this shared 2-core
    machine can still make the graph lag past the supervisor's 50 ms sample_late limit (left at its value: a graph
    running 60-100 ms behind checked the force limit late and peaked at 0.318-0.527 N, docs/safety.md's "A late
    supervisor"), or hold a driver's loop off its 100 ms watchdog at start-up: that attempt fails and is run again
    (HARDWARE_WALL_CLOCK). Measured 2026-12-24 in LAYOUT: 12 of 12 runs finished (the module's docstring).
    """
    clean_stale_fastdds_shm()
    rig, sock, port = _start_rig(tmp_path)
    try:
        proc = _launch(tmp_path, sock, port, *LAYOUT)
        out, err = proc.communicate(timeout=240)
    finally:
        rig_out, rig_err = _stop_rig(rig)
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    end = summary.get('end', '')
    assert "'#24': 1" in rig_err and 'last output 0 V' in rig_err, rig_err   # stopped, the stage left at 0 V
    run = read_run(summary['bag']) if summary.get('bag') and Path(summary['bag']).is_dir() else None
    if run is not None and end != 'finished':
        _assert_safe_end(run, end)
    assert (proc.returncode, end) == (0, 'finished'), f'{end!r}\n{out[-3000:]}{err[-3000:]}'
    assert run is not None and run.meta['graph'] == 'hardware' and run.meta['law'] == 'aitsmfc'
    t = (run.force.stamps - run.start_ns) * 1e-9
    assert run.force.values.max() < 0.3, run.force.values.max()     # no trip: the force limit never reached
    assert run.force.values[(t > 1.0) & (t < 1.6)].max() > 0.1, 'the loop never closed through the daq drivers'
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    # The stage had not moved when the profile started: the enable, the law's reset and the start follow one another
    # at once (launch._bring_up). Waited for, the law drove it 1.6 mm off the membrane on 0 N desired (e_rms x54).
    assert abs(run.position.values[0]) < START_DRIFT_M, run.position.values[0]
    from force_analysis.analyze import analyse_run

    row, _ = analyse_run(run)
    ref = run_one('aitsmfc', SCurve(duration_s=DURATION_S), PlantParams.from_file(), seed=0)
    offline = error_stats(ref.t_s, ref.error_n, (1.6, DURATION_S))
    print(f'\ndaq path, AITSMFC 0.2 N S-curve: e_rms {row["e_rms"] * 1e3:.2f} mN, e_max {row["e_max"] * 1e3:.2f} mN '
          f'over {row["n"]} samples; offline {offline.e_rms * 1e3:.2f} / {offline.e_max * 1e3:.2f} mN '
          f'(x{row["e_rms"] / offline.e_rms:.1f}); on time {summary["timing"].get("on_time_fraction")}')
    assert row['n'] > 1000, row                       # the window is covered, not a handful of samples
    assert row['e_rms'] < E_RMS_FACTOR * offline.e_rms, (row, offline)


def _stop_a_driver(tmp_path: Path) -> tuple[float, float, str]:
    """Start usm_driver on the rig, SIGSTOP it 0.5 s after it armed the watchdog; (ms since its last write at the
    expiry, ms from the SIGSTOP to the expiry, the driver's output after it resumed)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    rig, sock, port = _start_rig(tmp_path)
    node = None
    lines: list[str] = []
    t_stop = math.inf
    try:
        exe = ROOT / 'install' / 'usm_driver' / 'lib' / 'usm_driver' / 'usm_driver'
        cmd = [sys.executable, str(exe), '--ros-args', '--params-file', str(ROOT / 'config' / 'usm_driver.yaml'),
               '-p', 'backend:=daq', '-p', 'daq.nidaqmx_module:=ear_force_fakes.fake_nidaqmx',
               '-p', 'gcs.interface:=tcp', '-p', f'gcs.tcp_port:={port}']
        node = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                                env=dict(ros_env(), EAR_FORCE_FAKE_NI=sock))
        node_lines = OutputLines(node)
        for line in rig.stdout:                      # the rig says when the driver armed its watchdog
            lines.append(line)
            if 'watchdog armed' in line:
                break
        assert 'timeout_s=0.01' in lines[-1], lines
        time.sleep(0.5)                              # the driver's loop writing 0 V at 1 kHz
        node.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        for line in rig.stdout:
            lines.append(line)
            if 'watchdog expired' in line:
                break
    finally:
        node_out = ''
        if node is not None:
            node.send_signal(signal.SIGCONT)
            node_lines.wait('fault', 10.0)                    # resumed, its next write fails: wait for it, then stop
            node.terminate()
            node.wait(timeout=30)
            node_out = node_lines.text()
        _stop_rig(rig)
    expiry = next(line for line in lines if 'watchdog expired' in line)
    since_reset_ms = float(expiry.split('since_reset_ms=')[1].split()[0])
    t_exp = float(expiry.rsplit('t=', 1)[1])          # the rig's time.monotonic(): the same clock as t_stop
    return since_reset_ms, (t_exp - t_stop) * 1e3, node_out


STOP_ATTEMPTS = 3
"""The driver is started again (at most this often) when its watchdog expired before the SIGSTOP: a stall of its
Python loop of over 10 ms on this shared machine (seen 1 in 28 starts once usm_driver.node.main set
IO_SWITCH_INTERVAL_S, 4 in 14 before), which is the watchdog doing its job but not the case under test."""


def test_a_driver_that_stops_writing_is_cut_off_by_the_board_watchdog(tmp_path: Path) -> None:
    """Daq fault 1 with the real node: usm_driver (as ``ros2 run`` starts it, bench watchdog of 10 ms) frozen by
    SIGSTOP; the board forces 0 V at the first edge past the timeout, whatever the host does. The node alone, so
    that the machine's load cannot stall it first; the force-carrying case is tests/test_fake_ni_rig.py's."""
    early = []
    for attempt in range(STOP_ATTEMPTS):
        since_reset_ms, after_stop_ms, node_out = _stop_a_driver(tmp_path / f'attempt{attempt}')
        if after_stop_ms >= 0:
            break
        early.append(f'{-after_stop_ms:.0f} ms before')
    print(f'\nusm_driver stopped: the board put 0 V out {since_reset_ms:.2f} ms after its last write '
          f'({after_stop_ms:.1f} ms after the SIGSTOP; earlier attempts expired before it: {early or "none"})')
    assert after_stop_ms >= 0, f'the watchdog expired before the SIGSTOP in {STOP_ATTEMPTS} starts: {early}'
    assert 10.0 <= since_reset_ms < 10.0 + 5.0, since_reset_ms    # the rig at SCHED_FIFO keeps its 1 ms edges
    assert after_stop_ms < 10.0 + 5.0, after_stop_ms              # and that is the SIGSTOP's doing
    assert 'fault' in node_out and 'watchdog' in node_out, node_out[-2000:]   # resumed: the driver saw it

