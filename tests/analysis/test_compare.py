"""Group comparisons (drumdem.compare): a setting that moves the surface no more than another
realisation does gives cross/within ≈ 1; a systematic shift gives a large ratio."""
import numpy as np
import pytest

from drumdem.compare import REPRODUCES_RATIO, RunSummary, group_difference

X = np.linspace(-0.975, 0.975, 40)


def member(rng, shift=0.0, noise=0.005):
    y = 0.5 * X + shift + rng.normal(0, noise, X.size)
    return RunSummary("r", X, y, {"S": float(rng.normal(0.2, 0.01)), "mean_slope": 0.5})


def test_same_distribution_reproduces():
    rng = np.random.default_rng(3)
    ratios = [group_difference([member(rng) for _ in range(2)], [member(rng) for _ in range(2)])["ratio"]
              for _ in range(50)]
    # pairs from one distribution: the ratio scatters around 1 and mostly stays below the bar
    assert np.median(ratios) == pytest.approx(1.0, abs=0.15)
    assert np.mean(np.array(ratios) <= REPRODUCES_RATIO) > 0.9


def test_systematic_shift_is_found():
    rng = np.random.default_rng(4)
    res = group_difference([member(rng) for _ in range(2)], [member(rng, shift=0.02) for _ in range(2)])
    assert res["ratio"] > 2.5 and not res["reproduces"]
    assert res["cross_rms"] == pytest.approx(np.hypot(0.02, 0.005 * np.sqrt(2)), rel=0.2)
    assert res["scalars"]["mean_slope"]["difference"] == 0.0
