"""Nothing lost: the recorder at 6 topics x 1 kHz for 20 s holds exactly what the publishers sent.

The rate the publisher kept is printed, not asserted: on a machine the two processes saturate the publisher falls
behind 1 kHz (CI, 2026-12-23: 40 645 of 60 000 per topic in 60 s), and how fast the recorder can go is the
benchmark's question (``python -m ear_force_recorder.benchmark``, docs/benchmarks.md). That it loses nothing of what
was sent is this test's.
"""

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

SECONDS = 20.0


def test_recorder_loses_nothing_at_6_topics_1khz_for_20_s(tmp_path: Path) -> None:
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
    print(f'the publisher kept {total / 6 / SECONDS:.0f} messages/s per topic of 1000 ({total} sent)')
    assert total > 0, sent
    for topic, n in sent.items():
        assert run.received[topic] == n, (topic, n, run.received[topic])
        assert run.counts[topic] == n, (topic, n, run.counts[topic])
