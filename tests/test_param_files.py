"""Parameter files that cannot be wrong silently, and ``use_sim_time`` fixed at start (issue 13).

A typo in a parameter file (a key, a node key), a wrong type, a missing file or bad YAML ends a
node at start with one line naming the file, the node and the key, and exit status 1; the
launcher refuses ``--set`` for a node it does not run and reports a node's one-line error as the
option it came from. ``use_sim_time`` is refused at runtime on every node run_nodes starts.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from ear_force_common.params import ParamError, read_param_file, section_matches
from ear_force_ros.wiring import command_line_overrides, ros_arguments

ROOT = Path(__file__).resolve().parents[1]
UNTIMED = pytest.mark.parallel_safe
"""A node (a process, or built in this one) or the launcher up to its one-line error: nothing timed on the wall clock,
so scripts/test.sh runs it on its parallel workers."""
SAFETY = 'safety_supervisor'


def _file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# -- the pure parts: argument split, sections, node patterns -------------------------------------------

def test_ros_arguments_finds_params_files_and_rules() -> None:
    argv = ['prog', 'positional', '--ros-args', '-r', '__node:=x', '--params-file', 'a.yaml', '-p', 'k:=1',
            '--log-level', 'debug', '--param', 'n:k2:=true', '--', '--params-file', 'not_ros.yaml',
            '--ros-args', '--params-file', 'b.yaml']
    assert ros_arguments(argv) == [('--params-file', 'a.yaml'), ('-p', 'k:=1'), ('-p', 'n:k2:=true'),
                                   ('--params-file', 'b.yaml')]
    assert ros_arguments(['prog', '--params-file', 'outside.yaml']) == []


def test_command_line_overrides_name_file_section_and_rule(tmp_path) -> None:
    f = _file(tmp_path, 'p.yaml', '/**:\n  ros__parameters:\n    use_sim_time: true\n'
                                  f'{SAFETY}:\n  ros__parameters:\n    g: {{a: 1}}\n')
    got = command_line_overrides(['x', '--ros-args', '--params-file', str(f), '-p', f'{SAFETY}:force_limit_n:=0.1'])
    assert [(o.origin, o.section, o.name, o.value) for o in got] == [
        (str(f), '/**', 'use_sim_time', True), (str(f), SAFETY, 'g.a', 1),
        (f'-p {SAFETY}:force_limit_n:=0.1', SAFETY, 'force_limit_n', 0.1)]
    assert all(o.applies_to('/' + SAFETY) for o in got)
    assert not got[1].applies_to('/membrane_sim') and got[0].applies_to('/membrane_sim')


@pytest.mark.parametrize('pattern, fqn, match', [
    ('/**', '/a', True), ('/**', '/ns/a', True), ('a', '/a', True), ('/a', 'a', True), ('/*', '/a', True),
    ('/*', '/ns/a', False), ('/**/a', '/a', True), ('/**/a', '/lab/a', True), ('b', '/a', False),
    ('/ns/*', '/ns/a', True), ('a.b', '/axb', False)])
def test_section_patterns_match_like_rcl(pattern: str, fqn: str, match: bool) -> None:
    assert section_matches(pattern, fqn) is match


def test_read_param_file_sections_and_one_line_errors(tmp_path) -> None:
    nested = _file(tmp_path, 'n.yaml', f'/**:\n  {SAFETY}:\n    ros__parameters:\n      a: 1\n')
    [sec] = read_param_file(nested)
    assert (sec.name, sec.pattern, sec.params) == (f'/**/{SAFETY}', f'/**/{SAFETY}', {'a': 1})
    assert read_param_file(_file(tmp_path, 'empty.yaml', '')) == []
    cases = {'bad.yaml': ('x: [1\n', 'not valid YAML'), 'value.yaml': (f'{SAFETY}:\n  a: 1\n', 'ros__parameters'),
             'list.yaml': ('- a\n', 'not a ROS 2 parameter file')}
    for name, (text, why) in cases.items():
        with pytest.raises(ParamError, match=why) as err:
            read_param_file(_file(tmp_path, name, text))
        assert '\n' not in str(err.value) and name in str(err.value)


# -- a real node started with a bad file: one line, exit 1 ----------------------------------------------

BAD = {
    # case: (file text or None for a missing file, words the one line must hold)
    'typo_key': (f'{SAFETY}:\n  ros__parameters:\n    force_limt_n: 0.10\n',
                 [SAFETY, "unknown parameter 'force_limt_n'", "did you mean 'force_limit_n'"]),
    'misspelt_node_key': ('safety_supervsior:\n  ros__parameters:\n    force_limit_n: 0.10\n',
                          [SAFETY, "'safety_supervsior'", f"did you mean '{SAFETY}'"]),
    'wildcard_typo': ('/**:\n  ros__parameters:\n    check_period_sec: 0.002\n',
                      ['/**', SAFETY, "'check_period_sec'", "did you mean 'check_period_s'"]),
    'wrong_type_number': (f'{SAFETY}:\n  ros__parameters:\n    force_limit_n: "0.1 N"\n',
                          [SAFETY, 'force_limit_n', 'must be a number']),
    'wrong_type_bool': (f'{SAFETY}:\n  ros__parameters:\n    arm_on_first_sample: 3\n',
                        [SAFETY, 'arm_on_first_sample', 'wrong type', 'true or false']),
    'out_of_range': (f'{SAFETY}:\n  ros__parameters:\n    force_limit_n: 5.0\n', [SAFETY, 'force_limit_n', 'outside']),
    'missing_file': (None, ['cannot read parameter file']),
    'bad_yaml': (f'{SAFETY}:\n  ros__parameters:\n    force_limit_n: [0.1\n', ['not valid YAML', 'line']),
    'mixed_list': (f'{SAFETY}:\n  ros__parameters:\n    force_limit_n: [1, a]\n', ['not a ROS 2 parameter file']),
}


@pytest.fixture(scope='module')
def started(tmp_path_factory) -> dict[str, tuple[subprocess.Popen, Path]]:
    """Every case's node process, all started at once (each is about a second of rclpy start-up)."""
    from graph_util import ros_env

    folder = tmp_path_factory.mktemp('param_files')
    procs: dict[str, tuple[subprocess.Popen, Path]] = {}
    for case, (text, _) in BAD.items():
        path = folder / f'{case}.yaml'
        if text is not None:
            path.write_text(text)
        procs[case] = (subprocess.Popen(
            [sys.executable, '-m', 'ear_force_safety.node', '--ros-args', '--params-file', str(path)], env=ros_env(),
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True), path)
    yield procs
    for proc, _ in procs.values():
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.ros
@UNTIMED
@pytest.mark.parametrize('case', list(BAD))
def test_bad_parameter_file_is_one_line_and_exit_1(started, case: str) -> None:
    proc, path = started[case]
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f'{case}: the node did not exit: {proc.communicate()[0]}') from None
    lines = out.splitlines()
    assert proc.returncode == 1, out
    assert len(lines) == 1, f'{case}: want exactly one line, got:\n{out}'
    line = lines[0]
    assert line.startswith(f'error: {path}: '), line
    for word in BAD[case][1]:
        assert word in line, f'{case}: {word!r} not in {line!r}'
    assert 'Traceback' not in out


