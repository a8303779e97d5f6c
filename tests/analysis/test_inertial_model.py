"""The inertial model (docs/inertial_model.md): Eq. 7 recovered as the inertia vanishes, the
exact μ_w = 0 circle, the broken odd symmetry (flatter foot, steeper top), half filling, the
momentum balance it was derived from, the groups of a RunConfig, fits and the CLI."""
import json
import math

import numpy as np
import pytest

from _shared import run_cli

from drumdem.config import RunConfig  # noqa: E402
from drumdem.errors import InputError  # noqa: E402
from drumdem.inertial import (BIN_CENTRES, InertialModel, fit_inertial_profile,  # noqa: E402
                              groups_for_config, inertial_groups)
from drumdem.model import LambdaModel  # noqa: E402

XS = np.linspace(-0.8, 0.8, 33)   # beyond a wall crossing the wall itself (follow_wall)
XI = np.linspace(-0.6, 0.6, 25)   # inside the flowing layer in every case
# (μ_i, μ_w, Λ, a): the paper's Fig. 3 range and the R = 20 d, L = 5 d, Ω = 1.6 drum.
CASES = [(0.3, 1.0, 1.0, 1.0), (0.5, 0.3, 0.855, 0.533), (0.45, 0.8, 0.302, 1.0)]


def drum_config(R=20, L=5, omega=1.6):
    return RunConfig({"drum": {"R_over_d": R, "L_over_d": L, "omega": omega}})


# ---------------------------------------------------------------------------------------
# The Eq. 7 limit


@pytest.mark.parametrize("mu_i,mu_w,lam,a", CASES)
def test_zero_inertia_is_eq7_to_integrator_tolerance(mu_i, mu_w, lam, a):
    ref = LambdaModel(mu_i, mu_w, lam, a)
    m = InertialModel(mu_i, mu_w, lam, 0.0, a)
    assert m.beta == pytest.approx(ref.beta, rel=1e-15)
    assert abs(m.half_fill_start()) < 1e-13          # odd symmetry: the origin is half full
    assert np.max(np.abs(m(XS, follow_wall=True) - ref(XS, follow_wall=True))) < 1e-12
    p, q = m.profile(), ref.profile()
    assert np.allclose(p.left, q.left, atol=1e-12) and np.allclose(p.right, q.right, atol=1e-12)
    assert m.filling_fraction() == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("mu_i,mu_w,lam,a", CASES)
def test_froude_to_zero_at_fixed_lambda_converges_to_eq7(mu_i, mu_w, lam, a):
    """Fr → 0 with Λ, d/R, a fixed: J = a sqrt(Fr R/d) → 0 and the half-filled surface tends
    to Eq. 7's, the difference linear in J, down to the integrator's tolerance."""
    ref = LambdaModel(mu_i, mu_w, lam, a)(XS, follow_wall=True)
    errs, Js = [], []
    for fr in (1e-2, 1e-4, 1e-6, 1e-8, 1e-24):
        g = inertial_groups(lam=lam, froude=fr, d_over_R=0.05, a=a)
        m = InertialModel.from_groups(mu_i, mu_w, g)
        assert m.beta == pytest.approx(mu_w * lam / math.sqrt(a), rel=1e-14)  # β does not move
        Js.append(g.inertia)
        errs.append(np.max(np.abs(m(XS, follow_wall=True) - ref)))
    ratio = np.array(errs[1:4]) / np.array(Js[1:4])
    assert np.all(ratio[1:] / ratio[:-1] == pytest.approx(1.0, rel=0.05)), ratio   # O(J)
    assert Js[-1] < 1e-11 and errs[-1] < 1e-11, (Js[-1], errs[-1])


# ---------------------------------------------------------------------------------------
# Exact facts of (I-1)


@pytest.mark.parametrize("mu_i,J", [(0.5, 0.485), (0.3, 0.2), (0.6, 0.9)])
def test_frictionless_plates_give_a_circle(mu_i, J):
    """μ_w = 0: ỹ − J r̃²/2 − μ_i x̃ is constant, the circle of centre (−μ_i/J, 1/J)."""
    m = InertialModel(mu_i, 0.0, 0.855, J)
    p = m.profile()
    inv = p.y - 0.5 * J * (p.x**2 + p.y**2) - mu_i * p.x
    assert np.ptp(inv) < 1e-11
    rho2 = (p.x + mu_i / J) ** 2 + (p.y - 1.0 / J) ** 2
    assert np.ptp(rho2) < 1e-9 * rho2.mean()
    # Inertia alone makes no S: a curvature of one sign, the ends pooled in s_e (S ≤ 0).
    assert m.s_index() < 0.01


