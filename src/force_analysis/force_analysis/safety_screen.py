"""Offline safety screen: would the safety layer have tripped, or changed a command, on these runs?

Each run of an offline batch (:func:`force_analysis.runner.run_batch`) is put
through the safety layer's own cores, :class:`ear_force_safety.core.Supervisor`
and :class:`ear_force_safety.guard.CommandGuard`, with the parameters of
:data:`ear_force_safety.core.SAFETY_SCHEMA` (its defaults are config/safety.yaml),
sample by sample on the sample time, in the order the lockstep graph calls them:

* supervisor: ``on_force(f_k)``, ``on_position(x_k, v_k)``, ``on_command(u_k)``,
  then the watchdogs, ``check(t_k)``;
* guard (as membrane_sim calls it): ``command(u_k)``, then
  ``output(t_k, x_k, v_k, f_k)``, which is compared with ``u_k``.

``f_k`` is the measured force, ``x_k`` the encoder position, ``v_k`` the
encoder velocity the sim publishes, ``(x_k - x_{k-1}) / t_s`` (0 at k = 0), and
``u_k`` the law's command. Per run the screen reports the first trip (supervisor
or guard: reason and time; the run is not screened further, because from there
the graph's run would have differed) and every change the guard made to a
command (clamp, position or velocity block, stale command, retract).

**Transparent.** The runner has no safety layer in its loop. A run in which
nothing tripped and the guard's output equalled the law's command at every
sample is the run the graph would have made with the safety cores in its loop:
the cores only observe, except through the guard's output, and that was the
command itself. So a transparent screen of a batch says that the safety layer,
in the loop, would have given the same runs with zero trips.

Cost: the cores are scalar Python, 4.9 us of CPU per sample (both cores, all six
calls) on the 2-core CI machine; the simulation is vectorised over the seeds.
One law on the paper's four profiles and the default hold at 200 seeds is 8 M
samples: about 55 s of CPU, 40 of them in the cores (tests/test_no_spontaneous_trips.py
spreads it over 2 worker processes). ``python -m force_analysis.safety_screen
--seeds 200`` screens the four laws (4 x that; ``--jobs 2`` halves the wall
time; ``--profiles`` also takes ``step``). Measured on 2026-12-14 (4 laws x
those 5 profiles and the default step, 200 seeds, 257 s of CPU): no trip and
a transparent guard everywhere except MF-ITSMFC on the S-curve (11 of 200) and
on the default step (6 of 200), both ``velocity_limit`` at 0.84-0.88 s: while
the desired force is 0 N out of contact, that law drifts the stage back up to
1.2 mm and then approaches at up to 13 mm/s, over the 10 mm/s limit.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ear_force_common.params import ParamError, find_config, load_ros_params
from ear_force_safety.core import Supervisor, Trip
from ear_force_safety.guard import CommandGuard
from force_controller.laws import LAW_NAMES, law_params_from_ros
from membrane_sim.plant import Plant, PlantParams
from trajectory_server.profiles import Profile, make_profile

from .cases import CASE_BY_KEY, CASES
from .runner import WORKERS, RunResult, run_batch

GUARD_CHANGES = ('clamped', 'position_blocked', 'velocity_blocked', 'stale_outputs', 'retract_outputs')
"""The guard's counters that count a changed command (see CommandGuard.output)."""

DEFAULT_PROFILES: tuple[str, ...] = (*(c.key for c in CASES), 'hold')
"""What the screen runs by default: the paper's four profiles (force_analysis.cases) and the default hold."""

EXTRA_PROFILES: dict[str, dict[str, Any]] = {
    'hold': {'profile': 'hold'},
    'step': {'profile': 'step'},
}
"""Profiles besides the paper's cases, by name: each kind at its PROFILE_SCHEMA defaults."""


class ScreenError(ValueError):
    """A screen that cannot run (unknown law or profile name); the message says what is allowed."""


