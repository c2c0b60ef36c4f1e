"""The `hardware` graph profile end to end against the fake rig (issue 5): graph up, a short S-curve, a clean stop.

usm_driver talks GCS to the fake C-867 over localhost TCP (pipython's own gateway), force_sensor reads
the fake FS1500NS frames from a pty, and the fake rig couples them through the simulated membrane, so
the force loop is closed through both drivers, the supervisor and the controller exactly as on the
bench. Timeouts are relaxed for this shared 2-core machine (a 50 ms stall is common here under load);
the profile's own values stay as config/safety.yaml has them.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, launch, ros_env

from force_analysis.bags import read_run

pytestmark = pytest.mark.ros

SHARED_MACHINE = ['--set', 'force_sensor.stale_timeout_s=0.5', '--set', 'safety_supervisor.force_timeout_s=0.5',
                  '--set', 'safety_supervisor.position_timeout_s=0.5',
                  '--set', 'safety_supervisor.command_trip_timeout_s=0.5',
                  '--set', 'usm_driver.safety.command_timeout_s=0.1']


@pytest.fixture
def rig(tmp_path: Path):
    """The fake rig in its own process: (TCP port, sensor path)."""
    link = tmp_path / 'fs1500ns'
    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_bringup.fake_rig', '--tcp-port', '0', '--link',
                             str(link)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=ros_env())
    line = proc.stdout.readline()
    assert line.startswith('fake rig ready: tcp 127.0.0.1:'), line + proc.stderr.read()
    port = int(line.split('127.0.0.1:', 1)[1].split(',', 1)[0])
    yield port, link, proc
    proc.terminate()
    proc.communicate(timeout=10)


def test_the_hardware_profile_runs_an_s_curve_against_the_fakes(tmp_path: Path, rig) -> None:
    port, link, rig_proc = rig
    clean_stale_fastdds_shm()
    proc, summary = launch(
        tmp_path / 'run', '--graph', 'config/graph_hardware.yaml', '--mode', 'realtime', '--law', 'mb_itsmfc',
        '--record', '--bag-dir', str(tmp_path / 'bags'),
        '--set', 'usm_driver.gcs.interface=tcp', '--set', f'usm_driver.gcs.tcp_port={port}',
        '--set', 'usm_driver.gcs.timeout_ms=1000', '--set', 'usm_driver.gcs.errcheck=false',
        '--set', f'force_sensor.serial.port={link}',
        '--set', 'trajectory_server.scurve.amplitude_n=0.05', '--set', 'trajectory_server.scurve.duration_s=3.0',
        *SHARED_MACHINE, timeout_s=240.0)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert summary['end'] == 'finished'
    assert summary['exit_codes'] == {'recorder': 0, 'safety_supervisor': 0, 'usm_driver': 0, 'force_sensor': 0,
                                     'trajectory_server': 0, 'force_controller': 0}, summary['exit_codes']
    run = read_run(summary['bag'])
    assert run.meta['graph'] == 'hardware' and 'usm_driver' in run.meta['hardware']
    assert run.meta['hardware']['force_sensor_calibration']['serial_number'].startswith('EXAMPLE')
    span = (run.force.stamps[-1] - run.force.stamps[0]) * 1e-9
    assert len(run.force) / span > 900, 'force_sensor did not stream at 1 kHz'          # from the fake's frames
    assert len(run.position) / span > 100, 'usm_driver did not publish the encoder'      # GCS POS? polling
    t = (run.force.stamps - run.start_ns) * 1e-9
    f = run.force.values
    assert f[t > 2.0].mean() > 0.02, 'the tool never pressed on the fake membrane'       # the loop is closed
    assert np.all(f < 0.3) and run.counts['/safety/status'] >= 1
    rig_proc.terminate()
    _, err = rig_proc.communicate(timeout=10)
    assert "'#24': 1" in err, err                                   # the driver stopped the controller at shutdown
