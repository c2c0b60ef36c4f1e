"""Turn the graph's recorded streams into one aligned trace, as the paper's statistics need.

Used by the launcher's summary (:mod:`ear_force_bringup.summary`, from what the launcher
received live) and by :mod:`force_analysis.analyze` (from a bag), so both compute the same
numbers from the same samples.

Streams are ``{stamp_ns: value}`` maps (dicts, or :class:`force_analysis.bags.Series`).
A trace has one row per force sample
that was answered by a command (in lockstep also with an encoder sample of the same stamp).
A stream given as ``None`` was not recorded (a bag of another tool without the
command or the encoder): it is not required and its column is NaN, so the force
tracking can still be judged.
In lockstep every stream shares the stamps; in real time the desired force is
the latest one published at or before the force sample, which is what the
controller used. Time is measured from the profile's start stamp.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ear_force_common import interfaces as itf


def _arrays(stream: Mapping[int, float]) -> tuple[np.ndarray, np.ndarray]:
    """Sorted stamps and their values of a ``{stamp_ns: value}`` map (a bags.Series is used as it is)."""
    stamps = getattr(stream, 'stamps', None)
    if stamps is not None:
        return stamps, stream.values                     # type: ignore[attr-defined]
    s = np.fromiter(stream.keys(), dtype=np.int64, count=len(stream))
    v = np.fromiter(stream.values(), dtype=float, count=len(stream))
    order = np.argsort(s, kind='stable')
    return s[order], v[order]


def _at(stamps: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """values[stamps == at] for stamps known to hold every ``at``."""
    return values[np.searchsorted(stamps, at)]


def _latest(stamps: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The latest value at or before each of ``at`` (NaN before the first)."""
    idx = np.searchsorted(stamps, at, side='right') - 1
    return np.where(idx >= 0, values[np.clip(idx, 0, max(stamps.size - 1, 0))], np.nan) if stamps.size else \
        np.full(at.size, np.nan)


def align(force: Mapping[int, float], desired: Mapping[int, float], position: Mapping[int, float] | None,
          command: Mapping[int, float] | None, start_ns: int = 0, lockstep: bool = True,
          extra: Mapping[str, Mapping[int, float]] | None = None) -> dict[str, np.ndarray]:
    """The aligned trace: stamp_ns, t_s, desired_force_n, measured_force_n, position_m, command_v.

    ``position`` or ``command`` ``None``: not recorded; the rows do not need it and its column is NaN.
    ``extra`` streams (e.g. ``{'velocity_m_per_s': ...}``) are added as columns at
    the trace's stamps, NaN where a stream has no sample; a stream stamped like
    the desired force (``desired_rate_n_per_s``) is looked up as the desired force is.
    """
    fs, fv = _arrays(force)
    ps, pv = _arrays(position or {})
    cs, cv = _arrays(command or {})
    ds, dv = _arrays(desired)
    stamps = fs if command is None else np.intersect1d(fs, cs, assume_unique=True)
    if lockstep:
        if position is not None:
            stamps = np.intersect1d(stamps, ps, assume_unique=True)
    elif ps.size and command is not None:
        # Real time: every answered force sample. On hardware the encoder is sampled on its own clock
        # (usm_driver), so the position is the latest one at or before the force sample, as the
        # controller had it; the simulation stamps both alike and gives the same rows as lockstep.
        # (Without a command no sample was answered: the force tracking is judged on every force sample.)
        stamps = stamps[stamps >= ps[0]]
    if lockstep:
        # the sample index times t_s, as itf.sample_time_s computes it (k * t_s, the offline runner's time)
        t = itf.sample_time_s(itf.sample_index(stamps - start_ns))     # as the offline runner's time (k * t_s)
        d_idx = np.clip(np.searchsorted(ds, stamps), 0, max(ds.size - 1, 0))
        hit = ds[d_idx] == stamps if ds.size else np.zeros(stamps.size, dtype=bool)
    else:
        # divided (not times 1e-9): correctly rounded, so a stamp exactly 1.6 s after the start is t == 1.6
        t = (stamps - start_ns) / 1e9
        d_idx = np.searchsorted(ds, stamps, side='right') - 1      # the latest desired at or before the sample
        hit = d_idx >= 0
    d_idx = np.clip(d_idx, 0, max(ds.size - 1, 0))

    def desired_like(values: np.ndarray) -> np.ndarray:
        return np.where(hit, values[d_idx], np.nan) if ds.size else np.full(stamps.size, np.nan)

    trace = {
        'stamp_ns': stamps,
        't_s': t,
        'desired_force_n': desired_like(dv),
        'measured_force_n': _at(fs, fv, stamps),
        'position_m': (np.full(stamps.size, np.nan) if position is None else
                       _at(ps, pv, stamps) if lockstep else _latest(ps, pv, stamps)),
        'command_v': np.full(stamps.size, np.nan) if command is None else _at(cs, cv, stamps),
    }
    for name, stream in (extra or {}).items():
        es, ev = _arrays(stream)
        if es.size == ds.size and np.array_equal(es, ds):
            trace[name] = desired_like(ev)
            continue
        idx = np.clip(np.searchsorted(es, stamps), 0, max(es.size - 1, 0))
        trace[name] = np.where(es[idx] == stamps, ev[idx], np.nan) if es.size else np.full(stamps.size, np.nan)
    return trace


def stats_window(profile_params: Mapping[str, Any]) -> tuple[float, float, str]:
    """The paper's statistics window for a profile: the S-curve after b, otherwise the whole run."""
    from trajectory_server.profiles import make_profile

    profile = make_profile(profile_params)
    d = profile.describe()
    if d.get('kind') == 'scurve':
        return float(d['end_s']), profile.duration_s, f'steady state, {d["end_s"]:g}-{profile.duration_s:g} s'
    # From just before t = 0: a bag recorded in real time also holds samples from before the start.
    return -itf.SAMPLE_TIME_NS * 0.5e-9, profile.duration_s, f'whole run, 0-{profile.duration_s:g} s'


PAPER_AMPLITUDE_N = 0.2
"""The amplitude of every profile of the paper [N]."""


def paper_case(profile_params: Mapping[str, Any]) -> str | None:
    """The paper's case key for a profile (scurve, sine_0.2hz ...), if the paper ran it."""
    from trajectory_server.profiles import make_profile

    from .paper import PAPER

    d = make_profile(profile_params).describe()
    if abs(float(d.get('amplitude_n', 0.0)) - PAPER_AMPLITUDE_N) > 1e-12:
        return None                               # the paper ran every case at 0.2 N
    if d.get('kind') == 'scurve':
        return 'scurve' if (d.get('start_s'), d.get('end_s')) == (0.6, 1.6) else None
    if d.get('kind') == 'sine':
        key = f'sine_{d["frequency_hz"]:g}hz'
        return key if key in PAPER else None
    return None
