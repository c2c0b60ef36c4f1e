"""Run several nodes of the graph in one process on one executor.

Usage::

    python -m ear_force_bringup.compose membrane_sim.node:MembraneSimNode \
        force_controller.node:ForceControllerNode ... --ros-args --params-file ...

Every node gets the same ROS arguments; parameter files select entries by node
name, as ``--params-file`` does for a single node. The executor is
``$EAR_FORCE_EXECUTOR`` (``events``, the default, or ``single``).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable

from rclpy.node import Node

from ear_force_ros.wiring import run_nodes


def load_class(path: str) -> Callable[[], Node]:
    """``'package.module:Class'`` -> the class."""
    module, _, name = path.partition(':')
    if not name:
        raise SystemExit(f'compose: {path!r} is not of the form package.module:Class')
    return getattr(importlib.import_module(module), name)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    if any(a in ('-h', '--help') for a in argv[:split]):
        print(__doc__.strip())
        return 0
    classes = [load_class(a) for a in argv[:split]]
    if not classes:
        raise SystemExit('compose: name at least one package.module:Class')
    return run_nodes(classes, args=['compose', *argv[split:]])


if __name__ == '__main__':
    raise SystemExit(main())
