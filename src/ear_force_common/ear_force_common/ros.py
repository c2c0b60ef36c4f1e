"""rclpy plumbing shared by every node: QoS, stamps, parameters from schemas, diagnostics, spinning.

The only module of ear_force_common that imports rclpy; the cores never import it.

Spinning: rclpy 7.1.6's ``rclpy.experimental.EventsExecutor`` costs about half
the CPU of the SingleThreadedExecutor at 1 kHz, but its ``spin()`` ignores
SIGINT/SIGTERM, it hangs if a callback raises or calls ``shutdown()``, and
``spin_until_future_complete`` without a timeout never returns. :func:`spin`
therefore loops on ``spin_until_future_complete(future, timeout_sec=0.2)``
while ``rclpy.ok()``, and :func:`guarded` wraps every callback so that an
exception is logged, counted as a node failure, and ends the spin loop
instead of reaching the executor.
"""

from __future__ import annotations

import functools
import math
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from .interfaces import DIAGNOSTICS_TOPIC, QosSpec, Topic
from .params import ParamError, Schema

EXECUTORS = ('events', 'single')


def qos(spec: QosSpec | Topic) -> QoSProfile:
    """The rclpy QoS profile of a topic (or of a :class:`QosSpec`)."""
    if isinstance(spec, Topic):
        spec = spec.qos
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE),
    )


def stamp_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a message stamp."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# -- parameters ------------------------------------------------------------------------------------

def declare_schema(node: Node, schema: Schema, prefix: str = '', *, read_only: bool = True) -> None:
    """Declare every parameter of ``schema`` on ``node`` under ``prefix`` with a descriptor.

    The descriptor carries the description, unit and allowed range as text, and
    (with ``read_only``) marks parameters the schema says may not change while
    the loop runs. Range checks are done by the node's set-parameters callback
    with the schema's own messages (:func:`check_parameters`), so the reason
    names the value and the allowed interval.
    """
    for spec in schema.specs:
        desc = ParameterDescriptor(
            description=f'{spec.description} [{spec.unit}]',
            additional_constraints=f'allowed: {spec.range_text()}',
            read_only=read_only and not spec.live,
            # A parameter file may write 380 for 380.0: accept ints for float parameters.
            dynamic_typing=isinstance(spec.default, float),
        )
        node.declare_parameter(prefix + spec.name, spec.default, desc)


def read_schema(node: Node, schema: Schema, prefix: str = '') -> dict[str, Any]:
    """The node's current values of ``schema``'s parameters, checked (raises ParamError)."""
    values = {spec.name: node.get_parameter(prefix + spec.name).value for spec in schema.specs}
    return schema.resolve(values)


def check_parameters(params: Sequence[Any], schemas: dict[str, Schema]) -> SetParametersResult:
    """Check ``rclpy.Parameter`` changes against the schemas owning their prefixes.

    ``schemas`` maps a prefix ('' for none, 'aitsmfc.' ...) to a schema. A name no
    schema owns is left alone (rclpy has already checked that it was declared).
    """
    for p in params:
        for prefix, schema in schemas.items():
            if p.name.startswith(prefix) and p.name[len(prefix):] in schema:
                try:
                    schema[p.name[len(prefix):]].check(p.value)
                except ParamError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
    return SetParametersResult(successful=True)


# -- diagnostics -----------------------------------------------------------------------------------

def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str,
                      values: dict[str, Any]) -> DiagnosticStatus:
    """One DiagnosticStatus with the values as text (floats to 6 significant digits)."""
    return DiagnosticStatus(
        level=level, name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=k, value=(f'{v:.6g}' if isinstance(v, float) else str(v))) for k, v in values.items()])


def diagnostic_array(*statuses: DiagnosticStatus) -> DiagnosticArray:
    """A DiagnosticArray holding ``statuses`` (its field is ``status``: rosidl ignores a misspelt keyword)."""
    msg = DiagnosticArray(status=list(statuses))
    if len(msg.status) != len(statuses):
        raise AssertionError('DiagnosticArray lost its statuses')
    return msg


class Diagnostics:
    """Publishes one DiagnosticStatus per second on /diagnostics for a node.

    Call :meth:`publish` from the node's 1 Hz timer with the level and key values.
    """

    def __init__(self, node: Node, hardware_id: str = 'simulation') -> None:
        self.node = node
        self.hardware_id = hardware_id
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC.name, qos(DIAGNOSTICS_TOPIC))

    def publish(self, level: bytes, message: str, values: dict[str, Any]) -> None:
        """Publish one status (level: DiagnosticStatus.OK / WARN / ERROR)."""
        msg = diagnostic_array(diagnostic_status(self.node.get_fully_qualified_name(), self.hardware_id, level,
                                                 message, values))
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)


