"""What-if replay (open-loop, into another law) and the bag player (issue 4)."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, launch, ros_env

from ear_force_common import interfaces as itf
from ear_force_recorder.bag import BagWriter
from force_analysis import replay
from force_analysis.runner import RunResult, run_one
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import make_profile

SEED = 5
PROFILE = {'profile': 'sine', 'sine.frequency_hz': 1.0, 'sine.duration_s': 0.6}
LAW = 'aitsmfc'           # the law with the most state: adaptation (34) and the RED (45)


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def write_run_bag(path: Path, res: RunResult, profile_params: dict[str, Any]) -> Path:
    """A bag holding exactly what the lockstep graph publishes for run ``res`` (stamps k ms, the same fields)."""
    ts = _typestore()
    t = ts.types
    profile = make_profile(profile_params)
    joint, wrench = t['sensor_msgs/msg/JointState'], t['geometry_msgs/msg/WrenchStamped']
    header, stamp, vec = t['std_msgs/msg/Header'], t['builtin_interfaces/msg/Time'], t['geometry_msgs/msg/Vector3']
    meta = {**res.meta, 'profile': profile_params, 'mode': 'lockstep'}
    empty = np.zeros(0)
    w = BagWriter(path)
    for topic in (itf.WRENCH, itf.DESIRED, itf.JOINT_STATES, itf.COMMAND, itf.CLOCK_TOPIC, itf.CONTROLLER_LAW):
        w.add_topic('/' + topic.name.lstrip('/'), topic.type, topic.qos)
    w.write('/' + itf.CONTROLLER_LAW.name, 0, ts.serialize_cdr(t['std_msgs/msg/String'](res.meta['law']),
                                                                itf.CONTROLLER_LAW.type))
    for k, tk in enumerate(res.t_s.tolist()):
        ns = k * itf.SAMPLE_TIME_NS
        h = header(stamp(ns // 1_000_000_000, ns % 1_000_000_000), '')
        fd, fd_dot = profile.evaluate(tk)
        msgs = {
            itf.CLOCK_TOPIC: t['rosgraph_msgs/msg/Clock'](h.stamp),
            itf.WRENCH: wrench(header(h.stamp, itf.TOOL_FRAME), t['geometry_msgs/msg/Wrench'](
                vec(0.0, 0.0, res.measured_force_n[k]), vec(0.0, 0.0, 0.0))),
            itf.DESIRED: joint(h, [itf.DESIRED_CHANNEL], np.array([fd]), np.array([fd_dot]), empty),
            itf.JOINT_STATES: joint(h, [itf.STAGE_JOINT], np.array([res.position_m[k]]), np.zeros(1), empty),
            itf.COMMAND: joint(h, [itf.COMMAND_CHANNEL], np.array([res.command_v[k]]), empty, empty),
        }
        for topic, msg in msgs.items():
            w.write('/' + topic.name.lstrip('/'), ns, ts.serialize_cdr(msg, topic.type))
    w.close(meta)
    return path


@pytest.fixture(scope='module')
def run_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RunResult]:
    res = run_one(LAW, make_profile(PROFILE), PlantParams.from_file(), seed=SEED)
    return write_run_bag(tmp_path_factory.mktemp('bag') / 'run', res, PROFILE), res


def test_same_law_same_gains_reproduces_the_recorded_commands(run_bag) -> None:
    """The replay is faithful: the recorded law with its recorded gains on the recorded input gives its commands."""
    bag, res = run_bag
    rep = replay.replay(bag, LAW)
    assert rep.rate_source == 'recorded' and rep.recorded_law == LAW and rep.changed == {}
    assert rep.t_s.size == res.t_s.size
    np.testing.assert_allclose(rep.recorded_command_v, res.command_v, rtol=0, atol=0)
    assert np.max(np.abs(rep.difference_v)) <= 1e-9
    assert rep.summary()['difference_max_v'] <= 1e-9


def test_another_law_or_other_gains_give_other_commands(run_bag) -> None:
    bag, _ = run_bag
    other = replay.replay(bag, 'pi')
    assert other.changed == {} and other.summary()['difference_rms_v'] > 1e-3
    gains = replay.replay(bag, LAW, {'sigma2': 200.0})
    assert gains.changed == {'sigma2': 200.0}
    assert gains.summary()['difference_max_v'] > 1e-3
    assert np.array_equal(gains.recorded_command_v, other.recorded_command_v)     # same input, same record


def test_cli_writes_labelled_csv_and_figure(run_bag, tmp_path: Path, capsys) -> None:
    bag, res = run_bag
    assert replay.main([str(bag), '--law', 'mb_itsmfc', '--set', 'mb_itsmfc.sigma2=400', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(replay.OPEN_LOOP) and 'the plant did not respond' in out and '| difference' in out
    csv_path = tmp_path / 'run_replay_mb_itsmfc_sigma2-400.csv'
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith('# OPEN-LOOP replay') and 'open_loop_replayed_command_v' in lines[1]
    rows = list(csv.DictReader(lines[1:]))
    assert len(rows) == res.t_s.size
    rec = np.array([float(r['recorded_command_v']) for r in rows])
    rep = np.array([float(r['open_loop_replayed_command_v']) for r in rows])
    diff = np.array([float(r['difference_v']) for r in rows])
    assert np.array_equal(rec, res.command_v) and np.array_equal(diff, rep - rec) and np.abs(diff).max() > 1e-3
    assert (tmp_path / 'run_replay_mb_itsmfc_sigma2-400.png').stat().st_size > 20_000


@pytest.mark.parametrize('args, expected', [
    (['--law', 'pid'], "law = 'pid' is unknown"),
    (['--law', 'aitsmfc', '--set', 'rho=1.5'], 'rho = 1.5 is outside (0, 1)'),
    (['--law', 'aitsmfc', '--set', 'rho'], "--set 'rho': expected key=value"),
    (['--law', 'aitsmfc', '--set', 'pi.kp=1'], 'the replayed law is aitsmfc, not pi'),
    (['--law', 'pi', '--set', 'sigma2=1'], "pi has no parameter 'sigma2'"),
])
def test_bad_law_or_set_is_one_line_and_status_2(run_bag, tmp_path: Path, capsys, args, expected) -> None:
    bag, _ = run_bag
    assert replay.main([str(bag), *args, '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_not_a_bag_is_one_line_naming_the_file(tmp_path: Path, capsys) -> None:
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    for path in (junk, tmp_path / 'absent', tmp_path):
        assert replay.main([str(path), '--law', 'pi', '--out', str(tmp_path / 'out')]) == 2
        err = capsys.readouterr().err.strip()
        assert str(path) in err and len(err.splitlines()) == 1, err
    proc = subprocess.run([sys.executable, '-m', 'force_analysis.replay', str(junk), '--law', 'pi'],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and 'Traceback' not in proc.stderr


def test_a_bag_without_the_streams_or_a_folder_of_bags_is_refused(run_bag, tmp_path: Path, capsys) -> None:
    empty = tmp_path / 'bags' / 'only_wrench'
    with BagWriter(empty) as w:
        w.add_topic('/' + itf.WRENCH.name, itf.WRENCH.type, itf.WRENCH.qos)
    assert replay.main([str(empty), '--law', 'pi', '--out', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f'replay: {empty}: no sample with force, encoder and command') and '/stage/command' in err
    write_run_bag(tmp_path / 'bags' / 'second', run_one('pi', make_profile(PROFILE), PlantParams.from_file()),
                  PROFILE)
    assert replay.main([str(tmp_path / 'bags'), '--law', 'pi', '--out', str(tmp_path / 'out')]) == 2
    assert 'holds 2 bags; replay one bag at a time' in capsys.readouterr().err


def test_a_trace_without_the_recorded_rate_falls_back_and_says_so(run_bag) -> None:
    from force_analysis.analyze import analyse_run
    from force_analysis.bags import read_run

    bag, _ = run_bag
    run = read_run(bag)
    _, trace = analyse_run(run)
    assert 'desired_rate_n_per_s' in trace
    del trace['desired_rate_n_per_s']
    lines: list[str] = []
    rep = replay.replay_trace(trace, run.meta, bag, LAW, log=lines.append)
    assert rep.rate_source == 'finite difference' and any('finite difference' in line for line in lines)
    assert 1e-6 < np.max(np.abs(rep.difference_v)) < 1.0      # close, not exact: the analytic rate is lost


def test_samples_missing_from_a_bag_are_reported(run_bag) -> None:
    from force_analysis.analyze import analyse_run
    from force_analysis.bags import read_run

    bag, _ = run_bag
    run = read_run(bag)
    _, trace = analyse_run(run)
    keep = np.ones(trace['t_s'].size, dtype=bool)
    keep[200:203] = False                                      # a recorder that missed three samples
    lines: list[str] = []
    rep = replay.replay_trace({k: v[keep] for k, v in trace.items()}, run.meta, bag, LAW, log=lines.append)
    assert rep.missing_samples == 3 and rep.first_gap_s == pytest.approx(0.199)
    assert any('3 samples are not in the bag' in line for line in lines)
    assert np.max(np.abs(rep.difference_v[:200])) == 0.0 and np.max(np.abs(rep.difference_v[200:])) > 1e-6
    assert 'not exact from there on' in replay.format_summary(rep)


@pytest.mark.ros
@pytest.mark.parallel_safe                   # a lockstep run: scripts/test.sh's parallel phase
def test_a_lockstep_graph_bag_replays_exactly(tmp_path: Path) -> None:
    """A bag recorded from the real node graph: the same law and gains give back its commands to 1e-9 V."""
    clean_stale_fastdds_shm()
    sets = [a for k, v in PROFILE.items() for a in ('--set', f'trajectory_server.{k}={v}')]
    proc, summary = launch(tmp_path / 'run', '--mode', 'lockstep', '--law', 'mf_itsmfc', '--seed', str(SEED),
                           '--record', '--bag-dir', str(tmp_path / 'bags'), *sets, timeout_s=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    rep = replay.replay(summary['bag'], 'mf_itsmfc')
    assert rep.recorded_law == 'mf_itsmfc' and rep.t_s.size + rep.missing_samples == int(round(rep.t_s[-1] * 1e3)) + 1
    # A recorder that falls behind on a loaded machine can miss samples (seen once: 15 of 5114); the replay says
    # so and is exact up to there.
    exact = rep.t_s.size if rep.first_gap_s is None else int(np.searchsorted(rep.t_s, rep.first_gap_s, 'right'))
    assert exact >= 300
    assert np.max(np.abs(rep.difference_v[:exact])) <= 1e-9
    assert replay.replay(summary['bag'], 'mf_itsmfc', {'sigma2': 100.0}).summary()['difference_max_v'] > 1e-4


SUBSCRIBER = textwrap.dedent('''
    """Raw readers with a deep queue on /replay/<topic>: prints every message received (hex, in order) as JSON."""
    import json, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy
    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from ear_force_ros.wiring import message_class

    expected = json.loads(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('replay_reader')
    got = {name: [] for name in expected}
    by_name = {'/' + t.name.lstrip('/'): t for t in itf.TOPICS}
    subs = []
    for name in expected:
        topic = by_name[name]
        profile = qos(topic)
        profile.history, profile.depth = HistoryPolicy.KEEP_ALL, 100000   # the reader never drops
        subs.append(node.create_subscription(message_class(topic.type), '/replay' + name,
                                             lambda data, name=name: got[name].append(data.hex()), profile,
                                             raw=True))
    deadline = time.monotonic() + 60
    while any(len(got[n]) < expected[n] for n in expected) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(got), flush=True)
    node.destroy_node()
    rclpy.shutdown()
''')


def _bag_messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with AnyReader([bag]) as r:
        for conn, t, raw in r.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw)))
    return out


def _play(bag: Path, expected: dict[str, int], *args: str) -> tuple[dict[str, list[bytes]], float]:
    """Run the player with ``args`` under /replay into SUBSCRIBER (own DDS domain): what arrived, and the wall time."""
    clean_stale_fastdds_shm()
    env = ros_env()
    reader = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, json.dumps(expected)], env=env, cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        play = subprocess.run([sys.executable, '-m', 'ear_force_recorder.player', str(bag), '--prefix', '/replay',
                               '--wait-for-subscribers', '1', '--delay', '0.5', *args],
                              env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
        wall = time.monotonic() - t0
        out, err = reader.communicate(timeout=60)
    finally:
        if reader.poll() is None:
            reader.kill()
            reader.communicate()
    assert play.returncode == 0, play.stdout + play.stderr
    return {name: [bytes.fromhex(h) for h in msgs] for name, msgs in json.loads(out).items()}, wall


CLOCK = '/' + itf.CLOCK_TOPIC.name.lstrip('/')


@pytest.mark.ros
def test_player_republishes_every_message_byte_identical_with_a_clock(run_bag) -> None:
    """Play a bag under /replay into raw readers in another process (own DDS domain): all arrive, byte-identical."""
    bag, _ = run_bag
    original = _bag_messages(bag)
    last_ns = max(t for msgs in original.values() for t, _ in msgs)
    original.pop(CLOCK)                       # the player's own clock replaces the recorded one
    expected = {name: len(msgs) for name, msgs in original.items()}
    expected[CLOCK] = last_ns // itf.SAMPLE_TIME_NS + 1        # one per 1 ms of bag time, 0 to the end
    got, wall = _play(bag, expected, '--rate', '2')
    for topic, msgs in original.items():
        assert got[topic] == [m for _, m in msgs], topic                  # all, byte-identical, in order
    ts = _typestore()
    stamps = [ts.deserialize_cdr(m, itf.CLOCK_TOPIC.type).clock for m in got[CLOCK]]
    clock_ns = [s.sec * 1_000_000_000 + s.nanosec for s in stamps]
    assert clock_ns == list(range(0, last_ns + 1, itf.SAMPLE_TIME_NS))   # advances 1 ms a step to the last stamp
    assert wall > last_ns * 1e-9 / 2                                      # paced: rate 2 takes half the bag's span


@pytest.mark.ros
def test_player_plays_a_window_of_chosen_topics_without_a_clock(run_bag) -> None:
    bag, _ = run_bag
    wrench = '/' + itf.WRENCH.name
    window = [m for t, m in _bag_messages(bag)[wrench] if 200_000_000 <= t <= 300_000_000]
    got, _ = _play(bag, {wrench: len(window), CLOCK: 0}, '--rate', '4', '--start', '0.2', '--duration', '0.1',
                   '--topics', itf.WRENCH.name, '--no-clock')
    assert len(window) == 101 and got[wrench] == window and got[CLOCK] == []


@pytest.mark.ros
def test_a_looping_player_stops_cleanly_on_a_signal(run_bag) -> None:
    """SIGTERM (SIGINT has the same handler, ear_force_ros.wiring.handle_sigterm) ends it at once, status 0."""
    bag, _ = run_bag
    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_recorder.player', str(bag), '--loop', '--rate', '4'],
                            env=ros_env(), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        seen = ''
        while 'loop 1 done' not in seen and time.monotonic() < deadline:
            seen += proc.stderr.readline()
        assert 'loop 1 done' in seen, seen
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=10)
        assert time.monotonic() - t0 < 3.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0 and 'player: stopped after' in err and 'Traceback' not in err, err


def test_player_refuses_bad_input_in_one_line(run_bag, tmp_path: Path) -> None:
    from ear_force_recorder import player

    bag, _ = run_bag
    assert player.remap('/force/wrench', '/replay') == '/replay/force/wrench' and player.remap('/clock', '') == '/clock'
    pacer = player.Pacer(rate=2.0, bag0_ns=1_000_000_000, wall0_s=10.0)
    assert pacer.due_s(3_000_000_000) == pytest.approx(11.0)
    for args, expected in ((['--rate', '0'], '--rate 0.0'), (['--prefix', '/1x'], "--prefix '/1x'"),
                           (['--start', '-1'], '--start -1.0')):
        with pytest.raises(player.PlayerError, match='^' + expected.replace('.', r'\.')):
            player.parse_options([str(bag), *args])
    proc = subprocess.run([sys.executable, '-m', 'ear_force_recorder.player', str(tmp_path / 'absent')],
                          capture_output=True, text=True, cwd=ROOT, timeout=60, env=ros_env())
    assert proc.returncode == 2 and proc.stderr.strip() == f'player: {tmp_path / "absent"}: no such file or folder'
