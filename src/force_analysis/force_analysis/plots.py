"""The figures a reader of the paper expects, drawn from our runs (PNG, matplotlib).

fig4 S-curve force and error; fig5 AITSMFC's s, lambda_hat, m_hat, b_hat,
k_hat; fig6-8 the sines; fig9 mean |e| with SEM per law and frequency with
significance marks; fig10 control effort at 1 Hz; fig11 AITSMFC positions.
Each time series is the first seed's run; fig9 pools all seeds.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from force_controller.laws import LAW_LABELS, LAW_NAMES  # noqa: E402

from .cases import CASE_BY_KEY  # noqa: E402
from .metrics import compare_abs_errors  # noqa: E402

COLORS = {'pi': '#1f77b4', 'mb_itsmfc': '#ff7f0e', 'mf_itsmfc': '#2ca02c', 'aitsmfc': '#d62728', 'cs_itsmfc': '#9467bd'}
SINES = ('sine_0.2hz', 'sine_0.5hz', 'sine_1hz')


def _force_figure(cells: Mapping[tuple[str, str], Any], case: str, title: str, path: Path) -> Path:
    fig, (ax_f, ax_e) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True,
                                     gridspec_kw={'height_ratios': [3, 2]})
    laws = [law for law in LAW_NAMES if (law, case) in cells]
    ref = cells[(laws[0], case)].first
    ax_f.plot(ref.t_s, ref.desired_force_n, 'k--', lw=1.5, label='Ref')
    for law in laws:
        r = cells[(law, case)].first
        ax_f.plot(r.t_s, r.measured_force_n, lw=0.8, color=COLORS[law], label=LAW_LABELS[law])
        ax_e.plot(r.t_s, r.error_n * 1e3, lw=0.6, color=COLORS[law], label=LAW_LABELS[law])
    lo, hi = CASE_BY_KEY[case].window_s
    if lo > 0:
        ax_e.axvspan(lo, min(hi, ref.t_s[-1]), color='0.92', zorder=0, label='statistics window')
    ax_f.set_ylabel('force [N]')
    ax_e.set_ylabel('error e_f [mN]')
    ax_e.set_xlabel('time [s]')
    ax_f.set_title(title)
    ax_f.legend(loc='lower right', fontsize=8)
    ax_e.legend(loc='upper right', fontsize=7, ncol=2)
    for ax in (ax_f, ax_e):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _adaptation_figure(cells: Mapping[tuple[str, str], Any], path: Path) -> Path:
    r = cells[('aitsmfc', 'scurve')].first
    keys = [(k, label) for k, label in (('s', 's [N]'), ('lambda_hat', 'λ̂ [N]'), ('m_hat', 'm̂'),
                                          ('b_hat', 'b̂ [1/s]'), ('k_hat', 'k̂ [1/s²]')) if k in r.state]
    fig, axes = plt.subplots(len(keys), 1, figsize=(8, 9), sharex=True)
    for ax, (k, label) in zip(axes, keys, strict=True):
        ax.plot(r.t_s, r.state[k], color=COLORS['aitsmfc'], lw=0.9)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title('Fig. 5: AITSMFC sliding variable and adaptive estimates, S-curve')
    axes[-1].set_xlabel('time [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _stats_figure(cells: Mapping[tuple[str, str], Any], path: Path) -> Path:
    sines = [c for c in SINES if any((law, c) in cells for law in LAW_NAMES)]
    fig, axes = plt.subplots(1, len(sines), figsize=(4 * len(sines), 4.2), squeeze=False)
    for ax, case, tag in zip(axes[0], sines, '(a) (b) (c)'.split(), strict=False):
        laws = [law for law in LAW_NAMES if (law, case) in cells]
        means, sems = [], []
        for law in laws:
            a = cells[(law, case)].abs_errors
            means.append(a.mean() * 1e3)
            sems.append(a.std(ddof=1) / np.sqrt(a.size) * 1e3)
        x = np.arange(len(laws))
        ax.bar(x, means, yerr=sems, color=[COLORS[law] for law in laws], capsize=4)
        top = max(means) * 1.08
        if ('aitsmfc', case) in cells:
            ait = cells[('aitsmfc', case)].abs_errors
            for i, law in enumerate(laws):
                if law != 'aitsmfc':
                    stars = compare_abs_errors(ait, cells[(law, case)].abs_errors).stars
                    ax.text(i, means[i] + sems[i] + top * 0.02, stars, ha='center', fontsize=9)
        ax.set_xticks(x, [LAW_LABELS[law].split(' ')[0] for law in laws], fontsize=8)
        ax.set_title(f'{tag} {CASE_BY_KEY[case].label}', fontsize=10)
        ax.set_ylabel('mean |e_f| ± SEM [mN]')
        ax.set_ylim(0, top * 1.15)
        ax.grid(axis='y', alpha=0.3)
    fig.suptitle('Fig. 9: error statistics (marks: Welch t-test of AITSMFC against each law)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _effort_figure(cells: Mapping[tuple[str, str], Any], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4))
    for law in (law for law in LAW_NAMES if (law, 'sine_1hz') in cells):
        r = cells[(law, 'sine_1hz')].first
        ax.plot(r.t_s, r.command_v, lw=0.6, color=COLORS[law], label=LAW_LABELS[law])
    ax.set_xlabel('time [s]')
    ax.set_ylabel('command u [V]')
    ax.set_title('Fig. 10: control effort, 1 Hz sine')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _position_figure(cells: Mapping[tuple[str, str], Any], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4))
    for case, color in zip(SINES, ('#9467bd', '#8c564b', '#e377c2'), strict=True):
        if ('aitsmfc', case) not in cells:
            continue
        r = cells[('aitsmfc', case)].first
        ax.plot(r.t_s, r.position_m * 1e3, lw=0.9, color=color, label=CASE_BY_KEY[case].label)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('stage position [mm]')
    ax.set_title('Fig. 11: AITSMFC stage positions on the membrane')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw_all(cells: Mapping[tuple[str, str], Any], out: Path) -> list[Path]:
    """Draw every figure the cells present allow into ``out``; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)

    def has(case: str, law: str | None = None) -> bool:
        return (law, case) in cells if law else any((lw, case) in cells for lw in LAW_NAMES)

    paths = []
    if has('scurve'):
        paths.append(_force_figure(cells, 'scurve', 'Fig. 4: force tracking of the S-curve', out / 'fig4_scurve.png'))
    if has('scurve', 'aitsmfc') and cells[('aitsmfc', 'scurve')].first.state:
        paths.append(_adaptation_figure(cells, out / 'fig5_aitsmfc_adaptation.png'))
    for num, case in zip((6, 7, 8), SINES, strict=True):
        if has(case):
            paths.append(_force_figure(cells, case, f'Fig. {num}: force tracking, {CASE_BY_KEY[case].label}',
                                       out / f'fig{num}_{case}.png'))
    if any(has(c) for c in SINES):
        paths.append(_stats_figure(cells, out / 'fig9_error_stats.png'))
    if has('sine_1hz'):
        paths.append(_effort_figure(cells, out / 'fig10_control_effort.png'))
    if any(has(c, 'aitsmfc') for c in SINES):
        paths.append(_position_figure(cells, out / 'fig11_positions.png'))
    return paths
