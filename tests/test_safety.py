"""The safety layer: the supervisor's trips, the drivers' command guard, its defaults, and the node over DDS."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ear_force_common.params import ParamError, load_ros_params
from ear_force_safety.core import (
    NODE_SCHEMA,
    REASONS,
    RETRACT_REASONS,
    SAFETY_SCHEMA,
    Supervisor,
    Trip,
    resolve,
)
from ear_force_safety.guard import CommandGuard

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = SAFETY_SCHEMA.defaults()
TS = 0.001                                   # the graph's 1 kHz sample time
RUPTURE_MAX_N = 0.443                        # highest measured human eardrum breaking load (the paper's [41])


# -- schema and config ---------------------------------------------------------------------------------

def test_schema_has_the_api_keys_with_units_ranges_and_descriptions() -> None:
    required = {'force_limit_n', 'force_timeout_s', 'command_timeout_s', 'voltage_limit_v', 'position_min_m',
                'position_max_m', 'velocity_limit_m_per_s', 'nonfinite_limit', 'retract_distance_m',
                'retract_voltage_v', 'retract_timeout_s'}
    assert required <= set(SAFETY_SCHEMA.names())
    for spec in (*SAFETY_SCHEMA.specs, *NODE_SCHEMA.specs):
        assert spec.unit and len(spec.description) > 30, spec.name
        assert not spec.live, f'{spec.name}: a safety limit must not change while the loop runs'
        spec.check(spec.default)              # every default inside its own range
    assert resolve(None) == DEFAULTS
    assert RETRACT_REASONS <= set(REASONS)


def test_config_file_equals_the_schema_defaults() -> None:
    """config/safety.yaml is a real ROS 2 parameter file holding exactly the schema's defaults."""
    loaded = load_ros_params(ROOT / 'config' / 'safety.yaml', 'safety_supervisor')
    expected = {**DEFAULTS, **NODE_SCHEMA.defaults()}
    assert set(loaded) == set(expected)
    for name, value in expected.items():
        assert loaded[name] == value and type(loaded[name]) is type(value), name


@pytest.mark.parametrize(('overrides', 'match'), [
    ({'force_limit_n': 0.0}, r'force_limit_n = 0 is outside \(0, 1\]'),
    ({'voltage_limit_v': 12.0}, r'voltage_limit_v = 12 is outside \(0, 10\]'),
    ({'position_min_m': 0.001, 'position_max_m': 0.001}, 'position_min_m = 0.001 m must be below position_max_m'),
    ({'nonfinite_limit': 2.5}, 'whole number'),
    ({'position_min_m': -0.001, 'position_max_m': 0.0009, 'retreat_margin_m': 0.002},
     r'position_min_m \+ retreat_margin_m = 0.001 m must be below position_max_m'),
])
def test_bad_parameters_are_refused_with_the_reason(overrides: dict, match: str) -> None:
    for cls in (Supervisor, CommandGuard):
        with pytest.raises(ParamError, match=match):
            cls(overrides)


def test_defaults_let_the_papers_experiments_run(plant_params) -> None:
    """Every law on the S-curve and the 1 Hz sine (the fastest profile): no trip, no clamp, no block."""
    from force_analysis.runner import run_one
    from trajectory_server.profiles import make_profile

    worst = {'force_n': 0.0, 'voltage_v': 0.0, 'velocity_m_per_s': 0.0}
    for law in ('pi', 'mb_itsmfc', 'mf_itsmfc', 'aitsmfc'):
        for profile in ({'profile': 'scurve'}, {'profile': 'sine', 'sine.frequency_hz': 1.0}):
            run = run_one(law, make_profile({**profile, 'scurve.duration_s': 3.0, 'sine.duration_s': 3.0}),
                          plant_params, seed=1)
            sup, guard = Supervisor(DEFAULTS), CommandGuard(DEFAULTS)
            x, f, u = run.position_m, run.measured_force_n, run.command_v
            v = np.concatenate([[0.0], np.diff(x) / TS])
            for k, t in enumerate(run.t_s):
                t = float(t)
                assert sup.on_force(float(f[k]), t) is None
                assert sup.on_position(float(x[k]), float(v[k]), t) is None
                guard.command(float(u[k]), t)
                assert guard.output(t, float(x[k]), float(v[k]), float(f[k])) == float(u[k])
                assert sup.on_command(float(u[k]), t) is None
                assert sup.check(t + 0.5 * TS) is None
            assert sup.tripped is None and guard.tripped is None, (law, profile)
            assert guard.counters['clamped'] == guard.counters['position_blocked'] == 0
            assert guard.counters['velocity_blocked'] == guard.counters['stale_outputs'] == 0
            worst = {'force_n': max(worst['force_n'], float(f.max())),
                     'voltage_v': max(worst['voltage_v'], float(np.abs(u).max())),
                     'velocity_m_per_s': max(worst['velocity_m_per_s'], float(np.abs(v).max()))}
    # The margins docs/safety.md quotes: the limits sit well above what the laws do.
    assert worst['force_n'] < 0.21 < 0.30 == DEFAULTS['force_limit_n']
    assert worst['voltage_v'] < 0.6 and worst['velocity_m_per_s'] < 0.0075


# -- the supervisor --------------------------------------------------------------------------------------

def feed_force(sup: Supervisor, values: list[float], t0: float = 0.0) -> list[Trip | None]:
    return [sup.on_force(f, t0 + k * TS) for k, f in enumerate(values)]


def test_force_limit_trips_on_the_first_sample_over_it_and_latches() -> None:
    sup = Supervisor(DEFAULTS)
    trips = feed_force(sup, [0.1, 0.2, 0.29, 0.30, 0.34, 0.1])
    assert trips[:4] == [None] * 4                        # 0.30 N is the limit itself: not above it
    trip = trips[4]
    assert trip == Trip('force_limit', 4 * TS, {'force_n': 0.34, 'limit_n': 0.30}) and trip.retracts
    assert trips[5] is None and sup.tripped is trip       # latched: back below the limit does not clear it
    assert sup.check(1.0) is None and sup.tripped is trip  # a later watchdog does not replace the first cause
    assert sup.counters['trips'] == 1 and sup.counters['force_samples'] == 6


