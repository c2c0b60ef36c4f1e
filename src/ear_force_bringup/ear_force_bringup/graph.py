"""A graph profile (config/graph_<profile>.yaml) and the processes that run it.

The profile lists the nodes (package, executable, node name, class for
composition, parameter files) and, per mode, the parameters that make them run
together (lockstep or real time). :class:`Graph` turns that into processes:
one per node (each found through the ament index under ``lib/<pkg>``, as
``ros2 run`` does, or as ``python -m <pkg>.node`` when the workspace is not
built), or all nodes in one process (``compose``). Each process writes its own
log file in the run folder; each gets SIGTERM if the launcher dies
(PR_SET_PDEATHSIG), so a killed launcher leaves no node behind.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ear_force_common.params import ParamError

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


@dataclass
class GraphSpec:
    """A graph profile read from YAML."""

    profile: str
    nodes: list[NodeEntry]
    modes: dict[str, dict[str, dict[str, Any]]]
    root: Path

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
        for mode in modes:
            if mode not in MODES:
                raise ParamError(f'{path}: mode {mode!r} is unknown; allowed: {", ".join(MODES)}')
        return cls(doc.get('profile', path.stem), nodes, modes, Path(root) if root else path.parent.parent)

    def param_files(self, entry: NodeEntry) -> list[Path]:
        files = [(self.root / p) if not Path(p).is_absolute() else Path(p) for p in entry.params]
        for f in files:
            if not f.is_file():
                raise ParamError(f'graph {self.profile}: parameter file {f} of {entry.node} not found')
        return files


def lockstep_readers(spec: GraphSpec, recorder: bool) -> dict[str, int]:
    """Each lockstep writer's ``min_subscribers``: every reader its first sample must reach.

    membrane_sim's force/encoder and the controller's command are read by the controller (or
    membrane_sim), the launcher's monitor, a recorder and the safety supervisor; the desired force by
    the controller, the monitor and a recorder. A writer that starts with fewer matched loses sample 0
    for the others (the monitor then saw every run one sample late).
    """
    supervisor = int(any(e.node == 'safety_supervisor' for e in spec.nodes))
    base = 2 + int(recorder)
    return {'membrane_sim': base + supervisor, 'trajectory_server': base, 'force_controller': base + supervisor}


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

    def _overrides_file(self) -> Path:
        if self.mode not in self.spec.modes:
            raise ParamError(f'graph {self.spec.profile} has no mode {self.mode!r}; '
                             f'it has: {", ".join(self.spec.modes)}')
        doc: dict[str, Any] = {}
        for entry in [*self.spec.nodes, *self.standalone]:
            values = dict(self.spec.modes[self.mode].get(entry.node, {}))
            values.update(self.overrides.get(entry.node, {}))
            doc[entry.node] = {'ros__parameters': values}
        path = self.run_dir / 'overrides.yaml'
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path

    def start(self) -> None:
        """Start every process (logs in the run folder)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        over = self._overrides_file()
        env = dict(os.environ, EAR_FORCE_EXECUTOR=self.executor, ROS_LOG_DIR=str(self.run_dir / 'ros'),
                   PYTHONUNBUFFERED='1', EAR_FORCE_CONFIG_DIR=str(self.spec.root / 'config'))
        groups: list[tuple[str, list[str], list[Path]]] = []
        for e in self.standalone:
            groups.append((e.node, _executable(e), self.spec.param_files(e)))
        if self.compose:
            files = [f for e in self.spec.nodes for f in self.spec.param_files(e)]
            cmd = [sys.executable, '-m', 'ear_force_bringup.compose', *[e.cls for e in self.spec.nodes]]
            groups.append(('composed', cmd, files))
        else:
            for e in self.spec.nodes:
                groups.append((e.node, _executable(e), self.spec.param_files(e)))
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
        """Stop the stop_first nodes, then the graph's others, then the standalone ones (a recorder gets everything).

        Each group gets SIGINT, then SIGTERM, then SIGKILL; returns every exit code.
        """
        last = {e.node for e in self.standalone}
        first = {e.node for e in self.spec.nodes if e.stop_first}
        self._stop([p for n, p in self.procs.items() if n in first], timeout_s)
        self._stop([p for n, p in self.procs.items() if n not in last], timeout_s)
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
