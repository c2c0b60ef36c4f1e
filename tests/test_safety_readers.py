"""Every reader of the safety state keeps each change (interfaces.SAFETY_READER_DEPTH), the stage guards too.

safety/tripped, safety/status and force_controller/enabled are latched with depth 1; a reader with that depth whose
executor is behind takes a trip and a Bool(false) another process sent right after it in one go and sees only the
false. The controller had that hole (fixed 2026-12-24, tests/test_controller_inputs.py); the guards of membrane_sim
and usm_driver had the same reader, and a foreign writer that sent its false and left before the guard looked at
the graph went unseen.
"""

from __future__ import annotations

import time

import pytest
from graph_util import StallableSpinner
from graph_util import spin_until as _wait

from ear_force_common import interfaces as itf

SAFETY_TOPICS = {'/' + t.name for t in (itf.SAFETY_TRIPPED, itf.SAFETY_STATUS, itf.CONTROLLER_ENABLED)}


def test_the_safety_topics_readers_keep_every_change() -> None:
    from ear_force_ros.wiring import qos

    for topic in (itf.SAFETY_TRIPPED, itf.SAFETY_STATUS, itf.CONTROLLER_ENABLED):
        assert topic.qos.depth == 1 and topic.qos.durability == 'transient_local'      # latched writers
        assert qos(topic, reader=True).depth == itf.SAFETY_READER_DEPTH >= 10
        assert qos(topic).depth == 1
    assert qos(itf.WRENCH, reader=True).depth == itf.WRENCH.qos.depth                 # no reader depth: the QoS's


@pytest.mark.ros
def test_every_node_reads_the_safety_state_with_the_reader_depth(monkeypatch) -> None:
    """The graph's nodes as built: no subscription to the safety state at the latched depth 1."""
    from graph_util import private_rclpy
    from rclpy.parameter import Parameter

    from ear_force_fakes.fake_c867 import FakeC867, TcpTransport
    from ear_force_safety.node import SafetySupervisorNode
    from force_controller.node import ForceControllerNode
    from membrane_sim.node import MembraneSimNode
    from usm_driver.node import UsmDriverNode

    transport = TcpTransport(FakeC867()).start()
    with private_rclpy(monkeypatch) as (ctx, _):
        nodes = [MembraneSimNode(context=ctx), ForceControllerNode(context=ctx), SafetySupervisorNode(context=ctx),
                 UsmDriverNode(context=ctx, parameter_overrides=[
                     Parameter('backend', value='gcs'), Parameter('autostart', value=False),
                     Parameter('gcs.interface', value='tcp'), Parameter('gcs.tcp_port', value=transport.port)])]
        try:
            for node in nodes:
                subs = {s.topic_name: s.qos_profile.depth for s in node.subscriptions if s.topic_name in SAFETY_TOPICS}
                assert subs, f'{node.get_name()} reads none of the safety state'
                assert all(d == itf.SAFETY_READER_DEPTH for d in subs.values()), (node.get_name(), subs)
        finally:
            for node in nodes:
                if hasattr(node, 'close'):
                    node.close()
                node.destroy_node()
            transport.close()


@pytest.mark.ros
def test_a_trip_masked_by_a_hit_and_run_false_still_trips_the_stage_guard(monkeypatch) -> None:
    """membrane_sim's guard, armed by the supervisor, its executor behind: the supervisor's trip and a foreign
    writer's Bool(false) right after it, the foreign writer gone before the guard looks: the guard trips (0 V)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from graph_util import private_rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Bool

    from ear_force_ros.wiring import qos
    from membrane_sim.node import MembraneSimNode

    with private_rclpy(monkeypatch) as (ctx, sim_executor):
        sim = MembraneSimNode(context=ctx)
        sim_executor.add_node(sim)
        sup = rclpy.create_node(itf.SUPERVISOR_NODE, context=ctx)
        test = rclpy.create_node('trip_masker', context=ctx)
        mine = SingleThreadedExecutor(context=ctx)
        for n in (sup, test):
            mine.add_node(n)
        seen: list[bool] = []
        test.create_subscription(Bool, itf.SAFETY_TRIPPED.name, lambda m: seen.append(m.data),
                                 qos(itf.SAFETY_TRIPPED, reader=True))
        pub_tripped = sup.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        pub_status = sup.create_publisher(DiagnosticStatus, itf.SAFETY_STATUS.name, qos(itf.SAFETY_STATUS))
        other = None
        try:
            with StallableSpinner(sim_executor, sim) as spinner:
                _wait(mine, lambda: pub_tripped.get_subscription_count() >= 2
                      and pub_status.get_subscription_count() >= 1, "the guard's readers matched")
                pub_tripped.publish(Bool(data=False))                         # the supervisor's cleared state
                pub_status.publish(DiagnosticStatus(level=DiagnosticStatus.OK, name='safety', message='stand-in'))
                _wait(mine, lambda: sim.arm.armed, 'the guard armed by the supervisor')
                spinner.stall()                                               # the guard's executor falls behind
                other = rclpy.create_node('foreign_writer', context=ctx)
                foreign = other.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
                _wait(mine, lambda: foreign.get_subscription_count() >= 2, 'the foreign writer matched')
                seen.clear()
                pub_tripped.publish(Bool(data=True))                          # the trip,
                foreign.publish(Bool(data=False))                             # masked by a false behind it
                _wait(mine, lambda: seen[-2:] == [True, False], 'both in the readers of this participant')
                other.destroy_node()                                          # ... and the writer gone
                other = None
                _wait(mine, lambda: test.count_publishers(itf.SAFETY_TRIPPED.name) == 1, 'the foreign writer gone')
                assert sim.arm.armed                                          # nothing taken yet
                spinner.release()
                deadline = time.monotonic() + 20.0
                while sim.arm.armed and time.monotonic() < deadline:
                    mine.spin_once(timeout_sec=0.01)
                assert not sim.arm.armed, sim.arm.describe()
                assert sim.arm.reason == 'external', sim.arm.describe()
        finally:
            if other is not None:
                other.destroy_node()
            sim.close()
            sim.destroy_node()
            for n in (sup, test):
                n.destroy_node()
