"""Bag splitting by size or duration (issue 4): rosbag2's split layout, readable per file and as a whole."""

from __future__ import annotations

import filecmp
import json
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_util import ROOT, clean_stale_fastdds_shm, ros_env
from rosbags.typesys import Stores, get_typestore

from ear_force_common import interfaces as itf
from ear_force_recorder.bag import BagError, BagWriter
from ear_force_recorder.recover import main as recover_main
from ear_force_recorder.recover import recover

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TOPICS = ('/force/wrench', '/stage/command', '/force_controller/law')


def _messages(k: int) -> list[tuple[str, int, bytes]]:
    """Sample k of a 1 kHz graph: a wrench and a command stamped k ms (and the latched law once, at k = 0)."""
    t_ns = k * 1_000_000
    stamp = T['builtin_interfaces/msg/Time'](*divmod(t_ns, 1_000_000_000))
    wrench = T['geometry_msgs/msg/WrenchStamped'](
        T['std_msgs/msg/Header'](stamp, 'tool'),
        T['geometry_msgs/msg/Wrench'](T['geometry_msgs/msg/Vector3'](0, 0, 1e-3 * k),
                                      T['geometry_msgs/msg/Vector3'](0, 0, 0)))
    cmd = T['sensor_msgs/msg/JointState'](T['std_msgs/msg/Header'](stamp, ''), ['voltage_v'],
                                          np.array([0.01 * k]), np.zeros(0), np.zeros(0))
    out = [('/force/wrench', t_ns, bytes(TS.serialize_cdr(wrench, itf.WRENCH.type))),
           ('/stage/command', t_ns, bytes(TS.serialize_cdr(cmd, itf.COMMAND.type)))]
    if k == 0:
        out.append(('/force_controller/law', t_ns, bytes(TS.serialize_cdr(T['std_msgs/msg/String']('pi'),
                                                                          'std_msgs/msg/String'))))
    return out


def _record(bag: Path, n: int, **kwargs: object) -> list[tuple[str, int, bytes]]:
    """Write n samples with our writer; returns what was written."""
    written = []
    with BagWriter(bag, run_metadata={'law': 'pi', 'seed': 1}, **kwargs) as w:
        w.add_topic('/force/wrench', itf.WRENCH.type, itf.WRENCH.qos)
        w.add_topic('/stage/command', itf.COMMAND.type, itf.COMMAND.qos)
        w.add_topic('/force_controller/law', itf.CONTROLLER_LAW.type, itf.CONTROLLER_LAW.qos)
        for k in range(n):
            for topic, t_ns, data in _messages(k):
                w.write(topic, t_ns, data)
                written.append((topic, t_ns, data))
        w.close({'law': 'pi', 'seed': 1})
    return written


