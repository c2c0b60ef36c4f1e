"""The part of the ``nidaqmx`` API that the daq backends use, served by the fake NI rig.

A stand-in for NI's ``nidaqmx`` package, selected by the drivers' ``daq.nidaqmx_module``
parameter (``ear_force_fakes.fake_nidaqmx``; the default is ``nidaqmx``). Every task
is a connection to one running :mod:`ear_force_fakes.fake_ni_rig` process, found at
the path in the environment variable ``EAR_FORCE_FAKE_NI`` (the rig prints it). The rig
holds the simulated stage, membrane and sensor and runs the board's sample clock; what
is here only moves samples and writes:

* an analog output task (``add_ao_voltage_chan``; hardware-timed single point): each
  ``write`` is the voltage the board puts out at the next sample clock edge;
* a counter task (``add_ci_lin_encoder_chan``, on the AO sample clock): ``read``
  blocks until the next edge and returns the encoder count there (the newest one if
  the host is late, as a hardware-timed single-point read does);
* an analog input task (``add_ai_voltage_chan`` / ``add_ai_bridge_chan``, continuous):
  ``read(n)`` returns the next ``n`` samples in order, ``in_stream.avail_samp_per_chan``
  how many are waiting;
* ``system.WatchdogTask``: armed by ``start``, kept alive by ``reset_timer``; if not
  reset within its timeout, the rig itself forces the analog output to its expiration
  state (0 V) and later writes fail with DAQmx error -200678, as NI's hardware watchdog.

Errors are ``nidaqmx.errors.DaqError`` with NI's own error codes
(``nidaqmx.error_codes.DAQmxErrors``), so the backends' error handling is the one
that runs against the real driver. The wire format is in :mod:`ear_force_fakes.fake_ni_rig`.
"""

from __future__ import annotations

import os
import select
import socket
import time
from collections import deque
from types import SimpleNamespace
from typing import Any

from nidaqmx.error_codes import DAQmxErrors
from nidaqmx.errors import DaqError

from ear_force_common import interfaces as itf

from .fake_ni_rig import (
    ENV,
    OP_HELLO,
    OP_RESET,
    OP_START,
    OP_STOP,
    OP_WRITE,
    RECORD,
    ROLE_AI,
    ROLE_AO,
    ROLE_CI,
    ROLE_WD,
    SAMPLE,
    SAMPLE_EXPIRED,
)

__all__ = ['DaqError', 'Task', 'errors', 'system']

RIG_RATE_HZ = 1e9 / itf.SAMPLE_TIME_NS
"""The rig's sample clock: the graph's (and the plant's) 1 kHz."""

errors = SimpleNamespace(DaqError=DaqError)


def _rig_path() -> str:
    path = os.environ.get(ENV, '')
    if not path:
        raise DaqError(f'fake nidaqmx: {ENV} is not set (start python -m ear_force_fakes.fake_ni_rig and export '
                       f'the path it prints)', DAQmxErrors.INVALID_DEVICE_ID.value)
    return path


