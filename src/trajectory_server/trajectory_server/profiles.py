"""Desired contact-force profiles: S-curve, raised-cosine sine, step, ramp, hold, CSV and sequences.

A :class:`Profile` gives the desired pushing force ``f_d`` [N] and its time
derivative [N/s] at a time ``t`` [s] since the start of the experiment. Both
are analytic. :meth:`Profile.evaluate` works on one float with the ``math``
module (it runs at 1 kHz inside the trajectory_server node);
:meth:`Profile.sample` does the same on a numpy array for offline tools and
gives the same values.

Time conventions, shared by every profile:

* before ``t = 0`` the value at ``t = 0`` is held, with derivative 0;
* from :attr:`Profile.duration_s` on (the experiment ends there) the final
  value is held, with derivative 0;
* at a kink the derivative is the one of the piece that starts there (the
  right-hand derivative).

The paper's profiles are the S-curve, eqs. (51)-(52) (with eq. (52)
corrected, see :class:`SCurve`), and the raised-cosine sine, eq. (53).
:class:`Step` and :class:`Hold` do not jump: they ramp to their level at
``ramp_rate_n_per_s`` (default :data:`DEFAULT_RAMP_RATE_N_PER_S`, chosen from a
measurement, see there).

Limits: :meth:`Profile.peak` gives a profile's largest desired force and rate
as the 1 kHz graph samples it, and :func:`check_limits` refuses a profile over
:data:`LIMITS_SCHEMA` (``limits.max_force_n``: the safety force limit of
:data:`ear_force_safety.core.SAFETY_SCHEMA` minus :data:`FORCE_MARGIN_N`;
``limits.max_rate_n_per_s``), so the desired force can never ask for a trip.

:data:`PROFILE_SCHEMA` and :func:`make_profile` build a profile from dotted
parameters (``profile: scurve``, ``scurve.amplitude_n: 0.2``, ...), so the ROS
node and the offline tools build profiles the same way.
"""

from __future__ import annotations

import bisect
import csv
import hashlib
import io
import math
from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from ear_force_common.interfaces import SAMPLE_TIME_NS
from ear_force_common.params import ParamError, ParamSpec, Schema
from ear_force_safety.core import SAFETY_SCHEMA

__all__ = [
    'DEFAULT_MAX_RATE_N_PER_S',
    'DEFAULT_RAMP_RATE_N_PER_S',
    'FORCE_MARGIN_N',
    'LIMITS_SCHEMA',
    'PROFILE_KINDS',
    'PROFILE_SCHEMA',
    'CsvProfile',
    'Hold',
    'Profile',
    'ProfileError',
    'RaisedCosineSine',
    'Ramp',
    'SCurve',
    'Sequence',
    'Step',
    'check_limits',
    'make_profile',
]

FloatArray = npt.NDArray[np.float64]

CSV_TIME = 'time_s'
CSV_FORCE = 'force_n'
CSV_RATE = 'force_rate_n_per_s'

CSV_NEGATIVE_TOL_N = 1e-12
"""How far below 0 N a CSV profile's cubic interpolant may dip (rounding) before it is rejected."""

SAMPLE_TIME_S = SAMPLE_TIME_NS * 1e-9
"""The graph's sample time [s]: :meth:`Profile.peak` samples there, a jump counts as its size over one sample."""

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

FORCE_MARGIN_N = 0.05
"""Margin [N] between the safety force limit and the largest desired force a profile may ask for.

The simulated laws overshoot a ramped 0.2 N by at most 0.03 N (0.229 N, see
:data:`DEFAULT_RAMP_RATE_N_PER_S`); the margin covers that overshoot plus the
sensor noise (0.6 mN rms) with room to spare.
"""

DEFAULT_MAX_RATE_N_PER_S = 1.0
"""Default ``limits.max_rate_n_per_s`` [N/s].

The paper's fastest profile, the 1 Hz sine (53) at 0.2 N, changes at up to
pi A f_s = 0.63 N/s; 1 N/s admits it with 60 % to spare and refuses anything
close to a jump (0.2 N in one sample is 200 N/s). At the limits themselves
(0.25 N, 1 N/s) a hold from rest, a step and a 1 Hz sine peak at 0.249, 0.257
and 0.256 N with PI-DOB, MB-ITSMFC and AITSMFC (200 seeds, no trip). The limits
are a cap, not a guarantee: MF-ITSMFC trips 67 of 200 steps ramped at 1 N/s
after 0.6 s at 0 N (see :data:`DEFAULT_RAMP_RATE_N_PER_S`).
"""


class ProfileError(ParamError):
    """A profile parameter or profile file that cannot be used; the message says which and why.

    A :class:`~ear_force_common.params.ParamError`, hence a :class:`ValueError`.
    """


