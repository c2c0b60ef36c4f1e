"""A fake PI C-867 controller (written by us, not PI's) speaking GCS 2.0 over a pty and over TCP.

Enough of the C-867's GCS 2.0 for usm_driver and for pipython's ``GCSDevice``:
``*IDN?``, ``CSV?``, ``SAI?`` (``SAI? ALL``), ``ERR?``, ``SVO``/``SVO?``,
``SMO``/``SMO?``, ``MOV``/``MOV?``, ``POS?``, ``ONT?``, ``VEL``/``VEL?``,
``TMN?``/``TMX?``, ``STP``, ``HLT``, ``#24`` (stop all), ``#5`` (moving), ``#7``
(ready), ``#8`` (macro running), ``HLP?``, ``HPA?``, ``SPA?``/``SPA``, ``VER?``.
What pipython sends when it connects was found by reading its source
(``GCSDevice.__init__`` -> ``isgcs30`` -> ``CSV?``, then ``ERR?`` because of
its error check) and by experiment (``tests/test_usm_driver.py`` logs it).

Protocol as the controller has it: a command is one line ending in LF; single
control characters (``#24`` = chr(24), ``#5``, ``#7``, ``#8``) act at once, with
no LF. Answers end in LF; lines of a multi-line answer end in " LF" except the
last. A command the controller does not know sets error 2 and gets no answer
(a query then times out on the host, as with the real controller); bad
arguments set 1 (syntax), 15 (axis), 17 (out of range), 5 (MOV with servo
off), 7 (target outside TMN/TMX), 79 (SMO with servo on); ``STP``/``HLT``/
``#24`` set 10. ``ERR?`` answers the last error and clears it.

Error injection: ``FakeC867(error=code)`` starts with an error latched (as a
controller that was left in error before the host connected);
:meth:`FakeC867.inject_error` latches one while it runs (a fault the controller
detects on its own). Both are what the next ``ERR?`` answers, and it clears them,
as any other error.

Stage model (the M-663 behind the controller): open loop (``SVO 0``), the SMO
value drives ``x'' = T u - b x'`` with the identified eq. (48)'s T = 4940 mm/s^2/V
and b = 248.4 1/s (about 20 mm/s per volt, u = SMO / 32767 * 10 V); closed loop
(``SVO 1``) it moves to the ``MOV`` target at up to ``VEL``. Hard stops at
TMN/TMX. Integrated lazily on wall time (0.1 ms steps) whenever it is queried.

Wire time: with ``baud`` > 0 the fake waits 10 bits per byte of each command and
of each answer, as an RS-232 line at that rate would (a pty has no baud rate).

Standalone: ``python -m ear_force_fakes.fake_c867 --tcp 50000`` or ``--pty`` (prints the
slave device path; ``--link PATH`` also makes a symlink to it).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import sys
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from usm_driver.units import SMO_FULL_SCALE, volts_from_smo

AXIS = '1'
IDN = '(c)2026 usm_driver fake_c867 (not a PI product), C-867.fake, 0000000000, 0.1.0'
STOP_CHARS = {24: '#24', 5: '#5', 7: '#7', 8: '#8', 4: '#4'}

# GCS error codes the fake sets (numbers as pipython.gcserror has them).
E_SYNTAX = 1
E_UNKNOWN_COMMAND = 2
E_NO_SERVO = 5
E_POS_OUT_OF_LIMITS = 7
E_STOP = 10
E_INVALID_AXIS = 15
E_OUT_OF_RANGE = 17
E_UNKNOWN_PARAMETER = 54
E_OPENLOOP_WITH_SERVO_ON = 79


class GcsCommandError(Exception):
    """A command the controller rejects: carries the GCS error code it sets."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