@dataclass(frozen=True)
class RunScreen:
    """What the safety cores made of one run.

    Attributes:
        seed: the run's noise seed.
        supervisor_trip, guard_trip: the first trip of each core, or None.
        guard_changes: per kind (:data:`GUARD_CHANGES`), how many samples the guard changed the command;
            ``changed`` counts every sample whose output differed from the command.
        first_change_s: time of the first changed command [s], or None.
        samples: samples screened (the whole run, or up to and including the first trip).
        peak_force_n: the largest measured force of the screened samples [N].
    """

    seed: int
    supervisor_trip: Trip | None
    guard_trip: Trip | None
    guard_changes: dict[str, int]
    first_change_s: float | None
    samples: int
    peak_force_n: float

    @property
    def trip(self) -> Trip | None:
        """The first trip of either core (the supervisor's when both trip at the same sample)."""
        trips = [t for t in (self.supervisor_trip, self.guard_trip) if t is not None]
        return min(trips, key=lambda t: t.time_s) if trips else None

    @property
    def transparent(self) -> bool:
        """No trip, and the guard passed every command unchanged."""
        return self.trip is None and self.guard_changes['changed'] == 0


@dataclass
class ScreenResult:
    """A screened batch: one law on one profile over seeds.

    Attributes:
        law: the law's name. profile: the profile's ``describe()``. runs: one :class:`RunScreen` per seed.
        sim_s, screen_s: wall time of the simulation and of the screen [s].
    """

    law: str
    profile: dict[str, Any]
    runs: list[RunScreen]
    sim_s: float = 0.0
    screen_s: float = 0.0
    label: str = field(default='')

    @property
    def tripped(self) -> list[RunScreen]:
        """The runs that tripped."""
        return [r for r in self.runs if r.trip is not None]

    @property
    def changed(self) -> list[RunScreen]:
        """The runs in which the guard changed a command."""
        return [r for r in self.runs if r.guard_changes['changed']]

    @property
    def transparent(self) -> bool:
        """Every run transparent: the safety cores in the loop would have given the same runs."""
        return all(r.transparent for r in self.runs)

    @property
    def peak_force_n(self) -> float:
        """The largest measured force over all runs [N]."""
        return max(r.peak_force_n for r in self.runs)

    def line(self) -> str:
        """One line: law, profile, runs, trips, guard changes, peak force, seconds."""
        trips = ', '.join(f'seed {r.seed}: {r.trip.describe()}' for r in self.tripped[:3]) or 'none'
        more = f' (+{len(self.tripped) - 3})' if len(self.tripped) > 3 else ''
        return (f'{self.law:10s} {self.label or self.profile.get("kind", "?"):11s} {len(self.runs):4d} runs  '
                f'trips {len(self.tripped):3d}  guard changed {len(self.changed):3d}  '
                f'peak {self.peak_force_n:.4f} N  {"transparent" if self.transparent else "NOT transparent"}  '
                f'sim {self.sim_s:5.1f} s  screen {self.screen_s:5.1f} s  first trips: {trips}{more}')


