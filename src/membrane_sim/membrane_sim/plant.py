"""Simulated PILine stage + deformable membrane + FS1500NS force sensor, paper eq. (2).

Stage (eq. (2), x in mm, u in V, mass normalised as in eq. (48)):

    m x'' + b x' + k x + f_n(x') + f_ud(t) + c_e f_e = T u(t - t_s)

* ``f_n``: Karnopp stick-slip friction with a Stribeck curve: while
  |x'| < v_stick the stage sticks unless the other forces exceed the static
  level; sliding, it is (F_c + (F_s - F_c) exp(-(x'/v_s)^2)) sign(x').
* ``f_ud``: a bounded, slowly varying disturbance (two sines, phases drawn per seed).
* ``u``: clamped to +-10 V and applied one sample late (the actuator delay of a
  sampled loop whose output is written at the next sample).
* ``c_e f_e``: the contact force pushing back on the stage. In eq. (2) it enters
  with coefficient 1 in the normalised units; ``c_e`` [mm/s^2 per N] makes the
  coupling explicit: an ultrasonic motor's friction drive barely back-drives.
* Integrated with semi-implicit Euler at ``substeps`` inner steps per sample
  (>= 10 kHz), the command held over the sample (zero-order hold).

Membrane (Hunt-Crossley): ``f_e = K d^n + L d^n d'`` for penetration
``d = x - x_c > 0``, never pulling (f_e >= 0), zero off contact. The contact
position x_c is unknown to the laws and drawn per seed around its nominal.

Sensors: force = f_e + offset + white noise, through amplifier gain and a
16-bit ADC (quantised, clipped to its range); position through the encoder's
resolution.

Everything here is in the paper's units (mm); :meth:`Plant.measure` returns SI
(m, N) through :mod:`ear_force_common.units`. Parameters have no defaults in
code: ``config/membrane_sim.yaml`` holds them with their physical justification.
Pass ``batch=N`` (and N seeds) to simulate N plants at once on numpy arrays.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common.ops import ops_for
from ear_force_common.params import ParamError, find_config, load_ros_params
from ear_force_common.units import m_from_mm

NODE_NAME = 'membrane_sim'
CONFIG_FILE = 'membrane_sim.yaml'
PLANT_GROUPS = ('stage', 'friction', 'disturbance', 'actuator', 'membrane', 'sensor', 'encoder', 'timing')
"""Top-level parameter groups that belong to the plant (the rest of the file is the node's)."""


@dataclass(frozen=True)
class PlantParams:
    """True plant parameters (paper units). Names match ``config/membrane_sim.yaml`` (dotted groups)."""

    # stage, eq. (2)
    stage_mass: float
    stage_damping: float
    stage_stiffness: float
    stage_gain: float
    stage_force_coupling: float
    stage_initial_position_mm: float
    # friction f_n, in volts of equivalent drive
    friction_coulomb_v: float
    friction_static_v: float
    friction_stribeck_velocity_mm_s: float
    friction_stick_velocity_mm_s: float
    # disturbance f_ud, in volts of equivalent drive
    disturbance_amplitude_v: float
    disturbance_frequency1_hz: float
    disturbance_frequency2_hz: float
    # actuator
    actuator_voltage_limit_v: float
    actuator_delay_samples: int
    # membrane, Hunt-Crossley
    membrane_contact_position_mm: float
    membrane_contact_spread_mm: float
    membrane_stiffness: float
    membrane_exponent: float
    membrane_damping: float
    # force sensor + amplifier + ADC
    sensor_noise_rms_n: float
    sensor_offset_spread_n: float
    sensor_gain_v_per_n: float
    sensor_adc_bits: int
    sensor_adc_range_v: float
    # encoder
    encoder_resolution_mm: float
    # timing
    timing_sample_time_s: float
    timing_substeps: int

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any]) -> PlantParams:
        """Build from flat ROS parameters (``stage.damping`` -> ``stage_damping``).

        Raises:
            ParamError: a parameter is missing, unknown, not a number, or out of range.
        """
        known = {f.name: f for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in flat.items():
            attr = key.replace('.', '_')
            if attr not in known:
                raise ParamError(f'{NODE_NAME}: unknown plant parameter {key!r}')
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamError(f'{NODE_NAME}: {key} = {value!r} must be a number')
            values[attr] = int(value) if known[attr].type in ('int', int) else float(value)
        missing = [n.replace('_', '.', 1) for n in known if n not in values]
        if missing:
            raise ParamError(f'{NODE_NAME}: missing plant parameters: {", ".join(missing)}')
        params = cls(**values)
        params.validate()
        return params

    @classmethod
    def from_file(cls, path: str | Path | None = None,
                  overrides: Mapping[str, Any] | None = None) -> PlantParams:
        """Read a ROS 2 parameter file (default ``config/membrane_sim.yaml``), then apply overrides.

        Only the plant's groups (:data:`PLANT_GROUPS`) are read; the node's own
        parameters in the same file are left to the node.
        """
        path = find_config(CONFIG_FILE) if path is None else Path(path)
        flat = {k: v for k, v in load_ros_params(path, NODE_NAME).items()
                if k.split('.', 1)[0] in PLANT_GROUPS}
        flat.update(overrides or {})
        try:
            return cls.from_flat(flat)
        except ParamError as exc:
            raise ParamError(f'{path}: {exc}') from None

    def replace(self, **changes: Any) -> PlantParams:
        """A copy with some fields changed (attribute names), validated."""
        from dataclasses import replace as _replace

        new = _replace(self, **changes)
        new.validate()
        return new

    def validate(self) -> None:
        """Raise ParamError naming the first physically impossible value."""
        positive = ('stage_mass', 'stage_gain', 'timing_sample_time_s', 'sensor_gain_v_per_n',
                    'sensor_adc_range_v', 'actuator_voltage_limit_v', 'friction_stribeck_velocity_mm_s',
                    'friction_stick_velocity_mm_s', 'membrane_stiffness', 'membrane_exponent')
        for name in positive:
            if not getattr(self, name) > 0:
                raise ParamError(f'{NODE_NAME}: {name} = {getattr(self, name)} must be > 0')
        nonneg = ('stage_damping', 'stage_stiffness', 'stage_force_coupling', 'friction_coulomb_v',
                  'disturbance_amplitude_v', 'membrane_contact_spread_mm', 'membrane_damping',
                  'sensor_noise_rms_n', 'sensor_offset_spread_n', 'encoder_resolution_mm',
                  'actuator_delay_samples')
        for name in nonneg:
            if getattr(self, name) < 0:
                raise ParamError(f'{NODE_NAME}: {name} = {getattr(self, name)} must be >= 0')
        if self.friction_static_v < self.friction_coulomb_v:
            raise ParamError(f'{NODE_NAME}: friction.static_v = {self.friction_static_v} must be >= '
                             f'friction.coulomb_v = {self.friction_coulomb_v}')
        if self.timing_substeps / self.timing_sample_time_s < 10_000 - 1e-6:
            raise ParamError(f'{NODE_NAME}: timing.substeps = {self.timing_substeps} gives an inner rate '
                             f'below 10 kHz at timing.sample_time_s = {self.timing_sample_time_s}')
        if not 8 <= self.sensor_adc_bits <= 24:
            raise ParamError(f'{NODE_NAME}: sensor.adc_bits = {self.sensor_adc_bits} must be in [8, 24]')

    def as_flat(self) -> dict[str, Any]:
        """Dotted ROS-style names -> values (for run metadata)."""
        return {f.name.replace('_', '.', 1): getattr(self, f.name) for f in fields(self)}


class Plant:
    """The simulated device: ``measure()`` at sample k, then ``step(u_k)`` to sample k + 1.

    Args:
        params: true plant parameters.
        seed: noise seed (int), or one seed per run in batch mode. Each run's noise,
            sensor offset, contact position and disturbance phases come from its
            own ``numpy.random.default_rng(seed)``, so run i of a batch equals a
            single run with ``seeds[i]``.
        batch: None for a single run on floats, or N.
    """

    _CHUNK = 1000

    def __init__(self, params: PlantParams, seed: int | Sequence[int] = 0, batch: int | None = None) -> None:
        self.p = params
        self.batch = batch
        self.ops = ops_for(batch)
        seeds = [int(seed)] if batch is None else [int(s) for s in np.atleast_1d(seed)]
        if batch is not None and len(seeds) != batch:
            raise ValueError(f'batch = {batch} needs {batch} seeds, got {len(seeds)}')
        self._seeds = seeds
        self.reset()

    def _per_run(self, values: list[float]) -> Any:
        return float(values[0]) if self.batch is None else np.array(values, dtype=float)

    def reset(self) -> None:
        """Back to rest at the initial position; the same seeds give the same run again."""
        p = self.p
        self._rngs = [np.random.default_rng(s) for s in self._seeds]
        # Per-run unknowns, drawn once (in this order) from each run's generator.
        draws = [rng.standard_normal(4) for rng in self._rngs]
        self.contact_mm = self._per_run(
            [p.membrane_contact_position_mm + p.membrane_contact_spread_mm * d[0] for d in draws])
        self.offset_n = self._per_run([p.sensor_offset_spread_n * d[1] for d in draws])
        self._phase1 = self._per_run([math.pi * d[2] for d in draws])
        self._phase2 = self._per_run([math.pi * d[3] for d in draws])
        full = self.ops.full
        self.k = 0
        self.x = full(self.batch, p.stage_initial_position_mm)
        self.v = full(self.batch, 0.0)
        self._pending = [full(self.batch, 0.0) for _ in range(p.actuator_delay_samples)]
        self.u_applied = full(self.batch, 0.0)
        self._noise: Any = None
        self._noise_i = self._CHUNK
        self.f_true = self.contact_force(self.x, self.v)

    # -- physics -------------------------------------------------------------------------------
    def contact_force(self, x: Any, v: Any) -> Any:
        """Hunt-Crossley membrane force [N]: K d^n + L d^n d' for d = x - x_c > 0, never negative."""
        p, ops = self.p, self.ops
        d = ops.maximum(x - self.contact_mm, 0.0)
        dn = d ** p.membrane_exponent
        return ops.maximum(dn * (p.membrane_stiffness + p.membrane_damping * v), 0.0)

    def disturbance(self, t: Any) -> Any:
        """f_ud(t) [mm/s^2]: bounded by disturbance.amplitude_v * T, slowly varying."""
        p, ops = self.p, self.ops
        w1 = 2.0 * math.pi * p.disturbance_frequency1_hz
        w2 = 2.0 * math.pi * p.disturbance_frequency2_hz
        shape = 0.6 * ops.sin(w1 * t + self._phase1) + 0.4 * ops.sin(w2 * t + self._phase2)
        return p.disturbance_amplitude_v * p.stage_gain * shape

    def step(self, u_cmd: Any) -> None:
        """Queue the command computed at this sample and integrate one sample (eq. (2))."""
        p, ops = self.p, self.ops
        lim = p.actuator_voltage_limit_v
        u_cmd = ops.clip(u_cmd, -lim, lim)
        if self._pending:
            self._pending.append(u_cmd)
            u = self._pending.pop(0)
        else:
            u = u_cmd
        self.u_applied = u
        t = self.k * p.timing_sample_time_s
        h = p.timing_sample_time_s / p.timing_substeps
        m, b, k, ce = p.stage_mass, p.stage_damping, p.stage_stiffness, p.stage_force_coupling
        drive = p.stage_gain * u - self.disturbance(t)
        f_c = p.friction_coulomb_v * p.stage_gain
        df_s = p.friction_static_v * p.stage_gain - f_c
        f_s = f_c + df_s
        inv_vs, vstick = 1.0 / p.friction_stribeck_velocity_mm_s, p.friction_stick_velocity_mm_s
        xc, kk, ll, n_exp = self.contact_mm, p.membrane_stiffness, p.membrane_damping, p.membrane_exponent
        maximum, where, copysign, exp = ops.maximum, ops.where, ops.copysign, ops.exp
        h_m = h / m
        x, v = self.x, self.v
        for _ in range(p.timing_substeps):
            # Hunt-Crossley contact force (as contact_force(), inlined: this loop runs at 10 kHz).
            f_e = maximum(maximum(x - xc, 0.0) ** n_exp * (kk + ll * v), 0.0)
            applied = drive - k * x - ce * f_e
            # Karnopp stick-slip: inside the stick band the stage stays at rest unless the
            # other forces exceed the static level; sliding friction follows the Stribeck curve.
            slow = abs(v) < vstick
            stuck = slow & (abs(applied) <= f_s)
            direction = copysign(1.0, where(slow, applied, v))
            level = f_c + df_s * exp(-(v * inv_vs) ** 2)
            v = where(stuck, 0.0, v + h_m * (applied - b * v - level * direction))
            x = x + h * v
        self.x, self.v = x, v
        self.k += 1
        self.f_true = self.contact_force(x, v)

    # -- sensors -------------------------------------------------------------------------------
    def _next_noise(self) -> Any:
        if self._noise_i >= self._CHUNK:
            chunks = [rng.standard_normal(self._CHUNK) for rng in self._rngs]
            self._noise = chunks[0].tolist() if self.batch is None else np.stack(chunks, axis=1)
            self._noise_i = 0
        n = self._noise[self._noise_i]
        self._noise_i += 1
        return n

    def measure(self) -> tuple[Any, Any]:
        """Sample the sensors at the current sample: (encoder position [m], measured force [N])."""
        p, ops = self.p, self.ops
        res = p.encoder_resolution_mm
        x_q = ops.floor(self.x / res + 0.5) * res if res > 0 else self.x
        f = self.f_true + self.offset_n + p.sensor_noise_rms_n * self._next_noise()
        volts = ops.clip(f * p.sensor_gain_v_per_n, -p.sensor_adc_range_v, p.sensor_adc_range_v)
        lsb = 2.0 * p.sensor_adc_range_v / (2 ** p.sensor_adc_bits)
        f_q = ops.floor(volts / lsb + 0.5) * lsb / p.sensor_gain_v_per_n
        return m_from_mm(x_q), f_q

    def truth(self) -> dict[str, Any]:
        """Noise-free state for analysis: position [mm], velocity [mm/s], contact force [N], applied u [V]."""
        return {'x_mm': self.x, 'v_mm_s': self.v, 'f_true_n': self.f_true, 'u_applied_v': self.u_applied}