def test_a_sample_checked_late_trips_sample_late_and_holds_zero_volts() -> None:
    """A supervisor that runs behind (docs/safety.md, "A late supervisor"): a sample checked more than
    sample_age_limit_s (50 ms) after its stamp trips, whatever its value, once its stream has been current; up to the
    limit, without an age, or before the stream was ever current (a start-up backlog), not."""
    limit = DEFAULTS['sample_age_limit_s']
    assert limit == 0.05
    sup = Supervisor(DEFAULTS)
    assert sup.on_force(0.1, 0.000, age_s=0.001) is None                # current: the check is armed
    assert sup.on_force(0.1, 0.001, age_s=limit) is None                # at the limit: not above it
    assert sup.on_force(0.1, 0.002, age_s=None) is None                 # no stamp to judge (sim time)
    assert sup.on_force(0.1, 0.003, age_s=-5.0) is None                 # stamped ahead: the controller's case
    assert sup.on_position(0.0, 0.0, 0.004, age_s=0.049) is None
    trip = sup.on_force(0.1, 0.005, age_s=0.062)
    assert trip == Trip('sample_late', 0.005, {'force_age_s': 0.062, 'limit_s': limit}) and not trip.retracts
    assert sup.tripped is trip
    fresh = Supervisor(DEFAULTS)
    assert fresh.on_position(0.0, 0.0, 0.0, age_s=0.2) is None            # a start-up backlog: not armed yet
    assert fresh.counters['late_samples_before_current'] == 1
    assert fresh.on_position(0.0, 0.0, 0.001, age_s=0.01) is None         # current: armed from here on
    late_x = fresh.on_position(0.0, 0.0, 0.002, age_s=0.2)
    assert late_x is not None and late_x.reason == 'sample_late' and late_x.values['position_age_s'] == 0.2


def test_a_late_sample_over_the_force_limit_trips_force_limit() -> None:
    """The more specific trip wins: over the limit and late is force_limit (with its retract), not sample_late."""
    trip = Supervisor(DEFAULTS).on_force(0.34, 0.0, age_s=0.08)
    assert trip is not None and trip.reason == 'force_limit' and trip.retracts


def test_sample_age_limit_zero_turns_the_check_off() -> None:
    sup = Supervisor({**DEFAULTS, 'sample_age_limit_s': 0.0})
    assert sup.on_force(0.1, 0.0, age_s=10.0) is None and sup.on_position(0.0, 0.0, 0.001, age_s=10.0) is None


def test_reset_is_refused_while_the_force_is_over_the_limit_and_accepted_after() -> None:
    sup = Supervisor(DEFAULTS)
    feed_force(sup, [0.1, 0.35])
    ok, why = sup.reset(0.002)
    assert not ok and 'force 0.35 N still above the limit 0.3 N' in why and 'force_limit latched' in why
    assert sup.tripped is not None and sup.counters['resets_refused'] == 1
    sup.on_force(0.12, 0.003)
    assert sup.reset(0.004) == (True, 'reset: force_limit cleared')
    assert sup.tripped is None and sup.counters['resets'] == 1
    assert sup.reset(0.005) == (True, 'not tripped')


def test_negative_force_trips_untared_sensor() -> None:
    sup = Supervisor(DEFAULTS)
    trip = sup.on_force(-0.2, 0.0)
    assert trip is not None and trip.reason == 'force_low' and not trip.retracts
    ok, why = sup.reset(0.001)
    assert not ok and 'tare the sensor' in why


def test_stale_force_trips_after_its_timeout_only_once_armed() -> None:
    sup = Supervisor(DEFAULTS)
    assert sup.check(10.0) is None                        # no force sample yet: not armed, no trip
    timeout = DEFAULTS['force_timeout_s']
    sup.on_force(0.1, 10.0)
    assert sup.check(10.0 + timeout - 1e-4) is None
    trip = sup.check(10.0 + timeout + 1e-4)
    assert trip is not None and trip.reason == 'force_stale'
    assert trip.values['age_s'] == pytest.approx(timeout + 1e-4) and trip.values['timeout_s'] == timeout
    ok, why = sup.reset(10.1)
    assert not ok and 'force stream stale' in why         # the stream is still stale
    sup.on_force(0.1, 10.101)
    assert sup.reset(10.101)[0]
    sup.on_force(0.1, 1.0)                                # lockstep times are exact multiples of 1 ms:
    assert sup.check(1.0 + timeout) is None               # 1.050 - 1.000 > 0.050 in floats is not a trip,
    assert sup.check(1.0 + timeout + TS).reason == 'force_stale'   # the next sample is


def test_a_stream_the_caller_knows_to_be_delivering_is_exempt_from_its_watchdog() -> None:
    """On sim time the node passes the streams that still deliver by the wall clock (SafetySupervisorNode.delivering):
    stale by the clock alone, they do not trip; the others still do, and a held stream trips once it is not passed."""
    sup = Supervisor(DEFAULTS)
    timeout = DEFAULTS['force_timeout_s']
    sup.on_force(0.1, 1.0)
    sup.on_position(0.0, 0.0, 1.0)
    assert sup.fresh_samples == {'force': 1, 'position': 1, 'command': 0}
    late = 1.0 + timeout + 0.2
    assert sup.check(late, delivering={'force', 'position'}) is None
    assert sup.counters['stale_while_delivering'] == 1
    trip = sup.check(late, delivering={'force'})          # the encoder is not delivering: it trips
    assert trip is not None and trip.reason == 'position_stale'
    held = Supervisor(DEFAULTS)
    held.on_force(0.1, 1.0)
    assert held.check(late, delivering={'force'}) is None
    assert held.check(late + 0.001).reason == 'force_stale'                 # no longer delivering
    assert held.timeout_s('force') == timeout and held.timeout_s('command') == DEFAULTS['command_trip_timeout_s']


def test_watchdogs_armed_from_the_start_when_configured() -> None:
    sup = Supervisor({**DEFAULTS, 'arm_on_first_sample': False})
    assert sup.check(5.0) is None                         # the first call starts the clock
    sup.on_force(0.0, 5.001)
    sup.on_position(0.0, 0.0, 5.001)
    assert sup.check(5.0 + DEFAULTS['command_trip_timeout_s']) is None
    trip = sup.check(5.001 + DEFAULTS['command_trip_timeout_s'])
    assert trip is not None and trip.reason == 'command_stale'   # no command ever came


def test_stale_command_and_position_trip_the_supervisor() -> None:
    for feed, reason, timeout in ((lambda s, t: s.on_command(0.1, t), 'command_stale', 'command_trip_timeout_s'),
                                  (lambda s, t: s.on_position(0.0, 0.0, t), 'position_stale', 'position_timeout_s')):
        sup = Supervisor({**DEFAULTS, timeout: 0.05})
        feed(sup, 0.0)
        assert sup.check(0.05) is None
        trip = sup.check(0.0501)
        assert trip is not None and trip.reason == reason


