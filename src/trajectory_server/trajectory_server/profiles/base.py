"""What every profile shares: :class:`Profile`, :class:`ProfileError`, the parameter checks, the sample time."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from ear_force_common.interfaces import SAMPLE_TIME_NS
from ear_force_common.params import ParamError

FloatArray = npt.NDArray[np.float64]

SAMPLE_TIME_S = SAMPLE_TIME_NS * 1e-9
"""The graph's sample time [s]: :meth:`Profile.peak` samples there, a jump counts as its size over one sample."""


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
