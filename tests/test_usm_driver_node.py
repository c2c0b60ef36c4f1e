"""The usm_driver lifecycle node over DDS against the fake C-867 (TCP), in one process.

configure -> JointState in SI; activate -> commands reach the fake as SMO; a
stale command -> 0 V; deactivate -> 0 V; e-stop -> #24 at the fake; the
controller dies -> ErrorProcessing -> Unconfigured, said in the diagnostics.
Commands come from a stand-in named like the controller, stamped with the
force sample they answer; safety/tripped and safety/status from a stand-in
named like the supervisor; a trip clears only with the supervisor's cleared
state, the controller disabled and the operator's re-arm (issue 13).
Lifecycle transitions go through the node's own change_state service, as
``ros2 lifecycle set`` would.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from graph_util import WAIT_S, WALL_CLOCK

from ear_force_fakes.fake_c867 import FakeC867, TcpTransport
from usm_driver import units

pytestmark = pytest.mark.ros



def _wait(cond: Callable[[], bool], timeout_s: float, what: str | Callable[[], str]) -> float:
    """Wait for ``cond``; ``what`` names it in the failure (a callable: evaluated then, to say the state)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what() if callable(what) else what}')
        time.sleep(0.005)
    return time.monotonic() - t0


@WALL_CLOCK
def test_usm_driver_lifecycle_node(monkeypatch: pytest.MonkeyPatch) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from graph_util import clean_stale_fastdds_shm, ros_env
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.time import Time
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from usm_driver.node import UsmDriverNode

    clean_stale_fastdds_shm()
    env = ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    fake = FakeC867()
    transport = TcpTransport(fake).start()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    driver = None
    try:
        overrides = [Parameter('backend', value='gcs'), Parameter('autostart', value=False),
                     Parameter('gcs.interface', value='tcp'), Parameter('gcs.tcp_port', value=transport.port),
                     Parameter('gcs.timeout_ms', value=2000), Parameter('gcs.poll_rate_hz', value=200.0),
                     Parameter('safety.command_timeout_s', value=0.05)]
        driver = UsmDriverNode(context=ctx, parameter_overrides=overrides)
        node = rclpy.create_node('usm_driver_test', context=ctx)
        executor.add_node(driver)
        executor.add_node(node)
        samples: list[JointState] = []
        diags: list[Any] = []
        node.create_subscription(JointState, itf.JOINT_STATES.name, samples.append, qos(itf.JOINT_STATES))
        node.create_subscription(DiagnosticArray, itf.DIAGNOSTICS_TOPIC.name,
                                 lambda m: diags.extend(s for s in m.status if 'usm_driver' in s.name),
                                 qos(itf.DIAGNOSTICS_TOPIC))
        # The one commander (the controller's node name) and the supervisor (its node name): stand-ins.
        controller = rclpy.create_node(itf.COMMANDER_NODE, context=ctx)
        supervisor = rclpy.create_node(itf.SUPERVISOR_NODE, context=ctx)
        executor.add_node(controller)
        executor.add_node(supervisor)
        pub = controller.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND))
        enabled_pub = controller.create_publisher(Bool, itf.CONTROLLER_ENABLED.name, qos(itf.CONTROLLER_ENABLED))
        tripped_pub = supervisor.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        status_pub = supervisor.create_publisher(DiagnosticStatus, itf.SAFETY_STATUS.name, qos(itf.SAFETY_STATUS))
        wrench_pub = node.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH))
        change = node.create_client(ChangeState, '/usm_driver/change_state')
        get_state = node.create_client(GetState, '/usm_driver/get_state')
        estop = node.create_client(Trigger, itf.SRV_DRIVER_ESTOP)
        ok_status = DiagnosticStatus(level=DiagnosticStatus.OK, name='safety', values=[KeyValue(key='reason')])
        tripped_pub.publish(Bool(data=False))                # the supervisor's latched start state
        status_pub.publish(ok_status)
        enabled_pub.publish(Bool(data=True))
        spinner.start()

        def call(client: Any, request: Any, what: str) -> Any:
            _wait(client.service_is_ready, WAIT_S, f'the {what} service')
            future = client.call_async(request)
            _wait(future.done, WAIT_S, f'the {what} response')
            return future.result()

        def transition(label: str) -> bool:
            return call(change, ChangeState.Request(transition=Transition(label=label)), label).success

        def state() -> str:
            return call(get_state, GetState.Request(), 'get_state').current_state.label

        assert state() == 'unconfigured' and not samples
        assert transition('configure')
        assert state() == 'inactive'
        _wait(lambda: len(samples) > 20, WAIT_S, 'joint states after configure')
        js = samples[-1]
        assert list(js.name) == [itf.STAGE_JOINT] and js.position[0] == pytest.approx(0.0, abs=1e-9)
        with fake.lock:
            fake.stage.x_mm = 0.25                           # the stage is moved by hand: 0.25 mm = 0.00025 m
        # Samples read before the move may still be queued (seen: 5 more samples, all still at 0 m): wait for it.
        _wait(lambda: samples[-1].position[0] == pytest.approx(0.00025, abs=1e-9), WAIT_S, 'the moved stage, in m')
        assert fake.smo == 0 and fake.servo is False        # nothing moves while inactive
        stamps = [s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in samples[-20:]]
        assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))

        smo = f'SMO 1 {units.smo_from_volts(0.05)}'
        force = WrenchStamped()

        def publish_command(msg: JointState) -> None:
            """A force sample (0 N), then the command that answers it, stamped with it."""
            force.header.stamp = msg.header.stamp = driver.get_clock().now().to_msg()
            wrench_pub.publish(force)
            pub.publish(msg)

        def command_for(volts: float, seconds: float) -> list[str]:
            """Publish a command every 2 ms for a while; returns what the fake received meanwhile."""
            i = len(fake.log)
            msg = JointState(name=[itf.COMMAND_CHANNEL], position=[volts])
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                publish_command(msg)
                time.sleep(0.002)
            return fake.log[i:]

        def decided() -> int:
            """How many commands the driver's gate has decided on (applied or refused)."""
            return driver.gate.applied + sum(driver.gate.rejected.values())

        def command_until(volts: float, text: str, timeout_s: float = WAIT_S) -> None:
            """Publish a command, each once the gate has decided on the last (at most every 2 ms), until the fake
            has received ``text``. Paced by the driver: its executor shares this process, and on a saturated
            machine a backlog of commands behind it would be older than sample_age_limit_s, all refused 'late'
            (CI, 2026-12-23: 'SMO 1 164' did not reach the fake within 10 s)."""
            i = len(fake.log)
            msg = JointState(name=[itf.COMMAND_CHANNEL], position=[volts])
            end = time.monotonic() + timeout_s
            while text not in fake.log[i:]:
                assert time.monotonic() < end, (f'{text!r} did not reach the fake within {timeout_s} s '
                                                f'(gate: {driver.gate.rejected}, applied {driver.gate.applied})')
                n = decided()
                publish_command(msg)
                answer = time.monotonic() + 0.5
                while decided() == n and time.monotonic() < answer:
                    time.sleep(0.001)
                time.sleep(0.002)

        def arm_state(what: str) -> Callable[[], str]:
            """``what``, and what the driver's arm state holds (for a wait's failure)."""
            return lambda: (f'{what}: {driver.arm.describe()}; tripped {driver.arm.tripped}, status_ok '
                            f'{driver.arm.status_ok}, enabled {driver.arm.controller_enabled}; publishers '
                            f'{ {t: w.state for t, w in driver.arm.watch.items()} }; {driver.arm.values()}')

        def rearm() -> None:
            """The supervisor's cleared state, the controller disabled, then the operator's re-arm."""
            tripped_pub.publish(Bool(data=False))
            status_pub.publish(ok_status)
            enabled_pub.publish(Bool(data=False))
            _wait(lambda: driver.arm.state == 'operator', WAIT_S,
                  arm_state('the re-arm conditions (then the operator)'))
            assert driver.driver.guard.tripped is not None      # still held: the operator re-arms on the hardware
            ok, why = driver.operator_rearm()
            assert ok, why
            enabled_pub.publish(Bool(data=True))

        assert smo not in command_for(0.05, 0.1)            # inactive: commands are ignored
        assert transition('activate') and state() == 'active'
        _wait(lambda: pub.get_subscription_count() > 0, WAIT_S, 'the command reader')
        _wait(lambda: driver.arm.armed, WAIT_S, arm_state("the supervisor's cleared state"))
        command_until(0.05, smo)                            # the command reaches the fake as SMO
        dt = _wait(lambda: fake.smo == 0, 1.0, 'SMO 0 after the commands stop')   # stale -> 0 V
        # A graph that runs behind: force and command stamped 100 ms ago, more than sample_age_limit_s (50 ms, from
        # config/safety.yaml) before now. Refused as 'late' at the driver, never an SMO. (The gate's bound against the
        # newest force sample is widened for this, or the 'stale' check would refuse them first.)
        assert driver.gate.max_late_ns == int(driver.safety['sample_age_limit_s'] * 1e9) == 50_000_000
        driver.gate.max_age_ns, late0 = 10**9, driver.gate.rejected['late']
        i = len(fake.log)
        old = JointState(name=[itf.COMMAND_CHANNEL], position=[0.05])
        end = time.monotonic() + 10.0
        while driver.gate.rejected['late'] < late0 + 50:
            assert time.monotonic() < end, f'late commands not refused as such: {driver.gate.rejected}'
            force.header.stamp = old.header.stamp = Time(nanoseconds=time.time_ns() - 100_000_000).to_msg()
            wrench_pub.publish(force)
            pub.publish(old)
            time.sleep(0.002)
        assert smo not in fake.log[i:] and fake.smo == 0
        driver.gate.max_age_ns = int(driver.get_parameter('command_max_age_s').value * 1e9)
        command_until(0.05, smo)
        assert transition('deactivate') and state() == 'inactive'
        assert fake.smo == 0 and fake.servo is False
        n = len(samples)
        _wait(lambda: len(samples) > n + 10, WAIT_S, 'samples while inactive')
        assert transition('activate')
        command_until(0.05, smo)
        # safety/tripped (latched, as the supervisor publishes it): 0 V while true; a retracting
        # reason on safety/status: the guard's retract (negative SMO); false, status OK, the controller
        # disabled and the operator's re-arm: commands pass again.
        tripped_pub.publish(Bool(data=True))
        _wait(lambda: driver.driver.guard.tripped is not None, WAIT_S, 'the trip from safety/tripped')
        assert smo not in command_for(0.05, 0.1)[5:]
        status_pub.publish(DiagnosticStatus(level=DiagnosticStatus.ERROR, name='safety_supervisor',
                                            values=[KeyValue(key='reason', value='force_limit')]))
        retract = f'SMO 1 {units.smo_from_volts(-driver.safety["retract_voltage_v"])}'
        command_until(0.05, retract)
        tripped_pub.publish(Bool(data=False))               # false alone re-arms nothing
        ok, why = driver.operator_rearm()
        assert not ok and 'safety/status is not OK' in why and 'the controller is not disabled' in why, why
        assert smo not in command_for(0.05, 0.1)[5:]
        rearm()
        command_until(0.05, smo)
        # force/wrench over the force limit: the driver's own guard trips and retracts at once.
        wrench = WrenchStamped()
        wrench.wrench.force.z = 0.4
        wrench.header.stamp = driver.get_clock().now().to_msg()
        wrench_pub.publish(wrench)
        _wait(lambda: driver.driver.guard.tripped is not None, WAIT_S, 'the force-limit trip from force/wrench')
        assert driver.driver.guard.tripped.reason == 'force_limit'
        command_until(0.05, retract)
        tripped_pub.publish(Bool(data=True))                # the supervisor trips too, then is reset
        _wait(lambda: driver.arm.tripped is True, WAIT_S, "the supervisor's trip")
        rearm()
        command_until(0.05, smo)
        # The supervisor disappears: a trip (0 V); it comes back: released only by the re-arm.
        supervisor.destroy_publisher(tripped_pub)
        _wait(lambda: driver.supervisor_lost == 1 and driver.driver.guard.tripped is not None, WAIT_S,
              'a trip when the safety/tripped publisher went away')
        assert driver.driver.guard.tripped.reason == 'supervisor_lost'
        assert smo not in command_for(0.05, 0.1)[5:]
        tripped_pub = supervisor.create_publisher(Bool, itf.SAFETY_TRIPPED.name, qos(itf.SAFETY_TRIPPED))
        rearm()
        command_until(0.05, smo)
        # A second publisher on stage/command (the same commands, from another node): a trip, 0 V; after it
        # left, the re-arm as above. A command on another channel is never applied.
        intruder = node.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND))
        _wait(lambda: driver.driver.guard.tripped is not None, WAIT_S, 'the foreign-commander trip')
        assert driver.driver.guard.tripped.reason == 'foreign_commander'
        assert smo not in command_for(0.05, 0.1)[5:]
        node.destroy_publisher(intruder)
        _wait(lambda: driver.gate.watch.state == 'ok', WAIT_S, 'the intruder gone')
        rearm()
        command_until(0.05, smo)
        n = driver.gate.rejected['channel']
        wrong = JointState(name=['not_voltage'], position=[0.05])
        for _ in range(20):
            publish_command(wrong)
        _wait(lambda: driver.gate.rejected['channel'] >= n + 20, WAIT_S, 'the wrong channel refused')
        # The supervisor's e-stop (its safety/estop latches 'estop' on safety/status): #24 at the controller.
        status_pub.publish(DiagnosticStatus(level=DiagnosticStatus.ERROR, name='safety', message='tripped: estop',
                                            values=[KeyValue(key='reason', value='estop')]))
        _wait(lambda: fake.counts.get('#24') == 1 and driver.driver.estopped, WAIT_S, '#24 on the supervisor\'s e-stop')
        response = call(estop, Trigger.Request(), 'e-stop')   # usm_driver/estop: #24 again, at once
        assert response.success
        _wait(lambda: fake.counts.get('#24') == 2, WAIT_S, '#24 on usm_driver/estop')
        assert smo not in command_for(0.05, 0.6)             # after an e-stop: no command passes
        assert fake.smo == 0
        _wait(lambda: any(d.level == b'\x02' and 'tripped' in d.message for d in diags), WAIT_S,
              'the e-stop in the diagnostics')
        gcs_rates = [float({kv.key: kv.value for kv in d.values}.get('rate_hz', 0)) for d in diags]
        # The controller dies: ErrorProcessing, then Unconfigured, said in the diagnostics.
        t0 = time.monotonic()
        transport.close()
        fault_s = _wait(lambda: state() == 'unconfigured', WAIT_S, 'unconfigured after the link died')
        _wait(lambda: any(d.level == b'\x02' and d.message.startswith('fault:') for d in diags), WAIT_S,
              'the fault in the diagnostics')
        print(f'\nusm_driver node: stale command -> SMO 0 after {dt * 1e3:.0f} ms; controller lost -> unconfigured '
              f'after {fault_s * 1e3:.0f} ms (link closed: EOF); gcs rates reported {max(gcs_rates):.0f} Hz')
        assert time.monotonic() - t0 < 5.0
        assert not transition('activate')                    # no controller, no activation
    finally:
        stop.set()
        if spinner.is_alive():
            spinner.join(timeout=5.0)
        if driver is not None:
            driver.close()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
        transport.close()


