"""Desired contact-force profiles: S-curve, raised-cosine sine, step, ramp, hold, CSV and sequences.

A :class:`Profile` gives the desired pushing force ``f_d`` [N] and its time
derivative [N/s] at a time ``t`` [s] since the start of the experiment. Both
are analytic. :meth:`Profile.evaluate` works on one float with the ``math``
module (it runs at 1 kHz inside the trajectory_server node);
:meth:`Profile.sample` does the same on a numpy array for offline tools and
gives the same values.

Time conventions, shared by every profile:

* before ``t = 0`` the value at ``t = 0`` is held, with derivative 0;
* from :attr:`Profile.duration_s` on (the experiment ends there) the final
  value is held, with derivative 0;
* at a kink the derivative is the one of the piece that starts there (the
  right-hand derivative).

The paper's profiles are the S-curve, eqs. (51)-(52) (with eq. (52)
corrected, see :class:`SCurve`), and the raised-cosine sine, eq. (53).
:class:`Step` and :class:`Hold` do not jump: they ramp to their level at
``ramp_rate_n_per_s`` (default :data:`DEFAULT_RAMP_RATE_N_PER_S`, chosen from a
measurement, see there).

Limits: :meth:`Profile.peak` gives a profile's largest desired force and rate
as the 1 kHz graph samples it, and :func:`check_limits` refuses a profile over
:data:`LIMITS_SCHEMA` (``limits.max_force_n``: the safety force limit of
:data:`ear_force_safety.core.SAFETY_SCHEMA` minus :data:`FORCE_MARGIN_N`;
``limits.max_rate_n_per_s``), so the desired force can never ask for a trip.

:data:`PROFILE_SCHEMA` and :func:`make_profile` build a profile from dotted
parameters (``profile: scurve``, ``scurve.amplitude_n: 0.2``, ...), so the ROS
node and the offline tools build profiles the same way.

One module per part: :mod:`.base` (:class:`Profile`, :class:`ProfileError`, the parameter checks,
:data:`SAMPLE_TIME_S`), :mod:`.scurve`, :mod:`.sine`, :mod:`.ramps` (step, ramp, hold),
:mod:`.csv_profile`, :mod:`.sequence`, :mod:`.schema` (:data:`PROFILE_SCHEMA`, :func:`make_profile`)
and :mod:`.limits` (:data:`LIMITS_SCHEMA`, :func:`check_limits`). Every name is re-exported here.
"""

from .base import SAMPLE_TIME_S as SAMPLE_TIME_S
from .base import FloatArray as FloatArray
from .base import Profile, ProfileError
from .csv_profile import CSV_FORCE as CSV_FORCE
from .csv_profile import CSV_NEGATIVE_TOL_N as CSV_NEGATIVE_TOL_N
from .csv_profile import CSV_RATE as CSV_RATE
from .csv_profile import CSV_TIME as CSV_TIME
from .csv_profile import CsvProfile
from .limits import DEFAULT_MAX_RATE_N_PER_S, FORCE_MARGIN_N, LIMITS_SCHEMA, check_limits
from .ramps import DEFAULT_RAMP_RATE_N_PER_S, Hold, Ramp, Step
from .schema import PROFILE_KINDS, PROFILE_SCHEMA, make_profile
from .scurve import SCurve
from .sequence import Sequence
from .sine import RaisedCosineSine

__all__ = [
    'DEFAULT_MAX_RATE_N_PER_S',
    'DEFAULT_RAMP_RATE_N_PER_S',
    'FORCE_MARGIN_N',
    'LIMITS_SCHEMA',
    'PROFILE_KINDS',
    'PROFILE_SCHEMA',
    'CsvProfile',
    'Hold',
    'Profile',
    'ProfileError',
    'RaisedCosineSine',
    'Ramp',
    'SCurve',
    'Sequence',
    'Step',
    'check_limits',
    'make_profile',
]