def _info(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _check_split_bag(bag: Path, written: list[tuple[str, int, bytes]], *, received: bool = True) -> dict:
    """Every part a complete, self-contained MCAP file; the whole bag exactly what was written, in time order."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    info = _info(bag)
    names = [f'{bag.name}_{k}.mcap' for k in range(len(info['files']))]
    assert info['relative_file_paths'] == names and [f['path'] for f in info['files']] == names
    assert sorted(p.name for p in bag.glob('*.mcap')) == sorted(names)
    assert not [p for p in bag.iterdir() if p.is_dir()]                  # no part left in its sub-folder
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    per_topic = Counter(topic for topic, _, _ in written)
    assert {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']} == per_topic
    assert info['message_count'] == sum(f['message_count'] for f in info['files']) == len(written)
    if received:
        assert {k: int(v) for k, v in info['custom_data'].items() if k.startswith('received.')} == {
            f'received.{t}': n for t, n in per_topic.items()}
    previous_end = -1
    for entry in info['files']:
        with (bag / entry['path']).open('rb') as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            # Self-contained: every part declares every topic and its schema, even the latched one of part 0.
            assert {ch.topic for ch in summary.channels.values()} == set(TOPICS)
            assert {s.name for s in summary.schemas.values()} >= {itf.WRENCH.type, itf.COMMAND.type}
            stamps = [msg.log_time for _, _, msg in reader.iter_messages()]
        stats = summary.statistics
        assert len(stamps) == entry['message_count'] == stats.message_count > 0
        assert stats.message_start_time == entry['starting_time']['nanoseconds_since_epoch'] == min(stamps)
        assert stats.message_end_time - stats.message_start_time == entry['duration']['nanoseconds']
        assert min(stamps) >= previous_end                                   # parts follow each other in time
        previous_end = max(stamps)
    with AnyReader([bag], default_typestore=TS) as reader:
        got = [(conn.topic, t_ns, bytes(raw)) for conn, t_ns, raw in reader.messages()]
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)          # timestamp order across the files
    assert Counter(got) == Counter(written)                                 # nothing lost, nothing twice
    return info


def test_split_by_size(tmp_path: Path) -> None:
    bag = tmp_path / 'by_size'
    limit = 60_000
    written = _record(bag, 2000, split_size_bytes=limit)
    info = _check_split_bag(bag, written)
    sizes = [(bag / f['path']).stat().st_size for f in info['files']]
    assert len(sizes) >= 4, sizes
    # A full part reached the limit before the next began, and passes it by one message and its summary at most.
    assert all(limit <= s <= limit + 8_000 for s in sizes[:-1]), sizes
    assert sizes[-1] <= limit + 8_000


def test_split_by_duration_with_zstd_and_read_run(tmp_path: Path) -> None:
    from force_analysis.bags import read_run

    bag = tmp_path / 'by_duration'
    written = _record(bag, 2000, split_duration_s=0.5, compression='zstd')
    info = _check_split_bag(bag, written)
    # Stamps 0 .. 1999 ms, at most 0.5 s per file: [0, 500], [501, 1001], [1002, 1502], [1503, 1999] ms.
    assert [f['starting_time']['nanoseconds_since_epoch'] for f in info['files']] == [
        0, 501_000_000, 1_002_000_000, 1_503_000_000]
    assert [f['message_count'] for f in info['files']] == [1003, 1002, 1002, 994]
    assert info['starting_time']['nanoseconds_since_epoch'] == 0 and info['duration']['nanoseconds'] == 1_999_000_000
    run = read_run(bag)
    assert len(run.force) == len(run.command) == 2000 and run.force[1_999_000_000] == pytest.approx(1.999)
    assert run.meta == {'law': 'pi', 'seed': 1}
    assert run.received == run.counts == {'/force/wrench': 2000, '/stage/command': 2000, '/force_controller/law': 1}


def test_unsplit_bag_stays_one_file(tmp_path: Path) -> None:
    bag = tmp_path / 'one'
    _record(bag, 50)
    assert [p.name for p in bag.glob('*.mcap')] == ['one.mcap'] and _info(bag)['relative_file_paths'] == ['one.mcap']


CRASHING_WRITER = textwrap.dedent('''
    import os, signal, sys
    sys.path.insert(0, sys.argv[2])
    from test_split import _messages
    from ear_force_common import interfaces as itf
    from ear_force_recorder.bag import BagWriter

    w = BagWriter(sys.argv[1], flush_period_s=60.0, split_duration_s=1.0, run_metadata={'law': 'pi', 'seed': 3})
    w.add_topic('/force/wrench', itf.WRENCH.type, itf.WRENCH.qos)
    w.add_topic('/stage/command', itf.COMMAND.type, itf.COMMAND.qos)
    w.add_topic('/force_controller/law', itf.CONTROLLER_LAW.type, itf.CONTROLLER_LAW.qos)
    for k in range(3450):                          # 3.45 s of stamps: parts 0..2 complete, part 3 open
        if k == 3400:
            w.wait_for_parts()                     # parts 0..2 finished by the writer's finisher thread
            w.flush()                              # on disk up to here; the last 50 samples only in memory
        for topic, t_ns, data in _messages(k):
            w.write(topic, t_ns, data)
    os.kill(os.getpid(), signal.SIGKILL)           # no close: part 3 has no summary, no metadata.yaml
''')


def test_recover_a_split_bag_after_sigkill(tmp_path: Path, capsys) -> None:
    bag = tmp_path / 'killed'
    proc = subprocess.run([sys.executable, '-c', CRASHING_WRITER, str(bag), str(Path(__file__).parent)],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == -9, proc.stderr
    assert not (bag / 'metadata.yaml').exists()
    assert sorted(p.name for p in bag.glob('*.mcap')) == ['killed_0.mcap', 'killed_1.mcap', 'killed_2.mcap']
    assert (bag / 'killed_3' / 'killed_3.mcap').is_file()                 # the open part, in its sub-folder
    assert recover_main([str(bag)]) == 0
    out = tmp_path / 'killed_recovered'
    assert f'into {out}' in capsys.readouterr().out
    for k in range(3):                                 # complete parts kept as they were, named after the new bag
        assert filecmp.cmp(bag / f'killed_{k}.mcap', out / f'killed_recovered_{k}.mcap', shallow=False)
    flushed = [m for k in range(3400) for m in _messages(k)]
    info = _check_split_bag(out, flushed, received=False)                  # exactly what was on disk
    assert len(info['files']) == 4
    custom = info['custom_data']
    assert json.loads(custom['run']) == {'law': 'pi', 'seed': 3}
    assert custom['recovered.complete_parts'] == 'killed_0.mcap, killed_1.mcap, killed_2.mcap'
    assert custom['recovered.stopped_at'].startswith('killed_3.mcap: ')


def test_recover_a_part_killed_between_close_and_move(tmp_path: Path) -> None:
    """A SIGKILL during a rollover can leave a complete part in its sub-folder: it is kept, not rebuilt.

    An open part with nothing readable yet is left out; the others make the bag.
    """
    bag = tmp_path / 'rolled'
    written = _record(bag, 1500, split_duration_s=0.5)
    (bag / 'metadata.yaml').unlink()
    (bag / 'rolled_2').mkdir()
    (bag / 'rolled_2.mcap').replace(bag / 'rolled_2' / 'rolled_2.mcap')
    # ... and the next part opened but killed before its first flush: only the MCAP magic and header on disk.
    (bag / 'rolled_3').mkdir()
    (bag / 'rolled_3' / 'rolled_3.mcap').write_bytes((bag / 'rolled_0.mcap').read_bytes()[:40])
    out, counts, stop = recover(bag)
    assert stop.startswith('rolled_3.mcap: nothing recoverable') and counts == Counter(t for t, _, _ in written)
    info = _check_split_bag(out, written, received=False)
    assert info['custom_data']['recovered.complete_parts'] == 'rolled_0.mcap, rolled_1.mcap, rolled_2.mcap'


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'split_size_bytes': -1}, 'split_size_bytes = -1 must be a positive whole number of bytes'),
    ({'split_size_bytes': 0}, 'split_size_bytes = 0 must be a positive'),
    ({'split_size_bytes': 1.5e6}, r'split_size_bytes = 1500000.0 must be a positive whole number'),
    ({'split_duration_s': -0.5}, 'split_duration_s = -0.5 must be a positive finite number of seconds'),
    ({'split_duration_s': float('nan')}, 'split_duration_s = nan must be a positive finite'),
])
def test_bad_split_parameters_are_refused(tmp_path: Path, kwargs: dict, match: str) -> None:
    bag = tmp_path / 'bad'
    with pytest.raises(BagError, match=match) as err:
        BagWriter(bag, **kwargs)
    assert str(err.value).startswith(f'{bag}: ') and '\n' not in str(err.value)
    assert not bag.exists()


PUBLISHER = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos

    from rclpy.duration import Duration
    from std_msgs.msg import String
    from ear_force_recorder.node import STATUS

    rclpy.init()
    node = rclpy.create_node('split_publisher')
    pubs = [(t, node.create_publisher(cls, t.name, qos(t)), cls()) for t, cls in
            ((itf.WRENCH, WrenchStamped), (itf.COMMAND, JointState))]
    status = []
    node.create_subscription(String, STATUS.name, lambda m: status.append(m.data), qos(STATUS))
    deadline = time.monotonic() + 30
    # The recorder says 'recording' once each of its readers has found its writer (both sides matched).
    while not (status and status[-1].startswith('recording')
               and all(p.get_subscription_count() >= 1 for _, p, _ in pubs)):
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > deadline:
            sys.exit(f'recorder never matched (status {status})')
    start, k = time.monotonic(), 0
    while time.monotonic() - start < 2.0:           # 2 s at 1 kHz
        delay = start + k * 0.001 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for _, p, m in pubs:
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
            p.publish(m)
        k += 1
    for t, p, _ in pubs:            # every message in the recorder's reader before this writer goes
        if not p.wait_for_all_acked(Duration(seconds=30)):
            sys.exit(f'{t.name}: not all acknowledged within 30 s')
    print(json.dumps({'/' + t.name: k for t, _, _ in pubs}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
''')


@pytest.mark.ros
def test_recorder_node_splits_by_duration(tmp_path: Path) -> None:
    clean_stale_fastdds_shm()
    env = ros_env()
    bag = tmp_path / 'node'
    cmd = [sys.executable, '-m', 'ear_force_recorder.node', '--ros-args', '-p', f'bag_path:={bag}',
           '-p', 'topics:=[force/wrench, stage/command]']
    bad = subprocess.run([*cmd, '-p', 'split_size_mb:=-5'], env=env, cwd=ROOT, capture_output=True, text=True,
                         timeout=30)
    assert bad.returncode == 1 and 'recorder: split_size_mb = -5.0 must be a finite number >= 0' in bad.stdout
    assert not bag.exists()
    rec = subprocess.Popen([*cmd, '-p', 'split_duration_s:=0.5', '-p', 'split_size_mb:=0'], env=env, cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        pub = subprocess.run([sys.executable, '-c', PUBLISHER], env=env, cwd=ROOT, capture_output=True, text=True,
                             timeout=60)
        assert pub.returncode == 0, pub.stderr
        sent = json.loads(pub.stdout.strip().splitlines()[-1])
    finally:
        time.sleep(0.3)
        rec.send_signal(signal.SIGINT)
        log, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, log
    info = _info(bag)
    assert len(info['files']) >= 4, info['files']                       # >= 2 s of receive times, <= 0.5 s each
    assert all(f['duration']['nanoseconds'] <= 500_000_000 for f in info['files'])
    assert {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']} == sent
    assert {k.split('.', 1)[1]: int(v) for k, v in info['custom_data'].items() if k.startswith('received.')} == sent
    assert f'in {len(info["files"])} files' in log
