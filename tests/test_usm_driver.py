"""usm_driver without ROS: the fake C-867 through pipython's own gateways, both backends, fault injection.

The fake controller (ear_force_fakes.fake_c867) is driven over a pty with pipython's
PISerial and over localhost TCP with PISocket. The daq backend is tested at the
nidaqmx API boundary with a fake Task / WatchdogTask (no NI driver here).
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pipython import GCSDevice, GCSError
from pipython.pidevice.interfaces.piserial import PISerial
from pipython.pidevice.interfaces.pisocket import PISocket

from ear_force_fakes.fake_c867 import FakeC867, PtyTransport, TcpTransport
from usm_driver import units
from usm_driver.daq import DaqBackend
from usm_driver.driver import Driver, DriverError
from usm_driver.gcs import (
    E_STOP,
    ControllerError,
    ControllerReportsError,
    GcsBackend,
    GcsController,
    WaitingSerial,
    WaitingSocket,
    close_device,
)

pytestmark = pytest.mark.serial     # fake devices timed on wall time: not beside another worker

TIMEOUT_MS = 1000
"""pipython answer timeout in these tests (2 shared cores under load: cycles of 0.4 s were seen)."""


def wait_for(cond: Callable[[], bool], timeout_s: float = 2.0) -> float:
    """Poll ``cond`` until true; returns the time it took (raises on timeout)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f'condition not met within {timeout_s} s')
        time.sleep(0.002)
    return time.monotonic() - t0


def release(dev: Any) -> None:
    """Close a GCSDevice around pipython's quirks (usm_driver.gcs.close_device)."""
    close_device(dev)


@pytest.fixture(params=['pty', 'tcp'])
def transport(request: pytest.FixtureRequest) -> Iterator[tuple[str, FakeC867, Any]]:
    """A running fake C-867 on a pty (115200 baud wire time) or on TCP."""
    if request.param == 'pty':
        fake = FakeC867(baud=115200)
        t = PtyTransport(fake).start()
    else:
        fake = FakeC867()
        t = TcpTransport(fake).start()
    yield request.param, fake, t
    t.close()


def gateway(kind: str, t: Any) -> Any:
    return PISerial(t.path, 115200) if kind == 'pty' else PISocket('127.0.0.1', t.port)


def controller(kind: str, t: Any, **kw: Any) -> GcsController:
    if kind == 'pty':
        return GcsController('serial', t.path, timeout_ms=TIMEOUT_MS, **kw)
    return GcsController('tcp', str(t.port), timeout_ms=TIMEOUT_MS, **kw)


# -- units ---------------------------------------------------------------------------------------

def test_units() -> None:
    assert units.smo_from_volts(10.0) == 32767
    assert units.smo_from_volts(-20.0) == -32767           # clipped
    assert units.smo_from_volts(1.0) == 3277
    assert units.volts_from_smo(units.smo_from_volts(2.5)) == pytest.approx(2.5, abs=1e-3)
    assert units.m_from_gcs(1.5, zero_mm=1.0) == pytest.approx(0.0005)
    assert units.m_from_gcs(1.5, zero_mm=1.0, sign=-1) == pytest.approx(-0.0005)
    assert units.gcs_from_m(units.m_from_gcs(3.25, 1.0, -1), 1.0, -1) == pytest.approx(3.25)
    assert units.m_from_counts(10_000, zero_counts=0) == pytest.approx(0.001)   # 0.1 um per count


# -- the fake through pipython's gateways ----------------------------------------------------------

