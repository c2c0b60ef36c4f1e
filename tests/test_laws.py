"""The five force laws: hand-computed outputs, parameter checks, bounds, tracking, hand-over."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from ear_force_common.params import ParamError
from force_analysis.cases import CASES
from force_analysis.metrics import compare_paired, error_stats
from force_analysis.runner import run_batch, run_one
from force_controller.core import Measurement
from force_controller.laws import LAW_NAMES, law_params_from_ros, make_law
from force_controller.pi_dob import zoh_second_order
from membrane_sim.plant import Plant, PlantParams

M0 = Measurement(time_s=0.0, position_m=0.5e-3, force_n=0.10, desired_force_n=0.12,
                 desired_force_rate_n_per_s=0.2)


def _sig(x: float, p: float) -> float:
    return math.copysign(abs(x) ** p, x)


def test_mb_itsmfc_first_step_by_hand() -> None:
    """Eq. (49) at the first sample: RED gives x_hat = x, x_hat' = x_hat'' = 0, df_e/dt = 0."""
    e = 0.12 - 0.10
    integral = 0.001 * (e + 500 * _sig(e, 0.1))
    s = e + 0.1 * integral
    sat = max(-1.0, min(1.0, s / 0.02))
    expected = (202.0 * 0.5 + 0.12 + 0.2 / 0.1 + 500 * _sig(e, 0.1) + 10.0 * sat) / 4940.0
    law = make_law('mb_itsmfc')
    assert law.step(M0) == pytest.approx(expected, rel=1e-12)
    assert law.state()['s'] == pytest.approx(s, rel=1e-12)


def test_aitsmfc_first_step_and_adaptation_by_hand() -> None:
    """Eq. (47) with the initial estimates, then one Euler step of (34)."""
    e = 0.02
    s = e + 0.1 * 0.001 * (e + 500 * _sig(e, 0.1))
    expected = (202.0 * 0.5 + 0.12 + 2.0 + 500 * _sig(e, 0.1) + 0.0 * 1.0) / 4940.0
    law = make_law('aitsmfc')
    assert law.step(M0) == pytest.approx(expected, rel=1e-12)
    st = law.state()
    assert st['lambda_hat'] == pytest.approx(0.001 * 0.1 * abs(s), rel=1e-12)       # lambda_hat' = sigma1 |s|
    # k_hat' = P_k s sigma1 x
    assert st['k_hat'] == pytest.approx(202.0 + 0.001 * 100 * s * 0.1 * 0.5, rel=1e-12)
    assert st['m_hat'] == 1.0 and st['b_hat'] == 248.4          # x_hat'' = x_hat' = 0 at the first sample


def test_cs_itsmfc_first_step_by_hand() -> None:
    """(CS.2) at the first sample: (49)'s terms, the force-error ones times g = (0.2 / 0.12)^(1 - 1/2)."""
    e = 0.12 - 0.10
    integral = 0.001 * (e + 1500 * _sig(e, 0.35))
    s = e + 0.1 * integral
    sat = max(-1.0, min(1.0, s / 0.02))
    g = (0.2 / 0.12) ** 0.5
    expected = (202.0 * 0.5 + g * (0.12 + 0.2 / 0.1 + 1500 * _sig(e, 0.35) + 10.0 * sat)) / 4940.0
    law = make_law('cs_itsmfc')
    assert law.step(M0) == pytest.approx(expected, rel=1e-12)
    assert law.state()['gain'] == pytest.approx(g, rel=1e-12)
    assert law.state()['s'] == pytest.approx(s, rel=1e-12)


@pytest.mark.parametrize('f_d, params, g', [
    (0.2, {}, 1.0),                                   # at f_ref: (49) itself
    (0.35, {}, 1.0),                                  # above f_ref: never below 1
    (0.05, {}, 2.0),                                  # (0.2 / 0.05)^(1/2)
    (0.0, {}, (0.2 / 0.02) ** 0.5),                   # bounded at f_min
    (-0.1, {}, (0.2 / 0.02) ** 0.5),                  # a negative reference: still the bound
    (0.05, {'contact_exponent': 1.5}, 4.0 ** (1.0 / 3.0)),   # Hertz
    (0.05, {'contact_exponent': 1.0}, 1.0),           # a linear spring: no schedule
])
def test_cs_itsmfc_schedule(f_d: float, params: dict, g: float) -> None:
    """(CS.3): the contact-stiffness ratio k_c(f_ref) / k_c(f_d), floored at 1, bounded through f_min."""
    assert make_law('cs_itsmfc', params).schedule(f_d) == pytest.approx(g, rel=1e-12)
    batch = make_law('cs_itsmfc', params, batch=2).schedule(np.array([f_d, 0.2]))
    np.testing.assert_allclose(batch, [g, 1.0], rtol=1e-12)