def test_nonfinite_values_are_ignored_counted_and_trip_over_the_limit() -> None:
    sup = Supervisor(DEFAULTS)
    sup.on_force(0.1, 0.0)
    for k in range(1, 6):                                 # nonfinite_limit = 5 are tolerated ...
        assert sup.on_force(math.nan if k % 2 else math.inf, k * TS) is None
    assert sup.counters['nonfinite_force'] == 5 and sup.tripped is None and sup.force_n == 0.1
    sup.on_force(0.1, 0.006)
    trip = sup.on_force(-math.inf, 0.007)                 # ... the sixth since the last reset trips
    assert trip is not None and trip.reason == 'nonfinite_force' and trip.values['count'] == 6
    ok, why = sup.reset(0.008)
    assert not ok and 'the last force sample was not finite' in why
    sup.on_force(0.1, 0.009)
    assert sup.reset(0.009)[0]
    assert sup.on_force(math.nan, 0.010) is None          # the count starts again after a reset
    assert sup.counters['nonfinite_force'] == 7           # the counter is the total


def test_nonfinite_samples_do_not_feed_the_watchdog() -> None:
    sup = Supervisor({**DEFAULTS, 'nonfinite_limit': 1000})
    sup.on_command(0.0, 0.0)
    for k in range(1, 100):
        sup.on_command(math.nan, k * TS)
        sup.on_force(0.1, k * TS)
        sup.on_position(0.0, 0.0, k * TS)
        trip = sup.check(k * TS)
        if trip is not None:
            break
    assert trip is not None and trip.reason == 'command_stale' and k == 51   # the NaN never refreshed it


@pytest.mark.parametrize(('x', 'v', 'reason'), [
    (0.00091, 0.0, 'position_max'), (-0.0051, 0.0, 'position_min'), (0.0005, 0.0101, 'velocity_limit'),
    (0.0005, -0.0101, 'velocity_limit'), (0.0009, 0.01, None), (-0.005, -0.01, None),
])
def test_position_and_velocity_limits(x: float, v: float, reason: str | None) -> None:
    sup = Supervisor(DEFAULTS)
    trip = sup.on_position(x, v, 0.0)
    if reason is None:                                    # the limits themselves are allowed
        assert trip is None and sup.reset(0.001) == (True, 'not tripped')
        return
    assert trip is not None and trip.reason == reason and trip.retracts == (reason == 'position_max')
    ok, why = sup.reset(0.001)
    assert not ok and 'still' in why
    sup.on_position(0.0, 0.0, 0.002)
    assert sup.reset(0.002)[0]


def test_nonfinite_encoder_velocity_counts_as_a_nonfinite_position_sample() -> None:
    sup = Supervisor({**DEFAULTS, 'nonfinite_limit': 0})
    trip = sup.on_position(0.0, math.nan, 0.0)
    assert trip is not None and trip.reason == 'nonfinite_position' and sup.counters['nonfinite_position'] == 1


def test_estop_trips_at_once_overrides_a_watchdog_trip_and_resets() -> None:
    sup = Supervisor(DEFAULTS)
    sup.on_force(0.1, 0.0)
    assert sup.check(0.06).reason == 'force_stale'
    trip = sup.estop(0.061)
    assert trip.reason == 'estop' and trip.retracts and sup.tripped is trip
    assert sup.estop(0.062) is trip                       # a second press keeps the first e-stop
    sup.on_force(0.1, 0.063)
    assert sup.reset(0.063) == (True, 'reset: estop cleared')
    assert sup.counters['trips'] == 2


# -- the command guard ------------------------------------------------------------------------------------

def test_guard_clamps_to_the_soft_voltage_limit() -> None:
    g = CommandGuard(DEFAULTS)
    for u, expected in ((7.0, 5.0), (-12.0, -5.0), (3.5, 3.5), (-1.6, -1.6)):   # the paper's -1.6..+3.5 V pass
        g.command(u, 0.0)
        assert g.output(0.0, 0.0) == expected
    assert g.counters['clamped'] == 2


def test_guard_command_watchdog_zero_volts_within_the_timeout_plus_one_sample() -> None:
    g = CommandGuard(DEFAULTS)
    assert g.output(0.0, 0.0) == 0.0                      # no command yet: 0 V
    out = []
    for k in range(40):                                   # a 1 kHz driver; commands stop after sample 9
        if k < 10:
            g.command(0.2, k * TS)
        out.append(g.output(k * TS, 0.0))
    first_zero = out.index(0.0)
    assert out[:first_zero] == [0.2] * first_zero and set(out[first_zero:]) == {0.0}
    delay_s = (first_zero - 9) * TS                       # from the last command to the first 0 V sample
    assert DEFAULTS['command_timeout_s'] < delay_s <= DEFAULTS['command_timeout_s'] + TS
    g.command(0.3, 40 * TS)                               # not latched: a fresh command resumes
    assert g.output(40 * TS, 0.0) == 0.3 and g.tripped is None


def test_guard_position_and_velocity_soft_limits_block_only_the_offending_direction() -> None:
    g = CommandGuard(DEFAULTS)
    g.command(1.0, 0.0)
    assert g.output(0.0, 0.0009) == 0.0                   # at position_max: no further push
    assert g.output(0.0, 0.0008) == 1.0
    assert g.output(0.0, 0.0005, 0.012) == 0.0            # faster than the limit towards the membrane
    assert g.output(0.0, 0.0005, -0.012) == 1.0           # braking a fast retreat is allowed
    g.command(-1.0, 0.0)
    assert g.output(0.0, 0.0009) == -1.0                  # backing off the limit is allowed
    assert g.output(0.0, -0.0044) == -1.0                 # inside the retreat stop
    assert g.output(0.0, g.retreat_stop_m) == 0.0         # at position_min + retreat_margin_m: no further retreat
    assert g.output(0.0, -0.005) == 0.0                   # nor at position_min
    assert g.counters['position_blocked'] == 3 and g.counters['velocity_blocked'] == 1
    assert g.tripped is None                              # soft limits: the supervisor does the tripping


def push_into_membrane(plant_params, u_push: float, seed: int = 0, n: int = 1500, **overrides: float) -> dict:
    """A runaway controller: a constant push into the simulated membrane through the guard at 1 kHz."""
    from membrane_sim.plant import Plant

    plant, guard = Plant(plant_params, seed=seed), CommandGuard({**DEFAULTS, **overrides})
    rows, x_prev = [], None
    for k in range(n):
        t = k * TS
        x, f = plant.measure()
        v = 0.0 if x_prev is None else (x - x_prev) / TS
        x_prev = x
        guard.command(u_push, t)
        u = guard.output(t, x, v, f)
        rows.append((t, x, f, plant.f_true, u, guard.tripped is not None, guard.retracting))
        plant.step(u)
    t, x, f, f_true, u, tripped, retracting = (np.array(c) for c in zip(*rows, strict=True))
    return {'t': t, 'x': x, 'f': f, 'f_true': f_true, 'u': u, 'tripped': tripped.astype(bool),
            'retracting': retracting.astype(bool), 'guard': guard}


