"""Tests for the desired-force profiles of trajectory_server.profiles.

Run with ``PYTHONPATH=src/ear_force_common:src/trajectory_server``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ear_force_common.params import ParamError
from trajectory_server.profiles import (
    PROFILE_KINDS,
    PROFILE_SCHEMA,
    CsvProfile,
    Hold,
    Profile,
    ProfileError,
    RaisedCosineSine,
    Ramp,
    SCurve,
    Sequence,
    Step,
    make_profile,
)

A, a, b = 0.2, 0.6, 1.6  # the paper's S-curve


def write_csv(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` and return the path."""
    path.write_text(text)
    return path


@pytest.fixture
def linear_csv(tmp_path: Path) -> Path:
    """A piecewise-linear CSV profile with a first row after t = 0."""
    return write_csv(tmp_path / 'lin.csv', 'time_s,force_n\n0.5,0.0\n1.0,0.1\n2.0,0.3\n3.0,0.3\n4.0,0.05\n')


@pytest.fixture
def rate_csv(tmp_path: Path) -> Path:
    """A CSV sampling the paper's S-curve with its rate column (the Hermite cubic reproduces it)."""
    s = SCurve()
    t = np.linspace(0.0, 5.0, 21)  # 0.25 s steps, plus the S-curve's own knots a, (a+b)/2, b
    t = np.unique(np.concatenate([t, [a, (a + b) / 2, b]]))
    f, df = s.sample(t)
    lines = ['force_rate_n_per_s,time_s,force_n'] + [
        f'{float(r)!r},{float(x)!r},{float(y)!r}' for x, y, r in zip(t, f, df, strict=True)
    ]
    return write_csv(tmp_path / 'rate.csv', '\n'.join(lines) + '\n')


def all_profiles(tmp: Path) -> dict[str, tuple[Profile, list[float]]]:
    """One profile of every kind, with the times of its kinks (where the derivative jumps)."""
    lin = write_csv(tmp / 'all_lin.csv', 'time_s,force_n\n0.5,0.0\n1.0,0.1\n2.0,0.3\n3.0,0.3\n4.0,0.05\n')
    cub = write_csv(
        tmp / 'all_cub.csv',
        'time_s,force_n,force_rate_n_per_s\n0.0,0.0,0.0\n1.0,0.1,0.2\n2.0,0.3,0.0\n3.0,0.2,-0.1\n',
    )
    sc = SCurve()
    sine = RaisedCosineSine(frequency_hz=0.7, duration_s=4.0)
    return {
        'scurve': (sc, [a, b, 5.0]),
        'sine': (sine, [0.0, 4.0]),
        'step': (Step(0.3, 1.0, 3.0, initial_n=0.1, ramp_rate_n_per_s=0.5), [1.0, 1.4, 3.0]),
        'ramp': (Ramp(0.05, 0.25, 0.5, 2.0, 3.0), [0.5, 2.0, 3.0]),
        'ramp_down': (Ramp(0.3, 0.1, 0.0, 1.0, 2.0), [0.0, 1.0, 2.0]),
        'hold': (Hold(0.15, 2.0), [0.0, 1.5, 2.0]),
        'csv_linear': (CsvProfile(lin), [0.5, 1.0, 2.0, 3.0, 4.0]),
        'csv_cubic': (CsvProfile(cub), [0.0, 3.0]),  # C1 at interior rows
        'sequence': (Sequence([sc, sine, Hold(0.1, 1.0)]), [a, b, 5.0, 9.0, 10.0]),  # the hold ramps 9-10 s
    }


@pytest.fixture
def profiles(tmp_path: Path) -> dict[str, tuple[Profile, list[float]]]:
    """Every kind of profile with its kinks."""
    return all_profiles(tmp_path)


KINDS = ['scurve', 'sine', 'step', 'ramp', 'ramp_down', 'hold', 'csv_linear', 'csv_cubic', 'sequence']


# --- S-curve, eqs. (51)-(52) ---------------------------------------------------------------------


