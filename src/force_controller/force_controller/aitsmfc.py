"""Adaptive integral terminal sliding mode force control (AITSMFC), paper eqs. (47) and (34).

Overall law (47):

    u = T^-1 [ m_hat x_hat'' + b_hat x_hat' + k_hat x_hat + f_d + sigma_1^-1 e_f'
               + sigma_2 sig(e_f)^rho + lambda_hat sat(s / phi) ]

adaptive laws (34):

    lambda_hat' = sigma_1 |s|,      m_hat' = P_m s sigma_1 x_hat'',
    b_hat'      = P_b s sigma_1 x_hat',   k_hat' = P_k s sigma_1 x_hat,

with the sliding manifold (11), sig (12), sat (46) and x_hat, x_hat', x_hat''
from the robust exact differentiator (45). Table I: sigma_1 = 0.1,
sigma_2 = 500, rho = 0.1, lambda_0 = 500, phi = 0.02, P_m = P_b = P_k = 100.

Projection (Remark 2): each estimate is kept inside [lo, hi] bounds (parameters)
by clipping after every Euler step of (34) -- the projection operator of the
paper's ref. [33] for box constraints. Without it, 1 mN sensor noise drives the
integrals without bound (m_hat was seen near -7000) and the loop goes unstable.

Initial values: m_hat, b_hat, k_hat start at the identified (48) values; the
paper does not give lambda_hat(0) (Table I has no lambda for (47)): default 0.
The adaptive laws are integrated by explicit Euler at the sample time, after
the command has been computed with the current estimates.
"""

from __future__ import annotations

from typing import Any

from ear_force_common.params import ParamSpec, Schema

from .core import BOUND_FACTOR, NOMINAL_B, NOMINAL_K, NOMINAL_M, ForceLaw, SlidingManifold, common_specs, itsm_specs
from .differentiator import RobustExactDifferentiator

_AT_MOST = f'at most {BOUND_FACTOR:g}x the Table I value'
_AT_MOST_ID = f'at most {BOUND_FACTOR:g}x the identified value'
LAMBDA_HAT_MAX = 50.0


def _bound(name: str, default: float, unit: str, what: str, nominal: float) -> ParamSpec:
    return ParamSpec(name, default, unit, f'projection bound: {what} (Remark 2); at most {BOUND_FACTOR:g}x '
                     f'{nominal:g}', lo=0.0, hi=BOUND_FACTOR * nominal)


SCHEMA = Schema('aitsmfc', (
    *common_specs(),
    *itsm_specs(sigma1=0.1, sigma2=500.0, rho=0.1),
    ParamSpec('phi', 0.02, 'N', f'boundary-layer thickness phi of sat(s/phi), eq. (46); {_AT_MOST}', lo=0.0,
              lo_open=True, hi=BOUND_FACTOR * 0.02),
    ParamSpec('lambda0', 500.0, 'mm/s^3', f'RED bound lambda_0 on |x\'\'\'|, eq. (45); {_AT_MOST}', lo=0.0,
              lo_open=True, hi=BOUND_FACTOR * 500.0, live=False),
    ParamSpec('P_m', 100.0, '-', f'adaptation gain P_m of m_hat, eq. (34); {_AT_MOST}', lo=0.0,
              hi=BOUND_FACTOR * 100.0),
    ParamSpec('P_b', 100.0, '-', f'adaptation gain P_b of b_hat, eq. (34); {_AT_MOST}', lo=0.0,
              hi=BOUND_FACTOR * 100.0),
    ParamSpec('P_k', 100.0, '-', f'adaptation gain P_k of k_hat, eq. (34); {_AT_MOST}', lo=0.0,
              hi=BOUND_FACTOR * 100.0),
    ParamSpec('m_hat0', NOMINAL_M, '-', f'initial m_hat (identified m_n, eq. (48)); {_AT_MOST_ID}', lo=0.0,
              hi=BOUND_FACTOR * NOMINAL_M, live=False),
    ParamSpec('b_hat0', NOMINAL_B, '1/s', f'initial b_hat (identified b_n, eq. (48)); {_AT_MOST_ID}', lo=0.0,
              hi=BOUND_FACTOR * NOMINAL_B, live=False),
    ParamSpec('k_hat0', NOMINAL_K, '1/s^2', f'initial k_hat (identified k_n, eq. (48)); {_AT_MOST_ID}', lo=0.0,
              hi=BOUND_FACTOR * NOMINAL_K, live=False),
    ParamSpec('lambda_hat0', 0.0, 'N', 'initial switching gain lambda_hat (not given in the paper); at most '
              f'{BOUND_FACTOR:g}x the default lambda_hat_max', lo=0.0, hi=BOUND_FACTOR * LAMBDA_HAT_MAX,
              live=False),
    _bound('m_hat_min', 0.5 * NOMINAL_M, '-', 'lowest m_hat (half the identified m_n)', NOMINAL_M),
    _bound('m_hat_max', NOMINAL_M, '-', 'highest m_hat (the identified m_n)', NOMINAL_M),
    _bound('b_hat_min', 0.5 * NOMINAL_B, '1/s', 'lowest b_hat (half the identified b_n)', NOMINAL_B),
    _bound('b_hat_max', NOMINAL_B, '1/s', 'highest b_hat (the identified b_n)', NOMINAL_B),
    _bound('k_hat_min', 0.0, '1/s^2', 'lowest k_hat', NOMINAL_K),
    _bound('k_hat_max', 2.0 * NOMINAL_K, '1/s^2', 'highest k_hat (twice the identified k_n)', NOMINAL_K),
    _bound('lambda_hat_max', LAMBDA_HAT_MAX, 'N', 'highest switching gain lambda_hat', LAMBDA_HAT_MAX),
))


