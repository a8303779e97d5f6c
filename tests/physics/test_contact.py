"""The contact law in the engine against the physics of one contact (docs/physics.md, contact law; docs/physics.md, time integration; docs/commands.md).

Expected values are computed here from the formulas, never copied from a run:
- without clipping, the linear spring–dashpot: e_n = exp(−πζ/sqrt(1−ζ²)),
  t_c = π/sqrt(k_n/m_eff (1−ζ²)), ζ = γ_n/(2 sqrt(k_n m_eff));
- with clipping, the same oscillator released where its force k_n δ + γ_n δ̇ first reaches
  zero (closed form below), after which the grains fly apart at constant speed.
"""
import math

import numpy as np
import pytest

from drumdem import _drumdem
from drumdem import validate as V

from _shared import free_params

PAIRS = V.PAIRS
KN, GAMMA_N = 4e4, 0.5               # paper constants (docs/physics.md, contact law)
M_D = 0.16e-3                         # a d grain weighs 0.16 g (docs/physics.md, grains)
M_S = M_D * 0.8 ** 3
M_EFF = {"dd": M_D / 2, "ds": M_D * M_S / (M_D + M_S), "ss": M_S / 2, "dwall": M_D, "swall": M_S}


def zeta(m):
    return GAMMA_N / (2 * math.sqrt(KN * m))


def e_noclip(m):
    z = zeta(m)
    return math.exp(-math.pi * z / math.sqrt(1 - z * z))


def tc_noclip(m):
    z = zeta(m)
    return math.pi / math.sqrt(KN / m * (1 - z * z))


def e_clip(m):
    """Closed form of the clipped collision. With ω0 = sqrt(k_n/m), ω_d = ω0 sqrt(1−ζ²),
    δ = (v0/ω_d) e^{−ζω0 t} sin ω_d t; the force k_n δ + γ_n δ̇ vanishes when
    tan ω_d t* = −2ζ sqrt(1−ζ²)/(1−2ζ²), and the grains then leave at −δ̇(t*)."""
    z = zeta(m)
    w0 = math.sqrt(KN / m)
    wd = w0 * math.sqrt(1 - z * z)
    phase = math.pi - math.atan(2 * z * math.sqrt(1 - z * z) / (1 - 2 * z * z))
    t = phase / wd
    return -math.exp(-z * w0 * t) * (math.cos(phase) - z * w0 / wd * math.sin(phase))


def test_pair_masses_follow_the_paper():
    for pair, m in M_EFF.items():
        assert V.pair_mass(pair) == pytest.approx(m, rel=1e-5)


@pytest.mark.parametrize("pair", PAIRS)
def test_reference_ode_matches_closed_forms(pair):
    m = M_EFF[pair]
    e, t = V.contact_ode(KN, GAMMA_N, m, clip=False)
    assert e == pytest.approx(e_noclip(m), rel=1e-9)
    assert t == pytest.approx(tc_noclip(m), rel=1e-9)
    e, t = V.contact_ode(KN, GAMMA_N, m, clip=True)
    assert e == pytest.approx(e_clip(m), rel=1e-9)
    # Clipping removes the attractive tail, which both slows the separation (more loss)
    # and delays it: clipped collisions are more elastic and shorter.
    assert e > e_noclip(m)
    assert t < tc_noclip(m)


def test_engine_helpers_agree_with_the_formulas():
    cp = _drumdem.ContactParams()
    for m in M_EFF.values():
        assert cp.damping_ratio(m) == pytest.approx(zeta(m), rel=1e-12)
        assert cp.restitution_noclip(m) == pytest.approx(e_noclip(m), rel=1e-12)
        assert cp.contact_time(m) == pytest.approx(tc_noclip(m), rel=1e-12)
    # docs/physics.md, contact law: e_n = 0.642 for two d grains; the pair kinds span 0.53 to 0.73.
    assert e_noclip(M_EFF["dd"]) == pytest.approx(0.642, abs=5e-4)
    assert tc_noclip(M_EFF["dd"]) == pytest.approx(1.42e-4, rel=5e-3)
    assert tc_noclip(M_EFF["ss"]) == pytest.approx(1.02e-4, rel=5e-3)
    es = [e_noclip(m) for m in M_EFF.values()]
    assert 0.53 <= min(es) and max(es) <= 0.74


@pytest.mark.parametrize("clip", [True, False], ids=["clip", "noclip"])
@pytest.mark.parametrize("pair", PAIRS)
def test_restitution(pair, clip):
    rec = V.check_restitution(pair, clip)
    assert rec["name"] == f"restitution_{pair}_{'clip' if clip else 'noclip'}"
    expected = e_clip(M_EFF[pair]) if clip else e_noclip(M_EFF[pair])
    assert rec["expected"] == pytest.approx(expected, rel=1e-6)
    assert abs(rec["measured"] - expected) / expected < 5e-3
    assert rec["pass"]


def test_contact_time():
    rec = V.check_contact_time()
    assert rec["name"] == "contact_time_dd_noclip" and rec["unit"] == "s"
    t = tc_noclip(M_EFF["dd"])
    assert abs(rec["measured"] - t) / t < 1e-2
    assert rec["pass"]


