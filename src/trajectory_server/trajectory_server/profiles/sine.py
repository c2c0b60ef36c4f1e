"""The paper's raised-cosine sine, eq. (53)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .base import _PUSH, FloatArray, Profile, _non_negative, _positive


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
