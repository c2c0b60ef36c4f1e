"""The launcher's summary (ear_force_bringup.summary) from raw streams, without a graph."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ear_force_bringup import summary
from force_analysis.traces import align

MS = 1_000_000
"""One sample time [ns] (ear_force_common.interfaces.SAMPLE_TIME_NS)."""


def _streams(n: int = 5000, start_ns: int = 10**10) -> SimpleNamespace:
    """A lockstep run's raw streams as the monitor holds them: ``{stamp_ns: value}``, one sample a millisecond."""
    rng = np.random.default_rng(3)
    stamps = [start_ns + k * MS for k in range(n)]
    force = {s: 0.1 + 1e-3 * float(v) for s, v in zip(stamps, rng.normal(size=n), strict=True)}
    desired = dict.fromkeys(stamps, 0.1)
    position = dict.fromkeys(stamps, 1e-4)
    command = {s: 0.5 for s in stamps[1:]}                  # the first sample not answered yet
    return SimpleNamespace(force=force, desired=desired, position=position, command=command, start_ns=start_ns,
                           lockstep=True)


def _observed(**over: object) -> summary.Observed:
    base: dict[str, object] = dict(
        law='aitsmfc', profile={'profile': 'scurve'}, mode='lockstep', compose=False, executor='events',
        wall_time_s=2.0, total_wall_time_s=4.0, end='finished', exit_codes={'force_controller': 0}, topics={},
        bag=None, pids=[1], cpu_percent=None, timing={}, profile_window={}, received={}, skipped={})
    base.update(over)
    return summary.Observed(**base)  # type: ignore[arg-type]


def test_the_trace_file_is_the_aligned_streams_and_the_summary_is_read_from_it(tmp_path: Path) -> None:
    raw = _streams()
    summary.write_trace(tmp_path / summary.TRACE_FILE, raw)
    trace = summary.read_trace(tmp_path / summary.TRACE_FILE)
    expected = align(raw.force, raw.desired, raw.position, raw.command, raw.start_ns, raw.lockstep)
    assert list(trace) == list(expected) == ['stamp_ns', 't_s', 'desired_force_n', 'measured_force_n',
                                             'position_m', 'command_v']
    for k, v in expected.items():
        assert trace[k].dtype == v.dtype and np.array_equal(trace[k], v)
    s = summary.write_summary(tmp_path, _observed())
    assert json.loads((tmp_path / summary.SUMMARY_FILE).read_text()) == s
    assert list(s)[:10] == ['law', 'mode', 'compose', 'executor', 'profile', 'samples', 'wall_time_s', 'end',
                            'exit_codes', 'window']
    assert s['samples'] == trace['t_s'].size == 4999 and s['missing_samples'] == 0
    assert s['window'].startswith('steady state') and s['paper']['case'] == 'scurve' and 'stats' in s
    assert 'cpu_percent' not in s and 'profile_window' not in s and 'controller_off_after_trip_s' not in s
    # The statistics come from the file: a trace.npz with other numbers gives other statistics.
    np.savez(tmp_path / summary.TRACE_FILE, **{**trace, 'measured_force_n': trace['measured_force_n'] + 0.01})
    assert summary.write_summary(tmp_path, _observed())['stats']['e_rms'] > s['stats']['e_rms']


def test_the_profile_window_replaces_the_steps_per_wall_second_and_completes_the_timing(tmp_path: Path) -> None:
    summary.write_trace(tmp_path / summary.TRACE_FILE, _streams())
    window = {'profile_wall_s': 5.0, 'ticks': 5000, 'steps': 4999, 'ticks_stepped_fraction': 0.9998,
              'steps_per_wall_s': 999.8}
    timing = {'steps': 4999, 'on_time_fraction': 1.0}
    s = summary.write_summary(tmp_path, _observed(profile_window=window, timing=timing, cpu_percent={'a': 30.0},
                                                  controller_off_after_trip_s=0.1))
    assert s['samples_per_wall_s'] == 4999 / 2.0 and s['steps_per_wall_s'] == 999.8
    assert s['timing'] == {**timing, 'ticks_stepped_fraction': 0.9998} and 'ticks_stepped_fraction' not in timing
    assert s['cpu_percent_graph'] == 30.0 and s['controller_off_after_trip_s'] == 0.1
    assert list(s)[-3:] == ['received', 'skipped', 'controller_off_after_trip_s']