@pytest.mark.parametrize("mu_i,mu_w,lam,a", CASES)
def test_inertia_breaks_odd_symmetry_flatter_foot_steeper_top(mu_i, mu_w, lam, a):
    """Ω > 0: the flow runs towards −x, accelerating on the upper half (x̃ > 0, steeper) and
    decelerating at the foot (x̃ < 0, flatter): the shape gains a convex-down (a2 > 0) part."""
    m0 = InertialModel(mu_i, mu_w, lam, 0.0, a)
    y0 = m0(XS, follow_wall=True)
    assert np.max(np.abs(y0 + y0[::-1])) < 1e-12   # J = 0: odd
    m = InertialModel(mu_i, mu_w, lam, 0.3, a)
    y = m(XS, follow_wall=True)
    assert np.max(np.abs(y + y[::-1])) > 1e-2
    # The local slope at mirror points: steeper at +x̃ (accelerating) than at −x̃ (stopping);
    # the inertial term has the sign of x̃ away from the centre.
    yi = m(XI)
    lay = m.layer(XI, yi)
    far = np.abs(XI) > 0.2
    t = lay["tan_phi"]
    assert np.all((t - t[::-1])[far] * np.sign(XI[far]) > 0)
    assert np.all(np.sign(lay["inertial_term"][far]) == np.sign(XI[far]))
    lay0 = m0.layer(XI, m0(XI))
    assert np.max(np.abs(lay0["tan_phi"] - lay0["tan_phi"][::-1])) < 1e-12


def test_drum_shape_bends_concave_up():
    """R = 20 d, L = 5 d, Ω = 1.6: the crossings lie beyond the windows of the S index, so the
    window slopes see the layer: foot flatter than top, a2 > 0 (Eq. 7: equal, a2 = 0)."""
    g = groups_for_config(drum_config(), a=0.533, omega_ratio=0.996)
    s0 = InertialModel(0.5, 0.3, g.lam, 0.0, 0.533, 0.996).shape()
    s = InertialModel.from_groups(0.5, 0.3, g).shape()
    assert s0["slope_top"] == pytest.approx(s0["slope_foot"], abs=1e-9) and abs(s0["a2"]) < 1e-9
    assert s["slope_top"] > s["slope_foot"] + 0.3 and s["a2"] > 0.2


@pytest.mark.parametrize("mu_i,mu_w,lam,a", CASES)
@pytest.mark.parametrize("J", [0.1, 0.485])
def test_half_filling_checked_by_independent_quadrature(mu_i, mu_w, lam, a, J):
    m = InertialModel(mu_i, mu_w, lam, J, a)
    assert m.filling_fraction() == pytest.approx(0.5, abs=1e-12)
    # The bed below the surface (the wall itself beyond the crossings), by brute quadrature.
    x = np.linspace(-1.0, 1.0, 400001)
    top = np.sqrt(np.maximum(0.0, 1.0 - x**2))
    y = np.clip(m(x, follow_wall=True), -top, top)
    area = np.trapz(y + top, x) / math.pi
    assert area == pytest.approx(0.5, abs=2e-6)
    for f in (0.3, 0.7):
        y0 = m.start_for_filling(f)
        assert m.filling_fraction(0.0, y0) == pytest.approx(f, abs=1e-12)