def test_fake_c867_with_pipython(transport: tuple[str, FakeC867, Any]) -> None:
    kind, fake, t = transport
    dev = GCSDevice(gateway=gateway(kind, t))
    try:
        # What GCSDevice sends on a connected gateway (found by experiment): CSV? and its error check.
        assert fake.log[:2] == ['CSV?', 'ERR?']
        assert 'C-867' in dev.qIDN()
        assert dev.qCSV() == 2.0
        assert dev.qSAI() == ['1']
        assert dev.qTMN('1')['1'] == -9.5 and dev.qTMX('1')['1'] == 9.5
        assert dev.qVEL('1')['1'] == 10.0
        # Open loop: SMO moves the stage, in the direction of its sign.
        dev.SVO('1', False)
        assert dev.qSVO('1')['1'] is False
        dev.SMO('1', units.smo_from_volts(0.5))
        assert dev.qSMO('1')['1'] == units.smo_from_volts(0.5)
        time.sleep(0.1)
        assert dev.qPOS('1')['1'] > 0.2                        # ~10 mm/s for ~0.1 s
        # Errors as the controller gives them.
        with pytest.raises(GCSError) as err:
            dev.MOV('1', 0.0)                                  # servo off
        assert err.value.val == 5
        with pytest.raises(GCSError) as err:
            dev.SMO('1', 40000)                                # out of range
        assert err.value.val == 17
        with pytest.raises(GCSError) as err:
            dev.send('XYZ 1')                                  # unknown command
        assert err.value.val == 2
        with pytest.raises(GCSError) as err:
            dev.send('SVO 2 1')                                # invalid axis
        assert err.value.val == 15
        with pytest.raises(GCSError) as err:
            dev.send('MOV 1 abc')                              # parameter syntax
        assert err.value.val == 1
        with pytest.raises(GCSError) as err:
            dev.SPA('1', 0x12345, 1)                           # unknown parameter
        assert err.value.val == 54
        assert dev.qSPA('1', 0x3C)['1'][0x3C] == 'M-663.465'
        # An unknown query gets no answer (error 2 is set): the host times out, then reads the error.
        dev.timeout = 200
        with pytest.raises(GCSError) as err:
            dev.read('XYZ?')
        assert err.value.val == -7
        assert dev.qERR() == 2
        dev.timeout = TIMEOUT_MS
        # Closed loop: MOV to a target; open-loop values are refused; limits checked.
        dev.SVO('1', True)
        with pytest.raises(GCSError) as err:
            dev.SMO('1', 100)
        assert err.value.val == 79
        with pytest.raises(GCSError) as err:
            dev.MOV('1', 12.0)                                 # beyond TMX
        assert err.value.val == 7
        dev.MOV('1', -1.0)
        wait_for(lambda: dev.qONT('1')['1'] is True)
        assert dev.qPOS('1')['1'] == pytest.approx(-1.0, abs=1e-3)
        # #24 stops everything and sets error 10, which pipython raises unless told not to.
        dev.SVO('1', False)
        dev.SMO('1', 1000)
        with pytest.raises(GCSError) as err:
            dev.StopAll()
        assert err.value.val == 10
        assert fake.smo == 0 and fake.counts['#24'] == 1
        dev.StopAll(noraise=True)
        dev.STP(noraise=True)
        dev.HLT('1', noraise=True)
        assert fake.counts['#24'] == 2 and fake.counts['STP'] == 1 and fake.counts['HLT'] == 1
        assert dev.qERR() == 0                                 # ERR? clears
        assert 'SMO' in dev.qHLP() and '0x3C' in dev.qHPA()
    finally:
        release(dev)


def test_fake_standalone_cli() -> None:
    """``python -m ear_force_fakes.fake_c867 --tcp 0`` serves pipython until SIGTERM, then exits 0."""
    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_fakes.fake_c867', '--tcp', '0'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert 'fake C-867 ready on tcp 127.0.0.1:' in line, line
        port = int(line.split('127.0.0.1:')[1].split(',')[0])
        dev = GCSDevice(gateway=PISocket('127.0.0.1', port))
        assert 'C-867' in dev.qIDN()
        release(dev)
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "'*IDN?': 1" in err


# -- the gcs backend -------------------------------------------------------------------------------

@pytest.mark.parametrize('kind', ['pty', 'tcp'])
@pytest.mark.parametrize('errcheck', [True, False])
def test_gcs_backend_poll_rate(kind: str, errcheck: bool) -> None:
    """The rate the gcs path reaches (printed; only a sanity floor, and the wire's ceiling, asserted).

    pty: with the wire time of a 115200-baud RS-232 line emulated by the fake. tcp: no wire
    time at all (localhost; the fake answers at once): pipython's and Python's own cost.
    """
    fake = FakeC867(baud=115200 if kind == 'pty' else 0)
    with (PtyTransport(fake) if kind == 'pty' else TcpTransport(fake)).start() as t:
        d = Driver(GcsBackend(controller(kind, t, errcheck=errcheck)), {})
        d.configure()
        time.sleep(0.3)
        d.rate_report()
        time.sleep(1.0)
        rate, worst = d.rate_report()
        d.shutdown()
    line = '115200 baud (emulated wire time)' if kind == 'pty' else 'localhost TCP, no wire time'
    print(f'\ngcs backend, SMO + POS? per sample, {line}, errcheck={errcheck}: {rate:.0f} Hz, '
          f'longest cycle {worst * 1e3:.1f} ms')
    assert rate > 20.0
    if kind == 'pty':
        assert rate < 400.0          # SMO + POS? alone are > 2.6 ms of wire time: it cannot reach 1 kHz


