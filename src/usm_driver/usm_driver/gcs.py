"""The C-867 over GCS 2.0 with PI's pipython: connect, identify, limits, open/closed-loop output, stop.

Only pipython's pure-Python gateways are used (no PI GCS DLL):
``PISerial`` for RS-232 and for USB (the C-867's USB port appears as a virtual
serial port, ``/dev/ttyUSB*`` on Linux: unverified with a real controller), and
``PISocket`` for TCP/IP; by default as :class:`WaitingSerial` / :class:`WaitingSocket`,
subclasses whose ``read()`` blocks for data instead of returning at once (pipython
then spins a core per link while it waits for an answer). pipython's ``GCSDevice`` sends ``CSV?`` (and, with its
error check, ``ERR?``) when it is created on a connected gateway.

Controller errors are never swallowed:

* At connect, ``ERR?`` is sent on the raw gateway *before* pipython's ``GCSDevice``
  sees the link. pipython 2.11.0.6 cannot be trusted with it: ``GCSDevice`` sends
  ``CSV?`` with its error check, the ``ERR?`` that follows raises the latched error,
  and ``isgcs30()`` catches that ``GCSError`` and drops it (then asks ``*IDN?``), so
  the error is read, cleared on the controller and lost. A non-zero code refuses the
  connect (:class:`ControllerReportsError`, the code and PI's text), except the codes in
  ``connect_ok_codes`` (default: 10, "stopped by command", which every stop leaves,
  this driver's own ``#24`` at shutdown included). ``ERR?`` once more after
  identification catches what identification itself set.
* In the loop, with ``errcheck`` off, :class:`GcsBackend` sends ``ERR?`` at least every
  ``errcheck_period_s`` (default 0.1 s); a non-zero code raises :class:`ControllerReportsError`,
  which the Driver treats as a fault of the loop (``#24``, servo off, 0 V, close). Error 10
  right after a stop the driver sent itself (``HLT``, ``#24``) is expected and passes.

Round trips: with ``errcheck`` on (pipython's default) every command is followed
by ``ERR?``, doubling the round trips. At 115200 baud a ``POS? 1`` round trip is
about 19 bytes = 1.65 ms of wire time alone, so a poll loop of ``SMO`` + ``POS?``
cannot reach 1 kHz; :class:`GcsBackend` measures what it reaches.

Two pipython 2.11.0.6 quirks handled in :meth:`GcsController.close`: gateways
keep their connection callbacks in a *class-level* list and ``GCSDevice.close()``
does not remove its own, so a closed device would react to the next gateway's
connection (and fail on its closed port): it is unregistered first. And
``GCSDevice.__del__`` closes again, which ``PISocket`` does not survive: the
gateway's second close is made a no-op.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pipython import GCSError
from pipython.pidevice.interfaces.pigateway import PI_CONTROLLER_CODEPAGE
from pipython.pidevice.interfaces.piserial import PISerial
from pipython.pidevice.interfaces.pisocket import PISocket

from .units import gcs_from_m, m_from_gcs, smo_from_volts


class WaitingSerial(PISerial):
    """pipython's PISerial, but a read waits for the first byte instead of spinning.

    pipython's answer loop calls ``read()`` until a reply is complete, and PISerial's
    ``read()`` returns at once (``read_all``): the host spins a core and holds the GIL
    while it waits. Here ``read()`` blocks in the OS (up to the port timeout) for the
    first byte, then takes the rest. The GCS protocol is still pipython's.
    """

    def read(self) -> str:
        """The bytes that have arrived, waiting for at least one (or the timeout)."""
        first = self._ser.read(1)
        data = first + self._ser.read_all() if first else b''
        return data.decode(encoding=PI_CONTROLLER_CODEPAGE, errors='ignore')


class WaitingSocket(PISocket):
    """pipython's PISocket, but a read waits in ``select`` for data instead of spinning (see WaitingSerial)."""

    def read(self) -> str:
        """The bytes that have arrived, waiting for some (or the timeout).

        Raises:
            ConnectionError: the controller closed the connection (readable, but no data).
        """
        ready, _, _ = select.select([self._socket], [], [], self._timeout / 1000.0)
        if not ready:
            return ''
        data = self._socket.recv(2048)
        if not data:
            raise ConnectionError(f'{self}: the controller closed the TCP connection')
        return data.decode(encoding=PI_CONTROLLER_CODEPAGE, errors='ignore')


