"""The paper's force-error statistics and its between-law significance test.

Section V and Table II report, for the force error e_f = f_d - f_e (9):

* ``e_rms``: root mean square, sqrt(mean(e^2));
* ``e_max``: maximal absolute error, max |e|;
* ``e_std``: standard deviation of e (Table II; sample std, ddof = 1);
* ``e_sem``: standard error of the mean, e_std / sqrt(n) (Fig. 9);
* the mean absolute error, mean |e| (Fig. 9's "mean error"; the paper plots
  mean and SEM per law and frequency).

Windows (stated with every number): the S-curve is judged in its steady state,
after the transition ends (t > b = 1.6 s, "for the steady-state force tracking
performance after 1.6 s"); the sines over the whole run.

Significance (Fig. 9 marks p <= 0.05 and p <= 0.0001 between AITSMFC and each
other law but does not name the test): Welch's two-sample t-test on the
per-sample absolute errors |e| of the two laws (scipy.stats.ttest_ind with
equal_var=False), which is what a mean +- SEM bar chart compares. Samples at
1 kHz are strongly autocorrelated, so these p-values overstate the evidence;
:func:`compare_runs` also tests per-run e_rms across seeds (Welch again), which
treats a run, not a sample, as the unit of replication.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class ErrorStats:
    """Error statistics of one run over one window, in newtons."""

    e_rms: float
    e_max: float
    e_std: float
    e_sem: float
    e_mean_abs: float
    e_mean: float
    n: int
    t_start_s: float
    t_end_s: float

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (for JSON/CSV)."""
        return asdict(self)


def error_stats(t_s: np.ndarray, error_n: np.ndarray,
                window: tuple[float, float] | None = None) -> ErrorStats:
    """The paper's statistics of ``error_n`` over ``window`` = (t_start, t_end] [s].

    Args:
        t_s: sample times [s], shape (n,).
        error_n: e_f = f_d - f_e [N], shape (n,).
        window: (start, end); samples with start < t <= end count (start = -inf
            and end = +inf by default). ``None`` is the whole run.

    Raises:
        ValueError: shapes differ, the window holds fewer than 2 samples, or the
            error is not finite (an unstable run must be reported, not averaged).
    """
    t_s = np.asarray(t_s, dtype=float)
    e = np.asarray(error_n, dtype=float)
    if t_s.shape != e.shape or e.ndim != 1:
        raise ValueError(f'time {t_s.shape} and error {e.shape} must be 1-D arrays of one length')
    lo, hi = (-math.inf, math.inf) if window is None else window
    sel = (t_s > lo) & (t_s <= hi)
    ew = e[sel]
    if ew.size < 2:
        raise ValueError(f'window ({lo}, {hi}] s holds {ew.size} samples; need at least 2')
    if not np.all(np.isfinite(ew)):
        raise ValueError('error signal is not finite (NaN/inf) in the window')
    e_std = float(np.std(ew, ddof=1))
    return ErrorStats(
        e_rms=float(np.sqrt(np.mean(ew * ew))),
        e_max=float(np.max(np.abs(ew))),
        e_std=e_std,
        e_sem=e_std / math.sqrt(ew.size),
        e_mean_abs=float(np.mean(np.abs(ew))),
        e_mean=float(np.mean(ew)),
        n=int(ew.size),
        t_start_s=float(t_s[sel][0]),
        t_end_s=float(t_s[sel][-1]),
    )


@dataclass(frozen=True)
class Comparison:
    """A two-sided test between law A and law B; ``stars`` as in Fig. 9."""

    mean_a: float
    mean_b: float
    statistic: float
    p_value: float
    test: str

    @property
    def stars(self) -> str:
        """'****' p <= 1e-4, '***' <= 1e-3, '**' <= 1e-2, '*' <= 0.05, 'ns' otherwise."""
        return significance_stars(self.p_value)


def significance_stars(p: float) -> str:
    """GraphPad-style marks, as Fig. 9 uses them."""
    if not p <= 0.05:
        return 'ns'
    for limit, mark in ((1e-4, '****'), (1e-3, '***'), (1e-2, '**')):
        if p <= limit:
            return mark
    return '*'


def compare_abs_errors(error_a: np.ndarray, error_b: np.ndarray) -> Comparison:
    """Welch's t-test on per-sample |e| of two runs (or pooled runs): Fig. 9's comparison."""
    a = np.abs(np.asarray(error_a, dtype=float))
    b = np.abs(np.asarray(error_b, dtype=float))
    res = stats.ttest_ind(a, b, equal_var=False)
    return Comparison(float(a.mean()), float(b.mean()), float(res.statistic), float(res.pvalue),
                      'Welch t-test on per-sample abs(e_f)')


def compare_runs(values_a: Sequence[float], values_b: Sequence[float]) -> Comparison:
    """Welch's t-test on a per-run statistic (e.g. e_rms per seed), runs as the unit."""
    a = np.asarray(values_a, dtype=float)
    b = np.asarray(values_b, dtype=float)
    if a.size < 2 or b.size < 2:
        raise ValueError(f'need at least 2 runs per side, got {a.size} and {b.size}')
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        p = 1.0 if a[0] == b[0] else 0.0
        return Comparison(float(a.mean()), float(b.mean()), math.inf, p, 'Welch t-test across runs')
    res = stats.ttest_ind(a, b, equal_var=False)
    return Comparison(float(a.mean()), float(b.mean()), float(res.statistic), float(res.pvalue),
                      'Welch t-test across runs')


@dataclass(frozen=True)
class PairedComparison:
    """Law A against law B run by run, paired by seed (the same plant draw and noise for both): the unit is the run.

    Attributes:
        n: pairs. mean_diff: mean of a - b; ci95: its 95 % confidence interval (t distribution).
        d_z: the effect size, mean difference over the sd of the differences (Cohen's d_z).
        p_t: two-sided paired t-test. p_wilcoxon: two-sided Wilcoxon signed-rank test (exact for small n;
            1.0 when every difference is zero).
    """

    n: int
    mean_diff: float
    ci95: tuple[float, float]
    d_z: float
    p_t: float
    p_wilcoxon: float


def compare_paired(values_a: Sequence[float], values_b: Sequence[float]) -> PairedComparison:
    """Paired comparison of a per-run statistic (e.g. e_rms per seed) of two laws on the same seeds."""
    a = np.asarray(values_a, dtype=float)
    b = np.asarray(values_b, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise ValueError(f'need two equally long lists of at least 2 paired runs, got {a.shape} and {b.shape}')
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError('a run statistic is not finite (an unstable run must be reported, not tested)')
    d = a - b
    n = int(d.size)
    mean = float(d.mean())
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        p = 1.0 if mean == 0.0 else 0.0
        return PairedComparison(n, mean, (mean, mean), math.copysign(math.inf, mean) if mean else 0.0, p, p)
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    p_t = float(stats.ttest_rel(a, b).pvalue)
    p_w = float(stats.wilcoxon(a, b).pvalue) if np.any(d != 0) else 1.0
    return PairedComparison(n, mean, (mean - half, mean + half), mean / sd, p_t, p_w)
