"""ear_force_common.cdr against rclpy's and rosbags' serializers, and ros.subscribe against malformed bytes.

The decoder replaces rclpy's conversion on the 1 kHz streams (issue 9), so it must read every message
rclpy writes exactly as rclpy reads it (stamps, frame, names, every float including NaN and inf,
empty and long sequences, non-ASCII text, both byte orders), and refuse, never crash on, anything
else: a foreign writer can put any bytes on a topic (``publisher.publish(bytes)``).
"""

from __future__ import annotations

import math
import random
import struct

import pytest

from ear_force_common import cdr

ALPHABET = 'ab_z09 \u00e9\u4e2d\U0001f600'


def _text(rng: random.Random) -> str:
    return ''.join(rng.choice(ALPHABET) for _ in range(rng.randint(0, 9)))


def _floats(rng: random.Random) -> list[float]:
    return [rng.choice([rng.uniform(-1e9, 1e9), math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324])
            for _ in range(rng.choice([0, 0, 1, 1, 2, 3, 9]))]


def _same(a: float, b: float) -> bool:
    return struct.pack('<d', a) == struct.pack('<d', b)     # bit for bit: NaN, -0.0


def _random_joint_state(rng: random.Random):  # noqa: ANN202 - an rclpy message
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
    m.header.stamp.nanosec = rng.randint(0, 10**9 - 1)
    m.header.frame_id = _text(rng)
    m.name = [_text(rng) for _ in range(rng.choice([0, 1, 1, 2, 5]))]
    m.position, m.velocity, m.effort = _floats(rng), _floats(rng), _floats(rng)
    return m


def _check_joint_state(d: cdr.JointState, m) -> None:  # noqa: ANN001
    assert (d.header.stamp.sec, d.header.stamp.nanosec) == (m.header.stamp.sec, m.header.stamp.nanosec)
    assert d.header.frame_id == m.header.frame_id
    assert d.name == list(m.name)
    for field in ('position', 'velocity', 'effort'):
        got, want = getattr(d, field), getattr(m, field)
        assert len(got) == len(want), field
        assert all(_same(a, b) for a, b in zip(got, want, strict=True)), field


def test_joint_states_decode_as_rclpy_wrote_them() -> None:
    from rclpy.serialization import serialize_message

    rng = random.Random(20261224)
    for _ in range(2000):
        m = _random_joint_state(rng)
        _check_joint_state(cdr.decode_joint_state(bytes(serialize_message(m))), m)


def test_wrench_stamped_decodes_as_rclpy_wrote_it() -> None:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message

    rng = random.Random(7)
    for _ in range(1000):
        m = WrenchStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = rng.randint(-2**31, 2**31 - 1), rng.randint(0, 10**9 - 1)
        m.header.frame_id = _text(rng)
        values = [rng.choice([rng.uniform(-1e6, 1e6), math.nan, math.inf, -math.inf]) for _ in range(6)]
        (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z,
         m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z) = values
        d = cdr.decode_wrench_stamped(bytes(serialize_message(m)))
        assert (d.header.stamp.sec, d.header.stamp.nanosec, d.header.frame_id) == (
            m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id)
        got = [d.wrench.force.x, d.wrench.force.y, d.wrench.force.z, d.wrench.torque.x, d.wrench.torque.y,
               d.wrench.torque.z]
        assert all(_same(a, b) for a, b in zip(got, values, strict=True))


