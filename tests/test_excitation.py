"""The stage identification run through the graph (issue 14, part 3): force_controller plays an excitation file
instead of its law, the run is recorded, and ``force_analysis.identify`` recovers the sim's stage from the bag.

The graph test runs in lockstep (deterministic; the same cores as on the rig), with the tool off the membrane
(contact 10 mm ahead), the safety limits widened for a free stage as docs/hardware.md's step 6 says, and the
plant at 30 inner steps (at 10 its integrator shifts b, k, T by 4 %, at 30 by 1.3 %: tests/test_identify.py's
fixture).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from graph_util import clean_stale_fastdds_shm, launch

from ear_force_common.params import ParamError, load_ros_params
from force_analysis import identify
from force_controller.excitation import EXCITATION_LIMIT_V, ExcitationPlayer, load_excitation, write_excitation
from membrane_sim.plant import PlantParams

# scripts/test.sh runs this file in its parallel phase, beside another worker: its graph test runs in lockstep;
# nothing here times the wall clock (marker parallel_safe).
pytestmark = pytest.mark.parallel_safe


def test_an_excitation_file_round_trips_and_the_player_ends_at_zero(tmp_path: Path) -> None:
    u = np.sin(np.arange(1500) * 0.01) * 0.5
    path = tmp_path / 'exc.txt'
    write_excitation(path, u, 'a test\nof two lines')
    back = load_excitation(path)
    assert np.array_equal(back, u)                       # full float precision
    player = ExcitationPlayer(back)
    out = [player.next() for _ in range(1502)]
    assert out[:1500] == u.tolist() and out[1500:] == [0.0, 0.0] and player.finished
    player.start()
    assert player.next() == u[0] and not player.finished


@pytest.mark.parametrize('content, message', [
    (None, 'cannot read it'),
    ('0.1\nabc\n' + '0\n' * 1000, "line 2: 'abc' is not a number"),
    ('0.1\n' * 10, 'fewer than 1000'),
    ('nan\n' + '0\n' * 1000, 'sample 1 is not finite'),
    (f'{EXCITATION_LIMIT_V + 0.5}\n' + '0\n' * 1000, 'exceeds the 2 V'),
])
def test_a_bad_excitation_file_is_one_line(tmp_path: Path, content: str | None, message: str) -> None:
    path = tmp_path / 'exc.txt'
    if content is not None:
        path.write_text(content)
    with pytest.raises(ParamError, match=message) as err:
        load_excitation(path)
    assert '\n' not in str(err.value)


@pytest.mark.ros
def test_the_stage_identified_through_the_graph(tmp_path: Path, capsys) -> None:
    """force_controller plays a chirp, membrane_sim moves, the bag identifies within 5 % of the sim's stage.

    The CLI's file (the default 40 s chirp from 0.05 Hz, for the rig) is written and checked; the graph plays a
    20 s one from 0.1 Hz, which halves this test (offline at 30 inner steps, seeds 0, 3, 5: b, k, T within
    2.2 % of the sim's). The graph runs composed (one process; in lockstep 1200 steps/s against 700 per node
    with the recorder on this 2-core machine): identification does not depend on the layout, which the lockstep
    tests of test_graph.py show changes nothing.
    """
    default = tmp_path / 'chirp_default.txt'
    assert identify.main(['--write-excitation', str(default)]) == 0
    assert load_excitation(default).size == identify.chirp_excitation().u_v.size == 43000
    exc = tmp_path / 'chirp.txt'
    short = identify.chirp_excitation(duration_s=20.0, f0_hz=0.1)
    write_excitation(exc, short.u_v, short.description)
    n = load_excitation(exc).size
    clean_stale_fastdds_shm()
    free_stage = ['--set', 'membrane_sim.membrane.contact_position_mm=10.0',
                  '--set', 'membrane_sim.timing.substeps=30',
                  *[a for n_ in ('safety_supervisor', 'membrane_sim.safety')
                    for a in ('--set', f'{n_}.position_max_m=0.005', '--set', f'{n_}.velocity_limit_m_per_s=0.05')]]
    proc, summary = launch(tmp_path / 'run', '--compose', '--record', '--bag-dir', str(tmp_path / 'bags'),
                           '--set', f'force_controller.excitation_file={exc}',
                           '--set', 'trajectory_server.profile=hold',
                           '--set', f'trajectory_server.hold.duration_s={n / 1000 + 1.0}', *free_stage,
                           timeout_s=300.0)
    assert (proc.returncode, summary.get('end')) == (0, 'finished'), proc.stdout[-3000:] + proc.stderr[-3000:]
    log = (tmp_path / 'run' / 'composed.log').read_text()     # --compose: the graph's nodes in one process
    assert 'excitation: finished' in log
    out = tmp_path / 'stage.yaml'
    assert identify.main([summary['bag'], '--out', str(out)]) == 0, capsys.readouterr().err
    found = load_ros_params(out, 'stage_identification')
    p = PlantParams.from_file()
    print(f"\nthrough the graph: b {found['b_n']:.1f} (sim {p.stage_damping}), k {found['k_n']:.1f} "
          f"({p.stage_stiffness}), T {found['T']:.0f} ({p.stage_gain}), delay {found['delay_samples']}")
    for name, true in (('b_n', p.stage_damping), ('k_n', p.stage_stiffness), ('T', p.stage_gain)):
        assert found[name] == pytest.approx(true, rel=0.05), (name, found[name], true)
    assert found['delay_samples'] == p.actuator_delay_samples
