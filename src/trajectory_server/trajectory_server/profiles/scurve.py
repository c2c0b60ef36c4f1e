"""The paper's S-curve, eqs. (51)-(52), with eq. (52) corrected (see :class:`SCurve`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import _PUSH, FloatArray, Profile, _greater, _non_negative, _not_less, _number, _positive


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
