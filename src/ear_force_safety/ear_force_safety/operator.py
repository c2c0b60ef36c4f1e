"""The operator's authority over the graph: token-gated parameters on the nodes, and the console that presents them.

Who may do what (docs/safety.md, "Who may reset and enable"):

* anyone on the domain may make the stage safer: ``safety/estop``, disabling the
  controller (``force_controller/enable`` false, ``enabled: false``);
* only the operator may take it back to driving: clearing a latched trip
  (``safety_supervisor`` parameter ``reset_token``), enabling the controller
  (``force_controller``: ``enable_token`` together with ``enabled: true`` in one
  atomic set) and, on the hardware, re-arming the driver's guard after the
  supervisor's reset (``usm_driver`` parameter ``rearm_token``, the second step).

The operator is whoever can read the token file (:mod:`ear_force_safety.token`):
the lab user who started the graph. The plain ``safety/reset`` Trigger and
``force_controller/enable`` SetBool(true) are refused with a line saying how to
do it instead.

Node side: :class:`TokenParameter` declares the parameter and installs a
pre-set callback that replaces any presented value by a verdict
(``<accepted>`` or ``<refused>``) before rclpy stores it or publishes it on
/parameter_events, so the token never stays readable on the node. A node has
one pre-set callback for all its token parameters (rclpy concatenates the lists
of several). Client side: :func:`present` (used by the launcher and the
experiment session) and the console::

    python -m ear_force_safety.operator reset      # clear a latched trip (refused while its cause persists)
    python -m ear_force_safety.operator enable     # enable the controller (refused while tripped)
    python -m ear_force_safety.operator rearm      # hardware: the driver's second step after a reset
    python -m ear_force_safety.operator estop | disable | status
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from ear_force_common import interfaces as itf

from .token import TokenError, ensure_token, read_token, token_path, verify_and_rotate

ACCEPTED, REFUSED = '<accepted>', '<refused>'
CONSOLE = 'python -m ear_force_safety.operator'


class TokenParameter:
    """String parameters of ``node`` that carry the operator token, checked and never stored.

    Args:
        node: the node that serves them.
        names: parameter name -> description (what presenting the token there does).

    After a set, :meth:`verdict` tells an on-set callback what was presented in
    this set: ``None`` (the parameter was not in it), True (the current token,
    now rotated) or False (anything else).
    """

    def __init__(self, node: Node, names: dict[str, str]) -> None:
        self.node = node
        self.names = dict(names)
        try:
            self.path = ensure_token()
        except TokenError as exc:
            self.path = token_path()
            node.get_logger().error(f'{exc}: operator actions ({", ".join(self.names)}) will be refused')
        for name, what in self.names.items():
            node.declare_parameter(name, '', ParameterDescriptor(
                description=f'{what}: set to the operator token ({CONSOLE}; the token file is '
                            f'${{EAR_FORCE_OPERATOR_TOKEN}} or ~/.ros/ear_force/operator_token); reads back as '
                            f'{ACCEPTED} or {REFUSED}, never as the token'))
        node.add_pre_set_parameters_callback(self._redact)

    def _redact(self, params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            if p.name in self.names and p.value not in ('', ACCEPTED, REFUSED):
                ok = isinstance(p.value, str) and verify_and_rotate(p.value, self.path)
                p = Parameter(p.name, value=ACCEPTED if ok else REFUSED)
                if not ok:
                    self.node.get_logger().warning(f'{p.name}: wrong or used operator token refused')
            elif p.name in self.names:
                p = Parameter(p.name, value=REFUSED)       # a verdict string presented as a token
            out.append(p)
        return out

    @staticmethod
    def verdict(params: Sequence[Parameter], name: str) -> bool | None:
        """What ``params`` (after the pre-set callback) presented on ``name``: None (nothing, or the empty default
        at declaration), True (the current token) or False (anything else)."""
        for p in params:
            if p.name == name and p.value != '':          # '' is the declared default: nothing presented
                return p.value == ACCEPTED
        return None

    @staticmethod
    def refused(name: str, action: str) -> SetParametersResult:
        """The result for a wrong token."""
        return SetParametersResult(successful=False, reason=f'{name}: wrong or used operator token; {action} with '
                                                             f'`{CONSOLE} {action}` as the lab user')


# -- client side -----------------------------------------------------------------------------------

def present(executor: Any, node: Node, target: str, token_param: str, extra: dict[str, Any] | None = None,
            timeout_s: float = 10.0) -> tuple[bool, str]:
    """Set ``token_param`` (with the current token) and ``extra`` atomically on ``target``.

    Spins ``executor`` (which must hold ``node``) until the answer. Returns (success, reason).
    """
    from rclpy.parameter_client import AsyncParameterClient

    try:
        token = read_token()
    except TokenError as exc:
        return False, str(exc)
    key = (id(node), target)
    client = _CLIENTS.get(key)
    if client is None:                  # one client per node and target (rclpy 7 cannot destroy one)
        client = _CLIENTS[key] = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        return False, f'{target} has no parameter services'
    params = [Parameter(token_param, value=token)] + [Parameter(k, value=v) for k, v in (extra or {}).items()]
    future = client.set_parameters_atomically(params)
    deadline = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < deadline:
        executor.spin_until_future_complete(future, timeout_sec=0.05)
    if not future.done():
        return False, f'{target}: no answer within {timeout_s:g} s'
    result = future.result().result
    # rclpy keeps the reason of a refusal only; the node's log and status say what an accepted one did.
    return bool(result.successful), result.reason if not result.successful else f'{target}: {token_param} accepted'


_CLIENTS: dict[tuple[int, str], Any] = {}


def reset(executor: Any, node: Node) -> tuple[bool, str]:
    """Clear the supervisor's latched trip (refused while its cause persists)."""
    return present(executor, node, itf.SUPERVISOR_NODE, 'reset_token')


