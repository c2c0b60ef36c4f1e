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

from ear_force_common.params import ParamError, ParamSpec, Schema

__all__ = [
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
    'make_profile',
]

FloatArray = npt.NDArray[np.float64]

CSV_TIME = 'time_s'
CSV_FORCE = 'force_n'
CSV_RATE = 'force_rate_n_per_s'

CSV_NEGATIVE_TOL_N = 1e-12
"""How far below 0 N a CSV profile's cubic interpolant may dip (rounding) before it is rejected."""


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


class Step(Profile):
    """Force step from ``initial_n`` to ``level_n`` at ``at_s``.

    The derivative is 0 everywhere: the jump itself has no finite derivative,
    so none is reported (a controller sees the step in ``f_d`` only). At
    ``t = at_s`` the value is already ``level_n``.

    Args:
        level_n: force after the step [N], >= 0.
        at_s: time of the step [s], >= 0 and < ``duration_s``.
        duration_s: length of the experiment [s], > ``at_s``.
        initial_n: force before the step [N], >= 0.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'step'

    def __init__(self, level_n: float, at_s: float, duration_s: float, initial_n: float = 0.0) -> None:
        """Check the parameters; see the class docstring."""
        self.level_n = _non_negative('step.level_n', level_n, 'N', _PUSH)
        self.at_s = _non_negative('step.at_s', at_s, 's', 'the profile starts at t = 0')
        self._duration_s = _positive('step.duration_s', duration_s, 's', 'length of the experiment')
        _greater('step.duration_s', self._duration_s, 'step.at_s', self.at_s)
        self.initial_n = _non_negative('step.initial_n', initial_n, 'N', _PUSH)
        super().__init__()

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``level_n``, ``at_s``, ``duration_s``, ``initial_n``.

        """
        return {
            'kind': self.kind,
            'level_n': self.level_n,
            'at_s': self.at_s,
            'duration_s': self._duration_s,
            'initial_n': self.initial_n,
        }

    def _value(self, t: float) -> tuple[float, float]:
        return (self.initial_n if t < self.at_s else self.level_n), 0.0

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.where(t < self.at_s, self.initial_n, self.level_n), np.zeros_like(t)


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
    """Constant force.

    Args:
        level_n: force [N], >= 0.
        duration_s: length of the experiment [s], > 0.

    Raises:
        ProfileError: a parameter is not finite or out of range.

    """

    kind = 'hold'

    def __init__(self, level_n: float, duration_s: float) -> None:
        """Check the parameters; see the class docstring."""
        self.level_n = _non_negative('hold.level_n', level_n, 'N', _PUSH)
        self._duration_s = _positive('hold.duration_s', duration_s, 's', 'length of the experiment')
        super().__init__()

    def describe(self) -> dict[str, Any]:
        """Kind and parameters.

        Returns:
            ``kind``, ``level_n``, ``duration_s``.

        """
        return {'kind': self.kind, 'level_n': self.level_n, 'duration_s': self._duration_s}

    def _value(self, t: float) -> tuple[float, float]:
        return self.level_n, 0.0

    def _values(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.full_like(t, self.level_n), np.zeros_like(t)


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


def _build(kind: str, v: Mapping[str, Any]) -> Profile:
    if kind == 'scurve':
        return SCurve(v['scurve.amplitude_n'], v['scurve.start_s'], v['scurve.end_s'], v['scurve.duration_s'])
    if kind == 'sine':
        return RaisedCosineSine(v['sine.amplitude_n'], v['sine.frequency_hz'], v['sine.duration_s'])
    if kind == 'step':
        return Step(v['step.level_n'], v['step.at_s'], v['step.duration_s'], v['step.initial_n'])
    if kind == 'ramp':
        return Ramp(
            v['ramp.start_n'], v['ramp.end_n'], v['ramp.start_s'], v['ramp.end_s'], v['ramp.duration_s']
        )
    if kind == 'hold':
        return Hold(v['hold.level_n'], v['hold.duration_s'])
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
        return Sequence([_build(k, v) for k in kinds])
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
