"""Linear profiles: :class:`Step` and :class:`Hold` (ramped to their level, no jump) and :class:`Ramp`."""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import _PUSH, FloatArray, Profile, ProfileError, _greater, _non_negative, _not_less, _number, _positive

DEFAULT_RAMP_RATE_N_PER_S = 0.1
"""Default ramp rate [N/s] of :class:`Step` and :class:`Hold`: 0.2 N in 2 s.

Measured with ``force_analysis.runner.run_batch`` on the default plant
(config/membrane_sim.yaml), each law at its Table I defaults, 200 seeds: the
peak measured force over all runs, and how many runs exceed the 0.30 N trip.
The step is the default one (0 -> 0.2 N at 0.6 s), the hold ramps from rest at
``t = 0``; "jump" is the old profile without a ramp::

    0.2 N              jump            1 N/s           0.25 N/s   0.2 N/s   0.15 N/s   0.1 N/s
    hold, MF-ITSMFC    0.280           0.236           -          0.203     -          0.203
    step, MF-ITSMFC    0.421 (82 trip) 0.462 (67 trip) 0.301 (1)  0.281     0.258      0.229

PI-DOB, MB-ITSMFC and AITSMFC peak at 0.199, 0.206 and 0.206 N on both, at any
of these rates and with the jump: only MF-ITSMFC overshoots. While the desired
force is 0 N out of contact, its law (50) drifts the stage back (up to 1.2 mm in
the 0.6 s before the step), and the faster the desired force then rises, the
harder the stage meets the membrane; the paper's S-curve (mean rate 0.2 N/s)
peaks at 0.281 N for this law. 0.1 N/s keeps the worst default case at 0.229 N,
0.07 N under the trip and under ``limits.max_force_n``. (The same drift makes
MF-ITSMFC approach at up to 12-13 mm/s, over the safety velocity limit, on the
S-curve and the step at any of these rates: a property of the law, not of the
ramp; see force_analysis.safety_screen.)
"""


class _RampTo:
    """A linear ramp from ``initial_n`` (at ``t0``) to ``level_n`` at ``rate`` [N/s], then ``level_n``.

    Shared by :class:`Step` and :class:`Hold`. Values between the two ends are
    clipped to them, so rounding never overshoots the target or dips below 0 N.
    """

    def __init__(self, initial_n: float, level_n: float, t0: float, rate: float) -> None:
        self.initial_n, self.level_n, self.t0 = initial_n, level_n, t0
        self.slope = rate if level_n >= initial_n else -rate
        self.time_s = abs(level_n - initial_n) / rate
        self.lo, self.hi = min(initial_n, level_n), max(initial_n, level_n)

    def value(self, t: float) -> tuple[float, float]:
        dt = t - self.t0
        if dt < 0.0:
            return self.initial_n, 0.0
        if dt < self.time_s:
            return min(max(self.initial_n + self.slope * dt, self.lo), self.hi), self.slope
        return self.level_n, 0.0

    def values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        dt = t - self.t0
        on = (dt >= 0.0) & (dt < self.time_s)
        f = np.where(dt < 0.0, self.initial_n, self.level_n)
        f[on] = np.clip(self.initial_n + self.slope * dt[on], self.lo, self.hi)
        return f, np.where(on, self.slope, 0.0)

    def peak(self) -> tuple[float, float]:
        """Closed form of :meth:`Profile.peak` (the start jump is added by the caller)."""
        return self.hi, (abs(self.slope) if self.time_s > 0.0 else 0.0)


_RAMP_RATE_RANGE = (0.0, 1000.0)
"""Allowed ramp rates [N/s]: > 0 (a ramp ends), up to 1000 N/s (1 N per sample, a step offline; the
trajectory_server node refuses anything over ``limits.max_rate_n_per_s``)."""


def _ramp_rate(name: str, value: Any) -> float:
    v = _positive(name, value, 'N/s', 'a ramp that never ends is no ramp')
    if v > _RAMP_RATE_RANGE[1]:
        raise ProfileError(f'{name} = {v!r} must be at most {_RAMP_RATE_RANGE[1]:g} [N/s]')
    return v


