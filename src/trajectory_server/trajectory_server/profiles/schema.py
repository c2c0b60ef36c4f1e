"""The ``profile`` parameters (:data:`PROFILE_SCHEMA`) and :func:`make_profile`, which builds a profile from them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ear_force_common.params import ParamError, ParamSpec, Schema

from .base import Profile, ProfileError
from .csv_profile import CSV_FORCE, CSV_RATE, CSV_TIME, CsvProfile
from .ramps import _RAMP_RATE_RANGE, DEFAULT_RAMP_RATE_N_PER_S, Hold, Ramp, Step
from .scurve import SCurve
from .sequence import Sequence
from .sine import RaisedCosineSine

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