INTERFACES = ('serial', 'tcp')
MODES = ('smo', 'mov')
E_STOP = 10          # GCS error 10: "Controller was stopped by command" (set by STP, HLT, #24)


ERRCHECK_PERIOD_S = 0.1
"""Default of :class:`GcsBackend`'s ``errcheck_period_s``: ERR? at least this often with errcheck off [s]."""


class ControllerError(RuntimeError):
    """The controller cannot be used: wrong device, no answer, a GCS error; the message says which."""


class ControllerReportsError(ControllerError):
    """The controller reports an error on ``ERR?``; :attr:`code` is the GCS error code."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def gcs_error_text(code: int) -> str:
    """PI's text for a GCS error code, from pipython's table ('' if pipython has none).

    >>> gcs_error_text(7)
    'Position out of limits'
    """
    text = str(GCSError(code)).strip()
    suffix = f' {code}'
    if text.endswith(suffix):
        text = text[:-len(suffix)].strip()
    return '' if text == str(code) else text


def describe_error(code: int) -> str:
    """``error 7 (Position out of limits)``, or ``error 9999 (pipython has no text for it)``."""
    return f'error {code} ({gcs_error_text(code) or "pipython has no text for it"})'


@dataclass(frozen=True)
class ControllerInfo:
    """What configure learned from the controller."""

    idn: str
    gcs_version: float
    axis: str
    tmn_mm: float
    tmx_mm: float
    velocity_mm_s: float
    error_at_connect: int = 0
    """The code ERR? gave at connect (0, or one of ``connect_ok_codes``: a refused one never gets here)."""

    def as_dict(self) -> dict[str, Any]:
        """For diagnostics and logs."""
        return {'idn': self.idn, 'gcs_version': self.gcs_version, 'axis': self.axis, 'tmn_mm': self.tmn_mm,
                'tmx_mm': self.tmx_mm, 'velocity_mm_s': self.velocity_mm_s,
                'error_at_connect': self.error_at_connect}


class GcsController:
    """One C-867 axis over pipython.

    Args:
        interface: 'serial' (RS-232 or the USB virtual port) or 'tcp'.
        port: serial device path (serial) or TCP port number as text (tcp).
        baud: serial baud rate (the C-867 default is 115200).
        host: TCP host (tcp).
        timeout_ms: how long pipython waits for an answer; also how long a dead link
            takes to be noticed when nothing fails faster.
        errcheck: pipython's error check (an ``ERR?`` after every command).
        axis: the axis to drive ('' = the first of ``SAI?``).
        expect_idn: a text ``*IDN?`` must contain ('' = accept any).
        wait: read answers with :class:`WaitingSerial` / :class:`WaitingSocket` (block, do not
            spin); False: pipython's own PISerial / PISocket.
        connect_ok_codes: GCS error codes latched at connect that do not refuse it. Default
            (10,): "controller was stopped by command" is what every ``STP``/``HLT``/``#24``
            leaves, this driver's own stop at shutdown included (sent without error check);
            it means stopped, output 0. ``()`` refuses every non-zero code.
    """

    def __init__(self, interface: str, port: str, baud: int = 115200, host: str = '127.0.0.1',
                 timeout_ms: int = 100, errcheck: bool = True, axis: str = '', expect_idn: str = 'C-867',
                 wait: bool = True, connect_ok_codes: tuple[int, ...] = (E_STOP,)) -> None:
        if interface not in INTERFACES:
            raise ValueError(f'gcs interface = {interface!r} is unknown; allowed: {", ".join(INTERFACES)}')
        self.interface, self.port, self.baud, self.host = interface, port, baud, host
        self.timeout_ms, self.errcheck, self.axis, self.expect_idn = timeout_ms, errcheck, axis, expect_idn
        self.wait = wait
        self.connect_ok_codes = tuple(int(c) for c in connect_ok_codes)
        self.dev: Any = None
        self.info: ControllerInfo | None = None
        self._stop_sent = False        # HLT/#24 sent since the last ERR? (they set error 10)

    @property
    def where(self) -> str:
        """The connection as text."""
        return f'{self.host}:{self.port}' if self.interface == 'tcp' else f'{self.port} @ {self.baud} baud'

    def connect(self) -> ControllerInfo:
        """Open the connection, check ``ERR?``, identify (``*IDN?``, ``CSV?``), read the limits, ``ERR?`` again.

        ``ERR?`` goes out on the raw gateway before pipython's ``GCSDevice`` is created, which
        would otherwise read and drop a latched error (module doc). Nothing moves.

        Raises:
            ControllerReportsError: the controller holds an error (not in ``connect_ok_codes``).
            ControllerError: no connection, not the expected controller, or no answer.
        """
        from pipython import GCSDevice

        gateways = {'tcp': (WaitingSocket, PISocket), 'serial': (WaitingSerial, PISerial)}[self.interface]
        try:
            if self.interface == 'tcp':
                gateway = gateways[0 if self.wait else 1](self.host, int(self.port))
            else:
                gateway = gateways[0 if self.wait else 1](self.port, self.baud)
        except (OSError, ValueError) as exc:
            raise ControllerError(f'C-867 at {self.where}: cannot connect ({exc})') from None
        try:
            latched = self._raw_error(gateway)
        except Exception as exc:  # noqa: BLE001 - no answer, a dead port, an answer that is no number
            _close_gateway(gateway)
            if isinstance(exc, ControllerError):
                raise
            raise ControllerError(f'C-867 at {self.where}: ERR? at connect failed ({exc!r})') from None
        if latched and latched not in self.connect_ok_codes:
            _close_gateway(gateway)
            raise ControllerReportsError(latched, f'C-867 at {self.where}: {describe_error(latched)} is latched on '
                                         'the controller at connect; refusing to configure. Find its cause (ERR? '
                                         'has now cleared it on the controller), then configure again')
        try:
            self.dev = GCSDevice(gateway=gateway)
            self.dev.timeout = self.timeout_ms
            self.dev.errcheck = self.errcheck
            idn = self.dev.qIDN().strip()
            if self.expect_idn and self.expect_idn not in idn:
                raise ControllerError(f'{self.where} answers *IDN? with {idn!r}, which does not name '
                                      f'{self.expect_idn!r}; refusing to drive it')
            csv = float(self.dev.qCSV())
            axes = list(self.dev.qSAI())
            axis = self.axis or (axes[0] if axes else '')
            if axis not in axes:
                raise ControllerError(f'{self.where}: axis {axis!r} is not among SAI? {axes}')
            self.axis = axis
            tmn = float(self.dev.qTMN(axis)[axis])
            tmx = float(self.dev.qTMX(axis)[axis])
            vel = float(self.dev.qVEL(axis)[axis])
            after = int(self.dev.qERR())
            if after:
                raise ControllerReportsError(after, f'C-867 at {self.where}: {describe_error(after)} on ERR? '
                                             'after identification; refusing to configure')
        except ControllerError:
            self.close()
            raise
        except Exception as exc:  # noqa: BLE001 - pipython raises GCSError, OSError, serial errors
            self.close()
            raise ControllerError(f'C-867 at {self.where}: identify failed ({exc!r})') from None
        self._stop_sent = False
        self.info = ControllerInfo(idn, csv, axis, tmn, tmx, vel, latched)
        return self.info

    def _raw_error(self, gateway: Any) -> int:
        """``ERR?`` on the bare gateway (no pipython GCSDevice yet): the code latched on the controller.

        Raises:
            ControllerError: no complete answer within ``timeout_ms``, or one that is not a number.
        """
        gateway.settimeout(self.timeout_ms)
        gateway.send('ERR?\n')
        deadline = time.monotonic() + self.timeout_ms / 1000.0
        answer = ''
        while '\n' not in answer:
            if time.monotonic() > deadline:
                raise ControllerError(f'C-867 at {self.where}: no answer to ERR? at connect within '
                                      f'{self.timeout_ms} ms (gcs.timeout_ms)')
            chunk = gateway.read()
            if not chunk:
                time.sleep(0.001)      # pipython's own gateways return at once: do not spin
            answer += chunk
        line = answer.split('\n', 1)[0].strip()
        try:
            return int(line)
        except ValueError:
            raise ControllerError(f'C-867 at {self.where}: answers ERR? at connect with {line!r}, not an error '
                                  'code; is this a GCS controller?') from None

    def check_error(self) -> int:
        """``ERR?`` now: 0, or error 10 just after a stop this driver sent (expected); anything else raises.

        Returns:
            The code read (0 or 10).

        Raises:
            ControllerReportsError: the controller reports an error (the message names it and PI's text).
        """
        code = int(self.dev.qERR())
        stopped, self._stop_sent = self._stop_sent, False
        if code == 0 or (code == E_STOP and stopped):
            return code
        raise ControllerReportsError(code, f'C-867 at {self.where} reports {describe_error(code)} on ERR?')

    # -- motion -------------------------------------------------------------------------------
    def servo(self, on: bool) -> None:
        """``SVO axis 0|1``."""
        self.dev.SVO(self.axis, bool(on))

    def smo(self, voltage_v: float) -> None:
        """Open-loop control value equivalent to ``voltage_v`` (``SMO axis counts``)."""
        self.dev.SMO(self.axis, smo_from_volts(voltage_v))

    def mov(self, target_mm: float) -> None:
        """Closed-loop target (``MOV axis mm``)."""
        self.dev.MOV(self.axis, float(target_mm))

    def position_mm(self) -> float:
        """``POS? axis`` [mm]."""
        return float(self.dev.qPOS(self.axis)[self.axis])

    def halt(self) -> None:
        """``HLT axis``: stop this axis (error 10, which it sets, is masked, also by :meth:`check_error`)."""
        self._stop_sent = True
        self.dev.HLT(self.axis, noraise=True)

    def stop_all(self) -> None:
        """``#24``: stop all axes at once (error 10 masked, also by :meth:`check_error`)."""
        self._stop_sent = True
        self.dev.StopAll(noraise=True)

    def close(self) -> None:
        """Close the connection (best effort: the link may already be dead)."""
        dev, self.dev = self.dev, None
        if dev is not None:
            close_device(dev)


def _close_gateway(gateway: Any) -> None:
    """Close a bare pipython gateway (no GCSDevice on it yet), best effort."""
    try:
        gateway.close()
    except Exception:  # noqa: BLE001
        pass
    gateway.close = gateway.unload = lambda: None


def close_device(dev: Any) -> None:
    """Close a pipython ``GCSDevice`` once and for all, around two pipython 2.11.0.6 quirks (module doc)."""
    try:
        from pipython.pidevice.interfaces.pigateway import PIGateway

        PIGateway.unregister_connection_status_changed_callback(dev.connection_status_changed)
    except Exception:  # noqa: BLE001
        pass
    try:
        dev.close()
    except Exception:  # noqa: BLE001 - a dead socket or pty fails to close; nothing left to do
        pass
    # GCSDevice.__del__ closes again, and PISocket.close() fails on a closed socket.
    gateway = getattr(dev.gcsdevice, 'dll', None)
    if gateway is not None:
        gateway.close = gateway.unload = lambda: None


class GcsBackend:
    """The ``gcs`` command path: GCS only, polled as fast as the link allows (not 1 kHz).

    ``mode`` 'smo': servo off (``SVO 0``), the command's voltage as the open-loop
    control value (``SMO``). 'mov': servo on (``SVO 1``), the voltage integrated
    into a streamed closed-loop target, ``target += mov_gain * v * dt`` (the
    stage then moves at about ``mov_gain`` mm/s per volt, like the analog input's
    velocity-like response), clipped to TMN/TMX. Position by ``POS?``.

    Args:
        controller: the connected-on-open controller.
        mode: 'smo' or 'mov'.
        zero_mm: GCS position that is 0 m on the ROS side (None: the position at open).
        sign: +1 or -1, so that positive is towards the membrane; it flips the drive too
            (controller output = sign * the command's voltage), so a positive command still
            moves towards the membrane.
        mov_gain_mm_s_per_v: 'mov' mode only.
        errcheck_period_s: with the controller's ``errcheck`` off, :meth:`read` sends ``ERR?``
            when this long has passed since the last one (0: every poll); a non-zero code is a
            :class:`ControllerReportsError`, a fault of the loop. With ``errcheck`` on, pipython
            already reads ``ERR?`` after every command and nothing is added.
        clock: monotonic clock [s] for ``errcheck_period_s`` (tests pass their own).
    """

    name = 'gcs'
    self_paced = False

    def __init__(self, controller: GcsController, mode: str = 'smo', zero_mm: float | None = None, sign: int = 1,
                 mov_gain_mm_s_per_v: float = 19.9, errcheck_period_s: float = ERRCHECK_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if mode not in MODES:
            raise ValueError(f'gcs mode = {mode!r} is unknown; allowed: {", ".join(MODES)}')
        if not 0.0 <= errcheck_period_s < float('inf'):
            raise ValueError(f'gcs errcheck_period_s = {errcheck_period_s!r} s must be finite and >= 0 '
                             '(0: ERR? on every poll)')
        self.ctl, self.mode, self.zero_mm, self.sign = controller, mode, zero_mm, sign
        self.mov_gain = mov_gain_mm_s_per_v
        self.errcheck_period_s = float(errcheck_period_s)
        self.clock = clock
        self._next_errcheck_s: float | None = None
        self.errchecks = 0
        """Periodic ERR? queries sent (with errcheck off)."""
        self._target_mm = 0.0
        self._last_write_s: float | None = None
        self._enabled = False

    def open(self) -> dict[str, Any]:
        """Connect and identify; nothing moves (servo off, output 0)."""
        info = self.ctl.connect()
        self._next_errcheck_s = None
        self.ctl.servo(False)
        if self.zero_mm is None:
            self.zero_mm = self.ctl.position_mm()
        return {**info.as_dict(), 'zero_mm': self.zero_mm, 'mode': self.mode}

    def travel_m(self) -> tuple[float, float]:
        """The controller's travel (TMN?, TMX?) as ROS positions [m], low first."""
        info = self.ctl.info
        a, b = (m_from_gcs(v, self.zero_mm, self.sign) for v in (info.tmn_mm, info.tmx_mm))
        return min(a, b), max(a, b)

    def read(self) -> float:
        """The stage position [m]; first ``ERR?`` if ``errcheck_period_s`` has passed (errcheck off).

        Raises:
            ControllerReportsError: the controller reports an error.
        """
        if not self.ctl.errcheck:
            now = self.clock()
            if self._next_errcheck_s is None or now >= self._next_errcheck_s:
                self._next_errcheck_s = now + self.errcheck_period_s
                self.errchecks += 1
                self.ctl.check_error()
        return m_from_gcs(self.ctl.position_mm(), self.zero_mm, self.sign)

    def enable(self) -> None:
        """Accept outputs: 'smo' servo off and 0; 'mov' servo on with the target at the position."""
        if self.mode == 'smo':
            self.ctl.servo(False)
            self.ctl.smo(0.0)
        else:
            self.ctl.servo(True)
            self._target_mm = self.ctl.position_mm()
            self.ctl.mov(self._target_mm)
        self._last_write_s = None
        self._enabled = True

    def write(self, voltage_v: float) -> None:
        """Apply the output voltage (inactive: only 0 V is ever written, as SMO 0 or a held target)."""
        now = time.monotonic()
        if self.mode == 'smo':
            self.ctl.smo(self.sign * voltage_v if self._enabled else 0.0)
        elif self._enabled:
            dt = 0.0 if self._last_write_s is None else min(now - self._last_write_s, 0.05)
            if voltage_v != 0.0 and dt > 0.0:
                info = self.ctl.info
                step = self.sign * self.mov_gain * voltage_v * dt
                self._target_mm = min(max(self._target_mm + step, info.tmn_mm), info.tmx_mm)
                self.ctl.mov(self._target_mm)
        self._last_write_s = now

    def disable(self) -> None:
        """Halt and output 0 (deactivate): SMO 0 / HLT; then servo off."""
        self._enabled = False
        if self.mode == 'smo':
            self.ctl.smo(0.0)
        else:
            self.ctl.halt()
        self.ctl.servo(False)

    def estop(self) -> None:
        """``#24`` at once, then servo off and output 0 (open loop: SMO 0)."""
        self._enabled = self.mode == 'smo' and self._enabled   # the open-loop retract may follow
        self.ctl.stop_all()
        self.ctl.servo(False)
        self.ctl.smo(0.0)

    def stop(self) -> None:
        """Error/shutdown: ``#24``, servo off, output 0 (each step best effort).

        Sent without pipython's error check: no step waits for an answer, so a dead or
        silent link does not hold the stop up for a timeout per step.
        """
        self._enabled = False
        if self.ctl.dev is not None:
            self.ctl.dev.errcheck = False
        for step in (self.ctl.stop_all, lambda: self.ctl.servo(False), lambda: self.ctl.smo(0.0)):
            try:
                step()
            except Exception:  # noqa: BLE001 - the link may be what failed
                pass

    def close(self) -> None:
        """Close the connection."""
        self.ctl.close()

    def gcs_from_ros_m(self, position_m: float) -> float:
        """A ROS position as the GCS position [mm] (for logs)."""
        return gcs_from_m(position_m, self.zero_mm or 0.0, self.sign)
