"""Robustness maps from a sweep's table: per law and profile, e_rms over two swept dimensions, unstable cells marked.

Usage::

    python -m force_analysis.maps out/sweeps/stiffness_damping            # the two dimensions of the sweep
    python -m force_analysis.maps out/sweeps/NAME --x membrane.stiffness --y stage.damping

Reads ``results.parquet`` (``force_analysis.sweep``) and writes, next to it, ``map_<profile>.png``
(one panel per law: the mean e_rms over the seeds in mN, on a log colour scale; a cell where any
seed is unstable is marked ×, a cell within the paper's claim in every seed with a dot) and
``maps.md``: per law and profile the share of the grid's cells where every seed stays stable and
the share where every seed meets the paper's claim (e_rms <= 2.5 %, e_max <= 9 % of the
amplitude). The unit of these shares is the grid cell, each judged over all its seeds.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .sweep import METRICS

FIXED_COLUMNS = ('run', 'task', 'law', 'profile', 'seed', *METRICS)


def dimensions(cols: Mapping[str, Sequence[Any]]) -> list[str]:
    """The swept columns of a results table (every column that is neither bookkeeping nor a metric)."""
    return [c for c in cols if c not in FIXED_COLUMNS]


def grid(cols: Mapping[str, Sequence[Any]], law: str, profile: str, x: str, y: str) -> dict[str, Any]:
    """The cells of one law and profile over (x, y): mean e_rms [N], all-stable and all-claim flags, shares."""
    idx = [i for i in range(len(cols['run'])) if cols['law'][i] == law and cols['profile'][i] == profile]
    xs = sorted({float(cols[x][i]) for i in idx})
    ys = sorted({float(cols[y][i]) for i in idx})
    shape = (len(ys), len(xs))
    rms = np.full(shape, math.nan)
    stable = np.ones(shape, dtype=bool)
    claim = np.ones(shape, dtype=bool)
    sums = np.zeros(shape)
    counts = np.zeros(shape, dtype=int)
    for i in idx:
        r, c = ys.index(float(cols[y][i])), xs.index(float(cols[x][i]))
        stable[r, c] &= bool(cols['stable'][i])
        claim[r, c] &= bool(cols['claim'][i])
        if bool(cols['stable'][i]):
            sums[r, c] += float(cols['e_rms_n'][i])
            counts[r, c] += 1
    ok = stable & (counts > 0)
    rms[ok] = sums[ok] / counts[ok]
    cells = rms.size
    return {'x': xs, 'y': ys, 'e_rms_n': rms, 'stable': stable, 'claim': claim & stable,
            'stable_share': float(stable.sum() / cells), 'claim_share': float((claim & stable).sum() / cells)}


def plot_profile(cols: Mapping[str, Sequence[Any]], profile: str, x: str, y: str, out: Path) -> dict[str, Any]:
    """One figure for ``profile`` (a panel per law); returns each law's grid."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    laws = sorted({str(v) for v in cols['law']}, key=list(dict.fromkeys(cols['law'])).index)
    grids = {law: grid(cols, law, profile, x, y) for law in laws}
    finite = np.concatenate([g['e_rms_n'][np.isfinite(g['e_rms_n'])].ravel() for g in grids.values()])
    lo, hi = (float(finite.min()) * 1e3, float(finite.max()) * 1e3) if finite.size else (1e-3, 1.0)
    norm = LogNorm(vmin=lo, vmax=max(hi, lo * 1.01))
    fig, axes = plt.subplots(1, len(laws), figsize=(3.6 * len(laws) + 1.2, 3.6), squeeze=False)
    image = None
    for col, (ax, law) in enumerate(zip(axes[0], laws, strict=True)):
        g = grids[law]
        image = ax.imshow(g['e_rms_n'] * 1e3, origin='lower', norm=norm, cmap='viridis', aspect='auto')
        for r in range(len(g['y'])):
            for c in range(len(g['x'])):
                if not g['stable'][r, c]:
                    ax.text(c, r, '×', ha='center', va='center', color='red', fontsize=12)
                elif g['claim'][r, c]:
                    ax.plot(c, r, 'o', color='white', markersize=3)
        ax.set_xticks(range(len(g['x'])), [f'{v:.3g}' for v in g['x']], rotation=45, fontsize=7)
        ax.set_yticks(range(len(g['y'])), [f'{v:.3g}' for v in g['y']] if col == 0 else [], fontsize=7)
        ax.set_xlabel(x)
        ax.set_title(f'{law}\nstable {100 * g["stable_share"]:.0f} %, claim {100 * g["claim_share"]:.0f} %',
                     fontsize=9)
    axes[0][0].set_ylabel(y)
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label='e_rms [mN], mean over seeds')
    fig.suptitle(f'{profile}: × unstable in a seed, • within the paper\'s claim in every seed', fontsize=10, y=1.08)
    fig.savefig(out, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return grids


@dataclass(frozen=True)
class Maps:
    """What :func:`make_maps` wrote: maps.md, its axes, and per profile the figure and each law's shares."""

    path: Path
    x: str
    y: str
    figures: dict[str, Path]
    shares: dict[str, dict[str, tuple[float, float]]]
    """profile -> law -> (stable share, within-claim share) of the grid's cells."""


def make_maps(sweep_dir: Path, x: str | None = None, y: str | None = None) -> Maps:
    """Write the maps and maps.md for the sweep in ``sweep_dir``; returns what was written."""
    import pyarrow.parquet as pq

    cols = pq.read_table(sweep_dir / 'results.parquet').to_pydict()
    dims = dimensions(cols)
    plant_dims = [d for d in dims if not any(d.startswith(law + '.') for law in set(cols['law']))]
    if x is None or y is None:
        rest = [d for d in plant_dims if d not in (x, y)]
        if len(rest) < (x is None) + (y is None):
            raise ValueError(f'{sweep_dir}: a map needs two swept dimensions; this sweep has {dims}')
        x = x if x is not None else rest.pop(0)
        y = y if y is not None else rest.pop(0)
    for d in (x, y):
        if d not in dims:
            raise ValueError(f'{sweep_dir}: no swept dimension {d!r}; it has {dims}')
    lines = [f'# Robustness maps: {sweep_dir.name}', '',
             f'{y} against {x}; shares of the grid\'s cells (each judged over all its seeds).', '',
             '| profile | law | stable | within the paper\'s claim | figure |', '|---|---|---|---|---|']
    figures: dict[str, Path] = {}
    shares: dict[str, dict[str, tuple[float, float]]] = {}
    for profile in map(str, dict.fromkeys(cols['profile'])):
        png = figures[profile] = sweep_dir / f'map_{profile}.png'
        grids = plot_profile(cols, profile, x, y, png)
        shares[profile] = {law: (g['stable_share'], g['claim_share']) for law, g in grids.items()}
        for law, g in grids.items():
            lines.append(f'| {profile} | {law} | {100 * g["stable_share"]:.0f} % | {100 * g["claim_share"]:.0f} % | '
                         f'[{png.name}]({png.name}) |')
    path = sweep_dir / 'maps.md'
    path.write_text('\n'.join(lines) + '\n')
    return Maps(path, x, y, figures, shares)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(prog='maps', description=__doc__.split('\n')[0])
    ap.add_argument('sweep_dir', help='a sweep folder (out/sweeps/<name>, with results.parquet)')
    ap.add_argument('--x', help='the dimension across (default: the first plant dimension)')
    ap.add_argument('--y', help='the dimension up (default: the second plant dimension)')
    args = ap.parse_args(argv)
    path = Path(args.sweep_dir)
    if not (path / 'results.parquet').is_file():
        print(f'maps: {path / "results.parquet"} not found (run python -m force_analysis.sweep first)',
              file=sys.stderr)
        return 2
    try:
        out = make_maps(path, args.x, args.y).path
    except ValueError as exc:
        print(f'maps: {exc}', file=sys.stderr)
        return 2
    print(out.read_text(), end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
