"""Lockstep's floor: a bare rclpy ping-pong, the benchmark's reference for the lockstep rows (issue 9).

Usage::

    python -m ear_force_bringup.pingpong SECONDS one        # both ends in one process, one executor
    python -m ear_force_bringup.pingpong SECONDS echo       # the answering end (start it first) ...
    python -m ear_force_bringup.pingpong SECONDS ping       # ... and the asking end, in another process

A lockstep step is a round trip: membrane_sim publishes sample k, the controller answers it, and only then
comes k + 1. Here the ping end publishes a one-joint ``sensor_msgs/JointState`` (its bytes,
:mod:`ear_force_common.cdr`) stamped k on a reliable topic, the echo end publishes the same bytes back, and
the ping end sends k + 1 when k has come back: nothing else, no law, no plant, no other reader, the graph's
middleware (rclpy's EventsExecutor, Fast DDS with the graph's profile, the same QoS kind). The ping end prints
one JSON line: round trips per wall second over ``SECONDS`` after the first answer. The graph's lockstep
rows read against it: in one process a step is several such deliveries plus the nodes' Python, with one
process per node two cross-process round-trip halves plus the readers beside the chain.
"""

from __future__ import annotations

import json
import sys
import time

PING, PONG = '/ear_force_floor/ping', '/ear_force_floor/pong'
ROLES = ('one', 'ping', 'echo')


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[1] not in ROLES:
        print(f'usage: python -m ear_force_bringup.pingpong SECONDS {{{"|".join(ROLES)}}}', file=sys.stderr)
        return 2
    try:
        seconds = float(args[0])
    except ValueError:
        seconds = float('nan')
    if not seconds > 0:
        print(f'pingpong: SECONDS = {args[0]!r} is not a positive number', file=sys.stderr)
        return 2
    role = args[1]

    from ear_force_ros.wiring import use_discovery_profile

    use_discovery_profile()
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from sensor_msgs.msg import JointState

    from ear_force_common import cdr

    rclpy.init()
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    executor = EventsExecutor()
    writer = cdr.joint_state_writer('', ('k',), n_position=1)
    done = Future()
    state: dict = {'k': 0, 't0': None, 'k0': 0, 'result': None}
    try:
        if role in ('one', 'echo'):
            echo = rclpy.create_node('floor_echo')
            pong = echo.create_publisher(JointState, PONG, qos)
            echo.create_subscription(JointState, PING, pong.publish, qos, raw=True)
            executor.add_node(echo)
        if role in ('one', 'ping'):
            node = rclpy.create_node('floor_ping')
            ping = node.create_publisher(JointState, PING, qos)

            def on_pong(buf: bytes) -> None:
                k = cdr.decode_joint_state(buf).header.stamp.nanosec
                if k != state['k'] or done.done():
                    return
                now = time.monotonic()
                if state['t0'] is None:
                    state['t0'], state['k0'] = now, k
                elif now - state['t0'] >= seconds:
                    state['result'] = (now - state['t0'], k - state['k0'])
                    done.set_result(True)
                    return
                state['k'] = k + 1
                ping.publish(writer.pack(0, k + 1, 0.0))

            def start() -> None:       # the first ping once both ends are matched (and again until answered)
                if state['t0'] is None and ping.get_subscription_count() and node.count_publishers(PONG):
                    ping.publish(writer.pack(0, state['k'], 0.0))

            node.create_subscription(JointState, PONG, on_pong, qos, raw=True)
            node.create_timer(0.1, start)
            executor.add_node(node)
        if role == 'echo':                 # until the ping end is done (its process ends) or the time is up
            deadline = time.monotonic() + seconds + 30
            while time.monotonic() < deadline and rclpy.ok():
                executor.spin_once(timeout_sec=0.2)
            return 0
        executor.spin_until_future_complete(done, timeout_sec=seconds + 30)
        if state['result'] is None:
            print(json.dumps({'error': f'no answer within {seconds + 30:g} s'}))
            return 1
        wall, trips = state['result']
        print(json.dumps({'round_trips_per_s': trips / wall, 'round_trips': trips, 'seconds': wall}))
        return 0
    except KeyboardInterrupt:
        return 130
    except Exception:  # noqa: BLE001 - rclpy's shutdown exceptions, when the other end's stop comes first
        if role == 'echo' and not rclpy.ok():
            return 0
        raise
    finally:
        executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == '__main__':
    raise SystemExit(main())
