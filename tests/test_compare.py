"""force_analysis.compare's pairing by seed (issue 10: the run as the unit), on rows as analyse_run gives them."""

from __future__ import annotations

import numpy as np
import pytest

from force_analysis.compare import _paired


def _runs(seeds: list[int], e_rms: list[float], e_max: list[float]) -> list[tuple[dict, np.ndarray]]:
    return [({'seed': s, 'e_rms': r, 'e_max': m}, np.zeros(1)) for s, r, m in zip(seeds, e_rms, e_max, strict=True)]


def test_b_better_in_every_seed_is_a_significant_negative_difference() -> None:
    rng = np.random.default_rng(3)
    base = 1e-3 + 1e-4 * rng.standard_normal(8)
    a = _runs(list(range(8)), list(base), list(4 * base))
    b = _runs(list(range(8)), list(base - 2e-4 + 1e-5 * rng.standard_normal(8)), list(4 * base - 1e-3))
    out = _paired(a, b)
    assert out['paired_seeds'] == list(range(8))
    assert out['e_rms_paired_diff'] == pytest.approx(-2e-4, abs=2e-5)
    assert out['e_rms_paired_ci95'][1] < 0 and out['e_rms_p_paired_t'] < 1e-6
    assert out['e_max_paired_diff'] == pytest.approx(-1e-3)
    assert out['e_rms_p_wilcoxon'] == pytest.approx(2 / 2 ** 8)           # all 8 pairs one way: the exact minimum


def test_only_seeds_both_sides_ran_once_are_paired() -> None:
    a = _runs([0, 1, 2, 2, 3], [1.0, 1.1, 1.2, 1.3, 1.4], [2.0] * 5)     # seed 2 twice on A: left out
    b = _runs([0, 1, 2, 4], [0.9, 1.05, 1.1, 1.2], [1.9, 1.7, 1.9, 1.9])  # seed 3 only on A, 4 only on B
    assert _paired(a, b)['paired_seeds'] == [0, 1]
    assert _paired(a[:1], b) == {}                                        # one pair is no test
    no_seed = [({'seed': None, 'e_rms': 1.0, 'e_max': 2.0}, np.zeros(1))] * 3
    assert _paired(no_seed, no_seed) == {}                                # bags without a seed: Welch only
