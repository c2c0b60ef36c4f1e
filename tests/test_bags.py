"""Recording to MCAP and the offline analysis of bags (issue 4, first part)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, launch

from ear_force_common import interfaces as itf
from ear_force_recorder.bag import BagError, BagWriter
from force_analysis import analyze
from force_analysis.bags import BagReadError, parse_topic_remaps, read_run
from force_analysis.metrics import error_stats
from force_analysis.runner import run_one
from membrane_sim.plant import PlantParams
from trajectory_server.profiles import SCurve

# scripts/test.sh runs this file in its parallel phase, beside another worker: its graph tests record lockstep runs;
# nothing here times the wall clock (marker parallel_safe).
pytestmark = pytest.mark.parallel_safe


SEED = 7


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    clean_stale_fastdds_shm()
    run_dir = tmp_path_factory.mktemp('run')
    bag_dir = tmp_path_factory.mktemp('bags')
    proc, summary = launch(run_dir, '--mode', 'lockstep', '--law', 'mb_itsmfc', '--seed', str(SEED), '--record',
                           '--bag-dir', str(bag_dir), '--set', 'trajectory_server.scurve.duration_s=2.0')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return Path(summary['bag']), summary


@pytest.mark.ros
def test_lockstep_bag_analysis_equals_the_offline_runner(recorded, tmp_path: Path) -> None:
    """Experiment -> bag -> analyze gives the offline runner's statistics for the same seed (to 1e-9)."""
    bag, _ = recorded
    assert analyze.main([str(bag), '--out', str(tmp_path)]) == 0
    row = json.loads((tmp_path / 'analysis.json').read_text())[0]
    ref = run_one('mb_itsmfc', SCurve(duration_s=2.0), PlantParams.from_file(), seed=SEED)
    expected = error_stats(ref.t_s, ref.error_n, (1.6, 2.0))
    for key in ('e_rms', 'e_max', 'e_std', 'e_sem', 'e_mean_abs'):
        assert row[key] == pytest.approx(getattr(expected, key), abs=1e-9, rel=0), key
    assert row['n'] == expected.n and row['lost_messages'] == 0
    assert (tmp_path / f'{bag.name}_force.png').stat().st_size > 10_000
    assert (tmp_path / f'{bag.name}_state.png').is_file()


@pytest.mark.ros
def test_bag_carries_its_metadata_and_nothing_was_lost(recorded) -> None:
    bag, _ = recorded
    run = read_run(bag)
    meta = run.meta
    assert meta['law'] == 'mb_itsmfc' and meta['law_params']['sigma2'] == 500.0
    assert meta['profile']['profile'] == 'scurve' and meta['profile']['scurve.duration_s'] == 2.0
    assert meta['plant']['stage.damping'] == PlantParams.from_file().stage_damping and meta['seed'] == SEED
    assert len(meta['git_commit']) == 40 and meta['start_time']
    for topic in ('/force/wrench', '/force/desired', '/stage/joint_states', '/stage/command',
                  '/force_controller/state', '/clock'):
        assert run.received[topic] >= 2001, topic
    for topic, count in run.counts.items():
        assert count == run.received[topic], topic          # the bag holds every message received


@pytest.mark.ros
def test_bag_reads_with_rosbags_and_with_mcap(recorded) -> None:
    bag, _ = recorded
    import yaml
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'mcap' and info['version'] >= 8
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.message_count == sum(counts.values()) and counts['/force/wrench'] >= 2001
    mcap_file = next(bag.glob('*.mcap'))
    with mcap_file.open('rb') as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        topics = {ch.topic: ch for ch in summary.channels.values()}
        schemas = {s.name for s in summary.schemas.values()}
        n = sum(1 for _ in r.iter_messages(topics=['/force/wrench']))
    assert n == counts['/force/wrench']
    assert topics['/force/wrench'].message_encoding == 'cdr'
    assert {'geometry_msgs/msg/WrenchStamped', 'sensor_msgs/msg/JointState'} <= schemas