def _number(name: str, value: Any, unit: str) -> float:
    """Return ``value`` as a finite float.

    Args:
        name: dotted parameter name for the message.
        value: the value to check.
        unit: unit text for the message.

    Returns:
        The value as a float.

    Raises:
        ProfileError: not a real number, or not finite.

    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ProfileError(f'{name} = {value!r} must be a number [{unit}]')
    v = float(value)
    if not math.isfinite(v):
        raise ProfileError(f'{name} = {v!r} must be a finite number [{unit}]')
    return v


def _non_negative(name: str, value: Any, unit: str, what: str) -> float:
    v = _number(name, value, unit)
    if v < 0.0:
        raise ProfileError(f'{name} = {v!r} must be >= 0 [{unit}]: {what}')
    return v


def _positive(name: str, value: Any, unit: str, what: str) -> float:
    v = _number(name, value, unit)
    if v <= 0.0:
        raise ProfileError(f'{name} = {v!r} must be > 0 [{unit}]: {what}')
    return v


def _greater(name: str, value: float, other: str, other_value: float) -> None:
    if not value > other_value:
        raise ProfileError(f'{name} = {value!r} must be greater than {other} = {other_value!r}')


def _not_less(name: str, value: float, other: str, other_value: float, why: str) -> None:
    if value < other_value:
        raise ProfileError(f'{name} = {value!r} must be at least {other} = {other_value!r} ({why})')


_PUSH = 'forces are pushing forces, a negative desired force is invalid'


class Profile(ABC):
    """A desired contact-force profile ``f_d(t)`` with its analytic derivative.

    Subclasses implement :meth:`_value` and :meth:`_values` for
    ``0 <= t < duration_s`` and call ``super().__init__()`` once their
    attributes are set; this class handles times outside that interval.
    """

    kind: ClassVar[str]
    """Profile kind, as in :data:`PROFILE_KINDS`."""

    def __init__(self) -> None:
        """Cache the held start and end values; call at the end of a subclass ``__init__``."""
        self._initial = self._value(0.0)[0]
        self._final = self._final_value()

    _duration_s: float
    """Set by every subclass's ``__init__`` before it calls ``super().__init__()``."""

    @property
    def duration_s(self) -> float:
        """Time [s] at which the profile has finished (the experiment ends there)."""
        return self._duration_s

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """Kind and all parameters, for run metadata.

        Returns:
            ``{'kind': ..., <parameter>: <value>, ...}`` with plain Python values.

        """

    @abstractmethod
    def _value(self, t: float) -> tuple[float, float]:
        """Value and derivative for ``0 <= t < duration_s``."""

    @abstractmethod
    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Vectorised :meth:`_value`, same arithmetic, for a 1-D array in ``[0, duration_s)``."""

    def _final_value(self) -> float:
        """The value held from :attr:`duration_s` on."""
        return self._value(self.duration_s)[0]

    @property
    def final_n(self) -> float:
        """Force [N] held from :attr:`duration_s` on."""
        return self._final

    def evaluate(self, t: float) -> tuple[float, float]:
        """Desired force and its time derivative at one time.

        Args:
            t: time since the start of the experiment [s].

        Returns:
            ``(f_d, df_d/dt)`` in N and N/s, as floats.

        Raises:
            ProfileError: ``t`` is NaN.

        """
        t = float(t)
        if t < 0.0:
            return self._initial, 0.0
        if t >= self.duration_s:
            return self._final, 0.0
        if math.isnan(t):
            raise ProfileError(f'{self.kind}: t = nan is not a time')
        return self._value(t)

    def sample(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Desired force and its time derivative at many times; the values of :meth:`evaluate`.

        Args:
            t: times since the start of the experiment [s], any shape.

        Returns:
            ``(f_d, df_d/dt)`` in N and N/s, float arrays of the shape of ``t``.

        Raises:
            ProfileError: ``t`` holds NaN.

        """
        arr = np.asarray(t, dtype=float)
        flat = arr.ravel()
        if np.isnan(flat).any():
            raise ProfileError(f'{self.kind}: t holds nan, which is not a time')
        f = np.empty_like(flat)
        df = np.zeros_like(flat)
        before = flat < 0.0
        after = flat >= self.duration_s
        inside = ~(before | after)
        f[before] = self._initial
        f[after] = self._final
        if inside.any():
            f[inside], df[inside] = self._values(flat[inside])
        return f.reshape(arr.shape), df.reshape(arr.shape)

    def peak(self, start_n: float | None = 0.0) -> tuple[float, float]:
        """The largest desired force and rate the graph would publish, sampled at its sample time.

        The profile is sampled at ``t_k = k t_s`` (:data:`SAMPLE_TIME_S`), ``k = 0 ..``
        up to :attr:`duration_s`, as the trajectory_server node and the offline runner
        do. The rate is the larger of the analytic derivative and the change between
        two samples over ``t_s``, so a jump (a sequence's items that do not meet, a
        profile that does not start at ``start_n``) counts as its size over one
        sample. Kinds with a closed form override this with the same result.

        Args:
            start_n: the desired force before the profile starts [N] (the node
                publishes 0 N before a start); the jump from it to the value at
                ``t = 0`` counts as a rate. None: no jump is counted.

        Returns:
            ``(max |f_d| [N], max |df_d/dt| [N/s])``.

        """
        ts = SAMPLE_TIME_S
        n = int(round(self.duration_s / ts)) + 1
        peak_f, peak_rate = 0.0, 0.0
        prev = None if start_n is None else float(start_n)
        chunk = 1_000_000                              # bounded memory for long profiles
        for k0 in range(0, n, chunk):
            f, df = self.sample(np.arange(k0, min(n, k0 + chunk)) * ts)
            peak_f = max(peak_f, float(np.max(np.abs(f))))
            steps = np.abs(np.diff(f)) if prev is None else np.abs(np.diff(f, prepend=prev))
            peak_rate = max(peak_rate, float(np.max(np.abs(df))), float(np.max(steps, initial=0.0)) / ts)
            prev = float(f[-1])
        return peak_f, peak_rate

    def _start_jump_rate(self, start_n: float | None) -> float:
        """The rate [N/s] of the jump from ``start_n`` onto the value at ``t = 0``, over one sample."""
        return 0.0 if start_n is None else abs(self._initial - float(start_n)) / SAMPLE_TIME_S

    def __repr__(self) -> str:
        """Class name and parameters."""
        args = ', '.join(f'{k}={v!r}' for k, v in self.describe().items() if k != 'kind')
        return f'{type(self).__name__}({args})'


