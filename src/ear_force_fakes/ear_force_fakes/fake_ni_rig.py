"""A fake NI rig for the daq path: the paper's wiring (AO -> C-867 analog input, encoder counter,
FS1500NS on an analog input, NI's hardware watchdog), played by one process around the simulated plant.

Usage::

    python -m ear_force_fakes.fake_ni_rig --socket /tmp/rig.sock [--tcp-port 0] [--seed 0]
    python -m ear_force_fakes.fake_ni_rig --socket /tmp/rig.sock --fault encoder_freeze   # to a running rig

What it plays:

* **the board's sample clock**, 1 kHz on absolute deadlines. Edges are never skipped: after a
  stall of the rig process the missed edges are run back to back (the plant's time stays the
  wall time; ``late edges`` counts them).
* **the plant**: :class:`membrane_sim.plant.Plant` with ``config/membrane_sim.yaml`` (eq. (2)
  with the sim's friction, disturbance, saturation and membrane), its own actuator delay set to 0:
  here the delay is the hardware's own, a hardware-timed single-point output written after edge k
  goes out at edge k + 1 and is held to k + 2.
* **the encoder counter** (``add_ci_lin_encoder_chan``): X4 counts of the stage position at
  ``--encoder-resolution-m`` per count.
* **the FS1500NS on an AI channel**: the plant's measured force through the unit's calibration
  (``--calibration``, the file the force_sensor node loads) to amplifier volts, quantised to a
  16-bit +-10 V input and clipped at its range, as DAQmx does.
* **the watchdog** (``system.WatchdogTask``): armed by its ``start``, reset by ``reset_timer``; not
  reset for its timeout, the output goes to 0 V at the next edge and stays there until the watchdog
  is stopped (writes then fail with DAQmx -200678). Each expiry is printed with the time since the
  last reset: the reaction time a test measures.
* **the C-867 behind the analog input**, for the driver's GCS supervision: a :class:`FakeC867`
  on TCP whose position mirrors the plant's; ``#24``/``STP``/``HLT`` cut its analog input (0 V
  on the stage) until the watchdog is next started (the driver's activate). Whether a real C-867
  takes its analog input back after ``#24`` without a GCS command is not known here: check on the
  controller (docs/usm_driver.md).

Faults (``--fault NAME`` to a running rig, or :func:`send_fault`): ``encoder_freeze`` (the counter
keeps its last count: a cut encoder cable), ``force_saturate`` (the AI reads the top of its range),
``force_open`` (the bridge opens: the amplifier reads its zero, about 0 N, with its noise, while the
tool may still press), ``clear`` (all off). Each prints ``event: fault NAME t=<monotonic>``.

Wire format (AF_UNIX stream; fixed records, little-endian): a client sends 16-byte records
``(op u8, 7 pad, value f64)`` (:data:`RECORD`), the first one ``OP_HELLO`` with its role; the rig
sends 16-byte records ``(k i64, value f64)`` (:data:`SAMPLE`): per edge k the count (counter
clients) or the volts (AI clients); a negative k is an event (:data:`SAMPLE_EXPIRED`). The client side
is :mod:`ear_force_fakes.fake_nidaqmx`.

A test and demonstration tool: its numbers say nothing about the real device's.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ENV = 'EAR_FORCE_FAKE_NI'
"""Environment variable with the rig's socket path, read by :mod:`ear_force_fakes.fake_nidaqmx`."""
RECORD = struct.Struct('<B7xd')
SAMPLE = struct.Struct('<qd')
OP_HELLO, OP_WRITE, OP_START, OP_RESET, OP_STOP, OP_FAULT = 1, 2, 3, 4, 5, 6
ROLE_AO, ROLE_CI, ROLE_AI, ROLE_WD, ROLE_CTL = 1, 2, 3, 4, 5
SAMPLE_EXPIRED = -1
FAULTS = ('clear', 'encoder_freeze', 'force_saturate', 'force_open')
AI_RANGE_V = 10.0
AI_BITS = 16
SO_SNDBUFFORCE = getattr(socket, 'SO_SNDBUFFORCE', 32)
MAX_BACKLOG_BYTES = 1 << 20
"""A client that has this much unread (about 65 s of samples) is dropped as dead."""