def test_a_bag_written_by_another_tool_reads(tmp_path: Path) -> None:
    """A standard rosbag2 MCAP bag written by plain rosbags (not our recorder), with no run metadata."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    Wrench = ts.types['geometry_msgs/msg/WrenchStamped']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    Vector3 = ts.types['geometry_msgs/msg/Vector3']
    WrenchT = ts.types['geometry_msgs/msg/Wrench']
    bag = tmp_path / 'other'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/force/wrench', 'geometry_msgs/msg/WrenchStamped', typestore=ts)
        for k in range(10):
            msg = Wrench(Header(Time(0, k * 1_000_000), 'tool'), WrenchT(Vector3(0, 0, 0.01 * k), Vector3(0, 0, 0)))
            w.write(conn, k * 1_000_000, ts.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped'))
    run = read_run(bag)
    assert len(run.force) == 10 and run.force[9_000_000] == pytest.approx(0.09)
    assert '/force/desired' in run.missing and run.meta == {}


@pytest.mark.parametrize('fast', [True, False])
def test_a_bag_under_other_topic_names_reads_through_remaps(tmp_path: Path, fast: bool) -> None:
    """--topic force=/ft/wrench: the same stream under another name, on both readers."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    bag = tmp_path / 'renamed'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/ft/wrench', 'geometry_msgs/msg/WrenchStamped', typestore=ts)
        for k in range(5):
            msg = t['geometry_msgs/msg/WrenchStamped'](
                t['std_msgs/msg/Header'](t['builtin_interfaces/msg/Time'](0, k * 1_000_000), 'tool'),
                t['geometry_msgs/msg/Wrench'](t['geometry_msgs/msg/Vector3'](0, 0, 0.02 * k),
                                              t['geometry_msgs/msg/Vector3'](0, 0, 0)))
            w.write(conn, k * 1_000_000, ts.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped'))
    assert len(read_run(bag, fast=fast).force) == 0
    run = read_run(bag, fast=fast, topics=parse_topic_remaps(['force=ft/wrench']))
    assert len(run.force) == 5 and run.force[4_000_000] == pytest.approx(0.08)
    assert '/ft/wrench' not in run.missing and '/force/wrench' not in run.missing
    with pytest.raises(BagReadError, match='two stream roles read one topic'):
        read_run(bag, fast=fast, topics={'force': '/ft/wrench', 'desired': '/ft/wrench'})


@pytest.mark.parametrize('item, message', [('force', 'expected ROLE=/TOPIC'), ('speed=/x', "unknown role 'speed'"),
                                           ('force=', 'expected ROLE=/TOPIC')])
def test_a_bad_topic_remap_is_one_line(item: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_topic_remaps([item])
    with pytest.raises(ValueError, match='remapped twice'):
        parse_topic_remaps(['force=/a', 'force=/b'])


def _same_streams(a, b) -> None:
    import numpy as np

    for name in ('force', 'desired', 'desired_rate', 'position', 'velocity', 'command'):
        sa, sb = getattr(a, name), getattr(b, name)
        assert np.array_equal(sa.stamps, sb.stamps), name
        assert np.array_equal(sa.values, sb.values, equal_nan=True), name
    assert set(a.state) == set(b.state) and np.array_equal(a.state_stamps, b.state_stamps)
    for k in a.state:
        assert np.array_equal(a.state[k], b.state[k], equal_nan=True), k
    assert (a.status, a.counts, a.received, a.meta, a.missing) == (b.status, b.counts, b.received, b.meta, b.missing)


@pytest.mark.ros
def test_fast_reader_equals_rosbags_value_for_value(recorded) -> None:
    """The columnar MCAP path and rosbags' full deserialisation read the same numbers from a recorded run."""
    bag, _ = recorded
    fast, slow = read_run(bag), read_run(bag, fast=False)
    assert (fast.reader, slow.reader) == ('fast', 'rosbags')
    assert len(fast.force) > 1000 and len(fast.state['m_hat']) > 1000
    _same_streams(fast, slow)


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_fast_reader_handles_a_layout_that_varies_and_compression(tmp_path: Path, compression: str) -> None:
    """Messages of one topic with different lengths (frame ids) are decoded one by one, still equal to rosbags."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    bag = tmp_path / 'varied'
    with BagWriter(bag, compression=compression, run_metadata={'mode': 'lockstep'}) as w:
        w.add_topic('/force/wrench', itf.WRENCH.type, itf.WRENCH.qos)
        w.add_topic('/stage/joint_states', itf.JOINT_STATES.type, itf.JOINT_STATES.qos)
        for k in range(3000):
            stamp = T['builtin_interfaces/msg/Time'](k // 1000, (k % 1000) * 1_000_000)
            frame = 'tool' if k < 1500 else 'tool_frame_renamed'
            wrench = T['geometry_msgs/msg/WrenchStamped'](
                T['std_msgs/msg/Header'](stamp, frame),
                T['geometry_msgs/msg/Wrench'](T['geometry_msgs/msg/Vector3'](0, 0, 1e-3 * k),
                                              T['geometry_msgs/msg/Vector3'](0, 0, 0)))
            w.write('/force/wrench', k * 1_000_000, ts.serialize_cdr(wrench, itf.WRENCH.type))
            js = T['sensor_msgs/msg/JointState'](T['std_msgs/msg/Header'](stamp, ''), ['stage'],
                                                 np.array([1e-6 * k]), np.array([2e-6 * k]), np.zeros(0))
            w.write('/stage/joint_states', k * 1_000_000, ts.serialize_cdr(js, itf.JOINT_STATES.type))
            if k % 500 == 0:
                w.flush()                       # several chunks
    fast, slow = read_run(bag), read_run(bag, fast=False)
    assert fast.reader == 'fast'
    _same_streams(fast, slow)
    assert len(fast.force) == 3000 and fast.force[2_999_000_000 // 1000 * 1000] == pytest.approx(2.999)
    assert fast.velocity[1_000_000] == pytest.approx(2e-6)


def test_missing_topics_are_reported_not_a_crash(tmp_path: Path, capsys) -> None:
    bag = tmp_path / 'partial'
    with BagWriter(bag) as w:
        w.add_topic('/force/wrench', itf.WRENCH.type, itf.WRENCH.qos)
    assert analyze.main([str(bag), '--out', str(tmp_path / 'out')]) == 0
    err = capsys.readouterr().err
    assert 'missing topics' in err and '/stage/command' in err
    row = json.loads((tmp_path / 'out' / 'analysis.json').read_text())[0]
    assert 'no aligned samples' in row['stats_error']


def test_bag_writer_refuses_to_overwrite(tmp_path: Path) -> None:
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already, not overwriting'):
        BagWriter(tmp_path / 'exists')
    with pytest.raises(BagError, match="compression = 'lz4' is unknown"):
        BagWriter(tmp_path / 'new', compression='lz4')


def _analyze_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'force_analysis.analyze', *args, '--no-plots'],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize('case', ['missing', 'empty_dir', 'empty_file', 'not_mcap', 'truncated'])
def test_bad_input_gives_one_line_naming_the_file(tmp_path: Path, case: str, recorded_bag_copy: Path) -> None:
    target = {
        'missing': tmp_path / 'nope',
        'empty_dir': tmp_path / 'empty',
        'empty_file': tmp_path / 'empty.mcap',
        'not_mcap': tmp_path / 'text.mcap',
        'truncated': recorded_bag_copy,
    }[case]
    if case == 'empty_dir':
        target.mkdir()
    elif case == 'empty_file':
        target.write_bytes(b'')
    elif case == 'not_mcap':
        target.write_text('this is not a bag\n')
    proc = _analyze_cli(str(target), '--out', str(tmp_path / 'out'))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(target) in lines[0] and 'Traceback' not in proc.stderr, proc.stderr


@pytest.fixture
def recorded_bag_copy(tmp_path: Path) -> Path:
    """A small bag of our own writer, its MCAP cut in half (a crash without recovery)."""
    bag = tmp_path / 'cut'
    with BagWriter(bag, flush_period_s=0.0) as w:
        w.add_topic('/force/wrench', itf.WRENCH.type, itf.WRENCH.qos)
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS2_JAZZY)
        T = ts.types
        for k in range(2000):
            msg = T['geometry_msgs/msg/WrenchStamped'](
                T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](0, k), 'tool'),
                T['geometry_msgs/msg/Wrench'](T['geometry_msgs/msg/Vector3'](0, 0, 0.1),
                                              T['geometry_msgs/msg/Vector3'](0, 0, 0)))
            w.write('/force/wrench', k, ts.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped'))
    mcap_file = next(bag.glob('*.mcap'))
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    shutil.rmtree(tmp_path / 'out', ignore_errors=True)
    return bag


@pytest.mark.ros
def test_export_any_topic_to_csv_and_columns(recorded, tmp_path: Path) -> None:
    from force_analysis import export

    bag, _ = recorded
    out = tmp_path / 'state.csv'
    assert export.main([str(bag), 'force_controller/state', '--out', str(out)]) == 0
    import csv

    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    run = read_run(bag)
    assert len(rows) == run.counts['/force_controller/state']
    assert {'stamp_ns', 'position.e_f_n', 'position.b_hat', 'position.u_v'} <= set(rows[0])
    cols = export.columns(bag, '/force/wrench')
    assert len(cols['wrench.force.z']) == run.counts['/force/wrench']
    assert cols['wrench.force.z'][:5] == [run.force[s] for s in cols['stamp_ns'][:5]]
    assert export.main([str(bag), 'no/such/topic']) == 2


@pytest.mark.ros
def test_compare_a_set_with_itself_finds_no_difference(recorded, tmp_path: Path) -> None:
    from force_analysis import compare

    bag, _ = recorded
    assert compare.main(['--a', str(bag), '--b', str(bag), '--out', str(tmp_path)]) == 0
    entry = json.loads((tmp_path / 'compare.json').read_text())[0]
    assert entry['law'] == 'mb_itsmfc' and entry['case'] == 'scurve'
    assert entry['e_rms_diff'] == 0.0 and entry['p_value'] == pytest.approx(1.0)


def test_analyze_across_runs_gives_table_ii_significance_and_one_html_report(tmp_path: Path) -> None:
    """Two laws x two repeats of the paper's 0.5 Hz sine: Table II rows, Fig. 9 tests, a self-contained HTML page."""
    from ear_force_recorder.benchmark import write_synthetic_bag

    for law, noise in (('aitsmfc', 1e-3), ('pi', 3e-3)):
        for seed in (0, 1):
            write_synthetic_bag(tmp_path / 'bags' / f'{law}_s{seed}', 10.0, law=law, seed=seed, noise_n=noise)
    out = tmp_path / 'out'
    assert analyze.main([str(tmp_path / 'bags'), '--out', str(out)]) == 0
    table = json.loads((out / 'table_ii.json').read_text())
    rows = {r['law']: r for r in table['table']}
    assert set(rows) == {'aitsmfc', 'pi'} and all(r['case'] == 'sine_0.5hz' and r['seeds'] == 2 for r in rows.values())
    assert rows['aitsmfc']['e_rms_n'] == pytest.approx(1e-3, rel=0.05)     # the noise we put in
    assert rows['pi']['e_rms_n'] == pytest.approx(3e-3, rel=0.05)
    assert rows['pi']['paper_e_rms_n'] == 0.0079
    (sig,) = table['significance']
    assert sig['law'] == 'pi' and sig['p_per_sample'] < 1e-6 and 'p_across_runs' in sig
    md = (out / 'analysis.md').read_text()
    assert 'Table II layout over the recorded runs' in md and 'fig9_error_stats.png' in md
    page = (out / 'report.html').read_text()
    assert page.count('data:image/png;base64,') >= 5 and '<table>' in page
    assert 'src="fig' not in page                        # every figure embedded, none linked
    assert (out / 'table_ii.csv').is_file() and (out / 'significance.csv').is_file()


def test_a_bag_with_an_unknown_type_on_a_graph_topic_gives_one_line(tmp_path: Path) -> None:
    """A type this graph does not publish on its topic: one line naming the file, the topic and both types."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg('float64 f\n', 'lab_msgs/msg/Force'))
    bag = tmp_path / 'unknown_type'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/force/wrench', 'lab_msgs/msg/Force', typestore=ts)
        other = w.add_connection('/lab/extra', 'lab_msgs/msg/Force', typestore=ts)   # not ours: ignored
        for k in range(5):
            raw = ts.serialize_cdr(ts.types['lab_msgs/msg/Force'](f=0.1 * k), 'lab_msgs/msg/Force')
            w.write(conn, k, raw)
            w.write(other, k, raw)
    for fast in (True, False):
        with pytest.raises(BagReadError, match=r'unknown_type: .*/force/wrench has type lab_msgs/msg/Force'):
            read_run(bag, fast=fast)
    proc = _analyze_cli(str(bag), '--out', str(tmp_path / 'out'))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and 'geometry_msgs/msg/WrenchStamped' in lines[0], proc.stderr
