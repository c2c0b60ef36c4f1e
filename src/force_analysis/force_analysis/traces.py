"""Turn the graph's recorded streams into one aligned trace, as the paper's statistics need.

Used by the launcher (from what it received live) and by :mod:`force_analysis.analyze`
(from a bag), so both compute the same numbers from the same samples.

Streams are ``{stamp_ns: value}`` maps. A trace has one row per force sample
that was answered by a command (and has an encoder sample with the same stamp).
In lockstep every stream shares the stamps; in real time the desired force is
the latest one published at or before the force sample, which is what the
controller used. Time is measured from the profile's start stamp.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ear_force_common import interfaces as itf


def align(force: Mapping[int, float], desired: Mapping[int, float], position: Mapping[int, float],
          command: Mapping[int, float], start_ns: int = 0, lockstep: bool = True) -> dict[str, np.ndarray]:
    """The aligned trace: stamp_ns, t_s, desired_force_n, measured_force_n, position_m, command_v."""
    stamps = sorted(set(force) & set(position) & set(command))
    stamps_a = np.array(stamps, dtype=np.int64)
    if lockstep:
        t = np.array([itf.sample_time_s(itf.sample_index(s - start_ns)) for s in stamps], dtype=float)
        fd = np.array([desired.get(s, np.nan) for s in stamps], dtype=float)
    else:
        t = (stamps_a - start_ns) * 1e-9
        d_stamps = np.array(sorted(desired), dtype=np.int64)
        if d_stamps.size:
            d_values = np.array([desired[s] for s in d_stamps], dtype=float)
            idx = np.searchsorted(d_stamps, stamps_a, side='right') - 1
            fd = np.where(idx >= 0, d_values[np.maximum(idx, 0)], np.nan)
        else:
            fd = np.full(stamps_a.size, np.nan)
    return {
        'stamp_ns': stamps_a,
        't_s': t,
        'desired_force_n': fd,
        'measured_force_n': np.array([force[s] for s in stamps], dtype=float),
        'position_m': np.array([position[s] for s in stamps], dtype=float),
        'command_v': np.array([command[s] for s in stamps], dtype=float),
    }


def stats_window(profile_params: Mapping[str, Any]) -> tuple[float, float, str]:
    """The paper's statistics window for a profile: the S-curve after b, otherwise the whole run."""
    from trajectory_server.profiles import make_profile

    profile = make_profile(profile_params)
    d = profile.describe()
    if d.get('kind') == 'scurve':
        return float(d['end_s']), profile.duration_s, f'steady state, {d["end_s"]:g}-{profile.duration_s:g} s'
    return -1.0, profile.duration_s, f'whole run, 0-{profile.duration_s:g} s'


def paper_case(profile_params: Mapping[str, Any]) -> str | None:
    """The paper's case key for a profile (scurve, sine_0.2hz ...), if the paper ran it."""
    from trajectory_server.profiles import make_profile

    from .paper import PAPER

    d = make_profile(profile_params).describe()
    if d.get('kind') == 'scurve':
        return 'scurve'
    if d.get('kind') == 'sine':
        key = f'sine_{d["frequency_hz"]:g}hz'
        return key if key in PAPER else None
    return None
