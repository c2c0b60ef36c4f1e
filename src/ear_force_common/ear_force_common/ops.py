"""Scalar-or-batch array operations, so each equation is written once.

The cores (laws, differentiator, plant) are written against a small set of
operations, ``ops``. With :data:`SCALAR` they run on Python floats through the
``math`` module, which is what a 1 kHz node and a single offline run want (a
numpy call on a scalar costs about a microsecond, ten times a ``math`` call).
With :data:`BATCH` the very same code runs on numpy arrays of shape ``(N,)``:
N plants, seeds or gain sets at once, for sweeps.

Only operations whose two implementations give the same result are listed.
Arithmetic operators and ``abs`` work on both kinds already.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def _where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def _sign(x: float) -> float:
    return float((x > 0) - (x < 0))


@dataclass(frozen=True)
class Ops:
    """A namespace of elementwise operations on floats or on numpy arrays."""

    name: str
    copysign: Callable[..., Any]
    exp: Callable[..., Any]
    sqrt: Callable[..., Any]
    sin: Callable[..., Any]
    cos: Callable[..., Any]
    minimum: Callable[..., Any]
    maximum: Callable[..., Any]
    clip: Callable[..., Any]
    where: Callable[..., Any]
    sign: Callable[..., Any]
    floor: Callable[..., Any]
    isfinite: Callable[..., Any]

    def full(self, batch: int | None, value: float) -> Any:
        """A state variable: a float, or an array of ``batch`` copies."""
        if batch is None:
            return float(value)
        return np.full(batch, float(value))

    def sig(self, x: Any, rho: Any) -> Any:
        """``sig(x)^rho = |x|^rho sign(x)``, paper eq. (12)."""
        return self.copysign(abs(x) ** rho, x)


SCALAR = Ops(
    name='scalar',
    copysign=math.copysign,
    exp=math.exp,
    sqrt=math.sqrt,
    sin=math.sin,
    cos=math.cos,
    minimum=min,
    maximum=max,
    clip=_clip,
    where=_where,
    sign=_sign,
    floor=lambda x: float(math.floor(x)),
    isfinite=math.isfinite,
)

BATCH = Ops(
    name='batch',
    copysign=np.copysign,
    exp=np.exp,
    sqrt=np.sqrt,
    sin=np.sin,
    cos=np.cos,
    minimum=np.minimum,
    maximum=np.maximum,
    clip=np.clip,
    where=np.where,
    sign=np.sign,
    floor=np.floor,
    isfinite=np.isfinite,
)


def ops_for(batch: int | None) -> Ops:
    """:data:`SCALAR` for a single run (``batch is None``), else :data:`BATCH`."""
    if batch is None:
        return SCALAR
    if int(batch) < 1:
        raise ValueError(f'batch must be None or a positive integer, got {batch!r}')
    return BATCH