def test_no_samples_no_statistics(tmp_path: Path, capsys) -> None:
    empty = SimpleNamespace(force={}, desired={}, position={}, command={}, start_ns=-1, lockstep=False)
    summary.write_trace(tmp_path / summary.TRACE_FILE, empty)
    s = summary.write_summary(tmp_path, _observed(mode='realtime'))
    assert s['samples'] == 0 and 'stats_error' in s and 'missing_samples' not in s
    summary.print_summary(s)
    assert capsys.readouterr().out.startswith('[launch] no statistics: ')


def test_a_lockstep_trace_with_a_gap_fails_the_run_and_a_real_time_one_reports_it(tmp_path: Path) -> None:
    raw = _streams()
    whole = summary.write_trace(tmp_path / summary.TRACE_FILE, raw)
    assert summary.missing_samples(whole) == 0 and summary.lost_in_lockstep('lockstep', 0) is None
    gone = sorted(raw.force)[1000:1003]                  # three force samples the monitor never heard
    holed = SimpleNamespace(**{**vars(raw), 'force': {k: v for k, v in raw.force.items() if k not in gone}})
    trace = summary.write_trace(tmp_path / summary.TRACE_FILE, holed)
    assert summary.missing_samples(trace) == 3 == summary.write_summary(tmp_path, _observed())['missing_samples']
    why = summary.lost_in_lockstep('lockstep', 3)
    assert why is not None and why.startswith('lockstep lost 3 samples from the trace (3 inside it, 0 before')
    assert summary.lost_in_lockstep('realtime', 3) is None
    assert summary.missing_samples({'t_s': np.zeros(0)}) == 0
    # A trace that stops before the profile's end (to 4.999 s against a profile of 5.001 s here) lacks its last samples.
    assert summary.short_of_end(whole, 4.999) == 0 and summary.short_of_end(whole, 5.001) == 2
    assert summary.short_of_end({'t_s': np.zeros(0)}, 2.0) == 2001
    why = summary.lost_in_lockstep('lockstep', 0, 2)
    assert why is not None and why.startswith('lockstep lost 2 samples from the trace (0 inside it, 2 before')
    assert summary.lost_in_lockstep('lockstep', 0, 0) is None


def test_a_lockstep_window_counts_the_profiles_samples_by_their_stamps(tmp_path: Path) -> None:
    """A monitor behind its streams heard 'finished' before most samples and counted 7 steps in the window; by the
    trace's stamps the 4 s profile's samples were all stepped (the first, at t = 0, is not answered in _streams)."""
    summary.write_trace(tmp_path / summary.TRACE_FILE, _streams())
    arrived = {'profile_wall_s': 2.0, 'ticks': 6, 'steps': 7, 'ticks_stepped_fraction': 7 / 6, 'steps_per_wall_s': 3.5}
    s = summary.write_summary(tmp_path, _observed(profile_window=arrived, timing={}, profile_end_s=4.0))
    w = s['profile_window']
    assert (w['ticks'], w['steps'], w['counted_by']) == (4001, 4000, 'stamps')
    assert s['steps_per_wall_s'] == w['steps_per_wall_s'] == 2000.0 and w['ticks_stepped_fraction'] == 4000 / 4001
    real = summary.write_summary(tmp_path, _observed(mode='realtime', profile_window=arrived, profile_end_s=4.0))
    assert real['steps_per_wall_s'] == 3.5 and 'counted_by' not in real['profile_window']   # real time: as heard


