"""What-if replay, OPEN-LOOP: a recorded run's sensor stream fed sample by sample into another law.

Usage::

    python -m force_analysis.replay <bag> --law <name> [--set key=value ...] [--out DIR]

The recorded encoder position, measured force and desired force (with its
recorded rate) are given, one sample at a time, to ``--law`` (the recorded
law's own gains if it is the same law, else Table I's defaults, then the
``--set`` changes) through the same :class:`force_controller.core.Measurement`
the controller node and the offline runner build. The result is the command
stream that law *would have sent*, beside the commands actually sent.

This is an OPEN-LOOP replay: the plant did not respond to the replayed
commands. The force the replayed law sees is the force the *recorded* law
produced, so the replay says how two laws differ on the same input, never how
the other law would have tracked. (For that, run the law: ``launch --law``, or
``force_analysis.runner`` offline.) With the recorded law and its recorded
gains, a lockstep bag is replayed exactly: the controller's input was exactly
the recorded stream (``tests/test_replay.py``, to 1e-9 V).

Outputs in ``--out`` (default ``out/replay``): ``<bag>_replay_<law>.csv`` (t,
recorded command, replayed command, their difference, and the input streams),
``<bag>_replay_<law>.png`` (force; recorded vs replayed command; difference),
and a printed summary (rms and max of each command and of the difference).
Bad input (not a bag, an unknown law, a bad ``--set``) gives one line naming
the problem, exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ear_force_common import interfaces as itf
from ear_force_common.params import ParamError
from force_controller.core import Measurement
from force_controller.laws import LAW_LABELS, law_schema, make_law

from .analyze import analyse_run
from .bags import ROLES, BagReadError, RunData, find_bags, parse_topic_remaps, read_run, require_streams
from .runopts import add_topic_option

OPEN_LOOP = 'OPEN-LOOP replay'
"""The label every output carries."""
NOT_CLOSED = 'the plant did not respond to these commands'


class ReplayError(ValueError):
    """A bag that cannot be replayed; the message names the file and the problem."""


@dataclass
class Replay:
    """One open-loop replay: the recorded input, the recorded and the replayed commands (arrays of shape (n,)).

    Attributes:
        bag: the bag replayed.
        law, params: the replayed law and its complete, checked parameters.
        recorded_law, recorded_params: what the bag says was running (``?`` / {} if it does not say).
        changed: parameters that differ from the recorded run's (all of them for another law).
        rate_source: where the desired force's rate came from: 'recorded' (the velocity field
            of force/desired) or 'finite difference' (of the desired force; not exact).
        notes: what the replay had to assume, one line each.
    """

    bag: Path
    law: str
    params: dict[str, Any]
    recorded_law: str
    recorded_params: dict[str, Any]
    changed: dict[str, Any]
    stamp_ns: np.ndarray
    t_s: np.ndarray
    desired_force_n: np.ndarray
    desired_rate_n_per_s: np.ndarray
    measured_force_n: np.ndarray
    position_m: np.ndarray
    recorded_command_v: np.ndarray
    replayed_command_v: np.ndarray
    rate_source: str = 'recorded'
    notes: list[str] = field(default_factory=list)
    missing_samples: int = 0
    first_gap_s: float | None = None

    @property
    def difference_v(self) -> np.ndarray:
        """Replayed minus recorded command [V]."""
        return self.replayed_command_v - self.recorded_command_v

    def summary(self) -> dict[str, Any]:
        """rms and max |.| of both commands and of their difference [V], and what was replayed."""
        def rms(a: np.ndarray) -> float:
            return float(np.sqrt(np.mean(a * a))) if a.size else float('nan')

        def peak(a: np.ndarray) -> float:
            return float(np.max(np.abs(a))) if a.size else float('nan')

        d = self.difference_v
        return {'kind': OPEN_LOOP, 'bag': str(self.bag), 'law': self.law, 'recorded_law': self.recorded_law,
                'changed': self.changed, 'samples': int(self.t_s.size), 'rate_source': self.rate_source,
                'recorded_rms_v': rms(self.recorded_command_v), 'recorded_max_v': peak(self.recorded_command_v),
                'replayed_rms_v': rms(self.replayed_command_v), 'replayed_max_v': peak(self.replayed_command_v),
                'difference_rms_v': rms(d), 'difference_max_v': peak(d),
                'difference_max_at_s': float(self.t_s[int(np.argmax(np.abs(d)))]) if d.size else float('nan'),
                'missing_samples': self.missing_samples, 'first_gap_s': self.first_gap_s}


def parse_sets(items: Sequence[str], law: str) -> dict[str, Any]:
    """``['sigma2=400', 'aitsmfc.rho=0.8']`` -> ``{'sigma2': 400, 'rho': 0.8}`` (values read as YAML).

    Raises:
        ParamError: not ``key=value``, or a ``<law>.`` prefix that names another law.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition('=')
        key = key.strip()
        if not sep or not key:
            raise ParamError(f'--set {item!r}: expected key=value, e.g. sigma2=400 or {law}.sigma2=400')
        prefix, dot, rest = key.partition('.')
        if dot:
            if prefix != law:
                raise ParamError(f'--set {item!r}: the replayed law is {law}, not {prefix}')
            key = rest
        try:
            out[key] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ParamError(f'--set {item!r}: {text!r} is not a value') from None
    return out