def screen_trace(t_s: Sequence[float] | np.ndarray, force_n: Sequence[float] | np.ndarray,
                 position_m: Sequence[float] | np.ndarray, command_v: Sequence[float] | np.ndarray,
                 safety_params: Mapping[str, Any] | None = None, seed: int = 0) -> RunScreen:
    """Put one run's trace through a fresh Supervisor and CommandGuard, sample by sample.

    Args:
        t_s: sample times [s] (uniform: ``k t_s``).
        force_n: measured force per sample [N]. position_m: encoder position [m].
        command_v: the law's command per sample [V].
        safety_params: SAFETY_SCHEMA values (missing: the defaults, = config/safety.yaml).
        seed: the run's seed, for the report.

    Returns:
        The screen of the run.

    Raises:
        ValueError: the arrays differ in length or hold fewer than 2 samples.
    """
    t, f, x, u = (np.asarray(a, dtype=float) for a in (t_s, force_n, position_m, command_v))
    n = len(t)
    if n < 2 or not len(f) == len(x) == len(u) == n:
        raise ValueError(f'screen_trace: need >= 2 samples of equal length, got t {n}, force {len(f)}, '
                         f'position {len(x)}, command {len(u)}')
    v = np.diff(x, prepend=x[0]) / (t[1] - t[0])       # as membrane_sim publishes the encoder velocity
    sup, guard = Supervisor(safety_params), CommandGuard(safety_params)
    on_force, on_position, on_command, check = sup.on_force, sup.on_position, sup.on_command, sup.check
    g_command, g_output = guard.command, guard.output
    tl, fl, xl, vl, ul = t.tolist(), f.tolist(), x.tolist(), v.tolist(), u.tolist()
    changed, first_change, k = 0, None, -1
    for k in range(n):
        tk, fk, xk, vk, uk = tl[k], fl[k], xl[k], vl[k], ul[k]
        on_force(fk, tk)
        on_position(xk, vk, tk)
        on_command(uk, tk)
        check(tk)
        g_command(uk, tk)
        if g_output(tk, xk, vk, fk) != uk:
            changed += 1
            if first_change is None:
                first_change = tk
        if sup.tripped is not None or guard.tripped is not None:
            break
    changes = {key: guard.counters[key] for key in GUARD_CHANGES}
    changes['changed'] = changed
    return RunScreen(seed, sup.tripped, guard.tripped, changes, first_change, k + 1, float(f[:k + 1].max()))


def screen_result(res: RunResult, safety_params: Mapping[str, Any] | None = None) -> list[RunScreen]:
    """Screen every run of a batch (or the one run of a single result) from :mod:`force_analysis.runner`."""
    if res.command_v.ndim == 1:
        return [screen_trace(res.t_s, res.measured_force_n, res.position_m, res.command_v, safety_params,
                             int(res.meta.get('seed', 0)))]
    seeds = res.meta.get('seeds', list(range(res.command_v.shape[1])))
    return [screen_trace(res.t_s, res.measured_force_n[:, i], res.position_m[:, i], res.command_v[:, i],
                         safety_params, int(seed)) for i, seed in enumerate(seeds)]


def default_law() -> tuple[str, dict[str, Any]]:
    """The law config/force_controller.yaml selects, with the gains it sets (Table I for the rest)."""
    flat = load_ros_params(find_config('force_controller.yaml'), 'force_controller')
    law = str(flat.get('law', 'aitsmfc'))
    return law, law_params_from_ros(flat, law)


def profile_by_name(name: str) -> Profile:
    """A paper case key (``scurve``, ``sine_0.5hz`` ...) or ``hold``/``step`` at their defaults.

    Raises:
        ScreenError: an unknown name.
    """
    if name in CASE_BY_KEY:
        return CASE_BY_KEY[name].profile()
    if name in EXTRA_PROFILES:
        return make_profile(EXTRA_PROFILES[name])
    raise ScreenError(f'profile {name!r} is unknown; allowed: {", ".join([*CASE_BY_KEY, *EXTRA_PROFILES])}')


def screen(law: str, profile: Profile | str, seeds: Sequence[int], plant: PlantParams | None = None,
           law_params: Mapping[str, Any] | None = None,
           safety_params: Mapping[str, Any] | None = None) -> ScreenResult:
    """Run ``law`` on ``profile`` over ``seeds`` offline (one vectorised batch) and screen every run.

    Args:
        law: a law name (force_controller.laws). profile: a profile or a name for :func:`profile_by_name`.
        seeds: the noise seeds, one run each.
        plant: the plant (default: config/membrane_sim.yaml). law_params: the law's gains (Table I for
            the rest). safety_params: SAFETY_SCHEMA values (default: its defaults).

    Returns:
        The screened batch, with the seconds spent simulating and screening.
    """
    if law not in LAW_NAMES:
        raise ScreenError(f'law {law!r} is unknown; allowed: {", ".join(LAW_NAMES)}')
    label = profile if isinstance(profile, str) else ''
    prof = profile_by_name(profile) if isinstance(profile, str) else profile
    plant = PlantParams.from_file() if plant is None else plant
    t0 = time.perf_counter()
    res = run_batch(law, prof, plant, list(seeds), law_params=law_params)
    t1 = time.perf_counter()
    runs = screen_result(res, safety_params)
    return ScreenResult(law, prof.describe(), runs, t1 - t0, time.perf_counter() - t1, label or prof.kind)


