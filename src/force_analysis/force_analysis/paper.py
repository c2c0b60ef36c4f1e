"""The paper's reported numbers, for side-by-side comparison (units: N).

Sources: Section V.A (S-curve, steady state after 1.6 s), Section V.B and
Table II (sines at 0.2, 0.5, 1 Hz). The printed Table II has one value column
too few: the PI, MBITSMFC and MFITSMFC columns are printed and the AITSMFC
column is missing; AITSMFC's e_rms and e_max are taken from the text of V.B
(0.0023/0.0087 at 0.2 Hz, 0.0026/0.0126 at 0.5 Hz, 0.0046/0.0177 at 1 Hz); its
e_std is not reported anywhere (None). The text and the printed table agree on
every value they share. For the S-curve the paper gives PI's e_rms and e_max,
only e_max for MBITSMFC and MFITSMFC, and AITSMFC's e_rms and e_max.
"""

from __future__ import annotations

PAPER: dict[str, dict[str, dict[str, float | None]]] = {
    'scurve': {
        'pi': {'e_rms': 0.0055, 'e_max': 0.0073, 'e_std': None},
        'mb_itsmfc': {'e_rms': None, 'e_max': 0.0112, 'e_std': None},
        'mf_itsmfc': {'e_rms': None, 'e_max': 0.0058, 'e_std': None},
        'aitsmfc': {'e_rms': 0.0010, 'e_max': 0.0030, 'e_std': None},
    },
    'sine_0.2hz': {
        'pi': {'e_rms': 0.0060, 'e_max': 0.0206, 'e_std': 0.0031},
        'mb_itsmfc': {'e_rms': 0.0083, 'e_max': 0.0426, 'e_std': 0.0082},
        'mf_itsmfc': {'e_rms': 0.0034, 'e_max': 0.0168, 'e_std': 0.0034},
        'aitsmfc': {'e_rms': 0.0023, 'e_max': 0.0087, 'e_std': None},
    },
    'sine_0.5hz': {
        'pi': {'e_rms': 0.0079, 'e_max': 0.0233, 'e_std': 0.0064},
        'mb_itsmfc': {'e_rms': 0.0039, 'e_max': 0.0191, 'e_std': 0.0039},
        'mf_itsmfc': {'e_rms': 0.0233, 'e_max': 0.0874, 'e_std': 0.0227},
        'aitsmfc': {'e_rms': 0.0026, 'e_max': 0.0126, 'e_std': None},
    },
    'sine_1hz': {
        'pi': {'e_rms': 0.0113, 'e_max': 0.0278, 'e_std': 0.0099},
        'mb_itsmfc': {'e_rms': 0.0116, 'e_max': 0.0619, 'e_std': 0.0113},
        'mf_itsmfc': {'e_rms': 0.0278, 'e_max': 0.0682, 'e_std': 0.0277},
        'aitsmfc': {'e_rms': 0.0046, 'e_max': 0.0177, 'e_std': None},
    },
}
"""case -> law -> statistic -> value [N] (None: not reported)."""

CLAIM_RMS_FRACTION = 0.025
CLAIM_MAX_FRACTION = 0.09
"""The paper's headline: AITSMFC e_rms <= 2.5 % and e_max <= 9 % of the 0.2 N amplitude."""