class SCurve(Profile):
    """Smooth S-curve from 0 to ``amplitude_n``, paper eq. (51) ``f_d = A f_scurve(t; a, b)``.

    With ``r = (t - a)/(b - a)`` the normalised S-curve is::

        f_scurve = 0              for r <= 0
                   2 r^2          for 0 <= r <= 1/2
                   1 - 2 (1-r)^2  for 1/2 <= r <= 1
                   1              for r >= 1

    This is a correction of eq. (52) as printed: the paper prints
    ``2 (t-a)/(b-a)`` and ``1 - 2 (t-b)/(b-a)``, which are discontinuous at
    ``a``, ``(a+b)/2`` and ``b``. The corrected curve is continuous with a
    continuous derivative, rises monotonically, and its steepest slope is
    ``2 A/(b - a)`` at ``(a + b)/2``.

    Args:
        amplitude_n: steady-state force ``A`` [N], >= 0.
        start_s: start ``a`` of the transition [s], >= 0.
        end_s: end ``b`` of the transition [s], > ``start_s``.
        duration_s: length of the experiment [s], >= ``end_s``.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'scurve'

    def __init__(
        self, amplitude_n: float = 0.2, start_s: float = 0.6, end_s: float = 1.6, duration_s: float = 5.0
    ) -> None:
        """Check the parameters; see the class docstring."""
        self.amplitude_n = _non_negative('scurve.amplitude_n', amplitude_n, 'N', _PUSH)
        self.start_s = _non_negative('scurve.start_s', start_s, 's', 'the profile starts at t = 0')
        self.end_s = _number('scurve.end_s', end_s, 's')
        _greater('scurve.end_s', self.end_s, 'scurve.start_s', self.start_s)
        self._duration_s = _positive('scurve.duration_s', duration_s, 's', 'length of the experiment')
        _not_less(
            'scurve.duration_s',
            self._duration_s,
            'scurve.end_s',
            self.end_s,
            'the transition must finish within the experiment',
        )
        self._width = self.end_s - self.start_s
        self._rate = 4.0 * self.amplitude_n / self._width
        super().__init__()

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``amplitude_n``, ``start_s``, ``end_s``, ``duration_s``.

        """
        return {
            'kind': self.kind,
            'amplitude_n': self.amplitude_n,
            'start_s': self.start_s,
            'end_s': self.end_s,
            'duration_s': self._duration_s,
        }

    def _value(self, t: float) -> tuple[float, float]:
        r = (t - self.start_s) / self._width
        if r <= 0.0:
            return 0.0, 0.0
        if r < 0.5:
            return 2.0 * self.amplitude_n * (r * r), self._rate * r
        if r < 1.0:
            q = 1.0 - r
            return self.amplitude_n - 2.0 * self.amplitude_n * (q * q), self._rate * q
        return self.amplitude_n, 0.0

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        r = (t - self.start_s) / self._width
        q = 1.0 - r
        rising = (r > 0.0) & (r < 0.5)
        easing = (r >= 0.5) & (r < 1.0)
        f = np.where(r >= 1.0, self.amplitude_n, 0.0)
        df = np.zeros_like(r)
        f[rising] = 2.0 * self.amplitude_n * (r[rising] * r[rising])
        df[rising] = self._rate * r[rising]
        f[easing] = self.amplitude_n - 2.0 * self.amplitude_n * (q[easing] * q[easing])
        df[easing] = self._rate * q[easing]
        return f, df


class RaisedCosineSine(Profile):
    """Raised-cosine sine from 0 N, paper eq. (53) ``f_d = A (1 - cos(2 pi f t))/2``.

    Starts at 0 N with zero slope, peaks at ``A`` at ``t = 1/(2 f)`` and is
    back at 0 N at ``t = 1/f``.

    Args:
        amplitude_n: peak force ``A`` [N], >= 0.
        frequency_hz: frequency ``f_s`` [Hz], > 0.
        duration_s: length of the experiment [s], > 0. The value there is held
            afterwards; a whole number of periods ends at 0 N.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'sine'

    def __init__(self, amplitude_n: float = 0.2, frequency_hz: float = 0.5, duration_s: float = 10.0) -> None:
        """Check the parameters; see the class docstring."""
        self.amplitude_n = _non_negative('sine.amplitude_n', amplitude_n, 'N', _PUSH)
        self.frequency_hz = _positive('sine.frequency_hz', frequency_hz, 'Hz', 'frequency f_s of eq. (53)')
        self._duration_s = _positive('sine.duration_s', duration_s, 's', 'length of the experiment')
        self._omega = 2.0 * math.pi * self.frequency_hz
        self._half = 0.5 * self.amplitude_n
        self._half_omega = self._half * self._omega
        super().__init__()

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``amplitude_n``, ``frequency_hz``, ``duration_s``.

        """
        return {
            'kind': self.kind,
            'amplitude_n': self.amplitude_n,
            'frequency_hz': self.frequency_hz,
            'duration_s': self._duration_s,
        }

    def _value(self, t: float) -> tuple[float, float]:
        phase = self._omega * t
        return self._half * (1.0 - math.cos(phase)), self._half_omega * math.sin(phase)

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        phase = self._omega * t
        return self._half * (1.0 - np.cos(phase)), self._half_omega * np.sin(phase)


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