@pytest.mark.parametrize('at', [a, (a + b) / 2, b])
def test_scurve_continuous_value_and_derivative(at: float) -> None:
    s = SCurve()
    eps = 1e-9
    (f_lo, d_lo), (f_at, d_at), (f_hi, d_hi) = s.evaluate(at - eps), s.evaluate(at), s.evaluate(at + eps)
    slope_bound = 2 * A / (b - a)
    assert abs(f_hi - f_lo) <= 2 * eps * slope_bound + 1e-15
    assert abs(f_at - f_lo) <= 2 * eps * slope_bound + 1e-15
    curvature = 4 * A / (b - a) ** 2
    assert abs(d_hi - d_lo) <= 2 * eps * curvature + 1e-12
    assert abs(d_at - d_lo) <= 2 * eps * curvature + 1e-12


def test_scurve_values_at_knots() -> None:
    s = SCurve()
    assert s.evaluate(a) == (0.0, 0.0)
    f_mid, d_mid = s.evaluate((a + b) / 2)
    assert f_mid == pytest.approx(A / 2, abs=1e-15)
    assert d_mid == pytest.approx(2 * A / (b - a), rel=1e-14)
    assert s.evaluate(b) == (A, 0.0)


def test_scurve_is_the_corrected_eq52_not_the_printed_one() -> None:
    s = SCurve()
    # r = 1/4: corrected 2 r^2 = 1/8; eq. (52) as printed gives 2 r = 1/2.
    assert s.evaluate(a + 0.25 * (b - a))[0] == pytest.approx(A / 8, rel=1e-12)
    # r = 3/4: corrected 1 - 2 (1-r)^2 = 7/8; as printed 1 - 2 (r-1) = 3/2.
    assert s.evaluate(a + 0.75 * (b - a))[0] == pytest.approx(7 * A / 8, rel=1e-12)


def test_scurve_end_points() -> None:
    s = SCurve()
    assert s.evaluate(0.0) == (0.0, 0.0)
    assert s.evaluate(s.duration_s) == (A, 0.0)
    assert s.evaluate(1e6) == (A, 0.0)
    assert s.final_n == A


def test_scurve_monotonic_and_max_slope() -> None:
    s = SCurve()
    t = np.linspace(0.0, s.duration_s, 100_001)
    f, df = s.sample(t)
    assert np.all(np.diff(f) >= 0.0)
    assert np.all(df >= 0.0)
    assert df.max() <= 2 * A / (b - a) * (1 + 1e-12)
    assert df.max() == pytest.approx(2 * A / (b - a), rel=1e-4)
    assert t[np.argmax(df)] == pytest.approx((a + b) / 2, abs=1e-4)
    assert f[0] == 0.0
    assert f[-1] == A


def test_scurve_custom_parameters() -> None:
    s = SCurve(amplitude_n=0.5, start_s=0.0, end_s=2.0, duration_s=2.0)
    assert s.evaluate(1.0) == pytest.approx((0.25, 0.5))
    assert s.evaluate(2.0) == (0.5, 0.0)
    assert s.duration_s == 2.0


# --- sine, eq. (53) -------------------------------------------------------------------------------


def test_sine_key_points() -> None:
    fs = 0.5
    s = RaisedCosineSine(amplitude_n=A, frequency_hz=fs, duration_s=10.0)
    f0, d0 = s.evaluate(0.0)
    assert f0 == 0.0
    assert d0 == 0.0
    f_half, d_half = s.evaluate(1 / (2 * fs))
    assert f_half == pytest.approx(A, abs=1e-15)
    assert d_half == pytest.approx(0.0, abs=1e-15)
    f_one, d_one = s.evaluate(1 / fs)
    assert f_one == pytest.approx(0.0, abs=1e-15)
    assert d_one == pytest.approx(0.0, abs=1e-15)
    # steepest at a quarter period: A pi f
    assert s.evaluate(1 / (4 * fs)) == pytest.approx((A / 2, A * math.pi * fs), rel=1e-14)


