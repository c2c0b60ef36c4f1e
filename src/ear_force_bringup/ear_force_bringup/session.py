"""Run a matrix of cells against ONE running graph: the experiment runner's default.

The graph (membrane_sim, trajectory_server, force_controller) is started once.
For each cell the session, through the nodes' own parameters and services:

1. sets the controller's ``law`` and every parameter of that law (the
   parameter files' values with the cell's gains on top, so nothing of an
   earlier cell's gains stays behind);
2. sets every profile parameter of the trajectory_server the same way, and
   membrane_sim's ``seed``;
3. opens the cell's bag on the session's one recorder (``switchable``, started with the graph; the operator
   token, run metadata from :func:`ear_force_bringup.launch.run_metadata`) and waits until it records;
4. calls ``membrane_sim/reset`` (a fresh plant at rest; in lockstep this
   pauses the simulation), enables the controller with the operator token
   (:mod:`ear_force_safety.operator`; after a trip in an earlier cell it first
   resets the supervisor with it) and calls ``force_controller/reset`` (the
   law from scratch);
5. calls ``trajectory_server/start`` and, in lockstep, ``membrane_sim/start``;
6. waits for ``finished`` and the command for the profile's last sample;
7. lockstep: ``membrane_sim/reset`` pauses the simulation at once; disables the controller; closes the bag once
   the recorder holds the newest step the session's monitor heard (``close_after``: lockstep the controller's
   state, real time its commands; a count of what arrived, no wait), and checks it is complete.

One recorder for the session instead of one process per cell: starting a recorder took 1.6-3.5 s of each
cell's 8.6 s (2 cores, 2026-12-24), its discovery on top of the running graph.

In lockstep a cell is then the same run as on a fresh graph, and as the
offline runner's for its seed, bit for bit (``tests/test_experiment.py``
checks it): the plant, the law and the profile all start from scratch on the
same sample. In real time the plant is replaced while time runs on, so a cell
starts from rest but not on a chosen sample.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.task import Future
from std_srvs.srv import SetBool, Trigger

from ear_force_common import interfaces as itf
from ear_force_common.params import load_ros_params
from ear_force_common.realtime import OPERATOR_PRIORITY
from ear_force_ros.wiring import STOP, BackgroundExecutor, handle_sigterm, use_discovery_profile
from ear_force_safety import operator

from .graph import LIVE, RECORDER, Graph, GraphSpec, lockstep_readers, lockstep_view_readers, recorder_outcome
from .launch import call_service, operator_call, run_metadata, set_params, use_run_token
from .monitor import Monitor, monitor_realtime

WAIT_S = 60.0


class Session:
    """One running graph and the launcher's monitor node, driven cell by cell."""

    def __init__(self, spec: GraphSpec, mode: str, run_dir: Path, compose: bool = False, executor: str = 'events',
                 base_overrides: dict[str, dict[str, Any]] | None = None, live: bool = False) -> None:
        self.spec, self.mode, self.run_dir = spec, mode, run_dir
        self.token_file = use_run_token(run_dir)       # reset and enable need it (ear_force_safety.operator)
        self.args = argparse.Namespace(mode=mode, compose=compose, executor=executor)
        over = {k: dict(v) for k, v in (base_overrides or {}).items()}
        over.setdefault('trajectory_server', {})['autostart'] = False
        if mode == 'lockstep':
            # Readers of every stream: the node, the session's recorder, the supervisor (this monitor reads only the
            # controller's state: Monitor steps_stamps).
            for node, n in lockstep_readers(spec, recorder=True, monitor=False).items():
                over.setdefault(node, {}).setdefault('min_subscribers', n)
            for node, values in lockstep_view_readers(recorder=True, live=live).items():
                for key, n in values.items():
                    over.setdefault(node, {}).setdefault(key, n)
        if live:                                       # the live view for the whole session (experiment --live)
            over['live'] = {'use_sim_time': mode == 'lockstep', **over.get('live', {})}
        self.overrides = over
        self.graph = Graph(spec, mode, run_dir, compose=compose, executor=executor, overrides=over,
                           standalone=[LIVE] if live else [])
        self.recorder: Graph | None = None
        """The session's recorder (``switchable``), started with the graph; each cell opens and closes a bag."""
        self._bag: Path | None = None                   # the open bag
        self.monitor: Monitor | None = None
        self.executor: Any = None
        self.clients: dict[str, Any] = {}
        self.recorder_teardown = 0
        """The recorder's exit code when it was stopped in its DDS teardown after closing every bag (0: none)."""

    def files_of(self, node: str) -> dict[str, Any]:
        """A node's parameters as its parameter files give them (before any cell changes them)."""
        out: dict[str, Any] = {}
        for e in self.spec.nodes:
            if e.node == node:
                for f in self.spec.param_files(e):
                    out.update(load_ros_params(f, node))
        return out

    # -- life cycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the graph and wait until every node is there (lockstep: not stepping yet)."""
        from rclpy.experimental import EventsExecutor

        use_discovery_profile()       # before the first participant; the nodes inherit it
        rclpy.init()
        handle_sigterm()
        # Lockstep: the controller's state only, raw (Monitor steps_stamps; no writer waits for it). Real time: the
        # commands only (monitor.LIGHT_MONITOR). The session's recorder keeps the streams.
        lockstep = self.mode == 'lockstep'
        self.monitor = Monitor(use_sim_time=lockstep, streams=lockstep, steps_stamps=lockstep)
        from rclpy.logging import LoggingSeverity

        self.monitor.get_logger().set_level(LoggingSeverity.WARN)      # the progress bar says what runs
        # In a thread of its own, as the launcher's: a main-thread EventsExecutor that fell behind the 1 kHz
        # streams never returned from a 0.05 s spin (it looks at its timeout only with an empty queue), and a
        # 30-minute soak's first cell hung 2 minutes in its trajectory_server/start call while the enabled law
        # wound the idle stage back into position_min.
        self.executor = BackgroundExecutor(EventsExecutor())
        self.executor.add_node(self.monitor)
        monitor_realtime(self.mode, OPERATOR_PRIORITY, self.args.executor, tag='session')
        self.executor.start()
        self.sim = any(e.node == 'membrane_sim' for e in self.spec.nodes)
        if self.mode == 'lockstep' and not self.sim:
            raise RuntimeError(f'graph {self.spec.profile}: lockstep needs membrane_sim')
        for name in ((itf.SRV_SIM_RESET,) if self.sim else ()) + (itf.SRV_CTRL_RESET, itf.SRV_TRAJ_STOP):
            self.clients[name] = self.monitor.create_client(Trigger, name)
        self.clients[itf.SRV_ENABLE] = self.monitor.create_client(SetBool, itf.SRV_ENABLE)
        self.graph.start()
        deadline = time.monotonic() + WAIT_S
        while not (self.monitor.matched() and all(c.service_is_ready() for c in self.clients.values())
                   and self.monitor.start_client.service_is_ready()):
            self._spin(0.05)
            if self.graph.failed():
                raise RuntimeError(f'node exited during start-up: {self.graph.failure_report()}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the graph did not come up within {WAIT_S:g} s')
        self._start_recorder()

    def _start_recorder(self) -> None:
        """The session's recorder, with no bag open until a cell opens one; waits until it has every stream."""
        rec_over = {'recorder': {**self.overrides.get('recorder', {}),      # --set recorder.split_duration_s=60 ...
                                 'switchable': True, 'bag_path': '', 'use_sim_time': self.mode == 'lockstep'}}
        empty = GraphSpec(self.spec.profile, [], self.spec.modes, self.spec.root)
        self.recorder = Graph(empty, self.mode, self.run_dir / 'recorder', overrides=rec_over, standalone=[RECORDER])
        self.recorder.start()
        self._await_recorder('ready: ')                 # every stream's writer found; no bag open

    def stop(self) -> dict[str, int]:
        """Stop the recorder (it closes a bag left open), then the graph; returns the exit codes."""
        codes: dict[str, int] = {}
        if self.recorder is not None:
            rec = self.recorder.stop()
            self.recorder = None
            try:
                self.recorder_teardown = recorder_outcome(rec, self._bag)
            except RuntimeError as exc:
                print(f'[session] {exc}', flush=True)
                codes.update(rec)
            if self.recorder_teardown:
                print(f'[session] the recorder exited {self.recorder_teardown} after closing every bag (stopped in '
                      'its DDS teardown; nothing lost)', flush=True)
        codes.update(self.graph.stop())
        if self.monitor is not None:
            self.executor.stop()
            self.executor.remove_node(self.monitor)
            self.monitor.destroy_node()
        rclpy.try_shutdown()
        return codes

    def _spin(self, seconds: float) -> None:
        if STOP['requested']:
            raise KeyboardInterrupt
        self.executor.spin_until_future_complete(Future(), timeout_sec=seconds)

    def _trigger(self, name: str, request: Any = None) -> str:
        """Call a graph service (std_srvs/Trigger, or ``request``) and insist on success; returns its message."""
        client = self.clients[name]
        future = client.call_async(request if request is not None else Trigger.Request())
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_until_future_complete(future, timeout_sec=0.05)
        if not future.done():
            raise RuntimeError(f'{name}: no answer within 10 s')
        if not future.result().success:
            raise RuntimeError(f'{name} failed: {future.result().message}')
        return future.result().message

    def recover(self) -> None:
        """After a trip: the operator's reset, (hardware) the driver's re-arm, the guard armed; the controller stays
        disabled (0 V) until the cell enables it right before its profile.

        The guard re-arms only while the controller is disabled (it disabled itself on the trip); the re-arm is
        retried while the supervisor's cleared state is still on its way to the driver. No enable here: the
        30-minute soak enabled the law at this point, seconds before the cell's recorder was up, and the law,
        at 0 N desired on an idle plant, wound the stage back into position_min (a trip "between cells").
        """
        mon = self.monitor
        operator_call(self.executor, mon, operator.reset, self.graph)
        deadline = time.monotonic() + WAIT_S
        if not self.sim:
            while True:
                ok, why = operator.rearm(self.executor, mon)
                if ok:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f'usm_driver re-arm refused: {why}')
                self._spin(0.05)
        while not mon.armed:
            self._spin(0.02)
            if time.monotonic() > deadline:
                raise RuntimeError(f'the stage guard did not re-arm within {WAIT_S:g} s after the reset '
                                   '(see membrane_sim/usm_driver diagnostics: arm_state)')
        mon.safety = ''

    def _set(self, node: str, values: dict[str, Any]) -> None:
        why = set_params(self.executor, self.monitor, node, values)
        if why:
            raise RuntimeError(f'{node}: {why}')

    # -- one cell -----------------------------------------------------------------------------------
    def run_cell(self, law: str, gains: dict[str, Any], profile: dict[str, Any], seed: int, bag: Path,
                 timeout_s: float = 600.0) -> dict[str, Any]:
        """Run one cell into ``bag``; returns a summary (raises RuntimeError on failure)."""
        from force_controller.laws import law_params_from_ros, law_schema
        from trajectory_server.profiles import PROFILE_SCHEMA

        mon = self.monitor
        assert mon is not None
        if mon.safety:                                 # an earlier cell tripped: start this one clean
            self.recover()
        ctrl_files = self.files_of('force_controller')
        schema = law_schema(law)
        from_files = schema.resolve(law_params_from_ros(ctrl_files, law))
        law_values = schema.resolve({**from_files, **gains})
        fixed = [k for k, v in law_values.items() if not schema[k].live and v != from_files[k]]
        if fixed:
            raise RuntimeError(f'{law}: {", ".join(fixed)} cannot change on a running graph (not live parameters); '
                               'run this matrix with --fresh-graph')
        self._set('force_controller', {'law': law, **{f'{law}.{k}': v for k, v in law_values.items()
                                                      if schema[k].live}})
        traj = {k: v for k, v in self.files_of('trajectory_server').items() if k in PROFILE_SCHEMA}
        traj.update(profile)
        traj = PROFILE_SCHEMA.resolve(traj)
        self._set('trajectory_server', traj)
        if self.sim:
            self._set('membrane_sim', {'seed': int(seed)})
        # The cell's bag, with the run metadata a bag carries.
        overrides = {k: dict(v) for k, v in self.overrides.items()}
        overrides.setdefault('force_controller', {}).update({'law': law, **{f'{law}.{k}': v for k, v in gains.items()}})
        overrides['membrane_sim'] = {**overrides.get('membrane_sim', {}), 'seed': int(seed)}
        meta = run_metadata(self.spec, self.spec.root, overrides, dict(traj), law, self.args)
        meta['session'] = 'cells on one running graph'
        mon.clear_trace()
        return self._in_bag(bag, meta, traj, timeout_s)

    def _in_bag(self, bag: Path, meta: dict[str, Any], traj: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """Open the cell's bag and run the cell (:meth:`_record_cell`, which closes it); on any failure after the
        open: 0 V and the bag closed with what it holds (the next cell opens its own)."""
        self._open_bag(bag, meta)
        try:
            return self._record_cell(traj, timeout_s)
        except Exception:
            self._abandon_bag()
            raise

    def _open_bag(self, bag: Path, meta: dict[str, Any]) -> None:
        """Open ``bag`` on the session's recorder (operator token) and wait until it records."""
        mon = self.monitor
        assert mon is not None and self.recorder is not None
        ok, why = operator.present(self.executor, mon, RECORDER.node, 'bag_token',
                                   {'run_metadata': json.dumps(meta, sort_keys=True, default=str),
                                    'bag_path': str(bag)})
        if not ok:
            raise RuntimeError(f'the recorder did not open {bag}: {why}')
        self._bag = bag
        self._await_recorder(f'recording: {bag}')

    def _await_recorder(self, status: str) -> str:
        """Spin until the recorder's status is ``status`` (a close: or that with its incomplete note); returns it.

        Raises:
            RuntimeError: the recorder exited, or did not report it within WAIT_S (naming its last status).
        """
        mon = self.monitor
        assert mon is not None and self.recorder is not None
        deadline = time.monotonic() + WAIT_S
        while not (mon.recorder_status == status or mon.recorder_status.startswith(f'{status} (incomplete')):
            self._spin(0.01)
            if self.recorder.failed():
                raise RuntimeError(f'the recorder exited: {self.recorder.failure_report()}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the recorder did not report {status!r} within {WAIT_S:g} s '
                                   f'(status {mon.recorder_status!r})')
        return mon.recorder_status

    def _close_bag(self, after: dict[str, int]) -> None:
        """Close the open bag once the recorder holds, on each stream, the stamp ``after`` names (the newest the
        monitor heard); a bag the recorder had to close without them is an error."""
        mon = self.monitor
        assert mon is not None
        bag, self._bag = self._bag, None
        if bag is None:
            return
        ok, why = operator.present(self.executor, mon, RECORDER.node, 'bag_token',
                                   {'close_after': json.dumps(after), 'bag_path': ''})
        if not ok:
            raise RuntimeError(f'the recorder did not close {bag}: {why}')
        status = self._await_recorder(f'closed: {bag}')
        if status != f'closed: {bag}':
            raise RuntimeError(f'recorder: {status}')
        if not (bag / 'metadata.yaml').is_file():
            raise RuntimeError(f'the recorder closed {bag} without its metadata.yaml')

    def _abandon_bag(self) -> None:
        """After a failed cell: 0 V and the cell's bag closed with what it holds; never raises."""
        try:
            self._disable()
        except RuntimeError:
            pass                                        # the bag still closes; the next cell disables again
        try:
            self._close_bag({})
        except RuntimeError as exc:
            print(f'[session] {exc}', flush=True)

    def _record_cell(self, traj: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """The recorded part of :meth:`run_cell`: from the recorder's start to the cell's end."""
        mon = self.monitor
        assert mon is not None and self.recorder is not None
        # Plant and law from scratch right before the start: in real time nothing waits, and a law left
        # running on an idle plant while the recorder starts drifts (AITSMFC backed off 0.46 mm in 2 s).
        # Disabled (0 V) first: a law still holding the last cell's state must never drive the fresh plant
        # (in real time PI+DOB's observer read the position jump of the reset as a disturbance and drove the
        # stage at 12-17 mm/s into a velocity trip before the law reset below).
        self._disable()
        if self.sim:                                   # hardware: the stage stays where it is
            self._trigger(itf.SRV_SIM_RESET)
        operator_call(self.executor, mon, operator.enable, self.graph)   # hardware starts disabled; needs the token
        self._trigger(itf.SRV_CTRL_RESET)              # after enable: a fresh law, not a handover from 0 V
        call_service(self.executor, mon, mon.start_client, 'trajectory_server/start', WAIT_S, lambda: True,
                     self.graph, took_effect=lambda: mon.status == 'running')
        if self.mode == 'lockstep':
            call_service(self.executor, mon, mon.sim_start_client, 'membrane_sim/start', WAIT_S, lambda: True,
                         self.graph, took_effect=lambda: mon.first_force_ns is not None)
        t0 = time.monotonic()
        while not (mon.status == 'finished' and mon.start_ns >= 0):
            self._spin(0.05)
            if mon.status == 'stopped':
                raise RuntimeError('the profile was stopped')
            if mon.safety:
                self._stop_cell()
                raise RuntimeError(f'safety trip: {mon.safety}')
            if self.graph.failed():
                raise RuntimeError(f'node exited during the run: {self.graph.failure_report()}')
            if time.monotonic() - t0 > timeout_s:
                raise RuntimeError(f'the cell did not finish within {timeout_s:g} s')
        from trajectory_server.profiles import make_profile

        end_ns = mon.start_ns + int(round(make_profile(traj).duration_s * 1e9))
        deadline = time.monotonic() + 5.0
        while mon.latest_command_ns < end_ns and time.monotonic() < deadline:
            self._spin(0.02)
        self._stop_cell()
        if mon.safety:
            raise RuntimeError(f'safety trip: {mon.safety}')
        commands = mon.steps_heard if self.mode == 'lockstep' else len(mon.command)
        return {'wall_s': time.monotonic() - t0, 'commands': commands, 'start_ns': mon.start_ns}


    def _disable(self) -> None:
        """force_controller/enable false: 0 V (anyone may disable; no token needed)."""
        self._trigger(itf.SRV_ENABLE, SetBool.Request(data=False))

    def _stop_cell(self) -> None:
        """Lockstep: pause at once (the bag ends with the profile); 0 V; then close the cell's bag.

        After a trip the profile is stopped too (trajectory_server/stop), so the next cell can set its own.
        """
        if self.monitor is not None and self.monitor.safety and self.monitor.status == 'running':
            self._trigger(itf.SRV_TRAJ_STOP)
        if self.mode == 'lockstep':
            self._trigger(itf.SRV_SIM_RESET)
        # An idle graph stands at 0 V: a law left enabled between cells, out of contact with 0 N desired,
        # winds the stage back (the 30 min real-time soak tripped position_min at -5 mm and velocity_limit
        # between cells). The next cell enables it again with the operator token.
        self._disable()
        assert self.monitor is not None
        self._close_bag(dict(self.monitor.newest))


def run_cells(spec: GraphSpec, mode: str, cells: Sequence[Any], bag_for: Callable[[Any], Path],
              log_root: Path, compose: bool, on_done: Callable[[Any, Path | None, str], None],
              base_overrides: dict[str, dict[str, Any]] | None = None, live: bool = False) -> dict[str, int]:
    """Start one graph, run every cell (``cell.law, .gains, .profile, .seed``), stop; returns exit codes.

    ``live``: the live view (ear_force_live) for the whole session.
    """
    session = Session(spec, mode, log_root / 'graph', compose=compose, base_overrides=base_overrides, live=live)
    try:
        session.start()
        for cell in cells:
            bag = bag_for(cell)
            try:
                session.run_cell(cell.law, cell.gains, cell.profile, cell.seed, bag)
                on_done(cell, bag, '')
            except RuntimeError as exc:
                on_done(cell, None, str(exc))
                if session.graph.failed():
                    break
    finally:
        codes = session.stop()
    return codes
