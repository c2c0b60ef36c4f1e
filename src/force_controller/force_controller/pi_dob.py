"""PI force control with a disturbance observer (DOB), the paper's baseline (its ref. [16]).

    u = K_p e_f + K_i integral(e_f) dt - d_hat

Table I / Section IV.B: K_p = 8 V/N, K_i = 0.05 V/(N s), DOB bandwidth 150 Hz.
The paper does not say whether K_i multiplies the integral in seconds or the
sum of samples; it is read here as a continuous gain (V per N s). The paper's
PI "cannot achieve the target value" in steady state (e_rms 5.5 mN on the
S-curve), which a weak integral explains.

The DOB is built discretely on the sampled nominal model (48) *including* the
actuator delay of ``dob_delay_samples`` = delta whole samples (default 1, the
paper's sampled loop writing its output at the next sample), instead of sampling
a continuous Q(s) Pn(s)^-1 (that was seen to run to the +-10 V rail at 1 kHz:
Pn's ZOH zero near -1 becomes an oscillating pole once inverted). With the ZOH
model, N(z) = n_1 z^-1 + n_2 z^-2,

    P_n(z) = z^-delta N(z) / D(z),   D(z) = 1 + a_1 z^-1 + a_2 z^-2,
    y = P_n (u + d)  =>  D(z) y - z^-delta N(z) u = z^-delta N(z) d,

the observer filters the left side with a unity-gain first-order low-pass F(z)
at the DOB bandwidth and divides by the numerator's DC gain, N(1):

    d_hat = F(z) [D(z) y - z^-delta N(z) u] / N(1),

so d_hat = d for constant d, no model inversion is needed, and everything is
causal. y is the stage position in mm, u the applied (clamped) command in V;
d_hat is an input-equivalent disturbance in V.

The delay must be the stage's: a DOB that models 1 sample on a stage that
answers later takes the late answer for a disturbance and cancels it with the
next command, a loop that oscillates. Offline (force_analysis.safety_screen,
the S-curve, 4 seeds, the plant's actuator delay raised) the 150 Hz DOB with a
1-sample model tripped velocity_limit in every run from 5 samples on (50 Hz: from
8), and PI alone (bandwidth 0) in none; modelled, none, at the paper's e_rms.
Set it to the identified ``delay_samples`` (force_analysis.identify writes it).
A delay that varies is another matter: on the daq path, whose encoder samples
come with gaps of up to 12 ms, PI+DOB still trips with 3 or 5 samples modelled
(docs/benchmarks.md, "Separated offline").

Anti-windup: the integrator is frozen while the output is clamped and the
error would drive it further into the clamp.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ear_force_common.params import ParamSpec, Schema

from .core import ForceLaw, common_specs, model_specs

DOB_DELAY_MAX = 20
"""The longest actuator delay the DOB models [samples] (force_analysis.identify searches up to 10)."""

SCHEMA = Schema('pi', (
    *common_specs(),
    *model_specs(),
    ParamSpec('kp', 8.0, 'V/N', 'proportional gain K_p; at most 10 V from a 1 mN error (the sensor noise)',
              lo=0.0, hi=1e4),
    ParamSpec('ki', 0.05, 'V/(N s)', 'integral gain K_i (continuous time); at most 10 V after 1 s of a 1 mN error',
              lo=0.0, hi=1e4),
    ParamSpec('dob_bandwidth_hz', 150.0, 'Hz', 'disturbance-observer low-pass bandwidth (0 disables the DOB)',
              lo=0.0, hi=500.0, live=False, per_run=False),
    ParamSpec('dob_delay_samples', 1, 'samples', 'the actuator delay in the DOB\'s nominal model (48), whole samples '
              'from the law\'s output to the stage: 1 in the paper\'s sampled loop; the stage\'s identified '
              'delay_samples on another path', lo=0, hi=DOB_DELAY_MAX, live=False, per_run=False),
))


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small, well-scaled matrices)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1)))
    k = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    a = a / (2.0 ** k)
    term = np.eye(a.shape[0])
    out = term.copy()
    for n in range(1, 20):
        term = term @ a / n
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


def zoh_second_order(m: float, b: float, k: float, gain: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation of ``gain / (m s^2 + b s + k)`` at ``ts``.

    Returns:
        (num, den) in powers of z^-1: ``den = [1, a1, a2]``, ``num = [0, n1, n2]``.
    """
    a = np.array([[0.0, 1.0], [-k / m, -b / m]])
    bvec = np.array([0.0, gain / m])
    aug = np.zeros((3, 3))
    aug[:2, :2] = a * ts
    aug[:2, 2] = bvec * ts
    e = _expm(aug)
    ad, bd = e[:2, :2], e[:2, 2]
    c = np.array([1.0, 0.0])
    # Transfer function C (zI - Ad)^-1 Bd  for a 2x2 system.
    a1 = -np.trace(ad)
    a2 = np.linalg.det(ad)
    n1 = c @ bd
    n2 = c @ (ad @ bd) + a1 * (c @ bd)
    return np.array([0.0, n1, n2]), np.array([1.0, a1, a2])


