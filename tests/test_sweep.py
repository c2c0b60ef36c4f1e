"""Sweeps on Dask (issue 10): the design, the checks of a sweep file, one batch member = the run alone, the same
numbers on 1 and on 2 workers, and a stopped sweep resumed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ear_force_common.params import ParamError
from force_analysis import sweep as sw

TINY = Path(__file__).parent / 'data' / 'sweep_tiny.yaml'


def test_the_grid_numbers_every_run_once_and_gains_vary_only_their_law() -> None:
    s = sw.load_sweep(TINY)
    assert len(s.points('mb_itsmfc')) == 4 and len(s.points('aitsmfc')) == 8
    ts = sw.tasks(s)
    runs = [r for t in ts for r in t.runs]
    assert runs == list(range((4 + 8) * 2))                         # (points x seeds) per law, numbered in order
    assert all(len(t.runs) <= 5 for t in ts) and {t.law for t in ts} == {'mb_itsmfc', 'aitsmfc'}
    assert all('aitsmfc.sigma2' not in p for t in ts if t.law == 'mb_itsmfc' for p in t.points)
    from membrane_sim.plant import PlantParams

    k = PlantParams.from_file().as_flat()['membrane.stiffness']
    assert s.plant[0].values == (0.5 * k, 2.0 * k)                 # scale: factors of config/membrane_sim.yaml


def test_a_random_design_is_the_files_seed_and_nothing_else(tmp_path: Path) -> None:
    f = tmp_path / 'r.yaml'
    f.write_text('name: r\ndesign: random\nsamples: 16\nseed: 3\nlaws: [aitsmfc]\nseeds: [0]\n'
                 'plant:\n  friction.coulomb_v: {range: [0.0005, 0.008], log: true}\n'
                 '  stage.force_coupling: {range: [0.0, 1000.0]}\n')
    a, b = sw.load_sweep(f).points('aitsmfc'), sw.load_sweep(f).points('aitsmfc')
    assert a == b and len(a) == 16
    assert all(0.0005 <= p['friction.coulomb_v'] <= 0.008 and 0 <= p['stage.force_coupling'] <= 1000 for p in a)


@pytest.mark.parametrize('body, match', [
    ('plant:\n  membrane.stifness: [1.0]\n', "unknown plant parameter 'membrane.stifness' .*membrane.stiffness"),
    ('plant:\n  membrane.stiffness: [-1.0]\n', 'not valid'),
    ('plant:\n  stage.damping: {range: [5, 1]}\n', 'must rise'),
    ('laws: [pid]\n', "unknown law 'pid'"),
    ('gains:\n  aitsmfc.sigma9: [1.0]\n', 'aitsmfc has no parameter'),
    ('gains:\n  pi.kp: [1.0]\n', 'a law of this sweep'),
    ('seeds: one\n', 'seeds'),
    ('desing: grid\n', "unknown key"),
    ('plant:\n  stage.damping: [.nan]\n', 'not a finite number'),
    ('batch_size: 0\n', 'batch_size'),
])
def test_a_bad_sweep_file_is_one_line_naming_what(tmp_path: Path, body: str, match: str) -> None:
    f = tmp_path / 'bad.yaml'
    f.write_text('name: bad\nlaws: [aitsmfc]\n' + body if not body.startswith('laws') else 'name: bad\n' + body)
    with pytest.raises(ParamError, match=match) as err:
        sw.load_sweep(f)
    assert '\n' not in str(err.value) and str(f) in str(err.value)


def test_a_batch_member_is_bit_for_bit_the_run_alone() -> None:
    """The plant and gain values go in as arrays; member i equals run_one with its scalar values."""
    from force_analysis.metrics import error_stats
    from force_analysis.runner import run_one
    from force_analysis.traces import stats_window
    from membrane_sim.plant import PlantParams
    from trajectory_server.profiles import make_profile

    s = sw.load_sweep(TINY)
    task = next(t for t in sw.tasks(s) if t.law == 'aitsmfc')
    cols = sw.run_task(task)
    base = PlantParams.from_file()
    lo, hi, _ = stats_window(task.profile_params)
    for i in (0, len(task.runs) - 1):
        point = task.points[i]
        one = run_one('aitsmfc', make_profile(dict(task.profile_params)), sw.plant_of(base, point),
                      seed=task.seeds[i], law_params={'sigma2': point['aitsmfc.sigma2']})
        st = error_stats(one.t_s, one.error_n, (lo, hi))
        assert (cols['e_rms_n'][i], cols['e_max_n'][i], cols['e_std_n'][i]) == (st.e_rms, st.e_max, st.e_std)


@pytest.mark.timeout(600)
def test_one_and_two_workers_give_the_same_table_and_a_stopped_sweep_resumes(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    s = sw.load_sweep(TINY)
    seen: list[tuple[int, int]] = []
    m1 = sw.run_sweep(s, tmp_path / 'w1', workers=1, progress=lambda d, t: seen.append((d, t)))
    m2 = sw.run_sweep(s, tmp_path / 'w2', workers=2)
    t1, t2 = pq.read_table(tmp_path / 'w1' / 'results.parquet'), pq.read_table(tmp_path / 'w2' / 'results.parquet')
    assert t1.num_rows == 24 and t1.equals(t2)
    assert seen[0] == (0, 24) and seen[-1] == (24, 24)
    assert m1['status'] == m2['status'] == 'complete' and m1['sweep_hash'] == m2['sweep_hash']
    assert set(m1['versions']) >= {'numpy', 'dask', 'distributed', 'pyarrow'}
    cols = t1.to_pydict()
    assert all(np.isfinite(cols['e_rms_n'])) and sum(cols['stable']) > 0
    # Stopped after some tasks: delete two parts; the sweep runs only those again, the table is the same.
    parts = sorted((tmp_path / 'w1' / 'parts').glob('*.parquet'))
    for p in parts[:2]:
        p.unlink()
    m3 = sw.run_sweep(s, tmp_path / 'w1', workers=1)
    assert m3['ran_tasks'] == 2 and m3['resumed_tasks'] == len(parts) - 2
    assert pq.read_table(tmp_path / 'w1' / 'results.parquet').equals(t1)
    # Another sweep into the same folder is refused, not mixed.
    other = tmp_path / 'other.yaml'
    other.write_text(TINY.read_text().replace('seeds: [0, 1]', 'seeds: [0, 2]'))
    with pytest.raises(ParamError, match='holds another sweep'):
        sw.run_sweep(sw.load_sweep(other), tmp_path / 'w1', workers=1)
    manifest = json.loads((tmp_path / 'w1' / 'manifest.json').read_text())
    assert manifest['sweep_text'] == TINY.read_text()
    shutil.rmtree(tmp_path / 'w2')


def test_the_maps_judge_each_cell_over_all_its_seeds(tmp_path: Path) -> None:
    """A synthetic table (2 x 2 grid, 2 seeds): a cell with one unstable seed is unstable; shares per cell."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from force_analysis.maps import grid, main

    rows = []
    for law in ('aitsmfc', 'pi'):
        for k in (1.0, 2.0):
            for b in (300.0, 400.0):
                for seed in (0, 1):
                    bad = law == 'pi' and k == 2.0 and b == 400.0 and seed == 1
                    rms = 0.004 if (law == 'aitsmfc' and k == 1.0) else 0.002
                    rows.append({'run': len(rows), 'task': 't', 'law': law, 'profile': 'scurve', 'seed': seed,
                                 'membrane.stiffness': k, 'stage.damping': b,
                                 'e_rms_n': float('nan') if bad else rms + 0.001 * seed, 'e_max_n': 0.01,
                                 'e_std_n': 0.001, 'stable': not bad, 'claim': not bad and rms < 0.003})
    cols = {key: [r[key] for r in rows] for key in rows[0]}
    pq.write_table(pa.table(cols), tmp_path / 'results.parquet')
    g = grid(cols, 'pi', 'scurve', 'membrane.stiffness', 'stage.damping')
    assert g['stable'].tolist() == [[True, True], [True, False]] and g['stable_share'] == 0.75
    assert g['claim_share'] == 0.75 and np.isnan(g['e_rms_n'][1, 1])
    assert g['e_rms_n'][0, 0] == pytest.approx(0.0025)                 # the mean over the seeds
    a = grid(cols, 'aitsmfc', 'scurve', 'membrane.stiffness', 'stage.damping')
    assert a['stable_share'] == 1.0 and a['claim_share'] == 0.5
    assert main([str(tmp_path)]) == 0
    text = (tmp_path / 'maps.md').read_text()
    assert '| scurve | pi | 75 % | 75 % |' in text and '| scurve | aitsmfc | 100 % | 50 % |' in text
    assert (tmp_path / 'map_scurve.png').stat().st_size > 10_000
    assert main([str(tmp_path), '--x', 'membrane.stifness']) == 2      # a typo: one line, exit 2