@dataclass
class StageModel:
    """The M-663 stage: open-loop SMO drive (eq. (48) without its stiffness) or closed-loop MOV."""

    gain_mm_s2_per_v: float = 4940.0
    damping_per_s: float = 248.4
    stiffness_per_s2: float = 0.0
    """k of eq. (48) (202 1/s^2 identified); 0 by default: a bare stage. The fake rig uses 202."""
    tmn_mm: float = -9.5
    tmx_mm: float = 9.5
    velocity_mm_s: float = 10.0
    closed_loop_tau_s: float = 0.005
    x_mm: float = 0.0
    v_mm_s: float = 0.0
    step_s: float = 1e-4
    clock: Callable[[], float] = time.monotonic
    last_s: float = field(default=math.nan)

    def advance(self, smo: int, servo: bool, target_mm: float) -> None:
        """Integrate from the last call to now under the given drive."""
        now = self.clock()
        if math.isnan(self.last_s):
            self.last_s = now
            return
        dt = min(now - self.last_s, 0.5)        # a paused process does not integrate for ever
        self.last_s = now
        n = max(1, math.ceil(dt / self.step_s))
        h = dt / n
        u = volts_from_smo(smo)
        for _ in range(n):
            if servo:
                v = (target_mm - self.x_mm) / self.closed_loop_tau_s
                self.v_mm_s = max(-self.velocity_mm_s, min(self.velocity_mm_s, v))
            else:
                self.v_mm_s += h * (self.gain_mm_s2_per_v * u - self.damping_per_s * self.v_mm_s
                                    - self.stiffness_per_s2 * self.x_mm)
            self.x_mm += h * self.v_mm_s
            if self.x_mm < self.tmn_mm or self.x_mm > self.tmx_mm:
                self.x_mm = min(max(self.x_mm, self.tmn_mm), self.tmx_mm)
                self.v_mm_s = 0.0


# A few parameters (ID: (value, type, description)) for SPA?/HPA?; the real C-867 has hundreds.
# HPA? lines are "ID=<TAB>level<TAB>items<TAB>type<TAB>group<TAB>description" (pipython parses the type).
PARAMETERS: dict[int, tuple[str, str, str]] = {
    0x15: ('9.5', 'FLOAT', 'Maximum Travel In Positive Direction'),
    0x30: ('-9.5', 'FLOAT', 'Maximum Travel In Negative Direction'),
    0x0A: ('10', 'FLOAT', 'Maximum Closed-Loop Velocity'),
    0x0E: ('10000', 'INT', 'Numerator Of The Counts-Per-Physical-Unit Factor'),
    0x0F: ('1', 'INT', 'Denominator Of The Counts-Per-Physical-Unit Factor'),
    0x3C: ('M-663.465', 'CHAR', 'Stage Name'),
}


