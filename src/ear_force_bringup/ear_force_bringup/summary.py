"""A launcher run's summary: its ``trace.npz`` and ``summary.json``, and the lines it prints at the end.

The one module of the launcher that uses the analysis (:mod:`force_analysis`); the launcher
(:mod:`ear_force_bringup.launch`) and its monitor (:mod:`ear_force_bringup.monitor`) import none of it, and the
launcher loads this module only once its graph has stopped. Two steps, and the trace file between them:

1. :func:`write_trace`: the monitor's raw streams (:class:`ear_force_bringup.monitor.Streams`, ``{stamp_ns:
   value}`` maps) aligned by :func:`force_analysis.traces.align` into the run's trace (one row per force sample
   the controller answered: ``stamp_ns``, ``t_s``, ``desired_force_n``, ``measured_force_n``, ``position_m``,
   ``command_v``), written to the run folder's ``trace.npz``;
2. :func:`write_summary`: reads that ``trace.npz`` back, takes the statistics over the profile's window
   (:func:`force_analysis.traces.stats_window`, :func:`force_analysis.metrics.error_stats`) and the paper's
   numbers for the case (:func:`force_analysis.traces.paper_case`), adds what the launcher observed besides the
   streams (:class:`Observed`: exit codes, timing, CPU, the profile's window, what it received and skipped) and
   writes ``summary.json``.

So the statistics come from the file the run leaves behind, as an offline reader of ``trace.npz`` would compute
them. :func:`print_summary` gives the launcher's closing lines.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ear_force_common import interfaces as itf
from force_analysis.analyze import missing_in_span
from force_analysis.bags import BagReadError, read_run
from force_analysis.metrics import error_stats
from force_analysis.paper import PAPER
from force_analysis.traces import align, paper_case, stats_window

if TYPE_CHECKING:
    from .monitor import Streams

TRACE_FILE = 'trace.npz'
SUMMARY_FILE = 'summary.json'


@dataclass
class Observed:
    """What the launcher observed of a run besides its streams (those are in ``trace.npz``)."""

    law: str
    profile: dict[str, Any]
    """The trajectory_server's profile parameters (its parameter file and the overrides)."""
    mode: str
    compose: bool
    executor: str
    wall_time_s: float
    """From the first sample (or, without one, the launcher's start) to the run's end [s]."""
    total_wall_time_s: float
    """From the launcher's start to the run's end [s]."""
    end: str
    """Why the run ended ('finished', 'stopped', 'interrupted', an error)."""
    exit_codes: dict[str, int]
    topics: dict[str, list[str]]
    bag: str | None
    pids: list[int]
    cpu_percent: dict[str, float] | None
    """Each process's CPU over the run [% of one core] (None: the run never had a first sample)."""
    timing: dict[str, float]
    """Real time: the controller's step timing (:meth:`ear_force_bringup.monitor.Monitor.timing`)."""
    profile_window: dict[str, float]
    """The profile's window, running -> end (:meth:`ear_force_bringup.monitor.Monitor.window`; {}: never ran)."""
    received: dict[str, dict[str, float]]
    skipped: dict[str, int]
    """Messages left out of the trace, by reason."""
    controller_off_after_trip_s: float | None = None
    processes: dict[str, list[str]] = field(default_factory=dict)
    """Each process of the graph -> the nodes it ran (Graph.members)."""
    profile_end_s: float | None = None
    """The profile's duration [s] (its last sample's time; None: not known)."""
    bag_missing: dict[str, int] | None = None
    """Lockstep with a bag: per 1 kHz topic, the trace's samples the bag lacks (:func:`missing_in_bag`; None: not
    checked)."""


def write_trace(path: Path, streams: Streams) -> dict[str, np.ndarray]:
    """Align the monitor's raw streams (force_analysis.traces.align), write the trace to ``path`` (npz), return it."""
    trace = align(streams.force, streams.desired, streams.position, streams.command, streams.start_ns,
                  streams.lockstep)
    np.savez(path, **trace)
    return trace


def _sample_numbers(t_s: np.ndarray | float) -> np.ndarray:
    """Trace times [s] as sample numbers (the nearest whole sample period)."""
    return np.rint(np.asarray(t_s) / (itf.SAMPLE_TIME_NS / 1e9)).astype(np.int64)


def missing_samples(trace: dict[str, np.ndarray]) -> int:
    """The samples missing between the trace's first and last row (one row per sample period; 0 for an empty
    trace): a force sample the monitor never heard, or one no command answered."""
    t = trace['t_s']
    if not t.size:
        return 0
    k = _sample_numbers(t)
    return int(k[-1] - k[0] + 1 - k.size)