def test_a_fake_controller_that_lost_power_drives_nothing_even_with_a_command_in_flight() -> None:
    """power_off is one step: a command waiting for the lock when the power goes is dropped (no last SMO)."""
    fake = FakeC867()
    fake.execute('SVO 1 0')
    fake.execute('SMO 1 3000')
    assert fake.smo == 3000
    started, done = threading.Event(), threading.Event()
    with fake.lock:                              # a command past the first check, waiting for the lock
        t = threading.Thread(target=lambda: (started.set(), fake.execute('SMO 1 3000'), done.set()))
        t.start()
        started.wait(5.0)
        fake.stage.advance(fake.smo, fake.servo, fake.target_mm)
        fake.smo, fake.servo, fake.silent = 0, False, True     # what power_off does under the lock
    t.join(5.0)
    assert done.is_set() and fake.smo == 0
    fake.silent = False
    fake.execute('SMO 1 2000')
    fake.power_off()
    assert fake.smo == 0 and fake.servo is False
    assert fake.execute('SMO 1 3000') == b'' and fake.smo == 0


def test_gcs_backend_refuses_other_controllers() -> None:
    fake = FakeC867()
    with TcpTransport(fake).start() as t:
        with pytest.raises(ControllerError, match='does not name'):
            controller('tcp', t, expect_idn='E-727').connect()
    with pytest.raises(ControllerError, match='cannot connect'):
        GcsController('tcp', str(t.port), timeout_ms=TIMEOUT_MS).connect()     # nobody listens any more


def test_gcs_smo_safety(transport: tuple[str, FakeC867, Any]) -> None:
    """Commands reach the fake as SMO; clamp, stale command, NaN, deactivate and e-stop all give 0 V."""
    kind, fake, t = transport
    d = Driver(GcsBackend(controller(kind, t)), {'command_timeout_s': 0.05, 'voltage_limit_v': 0.1})
    info = d.configure()
    assert info['tmn_mm'] == -9.5 and info['zero_mm'] == 0.0
    assert d.limits_m == (-0.005, 0.0009)                   # the safety limits, within the travel
    try:
        d.command(1.0)                                      # inactive: ignored
        time.sleep(0.05)
        assert d.ignored_commands == 1 and fake.smo == 0
        d.activate()
        assert fake.servo is False

        def hold(v: float, seconds: float) -> list[str]:
            """Command v every 3 ms for a while; returns the commands the fake received meanwhile."""
            i = len(fake.log)
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                d.command(v)
                time.sleep(0.003)
            return fake.log[i:]

        def smo(v: float) -> str:
            return f'SMO 1 {units.smo_from_volts(v)}'

        def hold_until(v: float, text: str, timeout_s: float = 10.0) -> None:
            """Command v every 3 ms until the fake has received ``text`` (a loaded machine is slow)."""
            i = len(fake.log)
            end = time.monotonic() + timeout_s
            while text not in fake.log[i:]:
                assert time.monotonic() < end, f'{text!r} did not reach the fake within {timeout_s} s'
                d.command(v)
                time.sleep(0.003)

        hold_until(0.05, smo(0.05))                         # the command reaches the fake as SMO
        hold_until(0.5, smo(0.1))                           # clamped to voltage_limit_v (0.1 V here)
        assert smo(0.5) not in fake.log
        assert d.guard.counters['clamped'] > 0
        with fake.lock:
            fake.stage.x_mm = 0.0                           # stay inside the soft limits
        hold(0.05, 0.05)
        stale = d.guard.counters['stale_outputs']
        dt = wait_for(lambda: fake.smo == 0)                # stale command -> 0 V
        # command_timeout_s (50 ms) plus a cycle or two; a loaded 2-core machine stretches cycles.
        assert dt < 1.0 and d.guard.counters['stale_outputs'] > stale
        d.command(math.nan)
        assert d.guard.counters['nonfinite_command'] == 1
        hold(0.05, 0.05)
        d.deactivate()
        assert fake.smo == 0 and fake.servo is False
        time.sleep(0.05)
        n = d.samples
        time.sleep(0.05)
        assert d.samples > n                                # inactive: still publishing
        assert smo(0.05) not in hold(0.05, 0.05)            # inactive: commands ignored
        d.activate()
        hold_until(0.05, smo(0.05))
        msg = d.estop()
        assert '#24' in msg and fake.counts['#24'] == 1
        wait_for(lambda: d.guard.retract_end is not None, 1.0)  # the guard's bounded retract, then 0 V
        time.sleep(0.02)
        assert fake.smo == 0
        d.reset_trip()
        assert smo(0.05) not in hold(0.05, 0.05)            # after an e-stop: no command until re-activation
        assert fake.smo == 0
    finally:
        d.shutdown()
    wait_for(lambda: fake.counts['#24'] == 2 and fake.log[-2:] == ['SVO 1 0', 'SMO 1 0'])  # #24, servo off, 0


