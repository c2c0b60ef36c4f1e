"""Stage identification: fit the paper's stage model, eq. (2)/(48), to an open-loop excitation.

Usage::

    python -m force_analysis.identify BAG --out FILE.yaml [--topic command=/NAME --topic position=/NAME]

The model is eq. (2) off the membrane (``f_e = 0``), with the mass normalised to 1 as in
the identified eq. (48) ``x'' + 248.4 x' + 202 x = 4940 u`` (x in mm, u in V)::

    x''(t) + b x'(t) + k x(t) = T [u(t - d t_s) - c sign(x'(t)) - o]          (2), (48)

``u`` is the command held over each sample (zero-order hold) and applied ``d`` samples late
(the actuator delay: the command stamped t_j drives the stage over [t_(j+d), t_(j+d+1)),
as ``membrane_sim``'s ``actuator.delay_samples``). ``c`` [V] is the Coulomb part of f_n and
``o`` [V] a constant offset (f_ud's mean, and k times the encoder's arbitrary zero), both
in volts of equivalent drive as in ``config/membrane_sim.yaml``.

Method (:func:`fit_stage`), for each delay d = 0 .. max_delay:

1. **Initial estimate: state-variable filter (SVF) least squares.** x, u, sign(x') and 1
   are passed through ``w_f^3 / (s + w_f)^3`` (and its s and s^2 versions, so x'' and x'
   need no numerical derivative of the quantised encoder); eq. (2) is then linear in
   ``(b, k, T, T c, T o)`` and is solved by linear least squares. Cheap and always defined,
   but biased: the filtered encoder noise sits in the regressors (errors in variables) and
   the sampled input is filtered as if it were continuous.
2. **Output error (OE) refinement** with :func:`scipy.optimize.least_squares` from that
   estimate: the model is simulated by the exact ZOH discretisation of
   ``1 / (s^2 + b s + k)`` (:func:`scipy.signal.cont2discrete`) from a fitted initial
   state, and the simulated position is fitted to the measured one. Measurement noise
   (encoder quantisation, sensor noise) then only enters the residual, not the
   regressors, so it does not bias the estimate (it does in an equation-error / ARX fit,
   badly at 1 kHz where the difference operator amplifies it). The position is linear in
   (T, T c, T o, x0, x0') for given (b, k), so the search is over log b, log k only and
   the rest is solved exactly at each step (variable projection). Friction enters as a
   known input ``c tanh(v / v_eps)`` with ``v`` the measured velocity (Savitzky-Golay
   derivative of the encoder): this keeps the simulation linear, and removes the bias
   Coulomb friction otherwise puts into b and T (at small amplitude it looks like extra
   damping and less gain). The slow disturbance f_ud is not modelled beyond ``o``: it is
   coloured residual, which the confidence intervals account for (below), and which the
   excitation keeps small by moving the stage about a millimetre at low frequency.

   Plain OE weights every frequency by the position it moves, and the default chirp moves
   the stage about as far in every octave, so no band dominates. ``noise_order > 0``
   instead whitens the output error with an AR noise model fitted to the first pass's
   residual (a Box-Jenkins-type prediction-error fit). That trusts the high frequencies,
   where an integrator error or a latency that is not a whole sample then biases b (on
   the sim at its default 10 kHz Euler step, which itself makes the stage behave as
   (b, k, T) / (1 - h b) = 395, 210, 5135: b 398-400, k off by -2 to +10 %), so it is not
   the default.

The delay whose fit has the smallest one-step prediction error (the output error whitened by an
AR(4) model of the best fit's residual) is kept; the raw output error, dominated by the slow
disturbance, hardly tells the delays apart. Every delay's value is reported.

Confidence intervals (95 %) come from the linearised covariance at the optimum, the
*sandwich* ``(J'J)^-1 (J' S J) (J'J)^-1``, where ``J' S J`` is a Bartlett-weighted
(Newey-West) estimate of the residuals' long-run covariance. The residual of a real stage
is far from white (the disturbance, friction the model misses), and the plain
``s^2 (J'J)^-1`` would be much too narrow. Intervals are conditional on the model
structure and the selected delay; they are not a bootstrap.

Fit quality: the NRMSE fit ``100 (1 - |x - x_sim| / |x - mean x|)`` % (MATLAB's
``compare``) and the VAF ``100 (1 - var(x - x_sim) / var(x))`` % of the simulated output.

The excitation (:func:`chirp_excitation`, :func:`prbs_excitation`) is designed around the
nominal model (48); see their docstrings. Output: a ROS 2 parameter file
(:func:`param_file_text`) that ``force_controller`` and ``membrane_sim`` load as a second
``--params-file``. Exit status: 0 written; 1 the data cannot identify the model (too few
samples, an excitation too poor, the fit failed); 2 unusable input (bag, topics, options).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import fft, linalg, optimize, signal, stats

from force_controller.core import NOMINAL_B, NOMINAL_K, NOMINAL_T  # the paper's eq. (48), in one place

MIN_SAMPLES = 2000
"""Fewer aligned samples than this (2 s at 1 kHz) cannot show the slow pole k/b of eq. (48)."""
MAX_CONDITION = 1e7
"""Condition number of the column-scaled OE Jacobian above which the excitation cannot
separate the parameters (a constant or single-frequency command)."""
MAX_RELATIVE_CI = 0.25
"""A 95 % half-width above this fraction of b, k or T: the data do not determine the model."""
MAX_PEAK_SHARE = 0.9
"""More of the command's power than this near one frequency (a single sine) cannot separate b, k and T:
a sine gives the gain and phase at one frequency, and with the start-up transient the fit has several
exact solutions (seen: b = 166 for a true 248.4 at a residual equal to the noise)."""
DELAY_NOISE_ORDER = 4
"""AR order of the whitening filter whose prediction error chooses the delay."""
PEAK_BINS = 4
"""Periodogram bins either side of the peak counted as that frequency (the Hann window's main lobe)."""
FIT_PARAMS = ('b', 'k', 'T', 'coulomb_v', 'offset_v', 'x0_mm', 'v0_mm_s')


class IdentificationError(ValueError):
    """The data cannot identify the model; the message says why and what would help."""


@dataclass(frozen=True)
class StageFit:
    """The identified stage, eq. (2)/(48) with m = 1, in the paper's units (mm, V, s).

    Attributes:
        b, k, T: damping [1/s], stiffness [1/s^2], gain [mm/s^2/V].
        delay_samples: actuator delay d [samples].
        coulomb_v, offset_v: Coulomb friction c and offset o [V of equivalent drive].
        ci95: parameter -> (low, high), 95 % (sandwich covariance, see the module).
        std: parameter -> standard error.
        fit_percent: NRMSE fit of the simulated position [%].
        vaf_percent: variance accounted for [%].
        residual_rms_mm: rms of measured - simulated position [mm].
        sample_time_s: t_s of the data.
        n_samples: samples used.
        condition: condition number of the column-scaled Jacobian.
        residual_by_delay: delay -> rms [mm] of the one-step prediction error (the whitened output
            error) of the fit with that delay: the delay criterion.
        x_sim_mm: the simulated position at the optimum.
    """

    b: float
    k: float
    T: float
    delay_samples: int
    coulomb_v: float
    offset_v: float
    ci95: dict[str, tuple[float, float]]
    std: dict[str, float]
    fit_percent: float
    vaf_percent: float
    residual_rms_mm: float
    sample_time_s: float
    n_samples: int
    condition: float
    residual_by_delay: dict[int, float]
    x_sim_mm: np.ndarray = field(repr=False)

    def relative_ci(self, name: str) -> float:
        """Half-width of the 95 % interval as a fraction of the value."""
        lo, hi = self.ci95[name]
        return 0.5 * (hi - lo) / abs(getattr(self, name))


# -- the model, eq. (2)/(48) ---------------------------------------------------------------------

def zoh_stage(b: float, k: float, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of eq. (48)'s ``1 / (s^2 + b s + k)`` (m = 1).

    Returns:
        (num, den, Ad): the transfer function in powers of z^-1 (``num[0] = 0``) and the
        state matrix for the state (x, x').
    """
    a = np.array([[0.0, 1.0], [-k, -b]])
    bm = np.array([[0.0], [1.0]])
    ad, bd, c, d, _ = signal.cont2discrete((a, bm, np.array([[1.0, 0.0]]), np.zeros((1, 1))), ts, method='zoh')
    num, den = signal.ss2tf(ad, bd, c, d)
    return np.ravel(num), np.ravel(den), ad


def delayed(u: np.ndarray, d: int) -> np.ndarray:
    """``u`` shifted ``d`` samples later, the first value held before the start."""
    if d == 0:
        return u
    return np.concatenate([np.full(d, u[0]), u[:-d]])


def simulate_stage(b: float, k: float, T: float, u_v: np.ndarray, ts: float, delay: int = 0, *,
                   friction_dir: np.ndarray | None = None, coulomb_v: float = 0.0, offset_v: float = 0.0,
                   x0_mm: float = 0.0, v0_mm_s: float = 0.0) -> np.ndarray:
    """Position [mm] of eq. (2)/(48) driven by the ZOH command ``u_v`` [V], delayed ``delay`` samples.

    ``x'' + b x' + k x = T (u(t - d t_s) - c dir - o)`` from (x0, v0), exact at the samples
    for an input held over each sample. ``friction_dir`` (in [-1, 1]) is the sliding
    direction per sample; None means no friction term.
    """
    num, den, ad = zoh_stage(b, k, ts)
    w = delayed(np.asarray(u_v, dtype=float), delay) - offset_v
    if friction_dir is not None and coulomb_v:
        w = w - coulomb_v * friction_dir
    x = signal.lfilter(num, den, T * w)
    # Free response from (x0, v0): y_0 = x0, y_1 = (Ad s0)_0, continued by the denominator.
    y1 = ad[0, 0] * x0_mm + ad[0, 1] * v0_mm_s
    impulse = np.zeros(x.size)
    impulse[0] = 1.0
    return x + signal.lfilter([x0_mm, y1 + den[1] * x0_mm], den, impulse)


def friction_direction(x_mm: np.ndarray, ts: float, v_eps_mm_s: float = 0.02, window: int = 21) -> np.ndarray:
    """Sliding direction ``tanh(v / v_eps)`` from the measured position (Savitzky-Golay velocity)."""
    window = min(window, x_mm.size - (1 - x_mm.size % 2))
    v = signal.savgol_filter(x_mm, window, 2, deriv=1, delta=ts) if window >= 5 else np.gradient(x_mm, ts)
    return np.tanh(v / v_eps_mm_s)


def svf_estimate(u_v: np.ndarray, x_mm: np.ndarray, ts: float, delay: int, friction_dir: np.ndarray | None,
                 w_f: float = 600.0) -> np.ndarray:
    """Linear least-squares estimate of (b, k, T, c, o) by a state-variable filter (step 1 of the method).

    Filters with ``w_f^3 s^i / (s + w_f)^3``, i = 0, 1, 2 (Tustin), regresses
    ``x_f'' = -b x_f' - k x_f + T u_f - T c dir_f - T o 1_f`` (eq. (2)) and drops the
    filters' start-up transient.
    """
    den = np.poly([-w_f] * 3)

    def filt(sig: np.ndarray, order: int) -> np.ndarray:
        num = np.zeros(order + 1)
        num[0] = w_f ** 3
        bz, az = signal.bilinear(num, den, fs=1.0 / ts)
        return signal.lfilter(bz, az, sig - sig[0]) + (sig[0] if order == 0 else 0.0)

    x0 = x_mm - x_mm[0]
    xf = [filt(x0, i) for i in range(3)]
    cols = [-xf[1], -xf[0], filt(delayed(u_v, delay), 0), -filt(np.ones_like(x0), 0)]
    if friction_dir is not None:
        cols.insert(3, -filt(friction_dir, 0))
    skip = min(int(10.0 / w_f / ts) + 1, x0.size // 4)
    A = np.column_stack(cols)[skip:]
    theta, *_ = linalg.lstsq(A, xf[2][skip:])
    b, k, T = theta[:3]
    T = T if abs(T) > 1e-9 else 1e-9
    coulomb = theta[3] / T if friction_dir is not None else 0.0
    # The offset absorbs k x(0) too: x was referred to its first sample.
    offset = theta[-1] / T - k * x_mm[0] / T
    return np.array([b, k, T, coulomb, offset])


def _hac_meat(g: np.ndarray, max_lag: int) -> np.ndarray:
    """Bartlett-weighted sum of the lagged cross-covariances of the score rows ``g`` (Newey-West), by FFT."""
    n, p = g.shape
    nfft = fft.next_fast_len(2 * n)
    G = np.fft.rfft(g, nfft, axis=0)
    weights = 1.0 - np.arange(max_lag + 1) / (max_lag + 1.0)
    meat = np.empty((p, p))
    for i in range(p):
        for j in range(i, p):
            # c_ij[l] = sum_t g[t + l, i] g[t, j]; both signs of the lag enter the symmetric sum.
            c = np.fft.irfft(G[:, i] * G[:, j].conj(), nfft)
            pos, neg = c[: max_lag + 1], np.concatenate([[c[0]], c[:-max_lag - 1:-1]])
            meat[i, j] = meat[j, i] = weights[0] * c[0] + np.dot(weights[1:], pos[1:] + neg[1:])
    return meat


def _correlation_lag(r: np.ndarray) -> int:
    """Twice the first lag at which the residual autocorrelation falls below 0.05 (at least 10, at most n/5)."""
    n = r.size
    r = r - r.mean()
    nfft = fft.next_fast_len(2 * n)
    spec = np.abs(np.fft.rfft(r, nfft)) ** 2
    acf = np.fft.irfft(spec, nfft)[:n]
    acf = acf / acf[0] if acf[0] > 0 else acf
    below = np.flatnonzero(np.abs(acf) < 0.05)
    first = int(below[0]) if below.size else n
    return int(min(max(2 * first, 10), n // 5))


def _quality(x: np.ndarray, x_sim: np.ndarray) -> tuple[float, float, float]:
    e = x - x_sim
    fit = 100.0 * (1.0 - np.linalg.norm(e) / max(np.linalg.norm(x - x.mean()), 1e-300))
    vaf = 100.0 * (1.0 - np.var(e) / max(np.var(x), 1e-300))
    return float(fit), float(vaf), float(np.sqrt(np.mean(e ** 2)))


def fit_stage(t_s: np.ndarray, u_v: np.ndarray, x_mm: np.ndarray, *, max_delay: int = 10,
              coulomb: bool = True, v_eps_mm_s: float = 0.02, noise_order: int = 0,
              max_relative_ci: float = MAX_RELATIVE_CI) -> StageFit:
    """Identify m = 1, b, k, T and the actuator delay of eq. (2)/(48) from one open-loop record.

    Args:
        t_s: sample times [s], uniform (the stage's sample clock).
        u_v: the command [V] at each sample (the value held from that sample on).
        x_mm: the measured position [mm] at each sample.
        max_delay: delays 0 .. max_delay samples are tried; the best fit is kept.
        coulomb: model the Coulomb term ``c sign(x')`` (see the module docstring).
        v_eps_mm_s: the velocity that smooths sign(x') to tanh(x'/v_eps).
        noise_order: AR order of the noise model that whitens the output error (0: plain OE).
        max_relative_ci: refuse a fit whose 95 % half-width of b, k or T exceeds this fraction.

    Returns:
        The fit, with 95 % intervals and fit quality.

    Raises:
        IdentificationError: too few samples, non-uniform time, an excitation too poor to
            identify (constant, single-frequency, ill-conditioned), or a fit that fails.
    """
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u_v, dtype=float)
    x = np.asarray(x_mm, dtype=float)
    if not (t.shape == u.shape == x.shape) or t.ndim != 1:
        raise IdentificationError(f'time, command and position differ in shape: {t.shape}, {u.shape}, {x.shape}')
    if t.size < MIN_SAMPLES:
        raise IdentificationError(f'too few samples: {t.size} aligned command/position samples, need at least '
                                  f'{MIN_SAMPLES} (a few seconds of excitation at 1 kHz)')
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        raise IdentificationError('command or position holds non-finite values')
    dt = np.diff(t)
    ts = float(np.median(dt))
    if ts <= 0 or np.max(np.abs(dt - ts)) > 0.01 * ts:
        raise IdentificationError(f'samples are not uniform in time (t_s {ts * 1e3:.4g} ms, '
                                  f'steps {dt.min() * 1e3:.4g} .. {dt.max() * 1e3:.4g} ms): resample first')
    if max_delay < 0 or max_delay > t.size // 10:
        raise IdentificationError(f'max_delay = {max_delay} must be in [0, {t.size // 10}]')
    if np.std(u) < 1e-6:
        raise IdentificationError(f'excitation too poor to identify: the command is constant ({u.mean():.4g} V)')
    if np.ptp(x) < 1e-6:
        raise IdentificationError('excitation too poor to identify: the position never moved')
    freqs, power = signal.periodogram(u - u.mean(), fs=1.0 / ts, window='hann')
    peak = int(np.argmax(power))
    share = float(power[max(peak - PEAK_BINS, 0): peak + PEAK_BINS + 1].sum() / power.sum())
    if share > MAX_PEAK_SHARE:
        raise IdentificationError(f'excitation too poor to identify: {100 * share:.0f} % of the command\'s power is '
                                  f'at one frequency ({freqs[peak]:.3g} Hz), which fixes only the gain and phase '
                                  'there; use a broadband excitation (chirp or PRBS)')
    fdir = friction_direction(x, ts, v_eps_mm_s) if coulomb else None

    def search(whiten: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, dict[int, float]]:
        fits: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for d in range(max_delay + 1):
            found = _oe_fit(u, x, ts, d, fdir, whiten, tol=1e-6)     # screening: a loose tolerance
            if found is not None:
                fits[d] = found
        if not fits:
            raise IdentificationError(f'excitation too poor to identify: the output-error fit diverged for every '
                                      f'delay 0..{max_delay} (or the data are not the stage off the membrane)')
        # The delay is chosen on the one-step prediction error: the OE residual of each delay's fit,
        # whitened by one AR model of the best fit's residual. The raw OE residual is dominated by
        # the slow disturbance and differs by a few per cent between delays; the prediction
        # error, which the phase at high frequency decides, by factors.
        raw = {d: float(np.sqrt(np.mean(r ** 2))) for d, (_, r) in fits.items()}
        sel = noise_model(fits[min(raw, key=raw.__getitem__)][1], DELAY_NOISE_ORDER)
        by_delay = {d: float(np.sqrt(np.mean(signal.lfilter(sel, [1.0], r)[DELAY_NOISE_ORDER:] ** 2)))
                    for d, (_, r) in fits.items()}
        d = min(by_delay, key=by_delay.__getitem__)
        refined = _oe_fit(u, x, ts, d, fdir, whiten, start=tuple(fits[d][0][:2]))
        if refined is None:
            raise IdentificationError(f'excitation too poor to identify: the output-error fit diverged at delay {d}')
        return d, refined[0], refined[1], by_delay

    d, theta, r, by_delay = search(np.array([1.0]))
    whiten = noise_model(r, noise_order)
    if whiten.size > 1:
        d, theta, r, by_delay = search(whiten)
    free = np.ones(7, dtype=bool)
    free[3] = coulomb
    J = _jacobian(theta, free, u, x, ts, d, fdir, whiten)
    scale = np.linalg.norm(J, axis=0)
    if np.any(scale == 0):
        raise IdentificationError('excitation too poor to identify: a parameter does not change the output')
    sv = np.linalg.svd(J / scale, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if cond > MAX_CONDITION:
        raise IdentificationError(f'excitation too poor to identify: ill-conditioned (condition number {cond:.3g} '
                                  f'> {MAX_CONDITION:g}); use a broadband excitation (chirp or PRBS) that reaches '
                                  'below the slow pole k/b and above the fast pole b')
    n, p = J.shape
    # In the column-scaled coordinates (the parameters' units differ by ten orders of magnitude).
    Js = J / scale
    jtj_inv = linalg.inv(Js.T @ Js)
    meat = _hac_meat(Js * r[:, None], _correlation_lag(r))
    cov = (jtj_inv @ meat @ jtj_inv) / np.outer(scale, scale) * n / max(n - p, 1)
    names = [nm for nm in FIT_PARAMS if coulomb or nm != 'coulomb_v']
    values = dict(zip(FIT_PARAMS, theta, strict=True))
    std = {nm: float(np.sqrt(max(cov[i, i], 0.0))) for i, nm in enumerate(names)}
    z = float(stats.norm.ppf(0.975))
    ci = {nm: (float(values[nm] - z * s), float(values[nm] + z * s)) for nm, s in std.items()}
    x_sim = simulate_stage(theta[0], theta[1], theta[2], u, ts, d, friction_dir=fdir, coulomb_v=theta[3],
                           offset_v=theta[4], x0_mm=theta[5], v0_mm_s=theta[6])
    fit_pct, vaf, rms = _quality(x, x_sim)
    out = StageFit(b=float(theta[0]), k=float(theta[1]), T=float(theta[2]), delay_samples=int(d),
                   coulomb_v=float(theta[3]) if coulomb else 0.0, offset_v=float(theta[4]), ci95=ci, std=std,
                   fit_percent=fit_pct, vaf_percent=vaf, residual_rms_mm=rms, sample_time_s=ts, n_samples=int(n),
                   condition=cond, residual_by_delay=by_delay, x_sim_mm=x_sim)
    vague = [f'{nm} {getattr(out, nm):.4g} +- {100 * out.relative_ci(nm):.0f} %' for nm in ('b', 'k', 'T')
             if out.relative_ci(nm) > max_relative_ci]
    if vague:
        raise IdentificationError(f'excitation too poor to identify: 95 % intervals wider than '
                                  f'+-{100 * max_relative_ci:.0f} % ({", ".join(vague)}); excite longer, or more '
                                  'below the slow pole k/b')
    return out


def _columns(b: float, k: float, u: np.ndarray, ts: float, d: int, fdir: np.ndarray | None) -> np.ndarray:
    """The position responses that eq. (2) is linear in, for given (b, k, d): T u, -T c dir, -T o, x0, v0."""
    num, den, ad = zoh_stage(b, k, ts)
    impulse = np.zeros(u.size)
    impulse[0] = 1.0
    cols = [signal.lfilter(num, den, delayed(u, d))]
    if fdir is not None:
        cols.append(-signal.lfilter(num, den, fdir))
    cols += [-signal.lfilter(num, den, np.ones(u.size)),
             signal.lfilter([1.0, ad[0, 0] + den[1]], den, impulse),
             signal.lfilter([0.0, ad[0, 1]], den, impulse)]
    return np.column_stack(cols)


def _varpro(b: float, k: float, u: np.ndarray, x: np.ndarray, ts: float, d: int, fdir: np.ndarray | None,
            whiten: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For fixed (b, k): the linear parameters (T, T c, T o, x0, v0) by least squares, and the whitened residual."""
    A = signal.lfilter(whiten, [1.0], _columns(b, k, u, ts, d, fdir), axis=0)
    y = signal.lfilter(whiten, [1.0], x)
    beta, *_ = linalg.lstsq(A, y, lapack_driver='gelsy', check_finite=False)
    return beta, A @ beta - y


def _theta(b: float, k: float, beta: np.ndarray, coulomb: bool) -> np.ndarray:
    """(b, k, T, c, o, x0, v0) from (b, k) and the linear parameters."""
    T = beta[0]
    c = beta[1] / T if coulomb else 0.0
    rest = beta[2:] if coulomb else beta[1:]
    return np.array([b, k, T, c, rest[0] / T, rest[1], rest[2]])


def _oe_fit(u: np.ndarray, x: np.ndarray, ts: float, d: int, fdir: np.ndarray | None,
            whiten: np.ndarray, tol: float = 1e-10, start: tuple[float, float] | None = None
            ) -> tuple[np.ndarray, np.ndarray] | None:
    """Output-error least squares for one delay (step 2), from the SVF estimate; None if it fails.

    Separable (variable projection): eq. (2)'s position is linear in (T, T c, T o, x0, v0)
    for given (b, k), so :func:`scipy.optimize.least_squares` searches (b, k) only and
    the rest is solved exactly at each step.

    Returns:
        (theta, whitened residual) at the optimum.
    """
    b0, k0, *_ = svf_estimate(u, x, ts, d, fdir) if start is None else (*start, None)
    # A wrong delay or a poor SVF can give a non-physical start: fall back to the nominal (48).
    if not (b0 > 0 and k0 > 0 and np.isfinite([b0, k0]).all()):
        b0, k0 = NOMINAL_B, NOMINAL_K

    def residual(log_bk: np.ndarray) -> np.ndarray:
        with np.errstate(over='ignore', invalid='ignore'):
            r = _varpro(*np.exp(log_bk), u, x, ts, d, fdir, whiten)[1]
        # A diverging step (an unstable or overflowing trial) is a large residual, not a crash.
        return r if np.all(np.isfinite(r)) else np.full(r.size, 1e150)

    try:
        # log(b), log(k): both stay positive, and Levenberg-Marquardt needs no bounds.
        res = optimize.least_squares(residual, np.log([b0, k0]), method='lm', xtol=tol, ftol=tol, max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(res.fun)) or np.any(res.fun >= 1e150) or not np.all(np.isfinite(np.exp(res.x))):
        return None
    b, k = np.exp(res.x)
    beta, r = _varpro(b, k, u, x, ts, d, fdir, whiten)
    return _theta(b, k, beta, fdir is not None), r


def _full_residual(theta: np.ndarray, u: np.ndarray, x: np.ndarray, ts: float, d: int, fdir: np.ndarray | None,
                   whiten: np.ndarray) -> np.ndarray:
    b, k, T, c, o, x0, v0 = theta
    sim = simulate_stage(b, k, T, u, ts, d, friction_dir=fdir, coulomb_v=c, offset_v=o, x0_mm=x0, v0_mm_s=v0)
    return signal.lfilter(whiten, [1.0], sim - x)


def _jacobian(theta: np.ndarray, free: np.ndarray, *args: Any) -> np.ndarray:
    """Central-difference Jacobian of the (whitened) residual over the free parameters."""
    cols = []
    for i in np.flatnonzero(free):
        h = 1e-6 * max(abs(theta[i]), 1e-3)
        hi, lo = theta.copy(), theta.copy()
        hi[i] += h
        lo[i] -= h
        cols.append((_full_residual(hi, *args) - _full_residual(lo, *args)) / (2 * h))
    return np.column_stack(cols)


def noise_model(residual: np.ndarray, order: int) -> np.ndarray:
    """A whitening filter ``D(z) = 1 + d_1 z^-1 + ... `` for the residual: its AR(order) fit by least squares.

    Used as the noise model ``H = 1 / D`` of a Box-Jenkins-type prediction-error fit: the
    whitened output error is the one-step prediction error (see :func:`fit_stage`).
    """
    if order <= 0:
        return np.array([1.0])
    r = residual - residual.mean()
    lagged = np.column_stack([r[order - i - 1: r.size - i - 1] for i in range(order)])
    coef, *_ = linalg.lstsq(lagged, r[order:])
    return np.concatenate([[1.0], -coef])


# -- the excitation ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Excitation:
    """An open-loop command: times [s] from its start, volts per sample, and what it is."""

    t_s: np.ndarray
    u_v: np.ndarray
    description: str

    def predicted_position_mm(self, b: float = NOMINAL_B, k: float = NOMINAL_K, T: float = NOMINAL_T,
                              delay: int = 1) -> np.ndarray:
        """The displacement [mm] this excitation gives on a stage (default the nominal eq. (48)) from rest."""
        ts = float(self.t_s[1] - self.t_s[0])
        return simulate_stage(b, k, T, self.u_v, ts, delay)


def _gain_mm_per_v(f_hz: np.ndarray, b: float, k: float, T: float) -> np.ndarray:
    w = 2.0 * np.pi * f_hz
    return T / np.abs(k - w ** 2 + 1j * b * w)


def chirp_excitation(duration_s: float = 40.0, ts: float = 0.001, f0_hz: float = 0.05, f1_hz: float = 80.0,
                     displacement_mm: float = 1.0, velocity_mm_s: float = 20.0, voltage_limit_v: float = 1.0,
                     rest_s: float = 3.0,
                     nominal: tuple[float, float, float] = (NOMINAL_B, NOMINAL_K, NOMINAL_T)) -> Excitation:
    """A logarithmic chirp whose voltage is shaped for a constant displacement on the nominal model (48).

    Design: eq. (48) has a slow pole near k/b (0.8 rad/s, 0.13 Hz; 0.5 rad/s for the
    sim's b = 380) that k needs, and a fast one near b (250-400 rad/s, 40-60 Hz) that
    separates b from m = 1. The sweep runs from ``f0_hz`` (below the slow pole) to
    ``f1_hz`` (above the fast pole, a sixth of Nyquist at 1 kHz) with equal time per
    octave. Its amplitude at frequency f is ``min(voltage_limit_v, min(displacement_mm,
    velocity_mm_s / (2 pi f)) / |G(j 2 pi f)|)`` with G = T / (s^2 + b s + k) the nominal
    model: the stage moves about +-displacement_mm below 3 Hz (some 40 mV at the low end,
    on the stage's 20-25 mm/V static gain), at about +-velocity_mm_s above, and the voltage
    limit binds from about 10 Hz; that leaves 300 encoder counts (0.1 um) at f1. On a plant
    within a factor 2 of (48) it moves at most a few times that. It starts and ends at 0 V;
    ``rest_s`` of 0 V follow, where the stage settles on the slow pole (more low-frequency
    information at no displacement cost).

    The 20 mm/s is twice the supervisor's ``velocity_limit_m_per_s`` for work in contact,
    which must be raised for this run (the tool off the membrane; docs/hardware.md). At
    8 mm/s the mid band (1-10 Hz, where the position is T/(b s) and fixes T/b) is moved 2.5x
    less, friction weighs 2.5x more: on the sim b and T came out 1-5 % low with intervals
    of +-5-7 % (seeds 11-13) instead of +-2 %.

    Args:
        duration_s: length of the sweep [s] (the rest comes on top).
        ts: sample time [s].
        f0_hz, f1_hz: sweep range [Hz].
        displacement_mm: target displacement amplitude on the nominal model [mm].
        velocity_mm_s: target velocity amplitude on the nominal model [mm/s].
        voltage_limit_v: the largest voltage ever commanded [V].
        rest_s: 0 V after the sweep [s].
        nominal: (b, k, T) the amplitude is shaped with.

    Raises:
        ValueError: a parameter out of range.
    """
    if not (0 < f0_hz < f1_hz < 0.5 / ts):
        raise ValueError(f'need 0 < f0_hz ({f0_hz}) < f1_hz ({f1_hz}) < Nyquist ({0.5 / ts} Hz)')
    if min(duration_s, displacement_mm, velocity_mm_s, voltage_limit_v) <= 0 or rest_s < 0:
        raise ValueError('duration_s, displacement_mm, velocity_mm_s and voltage_limit_v must be > 0, rest_s >= 0')
    t = np.arange(int(round(duration_s / ts))) * ts
    f = f0_hz * (f1_hz / f0_hz) ** (t / duration_s)
    carrier = signal.chirp(t, f0_hz, duration_s, f1_hz, method='logarithmic', phi=-90.0)
    gain = _gain_mm_per_v(f, *nominal)
    amp = np.minimum(voltage_limit_v, np.minimum(displacement_mm, velocity_mm_s / (2 * np.pi * f)) / gain)
    # A 20 ms raised-cosine fade at the end: the sweep stops at 0 V, not mid-swing.
    fade = np.ones_like(t)
    nf = min(int(0.02 / ts), t.size // 2)
    if nf:
        fade[-nf:] = 0.5 * (1 + np.cos(np.linspace(0, np.pi, nf)))
    u = np.concatenate([amp * carrier * fade, np.zeros(int(round(rest_s / ts)))])
    return Excitation(np.arange(u.size) * ts, u,
                      f'log chirp {f0_hz:g}-{f1_hz:g} Hz over {duration_s:g} s, +-{displacement_mm:g} mm and '
                      f'+-{velocity_mm_s:g} mm/s on the nominal model, |u| <= {voltage_limit_v:g} V, then '
                      f'{rest_s:g} s at 0 V')


def prbs_excitation(amplitude_v: float = 0.05, ts: float = 0.001, nbits: int = 12, clock_samples: int = 3,
                    periods: int = 3, seed_state: Sequence[int] | None = None) -> Excitation:
    """A maximum-length PRBS of +-``amplitude_v`` (:func:`scipy.signal.max_len_seq`), zero mean.

    Design: flat voltage spectrum from ``1 / (period)`` to about ``0.44 / (clock_samples
    ts)`` (150 Hz at 3 samples: above the fast pole b). On eq. (48) the displacement
    spectrum falls like 1/f^2 above the slow pole, so a PRBS small enough to stay within a
    millimetre at low frequency (``amplitude_v`` ~ 50 mV, ~0.5 mm rms with nbits 12, clock
    3) excites the fast pole only a few encoder counts deep: it identifies k and T/b well,
    b less well than :func:`chirp_excitation`, which is the default for that reason.
    ``periods`` whole periods keep the spectrum exact.
    """
    if amplitude_v <= 0 or nbits < 4 or clock_samples < 1 or periods < 1:
        raise ValueError('amplitude_v > 0, nbits >= 4, clock_samples >= 1, periods >= 1 are needed')
    seq, _ = signal.max_len_seq(nbits, state=None if seed_state is None else np.asarray(seed_state))
    one = np.repeat(2.0 * seq - 1.0, clock_samples)
    u = amplitude_v * np.tile(one, periods)
    return Excitation(np.arange(u.size) * ts, u,
                      f'PRBS {nbits} bits x {clock_samples} samples, +-{amplitude_v:g} V, {periods} periods')


# -- from a bag to a parameter file ----------------------------------------------------------------

def align_record(cmd_stamps_ns: np.ndarray, cmd_v: np.ndarray, pos_stamps_ns: np.ndarray, pos_m: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Command and encoder streams on the encoder's sample clock: (t [s], u [V], x [mm]).

    The command at each encoder sample is the latest one stamped at or before it (the
    actuator holds it, zero-order hold), so the command stamped with sample k's stamp (the
    graph's rule) is u_k. Encoder stamps that are not uniform (a real-time run) are
    interpolated onto a uniform grid at their median period. Samples before the first
    command and more than one period after the last are dropped.

    Raises:
        IdentificationError: the streams do not overlap.
    """
    from ear_force_common.units import mm_from_m

    cs, cv = np.asarray(cmd_stamps_ns, dtype=np.int64), np.asarray(cmd_v, dtype=float)
    ps, pv = np.asarray(pos_stamps_ns, dtype=np.int64), np.asarray(pos_m, dtype=float)
    if cs.size == 0 or ps.size < 2:
        raise IdentificationError(f'too few samples: {cs.size} commands, {ps.size} encoder samples')
    period = int(np.median(np.diff(ps)))
    if period <= 0:
        raise IdentificationError('encoder stamps do not increase')
    keep = (ps >= cs[0]) & (ps <= cs[-1] + period)
    ps, pv = ps[keep], pv[keep]
    if ps.size < 2:
        raise IdentificationError('too few samples: the command and encoder streams do not overlap in time')
    if np.any(np.abs(np.diff(ps) - period) > period // 100):
        grid = ps[0] + period * np.arange((ps[-1] - ps[0]) // period + 1, dtype=np.int64)
        pv = np.interp(grid.astype(float), ps.astype(float), pv)
        ps = grid
    u = cv[np.searchsorted(cs, ps, side='right') - 1]
    return (ps - ps[0]) * 1e-9, u, mm_from_m(pv)


def _g(v: float) -> float:
    return float(f'{v:.6g}')


def param_file_text(fit: StageFit, source: str = '') -> str:
    """The ROS 2 parameter file of an identified stage (see the module docstring and docs/hardware.md).

    Sections: ``stage_identification`` (every result, with the intervals and fit quality;
    no node of the graph reads it), ``force_controller`` (each law's nominal model of eq.
    (48) under its prefix: b_n, k_n, T; PI+DOB's observer the actuator delay too, which it
    must model (force_controller.pi_dob); AITSMFC's initial estimates and projection bounds
    as its schema defines them from the identified values) and ``membrane_sim`` (its stage
    and actuator delay). Load it after the node's own file: ``--params-file
    config/force_controller.yaml --params-file FILE.yaml``; later files win.
    """
    import yaml

    b, k, T = _g(fit.b), _g(fit.k), _g(fit.T)
    ci = {'b_n': fit.ci95['b'], 'k_n': fit.ci95['k'], 'T': fit.ci95['T']}
    doc = {
        'stage_identification': {'ros__parameters': {
            'm_n': 1.0, 'b_n': b, 'k_n': k, 'T': T, 'delay_samples': fit.delay_samples,
            'sample_time_s': _g(fit.sample_time_s), 'coulomb_v': _g(fit.coulomb_v), 'offset_v': _g(fit.offset_v),
            'ci95': {name: [_g(lo), _g(hi)] for name, (lo, hi) in ci.items()},
            'fit_percent': round(fit.fit_percent, 2), 'vaf_percent': round(fit.vaf_percent, 3),
            'residual_rms_mm': _g(fit.residual_rms_mm), 'n_samples': fit.n_samples,
            'condition': _g(fit.condition), 'source': source}},
        'force_controller': {'ros__parameters': {
            'pi': {'b_n': b, 'k_n': k, 'T': T, 'dob_delay_samples': fit.delay_samples},
            'mb_itsmfc': {'b_n': b, 'k_n': k, 'T': T},
            'mf_itsmfc': {'T': T},
            'aitsmfc': {'T': T, 'm_hat0': 1.0, 'b_hat0': b, 'k_hat0': k, 'b_hat_min': _g(0.5 * fit.b),
                        'b_hat_max': b, 'k_hat_max': _g(2.0 * fit.k)}}},
        'membrane_sim': {'ros__parameters': {
            'stage': {'mass': 1.0, 'damping': b, 'stiffness': k, 'gain': T},
            'actuator': {'delay_samples': fit.delay_samples}}},
    }
    head = [
        '# Stage identification, paper eq. (2)/(48): x\'\' + b_n x\' + k_n x = T u(t - delay), m_n = 1,',
        '# x in mm, u in V (python -m force_analysis.identify; method: docs/hardware.md, step 6).',
        f'# Source: {source}' if source else '# Source: (not recorded)',
        f'# b_n = {b:g} 1/s, k_n = {k:g} 1/s^2, T = {T:g} mm/s^2/V, delay {fit.delay_samples} samples;',
        f'# fit {fit.fit_percent:.1f} % (NRMSE), VAF {fit.vaf_percent:.2f} %; 95 % intervals: stage_identification.',
        '# Load after the node\'s own file (later files win):',
        '#   force_controller: --params-file config/force_controller.yaml --params-file THIS_FILE',
        '#   membrane_sim:     --params-file config/membrane_sim.yaml --params-file THIS_FILE',
    ]
    return '\n'.join(head) + '\n' + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def check_loadable(path: str | Path) -> None:
    """Read the written file back the way the nodes do and validate it with the laws' and the plant's schemas.

    Raises:
        ear_force_common.params.ParamError: a value the laws or the plant refuse (with its reason).
    """
    from ear_force_common.params import load_ros_params
    from force_controller.laws import LAWS, law_params_from_ros
    from membrane_sim.plant import PlantParams

    flat = load_ros_params(path, 'force_controller')
    for name, cls in LAWS.items():
        cls.schema.resolve(law_params_from_ros(flat, name))
    PlantParams.from_file(overrides=load_ros_params(path, 'membrane_sim'))


def summary_lines(fit: StageFit) -> list[str]:
    """A few lines for the terminal: the values with their 95 % intervals and the fit quality."""
    def row(label: str, name: str, unit: str) -> str:
        lo, hi = fit.ci95[name]
        return (f'  {label:<4} = {getattr(fit, name):10.5g} {unit:<10} 95 % CI [{lo:.5g}, {hi:.5g}] '
                f'(+-{100 * fit.relative_ci(name):.1f} %)')

    tried = ', '.join(f'{d}: {r * 1e3:.3g}' for d, r in sorted(fit.residual_by_delay.items()))
    return [
        f'eq. (2)/(48), m_n = 1, x in mm: {fit.n_samples} samples at {fit.sample_time_s * 1e3:.4g} ms',
        row('b_n', 'b', '1/s'), row('k_n', 'k', '1/s^2'), row('T', 'T', 'mm/s^2/V'),
        f'  delay = {fit.delay_samples} samples (prediction-error rms by delay [um]: {tried})',
        f'  friction {fit.coulomb_v * 1e3:.3g} mV Coulomb, offset {fit.offset_v * 1e3:.3g} mV (equivalent drive)',
        f'  fit {fit.fit_percent:.1f} % (NRMSE), VAF {fit.vaf_percent:.2f} %, residual rms '
        f'{fit.residual_rms_mm * 1e3:.3g} um, condition {fit.condition:.3g}',
    ]


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (0 written, 1 cannot identify, 2 unusable input)."""
    ap = argparse.ArgumentParser(prog='identify', description=__doc__.split('\n')[0])
    ap.add_argument('bag', nargs='?', help='the excitation run: a rosbag2 folder or .mcap file')
    ap.add_argument('--out', help='the ROS 2 parameter file to write (FILE.yaml)')
    ap.add_argument('--write-excitation', metavar='FILE',
                    help='write the excitation for the rig instead (force_controller excitation_file; no BAG)')
    ap.add_argument('--excitation', choices=('chirp', 'prbs'), default='chirp',
                    help='with --write-excitation: which (default chirp, the better one for b)')
    ap.add_argument('--topic', action='append', metavar='ROLE=/NAME',
                    help='read a stream under another topic: command=/NAME (JointState, position[0] in V), '
                         'position=/NAME (JointState, position[0] in m)')
    ap.add_argument('--max-delay', type=int, default=10, help='delays 0..N samples are tried (default 10)')
    ap.add_argument('--no-coulomb', action='store_true', help='no Coulomb friction term')
    ap.add_argument('--noise-order', type=int, default=0,
                    help='AR order of a noise model that whitens the output error (default 0: plain output error)')
    ap.add_argument('--force', action='store_true', help='overwrite --out if it exists')
    args = ap.parse_args(argv)
    if args.write_excitation:
        from force_controller.excitation import write_excitation

        exc = chirp_excitation() if args.excitation == 'chirp' else prbs_excitation()
        target = Path(args.write_excitation)
        if target.exists() and not args.force:
            print(f'identify: {target} exists already, not overwriting (--force to replace it)', file=sys.stderr)
            return 2
        write_excitation(target, exc.u_v, exc.description)
        print(f'wrote {target}: {exc.u_v.size} samples ({exc.u_v.size / 1000:.1f} s at 1 kHz), peak '
              f'{float(np.max(np.abs(exc.u_v))):.3f} V; play it with force_controller excitation_file:={target}')
        return 0
    if not args.bag or not args.out:
        print('identify: give BAG and --out FILE.yaml (or --write-excitation FILE)', file=sys.stderr)
        return 2
    from .bags import BagReadError, find_bags, parse_topic_remaps, read_run

    out = Path(args.out)
    try:
        remaps = parse_topic_remaps(args.topic)
        unused = sorted(set(remaps) - {'command', 'position'})
        if unused:
            raise ValueError(f'--topic {unused[0]}=...: identify reads only the command and position streams')
        if out.exists() and not args.force:
            raise ValueError(f'{out} exists already, not overwriting (--force to replace it)')
        if args.max_delay < 0 or args.noise_order < 0:
            raise ValueError('--max-delay and --noise-order must be >= 0')
        bags = find_bags(args.bag)
        if len(bags) != 1:
            raise ValueError(f'{args.bag}: {len(bags)} bags below it; name the one excitation run')
        run = read_run(bags[0], topics=remaps)
    except (ValueError, BagReadError) as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return 2
    names = run.topics                    # the roles' topics as read, remaps applied
    missing = [f'{role} ({names[role]})' for role in ('command', 'position') if len(getattr(run, role)) == 0]
    if missing:
        print(f'identify: {run.path}: no {" and no ".join(missing)} messages in the bag (--topic ROLE=/NAME '
              'reads other names)', file=sys.stderr)
        return 2
    try:
        t, u, x = align_record(run.command.stamps, run.command.values, run.position.stamps, run.position.values)
        fit = fit_stage(t, u, x, max_delay=args.max_delay, coulomb=not args.no_coulomb,
                        noise_order=args.noise_order)
    except IdentificationError as exc:
        print(f'identify: {run.path}: {exc}', file=sys.stderr)
        return 1
    from ear_force_common.params import ParamError

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(param_file_text(fit, source=str(run.path)))
    try:
        check_loadable(out)
    except ParamError as exc:
        out.unlink()
        print(f'identify: {run.path}: the identified stage is refused by the laws or the sim ({exc})',
              file=sys.stderr)
        return 1
    print(f'identify: {run.path}')
    print('\n'.join(summary_lines(fit)))
    print(f'wrote {out} (ROS 2 parameter file for force_controller and membrane_sim)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
