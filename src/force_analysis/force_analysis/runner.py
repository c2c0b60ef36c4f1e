"""The offline closed loop: a law, the plant and a profile stepped at 1 kHz, no ROS.

One loop serves a single run (Python floats) and a batch of N runs (numpy
arrays of shape (N,)): the cores are the same either way. For a given seed the
run is deterministic; run i of a batch equals the single run with seed i to
floating-point round-off (numpy and ``math`` may differ in the last bit).

Per sample k (t = k t_s):
  1. the plant's sensors are read: encoder position, measured force;
  2. the law computes u_k from them and f_d(t), f_d'(t);
  3. the plant integrates to t + t_s with the command of the previous sample
     (one-sample actuator delay; u_k acts from t + t_s on).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from force_controller.core import ForceLaw, Measurement
from force_controller.laws import make_law
from membrane_sim.plant import Plant, PlantParams

WORKERS = multiprocessing.get_context('spawn')
"""How sweeps start their worker processes: fresh interpreters. A fork of a process that has run rclpy
(an in-process node test earlier in the same pytest session) died at exit once: BrokenProcessPool."""


class ProfileLike(Protocol):
    """What the runner needs of a profile (see trajectory_server.profiles)."""

    @property
    def duration_s(self) -> float: ...

    def evaluate(self, t: float) -> tuple[float, float]: ...


STATE_KEYS = ('e_f', 's', 'lambda_hat', 'm_hat', 'b_hat', 'k_hat')
"""Law-internal signals recorded when a law has them (Fig. 5)."""


@dataclass
class RunResult:
    """Time series of one run (arrays of shape (n,)) or of a batch (shape (n, N)).

    Attributes:
        t_s: sample times [s].
        desired_force_n, measured_force_n, true_force_n: f_d, sensed f_e, noise-free f_e [N].
        position_m: encoder position [m]. command_v: the law's output u_k [V].
        state: law-internal signals (``e_f``, ``s``, ``lambda_hat``, ...), where the law has them.
        meta: what produced the run (law, parameters, profile, plant, seed).
    """

    t_s: np.ndarray
    desired_force_n: np.ndarray
    measured_force_n: np.ndarray
    true_force_n: np.ndarray
    position_m: np.ndarray
    command_v: np.ndarray
    state: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def error_n(self) -> np.ndarray:
        """Force tracking error e_f = f_d - f_e (9), from the measured force as the paper does."""
        return self.desired_force_n - self.measured_force_n

    def run(self, i: int) -> RunResult:
        """Run ``i`` of a batch as a single-run result."""
        pick = (lambda a: a[:, i]) if self.command_v.ndim == 2 else (lambda a: a)
        meta = dict(self.meta)
        if 'seeds' in meta:
            meta['seed'] = meta['seeds'][i]
        return RunResult(self.t_s, pick(self.desired_force_n), pick(self.measured_force_n),
                         pick(self.true_force_n), pick(self.position_m), pick(self.command_v),
                         {k: pick(v) for k, v in self.state.items()}, meta)


def simulate(law: ForceLaw, plant: Plant, profile: ProfileLike,
             progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run ``law`` against ``plant`` on ``profile`` from t = 0 to its duration.

    Args:
        law, plant: both single (batch None) or both with the same batch size.
        progress: called as ``progress(k, n)`` every 1000 samples.
    """
    if law.batch != plant.batch:
        raise ValueError(f'law batch {law.batch} != plant batch {plant.batch}')
    ts = plant.p.timing_sample_time_s
    if abs(law.ts - ts) > 1e-12:
        raise ValueError(f'law sample time {law.ts} s != plant sample time {ts} s')
    n = int(round(profile.duration_s / ts)) + 1
    t = np.arange(n) * ts
    t_l = t.tolist()
    # Profile.evaluate (math), not sample (numpy), so the values are bit for bit the ones the
    # trajectory_server node publishes at the same sample times (k * t_s).
    pairs = [profile.evaluate(tk) for tk in t_l]
    fd_l = [p[0] for p in pairs]
    fdd_l = [p[1] for p in pairs]
    fd = np.array(fd_l)
    shape = (n,) if plant.batch is None else (n, plant.batch)
    out = {k: np.zeros(shape) for k in ('f_meas', 'f_true', 'x', 'u')}
    st0 = law.state()
    keys = [k for k in STATE_KEYS if k in st0]
    states = {k: np.zeros(shape) for k in keys}
    f_meas, f_true, x_out, u_out = out['f_meas'], out['f_true'], out['x'], out['u']
    meas = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    law_step, plant_step, plant_measure, law_state = law.step, plant.step, plant.measure, law.state
    for k in range(n):
        x_m, f_m = plant_measure()
        meas.time_s, meas.position_m, meas.force_n = t_l[k], x_m, f_m
        meas.desired_force_n, meas.desired_force_rate_n_per_s = fd_l[k], fdd_l[k]
        f_true[k] = plant.f_true
        u = law_step(meas)
        f_meas[k] = f_m
        x_out[k] = x_m
        u_out[k] = u
        if keys:
            st = law_state()
            for key in keys:
                states[key][k] = st[key]
        plant_step(u)
        if progress is not None and k % 1000 == 0:
            progress(k, n)
    fd_out = fd if plant.batch is None else np.repeat(fd[:, None], plant.batch, axis=1)
    return RunResult(t, fd_out, f_meas, f_true, x_out, u_out, states)


def run_one(law_name: str, profile: ProfileLike, plant_params: PlantParams, seed: int = 0,
            law_params: Mapping[str, Any] | None = None) -> RunResult:
    """Build a law and a plant and run them once; meta records everything that made the run."""
    law = make_law(law_name, law_params)
    plant = Plant(plant_params, seed=seed)
    res = simulate(law, plant, profile)
    res.meta = _meta(law, profile, plant_params, seed=seed)
    return res


def run_batch(law_name: str, profile: ProfileLike, plant_params: PlantParams, seeds: Sequence[int],
              law_params: Mapping[str, Any] | None = None,
              progress: Callable[[int, int], None] | None = None) -> RunResult:
    """N runs of one law at once (vectorised): one per seed; law parameters may be arrays of N."""
    law = make_law(law_name, law_params, batch=len(seeds))
    plant = Plant(plant_params, seed=list(seeds), batch=len(seeds))
    res = simulate(law, plant, profile, progress=progress)
    res.meta = _meta(law, profile, plant_params, seeds=list(seeds))
    return res


def _meta(law: ForceLaw, profile: ProfileLike, plant_params: PlantParams, **seed: Any) -> dict[str, Any]:
    describe = getattr(profile, 'describe', None)
    return {
        'law': law.name,
        'law_params': {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in law.params.items()},
        'profile': describe() if describe else repr(profile),
        'plant': plant_params.as_flat(),
        **seed,
    }
