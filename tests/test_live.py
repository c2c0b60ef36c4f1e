"""The live view (issue 12): channels, decimation, malformed input, the layout file, and the graph served to a
Foxglove WebSocket client, value for value against the bag."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import pytest

from ear_force_common import interfaces as itf
from ear_force_live import channels as ch
from ear_force_live.client import FoxgloveClient, free_port

# scripts/test.sh runs this file in its parallel phase, beside another worker: its graph tests serve a lockstep graph,
# the view on a free port; nothing here times the wall clock (marker parallel_safe).
pytestmark = pytest.mark.parallel_safe


ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / 'config' / 'foxglove' / 'ear_force_live.json'


# -- pure -----------------------------------------------------------------------------------------

def test_the_decimator_passes_the_first_stamp_of_each_period_whatever_the_arrival() -> None:
    dec = ch.Decimator(20_000_000)                                     # 50 Hz
    stamps = range(0, 100_000_000, 1_000_000)                          # 1 kHz for 0.1 s
    assert [s for s in stamps if dec.take(s)] == [0, 20_000_000, 40_000_000, 60_000_000, 80_000_000]
    assert dec.passed == 5 and dec.dropped == 95
    dec = ch.Decimator(20_000_000)
    assert [s for s in (3_000_000, 7_000_000, 21_000_000, 39_000_000, 41_000_000) if dec.take(s)] == \
        [3_000_000, 21_000_000, 41_000_000]                           # gaps: the first at or after each multiple
    assert dec.take(1_000_000)                                         # a stamp that goes back: a new run
    assert ch.Decimator(0).take(5) and ch.Decimator(0).take(5)         # 0: every sample


def test_a_non_finite_value_goes_out_as_null_and_a_malformed_view_is_skipped() -> None:
    names = list(itf.VIEW_CHANNELS)
    values = [float(i) for i in range(len(names))]
    out = ch.view_messages(1_500_000_001, names, values)
    assert set(out) == {c.topic for c in ch.CHANNELS if c.decimated}
    assert out[ch.FORCE.topic] == {'header': {'stamp': {'sec': 1, 'nsec': 500_000_001}},
                                   'force_n': values[names.index('force_n')]}
    assert out[ch.COMMAND.topic]['voltage_v'] == values[names.index('u_v')]      # the step's command
    assert out[ch.POSITION.topic]['velocity_m_per_s'] == values[names.index('velocity_m_per_s')]
    assert out[ch.ERROR.topic]['error_n'] == values[names.index('e_f_n')]
    for c in ch.CHANNELS:
        if c.decimated:
            assert set(out[c.topic]) == {'header', *c.fields}, c.topic
    assert ch.view_messages(0, [], []) is None
    assert ch.view_messages(0, ['force_n', 'u_v'], [0.1]) is None                  # names and values disagree
    out = ch.view_messages(0, ['u_v', 'force_n'], [1.5, -math.inf])               # read by name, not position
    assert out[ch.COMMAND.topic]['voltage_v'] == 1.5 and out[ch.FORCE.topic]['force_n'] is None
    assert out[ch.FORCE.topic]['force_n'] is None and out[ch.CONTROLLER.topic]['s'] is None
    assert ch.view_messages(0, ['force_n'], [math.nan])[ch.FORCE.topic]['force_n'] is None
    json.dumps(out, allow_nan=False)                                               # valid JSON: no NaN
    trip = ch.safety_message(5, 2, 'tripped: force_limit', {'reason': 'force_limit'})
    assert trip['tripped'] is True and trip['reason'] == 'force_limit'
    assert ch.safety_message(5, 0, 'ok', {})['tripped'] is False


def test_every_channel_has_a_schema_with_its_fields() -> None:
    topics = [c.topic for c in ch.CHANNELS]
    assert len(set(topics)) == len(topics)
    for c in ch.CHANNELS:
        props = c.schema()['properties']
        assert set(props) == {'header', *c.fields}, c.topic
    assert set(ch.CONTROLLER.fields) == set(itf.STEP_CHANNELS)


def _layout_paths(node: Any) -> list[str]:
    out: list[str] = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ('value', 'topicPath') and isinstance(value, str):
                out.append(value)
            else:
                out += _layout_paths(value)
    elif isinstance(node, list):
        for value in node:
            out += _layout_paths(value)
    return out


def test_the_layout_file_plots_only_what_the_live_view_serves() -> None:
    """config/foxglove/ear_force_live.json: every panel in the layout tree exists, every path names a channel and a
    field of it; force vs desired, error, command, position, timing and safety are all there."""
    doc = json.loads(LAYOUT.read_text())
    panels = set(doc['configById'])

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(node['second'])

    assert sorted(leaves(doc['layout'])) == sorted(panels)
    by_topic = {c.topic: c for c in ch.CHANNELS}
    paths = _layout_paths(doc['configById'])
    for p in paths:
        topic, _, field = p.partition('.')
        assert topic in by_topic, p
        assert not field or field in by_topic[topic].fields, p
    served = {p.partition('.')[0] for p in paths}
    assert served == {ch.FORCE.topic, ch.DESIRED.topic, ch.ERROR.topic, ch.COMMAND.topic, ch.POSITION.topic,
                      ch.TIMING.topic, ch.SAFETY.topic}


def test_the_live_parameters_refuse_what_they_should() -> None:
    from ear_force_live.node import LIVE_SCHEMA, is_loopback

    assert LIVE_SCHEMA.defaults() == {'host': '127.0.0.1', 'port': 8765, 'rate_hz': 50.0}
    assert is_loopback('127.0.0.1') and is_loopback('::1') and is_loopback('localhost')
    assert not is_loopback('0.0.0.0') and not is_loopback('192.168.1.5') and not is_loopback('lab-pc')
    with pytest.raises(Exception, match='rate_hz'):
        LIVE_SCHEMA.resolve({'rate_hz': 0.0})
    with pytest.raises(Exception, match='port'):
        LIVE_SCHEMA.resolve({'port': 70000})


# -- the live view, to a Foxglove WebSocket client (ear_force_live.client: the protocol the app speaks) ------

@pytest.mark.ros
def test_the_live_view_serves_the_lockstep_graph_value_for_value_as_recorded(tmp_path: Path) -> None:
    """launch --live --record in lockstep; a Foxglove client subscribes to /live/force, /live/command, /live/position
    and /live/safety; every force, command and position it receives equals the bag's for the same stamp (the view
    comes from force_controller/view, not from those streams), decimated to 50 Hz by stamp."""
    import subprocess
    import sys

    from graph_util import clean_stale_fastdds_shm, ros_env
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    clean_stale_fastdds_shm()
    port = free_port()                             # the launcher names host:port in its first lines
    cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--mode', 'lockstep', '--record', '--live',
           '--bag-dir', str(tmp_path / 'bags'), '--run-dir', str(tmp_path / 'run'), '--name', 'live',
           '--set', f'live.port={port}', '--set', 'trajectory_server.scurve.duration_s=4.0']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ros_env(),
                            cwd=ROOT)
    client = FoxgloveClient(f'ws://127.0.0.1:{port}', [ch.FORCE.topic, ch.COMMAND.topic, ch.POSITION.topic,
                                                        ch.SAFETY.topic])
    out, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, out
    assert f'live view: ws://127.0.0.1:{port}' in out, out
    client.thread.join(timeout=30)
    assert client.error is None, repr(client.error)
    assert client.subscribed.is_set(), client.advertised.keys()
    assert set(client.advertised) == {c.topic for c in ch.CHANNELS}
    schema = json.loads(client.advertised[ch.FORCE.topic]['schema'])
    assert client.advertised[ch.FORCE.topic]['encoding'] == 'json' and 'force_n' in schema['properties']

    bag_force: dict[int, float] = {}
    bag_command: dict[int, float] = {}
    bag_position: dict[int, float] = {}
    with AnyReader([tmp_path / 'bags' / 'live'], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in ('/' + itf.WRENCH.name, '/' + itf.COMMAND.name,
                                                              '/' + itf.JOINT_STATES.name)]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if conn.topic == '/' + itf.WRENCH.name:
                bag_force[ns] = msg.wrench.force.z
            else:
                (bag_command if conn.topic == '/' + itf.COMMAND.name else bag_position)[ns] = msg.position[0]
    got = client.received[ch.FORCE.topic]
    print(f'\nlive: {len(got)} force messages received, {len(bag_force)} force samples in the bag; '
          f'{len(client.received[ch.COMMAND.topic])} commands, {len(client.received[ch.SAFETY.topic])} safety')
    assert len(got) >= 100, len(got)                                 # 4 s S-curve at 50 Hz: up to 200 and more
    for log_time, msg in got:
        stamp = msg['header']['stamp']['sec'] * 1_000_000_000 + msg['header']['stamp']['nsec']
        assert log_time == stamp                                     # plotted on sample time
        assert stamp % 1_000_000 == 0, stamp                         # a lockstep sample (1 kHz)
        assert msg['force_n'] == bag_force[stamp], (stamp, msg['force_n'], bag_force[stamp])
    stamps = [t for t, _ in got]
    periods = [t // 20_000_000 for t in stamps]                      # decimated by stamp to 50 Hz: one per 20 ms
    assert periods == sorted(periods) and len(set(periods)) == len(periods), stamps[:20]
    assert sum(t % 20_000_000 == 0 for t in stamps) >= 0.5 * len(stamps)   # mostly the period's first sample
    assert any(m['force_n'] > 0.15 for _, m in got)                  # the S-curve's plateau is in the view
    assert client.received[ch.COMMAND.topic] and client.received[ch.SAFETY.topic]
    for _, msg in client.received[ch.COMMAND.topic]:                 # the same step's command, as recorded
        stamp = msg['header']['stamp']['sec'] * 1_000_000_000 + msg['header']['stamp']['nsec']
        assert msg['voltage_v'] == bag_command[stamp], (stamp, msg['voltage_v'], bag_command[stamp])
    assert client.received[ch.POSITION.topic]
    for _, msg in client.received[ch.POSITION.topic]:                # the encoder sample the step used
        stamp = msg['header']['stamp']['sec'] * 1_000_000_000 + msg['header']['stamp']['nsec']
        assert msg['position_m'] == bag_position[stamp], (stamp, msg['position_m'], bag_position[stamp])
        assert msg['velocity_m_per_s'] is not None
    assert client.received[ch.SAFETY.topic][-1][1]['tripped'] is False


@pytest.mark.ros
def test_the_live_node_skips_malformed_messages_and_serves_non_finite_values_as_null(monkeypatch) -> None:
    """Empty view messages, views with fewer names than values, a NaN force: counted and skipped, or null; the
    node never raises; the client receives valid JSON. And it reads no 1 kHz stream of the loop at all."""
    import rclpy
    from graph_util import clean_stale_fastdds_shm, private_rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from ear_force_live.node import LiveNode
    from ear_force_ros.wiring import FAILURE, qos, to_stamp

    clean_stale_fastdds_shm()
    with private_rclpy(monkeypatch) as (ctx, executor):
        live = LiveNode(context=ctx, parameter_overrides=[Parameter('port', value=0),
                                                          Parameter('rate_hz', value=1000.0)])
        try:
            assert {s.topic_name for s in live.subs} == {'/' + itf.CONTROLLER_VIEW.name, '/' + itf.SAFETY_STATUS.name}
            client = FoxgloveClient(live.url, [ch.FORCE.topic], connect_timeout_s=10.0)
            pub = rclpy.create_node('attacker', context=ctx)
            executor.add_node(live)
            executor.add_node(pub)
            view = pub.create_publisher(JointState, itf.CONTROLLER_VIEW.name, qos(itf.CONTROLLER_VIEW))
            deadline = time.monotonic() + 20.0
            while not (client.subscribed.is_set() and view.get_subscription_count()):
                assert time.monotonic() < deadline, 'the live node and the client did not connect'
                executor.spin_once(timeout_sec=0.01)
            k = 0
            while live.skipped < 40 or len(client.received[ch.FORCE.topic]) < 20:
                assert time.monotonic() < deadline + 20.0, (live.skipped, len(client.received[ch.FORCE.topic]))
                k += 1                                     # one message per spin: the reader keeps up
                if k % 3 == 0:
                    msg = JointState()                                                   # stamped, but empty
                elif k % 3 == 1:
                    msg = JointState(name=['force_n'], position=[0.1, 0.2])              # names and values disagree
                else:
                    msg = JointState(name=list(itf.VIEW_CHANNELS), position=[math.nan if k % 4 == 1 else 0.01 * k]
                                     + [0.0] * (len(itf.VIEW_CHANNELS) - 1))
                msg.header.stamp = to_stamp(k * 1_000_000)
                view.publish(msg)
                executor.spin_once(timeout_sec=0.001)
            assert not FAILURE.failed
            values = [m['force_n'] for _, m in client.received[ch.FORCE.topic]]
            assert None in values and any(v is not None for v in values)               # NaN as null, the rest as sent
            assert all(v is None or math.isfinite(v) for v in values)
            assert live.logged[ch.FORCE.topic] == live.logged[ch.COMMAND.topic] > 0     # one view, every channel
        finally:
            live.close()