def test_gcs_mov_mode() -> None:
    """mode mov: servo on, the voltage streamed as MOV targets; 0 V holds the position."""
    fake = FakeC867()
    with TcpTransport(fake).start() as t:
        backend = GcsBackend(controller('tcp', t), mode='mov')
        d = Driver(backend, {'command_timeout_s': 0.02})
        d.configure()
        d.activate()
        assert fake.servo is True
        end = time.monotonic() + 10.0
        while fake.target_mm < 0.05:                        # ~1 mm/s: 50 um in about 50 ms
            assert time.monotonic() < end, 'the MOV targets did not advance'
            d.command(0.05)
            time.sleep(0.003)
        stale = d.guard.counters['stale_outputs']
        wait_for(lambda: d.guard.counters['stale_outputs'] > stale + 1)   # the command went stale (20 ms)
        moved = fake.target_mm
        assert 0.05 <= moved < 0.5 and fake.counts['MOV'] > 3
        time.sleep(0.1)
        assert fake.target_mm == moved                      # 0 V: the target holds
        d.deactivate()
        assert fake.servo is False and fake.counts['HLT'] == 1
        d.shutdown()


@pytest.mark.parametrize('kind, how', [('pty', 'close'), ('tcp', 'close'), ('pty', 'silent'), ('tcp', 'silent')])
def test_fault_injection_controller_dies(kind: str, how: str) -> None:
    """The controller goes away mid-run: the driver faults, stops and says why within the stated time.

    close: the pty or the socket is closed (pty: the next read fails with EIO; tcp: the
    socket reports EOF). silent: the controller stops answering on an open link (a hung
    controller, an RS-232 cable pulled): noticed after gcs.timeout_ms.
    """
    fake = FakeC867(baud=115200 if kind == 'pty' else 0)
    t = (PtyTransport(fake) if kind == 'pty' else TcpTransport(fake)).start()
    faults: list[str] = []
    d = Driver(GcsBackend(controller(kind, t)), {}, on_fault=faults.append)
    d.configure()
    d.activate()
    time.sleep(0.1)
    if how == 'close':
        t.close()
    else:
        fake.silent = True
    dt = wait_for(lambda: d.state == 'fault', 5.0)
    print(f'\n{kind} {how}: fault detected {dt * 1e3:.0f} ms later (timeout {TIMEOUT_MS} ms): {faults[0]}')
    limit_s = 0.5 if how == 'close' else TIMEOUT_MS / 1e3 + 0.5
    assert dt < limit_s
    if how == 'silent':
        assert dt >= TIMEOUT_MS / 1e3 * 0.9 and 'Timeout' in faults[0]
    assert len(faults) == 1 and 'link failed' in faults[0] and not d.active
    d.shutdown()
    t.close()
    assert d.state == 'unconfigured'


# -- the daq backend against a fake nidaqmx --------------------------------------------------------

class FakeTask:
    """A stand-in for nidaqmx.Task: records the configuration and every write; reads pace at 1 kHz."""

    def __init__(self, name: str = '', world: FakeNidaqmx | None = None) -> None:
        self.name, self.world = name, world
        self.channels: list[tuple[str, str, dict[str, Any]]] = []
        self.timing_cfg: dict[str, Any] = {}
        self.writes: list[float] = []
        self.started = self.closed = False
        self.ao_channels = self.ci_channels = self
        self.timing = self
        world.tasks.append(self)

    def add_ao_voltage_chan(self, physical_channel: str, **kw: Any) -> None:
        self.channels.append(('ao', physical_channel, kw))

    def add_ci_lin_encoder_chan(self, counter: str, **kw: Any) -> None:
        self.channels.append(('ci', counter, kw))

    def cfg_samp_clk_timing(self, rate: float, **kw: Any) -> None:
        self.timing_cfg = {'rate': rate, **kw}

    def write(self, data: float, **kw: Any) -> None:
        if self.world.expired:
            raise RuntimeError('watchdog expired')
        self.writes.append(float(data))
        self.world.ao_v = float(data)

    def read(self, timeout: float = 10.0) -> float:
        if self.world.fail_reads:
            raise RuntimeError('DaqError: the counter read timed out (fake)')
        time.sleep(0.001)                                   # the sample clock
        self.world.counts += self.world.ao_v * 20.0 * 1e-3 * 1e4  # ~20 mm/s per V, 1e4 counts per mm
        return self.world.counts

    def start(self) -> None:
        self.started = True

    def stop(self) -> None:
        self.started = False

    def close(self) -> None:
        self.closed = True


class FakeWatchdog:
    """A stand-in for nidaqmx.system.WatchdogTask."""

    def __init__(self, device_name: str, task_name: str = '', timeout: float = 10.0, world: Any = None) -> None:
        self.device, self.timeout, self.world = device_name, timeout, world
        self.states: list[Any] = []
        self.resets = 0
        self.started = self.closed = False
        world.watchdogs.append(self)

    def cfg_watchdog_ao_expir_states(self, states: list[Any]) -> None:
        self.states = list(states)

    def start(self) -> None:
        self.started = True

    def reset_timer(self) -> None:
        self.resets += 1

    def stop(self) -> None:
        self.started = False

    def close(self) -> None:
        self.closed = True