class Aitsmfc(ForceLaw):
    """Eq. (47) with the adaptive laws (34), projected (Remark 2)."""

    name = 'aitsmfc'
    schema = SCHEMA

    def _reset(self) -> None:
        p = self.params
        full = self.ops.full
        self.manifold = SlidingManifold(self.ops, self.batch, self.ts, p['sigma1'], p['sigma2'], p['rho'])
        self.red = RobustExactDifferentiator(self.ops, self.batch, self.ts, p['lambda0'])
        self.m_hat = full(self.batch, 0.0) + p['m_hat0']
        self.b_hat = full(self.batch, 0.0) + p['b_hat0']
        self.k_hat = full(self.batch, 0.0) + p['k_hat0']
        self.lambda_hat = full(self.batch, 0.0) + p['lambda_hat0']
        self.x_hat = self.xd_hat = self.xdd_hat = full(self.batch, 0.0)

    def _compute(self, t: Any, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> Any:
        p = self.params
        ops = self.ops
        mf = self.manifold
        mf.update(f_e, f_d, fd_dot)
        x, xd, xdd = self.red.update(x_mm)                                     # (45)
        self.x_hat, self.xd_hat, self.xdd_hat = x, xd, xdd
        s = mf.s
        eta_hat = self.m_hat * xdd + self.b_hat * xd + self.k_hat * x         # eta_hat of (33)
        sat = ops.clip(s / p['phi'], -1.0, 1.0)                               # (46)
        u = (eta_hat + mf.bracket(f_d) + self.lambda_hat * sat) / p['T']      # (47)
        # Adaptive laws (34), explicit Euler, then projection onto the bounds (Remark 2).
        g = self.ts * p['sigma1'] * s
        self.lambda_hat = ops.clip(self.lambda_hat + self.ts * p['sigma1'] * abs(s), 0.0,
                                   p['lambda_hat_max'])
        self.m_hat = ops.clip(self.m_hat + p['P_m'] * g * xdd, p['m_hat_min'], p['m_hat_max'])
        self.b_hat = ops.clip(self.b_hat + p['P_b'] * g * xd, p['b_hat_min'], p['b_hat_max'])
        self.k_hat = ops.clip(self.k_hat + p['P_k'] * g * x, p['k_hat_min'], p['k_hat_max'])
        return u

    def state(self) -> dict[str, Any]:
        return {**self.manifold.state(), 'lambda_hat': self.lambda_hat, 'm_hat': self.m_hat,
                'b_hat': self.b_hat, 'k_hat': self.k_hat, 'x_hat_mm': self.x_hat,
                'xd_hat_mm_s': self.xd_hat, 'xdd_hat_mm_s2': self.xdd_hat, 'u': self.u}