class RateMeter:
    """Counts events in wall time: achieved rate and deadline misses since the last report."""

    def __init__(self, period_s: float, miss_factor: float = 1.5) -> None:
        self.period_s = period_s
        self.limit_s = miss_factor * period_s
        self.last: float | None = None
        self.count = 0
        self.misses = 0
        self.total_misses = 0
        self.window_start = time.perf_counter()

    def tick(self) -> float:
        """Record one event; returns the wall time since the previous one (NaN for the first)."""
        now = time.perf_counter()
        gap = math.nan if self.last is None else now - self.last
        if gap > self.limit_s:
            self.misses += 1
            self.total_misses += 1
        self.last = now
        self.count += 1
        return gap

    def report(self) -> tuple[float, int]:
        """(rate in Hz, misses) since the previous report; starts a new window."""
        now = time.perf_counter()
        rate = self.count / max(now - self.window_start, 1e-9)
        misses = self.misses
        self.count, self.misses, self.window_start = 0, 0, now
        return rate, misses


# -- spinning --------------------------------------------------------------------------------------

class NodeFailure:
    """Shared record of callback failures; ends the spin loop when set."""

    def __init__(self) -> None:
        self.failed = False
        self.future: Future | None = None

    def fail(self, node: Node, where: str, exc: BaseException) -> None:
        node.get_logger().error(f'{where} failed: {exc!r}\n{traceback.format_exc()}')
        self.failed = True
        if self.future is not None and not self.future.done():
            self.future.set_result(False)


FAILURE = NodeFailure()
"""One per process: any guarded callback that raises ends the process's spin with a failure."""


def guarded(node: Node, fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a callback: an exception is logged and ends the spin loop (never reaches the executor)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except KeyboardInterrupt:
            return None          # a stop request: spin() sees STOP within 0.2 s
        except Exception as exc:  # noqa: BLE001 - a node must not die inside the executor
            if STOP['requested'] or not node.context.ok():
                return None      # the context went down under this callback (shutdown): not a failure
            FAILURE.fail(node, getattr(fn, '__qualname__', repr(fn)), exc)
            return None

    return wrapper


def make_executor(kind: str) -> Executor:
    """'events' (rclpy.experimental.EventsExecutor) or 'single' (SingleThreadedExecutor)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == 'single':
        return SingleThreadedExecutor()
    raise ValueError(f'executor = {kind!r} is unknown; allowed: {", ".join(EXECUTORS)}')


def spin(nodes: Iterable[Node], executor_kind: str = 'events', done: Future | None = None) -> bool:
    """Spin ``nodes`` on one executor until shutdown (SIGINT/SIGTERM), a failure, or ``done``.

    Returns:
        True on a clean end, False if a callback failed.
    """
    executor = make_executor(executor_kind)
    nodes = list(nodes)
    for node in nodes:
        executor.add_node(node)
    future = done if done is not None else Future()
    FAILURE.future = future
    try:
        while rclpy.ok() and not future.done() and not FAILURE.failed and not STOP['requested']:
            executor.spin_until_future_complete(future, timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass                     # SIGINT/SIGTERM: rclpy has shut the context down; a clean end
    except Exception as exc:  # noqa: BLE001
        if nodes and not STOP['requested'] and rclpy.ok():
            FAILURE.fail(nodes[0], 'executor', exc)
    finally:
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception:  # noqa: BLE001 - the context may already be shut down
                pass
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
    return not FAILURE.failed


STOP = {'requested': False}
"""Set by SIGINT/SIGTERM: from then on an exception out of the executor is part of shutting down."""


def _stop_requested(signum: int, frame: Any) -> None:
    STOP['requested'] = True
    # Complete the future the executor spins on: a busy executor (a composed lockstep graph
    # never idles) returns only when its future is done, not on its timeout.
    future = FAILURE.future
    if future is not None and not future.done():
        future.set_result(None)


def handle_sigterm() -> None:
    """Make SIGINT and SIGTERM end the process cleanly.

    rclpy's own handlers shut the context down under the running executor, and the
    EventsExecutor of rclpy 7.1.6 then keeps spinning inside C++ forever (measured: a
    node at 38 % CPU after SIGTERM). Raising KeyboardInterrupt from a handler instead
    was seen to wedge it too, once in about 50 runs, when the interrupt landed inside
    the executor's C++ -> Python call (the node then needed SIGKILL). So the handlers
    only set a flag and complete the future :func:`spin` waits on: a busy executor (a
    composed lockstep graph never idles) returns on that, not on its 0.2 s timeout.
    Every spin loop stops when it sees the flag; then the nodes are destroyed and the
    context is shut down in order.
    :func:`spin` treats any error after a stop request as clean.
    """
    import signal

    signal.signal(signal.SIGTERM, _stop_requested)
    signal.signal(signal.SIGINT, _stop_requested)


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
              executor_kind: str | None = None) -> int:
    """``main()`` body: init, build the nodes, spin, destroy, shut down; returns the exit status.

    The executor is ``executor_kind``, else ``$EAR_FORCE_EXECUTOR``, else ``events``.
    """
    import os

    executor_kind = executor_kind or os.environ.get('EAR_FORCE_EXECUTOR', 'events')
    rclpy.init(args=args)
    handle_sigterm()
    nodes: list[Node] = []
    ok = False
    try:
        nodes = [f() for f in factories]
        ok = spin(nodes, executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        ok = not FAILURE.failed
    except (ParamError, ValueError) as exc:
        print(f'error: {exc}', flush=True)
        ok = False
    finally:
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0 if ok else 1