class Step(Profile):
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
        self._ramp = _RampTo(self.initial_n, self.level_n, self.at_s, self.ramp_rate_n_per_s)
        _not_less('step.duration_s', self._duration_s, 'step.at_s + the ramp time', self.at_s + self._ramp.time_s,
                  f'the ramp from {self.initial_n:g} N to {self.level_n:g} N at {self.ramp_rate_n_per_s:g} N/s '
                  'must finish within the experiment')
        super().__init__()

    @property
    def ramp_time_s(self) -> float:
        """How long the ramp from ``initial_n`` to ``level_n`` takes [s]."""
        return self._ramp.time_s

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

    def peak(self, start_n: float | None = 0.0) -> tuple[float, float]:
        """Closed form of :meth:`Profile.peak`: ``max(initial_n, level_n)`` and the ramp rate (or the start jump)."""
        f, rate = self._ramp.peak()
        return f, max(rate, self._start_jump_rate(start_n))

    def _value(self, t: float) -> tuple[float, float]:
        return self._ramp.value(t)

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self._ramp.values(t)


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


class Hold(Profile):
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
        self._ramp = _RampTo(self.initial_n, self.level_n, 0.0, self.ramp_rate_n_per_s)
        _not_less('hold.duration_s', self._duration_s, 'the ramp time', self._ramp.time_s,
                  f'the ramp from {self.initial_n:g} N to {self.level_n:g} N at {self.ramp_rate_n_per_s:g} N/s '
                  'must finish within the experiment')
        super().__init__()

    @property
    def ramp_time_s(self) -> float:
        """How long the ramp from ``initial_n`` to ``level_n`` takes [s]."""
        return self._ramp.time_s

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``level_n``, ``duration_s``, ``ramp_rate_n_per_s``, ``initial_n``.

        """
        return {'kind': self.kind, 'level_n': self.level_n, 'duration_s': self._duration_s,
                'ramp_rate_n_per_s': self.ramp_rate_n_per_s, 'initial_n': self.initial_n}

    def peak(self, start_n: float | None = 0.0) -> tuple[float, float]:
        """Closed form of :meth:`Profile.peak`: ``max(initial_n, level_n)`` and the ramp rate (or the start jump)."""
        f, rate = self._ramp.peak()
        return f, max(rate, self._start_jump_rate(start_n))

    def _value(self, t: float) -> tuple[float, float]:
        return self._ramp.value(t)

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self._ramp.values(t)


class CsvProfile(Profile):
    """Force profile read from a CSV file with a header ``time_s,force_n[,force_rate_n_per_s]``.

    Without a ``force_rate_n_per_s`` column the force is interpolated linearly
    between rows and the derivative is the slope of the segment (right-hand
    slope at a row). With it, the force is the cubic Hermite interpolant
    through the rows' forces and rates: it passes through every row with the
    given rate there, and its derivative is exactly the derivative of the
    interpolated force. A file whose interpolant dips below 0 N between rows
    is rejected.

    Before the first row's time its force is held (derivative 0); the profile
    ends at the last row's time. Blank lines are skipped; columns may be in
    any order, other columns are rejected (a misspelt rate column would
    otherwise be silently ignored).

    Args:
        path: the CSV file.

    Raises:
        ProfileError: the file is missing or unreadable, a column is missing or
            unknown, there are fewer than 2 data rows, or a row holds a value
            that is not a number, NaN or inf, a time not greater than the
            previous one, a negative time or a negative force. The message
            names the file, the data row (1-based, header not counted) and the
            problem.

    """

    kind = 'csv'

    def __init__(self, path: str | Path) -> None:
        """Read and check the file; see the class docstring."""
        self.path = Path(path)
        times, forces, rates = self._read(self.path)
        self._times = times
        self._forces = forces
        self._has_rate = rates is not None
        self._t_arr = np.asarray(times, dtype=float)
        self._duration_s = times[-1]
        n = len(times) - 1
        if rates is None:
            self._slopes = [(forces[i + 1] - forces[i]) / (times[i + 1] - times[i]) for i in range(n)]
            self._slope_arr = np.asarray(self._slopes, dtype=float)
            self._f_arr = np.asarray(forces, dtype=float)
        else:
            self._rates = rates
            self._cubic(times, forces, rates)
        super().__init__()

    def _fail(self, row: int | None, line: int | None, problem: str) -> ProfileError:
        where = f'{self.path}'
        if row is not None:
            where += f': data row {row}'
        if line is not None:
            where += f' (line {line})'
        return ProfileError(f'{where}: {problem}')

    def _read(self, path: Path) -> tuple[list[float], list[float], list[float] | None]:
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise self._fail(None, None, f'cannot read profile CSV ({exc.strerror})') from None
        self._sha256 = hashlib.sha256(raw).hexdigest()
        try:
            lines = list(enumerate(csv.reader(io.StringIO(raw.decode('utf-8-sig'), newline='')), start=1))
        except (csv.Error, UnicodeDecodeError) as exc:
            raise self._fail(None, None, f'not a CSV text file ({exc})') from None
        rows = [(num, [c.strip() for c in cells]) for num, cells in lines if any(c.strip() for c in cells)]
        if not rows:
            raise self._fail(None, None, f'empty; expected a header {CSV_TIME},{CSV_FORCE}')
        header_line, header = rows[0]
        allowed = (CSV_TIME, CSV_FORCE, CSV_RATE)
        for name in header:
            if name not in allowed:
                raise self._fail(
                    None,
                    None,
                    f'unknown column {name!r} in the header (line {header_line}); '
                    f'allowed: {", ".join(allowed)}',
                )
        if len(set(header)) != len(header):
            raise self._fail(None, None, f'a column appears twice in the header (line {header_line})')
        for name in (CSV_TIME, CSV_FORCE):
            if name not in header:
                raise self._fail(
                    None,
                    None,
                    f'missing column {name!r}; the header (line {header_line}) '
                    f'must hold {CSV_TIME},{CSV_FORCE} and may hold {CSV_RATE}',
                )
        col = {name: header.index(name) for name in header}
        data = rows[1:]
        if len(data) < 2:
            raise self._fail(None, None, f'has {len(data)} data row(s); a profile needs at least 2')
        times: list[float] = []
        forces: list[float] = []
        rates: list[float] | None = [] if CSV_RATE in col else None
        for row, (line, cells) in enumerate(data, start=1):
            if len(cells) != len(header):
                raise self._fail(row, line, f'has {len(cells)} field(s), the header has {len(header)}')
            vals: dict[str, float] = {}
            for name, idx in col.items():
                try:
                    v = float(cells[idx])
                except ValueError:
                    raise self._fail(row, line, f'{name} = {cells[idx]!r} is not a number') from None
                if not math.isfinite(v):
                    raise self._fail(row, line, f'{name} = {cells[idx]!r} is not finite (NaN or inf)')
                vals[name] = v
            t, f = vals[CSV_TIME], vals[CSV_FORCE]
            if t < 0.0:
                raise self._fail(row, line, f'{CSV_TIME} = {t!r} is negative; the profile starts at t = 0')
            if times and not t > times[-1]:
                raise self._fail(
                    row,
                    line,
                    f"{CSV_TIME} = {t!r} is not greater than the previous row's "
                    f'{times[-1]!r}; time must be strictly increasing',
                )
            if f < 0.0:
                raise self._fail(row, line, f'{CSV_FORCE} = {f!r} is negative; {_PUSH}')
            times.append(t)
            forces.append(f)
            if rates is not None:
                rates.append(vals[CSV_RATE])
        return times, forces, rates

    def _cubic(self, times: list[float], forces: list[float], rates: list[float]) -> None:
        """Hermite coefficients per segment, ``f = ((c3 s + c2) s + c1) s + c0``, ``s = (t - t_i)/h_i``."""
        c0, c1, c2, c3, h = [], [], [], [], []
        for i in range(len(times) - 1):
            hi = times[i + 1] - times[i]
            p0, p1, m0, m1 = forces[i], forces[i + 1], rates[i] * hi, rates[i + 1] * hi
            a2 = 3.0 * (p1 - p0) - 2.0 * m0 - m1
            a3 = 2.0 * (p0 - p1) + m0 + m1
            # Lowest force in the segment: at an interior root of f'(s) = c1 + 2 c2 s + 3 c3 s^2.
            for s in _roots_in_unit(3.0 * a3, 2.0 * a2, m0):
                low = ((a3 * s + a2) * s + m0) * s + p0
                if low < -CSV_NEGATIVE_TOL_N:
                    raise self._fail(
                        i + 1,
                        None,
                        f'between data rows {i + 1} and {i + 2} the cubic through '
                        f'the forces and {CSV_RATE} dips to {low:.3g} N; {_PUSH}',
                    )
            c0.append(p0)
            c1.append(m0)
            c2.append(a2)
            c3.append(a3)
            h.append(hi)
        self._c = (c0, c1, c2, c3, h)
        self._c_arr = tuple(np.asarray(c, dtype=float) for c in self._c)

    def describe(self) -> dict[str, Any]:
        """Kind, file and a summary of its contents.

        Returns:
            ``kind``, ``path``, ``sha256`` of the file, ``rows``, ``has_rate``,
            ``interpolation`` (``'linear'`` or ``'cubic_hermite'``), ``duration_s``.

        """
        return {
            'kind': self.kind,
            'path': str(self.path),
            'sha256': self._sha256,
            'rows': len(self._times),
            'has_rate': self._has_rate,
            'interpolation': 'cubic_hermite' if self._has_rate else 'linear',
            'duration_s': self._duration_s,
        }

    def _final_value(self) -> float:
        return self._forces[-1]

    def _value(self, t: float) -> tuple[float, float]:
        i = bisect.bisect_right(self._times, t) - 1
        if i < 0:
            return self._forces[0], 0.0
        if not self._has_rate:
            slope = self._slopes[i]
            return self._forces[i] + slope * (t - self._times[i]), slope
        c0, c1, c2, c3, h = (c[i] for c in self._c)
        s = (t - self._times[i]) / h
        return ((c3 * s + c2) * s + c1) * s + c0, ((3.0 * c3 * s + 2.0 * c2) * s + c1) / h

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        idx = np.searchsorted(self._t_arr, t, side='right') - 1
        before = idx < 0
        i = np.maximum(idx, 0)
        if not self._has_rate:
            slope = self._slope_arr[i]
            f = self._f_arr[i] + slope * (t - self._t_arr[i])
            df = slope
        else:
            c0, c1, c2, c3, h = (c[i] for c in self._c_arr)
            s = (t - self._t_arr[i]) / h
            f = ((c3 * s + c2) * s + c1) * s + c0
            df = ((3.0 * c3 * s + 2.0 * c2) * s + c1) / h
        return np.where(before, self._forces[0], f), np.where(before, 0.0, df)


def _roots_in_unit(a: float, b: float, c: float) -> list[float]:
    """Real roots of ``a s^2 + b s + c`` strictly inside ``(0, 1)``."""
    if a == 0.0:
        roots = [] if b == 0.0 else [-c / b]
    else:
        disc = b * b - 4.0 * a * c
        if disc < 0.0:
            return []
        sq = math.sqrt(disc)
        roots = [(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)]
    return [s for s in roots if 0.0 < s < 1.0]


class Sequence(Profile):
    """Profiles played one after another.

    Each profile starts when the previous one ends, its own ``t = 0`` shifted
    to that time; the duration is the sum of the durations. Where a profile
    ends at a different force than the next starts at, the force jumps (as in
    :class:`Step`, the jump has no finite derivative and none is reported).

    Args:
        profiles: the profiles, at least one.

    Raises:
        ProfileError: no profiles, or an item that is not a :class:`Profile`.

    """

    kind = 'sequence'

    def __init__(self, profiles: Iterable[Profile]) -> None:
        """Check the items and compute their start times; see the class docstring."""
        items = list(profiles)
        if not items:
            raise ProfileError('sequence.items is empty; a sequence needs at least one profile')
        for k, item in enumerate(items):
            if not isinstance(item, Profile):
                raise ProfileError(f'sequence.items[{k}] = {item!r} is not a Profile')
        self.profiles: tuple[Profile, ...] = tuple(items)
        starts = [0.0]
        for item in items[:-1]:
            starts.append(starts[-1] + item.duration_s)
        self._starts = starts
        self._starts_arr = np.asarray(starts, dtype=float)
        self._duration_s = starts[-1] + items[-1].duration_s
        super().__init__()

    @property
    def starts_s(self) -> tuple[float, ...]:
        """Start time [s] of each item within the sequence."""
        return tuple(self._starts)

    def describe(self) -> dict[str, Any]:
        """Kind, duration and each item's description with its start time in the sequence.

        Returns:
            ``kind``, ``duration_s``, ``items``: a list of item descriptions,
            each with an added ``offset_s``, its start time within the sequence.

        """
        return {
            'kind': self.kind,
            'duration_s': self._duration_s,
            'items': [
                {**p.describe(), 'offset_s': s} for p, s in zip(self.profiles, self._starts, strict=True)
            ],
        }

    def _final_value(self) -> float:
        return self.profiles[-1].final_n

    def _value(self, t: float) -> tuple[float, float]:
        i = bisect.bisect_right(self._starts, t) - 1
        return self.profiles[i].evaluate(t - self._starts[i])

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        idx = np.searchsorted(self._starts_arr, t, side='right') - 1
        f = np.empty_like(t)
        df = np.empty_like(t)
        for i, (item, start) in enumerate(zip(self.profiles, self._starts, strict=True)):
            mask = idx == i
            if mask.any():
                f[mask], df[mask] = item.sample(t[mask] - start)
        return f, df


PROFILE_KINDS: tuple[str, ...] = ('scurve', 'sine', 'step', 'ramp', 'hold', 'csv', 'sequence')
"""Profile kinds accepted by the ``profile`` parameter."""

_LIVE = False  # a profile is fixed for a run; the node rebuilds it between runs only

PROFILE_SCHEMA = Schema(
    'trajectory_server.profile',
    (
        ParamSpec('profile', 'scurve', '-', 'desired-force profile kind', choices=PROFILE_KINDS, live=_LIVE),
        ParamSpec(
            'scurve.amplitude_n', 0.2, 'N', 'S-curve steady-state force A, eq. (51)', lo=0.0, live=_LIVE
        ),
        ParamSpec(
            'scurve.start_s', 0.6, 's', 'S-curve transition start a, eq. (52) (corrected)', lo=0.0, live=_LIVE
        ),
        ParamSpec(
            'scurve.end_s',
            1.6,
            's',
            'S-curve transition end b > a, eq. (52) (corrected)',
            lo=0.0,
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec(
            'scurve.duration_s', 5.0, 's', 'S-curve experiment length, >= b', lo=0.0, lo_open=True, live=_LIVE
        ),
        ParamSpec(
            'sine.amplitude_n', 0.2, 'N', 'raised-cosine sine peak force A, eq. (53)', lo=0.0, live=_LIVE
        ),
        ParamSpec(
            'sine.frequency_hz',
            0.5,
            'Hz',
            'raised-cosine sine frequency f_s, eq. (53)',
            lo=0.0,
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec(
            'sine.duration_s',
            10.0,
            's',
            'raised-cosine sine experiment length',
            lo=0.0,
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec('step.level_n', 0.2, 'N', 'step force after the step', lo=0.0, live=_LIVE),
        ParamSpec('step.at_s', 0.6, 's', 'step time', lo=0.0, live=_LIVE),
        ParamSpec(
            'step.duration_s',
            5.0,
            's',
            'step experiment length, > step.at_s',
            lo=0.0,
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec('step.initial_n', 0.0, 'N', 'step force before the step', lo=0.0, live=_LIVE),
        ParamSpec(
            'step.ramp_rate_n_per_s',
            DEFAULT_RAMP_RATE_N_PER_S,
            'N/s',
            'step: rate of the ramp from step.initial_n to step.level_n (no jump)',
            lo=_RAMP_RATE_RANGE[0],
            hi=_RAMP_RATE_RANGE[1],
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec('ramp.start_n', 0.0, 'N', 'ramp force before and at ramp.start_s', lo=0.0, live=_LIVE),
        ParamSpec('ramp.end_n', 0.2, 'N', 'ramp force at and after ramp.end_s', lo=0.0, live=_LIVE),
        ParamSpec('ramp.start_s', 0.6, 's', 'ramp start time', lo=0.0, live=_LIVE),
        ParamSpec('ramp.end_s', 1.6, 's', 'ramp end time, > ramp.start_s', lo=0.0, lo_open=True, live=_LIVE),
        ParamSpec(
            'ramp.duration_s',
            5.0,
            's',
            'ramp experiment length, >= ramp.end_s',
            lo=0.0,
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec('hold.level_n', 0.2, 'N', 'constant force', lo=0.0, live=_LIVE),
        ParamSpec('hold.duration_s', 5.0, 's', 'hold experiment length', lo=0.0, lo_open=True, live=_LIVE),
        ParamSpec(
            'hold.ramp_rate_n_per_s',
            DEFAULT_RAMP_RATE_N_PER_S,
            'N/s',
            'hold: rate of the ramp from the current desired force (0 N, or the previous item of a '
            'sequence) to hold.level_n (no jump)',
            lo=_RAMP_RATE_RANGE[0],
            hi=_RAMP_RATE_RANGE[1],
            lo_open=True,
            live=_LIVE,
        ),
        ParamSpec(
            'csv.path',
            '',
            '-',
            f'CSV file with columns {CSV_TIME},{CSV_FORCE}[,{CSV_RATE}]; '
            'a relative path is relative to the working directory',
            live=_LIVE,
        ),
        ParamSpec(
            'sequence.items',
            '',
            '-',
            'comma-separated profile kinds played in turn, each built from its '
            "own group's parameters, e.g. 'scurve,sine'",
            live=_LIVE,
        ),
    ),
)
"""Every profile parameter, dotted by kind (``scurve.amplitude_n``), plus the ``profile`` kind."""


def _build(kind: str, v: Mapping[str, Any], current_n: float = 0.0) -> Profile:
    """The profile of ``kind`` from resolved values; a hold ramps from ``current_n``."""
    if kind == 'scurve':
        return SCurve(v['scurve.amplitude_n'], v['scurve.start_s'], v['scurve.end_s'], v['scurve.duration_s'])
    if kind == 'sine':
        return RaisedCosineSine(v['sine.amplitude_n'], v['sine.frequency_hz'], v['sine.duration_s'])
    if kind == 'step':
        return Step(v['step.level_n'], v['step.at_s'], v['step.duration_s'], v['step.initial_n'],
                    v['step.ramp_rate_n_per_s'])
    if kind == 'ramp':
        return Ramp(
            v['ramp.start_n'], v['ramp.end_n'], v['ramp.start_s'], v['ramp.end_s'], v['ramp.duration_s']
        )
    if kind == 'hold':
        return Hold(v['hold.level_n'], v['hold.duration_s'], v['hold.ramp_rate_n_per_s'], current_n)
    if kind == 'csv':
        if not v['csv.path']:
            raise ProfileError(f"csv.path = '' must name a CSV file with columns {CSV_TIME},{CSV_FORCE}")
        return CsvProfile(v['csv.path'])
    if kind == 'sequence':
        text = v['sequence.items']
        kinds = [k.strip() for k in text.split(',')]
        allowed = ', '.join(k for k in PROFILE_KINDS if k != 'sequence')
        if not text.strip():
            raise ProfileError(
                f"sequence.items = {text!r} must list at least one kind, e.g. 'scurve,sine'; "
                f'allowed: {allowed}'
            )
        for k in kinds:
            if k not in PROFILE_KINDS or k == 'sequence':
                raise ProfileError(f'sequence.items = {text!r} holds {k!r}; allowed kinds: {allowed}')
        items: list[Profile] = []
        for k in kinds:                  # a hold ramps from where the previous item ended
            items.append(_build(k, v, items[-1].final_n if items else 0.0))
        return Sequence(items)
    raise ProfileError(f'profile = {kind!r} is unknown; allowed: {", ".join(PROFILE_KINDS)}')


def make_profile(params: Mapping[str, Any]) -> Profile:
    """Build the profile that dotted parameters describe, as the node and the offline tools do.

    Parameters missing from ``params`` take their :data:`PROFILE_SCHEMA`
    default. Names outside the schema are ignored (a parameter file holds
    other components' parameters too), except names in a profile group
    (``scurve.*``, ``sine.*``, ...) that the schema does not know: those are
    misspellings and raise.

    Args:
        params: name -> value, e.g. ``{'profile': 'scurve', 'scurve.amplitude_n': 0.3}``.

    Returns:
        The profile.

    Raises:
        ParamError: an unknown ``profile`` kind, an unknown name in a profile
            group, or a value outside its schema range.
        ProfileError: parameters that do not fit together (``scurve.end_s`` not
            after ``scurve.start_s``, ...), an empty ``csv.path`` or
            ``sequence.items``, or a bad CSV file.

    """
    for name in params:
        group = name.split('.', 1)[0]
        if '.' in name and group in PROFILE_KINDS and name not in PROFILE_SCHEMA:
            known = ', '.join(n for n in PROFILE_SCHEMA.names() if n.startswith(group + '.'))
            raise ParamError(f'{name!r} is not a profile parameter; known in {group}: {known}')
    values = PROFILE_SCHEMA.resolve(params, strict=False)
    return _build(values['profile'], values)


_FORCE_LIMIT_N: float = SAFETY_SCHEMA['force_limit_n'].default

LIMITS_SCHEMA = Schema(
    'trajectory_server.limits',
    (
        ParamSpec(
            'limits.max_force_n',
            round(_FORCE_LIMIT_N - FORCE_MARGIN_N, 12),
            'N',
            f'refuse a profile whose desired force peaks above this; at most the safety force_limit_n '
            f'({_FORCE_LIMIT_N:g} N, ear_force_safety.core.SAFETY_SCHEMA) minus a {FORCE_MARGIN_N:g} N margin',
            lo=0.0,
            hi=round(_FORCE_LIMIT_N - FORCE_MARGIN_N, 12),
            lo_open=True,
            live=False,
        ),
        ParamSpec(
            'limits.max_rate_n_per_s',
            DEFAULT_MAX_RATE_N_PER_S,
            'N/s',
            'refuse a profile whose desired force changes faster than this (a jump counts as its size over '
            'one 1 ms sample); the paper\'s 1 Hz sine peaks at 0.63 N/s',
            lo=0.0,
            hi=10.0,
            lo_open=True,
            live=False,
        ),
    ),
)
"""The trajectory_server's desired-force limits: read-only, they may be lowered at start, never raised.

``limits.max_force_n`` defaults to (and cannot exceed) the safety force limit of
:data:`ear_force_safety.core.SAFETY_SCHEMA` (= config/safety.yaml) minus
:data:`FORCE_MARGIN_N`: a lab that changes the force limit changes it there, and
this follows. ``limits.max_rate_n_per_s``: :data:`DEFAULT_MAX_RATE_N_PER_S`.
"""

_RATE_TOL = 1e-9
"""Relative tolerance of the limit checks: a ramp sampled at exactly the limit may compute 1e-13 above it."""

_RATE_HINTS = {
    'scurve': 'lower scurve.amplitude_n or widen scurve.end_s - scurve.start_s (peak rate 2 A/(b - a))',
    'sine': 'lower sine.amplitude_n or sine.frequency_hz (peak rate pi A f_s)',
    'step': 'lower step.ramp_rate_n_per_s',
    'hold': 'lower hold.ramp_rate_n_per_s',
    'ramp': 'widen ramp.end_s - ramp.start_s',
    'csv': 'make the steepest segment of the file gentler',
    'sequence': 'make the steepest item, or the jump between two items, gentler',
}


def check_limits(profile: Profile, limits: Mapping[str, Any] | None = None) -> tuple[float, float]:
    """Refuse a profile whose desired force or rate would exceed the limits; returns its peaks.

    The peaks are :meth:`Profile.peak` from 0 N (the desired force before a
    start), so a profile that starts above 0 N counts that jump as a rate.

    Args:
        profile: the profile to check.
        limits: ``limits.max_force_n`` and ``limits.max_rate_n_per_s`` (missing:
            the :data:`LIMITS_SCHEMA` defaults; other names are ignored).

    Returns:
        ``(peak force [N], peak rate [N/s])``.

    Raises:
        ParamError: a limit out of its range.
        ProfileError: the profile exceeds a limit; one line with the value, the
            limit and what to change.

    """
    lim = LIMITS_SCHEMA.resolve(limits or {}, strict=False)
    max_f, max_rate = lim['limits.max_force_n'], lim['limits.max_rate_n_per_s']
    peak_f, peak_rate = profile.peak(0.0)
    kind = profile.kind
    if peak_f > max_f * (1.0 + _RATE_TOL):
        raise ProfileError(
            f'{kind} profile refused: its desired force peaks at {peak_f:.4g} N, above limits.max_force_n = '
            f'{max_f:g} N (the safety force limit {_FORCE_LIMIT_N:g} N minus a {FORCE_MARGIN_N:g} N margin)')
    if peak_rate > max_rate * (1.0 + _RATE_TOL):
        first = profile.evaluate(0.0)[0]
        why = (f'it starts at {first:.4g} N, a jump from 0 N (the desired force before a start) within one '
               f'{SAMPLE_TIME_S * 1e3:g} ms sample' if first / SAMPLE_TIME_S > max_rate * (1.0 + _RATE_TOL)
               else _RATE_HINTS.get(kind, 'make it gentler'))
        raise ProfileError(
            f'{kind} profile refused: its desired force changes at up to {peak_rate:.4g} N/s, above '
            f'limits.max_rate_n_per_s = {max_rate:g} N/s; {why}')
    return peak_f, peak_rate