@pytest.mark.parametrize('u_push', [0.2, 1.0, 5.0])
def test_force_limit_in_the_guard_retracts_the_distance_then_holds_zero(plant_params, u_push: float) -> None:
    r = push_into_membrane(plant_params, u_push)
    guard = r['guard']
    over = np.flatnonzero(r['f'] > DEFAULTS['force_limit_n'])
    k_trip = int(np.flatnonzero(r['tripped'])[0])
    assert k_trip == over[0]                              # on the first sample over the limit
    assert guard.tripped.reason == 'force_limit' and guard.tripped.time_s == pytest.approx(k_trip * TS)
    assert r['u'][k_trip] == -DEFAULTS['retract_voltage_v']     # the same sample already retracts
    assert r['f_true'].max() < 0.33 < RUPTURE_MAX_N       # overshoot bounded by the 1-sample delay and v limit
    end = int(np.flatnonzero(r['tripped'] & ~r['retracting'])[0])
    assert guard.retract_end == 'distance'
    x_trip = r['x'][k_trip]
    assert r['x'][end] <= x_trip - DEFAULTS['retract_distance_m'] < r['x'][end - 1]
    assert set(r['u'][k_trip:end]) <= {-DEFAULTS['retract_voltage_v'], 0.0}   # retract, or coast when too fast
    assert (end - k_trip) * TS < 0.2                      # about 0.16 s for 1 mm at 0.5 V in the sim
    assert np.all(r['u'][end:] == 0.0) and r['f_true'][-1] == 0.0   # then 0 V, off the membrane


def test_retract_ends_on_its_timeout_without_a_position_and_at_position_min() -> None:
    g = CommandGuard(DEFAULTS)
    g.command(1.0, 0.0)
    g.trip('estop', 0.0, None)
    out = [g.output(k * TS, None) for k in range(600)]
    n = int(DEFAULTS['retract_timeout_s'] / TS)
    assert out[:n] == [-DEFAULTS['retract_voltage_v']] * n and set(out[n:]) == {0.0}
    assert g.retract_end == 'timeout' and g.tripped.reason == 'estop'
    g = CommandGuard(DEFAULTS)
    g.trip('force_limit', 0.0, -0.0040)
    assert g.retreat_stop_m == pytest.approx(DEFAULTS['position_min_m'] + DEFAULTS['retreat_margin_m'])
    assert g.output(0.001, -0.0044) == -0.5 and g.output(0.002, g.retreat_stop_m) == 0.0   # the stop, not 1 mm
    assert g.retract_end == 'position_min'


def test_the_retreat_stop_sits_inside_position_min_by_its_margin(plant_params) -> None:
    """A law driving back at -0.5 V through the guard into the plant comes to rest inside position_min, where
    the supervisor trips; with the stop at position_min itself (margin 0) the stage's coast crosses it."""

    def drive_back(margin: float) -> tuple[float, Supervisor]:
        r = push_into_membrane(plant_params, -0.5, n=3000, retreat_margin_m=margin)
        sup = Supervisor({'retreat_margin_m': margin})
        v = np.diff(r['x'], prepend=r['x'][0]) / TS               # as push_into_membrane hands the guard
        for t, x, vk in zip(r['t'].tolist(), r['x'].tolist(), v.tolist(), strict=True):
            sup.on_position(x, vk, t)
        return float(r['x'].min()), sup

    x_min, sup = drive_back(DEFAULTS['retreat_margin_m'])
    assert sup.tripped is None
    assert DEFAULTS['position_min_m'] < x_min < DEFAULTS['position_min_m'] + DEFAULTS['retreat_margin_m']
    x_min, sup = drive_back(0.0)
    assert x_min < DEFAULTS['position_min_m'] and sup.tripped is not None and sup.tripped.reason == 'position_min'


def test_guard_nonfinite_commands_are_ignored_then_trip() -> None:
    g = CommandGuard(DEFAULTS)
    g.command(0.2, 0.0)
    for k in range(1, 6):
        g.command(math.nan, k * 1e-4)
        assert g.output(k * 1e-4, 0.0) == 0.2              # ignored: the last finite command still holds
    assert g.counters['nonfinite_command'] == 5 and g.tripped is None
    g.command(math.inf, 0.0006)
    assert g.tripped.reason == 'nonfinite_command' and g.output(0.0006, 0.0) == 0.0
    assert not g.retracting                                # a data fault holds 0 V, no motion


def test_guard_external_trips_hold_zero_escalate_to_retract_and_reset() -> None:
    g = CommandGuard(DEFAULTS)
    g.command(0.4, 0.0)
    g.trip('command_stale', 0.0, 0.0005)                   # the supervisor's safety/tripped
    assert g.output(0.001, 0.0005, 0.0, 0.2) == 0.0 and not g.retracting
    assert g.output(0.002, 0.0006, 0.0, 0.31) == -0.5      # then the force limit: retract anyway
    assert g.tripped.reason == 'command_stale' and g.retracting
    g.reset()
    assert g.tripped is None and g.output(0.003, 0.0) == 0.0   # the command from before the trip is dropped
    g.command(0.1, 0.004)
    assert g.output(0.004, 0.0) == 0.1
    g.trip('position_max', 0.005, 0.00095)
    assert g.output(0.005, 0.00095) == -0.5                # beyond position_max: retract too


# -- the node over DDS ---------------------------------------------------------------------------------

