"""The graph benchmark's paired comparison (``--live --pairs N``): the arithmetic, not the timing."""

from __future__ import annotations

import math

import pytest

from ear_force_bringup.benchmark import main, paired_differences


def _summary(on_time: float, p99_ms: float, cpu: float, exit_code: int = 0) -> dict:
    return {'exit': exit_code, 'timing': {'on_time_fraction': on_time, 'latency_p99_ms': p99_ms},
            'cpu_percent_graph': cpu}


def test_the_paired_difference_and_its_t_interval_over_the_complete_pairs() -> None:
    # Differences (with - without) in points: +0.2, +0.1, -0.5; a fourth pair whose run with the view failed.
    pairs = [{False: _summary(0.990, 0.70, 90.0), True: _summary(0.992, 0.60, 95.0)},
             {False: _summary(0.980, 0.80, 100.0), True: _summary(0.981, 0.90, 101.0)},
             {False: _summary(0.995, 0.50, 80.0), True: _summary(0.990, 0.65, 92.0)},
             {False: _summary(0.999, 0.40, 70.0), True: _summary(0.5, 9.0, 300.0, exit_code=1)}]
    lines = paired_differences(pairs)
    assert lines[0] == '3 of 4 pairs complete (both runs exit 0)'
    diffs = [0.2, 0.1, -0.5]
    mean = sum(diffs) / 3
    sd = math.sqrt(sum((d - mean) ** 2 for d in diffs) / 2)
    half = 4.302653 * sd / math.sqrt(3)                    # Student's t, 2 degrees of freedom, 97.5 %
    assert lines[1] == (f'steps on time [points]: with the view - without = {mean:+.3f} (sd {sd:.3f}; 95 % t '
                        f'interval {mean - half:+.3f} .. {mean + half:+.3f}); without 98.00-99.50')
    assert lines[2].startswith('latency p99 [ms]: with the view - without = +0.050 ')
    assert lines[3].startswith('graph CPU [% of a core]: with the view - without = +6.000 ')


def test_fewer_than_two_complete_pairs_give_no_interval() -> None:
    pairs = [{False: _summary(0.99, 0.7, 90.0), True: _summary(0.99, 0.7, 90.0)},
             {False: {'error': 'the launcher did not start'}, True: _summary(0.99, 0.7, 90.0)}]
    assert paired_differences(pairs) == ['1 of 2 pairs complete (both runs exit 0)',
                                         'fewer than 2 complete pairs: no interval']


@pytest.mark.parametrize('argv', [['--pairs', '4'], ['--live', '--pairs', '1']])
def test_pairs_need_the_live_view_and_two_of_them(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert '--pairs N needs --live and N >= 2' in capsys.readouterr().err


def test_a_lockstep_row_reads_against_its_floor() -> None:
    from ear_force_bringup.benchmark import _row

    s = {'exit': 0, 'steps_per_wall_s': 1200.0, 'cpu_percent_graph': 110.0}
    assert '| 1200 (25 % of the floor) | 0 |' in _row('lockstep', 'one process per node', 'events', s, 4800.0)
    assert '| 1200 | 0 |' in _row('lockstep', 'one process per node', 'events', s, None)   # the floor failed
    assert 'of the floor' not in _row('realtime', 'one process', 'events', dict(s, timing={}), 4800.0)


@pytest.mark.parametrize('argv, message', [(['1'], 'usage:'), (['1', 'pong'], 'usage:'),
                                           (['x', 'one'], "SECONDS = 'x' is not a positive number"),
                                           (['-1', 'one'], "SECONDS = '-1' is not a positive number"),
                                           (['nan', 'ping'], "SECONDS = 'nan' is not a positive number")])
def test_the_pingpong_floor_refuses_bad_arguments(argv: list[str], message: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from ear_force_bringup import pingpong

    assert pingpong.main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.ros
@pytest.mark.parallel_safe
@pytest.mark.parametrize('processes', [1, 2])
def test_the_pingpong_floor_round_trips(processes: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Lockstep's floor, as the benchmark runs it: answers come back, and the rate is their count over the time (the
    count, not its rate: no timing asserted)."""
    from graph_util import ros_env

    from ear_force_bringup.benchmark import pingpong_floor

    for key, value in ros_env().items():
        monkeypatch.setenv(key, value)
    result = pingpong_floor(1.0, processes)
    assert 'error' not in result, result
    assert result['round_trips'] > 0 and result['seconds'] >= 1.0
    assert result['round_trips_per_s'] == pytest.approx(result['round_trips'] / result['seconds'])
