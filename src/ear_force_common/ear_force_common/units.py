"""SI <-> paper units, the one place where they are converted.

Every ROS interface of this project is SI (m, m/s, N, V, s). The paper's
identified stage model, eq. (48)  ``x'' + 248.4 x' + 202 x = 4940 u``, was
identified with the stage position ``x`` in **millimetres** (its gain, about
20 mm/s per volt in steady state, matches the M-663's 250 mm/s at 10 V), and
the control laws (47), (49), (50) add that model's terms to forces in newtons.
So the law and plant cores work in mm (and mm/s, mm/s^2) internally and call
these two functions at their boundary -- nowhere else.
"""

from __future__ import annotations

from typing import TypeVar

T = TypeVar('T')

MM_PER_M = 1000.0
"""Millimetres per metre."""


def mm_from_m(value_m: T) -> T:
    """Convert a length (or its derivatives) from metres to millimetres."""
    return value_m * MM_PER_M  # type: ignore[operator]


def m_from_mm(value_mm: T) -> T:
    """Convert a length (or its derivatives) from millimetres to metres."""
    return value_mm / MM_PER_M  # type: ignore[operator]