def test_slope_is_the_momentum_balance():
    """The solved surface against the balance it came from, by finite differences along it:
    tan φ = μ_i + μ_w h/L + d/ds(γ̇² h³/3)/(g h cos φ), s downslope, with the layer of
    Eqs. 3–4 in SI units (R = 20 d, L = 5 d, Ω = 1.6, a = 0.533, ω̂ = 0.996)."""
    cfg = drum_config()
    g = groups_for_config(cfg, a=0.533, omega_ratio=0.996)
    m = InertialModel.from_groups(0.5, 0.3, g)
    x = np.linspace(-0.6, 0.6, 2401)
    y = m(x)
    R, L, gd = cfg.R, cfg.L, g.shear_rate
    h = g.h0_over_R * R * np.sqrt(1 - x**2 - y**2)
    # Mass: the linear profile's flux equals the bed's feed (Eqs. 3–4).
    om_b = 0.996 * cfg["drum"]["omega"]
    assert np.allclose(0.5 * gd * h**2, 0.5 * om_b * R**2 * (1 - x**2 - y**2), rtol=1e-12)
    tan = np.gradient(y, x)
    cos = 1 / np.sqrt(1 + tan**2)
    flux = gd**2 * h**3 / 3
    ds = -np.gradient(x * R) / cos          # s runs towards −x
    dM = np.gradient(flux) / ds
    rhs = 0.5 + 0.3 * h / L + dM / (9.81 * h * cos)
    inner = slice(5, -5)
    assert np.max(np.abs(tan[inner] - rhs[inner])) < 1e-5
    lay = m.layer(x, y)
    assert np.allclose(lay["h_over_L"] * L, h, rtol=1e-12)
    assert np.allclose(lay["u_mean_over_sqrt_gR"] * math.sqrt(9.81 * R), gd * h / 2, rtol=1e-12)


def test_mu_of_i():
    g = groups_for_config(drum_config(), a=0.533)
    base = InertialModel.from_groups(0.5, 0.3, g)
    same = InertialModel.from_groups(0.5, 0.3, g, mu_2=0.5)
    assert not same.mu_of_i and np.max(np.abs(same(XI) - base(XI))) == 0.0
    m = InertialModel.from_groups(0.5, 0.3, g, mu_2=0.8, i0=0.279)
    assert m.mu_of_i
    y = m(XI)
    lay = m.layer(XI, y)
    # μ(I) from its definition at the solved slope: I = a / sqrt(φ (h/d) cos φ).
    root = np.sqrt(1 - XI**2 - y**2)
    cos = 1 / np.sqrt(1 + lay["tan_phi"] ** 2)
    I = 0.533 / np.sqrt(0.6 * g.h0_over_d * root * cos)
    mu = 0.5 + 0.3 / (1 + 0.279 / I)
    assert np.allclose(lay["mu"], mu, rtol=1e-13)
    assert np.allclose(lay["tan_phi"] * (1 - g.inertia * y),
                       mu + m.beta * root + g.inertia * XI, rtol=1e-12)
    assert np.all((lay["mu"] > 0.5) & (lay["mu"] < 0.8))
    # The layer vanishes at the wall: I → ∞, μ → μ_2.
    assert m.layer([-0.8], [-0.6])["mu"][0] == pytest.approx(0.8, abs=1e-15)


def test_bad_values_and_vertical_surface():
    with pytest.raises(ValueError):
        InertialModel(0.5, 0.3, -1.0, 0.1)
    with pytest.raises(ValueError):
        InertialModel(0.5, 0.3, 1.0, -0.1)
    with pytest.raises(ValueError):
        InertialModel(0.5, 0.3, 1.0, 0.1, mu_2=0.8)        # μ(I) without h_0/d
    with pytest.raises(ValueError, match="vertical"):
        InertialModel(0.5, 0.3, 1.0, 2.0).slope(0.0, 0.6)  # 1 − J ỹ < 0
    # R = 20 d, L = 5 d, Ω = 2.4 with the paper's a = 1: J = 1.37, and no half-filled surface
    # stays below ỹ = 1/J; the fill search says so instead of returning a wrong start.
    g = groups_for_config(drum_config(omega=2.4), a=1.0)
    assert g.inertia == pytest.approx(1.3707, abs=1e-4)
    with pytest.raises(ValueError, match="not reachable.*undefined"):
        InertialModel.from_groups(0.52, 0.3, g).half_fill_start()


# ---------------------------------------------------------------------------------------
# Groups