def short_of_end(trace: dict[str, np.ndarray], end_s: float) -> int:
    """The samples a trace lacks at its end: the rows after its last one up to ``end_s`` (the profile's end, on the
    trace's time: the profile's start is 0); the whole profile for an empty trace."""
    t = trace['t_s']
    last = int(_sample_numbers(t[-1])) if t.size else -1
    return max(0, int(_sample_numbers(end_s)) - last)


def lost_in_lockstep(mode: str, missing: int, short: int = 0) -> str | None:
    """Why a lockstep run that lost samples fails, or None: in lockstep every sample is answered and every reader
    keeps them all (the writers' 30 s histories, :meth:`ear_force_common.interfaces.Topic.writer_depth`), so a sample
    missing inside the trace (``missing``) or at its end, before the profile's (``short``), was lost, or the
    controller missed lockstep's timeout, and the run is not the offline one. Real time only reports them (a late
    tick is measured there, not a failure)."""
    if mode != 'lockstep' or missing + short <= 0:
        return None
    return (f'lockstep lost {missing + short} samples from the trace ({missing} inside it, {short} before the '
            "profile's end): a reader fell behind and lost them, or the controller missed lockstep's timeout "
            "(membrane_sim's log says which)")


BAG_STREAMS = {'force': itf.WRENCH, 'position': itf.JOINT_STATES, 'desired': itf.DESIRED, 'command': itf.COMMAND,
               'state_stamps': itf.CONTROLLER_STATE}
"""The 1 kHz streams a lockstep bag holds once per sample: :class:`force_analysis.bags.RunData` field -> topic."""


def missing_in_bag(bag: Path, trace: dict[str, np.ndarray]) -> dict[str, int]:
    """Per 1 kHz stream of a bag (:data:`BAG_STREAMS`, by topic): the samples of the trace's span (its first row to
    its last, one per sample period) whose stamp the bag lacks; {} for an empty trace.

    In lockstep every stream carries every sample's stamp, so a count above 0 is a sample the recorder never got.
    Raises :class:`force_analysis.bags.BagReadError` for a bag that cannot be read."""
    stamps = trace['stamp_ns']
    if not stamps.size:
        return {}
    lo, hi = itf.sample_index(int(stamps[0])), itf.sample_index(int(stamps[-1]))
    run = read_run(bag)
    out = {}
    for field_name, topic in BAG_STREAMS.items():
        have = getattr(run, field_name)
        have = have if isinstance(have, np.ndarray) else have.stamps
        out[topic.recorded] = missing_in_span(np.unique(itf.sample_index(np.asarray(have))), lo, hi)
    return out