def test_big_endian_messages_decode_too() -> None:
    """A writer on a big-endian machine sends encapsulation 00 00; rosbags writes those bytes."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    Time, Header = ts.types['builtin_interfaces/msg/Time'], ts.types['std_msgs/msg/Header']
    JS = ts.types['sensor_msgs/msg/JointState']
    msg = JS(header=Header(stamp=Time(sec=12, nanosec=345), frame_id='base'), name=['stage', 'x\u00e9'],
             position=np.array([1.5, -2.25]), velocity=np.array([math.inf]), effort=np.array([], dtype=np.float64))
    raw = bytes(ts.serialize_cdr(msg, 'sensor_msgs/msg/JointState', little_endian=False))
    assert raw[:2] == cdr.BIG
    d = cdr.decode_joint_state(raw)
    assert (d.header.stamp.sec, d.header.stamp.nanosec, d.header.frame_id) == (12, 345, 'base')
    assert d.name == ['stage', 'x\u00e9'] and d.position == (1.5, -2.25) and d.velocity == (math.inf,)
    assert d.effort == ()
    WS, Wrench, Vector3 = (ts.types[t] for t in ('geometry_msgs/msg/WrenchStamped', 'geometry_msgs/msg/Wrench',
                                                 'geometry_msgs/msg/Vector3'))
    w = WS(header=Header(stamp=Time(sec=1, nanosec=2), frame_id='tool'),
           wrench=Wrench(force=Vector3(x=0.0, y=0.0, z=0.125), torque=Vector3(x=1.0, y=2.0, z=3.0)))
    dw = cdr.decode_wrench_stamped(bytes(ts.serialize_cdr(w, 'geometry_msgs/msg/WrenchStamped', little_endian=False)))
    assert (dw.wrench.force.z, dw.wrench.torque.z, dw.header.frame_id) == (0.125, 3.0, 'tool')


def _rosbags():  # noqa: ANN202 - rosbags' typestore
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def test_the_writers_bytes_are_rosbags_bytes_and_rclpy_reads_them_back() -> None:
    """The 1 kHz writers (issue 9) against both serializers.

    Byte for byte against rosbags' (it zeroes the padding; rclpy's ``serialize_message`` leaves whatever its buffer
    held in the padding and sizes the buffer a few bytes past the message, so against rclpy the check is what its
    deserializer reads back, bit for bit).
    """
    import numpy as np
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    ts = _rosbags()
    Time, Header, JS = (ts.types[t] for t in ('builtin_interfaces/msg/Time', 'std_msgs/msg/Header',
                                              'sensor_msgs/msg/JointState'))
    rng = random.Random(20261225)
    for _ in range(500):
        frame, names = _text(rng), tuple(_text(rng) for _ in range(rng.choice([0, 1, 1, 2, 15])))
        pos, vel, eff = _floats(rng), _floats(rng), _floats(rng)
        sec, nsec = rng.randint(-2**31, 2**31 - 1), rng.randint(0, 10**9 - 1)
        raw = cdr.joint_state_writer(frame, names, len(pos), len(vel), len(eff)).pack(sec, nsec, *pos, *vel, *eff)
        want = JS(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame), name=list(names),
                  position=np.array(pos, dtype=np.float64), velocity=np.array(vel, dtype=np.float64),
                  effort=np.array(eff, dtype=np.float64))
        assert raw == bytes(ts.serialize_cdr(want, 'sensor_msgs/msg/JointState'))
        m = deserialize_message(raw, JointState)
        assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (sec, nsec, frame)
        assert list(m.name) == list(names)
        for got, values in ((m.position, pos), (m.velocity, vel), (m.effort, eff)):
            assert len(got) == len(values) and all(_same(a, b) for a, b in zip(got, values, strict=True))
        _check_joint_state(cdr.decode_joint_state(raw), m)


def test_the_wrench_and_clock_writers_against_both_serializers() -> None:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock

    ts = _rosbags()
    Time, Header, WS, Wrench, V3, ClockB = (ts.types[t] for t in (
        'builtin_interfaces/msg/Time', 'std_msgs/msg/Header', 'geometry_msgs/msg/WrenchStamped',
        'geometry_msgs/msg/Wrench', 'geometry_msgs/msg/Vector3', 'rosgraph_msgs/msg/Clock'))
    rng = random.Random(25)
    for _ in range(300):
        frame = _text(rng)
        sec, nsec = rng.randint(-2**31, 2**31 - 1), rng.randint(0, 10**9 - 1)
        v = [rng.choice([rng.uniform(-1e6, 1e6), math.nan, -math.inf, -0.0]) for _ in range(6)]
        raw = cdr.wrench_stamped_writer(frame).pack(sec, nsec, *v)
        want = WS(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame),
                  wrench=Wrench(force=V3(x=v[0], y=v[1], z=v[2]), torque=V3(x=v[3], y=v[4], z=v[5])))
        assert raw == bytes(ts.serialize_cdr(want, 'geometry_msgs/msg/WrenchStamped'))
        m = deserialize_message(raw, WrenchStamped)
        f, t = m.wrench.force, m.wrench.torque
        assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (sec, nsec, frame)
        assert all(_same(a, b) for a, b in zip((f.x, f.y, f.z, t.x, t.y, t.z), v, strict=True))
        raw = cdr.clock_writer().pack(sec, nsec)
        assert raw == bytes(ts.serialize_cdr(ClockB(clock=Time(sec=sec, nanosec=nsec)), 'rosgraph_msgs/msg/Clock'))
        c = deserialize_message(raw, Clock)
        assert (c.clock.sec, c.clock.nanosec) == (sec, nsec)
        typed = Clock()
        typed.clock.sec, typed.clock.nanosec = sec, nsec
        d = cdr.decode_clock(bytes(serialize_message(typed)))              # what rclpy's writers send
        assert (d.clock.sec, d.clock.nanosec) == (sec, nsec)
    big = bytes(ts.serialize_cdr(ClockB(clock=Time(sec=-3, nanosec=9)), 'rosgraph_msgs/msg/Clock', little_endian=False))
    d = cdr.decode_clock(big)
    assert big[:2] == cdr.BIG and (d.clock.sec, d.clock.nanosec) == (-3, 9)


def test_a_writer_refuses_a_wrong_count_or_type_of_values() -> None:
    w = cdr.joint_state_writer('', ('voltage_v',), n_position=1)
    assert w.fields == ('sec', 'nanosec', 'position[0]')
    with pytest.raises(TypeError, match=r'3 values \(sec, nanosec, position\[0\]\), got 2'):
        w.pack(1, 2)
    with pytest.raises(struct.error):
        w.pack(1, 2, 'x')
    with pytest.raises(struct.error):
        w.pack(2**31, 0, 1.0)        # a stamp past int32 seconds, as rclpy refuses it
    assert cdr.decode_joint_state(w.pack(1, 2, 0.5)).position == (0.5,)    # and the writer still works after


def test_every_truncation_and_a_foreign_encoding_are_refused() -> None:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    m = JointState(name=['stage', 'b'], position=[1.0, 2.0], velocity=[3.0], effort=[4.0])
    m.header.frame_id = 'base'
    w = WrenchStamped()
    w.header.frame_id = 'tool'
    for decode, raw in ((cdr.decode_joint_state, bytes(serialize_message(m))),
                        (cdr.decode_wrench_stamped, bytes(serialize_message(w))),
                        (cdr.decode_clock, bytes(serialize_message(Clock())))):
        decode(raw)
        for n in range(len(raw)):
            with pytest.raises(cdr.CdrError):
                decode(raw[:n])
        with pytest.raises(cdr.CdrError, match='not plain CDR'):
            decode(b'\x00\x07' + raw[2:])                  # XCDR2: left to rclpy


def test_random_bytes_decode_or_are_refused_never_anything_else() -> None:
    """Lengths and counts up to 2**32 - 1 in a few bytes: refused at once, no huge allocation, no other error."""
    rng = random.Random(11)
    for _ in range(20000):
        raw = cdr.LITTLE + b'\x00\x00' + bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 80)))
        for decode in (cdr.decode_joint_state, cdr.decode_wrench_stamped, cdr.decode_clock):
            try:
                decode(raw)
            except cdr.CdrError:
                pass
    huge = cdr.LITTLE + b'\x00\x00' + struct.pack('<iII', 0, 0, 1) + b'\x00' + b'\x00' * 3 + b'\xff\xff\xff\xff'
    with pytest.raises(cdr.CdrError, match='names'):
        cdr.decode_joint_state(huge)


@pytest.mark.ros
def test_subscribe_decodes_falls_back_and_drops_what_nothing_reads(monkeypatch) -> None:
    """ros.subscribe: a typed writer's message arrives decoded; a big-endian one too; XCDR2-labelled garbage
    goes to rclpy, which cannot read it either: dropped and counted, the node goes on; the message info reaches
    a callback that takes it."""
    import dataclasses

    import rclpy
    from graph_util import private_rclpy, spin_until
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import subscribe, undecodable

    topic = dataclasses.replace(itf.JOINT_STATES, name='cdr_test/joint_states')
    profile = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    with private_rclpy(monkeypatch) as (ctx, executor):
        node = rclpy.create_node('reader', context=ctx)
        writer = rclpy.create_node('writer', context=ctx)
        got: list = []
        infos: list = []
        subscribe(node, topic, got.append, profile)
        subscribe(node, topic, lambda msg, info: infos.append(info), profile)
        pub = writer.create_publisher(JointState, topic.name, profile)
        executor.add_node(node)
        executor.add_node(writer)
        spin_until(executor, lambda: pub.get_subscription_count() == 2, 'both readers matched')
        m = JointState(name=['stage'], position=[0.25], velocity=[-1.0], effort=[])
        m.header.stamp.sec, m.header.frame_id = 42, 'base'
        pub.publish(m)
        spin_until(executor, lambda: len(got) == 1 and len(infos) == 1, 'the typed message')
        assert isinstance(got[0], cdr.JointState)
        _check_joint_state(got[0], m)
        assert infos[0]['publication_sequence_number'] >= 1
        pub.publish(b'\x00\x07\x00\x00' + b'\xff' * 40)        # not CDR, and not what rclpy reads either
        after = JointState(name=['stage'], position=[0.5])
        after.header.stamp.nanosec = 7
        pub.publish(after)
        spin_until(executor, lambda: len(got) == 2, 'the message after the garbage')
        assert got[1].position == (0.5,) and got[1].header.stamp.nanosec == 7
        assert undecodable(node) == {topic.name: 2}                  # dropped by both readers, counted per topic
        from diagnostic_msgs.msg import DiagnosticArray

        from ear_force_ros.wiring import Diagnostics

        reports: list = []
        writer.create_subscription(DiagnosticArray, '/diagnostics', reports.append, 10)
        diag = Diagnostics(node)
        spin_until(executor, lambda: diag.pub.get_subscription_count() > 0, 'a /diagnostics reader')
        diag.publish(b'\x00', 'ok', {'applied': 1})
        spin_until(executor, lambda: bool(reports), 'the diagnostics')
        values = {kv.key: kv.value for kv in reports[0].status[0].values}
        assert values['undecodable cdr_test/joint_states'] == '2' and values['applied'] == '1'
        node.destroy_node()
        writer.destroy_node()