class FakeC867:
    """The controller's state and GCS interpreter, independent of the transport.

    Args:
        baud: emulate the wire time of an RS-232 line at this rate (0: none).
        stage: the stage model (default: the M-663 as above).
        error: a GCS error code latched before any host connects (0: none).
    """

    def __init__(self, baud: int = 0, stage: StageModel | None = None, error: int = 0) -> None:
        self.baud = baud
        self.stage = stage or StageModel()
        self.lock = threading.Lock()
        self.error = int(error)
        self.servo = False
        self.smo = 0
        self.target_mm = self.stage.x_mm
        self.log: list[str] = []
        """Every command received, in order (tests read it)."""
        self.counts: dict[str, int] = {}
        """Commands received per name ('SMO', 'POS?', '#24', ...)."""
        self.silent = False
        """Fault injection: True makes the controller stop answering (a hung controller, a cut RS-232 line)."""

    def inject_error(self, code: int) -> int:
        """Latch GCS error ``code`` now, as the controller does when it detects a fault on its own.

        The next ``ERR?`` answers it and clears it; a later error overwrites it (GCS keeps the
        last one). Returns the number of commands received so far (``len(log)``), so a test can
        look at what came after.
        """
        with self.lock:
            self.error = int(code)
            return len(self.log)

    def power_off(self) -> None:
        """The controller loses power: the drive stops (0 V, servo off) and no command is executed any more.

        One step under the lock: a command already past :meth:`execute`'s first check when the power
        goes waits for the lock and is then dropped, so no last SMO can drive the stage on (seen: the
        fake rig zeroed the drive, then a command in flight set it again, and the stage ran into the
        membrane at 0.18 V).
        """
        with self.lock:
            self.stage.advance(self.smo, self.servo, self.target_mm)
            self.smo, self.servo, self.silent = 0, False, True

    # -- parsing ------------------------------------------------------------------------------
    def feed(self, buffer: bytearray) -> bytes:
        """Consume complete commands from ``buffer`` (in place); returns the answers to send."""
        out = bytearray()
        while buffer:
            first = buffer[0]
            if first in STOP_CHARS:
                del buffer[0]
                out += self.execute(STOP_CHARS[first])
                continue
            if first in (10, 13):
                del buffer[0]
                continue
            end = buffer.find(b'\n')
            if end < 0:
                break
            line = bytes(buffer[:end]).decode('cp1252', errors='replace').strip()
            del buffer[:end + 1]
            if line:
                out += self.execute(line)
        return bytes(out)

    def _wire(self, nbytes: int) -> None:
        if self.baud > 0 and nbytes:
            time.sleep(nbytes * 10.0 / self.baud)

    def execute(self, line: str) -> bytes:
        """Run one command; returns its answer (b'' for a set command or an unknown one)."""
        if self.silent:
            return b''
        self._wire(len(line) + (0 if line.startswith('#') else 1))
        parts = line.split()
        name = parts[0].upper() if not line.startswith('#') else line
        args = parts[1:] if not line.startswith('#') else []
        with self.lock:
            if self.silent:          # silenced while this command waited for the lock (power_off)
                return b''
            self.log.append(line)
            self.counts[name] = self.counts.get(name, 0) + 1
            self.stage.advance(self.smo, self.servo, self.target_mm)
            handler = self.COMMANDS.get(name)
            if handler is None:
                self.error = E_UNKNOWN_COMMAND
                return b''
            try:
                answer = handler(self, args)
            except GcsCommandError as exc:
                self.error = exc.code
                answer = None
        if answer is None:
            return b''
        data = answer.encode('cp1252')
        self._wire(len(data))
        return data

    # -- helpers ------------------------------------------------------------------------------
    @staticmethod
    def _axes(args: list[str]) -> list[str]:
        for a in args:
            if a != AXIS:
                raise GcsCommandError(E_INVALID_AXIS)
        return args or [AXIS]

    @staticmethod
    def _pairs(args: list[str]) -> list[tuple[str, str]]:
        if not args or len(args) % 2:
            raise GcsCommandError(E_SYNTAX)
        pairs = list(zip(args[::2], args[1::2], strict=True))
        for axis, _ in pairs:
            if axis != AXIS:
                raise GcsCommandError(E_INVALID_AXIS)
        return pairs

    @staticmethod
    def _number(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise GcsCommandError(E_SYNTAX) from None
        if not math.isfinite(value):
            raise GcsCommandError(E_SYNTAX)
        return value

    @staticmethod
    def _lines(items: list[str]) -> str:
        return ' \n'.join(items) + '\n'

    def _per_axis(self, args: list[str], value: Callable[[], str]) -> str:
        return self._lines([f'{a}={value()}' for a in self._axes(args)])

    def _stop(self) -> None:
        """STP/HLT/#24: motion stops, open-loop output 0, target = position; error 10."""
        self.smo = 0
        self.target_mm = self.stage.x_mm
        self.stage.v_mm_s = 0.0
        self.error = E_STOP

    # -- commands -----------------------------------------------------------------------------
    def _idn(self, args: list[str]) -> str:
        return IDN + '\n'

    def _csv(self, args: list[str]) -> str:
        return '2.0\n'

    def _sai(self, args: list[str]) -> str:
        if args and args != ['ALL']:
            raise GcsCommandError(E_SYNTAX)
        return AXIS + '\n'

    def _err(self, args: list[str]) -> str:
        err, self.error = self.error, 0
        return f'{err}\n'

    def _svo(self, args: list[str]) -> None:
        pairs = self._pairs(args)
        values = [v for _, v in pairs]
        if any(v not in ('0', '1') for v in values):
            raise GcsCommandError(E_SYNTAX)
        self.servo = values[-1] == '1'
        self.smo = 0
        self.target_mm = self.stage.x_mm
        return None

    def _qsvo(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: '1' if self.servo else '0')

    def _smo(self, args: list[str]) -> None:
        pairs = self._pairs(args)
        try:
            value = int(pairs[-1][1])
        except ValueError:
            raise GcsCommandError(E_SYNTAX) from None
        if abs(value) > SMO_FULL_SCALE:
            raise GcsCommandError(E_OUT_OF_RANGE)
        if self.servo:
            raise GcsCommandError(E_OPENLOOP_WITH_SERVO_ON)
        self.smo = value
        return None

    def _qsmo(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: str(self.smo))

    def _mov(self, args: list[str]) -> None:
        pairs = self._pairs(args)
        target = self._number(pairs[-1][1])
        if not self.servo:
            raise GcsCommandError(E_NO_SERVO)
        if not self.stage.tmn_mm <= target <= self.stage.tmx_mm:
            raise GcsCommandError(E_POS_OUT_OF_LIMITS)
        self.target_mm = target
        return None

    def _qmov(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: f'{self.target_mm:.7f}')

    def _qpos(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: f'{self.stage.x_mm:.7f}')

    def _qont(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: '1' if abs(self.stage.x_mm - self.target_mm) < 1e-3 else '0')

    def _vel(self, args: list[str]) -> None:
        pairs = self._pairs(args)
        value = self._number(pairs[-1][1])
        if value <= 0 or value > 250.0:
            raise GcsCommandError(E_OUT_OF_RANGE)
        self.stage.velocity_mm_s = value
        return None

    def _qvel(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: f'{self.stage.velocity_mm_s:.7f}')

    def _qtmn(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: f'{self.stage.tmn_mm:.7f}')

    def _qtmx(self, args: list[str]) -> str:
        return self._per_axis(args, lambda: f'{self.stage.tmx_mm:.7f}')

    def _stp(self, args: list[str]) -> None:
        if args:
            raise GcsCommandError(E_SYNTAX)
        self._stop()
        return None

    def _hlt(self, args: list[str]) -> None:
        self._axes(args)
        self._stop()
        return None

    def _stop_all(self, args: list[str]) -> None:
        self._stop()
        return None

    def _moving(self, args: list[str]) -> str:
        return ('1' if abs(self.stage.v_mm_s) > 1e-6 else '0') + '\n'

    def _ready(self, args: list[str]) -> str:
        return chr(177) + '\n'

    def _macro(self, args: list[str]) -> str:
        return '0\n'

    def _status(self, args: list[str]) -> str:
        return '0x0000\n'

    def _hlp(self, args: list[str]) -> str:
        names = sorted(k for k in self.COMMANDS if not k.startswith('#'))
        return self._lines(['The following commands are available (usm_driver fake_c867):', *names, 'end of help'])

    def _hpa(self, args: list[str]) -> str:
        lines = ['The following parameters are valid:']
        lines += [f'0x{pid:X}=\t0\t1\t{kind}\tfake\t{desc}' for pid, (_, kind, desc) in PARAMETERS.items()]
        return self._lines(lines + ['end of help'])

    def _param(self, text: str) -> int:
        try:
            pid = int(text, 0)
        except ValueError:
            raise GcsCommandError(E_SYNTAX) from None
        if pid not in PARAMETERS:
            raise GcsCommandError(E_UNKNOWN_PARAMETER)
        return pid

    def _qspa(self, args: list[str]) -> str:
        if len(args) % 2:
            raise GcsCommandError(E_SYNTAX)
        pairs = list(zip(args[::2], args[1::2], strict=True)) or [(AXIS, f'0x{p:X}') for p in PARAMETERS]
        lines = []
        for axis, text in pairs:
            self._axes([axis])
            pid = self._param(text)
            lines.append(f'{axis} 0x{pid:X}={PARAMETERS[pid][0]}')
        return self._lines(lines)

    def _spa(self, args: list[str]) -> None:
        if not args or len(args) % 3:
            raise GcsCommandError(E_SYNTAX)
        for i in range(0, len(args), 3):
            self._axes([args[i]])
            pid = self._param(args[i + 1])
            PARAMETERS[pid] = (args[i + 2], *PARAMETERS[pid][1:])
        return None

    def _ver(self, args: list[str]) -> str:
        return 'FW_ARM: V0.1.0 (usm_driver fake_c867)\n'

    COMMANDS: dict[str, Callable[[FakeC867, list[str]], str | None]] = {
        '*IDN?': _idn, 'CSV?': _csv, 'SAI?': _sai, 'ERR?': _err, 'SVO': _svo, 'SVO?': _qsvo,
        'SMO': _smo, 'SMO?': _qsmo, 'MOV': _mov, 'MOV?': _qmov, 'POS?': _qpos, 'ONT?': _qont,
        'VEL': _vel, 'VEL?': _qvel, 'TMN?': _qtmn, 'TMX?': _qtmx, 'STP': _stp, 'HLT': _hlt,
        '#24': _stop_all, '#5': _moving, '#7': _ready, '#8': _macro, '#4': _status, 'HLP?': _hlp,
        'HPA?': _hpa, 'SPA?': _qspa, 'SPA': _spa, 'VER?': _ver,
    }


class _Transport:
    """A thread serving one FakeC867 over some byte stream."""

    def __init__(self, fake: FakeC867) -> None:
        self.fake = fake
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> _Transport:
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Stop serving and close the connection (what a controller losing power looks like)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def __enter__(self) -> _Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PtyTransport(_Transport):
    """The fake on a pseudo-terminal: open :attr:`path` as a serial port (pipython's PISerial)."""

    def __init__(self, fake: FakeC867) -> None:
        super().__init__(fake)
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)      # no echo, no line discipline: a serial line, byte for byte
        self.path = os.ttyname(self._slave)

    def _run(self) -> None:
        buffer = bytearray()
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([self.master], [], [], 0.05)
                if not ready:
                    continue
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    break
                buffer += data
                answer = self.fake.feed(buffer)
                if answer:
                    os.write(self.master, answer)
        finally:
            for fd in (self.master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class TcpTransport(_Transport):
    """The fake on a TCP port (pipython's PISocket), one client at a time; port 0 picks a free one."""

    def __init__(self, fake: FakeC867, port: int = 0, host: str = '127.0.0.1') -> None:
        super().__init__(fake)
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.host, self.port = self.server.getsockname()[:2]

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([self.server], [], [], 0.05)
                if ready:
                    conn, _ = self.server.accept()
                    self._serve(conn)
        finally:
            self.server.close()

    def _serve(self, conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        buffer = bytearray()
        with conn:
            while not self._stop.is_set():
                ready, _, _ = select.select([conn], [], [], 0.05)
                if not ready:
                    continue
                try:
                    data = conn.recv(4096)
                except OSError:
                    return
                if not data:
                    return
                buffer += data
                answer = self.fake.feed(buffer)
                if answer:
                    try:
                        conn.sendall(answer)
                    except OSError:
                        return


def main(argv: list[str] | None = None) -> int:
    """``python -m ear_force_fakes.fake_c867 --tcp PORT | --pty [--link PATH] [--baud N]``."""
    ap = argparse.ArgumentParser(prog='python -m ear_force_fakes.fake_c867', description=__doc__.split('\n')[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument('--tcp', type=int, metavar='PORT', help='serve on 127.0.0.1:PORT (0: a free port)')
    where.add_argument('--pty', action='store_true', help='serve on a pseudo-terminal; prints its path')
    ap.add_argument('--host', default='127.0.0.1', help='TCP address to bind (default 127.0.0.1)')
    ap.add_argument('--link', help='with --pty: also make this symlink to the slave device')
    ap.add_argument('--baud', type=int, default=None,
                    help='emulate the wire time of RS-232 at this rate (default: 115200 for --pty, 0 for --tcp)')
    args = ap.parse_args(argv)
    baud = args.baud if args.baud is not None else (115200 if args.pty else 0)
    fake = FakeC867(baud=baud)
    if args.pty:
        transport: _Transport = PtyTransport(fake)
        where_text = transport.path
        if args.link:
            if os.path.islink(args.link):
                os.unlink(args.link)
            os.symlink(transport.path, args.link)
            where_text += f' (link {args.link})'
    else:
        transport = TcpTransport(fake, args.tcp, args.host)
        where_text = f'tcp {transport.host}:{transport.port}'
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    transport.start()
    wire = f'{baud} baud' if baud else 'none'
    print(f'fake C-867 ready on {where_text}, wire time: {wire}', flush=True)
    while not stop.is_set() and transport._thread is not None and transport._thread.is_alive():
        stop.wait(0.2)
    transport.close()
    if args.pty and args.link and os.path.islink(args.link):
        os.unlink(args.link)
    print(f'fake C-867 stopped; commands received: {fake.counts}', file=sys.stderr, flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
