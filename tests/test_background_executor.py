"""The launcher's BackgroundExecutor: its waits end on time and on a stop request, whatever the executor's backlog.

rclpy 7.1.6's EventsExecutor returns from ``spin_until_future_complete`` only once its queue is empty; a
launcher whose monitor fell behind the graph's 1 kHz streams once took 46 s to begin stopping the graph after
Ctrl-C (CI). Here the executor is kept busy for good by a callback that blocks until the test releases it.
"""

from __future__ import annotations

import threading

import pytest
import rclpy
from graph_util import ros_env
from rclpy.node import Node
from rclpy.task import Future

from ear_force_ros import wiring as ros

pytestmark = pytest.mark.ros


@pytest.fixture
def busy(monkeypatch):
    """A BackgroundExecutor whose node's timer callback blocks (a backlog that never drains) until released."""
    env = ros_env()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', env['ROS_DOMAIN_ID'])
    monkeypatch.setitem(ros.STOP, 'requested', False)
    rclpy.init()
    node = Node('busy')
    inside, release = threading.Event(), threading.Event()
    calls = []

    def block() -> None:
        calls.append(1)
        inside.set()
        release.wait(30.0)

    node.create_timer(0.001, block)
    from rclpy.experimental import EventsExecutor

    executor = ros.BackgroundExecutor(EventsExecutor())
    executor.add_node(node)
    executor.start()
    assert inside.wait(30.0), 'the timer never ran'
    try:
        yield executor, release, calls
    finally:
        release.set()
        assert executor.stop(10.0)
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()


def test_a_wait_ends_at_its_timeout_while_the_executor_is_stuck(busy) -> None:
    executor, release, calls = busy
    for _ in range(3):
        executor.spin_until_future_complete(Future(), timeout_sec=0.05)
    assert calls == [1] and not release.is_set()      # returned three times while the one callback still blocks
    assert executor.running()


def test_a_stop_request_ends_an_unbounded_wait(busy) -> None:
    """What SIGINT/SIGTERM do (handle_sigterm: the flag): a wait without a timeout ends in KeyboardInterrupt."""
    executor, release, calls = busy
    watchdog = threading.Timer(20.0, release.set)           # if the wait ignored the flag, the test fails, not hangs
    threading.Timer(0.2, ros._stop_requested, args=(2, None)).start()
    watchdog.start()
    with pytest.raises(KeyboardInterrupt):
        executor.spin_until_future_complete(Future(), timeout_sec=None)
    watchdog.cancel()
    assert ros.STOP['requested'] and not release.is_set() and calls == [1]
    with pytest.raises(KeyboardInterrupt):                 # and every later wait: the caller's loops end
        executor.spin_until_future_complete(Future(), timeout_sec=5.0)


def test_a_future_done_in_another_thread_ends_the_wait(busy) -> None:
    executor, release, _ = busy
    future = Future()
    threading.Timer(0.1, future.set_result, args=(7,)).start()
    executor.spin_until_future_complete(future, timeout_sec=20.0)
    assert future.done() and future.result() == 7 and not release.is_set()