def _wait(executor, cond: Callable[[], bool], timeout_s: float, what: str,
          tick: Callable[[], None] | None = None) -> None:
    """Spin until ``cond()``; ``tick()`` runs every turn (keeps a stream flowing meanwhile)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        if tick is not None:
            tick()
        executor.spin_once(timeout_sec=0.005)


def _call(executor, client, what: str, tick: Callable[[], None] | None = None):
    from std_srvs.srv import Trigger

    _wait(executor, client.service_is_ready, 20.0, f'the {what} service', tick)
    future = client.call_async(Trigger.Request())
    _wait(executor, future.done, 20.0, what, tick)
    return future.result()


@pytest.mark.ros
def test_supervisor_node_trips_latches_refuses_then_accepts_reset(monkeypatch, tmp_path: Path) -> None:
    """The safety_supervisor executable over DDS: force over the limit, late subscriber, reset, e-stop, stale."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from graph_util import clean_stale_fastdds_shm, ros_env
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos, to_stamp
    from ear_force_safety.token import TOKEN_ENV, read_token

    clean_stale_fastdds_shm()
    env = ros_env()
    env[TOKEN_ENV] = str(tmp_path / 'token' / 'operator_token')
    monkeypatch.setenv(TOKEN_ENV, env[TOKEN_ENV])
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ear_force_safety.node', '--ros-args', '--params-file', 'config/safety.yaml',
         '-p', 'force_timeout_s:=0.3'], env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    try:
        node = rclpy.create_node('force_sensor', context=ctx)  # stands in for the sensor (its one publisher)
        executor.add_node(node)
        tripped: list[bool] = []
        status: list[DiagnosticStatus] = []
        node.create_subscription(Bool, itf.SAFETY_TRIPPED.name, lambda m: tripped.append(m.data),
                                 qos(itf.SAFETY_TRIPPED))
        node.create_subscription(DiagnosticStatus, itf.SAFETY_STATUS.name, status.append, qos(itf.SAFETY_STATUS))
        pub = node.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH))
        plain_reset = node.create_client(Trigger, itf.SRV_SAFETY_RESET)
        params = AsyncParameterClient(node, itf.SUPERVISOR_NODE)

        def reset(token: str | None = None):
            """Present the operator token (default: the file's current one) as reset_token."""
            _wait(executor, params.services_are_ready, 20.0, 'the supervisor parameter services', pump)
            future = params.set_parameters_atomically(
                [Parameter('reset_token', value=read_token() if token is None else token)])
            _wait(executor, future.done, 20.0, 'reset_token', pump)
            return future.result().result
        estop = node.create_client(Trigger, itf.SRV_SAFETY_ESTOP)
        _wait(executor, lambda: tripped == [False] and pub.get_subscription_count() > 0, 30.0,
              'the supervisor (safety/tripped false at start, force reader matched)')

        msg = WrenchStamped()

        def pump() -> None:                               # the force stream keeps flowing during service calls
            msg.header.stamp = to_stamp(time.time_ns())   # stamped now, as a sensor does (sample_age_limit_s)
            pub.publish(msg)

        def publish_for(force_n: float, seconds: float, until: Callable[[], bool] = lambda: False) -> None:
            msg.wrench.force.z = force_n
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline and not until():
                pump()
                executor.spin_once(timeout_sec=0.005)

        publish_for(0.1, 0.3)
        assert tripped == [False]
        t0 = time.monotonic()
        publish_for(0.4, 5.0, until=lambda: tripped[-1])
        assert tripped[-1] is True, 'no trip on 0.4 N'
        latency_s = time.monotonic() - t0
        _wait(executor, lambda: status[-1].level == DiagnosticStatus.ERROR, 5.0, 'the trip status', pump)
        values = {kv.key: kv.value for kv in status[-1].values}
        assert values['reason'] == 'force_limit' and float(values['force_n']) == 0.4
        assert float(values['limit_n']) == 0.3

        late = rclpy.create_node('safety_late', context=ctx)  # joins after the trip: gets it (latched)
        executor.add_node(late)
        late_seen: list[bool] = []
        late.create_subscription(Bool, itf.SAFETY_TRIPPED.name, lambda m: late_seen.append(m.data),
                                 qos(itf.SAFETY_TRIPPED))
        publish_for(0.4, 5.0, until=lambda: bool(late_seen))
        writers = [f'{i.node_namespace}/{i.node_name}' for i in late.get_publishers_info_by_topic(
            late.resolve_topic_name(itf.SAFETY_TRIPPED.name))]
        assert late_seen == [True], f'the late joiner heard {late_seen}; safety/tripped writers: {writers}'

        plain = _call(executor, plain_reset, 'plain reset', pump)          # anyone could call it: refused
        assert not plain.success and 'needs the operator token' in plain.message, plain.message
        wrong = reset('0' * 32)
        assert not wrong.successful and 'wrong or used operator token' in wrong.reason, wrong.reason
        refused = reset()
        assert not refused.successful and 'still above the limit 0.3 N' in refused.reason, refused.reason
        publish_for(0.1, 0.2)
        used = read_token()
        accepted = reset(used)
        assert accepted.successful, accepted.reason          # rclpy drops the reason of a successful set:
        _wait(executor, lambda: status[-1].message == 'reset: force_limit cleared', 5.0, 'the reset status', pump)
        assert read_token() != used, 'the token was not rotated after use'
        publish_for(0.1, 5.0, until=lambda: not tripped[-1] and not late_seen[-1])
        assert tripped[-1] is False and late_seen == [True, False]

        stopped = _call(executor, estop, 'estop', pump)
        assert stopped.success and stopped.message.startswith('e-stop: estop at')
        publish_for(0.1, 5.0, until=lambda: tripped[-1])
        assert tripped[-1] is True
        _wait(executor, lambda: {kv.key: kv.value for kv in status[-1].values}['reason'] == 'estop', 5.0,
              'the e-stop status', pump)
        publish_for(0.1, 0.1)
        assert reset().successful

        _wait(executor, lambda: not tripped[-1], 5.0, 'the reset state', pump)
        t_stop = time.monotonic()                          # the force stream stops: stale after 0.3 s
        _wait(executor, lambda: tripped[-1], 5.0, 'the stale-force trip')
        stale_after_s = time.monotonic() - t_stop
        _wait(executor, lambda: {kv.key: kv.value for kv in status[-1].values}['reason'] == 'force_stale', 5.0,
              'the stale-force status')
        assert stale_after_s >= 0.25
        print(f'force trip seen by a subscriber {latency_s * 1e3:.1f} ms after 0.4 N was first published; '
              f'stale-force trip after {stale_after_s * 1e3:.0f} ms (timeout 300 ms)')
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        try:
            log, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            log, _ = proc.communicate()
    assert proc.returncode == 0, log
    assert 'SAFETY TRIP force_limit' in log and 'SAFETY TRIP force_stale' in log and 'reset refused' in log


@pytest.mark.ros
def test_supervisor_watchdog_runs_on_sim_time(monkeypatch) -> None:
    """Lockstep: with use_sim_time the watchdog counts /clock time (the supervisor's own reader's); a stopped clock
    is no trip."""
    import rclpy
    from graph_util import private_rclpy
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from ear_force_safety.node import SafetySupervisorNode

    with private_rclpy(monkeypatch) as (ctx, executor):
        sup_node = SafetySupervisorNode(context=ctx, parameter_overrides=[Parameter('use_sim_time', value=True)])
        clock_node = rclpy.create_node('membrane_sim', context=ctx)        # /clock's one owner
        for n in (sup_node, clock_node):
            executor.add_node(n)
        pub = clock_node.create_publisher(Clock, itf.CLOCK_TOPIC.name, qos(itf.CLOCK_TOPIC))
        _wait(executor, lambda: pub.get_subscription_count() > 0, 20.0, "the supervisor's /clock reader")

        def advance_to(ns: int) -> None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
            pub.publish(msg)
            _wait(executor, lambda: sup_node.clock_ns == ns, 5.0, f'sim time {ns} ns')     # read, and checked

        advance_to(1_000_000_000)
        sup_node.sup.on_force(0.1, sup_node.now_s())       # the force stream's last sample at t = 1 s
        t_end = time.monotonic() + 0.3                     # wall time passes, the sim clock stands still
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
        assert sup_node.sup.tripped is None
        for k in range(1, 70):                             # then /clock advances 1 ms at a time
            advance_to(1_000_000_000 + k * 1_000_000)
            for _ in range(3):
                executor.spin_once(timeout_sec=0.002)      # the check timer fires on the new sim time
            if sup_node.sup.tripped is not None:
                break
        trip = sup_node.sup.tripped
        assert trip is not None and trip.reason == 'force_stale'
        assert k == 51 and trip.time_s == pytest.approx(1.051, abs=1e-12)   # the first sample past 50 ms
        assert trip.values['age_s'] == pytest.approx(0.051, abs=1e-12)
        sup_node.destroy_node()
        clock_node.destroy_node()



