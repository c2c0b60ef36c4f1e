"""Second-order robust exact differentiator (RED), paper eq. (45), Levant's form.

Given samples of the stage position x it returns estimates of x, x' and x''
(``z0``, ``z1``, ``z2``), converging in finite time when |x'''| <= lambda_0:

    z0' = v0 = -lambda_1 |z0 - x|^(2/3)  sign(z0 - x)  + z1
    z1' = v1 = -lambda_2 |z1 - v0|^(1/2) sign(z1 - v0) + z2
    z2'      = -lambda_3 sign(z2 - v1)

with lambda_1 = 3 lambda_0^(1/3), lambda_2 = 1.5 lambda_0^(1/2), lambda_3 = 1.1 lambda_0.

Correction of eq. (45) as printed: the paper prints the second line with
``|z1 - z0|^(1/2) sign(z1 - z0)``, which compares a velocity with a position.
Levant's differentiator (and the paper's own refs [29], [30]) uses ``z1 - v0``,
as implemented here; the printed form was seen to give 53 mN rms force error
at 1 Hz. See docs/paper-corrections.md.

Discretisation: explicit Euler, ``substeps`` steps per sample with the sample
held (default 1, i.e. at the 1 ms control period, as a dSPACE block would run).
Units are the caller's (the laws feed mm); lambda_0 is then in mm/s^3.
"""

from __future__ import annotations

from typing import Any

from ear_force_common.ops import Ops


class RobustExactDifferentiator:
    """Eq. (45): position samples in, (x_hat, x_hat', x_hat'') out.

    Args:
        ops: scalar or batch operations (see :mod:`ear_force_common.ops`).
        batch: None for floats, N for arrays of shape (N,).
        ts: sample time [s].
        lambda0: Lipschitz bound lambda_0 of x'' (Table I: 500).
        substeps: Euler steps per sample.
    """

    def __init__(self, ops: Ops, batch: int | None, ts: float, lambda0: Any, substeps: int = 1) -> None:
        if substeps < 1:
            raise ValueError(f'substeps = {substeps} must be at least 1')
        self.ops, self.batch = ops, batch
        self.h = ts / substeps
        self.substeps = substeps
        self.l1 = 3.0 * lambda0 ** (1.0 / 3.0)
        self.l2 = 1.5 * lambda0 ** 0.5
        self.l3 = 1.1 * lambda0
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next sample initialises z0 to it, z1 = z2 = 0."""
        self.started = False
        self.z0 = self.ops.full(self.batch, 0.0)
        self.z1 = self.ops.full(self.batch, 0.0)
        self.z2 = self.ops.full(self.batch, 0.0)

    def update(self, x: Any) -> tuple[Any, Any, Any]:
        """Take one sample of x; return (z0, z1, z2) = (x_hat, x_hat', x_hat'')."""
        if not self.started:
            self.z0 = x + self.ops.full(self.batch, 0.0)
            self.started = True
            return self.z0, self.z1, self.z2
        sig = self.ops.sig
        sign = self.ops.sign
        z0, z1, z2, h = self.z0, self.z1, self.z2, self.h
        for _ in range(self.substeps):
            v0 = -self.l1 * sig(z0 - x, 2.0 / 3.0) + z1          # (45), line 1
            v1 = -self.l2 * sig(z1 - v0, 0.5) + z2               # (45), line 2, corrected: z1 - v0
            z2 = z2 - h * self.l3 * sign(z2 - v1)                # (45), line 3
            z0 = z0 + h * v0
            z1 = z1 + h * v1
        self.z0, self.z1, self.z2 = z0, z1, z2
        return z0, z1, z2