class FakeNidaqmx:
    """What DaqBackend uses of the nidaqmx package: Task and system.WatchdogTask."""

    def __init__(self) -> None:
        self.tasks: list[FakeTask] = []
        self.watchdogs: list[FakeWatchdog] = []
        self.ao_v = 0.0
        self.counts = 0.0
        self.expired = False
        self.fail_reads = False
        world = self
        self.Task = lambda name='': FakeTask(name, world)
        self.system = type('system', (), {'WatchdogTask': staticmethod(
            lambda device, task_name='', timeout=10.0: FakeWatchdog(device, task_name, timeout, world))})


def test_daq_backend_with_fake_nidaqmx() -> None:
    from nidaqmx.constants import AcquisitionType, EncoderType, LengthUnits, WatchdogAOExpirState

    nd = FakeNidaqmx()
    fake = FakeC867()
    with TcpTransport(fake).start() as t:
        backend = DaqBackend(controller('tcp', t), 'Dev1', 'Dev1/ao0', 'Dev1/ctr0', 1000.0, 0.01,
                             nidaqmx_module=nd)
        d = Driver(backend, {'command_timeout_s': 0.02})
        info = d.configure()
        assert 'C-867' in info['idn'] and fake.counts['*IDN?'] >= 1      # supervised over GCS
        ao, ci = nd.tasks
        assert ao.channels == [('ao', 'Dev1/ao0', {'min_val': -10.0, 'max_val': 10.0})]
        assert ao.timing_cfg == {'rate': 1000.0, 'sample_mode': AcquisitionType.HW_TIMED_SINGLE_POINT}
        assert ci.channels[0][:2] == ('ci', 'Dev1/ctr0')
        assert ci.channels[0][2]['decoding_type'] == EncoderType.X_4
        assert ci.channels[0][2]['units'] == LengthUnits.TICKS
        assert ci.timing_cfg['source'] == '/Dev1/ao/SampleClock'
        assert ao.started and ci.started
        time.sleep(0.1)
        rate, _ = d.rate_report()
        assert set(ao.writes) == {0.0} and not nd.watchdogs   # inactive: 0 V, watchdog not armed yet
        d.activate()
        (wd,) = nd.watchdogs
        assert wd.started and wd.device == 'Dev1' and wd.timeout == 0.01
        (state,) = wd.states
        assert (state.physical_channel, state.expiration_state, state.output_type) == \
            ('Dev1/ao0', 0.0, WatchdogAOExpirState.VOLTAGE)
        end = time.monotonic() + 0.1
        while time.monotonic() < end:
            d.command(0.25)
            time.sleep(0.002)
        assert 0.25 in ao.writes
        assert d.last.position_m > 0 and d.last.velocity_m_per_s > 0   # encoder counts -> m, m/s
        resets, writes = wd.resets, len(ao.writes)
        time.sleep(0.3)
        assert ao.writes[-1] == 0.0                                     # stale -> 0 V
        assert wd.resets - resets >= len(ao.writes) - writes - 1 > 10   # reset every write
        d.shutdown()
        assert ao.writes[-1] == 0.0 and ao.closed and ci.closed and wd.closed
        wait_for(lambda: fake.counts.get('#24') == 1 and fake.log[-1] == 'SVO 1 0')   # 0 V, #24, servo off
        print(f'\ndaq backend against the fake nidaqmx: {rate:.0f} Hz inactive')


def test_daq_fault_on_counter_error() -> None:
    """A DAQ error in the loop is a fault like a dead link: stop, 0 V, say why."""
    nd = FakeNidaqmx()
    faults: list[str] = []
    d = Driver(DaqBackend(None, nidaqmx_module=nd), {}, on_fault=faults.append)
    d.configure()
    d.activate()
    time.sleep(0.05)
    nd.fail_reads = True
    wait_for(lambda: d.state == 'fault', 1.0)
    assert 'counter read timed out' in faults[0]
    assert nd.tasks[0].writes[-1] == 0.0 and nd.tasks[0].closed and nd.watchdogs[0].closed
    d.shutdown()


def test_estop_while_loop_runs_is_serialised() -> None:
    """e-stop from another thread while the loop polls: both go through, nothing interleaves on the wire."""
    fake = FakeC867(baud=115200)
    with PtyTransport(fake).start() as t:
        d = Driver(GcsBackend(controller('pty', t)), {})
        d.configure()
        d.activate()
        errors: list[BaseException] = []

        def spam() -> None:
            try:
                for _ in range(5):
                    d.estop()
                    time.sleep(0.01)
            except BaseException as exc:  # noqa: BLE001
                errors.append(exc)

        th = threading.Thread(target=spam)
        th.start()
        th.join()
        time.sleep(0.05)
        assert not errors and d.state == 'active' and fake.counts['#24'] == 5
        d.shutdown()