def enable(executor: Any, node: Node) -> tuple[bool, str]:
    """Enable the controller (refused while a trip is latched)."""
    return present(executor, node, itf.COMMANDER_NODE, 'enable_token', {'enabled': True})


def rearm(executor: Any, node: Node, driver: str = 'usm_driver') -> tuple[bool, str]:
    """Hardware: re-arm the driver's guard after the supervisor's reset (the second step)."""
    return present(executor, node, driver, 'rearm_token')


def main(argv: list[str] | None = None) -> int:
    """The operator console: ``python -m ear_force_safety.operator reset|enable|rearm|disable|estop|status``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ap = argparse.ArgumentParser(prog=CONSOLE, description=__doc__.split('\n\n')[0])
    ap.add_argument('action', choices=('reset', 'enable', 'rearm', 'disable', 'estop', 'status'))
    ap.add_argument('--driver', default='usm_driver', help='the driver node to re-arm (rearm)')
    ap.add_argument('--timeout', type=float, default=10.0, help='seconds to wait for an answer')
    args = ap.parse_args(argv)
    from ear_force_ros.wiring import use_discovery_profile

    use_discovery_profile()
    rclpy.init()
    node = rclpy.create_node('operator_console')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        ok, why = _act(args, node, executor)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    print(('ok: ' if ok else 'refused: ') + why)
    return 0 if ok else 1


def _act(args: argparse.Namespace, node: Node, executor: Any) -> tuple[bool, str]:
    """One console action; (success, what the graph answered)."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_srvs.srv import SetBool, Trigger

    from ear_force_ros.wiring import qos

    if args.action == 'reset':
        return reset(executor, node)
    if args.action == 'enable':
        return enable(executor, node)
    if args.action == 'rearm':
        return rearm(executor, node, args.driver)
    if args.action == 'status':
        got: list[Any] = []
        node.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name, got.append,
                                 qos(itf.SAFETY_STATUS, reader=True))
        deadline = time.monotonic() + args.timeout
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if not got:
            return False, f'no {itf.SAFETY_STATUS.name} within {args.timeout:g} s (is the supervisor running?)'
        return got[-1].level == DiagnosticStatus.OK, got[-1].message
    name, srv, request = ((itf.SRV_SAFETY_ESTOP, Trigger, Trigger.Request()) if args.action == 'estop'
                          else (itf.SRV_ENABLE, SetBool, SetBool.Request(data=False)))
    client = node.create_client(srv, name)
    if not client.wait_for_service(timeout_sec=args.timeout):
        return False, f'{name}: no such service (is the graph running?)'
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=args.timeout)
    if not future.done():
        return False, f'{name}: no answer within {args.timeout:g} s'
    return bool(future.result().success), future.result().message


if __name__ == '__main__':
    sys.exit(main())