def replay_params(law: str, meta: Mapping[str, Any], sets: Mapping[str, Any]) -> tuple[dict[str, Any],
                                                                                          dict[str, Any]]:
    """The replayed law's parameters and what differs from the recorded run.

    The recorded law's recorded gains when ``law`` is the recorded law, else the law's
    Table I defaults; then ``sets``, checked against the law's schema.

    Raises:
        ParamError: an unknown law, an unknown parameter, or a value out of range.
    """
    schema = law_schema(law)
    recorded = dict(meta.get('law_params') or {}) if meta.get('law') == law else {}
    base = {k: v for k, v in recorded.items() if k in schema}
    params = schema.resolve({**base, **sets})
    if meta.get('law') == law:
        changed = {k: v for k, v in params.items() if k not in base or base[k] != v}
    else:
        changed = {k: v for k, v in params.items() if k in sets}
    return params, changed


def replay(run: RunData | str | Path, law: str, sets: Mapping[str, Any] | None = None,
           log: Any = None, topics: Mapping[str, str] | None = None) -> Replay:
    """Feed the recorded sensor stream of ``run`` into ``law`` open-loop, one sample at a time.

    Each sample gets the time ``k * t_s`` of its stamp, the recorded encoder position
    and force, the recorded desired force and its rate: the measurement the controller
    node built. A sample without a desired force gets 0 N and 0 N/s, as the controller
    commands before the first desired sample arrives.

    Args:
        run: a bag (path) or what :func:`force_analysis.bags.read_run` returned.
        law: the law to replay into (``force_controller.laws.LAWS``).
        sets: parameter changes (the law's own names).
        log: called with one line for every assumption (default: print to stderr).
        topics: role -> topic remaps (``--topic``, :func:`force_analysis.bags.parse_topic_remaps`)
            for a bag recorded under other names (a path only).

    Raises:
        BagReadError: not a readable bag, or none of the streams' topics in it.
        ParamError: a bad law or parameter.
        ReplayError: the bag holds no sample with force, encoder and command.
    """
    if not isinstance(run, RunData):
        paths = find_bags(run)
        if len(paths) != 1:
            raise ReplayError(f'{run}: holds {len(paths)} bags; replay one bag at a time')
        run = read_run(paths[0], topics=topics)
        require_streams(run)
    empty = [run.topics.get(role, ROLES[role]) for role in ('force', 'position', 'command')
             if not len(getattr(run, role))]
    if empty:
        raise ReplayError(f'{run.path}: no sample with force, encoder and command to replay (no samples on '
                          f'{", ".join(empty)}; name other topics with --topic ROLE=/TOPIC)')
    _, trace = analyse_run(run)
    if trace['t_s'].size == 0:
        missing = f' ({", ".join(run.missing)} missing)' if run.missing else ''
        raise ReplayError(f'{run.path}: no sample with force, encoder and command to replay{missing}')
    for note in run.notes:
        (log or (lambda line: print(line, file=sys.stderr)))(f'replay: {run.path}: {note}')
    return replay_trace(trace, run.meta or {}, run.path, law, sets, log)


