"""Decimation by sample stamp (pure, no rclpy): which samples of a 1 kHz stream a slower reader keeps.

The controller's view stream (``force_controller/view``, :data:`ear_force_common.interfaces.CONTROLLER_VIEW`)
and the live view (:mod:`ear_force_live`) use it: the first sample at or after each multiple of the period,
by its stamp, so which samples go out does not depend on when they arrive (in lockstep at 50 Hz: stamps
0, 20, 40 ms ...).
"""

from __future__ import annotations


class Decimator:
    """Pass the first stamp at or after each multiple of ``period_ns``; a stamp that goes back restarts it.

    Args:
        period_ns: the output period [ns] (0: pass every stamp).
    """

    def __init__(self, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        self.next_ns: int | None = None
        self.passed = 0
        self.dropped = 0

    @classmethod
    def at(cls, rate_hz: float) -> Decimator:
        """A decimator to ``rate_hz`` (0 or less: pass every stamp)."""
        return cls(int(round(1e9 / rate_hz)) if rate_hz > 0 else 0)

    def take(self, stamp_ns: int) -> bool:
        """Whether the sample stamped ``stamp_ns`` goes out."""
        if self.next_ns is not None and stamp_ns < self.next_ns - self.period_ns:
            self.next_ns = None                  # a new run (a reset sim, a replayed bag): start again
        if self.next_ns is not None and stamp_ns < self.next_ns:
            self.dropped += 1
            return False
        self.next_ns = (stamp_ns // self.period_ns + 1) * self.period_ns if self.period_ns > 0 else stamp_ns + 1
        self.passed += 1
        return True
