"""The Λ model (docs/physics.md, the Lambda model, paper Eq. 7) against analytic facts: the flat μ_w = 0 solution, odd
symmetry, exact half filling from the origin, first-order Euler, the wall on the unit circle."""
import json
import math

import numpy as np
import pytest

from _shared import run_cli

from drumdem.model import LambdaModel, flat_filling_fraction, froude, lambda_number  # noqa: E402

CASES = [(0.3, 0.5, 1.0), (0.3, 1.0, 2.0), (0.45, 0.8, 0.302), (0.2, 2.0, 1.5)]


def on_circle(p):
    return abs(p[0] ** 2 + p[1] ** 2 - 1.0)


def test_mu_w_zero_is_the_flat_plane():
    # Eq. 7 with μ_w = 0: ỹ = μ_i x̃, meeting the wall at x̃ = 1/sqrt(1 + μ_i²).
    m = LambdaModel(0.3, 0.0, 1.0)
    p = m.profile()
    assert np.max(np.abs(p.y - 0.3 * p.x)) < 1e-10
    xs = np.linspace(-0.95, 0.95, 41)
    assert np.max(np.abs(m(xs) - 0.3 * xs)) < 1e-10
    xc = 1.0 / math.sqrt(1.0 + 0.09)
    assert abs(p.right[0] - xc) < 1e-12 and abs(p.left[0] + xc) < 1e-12
    assert abs(p.right[1] - 0.3 * xc) < 1e-12


def test_lambda_zero_is_flat_and_beta_is_the_only_combination():
    assert np.max(np.abs(LambdaModel(0.4, 3.0, 0.0)(np.linspace(-0.9, 0.9, 19))
                         - 0.4 * np.linspace(-0.9, 0.9, 19))) < 1e-10
    # β = μ_w Λ/sqrt(a): (μ_w, Λ, a) = (0.5, 1, 4), (0.25, 1, 1), (1, 0.25, 1) are one curve.
    xs = np.linspace(-0.8, 0.8, 17)
    ref = LambdaModel(0.3, 0.25, 1.0)(xs)
    for mu_w, lam, a in [(0.5, 1.0, 4.0), (1.0, 0.25, 1.0)]:
        m = LambdaModel(0.3, mu_w, lam, a)
        assert m.beta == pytest.approx(0.25, abs=1e-15)
        assert np.max(np.abs(m(xs) - ref)) < 1e-13


@pytest.mark.parametrize("mu_i,mu_w,lam", CASES)
def test_odd_symmetry_and_half_filling_from_origin(mu_i, mu_w, lam):
    m = LambdaModel(mu_i, mu_w, lam)
    xs = np.linspace(0.0, 0.99, 100)
    y_pos = m(xs, follow_wall=True)
    y_neg = m(-xs, follow_wall=True)
    assert np.max(np.abs(y_pos + y_neg)) < 1e-13
    p = m.profile()
    assert abs(p.left[0] + p.right[0]) < 1e-14 and abs(p.left[1] + p.right[1]) < 1e-14
    assert abs(m.filling_fraction() - 0.5) < 1e-8
    assert abs(p.filling_fraction - 0.5) < 1e-8


@pytest.mark.parametrize("mu_i,mu_w,lam", CASES)
@pytest.mark.parametrize("start", [(0.0, 0.0), (0.0, 0.3), (0.2, -0.4), (-0.5, 0.1)])
def test_wall_crossing_on_unit_circle(mu_i, mu_w, lam, start):
    m = LambdaModel(mu_i, mu_w, lam)
    p = m.profile(None, *start)
    assert on_circle(p.left) < 1e-12 and on_circle(p.right) < 1e-12
    assert p.left[0] < start[0] < p.right[0]
    # Every point in between is inside the drum, and x̃ ascends.
    assert np.all(p.x[1:-1] ** 2 + p.y[1:-1] ** 2 < 1.0)
    assert np.all(np.diff(p.x) > 0)
    # The slope at the wall is μ_i and at the start μ_i + β sqrt(1 - r0²) (Eq. 7).
    assert m.slope(*p.right) == pytest.approx(mu_i, abs=1e-6)
    r0 = start[0] ** 2 + start[1] ** 2
    assert m.slope(*start) == pytest.approx(mu_i + m.beta * math.sqrt(1 - r0), rel=1e-15)


def test_dense_output_matches_integrator_points():
    m = LambdaModel(0.3, 1.0, 1.5)
    p = m.profile()
    inner = slice(1, -1)
    assert np.max(np.abs(m(p.x[inner]) - p.y[inner])) < 1e-12


