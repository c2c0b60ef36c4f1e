"""Offline runner, reproduction command and sensitivity study."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ear_force_common.params import ParamError
from force_analysis import reproduce
from force_analysis.cases import CASE_BY_KEY, CASES
from force_analysis.metrics import error_stats
from force_analysis.runner import run_batch, run_one
from force_analysis.sensitivity import variations
from force_controller.laws import LAW_NAMES
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import RaisedCosineSine

SHORT = RaisedCosineSine(amplitude_n=0.2, frequency_hz=1.0, duration_s=1.0)


@pytest.mark.parametrize('law', LAW_NAMES)
def test_run_is_deterministic_for_a_seed(plant_params: PlantParams, law: str) -> None:
    a = run_one(law, SHORT, plant_params, seed=11)
    b = run_one(law, SHORT, plant_params, seed=11)
    c = run_one(law, SHORT, plant_params, seed=12)
    np.testing.assert_array_equal(a.measured_force_n, b.measured_force_n)
    np.testing.assert_array_equal(a.command_v, b.command_v)
    assert not np.array_equal(a.measured_force_n, c.measured_force_n)


@pytest.mark.parametrize('law', LAW_NAMES)
def test_batch_run_equals_single_runs(plant_params: PlantParams, law: str) -> None:
    batch = run_batch(law, SHORT, plant_params, [3, 4, 5])
    for i, seed in enumerate((3, 4, 5)):
        single = run_one(law, SHORT, plant_params, seed=seed)
        one = batch.run(i)
        # numpy and math may differ in the last bit; the runs must agree far below the noise.
        np.testing.assert_allclose(one.measured_force_n, single.measured_force_n, rtol=0, atol=1e-9)
        np.testing.assert_allclose(one.command_v, single.command_v, rtol=0, atol=1e-9)
        assert one.meta['seed'] == seed


def test_run_meta_records_what_made_it(plant_params: PlantParams) -> None:
    r = run_one('aitsmfc', SHORT, plant_params, seed=2, law_params={'sigma2': 400.0})
    assert r.meta['law'] == 'aitsmfc' and r.meta['seed'] == 2
    assert r.meta['law_params']['sigma2'] == 400.0 and r.meta['law_params']['P_m'] == 100.0
    assert r.meta['profile']['kind'] == 'sine'
    assert r.meta['plant']['stage.damping'] == plant_params.stage_damping
    assert r.t_s[-1] == pytest.approx(1.0) and r.t_s.size == 1001
    assert set(r.state) == {'e_f', 's', 'lambda_hat', 'm_hat', 'b_hat', 'k_hat'}


def test_reproduce_writes_table_json_and_figures(tmp_path, capsys) -> None:
    out = tmp_path / 'repro'
    assert reproduce.main(['--seeds', '1', '--first-seed', '3', '--out', str(out), '--jobs', '2']) == 0
    printed = capsys.readouterr().out
    assert 'AITSMFC (47)' in printed and 'wrote' in printed
    data = json.loads((out / 'results.json').read_text())
    assert len(data['table']) == len(CASES) * len(LAW_NAMES)
    # Cross-check one cell against a fresh run with the same seed: the pipeline adds nothing.
    case = CASE_BY_KEY['sine_0.5hz']
    fresh = run_one('mf_itsmfc', case.profile(), PlantParams.from_file(), seed=3)
    expected = error_stats(fresh.t_s, fresh.error_n, case.window_s)
    row = next(r for r in data['table'] if r['case'] == 'sine_0.5hz' and r['law'] == 'mf_itsmfc')
    assert row['e_rms_n'] == pytest.approx(expected.e_rms, rel=1e-12)
    assert row['e_max_n'] == pytest.approx(expected.e_max, rel=1e-12)
    assert row['paper_e_rms_n'] == 0.0233
    table = (out / 'table.md').read_text()
    assert '| sine_1hz | whole run, 0-10 s | AITSMFC (47) |' in table
    for name in ('fig4_scurve', 'fig5_aitsmfc_adaptation', 'fig6_sine_0.2hz', 'fig9_error_stats',
                 'fig10_control_effort', 'fig11_positions'):
        assert (out / f'{name}.png').stat().st_size > 10_000
    assert (out / 'table.csv').read_text().startswith('case,law,window,seeds')


def test_reproduce_rejects_a_bad_plant_file(tmp_path, capsys) -> None:
    bad = tmp_path / 'plant.yaml'
    bad.write_text('membrane_sim:\n  ros__parameters:\n    stage: {mass: 1.0}\n')
    assert reproduce.main(['--plant', str(bad), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert 'plant.yaml' in err and 'missing plant parameters' in err


def test_sensitivity_rows_are_valid_plants(plant_params: PlantParams) -> None:
    rows = variations(plant_params)
    assert rows[0].changes == {}
    for row in rows:
        plant_params.replace(**row.changes)          # raises on an impossible plant
    exponents = [r for r in rows if r.group == 'membrane exponent']
    for r in exponents:
        p = plant_params.replace(**r.changes)
        depth = (0.2 / p.membrane_stiffness) ** (1 / p.membrane_exponent)
        assert depth == pytest.approx((0.2 / plant_params.membrane_stiffness) ** 0.5, rel=1e-12)


def test_batch_sweeps_gains(plant_params: PlantParams) -> None:
    """A batch may give one gain per run: run i equals a single run with gain i."""
    sigma2 = np.array([300.0, 500.0, 700.0])
    batch = run_batch('aitsmfc', SHORT, plant_params, [1, 1, 1], law_params={'sigma2': sigma2})
    for i, value in enumerate(sigma2):
        single = run_one('aitsmfc', SHORT, plant_params, seed=1, law_params={'sigma2': float(value)})
        np.testing.assert_allclose(batch.run(i).command_v, single.command_v, rtol=0, atol=1e-9)
    assert not np.allclose(batch.run(0).command_v, batch.run(2).command_v)
    with pytest.raises(ParamError, match='one number for the whole batch'):
        run_batch('pi', SHORT, plant_params, [1, 2], law_params={'b_n': [200.0, 300.0]})


def test_the_paired_comparison_is_by_run_with_its_interval_and_effect_size() -> None:
    """Paired by seed: the mean difference, a 95 % t interval, d_z, paired t and Wilcoxon, hand-checked."""
    import math

    from scipy import stats

    from force_analysis.metrics import compare_paired

    a = [1.0, 2.0, 3.0, 4.0, 5.5]
    b = [0.5, 1.8, 2.1, 3.9, 4.0]
    d = [x - y for x, y in zip(a, b, strict=True)]
    mean = sum(d) / 5
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / 4)
    half = stats.t.ppf(0.975, 4) * sd / math.sqrt(5)
    c = compare_paired(a, b)
    assert c.n == 5 and c.mean_diff == pytest.approx(mean) and c.d_z == pytest.approx(mean / sd)
    assert c.ci95 == pytest.approx((mean - half, mean + half))
    assert c.p_t == pytest.approx(stats.ttest_rel(a, b).pvalue) and c.p_wilcoxon == pytest.approx(0.0625)
    assert compare_paired([1.0, 2.0], [1.0, 2.0]).p_t == 1.0                    # no difference at all
    with pytest.raises(ValueError, match='not finite'):
        compare_paired([1.0, math.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match='paired runs'):
        compare_paired([1.0, 2.0], [1.0])
