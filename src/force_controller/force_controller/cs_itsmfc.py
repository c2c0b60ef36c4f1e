"""Contact-stiffness-scheduled ITSM force control (CS-ITSMFC): our fifth law, not the paper's.

Why. The paper's laws act on the force error through the stage, but the force a stage
displacement makes depends on where on the membrane the tool is. For a Hunt-Crossley / Hertz
contact ``f_e = K d^n`` (penetration d, n > 1) the local contact stiffness is

    k_c(f) = df_e/dd = n K^(1/n) f^(1 - 1/n),                                   (CS.1)

which goes to zero as the force does. A law with fixed gains therefore has its full loop gain
only at high force: on the simulated membrane (n = 2) AITSMFC's 1 Hz error is 6.8 mN rms while
0.01 N <= f_d < 0.05 N against 1.3 mN above 0.15 N (docs/fifth-law.md).

The law. MBITSMFC (49) on the nominal model (48), with its force-error terms scaled by the
ratio of contact stiffnesses between a reference force and the desired force:

    u_CS = T^-1 [ (m_n x_hat'' + b_n x_hat' + k_n x_hat)
                  + g(f_d) ( f_d + sigma_1^-1 e_f' + sigma_2 sig(e_f)^rho + lambda sat(s / phi) ) ]   (CS.2)

    g(f_d) = max(1, ( f_ref / max(f_d, f_min) )^(1 - 1/n) ) = k_c(f_ref) / k_c(max(f_d, f_min)), floored at 1,   (CS.3)

with the sliding manifold (11), sig (12), sat (46) and x_hat, x_hat', x_hat'' from the robust
exact differentiator (45), exactly as in (49). ``K`` cancels in (CS.3): the law needs only the
contact exponent n, not the membrane's stiffness or contact position. At and above f_ref,
g = 1 and (CS.2) *is* (49). g is bounded, 1 <= g <= (f_ref / f_min)^(1 - 1/n).

Stability argument (a sketch, not a proof). Near contact the force moves with the stage as
f_e' = k_c(f_e) x' (CS.1), so the corrective input of (49) reaches s' multiplied by k_c(f_e):
the reaching condition s s' <= -eta |s| of the paper's Lyapunov argument for (49)
(V = s^2 / 2) holds only where lambda k_c(f_e) exceeds the bound on the lumped disturbance,
i.e. it is lost as f_e -> 0. On and near the sliding surface f_e ~ f_d, so with (CS.3)
k_c(f_e) g(f_d) ~ k_c(f_ref) for f_min <= f_d <= f_ref: the reaching margin that (49) has at
f_ref holds along the whole trajectory. Above f_ref the law is (49) unchanged. The scheduling
variable is the reference, which is noise-free and known; it varies slowly against the loop
(<= 1 Hz against a force loop of ~100 rad/s), the frozen-time condition under which a
gain-scheduled family of stable loops stays stable (Shamma & Athans, Automatica 27(3), 1991).
Bounding g keeps the loop gain inside the margin the one-sample actuator delay leaves; the
robustness maps (docs/sim-calibration.md) check that margin over the plant's parameters, which
the sketch does not.

Defaults. sigma_1, lambda, lambda_0 and phi are Table I's for (49). sigma_2 = 1500, rho = 0.35 and
f_min = 0.02 N were chosen on noise seeds 100-109 (the nominal plant and four perturbed ones) under a
safety constraint (no trip of the safety layer's cores in 200 runs of each profile, seeds 1000-1199);
they are evaluated on seeds 0-9 (the reproduction) and on the robustness maps (seeds 0-1).
docs/fifth-law.md gives the selection. A lower f_min tracks the 1 Hz sine better but approaches the
membrane faster: at f_min = 0.005 N the stage reached the 10 mm/s velocity limit in 13 of 200 S-curves.
n = 2 is the exponent of the simulated membrane's model (config/membrane_sim.yaml); on a real eardrum
it is the exponent of the lab's own contact identification (Hertz: 1.5).
"""

from __future__ import annotations

from typing import Any

from ear_force_common.params import ParamSpec, Schema

from .mb_itsmfc import MbItsmfc, mb_specs

SCHEMA = Schema('cs_itsmfc', (
    *mb_specs(sigma2=1500.0, rho=0.35),
    ParamSpec('contact_exponent', 2.0, '-', 'exponent n of the contact law f = K d^n, (CS.1); 1 turns the '
              'schedule off (a linear spring), 1.5 is Hertz', lo=1.0, hi=3.0),
    ParamSpec('schedule_force_n', 0.2, 'N', 'reference force f_ref of (CS.3): at and above it the law is (49)',
              lo=0.0, lo_open=True, hi=2.0),
    ParamSpec('schedule_min_force_n', 0.02, 'N', 'lowest force f_min of (CS.3): bounds the gain at '
              '(f_ref / f_min)^(1 - 1/n)', lo=1e-4, hi=2.0),
))


class CsItsmfc(MbItsmfc):
    """(CS.2): MBITSMFC (49) with its force-error terms scheduled on the contact stiffness (CS.3)."""

    name = 'cs_itsmfc'
    schema = SCHEMA

    def _reset(self) -> None:
        super()._reset()
        self.gain = self.ops.full(self.batch, 1.0)

    def schedule(self, f_d: Any) -> Any:
        """g(f_d) of (CS.3): the contact-stiffness ratio k_c(f_ref) / k_c(f_d), at least 1."""
        p = self.params
        ops = self.ops
        ratio = p['schedule_force_n'] / ops.maximum(f_d, p['schedule_min_force_n'])
        return ops.maximum(ratio ** (1.0 - 1.0 / p['contact_exponent']), 1.0)

    def _compute(self, t: Any, x_mm: Any, f_e: Any, f_d: Any, fd_dot: Any) -> Any:
        eta_n, corrective = self._terms(x_mm, f_e, f_d, fd_dot)           # (49)'s terms, (45)
        self.gain = self.schedule(f_d)                                      # (CS.3)
        return (eta_n + self.gain * corrective) / self.params['T']          # (CS.2)

    def state(self) -> dict[str, Any]:
        return {**super().state(), 'gain': self.gain}