def test_flat_filling_from_any_start_point():
    # μ_w = 0: ỹ = y0 + μ_i (x̃ − x0); the bed is the disc minus a circular segment.
    mu = 0.3
    m = LambdaModel(mu, 0.0, 1.0)
    for x0, y0 in [(0.2, 0.1), (-0.6, -0.5), (0.0, 0.7), (0.5, -0.8)]:
        intercept = y0 - mu * x0
        assert abs(m.filling_fraction(x0, y0) - flat_filling_fraction(mu, intercept)) < 1e-10


def test_start_on_the_origin_curve_gives_half():
    # Solutions are unique: starting on the curve through the origin is the same curve.
    m = LambdaModel(0.3, 1.0, 1.2)
    for x0 in (-0.45, 0.2, 0.55):
        y0 = float(m([x0])[0])
        assert abs(m.filling_fraction(x0, y0) - 0.5) < 1e-9


@pytest.mark.parametrize("f", [0.08, 0.3, 0.5, 0.62, 0.9])
def test_start_for_filling_round_trips(f):
    m = LambdaModel(0.35, 0.8, 1.0)
    y0 = m.start_for_filling(f)
    assert abs(m.filling_fraction(0.0, y0) - f) < 1e-10
    if f == 0.5:
        assert abs(y0) < 1e-10
    # μ_w = 0: check against the circular segment formula.
    flat = LambdaModel(0.35, 0.0, 1.0)
    assert abs(flat_filling_fraction(0.35, flat.start_for_filling(f)) - f) < 1e-10
    # A general start abscissa too. Off the centre line not every fill is reachable: the
    # surface through the top of the wall at x̃0 = 0.3 still crosses the drum leftward.
    top = math.sqrt(1 - 0.3 ** 2)
    lo, hi = m.filling_fraction(0.3, -top), m.filling_fraction(0.3, top)
    assert 0 < lo < 0.01 and 0.5 < hi < 0.9
    if lo < f < hi:
        y1 = m.start_for_filling(f, x0=0.3)
        assert abs(m.filling_fraction(0.3, y1) - f) < 1e-10
    else:
        with pytest.raises(ValueError, match="not reachable"):
            m.start_for_filling(f, x0=0.3)


def test_filling_grows_with_start_height_and_spans_zero_to_one():
    m = LambdaModel(0.3, 1.0, 1.0)
    fills = [m.filling_fraction(0.0, y0) for y0 in np.linspace(-1.0, 1.0, 21)]
    assert np.all(np.diff(fills) > 0)
    # From (0, ±1) one branch points into the drum (slope μ_i > 0): the fills there are those
    # of the curves through the bottom and top points, odd symmetry makes them sum to 1.
    assert 0 < fills[0] < 0.1 and fills[0] + fills[-1] == pytest.approx(1.0, abs=1e-12)
    # μ_w = 0: the chord of slope μ_i through (0, −1), analytic.
    flat = LambdaModel(0.3, 0.0, 1.0)
    assert abs(flat.filling_fraction(0.0, -1.0) - flat_filling_fraction(0.3, -1.0)) < 1e-12
    with pytest.raises(ValueError, match="not reachable"):
        m.start_for_filling(0.5 * fills[0])


def test_euler_is_first_order():
    # Global error of forward Euler is C h + O(h²): halving h halves it.
    m = LambdaModel(0.3, 1.0, 1.0)
    exact = float(m([0.5])[0])
    errs = []
    for h in (0.02, 0.01, 0.005, 0.0025):
        e = m.euler(h)
        i = int(np.argmin(np.abs(e.x - 0.5)))
        assert abs(e.x[i] - 0.5) < 1e-12
        errs.append(abs(e.y[i] - exact))
        assert on_circle(e.left) < 1e-12 and on_circle(e.right) < 1e-12
        assert abs(e.filling_fraction - 0.5) < 1e-12   # Euler from the origin is odd too
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 1.8) & (ratios < 2.2)), ratios
    # Richardson: 2 E(h/2) − E(h) is second order, an independent check of the accurate solver.
    e1, e2 = m.euler(0.002), m.euler(0.001)
    y1 = e1.y[np.argmin(np.abs(e1.x - 0.5))]
    y2 = e2.y[np.argmin(np.abs(e2.x - 0.5))]
    assert abs(2 * y2 - y1 - exact) < 2e-6


