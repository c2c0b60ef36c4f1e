"""The desired force can never ask for a trip: profile peaks, ramped step and hold, the trajectory_server's limits.

Issue 13: the 0.2 N ``hold`` was a jump and overshot to a trip; a desired force above the force limit was
accepted between runs. Here: every kind's peak force and rate (closed forms against sampling at 1 kHz), the
ramped shapes of ``step`` and ``hold``, the limits derived from the safety force limit, and the node refusing
a 0.35 N step at construction and through set_parameters (in-process, a private rclpy Context).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ear_force_common.params import ParamError, load_ros_params
from ear_force_safety.core import SAFETY_SCHEMA
from force_analysis.cases import CASES
from trajectory_server.profiles import (
    DEFAULT_MAX_RATE_N_PER_S,
    DEFAULT_RAMP_RATE_N_PER_S,
    FORCE_MARGIN_N,
    LIMITS_SCHEMA,
    PROFILE_SCHEMA,
    SAMPLE_TIME_S,
    CsvProfile,
    Hold,
    Profile,
    ProfileError,
    RaisedCosineSine,
    Ramp,
    SCurve,
    Sequence,
    Step,
    check_limits,
    make_profile,
)

ROOT = Path(__file__).resolve().parents[1]
TS = 0.001
FORCE_LIMIT_N = SAFETY_SCHEMA['force_limit_n'].default


def grid(p: Profile) -> np.ndarray:
    """The times the graph and the runner sample a profile at."""
    return np.arange(int(round(p.duration_s / TS)) + 1) * TS


# -- peaks ----------------------------------------------------------------------------------------------

def test_peak_of_the_paper_profiles_is_their_closed_form() -> None:
    assert SCurve().peak() == pytest.approx((0.2, 2 * 0.2 / 1.0), rel=1e-9)          # 2 A/(b - a)
    for freq in (0.2, 0.5, 1.0):
        assert RaisedCosineSine(0.2, freq, 10.0).peak() == pytest.approx((0.2, math.pi * 0.2 * freq), rel=1e-5)
    short = RaisedCosineSine(0.2, 0.5, 0.5)                     # ends before the crest at 1 s: the peak is sampled
    assert short.peak()[0] == pytest.approx(0.1, rel=1e-9)


@pytest.mark.parametrize('profile', [
    Step(0.2, 0.6, 5.0), Step(0.05, 1.0, 3.0, initial_n=0.25, ramp_rate_n_per_s=0.5), Step(0.2, 0.6, 5.0, 0.2),
    Hold(0.2, 5.0), Hold(0.1, 2.0, 0.3, initial_n=0.2), Ramp(0.05, 0.25, 0.5, 2.0, 3.0), Ramp(0.3, 0.1, 0.0, 1.0, 2.0),
], ids=repr)
def test_closed_form_peaks_equal_sampling_at_the_sample_time(profile: Profile) -> None:
    for start in (0.0, None, 0.1):
        closed = profile.peak(start)
        sampled = Profile.peak(profile, start)                  # the generic sampled peak of the base class
        assert closed == pytest.approx(sampled, rel=1e-9, abs=1e-12), (start, closed, sampled)


def test_peak_counts_jumps_over_one_sample() -> None:
    assert SAMPLE_TIME_S == TS                                  # the graph's 1 kHz (interfaces.SAMPLE_TIME_NS)
    s = Step(0.2, 1.0, 3.0, initial_n=0.1, ramp_rate_n_per_s=0.5)
    assert s.peak() == pytest.approx((0.2, 0.1 / TS))          # the node publishes 0 N before a start: a jump
    assert s.peak(start_n=0.1) == pytest.approx((0.2, 0.5))
    seq = Sequence([SCurve(duration_s=2.0), Hold(0.05, 1.0, 1.0)])   # 0.2 N, then the hold starts at 0 N
    assert seq.peak() == pytest.approx((0.2, 0.2 / TS))
    ramped = make_profile({'profile': 'sequence', 'sequence.items': 'scurve,hold', 'hold.level_n': 0.1})
    assert ramped.profiles[1].initial_n == 0.2                  # make_profile: a hold ramps from where it is
    assert ramped.peak() == pytest.approx((0.2, 0.4))


def test_peak_of_csv_profiles(tmp_path: Path) -> None:
    lin = tmp_path / 'lin.csv'
    lin.write_text('time_s,force_n\n0.0,0.0\n1.0,0.1\n2.0,0.3\n3.0,0.3\n4.0,0.05\n')
    assert CsvProfile(lin).peak() == pytest.approx((0.3, 0.25))    # the steepest segment, 0.25 N/s down
    late = tmp_path / 'late.csv'
    late.write_text('time_s,force_n\n0.0,0.15\n1.0,0.15\n')
    assert CsvProfile(late).peak() == pytest.approx((0.15, 0.15 / TS))
    assert CsvProfile(late).peak(None) == (0.15, 0.0)


def test_peak_of_a_long_profile_is_bounded_in_memory() -> None:
    long = Sequence([RaisedCosineSine(0.2, 1.0, 3600.0)])        # 3.6 M samples, sampled in chunks
    assert long.peak() == pytest.approx((0.2, math.pi * 0.2), rel=1e-5)


# -- ramped step and hold ------------------------------------------------------------------------------

def test_default_hold_and_step_ramp_at_the_documented_rate() -> None:
    assert PROFILE_SCHEMA['hold.ramp_rate_n_per_s'].default == DEFAULT_RAMP_RATE_N_PER_S == 0.1
    for name in ('hold.ramp_rate_n_per_s', 'step.ramp_rate_n_per_s'):
        spec = PROFILE_SCHEMA[name]
        assert spec.default == DEFAULT_RAMP_RATE_N_PER_S and spec.unit == 'N/s'
        assert (spec.lo, spec.lo_open, spec.hi) == (0.0, True, 1000.0) and not spec.live
    hold, step = make_profile({'profile': 'hold'}), make_profile({'profile': 'step'})
    for p, t0 in ((hold, 0.0), (step, 0.6)):
        t = grid(p)
        f, df = p.sample(t)
        t_end = t0 + 0.2 / DEFAULT_RAMP_RATE_N_PER_S              # 2 s
        on = (t >= t0 + 1e-9) & (t < t_end - 1e-9)
        np.testing.assert_allclose(f[on], DEFAULT_RAMP_RATE_N_PER_S * (t[on] - t0), atol=1e-15)
        assert np.all(df[on] == DEFAULT_RAMP_RATE_N_PER_S)
        assert np.all(f[t < t0] == 0.0) and np.all(f[t >= t_end + 1e-9] == 0.2)    # exactly the level after
        assert np.max(np.diff(f)) <= DEFAULT_RAMP_RATE_N_PER_S * TS * (1 + 1e-9)   # no jump anywhere
        assert f.max() == 0.2 and f.min() == 0.0
        assert p.peak() == pytest.approx((0.2, DEFAULT_RAMP_RATE_N_PER_S))


def test_ramps_that_cannot_finish_or_have_no_rate_are_refused() -> None:
    with pytest.raises(ProfileError, match=r'step\.duration_s = 5.* must be at least step\.at_s \+ the ramp time'):
        Step(0.2, 4.0, 5.0)                                     # 2 s of ramp from 4 s
    with pytest.raises(ProfileError, match=r'hold\.duration_s = 1.* ramp from 0 N to 0\.2 N at 0\.1 N/s'):
        Hold(0.2, 1.0)
    with pytest.raises(ProfileError, match=r'hold\.ramp_rate_n_per_s = 0\.0 must be > 0'):
        Hold(0.2, 5.0, 0.0)
    with pytest.raises(ProfileError, match=r'step\.ramp_rate_n_per_s = 2000\.0 must be at most 1000'):
        Step(0.2, 0.6, 5.0, ramp_rate_n_per_s=2000.0)
    with pytest.raises(ParamError, match=r'hold\.ramp_rate_n_per_s = -1 is outside \(0, 1000\]'):
        make_profile({'profile': 'hold', 'hold.ramp_rate_n_per_s': -1.0})


# -- limits ----------------------------------------------------------------------------------------------

def test_limits_derive_from_the_one_force_limit() -> None:
    safety = load_ros_params(ROOT / 'config' / 'safety.yaml', 'safety_supervisor')
    assert safety['force_limit_n'] == FORCE_LIMIT_N == 0.30             # SAFETY_SCHEMA = config/safety.yaml
    spec = LIMITS_SCHEMA['limits.max_force_n']
    assert spec.default == pytest.approx(FORCE_LIMIT_N - FORCE_MARGIN_N) == pytest.approx(0.25)
    assert spec.hi == spec.default and not spec.live                     # lowered at start, never raised
    assert LIMITS_SCHEMA['limits.max_rate_n_per_s'].default == DEFAULT_MAX_RATE_N_PER_S == 1.0
    with pytest.raises(ParamError, match=r'limits\.max_force_n = 0\.3 is outside \(0, 0\.25\]'):
        LIMITS_SCHEMA.resolve({'limits.max_force_n': 0.3})
    traj = load_ros_params(ROOT / 'config' / 'trajectory_server.yaml', 'trajectory_server')
    for name in (*LIMITS_SCHEMA.names(), 'hold.ramp_rate_n_per_s', 'step.ramp_rate_n_per_s'):
        assert traj[name] == (LIMITS_SCHEMA[name] if name in LIMITS_SCHEMA else PROFILE_SCHEMA[name]).default


def test_paper_and_default_profiles_are_within_the_limits() -> None:
    for case in CASES:
        peak_f, peak_rate = check_limits(case.profile())
        assert peak_f == pytest.approx(0.2) and peak_rate <= math.pi * 0.2 + 1e-9
    for kind in ('scurve', 'sine', 'step', 'ramp', 'hold'):
        check_limits(make_profile({'profile': kind}))


@pytest.mark.parametrize(('profile', 'text'), [
    (Step(0.35, 0.6, 5.0), r'^step profile refused: its desired force peaks at 0\.35 N, above limits\.max_force_n '
                           r'= 0\.25 N \(the safety force limit 0\.3 N minus a 0\.05 N margin\)$'),
    (RaisedCosineSine(0.2, 2.0, 10.0), r'^sine profile refused: its desired force changes at up to 1\.257 N/s, '
                                       r'above limits\.max_rate_n_per_s = 1 N/s; lower sine\.amplitude_n or'),
    (Hold(0.2, 5.0, 2.0), r'changes at up to 2 N/s.*lower hold\.ramp_rate_n_per_s$'),
    (Step(0.2, 0.6, 5.0, initial_n=0.1), r'it starts at 0\.1 N, a jump from 0 N \(the desired force before a '
                                         r'start\) within one 1 ms sample$'),
    (Sequence([SCurve(duration_s=2.0), Hold(0.1, 2.0)]), r'changes at up to 200 N/s.*jump between two items'),
], ids=['force', 'rate', 'ramp', 'start_jump', 'sequence_jump'])
def test_check_limits_refuses_with_one_line(profile: Profile, text: str) -> None:
    with pytest.raises(ProfileError, match=text) as info:
        check_limits(profile)
    assert '\n' not in str(info.value)


def test_check_limits_with_lowered_limits_and_at_exactly_the_limit() -> None:
    assert check_limits(Hold(0.25, 5.0, 1.0)) == pytest.approx((0.25, 1.0))   # the limits themselves pass
    with pytest.raises(ProfileError, match='above limits.max_force_n = 0.15 N'):
        check_limits(SCurve(), {'limits.max_force_n': 0.15, 'other.node_param': 1})
    with pytest.raises(ProfileError, match='above limits.max_rate_n_per_s = 0.2 N/s'):
        check_limits(SCurve(), {'limits.max_rate_n_per_s': 0.2})


# -- the node, in process ------------------------------------------------------------------------------

@pytest.fixture
def ctx(monkeypatch):
    """A private rclpy Context on this test's own DDS domain (loopback discovery only)."""
    import rclpy
    from graph_util import clean_stale_fastdds_shm, ros_env
    from rclpy.context import Context

    clean_stale_fastdds_shm()
    env = ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        monkeypatch.setenv(key, env[key])
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    yield context
    context.try_shutdown()


