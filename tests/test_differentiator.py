"""The robust exact differentiator, eq. (45) in Levant's (corrected) form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ear_force_common.ops import BATCH, SCALAR
from force_controller.differentiator import RobustExactDifferentiator


def _run(red: RobustExactDifferentiator, xs: list[float]) -> np.ndarray:
    return np.array([red.update(x) for x in xs])


def test_red_converges_on_a_sine() -> None:
    """x = 0.3 sin(2 pi t) mm (|x'''| = 75 mm/s^3 < lambda_0 = 500): estimates converge within 0.5 s."""
    ts, w, amp = 0.001, 2 * math.pi, 0.3
    t = np.arange(0, 3.0, ts)
    z = _run(RobustExactDifferentiator(SCALAR, None, ts, 500.0), (amp * np.sin(w * t)).tolist())
    late = t > 1.0
    assert np.max(np.abs(z[late, 0] - amp * np.sin(w * t[late]))) < 3e-3          # mm, ~1 sample of motion
    assert np.max(np.abs(z[late, 1] - amp * w * np.cos(w * t[late]))) < 0.03        # mm/s, of 1.9
    assert np.max(np.abs(z[late, 2] + amp * w * w * np.sin(w * t[late]))) < 1.5     # mm/s^2, of 11.8


def test_red_exact_on_a_parabola() -> None:
    """On x = 2 t^2 (x'' = 4 constant) the estimates settle to the exact derivatives."""
    ts = 0.001
    t = np.arange(0, 2.0, ts)
    z = _run(RobustExactDifferentiator(SCALAR, None, ts, 500.0), (2 * t * t).tolist())
    assert z[-1, 1] == pytest.approx(4 * t[-1], abs=0.01)
    # z2 chatters by lambda_3 t_s = 0.55 mm/s^2 per sample around the true value: average it.
    assert np.mean(z[-200:, 2]) == pytest.approx(4.0, abs=0.2)   # Euler at 1 kHz: ~3 % bias
    assert np.max(np.abs(z[-200:, 2] - 4.0)) < 1.2


def test_printed_eq45_is_worse_than_levant_form() -> None:
    """Eq. (45) as printed (|z1 - z0|) does not estimate the velocity; the corrected form does."""
    ts, w, amp = 0.001, 2 * math.pi, 0.3
    t = np.arange(0, 3.0, ts)
    x = amp * np.sin(w * t)
    red = RobustExactDifferentiator(SCALAR, None, ts, 500.0)
    z0 = z1 = z2 = 0.0
    printed = []
    for xi in x:
        v0 = -red.l1 * SCALAR.sig(z0 - xi, 2 / 3) + z1
        v1 = -red.l2 * SCALAR.sig(z1 - z0, 0.5) + z2          # as printed
        z2 += -ts * red.l3 * SCALAR.sign(z2 - v1)
        z0 += ts * v0
        z1 += ts * v1
        printed.append(z1)
    good = _run(red, x.tolist())[:, 1]
    late = t > 1.0
    true_v = amp * w * np.cos(w * t[late])
    err_printed = np.sqrt(np.mean((np.array(printed)[late] - true_v) ** 2))
    err_good = np.sqrt(np.mean((good[late] - true_v) ** 2))
    assert err_good < 0.02 and 10 * err_good < err_printed


def test_red_batch_equals_scalar() -> None:
    ts = 0.001
    t = np.arange(0, 0.5, ts)
    signals = np.stack([0.2 * np.sin(3 * t), 0.1 * t * t, np.zeros_like(t)], axis=1)
    batch = RobustExactDifferentiator(BATCH, 3, ts, 500.0)
    zb = np.array([batch.update(row) for row in signals])
    for i in range(3):
        zs = _run(RobustExactDifferentiator(SCALAR, None, ts, 500.0), signals[:, i].tolist())
        np.testing.assert_allclose(zb[:, :, i], zs, rtol=1e-12, atol=1e-12)


def test_red_rejects_zero_substeps() -> None:
    with pytest.raises(ValueError, match='substeps'):
        RobustExactDifferentiator(SCALAR, None, 0.001, 500.0, substeps=0)
