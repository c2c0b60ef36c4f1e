"""The fair comparison (issue 10): tuning on held-out-safe seeds, never worse than Table I where it tuned, a real
parameter file the controller reads, the same result twice."""

from __future__ import annotations

from pathlib import Path

import pytest

from ear_force_common.params import ParamError, load_ros_params
from force_analysis import tune

TINY = """name: tiny_tuning
design: random
samples: 2
seed: 11
laws: [aitsmfc]
profiles:
  scurve: {profile: scurve, scurve.duration_s: 2.0}
seeds: [100]
plant:
  stage.damping: {range: [340.0, 440.0]}
tuning:
  trials: 3
  sampler_seed: 0
  eval_seeds: [0, 1]
  eval_plant_seed: 12
  gains:
    aitsmfc: {sigma2: {range: [200.0, 1000.0], log: true}, phi: {range: [0.005, 0.08], log: true}}
"""


def test_tuning_never_does_worse_than_table_i_where_it_tuned_and_writes_a_parameter_file(tmp_path: Path) -> None:
    from force_controller.laws import law_params_from_ros, law_schema

    f = tmp_path / 'tiny.yaml'
    f.write_text(TINY)
    t = tune.load_tuning(f)
    a = tune.tune_law(t, 'aitsmfc')
    b = tune.tune_law(t, 'aitsmfc')
    assert a == b                                                        # seeded: the same study twice
    assert a['trials'] == 3 and a['best_value'] <= a['table_i_value']   # Table I is trial 0
    assert a['table_i'] == {'sigma2': 500.0, 'phi': 0.02}
    path = tmp_path / 'tuned' / 'aitsmfc.yaml'
    tune.write_params('aitsmfc', a, path, str(f))
    flat = load_ros_params(path, 'force_controller')                    # a real ROS 2 parameter file
    params = law_schema('aitsmfc').resolve(law_params_from_ros(flat, 'aitsmfc'))
    assert params['sigma2'] == pytest.approx(a['best']['sigma2']) and params['phi'] == pytest.approx(a['best']['phi'])
    text, rows = tune.compare(t, [a])
    assert rows[0]['runs'] == 4 and 'Held-out runs: seeds [0, 1]' in text   # 2 plants x 2 eval seeds


@pytest.mark.parametrize('change, match', [
    ('eval_seeds: [0, 1]', 'eval_seeds: [100, 1]'),
    ('eval_plant_seed: 12', 'eval_plant_seed: 11'),
    ('design: random', 'design: grid'),
    ('phi: {range: [0.005, 0.08], log: true}', 'phi: [0.02]'),
    ('trials: 3', 'trails: 3'),
])
def test_a_bad_tuning_file_is_one_line(tmp_path: Path, change: str, match: str) -> None:
    f = tmp_path / 'bad.yaml'
    f.write_text(TINY.replace(change, match))
    with pytest.raises(ParamError) as err:
        tune.load_tuning(f)
    assert '\n' not in str(err.value) and str(f) in str(err.value)
    if 'eval_seeds' in match:
        assert 'never evaluate on the seeds you tuned on' in str(err.value)