@pytest.mark.ros
def test_node_refuses_a_035_n_step_at_construction(ctx) -> None:
    from rclpy.parameter import Parameter

    from trajectory_server.node import TrajectoryServerNode

    with pytest.raises(ParamError) as info:
        TrajectoryServerNode(context=ctx, parameter_overrides=[
            Parameter('profile', value='step'), Parameter('step.level_n', value=0.35)])
    message = str(info.value)
    assert '\n' not in message
    assert message.startswith('trajectory_server: step profile refused: its desired force peaks at 0.35 N, '
                              'above limits.max_force_n = 0.25 N')
    with pytest.raises(ParamError, match=r'^trajectory_server: limits\.max_force_n = 0\.4 is outside'):
        TrajectoryServerNode(context=ctx, parameter_overrides=[Parameter('limits.max_force_n', value=0.4)])
    with pytest.raises(ParamError, match=r'above limits\.max_force_n = 0\.15 N'):   # lowered: the S-curve is over
        TrajectoryServerNode(context=ctx, parameter_overrides=[Parameter('limits.max_force_n', value=0.15)])


@pytest.mark.ros
def test_node_refuses_a_035_n_step_between_runs(ctx) -> None:
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from trajectory_server.node import TrajectoryServerNode

    node = TrajectoryServerNode(context=ctx)
    try:
        def start() -> Trigger.Response:
            return node.on_start(Trigger.Request(), Trigger.Response())

        # One by one, as the session and `ros2 param set` do: the kind is fine, the level is refused.
        results = node.set_parameters([Parameter('profile', value='step'), Parameter('step.level_n', value=0.35)])
        assert results[0].successful
        assert not results[1].successful
        assert results[1].reason.startswith('step profile refused: its desired force peaks at 0.35 N, above '
                                            'limits.max_force_n = 0.25 N') and '\n' not in results[1].reason
        assert node.get_parameter('step.level_n').value == 0.2               # unchanged
        atomic = node.set_parameters_atomically([Parameter('step.level_n', value=0.35),
                                                 Parameter('step.ramp_rate_n_per_s', value=0.5)])
        assert not atomic.successful and 'peaks at 0.35 N' in atomic.reason
        assert node.get_parameter('step.ramp_rate_n_per_s').value == 0.1
        rate = node.set_parameters([Parameter('step.ramp_rate_n_per_s', value=5.0)])[0]
        assert not rate.successful and 'limits.max_rate_n_per_s = 1 N/s; lower step.ramp_rate_n_per_s' in rate.reason
        assert node.set_parameters([Parameter('step.level_n', value=0.24)])[0].successful
        answer = start()
        assert answer.success and answer.message.startswith('starting step'), answer.message

        # A value of a profile that is not selected is checked when that profile is selected.
        node.pending_start = False
        assert node.set_parameters([Parameter('profile', value='sine')])[0].successful
        assert node.set_parameters([Parameter('scurve.amplitude_n', value=0.35)])[0].successful
        switch = node.set_parameters([Parameter('profile', value='scurve')])[0]
        assert not switch.successful and 'scurve profile refused' in switch.reason
        assert node.get_parameter('profile').value == 'sine'

        # Values that do not fit together yet are deferred, but never reach a start over the limit.
        assert node.set_parameters([Parameter('sine.amplitude_n', value=0.2), Parameter('profile', value='scurve')])[
            1].successful is False                                            # still 0.35 N
        results = node.set_parameters([Parameter('scurve.amplitude_n', value=0.2), Parameter('profile', value='scurve'),
                                       Parameter('scurve.start_s', value=2.0)])
        assert [r.successful for r in results] == [True, True, True]      # end_s 1.6 < start_s 2: deferred
        assert node.set_parameters([Parameter('scurve.amplitude_n', value=0.35)])[0].successful  # deferred too
        refused = start()
        assert not refused.success and 'scurve.end_s = 1.6 must be greater than scurve.start_s = 2' in refused.message
        fit = node.set_parameters([Parameter('scurve.end_s', value=3.0)])[0]
        assert not fit.successful and 'peaks at 0.35 N' in fit.reason          # consistent now: over the limit
        assert not start().success

        ro = node.set_parameters([Parameter('limits.max_force_n', value=0.2)])[0]
        assert not ro.successful                                              # read-only at runtime
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_a_reader_matched_after_the_first_desired_sample_gets_it_on_the_resent_clock(monkeypatch) -> None:
    """Lockstep start-up: trajectory_server answers /clock once ``min_subscribers`` readers are matched, but a
    reader outside the graph (a plot, an attacker) can make up that count while the controller is not matched
    yet. membrane_sim re-sends its first /clock until a command answers it; trajectory_server then re-sends
    that sample's desired force and the next one, so the late reader gets them (else the controller never
    steps: a lockstep hang seen in tests/test_attacks.py)."""
    import rclpy
    from graph_util import private_rclpy, spin_until
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import qos, stamp_ns, to_stamp
    from trajectory_server.node import TrajectoryServerNode

    with private_rclpy(monkeypatch) as (ctx, executor):
        node = TrajectoryServerNode(context=ctx, parameter_overrides=[
            Parameter('sync', value='clock'), Parameter('min_subscribers', value=1)])
        outsider = rclpy.create_node('plot', context=ctx)
        late = rclpy.create_node('controller_late', context=ctx)
        heard: dict[str, list[int]] = {'plot': [], 'late': []}
        outsider.create_subscription(JointState, itf.DESIRED.name,
                                     lambda m: heard['plot'].append(stamp_ns(m.header.stamp)), qos(itf.DESIRED))
        for n in (node, outsider, late):
            executor.add_node(n)
        spin_until(executor, lambda: node.pub.get_subscription_count() == 1, 'the outsider matched')
        node.on_clock(Clock(clock=to_stamp(0)))                     # sample 0: the count is met by the outsider
        spin_until(executor, lambda: len(heard['plot']) == 2, 'samples 0 and 1 at the outsider')
        late.create_subscription(JointState, itf.DESIRED.name,
                                 lambda m: heard['late'].append(stamp_ns(m.header.stamp)), qos(itf.DESIRED))
        spin_until(executor, lambda: node.pub.get_subscription_count() == 2, 'the late reader matched')
        assert heard['late'] == []
        node.on_clock(Clock(clock=to_stamp(0)))                     # membrane_sim's re-send of sample 0
        spin_until(executor, lambda: len(heard['late']) == 2, 'samples 0 and 1 at the late reader')
        assert heard['late'] == [0, itf.SAMPLE_TIME_NS] and node.resent == 2
        assert node.samples == 2 and node.last_ns == itf.SAMPLE_TIME_NS      # the re-send is not a new sample
        node.on_clock(Clock(clock=to_stamp(itf.SAMPLE_TIME_NS)))    # the run goes on as before
        spin_until(executor, lambda: len(heard['late']) == 3, 'sample 2')
        assert heard['late'][-1] == 2 * itf.SAMPLE_TIME_NS and node.resent == 2
        # Another writer's /clock 10 s ahead: not answered (it would finish the profile), counted; the next
        # sample of the loop's own clock is answered as before.
        node.on_clock(Clock(clock=to_stamp(10 * 1_000_000_000)))
        assert node.clock_jumps == 1 and node.last_ns == 2 * itf.SAMPLE_TIME_NS and node.status != 'finished'
        node.on_clock(Clock(clock=to_stamp(2 * itf.SAMPLE_TIME_NS)))
        spin_until(executor, lambda: len(heard['late']) == 4, 'sample 3')
        assert heard['late'][-1] == 3 * itf.SAMPLE_TIME_NS and node.samples == 4
        for n in (node, outsider, late):
            n.destroy_node()