def test_sine_never_negative_and_bounded() -> None:
    s = RaisedCosineSine(frequency_hz=1.0, duration_s=7.3)
    f, _ = s.sample(np.linspace(-1.0, 9.0, 50_001))
    assert f.min() >= 0.0
    assert f.max() <= A


# --- step, ramp, hold -----------------------------------------------------------------------------


def test_step_ramps_at_its_rate_instead_of_jumping() -> None:
    s = Step(0.3, 1.0, 3.0, initial_n=0.1, ramp_rate_n_per_s=0.5)
    assert s.ramp_time_s == pytest.approx(0.4)
    assert s.evaluate(0.999999) == (0.1, 0.0)
    assert s.evaluate(1.0) == (0.1, 0.5)                    # the ramp starts at at_s (right-hand derivative)
    assert s.evaluate(1.2) == pytest.approx((0.2, 0.5))
    assert s.evaluate(1.4 + 1e-9) == (0.3, 0.0)            # the level, exactly, once the ramp is done
    assert s.evaluate(2.0) == (0.3, 0.0)
    assert s.evaluate(-1.0) == (0.1, 0.0)
    assert s.evaluate(10.0) == (0.3, 0.0)
    down = Step(0.0, 1.0, 3.0, initial_n=0.2, ramp_rate_n_per_s=0.5)
    assert down.evaluate(1.2) == pytest.approx((0.1, -0.5))
    f, df = down.sample(np.linspace(-1, 5, 1001))
    assert f.min() == 0.0 and set(np.unique(df)) == {-0.5, 0.0}


def test_ramp_values_and_slope() -> None:
    r = Ramp(0.05, 0.25, 0.5, 2.0, 3.0)
    slope = 0.2 / 1.5
    assert r.slope_n_per_s == pytest.approx(slope)
    assert r.evaluate(0.2) == (0.05, 0.0)
    assert r.evaluate(1.25) == pytest.approx((0.15, slope))
    assert r.evaluate(0.5) == pytest.approx((0.05, slope))  # right-hand derivative at the kink
    assert r.evaluate(2.0) == (0.25, 0.0)
    assert r.evaluate(2.5) == (0.25, 0.0)


def test_hold() -> None:
    h = Hold(0.15, 2.0)                                     # ramps from 0 N at the default 0.1 N/s
    assert h.ramp_time_s == pytest.approx(1.5)
    assert h.evaluate(-3.0) == (0.0, 0.0)
    assert h.evaluate(0.5) == pytest.approx((0.05, 0.1))
    assert h.evaluate(1.5) == (0.15, 0.0)
    assert h.evaluate(1.9) == (0.15, 0.0)
    assert h.evaluate(5.0) == (0.15, 0.0)
    assert h.duration_s == 2.0
    assert Hold(0.15, 2.0, ramp_rate_n_per_s=1.0, initial_n=0.15).evaluate(0.0) == (0.15, 0.0)


# --- properties shared by every profile -----------------------------------------------------------


@pytest.mark.parametrize('kind', KINDS)
def test_derivative_matches_finite_difference(kind: str, profiles: dict) -> None:
    p, kinks = profiles[kind]
    h = 1e-6
    t = np.linspace(-0.5, p.duration_s + 0.5, 2001)
    t = t[np.all(np.abs(t[:, None] - np.asarray(kinks)[None, :]) > 10 * h, axis=1)]
    checked = 0
    for x in t:
        fd = (p.evaluate(x + h)[0] - p.evaluate(x - h)[0]) / (2 * h)
        d = p.evaluate(x)[1]
        assert d == pytest.approx(fd, abs=1e-6, rel=1e-5), f'{kind} at t = {x}'
        checked += 1
    assert checked > 1500