@dataclass(frozen=True)
class IdleRun:
    """A run with the safety cores in the loop: an enabled law at 0 N desired, then a profile.

    Attributes:
        seed: the noise seed. trip: the first trip (supervisor or guard), or None.
        start_position_m: the encoder when the profile started [m] (None: it tripped before).
        min_position_m: the lowest encoder reading [m]. peak_force_n: the largest true force [N].
        position_blocked: samples at which the guard refused to drive further (its retreat stop or position_max).
    """

    seed: int
    trip: Trip | None
    start_position_m: float | None
    min_position_m: float
    peak_force_n: float
    position_blocked: int


def idle_then_profile(law: str, profile: Profile | str, seed: int, idle_s: float,
                      safety_params: Mapping[str, Any] | None = None, law_params: Mapping[str, Any] | None = None,
                      plant: PlantParams | None = None) -> IdleRun:
    """The law enabled ``idle_s`` on an idle plant (0 N desired) before ``profile``, guard and supervisor in the loop.

    What a real-time graph does when the profile starts late after the enable (a slow start call, a busy
    machine): off the membrane the force reads noise around 0 N and cannot go below it, so the law's
    integral action walks the stage back until the guard stops it. Then, as the session does, the law is
    reset and the profile runs from wherever the stage stands. Unlike :func:`screen`, the guard's output,
    not the law's command, drives the plant, in membrane_sim's order per sample: measure; the supervisor's
    ``on_force``, ``on_position``, ``on_command``, ``check``; the guard's ``command`` and ``output``; the plant
    steps with that output. Scalar Python: about 40 us per sample, so a few seeds, not hundreds.

    Args:
        law: a law name. profile: a profile or a name for :func:`profile_by_name`. seed: the noise seed.
        idle_s: how long the law runs at 0 N desired first [s].
        safety_params, law_params, plant: as :func:`screen`.

    Returns:
        The run's first trip (it ends there), where the stage stood and the force peak.
    """
    from force_controller.core import Measurement
    from force_controller.laws import make_law

    prof = profile_by_name(profile) if isinstance(profile, str) else profile
    ctl = make_law(law, law_params)
    p = Plant(PlantParams.from_file() if plant is None else plant, seed=seed)
    sup, guard = Supervisor(safety_params), CommandGuard(safety_params)
    ts = p.p.timing_sample_time_s
    n_idle = int(round(idle_s / ts))
    n = n_idle + int(round(prof.duration_s / ts)) + 1
    meas = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    x_prev: float | None = None
    trip: Trip | None = None
    start: float | None = None
    x_min, f_peak = float('inf'), 0.0
    for k in range(n):
        t = k * ts
        x, f = p.measure()
        v = 0.0 if x_prev is None else (x - x_prev) / ts      # as membrane_sim publishes the encoder velocity
        x_prev = x
        if k == n_idle:
            ctl.reset()                                        # the session's force_controller/reset
            start = x
        fd, fdd = (0.0, 0.0) if k < n_idle else prof.evaluate((k - n_idle) * ts)
        meas.time_s, meas.position_m, meas.force_n = t, x, f
        meas.desired_force_n, meas.desired_force_rate_n_per_s = fd, fdd
        u = ctl.step(meas)
        sup.on_force(f, t)
        sup.on_position(x, v, t)
        sup.on_command(u, t)
        sup.check(t)
        guard.command(u, t)
        y = guard.output(t, x, v, f)
        x_min, f_peak = min(x_min, x), max(f_peak, float(p.f_true))
        trip = sup.tripped or guard.tripped
        if trip is not None:
            break
        p.step(y)
    return IdleRun(seed, trip, start, x_min, f_peak, guard.counters['position_blocked'])


