"""Zero spontaneous trips with the defaults: 200 seeds of each paper profile and of the default hold, offline,
with the safety layer's own cores (Supervisor and CommandGuard, config/safety.yaml) run over every sample.

The law is the default of config/force_controller.yaml (AITSMFC). The four laws are screened by
``python -m force_analysis.safety_screen --seeds 200`` (not in CI: about 4 x the cost of this file).
The guard changing nothing and no trip means the graph with the cores in its loop would have made the
same runs (force_analysis.safety_screen's docstring), which the tests assert as ``transparent``.
"""

from __future__ import annotations

import numpy as np
import pytest

from ear_force_safety.core import SAFETY_SCHEMA
from force_analysis.safety_screen import (
    DEFAULT_PROFILES,
    ScreenError,
    ScreenResult,
    default_law,
    profile_by_name,
    screen,
    screen_matrix,
    screen_trace,
)

SEEDS = list(range(200))
TS = 0.001


JOBS = 2
"""Two worker processes (the CI machine has 2 cores): about 60 s of CPU in about half the wall time."""


@pytest.fixture(scope='module')
def screens() -> dict[str, ScreenResult]:
    """The default law on every default profile, 200 seeds each, one vectorised batch per profile."""
    law, _ = default_law()
    return {r.label: r for r in screen_matrix([law], DEFAULT_PROFILES, SEEDS, jobs=JOBS)}


def test_the_screen_covers_the_paper_profiles_and_the_default_hold() -> None:
    assert DEFAULT_PROFILES == ('scurve', 'sine_0.2hz', 'sine_0.5hz', 'sine_1hz', 'hold')
    assert profile_by_name('hold').describe()['ramp_rate_n_per_s'] == 0.1
    assert default_law()[0] == 'aitsmfc'                        # config/force_controller.yaml's law
    with pytest.raises(ScreenError, match="profile 'square' is unknown; allowed: scurve, "):
        profile_by_name('square')


@pytest.mark.parametrize('name', DEFAULT_PROFILES)
def test_no_spontaneous_trip_and_a_transparent_guard_over_200_seeds(name: str, screens: dict) -> None:
    result = screens[name]
    print(result.line())
    assert result.law == 'aitsmfc' and result.profile == profile_by_name(name).describe()
    assert [r.seed for r in result.runs] == SEEDS
    assert not result.tripped, [f'seed {r.seed}: {r.trip.describe()}' for r in result.tripped]
    assert not result.changed, [(r.seed, r.guard_changes, r.first_change_s) for r in result.changed]
    assert result.transparent
    n = int(round(profile_by_name(name).duration_s / TS)) + 1
    assert all(r.samples == n for r in result.runs)                # every sample of every run was screened
    assert 0.19 < result.peak_force_n < SAFETY_SCHEMA['force_limit_n'].default - 0.05


def test_the_fifth_law_approaches_the_membrane_under_the_velocity_limit() -> None:
    """CS-ITSMFC's f_min was chosen so that its approach stays under the 10 mm/s limit (docs/fifth-law.md): at
    f_min = 0.005 N 13 of 200 S-curves tripped velocity_limit. Its defaults: none of 200, and the guard changes
    nothing; with f_min = 0.005 N the same screen does see the trips (so this test can fail)."""
    ours = screen('cs_itsmfc', 'scurve', SEEDS)
    assert not ours.tripped, [f'seed {r.seed}: {r.trip.describe()}' for r in ours.tripped]
    assert ours.transparent
    fast = screen('cs_itsmfc', 'scurve', SEEDS, law_params={'schedule_min_force_n': 0.005})
    assert fast.tripped and {r.trip.reason for r in fast.tripped} == {'velocity_limit'}


def test_pi_dob_on_a_later_stage_trips_unless_its_observer_models_the_delay() -> None:
    """PI+DOB tripped velocity_limit on every case through the daq drivers (docs/benchmarks.md): its 150 Hz DOB
    models the paper's 1-sample actuator delay. On a sim stage 6 samples late, offline through the safety cores:
    every S-curve trips velocity_limit with the default model, and none with ``dob_delay_samples`` = 6, which tracks
    as well as at 1 sample on the paper's stage (e_rms 3.1 mN); AITSMFC needs no delay model there."""
    from force_analysis.metrics import error_stats
    from force_analysis.runner import run_batch
    from membrane_sim.plant import PlantParams

    seeds = [0, 1, 2, 3]
    late = PlantParams.from_file(overrides={'actuator.delay_samples': 6})
    paper = screen('pi', 'scurve', seeds, plant=late)
    assert len(paper.tripped) == len(seeds) and {r.trip.reason for r in paper.tripped} == {'velocity_limit'}
    modelled = screen('pi', 'scurve', seeds, plant=late, law_params={'dob_delay_samples': 6})
    assert not modelled.tripped and modelled.transparent, [r.trip.describe() for r in modelled.tripped]
    assert 0.19 < modelled.peak_force_n < 0.21
    assert not screen('aitsmfc', 'scurve', seeds, plant=late).tripped
    case = profile_by_name('scurve')
    e_rms = {}
    for label, plant, delay in (('paper', PlantParams.from_file(), 1), ('late', late, 6)):
        b = run_batch('pi', case, plant, seeds, law_params={'dob_delay_samples': delay})
        e_rms[label] = [error_stats(b.t_s, b.run(i).error_n, (1.6, case.duration_s)).e_rms for i in range(len(seeds))]
    assert np.allclose(e_rms['late'], e_rms['paper'], rtol=0.02) and max(e_rms['late']) < 0.0035, e_rms


