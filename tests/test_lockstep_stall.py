"""Lockstep on a loaded machine: a reader process stopped for seconds loses nothing from the 1 kHz writers.

Lockstep runs as fast as the machine allows and waits only for the controller's answer; the other readers (the
launcher's monitor, a recorder, the safety supervisor) keep up or fall behind. A reader process that gets no CPU
for a while (here SIGSTOP: its DDS threads stop too, so it acknowledges nothing) lost what the writers' histories no
longer held, 1000 samples, and the run still ended "finished" with exit 0 (CI 2026-12-25: 2096 of 22 971 samples
missing from the monitor's trace, the bag identified nothing; a lockstep graph with its supervisor and recorder
stopped 3 s: 1009-1298 of 2200-2400 force samples in the bag). Now the writers of the 1 kHz streams keep 30 s of
samples on sim time (:meth:`ear_force_common.interfaces.Topic.writer_depth`), the supervisor reads /clock itself in
order with its streams (tests/test_safety.py), a stopped recorder writes what its readers still hold
(tests/test_recorder_stall.py), and a lockstep run that lost samples all the same fails (tests/test_summary.py).
A stopped reader is repaired on the writers' next heartbeat (0.1 s, config/fastdds/discovery.xml) and a node
that stops first waits for its readers' acknowledgements (ear_force_ros.wiring.flush). Numbers and what is still
open (a launcher stopped too: once in 9 runs its monitor got 4 of 4000 force samples, Fast DDS's shared memory
gave up on it, and the run now fails for it): docs/benchmarks.md, "Lockstep with stopped readers".
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_util import ROOT, clean_stale_fastdds_shm, private_rclpy, ros_env, spin_until

from ear_force_common import interfaces as itf
from force_analysis.bags import read_run

pytestmark = pytest.mark.ros

STREAMS = (itf.JOINT_STATES, itf.WRENCH, itf.DESIRED, itf.COMMAND, itf.CONTROLLER_STATE)


def test_the_sample_stream_writers_keep_30_s_on_sim_time_and_their_qos_depth_in_real_time(monkeypatch) -> None:
    from rclpy.parameter import Parameter

    from force_controller.node import ForceControllerNode
    from membrane_sim.node import MembraneSimNode
    from trajectory_server.node import TrajectoryServerNode

    assert all(t.writer_depth(True) == 30_000 and t.writer_depth(False) == itf.STREAM.depth == 1000 for t in STREAMS)
    assert itf.CLOCK_TOPIC.writer_depth(True) == 30_000 and itf.CONTROLLER_VIEW.writer_depth(True) == 1500
    assert itf.SAFETY_TRIPPED.writer_depth(True) == itf.SAFETY_TRIPPED.qos.depth       # no rate: its own depth
    for lockstep in (True, False):
        sim_time = [Parameter('use_sim_time', value=lockstep)]
        with private_rclpy(monkeypatch) as (ctx, _):
            nodes = [MembraneSimNode(context=ctx, parameter_overrides=[
                         Parameter('mode', value='lockstep' if lockstep else 'realtime')]),
                     TrajectoryServerNode(context=ctx, parameter_overrides=sim_time),
                     ForceControllerNode(context=ctx, parameter_overrides=sim_time)]
            try:
                depth = {p.topic_name: p.qos_profile.depth for n in nodes for p in n.publishers}
            finally:
                for n in nodes:
                    n.destroy_node()
        want = 30_000 if lockstep else 1000
        for t in STREAMS:
            assert depth['/' + t.name] == want, (lockstep, t.name, depth)
        assert depth.get(itf.CLOCK_TOPIC.name) == (30_000 if lockstep else None)


READER = '''
import sys, time
import rclpy
from sensor_msgs.msg import JointState
from ear_force_common import interfaces as itf
from ear_force_ros.wiring import qos
rclpy.init()
node = rclpy.create_node('stopped_reader')
seen = set()
node.create_subscription(JointState, itf.JOINT_STATES.name, lambda m: seen.add(m.header.stamp.nanosec),
                         qos(itf.JOINT_STATES, min_depth=100_000))
print('ready', flush=True)
n = int(sys.argv[1])
deadline = time.monotonic() + 60.0
while len(seen) < n and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
    if sys.stdin in __import__('select').select([sys.stdin], [], [], 0)[0] and sys.stdin.readline():
        break
print('received', len(seen), flush=True)
'''


@pytest.mark.parametrize('sim_time', [True, False], ids=['sim_time', 'real_time'])
def test_a_reader_process_stopped_while_the_writer_sends_three_histories(monkeypatch, sim_time: bool) -> None:
    """3000 samples (three of the real-time history) while the reader's process is stopped: the sim-time writer
    keeps them all for it; the real-time one (its QoS depth, the loop never waits for an observer) loses them, which
    shows the stop is long enough to matter."""
    import rclpy
    from sensor_msgs.msg import JointState

    from ear_force_ros.wiring import qos

    n = 3 * itf.STREAM.depth
    with private_rclpy(monkeypatch) as (ctx, executor):
        env = dict(ros_env(), ROS_DOMAIN_ID=str(ctx.get_domain_id()))          # the reader on this context's domain
        reader = subprocess.Popen([sys.executable, '-c', READER, str(n)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
        try:
            assert reader.stdout is not None and reader.stdout.readline().strip() == 'ready'
            node = rclpy.create_node('membrane_sim', context=ctx)
            executor.add_node(node)
            pub = node.create_publisher(JointState, itf.JOINT_STATES.name, qos(itf.JOINT_STATES, sim_time=sim_time))
            spin_until(executor, lambda: pub.get_subscription_count() >= 1, 'the reader matched')
            os.kill(reader.pid, signal.SIGSTOP)
            try:
                msg = JointState(name=[itf.STAGE_JOINT], position=[0.0], velocity=[0.0])
                for k in range(n):
                    msg.header.stamp.nanosec = k
                    pub.publish(msg)
                    if k % 100 == 99:
                        time.sleep(0.02)          # about 4 kHz: lockstep's pace, and the stop lasts 0.6 s or more
            finally:
                os.kill(reader.pid, signal.SIGCONT)
            if not sim_time:                       # the reader would wait for samples that will not come
                spin_until(executor, lambda: pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.1)),
                           "the writer's history acknowledged", timeout_s=30.0)
                reader.stdin.write('stop\n')
                reader.stdin.flush()
            out, _ = reader.communicate(timeout=60)
            node.destroy_node()
        finally:
            if reader.poll() is None:
                os.kill(reader.pid, signal.SIGCONT)
                reader.kill()
                reader.wait()
    got = int(out.split()[-1])
    if sim_time:
        assert got == n, f'{got} of {n}'
    else:
        assert got < n - itf.STREAM.depth, f'{got} of {n}: the stop did not outlast the history'


STALL_S = 0.8
"""How long the readers are stopped: 900-1900 samples at lockstep's 1100-2400 steps per wall second here, and under
the 1 s after which Fast DDS's shared-memory transport declares a silent reader's port dead
(``healthy_check_timeout_ms``, which rmw_fastrtps fixes at its default under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
Stopped 3 s, two port segments were replaced in /dev/shm (both runs where they were listed), and in 2 of 8 runs
(2026-12-25) the recorder never again got one writer's stream (desired: 19 of 2338) or any (17 of 2101): the
writer processes race to replace the port and one writes on into a segment nobody reads. Such a run now fails,
naming the streams (:func:`ear_force_bringup.summary.bag_lost_in_lockstep`); a stop of 0.8 s replaced no port.
The writers' histories against a stop of 2-10 s are the tests above (one writer process: no race)."""


def _pid_of(executable: str, domain: str) -> int:
    """The process running ``executable`` (a graph node's entry point) in DDS domain ``domain``."""
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cmd = (proc / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
            env = (proc / 'environ').read_bytes().split(b'\0')
        except OSError:
            continue
        if executable in cmd and f'ROS_DOMAIN_ID={domain}'.encode() in env:
            return int(proc.name)
    raise AssertionError(f'no {executable} process in domain {domain}')


def test_a_lockstep_graph_whose_supervisor_and_recorder_stop_loses_nothing_and_trips_nothing(
        tmp_path: Path) -> None:
    """The supervisor and the recorder SIGSTOPped (:data:`STALL_S`) from the profile's start while lockstep runs on:
    the run finishes, no trip, the monitor's trace and the bag hold every sample. Before, stopped 3 s: the bag
    lacked 1000-1300 of 2100-2400 force samples (the writers' 1000-sample histories), then, with 30 s histories, all
    but 7-24 (the writers ended before the recorder had asked for the rest again, Fast DDS's 3 s heartbeat)."""
    clean_stale_fastdds_shm()
    env = ros_env()
    run_dir, bag_dir = tmp_path / 'run', tmp_path / 'bags'
    cmd = [sys.executable, '-m', 'ear_force_bringup.launch', '--root', str(ROOT), '--run-dir', str(run_dir),
           '--mode', 'lockstep', '--law', 'aitsmfc', '--seed', '3', '--record', '--bag-dir', str(bag_dir),
           '--name', 'stalled', '--set', 'trajectory_server.scurve.duration_s=2.0', '--timeout-s', '120']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
    out: list[str] = []
    stopped: list[int] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:                          # to the profile's start, as the launcher hears it
            out.append(line)
            if 'trajectory_server: running' in line:
                break
        else:
            raise AssertionError('the launcher ended before the profile started:\n' + ''.join(out))
        for name in ('safety_supervisor', 'recorder'):
            pid = _pid_of(name, env['ROS_DOMAIN_ID'])
            os.kill(pid, signal.SIGSTOP)
            stopped.append(pid)
        time.sleep(STALL_S)                               # the stimulus: lockstep runs on without them
    finally:
        for pid in stopped:
            os.kill(pid, signal.SIGCONT)
    try:
        rest, _ = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        proc.kill()
        rest, _ = proc.communicate()
    text = ''.join(out) + rest
    assert proc.returncode == 0, text
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['end'] == 'finished' and summary['missing_samples'] == 0, text
    assert set(summary['bag_missing_samples'].values()) == {0}, summary['bag_missing_samples']   # the launcher's check
    assert 'SAFETY TRIP' not in (run_dir / 'safety_supervisor.log').read_text()
    n = summary['samples']
    assert n >= 2001
    run = read_run(bag_dir / 'stalled')
    for name in ('force', 'position', 'desired', 'command'):
        stamps = getattr(run, name).stamps
        assert stamps.size >= n and stamps.size == (stamps[-1] - stamps[0]) // 1_000_000 + 1, \
            f'{name}: {stamps.size} samples in the bag over {(stamps[-1] - stamps[0]) * 1e-9:.3f} s'