def replay_trace(trace: Mapping[str, np.ndarray], meta: Mapping[str, Any], path: Path, law: str,
                 sets: Mapping[str, Any] | None = None, log: Any = None) -> Replay:
    """:func:`replay` on an aligned trace (:func:`force_analysis.analyze.analyse_run`) and the run metadata.

    Without ``desired_rate_n_per_s`` in the trace, the desired force's rate is a central
    finite difference of the desired force (logged; the replay is then not exact).
    """
    log = log or (lambda line: print(line, file=sys.stderr))
    params, changed = replay_params(law, meta, sets or {})
    n = int(trace['t_s'].size)
    notes: list[str] = []
    fd = np.array(trace['desired_force_n'], dtype=float)
    rate = trace.get('desired_rate_n_per_s')
    rate_source = 'recorded'
    if rate is None:
        rate_source = 'finite difference'
        t = trace['t_s']
        rate = np.gradient(np.nan_to_num(fd), t) if n > 1 else np.zeros(n)
        notes.append(f'{path}: the trace has no recorded desired-force rate (desired_rate_n_per_s); '
                     'using a central finite difference of the desired force: not exact')
    rate = np.array(rate, dtype=float)
    gaps = ~np.isfinite(fd)
    if gaps.any():
        notes.append(f'{path}: {int(gaps.sum())} samples without a desired force: given 0 N, 0 N/s '
                     '(what the controller commands before its first desired sample)')
    fd = np.where(gaps, 0.0, fd)
    rate = np.where(gaps | ~np.isfinite(rate), 0.0, rate)
    recorded_law = str(meta.get('law', '?'))
    if recorded_law == '?':
        notes.append(f'{path}: no run metadata: the recorded law and its gains are unknown')
    lockstep = meta.get('mode', 'lockstep') == 'lockstep'
    if not lockstep:
        notes.append(f'{path}: a real-time run: the controller stepped on the latest encoder and desired '
                     'samples, which may differ from the aligned ones by a sample; the replay is close, not exact')
    missing, first_gap = _gaps(trace['stamp_ns'], trace['t_s']) if lockstep else (0, None)
    if missing:
        notes.append(f'{path}: {missing} samples are not in the bag (the first after t = {first_gap:g} s): the '
                     'controller stepped on them, the replay cannot, so it is not exact from there on')
    for line in notes:
        log(f'replay: {line}')
    u = _step_law(law, params, trace['stamp_ns'], trace['position_m'], trace['measured_force_n'], fd, rate)
    return Replay(Path(path), law, params, recorded_law, dict(meta.get('law_params') or {}), changed,
                  trace['stamp_ns'], trace['t_s'], fd, rate, trace['measured_force_n'], trace['position_m'],
                  np.array(trace['command_v'], dtype=float), u, rate_source, notes, missing, first_gap)


def _gaps(stamp_ns: np.ndarray, t_s: np.ndarray) -> tuple[int, float | None]:
    """Lockstep samples absent from the trace (the graph steps every sample): (count, time before the first)."""
    k = np.array([itf.sample_index(int(s)) for s in stamp_ns.tolist()], dtype=np.int64)
    if k.size < 2:
        return 0, None
    step = np.diff(k)
    holes = np.flatnonzero(step > 1)
    if not holes.size:
        return 0, None
    return int(np.sum(step[holes] - 1)), float(t_s[holes[0]])


def _step_law(name: str, params: Mapping[str, Any], stamp_ns: np.ndarray, position_m: np.ndarray,
              force_n: np.ndarray, desired_n: np.ndarray, rate_n_per_s: np.ndarray) -> np.ndarray:
    """The law's command for each sample, given the samples in order (as force_controller's _step does)."""
    law = make_law(name, params)
    m = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    out = np.zeros(stamp_ns.size)
    stamps, xs, fs, fds, rates = (stamp_ns.tolist(), position_m.tolist(), force_n.tolist(), desired_n.tolist(),
                                  rate_n_per_s.tolist())
    step = law.step
    for k in range(len(stamps)):
        m.time_s = itf.sample_time_s(itf.sample_index(stamps[k]))
        m.position_m, m.force_n, m.desired_force_n, m.desired_force_rate_n_per_s = xs[k], fs[k], fds[k], rates[k]
        out[k] = float(step(m))
    return out


def _describe(law: str, changed: Mapping[str, Any]) -> str:
    label = LAW_LABELS.get(law, law)
    return label + (' (' + ', '.join(f'{k}={v:g}' if isinstance(v, float) else f'{k}={v}'
                                     for k, v in changed.items()) + ')' if changed else '')


def stem(rep: Replay, sets: Mapping[str, Any] | None = None) -> str:
    """Output file stem: ``<bag>_replay_<law>[_<key>-<value>...]``."""
    name = rep.bag.stem if rep.bag.is_file() else rep.bag.name
    extra = ''.join(f'_{k}-{v}' for k, v in (sets or {}).items())
    return re.sub(r'[^A-Za-z0-9_.+-]', '_', f'{name}_replay_{rep.law}{extra}')