class _Ramped(Profile):
    """A profile that is one :class:`_RampTo` (:class:`Step`, :class:`Hold`): its value, peak and ramp time."""

    _ramp: _RampTo

    def _set_ramp(self, name: str, initial_n: float, level_n: float, t0: float, rate: float, duration_s: float,
                  starts: str) -> None:
        """The ramp, which must end within ``duration_s`` (ProfileError naming ``name``.duration_s otherwise)."""
        self._ramp = _RampTo(initial_n, level_n, t0, rate)
        _not_less(f'{name}.duration_s', duration_s, starts, t0 + self._ramp.time_s,
                  f'the ramp from {initial_n:g} N to {level_n:g} N at {rate:g} N/s must finish within the experiment')

    @property
    def ramp_time_s(self) -> float:
        """How long the ramp from ``initial_n`` to ``level_n`` takes [s]."""
        return self._ramp.time_s

    def peak(self, start_n: float | None = 0.0) -> tuple[float, float]:
        """Closed form of :meth:`Profile.peak`: ``max(initial_n, level_n)`` and the ramp rate (or the start jump)."""
        f, rate = self._ramp.peak()
        return f, max(rate, self._start_jump_rate(start_n))

    def _value(self, t: float) -> tuple[float, float]:
        return self._ramp.value(t)

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self._ramp.values(t)


class Step(_Ramped):
    """Force step from ``initial_n`` to ``level_n`` at ``at_s``, ramped at ``ramp_rate_n_per_s``.

    The force does not jump: from ``at_s`` it ramps linearly at
    ``ramp_rate_n_per_s`` until it reaches ``level_n`` (after
    ``|level_n - initial_n| / ramp_rate_n_per_s``), then holds it. The
    derivative is ``+-ramp_rate_n_per_s`` during the ramp, 0 elsewhere (the
    right-hand derivative at both kinks). A jump made the sim's MF-ITSMFC peak
    at 0.42 N (the trip is at 0.30 N); the default rate and its measurement:
    :data:`DEFAULT_RAMP_RATE_N_PER_S`.

    Args:
        level_n: force after the step [N], >= 0.
        at_s: time the ramp starts [s], >= 0 and < ``duration_s``.
        duration_s: length of the experiment [s], > ``at_s``, and the ramp must
            finish within it.
        initial_n: force before the step [N], >= 0.
        ramp_rate_n_per_s: ramp rate [N/s], > 0 and <= 1000.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'step'

    def __init__(self, level_n: float, at_s: float, duration_s: float, initial_n: float = 0.0,
                 ramp_rate_n_per_s: float = DEFAULT_RAMP_RATE_N_PER_S) -> None:
        """Check the parameters; see the class docstring."""
        self.level_n = _non_negative('step.level_n', level_n, 'N', _PUSH)
        self.at_s = _non_negative('step.at_s', at_s, 's', 'the profile starts at t = 0')
        self._duration_s = _positive('step.duration_s', duration_s, 's', 'length of the experiment')
        _greater('step.duration_s', self._duration_s, 'step.at_s', self.at_s)
        self.initial_n = _non_negative('step.initial_n', initial_n, 'N', _PUSH)
        self.ramp_rate_n_per_s = _ramp_rate('step.ramp_rate_n_per_s', ramp_rate_n_per_s)
        self._set_ramp('step', self.initial_n, self.level_n, self.at_s, self.ramp_rate_n_per_s, self._duration_s,
                       'step.at_s + the ramp time')
        super().__init__()

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``level_n``, ``at_s``, ``duration_s``, ``initial_n``, ``ramp_rate_n_per_s``.

        """
        return {
            'kind': self.kind,
            'level_n': self.level_n,
            'at_s': self.at_s,
            'duration_s': self._duration_s,
            'initial_n': self.initial_n,
            'ramp_rate_n_per_s': self.ramp_rate_n_per_s,
        }


