"""Bags from anywhere (part 1): bags of other writers, under other topic names and message types.

A 1 kHz S-curve as another lab's tool records it: written with mcap-ros2-support's
``mcap_ros2.writer.Writer`` (a bare .mcap file, no rosbag2 metadata) or as a rosbag2
folder by rosbags' Writer; stamped in Unix time; the desired force a WrenchStamped; no
/stage/command, no /trajectory_server/status, no run metadata. The expected statistics
are computed here from the arrays written, selecting the window on the integer stamps.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from force_analysis import analyze, export, replay
from force_analysis.bags import BagReadError, read_run
from force_analysis.paper import PAPER
from trajectory_server.profiles import SCurve

BASE_NS = 1_700_000_000_123_456_789
"""First stamp: Unix time, as a writer on a lab PC stamps (counted from 0 the S-curve's window is empty)."""
PERIOD_NS = 1_000_000
N = 3000
B_NS = 1_600_000_000
"""The S-curve's b = 1.6 s: the steady-state window is t > b."""
FORCE, DESIRED, POSITION, OTHER = '/ati/ft_sensor/wrench', '/reference/force', '/encoder/position', '/ati/temperature'
REMAPS = ['--topic', f'force={FORCE}', '--topic', f'desired={DESIRED}', '--topic', f'position={POSITION}']

WS, W, F64, JS = ('geometry_msgs/msg/WrenchStamped', 'geometry_msgs/msg/Wrench', 'std_msgs/msg/Float64',
                  'sensor_msgs/msg/JointState')
_SEP = '=' * 80 + '\n'
_TIME = 'MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n'
_HEADER = 'MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n'
_VEC = 'MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n'
_WRENCH = 'geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n'
MSGDEFS = {
    WS: 'std_msgs/Header header\ngeometry_msgs/Wrench wrench\n' + _SEP + _HEADER + _SEP + _TIME + _SEP
        + 'MSG: geometry_msgs/Wrench\n' + _WRENCH + _SEP + _VEC,
    W: _WRENCH + _SEP + _VEC,
    F64: 'float64 data\n',
    JS: 'std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n'
        + _SEP + _HEADER + _SEP + _TIME,
}
"""The ROS 2 message definitions as a ROS 2 writer stores them (mcap_ros2 needs them spelled out)."""


class Stream:
    """One topic to write: its type, header stamps, log times and values (a rate for a JointState)."""

    def __init__(self, topic: str, msgtype: str, stamps: np.ndarray, values: np.ndarray,
                 rate: np.ndarray | None = None, log_delay_ns: int = 200_000) -> None:
        self.topic, self.type, self.stamps, self.values, self.rate = topic, msgtype, stamps, values, rate
        self.log = stamps + log_delay_ns          # received a little after the stamp

    def as_dict(self, k: int) -> dict[str, Any]:
        """Message k for mcap_ros2's writer (plain dicts)."""
        ns = int(self.stamps[k])
        header = {'stamp': {'sec': ns // 1_000_000_000, 'nanosec': ns % 1_000_000_000}, 'frame_id': 'ft'}
        v = float(self.values[k])
        wrench = {'force': {'x': 0.0, 'y': 0.0, 'z': v}, 'torque': {'x': 0.0, 'y': 0.0, 'z': 0.0}}
        return {WS: {'header': header, 'wrench': wrench}, W: wrench, F64: {'data': v},
                JS: {'header': header, 'name': ['ch'], 'position': [v],
                     'velocity': [] if self.rate is None else [float(self.rate[k])], 'effort': []}}[self.type]

    def as_msg(self, k: int, ts: Any) -> Any:
        """Message k as a rosbags message object."""
        T = ts.types
        ns = int(self.stamps[k])
        header = T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](ns // 1_000_000_000, ns % 1_000_000_000),
                                          'ft')
        v = float(self.values[k])
        vec = T['geometry_msgs/msg/Vector3']
        wrench = T[W](vec(0.0, 0.0, v), vec(0.0, 0.0, 0.0))
        if self.type == WS:
            return T[WS](header, wrench)
        if self.type == W:
            return wrench
        if self.type == F64:
            return T[F64](v)
        return T[JS](header, ['ch'], np.array([v]), np.zeros(0) if self.rate is None else np.array([self.rate[k]]),
                     np.zeros(0))


def _in_log_order(streams: list[Stream]) -> list[tuple[int, Stream]]:
    return sorted(((k, st) for st in streams for k in range(st.stamps.size)), key=lambda e: e[1].log[e[0]])


def write_mcap_ros2(path: Path, streams: list[Stream]) -> Path:
    """A bare .mcap file by mcap-ros2-support's writer, messages interleaved in time as a recorder writes them."""
    from mcap_ros2.writer import Writer

    with path.open('wb') as fh:
        w = Writer(fh)
        schemas = {s.type: w.register_msgdef(s.type, MSGDEFS[s.type]) for s in streams}
        for k, s in _in_log_order(streams):
            w.write_message(s.topic, schemas[s.type], s.as_dict(k), log_time=int(s.log[k]),
                            publish_time=int(s.stamps[k]))
        w.finish()
    return path


def write_rosbag2(path: Path, streams: list[Stream]) -> Path:
    """A rosbag2 folder (MCAP storage) by rosbags' Writer."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {s.topic: w.add_connection(s.topic, s.type, typestore=ts) for s in streams}
        for k, s in _in_log_order(streams):
            w.write(conns[s.topic], int(s.log[k]), ts.serialize_cdr(s.as_msg(k, ts), s.type))
    return path


def scurve_run(n: int = N, seed: int = 3) -> dict[str, np.ndarray]:
    """Stamps (Unix time, jittered), the desired S-curve and a measured force that tracks it with noise.

    The sample exactly b = 1.6 s after the first carries a 50 mN spike: it is not in the window
    (t > b), so e_max says at once whether the window starts at t > 1.6 s or t >= 1.6 s.
    """
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    jitter = rng.integers(-40_000, 40_000, n)
    jitter[0] = 0
    stamps = BASE_NS + k * PERIOD_NS + jitter
    spike = B_NS // PERIOD_NS
    if spike < n:
        stamps[spike] = BASE_NS + B_NS
    desired, _ = SCurve(0.2, 0.6, 1.6, 5.0).sample(k * 1e-3)
    measured = desired + 0.4e-3 + rng.normal(0.0, 1.2e-3, n)
    if spike < n:
        measured[spike] = desired[spike] - 0.05
    return {'stamps': stamps.astype(np.int64), 'desired': desired, 'measured': measured,
            'position': 1e-3 + 1e-6 * k}


def foreign_streams(run: dict[str, np.ndarray]) -> list[Stream]:
    """What the other tool records: force and desired as WrenchStamped, the encoder as Float64, something else."""
    s = run['stamps']
    return [Stream(FORCE, WS, s, run['measured']), Stream(DESIRED, WS, s, run['desired']),
            Stream(POSITION, F64, s, run['position'], log_delay_ns=0),
            Stream(OTHER, F64, s[::100], np.full(s[::100].size, 24.5))]


def expected(run: dict[str, np.ndarray], after_ns: int = B_NS) -> dict[str, float]:
    """The paper's statistics by hand over the samples more than ``after_ns`` after the first."""
    sel = (run['stamps'] - run['stamps'][0]) > after_ns
    e = (run['desired'] - run['measured'])[sel]
    return {'e_rms': float(np.sqrt(np.mean(e ** 2))), 'e_max': float(np.max(np.abs(e))),
            'e_std': float(np.std(e, ddof=1)), 'n': int(sel.sum())}


@pytest.fixture(scope='module')
def scurve() -> dict[str, np.ndarray]:
    return scurve_run()


@pytest.fixture(scope='module', params=['mcap_ros2', 'rosbag2'])
def foreign_bag(request: pytest.FixtureRequest, scurve, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp(request.param)
    if request.param == 'mcap_ros2':
        return write_mcap_ros2(folder / 'scurve_lab.mcap', foreign_streams(scurve))
    return write_rosbag2(folder / 'scurve_lab', foreign_streams(scurve))


def _analyze(bag: Path, out: Path, *args: str) -> tuple[int, dict[str, Any]]:
    rc = analyze.main([str(bag), *REMAPS, '--out', str(out), '--no-html', *args])
    rows = json.loads((out / 'analysis.json').read_text()) if rc == 0 else [{}]
    return rc, rows[0]


def test_a_foreign_scurve_bag_gives_the_known_statistics_through_the_remaps(foreign_bag: Path, scurve,
                                                                            tmp_path: Path, capsys) -> None:
    """No command, no status, no metadata, desired on WrenchStamped: e_rms, e_max, e_std over t > 1.6 s."""
    rc, row = _analyze(foreign_bag, tmp_path, '--profile', 'scurve', '--law', 'aitsmfc', '--no-plots')
    err = capsys.readouterr().err
    assert rc == 0, err
    want = expected(scurve)
    assert 'stats_error' not in row, row.get('stats_error')
    for key in ('e_rms', 'e_max', 'e_std'):
        assert row[key] == pytest.approx(want[key], rel=1e-12, abs=0), key
    assert row['n'] == want['n'] == N - B_NS // PERIOD_NS - 1            # the sample at exactly 1.6 s is out
    assert row['e_max'] < 0.02                                            # (its 50 mN spike would show here)
    assert row['t_start_s'] == pytest.approx((scurve['stamps'][1601] - scurve['stamps'][0]) / 1e9, abs=1e-12)
    assert row['paper_case'] == 'scurve' and row['paper_e_rms'] == PAPER['scurve']['aitsmfc']['e_rms']
    assert row['types'] == {'force': WS, 'desired': WS, 'position': F64}
    assert 'time counts from the first force sample' in err and 'no command samples' in err
    assert "position from /encoder/position (std_msgs/msg/Float64): data, stamped with the bag's log time" in err
    assert 'Traceback' not in err


def test_the_window_boundary_is_t_greater_than_b(foreign_bag: Path, scurve, tmp_path: Path) -> None:
    """Counted as t >= 1.6 s the window would hold the spike: e_max would be 50 mN, not what is reported."""
    _, row = _analyze(foreign_bag, tmp_path, '--profile', 'scurve', '--no-plots')
    with_b = expected(scurve, after_ns=B_NS - 1)
    assert with_b['e_max'] > 0.04 and row['e_max'] == pytest.approx(expected(scurve)['e_max'], rel=1e-12)
    assert row['law'] == '?' and 'paper_e_rms' not in row            # no law given: no paper numbers


def test_both_readers_agree_on_the_foreign_bag(foreign_bag: Path, scurve) -> None:
    topics = {'force': FORCE, 'desired': DESIRED, 'position': POSITION}
    fast, slow = read_run(foreign_bag, topics=topics), read_run(foreign_bag, fast=False, topics=topics)
    assert (fast.reader, slow.reader) == ('fast', 'rosbags')
    _same(fast, slow)
    assert np.array_equal(fast.force.stamps, scurve['stamps']) and np.array_equal(fast.force.values, scurve['measured'])
    assert np.array_equal(fast.position.stamps, scurve['stamps'])       # Float64: its log time (written = stamp)
    assert len(fast.desired_rate) == 0 and len(fast.velocity) == 0      # no rate in these types
    assert fast.counts[OTHER] == N // 100


def test_without_a_profile_the_whole_run_counts_and_the_note_says_how_to_give_one(foreign_bag: Path, scurve,
                                                                                 tmp_path: Path) -> None:
    rc, row = _analyze(foreign_bag, tmp_path, '--no-plots')
    assert rc == 0 and row['window'].startswith('whole run') and row['paper_case'] is None
    assert row['n'] == N and row['e_max'] == pytest.approx(expected(scurve, after_ns=-1)['e_max'], rel=1e-12)
    assert any('--profile scurve' in n for n in row['notes'])


def test_figures_without_a_command_are_drawn_and_noted(tmp_path: Path, scurve) -> None:
    bag = write_mcap_ros2(tmp_path / 'lab.mcap', foreign_streams(scurve)[:2])        # force and desired only
    rc, row = _analyze(bag, tmp_path / 'out', '--profile', 'scurve')
    assert rc == 0 and row['e_rms'] == pytest.approx(expected(scurve)['e_rms'], rel=1e-12)
    assert (tmp_path / 'out' / 'lab_force.png').stat().st_size > 10_000
    assert any('no command samples' in n and 'figure is skipped' in n for n in row['notes'])
    assert any('no position samples' in n for n in row['notes'])
    assert '## Notes' in (tmp_path / 'out' / 'analysis.md').read_text()


def test_an_empty_window_says_why(tmp_path: Path) -> None:
    """A recording shorter than b: the S-curve's window is empty, and the message gives the samples' span."""
    short = scurve_run(n=1000)
    bag = write_mcap_ros2(tmp_path / 'short.mcap', foreign_streams(short))
    rc, row = _analyze(bag, tmp_path / 'out', '--profile', 'scurve', '--no-plots')
    assert rc == 0 and 'e_rms' not in row
    assert 'holds 0 samples' in row['stats_error'] and 'the samples span t = 0 to 0.999' in row['stats_error']
    assert 'the first force sample' in row['stats_error']


def test_a_bag_with_none_of_the_topics_exits_non_zero_with_one_line(tmp_path: Path, scurve, capsys) -> None:
    bag = write_mcap_ros2(tmp_path / 'lab.mcap', foreign_streams(scurve))
    assert analyze.main([str(bag), '--out', str(tmp_path / 'out'), '--no-plots']) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert str(bag) in lines[0] and 'none of the topics read' in lines[0]
    for topic in (FORCE, DESIRED, POSITION, OTHER):
        assert topic in lines[0]
    assert not (tmp_path / 'out' / 'analysis.json').exists()


@pytest.mark.parametrize('args, message', [
    (['--frequency-hz', '1'], '--frequency-hz needs --profile'),
    (['--profile', 'sine'], 'needs --frequency-hz'),
    (['--profile', 'scurve', '--frequency-hz', '1'], 'a parameter of --profile sine'),
    (['--profile', 'scurve', '--start-s', '2.0'], 'scurve.end_s'),
    (['--law', 'pid'], "--law 'pid': unknown law"),
    (['--topic', 'speed=/x'], "unknown role 'speed'"),
])
def test_bad_options_are_one_line(tmp_path: Path, args: list[str], message: str, capsys) -> None:
    assert analyze.main([str(tmp_path), *args, '--out', str(tmp_path / 'out')]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines


def test_a_sine_given_on_the_command_line_is_the_paper_case(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    stamps = (BASE_NS + np.arange(2000) * PERIOD_NS).astype(np.int64)
    fd = 0.1 - 0.1 * np.cos(2 * np.pi * np.arange(2000) * 1e-3)
    fm = fd + rng.normal(0, 1e-3, fd.size)
    bag = write_mcap_ros2(tmp_path / 'sine.mcap', [Stream(FORCE, F64, stamps, fm), Stream(DESIRED, W, stamps, fd)])
    rc = analyze.main([str(bag), *REMAPS[:4], '--profile', 'sine', '--frequency-hz', '1', '--law', 'pi',
                       '--out', str(tmp_path / 'out'), '--no-plots', '--no-html'])
    row = json.loads((tmp_path / 'out' / 'analysis.json').read_text())[0]
    e = fd - fm
    assert rc == 0 and row['paper_case'] == 'sine_1hz' and row['paper_e_rms'] == PAPER['sine_1hz']['pi']['e_rms']
    assert row['n'] == fd.size and row['e_rms'] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-12)


@pytest.mark.parametrize('types', [(W, F64, JS, F64), (JS, W, F64, JS), (F64, JS, JS, F64)])
def test_the_fast_reader_equals_rosbags_on_every_accepted_type(tmp_path: Path, types: tuple[str, ...]) -> None:
    """Each role on each type it is read from: the two readers agree value for value, stamps included."""
    rng = np.random.default_rng(0)
    n = 1500
    stamps = (BASE_NS + np.arange(n) * PERIOD_NS + rng.integers(0, 30_000, n)).astype(np.int64)
    topics = {'force': '/a/f', 'desired': '/a/fd', 'position': '/a/x', 'command': '/a/u'}
    streams = [Stream(topic, msgtype, stamps, rng.normal(size=n), rate=rng.normal(size=n) if msgtype == JS else None)
               for topic, msgtype in zip(topics.values(), types, strict=True)]
    bag = write_mcap_ros2(tmp_path / 'types.mcap', streams)
    fast, slow = read_run(bag, topics=topics), read_run(bag, fast=False, topics=topics)
    assert (fast.reader, slow.reader) == ('fast', 'rosbags')
    _same(fast, slow)
    assert fast.types == dict(zip(topics, types, strict=True))
    for role, s in zip(topics, streams, strict=True):
        got = getattr(fast, role)
        assert np.array_equal(got.values, s.values), role
        assert np.array_equal(got.stamps, s.stamps if s.type in (WS, JS) else s.log), role   # no header: log time
    assert np.array_equal(fast.desired_rate.values, streams[1].rate) if types[1] == JS else len(fast.desired_rate) == 0
    headerless = [r for r, t in zip(topics, types, strict=True) if t in (W, F64)]
    assert sorted(n.split(' ')[0] for n in fast.notes if 'log time' in n) == sorted(headerless)


def test_a_type_no_role_reads_is_one_line_naming_the_accepted_ones(tmp_path: Path) -> None:
    stamps = (BASE_NS + np.arange(10) * PERIOD_NS).astype(np.int64)
    bag = write_mcap_ros2(tmp_path / 'lab.mcap', [Stream(FORCE, WS, stamps, np.zeros(10)),
                                                  Stream(DESIRED, W, stamps, np.zeros(10))])
    for fast in (True, False):
        with pytest.raises(BagReadError, match=r'lab.mcap: topic /ati/ft_sensor/wrench has type '
                                               r'geometry_msgs/msg/WrenchStamped; the position is read from '
                                               r'sensor_msgs/msg/JointState, std_msgs/msg/Float64$'):
            read_run(bag, fast=fast, topics={'position': FORCE, 'force': '/none'})


def test_replay_and_export_take_the_remaps(foreign_bag: Path, scurve, tmp_path: Path, capsys) -> None:
    """export reads a role through --topic; replay says in one line that the bag has no command to replay."""
    out = tmp_path / 'force.csv'
    assert export.main([str(foreign_bag), 'force', '--topic', f'force={FORCE}', '--out', str(out)]) == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r['wrench.force.z']) for r in rows] == scurve['measured'].tolist()
    capsys.readouterr()
    assert replay.main([str(foreign_bag), '--law', 'pi', *REMAPS, '--out', str(tmp_path / 'r')]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and 'no sample with force, encoder and command' in lines[0], lines
    assert lines[0].endswith('(no samples on /stage/command; name other topics with --topic ROLE=/TOPIC)')


def _same(a: Any, b: Any) -> None:
    for name in ('force', 'desired', 'desired_rate', 'position', 'velocity', 'command'):
        sa, sb = getattr(a, name), getattr(b, name)
        assert np.array_equal(sa.stamps, sb.stamps), name
        assert np.array_equal(sa.values, sb.values, equal_nan=True), name
    assert (a.status, a.counts, a.meta, a.missing, a.types, a.notes) == (b.status, b.counts, b.meta, b.missing,
                                                                         b.types, b.notes)


def test_compare_takes_the_remaps_and_the_profile(foreign_bag: Path, scurve, tmp_path: Path) -> None:
    from force_analysis import compare

    assert compare.main(['--a', str(foreign_bag), '--b', str(foreign_bag), *REMAPS, '--profile', 'scurve',
                         '--law', 'pi', '--out', str(tmp_path)]) == 0
    (entry,) = json.loads((tmp_path / 'compare.json').read_text())
    assert (entry['law'], entry['case'], entry['e_rms_diff']) == ('pi', 'scurve', 0.0)
    assert entry['e_rms_a'] == pytest.approx(expected(scurve)['e_rms'], rel=1e-12)