def bag_lost_in_lockstep(mode: str, bag: Path | None, trace: dict[str, np.ndarray]) -> tuple[dict[str, int] | None,
                                                                                           str | None]:
    """A lockstep run's bag checked against its trace (:func:`missing_in_bag`): the counts (None: not checked, in
    real time or without a closed bag) and why the run fails, or None.

    The recorder is no part of the lockstep loop, and a reader process frozen for more than a second can lose a
    writer's stream for good: Fast DDS's shared-memory transport then declares the reader's port dead and replaces it,
    and with several writer processes racing to replace it one may go on writing into a port nobody reads
    (tests/test_lockstep_stall.py; docs/benchmarks.md, "A reader frozen for more than a second"). Nothing but the
    bag shows it; the run fails, naming the streams."""
    if mode != 'lockstep' or bag is None or not (bag / 'metadata.yaml').is_file():
        return None, None
    try:
        missing = missing_in_bag(bag, trace)
    except BagReadError as exc:
        return None, f'the bag cannot be read: {exc}'
    short = {topic: n for topic, n in missing.items() if n}
    if not short:
        return missing, None
    lost = ', '.join(f'{topic} {n}' for topic, n in short.items())
    stamps = trace['stamp_ns']
    span = int(stamps[-1] - stamps[0]) // itf.SAMPLE_TIME_NS + 1
    return missing, f'the bag {bag} lacks samples of the trace\'s {span}: {lost} (the recorder never got them)'


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """A trace file's columns by name."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def summarise(trace: dict[str, np.ndarray], observed: Observed) -> dict[str, Any]:
    """The content of ``summary.json``: the run's statistics over its trace and what the launcher observed."""
    o = observed
    lo, hi, window_text = stats_window(o.profile)
    t = trace['t_s']
    out: dict[str, Any] = {'law': o.law, 'mode': o.mode, 'compose': o.compose, 'executor': o.executor,
                           'profile': o.profile, 'samples': int(t.size), 'wall_time_s': o.wall_time_s,
                           'end': o.end, 'exit_codes': o.exit_codes, 'window': window_text,
                           'processes': o.processes}
    if t.size:
        out['steps_per_wall_s'] = t.size / max(o.wall_time_s, 1e-9)
        out['missing_samples'] = missing_samples(trace)
    try:
        st = error_stats(t, trace['desired_force_n'] - trace['measured_force_n'], (lo, hi))
        out['stats'] = st.as_dict()
    except ValueError as exc:
        out['stats_error'] = str(exc)
    case = paper_case(o.profile)
    if case:
        out['paper'] = {'case': case, **PAPER[case].get(o.law, {})}
    out['total_wall_time_s'] = o.total_wall_time_s
    out['topics'] = o.topics
    out['bag'] = o.bag
    out['pids'] = o.pids
    if o.cpu_percent is not None:
        out['cpu_percent'] = o.cpu_percent
        out['cpu_percent_graph'] = sum(o.cpu_percent.values())
    timing = dict(o.timing)
    out['timing'] = timing
    window = o.profile_window
    if window and o.mode == 'lockstep' and o.profile_end_s is not None and window.get('profile_wall_s'):
        # Lockstep: the profile's samples stepped, counted by their stamps in the trace, over the wall time between
        # the 'running' and 'finished' statuses. The monitor counts samples as they arrive, and a monitor behind its
        # streams (a loaded machine) heard 'finished' before most of them: 2-5 steps per wall second reported for a
        # graph that ran at 500 (2026-12-25).
        ticks = int(_sample_numbers(o.profile_end_s)) + 1
        steps = int(np.count_nonzero((t >= -1e-9) & (t <= o.profile_end_s + 1e-9)))
        window = {**window, 'ticks': ticks, 'steps': steps, 'ticks_stepped_fraction': steps / ticks,
                  'steps_per_wall_s': steps / window['profile_wall_s'], 'counted_by': 'stamps'}
    if window:
        # Counted over the profile's window (running -> end), not from the first sample: the idle time
        # before the start is no part of the loop's speed. samples_per_wall_s keeps the old measure.
        out['samples_per_wall_s'] = out.get('steps_per_wall_s')
        out['steps_per_wall_s'] = window['steps_per_wall_s']
        out['profile_window'] = window
        if timing:
            timing['ticks_stepped_fraction'] = window['ticks_stepped_fraction']
    if o.bag_missing is not None:
        out['bag_missing_samples'] = o.bag_missing
    out['received'] = o.received
    out['skipped'] = o.skipped
    if o.controller_off_after_trip_s is not None:
        out['controller_off_after_trip_s'] = o.controller_off_after_trip_s
    return out


def write_summary(run_dir: Path, observed: Observed) -> dict[str, Any]:
    """Read the run folder's ``trace.npz`` (:func:`write_trace`), write its ``summary.json``; returns the summary."""
    summary = summarise(read_trace(run_dir / TRACE_FILE), observed)
    (run_dir / SUMMARY_FILE).write_text(json.dumps(summary, indent=1))
    return summary


def print_summary(s: dict[str, Any]) -> None:
    """The launcher's closing lines for a summary: statistics against the paper's, timing, the graph's CPU."""
    if 'stats' not in s:
        print(f'[launch] no statistics: {s.get("stats_error", "no samples")}', flush=True)
        return
    st = s['stats']
    paper = s.get('paper', {})

    def mn(v: float | None) -> str:
        return '—' if v is None else f'{v * 1e3:.2f} mN'

    print(f'[launch] {s["law"]} on {s["profile"].get("profile", "scurve")} ({s["window"]}), '
          f'{s["samples"]} samples, {s.get("steps_per_wall_s", 0):.0f} steps per wall second', flush=True)
    print(f'         e_rms {mn(st["e_rms"])} (paper {mn(paper.get("e_rms"))}), '
          f'e_max {mn(st["e_max"])} (paper {mn(paper.get("e_max"))})', flush=True)
    tm = s.get('timing') or {}
    if tm:
        print(f'         steps on time (<= 1.5 ms) {100 * tm["on_time_fraction"]:.2f} %, sensor-to-command latency '
              f'p50 {tm["latency_p50_ms"]:.3f} ms, p99 {tm["latency_p99_ms"]:.3f} ms, '
              f'{tm.get("gaps_over_1.5ms", 0)} late ticks, {100 * tm.get("ticks_stepped_fraction", math.nan):.2f} % '
              'of the clock\'s ticks stepped', flush=True)
    if 'cpu_percent_graph' in s:
        print(f'         graph CPU {s["cpu_percent_graph"]:.0f} % of one core', flush=True)
