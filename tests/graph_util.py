"""Helpers for the node-graph tests: isolated DDS domains, stale Fast DDS files, running the launcher."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_domains = itertools.count()


WAIT_S = 30.0
"""Wall-time limit of a test's wait for an event (the wait returns at the event): on the saturated 2-core machine
the graph's discovery and a test process's executor lag by seconds (CI, 2026-12-23: the usm_driver node test did not
see an intruder's departure within 5 s)."""


def udp_ports_in_use() -> set[int]:
    """The local UDP ports bound on this machine (/proc/net/udp and udp6)."""
    ports: set[int] = set()
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            try:
                ports.add(int(line.split()[1].rsplit(':', 1)[1], 16))
            except (IndexError, ValueError):
                pass
    return ports


def domain_in_use(domain: int, ports: set[int] | None = None) -> bool:
    """Whether a DDS participant of ``domain`` lives on this machine: one binds UDP ports in the domain's range
    (RTPS: 7400 + 250 * domain and the 250 above; a Fast DDS participant holds its two unicast ports there)."""
    base = 7400 + 250 * domain
    return any(base <= port < base + 250 for port in (udp_ports_in_use() if ports is None else ports))


def _xdist_worker() -> tuple[int, int]:
    """(this worker's index, the number of workers) under pytest-xdist; (0, 1) in a plain pytest run."""
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')          # gw0, gw1, ...
    workers = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1') or 1)
    if not worker.startswith('gw') or workers <= 1:
        return 0, 1
    return int(worker[2:]) % workers, workers


def _domain_block() -> tuple[int, int]:
    """(first, count) of the DDS domains this test process takes: 110..209, split evenly between pytest-xdist
    workers (scripts/test.sh runs the graph tests marked `parallel_safe` on two), so that two workers never pick
    the same free domain in the moment before either binds it."""
    index, workers = _xdist_worker()
    size = max(1, 100 // workers)
    return 110 + (index * size) % 100, size


def ros_env() -> dict[str, str]:
    """The environment of one graph run: its own DDS domain, discovery on localhost only.

    The domains cycle through 110..209 (away from env.sh's 1..101; a block of them per xdist worker), skipping any
    with a live participant: a test suite asks for far more than 100, and a node left over from an earlier test (a
    process still shutting down, a context not shut down) on a reused domain is a foreign publisher to the next (a
    late joiner of the latched safety/tripped heard a stray `false`, 2026-12-23)."""
    ports = udp_ports_in_use()
    first, count = _domain_block()
    for _ in range(count):
        domain = first + (os.getpid() * 7 + next(_domains)) % count
        if not domain_in_use(domain, ports):
            break
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                RMW_IMPLEMENTATION='rmw_fastrtps_cpp', PYTHONUNBUFFERED='1')


def clean_stale_fastdds_shm() -> list[str]:
    """Remove Fast DDS shared-memory files in /dev/shm that no living process has open or mapped.

    A SIGKILLed participant leaves them behind; they are harmless but pile up. Beside another pytest-xdist worker
    nothing is removed: a stale port file of the other worker's domain may be reopened by its next participant
    between the scan below and the unlink, and two participants of one port would then part. The serial phase
    cleans up after the parallel one.
    """
    shm = Path('/dev/shm')
    if not shm.is_dir() or _xdist_worker()[1] > 1:
        return []
    candidates = [f for f in shm.iterdir() if 'fastrtps' in f.name]      # listed before the processes are read
    in_use: set[str] = set()
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / 'maps').read_text().splitlines():
                if '/dev/shm/' in line:
                    in_use.add(line.split()[-1])
            for fd in (proc / 'fd').iterdir():
                target = os.readlink(fd)
                if target.startswith('/dev/shm/'):
                    in_use.add(target)
        except OSError:
            continue
    removed = []
    for f in candidates:
        if str(f) not in in_use:
            try:
                f.unlink()
                removed.append(f.name)
            except OSError:
                pass
    return removed


def launch(run_dir: Path, *args: str, timeout_s: float = 180.0) -> tuple[subprocess.CompletedProcess, dict[str, Any]]:
    """Run ``python -m ear_force_bringup.launch`` to its end; returns the process and its summary."""
    cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--root', str(ROOT), '--run-dir', str(run_dir), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_env(), cwd=ROOT)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()                 # the launcher stops its nodes on SIGTERM
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        raise AssertionError(f'launcher did not finish within {timeout_s} s:\n{out}\n{err}') from None
    proc = subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    summary_path = run_dir / 'summary.json'
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return proc, summary


def node_logs(run_dir: Path, tail: int = 1500) -> str:
    """The last ``tail`` characters of each node's log in a launcher's run folder: for a failure's message."""
    logs = sorted(run_dir.glob('*.log')) if run_dir.is_dir() else []
    return ''.join(f'\n--- {f.name} ---\n{f.read_text(errors="replace")[-tail:]}' for f in logs) or '(no node logs)'


