"""Profiles played one after another."""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from typing import Any

import numpy as np

from .base import FloatArray, Profile, ProfileError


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