def write_csv(rep: Replay, path: Path) -> Path:
    """One row per sample; a first ``#`` line says that this is an open-loop replay."""
    with path.open('w', newline='') as fh:
        fh.write(f'# {OPEN_LOOP} of {rep.bag}: {_describe(rep.law, rep.changed)} fed the sensor stream recorded '
                 f'under {rep.recorded_law}; {NOT_CLOSED}; desired rate: {rep.rate_source}\n')
        w = csv.writer(fh)
        w.writerow(['t_s', 'stamp_ns', 'recorded_command_v', 'open_loop_replayed_command_v',
                    'difference_v', 'desired_force_n', 'desired_rate_n_per_s', 'measured_force_n', 'position_m'])
        for row in zip(rep.t_s.tolist(), rep.stamp_ns.tolist(), rep.recorded_command_v.tolist(),
                       rep.replayed_command_v.tolist(), rep.difference_v.tolist(), rep.desired_force_n.tolist(),
                       rep.desired_rate_n_per_s.tolist(), rep.measured_force_n.tolist(), rep.position_m.tolist(),
                       strict=True):
            w.writerow([repr(v) for v in row])
    return path


def write_plot(rep: Replay, path: Path) -> Path:
    """Force (the input both laws saw), recorded vs replayed command, and their difference."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = rep.t_s
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, rep.desired_force_n, 'k--', lw=1.2, label='desired (recorded)')
    ax[0].plot(t, rep.measured_force_n, lw=0.8, label=f'measured (recorded, under {rep.recorded_law})')
    ax[0].set_ylabel('force [N]')
    ax[0].legend(fontsize=8)
    ax[1].plot(t, rep.recorded_command_v, lw=0.8, label=f'recorded: {_describe(rep.recorded_law, {})}')
    ax[1].plot(t, rep.replayed_command_v, lw=0.8, alpha=0.8,
               label=f'open-loop replayed: {_describe(rep.law, rep.changed)}')
    ax[1].set_ylabel('command [V]')
    ax[1].legend(fontsize=8)
    ax[2].plot(t, rep.difference_v * 1e3, lw=0.6, color='C3')
    ax[2].set_ylabel('replayed - recorded [mV]')
    ax[2].set_xlabel('time since the profile start [s]')
    name = rep.bag.stem if rep.bag.is_file() else rep.bag.name
    ax[0].set_title(f'{OPEN_LOOP} ({NOT_CLOSED})\n{_describe(rep.law, rep.changed)} on the sensor stream of '
                    f'{name}', fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def format_summary(rep: Replay) -> str:
    """The printed summary: a table of rms and max |.| [mV] under an OPEN-LOOP header."""
    s = rep.summary()
    lines = [f'{OPEN_LOOP} of {rep.bag} ({NOT_CLOSED})',
             f'  replayed {_describe(rep.law, rep.changed)} on the sensor stream recorded under '
             f'{_describe(rep.recorded_law, {})}; {s["samples"]} samples, '
             f'{rep.t_s[0]:g}-{rep.t_s[-1]:g} s; desired rate: {rep.rate_source}',
             *([f'  {rep.missing_samples} samples missing from the bag, the first after {rep.first_gap_s:g} s: '
                'not exact from there on'] if rep.missing_samples else []),
             '',
             f'| {OPEN_LOOP}: command | rms [mV] | max abs [mV] |',
             '|---|---|---|',
             f'| recorded ({rep.recorded_law}) | {s["recorded_rms_v"] * 1e3:.6g} | {s["recorded_max_v"] * 1e3:.6g} |',
             f'| open-loop replayed ({rep.law}) | {s["replayed_rms_v"] * 1e3:.6g} | '
             f'{s["replayed_max_v"] * 1e3:.6g} |',
             f'| difference (replayed - recorded) | {s["difference_rms_v"] * 1e3:.6g} | '
             f'{s["difference_max_v"] * 1e3:.6g} (at {s["difference_max_at_s"]:g} s) |']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 on bad input)."""
    ap = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n')[0])
    ap.add_argument('bag', help='one bag (rosbag2 folder or .mcap file)')
    ap.add_argument('--law', required=True, help='the law to replay into: pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help="a parameter of the replayed law (its own name, or '<law>.name'), e.g. sigma2=400")
    ap.add_argument('--out', default='out/replay', help='folder for the CSV and the figure')
    ap.add_argument('--no-plot', action='store_true')
    add_topic_option(ap)
    args = ap.parse_args(argv)
    try:
        law_schema(args.law)
        sets = parse_sets(args.set, args.law)
        rep = replay(args.bag, args.law, sets, topics=parse_topic_remaps(args.topic))
    except (BagReadError, ParamError, ReplayError, ValueError) as exc:
        print(f'replay: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = stem(rep, sets)
    written = [write_csv(rep, out / f'{name}.csv')]
    if not args.no_plot:
        written.append(write_plot(rep, out / f'{name}.png'))
    print(format_summary(rep))
    print(f'wrote {", ".join(str(p) for p in written)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