@pytest.mark.ros
def test_a_sim_time_supervisor_seconds_behind_its_readers_judges_each_sample_at_its_own_clock(monkeypatch) -> None:
    """Lockstep on a loaded machine: the supervisor's executor falls 1.5 s of samples behind (more than the streams'
    1000-sample QoS depth). It used to take rclpy's newest /clock against force samples still queued and trip
    force_stale (age 0.501 s, CI 2026-12-25); it reads /clock itself and keeps every sample. Then /clock's backlog
    read 0.7 s before the force stream's (each writer repairs its own losses; the graph stall test tripped so, CI
    2026-12-25): the force stream is still delivering by the wall clock, so no trip. A force stream that stops while
    /clock goes on still trips, once it has been silent for its timeout of that clock and of the wall's."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from graph_util import StallableSpinner, private_rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from ear_force_safety.node import SafetySupervisorNode

    timeout_s = 0.5                                    # config/graph_sim.yaml's lockstep timeouts
    with private_rclpy(monkeypatch) as (ctx, executor):
        sup_node = SafetySupervisorNode(context=ctx, parameter_overrides=[
            Parameter('use_sim_time', value=True), Parameter('force_timeout_s', value=timeout_s),
            Parameter('position_timeout_s', value=timeout_s), Parameter('command_trip_timeout_s', value=timeout_s)])
        executor.add_node(sup_node)
        sim = rclpy.create_node('membrane_sim', context=ctx)            # /clock's and the sensors' one owner
        ctl = rclpy.create_node('force_controller', context=ctx)
        mine = SingleThreadedExecutor(context=ctx)
        for n in (sim, ctl):
            mine.add_node(n)
        p_clock = sim.create_publisher(Clock, itf.CLOCK_TOPIC.name, qos(itf.CLOCK_TOPIC, sim_time=True))
        p_joint = sim.create_publisher(JointState, itf.JOINT_STATES.name, qos(itf.JOINT_STATES, sim_time=True))
        p_force = sim.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH, sim_time=True))
        p_cmd = ctl.create_publisher(JointState, itf.COMMAND.name, qos(itf.COMMAND, sim_time=True))
        clock, force = Clock(), WrenchStamped()
        force.header.frame_id = itf.TOOL_FRAME
        joint = JointState(name=[itf.STAGE_JOINT], position=[0.0], velocity=[0.0])
        cmd = JointState(name=[itf.COMMAND_CHANNEL], position=[0.0])
        sent = {'force': 0}

        def sample(k: int, with_force: bool = True, force_only: bool = False) -> None:
            sec, nsec = divmod(k * itf.SAMPLE_TIME_NS, 1_000_000_000)
            for stamp in (clock.clock, joint.header.stamp, force.header.stamp, cmd.header.stamp):
                stamp.sec, stamp.nanosec = sec, nsec
            if not force_only:
                p_clock.publish(clock)
                p_joint.publish(joint)
            if with_force:
                force.wrench.force.z = 0.05
                p_force.publish(force)
                sent['force'] += 1
            if not force_only:
                p_cmd.publish(cmd)

        def processed() -> bool:
            return sup_node.sup.counters['force_samples'] >= sent['force'] or sup_node.sup.tripped is not None

        try:
            with StallableSpinner(executor, sup_node) as spinner:
                _wait(mine, lambda: all(p.get_subscription_count() >= 1 for p in (p_clock, p_joint, p_force, p_cmd))
                      and sup_node.count_publishers(itf.WRENCH.name) == 1, 20.0, "the supervisor's readers")
                for k in range(100):                     # 0.1 s in step
                    sample(k)
                _wait(mine, processed, 20.0, 'the first 100 samples read')
                spinner.stall()                          # then it falls behind by 1.5 s of samples
                for k in range(100, 1600):
                    sample(k)
                _wait(mine, lambda: all(p.wait_for_all_acked(rclpy.duration.Duration(seconds=0.1))
                                        for p in (p_clock, p_joint, p_force, p_cmd)), 20.0, 'the backlog delivered')
                spinner.release()
                _wait(mine, processed, 30.0, 'the backlog read')
                assert sup_node.sup.tripped is None, sup_node.sup.tripped.describe()
                assert sup_node.sup.counters['force_samples'] == 1600            # none lost from its readers
                assert sup_node.clock_ns == 1599 * itf.SAMPLE_TIME_NS
                back = Clock()
                back.clock.nanosec = 100 * itf.SAMPLE_TIME_NS         # a /clock from the past: time does not go back
                p_clock.publish(back)
                _wait(mine, lambda: sup_node.clocks_behind == 1, 20.0, 'the old /clock read')
                assert sup_node.clock_ns == 1599 * itf.SAMPLE_TIME_NS and sup_node.sup.tripped is None
                # /clock (and the rest) read 0.7 s ahead of the force stream, whose samples come right after by the
                # wall clock: the supervisor's wall clock stands still meanwhile (read at any speed, the backlog is
                # "right after"), then goes on from there.
                paused = time.monotonic()
                sup_node.wall_clock = lambda: paused
                for k in range(1600, 2300):
                    sample(k, with_force=False)
                _wait(mine, lambda: sup_node.clock_ns == 2299 * itf.SAMPLE_TIME_NS or sup_node.sup.tripped is not None,
                      30.0, '/clock read 0.7 s ahead of the force stream')
                assert sup_node.sup.tripped is None, sup_node.sup.tripped.describe()
                assert sup_node.sup.counters['stale_while_delivering'] > 0     # it was stale on the sim clock alone
                for k in range(1600, 2300):
                    sample(k, force_only=True)
                _wait(mine, processed, 30.0, 'the force stream caught up')
                assert sup_node.sup.tripped is None, sup_node.sup.tripped.describe()
                offset = time.monotonic() - paused
                sup_node.wall_clock = lambda: time.monotonic() - offset
                last_force = time.monotonic()           # the supervisor's wall clock goes on from the last force sample
                for k in range(2300, 3000):             # the force stream stops; /clock and the rest go on
                    sample(k, with_force=False)
                _wait(mine, lambda: sup_node.sup.tripped is not None, 30.0, 'force_stale')
                silent_s = time.monotonic() - last_force
        finally:
            for n in (sim, ctl):
                n.destroy_node()
        trip = sup_node.sup.tripped
        assert trip.reason == 'force_stale', trip.describe()
        assert 2.299 + timeout_s - 1e-9 <= trip.time_s <= 2.999 + 1e-9, trip.time_s      # past 0.5 s of sim time
        assert trip.values['age_s'] > timeout_s
        assert silent_s > timeout_s, silent_s                                          # and of wall time
        sup_node.destroy_node()

def test_no_topic_or_service_string_is_repeated() -> None:
    """The node takes every name from ear_force_common.interfaces."""
    source = (ROOT / 'src' / 'ear_force_safety' / 'ear_force_safety' / 'node.py').read_text()
    for name in ('safety/tripped', 'safety/status', 'safety/reset', 'safety/estop', 'force/wrench',
                 'stage/joint_states', 'stage/command'):
        assert f"'{name}'" not in source, name


def test_docs_parameter_table_is_current() -> None:
    from ear_force_safety.core import parameter_table

    doc = (ROOT / 'docs' / 'safety.md').read_text()
    assert parameter_table() in doc, 'docs/safety.md is stale: regenerate with python -m ear_force_safety.core'


# -- force against encoder: the membrane couples them ---------------------------------------------------------------
K_N_PER_MM2, CONTACT_MM = 0.556, 0.02          # the sim's membrane (config/membrane_sim.yaml)


def _membrane_n(x_m: float) -> float:
    d = max(x_m * 1e3 - CONTACT_MM, 0.0)
    return K_N_PER_MM2 * d * d


def _press(sup: Supervisor, xs_m: np.ndarray, t0: float = 0.0, force: Callable[[float], float] = _membrane_n,
           dt: float = 0.001) -> tuple[Trip | None, float]:
    """Feed encoder then force per sample, as the graph delivers them; the first trip and the time reached."""
    t = t0
    for i, x in enumerate(xs_m):
        t = t0 + i * dt
        trip = sup.on_position(float(x), 0.0, t) or sup.on_force(force(float(x)), t)
        if trip is not None:
            return trip, t
    return None, t


def test_a_force_that_vanishes_while_the_tool_presses_trips_force_lost_and_retracts() -> None:
    """An open bridge reads 0 N at the working depth: the encoder says the tool is still in the membrane."""
    sup = Supervisor()
    approach = np.linspace(0.0, 0.62e-3, 600)                   # onto the membrane, to 0.2 N
    trip, t = _press(sup, approach)
    assert trip is None and sup.contact_m is not None
    assert _membrane_n(sup.contact_m) == pytest.approx(0.02, abs=0.002)   # where the force rose through 0.02 N
    trip = sup.on_force(0.0003, t + 0.001)                     # the bridge opens: the amplifier's zero and noise
    assert trip is not None and trip.reason == 'force_lost' and trip.retracts
    assert trip.values['position_m'] == pytest.approx(0.62e-3)


def test_retracting_off_the_membrane_and_pressing_again_is_no_force_lost() -> None:
    sup = Supervisor()
    x = np.concatenate([np.linspace(0.0, 0.62e-3, 600), np.linspace(0.62e-3, -0.1e-3, 700),
                        np.linspace(-0.1e-3, 0.5e-3, 600)])
    trip, _ = _press(sup, x)
    assert trip is None and sup.contact_m is not None
    quantised = np.round(x / 1e-7) * 1e-7                        # the encoder's 0.1 um, with 1 mN of sensor noise
    rng = np.random.default_rng(3)
    trip, _ = _press(Supervisor(), quantised, force=lambda v: _membrane_n(v) + 0.001 * rng.standard_normal())
    assert trip is None


def test_a_frozen_encoder_while_the_force_moves_trips_encoder_frozen() -> None:
    sup = Supervisor()
    trip, t = _press(sup, np.linspace(0.0, 0.5e-3, 500))
    assert trip is None
    x_frozen = 0.5e-3
    trip = None
    for i in range(1, 300):                                      # the stage goes on, the counter does not
        x_true = 0.5e-3 + i * 2e-7
        trip = sup.on_position(x_frozen, 0.0, t + i * 0.001) or sup.on_force(_membrane_n(x_true), t + i * 0.001)
        if trip:
            break
    assert trip is not None and trip.reason == 'encoder_frozen' and not trip.retracts
    assert trip.values['unchanged_s'] >= 0.1 - 1e-9 and trip.values['force_span_n'] > 0.03


def test_a_stalled_encoder_stream_is_no_frozen_encoder() -> None:
    """No encoder sample for 0.2 s while the force moves (a stalled driver, a backlog): the watchdog's case."""
    sup = Supervisor({'position_timeout_s': 0.5})
    trip, t = _press(sup, np.linspace(0.0, 0.5e-3, 500))
    for i in range(1, 200):                                      # forces only: the encoder's samples are late
        assert sup.on_force(_membrane_n(0.5e-3 + i * 2e-7), t + i * 0.001) is None


