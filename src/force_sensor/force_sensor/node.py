"""force_sensor: the FS1500NS behind an ADC as a lifecycle node publishing ``force/wrench``.

It publishes what membrane_sim publishes in simulation (WrenchStamped, force.z in N along
the tool axis, pushing positive, frame_id ``tool``, stamp = sample time), so nothing
downstream changes. The work is done by :class:`force_sensor.pipeline.ForcePipeline` and a
backend (:mod:`force_sensor.serial_backend`, :mod:`force_sensor.daq_backend`); this node
wires them to a lifecycle, a topic, a service and diagnostics.

Lifecycle (``rclpy.lifecycle``):

* **configure**: read the parameters, load the calibration file, open the backend and start
  reading (a thread); succeed once a valid sample has arrived within
  ``configure_timeout_s`` (and, with ``tare.at_configure``, once a tare has been accepted).
  Samples are checked and kept for tare, nothing is published.
* **activate**: publish every sample. **deactivate**: stop publishing (still reading).
* **cleanup** / **shutdown**: stop reading, close the device.
* **error**: a fault (stale or frozen signal, overrange, excitation fault, a read error)
  seen while inactive or active triggers a transition that returns ERROR, so the node
  goes through ErrorProcessing (device closed) to *unconfigured*. Publishing stops at the
  faulty sample; diagnostics say ERROR with the reason until the next configure. With
  ``exit_on_error`` the process then ends with status 1.

``autostart: true`` configures and activates in the constructor (``ros2 run`` and the
launcher, which have no lifecycle manager); a failure there ends the process with a
one-line error.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger

from ear_force_common import cdr
from ear_force_common import interfaces as itf
from ear_force_common.daq import import_nidaqmx
from ear_force_common.params import ParamError, find_config
from ear_force_common.realtime import boost_io_thread, io_thread_priority
from ear_force_ros.wiring import (
    FAILURE,
    Diagnostics,
    Spinning,
    declare_realtime,
    declare_schema,
    guarded,
    qos,
    read_schema,
    run_nodes,
)

from .calibration import Calibration, CalibrationError
from .daq_backend import DaqBackend
from .pipeline import SCHEMA, ForcePipeline, PipelineConfig, TareResult
from .serial_backend import BackendError, SerialBackend

WATCHDOG_PERIOD_S = 0.005
"""How often the executor checks for a stale signal and latched faults (adds to stale_timeout_s)."""


class SensorError(ValueError):
    """The sensor could not be started (autostart); run_nodes prints it as one line and exits 1."""


def resolve_calibration(path: str) -> Path:
    """An absolute calibration path as is; a relative one under config/ (find_config)."""
    p = Path(path)
    return p if p.is_absolute() else find_config(path)


def make_backend(p: dict[str, Any], now_ns: Any) -> SerialBackend | DaqBackend:
    """The backend the resolved parameters ``p`` ask for."""
    if p['backend'] == 'serial':
        return SerialBackend(p['serial.port'], p['serial.baudrate'], p['serial.read_timeout_s'], now_ns)
    return DaqBackend(p['daq.channel'], p['daq.channel_type'], p['daq.min_v'], p['daq.max_v'], p['daq.terminal'],
                      p['daq.excitation_v'], p['daq.bridge_resistance_ohm'], p['sample_rate_hz'], p['daq.buffer_s'],
                      now_ns=now_ns, task_factory=import_nidaqmx(p['daq.nidaqmx_module']).Task)


class ForceSensorNode(LifecycleNode):
    """The FS1500NS driver: backend -> pipeline -> ``force/wrench``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('force_sensor', **kwargs)
        declare_realtime(self)
        declare_schema(self, SCHEMA, read_only=False)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub = self.create_lifecycle_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH))
        self.diag = Diagnostics(self, hardware_id='force_sensor')
        self.create_service(Trigger, itf.SRV_TARE, guarded(self, self.on_tare))
        self.create_timer(WATCHDOG_PERIOD_S, guarded(self, self.watchdog))
        self.create_timer(1.0, guarded(self, self.report))
        self.state = 'unconfigured'
        self.publish_from_ns = sys.maxsize
        """Samples stamped before this [ns, ROS clock] are not published (dropped_before_active counts them): the
        later of the activation and the node's first executor callback (Spinning: a composed process spins once all
        its nodes are built, and the reader's samples would wait in its other nodes' queues meanwhile)."""
        self.dropped_before_active = 0
        self.spinning = Spinning(self, self._publish_from_now)
        self.params: dict[str, Any] = {}
        self.cal: Calibration | None = None
        self.backend: SerialBackend | DaqBackend | None = None
        self.pipeline: ForcePipeline | None = None
        self.thread: threading.Thread | None = None
        self.stop_reading = threading.Event()
        self.first_sample = threading.Event()
        self.active = False
        self.reader_fault: str | None = None
        self.fault: str | None = None          # the last fault; kept until the next successful configure
        self.error_pending = False
        self.last_error = ''
        self.last_link: dict[str, Any] = {}
        self.published = 0
        self.max_gap_ns = 0                          # longest wait between two batches since the last report
        self.window = (time.monotonic(), 0, 0, 0)   # (t, samples, losses, published) at the last report
        self.reader_cpu = (time.monotonic(), 0.0)    # (t, the reader thread's CPU time) at the last report
        # Written as its CDR bytes at 1 kHz (ear_force_common.cdr: half a typed publish's CPU).
        self.writer = cdr.wrench_stamped_writer(itf.TOOL_FRAME)
        if self.get_parameter('autostart').value:
            for name, trigger in (('configure', self.trigger_configure), ('activate', self.trigger_activate)):
                if trigger() != TransitionCallbackReturn.SUCCESS:
                    self.close()
                    raise SensorError(f'force_sensor: autostart: {name} failed: {self.last_error or "see the log"}')

    # -- parameters -------------------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for prm in params:
            if prm.name not in SCHEMA:
                continue
            spec = SCHEMA[prm.name]
            try:
                spec.check(prm.value)
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if not spec.live and self.state != 'unconfigured':
                return SetParametersResult(successful=False, reason=(
                    f'{prm.name} can change only while unconfigured (now {self.state}: cleanup first)'))
        return SetParametersResult(successful=True)

    # -- lifecycle --------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load calibration, open the backend, start reading; wait for the first valid sample."""
        try:
            return self._configure()
        except Exception as exc:  # noqa: BLE001 - rclpy would turn it into a silent ERROR transition
            self.get_logger().error(f'configure failed unexpectedly: {exc!r}\n{traceback.format_exc()}')
            self._close_backend()
            return self._fail(f'configure: {exc!r}')

    def _configure(self) -> TransitionCallbackReturn:
        try:
            p = read_schema(self, SCHEMA)
            cal = Calibration.from_file(resolve_calibration(p['calibration_file']))
            if p['backend'] == 'daq' and p['daq.channel_type'] == 'bridge' and cal.amplifier_gain != 1.0:
                raise CalibrationError(f'{cal.source}: amplifier.gain = {cal.amplifier_gain:g}, but a daq bridge '
                                       'channel measures the bridge directly: it must be 1')
            backend = make_backend(p, lambda: self.get_clock().now().nanoseconds)
            pipeline = ForcePipeline(cal, backend.raw_unit, PipelineConfig.from_params(p))
            backend.open()
        except (ParamError, CalibrationError, BackendError, ValueError) as exc:
            return self._fail(f'configure: {exc}')
        self.params, self.cal, self.backend, self.pipeline = p, cal, backend, pipeline
        self.reader_fault = None
        self.error_pending = False
        self.stop_reading.clear()
        self.first_sample.clear()
        self.thread = threading.Thread(target=self._read_loop, name='force_sensor_reader', daemon=True)
        self.thread.start()
        if not self.first_sample.wait(p['configure_timeout_s']):
            counters = backend.counters()
            reason = self.reader_fault or f'no valid sample within {p["configure_timeout_s"]:g} s ({counters})'
            self._close_backend()
            return self._fail(f'configure: {backend.name}: {reason}')
        if p['tare.at_configure']:
            res = self._tare_at_configure(p)
            if not res.accepted:
                self._close_backend()
                return self._fail(f'configure: tare at configure {res.message}')
            self.get_logger().info(f'tare at configure: {res.message}')
        self.fault = None
        self.last_error = ''
        self.published = 0
        self.window = (time.monotonic(), 0, 0, 0)
        self.diag.hardware_id = f'FS1500NS {cal.serial_number}'
        self.get_logger().info(f'configured: {backend.name}, {cal.summary()}, filter {p["filter.type"]}')
        if cal.serial_number.upper().startswith('EXAMPLE'):
            self.get_logger().warning(f'{cal.source} holds example values, not a measured unit: calibrate')
        self.state = 'inactive'
        return TransitionCallbackReturn.SUCCESS

    def _tare_at_configure(self, p: dict[str, Any]) -> TareResult:
        """Wait until tare.samples samples are in (or the reader fails), then tare."""
        deadline = time.monotonic() + p['configure_timeout_s'] + 2.0 * p['tare.samples'] / p['sample_rate_hz']
        while (len(self.pipeline.window) < p['tare.samples'] and time.monotonic() < deadline
               and self.pipeline.fault is None and self.reader_fault is None):
            time.sleep(0.01)
        if self.reader_fault is not None:
            return TareResult(False, f'refused: {self.reader_fault}', 0.0)
        return self.pipeline.tare(p['tare.samples'], p['tare.max_std_n'], p['tare.max_contact_n'])

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start publishing (refused while a fault is latched: the watchdog is about to handle it)."""
        fault = self.reader_fault or (self.pipeline.fault if self.pipeline is not None else None)
        if fault is not None:
            return self._fail(f'activate refused: {fault}')
        super().on_activate(state)
        # Only samples taken from now on go out: what the reader buffered before (a tare's window, a board's backlog
        # right after configure: up to 0.5 s on the fake NI rig) is no current force, and a reader that steps on it
        # is a stale loop. Counted (dropped_before_active).
        if self.spinning.started:
            self._publish_from_now()      # else at the first executor callback
        self.active = True
        self.state = 'active'
        self.get_logger().info(f'active: publishing {itf.WRENCH.name}')
        return TransitionCallbackReturn.SUCCESS

    def _publish_from_now(self) -> None:
        """Samples stamped from now on go out (at activation, and again once the executor runs the node)."""
        self.publish_from_ns = self.get_clock().now().nanoseconds

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop publishing (keeps reading); ERROR when called for a fault."""
        self.active = False
        super().on_deactivate(state)
        self.state = 'inactive'
        return TransitionCallbackReturn.ERROR if self.error_pending else TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop reading and close the device; ERROR when called for a fault."""
        self._close_backend()
        self.state = 'unconfigured'
        return TransitionCallbackReturn.ERROR if self.error_pending else TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop reading and close the device."""
        self.active = False
        self._close_backend()
        self.state = 'finalized'
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ErrorProcessing: make sure nothing is published and the device is closed; then unconfigured."""
        self.active = False
        self._close_backend()
        self.error_pending = False
        self.state = 'unconfigured'
        self.get_logger().error(f'error: {self.fault}; unconfigured (configure to retry)')
        return TransitionCallbackReturn.SUCCESS

    def _fail(self, reason: str) -> TransitionCallbackReturn:
        self.last_error = reason
        self.get_logger().error(reason)
        return TransitionCallbackReturn.FAILURE

    # -- reading (its own thread) -----------------------------------------------------------------
    HARDWARE_IO = True
    """A hardware I/O thread runs in this node: run_nodes shortens the process's GIL switch interval for it."""
    io_priority = 0
    """SCHED_FIFO priority of the reader thread, once run_nodes applied the node's (0: not in real time)."""

    def realtime_applied(self, priority: int) -> None:
        """run_nodes applied SCHED_FIFO ``priority`` to the process: the reader goes IO_PRIORITY_BOOST above."""
        self.io_priority = io_thread_priority(priority)
        if not self.io_priority:
            return
        thread = self.thread
        got = (boost_io_thread(thread.native_id, self.io_priority, self.get_logger().warning)
               if thread is not None and thread.is_alive() else self.io_priority)
        if got:
            self.get_logger().info(f'reader at SCHED_FIFO {got} (the node at {priority})')

    def _read_loop(self) -> None:
        if self.io_priority > 0:
            boost_io_thread(None, self.io_priority, self.get_logger().warning)
        backend, pipeline, pack, publish = self.backend, self.pipeline, self.writer.pack, self.pub.publish
        last = time.monotonic_ns()
        while not self.stop_reading.is_set():
            try:
                batch = backend.read()
            except BackendError as exc:
                self.reader_fault = str(exc)
                return
            if not len(batch):
                continue
            now = time.monotonic_ns()
            self.max_gap_ns = max(self.max_gap_ns, now - last)
            last = now
            out = pipeline.process(batch, now)
            if len(out.force_n):
                self.first_sample.set()
                if self.active:
                    start = self.publish_from_ns
                    for ns, f in zip(out.stamps_ns.tolist(), out.force_n.tolist(), strict=True):
                        if ns < start:
                            self.dropped_before_active += 1
                            continue
                        publish(pack(*divmod(ns, 1_000_000_000), 0.0, 0.0, f, 0.0, 0.0, 0.0))
                        self.published += 1
            if out.fault is not None:
                return               # the watchdog makes the error transition

    def _close_backend(self) -> None:
        self.stop_reading.set()
        if self.thread is not None and self.thread is not threading.current_thread():
            self.thread.join(timeout=1.0)
        self.thread = None
        if self.backend is not None:
            self.last_link = self.backend.counters()
            try:
                self.backend.close()
            except Exception as exc:  # noqa: BLE001 - closing must not fail a transition
                self.get_logger().warning(f'closing {self.backend.name}: {exc}')
        self.backend = None

    def close(self) -> None:
        """Stop reading and close the device (run_nodes calls this before destroying the node)."""
        self.active = False
        self._close_backend()

    # -- executor side ----------------------------------------------------------------------------
    def watchdog(self) -> None:
        """Stale signal and latched faults -> an error transition."""
        if self.state not in ('inactive', 'active') or self.pipeline is None:
            return
        fault = self.pipeline.check_stale(time.monotonic_ns())
        if self.reader_fault and fault is None:
            fault = self.reader_fault
        if fault is None:
            return
        self.active = False           # no further sample goes out, whatever the transition does
        self.fault = fault
        self.error_pending = True
        self.get_logger().error(f'fault: {fault}')
        self.report()
        if self.state == 'active':
            self.trigger_deactivate()
        else:
            self.trigger_cleanup()
        if self.get_parameter('exit_on_error').value:
            FAILURE.failed = True
            if FAILURE.future is not None and not FAILURE.future.done():
                FAILURE.future.set_result(False)

    def on_tare(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``force_sensor/tare``: zero on the latest samples if at rest and not in contact."""
        if self.pipeline is None or self.state not in ('inactive', 'active'):
            response.success, response.message = False, f'refused: not configured (state {self.state})'
            return response
        res = self.pipeline.tare(self.get_parameter('tare.samples').value, self.get_parameter('tare.max_std_n').value,
                                 self.get_parameter('tare.max_contact_n').value)
        if res.accepted:                  # rclpy: one call site may not log at two severities
            self.get_logger().info(f'tare {res.message}')
        else:
            self.get_logger().warning(f'tare {res.message}')
        response.success, response.message = res.accepted, res.message
        return response

    def _reader_cpu_percent(self) -> float:
        """CPU use of the reader thread since the last report [% of one core] (NaN if not running)."""
        thread, now = self.thread, time.monotonic()
        try:
            cpu = time.clock_gettime(time.pthread_getcpuclockid(thread.ident)) if thread is not None else None
        except (OSError, TypeError):
            cpu = None
        t0, c0 = self.reader_cpu
        self.reader_cpu = (now, cpu or 0.0)
        return float('nan') if cpu is None or cpu < c0 else 100.0 * (cpu - c0) / max(now - t0, 1e-9)

    def report(self) -> None:
        """Diagnostics: level, state, rate, link counters, checks, tare, stamps."""
        now = time.monotonic()
        values: dict[str, Any] = {'state': self.state}
        level, text = DiagnosticStatus.OK, self.state
        pl, be = self.pipeline, self.backend
        if pl is not None:
            link = be.counters() if be is not None else self.last_link
            losses = int(link.get('lost_samples', 0)) + int(link.get('corrupt_frames', 0))
            t0, s0, l0, p0 = self.window
            dt = max(now - t0, 1e-9)
            d_samples, d_losses = pl.stats.samples - s0, losses - l0
            self.window = (now, pl.stats.samples, losses, self.published)
            values.update({
                'backend': be.name if be is not None else self.params.get('backend'),
                'sensor': f'{self.cal.serial_number} ({self.cal.date})', 'calibration_file': self.cal.source,
                'sample_rate_hz': d_samples / dt, 'publish_rate_hz': (self.published - p0) / dt,
                'samples': pl.stats.samples, 'published': self.published, **link,
                'overrange_samples': pl.stats.overrange, 'last_force_n': pl.stats.last_force_n,
                'last_raw': pl.stats.last_raw, 'tare_offset_n': pl.offset_n, 'tares': pl.stats.tares,
                'tares_refused': pl.stats.tares_refused, 'filter': self.params.get('filter.type'),
                'dropped_before_active': self.dropped_before_active,
                'max_batch_gap_ms': self.max_gap_ns * 1e-6, 'reader_cpu_percent': self._reader_cpu_percent(),
                'stamp_latency_ms': pl.mapper.latency_ns * 1e-6, 'clock_resyncs': pl.mapper.resyncs})
            self.max_gap_ns = 0
            if self.state in ('inactive', 'active') and d_losses:
                frac = d_losses / max(d_samples + d_losses, 1)
                level = (DiagnosticStatus.ERROR if frac > self.get_parameter('max_loss_fraction').value
                         else DiagnosticStatus.WARN)
                text = f'{self.state}: {d_losses} samples lost or corrupt in the last {dt:.1f} s'
        if self.fault is not None:
            level, text = DiagnosticStatus.ERROR, f'fault: {self.fault}'
            values['fault'] = self.fault
        elif self.state == 'unconfigured' and self.last_error:
            level, text = DiagnosticStatus.ERROR, self.last_error
        self.diag.publish(level, text, values)


def main(args: list[str] | None = None) -> int:
    """``ros2 run force_sensor force_sensor``."""
    return run_nodes([ForceSensorNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
