"""Model-free integral terminal sliding mode force control (MFITSMFC), paper eq. (50).

Time-delay estimation (the paper's ref. [18]):

    u_MF(t) = u_MF(t - t_s) - T^-1 f_s(t - t_s)
              + T^-1 [ f_d + sigma_1^-1 e_f' + sigma_2 sig(e_f)^rho + k_1 s + k_2 sig(s)^gamma ]

``f_s(t - t_s)`` is read as the measured contact force one sample earlier (the
paper does not define f_s; with it, ``f_d - f_s`` is the force error and the
law is an incremental integrator on u). Table I: sigma_1 = 0.1, sigma_2 = 50,
rho = 0.2, k_1 = k_2 = 0.1.

The exponent gamma of sig(s) is not given in the paper. Default 0.5, a common
choice for the "power-rate" reaching term of terminal sliding mode laws; it is
the parameter ``gamma``. With k_2 = 0.1 it contributes at most 2e-5 V per
sample for |s| < 1, so the choice barely matters at Table I gains.

Anti-windup: the stored u_MF(t - t_s) is the clamped command, so the
integrator cannot wind up beyond the +-10 V range.
"""

from __future__ import annotations

from typing import Any

from ear_force_common.params import ParamSpec, Schema

from .core import BOUND_FACTOR, ForceLaw, SlidingManifold, common_specs, itsm_specs

_AT_MOST = f'at most {BOUND_FACTOR:g}x the Table I value'

SCHEMA = Schema('mf_itsmfc', (
    *common_specs(),
    *itsm_specs(sigma1=0.1, sigma2=50.0, rho=0.2),
    ParamSpec('k1', 0.1, 'N', f'gain k_1 of the linear reaching term k_1 s, eq. (50); {_AT_MOST}', lo=0.0,
              hi=BOUND_FACTOR * 0.1),
    ParamSpec('k2', 0.1, 'N', f'gain k_2 of the power reaching term k_2 sig(s)^gamma, eq. (50); {_AT_MOST}',
              lo=0.0, hi=BOUND_FACTOR * 0.1),
    ParamSpec('gamma', 0.5, '-', 'exponent of sig(s)^gamma in (50); not given in the paper',
              lo=0.0, hi=1.0, lo_open=True, hi_open=True),
))


class MfItsmfc(ForceLaw):
    """Eq. (50): incremental (time-delay-estimation) ITSM law, no plant model."""

    name = 'mf_itsmfc'
    schema = SCHEMA
    incremental = True

    def _reset(self) -> None:
        p = self.params
        self.manifold = SlidingManifold(self.ops, self.batch, self.ts, p['sigma1'], p['sigma2'], p['rho'])
        self.f_prev: Any = None

    def _compute(self, t: Any, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> Any:
        p = self.params
        mf = self.manifold
        mf.update(f_e, f_d, fd_dot)
        f_delayed = f_e if self.f_prev is None else self.f_prev          # f_s(t - t_s)
        self.f_prev = f_e
        reach = p['k1'] * mf.s + p['k2'] * self.ops.sig(mf.s, p['gamma'])
        # self.u is the previous *clamped* command: u_MF(t - t_s), anti-windup.
        return self.u + (mf.bracket(f_d) - f_delayed + reach) / p['T']   # (50)

    def state(self) -> dict[str, Any]:
        return {**self.manifold.state(), 'u': self.u}