def trace(run_dir: Path) -> dict[str, np.ndarray]:
    with np.load(run_dir / 'trace.npz') as data:
        return {k: data[k] for k in data.files}


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is dead for our purpose.
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def start_fake_rig(tmp_path: Path) -> tuple[int, Path, subprocess.Popen]:
    """The fake rig (fake C-867 on TCP, fake FS1500NS on a pty) in its own process: (TCP port, sensor link, process).

    The caller stops it with :func:`stop_fake_rig` (a fixture's teardown).
    """
    link = tmp_path / 'fs1500ns'
    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_fakes.fake_rig', '--tcp-port', '0', '--link',
                             str(link)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=ros_env())
    line = proc.stdout.readline()
    assert line.startswith('fake rig ready: tcp 127.0.0.1:'), line + proc.stderr.read()
    return int(line.split('127.0.0.1:', 1)[1].split(',', 1)[0]), link, proc


def stop_fake_rig(proc: subprocess.Popen) -> str:
    """SIGTERM the fake rig and return its stderr (what each fake received); SIGKILL after 10 s, said in the text."""
    proc.terminate()
    try:
        return proc.communicate(timeout=10)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        return 'the fake rig did not stop within 10 s of SIGTERM (killed): ' + proc.communicate()[1]


@contextmanager
def private_rclpy(monkeypatch: Any) -> Iterator[tuple[Any, Any]]:
    """An rclpy Context of its own on this run's DDS domain (discovery on localhost) and a SingleThreadedExecutor on
    it, for nodes built in the test's process; both shut down after."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    env = ros_env()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    try:
        yield ctx, executor
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)


def spin_until(executor: Any, cond: Callable[[], bool], what: str, timeout_s: float = 20.0) -> None:
    """Spin ``executor`` until ``cond()`` holds; AssertionError naming ``what`` after ``timeout_s``."""
    import time

    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        executor.spin_once(timeout_sec=0.01)


class StallableSpinner:
    """A node's executor spun in a thread of its own, which the test can hold in a callback: the node's executor
    falls behind while its readers' DDS histories fill (``with StallableSpinner(executor, node) as s: s.stall()
    ... s.release()``)."""

    def __init__(self, executor: Any, node: Any) -> None:
        self.executor, self.node = executor, node
        self.entered, self._release, self._stop = threading.Event(), threading.Event(), threading.Event()
        self._thread = threading.Thread(target=self._spin, name='stallable_spinner')

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def __enter__(self) -> StallableSpinner:
        self._thread.start()
        return self

    def stall(self, timeout_s: float = 20.0) -> None:
        """Hold the executor in a timer callback of the node until :meth:`release`; returns once it is held."""
        def stuck() -> None:
            timer.cancel()
            self.entered.set()
            self._release.wait(60.0)

        from rclpy.clock import Clock, ClockType

        # on the steady clock: a node on sim time gets no timer of its own clock while /clock stands still
        timer = self.node.create_timer(0.01, stuck, clock=Clock(clock_type=ClockType.STEADY_TIME))
        assert self.entered.wait(timeout_s), f'{self.node.get_name()}: the executor did not take the stalling timer'

    def release(self) -> None:
        self._release.set()

    def __exit__(self, *exc: object) -> None:
        self._release.set()
        self._stop.set()
        self._thread.join(5.0)


class OutputLines:
    """A process's stdout lines (text mode), read by a thread as they come: wait for a line without a sleep."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self.ended = False
        """The process closed its stdout (it exited)."""
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip('\n'))
                self._cond.notify_all()
        with self._cond:
            self.ended = True
            self._cond.notify_all()

    def wait(self, match: str | Callable[[str], bool], timeout_s: float) -> bool:
        """Until a line holds ``match`` (a substring, or a predicate on the line) or the output ends; True: matched."""
        hit = (lambda line: match in line) if isinstance(match, str) else match
        with self._cond:
            self._cond.wait_for(lambda: self.ended or any(hit(line) for line in self.lines), timeout_s)
            return any(hit(line) for line in self.lines)

    def text(self, timeout_s: float = 30.0) -> str:
        """Every line, once the process's output ended (or after ``timeout_s``)."""
        self._thread.join(timeout=timeout_s)
        return '\n'.join(self.lines)


WALL_CLOCK = pytest.mark.flaky(reruns=2)
"""For a test that runs a real-time graph (or a graph beside wall-clock fakes) on this shared 2-core machine: up to
two more runs when it fails (pytest-rerunfailures; each rerun shows as R and in pytest's summary line). Such a test
asserts the safety logic and the graph's behaviour, but it runs on wall time with the nodes, the fakes and the test's
own listener time-shared on two cores that they saturate (2026-12-23: 0 % idle through a hardware-profile run), and
each fresh-clone CI run of 851 tests then failed 3-4 different ones of about 40 such tests (a watchdog trip before the
case's fault, a service answer after 10 s, a listener behind the stream). A test that fails three runs in a row fails.
Lockstep tests are deterministic and are not marked."""

HARDWARE_WALL_CLOCK = pytest.mark.flaky(reruns=4)
"""WALL_CLOCK for the hardware profile against the fake rig (six nodes, the recorder and the rig on two cores; more
than the machine has, issue 9): up to four more runs. In a local full run of 2026-12-23 one case failed twice before it
passed, and a fresh-clone CI run failed another three times in a row (its services unanswered for 10 s)."""