@dataclass
class Watchdog:
    """NI's AO watchdog as the rig keeps it (times in the rig's monotonic seconds)."""

    timeout_s: float = 0.0
    armed: bool = False
    last_reset_s: float = 0.0
    expired: bool = False
    expiries: list[float] = field(default_factory=list)
    """Time from the last reset to the edge that forced 0 V, per expiry [s]."""

    def start(self, timeout_s: float, now: float) -> None:
        self.timeout_s, self.armed, self.expired, self.last_reset_s = timeout_s, True, False, now

    def reset(self, now: float) -> None:
        if self.armed and not self.expired:
            self.last_reset_s = now

    def stop(self) -> None:
        self.armed = self.expired = False

    def check(self, now: float) -> bool:
        """True at the edge where it expires."""
        if self.armed and not self.expired and now - self.last_reset_s > self.timeout_s:
            self.expired = True
            self.expiries.append(now - self.last_reset_s)
            return True
        return False


class RigModel:
    """The board's physics per edge, without sockets or clocks (tests drive it directly).

    Args:
        plant: a :class:`membrane_sim.plant.Plant` whose actuator delay is 0.
        cal: the FS1500NS calibration (force_sensor.calibration.Calibration).
        encoder_resolution_m: metres per X4 count.
    """

    def __init__(self, plant: Any, cal: Any, encoder_resolution_m: float) -> None:
        self.plant, self.cal, self.res_m = plant, cal, encoder_resolution_m
        self.output_v = 0.0
        """What the AO puts out now (0 V while the watchdog has expired or the C-867 cut its input)."""
        self.written_v = 0.0
        """The last value the host wrote."""
        self.watchdog = Watchdog()
        self.analog_cut = False
        self.fault = 'clear'
        self._frozen_counts: float | None = None
        self._lsb = 2.0 * AI_RANGE_V / 2 ** AI_BITS
        self.k = 0

    def edge(self, now: float) -> tuple[float, float, bool]:
        """Edge k: sample the counter and the AI, latch the output, integrate to k + 1.

        Returns (counts, AI volts, whether the watchdog expired at this edge).
        """
        expired = self.watchdog.check(now)
        position_m, force_n = self.plant.measure()
        counts = float(math.floor(position_m / self.res_m + 0.5))
        if self.fault == 'encoder_freeze':
            if self._frozen_counts is None:
                self._frozen_counts = counts
            counts = self._frozen_counts
        else:
            self._frozen_counts = None
        if self.fault == 'force_saturate':
            volts = AI_RANGE_V
        else:
            if self.fault == 'force_open':   # the amplifier's zero with the sensor's noise, whatever the contact
                force_n -= float(self.plant.f_true)
            volts = float(self.cal.volts_from_newtons(force_n))
            volts = min(max(math.floor(volts / self._lsb + 0.5) * self._lsb, -AI_RANGE_V), AI_RANGE_V)
        blocked = self.watchdog.expired or self.analog_cut
        self.output_v = 0.0 if blocked else self.written_v
        self.plant.step(self.output_v)
        self.k += 1
        return counts, volts, expired


class _Client:
    def __init__(self, sock: socket.socket) -> None:
        self.sock, self.role, self.buf, self.out = sock, 0, bytearray(), bytearray()


