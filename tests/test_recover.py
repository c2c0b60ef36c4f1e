"""Crash safety: a recorder killed with SIGKILL leaves a bag that one command recovers."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from graph_util import ROOT

from ear_force_recorder.recover import main as recover_main
from force_analysis.bags import read_run

WRITER = textwrap.dedent('''
    import os, signal, sys, time
    import numpy as np
    from rosbags.typesys import Stores, get_typestore
    from ear_force_common import interfaces as itf
    from ear_force_recorder.bag import BagWriter

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    w = BagWriter(sys.argv[1], flush_period_s=0.2, run_metadata={'law': 'pi', 'seed': 3})
    w.add_topic('/force/wrench', itf.WRENCH.type, itf.WRENCH.qos)
    w.add_topic('/stage/command', itf.COMMAND.type, itf.COMMAND.qos)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < 2.0:            # 2 s of a 1 kHz graph, two topics
        stamp = T['builtin_interfaces/msg/Time'](0, k * 1_000_000)
        wrench = T['geometry_msgs/msg/WrenchStamped'](
            T['std_msgs/msg/Header'](stamp, 'tool'),
            T['geometry_msgs/msg/Wrench'](T['geometry_msgs/msg/Vector3'](0, 0, 1e-3 * k),
                                          T['geometry_msgs/msg/Vector3'](0, 0, 0)))
        cmd = T['sensor_msgs/msg/JointState'](T['std_msgs/msg/Header'](stamp, ''), ['voltage_v'],
                                              np.array([0.1]), np.zeros(0), np.zeros(0))
        w.write('/force/wrench', k * 1_000_000, ts.serialize_cdr(wrench, itf.WRENCH.type))
        w.write('/stage/command', k * 1_000_000, ts.serialize_cdr(cmd, itf.COMMAND.type))
        k += 1
        time.sleep(0.001)
    print(k, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)           # no close: no metadata.yaml, no MCAP summary
''')


def test_sigkilled_bag_is_recovered_by_one_command(tmp_path: Path, capsys) -> None:
    bag = tmp_path / 'killed'
    proc = subprocess.run([sys.executable, '-c', WRITER, str(bag)], capture_output=True, text=True, cwd=ROOT,
                          timeout=60)
    assert proc.returncode == -9, proc.stderr
    written = int(proc.stdout.strip())
    assert written > 1000 and not (bag / 'metadata.yaml').exists()
    assert recover_main([str(bag)]) == 0
    out = tmp_path / 'killed_recovered'
    assert f'into {out}' in capsys.readouterr().out
    run = read_run(out)
    recovered = len(run.force)
    # Lost at most what was not flushed yet: the 0.2 s flush period at the ~1 kHz write rate
    # (plus a margin for a slow machine), and never more than was written.
    rate = written / 2.0
    assert written - 0.3 * rate - 20 <= recovered <= written
    assert len(run.command) == recovered or abs(len(run.command) - recovered) <= 1
    assert run.meta == {'law': 'pi', 'seed': 3}
    info = (out / 'metadata.yaml').read_text()
    assert 'recovered.from' in info and 'recovered.stopped_at' in info


def test_recover_refuses_what_is_not_there(tmp_path: Path, capsys) -> None:
    assert recover_main([str(tmp_path / 'nope')]) == 2
    (tmp_path / 'empty').mkdir()
    assert recover_main([str(tmp_path / 'empty')]) == 2
    err = capsys.readouterr().err
    assert 'no such file or folder' in err and 'no .mcap file to recover' in err
