"""The controller's input gate: every sample is checked before any law sees it.

Pure Python (no rclpy): ``force_controller.node`` passes each message's fields
to a :class:`SampleGate` and steps the law only with what the gate accepts.

What is checked, per stream (the reason names are the counter keys,
``<stream>.<reason>``, in the node's /diagnostics):

* force (``force/wrench``): ``frame_id`` must be ``tool`` (``wrong_frame``); force.z
  finite (``nonfinite``) and within +-``sensor_range_n`` (``range``: the
  FS1500NS reads 0..15 N full scale; the safety supervisor trips far below, at
  0.30 N, so valid forces are never clamped here).
* encoder (``stage/joint_states``): ``name == ['stage']`` (``wrong_name``), at least
  one position (``short``), finite (``nonfinite``); the velocity may be missing.
* desired (``force/desired``): ``name == ['desired_force_n']``, one finite
  position, a finite velocity or none (rate 0). The value is then *clamped*
  (not refused) to [0, ``force_limit_n - desired_margin_n``] (``clamped_range``)
  and its rise to ``desired_rate_max_n_per_s`` (``clamped_rate``); see
  :meth:`SampleGate.desired`.
* stamps, on all three: a stamp more than ``future_tolerance_s`` ahead of the
  node's clock is a fault (``future``); one older than ``max_age_s`` on that
  clock is dropped (``stale``: a backlog replayed after a stall is never
  stepped); one older than the newest one already used is dropped (``past``),
  and a force sample whose stamp was already answered too (``duplicate``). With
  no clock yet (sim time before the first /clock: now = 0) the clock checks are
  skipped.

Faults and drops are different things. A *fault* (wrong_frame, wrong_name, short,
nonfinite, range, future) is a fault of the sample: the law is not stepped with
it, the node holds its last command (and, for a value fault, answers the
sample's stamp with that held command, so lockstep time advances), and
``fault_limit`` faults of one stream in a row (force or encoder) mean a broken
sensor or a foreign publisher: :attr:`SampleGate.exhausted` says so and the
node disables itself. A *drop* (past, duplicate, stale) is counted and ignored,
and neither adds to nor clears a run of faults: a lockstep re-send of a sample
is a duplicate, and a backlog after a stall is the controller's own lateness,
not the sensor's fault. A sample stamped ahead but within the tolerance is
used; the samples older than it are then dropped as ``past`` for at most
``future_tolerance_s``: nothing wedges. A refused desired-force sample is
counted and ignored (the last accepted desired force stays in use).

The parameters, ``inputs.<name>`` on the node (:data:`INPUTS_SCHEMA`), are read
only while running.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError, ParamSpec, Schema
from ear_force_safety.core import SAFETY_SCHEMA

_LIMIT = SAFETY_SCHEMA['force_limit_n']

INPUTS_SCHEMA = Schema('inputs', (
    ParamSpec('sensor_range_n', 15.0, 'N', 'force samples beyond +-this are faults: the FS1500NS full scale is '
              '15 N (a 1e6 N sample is a broken reading, never a command)', lo=0.0, lo_open=True, hi=100.0,
              live=False, per_run=False),
    ParamSpec('future_tolerance_s', 0.01, 's', 'a sample stamped further ahead of the node clock is a fault; '
              'in lockstep the /clock may reach the controller a sample or two after the data', lo=0.0, hi=1.0,
              live=False, per_run=False),
    ParamSpec('max_age_s', 0.05, 's', 'a sample older than this on the node clock is dropped, never stepped '
              '(a backlog after a stall); 4x the worst latency measured in real time (docs/benchmarks.md)',
              lo=0.0, lo_open=True, hi=1.0, live=False, per_run=False),
    ParamSpec('fault_limit', 5, '-', 'this many faulty force (or encoder) samples in a row disable the '
              'controller (0 V)', lo=1, hi=1000, live=False, per_run=False),
    ParamSpec('force_limit_n', _LIMIT.default, 'N', 'the safety force limit (default: the supervisor\'s '
              'force_limit_n); the desired force is kept desired_margin_n below it', lo=_LIMIT.lo,
              lo_open=_LIMIT.lo_open, hi=_LIMIT.hi, live=False, per_run=False),
    ParamSpec('desired_margin_n', 0.05, 'N', 'the desired force is clamped to [0, force_limit_n - this]: room '
              'for the tracking overshoot below the trip', lo=0.0, hi=1.0, live=False, per_run=False),
    ParamSpec('desired_rate_max_n_per_s', 2.0, 'N/s', 'a rising desired force is clamped to this rate, and '
              'its rate field to +-this; the paper\'s fastest profile, the 1 Hz sine (53), peaks at 0.63 N/s',
              lo=0.0, lo_open=True, hi=10.0, live=False, per_run=False),
))
"""The gate's parameters (``inputs.`` on the node): one source for the node's descriptors and the tests."""

FAULTS = ('wrong_frame', 'wrong_name', 'short', 'nonfinite', 'range', 'future')
"""Reasons that are faults of the sample (they count towards ``fault_limit`` in a row)."""
DROPS = ('past', 'duplicate', 'stale')
"""Reasons that only drop the sample (counted; they neither add to nor clear a run of faults)."""
ANSWERED = ('wrong_frame', 'wrong_name', 'short', 'nonfinite', 'range')
"""Faults whose stamp is plausible: the node answers that stamp with its held command."""

_REASONS = {
    'force': ('past', 'duplicate', 'stale', 'future', 'wrong_frame', 'nonfinite', 'range'),
    'encoder': ('past', 'stale', 'future', 'wrong_name', 'short', 'nonfinite'),
    'desired': ('past', 'stale', 'future', 'wrong_name', 'short', 'nonfinite', 'clamped_range', 'clamped_rate'),
    'output': ('nonfinite',),
}


class SampleGate:
    """Checks force, encoder and desired-force samples; counts every refusal by stream and reason.

    Args:
        params: ``INPUTS_SCHEMA`` values (missing ones take the defaults).
        sample_time_s: the graph's sample period (the desired rate limit's step for a first sample).

    Raises:
        ParamError: a value out of range, or ``desired_margin_n >= force_limit_n``.
    """

    def __init__(self, params: Mapping[str, Any] | None = None, sample_time_s: float = itf.SAMPLE_TIME_NS * 1e-9,
                 ) -> None:
        p = INPUTS_SCHEMA.resolve(params)
        if p['desired_margin_n'] >= p['force_limit_n']:
            raise ParamError(f'inputs.desired_margin_n = {p["desired_margin_n"]:g} N must be below '
                             f'inputs.force_limit_n = {p["force_limit_n"]:g} N')
        self.params = p
        self.sensor_range_n = float(p['sensor_range_n'])
        self.future_ns = int(round(p['future_tolerance_s'] * 1e9))
        self.max_age_ns = int(round(p['max_age_s'] * 1e9))
        self.fault_limit = int(p['fault_limit'])
        self.desired_max_n = float(p['force_limit_n'] - p['desired_margin_n'])
        self.rate_max = float(p['desired_rate_max_n_per_s'])
        self.sample_time_s = sample_time_s
        self.counts: dict[str, int] = {f'{s}.{r}': 0 for s, rs in _REASONS.items() for r in rs}
        self.run: dict[str, int] = {'force': 0, 'encoder': 0}
        """Faults in a row per stream (a good sample clears it)."""
        self.last: dict[str, str] = {}
        """The last refusal per stream, as text for the log."""
        self.reset()

    def reset(self) -> None:
        """Forget the stream state (stamps, the desired force's rate limiter, runs of faults); counts stay."""
        self.encoder_ns = -1
        self.desired_ns = -1
        self.desired_n = 0.0          # the rate limiter starts from no force
        self.run = {'force': 0, 'encoder': 0}

    def clear_runs(self) -> None:
        """Forget the runs of faults (the controller was enabled again); counts and stamps stay."""
        self.run = {stream: 0 for stream in self.run}

    # -- helpers ------------------------------------------------------------------------------------
    def _stamp(self, ns: int, now_ns: int, newest_ns: int) -> str | None:
        if ns < newest_ns:
            return 'past'
        if now_ns > 0:                       # sim time before the first /clock reads 0: no clock to check
            if ns < now_ns - self.max_age_ns:
                return 'stale'
            if ns > now_ns + self.future_ns:
                return 'future'
        return None

    def _refuse(self, stream: str, reason: str, text: str) -> str:
        self.counts[f'{stream}.{reason}'] += 1
        if reason in FAULTS and stream in self.run:
            self.run[stream] += 1
        self.last[stream] = f'{reason}: {text}'
        return reason

    def _stamp_text(self, ns: int, now_ns: int, newest_ns: int) -> str:
        return f'stamp {ns * 1e-9:.6f} s, clock {now_ns * 1e-9:.6f} s, newest used {newest_ns * 1e-9:.6f} s'

    # -- the streams --------------------------------------------------------------------------------
    def force(self, frame_id: str, stamp_ns: int, force_n: float, now_ns: int, answered_ns: int) -> str | None:
        """Check one force sample; None if it may be stepped, else the reason (counted).

        Args:
            frame_id: the message's header.frame_id.
            stamp_ns: its stamp [ns].
            force_n: force.z [N].
            now_ns: the node clock [ns] (0: no clock yet).
            answered_ns: the newest stamp the node has already answered (-1: none).
        """
        if stamp_ns == answered_ns:
            return self._refuse('force', 'duplicate', self._stamp_text(stamp_ns, now_ns, answered_ns))
        reason = self._stamp(stamp_ns, now_ns, answered_ns)
        if reason is not None:
            return self._refuse('force', reason, self._stamp_text(stamp_ns, now_ns, answered_ns))
        if frame_id != itf.TOOL_FRAME:
            return self._refuse('force', 'wrong_frame', f'frame_id {frame_id!r}, expected {itf.TOOL_FRAME!r}')
        if not math.isfinite(force_n):
            return self._refuse('force', 'nonfinite', f'force.z = {force_n!r} N')
        if abs(force_n) > self.sensor_range_n:
            return self._refuse('force', 'range', f'force.z = {force_n:g} N is outside the sensor range '
                                f'+-{self.sensor_range_n:g} N')
        self.run['force'] = 0
        return None

    def encoder(self, names: Sequence[str], position: Sequence[float], stamp_ns: int, now_ns: int) -> str | None:
        """Check one encoder sample (JointState fields); None if ``position[0]`` may be used, else the reason."""
        reason = self._stamp(stamp_ns, now_ns, self.encoder_ns)
        if reason is not None:
            return self._refuse('encoder', reason, self._stamp_text(stamp_ns, now_ns, self.encoder_ns))
        if len(names) != 1 or names[0] != itf.STAGE_JOINT:
            return self._refuse('encoder', 'wrong_name', f'name {list(names)!r}, expected {[itf.STAGE_JOINT]!r}')
        if len(position) < 1:
            return self._refuse('encoder', 'short', f'{len(position)} positions, expected 1')
        if not math.isfinite(position[0]):
            return self._refuse('encoder', 'nonfinite', f'position = {position[0]!r} m')
        self.encoder_ns = stamp_ns
        self.run['encoder'] = 0
        return None

    def desired(self, names: Sequence[str], position: Sequence[float], velocity: Sequence[float], stamp_ns: int,
                now_ns: int) -> tuple[str | None, float, float]:
        """Check one desired-force sample; returns (reason or None, f_d [N], df_d/dt [N/s]).

        An accepted value is clamped to [0, force_limit_n - desired_margin_n]; a rise
        faster than ``desired_rate_max_n_per_s`` since the previous accepted sample
        (by stamp) is clamped to that rate, and the rate field to +-that rate. A
        fall is not limited: it moves away from the force limit, and limiting it
        would hold up the force of a stopped profile. Both clamps are counted.
        The limiter starts from 0 N (and again after :meth:`reset`).
        """
        reason = self._stamp(stamp_ns, now_ns, self.desired_ns)
        if reason is not None:
            return self._refuse('desired', reason, self._stamp_text(stamp_ns, now_ns, self.desired_ns)), 0.0, 0.0
        if len(names) != 1 or names[0] != itf.DESIRED_CHANNEL:
            return self._refuse('desired', 'wrong_name', f'name {list(names)!r}, expected {[itf.DESIRED_CHANNEL]!r}'), \
                0.0, 0.0
        if len(position) < 1:
            return self._refuse('desired', 'short', f'{len(position)} positions, expected 1'), 0.0, 0.0
        fd = position[0]
        fd_dot = velocity[0] if len(velocity) >= 1 else 0.0
        if not (math.isfinite(fd) and math.isfinite(fd_dot)):
            return self._refuse('desired', 'nonfinite', f'desired {fd!r} N, rate {fd_dot!r} N/s'), 0.0, 0.0
        if fd < 0.0 or fd > self.desired_max_n:
            self.counts['desired.clamped_range'] += 1
            fd, fd_dot = min(max(fd, 0.0), self.desired_max_n), 0.0
        dt_s = self.sample_time_s if self.desired_ns < 0 else max(stamp_ns - self.desired_ns, 0) * 1e-9
        rise_max = self.desired_n + self.rate_max * dt_s
        if fd > rise_max:
            self.counts['desired.clamped_rate'] += 1
            fd, fd_dot = rise_max, self.rate_max
        elif fd_dot > self.rate_max or fd_dot < -self.rate_max:
            self.counts['desired.clamped_rate'] += 1
            fd_dot = min(max(fd_dot, -self.rate_max), self.rate_max)
        self.desired_ns, self.desired_n = stamp_ns, fd
        return None, fd, fd_dot

    def output(self, u_v: float) -> bool:
        """True if the law's command is finite; else counts ``output.nonfinite`` (the node then commands 0 V)."""
        if math.isfinite(u_v):
            return True
        self.counts['output.nonfinite'] += 1
        return False

    # -- state --------------------------------------------------------------------------------------
    @property
    def exhausted(self) -> str | None:
        """Why the controller must disable itself (``fault_limit`` faults in a row on one stream), or None."""
        for stream, n in self.run.items():
            if n >= self.fault_limit:
                return (f'{n} {stream} samples in a row refused (limit {self.fault_limit}); '
                        f'last: {self.last.get(stream, "?")}')
        return None

    def refused(self) -> int:
        """Force and encoder samples refused or dropped so far (desired clamps not included)."""
        return sum(n for k, n in self.counts.items() if k.startswith(('force.', 'encoder.')))
