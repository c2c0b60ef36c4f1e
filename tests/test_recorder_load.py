"""Nothing lost: the recorder at 6 topics x 1 kHz for 60 s holds exactly what the publishers sent."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, ros_env

from force_analysis.bags import read_run

pytestmark = pytest.mark.ros

SECONDS = 60.0
PUBLISHER = textwrap.dedent(f'''
    import json, sys, time
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from ear_force_common import interfaces as itf
    from ear_force_common.ros import qos

    rclpy.init()
    node = rclpy.create_node('load_publisher')
    topics = [(itf.WRENCH, WrenchStamped), (itf.JOINT_STATES, JointState), (itf.DESIRED, JointState),
              (itf.COMMAND, JointState), (itf.CONTROLLER_STATE, JointState), (itf.CLOCK_TOPIC, Clock)]
    pubs = [(t, node.create_publisher(cls, t.name, qos(t)), cls) for t, cls in topics]
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < 1 for _, p, _ in pubs):
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > deadline:
            sys.exit('recorder never matched')
    time.sleep(0.5)
    sent = {{'/' + t.name.lstrip('/'): 0 for t, _, _ in pubs}}
    msgs = {{}}
    for t, _, cls in pubs:
        m = cls()
        if cls is JointState:
            m.name, m.position = ['x'] * 12, [0.0] * 12
        msgs[t.name] = m
    period = 0.001
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < {SECONDS}:
        target = start + k * period
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
        for t, p, cls in pubs:
            m = msgs[t.name]
            stamp = m.clock if cls is Clock else m.header.stamp
            stamp.sec, stamp.nanosec = sec, nsec
            p.publish(m)
            sent['/' + t.name.lstrip('/')] += 1
        k += 1
    time.sleep(1.0)
    print(json.dumps(sent), flush=True)
    node.destroy_node()
    rclpy.shutdown()
''')


def test_recorder_loses_nothing_at_6_topics_1khz_for_60_s(tmp_path: Path) -> None:
    clean_stale_fastdds_shm()
    env = ros_env()
    bag = tmp_path / 'load'
    topics = '[stage/joint_states, force/wrench, force/desired, stage/command, force_controller/state, /clock]'
    rec = subprocess.Popen([sys.executable, '-m', 'ear_force_recorder.node', '--ros-args', '-p', f'bag_path:={bag}',
                            '-p', f'topics:={topics}'], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        pub = subprocess.run([sys.executable, '-c', PUBLISHER], env=env, cwd=ROOT, capture_output=True, text=True,
                             timeout=SECONDS + 90)
        assert pub.returncode == 0, pub.stderr
        sent = json.loads(pub.stdout.strip().splitlines()[-1])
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