class Rig:
    """The rig's sockets and sample clock around a :class:`RigModel`."""

    def __init__(self, model: RigModel, path: str, c867: Any = None) -> None:
        self.model, self.path, self.c867 = model, path, c867
        self.period = model.plant.p.timing_sample_time_s        # the board's clock is the plant's sample time
        if os.path.exists(path):
            os.unlink(path)
        self.server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.server.bind(path)
        self.server.listen(16)
        self.server.setblocking(False)
        self.clients: list[_Client] = []
        self.stop = threading.Event()
        self.late_edges = 0
        self.writes = 0
        self.events: list[str] = []

    def _event(self, text: str) -> None:
        line = f'event: {text} t={time.monotonic():.6f}'
        self.events.append(line)
        print(line, flush=True)

    def _handle(self, c: _Client, op: int, value: float, now: float) -> None:
        m = self.model
        if op == OP_HELLO:
            c.role = int(value)
        elif op == OP_WRITE:
            m.written_v, self.writes = value, self.writes + 1
        elif op == OP_START and c.role == ROLE_WD:
            m.watchdog.start(value, now)
            m.analog_cut = False
            if self.c867 is not None:       # a stop the C-867 took before this arming is spent: it must not cut
                with self.c867.lock:        # the input at this edge's sync (seen: a run whose stage never moved)
                    self.c867.stopped = False
            self._event(f'watchdog armed timeout_s={value:g}')
        elif op == OP_RESET:
            m.watchdog.reset(now)
        elif op == OP_STOP and c.role == ROLE_WD:
            m.watchdog.stop()
        elif op == OP_FAULT:
            name = FAULTS[int(value)] if 0 <= int(value) < len(FAULTS) else 'clear'
            m.fault = name
            self._event(f'fault {name}')

    def _poll(self, now: float) -> None:
        """Accept clients and read what they sent (never blocks)."""
        while True:
            try:
                sock, _ = self.server.accept()
            except (BlockingIOError, OSError):
                break
            sock.setblocking(False)
            try:                 # room for seconds of samples (a DAQmx buffer), not the default 278 records
                sock.setsockopt(socket.SOL_SOCKET, SO_SNDBUFFORCE, 4 << 20)
            except OSError:      # not root: as much as net.core.wmem_max allows
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
            self.clients.append(_Client(sock))
        readable, _, _ = select.select([c.sock for c in self.clients], [], [], 0.0) if self.clients else ([], [], [])
        for c in [c for c in self.clients if c.sock in readable]:
            try:
                data = c.sock.recv(65536)
            except OSError:
                data = b''
            if not data:
                self._drop(c)
                continue
            c.buf += data
            n = len(c.buf) // RECORD.size
            for i in range(n):
                op, value = RECORD.unpack_from(c.buf, i * RECORD.size)
                self._handle(c, op, value, now)
            del c.buf[:n * RECORD.size]

    def _drop(self, c: _Client) -> None:
        # A host that goes away (a closed task, a killed process) leaves its last written value on the output,
        # as a board does: the driver writes 0 V before it closes, and only the watchdog covers a dead host.
        c.sock.close()
        self.clients.remove(c)

    def _send(self, c: _Client, k: int, value: float) -> None:
        c.out += SAMPLE.pack(k, value)
        try:
            sent = c.sock.send(c.out)
            del c.out[:sent]
        except BlockingIOError:
            pass
        except OSError:
            self._drop(c)
            return
        if len(c.out) > MAX_BACKLOG_BYTES:
            self._drop(c)

    def run(self) -> None:
        """Edges on absolute deadlines until :attr:`stop` is set."""
        m = self.model
        deadline = time.monotonic()
        while not self.stop.is_set():
            deadline += self.period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                self.late_edges += 1
            now = time.monotonic()
            self._poll(now)
            if self.c867 is not None:
                self._sync_c867()
            k = m.k
            counts, volts, expired = m.edge(now)
            if expired:
                self._event(f'watchdog expired since_reset_ms={m.watchdog.expiries[-1] * 1e3:.2f} '
                            f'written_v={m.written_v:.4f}')
            for c in list(self.clients):
                if c.role == ROLE_CI:
                    self._send(c, k, counts)
                elif c.role == ROLE_AI:
                    self._send(c, k, volts)
                elif expired and c.role in (ROLE_AO, ROLE_WD):
                    self._send(c, SAMPLE_EXPIRED, 0.0)

    def _sync_c867(self) -> None:
        """The C-867's view: its position is the plant's; #24/STP/HLT or a power loss cut the analog input."""
        fake, m = self.c867, self.model
        with fake.lock:
            fake.stage.x_mm = float(m.plant.x)
            fake.stage.v_mm_s = float(m.plant.v)
            if fake.silent or getattr(fake, 'stopped', False):
                if not m.analog_cut:
                    self._event('c867 cut its analog input')
                m.analog_cut = True
                fake.stopped = False

    def close(self) -> None:
        for c in list(self.clients):
            self._drop(c)
        self.server.close()
        if os.path.exists(self.path):
            os.unlink(self.path)