def test_usm_driver_process_against_the_standalone_fake() -> None:
    """The two commands of a hardware profile against the fake: both as processes, as the launcher would run them.

    ``python -m ear_force_fakes.fake_c867 --tcp 0`` and ``python -m usm_driver.node`` with autostart and
    a 1 kHz poll over TCP: JointState flows; SIGINT stops the node cleanly (exit 0), and the fake
    saw its stop (#24, servo off).
    """
    import signal
    import subprocess
    import sys

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from graph_util import ROOT, ros_env
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos

    env = ros_env()
    fake = subprocess.Popen([sys.executable, '-m', 'ear_force_fakes.fake_c867', '--tcp', '0'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    node = None
    ctx = Context()
    try:
        line = fake.stdout.readline()
        port = int(line.split('127.0.0.1:')[1].split(',')[0])
        node = subprocess.Popen(
            [sys.executable, '-m', 'usm_driver.node', '--ros-args', '--params-file', 'config/usm_driver.yaml',
             '-p', 'gcs.interface:=tcp', '-p', f'gcs.tcp_port:={port}', '-p', 'gcs.poll_rate_hz:=1000.0',
             '-p', 'gcs.timeout_ms:=2000'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
            cwd=ROOT)
        rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
        listener = rclpy.create_node('usm_driver_listener', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(listener)
        stamps: list[float] = []
        listener.create_subscription(JointState, itf.JOINT_STATES.name, lambda m: stamps.append(time.monotonic()),
                                     qos(itf.JOINT_STATES))
        reported: list[float] = []
        listener.create_subscription(
            DiagnosticArray, itf.DIAGNOSTICS_TOPIC.name,
            lambda m: reported.extend(float(kv.value) for st in m.status for kv in st.values if kv.key == 'rate_hz'),
            qos(itf.DIAGNOSTICS_TOPIC))
        deadline = time.monotonic() + 30.0
        while len(stamps) < 200:
            assert time.monotonic() < deadline and node.poll() is None, 'no joint states from the driver process'
            executor.spin_once(timeout_sec=0.05)
        n0, t0 = len(stamps), time.monotonic()
        while time.monotonic() - t0 < 1.0:
            executor.spin_once(timeout_sec=0.05)
        rate = (len(stamps) - n0) / (time.monotonic() - t0)
        while not reported and time.monotonic() - t0 < 5.0:
            executor.spin_once(timeout_sec=0.05)
        print(f'\nusm_driver process, gcs over TCP to the standalone fake, poll_rate_hz 1000: {rate:.0f} Hz received, '
              f'driver reports {reported[-1] if reported else float("nan"):.0f} Hz')
        assert 50.0 < rate < 1100.0 and reported and 0.0 < reported[-1] < 1100.0
        node.send_signal(signal.SIGINT)
        out, _ = node.communicate(timeout=20)
        assert node.returncode == 0, out
        assert 'active: accepting commands' in out
    finally:
        for proc in (node, fake):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        _, err = fake.communicate(timeout=10)
        if node is not None and node.poll() is None:
            node.kill()
        rclpy.try_shutdown(context=ctx)
    assert "'#24': 1" in err and fake.returncode == 0, err


@contextlib.contextmanager
def _autostarted_driver(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Any, Any, Any]]:
    """A UsmDriverNode with autostart on the fake C-867 (GCS over TCP) in a private context, not spun yet:
    (context, executor, driver); everything closed at the end."""
    import rclpy
    from graph_util import clean_stale_fastdds_shm, ros_env
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from usm_driver.node import UsmDriverNode

    clean_stale_fastdds_shm()
    env = ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    transport = TcpTransport(FakeC867()).start()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    driver = None
    try:
        driver = UsmDriverNode(context=ctx, parameter_overrides=[
            Parameter('backend', value='gcs'), Parameter('autostart', value=True),
            Parameter('gcs.interface', value='tcp'), Parameter('gcs.tcp_port', value=transport.port),
            Parameter('gcs.timeout_ms', value=2000), Parameter('gcs.poll_rate_hz', value=200.0)])
        yield ctx, executor, driver
    finally:
        if driver is not None:
            driver.close()
            driver.destroy_node()
        executor.shutdown()
        transport.close()
        rclpy.try_shutdown(context=ctx)


def test_usm_driver_autostart_activates_and_publishes_only_once_an_executor_runs_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Composed (ear_force_bringup.compose), the executor spins only once every node of the process is built. The
    driver configures in its constructor (its loop reads the encoder from then on) but activates (arms the
    watchdogs) and publishes only at its first executor callback (ear_force_ros.wiring.Spinning): no sample read
    before then reaches the process's own readers, and no watchdog runs while the rest is still being built."""
    import rclpy
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos

    with _autostarted_driver(monkeypatch) as (ctx, executor, driver):
        node = rclpy.create_node('usm_driver_spin_test', context=ctx)
        stamps: list[int] = []
        node.create_subscription(JointState, itf.JOINT_STATES.name,
                                 lambda m: stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                                 qos(itf.JOINT_STATES))
        _wait(lambda: driver.dropped_before_spin >= 20, WAIT_S, 'samples read before the spin')
        assert driver._state_machine.current_state[1] == 'inactive'       # configured, not armed
        t_spin = driver.get_clock().now().nanoseconds
        executor.add_node(driver)
        executor.add_node(node)
        end = time.monotonic() + WAIT_S
        while len(stamps) < 20 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        assert len(stamps) >= 20, (len(stamps), driver.fault)
        assert driver._state_machine.current_state[1] == 'active', driver.fault
        assert t_spin <= driver.publish_from_ns <= min(stamps), (t_spin, driver.publish_from_ns, min(stamps))


def test_usm_driver_autostart_that_cannot_activate_ends_the_process_with_one_line(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Activated at its first executor callback, a refused activation (here the board's enable fails) cannot raise in
    the constructor any more: it ends the spin as a failure with one ``error: ...`` line, as a failed configure does."""
    from ear_force_ros.wiring import FAILURE

    def refuse() -> None:
        raise RuntimeError('servo refused (test)')

    try:
        with _autostarted_driver(monkeypatch) as (_, executor, driver):
            monkeypatch.setattr(driver.driver.backend, 'enable', refuse)
            executor.add_node(driver)
            end = time.monotonic() + WAIT_S
            while not FAILURE.failed and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
            assert FAILURE.failed
            out = capsys.readouterr().out
            assert 'error: usm_driver: autostart: activate failed: servo refused (test)' in out, out
            assert 'Traceback' not in out
            assert driver._state_machine.current_state[1] != 'active'
    finally:
        FAILURE.failed, FAILURE.future = False, None


def test_usm_driver_has_no_safety_limits_without_its_file(monkeypatch: pytest.MonkeyPatch) -> None:
    """No config/safety.yaml found: an error, not the schema's defaults (issue 11: they were taken silently)."""
    import usm_driver.node as node
    from ear_force_common.params import ParamError
    from ear_force_safety import core

    def missing(name: str) -> None:
        raise ParamError(f'config/{name} not found (looked in nowhere)')

    monkeypatch.setattr(core, 'find_config', missing)
    with pytest.raises(ParamError, match=r'usm_driver: its safety limits: config/safety.yaml not found'):
        node.safety_schema()


def test_usm_driver_stops_at_a_typo_in_the_safety_file(tmp_path: Path) -> None:
    """The node as `ros2 run` starts it, with a safety file whose force limit is not a number: exit 1, one line."""
    import subprocess
    import sys

    from graph_util import ROOT, ros_env

    cfg = tmp_path / 'config'
    cfg.mkdir()
    text = (ROOT / 'config' / 'safety.yaml').read_text()
    assert 'force_limit_n: 0.30' in text
    (cfg / 'safety.yaml').write_text(text.replace('force_limit_n: 0.30', 'force_limit_n: 0.3O'))
    exe = ROOT / 'install' / 'usm_driver' / 'lib' / 'usm_driver' / 'usm_driver'
    proc = subprocess.run([sys.executable, str(exe)], capture_output=True, text=True, timeout=60, cwd=tmp_path,
                          env=dict(ros_env(), EAR_FORCE_CONFIG_DIR=str(cfg)))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('error: ') and 'force_limit_n' in lines[0], lines
