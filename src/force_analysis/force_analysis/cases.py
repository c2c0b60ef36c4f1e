"""The paper's experiment matrix: 4 laws x 4 profiles, each with its statistics window.

Section V: the S-curve (51)-(52) with a = 0.6 s, b = 1.6 s, A = 0.2 N, judged
in steady state after b; raised-cosine sines (53) at 0.2, 0.5 and 1 Hz with
A = 0.2 N, judged over the whole run. The paper does not state run lengths;
we run the S-curve for 5 s and each sine for 10 s (2, 5 and 10 periods).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from trajectory_server.profiles import Profile, make_profile


@dataclass(frozen=True)
class Case:
    """One profile of the matrix and how it is judged."""

    key: str
    label: str
    profile_params: dict[str, Any]
    window_s: tuple[float, float]
    window_text: str

    def profile(self) -> Profile:
        """Build the profile (same parameters a trajectory_server would get)."""
        return make_profile(self.profile_params)


def _sine(freq: float) -> Case:
    key = f'sine_{freq:g}hz'
    return Case(key, f'{freq:g} Hz sine (53)',
                {'profile': 'sine', 'sine.amplitude_n': 0.2, 'sine.frequency_hz': freq,
                 'sine.duration_s': 10.0},
                (-1.0, 10.0), 'whole run, 0-10 s')


CASES: tuple[Case, ...] = (
    Case('scurve', 'S-curve (51)-(52)',
         {'profile': 'scurve', 'scurve.amplitude_n': 0.2, 'scurve.start_s': 0.6, 'scurve.end_s': 1.6,
          'scurve.duration_s': 5.0},
         (1.6, 5.0), 'steady state, 1.6-5 s'),
    _sine(0.2),
    _sine(0.5),
    _sine(1.0),
)
CASE_BY_KEY: dict[str, Case] = {c.key: c for c in CASES}