class PiDob(ForceLaw):
    """PI on the force error plus the discrete disturbance observer on the nominal model (48)."""

    name = 'pi'
    schema = SCHEMA

    def _reset(self) -> None:
        p = self.params
        full = self.ops.full
        self.integral = full(self.batch, 0.0)
        num, den = zoh_second_order(p['m_n'], p['b_n'], p['k_n'], p['T'], self.ts)
        # With an actuator delay of delta samples the model's input delays are delta + 1 and delta + 2 samples.
        self._delay = int(p['dob_delay_samples'])
        self._n1, self._n2 = float(num[1]), float(num[2])
        self._a1, self._a2 = float(den[1]), float(den[2])
        self._n_dc = self._n1 + self._n2
        bw = p['dob_bandwidth_hz']
        self._dob_on = bw > 0
        self._alpha = math.exp(-2.0 * math.pi * bw * self.ts) if self._dob_on else 0.0
        self._y1 = self._y2 = None          # y[k-1], y[k-2]
        self._u_past = [full(self.batch, 0.0)] * (self._delay + 2)   # applied u[k-1], u[k-2], ... u[k-2-delta]
        self.d_hat = full(self.batch, 0.0)
        self.e = full(self.batch, 0.0)

    def _compute(self, t: Any, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> Any:
        p = self.params
        ops = self.ops
        e = f_d - f_e
        self.e = e
        # Shift the applied-command history (self.u is the last clamped output, u[k-1]).
        past = self._u_past
        past.pop()
        past.insert(0, self.u)
        if self._dob_on:
            if self._y1 is None:
                self._y1 = self._y2 = x_mm
            d = self._delay              # D(z) y - z^-delta N(z) u: u[k-1-delta] and u[k-2-delta]
            w = (x_mm + self._a1 * self._y1 + self._a2 * self._y2
                 - self._n1 * past[d] - self._n2 * past[d + 1])
            self.d_hat = self._alpha * self.d_hat + (1.0 - self._alpha) * w / self._n_dc
            self._y2, self._y1 = self._y1, x_mm
        u_pi = p['kp'] * e + p['ki'] * self.integral
        u = u_pi - self.d_hat
        # Conditional integration (anti-windup).
        lim = self.u_limit
        winding = ((u >= lim) & (e > 0)) | ((u <= -lim) & (e < 0)) if self.batch else (
            (u >= lim and e > 0) or (u <= -lim and e < 0))
        self.integral = ops.where(winding, self.integral, self.integral + self.ts * e)
        return u

    def state(self) -> dict[str, Any]:
        return {'e_f': self.e, 'd_hat_v': self.d_hat, 'u': self.u}
