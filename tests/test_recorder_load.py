"""Nothing lost: the recorder at 6 topics x 1 kHz for 60 s holds exactly what the publishers sent."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, ros_env

from force_analysis.bags import read_run

pytestmark = pytest.mark.ros

SECONDS = 60.0


def test_recorder_loses_nothing_at_6_topics_1khz_for_60_s(tmp_path: Path) -> None:
    clean_stale_fastdds_shm()
    env = ros_env()
    bag = tmp_path / 'load'
    topics = '[stage/joint_states, force/wrench, force/desired, stage/command, force_controller/state, /clock]'
    rec = subprocess.Popen([sys.executable, '-m', 'ear_force_recorder.node', '--ros-args', '-p', f'bag_path:={bag}',
                            '-p', f'topics:={topics}'], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        pub = subprocess.run([sys.executable, '-m', 'ear_force_recorder.loadgen', '--seconds', str(SECONDS)],
                             env=env, cwd=ROOT, capture_output=True, text=True, timeout=SECONDS + 90)
        assert pub.returncode == 0, pub.stderr
        sent = json.loads(pub.stdout.strip().splitlines()[-1])['sent']
    finally:
        time.sleep(0.5)
        rec.send_signal(signal.SIGINT)
        log, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, log
    run = read_run(bag)
    total = sum(sent.values())
    assert total >= 6 * 0.9 * 1000 * SECONDS, sent            # the publisher kept close to 1 kHz
    for topic, n in sent.items():
        assert run.received[topic] == n, (topic, n, run.received[topic])
        assert run.counts[topic] == n, (topic, n, run.counts[topic])