IDLE_SEEDS = list(range(16))
IDLE_S = 10.0


def test_an_enabled_law_left_idle_before_its_profile_comes_to_rest_inside_position_min() -> None:
    """The per-node real-time soak tripped ``position_min`` between cells: the law was enabled, its profile
    started late, and at 0 N desired off the membrane its integral action walked the stage back. Offline with
    the guard and the supervisor in the loop: 10 s enabled at 0 N, then a law reset and the S-curve. With the
    guard's retreat stop at position_min itself (``retreat_margin_m`` 0, as before) 5 of these 16 seeds
    coasted over position_min (seed 6 at 4.6 s); with the default margin the stage comes to rest inside it
    and the S-curve afterwards tracks from there, with no trip."""
    from force_analysis.safety_screen import idle_then_profile

    law, gains = default_law()
    runs = [idle_then_profile(law, 'scurve', s, IDLE_S, law_params=gains) for s in IDLE_SEEDS]
    assert [r.seed for r in runs if r.trip] == [], [r.trip.describe() for r in runs if r.trip]
    lo = SAFETY_SCHEMA['position_min_m'].default
    wound = [r for r in runs if r.position_blocked]
    assert len(wound) >= 3                                       # the walk back is no rare event
    for r in wound:                                              # resting between position_min and the stop
        assert lo < r.min_position_m < lo + SAFETY_SCHEMA['retreat_margin_m'].default
        assert r.start_position_m < lo + SAFETY_SCHEMA['retreat_margin_m'].default + 1e-4
    assert all(0.19 < r.peak_force_n < SAFETY_SCHEMA['force_limit_n'].default - 0.05 for r in runs)
    old = [idle_then_profile(law, 'scurve', r.seed, IDLE_S, {'retreat_margin_m': 0.0}, gains) for r in wound]
    assert all(r.trip is not None and r.trip.reason == 'position_min' for r in old), old


# -- the screen itself can see a trip and a changed command ---------------------------------------------

def _trace(n: int = 200) -> tuple[np.ndarray, ...]:
    t = np.arange(n) * TS
    return t, np.full(n, 0.1), np.full(n, 0.0005), np.full(n, 0.5)


def test_a_quiet_trace_is_transparent() -> None:
    r = screen_trace(*_trace(), seed=7)
    assert r.transparent and r.trip is None and r.samples == 200 and r.seed == 7
    assert r.guard_changes == {'clamped': 0, 'position_blocked': 0, 'velocity_blocked': 0, 'stale_outputs': 0,
                               'retract_outputs': 0, 'changed': 0}


def test_the_screen_reports_the_first_trip_and_stops_there() -> None:
    t, f, x, u = _trace()
    f[120:] = 0.31                                                # over the 0.30 N force limit from sample 120
    r = screen_trace(t, f, x, u)
    assert r.supervisor_trip.reason == 'force_limit' and r.supervisor_trip.time_s == pytest.approx(0.12)
    assert r.guard_trip.reason == 'force_limit' and r.trip.reason == 'force_limit'
    assert r.samples == 121 and r.peak_force_n == pytest.approx(0.31)
    assert not r.transparent and r.guard_changes['retract_outputs'] == 1 and r.guard_changes['changed'] == 1


def test_the_screen_sees_a_clamped_and_a_velocity_blocked_command() -> None:
    t, f, x, u = _trace()
    u[50] = 6.0                                                   # over the 5 V clamp
    r = screen_trace(t, f, x, u)
    assert r.trip is None and r.guard_changes['clamped'] == 1 and r.guard_changes['changed'] == 1
    assert r.first_change_s == pytest.approx(0.05) and not r.transparent
    t, f, x, u = _trace()
    x[80:] = 0.0005 + 1.5e-5                                      # one encoder jump: 15 mm/s, over 10 mm/s
    r = screen_trace(t, f, x, u)
    assert r.trip.reason == 'velocity_limit' and r.trip.time_s == pytest.approx(0.08)
    assert r.guard_changes['velocity_blocked'] == 1