def test_cs_itsmfc_beats_aitsmfc_run_by_run(plant_params: PlantParams) -> None:
    """Issue 10's bar for the fifth law: lower e_rms *and* e_max than AITSMFC (Table I) on all four paper
    cases, over 10 noise seeds (0-9; its gains were chosen on seeds 100-109), paired by seed, paired
    t-test significant at 5 % for both statistics."""
    seeds = list(range(10))
    for case in CASES:
        stats = {}
        for law in ('aitsmfc', 'cs_itsmfc'):
            batch = run_batch(law, case.profile(), plant_params, seeds)
            stats[law] = [error_stats(batch.t_s, batch.run(i).error_n, case.window_s) for i in range(len(seeds))]
        for key in ('e_rms', 'e_max'):
            ours = [getattr(st, key) for st in stats['cs_itsmfc']]
            theirs = [getattr(st, key) for st in stats['aitsmfc']]
            pair = compare_paired(ours, theirs)
            assert pair.mean_diff < 0 and pair.ci95[1] < 0, (case.key, key, pair)
            assert pair.p_t < 0.05, (case.key, key, pair)


def test_mf_itsmfc_two_steps_by_hand() -> None:
    """Eq. (50): u(t) = u(t - ts) - f_s(t - ts)/T
    + [f_d + e'/sigma1 + sigma2 sig(e)^rho + k1 s + k2 sig(s)^g]/T."""
    law = make_law('mf_itsmfc')
    T = 4940.0
    e1 = 0.02
    s1 = e1 + 0.1 * 0.001 * (e1 + 50 * _sig(e1, 0.2))
    u1 = 0.0 + (-0.10 + 0.12 + 0.2 / 0.1 + 50 * _sig(e1, 0.2) + 0.1 * s1 + 0.1 * _sig(s1, 0.5)) / T
    assert law.step(M0) == pytest.approx(u1, rel=1e-12)
    m1 = Measurement(0.001, 0.5e-3, 0.11, 0.12, 0.2)
    e2 = 0.01
    e2_dot = 0.2 - (0.11 - 0.10) / 0.001
    s2 = e2 + 0.1 * (0.001 * (e1 + 50 * _sig(e1, 0.2)) + 0.001 * (e2 + 50 * _sig(e2, 0.2)))
    u2 = u1 + (-0.10 + 0.12 + e2_dot / 0.1 + 50 * _sig(e2, 0.2) + 0.1 * s2 + 0.1 * _sig(s2, 0.5)) / T
    assert law.step(m1) == pytest.approx(u2, rel=1e-10)


def test_pi_first_step_by_hand() -> None:
    """u = Kp e + Ki integral(e) - d_hat. At the first sample the integral is zero and the DOB,
    seeing the stage at rest at x with no input so far, attributes the holding force to d:
    d_hat = (1 - alpha) x D(1) / N(1), alpha = exp(-2 pi 150 Hz ts)."""
    num, den = zoh_second_order(1.0, 248.4, 202.0, 4940.0, 0.001)
    alpha = math.exp(-2 * math.pi * 150 * 0.001)
    d_hat = (1 - alpha) * 0.5 * den.sum() / num.sum()
    law = make_law('pi')
    assert law.step(M0) == pytest.approx(8.0 * 0.02 - d_hat, rel=1e-9)
    assert law.state()['d_hat_v'] == pytest.approx(d_hat, rel=1e-9)
    assert make_law('pi', {'dob_bandwidth_hz': 0.0}).step(M0) == pytest.approx(0.16, rel=1e-12)


def _dob_on_its_model(delay: int, model_delay: int, n: int = 400, d0: float = 0.03) -> np.ndarray:
    """PI+DOB's d_hat per step, driving the exact ZOH nominal model (48) with its own commands ``delay`` samples
    late plus a constant input disturbance ``d0`` [V] (kp = ki = 0: the loop open, the command is -d_hat)."""
    num, den = zoh_second_order(1.0, 248.4, 202.0, 4940.0, 0.001)
    law = make_law('pi', {'kp': 0.0, 'ki': 0.0, 'dob_delay_samples': model_delay})
    y, u_applied, d_hat = [0.0, 0.0], [0.0] * (delay + 3), []
    for k in range(n):
        u = law.step(Measurement(k * 0.001, y[-1] * 1e-3, 0.0, 0.0, 0.0))
        d_hat.append(law.state()['d_hat_v'])
        u_applied.append(u)
        v = [u_applied[-1 - delay - i] + d0 for i in (0, 1)]     # the stage's input at k and k-1
        y.append(-den[1] * y[-1] - den[2] * y[-2] + num[1] * v[0] + num[2] * v[1])   # y[k+1]
    return np.array(d_hat)