def test_position_sign_flips_position_and_drive() -> None:
    """position_sign -1 (stage mounted the other way): positive ROS position and voltage still mean 'towards'."""
    fake = FakeC867()
    with TcpTransport(fake).start() as t:
        backend = GcsBackend(controller('tcp', t), sign=-1)
        backend.open()
        assert backend.travel_m() == (-0.0095, 0.0095)
        with fake.lock:
            fake.stage.x_mm = 0.25
        assert backend.read() == pytest.approx(-0.00025)
        backend.enable()
        backend.write(0.05)
        assert fake.smo == -units.smo_from_volts(0.05)
        backend.disable()
        assert fake.smo == 0
        backend.stop()
        backend.close()


def test_config_file_and_safety_defaults() -> None:
    """config/usm_driver.yaml sets every driver parameter validly; the safety defaults are config/safety.yaml's."""
    from ear_force_common.params import load_ros_params
    from usm_driver.driver import DRIVER_SCHEMA
    from usm_driver.node import safety_schema

    values = load_ros_params('config/usm_driver.yaml', 'usm_driver')
    assert set(values) == set(DRIVER_SCHEMA.names())
    DRIVER_SCHEMA.resolve(values)
    supervisor = load_ros_params('config/safety.yaml', 'safety_supervisor')
    defaults = safety_schema().defaults()
    assert defaults and all(defaults[k] == supervisor[k] for k in defaults)


def test_docs_parameter_table_is_current() -> None:
    """docs/usm_driver.md holds the table `python -m usm_driver.driver` generates from DRIVER_SCHEMA."""
    from pathlib import Path

    from usm_driver.driver import markdown

    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'usm_driver.md').read_text()
    assert markdown() in doc


def test_guard_force_limit_from_the_measured_force() -> None:
    """A fresh force over the limit trips the driver's guard (retract); a force older than force_timeout_s is unused."""
    fake = FakeC867()
    with TcpTransport(fake).start() as t:
        d = Driver(GcsBackend(controller('tcp', t)), {'command_timeout_s': 0.05})
        d.configure()
        d.force(0.4)                                        # over force_limit_n (0.3 N), but it will be stale
        time.sleep(d.safety['force_timeout_s'] + 0.05)
        d.activate()
        i = len(fake.log)
        end = time.monotonic() + 10.0
        while f'SMO 1 {units.smo_from_volts(0.05)}' not in fake.log[i:]:
            assert time.monotonic() < end
            d.command(0.05)
            time.sleep(0.003)
        assert d.guard.tripped is None
        d.force(0.4)
        wait_for(lambda: d.guard.tripped is not None)
        assert d.guard.tripped.reason == 'force_limit'
        retract = f'SMO 1 {units.smo_from_volts(-d.safety["retract_voltage_v"])}'
        wait_for(lambda: retract in fake.log[i:])
        d.shutdown()


def test_make_backend_from_parameters() -> None:
    """The node's parameters choose and configure the backend (daq: with GCS supervision unless switched off)."""
    from ear_force_common.params import ParamError
    from usm_driver.driver import DRIVER_SCHEMA
    from usm_driver.node import make_backend

    p = DRIVER_SCHEMA.resolve({'backend': 'daq', 'daq.device': 'Dev2', 'daq.ao_channel': 'Dev2/ao1',
                               'daq.counter': 'Dev2/ctr1', 'daq.watchdog_s': 0.02, 'position_sign': -1})
    nd = FakeNidaqmx()
    b = make_backend(p, nd)
    assert isinstance(b, DaqBackend) and b.nidaqmx is nd and b.sign == -1
    assert (b.device, b.ao_channel, b.counter, b.watchdog_s, b.rate_hz) == \
        ('Dev2', 'Dev2/ao1', 'Dev2/ctr1', 0.02, 1000.0)
    assert isinstance(b.ctl, GcsController) and b.ctl.interface == 'serial' and b.ctl.port == '/dev/ttyUSB0'
    assert make_backend({**p, 'daq.gcs_supervision': False}, nd).ctl is None
    g = make_backend(DRIVER_SCHEMA.resolve({'gcs.interface': 'tcp', 'gcs.tcp_port': 50001, 'gcs.mode': 'mov'}))
    assert isinstance(g, GcsBackend) and g.mode == 'mov' and g.zero_mm is None
    assert (g.ctl.interface, g.ctl.port, g.ctl.errcheck, g.ctl.wait) == ('tcp', '50001', True, True)
    with pytest.raises(ParamError, match='position_sign = 0'):
        make_backend({**p, 'position_sign': 0}, nd)


# -- controller errors are never swallowed (issue 13) ----------------------------------------------

