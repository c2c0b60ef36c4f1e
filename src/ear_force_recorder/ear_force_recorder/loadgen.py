"""Load generator: publishes the graph's six 1 kHz streams at a set rate and reports what it sent.

Usage::

    python -m ear_force_recorder.loadgen --seconds 60 [--rate 1000] [--match-timeout 30]

Publishes WrenchStamped, JointState x4 (12 named channels each, like
force_controller/state) and /clock with the graph's QoS, paced on absolute
deadlines, after every publisher has matched a subscriber. The last line of
its output is JSON ``{topic: messages sent}``. Used by the recorder's loss test
and by the recorder benchmark (:mod:`ear_force_recorder.benchmark`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv: list[str] | None = None) -> int:
    """Publish for ``--seconds`` at ``--rate`` Hz per topic; exit 2 if no subscriber matched."""
    ap = argparse.ArgumentParser(prog='loadgen', description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=1000.0, help='messages per second per topic')
    ap.add_argument('--match-timeout', type=float, default=30.0)
    args = ap.parse_args(argv)

    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos, use_discovery_profile

    use_discovery_profile()
    rclpy.init()
    node = rclpy.create_node('load_publisher')
    topics = [(itf.WRENCH, WrenchStamped), (itf.JOINT_STATES, JointState), (itf.DESIRED, JointState),
              (itf.COMMAND, JointState), (itf.CONTROLLER_STATE, JointState), (itf.CLOCK_TOPIC, Clock)]
    pubs = [(t, node.create_publisher(cls, t.name, qos(t)), cls) for t, cls in topics]
    deadline = time.monotonic() + args.match_timeout
    while any(p.get_subscription_count() < 1 for _, p, _ in pubs):
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > deadline:
            print('loadgen: no subscriber matched', file=sys.stderr)
            return 2
    time.sleep(0.5)
    sent = {t.recorded: 0 for t, _, _ in pubs}
    msgs = {}
    for t, _, cls in pubs:
        m = cls()
        if cls is JointState:
            m.name, m.position = [f'channel_{i}' for i in range(12)], [0.0] * 12
        msgs[t.name] = m
    period = 1.0 / args.rate
    period_ns = round(period * 1e9)
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < args.seconds:
        delay = start + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        sec, nsec = divmod(k * period_ns, 1_000_000_000)
        for t, p, cls in pubs:
            m = msgs[t.name]
            stamp = m.clock if cls is Clock else m.header.stamp
            stamp.sec, stamp.nanosec = sec, nsec
            p.publish(m)
            sent[t.recorded] += 1
        k += 1
    elapsed = time.monotonic() - start
    for t, p, _ in pubs:            # every message in the recorder's reader before the writers go
        if not p.wait_for_all_acked(Duration(seconds=30)):
            print(f'loadgen: {t.name}: not all acknowledged within 30 s', file=sys.stderr)
    print(json.dumps({'sent': sent, 'elapsed_s': elapsed}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
