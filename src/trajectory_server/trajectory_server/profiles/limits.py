"""The desired-force limits (:data:`LIMITS_SCHEMA`) and :func:`check_limits`, which refuses a profile over them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ear_force_common.params import ParamSpec, Schema
from ear_force_safety.core import SAFETY_SCHEMA

from .base import SAMPLE_TIME_S, Profile, ProfileError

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