@pytest.mark.parametrize('kind', KINDS)
def test_sample_equals_evaluate(kind: str, profiles: dict) -> None:
    p, kinks = profiles[kind]
    edges = [0.0, p.duration_s, -np.inf, np.inf]
    t = np.concatenate([np.linspace(-1.0, p.duration_s + 1.0, 3001), kinks, edges])
    f, df = p.sample(t)
    ref = np.array([p.evaluate(float(x)) for x in t])
    np.testing.assert_allclose(f, ref[:, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(df, ref[:, 1], rtol=0, atol=1e-15)
    assert isinstance(p.evaluate(0.3)[0], float)
    assert isinstance(p.evaluate(0.3)[1], float)


@pytest.mark.parametrize('kind', KINDS)
def test_sample_keeps_shape(kind: str, profiles: dict) -> None:
    p, _ = profiles[kind]
    t = np.linspace(0.0, p.duration_s, 12).reshape(3, 4)
    f, df = p.sample(t)
    assert f.shape == (3, 4)
    assert df.shape == (3, 4)
    f0, df0 = p.sample(0.3)
    assert f0.shape == ()
    assert float(f0) == p.evaluate(0.3)[0]
    assert float(df0) == p.evaluate(0.3)[1]


@pytest.mark.parametrize('kind', KINDS)
def test_before_start_and_after_end(kind: str, profiles: dict) -> None:
    p, _ = profiles[kind]
    f0 = p.evaluate(0.0)[0]
    assert p.evaluate(-1.0) == (f0, 0.0)
    assert p.evaluate(-math.inf) == (f0, 0.0)
    end = p.final_n
    for t in (p.duration_s, p.duration_s + 1e-9, p.duration_s + 100.0, math.inf):
        assert p.evaluate(t) == (end, 0.0)
    # the held end value is where the profile arrives (continuous at the end unless it jumps there)
    assert p.evaluate(p.duration_s - 1e-9)[0] == pytest.approx(end, abs=1e-6)


@pytest.mark.parametrize('kind', KINDS)
def test_never_negative(kind: str, profiles: dict) -> None:
    p, _ = profiles[kind]
    f, _ = p.sample(np.linspace(-1.0, p.duration_s + 1.0, 20_001))
    assert f.min() >= 0.0


@pytest.mark.parametrize('kind', KINDS)
def test_describe_names_kind_and_duration(kind: str, profiles: dict) -> None:
    p, _ = profiles[kind]
    d = p.describe()
    assert d['kind'] == p.kind
    assert d['duration_s'] == p.duration_s
    assert p.kind in PROFILE_KINDS
    assert type(p).__name__ in repr(p)


def test_nan_time_raises() -> None:
    s = SCurve()
    with pytest.raises(ProfileError, match='nan'):
        s.evaluate(math.nan)
    with pytest.raises(ProfileError, match='nan'):
        s.sample(np.array([0.0, math.nan]))


def test_describe_scurve_and_sine() -> None:
    assert SCurve().describe() == {
        'kind': 'scurve',
        'amplitude_n': 0.2,
        'start_s': 0.6,
        'end_s': 1.6,
        'duration_s': 5.0,
    }
    assert RaisedCosineSine().describe() == {
        'kind': 'sine',
        'amplitude_n': 0.2,
        'frequency_hz': 0.5,
        'duration_s': 10.0,
    }


# --- invalid parameters ---------------------------------------------------------------------------

INVALID: list[tuple[str, Callable[[], Profile], str]] = [
    ('end before start', lambda: SCurve(start_s=0.6, end_s=0.5), 'scurve.end_s'),
    ('end equals start', lambda: SCurve(start_s=0.6, end_s=0.6), 'scurve.end_s'),
    ('negative amplitude', lambda: SCurve(amplitude_n=-0.1), 'scurve.amplitude_n'),
    ('negative start', lambda: SCurve(start_s=-0.1), 'scurve.start_s'),
    ('zero duration', lambda: SCurve(duration_s=0.0), 'scurve.duration_s'),
    ('duration before end', lambda: SCurve(duration_s=1.0), 'scurve.duration_s'),
    ('nan amplitude', lambda: SCurve(amplitude_n=math.nan), 'scurve.amplitude_n'),
    ('inf end', lambda: SCurve(end_s=math.inf), 'scurve.end_s'),
    ('string amplitude', lambda: SCurve(amplitude_n='0.2'), 'scurve.amplitude_n'),  # type: ignore[arg-type]
    ('bool amplitude', lambda: SCurve(amplitude_n=True), 'scurve.amplitude_n'),
    ('sine negative amplitude', lambda: RaisedCosineSine(amplitude_n=-0.2), 'sine.amplitude_n'),
    ('sine zero frequency', lambda: RaisedCosineSine(frequency_hz=0.0), 'sine.frequency_hz'),
    ('sine negative frequency', lambda: RaisedCosineSine(frequency_hz=-1.0), 'sine.frequency_hz'),
    ('sine nan frequency', lambda: RaisedCosineSine(frequency_hz=math.nan), 'sine.frequency_hz'),
    ('sine negative duration', lambda: RaisedCosineSine(duration_s=-1.0), 'sine.duration_s'),
    ('step negative level', lambda: Step(-0.1, 1.0, 2.0), 'step.level_n'),
    ('step negative initial', lambda: Step(0.1, 1.0, 2.0, initial_n=-0.1), 'step.initial_n'),
    ('step negative time', lambda: Step(0.1, -1.0, 2.0), 'step.at_s'),
    ('step after duration', lambda: Step(0.1, 2.0, 2.0), 'step.duration_s'),
    ('step zero duration', lambda: Step(0.1, 0.0, 0.0), 'step.duration_s'),
    ('ramp end before start', lambda: Ramp(0.0, 0.2, 1.0, 0.5, 2.0), 'ramp.end_s'),
    ('ramp negative start force', lambda: Ramp(-0.1, 0.2, 0.0, 1.0, 2.0), 'ramp.start_n'),
    ('ramp negative end force', lambda: Ramp(0.1, -0.2, 0.0, 1.0, 2.0), 'ramp.end_n'),
    ('ramp negative start time', lambda: Ramp(0.1, 0.2, -0.5, 1.0, 2.0), 'ramp.start_s'),
    ('ramp duration before end', lambda: Ramp(0.1, 0.2, 0.0, 1.0, 0.9), 'ramp.duration_s'),
    ('ramp inf force', lambda: Ramp(0.1, math.inf, 0.0, 1.0, 2.0), 'ramp.end_n'),
    ('hold negative level', lambda: Hold(-0.01, 1.0), 'hold.level_n'),
    ('hold zero duration', lambda: Hold(0.1, 0.0), 'hold.duration_s'),
    ('hold nan duration', lambda: Hold(0.1, math.nan), 'hold.duration_s'),
    ('sequence empty', lambda: Sequence([]), 'sequence.items'),
    ('sequence not a profile', lambda: Sequence([SCurve(), 3.0]), 'sequence.items[1]'),  # type: ignore[list-item]
]


@pytest.mark.parametrize(('case', 'build', 'name'), INVALID, ids=[c[0] for c in INVALID])
def test_invalid_parameters(case: str, build: Callable[[], Profile], name: str) -> None:
    with pytest.raises(ProfileError) as info:
        build()
    message = str(info.value)
    assert name in message
    assert isinstance(info.value, ValueError)


def test_invalid_message_names_both_values() -> None:
    with pytest.raises(ProfileError) as info:
        SCurve(start_s=0.6, end_s=0.5)
    assert str(info.value) == 'scurve.end_s = 0.5 must be greater than scurve.start_s = 0.6'


def test_negative_force_message_says_pushing() -> None:
    with pytest.raises(ProfileError, match=r'hold\.level_n = -0\.01 must be >= 0 \[N\].*pushing'):
        Hold(-0.01, 1.0)


# --- CSV profiles ---------------------------------------------------------------------------------


def test_csv_linear_round_trip(linear_csv: Path) -> None:
    p = CsvProfile(linear_csv)
    assert p.duration_s == 4.0
    assert p.evaluate(0.0) == (0.0, 0.0)  # held before the first row (t = 0.5)
    assert p.evaluate(0.5) == pytest.approx((0.0, 0.2))
    assert p.evaluate(1.0) == pytest.approx((0.1, 0.2))
    assert p.evaluate(1.5) == pytest.approx((0.2, 0.2))
    assert p.evaluate(2.5) == pytest.approx((0.3, 0.0))
    assert p.evaluate(3.5) == pytest.approx((0.175, -0.25))
    assert p.evaluate(4.0) == (0.05, 0.0)
    assert p.evaluate(100.0) == (0.05, 0.0)
    d = p.describe()
    assert d['kind'] == 'csv'
    assert d['path'] == str(linear_csv)
    assert d['rows'] == 5
    assert d['has_rate'] is False
    assert len(d['sha256']) == 64


def test_csv_rate_column_reproduces_the_scurve(rate_csv: Path) -> None:
    p = CsvProfile(rate_csv)
    s = SCurve()
    assert p.describe()['interpolation'] == 'cubic_hermite'
    t = np.linspace(0.0, 5.0, 5001)
    f, df = p.sample(t)
    f_ref, df_ref = s.sample(t)
    # the S-curve is piecewise quadratic with knots among the rows, so the cubic is exact
    np.testing.assert_allclose(f, f_ref, atol=1e-14)
    np.testing.assert_allclose(df, df_ref, atol=1e-12)


def test_csv_rate_column_is_used_at_rows(tmp_path: Path) -> None:
    path = write_csv(tmp_path / 'r.csv', 'time_s,force_n,force_rate_n_per_s\n0,0,0\n1,0.1,0.2\n2,0.3,0\n')
    p = CsvProfile(path)
    assert p.evaluate(1.0) == pytest.approx((0.1, 0.2))
    assert p.evaluate(0.0) == pytest.approx((0.0, 0.0))
    assert p.evaluate(2.0) == (0.3, 0.0)


def test_csv_blank_lines_and_spaces(tmp_path: Path) -> None:
    path = write_csv(tmp_path / 's.csv', '\n time_s , force_n \n0, 0.0\n\n1 , 0.2\n\n')
    assert CsvProfile(path).evaluate(0.5) == pytest.approx((0.1, 0.2))


CSV_ERRORS: list[tuple[str, str, str, str | None]] = [
    ('missing force column', 'time_s\n0\n1\n', "missing column 'force_n'", None),
    ('missing time column', 'force_n\n0\n1\n', "missing column 'time_s'", None),
    ('no data', 'time_s,force_n\n', 'at least 2', None),
    ('one row', 'time_s,force_n\n0,0.1\n', 'at least 2', None),
    ('empty file', '', 'empty', None),
    ('nan force', 'time_s,force_n\n0,0\n1,nan\n2,0.1\n', 'not finite', 'data row 2'),
    ('inf time', 'time_s,force_n\n0,0\n1,0.1\ninf,0.1\n', 'not finite', 'data row 3'),
    ('equal times', 'time_s,force_n\n0,0\n1,0.1\n1,0.2\n', 'strictly increasing', 'data row 3'),
    ('decreasing time', 'time_s,force_n\n0,0\n2,0.1\n1,0.2\n', 'strictly increasing', 'data row 3'),
    ('negative force', 'time_s,force_n\n0,0\n1,-0.1\n', 'negative', 'data row 2'),
    ('negative time', 'time_s,force_n\n-1,0\n1,0.1\n', 'negative', 'data row 1'),
    ('not a number', 'time_s,force_n\n0,0\n1,abc\n', 'not a number', 'data row 2'),
    ('short row', 'time_s,force_n\n0,0\n1\n', 'field', 'data row 2'),
    ('nan rate', 'time_s,force_n,force_rate_n_per_s\n0,0,0\n1,0.1,nan\n', 'not finite', 'data row 2'),
    ('unknown column', 'time_s,force_n,force_rate\n0,0,0\n1,0.1,0\n', 'unknown column', None),
    ('cubic dips below zero', 'time_s,force_n,force_rate_n_per_s\n0,0,-1\n1,0.1,0\n', 'dips', 'data row 1'),
]


@pytest.mark.parametrize(('case', 'text', 'problem', 'row'), CSV_ERRORS, ids=[c[0] for c in CSV_ERRORS])
def test_csv_errors(tmp_path: Path, case: str, text: str, problem: str, row: str | None) -> None:
    path = write_csv(tmp_path / 'bad_profile.csv', text)
    with pytest.raises(ProfileError) as info:
        CsvProfile(path)
    message = str(info.value)
    assert 'bad_profile.csv' in message
    assert problem in message
    if row is not None:
        assert row in message


def test_csv_row_number_and_line(tmp_path: Path) -> None:
    path = write_csv(tmp_path / 'p.csv', 'time_s,force_n\n0,0\n\n1,0.1\n0.5,0.2\n')
    with pytest.raises(ProfileError, match=r'p\.csv: data row 3 \(line 5\): time_s = 0\.5 is not greater'):
        CsvProfile(path)


def test_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match=r'nothere\.csv: cannot read'):
        CsvProfile(tmp_path / 'nothere.csv')


# --- sequences ------------------------------------------------------------------------------------


def test_sequence_timing() -> None:
    sc = SCurve(duration_s=2.0)
    sine = RaisedCosineSine(frequency_hz=0.5, duration_s=4.0)
    hold = Hold(0.1, 1.5, ramp_rate_n_per_s=1.0)          # 0 -> 0.1 N in 0.1 s
    seq = Sequence([sc, sine, hold])
    assert seq.duration_s == 7.5
    assert seq.starts_s == (0.0, 2.0, 6.0)
    assert seq.evaluate(1.1) == sc.evaluate(1.1)
    assert seq.evaluate(1.999) == sc.evaluate(1.999)
    assert seq.evaluate(2.0) == sine.evaluate(0.0)  # the next item starts at its own t = 0
    assert seq.evaluate(3.0) == pytest.approx(sine.evaluate(1.0))
    assert seq.evaluate(3.0)[0] == pytest.approx(A)
    assert seq.evaluate(6.5) == (0.1, 0.0)
    assert seq.evaluate(7.5) == (0.1, 0.0)
    assert seq.evaluate(-1.0) == (0.0, 0.0)
    items = seq.describe()['items']
    assert [i['kind'] for i in items] == ['scurve', 'sine', 'hold']
    assert [i['offset_s'] for i in items] == [0.0, 2.0, 6.0]
    assert items[0]['start_s'] == 0.6  # the item's own parameters are kept


def test_sequence_of_sequences() -> None:
    inner = Sequence([Hold(0.1, 1.0, 1.0), Hold(0.2, 1.0, 1.0, initial_n=0.1)])
    outer = Sequence([inner, Hold(0.3, 1.0, 1.0, initial_n=0.2)])
    assert outer.duration_s == 3.0
    assert [outer.evaluate(t)[0] for t in (0.5, 1.5, 2.5, 3.5)] == [0.1, 0.2, 0.3, 0.3]


# --- schema and factory ---------------------------------------------------------------------------


def test_schema_contents() -> None:
    assert PROFILE_KINDS == ('scurve', 'sine', 'step', 'ramp', 'hold', 'csv', 'sequence')
    assert PROFILE_SCHEMA['profile'].default == 'scurve'
    assert PROFILE_SCHEMA['profile'].choices == PROFILE_KINDS
    d = PROFILE_SCHEMA.defaults()
    assert (d['scurve.amplitude_n'], d['scurve.start_s'], d['scurve.end_s']) == (0.2, 0.6, 1.6)
    assert (d['sine.amplitude_n'], d['sine.frequency_hz']) == (0.2, 0.5)
    assert d['csv.path'] == ''
    assert d['sequence.items'] == ''
    for spec in PROFILE_SCHEMA.specs:
        assert spec.unit
        assert spec.description
        group = spec.name.split('.')[0]
        assert group in PROFILE_KINDS or spec.name == 'profile'
    assert 'eq. (51)' in PROFILE_SCHEMA['scurve.amplitude_n'].description
    assert 'eq. (53)' in PROFILE_SCHEMA['sine.frequency_hz'].description


def test_schema_defaults_build_every_kind_like_the_constructors() -> None:
    assert make_profile({}).describe() == SCurve().describe()
    assert make_profile({'profile': 'sine'}).describe() == RaisedCosineSine().describe()
    for kind in ('step', 'ramp', 'hold'):
        p = make_profile({'profile': kind})
        assert p.kind == kind
        described = {k: v for k, v in p.describe().items() if k != 'kind'}
        if kind == 'hold':
            assert described.pop('initial_n') == 0.0          # not a parameter: the current desired force
        assert described == {
            k.split('.', 1)[1]: v for k, v in PROFILE_SCHEMA.defaults().items() if k.startswith(kind + '.')
        }


def test_make_profile_from_dotted_params() -> None:
    p = make_profile(
        {
            'profile': 'scurve',
            'scurve.amplitude_n': 0.3,
            'scurve.start_s': 1,
            'scurve.end_s': 2.5,
            'scurve.duration_s': 4,
            'sine.frequency_hz': 2.0,  # other groups are read but unused
            'aitsmfc.sigma1': 7.0,  # other components' parameters are ignored
            'use_sim_time': False,
        }
    )
    assert isinstance(p, SCurve)
    assert p.describe() == {
        'kind': 'scurve',
        'amplitude_n': 0.3,
        'start_s': 1.0,
        'end_s': 2.5,
        'duration_s': 4.0,
    }


def test_make_profile_sequence() -> None:
    p = make_profile(
        {
            'profile': 'sequence',
            'sequence.items': ' scurve , sine,hold',
            'scurve.duration_s': 2.0,
            'sine.duration_s': 2.0,
            'hold.level_n': 0.05,
            'hold.duration_s': 1.0,
        }
    )
    assert isinstance(p, Sequence)
    assert [q.kind for q in p.profiles] == ['scurve', 'sine', 'hold']
    assert p.duration_s == 5.0
    assert p.evaluate(4.5) == (0.05, 0.0)


def test_make_profile_csv(linear_csv: Path) -> None:
    p = make_profile({'profile': 'csv', 'csv.path': str(linear_csv)})
    assert isinstance(p, CsvProfile)
    assert p.duration_s == 4.0


@pytest.mark.parametrize(
    ('params', 'error', 'text'),
    [
        ({'profile': 'square'}, ParamError, 'profile'),
        ({'profile': 'csv'}, ProfileError, 'csv.path'),
        ({'profile': 'csv', 'csv.path': '/nonexistent/p.csv'}, ProfileError, 'p.csv'),
        ({'profile': 'sequence'}, ProfileError, 'sequence.items'),
        ({'profile': 'sequence', 'sequence.items': 'scurve,,sine'}, ProfileError, 'sequence.items'),
        ({'profile': 'sequence', 'sequence.items': 'scurve,sequence'}, ProfileError, "'sequence'"),
        ({'profile': 'sequence', 'sequence.items': 'scurve,square'}, ProfileError, "'square'"),
        ({'scurve.end_s': 0.5}, ProfileError, 'scurve.end_s = 0.5 must be greater than scurve.start_s = 0.6'),
        ({'scurve.amplitude_n': -0.2}, ParamError, 'scurve.amplitude_n'),
        ({'sine.frequency_hz': 0.0, 'profile': 'sine'}, ParamError, 'sine.frequency_hz'),
        ({'scurve.amplitud_n': 0.3}, ParamError, 'scurve.amplitud_n'),
        ({'scurve.duration_s': 'long'}, ParamError, 'scurve.duration_s'),
    ],
)
def test_make_profile_errors(params: dict, error: type[Exception], text: str) -> None:
    with pytest.raises(error) as info:
        make_profile(params)
    assert text in str(info.value)


def test_profile_error_is_value_and_param_error() -> None:
    assert issubclass(ProfileError, ValueError)
    assert issubclass(ProfileError, ParamError)