def test_groups_of_a_run_config():
    cfg = drum_config()
    g = groups_for_config(cfg, a=0.533, omega_ratio=0.996)
    assert g.lam == pytest.approx(cfg.lam(), rel=1e-15) and g.lam == pytest.approx(0.855018, abs=1e-6)
    assert g.froude == pytest.approx(cfg.froude(), rel=1e-15) and g.froude == pytest.approx(0.041753, abs=1e-6)
    assert g.d_over_R == pytest.approx(0.05)
    assert g.inertia == pytest.approx(0.533 * 0.996 * math.sqrt(g.froude * 20), rel=1e-14)
    assert g.h0_over_d == pytest.approx(math.sqrt(g.inertia * 20) / 0.533, rel=1e-14)
    # Λ⁴ = Fr (d/R) (R/L)⁴ (docs/physics.md), so h_0/L = Λ sqrt(ω̂/a) is h_0/R × R/L.
    assert g.h0_over_L == pytest.approx(g.h0_over_R * cfg.R / cfg.L, rel=1e-14)
    assert g.shear_rate == pytest.approx(0.533 * math.sqrt(9.81 / 0.008), rel=1e-14)
    assert g.u0 == pytest.approx(0.5 * math.sqrt(g.inertia * 9.81 * cfg.R), rel=1e-14)
    per = groups_for_config(RunConfig({"drum": {"R_over_d": 20, "L_over_d": 5, "omega": 1.6,
                                                "periodic": True}}))
    assert per.lam == 0.0 and per.inertia > 0
    with pytest.raises(InputError):
        inertial_groups(lam=1.0, froude=-1.0, d_over_R=0.05)


# ---------------------------------------------------------------------------------------
# Fits

SIG = 0.01
TRUTH = dict(lam=0.855, inertia=0.485, a=0.533, omega_ratio=0.996)


def synthetic(mu_i, mu_w, sigma=SIG, seed=0, **kw):
    m = InertialModel(mu_i, mu_w, kw["lam"], kw["inertia"], kw["a"], kw["omega_ratio"])
    y = m(BIN_CENTRES, follow_wall=True)
    return y + np.random.default_rng(seed).normal(0.0, sigma, y.size)


def test_fit_noise_free_is_exact():
    y = synthetic(0.45, 0.8, sigma=0.0, **TRUTH)
    r = fit_inertial_profile(BIN_CENTRES, y, **TRUTH)
    assert r.values["mu_i"] == pytest.approx(0.45, abs=1e-7)
    assert r.values["mu_w"] == pytest.approx(0.8, abs=1e-7)
    assert r.residual_rms < 1e-9 and r.fixed["fill"] == 0.5


def test_fit_noisy_within_stated_errors_and_pulls():
    pulls = []
    for seed in range(24):
        y = synthetic(0.45, 0.8, seed=seed, **TRUTH)
        r = fit_inertial_profile(BIN_CENTRES, y, np.full(y.size, SIG), scale_errors=False, **TRUTH)
        assert r.success and r.dof == r.n_points - 2
        pulls.append([(r.values[k] - v) / r.errors[k] for k, v in (("mu_i", 0.45), ("mu_w", 0.8))])
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls) < 3.5)
    assert np.all(np.abs(pulls.mean(axis=0)) < 0.65), pulls.mean(axis=0)
    assert np.all((pulls.std(axis=0) > 0.6) & (pulls.std(axis=0) < 1.5)), pulls.std(axis=0)
    assert any("nearly degenerate" in n for n in r.degeneracies)


def test_fit_with_offset_and_with_mu_i_held():
    y = synthetic(0.5, 0.4, seed=3, **TRUTH)
    r = fit_inertial_profile(BIN_CENTRES, y, np.full(y.size, SIG), offset=True, **TRUTH)
    y0 = InertialModel(0.5, 0.4, 0.855, 0.485, 0.533, 0.996).half_fill_start()
    for k, v in {"mu_i": 0.5, "mu_w": 0.4, "y0": y0}.items():
        assert abs(r.values[k] - v) < 3 * r.errors[k], (k, r.values[k], r.errors[k])
    both = fit_inertial_profile(BIN_CENTRES, y, np.full(y.size, SIG), **TRUTH)
    r = fit_inertial_profile(BIN_CENTRES, y, np.full(y.size, SIG), mu_i=0.5, **TRUTH)
    assert r.names == ["mu_w"] and abs(r.values["mu_w"] - 0.4) < 3 * r.errors["mu_w"]
    # μ_i held breaks the near-degeneracy: μ_w's error shrinks by about sqrt(1 − ρ²).
    assert r.errors["mu_w"] < 0.3 * both.errors["mu_w"]


