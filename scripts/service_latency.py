"""Round trip of parameter-service calls to one node of a running graph (docs/benchmarks.md, 2026-12-23).

    python scripts/service_latency.py force_controller 30

Asks the node for its ``law`` parameter ``count`` times, 0.3 s apart, and prints each round trip in ms.
Start a graph first on the same ROS_DOMAIN_ID (``python -m ear_force_bringup.launch --mode realtime ...``).
"""

from __future__ import annotations

import argparse
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter_client import AsyncParameterClient


def main(argv: list[str] | None = None) -> int:
    """Probe the node; exit 1 when it has no parameter services within 10 s."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('node', nargs='?', default='force_controller')
    ap.add_argument('count', nargs='?', type=int, default=20)
    ap.add_argument('--parameter', default='law', help='the parameter to ask for (any the node declares)')
    args = ap.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node('service_latency_probe')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    client = AsyncParameterClient(node, args.node)
    try:
        if not client.wait_for_services(timeout_sec=10.0):
            print(f'{args.node}: no parameter services within 10 s')
            return 1
        trips = []
        for i in range(args.count):
            t0 = time.monotonic()
            future = client.get_parameters([args.parameter])
            while not future.done() and time.monotonic() - t0 < 30.0:
                executor.spin_until_future_complete(future, timeout_sec=0.05)
            trips.append(1e3 * (time.monotonic() - t0))
            print(f'{i}: {trips[-1]:.1f} ms{"" if future.done() else " (no answer within 30 s)"}', flush=True)
            time.sleep(0.3)
        print(f'{args.node}: {min(trips):.1f}-{max(trips):.1f} ms, {sum(t > 100 for t in trips)} of {len(trips)} '
              'over 100 ms')
        return 0
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == '__main__':
    raise SystemExit(main())
