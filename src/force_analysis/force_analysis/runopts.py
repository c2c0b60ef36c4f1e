"""Command-line options shared by the bag tools (analyze, compare, replay, export) for bags from anywhere.

* ``--topic ROLE=/TOPIC`` (repeatable): which topic holds the force, the desired
  force, the encoder position or the command (:data:`force_analysis.bags.ROLES`),
  for a bag recorded under other names; :data:`force_analysis.bags.ACCEPTED`
  lists the message types each is read from.
* ``--profile scurve|sine`` with ``--amplitude-n``, ``--frequency-hz`` (sine),
  ``--start-s`` / ``--end-s`` (S-curve a, b), ``--duration-s``, and ``--law``:
  what ran, for a bag whose run metadata does not say (a bag of another tool has
  none); given, they replace the metadata's. They choose the statistics window
  (the S-curve's steady state t > b, a sine's whole run) and, with a law, the
  paper's numbers beside ours. Without ``--duration-s`` the profile lasts as
  long as the recording (t = 0 to its last force sample).

:func:`run_options` turns the parsed arguments into :class:`RunOptions` and
raises ``ValueError`` with one line for a bad combination.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any

from .bags import ROLES, parse_topic_remaps

PROFILE_KINDS = ('scurve', 'sine')
"""The profiles ``--profile`` names (the paper's cases)."""
_ONLY = {'frequency_hz': 'sine', 'start_s': 'scurve', 'end_s': 'scurve'}


@dataclass(frozen=True)
class RunOptions:
    """What the command line says about the bags: topic remaps, and the profile and law that ran."""

    topics: dict[str, str] = field(default_factory=dict)
    """Role -> topic remaps (empty: the graph's names)."""
    profile: dict[str, Any] | None = None
    """Dotted profile parameters (``{'profile': 'scurve', 'scurve.end_s': 1.6, ...}``); ``None``: the metadata's.
    Without ``<kind>.duration_s`` the analysis sets it to the recording's length."""
    law: str | None = None
    """The law that ran, where the run metadata does not say (or to replace it)."""


def add_topic_option(ap: argparse.ArgumentParser, dest: str = 'topic') -> None:
    """``--topic ROLE=/TOPIC``, repeatable, into ``args.<dest>``."""
    ap.add_argument('--topic', dest=dest, action='append', default=[], metavar='ROLE=/TOPIC',
                    help=f'read a stream from another topic (roles: {", ".join(ROLES)}; repeatable), '
                         'e.g. --topic force=/ft/wrench --topic desired=/ref/wrench')


def add_profile_options(ap: argparse.ArgumentParser) -> None:
    """``--profile`` and its parameters, ``--law``: what ran, for a bag whose run metadata does not say."""
    g = ap.add_argument_group('what ran, for a bag without run metadata (given, these replace the metadata\'s)')
    g.add_argument('--profile', choices=PROFILE_KINDS,
                   help='the desired-force profile: its statistics window (S-curve: t > b; sine: the whole run) '
                        'and the paper case')
    g.add_argument('--amplitude-n', type=float, metavar='A', help='its amplitude A [N] (default 0.2, the paper\'s)')
    g.add_argument('--frequency-hz', type=float, metavar='F', help='sine: its frequency [Hz] (the paper: 0.2, 0.5, 1)')
    g.add_argument('--start-s', type=float, metavar='A_S', help='S-curve: the transition start a [s] (default 0.6)')
    g.add_argument('--end-s', type=float, metavar='B_S',
                   help='S-curve: the transition end b [s] (default 1.6); the statistics count t > b')
    g.add_argument('--duration-s', type=float, metavar='T',
                   help='its length [s] (default: the recording\'s, t = 0 to the last force sample)')
    g.add_argument('--law', help='the law that ran (pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc): the '
                                 'paper\'s numbers beside ours in a paper case')


def run_options(args: argparse.Namespace) -> RunOptions:
    """The parsed options as :class:`RunOptions` (options a parser did not add count as not given).

    Raises:
        ValueError: a bad ``--topic``, a profile parameter without ``--profile`` or for the other
            profile, a sine without ``--frequency-hz``, a value out of range, or an unknown law.
    """
    from trajectory_server.profiles import PROFILE_SCHEMA, make_profile

    topics = parse_topic_remaps(getattr(args, 'topic', None))
    kind = getattr(args, 'profile', None)
    given = {k: getattr(args, k, None) for k in ('amplitude_n', 'frequency_hz', 'start_s', 'end_s', 'duration_s')}
    given = {k: v for k, v in given.items() if v is not None}
    profile = None
    if kind is None:
        if given:
            raise ValueError(f'--{next(iter(given)).replace("_", "-")} needs --profile scurve or --profile sine')
    else:
        for k in given:
            if _ONLY.get(k, kind) != kind:
                raise ValueError(f'--{k.replace("_", "-")} is a parameter of --profile {_ONLY[k]}, not of {kind}')
        if kind == 'sine' and 'frequency_hz' not in given:
            raise ValueError('--profile sine needs --frequency-hz (the paper ran 0.2, 0.5 and 1 Hz)')
        profile = {'profile': kind, **{f'{kind}.{k}': float(v) for k, v in given.items()}}
        check = dict(profile)
        if f'{kind}.duration_s' not in check:                 # a length that fits any a, b: only the rest is checked
            end_s = given.get('end_s', PROFILE_SCHEMA.defaults()['scurve.end_s'])
            check[f'{kind}.duration_s'] = max(1.0, 2 * float(end_s))
        try:
            make_profile(check)
        except ValueError as exc:
            raise ValueError(f'--profile {kind}: {str(exc).strip().splitlines()[0]}') from None
    law = getattr(args, 'law', None)
    if law is not None:
        from force_controller.laws import LAW_NAMES

        if law not in LAW_NAMES:
            raise ValueError(f'--law {law!r}: unknown law (laws: {", ".join(LAW_NAMES)})')
    return RunOptions(topics, profile, law)