def _lockstep_bag(bag: Path, stamps: list[int], drop: dict[str, set[int]]) -> None:
    """A lockstep bag of the five 1 kHz streams at ``stamps``, without the samples ``drop`` names per topic."""
    from rosbags.typesys import Stores, get_typestore

    from ear_force_common import interfaces as itf
    from ear_force_recorder.bag import BagWriter

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    with BagWriter(bag, run_metadata={'mode': 'lockstep'}) as w:
        for topic in summary.BAG_STREAMS.values():
            w.add_topic(topic.recorded, topic.type, topic.qos)
        for s in stamps:
            header = T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](s // 10**9, s % 10**9), 'tool')
            for topic in summary.BAG_STREAMS.values():
                if s in drop.get(topic.recorded, ()):
                    continue
                if topic.type == itf.WRENCH.type:
                    vec = T['geometry_msgs/msg/Vector3']
                    msg = T[topic.type](header, T['geometry_msgs/msg/Wrench'](vec(0, 0, 0.1), vec(0, 0, 0)))
                else:
                    msg = T[topic.type](header, ['x'], np.array([0.1]), np.array([0.0]), np.zeros(0))
                w.write(topic.recorded, s, ts.serialize_cdr(msg, topic.type))


def test_a_lockstep_bag_short_of_its_trace_fails_the_run_naming_the_streams(tmp_path: Path) -> None:
    """The bag is checked against the trace: every 1 kHz stream must hold every sample of the trace's span. The
    shape seen in the stall test (tests/test_lockstep_stall.py): one writer's stream stops early for the recorder,
    the others are whole."""
    raw = _streams(n=2000)
    trace = summary.write_trace(tmp_path / summary.TRACE_FILE, raw)
    stamps = sorted(raw.force)
    extra = [stamps[0] - k * MS for k in range(50, 0, -1)] + stamps + [stamps[-1] + k * MS for k in range(1, 20)]
    whole, short = tmp_path / 'whole', tmp_path / 'short'
    _lockstep_bag(whole, extra, {})
    _lockstep_bag(short, extra, {'/force/desired': set(stamps[19:]) | {stamps[-1] + MS}, '/force/wrench': {stamps[7]}})
    counts, why = summary.bag_lost_in_lockstep('lockstep', whole, trace)
    assert why is None and counts == {'/force/wrench': 0, '/stage/joint_states': 0, '/force/desired': 0,
                                      '/stage/command': 0, '/force_controller/state': 0}
    counts, why = summary.bag_lost_in_lockstep('lockstep', short, trace)
    assert counts is not None and counts['/force/desired'] == 2000 - 19 and counts['/force/wrench'] == 1
    assert counts['/stage/joint_states'] == counts['/stage/command'] == counts['/force_controller/state'] == 0
    # The trace spans 1999 samples (the first one had no command yet, _streams), all of stamps[19:] inside it.
    assert why == (f"the bag {short} lacks samples of the trace's 1999: /force/wrench 1, /force/desired 1981 "
                   '(the recorder never got them)')
    s = summary.write_summary(tmp_path, _observed(bag_missing=counts))
    assert s['bag_missing_samples'] == counts
    assert 'bag_missing_samples' not in summary.write_summary(tmp_path, _observed())
    # Not checked: real time (its stamps are the clock's, on no grid), no bag, a bag never closed (no metadata.yaml).
    assert summary.bag_lost_in_lockstep('realtime', short, trace) == (None, None)
    assert summary.bag_lost_in_lockstep('lockstep', None, trace) == (None, None)
    (tmp_path / 'open').mkdir()
    assert summary.bag_lost_in_lockstep('lockstep', tmp_path / 'open', trace) == (None, None)
    # A closed bag that cannot be read fails the run too.
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    counts, why = summary.bag_lost_in_lockstep('lockstep', broken, trace)
    assert counts is None and why is not None and why.startswith(f'the bag cannot be read: {broken}')