E_POS_OUT_OF_LIMITS = 7
"""The error the tests latch: 'Position out of limits' in pipython's table."""


@pytest.mark.parametrize('wait', [True, False])
def test_pipython_swallows_an_error_latched_at_connect(transport: tuple[str, FakeC867, Any], wait: bool) -> None:
    """Why gcs.py reads ERR? on the raw gateway: pipython's own connect reads the error and drops it.

    GCSDevice sends CSV? with its error check; the ERR? after it raises the latched error and
    isgcs30() catches it. Afterwards ERR? answers 0. If this ever fails, pipython changed.
    """
    kind, fake, t = transport
    fake.inject_error(E_POS_OUT_OF_LIMITS)
    gw = (PISerial(t.path, 115200) if kind == 'pty' else PISocket('127.0.0.1', t.port)) if not wait else \
        (WaitingSerial(t.path, 115200) if kind == 'pty' else WaitingSocket('127.0.0.1', t.port))
    dev = GCSDevice(gateway=gw)
    try:
        assert fake.log[:2] == ['CSV?', 'ERR?'] and fake.error == 0     # read and cleared by pipython ...
        assert dev.qERR() == 0                                           # ... and not raised: lost
    finally:
        release(dev)


@pytest.mark.parametrize('wait', [True, False])
def test_error_latched_at_connect_refuses_configure(transport: tuple[str, FakeC867, Any], wait: bool) -> None:
    """A controller holding an error when the driver connects: configure is refused, naming the code and PI's text."""
    kind, fake, t = transport
    fake.inject_error(E_POS_OUT_OF_LIMITS)
    d = Driver(GcsBackend(controller(kind, t, wait=wait)), {})
    with pytest.raises(DriverError) as err:
        d.configure()
    message = str(err.value)
    assert 'error 7 (Position out of limits)' in message and 'latched' in message and '\n' not in message
    assert fake.log == ['ERR?']                 # refused before pipython's GCSDevice sent anything
    assert d.state == 'unconfigured' and fake.smo == 0 and not fake.servo
    # ERR? cleared it on the controller (as the real one does): the next configure goes through.
    info = d.configure()
    assert info['error_at_connect'] == 0 and d.state == 'inactive'
    d.shutdown()


def test_error_latched_at_connect_controller_level() -> None:
    """GcsController.connect raises ControllerReportsError with the code; an unknown code still names it."""
    fake = FakeC867(error=1234)
    with TcpTransport(fake).start() as t:
        with pytest.raises(ControllerReportsError) as err:
            controller('tcp', t).connect()
        assert err.value.code == 1234 and 'error 1234 (' in str(err.value)
        assert fake.error == 0
        fake.inject_error(9999)                 # a code pipython has no text for
        with pytest.raises(ControllerReportsError, match=r'error 9999 \(pipython has no text for it\)'):
            controller('tcp', t).connect()
        # Error 10 (stopped by command: what every stop leaves) is accepted and reported ...
        fake.inject_error(E_STOP)
        ctl = controller('tcp', t)
        assert ctl.connect().error_at_connect == 10
        ctl.close()
        # ... unless connect_ok_codes says otherwise.
        fake.inject_error(E_STOP)
        with pytest.raises(ControllerReportsError, match=r'error 10 \(Controller was stopped by command\)'):
            controller('tcp', t, connect_ok_codes=()).connect()


class ErrorDuringIdentify(FakeC867):
    """A fake that latches error 308 while it answers VEL? (the last query of identification)."""

    def _qvel_and_fail(self, args: list[str]) -> str:
        answer = FakeC867._qvel(self, args)
        self.error = 308
        return answer

    COMMANDS = {**FakeC867.COMMANDS, 'VEL?': _qvel_and_fail}


@pytest.mark.parametrize('errcheck', [True, False])
def test_error_set_during_identification_refuses(errcheck: bool) -> None:
    """An error the controller sets while the driver identifies it is read by the ERR? after identification."""
    fake = ErrorDuringIdentify()
    with TcpTransport(fake).start() as t:
        with pytest.raises(ControllerError, match='308') as err:
            controller('tcp', t, errcheck=errcheck).connect()
        if not errcheck:             # with errcheck pipython raises it from VEL? itself
            assert isinstance(err.value, ControllerReportsError) and 'after identification' in str(err.value)
        assert fake.error == 0