@pytest.mark.parametrize('delay', [0, 1, 3, 6])
def test_the_dob_models_the_stages_delay(delay: int) -> None:
    """d_hat = F(z)[D(z) y - z^-delta N(z) u] / N(1) (pi_dob): on its own nominal model with the delay it models,
    the observer finds a constant input disturbance as its first-order low-pass step from the first sample the
    disturbance reached the encoder, exactly (the loop open: the command is -d_hat). Modelling the paper's 1 sample
    instead, it is off from 3 samples on (in the closed loop it trips the stage: test_no_spontaneous_trips.py)."""
    d_hat = _dob_on_its_model(delay, delay)
    alpha = math.exp(-2 * math.pi * 150.0 * 0.001)
    np.testing.assert_allclose(d_hat, 0.03 * (1 - alpha ** np.arange(d_hat.size)), rtol=1e-9, atol=1e-15)
    if delay > 1:              # the paper's 1-sample model on this stage: off by 19 mV (3 samples), 15 V (6)
        wrong = _dob_on_its_model(delay, 1) - 0.03 * (1 - alpha ** np.arange(d_hat.size))
        assert np.max(np.abs(wrong)) > 0.01


def test_the_dob_delay_is_a_whole_number_in_its_range() -> None:
    assert make_law('pi').params['dob_delay_samples'] == 1          # the paper's sampled loop
    for bad, why in ((21, r'outside \[0, 20\]'), (-1, r'outside \[0, 20\]'), (1.5, 'must be a whole number')):
        with pytest.raises(ParamError, match=f'dob_delay_samples = .*{why}'):
            make_law('pi', {'dob_delay_samples': bad})


def test_zoh_model_matches_scipy() -> None:
    num, den = zoh_second_order(1.0, 248.4, 202.0, 4940.0, 0.001)
    sn, sd, _ = signal.cont2discrete(([4940.0], [1.0, 248.4, 202.0]), 0.001, method='zoh')
    np.testing.assert_allclose(den, sd, rtol=1e-10)
    np.testing.assert_allclose(num, np.ravel(sn)[-3:], rtol=1e-8, atol=1e-14)


def test_dob_cancels_a_constant_input_disturbance(ideal_params: PlantParams) -> None:
    """On the nominal plant with the one-sample delay, d_hat converges to an added 0.3 V."""
    plant = Plant(ideal_params.replace(actuator_delay_samples=1), seed=0)
    law = make_law('pi', {'kp': 0.0, 'ki': 0.0})
    for k in range(300):
        x_m, _ = plant.measure()
        u = law.step(Measurement(k * 0.001, x_m, 0.0, 0.0, 0.0))
        plant.step(u + 0.3)
    assert law.state()['d_hat_v'] == pytest.approx(0.3, rel=1e-3)
    assert u == pytest.approx(-0.3, rel=1e-3)


@pytest.mark.parametrize('law, name, value, match', [
    ('aitsmfc', 'rho', 1.2, r'rho = 1.2 is outside \(0, 1\)'),
    ('mb_itsmfc', 'rho', 0.0, 'rho'),
    ('mf_itsmfc', 'sigma2', -1.0, 'sigma2 = -1 is outside'),
    ('aitsmfc', 'sigma1', 0.0, 'sigma1'),
    ('pi', 'kp', -8.0, 'kp'),
    ('aitsmfc', 'phi', 0.0, 'phi'),
    ('mf_itsmfc', 'gamma', 1.0, 'gamma'),
    ('aitsmfc', 'voltage_limit_v', 12.0, 'voltage_limit_v'),
    ('cs_itsmfc', 'contact_exponent', 0.5, r'contact_exponent = 0.5 is outside'),
    ('cs_itsmfc', 'schedule_min_force_n', 0.0, 'schedule_min_force_n'),
    ('cs_itsmfc', 'schedule_force_n', float('nan'), 'schedule_force_n'),
])
def test_invalid_gains_are_rejected_with_a_reason(law: str, name: str, value: float, match: str) -> None:
    with pytest.raises(ParamError, match=match):
        make_law(law, {name: value})


def test_unknown_law_and_parameter() -> None:
    allowed = 'pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc'
    with pytest.raises(ParamError, match=f"law = 'pid' is unknown; allowed: {allowed}"):
        make_law('pid')
    with pytest.raises(ParamError, match="no parameter 'lambda'"):
        make_law('aitsmfc', {'lambda': 10.0})        # AITSMFC adapts lambda_hat; (49) has lambda


def test_law_params_from_ros_prefix() -> None:
    flat = {'law': 'aitsmfc', 'aitsmfc.sigma2': 400.0, 'mb_itsmfc.sigma2': 300.0}
    assert law_params_from_ros(flat, 'aitsmfc') == {'sigma2': 400.0}


