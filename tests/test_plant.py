"""membrane_sim plant core: eq. (2), Hunt-Crossley membrane, sensors, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ear_force_common.params import ParamError
from membrane_sim.plant import Plant, PlantParams


def test_default_config_loads_and_is_calibrated(plant_params: PlantParams) -> None:
    p = plant_params
    # The membrane reaches the paper's 0.2 N at 0.5-0.7 mm of penetration (PE film, 225 MPa).
    depth = (0.2 / p.membrane_stiffness) ** (1 / p.membrane_exponent)
    assert 0.5 <= depth <= 0.7
    assert p.sensor_noise_rms_n <= 1e-3
    assert p.timing_substeps / p.timing_sample_time_s >= 10_000
    assert p.actuator_delay_samples == 1 and p.actuator_voltage_limit_v == 10.0


def test_hunt_crossley_values_and_never_pulling(plant_params: PlantParams) -> None:
    p = plant_params.replace(membrane_contact_position_mm=0.1, membrane_contact_spread_mm=0.0,
                             membrane_stiffness=0.5, membrane_exponent=2.0, membrane_damping=0.02)
    plant = Plant(p, seed=0)
    # d = 0.5 mm, d' = 1 mm/s: 0.5 * 0.25 + 0.02 * 0.25 * 1 = 0.13 N
    assert plant.contact_force(0.6, 1.0) == pytest.approx(0.13, rel=1e-12)
    assert plant.contact_force(0.6, 0.0) == pytest.approx(0.125, rel=1e-12)
    assert plant.contact_force(0.05, 5.0) == 0.0            # not in contact
    # Fast retraction: K + L d' < 0 would pull; the membrane never pulls.
    assert plant.contact_force(0.6, -100.0) == 0.0
    xs = np.linspace(-1, 2, 301)
    vs = np.linspace(-50, 50, 301)
    batch = Plant(p, seed=list(range(301)), batch=301)
    assert np.all(batch.contact_force(xs, vs) >= 0.0)


def test_free_response_matches_eq48(ideal_params: PlantParams) -> None:
    """With the nominal parameters and no contact/friction/noise, a 1 V step follows (48) exactly."""
    plant = Plant(ideal_params, seed=0)
    ts, n = 0.001, 400
    xs = []
    for _ in range(n):
        plant.step(1.0)
        xs.append(plant.x)
    # Analytic step response of x'' + 248.4 x' + 202 x = 4940 (u = 1).
    r = np.roots([1.0, 248.4, 202.0])
    p1, p2 = r
    t = ts * np.arange(1, n + 1)
    xss = 4940.0 / 202.0
    exact = xss * (1 + (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p1 - p2))
    # Semi-implicit Euler at 10 kHz: within one inner step of motion (0.1 ms at 20 mm/s = 2 um).
    np.testing.assert_allclose(xs, exact, rtol=0, atol=2.5e-3)
    np.testing.assert_allclose(xs[100:], exact[100:], rtol=5e-3)
    # (48)'s velocity gain: about 20 mm/s per volt once the fast pole (4 ms) has settled.
    v_20ms = (xs[20] - xs[19]) / ts
    assert v_20ms == pytest.approx(4940 / 248.4 * math.exp(-0.816 * 0.0205), rel=0.01)


def test_one_sample_actuator_delay_and_saturation(ideal_params: PlantParams) -> None:
    p = ideal_params.replace(actuator_delay_samples=1)
    plant = Plant(p, seed=0)
    plant.step(5.0)
    assert plant.x == 0.0 and plant.u_applied == 0.0            # u_0 not applied yet
    plant.step(25.0)
    assert plant.u_applied == 5.0 and plant.x > 0.0
    plant.step(0.0)
    assert plant.u_applied == 10.0                              # clamped to the C-867's 10 V


def test_sensor_quantisation_and_noise(plant_params: PlantParams) -> None:
    p = plant_params.replace(membrane_contact_position_mm=-0.5, membrane_contact_spread_mm=0.0,
                             stage_initial_position_mm=0.0, sensor_offset_spread_n=0.0)
    plant = Plant(p, seed=3)
    lsb_n = 2 * p.sensor_adc_range_v / 2 ** p.sensor_adc_bits / p.sensor_gain_v_per_n
    forces = np.array([plant.measure()[1] for _ in range(20000)])
    codes = forces / lsb_n
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-6)
    true_f = p.membrane_stiffness * 0.5 ** p.membrane_exponent
    assert np.mean(forces) == pytest.approx(true_f, abs=3e-5)
    assert np.std(forces) == pytest.approx(math.hypot(p.sensor_noise_rms_n, lsb_n / math.sqrt(12)), rel=0.05)
    x_m, _ = plant.measure()
    assert x_m == 0.0


def test_same_seed_same_run_and_batch_equals_single(plant_params: PlantParams) -> None:
    def drive(plant: Plant, n: int = 300) -> np.ndarray:
        out = []
        for k in range(n):
            x, f = plant.measure()
            out.append((x, f))
            plant.step(0.05 * math.sin(k / 30.0) + 0.03)
        return np.array(out)

    a = drive(Plant(plant_params, seed=7))
    b = drive(Plant(plant_params, seed=7))
    c = drive(Plant(plant_params, seed=8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    batch = drive(Plant(plant_params, seed=[7, 8], batch=2))
    np.testing.assert_allclose(batch[:, :, 0], a, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(batch[:, :, 1], c, rtol=1e-9, atol=1e-12)


def test_stiction_holds_below_breakaway(plant_params: PlantParams) -> None:
    p = plant_params.replace(friction_coulomb_v=0.02, friction_static_v=0.05, disturbance_amplitude_v=0.0,
                             stage_stiffness=0.0, actuator_delay_samples=0)
    stuck = Plant(p, seed=0)
    for _ in range(200):
        stuck.step(0.04)                  # below the 0.05 V static level
    assert stuck.x == p.stage_initial_position_mm
    moving = Plant(p, seed=0)
    for _ in range(200):
        moving.step(0.08)
    assert moving.x > p.stage_initial_position_mm + 0.01


def test_bad_parameters_are_named(plant_params: PlantParams, tmp_path) -> None:
    with pytest.raises(ParamError, match='membrane_stiffness'):
        plant_params.replace(membrane_stiffness=0.0)
    with pytest.raises(ParamError, match='10 kHz'):
        plant_params.replace(timing_substeps=5)
    with pytest.raises(ParamError, match='static_v'):
        plant_params.replace(friction_static_v=0.001, friction_coulomb_v=0.01)
    flat = plant_params.as_flat()
    del flat['membrane.stiffness']
    with pytest.raises(ParamError, match='missing plant parameters: membrane.stiffness'):
        PlantParams.from_flat(flat)
    f = tmp_path / 'sim.yaml'
    f.write_text('membrane_sim:\n  ros__parameters:\n    stage: {dampin: 3.0}\n')
    with pytest.raises(ParamError, match="sim.yaml.*unknown plant parameter 'stage.dampin'"):
        PlantParams.from_file(f)