def test_fit_refuses_what_one_profile_cannot_give():
    y = synthetic(0.5, 0.4, **TRUTH)
    with pytest.raises(InputError, match="not identifiable"):
        fit_inertial_profile(BIN_CENTRES, y, lam=0.0, inertia=0.4)
    with pytest.raises(InputError):
        fit_inertial_profile(BIN_CENTRES, y, mu_i=0.5, mu_w=0.4, **TRUTH)


# ---------------------------------------------------------------------------------------
# Command line


def cli(*args):
    return run_cli(*args, timeout=60)


def test_cli_model_inertial(tmp_path):
    out = tmp_path / "inertial.csv"
    r = cli("model", "--inertial", "--mu-i", "0.5", "--mu-w", "0.3", "--omega", "1.6",
            "--R-over-d", "20", "--L-over-d", "5", "--a", "0.533", "--omega-ratio", "0.996",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "filling fraction: 0.500000000000" in r.stdout
    data = np.genfromtxt(out, delimiter=",", names=True)
    for c in ("x_over_R", "y_over_R", "h_over_d", "u_mean_over_sqrt_gR", "u_surface_m_s",
              "tan_phi", "inertial_term"):
        assert c in data.dtype.names
    x, y = data["x_over_R"], data["y_over_R"]
    assert abs(x[0] ** 2 + y[0] ** 2 - 1) < 1e-12 and abs(x[-1] ** 2 + y[-1] ** 2 - 1) < 1e-12
    assert data["h_over_d"].max() == pytest.approx(5.8, abs=0.1)
    # The same drum from its groups and from a config file, as JSON.
    r2 = cli("model", "--inertial", "--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.8550179407115719",
             "--froude", "0.0417533129459735", "--d-over-r", "0.05", "--a", "0.533",
             "--omega-ratio", "0.996", "--json")
    assert r2.returncode == 0, r2.stderr
    s = json.loads(r2.stdout)
    assert s["filling_fraction"] == pytest.approx(0.5, abs=1e-12)
    assert np.allclose(s["profile"]["y_over_R"], y, atol=1e-12)
    cfg = tmp_path / "drum.toml"
    cfg.write_text("[drum]\nR_over_d = 20\nL_over_d = 5\nomega = 1.6\n")
    r3 = cli("model", "--inertial", "--mu-i", "0.5", "--mu-w", "0.3", "--config", str(cfg),
             "--a", "0.533", "--omega-ratio", "0.996", "--json")
    assert r3.returncode == 0, r3.stderr
    assert np.allclose(json.loads(r3.stdout)["profile"]["y_over_R"], y, atol=1e-12)


@pytest.mark.parametrize("args", [
    ("--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.8"),                     # no drum
    ("--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.8", "--froude", "0.04"),  # no d/R
    ("--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.5", "--omega", "1.6",
     "--R-over-d", "20", "--L-over-d", "5"),                                    # Λ disagrees
    ("--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.8", "--inertia", "3"),   # vertical
    ("--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.8", "--inertia", "0.3", "--euler", "0.01"),
])
def test_cli_model_inertial_bad_input(args):
    r = cli("model", "--inertial", *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr


def test_cli_fit_inertial(tmp_path):
    y = synthetic(0.45, 0.8, seed=5, **TRUTH)
    path = tmp_path / "profile.csv"
    with open(path, "w") as f:
        f.write("x_over_R,y_over_R,y_std_over_R,n_samples\n")
        for xi, yi in zip(BIN_CENTRES, y):
            f.write(f"{xi},{yi},{SIG},100\n")
    base = ["fit", str(path), "--inertial", "--lambda", "0.855", "--inertia", "0.485",
            "--a", "0.533", "--omega-ratio", "0.996"]
    r = cli(*base, "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k, v in (("mu_i", 0.45), ("mu_w", 0.8)):
        assert abs(d["values"][k] - v) < 3 * d["errors"][k], (k, d["values"], d["errors"])
    assert d["model"] == "inertial" and d["degeneracies"]
    r = cli(*base)
    assert r.returncode == 0 and "degeneracy:" in r.stdout and "mu_w" in r.stdout, r.stderr
    r = cli(*base, "--fit-a", "--mu-w", "0.8")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
