"""What every force law shares: the measurement, the law interface, the nominal model.

A law is stepped once per sample (1 kHz on the device, as on the paper's
dSPACE DS1104) with a :class:`Measurement` in SI units and returns the command
voltage for the PI C-867's analog input. Internally the laws work in the
paper's units -- stage position in mm, as eq. (48) was identified -- and
convert at :meth:`ForceLaw.step` through :mod:`ear_force_common.units`.

Every core runs on Python floats (one device, one run) or on numpy arrays of
shape ``(N,)`` (N runs at once, for sweeps): pass ``batch=N`` and give the
measurement's fields as arrays. Parameters may then be arrays too (one gain
per run).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ear_force_common.ops import Ops, ops_for
from ear_force_common.params import ParamError, ParamSpec, Schema
from ear_force_common.units import mm_from_m


@dataclass
class Measurement:
    """One sample, SI units. Fields are floats, or arrays of shape (N,) in batch mode.

    Attributes:
        time_s: sample time [s].
        position_m: stage (encoder) position [m], positive towards the membrane.
        force_n: measured contact force f_e [N], pushing is positive.
        desired_force_n: desired force f_d [N].
        desired_force_rate_n_per_s: its time derivative [N/s].
    """

    time_s: Any
    position_m: Any
    force_n: Any
    desired_force_n: Any
    desired_force_rate_n_per_s: Any


# The identified nominal stage model, eq. (48): x'' + 248.4 x' + 202 x = 4940 u,
# x in mm, u in V. Written as eq. (5)'s m_n x'' + b_n x' + k_n x = T u with m_n = 1.
NOMINAL_M = 1.0
NOMINAL_B = 248.4
NOMINAL_K = 202.0
NOMINAL_T = 4940.0

BOUND_FACTOR = 1000.0
"""Every gain has a finite upper bound, generous but finite: this many times its Table I (or
identified, eq. (48)) value, unless its schema gives a physical bound instead (PI's K_p, K_i). A typo
such as ``kp: 1e12`` is refused instead of driving the stage to the rail; retuning within three orders
of magnitude stays possible."""
_AT_MOST_TABLE = f'at most {BOUND_FACTOR:g}x the Table I value'
_AT_MOST_ID = f'at most {BOUND_FACTOR:g}x the identified value'


def common_specs() -> tuple[ParamSpec, ...]:
    """Parameters every law has: timing, output limit and the nominal model (48)."""
    return (
        ParamSpec('sample_time_s', 0.001, 's', 'control period t_s (the paper samples at 1 ms)',
                  lo=0.0, lo_open=True, hi=0.1, live=False, per_run=False),
        ParamSpec('voltage_limit_v', 10.0, 'V', 'command clamp; the C-867 analog input takes +-10 V',
                  lo=0.0, lo_open=True, hi=10.0),
        ParamSpec('T', NOMINAL_T, 'mm/s^2/V', 'electromechanical gain T of the nominal model, eq. (48); '
                  f'at most {BOUND_FACTOR:g}x the identified value', lo=0.0, lo_open=True,
                  hi=BOUND_FACTOR * NOMINAL_T, live=False),
    )


def model_specs() -> tuple[ParamSpec, ...]:
    """The nominal model's m_n, b_n, k_n of eq. (48) (mass normalised to 1)."""
    return (
        ParamSpec('m_n', NOMINAL_M, '-', f'nominal mass m_n, eq. (48) (normalised); {_AT_MOST_ID}', lo=0.0,
                  lo_open=True, hi=BOUND_FACTOR * NOMINAL_M, live=False, per_run=False),
        ParamSpec('b_n', NOMINAL_B, '1/s', f'nominal damping b_n, eq. (48); {_AT_MOST_ID}', lo=0.0,
                  hi=BOUND_FACTOR * NOMINAL_B, live=False, per_run=False),
        ParamSpec('k_n', NOMINAL_K, '1/s^2', f'nominal stiffness k_n, eq. (48); {_AT_MOST_ID}', lo=0.0,
                  hi=BOUND_FACTOR * NOMINAL_K, live=False, per_run=False),
    )


def itsm_specs(sigma1: float, sigma2: float, rho: float) -> tuple[ParamSpec, ...]:
    """The integral terminal sliding manifold (11) parameters, with a law's Table I defaults."""
    return (
        ParamSpec('sigma1', sigma1, '1/s', f'sigma_1 of the sliding manifold (11), > 0; {_AT_MOST_TABLE}',
                  lo=0.0, lo_open=True, hi=BOUND_FACTOR * sigma1),
        ParamSpec('sigma2', sigma2, 'N^(1-rho)', f'sigma_2 of the sliding manifold (11), > 0; {_AT_MOST_TABLE}',
                  lo=0.0, lo_open=True, hi=BOUND_FACTOR * sigma2),
        ParamSpec('rho', rho, '-', 'exponent rho of sig(e_f)^rho in (11), 0 < rho < 1',
                  lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    )


class ForceLaw(ABC):
    """A force-tracking law: ``reset()``, then ``step(measurement) -> volts`` once per sample.

    Subclasses implement :meth:`_reset` and :meth:`_compute` (in the paper's units:
    position in mm) and declare ``name`` and ``schema``. This base class does the
    SI -> mm conversion, the output clamp and the bumpless hand-over.

    Bumpless hand-over: ``reset(u_start=u)`` makes the first output equal ``u``
    (the voltage the previous law was commanding); the difference between that
    and what this law would have commanded decays exponentially with time constant
    ``handover_tau_s``. With ``reset()`` (no ``u_start``) the law starts cold.
    """

    name: ClassVar[str]
    schema: ClassVar[Schema]
    handover_tau_s: float = 0.05
    incremental: ClassVar[bool] = False
    """True for a law whose state is its own last output (eq. (50)): it hands over by itself."""

    def __init__(self, params: Mapping[str, Any] | None = None, batch: int | None = None) -> None:
        self.params: dict[str, Any] = self.schema.resolve(params)
        self.batch = batch
        self.ops: Ops = ops_for(batch)
        self.ts: float = float(self.params['sample_time_s'])
        self.u_limit = self.params['voltage_limit_v']
        self.reset()

    def reset(self, u_start: Any | None = None) -> None:
        """Clear all state. With ``u_start`` [V], hand over bumplessly from that voltage."""
        self._handover_from = u_start
        self._offset = self.ops.full(self.batch, 0.0)
        self._decay = self.ops.exp(-self.ts / self.handover_tau_s)
        self.u = self.ops.full(self.batch, 0.0) + (0.0 if u_start is None else u_start)
        self._reset()

    def step(self, m: Measurement) -> Any:
        """Advance one sample and return the command voltage [V], clamped to the limit."""
        raw = self._compute(m.time_s, mm_from_m(m.position_m), m.force_n, m.desired_force_n,
                            m.desired_force_rate_n_per_s)
        if self._handover_from is not None and not self.incremental:
            # The first output is exactly the previous voltage; the difference decays from here.
            self._offset = self._handover_from - raw
            self.u = self.ops.clip(self.ops.full(self.batch, 0.0) + self._handover_from, -self.u_limit,
                                   self.u_limit)
            self._handover_from = None
            return self.u
        self._handover_from = None
        self._offset = self._offset * self._decay
        self.u = self.ops.clip(raw + self._offset, -self.u_limit, self.u_limit)
        return self.u

    def state(self) -> dict[str, Any]:
        """Internal signals for logging (Fig. 5): at least ``u``; ITSM laws add e_f, s, ..."""
        return {'u': self.u}

    def set_params(self, changes: Mapping[str, Any]) -> None:
        """Change live parameters (gains) while running, keeping the state and the output continuous.

        Raises:
            ParamError: an unknown name, a value out of range, or a parameter that may
                not change while the loop runs (``live=False``: sample time, RED, model).
        """
        checked = {}
        for key, value in changes.items():
            spec = self.schema[key]
            if not spec.live:
                raise ParamError(f'{self.name}.{key} cannot be changed while the loop runs')
            checked[key] = spec.check(value)
        self.params.update(checked)
        self.u_limit = self.params['voltage_limit_v']
        self._on_params()
        if not self.incremental:
            self._handover_from = self.u     # the next output equals the last one; the step decays

    def _on_params(self) -> None:
        """Hook for laws that keep copies of parameters (e.g. in their sliding manifold)."""
        manifold = getattr(self, 'manifold', None)
        if manifold is not None:
            manifold.sigma1 = self.params['sigma1']
            manifold.sigma2 = self.params['sigma2']
            manifold.rho = self.params['rho']

    @abstractmethod
    def _reset(self) -> None:
        """Clear the law's own state."""

    @abstractmethod
    def _compute(self, t: Any, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> Any:
        """The law itself, paper units: returns the unclamped command [V]."""


class SlidingManifold:
    """Force error (9), its derivative, and the integral terminal sliding manifold (11).

    ``e_f = f_d - f_e`` (9);
    ``s = e_f + sigma_1 * integral(e_f + sigma_2 sig(e_f)^rho) dt`` (11), the integral
    by the rectangle rule at the sample time. ``de_f/dt = df_d/dt - df_e/dt`` with
    ``df_d/dt`` from the profile (analytic) and ``df_e/dt`` the backward difference
    of the measured force (zero at the first sample). The paper does not say how it
    obtained de_f/dt; with sigma_1 = 0.1 the term sigma_1^-1 de_f/dt of (47)/(49)/(50)
    contributes at most a few millivolts under 1 mN noise.
    """

    def __init__(self, ops: Ops, batch: int | None, ts: float, sigma1: Any, sigma2: Any, rho: Any) -> None:
        self.ops, self.batch, self.ts = ops, batch, ts
        self.sigma1, self.sigma2, self.rho = sigma1, sigma2, rho
        self.reset()

    def reset(self) -> None:
        """Zero the integral; forget the previous force sample."""
        self.integral = self.ops.full(self.batch, 0.0)
        self.prev_f_e: Any = None
        self.e = self.ops.full(self.batch, 0.0)
        self.e_dot = self.ops.full(self.batch, 0.0)
        self.s = self.ops.full(self.batch, 0.0)
        self.sig_e = self.ops.full(self.batch, 0.0)

    def update(self, f_e: Any, f_d: Any, fd_dot: Any) -> None:
        """Take one sample: sets ``e``, ``e_dot``, ``sig_e`` (= sig(e_f)^rho) and ``s``."""
        e = f_d - f_e                                           # (9)
        fe_dot = 0.0 if self.prev_f_e is None else (f_e - self.prev_f_e) / self.ts
        self.prev_f_e = f_e
        self.e = e
        self.e_dot = fd_dot - fe_dot
        self.sig_e = self.ops.sig(e, self.rho)                 # (12)
        self.integral = self.integral + self.ts * (e + self.sigma2 * self.sig_e)
        self.s = e + self.sigma1 * self.integral               # (11)

    def bracket(self, f_d: Any) -> Any:
        """``f_d + sigma_1^-1 de_f/dt + sigma_2 sig(e_f)^rho``, the term (47), (49), (50) share."""
        return f_d + self.e_dot / self.sigma1 + self.sigma2 * self.sig_e

    def state(self) -> dict[str, Any]:
        """e_f, de_f/dt and s for logging."""
        return {'e_f': self.e, 'e_f_dot': self.e_dot, 's': self.s}
