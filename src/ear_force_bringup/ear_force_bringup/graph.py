"""A graph profile (config/graph_<profile>.yaml) and the processes that run it.

The profile lists the nodes (package, executable, node name, class for
composition, parameter files) and, per mode, the parameters that make them run
together (lockstep or real time). :class:`Graph` turns that into processes:
one per node (each found through the ament index under ``lib/<pkg>``, as
``ros2 run`` does, or as ``python -m <pkg>.node`` when the workspace is not
built), all nodes in one process (``compose``), or named groups of nodes each in
one process (``groups``, like a component container per group; the nodes in no
group one per process, or all in one with ``compose``). Each process writes its own
log file in the run folder; each gets SIGTERM if the launcher dies
(PR_SET_PDEATHSIG), so a killed launcher leaves no node behind.

Parameters cannot be lost on the way: a profile's mode entry or a ``--set`` for a
node the profile does not run is refused before anything starts
(:meth:`GraphSpec.check_node`); the parameter names are checked by each node at
its start (``ear_force_ros.wiring.check_overrides``), and a node that refuses one
exits with one ``error: ...`` line, which :meth:`Graph.failure_report` reports
as the option or profile entry the value came from.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ear_force_common.interfaces import SUPERVISOR_NODE
from ear_force_common.params import ParamError, find_config, load_ros_params
from ear_force_safety.core import GUARD_NODES, GUARD_PREFIX, guard_overrides

MODES = ('lockstep', 'realtime')


@dataclass(frozen=True)
class NodeEntry:
    """One node of a graph profile."""

    package: str
    executable: str
    node: str
    cls: str
    params: tuple[str, ...]
    stop_first: bool = False
    """Stopped before the other nodes (the safety supervisor: a shutdown must not look like a stall)."""


RECORDER = NodeEntry('ear_force_recorder', 'recorder', 'recorder', 'ear_force_recorder.node:RecorderNode', ())
"""The recorder, added by ``launch --record``."""
LIVE = NodeEntry('ear_force_live', 'live', 'live', 'ear_force_live.node:LiveNode', ())
"""The live view (Foxglove WebSocket), added by ``launch --live``."""


def resolve_profile(graph: str | Path, root: str | Path | None = None) -> tuple[Path, Path]:
    """The graph profile file and the root its relative parameter files hang off.

    ``graph`` as given if it is a file. Else a relative path (``config/graph_sim.yaml``, or the bare name) is
    found like every config file (:func:`~ear_force_common.params.find_config`): after a plain ``colcon build``,
    from any directory, the installed ``share/ear_force_common/config``. ``root`` defaults to the current
    directory for a profile found there, else to the profile's folder's parent (the install's share folder).

    Raises:
        ParamError: no such profile anywhere (the message lists where it looked).
    """
    path = Path(graph)
    if path.is_file() or path.is_absolute():
        return path, Path(root if root is not None else '.').resolve()
    rel = Path(*path.parts[1:]) if path.parts[:1] == ('config',) else path
    found = find_config(str(rel))
    return found, Path(root).resolve() if root is not None else found.parent.parent


@dataclass
class GraphSpec:
    """A graph profile read from YAML."""

    profile: str
    nodes: list[NodeEntry]
    modes: dict[str, dict[str, dict[str, Any]]]
    root: Path
    source: Path | None = None
    """The profile file, to name it in messages."""

    @classmethod
    def from_yaml(cls, path: str | Path, root: str | Path | None = None) -> GraphSpec:
        """Read a profile; relative parameter-file paths are relative to ``root`` (the workspace)."""
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ParamError(f'{path}: cannot read graph profile ({exc})') from None
        try:
            nodes = [NodeEntry(n['package'], n['executable'], n['node'], n['class'], tuple(n.get('params', ())),
                               bool(n.get('stop_first', False))) for n in doc['nodes']]
            modes = {m: dict(v) for m, v in doc['modes'].items()}
        except (KeyError, TypeError) as exc:
            raise ParamError(f'{path}: not a graph profile (missing {exc})') from None
        spec = cls(doc.get('profile', path.stem), nodes, modes, Path(root) if root else path.parent.parent, path)
        for mode, entries in modes.items():
            if mode not in MODES:
                raise ParamError(f'{path}: mode {mode!r} is unknown; allowed: {", ".join(MODES)}')
            for node, values in entries.items():
                spec.check_node(str(node), f'{path}: modes: {mode}: {node}')
                if not isinstance(values, dict) or not all(isinstance(k, str) for k in values):
                    raise ParamError(f'{path}: modes: {mode}: {node}: expected a mapping of parameter names to '
                                     f'values, got {values!r}')
        return spec

    def node_names(self) -> list[str]:
        """The profile's node names, and the recorder's and the live view's (``launch --record``, ``--live``)."""
        return [*(e.node for e in self.nodes), RECORDER.node, LIVE.node]

    def check_node(self, node: str, what: str) -> None:
        """Raise ParamError (``what`` names the option or entry) unless ``node`` is a node of this profile.

        Parameters for a node the graph does not run would be dropped without a word: a misspelt
        node name in ``--set`` or in a profile's ``modes`` is refused before anything starts.
        """
        names = self.node_names()
        if node in names:
            return
        import difflib

        close = difflib.get_close_matches(node, names, n=1)
        hint = f' (did you mean {close[0]!r}?)' if close else ''
        raise ParamError(f'{what}: graph {self.profile} has no node {node!r}{hint}; its nodes: {", ".join(names)}')

    def param_files(self, entry: NodeEntry) -> list[Path]:
        files = [(self.root / p) if not Path(p).is_absolute() else Path(p) for p in entry.params]
        for f in files:
            if not f.is_file():
                raise ParamError(f'graph {self.profile}: parameter file {f} of {entry.node} not found')
        return files


def parse_groups(spec: GraphSpec, values: list[str] | None) -> list[list[str]]:
    """``--group`` values (``'a,b'``) as checked groups (:func:`check_groups`), each in the profile's order (the
    order of its process name)."""
    groups = [[n.strip() for n in v.split(',') if n.strip()] for v in values or []]
    check_groups(spec, groups)
    return [[e.node for e in spec.nodes if e.node in g] for g in groups]


def check_groups(spec: GraphSpec, groups: list[list[str]]) -> None:
    """Raise ParamError unless every group names two or more nodes of the profile, none of them twice."""
    seen: set[str] = set()
    for g in groups:
        what = f'--group {",".join(g)}'
        if len(set(g)) < 2:
            raise ParamError(f'{what}: a group shares one process between two or more nodes')
        for node in g:
            spec.check_node(node, what)
            if node in seen:
                raise ParamError(f'{what}: {node} is in another group too')
            seen.add(node)


def lockstep_readers(spec: GraphSpec, recorder: bool, monitor: bool = True) -> dict[str, int]:
    """Each lockstep writer's ``min_subscribers``: every reader its first sample must reach.

    membrane_sim's force/encoder and the controller's command are read by the controller (or
    membrane_sim), the launcher's monitor, a recorder and the safety supervisor; the desired force by
    the controller, the monitor and a recorder. A writer that starts with fewer matched loses sample 0
    for the others (the monitor then saw every run one sample late). The live view (``live``) reads none
    of them: it reads the controller's view stream, whose readers (a recorder, the live view) are
    :func:`lockstep_view_readers`. ``monitor`` False: an experiment session's monitor, which reads none of them
    (:class:`ear_force_bringup.monitor.Monitor` ``steps_stamps``).
    """
    supervisor = int(any(e.node == 'safety_supervisor' for e in spec.nodes))
    base = 1 + int(monitor) + int(recorder)
    return {'membrane_sim': base + supervisor, 'trajectory_server': base, 'force_controller': base + supervisor}


def lockstep_view_readers(recorder: bool, live: bool) -> dict[str, dict[str, int]]:
    """The lockstep overrides that make force_controller's first step wait for the readers of its view stream
    (force_controller/view: a recorder, the live view), so the bag and the view hold the whole run."""
    n = int(recorder) + int(live)
    return {'force_controller': {'view.min_subscribers': n}} if n else {}


def _executable(entry: NodeEntry) -> list[str]:
    """The command ``ros2 run <package> <executable>`` would run, or ``python -m <package>.node``."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix

        exe = Path(get_package_prefix(entry.package)) / 'lib' / entry.package / entry.executable
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    except (ImportError, PackageNotFoundError):
        pass
    return [sys.executable, '-m', f'{entry.package}.node']


def _die_with_parent() -> None:
    """In the child: get SIGTERM when the launcher dies; own process group (Ctrl-C goes to the launcher)."""
    os.setpgrp()
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)      # PR_SET_PDEATHSIG
    except OSError:
        pass


@dataclass
class Graph:
    """The running processes of one graph profile in one mode."""

    spec: GraphSpec
    mode: str
    run_dir: Path
    compose: bool = False
    executor: str = 'events'
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    standalone: list[NodeEntry] = field(default_factory=list)
    """Nodes that always get their own process (the recorder), started before and stopped after the rest."""
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)
    origins: dict[tuple[str, str], str] = field(default_factory=dict)
    """(node, parameter) -> the option it came from (``--set force_controller.law=pi``), for messages."""
    groups: list[list[str]] = field(default_factory=list)
    """Nodes that share one process each (``--group usm_driver,force_sensor``): the process is named by its nodes
    joined with '+', in the profile's order; checked by :func:`check_groups`."""
    members: dict[str, list[str]] = field(default_factory=dict)
    """Process name -> the nodes it runs."""

    @property
    def overrides_path(self) -> Path:
        """The parameter file the launcher writes for every process (the profile's mode entries and the overrides)."""
        return self.run_dir / 'overrides.yaml'

    def _overrides_file(self) -> Path:
        if self.mode not in self.spec.modes:
            raise ParamError(f'graph {self.spec.profile} has no mode {self.mode!r}; '
                             f'it has: {", ".join(self.spec.modes)}')
        doc: dict[str, Any] = {}
        for entry in [*self.spec.nodes, *self.standalone]:
            values = dict(self.spec.modes[self.mode].get(entry.node, {}))
            values.update(self.overrides.get(entry.node, {}))
            doc[entry.node] = {'ros__parameters': values}
        self._hand_supervisor_limits_to_guards(doc)
        path = self.overrides_path
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path

    def _given(self, entry: NodeEntry, launcher: dict[str, Any]) -> dict[str, Any]:
        """The parameters a node is given: its parameter files in order, then the launcher's entry for it."""
        values: dict[str, Any] = {}
        for f in self.spec.param_files(entry):
            values.update(load_ros_params(f, entry.node))
        values.update(launcher)
        return values

    def _hand_supervisor_limits_to_guards(self, doc: dict[str, Any]) -> None:
        """Every safety value the supervisor is given goes to the drivers' guards too (``safety.<key>``), unless a
        guard is given that key itself (:func:`ear_force_safety.core.guard_overrides`); each such value is named
        by the option or profile entry it came from in a guard's error (:meth:`explain`)."""
        entries = {e.node: e for e in self.spec.nodes}
        supervisor = entries.get(SUPERVISOR_NODE)
        if supervisor is None:
            return
        given = self._given(supervisor, doc[SUPERVISOR_NODE]['ros__parameters'])
        for node in GUARD_NODES:
            if node not in entries:
                continue
            launcher = doc[node]['ros__parameters']
            handed = guard_overrides(given, self._given(entries[node], launcher))
            launcher.update(handed)
            for key in handed:
                origin = self.origins.get((SUPERVISOR_NODE, key[len(GUARD_PREFIX):]))
                if origin is not None:
                    self.origins.setdefault((node, key), origin)

    def start(self) -> None:
        """Start every process (logs in the run folder)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        over = self._overrides_file()
        env = dict(os.environ, EAR_FORCE_EXECUTOR=self.executor, ROS_LOG_DIR=str(self.run_dir / 'ros'),
                   PYTHONUNBUFFERED='1', EAR_FORCE_CONFIG_DIR=str(self.spec.root / 'config'))
        groups: list[tuple[str, list[str], list[Path]]] = []
        for e in self.standalone:
            groups.append((e.node, _executable(e), self.spec.param_files(e)))
            self.members[e.node] = [e.node]

        def composed(name: str, entries: list[NodeEntry]) -> None:
            files = [f for e in entries for f in self.spec.param_files(e)]
            groups.append((name, [sys.executable, '-m', 'ear_force_bringup.compose', *[e.cls for e in entries]], files))
            self.members[name] = [e.node for e in entries]

        check_groups(self.spec, self.groups)
        grouped = {n for g in self.groups for n in g}
        for g in self.groups:
            entries = [e for e in self.spec.nodes if e.node in g]
            composed('+'.join(e.node for e in entries), entries)
        rest = [e for e in self.spec.nodes if e.node not in grouped]
        if self.compose and rest:
            composed('composed', rest)
        else:
            for e in rest:
                groups.append((e.node, _executable(e), self.spec.param_files(e)))
                self.members[e.node] = [e.node]
        for name, cmd, files in groups:
            ros_args = ['--ros-args']
            for f in [*files, over]:
                ros_args += ['--params-file', str(f)]
            log = self.run_dir / f'{name}.log'
            fh = log.open('w')
            fh.write(' '.join([*cmd, *ros_args]) + '\n')
            fh.flush()
            self.procs[name] = subprocess.Popen([*cmd, *ros_args], stdout=fh, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL, env=env, preexec_fn=_die_with_parent)
            self.logs[name] = log

    def failed(self) -> dict[str, int]:
        """Processes that have already exited (name -> exit code); none should while running."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def failure_report(self) -> str:
        """The processes that have exited, each with the one-line error its log ends with (run_nodes' ``error: ...``).

        An error about the launcher's own overrides file names the option or profile entry the value
        came from instead (see :meth:`explain`).
        """
        parts = []
        for name, code in self.failed().items():
            line = self.error_line(name)
            parts.append(f'{name} exited with {code}: {line}' if line else
                         f'{name} exited with {code} (log {self.logs.get(name)})')
        return '; '.join(parts)

    def error_line(self, name: str) -> str:
        """The last ``error: ...`` line of a process's log, explained; '' if there is none."""
        try:
            lines = self.logs[name].read_text(errors='replace').splitlines()
        except (KeyError, OSError):
            return ''
        errors = [line[len('error: '):] for line in lines if line.startswith('error: ')]
        return self.explain(errors[-1]) if errors else ''

    def explain(self, line: str) -> str:
        """A node's one-line error about :attr:`overrides_path`, told as the ``--set`` option or profile entry.

        ``<run>/overrides.yaml: safety_supervisor: unknown parameter 'force_limt_n' ...`` becomes
        ``--set safety_supervisor.force_limt_n=0.1: safety_supervisor: unknown parameter ...``.
        """
        prefix = f'{self.overrides_path}: '
        if not line.startswith(prefix):
            return line
        rest = line[len(prefix):]
        node = rest.split(':', 1)[0].split(' ', 1)[0].strip('/').split('/')[-1]
        mode_entries = self.spec.modes.get(self.mode, {}).get(node, {})
        where = self.spec.source or f'graph {self.spec.profile}'
        candidates = [(key, origin) for (n, key), origin in self.origins.items() if n == node]
        candidates += [(key, f'{where}: modes: {self.mode}') for key in mode_entries
                       if (node, key) not in self.origins]
        for key, origin in sorted(candidates, key=lambda c: -len(c[0])):
            if re.search(rf"(^|[' ]){re.escape(key)}(' | =|'$)", rest.split(': ', 1)[-1]):
                return f'{origin}: {rest}'
        return line

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system) each process has used so far, from /proc (Linux)."""
        tick = os.sysconf('SC_CLK_TCK')
        out = {}
        for name, p in self.procs.items():
            try:
                fields = Path(f'/proc/{p.pid}/stat').read_text().rsplit(')', 1)[1].split()
                out[name] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    def pids(self) -> list[int]:
        return [p.pid for p in self.procs.values()]

    def stop(self, timeout_s: float = 10.0) -> dict[str, int]:
        """Stop the stop_first nodes, then the graph's others one by one, then the standalone ones (a recorder).

        The others go in the reverse of the profile's order (the commander before the actuator: the sim or
        usm_driver sees its commands stop, holds 0 V, and is stopped last), each only once the one before
        has exited. Not all at once: Fast DDS 2.14.5 (the wheels') can livelock a participant's teardown
        when a remote writer goes away at that moment (seen in ~1 of 60 Ctrl-C runs: force_controller's
        main thread spinning in ``DomainParticipant::set_listener`` under ``destroy_node`` with the GIL
        held, its discovery thread in ``onWriterDiscovery`` waiting for the lock; SIGKILL after 13 s).
        Each stop is SIGINT, then SIGTERM, then SIGKILL; returns every exit code.
        """
        last = {e.node for e in self.standalone}
        stop_first = {e.node for e in self.spec.nodes if e.stop_first}
        first = {n for n in self.procs if set(self.members.get(n, [n])) & stop_first}
        self._stop([p for n, p in self.procs.items() if n in first], timeout_s)
        for name in reversed([n for n in self.procs if n not in last and n not in first]):
            self._stop([self.procs[name]], timeout_s)
        self._stop([p for n, p in self.procs.items() if n in last], timeout_s)
        return {n: p.wait() for n, p in self.procs.items()}

    def _stop(self, procs: list[subprocess.Popen], timeout_s: float) -> None:
        for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            alive = [p for p in procs if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)


def recorder_outcome(codes: dict[str, int], open_bag: Path | None) -> int:
    """How a recorder ended: 0 (exit 0), or its exit code when it exited otherwise with every bag closed.

    ``open_bag``: the bag open when it was stopped (None: none; the launcher's recorder always has its one bag).
    ``metadata.yaml`` is written when a bag is closed, never by a recorder stopped before that. A recorder that had
    closed its bags, then hung in its DDS teardown (Fast DDS 2.14.5's participant livelock, see :meth:`Graph.stop`)
    and got SIGTERM, lost nothing: counted, not a failure (the per-node soak of 2026-12-24 had one such recorder in
    each of two runs). Used by the experiment session for its one recorder and by the launcher for ``--record``.

    Raises:
        RuntimeError: the recorder did not exit 0 and the open bag has no metadata.yaml (a lost or partial bag).
    """
    code = codes.get('recorder', 1)
    if code == 0:
        return 0
    if open_bag is not None and not (open_bag / 'metadata.yaml').is_file():
        raise RuntimeError(f'the recorder exited with {codes} before closing {open_bag}')
    return code
