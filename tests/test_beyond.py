"""Beyond the paper (issue 10): the maps and the tuned comparison as a report section, into the experiment's report."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from ear_force_common.params import ParamError
from force_analysis import beyond

TINY = Path(__file__).parent / 'data' / 'sweep_tiny.yaml'


@pytest.mark.timeout(600)
def test_the_maps_section_and_the_experiment_report(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from force_analysis.maps import grid

    seen: list[tuple[str, int, int]] = []
    lines, figures = beyond.robustness_section([TINY], tmp_path / 'sweeps', 1, lambda n, d, t: seen.append((n, d, t)))
    assert seen[-1] == ('tiny', 24, 24)
    assert [f.name for f in figures] == ['map_tiny_scurve.png']
    assert figures[0].read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # The row holds each law's shares as the maps compute them from the results table.
    cols = pq.read_table(tmp_path / 'sweeps' / 'tiny' / 'results.parquet').to_pydict()
    row = next(line for line in lines if line.startswith('| stage.damping × membrane.stiffness | scurve |'))
    for law in ('mb_itsmfc', 'aitsmfc'):
        g = grid(cols, law, 'scurve', 'membrane.stiffness', 'stage.damping')
        assert f'{100 * g["stable_share"]:.0f} % / {100 * g["claim_share"]:.0f} %' in row
    assert 'MBITSMFC (49) | AITSMFC (47)' in next(line for line in lines if line.startswith('| map |'))

    report = tmp_path / 'exp'
    report.mkdir()
    (report / 'analysis.md').write_text('# Analysis of recorded runs\n\nthe recorded runs\n')
    (report / 'fig_run.png').write_bytes(figures[0].read_bytes())
    html = beyond.write_into_report(report, lines, figures).read_text()
    assert html.index('the recorded runs') < html.index('Beyond the paper') < html.index('Robustness maps')
    assert 'src="map_tiny_scurve.png"' not in html                      # the figure is embedded, not linked
    assert html.count('data:image/png;base64,') == 2                    # the run's figure and the map
    assert (report / 'beyond.md').read_text().startswith('## Robustness maps')

    # Its sweep folders are a cache: a second call resumes (nothing runs), one of another sweep version runs again.
    seen.clear()
    beyond.robustness_section([TINY], tmp_path / 'sweeps', 1, lambda n, d, t: seen.append((n, d, t)))
    manifest = tmp_path / 'sweeps' / 'tiny' / 'manifest.json'
    assert json.loads(manifest.read_text())['ran_tasks'] == 0
    old = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**old, 'sweep_hash': 'older'}))
    again, _ = beyond.robustness_section([TINY], tmp_path / 'sweeps', 1)
    assert json.loads(manifest.read_text())['ran_tasks'] == old['tasks'] and again == lines


def test_a_map_needs_two_plant_dimensions(tmp_path: Path) -> None:
    f = tmp_path / 'one.yaml'
    f.write_text('name: one\ndesign: grid\nlaws: [pi]\nprofiles: {s: {profile: scurve, scurve.duration_s: 2.0}}\n'
                 'seeds: [0]\nplant:\n  stage.damping: [300.0, 400.0]\n')
    with pytest.raises(ParamError, match='a map needs two plant dimensions'):
        beyond.robustness_section([f], tmp_path / 'sweeps', 1)


def _tuned(tmp_path: Path, body: str) -> Path:
    d = tmp_path / 'tuned'
    d.mkdir(exist_ok=True)
    (d / 'aitsmfc.yaml').write_text('force_controller:\n  ros__parameters:\n' + body)
    return d


def test_tuned_files_are_read_and_checked(tmp_path: Path) -> None:
    d = _tuned(tmp_path, '    aitsmfc.sigma2: 759.5\n    aitsmfc.phi: 0.08\n    mb_itsmfc.sigma2: 1.0\n')
    (res,) = beyond.tuned_results(d, ['pi', 'aitsmfc'])                   # no pi.yaml: pi is left out
    assert res['law'] == 'aitsmfc'
    assert res['best'] == {'sigma2': 759.5, 'phi': 0.08}
    assert res['table_i'] == {'sigma2': 500.0, 'phi': 0.02}             # Table I, for the same gains only


@pytest.mark.parametrize('body, match', [
    ('    aitsmfc.sigmaa2: 700.0\n', 'sigmaa2'),                          # a typo
    ('    aitsmfc.rho: 2.0\n', r'rho = 2 is outside'),                    # out of its schema
    ('    aitsmfc.sigma2: .nan\n', 'sigma2'),                             # not a number
    ('    mb_itsmfc.sigma2: 700.0\n', r'no aitsmfc\.\* parameter'),       # another law's file
])
def test_a_bad_tuned_file_is_one_line_naming_what(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(ParamError, match=match):
        beyond.tuned_results(_tuned(tmp_path, body), ['aitsmfc'])


def test_the_command_refuses_a_report_folder_without_an_analysis(tmp_path: Path, capsys) -> None:
    assert beyond.main(['--report', str(tmp_path), '--out', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and re.search(r'--report .*: no analysis\.md there', err)
    assert not (tmp_path / 'out').exists()                              # refused before anything ran