class _Link:
    """One task's connection to the rig: fixed 16-byte records both ways."""

    def __init__(self, role: int) -> None:
        path = _rig_path()
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.sock.connect(path)
        except OSError as exc:
            self.sock.close()
            raise DaqError(f'fake nidaqmx: no rig at {path} ({exc})', DAQmxErrors.INVALID_DEVICE_ID.value) from None
        self.buf = bytearray()
        self.send(OP_HELLO, float(role))
        self.sock.setblocking(False)

    def send(self, op: int, value: float = 0.0) -> None:
        try:
            self.sock.sendall(RECORD.pack(op, value))
        except OSError as exc:
            raise DaqError(f'fake nidaqmx: the rig is gone ({exc})', DAQmxErrors.DEVICE_REMOVED.value) from None

    def records(self, timeout_s: float) -> list[tuple[int, float]]:
        """The samples that arrived, waiting up to ``timeout_s`` for the first (an empty list on timeout).

        One ``select`` and one ``recv`` (all that is there, up to 64 KiB) per wake, no exception on the way: the fake
        stands for a C library that waits with the GIL released, and it runs in the drivers' I/O threads beside
        the executor (composed: one GIL for the whole graph). Measured 2026-12-24, composed: the two I/O threads
        take 15 % and 23 % of a core (the main thread 47 %); this form and the one before (a non-blocking ``recv``
        first, a BlockingIOError on every empty poll) did not differ beyond the machine's noise.
        """
        deadline = None
        while True:
            n = len(self.buf) // SAMPLE.size
            if n:
                end = n * SAMPLE.size
                out = list(SAMPLE.iter_unpack(bytes(self.buf[:end])))
                del self.buf[:end]
                return out
            if deadline is None:
                deadline, left = time.monotonic() + timeout_s, timeout_s
            else:
                left = deadline - time.monotonic()
            if not select.select([self.sock], [], [], max(left, 0.0))[0]:
                return []
            try:
                chunk = self.sock.recv(65536)
            except BlockingIOError:                          # woken without data: wait on
                continue
            except OSError as exc:
                raise DaqError(f'fake nidaqmx: the rig is gone ({exc})', DAQmxErrors.DEVICE_REMOVED.value) from None
            if not chunk:
                raise DaqError('fake nidaqmx: the rig closed the connection', DAQmxErrors.DEVICE_REMOVED.value)
            self.buf += chunk

    def close(self) -> None:
        self.sock.close()


class _Channels:
    def __init__(self, task: Task) -> None:
        self._task = task

    def add_ao_voltage_chan(self, physical_channel: str, min_val: float = -10.0, max_val: float = 10.0,
                            **_: Any) -> None:
        self._task._role(ROLE_AO, physical_channel, (min_val, max_val))

    def add_ci_lin_encoder_chan(self, counter: str, **_: Any) -> None:
        self._task._role(ROLE_CI, counter, None)

    def add_ai_voltage_chan(self, physical_channel: str, min_val: float = -10.0, max_val: float = 10.0,
                            **_: Any) -> None:
        self._task._role(ROLE_AI, physical_channel, (min_val, max_val))

    def add_ai_bridge_chan(self, physical_channel: str, min_val: float = -0.002, max_val: float = 0.002,
                           voltage_excit_val: float = 2.5, **_: Any) -> None:
        self._task._role(ROLE_AI, physical_channel, (min_val, max_val))
        self._task._scale = 1.0 / voltage_excit_val          # DAQmx gives V/V


class _Timing:
    def __init__(self, task: Task) -> None:
        self._task = task

    def cfg_samp_clk_timing(self, rate: float, source: str = '', sample_mode: Any = None,
                            samps_per_chan: int = 1000, **_: Any) -> None:
        if abs(float(rate) - RIG_RATE_HZ) > 1e-9:
            raise DaqError(f'fake nidaqmx: the fake rig\'s sample clock runs at {RIG_RATE_HZ:g} Hz, not {rate:g} Hz',
                           DAQmxErrors.INVALID_ATTRIBUTE_VALUE.value)
        self._task.rate_hz = float(rate)


class _InStream:
    def __init__(self, task: Task) -> None:
        self._task = task

    @property
    def avail_samp_per_chan(self) -> int:
        self._task._fill(0.0)
        return len(self._task._queue)


