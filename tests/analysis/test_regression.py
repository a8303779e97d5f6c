"""Regression on surface profiles: a fresh run of the tiny case, with a seed the
reference did not use, agrees statistically with the committed reference profile.

The reference (tests/data/regression/, made by scripts/make_regression_refs.py) is the mean
slice profile over six seeds, with the seed-to-seed standard deviation of a run's mean
profile per bin. The test statistic per bin is z = (y − y_ref) / (σ √(1 + 1/6)), with σ the
seed-to-seed scatter pooled over bins (75 degrees of freedom: a per-bin estimate from six
runs is too noisy to divide by). Pass: mean z² (χ²/dof over the bins) < 2.5 and every
|z| < 4. For 15 Gaussian bins these fail by chance with probability ≈ 1e-3 each.
"""

import numpy as np

from _shared import REGRESSION, TINY_TOML, run_cli

REF = REGRESSION / "tiny_reference.csv"


def test_profile_agrees_with_reference(tmp_path):
    out = tmp_path / "run"
    r = run_cli("run", str(TINY_TOML), "--out", str(out), "--quiet", "--threads", "1", "--set", "run.seed=11")
    assert r.returncode == 0, r.stderr
    ref = np.genfromtxt(REF, delimiter=",", names=True)
    new = np.genfromtxt(out / "profile.csv", delimiter=",", names=True)
    assert np.allclose(ref["x_over_R"], new["x_over_R"])
    n_runs = int(np.nanmax(ref["n_runs"]))
    ok = (ref["n_runs"] == n_runs) & np.isfinite(new["y_over_R"])
    assert ok.sum() >= 12
    sigma = np.sqrt(np.mean(ref["y_seed_std_over_R"][ok] ** 2))
    z = (new["y_over_R"][ok] - ref["y_over_R"][ok]) / (sigma * np.sqrt(1 + 1 / n_runs))
    assert np.mean(z**2) < 2.5, z
    assert np.max(np.abs(z)) < 4, z


def test_reference_is_a_real_profile():
    # guards against a reference regenerated from a broken run: a rising surface, ỹ(x̃) odd-ish
    ref = np.genfromtxt(REF, delimiter=",", names=True)
    ok = np.isfinite(ref["y_over_R"]) & (np.abs(ref["x_over_R"]) < 0.6)
    slope = np.polyfit(ref["x_over_R"][ok], ref["y_over_R"][ok], 1)[0]
    assert 0.3 < slope < 1.2
