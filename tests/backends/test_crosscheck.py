"""Cross-check: one small drum, spring–slider law, the same config, protocol and
measurement code in both backends (native engine, stock YADE 2023.02a): the slice profiles
agree within their statistical error.

Test statistic (drumdem.backends.yade_crosscheck): the window is cut into B consecutive
blocks; per bin, Welch's t = (ȳ_native − ȳ_yade)/sqrt(s_native² + s_yade²) with s the
standard error of the B block means, over the bins with |x/R| ≤ 0.8 that hold grains in
every block. Pass when
  - mean t² is below the 99.9 % quantile of its null distribution (both engines sampling the
    same state; computed here by Monte Carlo for the same B and number of bins),
  - |t| < 3 in at least 80 % of the bins,
  - the mean surface slopes (straight-line fits of each block's profile) agree within
    3 combined standard errors.
The quick case runs in the default suite (about a minute of YADE on one core); the reference
R = 10 d, L = 4 d case over two rotations is marked slow.
"""
import os

import numpy as np
import pytest

from drumdem.backends import yade as Y
from drumdem.backends.yade_crosscheck import compare_blocks, crosscheck

pytestmark = pytest.mark.skipif(not os.path.isdir(Y.YADE_PY), reason="stock YADE not installed")


def null_quantile(blocks, bins, q=0.999, trials=20000, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(trials, blocks, bins))
    b = rng.normal(size=(trials, blocks, bins))
    t = (a.mean(1) - b.mean(1)) / np.sqrt(a.var(1, ddof=1) / blocks + b.var(1, ddof=1) / blocks)
    return float(np.quantile((t**2).mean(1), q))


def check_agreement(res, other):
    """The native engine's and `other`'s block-mean profiles agree bin by bin (mean t²
    below the null's 99.9 % quantile, |t| < 3 in 80 % of the bins) and in mean slope (within
    3 σ of the difference); no grain left either drum."""
    c = res["compare"]
    assert c["bins"] >= 10
    limit = null_quantile(c["blocks"], c["bins"])
    msg = (f"mean t² {c['mean_t2']:.2f} (null 99.9 %: {limit:.2f}), |t|<3 in "
           f"{c['fraction_abs_t_below_3']:.0%}, t = {np.round(c['t'], 2).tolist()}")
    assert c["mean_t2"] < limit, msg
    assert c["fraction_abs_t_below_3"] >= 0.8, msg
    ds = abs(c["slope_native"] - c[f"slope_{other}"])
    assert ds < 3 * np.hypot(c["slope_native_se"], c[f"slope_{other}_se"]), (c["slope_native"], c[f"slope_{other}"])
    for backend in ("native", other):
        assert res[backend]["diagnostics"]["outside"] == 0


def check(res):
    check_agreement(res, "yade")
    for backend in ("native", "yade"):
        assert res[backend]["settle_time"] < 2.0
    assert res["yade"]["info"]["backend"] == "yade" and not res["yade"]["info"]["law_substituted"]
    assert res["native"]["n"] == res["yade"]["n"]
    return res["compare"]


def test_compare_blocks_on_synthetic_profiles():
    """The statistic itself: the same distribution passes, a shift of 3 standard errors does
    not."""
    rng = np.random.default_rng(1)
    x = np.linspace(-0.9, 0.9, 15)
    base = 0.6 * x
    def blocks(shift=0.0):
        return {"x_over_R": x, "y_over_R": base + shift + rng.normal(0, 0.01, (8, x.size))}
    same = compare_blocks(blocks(), blocks())
    assert same["mean_t2"] < null_quantile(8, same["bins"])
    shifted = compare_blocks(blocks(), blocks(3 * 0.01 * np.sqrt(2 / 8)))
    assert shifted["mean_t2"] > null_quantile(8, shifted["bins"])


def test_small_drum_profiles_agree_between_native_and_yade():
    check(crosscheck("quick", blocks=8))


@pytest.mark.slow
def test_brief_drum_profiles_agree_between_native_and_yade():
    """R = 10 d, L = 4 d, Ω = 0.8 rad/s, 952 grains, 1 + 2 rotations, 8 blocks of 20 samples
    (about 16 min of YADE and 2 min native on a loaded machine)."""
    check(crosscheck("slow", blocks=8))