@pytest.mark.ros
@UNTIMED
def test_good_file_starts_and_stops_on_sigint() -> None:
    """config/safety.yaml (and a -p for a declared parameter) start the supervisor; SIGINT ends it with 0."""
    from graph_util import ros_env

    proc = subprocess.Popen([sys.executable, '-m', 'ear_force_safety.node', '--ros-args', '--params-file',
                             'config/safety.yaml', '-p', 'force_timeout_s:=0.3'], env=ros_env(), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    up = threading.Event()

    def pump() -> None:
        for line in proc.stdout:
            lines.append(line)
            if 'force limit 0.3 N' in line:
                up.set()

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        assert up.wait(60.0), ''.join(lines)
        assert any('force limit 0.3 N' in x and 'force 0.3 s' in x for x in lines), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        reader.join(timeout=10)
        assert proc.returncode == 0, ''.join(lines)
        assert 'error:' not in ''.join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# -- in-process: the checks on built nodes, use_sim_time fixed ------------------------------------------

@pytest.fixture()
def ctx(monkeypatch):
    """A private rclpy Context on this test's own DDS domain (loopback)."""
    import rclpy
    from graph_util import ros_env
    from rclpy.context import Context

    env = ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    yield context
    context.try_shutdown()


@pytest.mark.ros
@UNTIMED
def test_check_overrides_on_built_nodes(ctx, tmp_path) -> None:
    """Programmatic overrides and a params file the process got: an unknown name is refused with a hint."""
    from rclpy.parameter import Parameter

    from ear_force_ros.wiring import check_overrides
    from ear_force_safety.node import SafetySupervisorNode

    node = SafetySupervisorNode(context=ctx, parameter_overrides=[Parameter('forcelimit_n', value=0.1)])
    try:
        with pytest.raises(ParamError, match=r"parameter_overrides: safety_supervisor: unknown parameter "
                                             r"'forcelimit_n' \(did you mean 'force_limit_n'\?\)"):
            check_overrides(node, args=['test'])
    finally:
        node.destroy_node()
    node = SafetySupervisorNode(context=ctx)
    try:
        check_overrides(node, args=['test'])           # nothing given: nothing to refuse
        other = _file(tmp_path, 'other.yaml', 'membrane_sim:\n  ros__parameters:\n    seed: 1\n')
        with pytest.raises(ParamError, match=r"other\.yaml: no section for node safety_supervisor; the file has "
                                             r"'membrane_sim'"):
            check_overrides(node, args=['test', '--ros-args', '--params-file', str(other)])
    finally:
        node.destroy_node()


@pytest.mark.ros
@UNTIMED
def test_use_sim_time_refused_at_runtime(ctx) -> None:
    """start_checks (what run_nodes does for every node, composed ones too) fixes use_sim_time: refused locally and
    through the parameter service, with a reason; the clock stays on wall time. Other parameters are not frozen."""
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from ear_force_ros.wiring import start_checks
    from ear_force_safety.node import SafetySupervisorNode

    sup = SafetySupervisorNode(context=ctx)
    plain = Node('composed_peer', context=ctx)
    plain.declare_parameter('gain', 1.0)
    attacker = Node('attacker', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        # Before the checks, rclpy lets anyone switch the clock (the hole this closes).
        assert plain.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
        assert plain.get_clock().ros_time_is_active
        plain.set_parameters([Parameter('use_sim_time', value=False)])

        start_checks([sup, plain], args=['test'])
        for node in (sup, plain):
            result = node.set_parameters([Parameter('use_sim_time', value=True)])[0]
            assert not result.successful
            assert 'use_sim_time is fixed at start (False)' in result.reason
            assert node.get_parameter('use_sim_time').value is False
            assert not node.get_clock().ros_time_is_active
            assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful   # no change: fine
        assert plain.set_parameters([Parameter('gain', value=2.0)])[0].successful

        for node in (sup, plain, attacker):
            executor.add_node(node)
        client = AsyncParameterClient(attacker, SAFETY)
        deadline = time.monotonic() + 30
        while not client.services_are_ready() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert client.services_are_ready(), 'the supervisor has no parameter services'
        future = client.set_parameters([Parameter('use_sim_time', value=True)])
        executor.spin_until_future_complete(future, timeout_sec=30)
        assert future.done(), 'no answer from the supervisor'
        result: SetParametersResult = future.result().results[0]
        assert not result.successful and 'fixed at start' in result.reason
        assert sup.get_parameter('use_sim_time').value is False and not sup.get_clock().ros_time_is_active
    finally:
        executor.shutdown()
        for node in (sup, plain, attacker):
            node.destroy_node()


# -- the launcher ------------------------------------------------------------------------------------------

def test_launcher_refuses_set_for_a_node_it_does_not_run(tmp_path, capsys) -> None:
    """No process is started: the node name of --set / --at is checked against the profile first."""
    from ear_force_bringup.launch import main

    run_dir = tmp_path / 'run'
    assert main(['--root', str(ROOT), '--run-dir', str(run_dir), '--set', 'safety_supervsior.force_limit_n=0.1']) == 2
    err = capsys.readouterr().err
    assert "--set safety_supervsior.force_limit_n=0.1: graph sim has no node 'safety_supervsior' (did you mean " \
           "'safety_supervisor'?)" in err
    assert main(['--root', str(ROOT), '--run-dir', str(run_dir), '--at', '1:force_controler.law=pi']) == 2
    assert "did you mean 'force_controller'" in capsys.readouterr().err
    assert main(['--root', str(ROOT), '--run-dir', str(run_dir), '--set', 'recorder.compression=zstd']) == 2
    assert 'only with --record' in capsys.readouterr().err
    # --group: nodes of the profile, two or more, none in two groups.
    assert main(['--root', str(ROOT), '--run-dir', str(run_dir), '--group', 'membrane_sim,force_controler']) == 2
    assert "--group membrane_sim,force_controler: graph sim has no node 'force_controler' (did you mean " \
           "'force_controller'?)" in capsys.readouterr().err
    assert main(['--root', str(ROOT), '--run-dir', str(run_dir), '--group', 'membrane_sim']) == 2
    assert 'a group shares one process between two or more nodes' in capsys.readouterr().err
    assert main(['--root', str(ROOT), '--run-dir', str(run_dir), '--group', 'membrane_sim,force_controller',
                 '--group', 'force_controller,trajectory_server']) == 2
    assert 'force_controller is in another group too' in capsys.readouterr().err
    assert not run_dir.exists()


def test_graph_profile_mode_entries_name_its_nodes(tmp_path) -> None:
    from ear_force_bringup.graph import GraphSpec

    text = (ROOT / 'config' / 'graph_sim.yaml').read_text().replace('    membrane_sim: {mode: lockstep',
                                                                    '    membrane_sin: {mode: lockstep')
    profile = _file(tmp_path, 'graph_typo.yaml', text)
    with pytest.raises(ParamError, match=r"graph_typo\.yaml: modes: lockstep: membrane_sin: graph sim has no node "
                                         r"'membrane_sin' \(did you mean 'membrane_sim'\?\)"):
        GraphSpec.from_yaml(profile, root=ROOT)


def test_node_error_about_the_overrides_file_names_the_option(tmp_path) -> None:
    from ear_force_bringup.graph import Graph, GraphSpec

    spec = GraphSpec.from_yaml(ROOT / 'config' / 'graph_sim.yaml', root=ROOT)
    graph = Graph(spec, 'lockstep', tmp_path, origins={(SAFETY, 'force_limt_n'): '--set x.force_limt_n=0.1'})
    over = graph.overrides_path
    line = f"{over}: {SAFETY}: unknown parameter 'force_limt_n' (did you mean 'force_limit_n'?)"
    assert graph.explain(line) == f"--set x.force_limt_n=0.1: {SAFETY}: unknown parameter 'force_limt_n' " \
                                  "(did you mean 'force_limit_n'?)"
    line = f"{over}: {SAFETY}: force_timeout_s = 'x' must be a number [s]"
    assert graph.explain(line).startswith(f'{spec.source}: modes: lockstep: {SAFETY}: force_timeout_s = ')
    assert graph.explain('config/safety.yaml: a: b') == 'config/safety.yaml: a: b'


@pytest.mark.ros
@UNTIMED
def test_launcher_reports_a_nodes_one_line_error(tmp_path) -> None:
    """A typo in --set reaches the node's own check; the launcher names the option and exits 1."""
    from graph_util import launch

    proc, summary = launch(tmp_path / 'run', '--compose', '--set', 'safety_supervisor.force_limt_n=0.1',
                           timeout_s=120)
    want = ("--set safety_supervisor.force_limt_n=0.1: safety_supervisor: unknown parameter 'force_limt_n' "
            "(did you mean 'force_limit_n'?)")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert want in proc.stderr
    assert want in summary['end']
    assert 'Traceback' not in proc.stdout + proc.stderr


def _written(graph) -> dict:
    import yaml

    return {node: entry['ros__parameters'] for node, entry in
            yaml.safe_load(graph._overrides_file().read_text()).items()}


def test_the_supervisors_limits_reach_the_guards(tmp_path) -> None:
    """One limit for the graph: what the supervisor is given (its file, the profile, --set) the driver's guard gets
    as safety.<key>, so it acts on the first sample over it; non-safety keys stay the supervisor's."""
    from ear_force_bringup.graph import Graph, GraphSpec

    spec = GraphSpec.from_yaml(ROOT / 'config' / 'graph_sim.yaml', root=ROOT)
    origin = '--set safety_supervisor.force_limit_n=0.1'
    graph = Graph(spec, 'lockstep', tmp_path, overrides={SAFETY: {'force_limit_n': 0.1}},
                  origins={(SAFETY, 'force_limit_n'): origin})
    sim = _written(graph)['membrane_sim']
    assert sim['safety.force_limit_n'] == 0.1                          # --set
    assert sim['safety.force_timeout_s'] == 0.5                        # the profile's lockstep entry
    assert sim['safety.voltage_limit_v'] == 5.0                        # config/safety.yaml
    assert not {'safety.check_period_s', 'safety.use_sim_time', 'check_period_s'} & set(sim)
    assert _written(graph)[SAFETY]['force_limit_n'] == 0.1
    # A guard's error about a handed value names the option it came from.
    line = f"{graph.overrides_path}: membrane_sim: safety.force_limit_n = 5 must be at most 1 [N]"
    assert graph.explain(line) == f'{origin}: membrane_sim: safety.force_limit_n = 5 must be at most 1 [N]'


def test_a_guards_own_safety_value_wins(tmp_path) -> None:
    from ear_force_bringup.graph import Graph, GraphSpec

    spec = GraphSpec.from_yaml(ROOT / 'config' / 'graph_sim.yaml', root=ROOT)
    graph = Graph(spec, 'realtime', tmp_path, overrides={SAFETY: {'force_limit_n': 0.1, 'command_timeout_s': 0.2},
                                                         'membrane_sim': {'safety.force_limit_n': 0.08}})
    sim = _written(graph)['membrane_sim']
    assert sim['safety.force_limit_n'] == 0.08                         # the guard's own --set
    assert sim['safety.command_timeout_s'] == 0.1                      # the profile's realtime entry for the sim
    assert sim['safety.sample_age_limit_s'] == 2.0


def test_the_hardware_drivers_guard_gets_the_supervisors_limits(tmp_path) -> None:
    """The hardware profile: usm_driver's guard (docs/hardware.md's excitation limits are set once)."""
    from ear_force_bringup.graph import Graph, GraphSpec

    spec = GraphSpec.from_yaml(ROOT / 'config' / 'graph_hardware.yaml', root=ROOT)
    graph = Graph(spec, 'realtime', tmp_path, overrides={SAFETY: {'position_max_m': 0.003,
                                                                  'velocity_limit_m_per_s': 0.03}})
    written = _written(graph)
    assert written['usm_driver']['safety.position_max_m'] == 0.003
    assert written['usm_driver']['safety.velocity_limit_m_per_s'] == 0.03
    assert not any(k.startswith('safety.') for k in written['force_sensor'])


def test_guard_overrides_hands_only_safety_keys_the_guard_lacks() -> None:
    from ear_force_safety.core import guard_overrides

    assert guard_overrides({'force_limit_n': 0.1, 'check_period_s': 0.001, 'use_sim_time': True,
                            'position_max_m': 0.001}, {'safety.position_max_m': 0.0005}) == \
        {'safety.force_limit_n': 0.1}
    assert guard_overrides({}, {}) == {}