def _screen_job(args: tuple[str, str, list[int], dict[str, Any]]) -> ScreenResult:
    law, name, seeds, gains = args
    return screen(law, name, seeds, law_params=gains)


def screen_matrix(laws: Sequence[str], profiles: Sequence[str], seeds: Sequence[int],
                  jobs: int = 1) -> Iterator[ScreenResult]:
    """Screen every law on every named profile, in that order, ``jobs`` batches at a time.

    The law config/force_controller.yaml selects runs with the gains it sets there; the others at Table I.

    Args:
        laws: law names. profiles: names for :func:`profile_by_name`. seeds: the seeds of every batch.
        jobs: worker processes (fresh interpreters, :data:`force_analysis.runner.WORKERS`); 1: in this one.

    Yields:
        One :class:`ScreenResult` per (law, profile), as each finishes in order.

    Raises:
        ScreenError: an unknown law or profile name, or ``jobs`` < 1 (before anything runs).
    """
    for name in profiles:
        profile_by_name(name)
    for law in laws:
        if law not in LAW_NAMES:
            raise ScreenError(f'law {law!r} is unknown; allowed: {", ".join(LAW_NAMES)}')
    if jobs < 1:
        raise ScreenError(f'jobs = {jobs} must be at least 1')
    default, default_gains = default_law()
    work = [(law, name, list(seeds), default_gains if law == default else {}) for law in laws for name in profiles]
    return _run(work, jobs)


def _run(work: list[tuple[str, str, list[int], dict[str, Any]]], jobs: int) -> Iterator[ScreenResult]:
    if jobs == 1:
        yield from map(_screen_job, work)
        return
    with ProcessPoolExecutor(min(jobs, len(work)), mp_context=WORKERS) as pool:
        yield from pool.map(_screen_job, work)


def main(argv: list[str] | None = None) -> int:
    """``python -m force_analysis.safety_screen``: screen laws x profiles over seeds; exit 1 on any trip."""
    ap = argparse.ArgumentParser(prog='python -m force_analysis.safety_screen', description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=200, help='runs per law and profile (seeds 0..N-1; default 200)')
    ap.add_argument('--laws', nargs='+', default=list(LAW_NAMES), help=f'default: all ({", ".join(LAW_NAMES)})')
    ap.add_argument('--profiles', nargs='+', default=list(DEFAULT_PROFILES),
                    help=f'paper case keys, hold, step (default: {" ".join(DEFAULT_PROFILES)})')
    ap.add_argument('--jobs', type=int, default=1, help='worker processes (default 1)')
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    results: list[ScreenResult] = []
    try:
        if args.seeds < 1:
            raise ScreenError(f'--seeds {args.seeds} must be at least 1')
        batches = screen_matrix(args.laws, args.profiles, range(args.seeds), args.jobs)
        print(f'safety screen: {len(args.laws)} laws x {len(args.profiles)} profiles x {args.seeds} seeds, '
              'SAFETY_SCHEMA defaults (config/safety.yaml)', flush=True)
        for result in batches:
            results.append(result)
            print(result.line(), flush=True)
    except (ParamError, ScreenError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    bad = [r for r in results if not r.transparent]
    print(f'{sum(len(r.runs) for r in results)} runs in {time.perf_counter() - t0:.1f} s: '
          + ('every run transparent, zero trips' if not bad else
             f'{sum(len(r.tripped) for r in bad)} trips, {sum(len(r.changed) for r in bad)} runs with the guard '
             f'changing a command, in {len(bad)} of {len(results)} batches'))
    return 1 if bad else 0


if __name__ == '__main__':
    raise SystemExit(main())
