"""Model-based integral terminal sliding mode force control (MBITSMFC), paper eq. (49).

    u_MB = T^-1 [ (m_n x_hat'' + b_n x_hat' + k_n x_hat) + f_d + sigma_1^-1 e_f'
                  + sigma_2 sig(e_f)^rho + lambda sat(s / phi) ]

on the identified model (48) (m_n, b_n, k_n, T), with the sliding manifold (11),
sig (12), sat (46), and x_hat, x_hat', x_hat'' from the robust exact
differentiator (45). Table I: sigma_1 = 0.1, sigma_2 = 500, rho = 0.1,
lambda = 10, lambda_0 = 500, phi = 0.02.
"""

from __future__ import annotations

from typing import Any

from ear_force_common.params import ParamSpec, Schema

from .core import BOUND_FACTOR, ForceLaw, SlidingManifold, common_specs, itsm_specs, model_specs
from .differentiator import RobustExactDifferentiator

_AT_MOST = f'at most {BOUND_FACTOR:g}x the Table I value'

def mb_specs(sigma2: float, rho: float) -> tuple[ParamSpec, ...]:
    """The parameters of (49), with the manifold's sigma_2 and rho defaults given (Table I: 500, 0.1)."""
    return (
        *common_specs(),
        *model_specs(),
        *itsm_specs(sigma1=0.1, sigma2=sigma2, rho=rho),
        ParamSpec('lambda', 10.0, 'N', f'switching gain lambda of (49), > 0; {_AT_MOST}', lo=0.0,
                  hi=BOUND_FACTOR * 10.0),
        ParamSpec('phi', 0.02, 'N', f'boundary-layer thickness phi of sat(s/phi), eq. (46); {_AT_MOST}', lo=0.0,
                  lo_open=True, hi=BOUND_FACTOR * 0.02),
        ParamSpec('lambda0', 500.0, 'mm/s^3', f'RED bound lambda_0 on |x\'\'\'|, eq. (45); {_AT_MOST}', lo=0.0,
                  lo_open=True, hi=BOUND_FACTOR * 500.0, live=False),
    )


SCHEMA = Schema('mb_itsmfc', mb_specs(sigma2=500.0, rho=0.1))


class MbItsmfc(ForceLaw):
    """Eq. (49): the ITSM law (20) with the nominal model's terms and a boundary layer."""

    name = 'mb_itsmfc'
    schema = SCHEMA

    def _reset(self) -> None:
        p = self.params
        self.manifold = SlidingManifold(self.ops, self.batch, self.ts, p['sigma1'], p['sigma2'], p['rho'])
        self.red = RobustExactDifferentiator(self.ops, self.batch, self.ts, p['lambda0'])
        self.x_hat = self.xd_hat = self.xdd_hat = self.ops.full(self.batch, 0.0)

    def _compute(self, t: Any, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> Any:
        eta_n, corrective = self._terms(x_mm, f_e, f_d, fd_dot)
        return (eta_n + corrective) / self.params['T']                      # (49)

    def _terms(self, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> tuple[Any, Any]:
        """One sample of (49)'s two parts: the nominal model's eta_n, and the force-error terms
        ``f_d + sigma_1^-1 e_f' + sigma_2 sig(e_f)^rho + lambda sat(s / phi)``."""
        p = self.params
        mf = self.manifold
        mf.update(f_e, f_d, fd_dot)
        x, xd, xdd = self.red.update(x_mm)                                 # (45)
        self.x_hat, self.xd_hat, self.xdd_hat = x, xd, xdd
        eta_n = p['m_n'] * xdd + p['b_n'] * xd + p['k_n'] * x                # eta_n of (10)
        sat = self.ops.clip(mf.s / p['phi'], -1.0, 1.0)                     # (46)
        return eta_n, mf.bracket(f_d) + p['lambda'] * sat

    def state(self) -> dict[str, Any]:
        return {**self.manifold.state(), 'x_hat_mm': self.x_hat, 'xd_hat_mm_s': self.xd_hat,
                'xdd_hat_mm_s2': self.xdd_hat, 'u': self.u}