def test_a_still_stage_holding_a_steady_force_is_no_frozen_encoder() -> None:
    """At rest on the membrane the encoder may read one value for seconds: the force does not move either."""
    sup = Supervisor()
    trip, t = _press(sup, np.linspace(0.0, 0.62e-3, 600))
    rng = np.random.default_rng(1)
    for i in range(1, 3000):
        trip = sup.on_position(0.62e-3, 0.0, t + i * 0.001) or \
            sup.on_force(_membrane_n(0.62e-3) + 0.0005 * rng.standard_normal(), t + i * 0.001)
        assert trip is None


def test_a_foreign_sensor_publisher_trips_and_blocks_the_reset_while_it_is_there() -> None:
    """One sensor per stream: a second writer on force/wrench trips foreign_sensor (0 V, no retract)."""
    sup = Supervisor()
    assert sup.on_sources('force', None, 1, 0.0) is None and sup.tripped is None
    trip = sup.on_sources('force', '/intruder (2 publishers on /force/wrench)', 2, 0.5)
    assert trip is not None and trip.reason == 'foreign_sensor' and not trip.retracts
    assert trip.values == {'force_publishers': 2.0}
    ok, why = sup.reset(0.6)
    assert not ok and '/intruder' in why and 'force stream' in why
    sup.on_sources('force', None, 1, 0.7)
    assert sup.reset(0.8)[0]
    trip = sup.on_sources('clock', '/intruder (2 publishers on /clock)', 2, 0.9)     # sim time: /clock too
    assert trip is not None and trip.reason == 'foreign_clock' and trip.values == {'clock_publishers': 2.0}
    assert not sup.reset(1.0)[0]