def test_table1_defaults() -> None:
    p = {name: make_law(name).params for name in LAW_NAMES}
    assert (p['mb_itsmfc']['sigma1'], p['mb_itsmfc']['sigma2'], p['mb_itsmfc']['rho']) == (0.1, 500.0, 0.1)
    assert (p['mb_itsmfc']['lambda'], p['mb_itsmfc']['lambda0'], p['mb_itsmfc']['phi']) == (10.0, 500.0, 0.02)
    assert (p['mf_itsmfc']['sigma2'], p['mf_itsmfc']['rho'], p['mf_itsmfc']['k1'], p['mf_itsmfc']['k2']) == (
        50.0, 0.2, 0.1, 0.1)
    assert (p['aitsmfc']['P_m'], p['aitsmfc']['P_b'], p['aitsmfc']['P_k'], p['aitsmfc']['lambda0']) == (
        100.0, 100.0, 100.0, 500.0)
    assert (p['pi']['kp'], p['pi']['ki'], p['pi']['dob_bandwidth_hz']) == (8.0, 0.05, 150.0)


def test_aitsmfc_estimates_stay_inside_bounds_under_noise(plant_params: PlantParams, sine_1hz) -> None:
    noisy = plant_params.replace(sensor_noise_rms_n=1e-3)
    r = run_one('aitsmfc', sine_1hz, noisy, seed=4)
    law = make_law('aitsmfc')
    bounds = {k: (law.params[k + '_min'], law.params[k + '_max']) for k in ('m_hat', 'b_hat', 'k_hat')}
    bounds['lambda_hat'] = (0.0, law.params['lambda_hat_max'])
    for key, (lo, hi) in bounds.items():
        assert np.all(r.state[key] >= lo) and np.all(r.state[key] <= hi), key
    # The projection was active: without it the estimates would leave these bounds.
    assert np.any(r.state['m_hat'] == bounds['m_hat'][0]) or np.any(r.state['m_hat'] == bounds['m_hat'][1])
    assert np.all(np.isfinite(r.error_n)) and np.max(np.abs(r.error_n)) < 0.05


@pytest.mark.parametrize('law, rms_bound', [('pi', 5e-3), ('mb_itsmfc', 2.5e-3), ('mf_itsmfc', 2.5e-3),
                                            ('aitsmfc', 2.5e-3), ('cs_itsmfc', 2.5e-3)])
def test_each_law_tracks_the_scurve(plant_params: PlantParams, scurve, law: str, rms_bound: float) -> None:
    r = run_one(law, scurve, plant_params, seed=0)
    w = r.t_s > 1.6
    e_rms = float(np.sqrt(np.mean(r.error_n[w] ** 2)))
    assert e_rms < rms_bound
    assert np.max(np.abs(r.command_v)) < 10.0                    # never on the rail


def test_bumpless_switch_keeps_voltage_continuous(plant_params: PlantParams) -> None:
    plant = Plant(plant_params, seed=1)
    law = make_law('aitsmfc')
    us = []
    for k in range(2500):
        t = k * 0.001
        fd = min(0.2, 0.2 * t)
        if k == 1500:
            law_new = make_law('mb_itsmfc')
            law_new.reset(u_start=law.u)
            law = law_new
        x, f = plant.measure()
        us.append(law.step(Measurement(t, x, f, fd, 0.2 if t < 1 else 0.0)))
        plant.step(us[-1])
    jump = abs(us[1500] - us[1499])
    typical = np.median(np.abs(np.diff(us[1000:1499])))
    assert jump <= max(3 * typical, 1e-9)


def test_mf_itsmfc_anti_windup() -> None:
    law = make_law('mf_itsmfc')
    for k in range(3000):                                     # 1 N error held for 3 s: drives to the rail
        u = law.step(Measurement(k * 0.001, 0.0, 0.0, 1.0, 0.0))
    assert u == 10.0
    for k in range(3000, 3005):                               # error reverses: leaves the rail at once
        u = law.step(Measurement(k * 0.001, 0.0, 1.0, 0.0, 0.0))
    assert u < 10.0


def test_batch_law_equals_single_law() -> None:
    ms = [Measurement(k * 0.001, 1e-4 * k, 0.001 * math.sin(k / 7), 0.05, 0.0) for k in range(200)]
    for name in LAW_NAMES:
        single = [make_law(name) for _ in range(2)]
        batch = make_law(name, batch=2)
        for m in ms:
            ub = batch.step(Measurement(m.time_s, np.array([m.position_m, 2 * m.position_m]),
                                        np.array([m.force_n, -m.force_n]), np.full(2, 0.05), np.zeros(2)))
            u0 = single[0].step(m)
            u1 = single[1].step(Measurement(m.time_s, 2 * m.position_m, -m.force_n, 0.05, 0.0))
            np.testing.assert_allclose(ub, [u0, u1], rtol=1e-9, atol=1e-13, err_msg=name)
