"""A recorder whose executor stalls behind the 1 kHz streams loses nothing (interfaces.RECORDER_READER_DEPTH).

The lockstep graph runs faster than real time and does not wait for the recorder; the samples a stalled recorder
has not taken wait in its readers' histories, which used to be the streams' depth 1000 (1 s): a longer stall lost
the oldest ones, with nothing in the bag's receive counts to show it (the recorder never saw them).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from graph_util import StallableSpinner
from graph_util import spin_until as _wait

from ear_force_common import interfaces as itf

pytestmark = pytest.mark.ros

SENT = 3 * itf.STREAM.depth          # three times what the writer's own history holds


@contextmanager
def _stalled_recorder(monkeypatch: Any, bag: Path) -> Iterator[tuple[Any, StallableSpinner]]:
    """A recorder of force/wrench (its own executor in a thread) held in a callback while SENT samples are sent and
    acknowledged by its reader: yields (the recorder, its spinner), still stalled; destroys both nodes after."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from graph_util import private_rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ear_force_recorder.node import RecorderNode
    from ear_force_ros.wiring import qos

    with private_rclpy(monkeypatch) as (ctx, rec_executor):
        rec = RecorderNode(context=ctx, parameter_overrides=[Parameter('bag_path', value=str(bag)),
                                                             Parameter('topics', value=[itf.WRENCH.name])])
        rec_executor.add_node(rec)
        src = rclpy.create_node('stream_source', context=ctx)
        mine = SingleThreadedExecutor(context=ctx)
        mine.add_node(src)
        pub = src.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH))
        try:
            with StallableSpinner(rec_executor, rec) as spinner:
                _wait(mine, lambda: pub.get_subscription_count() >= 1, "the recorder's reader matched")
                spinner.stall()                                       # the recorder's executor stalls
                msg = WrenchStamped()
                msg.header.frame_id = 'tool'
                for k in range(SENT):
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * itf.SAMPLE_TIME_NS, 1_000_000_000)
                    msg.wrench.force.z = k * 1e-4
                    pub.publish(msg)
                _wait(mine, lambda: pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.1)),
                      'every sample acknowledged by the stalled reader')
                assert rec.bag.received['/force/wrench'] == 0                 # nothing taken while stalled
                yield rec, spinner
        finally:
            rec.destroy_node()
            src.destroy_node()


def test_a_recorder_stalled_behind_three_histories_of_samples_records_them_all(monkeypatch, tmp_path: Path) -> None:
    from force_analysis.bags import read_run

    bag = tmp_path / 'stalled'
    with _stalled_recorder(monkeypatch, bag) as (rec, spinner):
        assert all(s.qos_profile.depth == itf.RECORDER_READER_DEPTH for s in rec.subscriptions)
        spinner.release()
        deadline = time.monotonic() + 30.0
        while rec.bag.received['/force/wrench'] < SENT and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.bag.received['/force/wrench'] == SENT          # taken by its executor once it went on
        rec.close()
    run = read_run(bag)
    assert len(run.force) == SENT, f'{len(run.force)} of {SENT} samples in the bag'
    assert run.received.get('/force/wrench') == SENT


def test_a_recorder_stopped_while_behind_writes_what_its_readers_still_hold(monkeypatch, tmp_path: Path) -> None:
    """The stop of a recorder whose executor is behind (close() while samples wait in its readers): it writes them
    before it closes the bag (RecorderNode.drain); before, the bag ended where the executor was."""
    from force_analysis.bags import read_run

    bag = tmp_path / 'stopped_behind'
    with _stalled_recorder(monkeypatch, bag) as (rec, _):
        assert rec.drain() == SENT and rec.drain() == 0     # what the stop does first (close)
        rec.close()
    run = read_run(bag)
    assert len(run.force) == SENT and run.received.get('/force/wrench') == SENT
