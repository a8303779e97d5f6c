"""Shape metrics (docs/physics.md, shape metrics) against analytic values."""
import math

import numpy as np
import pytest


from drumdem.metrics import (collapse, collapse_separation, collapse_spread, measured_shear,  # noqa: E402
                             line_slope, model_s_index, s_index)
from drumdem.model import LambdaModel, predicted_s_index  # noqa: E402

BINS = np.arange(-0.975, 1.0, 0.05)


def test_s_index_of_a_straight_line_is_zero():
    for slope, c in [(0.3, 0.0), (0.55, 0.02), (1.2, -0.1)]:
        y = c + slope * BINS
        s = s_index(BINS, y)
        assert abs(s.value) < 1e-12 and math.isnan(s.error)
        assert s.s_c == pytest.approx(slope, rel=1e-13) and s.s_e == pytest.approx(slope, rel=1e-13)
        assert s.n_c == 10 and s.n_e == 12    # |x| <= 0.25 and 0.5 <= |x| <= 0.8 on 0.05 bins
        s = s_index(BINS, y, np.full(BINS.size, 0.01))
        assert abs(s.value) < 1e-12 and s.error > 0


def test_slope_error_is_the_textbook_one():
    # σ_s² = σ² / Σ(x − x̄)² for equal σ.
    x = np.linspace(-1, 1, 11)
    _, err = line_slope(x, 2 * x, np.full(x.size, 0.1))
    assert err == pytest.approx(0.1 / math.sqrt(np.sum(x ** 2)), rel=1e-14)


def test_s_index_error_matches_the_scatter():
    # Straight lines plus noise of known σ: the spread of S over draws is the stated error.
    rng = np.random.default_rng(5)
    sig = 0.005
    vals, errs = [], []
    for _ in range(300):
        s = s_index(BINS, 0.4 * BINS + rng.normal(0, sig, BINS.size), np.full(BINS.size, sig))
        vals.append(s.value)
        errs.append(s.error)
    assert np.std(vals) == pytest.approx(np.mean(errs), rel=0.15)
    assert abs(np.mean(vals)) < 3 * np.mean(errs) / math.sqrt(300) + 1e-3


def test_model_s_index_flat_and_growing_with_beta():
    assert abs(predicted_s_index(0.3, 0.0, 1.0)) < 1e-12
    s = [predicted_s_index(0.3, mu_w, 1.0) for mu_w in (0.25, 0.5, 1.0, 1.5)]
    assert s[0] > 0 and np.all(np.diff(s) > 0)


@pytest.mark.parametrize("mu_i,mu_w,lam", [(0.3, 0.5, 1.0), (0.35, 0.8, 0.43), (0.3, 2.0, 1.0)])
def test_s_index_of_a_model_profile_matches_the_model(mu_i, mu_w, lam):
    # Bin centres of a fine midpoint grid: the discrete fit tends to the continuum one as dx².
    m = LambdaModel(mu_i, mu_w, lam)
    dx = 1e-3
    x = np.arange(-1 + dx / 2, 1, dx)
    s_data = s_index(x, m(x, follow_wall=True)).value
    s_mod = model_s_index(m)
    assert s_data == pytest.approx(s_mod, abs=2e-5, rel=1e-4)
    assert m.s_index() == s_mod


def test_collapse_spread_of_identical_profiles_is_zero():
    y = LambdaModel(0.3, 1.0, 1.0)(BINS, follow_wall=True)
    assert collapse_spread([(BINS, y), (BINS, y.copy()), (BINS, y.copy())]) == 0.0


def test_collapse_of_shifted_profiles():
    # Offsets 0, c, 2c: pair differences c, 2c, c → RMS sqrt(2) c; separation to +c is c.
    c = 0.01
    y = 0.3 * BINS
    group = [(BINS, y), (BINS, y + c), (BINS, y + 2 * c)]
    assert collapse_spread(group) == pytest.approx(math.sqrt(2) * c, rel=1e-12)
    assert collapse_separation([(BINS, y)], (BINS, y + c)) == pytest.approx(c, rel=1e-12)
    # the pair matrix names the member that breaks the collapse: |i − j| c, and c to y + c
    res = collapse(group, (BINS, y + c))
    assert np.allclose(res["pairs"], [[0, c, 2 * c], [c, 0, c], [2 * c, c, 0]], atol=1e-12)
    assert np.allclose(res["to_others"], [[c], [0], [c]], atol=1e-12)
    # Different grids, one straight line: linear interpolation is exact.
    x2 = np.linspace(-0.9, 0.95, 37)
    assert collapse_spread([(BINS, y), (x2, 0.3 * x2)]) < 1e-14


def test_equal_beta_collapses_and_different_beta_separates():
    # Eq. 7 sees only β = μ_w Λ: (1, 0.3) and (0.5, 0.6) are one curve (Fig. 5's collapse).
    a = LambdaModel(0.3, 1.0, 0.3).profile()
    b = LambdaModel(0.3, 0.5, 0.6).profile()
    other = LambdaModel(0.3, 1.0, 0.06).profile()
    res = collapse([a, b], [other])
    assert res["spread"] < 1e-10
    assert res["separation"] > 1e-3
    assert res["ratio"] < 1e-6