@pytest.mark.ros
@pytest.mark.parametrize('writer', ['second', 'only'])
def test_the_supervisor_node_trips_on_a_foreign_force_writer_and_ignores_its_samples(monkeypatch, writer) -> None:
    """A forged 0 N in contact would trip force_lost (and retract), a forged plausible force would feed the watchdog:
    with another writer beside the sensor ('second'), or in its place ('only'), the supervisor trips foreign_sensor,
    names the writer and uses none of its samples."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from graph_util import private_rclpy
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos, to_stamp
    from ear_force_safety.node import SafetySupervisorNode

    with private_rclpy(monkeypatch) as (ctx, executor):
        sup_node = SafetySupervisorNode(context=ctx)
        sim = rclpy.create_node('membrane_sim', context=ctx)           # the graph's sensor (its legitimate name)
        intruder = rclpy.create_node('intruder', context=ctx)
        for n in (sup_node, sim, intruder):
            executor.add_node(n)
        force, joint = WrenchStamped(), JointState(name=[itf.STAGE_JOINT], position=[0.0], velocity=[0.0])
        force.header.frame_id = itf.TOOL_FRAME
        pubs = [sim.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH)),
                sim.create_publisher(JointState, itf.JOINT_STATES.name, qos(itf.JOINT_STATES))]

        def sample(x_m: float, f_n: float) -> None:
            joint.position[0], force.wrench.force.z = x_m, f_n
            joint.header.stamp = force.header.stamp = to_stamp(time.time_ns())
            pubs[1].publish(joint)
            pubs[0].publish(force)
            for _ in range(4):
                executor.spin_once(timeout_sec=0.002)

        _wait(executor, lambda: all(p.get_subscription_count() > 0 for p in pubs), 20.0, "the supervisor's readers")
        for k in range(300):                                   # onto the membrane, 0 -> 0.2 N over 0.6 mm
            sample(2e-6 * k, 0.2 * k / 300)
        assert sup_node.sup.tripped is None and sup_node.sup.contact_m is not None
        if writer == 'only':
            sim.destroy_publisher(pubs[0])
            _wait(executor, lambda: sup_node.sources[itf.WRENCH.name][1].state == 'none', 20.0,
                  'the supervisor seeing the sensor gone')   # a writer in its place within one listing: see the node
        forged = intruder.create_publisher(WrenchStamped, itf.WRENCH.name, qos(itf.WRENCH))
        _wait(executor, lambda: forged.get_subscription_count() > 0, 20.0, 'the forged writer matched')
        zero = WrenchStamped()
        zero.header.frame_id = itf.TOOL_FRAME                  # 0 N at the working depth: an "open bridge"
        seen = sup_node.sup.counters['force_samples']
        for _ in range(20):
            forged.publish(zero)
            executor.spin_once(timeout_sec=0.005)
        _wait(executor, lambda: sup_node.sup.tripped is not None, 5.0, 'a trip')
        assert sup_node.sup.tripped.reason == 'foreign_sensor', sup_node.sup.tripped
        assert sup_node.sup.counters['force_samples'] == seen, 'a forged sample reached the checks'
        assert sup_node.sup.counters['foreign_sensor_samples'] > 0
        ok, why = sup_node.sup.reset(sup_node.now_s())
        assert not ok and '/intruder' in why, why


def test_the_estop_is_answered_while_the_stream_executor_is_stuck(monkeypatch) -> None:
    """safety/estop has an executor of its own (EstopServer): with the supervisor's stream executor stuck in a
    callback (a backlog of 1 kHz samples, say), the e-stop is still answered, trips, and publishes safety/tripped."""
    import threading

    import rclpy
    from graph_util import private_rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos
    from ear_force_safety.node import ESTOP_NODE_SUFFIX, SafetySupervisorNode

    with private_rclpy(monkeypatch) as (ctx, streams):
        sup_node = SafetySupervisorNode(context=ctx)
        streams.add_node(sup_node)
        entered, release, stop = threading.Event(), threading.Event(), threading.Event()

        def stuck() -> None:                      # holds the stream executor (not the supervisor's lock)
            timer.cancel()
            entered.set()
            release.wait(30.0)

        timer = sup_node.create_timer(0.01, stuck)

        def spin_streams() -> None:
            while not stop.is_set():
                streams.spin_once(timeout_sec=0.05)

        spinner = threading.Thread(target=spin_streams)
        spinner.start()
        console = rclpy.create_node('estop_console', context=ctx)
        heard: list[bool] = []
        console.create_subscription(Bool, itf.SAFETY_TRIPPED.name, lambda m: heard.append(m.data),
                                    qos(itf.SAFETY_TRIPPED))
        client = console.create_client(Trigger, itf.SRV_SAFETY_ESTOP)
        mine = SingleThreadedExecutor(context=ctx)
        mine.add_node(console)
        try:
            assert entered.wait(20.0), 'the stream executor never ran the stuck callback'
            assert client.wait_for_service(timeout_sec=20.0)
            _wait(mine, lambda: heard == [False], 20.0, 'the latched safety/tripped false')
            future = client.call_async(Trigger.Request())
            _wait(mine, future.done, 20.0, 'the e-stop answered')
            assert future.result().success, future.result().message
            _wait(mine, lambda: heard[-1:] == [True], 20.0, 'safety/tripped true')
            assert not release.is_set() and spinner.is_alive()     # all the while the stream executor was stuck
            assert sup_node.sup.tripped is not None and sup_node.sup.tripped.reason == 'estop'
            servers = {n for n, _ in console.get_node_names_and_namespaces()}
            assert 'safety_supervisor' + ESTOP_NODE_SUFFIX in servers
        finally:
            release.set()
            stop.set()
            spinner.join(5.0)
            mine.remove_node(console)
            console.destroy_node()
            sup_node.destroy_node()
        assert not sup_node.estop_server                          # destroyed with the node, its thread ended


def test_a_dead_estop_thread_ends_the_supervisor(monkeypatch) -> None:
    """Fail closed: an error in the e-stop server's executor marks the supervisor failed (its spin ends, exit 1),
    never a supervisor that runs on without an e-stop."""
    from graph_util import private_rclpy

    from ear_force_ros.wiring import FAILURE
    from ear_force_safety.node import SafetySupervisorNode

    with private_rclpy(monkeypatch) as (ctx, _):
        sup_node = SafetySupervisorNode(context=ctx)
        server = sup_node.estop_server
        monkeypatch.setattr(FAILURE, 'failed', False)
        monkeypatch.setattr(FAILURE, 'future', None)

        def broken(timeout_sec: float | None = None) -> None:
            raise RuntimeError('wait set broke')

        try:
            assert server is not None and server.thread.is_alive()
            monkeypatch.setattr(server.executor, 'spin_once', broken)
            server.thread.join(10.0)                   # the next round of its loop raises; it fails, then ends
            assert not server.thread.is_alive()
            assert FAILURE.failed
        finally:
            sup_node.destroy_node()
