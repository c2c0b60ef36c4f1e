"""usm_driver's pure core (no rclpy): the sample loop, the lifecycle steps and the driver-side safety.

:class:`Driver` owns a backend (:class:`usm_driver.gcs.GcsBackend` or
:class:`usm_driver.daq.DaqBackend`) and a :class:`ear_force_safety.guard.CommandGuard`.
Once configured it runs one I/O thread: each cycle it reads the position, asks
the guard for the voltage (0 V unless active), writes it, and hands the sample
to ``on_sample``. The daq backend paces the loop on its hardware sample clock;
the gcs backend is polled at ``poll_rate_hz`` (0: as fast as the link allows).

Lifecycle (the node maps its transitions onto these):

* :meth:`configure`: connect, identify, read the travel; soft limits = the
  safety limits within the controller's travel; the loop starts at 0 V.
* :meth:`activate`: arm the hardware watchdog (daq), accept commands.
* :meth:`deactivate`: 0 V, halt; the loop keeps publishing.
* :meth:`shutdown`: ``#24``, servo off, 0 V, close (also after a fault).

Safety enforced here, whatever the rest of the graph does: the guard's voltage
clamp, command watchdog, NaN/inf filter, soft limits, the force limit on the
latest measured force (:meth:`force`, from force/wrench) and retract; a trip from
``safety/tripped`` (:meth:`trip`); the e-stop (:meth:`estop`: ``#24`` at once,
then only the guard's retract, never a command again until the next activate).
Any exception in the loop (the link died, the controller stopped answering)
is a fault: the loop stops, the backend is stopped and closed (best effort),
and ``on_fault`` is called with the reason.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ear_force_common.daq import NIDAQMX_MODULE_SPEC
from ear_force_common.params import ParamSpec, Schema
from ear_force_safety.core import SAFETY_SCHEMA
from ear_force_safety.guard import CommandGuard

BACKENDS = ('gcs', 'daq')

DRIVER_SCHEMA = Schema('usm_driver', (
    ParamSpec('backend', 'gcs', '-', 'command path: daq (AO + encoder counter through nidaqmx at 1 kHz, the '
              "paper's wiring) or gcs (GCS only: SMO or MOV, POS?; slower than 1 kHz)", choices=BACKENDS,
              live=False),
    ParamSpec('autostart', True, '-', 'configure and activate at start (for ros2 run and the launcher, which has '
              'no lifecycle manager); false: wait for lifecycle transitions', live=False),
    ParamSpec('position_sign', 1, '-', 'ROS position = sign * (controller position - zero): +1 or -1 so that '
              'positive is towards the membrane', lo=-1, hi=1, live=False),
    ParamSpec('zero_at_configure', True, '-', 'the position at configure is 0 m (else gcs.zero_mm)', live=False),
    ParamSpec('gcs.interface', 'serial', '-', 'serial (RS-232, or USB as a virtual serial port) or tcp',
              choices=('serial', 'tcp'), live=False),
    ParamSpec('gcs.device', '/dev/ttyUSB0', '-', 'serial device of the C-867', live=False),
    ParamSpec('gcs.baud', 115200, 'baud', 'serial baud rate (C-867 default 115200)', lo=9600, hi=460800,
              live=False),
    ParamSpec('gcs.host', '127.0.0.1', '-', 'TCP host of the controller (interface tcp)', live=False),
    ParamSpec('gcs.tcp_port', 50000, '-', 'TCP port (interface tcp; PI default 50000)', lo=1, hi=65535, live=False),
    ParamSpec('gcs.timeout_ms', 100, 'ms', 'pipython answer timeout; a controller that stops answering is a fault '
              'after this long', lo=5, hi=10000, live=False),
    ParamSpec('gcs.errcheck', True, '-', "pipython's error check (ERR? after every command; halves the poll rate)",
              live=False),
    ParamSpec('gcs.errcheck_period_s', 0.1, 's', 'with gcs.errcheck false: ERR? at least this often in the sample '
              'loop (0: every poll); a controller error is a fault', lo=0.0, hi=10.0, live=False),
    ParamSpec('gcs.wait_read', True, '-', "read answers blocking in the OS (usm_driver.gcs.WaitingSerial/"
              "WaitingSocket); false: pipython's own gateways, which spin a core while waiting", live=False),
    ParamSpec('gcs.axis', '', '-', "axis identifier ('' = the first of SAI?)", live=False),
    ParamSpec('gcs.expect_idn', 'C-867', '-', "*IDN? must contain this text, else configure fails ('' = any)",
              live=False),
    ParamSpec('gcs.mode', 'smo', '-', 'gcs backend: smo (servo off, the voltage as open-loop control value) or '
              'mov (servo on, the voltage integrated into streamed MOV targets)', choices=('smo', 'mov'),
              live=False),
    ParamSpec('gcs.poll_rate_hz', 0.0, 'Hz', 'gcs backend: poll rate (0: as fast as the link allows; the '
              'achieved rate is in the diagnostics)', lo=0.0, hi=1000.0, live=False),
    ParamSpec('gcs.mov_gain_mm_s_per_v', 19.9, 'mm/s/V', 'gcs mode mov: target speed per volt (eq. (48): '
              '4940 / 248.4 = 19.9 mm/s per V)', lo=0.0, hi=100.0, lo_open=True, live=False),
    ParamSpec('gcs.zero_mm', 0.0, 'mm', 'controller position that is 0 m when zero_at_configure is false',
              lo=-1000.0, hi=1000.0, live=False),
    ParamSpec('daq.device', 'Dev1', '-', 'NI-DAQmx device name', live=False),
    ParamSpec('daq.ao_channel', 'Dev1/ao0', '-', 'analog output wired to the C-867 analog input', live=False),
    ParamSpec('daq.counter', 'Dev1/ctr0', '-', 'counter wired to the encoder A/B signals (X4)', live=False),
    ParamSpec('daq.rate_hz', 1000.0, 'Hz', 'hardware sample clock of AO and counter (the paper: 1 kHz)', lo=1.0,
              hi=10000.0, live=False),
    ParamSpec('daq.watchdog_s', 0.01, 's', 'NI hardware watchdog: 0 V on the AO if not reset for this long',
              lo=0.001, hi=1.0, live=False),
    ParamSpec('daq.encoder_resolution_m', 1e-7, 'm', 'encoder resolution per X4 count (M-663: 0.1 um)', lo=0.0,
              hi=1e-3, lo_open=True, live=False),
    ParamSpec('daq.read_timeout_s', 0.05, 's', 'how long a counter read may wait for its sample clock edge before '
              'the loop faults (the clock runs at daq.rate_hz: 50 missed edges at 1 kHz)', lo=0.002, hi=5.0,
              live=False),
    NIDAQMX_MODULE_SPEC,
    ParamSpec('daq.gcs_supervision', True, '-', 'daq backend: also connect to the C-867 over GCS (identify, '
              'travel, #24 on stop); false only on a bench without the serial link', live=False),
))
"""usm_driver's own parameters (the safety parameters are SAFETY_SCHEMA's, declared under 'safety.')."""


VELOCITY_WINDOW_S = 0.005
"""The encoder velocity is a difference over at least this long [s] (see Driver._loop)."""


class DriverError(RuntimeError):
    """A lifecycle step that cannot be done; the message says why."""


@dataclass(frozen=True)
class Sample:
    """One cycle: monotonic time [s], position [m], velocity [m/s], the voltage written [V], stamp [ns].

    ``stamp_ns`` is the stamp clock (the node's clock) read right after the position was: the
    sample time for ``stage/joint_states``.
    """

    t_s: float
    position_m: float
    velocity_m_per_s: float
    output_v: float
    stamp_ns: int = 0


class Driver:
    """The sample loop, lifecycle steps and driver-side safety around one backend.

    Args:
        backend: a GcsBackend or DaqBackend (not opened yet).
        safety: safety parameters (SAFETY_SCHEMA names; missing ones take the defaults).
        poll_rate_hz: loop rate for a backend that is not self-paced (0: free-running).
        on_sample: called from the loop thread with each :class:`Sample`.
        on_fault: called once from the loop thread with the reason when the loop faults.
        clock: monotonic clock [s] (the guard's command watchdog runs on it: it must not jump).
        stamp_clock: the clock that stamps samples [ns] (the node passes its ROS clock).
    """

    def __init__(self, backend: Any, safety: Mapping[str, Any] | None = None, poll_rate_hz: float = 0.0,
                 on_sample: Callable[[Sample], None] | None = None, on_fault: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, stamp_clock: Callable[[], int] = time.time_ns) -> None:
        self.backend = backend
        self.safety = SAFETY_SCHEMA.resolve(dict(safety or {}), strict=False)
        self.poll_rate_hz = poll_rate_hz
        self.on_sample = on_sample
        self.on_fault = on_fault
        self.clock = clock
        self.stamp_clock = stamp_clock
        self.guard = CommandGuard(self.safety)
        self.state = 'unconfigured'
        self.info: dict[str, Any] = {}
        self.fault: str | None = None
        self.estopped = False
        self.limits_m: tuple[float, float] = (self.safety['position_min_m'], self.safety['position_max_m'])
        self.last: Sample | None = None
        self.samples = 0
        self.ignored_commands = 0
        self.estops = 0
        self._active = False
        self._force: tuple[float, float] | None = None
        self._io = threading.RLock()       # one backend I/O at a time (loop, estop, deactivate)
        self._guard_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._window = (time.perf_counter(), 0)
        self.cycle_max_s = 0.0
        self.io_priority = 0
        """SCHED_FIFO priority of the sample loop's thread (0: as its creator); see :meth:`set_io_priority`."""
        self.warn: Callable[[str], None] = lambda _m: None

    # -- lifecycle ----------------------------------------------------------------------------
    def configure(self) -> dict[str, Any]:
        """Open the backend, identify, set the soft limits, start the loop at 0 V. Nothing moves.

        Raises:
            DriverError: the backend failed to open, or the safety limits lie outside the travel.
        """
        if self.state != 'unconfigured':
            raise DriverError(f'configure: already {self.state}')
        self.fault = None
        try:
            self.info = dict(self.backend.open())
        except Exception as exc:  # noqa: BLE001 - ControllerError, nidaqmx errors, OSError
            raise DriverError(f'{self.backend.name} backend: {exc}') from None
        travel = self.backend.travel_m()
        lo, hi = self.safety['position_min_m'], self.safety['position_max_m']
        if travel is not None:
            lo, hi = max(lo, travel[0]), min(hi, travel[1])
            if lo >= hi:
                self._close_quietly()
                raise DriverError(f'safety limits [{self.safety["position_min_m"]:g}, '
                                  f'{self.safety["position_max_m"]:g}] m lie outside the controller travel '
                                  f'[{travel[0]:g}, {travel[1]:g}] m (TMN?/TMX? relative to the zero)')
        self.limits_m = (lo, hi)
        self.guard = CommandGuard({**self.safety, 'position_min_m': lo, 'position_max_m': hi})
        self.info.update(position_min_m=lo, position_max_m=hi)
        self.state = 'inactive'
        self._stop.clear()
        self._window = (time.perf_counter(), 0)
        self._thread = threading.Thread(target=self._loop, name='usm_driver_io', daemon=True)
        self._thread.start()
        return self.info

    def set_io_priority(self, priority: int) -> int:
        """Run the sample loop at SCHED_FIFO ``priority`` from now on (this loop and those of later configures)."""
        from ear_force_common.realtime import boost_io_thread

        self.io_priority = priority
        thread = self._thread
        if thread is not None and thread.is_alive():
            return boost_io_thread(thread.native_id, priority, self.warn)
        return priority

    def activate(self) -> None:
        """Arm the watchdogs and accept commands (a fresh command is needed before anything moves)."""
        if self.state != 'inactive':
            raise DriverError(f'activate: driver is {self.state}' + (f' ({self.fault})' if self.fault else ''))
        with self._io:
            self.backend.enable()
        with self._guard_lock:
            self.guard.reset()
        self.estopped = False
        self._active = True
        self.state = 'active'

    def deactivate(self) -> None:
        """Stop accepting commands, 0 V, halt; keep publishing."""
        if self.state != 'active':
            raise DriverError(f'deactivate: driver is {self.state}')
        self._active = False
        with self._io:
            self.backend.write(0.0)
            self.backend.disable()
        self.state = 'inactive'

    def shutdown(self) -> None:
        """Stop the loop, then ``#24``, servo off, 0 V, close (best effort; also after a fault)."""
        self._active = False
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None
        if self.state in ('inactive', 'active'):
            self._close_quietly()
        self.state = 'unconfigured'

    # -- inputs -------------------------------------------------------------------------------
    def command(self, voltage_v: float) -> None:
        """A command [V] arrived (ignored, and counted, unless active)."""
        if not self._active:
            self.ignored_commands += 1
            return
        with self._guard_lock:
            self.guard.command(float(voltage_v), self.clock())

    def force(self, force_n: float) -> None:
        """The latest measured force [N] (force/wrench): the guard trips on it at once (force limit, retract).

        A force older than ``safety.force_timeout_s`` is not used (the supervisor trips on a stale stream).
        """
        self._force = (float(force_n), self.clock())

    def trip(self, reason: str) -> None:
        """Trip the guard (the supervisor's safety/tripped): 0 V, or a retract for a retracting reason."""
        with self._guard_lock:
            self.guard.trip(reason, self.clock(), None if self.last is None else self.last.position_m)

    def reset_trip(self) -> None:
        """safety/tripped went false: the guard passes fresh commands again (not after an e-stop)."""
        with self._guard_lock:
            self.guard.reset()

    def estop(self) -> str:
        """E-stop: ``#24`` now, 0 V, then only the guard's retract until the next activate. Returns what was done."""
        if self.state not in ('inactive', 'active'):
            raise DriverError(f'e-stop: driver is {self.state}, no controller connected')
        self.estopped = True
        self.estops += 1
        with self._io:
            self.backend.estop()
        self.trip('estop')
        return f'#24 sent to the controller ({self.backend.name} backend); output 0 V, retract per the guard'

    # -- status -------------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        """Commands are accepted."""
        return self._active

    def rate_report(self) -> tuple[float, float]:
        """(achieved loop rate [Hz], longest cycle [s]) since the previous report."""
        t0, n0 = self._window
        now, n = time.perf_counter(), self.samples
        self._window = (now, n)
        worst, self.cycle_max_s = self.cycle_max_s, 0.0
        return (n - n0) / max(now - t0, 1e-9), worst

    # -- the loop -----------------------------------------------------------------------------
    def _loop(self) -> None:
        if self.io_priority > 0:
            from ear_force_common.realtime import boost_io_thread

            boost_io_thread(None, self.io_priority, self.warn)
        period = 0.0 if self.backend.self_paced or self.poll_rate_hz <= 0 else 1.0 / self.poll_rate_hz
        deadline = time.monotonic()
        # Velocity over at least VELOCITY_WINDOW_S, each position timed at the middle of its read: a
        # difference of two polls 0.3 ms apart, timed after the reply, read 12 mm/s for a stage moving
        # at 2 mm/s against the fake rig and tripped the velocity limit.
        history: deque[tuple[float, float]] = deque()
        try:
            while not self._stop.is_set():
                if period:
                    deadline += period
                    delay = deadline - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    elif delay < -period:
                        deadline = time.monotonic()      # late by more than a period: do not burst
                start = time.perf_counter()
                with self._io:
                    if self._stop.is_set():
                        break
                    t_before = self.clock()
                    position = self.backend.read()
                    t, stamp = self.clock(), self.stamp_clock()
                    t_read = 0.5 * (t_before + t)
                    history.append((t_read, position))
                    while len(history) > 2 and t_read - history[1][0] >= VELOCITY_WINDOW_S:
                        history.popleft()
                    t_old, x_old = history[0]
                    velocity = (position - x_old) / (t_read - t_old) if t_read > t_old else 0.0
                    u = 0.0
                    if self._active:
                        force = self._force
                        force_n = None
                        if force is not None and t - force[1] <= self.safety['force_timeout_s']:
                            force_n = force[0]
                        with self._guard_lock:
                            u = self.guard.output(t, position, velocity, force_n)
                            if self.estopped and self.guard.tripped is None:
                                u = 0.0          # after an e-stop nothing but the retract until re-activation
                    if not math.isfinite(u):
                        u = 0.0
                    self.backend.write(u)
                sample = Sample(t, position, velocity, u, stamp)
                self.last = sample
                self.samples += 1
                self.cycle_max_s = max(self.cycle_max_s, time.perf_counter() - start)
                if self.on_sample is not None:
                    self.on_sample(sample)
        except Exception as exc:  # noqa: BLE001 - any failure of the link is a fault, reported
            self._fault(f'{self.backend.name} link failed in the sample loop: {type(exc).__name__}: {exc}')

    def _fault(self, reason: str) -> None:
        # Say so first (the node reports it and takes its lifecycle to ErrorProcessing), then stop
        # and close: on a silent link each stop step may wait for its own timeout.
        self._active = False
        self.fault = reason
        self.state = 'fault'
        if self.on_fault is not None:
            self.on_fault(reason)
        self._close_quietly()

    def _close_quietly(self) -> None:
        with self._io:
            for step in (self.backend.stop, self.backend.close):
                try:
                    step()
                except Exception:  # noqa: BLE001 - best effort: the link may be dead
                    pass


def markdown() -> str:
    """The parameter table of docs/usm_driver.md, generated from :data:`DRIVER_SCHEMA`."""
    lines = ['| parameter | default | unit | allowed | what |', '|---|---|---|---|---|']
    for s in DRIVER_SCHEMA.specs:
        default = repr(s.default) if isinstance(s.default, str) else str(s.default).lower() \
            if isinstance(s.default, bool) else f'{s.default:g}'
        allowed = ('true, false' if isinstance(s.default, bool) else
                   'text' if isinstance(s.default, str) and not s.choices else
                   '+1, -1' if s.name == 'position_sign' else s.range_text())
        lines.append(f'| `{s.name}` | `{default}` | {s.unit} | {allowed} | {s.description} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(markdown(), end='')
