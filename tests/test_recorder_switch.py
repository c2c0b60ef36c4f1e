"""The switchable recorder (the experiment session's one recorder): bags opened and closed on the running node.

In-process: the recorder, a publisher of two 1 kHz-like streams and a latched topic, and an operator client on
one executor. Each bag must hold exactly what was published while it was open, up to the stamps its close named;
nothing opens or closes without the operator token.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

pytestmark = pytest.mark.ros

TOPICS = ['force/wrench', 'stage/command', 'safety/tripped']


def _counts(bag: Path) -> dict[str, int]:
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}


def _stamps(bag: Path, topic: str) -> list[int]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [(lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)(reader.deserialize(raw, c.msgtype))
                for c, _, raw in reader.messages(connections=conns)]


class Rig:
    """The recorder under test, a publisher and an operator client, spun by one executor."""

    def __init__(self, ctx: Any, executor: Any, tmp_path: Path, **params: Any) -> None:
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, String

        from ear_force_common import interfaces as itf
        from ear_force_recorder.node import RecorderNode
        from ear_force_ros.wiring import qos

        overrides = {'switchable': True, 'bag_path': '', 'topics': TOPICS, 'close_timeout_s': 1.0, **params}
        self.recorder = RecorderNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                                       for k, v in overrides.items()])
        self.pub = Node('switch_test_publisher', context=ctx)
        self.wrench = self.pub.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH))
        self.command = self.pub.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND))
        self.tripped = self.pub.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        self.client = Node('switch_test_operator', context=ctx)
        self.status = ''

        def on_status(msg: String) -> None:
            self.status = msg.data

        self.client.create_subscription(String, 'recorder/status', on_status, qos(itf.LATCHED))
        self.executor = executor
        for node in (self.recorder, self.pub, self.client):
            executor.add_node(node)
        self.msgs = (WrenchStamped, JointState)
        self.tmp = tmp_path

    def publish(self, ks: range) -> None:
        """Sample k of both streams, stamped k ms."""
        wrench_t, joint_t = self.msgs
        for k in ks:
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
            w = wrench_t()
            w.header.stamp.sec, w.header.stamp.nanosec, w.header.frame_id = sec, nsec, 'tool'
            c = joint_t(name=['voltage_v'], position=[0.01 * k])
            c.header.stamp.sec, c.header.stamp.nanosec = sec, nsec
            self.wrench.publish(w)
            self.command.publish(c)

    def set(self, token: bool | str, **values: Any) -> tuple[bool, str]:
        """An atomic set on the recorder: with the operator token (True), a given string, or none (False)."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        from ear_force_safety import operator

        if token is True:
            return operator.present(self.executor, self.client, 'recorder', 'bag_token', values)
        client = getattr(self, '_params', None) or AsyncParameterClient(self.client, 'recorder')
        self._params = client
        assert client.wait_for_services(timeout_sec=10.0)
        params = [Parameter(k, value=v) for k, v in values.items()]
        if token:
            params.insert(0, Parameter('bag_token', value=token))
        future = client.set_parameters_atomically(params)
        self.executor.spin_until_future_complete(future, timeout_sec=10.0)
        result = future.result().result
        return bool(result.successful), result.reason

    def wait_status(self, status: str) -> None:
        from graph_util import spin_until

        spin_until(self.executor, lambda: self.status == status, f'recorder status {status!r} (now {self.status!r})')