class Task:
    """``nidaqmx.Task``: one AO, counter or AI channel, connected to the rig at ``start``."""

    def __init__(self, new_task_name: str = '') -> None:
        self.name = new_task_name
        self.ao_channels = self.ci_channels = self.ai_channels = _Channels(self)
        self.timing = _Timing(self)
        self.in_stream = _InStream(self)
        self.rate_hz = RIG_RATE_HZ
        self.kind = 0
        self.channel = ''
        self.range: tuple[float, float] | None = None
        self._scale = 1.0
        self._link: _Link | None = None
        self._queue: deque[float] = deque()
        self._pending_write: float | None = None

    def _role(self, kind: int, channel: str, rng: tuple[float, float] | None) -> None:
        if self.kind:
            raise DaqError('fake nidaqmx: one channel per task', DAQmxErrors.INVALID_ATTRIBUTE_VALUE.value)
        self.kind, self.channel, self.range = kind, channel, rng

    def start(self) -> None:
        if self._link is not None:
            return
        if not self.kind:
            raise DaqError(f'fake nidaqmx: task {self.name!r} has no channel', DAQmxErrors.INVALID_TASK.value)
        self._link = _Link(self.kind)
        if self.kind == ROLE_AO and self._pending_write is not None:
            self._link.send(OP_WRITE, self._pending_write)

    def _check(self, kind: int) -> _Link:
        if self.kind != kind:
            raise DaqError(f'fake nidaqmx: task {self.name!r} cannot do that', DAQmxErrors.INVALID_TASK.value)
        if self._link is None:
            raise DaqError(f'fake nidaqmx: task {self.name!r} is not running', DAQmxErrors.INVALID_TASK.value)
        return self._link

    def _fill(self, timeout_s: float) -> None:
        link = self._check(ROLE_AI)
        for k, v in link.records(timeout_s):
            if k >= 0:
                self._queue.append(v * self._scale)

    def write(self, data: float, auto_start: bool = True, timeout: float = 10.0) -> int:
        """AO: the output for the next sample clock edge (before start: the value it starts with)."""
        value = float(data)
        if self.range is not None and not self.range[0] <= value <= self.range[1]:
            raise DaqError(f'fake nidaqmx: {value} V outside the channel range {self.range}',
                           DAQmxErrors.INVALID_ATTRIBUTE_VALUE.value)
        if self._link is None:
            self._pending_write = value
            return 1
        link = self._check(ROLE_AO)
        for k, _ in link.records(0.0):
            if k == SAMPLE_EXPIRED:
                raise DaqError('fake nidaqmx: write failed because the watchdog timer expired',
                               DAQmxErrors.WRITE_FAILED_BECAUSE_WATCHDOG_EXPIRED.value)
        link.send(OP_WRITE, value)
        return 1

    def read(self, number_of_samples_per_channel: Any = None, timeout: float = 10.0) -> Any:
        """Counter: the count at the next edge (a float). AI: a list of the next n samples [V]."""
        if self.kind == ROLE_CI:
            link = self._check(ROLE_CI)
            got = [r for r in link.records(timeout) if r[0] >= 0]
            if not got:
                raise DaqError('fake nidaqmx: wait for the next sample clock timed out',
                               DAQmxErrors.SAMPLES_NOT_YET_AVAILABLE.value)
            return float(got[-1][1])
        n = 1 if number_of_samples_per_channel is None else int(number_of_samples_per_channel)
        deadline = time.monotonic() + timeout
        self._fill(0.0)
        while len(self._queue) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise DaqError('fake nidaqmx: some or all requested samples were not acquired in time',
                               DAQmxErrors.SAMPLES_NOT_YET_AVAILABLE.value)
            self._fill(left)
        return [self._queue.popleft() for _ in range(n)]

    def stop(self) -> None:
        pass

    def close(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None


class WatchdogTask:
    """``nidaqmx.system.WatchdogTask``: the board forces the AO to 0 V when not reset in time."""

    def __init__(self, device_name: str, task_name: str = '', timeout: float = 10.0) -> None:
        self.device, self.name, self.timeout = device_name, task_name, float(timeout)
        self._link: _Link | None = None

    def cfg_watchdog_ao_expir_states(self, expiration_states: list[Any]) -> None:
        for s in expiration_states:
            if float(getattr(s, 'expiration_state', 0.0)) != 0.0:
                raise DaqError('fake nidaqmx: the fake rig expires to 0 V only',
                               DAQmxErrors.INVALID_ATTRIBUTE_VALUE.value)

    def start(self) -> None:
        if self._link is None:
            self._link = _Link(ROLE_WD)
        self._link.send(OP_START, self.timeout)

    def reset_timer(self) -> None:
        if self._link is None:
            raise DaqError('fake nidaqmx: watchdog not started', DAQmxErrors.INVALID_TASK.value)
        for k, _ in self._link.records(0.0):
            if k == SAMPLE_EXPIRED:
                raise DaqError('fake nidaqmx: cannot reset an expired watchdog',
                               DAQmxErrors.CANT_RESET_EXPIRED_WATCHDOG.value)
        self._link.send(OP_RESET)

    def stop(self) -> None:
        if self._link is not None:
            self._link.send(OP_STOP)

    def close(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None


system = SimpleNamespace(WatchdogTask=WatchdogTask)