class Ramp(Profile):
    """Linear ramp from ``start_n`` at ``start_s`` to ``end_n`` at ``end_s``, constant before and after.

    Args:
        start_n: force before and at the start of the ramp [N], >= 0.
        end_n: force at the end of the ramp and after [N], >= 0.
        start_s: start of the ramp [s], >= 0.
        end_s: end of the ramp [s], > ``start_s``.
        duration_s: length of the experiment [s], >= ``end_s``.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'ramp'

    def __init__(self, start_n: float, end_n: float, start_s: float, end_s: float, duration_s: float) -> None:
        """Check the parameters; see the class docstring."""
        self.start_n = _non_negative('ramp.start_n', start_n, 'N', _PUSH)
        self.end_n = _non_negative('ramp.end_n', end_n, 'N', _PUSH)
        self.start_s = _non_negative('ramp.start_s', start_s, 's', 'the profile starts at t = 0')
        self.end_s = _number('ramp.end_s', end_s, 's')
        _greater('ramp.end_s', self.end_s, 'ramp.start_s', self.start_s)
        self._duration_s = _positive('ramp.duration_s', duration_s, 's', 'length of the experiment')
        _not_less(
            'ramp.duration_s',
            self._duration_s,
            'ramp.end_s',
            self.end_s,
            'the ramp must finish within the experiment',
        )
        self._slope = (self.end_n - self.start_n) / (self.end_s - self.start_s)
        super().__init__()

    @property
    def slope_n_per_s(self) -> float:
        """Slope of the ramp [N/s]."""
        return self._slope

    def peak(self, start_n: float | None = 0.0) -> tuple[float, float]:
        """Closed form of :meth:`Profile.peak`: the larger end force and ``|slope|`` (or the start jump)."""
        return max(self.start_n, self.end_n), max(abs(self._slope), self._start_jump_rate(start_n))

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``start_n``, ``end_n``, ``start_s``, ``end_s``, ``duration_s``.

        """
        return {
            'kind': self.kind,
            'start_n': self.start_n,
            'end_n': self.end_n,
            'start_s': self.start_s,
            'end_s': self.end_s,
            'duration_s': self._duration_s,
        }

    def _value(self, t: float) -> tuple[float, float]:
        if t < self.start_s:
            return self.start_n, 0.0
        if t < self.end_s:
            return self.start_n + self._slope * (t - self.start_s), self._slope
        return self.end_n, 0.0

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        on = (t >= self.start_s) & (t < self.end_s)
        f = np.where(t < self.start_s, self.start_n, self.end_n)
        f[on] = self.start_n + self._slope * (t[on] - self.start_s)
        return f, np.where(on, self._slope, 0.0)


class Hold(_Ramped):
    """Constant force, reached by a ramp from ``initial_n`` at ``ramp_rate_n_per_s`` from ``t = 0``.

    The ramp starts from the current desired force: 0 N by default (the
    trajectory_server publishes 0 N before a start); in a ``sequence`` built by
    :func:`make_profile`, the previous item's final force. A hold that jumped
    to 0.2 N overshot to 0.20-0.29 N on the real-time graph and tripped on its
    own (issue 13); the default rate and its measurement:
    :data:`DEFAULT_RAMP_RATE_N_PER_S`.

    Args:
        level_n: force [N], >= 0.
        duration_s: length of the experiment [s], > 0, at least the ramp time.
        ramp_rate_n_per_s: ramp rate [N/s], > 0 and <= 1000.
        initial_n: force the ramp starts from [N], >= 0.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'hold'

    def __init__(self, level_n: float, duration_s: float, ramp_rate_n_per_s: float = DEFAULT_RAMP_RATE_N_PER_S,
                 initial_n: float = 0.0) -> None:
        """Check the parameters; see the class docstring."""
        self.level_n = _non_negative('hold.level_n', level_n, 'N', _PUSH)
        self._duration_s = _positive('hold.duration_s', duration_s, 's', 'length of the experiment')
        self.ramp_rate_n_per_s = _ramp_rate('hold.ramp_rate_n_per_s', ramp_rate_n_per_s)
        self.initial_n = _non_negative('hold initial force', initial_n, 'N', _PUSH)
        self._set_ramp('hold', self.initial_n, self.level_n, 0.0, self.ramp_rate_n_per_s, self._duration_s,
                       'the ramp time')
        super().__init__()

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``level_n``, ``duration_s``, ``ramp_rate_n_per_s``, ``initial_n``.

        """
        return {'kind': self.kind, 'level_n': self.level_n, 'duration_s': self._duration_s,
                'ramp_rate_n_per_s': self.ramp_rate_n_per_s, 'initial_n': self.initial_n}