@pytest.fixture
def rig(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    from graph_util import private_rclpy

    from ear_force_safety.token import TOKEN_ENV

    monkeypatch.setenv(TOKEN_ENV, str(tmp_path / 'token' / 'operator_token'))
    with private_rclpy(monkeypatch) as (ctx, executor):
        r = Rig(ctx, executor, tmp_path)
        try:
            yield r
        finally:
            r.recorder.close()
            for node in (r.recorder, r.pub, r.client):
                executor.remove_node(node)
                node.destroy_node()


def _drain(rig: Rig, n_ok: Callable[[], bool]) -> None:
    from graph_util import spin_until

    spin_until(rig.executor, n_ok, 'the recorder to take what was published')


def test_bags_open_and_close_on_the_running_recorder_each_complete_and_only_its_own(rig: Rig) -> None:
    from std_msgs.msg import Bool

    rig.tripped.publish(Bool(data=False))              # latched, before any bag: the bag must still start with it
    rig.wait_status('ready: ')
    first, second = rig.tmp / 'bags' / 'cell1', rig.tmp / 'bags' / 'cell2'
    rig.publish(range(0, 5))                           # while no bag is open: counted, not written
    _drain(rig, lambda: rig.recorder.between_bags >= 10)

    ok, why = rig.set(True, run_metadata=json.dumps({'cell': 1}), bag_path=str(first))
    assert ok, why
    rig.wait_status(f'recording: {first}')
    rig.publish(range(10, 60))
    # Close on the stamps of sample 109: the bag stays open (closing) until they are in.
    after = {'/force/wrench': 109_000_000, '/stage/command': 109_000_000}
    ok, why = rig.set(True, close_after=json.dumps(after), bag_path='')
    assert ok, why
    rig.wait_status(f'closing: {first}')
    assert not (first / 'metadata.yaml').exists()
    rig.publish(range(60, 110))
    rig.wait_status(f'closed: {first}')
    rig.publish(range(110, 120))                       # after the close: in no bag
    _drain(rig, lambda: rig.recorder.between_bags >= 30)

    ok, why = rig.set(True, run_metadata=json.dumps({'cell': 2}), bag_path=str(second))
    assert ok, why
    rig.wait_status(f'recording: {second}')
    rig.publish(range(200, 230))
    # Only the stream published last in each sample is named: what the same node published before it is in too.
    ok, why = rig.set(True, close_after=json.dumps({'/stage/command': 229_000_000}), bag_path='')
    assert ok, why
    rig.wait_status(f'closed: {second}')

    assert _counts(first) == {'/force/wrench': 100, '/stage/command': 100, '/safety/tripped': 1}
    assert _stamps(first, '/force/wrench') == [k * 1_000_000 for k in range(10, 110)]
    assert _stamps(first, '/stage/command') == [k * 1_000_000 for k in range(10, 110)]
    assert _counts(second) == {'/force/wrench': 30, '/stage/command': 30, '/safety/tripped': 1}
    assert _stamps(second, '/force/wrench') == [k * 1_000_000 for k in range(200, 230)]
    meta = yaml.safe_load((second / 'metadata.yaml').read_text())['rosbag2_bagfile_information']['custom_data']
    assert json.loads(meta['run']) == {'cell': 2} and 'incomplete' not in meta
    assert json.loads((first / 'run.json').read_text()) == {'cell': 1}


def test_nothing_opens_or_closes_without_the_operator_token(rig: Rig) -> None:
    rig.wait_status('ready: ')
    bag = rig.tmp / 'bags' / 'foreign'
    ok, why = rig.set(False, bag_path=str(bag))
    assert not ok and 'bag_token' in why
    ok, why = rig.set('0' * 32, bag_path=str(bag))
    assert not ok and 'wrong or used operator token' in why
    assert not bag.exists() and rig.recorder.bag is None
    ok, why = rig.set(True, bag_path=str(bag))
    assert ok, why
    rig.wait_status(f'recording: {bag}')
    for token in (False, '<accepted>', 'f' * 32):      # a foreign node cannot end the operator's bag either
        ok, why = rig.set(token, close_after='{}', bag_path='')
        assert not ok, token
    assert rig.recorder.bag is not None and rig.status == f'recording: {bag}'


def test_refused_switches_name_their_reason(rig: Rig) -> None:
    rig.wait_status('ready: ')
    ok, why = rig.set(True, close_after='{}', bag_path='')
    assert not ok and 'no bag is open' in why
    bag = rig.tmp / 'bags' / 'one'
    assert rig.set(True, bag_path=str(bag))[0]
    ok, why = rig.set(True, bag_path=str(rig.tmp / 'bags' / 'two'))
    assert not ok and f'{bag} is open; close it first' in why
    for after, what in (('{"/nowhere": 1}', 'not stamped topics'), ('{"/force/wrench": 1.5}', 'integer stamps'),
                        ('[1]', 'integer stamps'), ('{"/force/wrench": true}', 'integer stamps'),
                        ('{', 'not JSON'), ('{"/safety/tripped": 1}', 'not stamped topics')):
        ok, why = rig.set(True, close_after=after, bag_path='')
        assert not ok and what in why, (after, why)
    ok, why = rig.set(True, run_metadata='{"cell": 3}')
    assert not ok and 'go with a bag_path' in why
    assert rig.status == f'recording: {bag}'
    ok, why = rig.set(True, close_after='{}', bag_path='')
    assert ok, why
    rig.wait_status(f'closed: {bag}')
    ok, why = rig.set(True, bag_path=str(bag))          # an existing bag is never overwritten
    assert not ok and 'exists already' in why


def test_a_close_whose_stamps_never_come_closes_the_bag_incomplete_and_says_so(rig: Rig) -> None:
    rig.wait_status('ready: ')
    bag = rig.tmp / 'bags' / 'short'
    assert rig.set(True, bag_path=str(bag))[0]
    rig.wait_status(f'recording: {bag}')
    rig.publish(range(0, 20))
    ok, why = rig.set(True, close_after=json.dumps({'/force/wrench': 50_000_000}), bag_path='')
    assert ok, why
    rig.wait_status(f'closed: {bag} (incomplete: /force/wrench 19000000 < 50000000)')   # after close_timeout_s
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']['custom_data']
    assert json.loads(meta['incomplete']) == {'/force/wrench': '19000000 < 50000000'}
    assert _counts(bag)['/force/wrench'] == 20


def test_a_recorder_that_is_not_switchable_keeps_its_one_bag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graph_util import private_rclpy
    from rclpy.parameter import Parameter

    from ear_force_common.params import ParamError
    from ear_force_recorder.node import RecorderNode

    with private_rclpy(monkeypatch) as (ctx, _):
        with pytest.raises(ParamError, match='bag_path must name the bag folder'):
            RecorderNode(context=ctx, parameter_overrides=[Parameter('topics', value=TOPICS)])
        node = RecorderNode(context=ctx, parameter_overrides=[Parameter('topics', value=TOPICS),
                                                              Parameter('bag_path', value=str(tmp_path / 'b'))])
        try:
            results = node.set_parameters([Parameter('bag_path', value=str(tmp_path / 'c'))])
            assert not results[0].successful and 'read-only' in results[0].reason
            assert not node.has_parameter('bag_token') and not node.has_parameter('close_after')
        finally:
            node.close()
            node.destroy_node()
