"""Sensitivity of the four laws to the simulated plant: the study behind docs/sim-calibration.md.

Usage::

    python -m force_analysis.sensitivity [--seeds 2] [--out out/sensitivity.md]

Each row changes one group of plant parameters from ``config/membrane_sim.yaml``
and runs every law on the S-curve (steady state after 1.6 s) and on the 1 Hz
sine (whole run, 5 s), reporting e_rms in mN averaged over the seeds. A run
whose force error in the window exceeds half the 0.2 N amplitude, or becomes
non-finite, is reported as "lost": the Table I gains do not hold on that plant
(it diverged, or it cannot follow the profile at all).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from force_controller.laws import LAW_LABELS, LAW_NAMES
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import RaisedCosineSine, SCurve

from .runner import WORKERS, run_one

UNSTABLE_N = 0.1


@dataclass(frozen=True)
class Variation:
    """One row: a label, the physical question, and the plant fields it changes."""

    group: str
    label: str
    changes: dict[str, Any]


def _hc(n: float, base: PlantParams) -> dict[str, Any]:
    """Hunt-Crossley exponent n with K rescaled so 0.2 N still needs the same penetration."""
    depth = (0.2 / base.membrane_stiffness) ** (1 / base.membrane_exponent)
    k = 0.2 / depth ** n
    return {'membrane_exponent': n, 'membrane_stiffness': k, 'membrane_damping': base.membrane_damping * k /
            base.membrane_stiffness}


def variations(base: PlantParams) -> list[Variation]:
    """The study's rows, baseline first."""
    v = [Variation('baseline', 'config/membrane_sim.yaml', {})]
    v += [Variation('force coupling c_e', f'c_e = {c:g} mm/s²/N', {'stage_force_coupling': c})
          for c in (0.0, 300.0, 1000.0, 5000.0)]
    v += [Variation('membrane stiffness', f'K × {f:g}', {'membrane_stiffness': base.membrane_stiffness * f,
                                                         'membrane_damping': base.membrane_damping * f})
          for f in (0.5, 2.0)]
    v += [Variation('membrane exponent', f'n = {n:g} (K rescaled: 0.2 N at the same depth)', _hc(n, base))
          for n in (1.5, 3.0)]
    v += [Variation('membrane damping', f'L = {d:g} N s/mm^n', {'membrane_damping': d}) for d in (0.0, 0.05)]
    v += [Variation('friction', f'Coulomb {c:g} V, static {s:g} V',
                    {'friction_coulomb_v': c, 'friction_static_v': s})
          for c, s in ((0.0, 0.0), (0.01, 0.02), (0.03, 0.06))]
    v += [Variation('sensor noise', f'{n * 1e3:g} mN rms', {'sensor_noise_rms_n': n}) for n in (0.0, 1e-3)]
    v += [Variation('mismatch: damping', f'b = {b:g} (identified 248.4)', {'stage_damping': b})
          for b in (248.4, 300.0, 330.0, 350.0, 420.0, 450.0, 500.0)]
    v += [Variation('mismatch: all', "m, b, k = the paper's adapted 0.7, 218, 278",
                    {'stage_mass': 0.7, 'stage_damping': 218.0, 'stage_stiffness': 278.0})]
    v += [Variation('mismatch: stiffness', f'k = {k:g} (identified 202)', {'stage_stiffness': k})
          for k in (101.0, 404.0)]
    v += [Variation('mismatch: gain', f'T = {t:g} (identified 4940)', {'stage_gain': t})
          for t in (3952.0, 5928.0)]
    v += [Variation('disturbance', f'{a * 1e3:g} mV', {'disturbance_amplitude_v': a}) for a in (0.0, 0.01)]
    v += [Variation('actuator delay', f'{d} samples', {'actuator_delay_samples': d}) for d in (0, 2)]
    return v


def _run_row(index: int, seeds: int, plant_path: str | None) -> tuple[int, dict[str, tuple[float, float]]]:
    base = PlantParams.from_file(plant_path)
    row = variations(base)[index]
    plant = base.replace(**row.changes)
    profiles = {'scurve': (SCurve(duration_s=5.0), (1.6, 5.0)),
                'sine_1hz': (RaisedCosineSine(frequency_hz=1.0, duration_s=5.0), (-1.0, 5.0))}
    out: dict[str, tuple[float, float]] = {}
    for law in LAW_NAMES:
        for key, (profile, (lo, hi)) in profiles.items():
            rms = []
            for seed in range(seeds):
                r = run_one(law, profile, plant, seed=seed)
                sel = (r.t_s > lo) & (r.t_s <= hi)
                e = r.error_n
                if not np.all(np.isfinite(e)) or np.max(np.abs(e[sel])) > UNSTABLE_N:
                    rms.append(math.inf)
                else:
                    rms.append(float(np.sqrt(np.mean(e[sel] ** 2))))
            out[f'{law}/{key}'] = (float(np.mean(rms)), float(np.max(rms)))
    return index, out


def _cell(value: float) -> str:
    return 'lost' if not math.isfinite(value) else f'{value * 1e3:.2f}'


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog='sensitivity', description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=2)
    ap.add_argument('--plant', default=None)
    ap.add_argument('--out', default='out/sensitivity.md')
    ap.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args(argv)
    from tqdm import tqdm

    base = PlantParams.from_file(args.plant)
    rows = variations(base)
    results: dict[int, dict[str, tuple[float, float]]] = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=WORKERS) as pool, \
            tqdm(total=len(rows), desc='plant variations', unit='row', file=sys.stderr) as bar:
        for index, res in pool.map(_run_row, range(len(rows)), [args.seeds] * len(rows),
                                   [args.plant] * len(rows)):
            results[index] = res
            bar.update()
    head = ' | '.join(f'{LAW_LABELS[law].split(" ")[0]} S / 1 Hz' for law in LAW_NAMES)
    lines = [f'e_rms [mN], mean of {args.seeds} seeds; S = S-curve steady state (1.6-5 s), '
             f'1 Hz = 1 Hz sine (0-5 s); "lost" = max |e| > {UNSTABLE_N * 1e3:g} mN in the window '
             'or non-finite. '
             f'{time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores.', '',
             f'| group | variation | {head} |', '|---|---|' + '---|' * len(LAW_NAMES)]
    for i, row in enumerate(rows):
        res = results[i]
        cells = ' | '.join(f'{_cell(res[f"{law}/scurve"][0])} / {_cell(res[f"{law}/sine_1hz"][0])}'
                           for law in LAW_NAMES)
        lines.append(f'| {row.group} | {row.label} | {cells} |')
    text = '\n'.join(lines) + '\n'
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
