"""The operator token (ear_force_safety.token): created private, refused when others could read it, used once."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from ear_force_safety.token import TOKEN_ENV, TokenError, ensure_token, read_token, token_path, verify_and_rotate


def test_created_private_and_found_through_the_environment(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / 'dir' / 'operator_token'
    monkeypatch.setenv(TOKEN_ENV, str(path))
    assert token_path() == path
    assert ensure_token() == path
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    token = read_token()
    assert len(token) == 32 and int(token, 16) >= 0
    assert ensure_token() == path and read_token() == token          # a second node keeps the same token


def test_default_path_is_under_the_users_ros_home(monkeypatch) -> None:
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    assert token_path() == Path.home() / '.ros' / 'ear_force' / 'operator_token'


def test_a_token_works_once_and_a_wrong_one_never(tmp_path: Path) -> None:
    path = ensure_token(tmp_path / 'operator_token')
    token = read_token(path)
    assert not verify_and_rotate('', path)
    assert not verify_and_rotate(token[:-1] + ('0' if token[-1] != '0' else '1'), path)
    assert read_token(path) == token                                  # a wrong one rotates nothing
    assert verify_and_rotate(token, path)
    fresh = read_token(path)
    assert fresh != token and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert not verify_and_rotate(token, path), 'a used token was accepted again'
    assert verify_and_rotate(fresh, path)


def test_a_file_others_can_read_is_refused_with_the_fix(tmp_path: Path) -> None:
    path = ensure_token(tmp_path / 'operator_token')
    token = read_token(path)
    os.chmod(path, 0o644)
    with pytest.raises(TokenError, match=r'readable by group or others \(mode 644\); run: chmod 600'):
        read_token(path)
    with pytest.raises(TokenError, match='readable by group or others'):
        ensure_token(path)
    assert not verify_and_rotate(token, path)                         # refused, not accepted


def test_missing_file_says_what_to_do(tmp_path: Path) -> None:
    with pytest.raises(TokenError, match=r'no operator token \(start the graph first'):
        read_token(tmp_path / 'nothing')
    assert not verify_and_rotate('abc', tmp_path / 'nothing')


@pytest.mark.ros
def test_the_controller_enables_only_with_the_token_and_never_while_tripped(tmp_path: Path, monkeypatch) -> None:
    """force_controller in-process: SetBool(true) and a wrong token are refused; the token enables once."""
    import time

    import rclpy
    from graph_util import ros_env
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import Bool
    from std_srvs.srv import SetBool

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from ear_force_safety import operator
    from force_controller.node import ForceControllerNode

    env = ros_env()
    monkeypatch.setenv(TOKEN_ENV, str(tmp_path / 'operator_token'))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)

    def wait(cond, what: str, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.01)

    try:
        ctrl = ForceControllerNode(context=ctx, parameter_overrides=[Parameter('enabled', value=False)])
        test = rclpy.create_node('foreign_operator', context=ctx)
        for n in (ctrl, test):
            executor.add_node(n)
        enabled: list[bool] = []
        test.create_subscription(Bool, itf.CONTROLLER_ENABLED.name, lambda m: enabled.append(m.data),
                                 qos(itf.CONTROLLER_ENABLED))
        tripped = test.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        client = test.create_client(SetBool, itf.SRV_ENABLE)
        params = AsyncParameterClient(test, itf.COMMANDER_NODE)
        wait(lambda: enabled == [False] and client.service_is_ready() and params.services_are_ready(),
             'the controller')

        def call(data: bool):
            future = client.call_async(SetBool.Request(data=data))
            wait(future.done, 'enable')
            return future.result()

        def set_atomically(*ps: Parameter):
            future = params.set_parameters_atomically(list(ps))
            wait(future.done, 'set_parameters_atomically')
            return future.result().result

        plain = call(True)                                  # a foreign SetBool(true): refused
        assert not plain.success and 'needs the operator token' in plain.message and not ctrl.enabled
        bare = set_atomically(Parameter('enabled', value=True))
        assert not bare.successful and 'needs the operator token' in bare.reason and not ctrl.enabled
        wrong = set_atomically(Parameter('enable_token', value='f' * 32), Parameter('enabled', value=True))
        assert not wrong.successful and 'wrong or used operator token' in wrong.reason and not ctrl.enabled
        # Tripped: even the right token does not enable (and is spent).
        tripped.publish(Bool(data=True))
        wait(lambda: ctrl.safety_tripped is True, 'safety/tripped at the controller')
        ok, why = operator.enable(executor, test)
        assert not ok and 'a safety trip is latched' in why and not ctrl.enabled
        tripped.publish(Bool(data=False))
        wait(lambda: ctrl.safety_tripped is False, 'the cleared trip')
        used = read_token()
        ok, why = operator.enable(executor, test)
        assert ok, why
        wait(lambda: enabled[-1] is True, 'enabled true on force_controller/enabled')
        assert ctrl.enabled and read_token() != used
        stored = ctrl.get_parameter('enable_token').value
        assert stored == operator.ACCEPTED and used not in stored          # the token never stays on the node
        assert call(False).success and not ctrl.enabled     # anyone may disable
        replay = set_atomically(Parameter('enable_token', value=used), Parameter('enabled', value=True))
        assert not replay.successful and 'wrong or used' in replay.reason and not ctrl.enabled   # used once only
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)
