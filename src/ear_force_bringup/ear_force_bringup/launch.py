"""Start the graph, wait until every topic flows, run one experiment to its end, shut down.

Usage::

    python -m ear_force_bringup.launch [--graph config/graph_sim.yaml] [--mode lockstep|realtime]
        [--law aitsmfc] [--set node.param=value ...] [--at T:node.param=value ...]
        [--compose] [--executor events|single] [--seed N] [--run-dir DIR]

Exit status: 0 when the profile finished and every node exited cleanly; 1 when
a node failed, the graph did not come up, or the experiment timed out; 130 on
Ctrl-C (after a clean shutdown). The run folder (default
``log/graph/<date>_<law>_<profile>/``) holds one log per process, the
parameter overrides, ``trace.npz`` (what the launcher saw: stamps, desired
and measured force, position, command) and ``summary.json``.

The launcher's start and stop: the command line (:func:`main`, :func:`build_parser`), the overrides and the
profile it runs, the graph's processes (:mod:`ear_force_bringup.graph`), the operator's calls and the services
that start a run (:func:`operator_call`, :func:`call_service`, :func:`set_params`), the run loop (:func:`run`). The
graph is watched by :class:`ear_force_bringup.monitor.Monitor`; once the graph has stopped,
:mod:`ear_force_bringup.summary` writes the run's trace.npz and summary.json from the monitor's raw streams.
This module imports no analysis (force_analysis).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from std_srvs.srv import Trigger

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError, load_ros_params
from ear_force_common.realtime import LOOP_PRIORITY, OPERATOR_PRIORITY
from ear_force_ros.wiring import STOP, BackgroundExecutor, handle_sigterm, use_discovery_profile
from ear_force_safety import operator
from ear_force_safety.token import TOKEN_ENV, token_path

from .graph import (
    LIVE,
    MODES,
    RECORDER,
    Graph,
    GraphSpec,
    lockstep_readers,
    lockstep_view_readers,
    parse_groups,
    recorder_outcome,
    resolve_profile,
)
from .monitor import Monitor, monitor_realtime


@dataclass
class Scheduled:
    """A parameter change at a time (seconds since the first sample)."""

    at_s: float
    node: str
    name: str
    value: Any
    done: bool = False


def _parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def _parse_set(item: str) -> tuple[str, str, Any]:
    """'node.param=value' -> (node, param, value)."""
    key, sep, value = item.partition('=')
    node, dot, name = key.partition('.')
    if not sep or not dot or not name:
        raise ParamError(f'--set {item!r}: expected node.param=value, e.g. force_controller.law=pi')
    return node, name, _parse_value(value)


def check_set_node(spec: GraphSpec, node: str, what: str, record: bool, live: bool = False) -> None:
    """Refuse (ParamError naming ``what``) an override for a node the graph will not run.

    The parameter names themselves are checked by each node at its start (run_nodes); the
    launcher then reports that node's one-line error as the option it came from.
    """
    spec.check_node(node, what)
    if node == RECORDER.node and not record:
        raise ParamError(f'{what}: the recorder runs only with --record')
    if node == LIVE.node and not live:
        raise ParamError(f'{what}: the live view runs only with --live')


def _parse_at(item: str) -> Scheduled:
    """'T:node.param=value' -> Scheduled."""
    at, sep, rest = item.partition(':')
    try:
        t = float(at)
    except ValueError:
        raise ParamError(f'--at {item!r}: expected T:node.param=value with T in seconds') from None
    node, name, value = _parse_set(rest)
    return Scheduled(t, node, name, value)


def set_params(executor: Any, node: Node, target: str, values: dict[str, Any], timeout_s: float = 5.0) -> str:
    """Set parameters on another node in one call (spinning the caller's executor); '' or the reasons.

    One ``set_parameters`` request for all ``values`` (the node applies them one by one and answers each): the
    experiment session sets a law's dozen gains per cell, and one call per parameter cost 45 ms each on 2 cores
    (0.7 s a cell, 13 s of the main command's 20 cells).
    """
    from rclpy.parameter_client import AsyncParameterClient

    if not values:
        return ''
    clients = _PARAM_CLIENTS.setdefault(id(node), {})
    client = clients.get(target) or clients.setdefault(target, AsyncParameterClient(node, target))
    if not client.wait_for_services(timeout_sec=timeout_s):
        return f'{target} has no parameter services'
    future = client.set_parameters([Parameter(name, value=value) for name, value in values.items()])
    executor.spin_until_future_complete(future, timeout_sec=timeout_s)
    if not future.done():
        return f'{target}: no answer to set {", ".join(values)}'
    results = future.result().results
    if len(values) == 1:
        return '' if results[0].successful else results[0].reason
    return '; '.join(f'{name} = {value!r}: {r.reason}' for (name, value), r in zip(values.items(), results, strict=True)
                     if not r.successful)


_PARAM_CLIENTS: dict[int, dict[str, Any]] = {}


def use_run_token(run_dir: Path) -> Path:
    """The operator token file of this run: ``$EAR_FORCE_OPERATOR_TOKEN`` if set, else ``run_dir/operator_token``.

    Sets the variable for this process and every node it starts; the nodes create the file (mode 0600).
    """
    os.environ.setdefault(TOKEN_ENV, str(Path(run_dir).resolve() / 'operator_token'))
    return token_path()


def operator_call(executor: Any, node: Node, action: Any, graph: Graph | None = None, attempts: int = 3) -> str:
    """An operator action (``operator.enable``, ``operator.reset``) with retries (a dropped DDS answer).

    Raises:
        RuntimeError: refused (the reason), or a node exited.
    """
    why = ''
    for _ in range(attempts):
        ok, why = action(executor, node)
        if ok:
            return why
        if graph is not None and graph.failed():
            raise RuntimeError(f'node exited: {graph.failure_report()}')
        if 'no answer' not in why:
            break
    raise RuntimeError(f'{getattr(action, "__name__", "operator action")} refused: {why}')


@dataclass
class _Run:
    """One launcher run while it goes: the graph, the monitor and its executor, and what the loop keeps."""

    args: argparse.Namespace
    run_dir: Path
    law: str
    profile_params: dict[str, Any]
    end_s: float
    """The profile's duration [s]: the run's last sample is this long after its first."""
    schedule: list[Scheduled]
    bag_path: Path | None
    graph: Graph
    monitor: Monitor
    executor: Any
    t_wall0: float
    first_ns: int | None = None
    """The first force stamp [ns], once the run loop has seen it."""
    cpu_start: dict[str, float] = field(default_factory=dict)
    """The graph's CPU seconds per process at the first sample, and when they were read."""
    cpu_wall0: float = 0.0


def _layout(compose: bool, groups: list[list[str]]) -> str:
    """The processes in words: 'composed in one process', 'one process per node', or the groups."""
    if not groups:
        return 'composed in one process' if compose else 'one process per node'
    rest = 'the others composed in one' if compose else 'the others one per node'
    return 'processes ' + ' | '.join('+'.join(g) for g in groups) + f', {rest}'


def _overrides(spec: GraphSpec, args: argparse.Namespace) -> tuple[dict[str, dict[str, Any]],
                                                                   dict[tuple[str, str], str], list[Scheduled]]:
    """The parameter overrides of --set, --law, --seed (and the lockstep readers), where each came from, and the
    --at schedule; raises ParamError for an override of a node the graph will not run."""
    overrides: dict[str, dict[str, Any]] = {}
    origins: dict[tuple[str, str], str] = {}       # where each override came from, for a node's error
    for item in args.set or []:
        node, name, value = _parse_set(item)
        check_set_node(spec, node, f'--set {item}', bool(args.record), bool(args.live))
        overrides.setdefault(node, {})[name] = value
        origins[(node, name)] = f'--set {item}'
    if args.law:
        overrides.setdefault('force_controller', {})['law'] = args.law
        origins[('force_controller', 'law')] = f'--law {args.law}'
    if args.seed is not None:
        overrides.setdefault('membrane_sim', {})['seed'] = args.seed
        origins[('membrane_sim', 'seed')] = f'--seed {args.seed}'
    schedule = [_parse_at(a) for a in args.at or []]
    for item, sched in zip(args.at or [], schedule, strict=True):
        check_set_node(spec, sched.node, f'--at {item}', bool(args.record), bool(args.live))
    if args.mode == 'lockstep':
        # Every writer waits for all its readers (node, launcher, recorder, supervisor) before the first sample.
        for node, n in lockstep_readers(spec, bool(args.record)).items():
            overrides.setdefault(node, {}).setdefault('min_subscribers', n)
        for node, values in lockstep_view_readers(bool(args.record), bool(args.live)).items():
            for key, n in values.items():
                overrides.setdefault(node, {}).setdefault(key, n)
    return overrides, origins, schedule


def _profile_params(spec: GraphSpec, overrides: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The profile the trajectory_server will run: its parameter file plus our overrides."""
    from trajectory_server.profiles import PROFILE_SCHEMA

    traj_files = [e for e in spec.nodes if e.node == 'trajectory_server']
    profile_params: dict[str, Any] = {}
    for f in spec.param_files(traj_files[0]) if traj_files else []:
        profile_params.update(load_ros_params(f, 'trajectory_server'))
    profile_params.update(overrides.get('trajectory_server', {}))
    return {k: v for k, v in profile_params.items() if k in PROFILE_SCHEMA}


def _standalone(spec: GraphSpec, root: Path, args: argparse.Namespace, run_name: str,
                overrides: dict[str, dict[str, Any]], profile_params: dict[str, Any],
                law: str) -> tuple[Path | None, list[Any]]:
    """The recorder (--record) and the live view (--live): their overrides (added to ``overrides``), the bag's
    path (None without --record) and the standalone entries the graph starts for them."""
    bag_path = None
    standalone = []
    if args.record:
        bag_path = (Path(args.bag_dir) if args.bag_dir else root / 'bags') / run_name
        meta = run_metadata(spec, root, overrides, profile_params, law, args)
        # --compression and --split-* are defaults that a --set recorder.* overrides (an experiment's session
        # settings arrive as --set); the bag's path, metadata and clock are the launcher's own.
        overrides['recorder'] = {'compression': args.compression, 'split_size_mb': float(args.split_size_mb),
                                 'split_duration_s': float(args.split_duration_s),
                                 **overrides.get('recorder', {}),
                                 'bag_path': str(bag_path),
                                 'run_metadata': json.dumps(meta, sort_keys=True, default=str),
                                 'use_sim_time': args.mode == 'lockstep'}
        standalone.append(RECORDER)
    if args.live:
        standalone.append(LIVE)
        overrides['live'] = {'use_sim_time': args.mode == 'lockstep', **overrides.get('live', {})}
        from ear_force_live.channels import LIVE_SCHEMA

        live = {**LIVE_SCHEMA.defaults(), **overrides['live']}
        print(f'[launch] live view: ws://{live["host"]}:{live["port"]} (Foxglove app: '
              'Open connection, Foxglove WebSocket; layout config/foxglove/ear_force_live.json)', flush=True)
    return bag_path, standalone


def run(args: argparse.Namespace) -> int:
    """Run one experiment; returns the exit status."""
    from trajectory_server.profiles import make_profile

    graph_file, root = resolve_profile(args.graph, args.root)
    spec = GraphSpec.from_yaml(graph_file, root=root)
    overrides, origins, schedule = _overrides(spec, args)
    groups = parse_groups(spec, args.group)          # before anything is written or started, as --set's nodes
    profile_params = _profile_params(spec, overrides)
    end_s = make_profile(profile_params).duration_s     # a profile the trajectory_server would refuse: refused here
    law = overrides.get('force_controller', {}).get('law') or _law_from_files(spec)
    stamp = time.strftime('%Y%m%d-%H%M%S')
    run_name = args.name or f'{stamp}_{law}_{profile_params.get("profile", "scurve")}_{args.mode}'
    run_dir = Path(args.run_dir) if args.run_dir else root / 'log' / 'graph' / run_name
    bag_path, standalone = _standalone(spec, root, args, run_name, overrides, profile_params, law)
    token_file = use_run_token(run_dir)
    graph = Graph(spec, args.mode, run_dir, compose=args.compose, executor=args.executor, overrides=overrides,
                  standalone=standalone, origins=origins, groups=groups)
    print(f'[launch] operator token: {token_file} (reset, enable: python -m ear_force_safety.operator --help)',
          flush=True)
    print(f'[launch] {spec.profile} graph, {args.mode}, law {law}, '
          f'{_layout(args.compose, groups)}, '
          f'{args.executor} executor; logs in {run_dir}', flush=True)
    use_discovery_profile()           # before the first participant; the nodes inherit it
    rclpy.init()
    handle_sigterm()
    monitor = Monitor(use_sim_time=(args.mode == 'lockstep'))
    from rclpy.experimental import EventsExecutor

    executor = BackgroundExecutor(EventsExecutor())
    executor.add_node(monitor)
    monitor_realtime(args.mode, args.monitor_priority, args.executor)
    executor.start()       # after the real-time settings: the spin thread inherits them
    t_wall0 = time.monotonic()
    r = _Run(args, run_dir, law, profile_params, end_s, schedule, bag_path, graph, monitor, executor, t_wall0,
             cpu_wall0=t_wall0)
    status, reason = _experiment(r)
    return _finish(r, status, reason)


def _experiment(r: _Run) -> tuple[int, str]:
    """Start the graph, run the profile to its end: the exit status and why the run ended ('' or the reason).

    Whatever happens (an error, Ctrl-C), it returns: the graph is stopped after it (:func:`_finish`).
    """
    try:
        _bring_up(r)
        return _follow(r)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130, 'interrupted'
    except Exception as exc:  # noqa: BLE001 - whatever happens, the graph is stopped after it
        if STOP['requested']:      # an interrupt that surfaced through pybind11
            return 130, 'interrupted'
        if not isinstance(exc, (RuntimeError, ParamError)):
            import traceback

            traceback.print_exc()
        print(f'[launch] ERROR: {exc}', file=sys.stderr, flush=True)
        return 1, str(exc)


def _bring_up(r: _Run) -> None:
    """Start the graph and wait until every topic flows; in real time also wait for the guard to arm, enable the
    controller (operator token), reset it and start the profile. Raises RuntimeError (or KeyboardInterrupt)."""
    args, graph, monitor, executor = r.args, r.graph, r.monitor, r.executor
    graph.start()
    deadline = time.monotonic() + args.startup_timeout_s
    idle = Future()
    ready = (lambda: monitor.matched() and monitor.recorder == 'recording') if args.record else monitor.matched
    if args.mode == 'lockstep':
        call_service(executor, monitor, monitor.sim_start_client, 'membrane_sim/start', args.startup_timeout_s,
                     ready, graph, took_effect=lambda: bool(monitor.force))
    while rclpy.ok() and not STOP['requested'] and not monitor.flowing():
        executor.spin_until_future_complete(idle, timeout_sec=0.1)
        if graph.failed():
            raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
        if time.monotonic() > deadline:
            raise RuntimeError(f'the graph did not come up within {args.startup_timeout_s:g} s')
    if STOP['requested']:
        raise KeyboardInterrupt
    print(f'[launch] every topic flows ({time.monotonic() - r.t_wall0:.1f} s)', flush=True)
    if args.mode == 'realtime':
        # The law from scratch and enabled right at the start: whatever it did to an idle plant while
        # the graph came up (a law with 0 N desired and no contact drifts) is gone. The hardware
        # profile starts the controller disabled, so nothing moves before this point.
        # The actuator's guard passes commands only once it has seen the supervisor's cleared state
        # (stage/armed); a profile started before that ran against 0 V (seen once on the hardware profile).
        while not monitor.armed:
            executor.spin_until_future_complete(idle, timeout_sec=0.05)
            if graph.failed():
                raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
            if monitor.safety:               # tripped before the run: latched, the guard cannot arm without a reset
                raise RuntimeError(f'safety trip: {monitor.safety}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the stage guard did not arm within {args.startup_timeout_s:g} s (see '
                                   'membrane_sim/usm_driver diagnostics: arm_state)')
        # Once enabled, the law acts on 0 N desired until the profile starts, so the reset and the start must follow
        # the enable at once: their services are matched (and the graph ready) before the enable. Waited for after
        # it, on the fake NI rig under load (2026-12-24), the reset came 1.4 s after the enable: the law meanwhile
        # drove the stage 1.6 mm off the membrane and the run's e_rms was 54 times the offline one.
        await_ready(executor, graph, lambda: (ready() and monitor.ctrl_reset_client.service_is_ready()
                                              and monitor.start_client.service_is_ready()),
                    'force_controller/reset and trajectory_server/start', args.startup_timeout_s)
        t_enable = time.monotonic()
        operator_call(executor, monitor, operator.enable, graph)
        call_service(executor, monitor, monitor.ctrl_reset_client, 'force_controller/reset', args.startup_timeout_s,
                     ready, graph, took_effect=lambda: False)     # after enable: fresh, not a handover from 0 V
        call_service(executor, monitor, monitor.start_client, 'trajectory_server/start', args.startup_timeout_s,
                     ready, graph, took_effect=lambda: monitor.status == 'running')
        print(f'[launch] enabled, reset and started in {(time.monotonic() - t_enable) * 1e3:.0f} ms', flush=True)


def _follow(r: _Run) -> tuple[int, str]:
    """Follow the running profile to its end, applying the --at schedule: (0, 'finished'), (1, 'stopped'), or
    (130, 'interrupted') when rclpy shut down or a stop was requested. Raises RuntimeError on a trip, a
    foreign writer of the controller's state, a node's exit, the executor's end or the timeout."""
    args, graph, monitor, executor = r.args, r.graph, r.monitor, r.executor
    idle = Future()
    deadline = time.monotonic() + args.timeout_s
    while rclpy.ok() and not STOP['requested']:
        executor.spin_until_future_complete(idle, timeout_sec=0.05)
        if r.first_ns is None and monitor.first_force_ns is not None:
            r.first_ns = monitor.first_force_ns
            r.cpu_start, r.cpu_wall0 = graph.cpu_seconds(), time.monotonic()
        for item in r.schedule:
            if not item.done and r.first_ns is not None and (monitor.latest_ns - r.first_ns) * 1e-9 >= item.at_s:
                item.done = True
                if (item.node, item.name, item.value) == (itf.COMMANDER_NODE, 'enabled', True):
                    ok, why = operator.enable(executor, monitor)      # enabling needs the operator token
                    why = '' if ok else why
                else:
                    why = set_params(executor, monitor, item.node, {item.name: item.value})
                print(f'[launch] t = {item.at_s:g} s: {item.node}.{item.name} = {item.value!r}'
                      f'{" rejected: " + why if why else ""}', flush=True)
        if monitor.safety:
            raise RuntimeError(f'safety trip: {monitor.safety}')
        foreign = monitor.foreign_state_writers()
        if foreign:
            raise RuntimeError(f'another writer on {itf.CONTROLLER_STATE.recorded} ({foreign}): the run\'s trace '
                               'would not be the controller\'s; stopped')
        if monitor.status in ('finished', 'stopped'):
            status = 0 if monitor.status == 'finished' else 1
            reason = monitor.status
            _drain_to(executor, monitor, r.first_ns, r.end_s)
            if monitor.safety:        # a trip while the graph still ran (2026-12-23: force_limit 0.3 s after)
                raise RuntimeError(f'safety trip: {monitor.safety} (after the profile was {monitor.status})')
            return status, reason
        if graph.failed():
            raise RuntimeError(f'node exited during the run: {graph.failure_report()}')
        if not executor.running():
            raise RuntimeError(f'the launcher\'s executor stopped: {executor.error!r}')
        if time.monotonic() > deadline:
            raise RuntimeError(f'the experiment did not finish within {args.timeout_s:g} s')
    return 130, 'interrupted'


def _stop_graph(r: _Run) -> dict[str, int]:
    """Drain what is still queued (not after Ctrl-C), freeze the monitor's trace, stop the graph and the
    monitor's executor; returns the nodes' exit codes."""
    with contextlib.suppress(KeyboardInterrupt):
        r.executor.spin_until_future_complete(Future(), timeout_sec=0.2)
    r.monitor.frozen = True
    codes = r.graph.stop()
    if not r.executor.stop():
        print('[launch] warning: the monitor was still reading its backlog 5 s after the graph stopped; '
              'its trace may end early', file=sys.stderr, flush=True)
    r.executor.remove_node(r.monitor)
    return codes


def failed_nodes(codes: dict[str, int], bag: Path | None) -> dict[str, int]:
    """The nodes whose exit fails the run: every non-zero exit, except a recorder's after it closed ``bag``
    (:func:`ear_force_bringup.graph.recorder_outcome`: stopped in its DDS teardown, the bag complete; said once)."""
    bad = {n: c for n, c in codes.items() if c != 0}
    if RECORDER.node in bad and bag is not None:
        try:
            recorder_outcome(codes, bag)
        except RuntimeError:
            return bad                      # no metadata.yaml: a lost or partial bag, a failed run
        print(f'[launch] the recorder exited {codes[RECORDER.node]} after closing {bag} (stopped in its DDS '
              'teardown; the bag is complete)', flush=True)
        del bad[RECORDER.node]
    return bad


def _finish(r: _Run, status: int, reason: str) -> int:
    """Stop the graph (after a trip once the controller said it is off), write the run's trace.npz and
    summary.json (:mod:`ear_force_bringup.summary`), print the summary; returns the exit status."""
    monitor, graph = r.monitor, r.graph
    off_after_trip_s = _await_controller_off(r.executor, monitor) if monitor.safety and status != 130 else None
    cpu_end = graph.cpu_seconds()
    try:
        topics = {name: types for name, types in monitor.get_topic_names_and_types()}
    except Exception:  # noqa: BLE001 - after Ctrl-C the context may be gone already
        topics = {}
    wall = time.monotonic() - r.t_wall0
    run_wall = time.monotonic() - monitor.first_wall if monitor.first_wall is not None else wall
    codes = _stop_graph(r)
    streams, timing, window, received = monitor.raw_streams(), monitor.timing(), monitor.window(), monitor.received()
    monitor.destroy_node()
    rclpy.try_shutdown()
    bad = failed_nodes(codes, r.bag_path)
    if bad and status == 0:
        status, reason = 1, f'node exit codes {bad}'
    if bad:
        print(f'[launch] node exit codes: {codes} (logs: {r.run_dir})', file=sys.stderr, flush=True)
    # The analysis only now, with the graph stopped, and through the trace file (summary's docstring).
    from . import summary

    trace = summary.write_trace(r.run_dir / summary.TRACE_FILE, streams)
    # A finished profile's trace runs to its end: short of it, the monitor lost the last samples (_drain_to gave up).
    short = summary.short_of_end(trace, r.end_s) if reason == 'finished' else 0
    lost = summary.lost_in_lockstep(r.args.mode, summary.missing_samples(trace), short)
    bag_missing, bag_lost = summary.bag_lost_in_lockstep(r.args.mode, r.bag_path, trace)
    for why in (lost, bag_lost):
        if why:
            print(f'[launch] error: {why}', file=sys.stderr, flush=True)
            if status == 0:
                status, reason = 1, why
    span = max(time.monotonic() - r.cpu_wall0, 1e-9) if r.cpu_start else 0.0
    cpu_percent = ({n: 100.0 * (cpu_end.get(n, 0.0) - r.cpu_start.get(n, 0.0)) / span for n in r.cpu_start}
                   if r.cpu_start and span else None)
    args = r.args
    observed = summary.Observed(
        law=r.law, profile=r.profile_params, mode=args.mode, compose=args.compose, executor=args.executor,
        wall_time_s=run_wall, total_wall_time_s=wall, end=reason, exit_codes=codes, topics=topics,
        bag=str(r.bag_path) if r.bag_path else None, pids=graph.pids(), cpu_percent=cpu_percent, timing=timing,
        profile_window=window, received=received, skipped=dict(monitor.skipped),
        controller_off_after_trip_s=off_after_trip_s, processes=dict(graph.members), profile_end_s=r.end_s,
        bag_missing=bag_missing)
    summary.print_summary(summary.write_summary(r.run_dir, observed))
    if r.bag_path:
        print(f'[launch] bag: {r.bag_path}', flush=True)
    print(f'[launch] {reason or "done"}; exit {status}; run folder {r.run_dir}', flush=True)
    return status


def await_ready(executor: Any, graph: Graph, ready: Any, what: str, timeout_s: float) -> None:
    """Spin ``executor`` until ``ready()``; raise RuntimeError after ``timeout_s`` or when a node exited."""
    idle = Future()
    deadline = time.monotonic() + timeout_s
    while not ready():
        if STOP['requested']:
            raise KeyboardInterrupt
        executor.spin_until_future_complete(idle, timeout_sec=0.05)
        if graph.failed():
            raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
        if time.monotonic() > deadline:
            raise RuntimeError(f'{what}: the graph was not matched within {timeout_s:g} s')


def call_service(executor: Any, monitor: Monitor, client: Any, what: str, timeout_s: float, ready: Any,
          graph: Graph, took_effect: Any, request: Any = None) -> None:
    """Wait for ``ready()`` and the service, call it (std_srvs/Trigger, or ``request``), and insist on success.

    A DDS service can drop its response when the client's reply reader is not matched yet
    ("failed to send response (timeout)", seen once in 50 runs), so the call also counts as
    answered once ``took_effect()`` shows its effect (data flowing, a status change).
    """
    await_ready(executor, graph, lambda: ready() and client.service_is_ready(), what, timeout_s)
    idle = Future()
    future = client.call_async(request if request is not None else Trigger.Request())
    deadline = time.monotonic() + 10.0
    # A node that exits meanwhile (its start checks refused a parameter after its services were up) ends the wait:
    # its own one-line error is the answer, at once rather than after the 10 s.
    while not future.done() and not took_effect() and not graph.failed() and time.monotonic() < deadline:
        executor.spin_until_future_complete(future, timeout_sec=0.05)
    failed = ''
    if future.done() and not future.result().success:
        failed = f'{what} failed: {future.result().message}'
    elif not future.done() and not took_effect():
        failed = f'{what} failed: no answer and no effect within 10 s'
    if failed:
        # A node that refused its start (a parameter typo, say) may have answered on its way out: its own
        # one-line error is the reason, not the failed call.
        deadline = time.monotonic() + 2.0
        while not graph.failed() and time.monotonic() < deadline:
            executor.spin_until_future_complete(idle, timeout_sec=0.05)
        if graph.failed():
            raise RuntimeError(f'node exited during start-up: {graph.failure_report()}')
        raise RuntimeError(failed)


TRIP_OFF_WAIT_S = 5.0
"""After a safety trip the graph is stopped once the controller has said it is disabled (force_controller/enabled
false), or after this long. The actuator's guard holds 0 V from the trip on whatever the controller does; the
controller's own disable is the second layer, and stopping it first left it unsaid: on a saturated machine its
executor reached the trip 0.5 s after the supervisor, behind its input backlog (CI, 2026-12-23)."""


def _await_controller_off(executor: Any, monitor: Monitor, limit_s: float = TRIP_OFF_WAIT_S) -> float | None:
    """Spin until the controller reports disabled; the wait [s], or None (warned) if it did not within ``limit_s``."""
    t0 = time.monotonic()
    idle = Future()
    with contextlib.suppress(KeyboardInterrupt):
        while monitor.controller_enabled is not False and time.monotonic() - t0 < limit_s and rclpy.ok():
            if STOP['requested'] or not executor.running():
                break
            executor.spin_until_future_complete(idle, timeout_sec=0.05)
    if monitor.controller_enabled is False:
        return time.monotonic() - t0
    print(f'[launch] warning: the controller had not reported disabled {time.monotonic() - t0:.1f} s after the '
          'safety trip (the guard holds 0 V regardless); stopping the graph', file=sys.stderr, flush=True)
    return None


def _drain_to(executor: Any, monitor: Monitor, first_ns: int | None, end_s: float, limit_s: float = 2.0) -> None:
    """After 'finished', keep reading until the command for the profile's last sample is in, and every other trace
    stream has come as far (Monitor.drained_to); at most ``limit_s``."""
    if first_ns is None:
        return
    end_ns = first_ns + int(round(end_s * 1e9))
    deadline = time.monotonic() + limit_s
    idle = Future()
    while (time.monotonic() < deadline and rclpy.ok()
           and (monitor.latest_command_ns < end_ns or not monitor.drained_to(end_ns))):
        executor.spin_until_future_complete(idle, timeout_sec=0.02)


def run_metadata(spec: GraphSpec, root: Path, overrides: dict[str, dict[str, Any]],
                 profile_params: dict[str, Any], law: str, args: argparse.Namespace) -> dict[str, Any]:
    """What a bag needs to be read without the lab notebook: law and parameters, profile, plant, commit."""
    import subprocess

    from force_controller.laws import law_params_from_ros, law_schema
    from membrane_sim.plant import PLANT_GROUPS, PlantParams

    def files_of(node: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for e in spec.nodes:
            if e.node == node:
                for f in spec.param_files(e):
                    out.update(load_ros_params(f, node))
        out.update(overrides.get(node, {}))
        return out

    ctrl = files_of('force_controller')
    law_params = law_schema(law).resolve(law_params_from_ros(ctrl, law))
    nodes = {e.node for e in spec.nodes}
    sim = files_of('membrane_sim')
    if 'membrane_sim' in nodes:
        plant_over = {k: v for k, v in sim.items() if k.split('.', 1)[0] in PLANT_GROUPS}
        plant: dict[str, Any] | None = PlantParams.from_file(overrides=plant_over).as_flat()
        hardware: Any = 'simulation (membrane_sim)'
    else:
        # The hardware's identity as configured: the drivers' parameters (backend, device, axis,
        # calibration file) and the calibration itself. The drivers log *IDN? and the unit's serial.
        plant = None
        hardware = {n: files_of(n) for n in ('usm_driver', 'force_sensor') if n in nodes}
        cal = hardware.get('force_sensor', {}).get('calibration_file')
        if cal:
            try:
                from ear_force_common.params import find_config

                hardware['force_sensor_calibration'] = yaml.safe_load(find_config(cal).read_text())
            except (OSError, ParamError, yaml.YAMLError) as exc:
                hardware['force_sensor_calibration'] = f'unreadable: {exc}'
    try:
        commit = subprocess.run(['git', '-C', str(root), 'rev-parse', 'HEAD'], capture_output=True, text=True,
                                timeout=5).stdout.strip() or 'unknown'
        dirty = bool(subprocess.run(['git', '-C', str(root), 'status', '--porcelain', '--untracked-files=no'],
                                    capture_output=True, text=True, timeout=5).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = 'unknown', False
    return {'law': law, 'law_params': law_params, 'profile': profile_params, 'plant': plant,
            'seed': sim.get('seed', 0), 'mode': args.mode, 'compose': args.compose, 'executor': args.executor,
            'groups': parse_groups(spec, getattr(args, 'group', None)), 'graph': spec.profile,
            'git_commit': commit, 'git_dirty': dirty,
            'start_time': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'hardware': hardware}


def _law_from_files(spec: GraphSpec) -> str:
    for e in spec.nodes:
        if e.node == 'force_controller':
            for f in spec.param_files(e):
                law = load_ros_params(f, 'force_controller').get('law')
                if law:
                    return str(law)
    return 'aitsmfc'



def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='launch_graph', description=__doc__.split('\n')[0])
    ap.add_argument('--graph', default='config/graph_sim.yaml', help='graph profile (default: sim)')
    ap.add_argument('--root', help='workspace root (relative paths in the profile; default: the current directory, '
                    'or for a profile found in the installed share/ear_force_common/config, that share folder)')
    ap.add_argument('--mode', choices=MODES, default='lockstep')
    ap.add_argument('--law', help='force_controller law (pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc)')
    ap.add_argument('--seed', type=int, help='membrane_sim noise seed')
    ap.add_argument('--monitor-priority', type=int, default=OPERATOR_PRIORITY, choices=range(0, 99), metavar='0-98',
                    help=f'SCHED_FIFO priority of the launcher\'s monitor in real time (default {OPERATOR_PRIORITY}, '
                    f'the 1 kHz nodes\' {LOOP_PRIORITY}: Ctrl-C and a trip end the run on a loaded machine too; 0: '
                    'the default scheduler, for a graph run with realtime.priority 0)')
    ap.add_argument('--set', action='append', metavar='NODE.PARAM=VALUE', help='a parameter override')
    ap.add_argument('--at', action='append', metavar='T:NODE.PARAM=VALUE',
                    help='change a parameter T seconds into the run (e.g. 2.0:force_controller.law=pi)')
    ap.add_argument('--compose', action='store_true', help='all nodes in one process, one executor (with --group: '
                    'all nodes in no group)')
    ap.add_argument('--group', action='append', metavar='NODE,NODE[,...]',
                    help='these nodes in one process, one executor (repeatable; e.g. the drivers: '
                    'usm_driver,force_sensor); the others one per process, or composed with --compose')
    ap.add_argument('--executor', choices=('events', 'single'), default='events')
    ap.add_argument('--run-dir', help='run folder (default log/graph/<date>_<law>_<profile>_<mode>)')
    ap.add_argument('--record', action='store_true', help='record every topic to an MCAP bag')
    ap.add_argument('--live', action='store_true',
                    help='serve the run to the Foxglove app on ws://127.0.0.1:8765 (ear_force_live; --set '
                         'live.port=N, live.rate_hz=R, live.host=ADDR)')
    ap.add_argument('--name', help='run name: the bag and the run folder (default <date>_<law>_<profile>_<mode>)')
    ap.add_argument('--bag-dir', help='where bags go (default bags/); the bag is named like the run folder')
    ap.add_argument('--compression', choices=('none', 'zstd'), default='none', help='MCAP chunk compression')
    ap.add_argument('--split-size-mb', type=float, default=0.0, help='with --record: a new bag file every N MB')
    ap.add_argument('--split-duration-s', type=float, default=0.0, help='with --record: a new bag file every N s')
    ap.add_argument('--startup-timeout-s', type=float, default=60.0)
    ap.add_argument('--timeout-s', type=float, default=600.0, help='wall-time limit of the experiment')
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except ParamError as exc:
        print(f'launch_graph: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
