"""A profile read from a CSV file: linear, or cubic Hermite with a rate column."""

from __future__ import annotations

import bisect
import csv
import hashlib
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from .base import _PUSH, FloatArray, Profile, ProfileError

CSV_TIME = 'time_s'
CSV_FORCE = 'force_n'
CSV_RATE = 'force_rate_n_per_s'

CSV_NEGATIVE_TOL_N = 1e-12
"""How far below 0 N a CSV profile's cubic interpolant may dip (rounding) before it is rejected."""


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