class ManualClock:
    """A clock that moves only when told (the gcs backend's ERR? period runs on it)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize('kind', ['pty', 'tcp'])
def test_periodic_errcheck_faults_the_loop(kind: str) -> None:
    """errcheck false: an error the controller latches is read by the periodic ERR? and faults the loop.

    The backend's ERR? period runs on a manual clock: while it stands still no ERR? is sent
    and the injected error stays unseen; once the period has passed, the next poll sends ERR?,
    the loop faults with the code, and the driver stops the stage (#24, servo off, SMO 0).
    """
    fake = FakeC867(baud=115200 if kind == 'pty' else 0)
    clock = ManualClock()
    faults: list[str] = []
    with (PtyTransport(fake) if kind == 'pty' else TcpTransport(fake)).start() as t:
        backend = GcsBackend(controller(kind, t, errcheck=False), errcheck_period_s=0.1, clock=clock)
        d = Driver(backend, {'command_timeout_s': 5.0}, on_fault=faults.append)
        d.configure()
        d.activate()
        wait_for(lambda: backend.errchecks == 1, 10.0)      # the first poll checked at once
        d.command(0.05)
        wait_for(lambda: fake.smo == units.smo_from_volts(0.05), 10.0)   # the stage is driven
        errs, polls = fake.counts['ERR?'], fake.counts['POS?']
        i = fake.inject_error(E_POS_OUT_OF_LIMITS)
        wait_for(lambda: fake.counts['POS?'] > polls + 20, 10.0)
        assert fake.counts['ERR?'] == errs and d.state == 'active' and fake.error == 7   # within the period
        j = len(fake.log)
        clock.t += 0.1                                       # the period has passed
        wait_for(lambda: d.state == 'fault', 10.0)
        wait_for(lambda: fake.log[-1] == 'SMO 1 0', 10.0)
        after = fake.log[j:]
        assert after[:after.index('ERR?')].count('POS? 1') <= 1   # seen at the first poll after the period
        assert after.index('ERR?') < after.index('#24')
        assert fake.log[i:].count('ERR?') == 1 and fake.error in (0, 10)
        assert len(faults) == 1 and 'error 7 (Position out of limits)' in faults[0]
        assert fake.smo == 0 and not fake.servo and not d.active
        d.shutdown()


def test_periodic_errcheck_own_stop_passes_a_foreign_stop_faults() -> None:
    """errcheck false: error 10 after the driver's own #24 (e-stop) is expected; a stop by someone else faults."""
    fake = FakeC867()
    clock = ManualClock()
    faults: list[str] = []
    with TcpTransport(fake).start() as t:
        backend = GcsBackend(controller('tcp', t, errcheck=False), errcheck_period_s=0.1, clock=clock)
        d = Driver(backend, {}, on_fault=faults.append)
        d.configure()
        d.activate()
        wait_for(lambda: backend.errchecks == 1, 10.0)
        d.estop()                                            # #24: error 10 latched by our own stop
        wait_for(lambda: fake.counts.get('#24') == 1 and fake.error == 10, 10.0)
        k = len(fake.log)
        clock.t += 0.1

        def polled_after_errcheck() -> bool:
            """ERR? was answered and the loop went on to POS? (it does only once the check passed)."""
            after = fake.log[k:]
            return 'ERR?' in after and 'POS? 1' in after[after.index('ERR?'):]

        wait_for(polled_after_errcheck, 10.0)
        assert backend.errchecks == 2 and fake.error == 0 and d.state == 'active' and not faults
        fake.inject_error(10)                                # STP from another host: not ours
        clock.t += 0.1
        wait_for(lambda: d.state == 'fault', 10.0)
        assert 'error 10 (Controller was stopped by command)' in faults[0]
        d.shutdown()


def test_errcheck_true_path_unchanged() -> None:
    """errcheck true: no periodic ERR? is added (pipython checks after every command) and an error faults as before."""
    fake = FakeC867()
    clock = ManualClock()
    faults: list[str] = []
    with TcpTransport(fake).start() as t:
        backend = GcsBackend(controller('tcp', t, errcheck=True), errcheck_period_s=0.0, clock=clock)
        d = Driver(backend, {}, on_fault=faults.append)
        d.configure()
        d.activate()
        wait_for(lambda: fake.counts.get('POS?', 0) > 20, 10.0)
        assert backend.errchecks == 0
        with fake.lock:
            log = list(fake.log)
        start = log.index('SVO 1 0')
        commands = [c for c in log[start:] if c != 'ERR?']
        assert log[start:].count('ERR?') in (len(commands), len(commands) - 1)   # one after each, none extra
        fake.inject_error(E_POS_OUT_OF_LIMITS)
        wait_for(lambda: d.state == 'fault', 10.0)
        assert 'GCSError' in faults[0] and 'Position out of limits' in faults[0]
        wait_for(lambda: fake.log[-1] == 'SMO 1 0', 10.0)
        d.shutdown()


def test_errcheck_period_is_validated() -> None:
    with pytest.raises(ValueError, match='errcheck_period_s = -1'):
        GcsBackend(GcsController('tcp', '1'), errcheck_period_s=-1.0)
    with pytest.raises(ValueError, match='errcheck_period_s = inf'):
        GcsBackend(GcsController('tcp', '1'), errcheck_period_s=math.inf)
