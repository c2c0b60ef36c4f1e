"""CPU per received message in a subscriber: rclpy's typed take against ros.subscribe.

    python scripts/message_cost.py [--pairs 2] [--messages 20000] [--rate 4000] [--executor events|single]
                                   [--floor]

A publisher process sends one-joint ``sensor_msgs/JointState`` messages at ``--rate`` Hz; a subscriber
process (an EventsExecutor, or ``--executor single``) takes them with an empty callback, either as rclpy
converts them (``typed``) or raw and decoded by ``ear_force_common.cdr`` (``ros.subscribe``, what the 1 kHz
nodes use), and prints its own CPU time per message (``time.process_time``, every thread of the process, over
the messages after the first ten). The two kinds alternate ``--pairs`` times in one run, so the machine's
state is shared; the printed ratio is the comparison, not the absolute numbers.

``--floor`` adds a third kind, the machine's floor for the same job without ROS: the writer process sends 8
bytes per message through a pipe at the same rate, the reader process blocks in ``os.read`` and counts them
(one cross-process wake-up per message, in Python). What a DDS reader costs above that is the middleware's.
Run on a free ROS_DOMAIN_ID with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def _publish(count: int, rate_hz: float) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos

    rclpy.init()
    node = rclpy.create_node('message_cost_writer')
    pub = node.create_publisher(JointState, 'message_cost/joint_states', qos(itf.JOINT_STATES))
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    msg = JointState(name=['stage'], position=[0.001], velocity=[0.0], effort=[0.0])
    msg.header.frame_id = 'base'
    t = time.perf_counter()
    for i in range(count + 10):
        msg.header.stamp.nanosec = i
        pub.publish(msg)
        t += 1.0 / rate_hz
        while time.perf_counter() < t:
            pass
    time.sleep(1.0)


def _pipe_publish(fd: int, count: int, rate_hz: float) -> None:
    time.sleep(0.5)
    t = time.perf_counter()
    for i in range(count + 10):
        os.write(fd, i.to_bytes(8, 'little'))
        t += 1.0 / rate_hz
        while time.perf_counter() < t:
            pass


def _pipe_take(fd: int, count: int) -> float:
    n, t0 = 0, 0.0
    while n < count + 9:
        data = os.read(fd, 8)                          # one wake-up per message at these rates (8 bytes each)
        if not data:
            raise SystemExit(f'pipe: {n} of {count + 9} messages, then the writer was gone')
        n += len(data) // 8
        if n >= 10 and not t0:
            t0 = time.process_time()
    return 1e6 * (time.process_time() - t0) / (count - 1)


def _take(kind: str, count: int, executor_kind: str) -> float:
    import dataclasses

    import rclpy
    from rclpy.task import Future
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import make_executor, qos, subscribe

    rclpy.init()
    node = rclpy.create_node('message_cost_reader')
    done = Future()
    seen = {'n': 0, 't0': 0.0, 't1': 0.0}

    def on_msg(msg: object) -> None:
        seen['n'] += 1
        if seen['n'] == 10:
            seen['t0'] = time.process_time()
        elif seen['n'] == count + 9:
            seen['t1'] = time.process_time()
            done.set_result(True)

    topic = dataclasses.replace(itf.JOINT_STATES, name='message_cost/joint_states')
    if kind == 'typed':
        node.create_subscription(JointState, topic.name, on_msg, qos(topic))
    else:
        subscribe(node, topic, on_msg, qos(topic))
    executor = make_executor(executor_kind)
    executor.add_node(node)
    executor.spin_until_future_complete(done, timeout_sec=120)
    if not done.done():
        raise SystemExit(f'{kind}: {seen["n"]} of {count + 9} messages within 120 s')
    return 1e6 * (seen['t1'] - seen['t0']) / (count - 1)


def main(argv: list[str] | None = None) -> int:
    """Alternate typed and decoded subscribers; print each and the mean ratio."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--pairs', type=int, default=2)
    ap.add_argument('--messages', type=int, default=20000)
    ap.add_argument('--rate', type=float, default=4000.0, help='messages per second from the writer')
    ap.add_argument('--executor', choices=('events', 'single'), default='events', help="the reader's executor")
    ap.add_argument('--floor', action='store_true', help='also the same messages through a pipe, without ROS')
    ap.add_argument('--role', choices=('pub', 'typed', 'decoded', 'pipe-pub', 'pipe'), help=argparse.SUPPRESS)
    ap.add_argument('--fd', type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == 'pub':
        _publish(args.messages, args.rate)
        return 0
    if args.role == 'pipe-pub':
        _pipe_publish(args.fd, args.messages, args.rate)
        return 0
    if args.role == 'pipe':
        print(f'{_pipe_take(args.fd, args.messages):.1f}', flush=True)
        return 0
    if args.role:
        print(f'{_take(args.role, args.messages, args.executor):.1f}', flush=True)
        os._exit(0)                      # the EventsExecutor's shutdown can hang; the number is out
    me = [sys.executable, __file__, '--messages', str(args.messages), '--rate', str(args.rate),
          '--executor', args.executor]
    results: dict[str, list[float]] = {'typed': [], 'decoded': []}
    if args.floor:
        results['pipe'] = []
    for _ in range(args.pairs):
        for kind in results:
            if kind == 'pipe':
                rd, wr = os.pipe()
                writer = subprocess.Popen([*me, '--role', 'pipe-pub', '--fd', str(wr)], pass_fds=(wr,))
                out = subprocess.run([*me, '--role', 'pipe', '--fd', str(rd)], capture_output=True, text=True,
                                     timeout=180, pass_fds=(rd,))
                os.close(rd)
                os.close(wr)
            else:
                writer = subprocess.Popen([*me, '--role', 'pub'])
                out = subprocess.run([*me, '--role', kind], capture_output=True, text=True, timeout=180)
            writer.wait(timeout=60)
            if out.returncode != 0:
                print(f'{kind}: failed: {out.stderr.strip()[-300:]}', file=sys.stderr)
                return 1
            results[kind].append(float(out.stdout.strip().splitlines()[-1]))
            print(f'{kind:8s} {results[kind][-1]:7.1f} us CPU per message', flush=True)
    mean = {k: sum(v) / len(v) for k, v in results.items()}
    print(f'message_cost: typed {mean["typed"]:.1f} us, decoded {mean["decoded"]:.1f} us per message '
          f'({args.messages} at {args.rate:g} Hz, {args.executor} executor, {args.pairs} pairs): '
          f'{mean["decoded"] / mean["typed"]:.2f} of typed')
    if args.floor:
        print(f'message_cost: floor (a pipe between two processes) {mean["pipe"]:.1f} us per message; typed '
              f'{mean["typed"] / mean["pipe"]:.1f}x, decoded {mean["decoded"] / mean["pipe"]:.1f}x the floor')
    return 0


if __name__ == '__main__':
    sys.exit(main())