def send_fault(path: str, name: str) -> None:
    """Tell the rig at ``path`` to start fault ``name`` (:data:`FAULTS`)."""
    if name not in FAULTS:
        raise ValueError(f'unknown fault {name!r}; known: {", ".join(FAULTS)}')
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(path)
        s.sendall(RECORD.pack(OP_HELLO, float(ROLE_CTL)) + RECORD.pack(OP_FAULT, float(FAULTS.index(name))))


def _c867(plant: Any) -> Any:
    """A FakeC867 whose stage only mirrors the plant (the rig writes its position) and that notes stops."""
    from ear_force_fakes.fake_c867 import FakeC867, StageModel

    class MirrorStage(StageModel):
        def advance(self, smo: int, servo: bool, target_mm: float) -> None:
            pass                                    # the plant moves the stage, not the SMO value

    class AnalogC867(FakeC867):
        stopped = False

        def _stop(self) -> None:
            super()._stop()
            self.stopped = True

    return AnalogC867(stage=MirrorStage())


def main(argv: list[str] | None = None) -> int:
    """Run the rig until SIGINT/SIGTERM (or send one fault to a running rig)."""
    from ear_force_fakes.fake_sensor import DEFAULT_CALIBRATION
    from usm_driver.units import ENCODER_RESOLUTION_M

    ap = argparse.ArgumentParser(prog='fake_ni_rig', description=__doc__.split('\n')[0])
    ap.add_argument('--socket', required=True, help='the rig listens here (export EAR_FORCE_FAKE_NI=PATH for the '
                    'nodes)')
    ap.add_argument('--fault', choices=FAULTS, help='send this fault to the rig running at --socket and exit')
    ap.add_argument('--tcp-port', type=int, default=0, help="the C-867's GCS on 127.0.0.1:PORT (0: a free port; "
                    '-1: no C-867)')
    ap.add_argument('--seed', type=int, default=0, help="the plant's noise seed")
    ap.add_argument('--calibration', default=DEFAULT_CALIBRATION,
                    help="the FS1500NS calibration (relative: under config/), the force_sensor node's file")
    ap.add_argument('--encoder-resolution-m', type=float, default=ENCODER_RESOLUTION_M, help='metres per X4 count')
    ap.add_argument('--priority', type=int, default=0, choices=range(0, 99), metavar='0-98',
                    help='SCHED_FIFO priority of the rig (0: the default scheduler). The rig plays hardware: above '
                         "the graph's 50 it keeps its clock when the graph runs at SCHED_FIFO on the same cores")
    args = ap.parse_args(argv)
    if args.fault:
        try:
            send_fault(args.socket, args.fault)
        except OSError as exc:
            print(f'fake_ni_rig: no rig at {args.socket} ({exc})', file=sys.stderr)
            return 1
        return 0

    from ear_force_common.params import find_config
    from force_sensor.calibration import Calibration
    from membrane_sim.plant import Plant, PlantParams

    cal_path = Path(args.calibration)
    cal = Calibration.from_file(cal_path if cal_path.is_absolute() else find_config(str(cal_path)))
    plant = Plant(PlantParams.from_file().replace(actuator_delay_samples=0), seed=args.seed)
    model = RigModel(plant, cal, args.encoder_resolution_m)
    c867 = tcp = None
    if args.tcp_port >= 0:
        from ear_force_fakes.fake_c867 import TcpTransport

        c867 = _c867(plant)
        tcp = TcpTransport(c867, args.tcp_port)
        tcp.start()
    rig = Rig(model, args.socket, c867)
    if args.priority:
        from ear_force_common.realtime import RealtimeSettings, apply

        apply(RealtimeSettings(args.priority, False, -1, True), lambda m: print(f'fake_ni_rig: {m}', file=sys.stderr))
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: rig.stop.set())
    where = f', tcp {tcp.host}:{tcp.port}' if tcp is not None else ''
    print(f'fake NI rig ready: socket {args.socket}{where}', flush=True)
    try:
        rig.run()
    finally:
        rig.close()
        if tcp is not None:
            tcp.close()
    print(f'fake NI rig stopped: {model.k} edges, {rig.late_edges} late, {rig.writes} AO writes, watchdog expiries '
          f'{[round(e * 1e3, 2) for e in model.watchdog.expiries]} ms, last output {model.output_v:g} V'
          + (f', C-867 commands {c867.counts}' if c867 is not None else ''), file=sys.stderr, flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
