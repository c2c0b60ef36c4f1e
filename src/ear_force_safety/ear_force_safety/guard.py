"""The drivers' command guard: what each actuator node enforces on its own, between the command topic and the stage.

No rclpy here. membrane_sim and usm_driver run one :class:`CommandGuard` each, with the parameters of
:data:`ear_force_safety.core.SAFETY_SCHEMA` (the supervisor's, handed to the guards by the launcher), so the
sim and the hardware share this code. Times are seconds on the caller's clock, values SI (m, m/s, N, V);
positive position and voltage are towards the membrane. Defaults and their justification: docs/safety.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .core import STREAMS, TIME_EPS_S, Trip, finite, resolve


class CommandGuard:
    """The driver's own enforcement between the command topic and the actuator.

    Call :meth:`command` for every command that arrives and :meth:`output` once
    per actuator sample for the voltage to apply. Each sample, in order:

    1. a finite force over ``force_limit_n`` trips (force_limit, retract);
    2. tripped: retract (``-retract_voltage_v``) after a force-limit, position-max
       or e-stop trip until the stage is ``retract_distance_m`` behind its
       position at the trip, or the retreat stop is reached, or
       ``retract_timeout_s`` has passed; 0 V otherwise and afterwards. The retract
       coasts (0 V) for a sample whenever it is faster than the velocity limit;
    3. no finite command within ``command_timeout_s``: 0 V (not latched);
    4. the command clamped to +-``voltage_limit_v``;
    5. 0 V instead of pushing further beyond ``position_max_m`` (or driving back
       beyond the retreat stop, ``position_min_m + retreat_margin_m``: the stage
       comes to rest inside the limit the supervisor trips on), or of driving
       faster in the direction the stage already moves over ``velocity_limit_m_per_s``.

    Non-finite commands, positions or forces are ignored and counted; more than
    ``nonfinite_limit`` of one kind since the last reset trip (0 V).

    Args:
        params: safety parameters (a resolved :data:`~ear_force_safety.core.SAFETY_SCHEMA` dict; missing keys take
            the defaults).
    """

    def __init__(self, params: Mapping[str, Any] | None = None) -> None:
        self.p = resolve(params)
        self.tripped: Trip | None = None
        self.counters: dict[str, int] = {f'nonfinite_{s}': 0 for s in STREAMS}
        self.counters.update(commands=0, outputs=0, stale_outputs=0, clamped=0, position_blocked=0,
                             velocity_blocked=0, retract_outputs=0, trips=0)
        self._nonfinite_since_reset = dict.fromkeys(STREAMS, 0)
        self._u = 0.0
        self._u_s: float | None = None
        self._retracting = False
        self._retract_from_m: float | None = None
        self._retract_start_s = 0.0
        self.retract_end: str | None = None
        """Why the last retract ended: 'distance', 'position_min' (the retreat stop), 'timeout'; None while it runs
        or none ran."""

    def command(self, voltage_v: float, now_s: float) -> None:
        """A fresh command [V] arrived at ``now_s``: NaN/inf is ignored and counted (over the limit: trip)."""
        self.counters['commands'] += 1
        if not finite(voltage_v):
            self._nonfinite('command', now_s, None, {'voltage_v': voltage_v})
            return
        self._u, self._u_s = float(voltage_v), now_s

    def output(self, now_s: float, position_m: float | None, velocity_m_per_s: float | None = None,
               force_n: float | None = None) -> float:
        """The voltage to apply at ``now_s`` [V], given what the driver knows now (None: not known)."""
        self.counters['outputs'] += 1
        p = self.p
        if position_m is not None and not finite(position_m):
            self._nonfinite('position', now_s, None, {'position_m': position_m})
            position_m = None
        if velocity_m_per_s is not None and not finite(velocity_m_per_s):
            self._nonfinite('position', now_s, position_m, {'velocity_m_per_s': velocity_m_per_s})
            velocity_m_per_s = None
        if force_n is not None:
            if not finite(force_n):
                self._nonfinite('force', now_s, position_m, {'force_n': force_n})
            elif force_n > p['force_limit_n']:
                self.trip('force_limit', now_s, position_m, {'force_n': force_n, 'limit_n': p['force_limit_n']})
        if self.tripped is not None:
            return self._retract(now_s, position_m, velocity_m_per_s)
        if self._u_s is None or now_s - self._u_s > p['command_timeout_s'] + TIME_EPS_S:
            self.counters['stale_outputs'] += 1
            return 0.0
        lim = p['voltage_limit_v']
        u = min(max(self._u, -lim), lim)
        if u != self._u:
            self.counters['clamped'] += 1
        if position_m is not None and ((position_m >= p['position_max_m'] and u > 0.0)
                                       or (position_m <= self.retreat_stop_m and u < 0.0)):
            self.counters['position_blocked'] += 1
            return 0.0
        if velocity_m_per_s is not None and abs(velocity_m_per_s) > p['velocity_limit_m_per_s'] \
                and u * velocity_m_per_s > 0.0:
            self.counters['velocity_blocked'] += 1
            return 0.0
        return u

    def trip(self, reason: str, now_s: float, position_m: float | None, values: Mapping[str, float] | None = None) \
            -> None:
        """Trip now (the supervisor's safety/tripped, an e-stop, or the guard itself).

        The first trip stays latched in :attr:`tripped`. A later retracting trip
        (force limit, position max, e-stop) still starts a retract if none has run
        since the first trip: a watchdog trip that holds 0 V is escalated when the
        force limit is then exceeded.

        Args:
            reason: one of :data:`~ear_force_safety.core.REASONS` (an unknown reason trips and holds 0 V).
            now_s: the caller's clock.
            position_m: the stage position now, the retract's reference (None: taken at the next
                :meth:`output` that knows it).
        """
        trip = Trip(reason, float(now_s), {k: float(v) for k, v in (values or {}).items()})
        if self.tripped is None:
            self.tripped = trip
            self.counters['trips'] += 1
        if trip.retracts and not self._retracting and self.retract_end is None:
            self._retracting = True
            self._retract_start_s = now_s
            self._retract_from_m = position_m if position_m is not None and finite(position_m) else None

    def reset(self) -> None:
        """Clear the trip (the supervisor was reset): commands pass again once a fresh one arrives."""
        self.tripped = None
        self._retracting = False
        self._retract_from_m = None
        self.retract_end = None
        self._nonfinite_since_reset = dict.fromkeys(STREAMS, 0)
        self._u, self._u_s = 0.0, None          # a command from before the trip is never applied

    @property
    def retreat_stop_m(self) -> float:
        """The guard drives the stage back no further than this [m]: ``position_min_m + retreat_margin_m``."""
        return self.p['position_min_m'] + self.p['retreat_margin_m']

    @property
    def retracting(self) -> bool:
        """A retract is under way."""
        return self._retracting

    # -- internals ---------------------------------------------------------------------------------
    def _retract(self, now_s: float, position_m: float | None, velocity_m_per_s: float | None) -> float:
        if not self._retracting:
            return 0.0
        p = self.p
        if position_m is not None and self._retract_from_m is None:
            self._retract_from_m = position_m
        end = None
        if now_s - self._retract_start_s >= p['retract_timeout_s'] - TIME_EPS_S:
            end = 'timeout'
        elif position_m is not None and position_m <= self.retreat_stop_m:
            end = 'position_min'
        elif position_m is not None and position_m <= self._retract_from_m - p['retract_distance_m']:
            end = 'distance'
        if end is not None:
            self._retracting = False
            self.retract_end = end
            return 0.0
        if velocity_m_per_s is not None and -velocity_m_per_s > p['velocity_limit_m_per_s']:
            self.counters['velocity_blocked'] += 1
            return 0.0                          # already retracting faster than the limit: coast
        self.counters['retract_outputs'] += 1
        return -p['retract_voltage_v']

    def _nonfinite(self, stream: str, now_s: float, position_m: float | None, values: dict[str, float]) -> None:
        self.counters[f'nonfinite_{stream}'] += 1
        self._nonfinite_since_reset[stream] += 1
        n = self._nonfinite_since_reset[stream]
        if n > self.p['nonfinite_limit']:
            self.trip(f'nonfinite_{stream}', now_s, position_m,
                      {**values, 'count': float(n), 'limit': float(self.p['nonfinite_limit'])})
