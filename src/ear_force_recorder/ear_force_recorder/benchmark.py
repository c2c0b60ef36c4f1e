"""Recording and bag-analysis benchmarks (issue 4): numbers for docs/benchmarks.md, never a test.

Usage::

    python -m ear_force_recorder.benchmark analysis [--minutes 10] [--keep DIR]
    python -m ear_force_recorder.benchmark recorder [--seconds 20] [--rates 1000,2000,4000,...]

``analysis`` writes a synthetic run of this graph (six topics at 1 kHz: force,
desired force, encoder, command, the 12-channel controller state and /clock,
plus the latched status; a 0.5 Hz raised-cosine sine, lockstep metadata) of
``--minutes`` with :class:`ear_force_recorder.bag.BagWriter`, then times
``python -m force_analysis.analyze`` on it in a fresh process, without and
with figures, and reports wall time and peak memory (max RSS of that process).

``recorder`` runs the recorder node against :mod:`ear_force_recorder.loadgen`
(six topics) at each rate in turn, each in its own DDS domain on localhost,
and reports the recorder's CPU (user + system time over the publishing window,
from /proc) and what it lost; the first rate with a loss ends the ramp: the
maximum rate before loss is the one before it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ear_force_common.machine import cpu_model


def _column(wrench: bool) -> object:
    from force_analysis.fastbag import Column

    def set_z(m: object, v: float) -> None:
        m.wrench.force.z = v                                       # type: ignore[attr-defined]

    def set_p0(m: object, v: float) -> None:
        m.position[0] = v                                          # type: ignore[attr-defined]

    return Column('value', lambda m: 0.0, set_z if wrench else set_p0)


def write_synthetic_bag(path: Path, seconds: float, law: str = 'aitsmfc', seed: int = 0,
                        noise_n: float = 1e-3) -> int:
    """A lockstep-looking run of ``seconds`` at 1 kHz on six topics; returns the messages written.

    The measured force is the 0.5 Hz sine plus white noise of ``noise_n`` rms (``seed``).
    """
    import struct

    from rosbags.typesys import Stores, get_typestore

    from ear_force_common import interfaces as itf
    from force_analysis.fastbag import field_offset

    from .bag import BagWriter

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    stamp = T['builtin_interfaces/msg/Time'](sec=0, nanosec=0)
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='tool')
    vec = T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    wrench = T['geometry_msgs/msg/WrenchStamped'](header=header, wrench=T['geometry_msgs/msg/Wrench'](
        force=vec, torque=vec))

    def joint(names: list[str]) -> object:
        h = T['std_msgs/msg/Header'](stamp=stamp, frame_id='')
        n = len(names)
        return T['sensor_msgs/msg/JointState'](header=h, name=names, position=np.zeros(n), velocity=np.zeros(n),
                                               effort=np.zeros(0))

    templates = {
        itf.WRENCH: (wrench, 'geometry_msgs/msg/WrenchStamped'),
        itf.DESIRED: (joint([itf.DESIRED_CHANNEL]), 'sensor_msgs/msg/JointState'),
        itf.JOINT_STATES: (joint([itf.STAGE_JOINT]), 'sensor_msgs/msg/JointState'),
        itf.COMMAND: (joint([itf.COMMAND_CHANNEL]), 'sensor_msgs/msg/JointState'),
        itf.CONTROLLER_STATE: (joint(list(itf.STATE_CHANNELS)), 'sensor_msgs/msg/JointState'),
    }
    raw = {t: bytearray(ts.serialize_cdr(m, k)) for t, (m, k) in templates.items()}
    clock = bytearray(ts.serialize_cdr(T['rosgraph_msgs/msg/Clock'](clock=stamp), 'rosgraph_msgs/msg/Clock'))
    # where position[0] (wrench.force.z) sits in each template, found as the analysis finds it
    value_at = {t: field_offset(bytes(b), templates[t][1], ts, _column(t is itf.WRENCH)) for t, b in raw.items()}
    profile = {'profile': 'sine', 'sine.amplitude_n': 0.2, 'sine.frequency_hz': 0.5, 'sine.duration_s': seconds}
    meta = {'mode': 'lockstep', 'law': law, 'seed': seed, 'profile': profile, 'synthetic': True,
            'hardware': 'synthetic benchmark bag'}
    n = int(round(seconds * 1000))
    t = np.arange(n) * 1e-3
    fd = 0.1 * (1 - np.cos(2 * np.pi * 0.5 * t))
    rng = np.random.default_rng(seed)
    fe = fd + rng.normal(0, noise_n, n)
    written = 0
    status_type = 'std_msgs/msg/String'
    with BagWriter(path, run_metadata=meta) as bag:
        for topic in templates:
            bag.add_topic(topic.recorded, templates[topic][1], topic.qos)
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock', itf.CLOCK)
        bag.add_topic('/trajectory_server/status', status_type, itf.LATCHED)
        bag.write('/trajectory_server/status', 0, bytes(ts.serialize_cdr(
            T['std_msgs/msg/String'](data='running: sine @ 0'), status_type)))
        names = {t: t.recorded for t in templates}
        values = {itf.WRENCH: fe, itf.DESIRED: fd, itf.JOINT_STATES: 1e-5 * fd, itf.COMMAND: 0.5 * fd,
                  itf.CONTROLLER_STATE: fd - fe}
        for k in range(n):
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
            for topic, buf in raw.items():
                struct.pack_into('<iI', buf, 4, sec, nsec)
                struct.pack_into('<d', buf, value_at[topic], values[topic][k])
                bag.write(names[topic], k * 1_000_000, buf)
            struct.pack_into('<iI', clock, 4, sec, nsec)
            bag.write('/clock', k * 1_000_000, clock)
            written += 6
        bag.close(meta)
    return written + 1


def _timed(cmd: list[str]) -> tuple[float, float, int]:
    """(wall s, peak RSS MiB, exit status) of a command, in a child whose RSS is measured alone."""
    code = ('import resource, subprocess, sys, time, json; t = time.perf_counter(); '
            'rc = subprocess.call(sys.argv[1:], stdout=subprocess.DEVNULL); '
            'print(json.dumps([time.perf_counter() - t, '
            'resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, rc]))')
    out = subprocess.run([sys.executable, '-c', code, *cmd], capture_output=True, text=True, check=True)
    wall, rss, rc = json.loads(out.stdout.strip().splitlines()[-1])
    return float(wall), float(rss), int(rc)


def bench_analysis(minutes: float, keep: Path | None) -> list[str]:
    """Write the synthetic bag and time the analysis on it."""
    work = Path(tempfile.mkdtemp(prefix='bagbench_'))
    bag = work / 'run'
    try:
        t0 = time.perf_counter()
        n = write_synthetic_bag(bag, minutes * 60.0)
        wrote = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in bag.iterdir()) / 2**20
        rows = [f'| writing the bag ({n} messages, {size:.0f} MiB) with BagWriter, one process | {wrote:.1f} s | '
                f'{n / wrote:,.0f} messages/s |']
        print(rows[-1], flush=True)
        base = [sys.executable, '-m', 'force_analysis.analyze', str(bag), '--out']
        for label, extra in (('analyze, statistics only (--no-plots)', ['--no-plots']), ('analyze with figures', [])):
            wall, rss, rc = _timed([*base, str(work / 'out'), *extra])
            rows.append(f'| {label}: {n} messages | {wall:.1f} s | peak RSS {rss:.0f} MiB (exit {rc}) |')
            print(rows[-1], flush=True)
        code = ('import sys, time; from force_analysis.bags import read_run; t = time.perf_counter(); '
                'r = read_run(sys.argv[1]); print(time.perf_counter() - t, r.reader, len(r.force))')
        out = subprocess.run([sys.executable, '-c', code, str(bag)], capture_output=True, text=True, check=True)
        wall, reader, count = out.stdout.split()
        rows.append(f'| read_run only ({reader} path), {count} force samples | {float(wall):.1f} s | |')
        print(rows[-1], flush=True)
        if keep:
            shutil.copytree(bag, keep / bag.name, dirs_exist_ok=True)
        return rows
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_recorder(seconds: float, rates: list[float]) -> list[str]:
    """Recorder CPU and loss at each rate (six topics), until the first loss."""
    from force_analysis.bags import read_run

    rows = []
    for i, rate in enumerate(rates):
        work = Path(tempfile.mkdtemp(prefix='recbench_'))
        env = dict(os.environ, ROS_DOMAIN_ID=str(210 + (os.getpid() + i) % 20),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', RMW_IMPLEMENTATION='rmw_fastrtps_cpp')
        bag = work / 'bag'
        topics = '[stage/joint_states, force/wrench, force/desired, stage/command, force_controller/state, /clock]'
        rec = subprocess.Popen([sys.executable, '-m', 'ear_force_recorder.node', '--ros-args', '-p',
                                f'bag_path:={bag}', '-p', f'topics:={topics}'], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        try:
            pub = subprocess.Popen([sys.executable, '-m', 'ear_force_recorder.loadgen', '--seconds', str(seconds),
                                    '--rate', str(rate)], env=env, stdout=subprocess.PIPE, text=True)
            time.sleep(3.0)                          # discovery + the loadgen's 0.5 s settle: not the window
            c0, t0 = _cpu_s(rec.pid), time.monotonic()
            time.sleep(max(seconds - 2.0, 1.0))
            c1, t1 = _cpu_s(rec.pid), time.monotonic()
            out, _ = pub.communicate(timeout=seconds + 120)
            report = json.loads(out.strip().splitlines()[-1])
        finally:
            time.sleep(0.5)
            rec.send_signal(signal.SIGINT)
            rec.wait(timeout=60)
        run = read_run(bag)
        sent = report['sent']
        lost = sum(n - run.counts.get(t, 0) for t, n in sent.items())
        achieved = sum(sent.values()) / report['elapsed_s']
        cpu = 100 * (c1 - c0) / (t1 - t0)
        rows.append(f'| {rate:g} Hz x 6 topics (achieved {achieved:,.0f} msg/s) | {cpu:.0f} % | {lost} of '
                    f'{sum(sent.values())} | exit {rec.returncode} |')
        print(rows[-1], flush=True)
        shutil.rmtree(work, ignore_errors=True)
        if lost:
            break
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run one benchmark and print its Markdown table."""
    ap = argparse.ArgumentParser(prog='benchmark', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='what', required=True)
    a = sub.add_parser('analysis')
    a.add_argument('--minutes', type=float, default=10.0)
    a.add_argument('--keep', type=Path, help='copy the synthetic bag here')
    r = sub.add_parser('recorder')
    r.add_argument('--seconds', type=float, default=20.0)
    r.add_argument('--rates', default='1000,2000,3000,4000,6000,8000')
    args = ap.parse_args(argv)
    print(f'Machine: {cpu_model()}, {os.cpu_count()} cores, Python {sys.version.split()[0]}; '
          f'{time.strftime("%Y-%m-%d")}.\n')
    if args.what == 'analysis':
        print('| what | wall time | note |\n|---|---|---|', flush=True)
        bench_analysis(args.minutes, args.keep)
    else:
        print('| rate | recorder CPU [% of a core] | lost | recorder |\n|---|---|---|---|', flush=True)
        bench_recorder(args.seconds, [float(x) for x in args.rates.split(',')])
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