@pytest.mark.parametrize("clip", [True, False], ids=["clip", "noclip"])
def test_restitution_does_not_depend_on_the_impact_speed(clip):
    # The law is linear in (δ, δ̇): every collision is the same one, rescaled.
    e = [V.collide("ds", clip, v0=v0)["restitution"] for v0 in (0.02, 0.1, 0.5)]
    assert max(e) - min(e) < 1e-3 * e[0]


def test_overlap_of_a_collision_scales_as_v_over_omega():
    # Undamped estimate δ_max ≈ v0/ω0; damping only lowers it.
    v0 = 0.1
    res = V.collide("dd", False, v0=v0)
    w0 = math.sqrt(KN / M_EFF["dd"])
    assert 0.7 * v0 / w0 < res["max_overlap"] < v0 / w0


# ------------------------------------------------------------------------------------
# Newton's third law

@pytest.mark.parametrize("law", ["regularized_coulomb", "spring_slider"])
@pytest.mark.parametrize("kinds", [(0, 0), (0, 1), (1, 1)])
def test_newtons_third_law_for_a_pair(kinds, law):
    rng = np.random.default_rng(7 + kinds[0] + 2 * kinds[1])
    radii = np.array([0.5 if k == 0 else 0.4 for k in kinds]) * V.D
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    x0 = np.array([0.01, -0.02, 0.03])
    pos = np.array([x0, x0 + n * (radii.sum() - 2e-5)])   # 20 µm overlap, oblique normal
    vel = rng.normal(0, 0.1, (2, 3))
    spin = rng.normal(0, 50.0, (2, 3))
    p = free_params(tangential=getattr(_drumdem.TangentialLaw, law))
    sim = _drumdem.Simulation(p)
    sim.add_particles(pos, radii, np.array(kinds, np.uint8), vel)
    sim.set_angular_velocities(spin)
    for _ in range(3):
        sim.step(1)
        f, t = sim.forces(), sim.torques()
        x = sim.positions()
        assert np.array_equal(f[0], -f[1])                     # to the bit
        nrm = (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])
        ft = f[0] - np.dot(f[0], nrm) * nrm
        assert np.linalg.norm(ft) > 1e-3 * np.linalg.norm(f[0])  # friction is acting
        # torque on each grain is (r_i n_i) × F_t,i with n_i towards the partner
        scale = np.linalg.norm(t[0]) + 1e-300
        np.testing.assert_allclose(t[0], np.cross(radii[0] * nrm, ft), rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(t[1], np.cross(-radii[1] * nrm, -ft), rtol=0, atol=1e-9 * scale)
        # so the torques are parallel, in the ratio of the radii, and normal to n
        np.testing.assert_allclose(t[1] / radii[1], t[0] / radii[0], rtol=0, atol=1e-9 * scale / radii[0])
        assert abs(np.dot(t[0], nrm)) < 1e-9 * scale


def test_forces_of_a_dense_cluster_sum_to_zero():
    radius, length, pos, radii, kinds = V.dense_packing()
    p = free_params()
    sim = _drumdem.Simulation(p)
    rng = np.random.default_rng(1)
    sim.add_particles(pos, radii, kinds, rng.normal(0, 0.05, pos.shape))
    sim.set_angular_velocities(rng.normal(0, 20.0, pos.shape))
    sim.step(1)
    f = sim.forces()
    assert sim.diagnostics()["grain_contacts"] > len(radii)
    assert np.linalg.norm(f.sum(axis=0)) < 1e-13 * np.abs(f).sum()


# ------------------------------------------------------------------------------------
# Static equilibrium on a wall

@pytest.mark.parametrize("kind", [0, 1], ids=["d", "small"])
@pytest.mark.parametrize("wall", ["plate", "cylinder"])
def test_grain_at_rest_on_a_wall_reaches_m_g_over_kn(wall, kind):
    r = (0.5 if kind == 0 else 0.4) * V.D
    m = M_D if kind == 0 else M_S
    p = _drumdem.SimParams()
    if wall == "plate":
        p.cylinder, p.plates = False, True
        p.gravity = [0.0, 0.0, -V.G]
        start = np.array([[0.03, 0.01, r + 1e-4]])      # dropped from 0.1 mm
    else:
        p.cylinder, p.plates = True, False
        p.gravity = [0.0, -V.G, 0.0]
        start = np.array([[0.0, -(p.radius - r - 1e-4), 0.02]])
    sim = _drumdem.Simulation(p)
    sim.add_particles(start, np.array([r]), np.array([kind], np.uint8))
    sim.advance(0.06)          # wall ζ ≈ 0.1–0.14: the bounce dies as e^{−ζω0 t} ≈ e^{−90}
    x = sim.positions()[0]
    overlap = r - x[2] if wall == "plate" else math.hypot(x[0], x[1]) - (p.radius - r)
    assert V.grain_mass(2 * r) == pytest.approx(m, rel=1e-5)
    kn = p.wall[1 if wall == "plate" else 0].kn
    assert overlap == pytest.approx(m * V.G / kn, rel=1e-6)
    assert np.linalg.norm(sim.velocities()[0]) < 1e-9