def test_measured_shear_constant_and_lambda_a():
    # γ̇ = a sqrt(g/d) with a = 0.25 where measured: Λ_a = Λ / sqrt(a) = 2 Λ (docs/physics.md, the Lambda model). Bins
    # beyond |x̃| = 0.5, NaN, or with no layer (γ̇ ≤ 0) must not enter the medians.
    d, g, lam = 0.002, 9.81, 0.3
    x = np.linspace(-0.975, 0.975, 40)
    gd = np.full(x.size, 0.25 * math.sqrt(g / d))
    h = np.full(x.size, 5 * d)
    gd[np.abs(x) > 0.5] = 100.0
    gd[[18, 21]] = np.nan
    gd[19] = -1.0
    m = measured_shear(x, h, gd, d=d, lam=lam, g=g)
    assert m.n_bins == int((np.abs(x) <= 0.5).sum()) - 3
    assert m.a == pytest.approx(0.25, rel=1e-12) and m.lambda_a == pytest.approx(2 * lam, rel=1e-12)
    assert m.h == pytest.approx(5 * d, rel=1e-12)
    none = measured_shear(x, h, np.full(x.size, np.nan), d=d, lam=lam)
    assert none.n_bins == 0 and math.isnan(none.lambda_a)


# --- shape beyond the S index, block errors, steady state, bed rotation -------------------

def test_shape_metrics_of_a_line_and_of_a_parabola():
    from drumdem.metrics import shape_metrics

    x = np.linspace(-1, 1, 81)
    line = shape_metrics(x, 0.5 * x)
    for k in ("mean_slope", "s_c", "s_e", "slope_foot", "slope_top"):
        assert line[k] == pytest.approx(0.5, abs=1e-12)
    assert abs(line["S"]) < 1e-12 and abs(line["a2"]) < 1e-12 and abs(line["a3"]) < 1e-12
    # y = 0.5 x + 0.2 x²: the slope of a window [a, b] is 0.5 + 0.2 (a + b)
    par = shape_metrics(x, 0.5 * x + 0.2 * x**2)
    assert par["slope_top"] == pytest.approx(0.5 + 0.2 * 1.3, abs=1e-9)
    assert par["slope_foot"] == pytest.approx(0.5 - 0.2 * 1.3, abs=1e-9)
    assert par["asymmetry"] == pytest.approx(0.52 / 0.5, abs=1e-9)
    assert par["a2"] == pytest.approx(0.2, abs=1e-9)


def test_shape_metrics_of_the_model_s():
    from drumdem.metrics import shape_metrics
    from drumdem.model import LambdaModel

    prof = LambdaModel(mu_i=0.3, mu_w=0.4, lam=1.0).profile()
    m = shape_metrics(prof.x, prof.y)
    assert m["S"] > 0.05 and m["a3"] < 0                       # steep centre, S shape
    assert m["slope_foot"] == pytest.approx(m["slope_top"], rel=1e-3)   # odd symmetry


def test_block_mean_error_from_blocks():
    from drumdem.metrics import block_mean

    rng = np.random.default_rng(0)
    v = rng.normal(1.0, 0.1, 10000)
    mean, sem, nb = block_mean(v, 10)
    assert nb == 10 and mean == pytest.approx(1.0, abs=4 * 0.1 / 100)
    assert sem == pytest.approx(0.1 / 100, rel=0.6)            # iid: σ/√N, within its scatter
    assert block_mean(np.ones(50))[1] == 0.0
    assert math.isnan(block_mean([1.0])[1])


def test_steady_state_finds_the_end_of_the_transient():
    from drumdem.metrics import steady_state

    t = np.linspace(0.01, 4.0, 400)
    v = 0.5 * (1 - np.exp(-t / 0.2))                           # steady to 1e-3 after ~1.2 rotations
    res = steady_state(t, v, window_start=2.0, floor=0.005)
    assert res["block_rotations"] == 1.0
    assert res["steady_from_rotations"] == 1.0 and res["steady_in_window"] is True
    late = steady_state(t, 0.5 * (1 - np.exp(-t / 1.5)), window_start=1.0, floor=0.005)
    assert late["steady_in_window"] is False                   # still rising in the window


def test_steady_state_ignores_a_lone_sample_past_the_last_block_edge():
    """A run's last sample lands a hair past the window's end (t = 2.00004 rotations): as a
    block of its own, one noisy sample would swing the window's drift and call a steady run
    unsteady; it is folded into the last full block instead."""
    from drumdem.metrics import steady_state

    rng = np.random.default_rng(3)
    t = np.append(np.arange(1, 201) / 100.0, 2.00004)
    v = 0.62 + 0.002 * rng.standard_normal(t.size)
    v[-1] = 0.59                                               # the lone sample, 15 σ low
    res = steady_state(t, v, window_start=1.0, floor=0.005)
    assert res["blocks"][-1]["samples"] == 26 and res["blocks"][-1]["to"] == pytest.approx(2.00004)
    assert abs(res["window_drift"]) < 0.01 and res["steady_in_window"] is True


def test_bed_rotation_rate_of_a_rigid_rotation():
    from drumdem.measure import bed_rotation_rate

    rng = np.random.default_rng(1)
    R, om = 0.16, 0.37
    rho, th = R * np.sqrt(rng.random(2000)) * 0.95, rng.random(2000) * 2 * np.pi
    p = np.column_stack([rho * np.cos(th), rho * np.sin(th), rng.random(2000) * 0.04])
    v = np.column_stack([-om * p[:, 1], om * p[:, 0], np.zeros(2000)])
    assert bed_rotation_rate(p, v, np.full(2000, 0.004), R) == pytest.approx(om, rel=1e-12)