def test_euler_exact_for_constant_slope():
    e = LambdaModel(0.3, 0.0, 1.0).euler(0.01, 0.1, 0.05)
    assert np.max(np.abs(e.y - (0.05 + 0.3 * (e.x - 0.1)))) < 1e-12


def test_follow_wall_beyond_crossing():
    m = LambdaModel(0.3, 2.0, 1.0)   # β = 2: meets the wall near x̃ ≈ ±0.49
    p = m.profile()
    xs = np.array([0.7, 0.9, -0.7, -0.9])
    assert np.all(np.isnan(m(xs)))
    yw = m(xs, follow_wall=True)
    assert np.allclose(yw, np.sign(xs) * np.sqrt(1 - xs ** 2), atol=1e-15)
    assert p.right[0] < 0.7


def test_bad_values_raise():
    with pytest.raises(ValueError):
        LambdaModel(0.3, 0.5, -1.0)
    with pytest.raises(ValueError):
        LambdaModel(0.3, 0.5, 1.0, a=0.0)
    with pytest.raises(ValueError):
        LambdaModel(0.3, 0.5, 1.0).profile(None, 0.9, 0.9)
    with pytest.raises(ValueError):
        LambdaModel(0.3, 0.5, 1.0).start_for_filling(1.0)
    with pytest.raises(ValueError):
        LambdaModel(0.3, 0.5, 1.0).euler(0.0)


def test_lambda_number_and_froude():
    d, g = 0.008, 9.81
    # docs/physics.md, the paper's cases: R = 80d, L = 10d, Ω = 0.1 rad/s gives Λ = 0.428; (20d, 5d, 0.4) the same.
    assert round(lambda_number(d, 0.1, g, 80 * d, 10 * d), 3) == 0.428
    assert lambda_number(d, 0.4, g, 20 * d, 5 * d) == pytest.approx(
        lambda_number(d, 0.1, g, 80 * d, 10 * d), rel=1e-12)
    for R, L, om in [(80 * d, 10 * d, 0.1), (40 * d, 50 * d, 0.2), (0.3, 0.05, 1.3)]:
        lam = lambda_number(d, om, g, R, L)
        # docs/physics.md, frame and units identity Λ⁴ = Fr (d/R) (R/L)⁴.
        assert lam ** 4 == pytest.approx(froude(R, om, g) * (d / R) * (R / L) ** 4, rel=1e-12)


# ---- command line, end to end ---------------------------------------------------------

def cli(*args):
    return run_cli(*args, timeout=60)


def test_cli_model_writes_profile(tmp_path):
    out = tmp_path / "profile.csv"
    r = cli("model", "--mu-i", "0.3", "--mu-w", "0.5", "--lambda", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "filling fraction: 0.500000000000" in r.stdout
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.dtype.names == ("x_over_R", "y_over_R")
    x, y = data["x_over_R"], data["y_over_R"]
    assert abs(x[0] ** 2 + y[0] ** 2 - 1) < 1e-12 and abs(x[-1] ** 2 + y[-1] ** 2 - 1) < 1e-12
    assert np.max(np.abs(y + y[::-1])) < 1e-12     # odd, on a symmetric grid
    # JSON, a requested fill, and Euler.
    r = cli("model", "--mu-i", "0.3", "--mu-w", "0.5", "--lambda", "1", "--fill", "0.4",
            "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert abs(s["filling_fraction"] - 0.4) < 1e-10 and s["beta"] == 0.5
    r = cli("model", "--mu-i", "0.3", "--mu-w", "0.0", "--lambda", "1", "--euler", "0.01")
    assert r.returncode == 0, r.stderr
    rows = [ln for ln in r.stdout.splitlines() if not ln.startswith("#")]
    arr = np.array([[float(v) for v in ln.split(",")] for ln in rows[1:]])
    assert np.max(np.abs(arr[:, 1] - 0.3 * arr[:, 0])) < 1e-12


def test_cli_model_figure3(tmp_path):
    out = tmp_path / "fig3.png"
    r = cli("model", "--figure3", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args", [
    ("model", "--mu-i", "0.3", "--mu-w", "0.5", "--lambda", "-1"),
    ("model", "--mu-i", "0.3", "--lambda", "1"),
    ("model", "--mu-i", "0.3", "--mu-w", "0.5", "--lambda", "1", "--fill", "1.5"),
    ("model", "--mu-i", "0.3", "--mu-w", "0.5", "--lambda", "x"),
])
def test_cli_model_bad_input(args):
    r = cli(*args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
