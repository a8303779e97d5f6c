"""The Cundall–Strack spring–slider law of the native engine (docs/physics.md, contact law, second tangential
law; ``TangentialLaw.spring_slider``): a tangential spring k_t (default 2/7 k_n) with
history, capped at μ F_n, no tangential dashpot.

- sliding: the tangential force is exactly μ F_n, against the slip;
- sticking: a small tangential kick makes the contact point oscillate at
  ω_t = sqrt(k_t / m_eff,t), m_eff,t = m with rotations blocked, m/(1 + m r²/I) = 2m/7 for a
  free solid sphere (so with k_t = 2/7 k_n, ω_t = sqrt(k_n/m) = ω_n);
- history: a small pile (rotations blocked) resting on a tilted plate below the friction
  angle stays stuck
  over a thousand neighbour-list rebuilds (the history-free paper law creeps there at
  v = m g sin α / γ_t);
- determinism: 1 and 2 threads give the same trajectories bit for bit.
"""
import math

import numpy as np
import pytest

from drumdem import _drumdem as E
from drumdem import validate as V
from drumdem.config import RunConfig
from drumdem.engine import NativeEngine

from _shared import sim_params

G = 9.81
D = 0.008


def params(law="spring_slider", threads=1, **kw):
    return sim_params(threads=threads, tangential=getattr(E.TangentialLaw, law), **kw)


def plate_only(p, gravity):
    p.cylinder, p.plates, p.periodic = False, True, False
    p.radius, p.length = 0.2, 0.1
    p.gravity = list(gravity)
    return p


def mass(r, density=None):
    rho = E.SimParams().density if density is None else density
    return rho * 4.0 / 3.0 * math.pi * r**3


# ------------------------------------------------------------------------------------
# sliding: exactly μ F_n

@pytest.mark.parametrize("mu", [0.3, 0.1])
def test_sliding_force_is_exactly_mu_fn_against_the_slip(mu):
    """A d grain (rotations blocked) at rest on the plate z = 0 spinning under it: after the
    spring has loaded (k_t ξ = μ F_n within nanometres), the contact force on the grain has
    |F_t| = μ F_n to rounding, pointing along the wall velocity (against the grain's slip)."""
    r = D / 2
    p = plate_only(params(block_rotations=True, dt=2e-6, omega=10.0), (0.0, 0.0, -G))
    ws = p.wall
    ws[1].mu = mu
    p.wall = ws
    m = mass(r)
    delta = m * G / p.wall[1].kn
    sim = E.Simulation(p)
    sim.add_particles(np.array([[0.05, 0.0, r - delta]]), np.array([r]), np.array([0], np.uint8))
    ratios, cosines = [], []
    for _ in range(50):
        sim.step(20)
        f = sim.forces()[0] - np.array([0.0, 0.0, -m * G])  # contact force on the grain
        fn, ft = f[2], f[:2]
        x, v = sim.positions()[0], sim.velocities()[0]
        wall_v = 10.0 * np.array([-x[1], x[0]])          # Ω ẑ × c at the contact point
        slip = v[:2] - wall_v                              # grain minus wall
        ratios.append(np.linalg.norm(ft) / (mu * fn))
        cosines.append(np.dot(ft, slip) / (np.linalg.norm(ft) * np.linalg.norm(slip)))
    assert np.max(np.abs(np.array(ratios) - 1.0)) < 1e-12
    assert np.max(cosines) < -0.9999     # F_t opposes the slip


def test_sliding_acceleration_is_mu_g_with_the_spring_slider():
    """validate's set-ups with the spring–slider law: a grain sliding on the spinning plate
    and at the bottom of the spinning cylinder accelerates at μ g (as with the paper's law)."""
    from drumdem.backends.yade_checks import native_slide

    for wall in ("plate", "cylinder"):
        res = native_slide(wall, tangential="spring_slider")
        assert res["accel"] == pytest.approx(0.3 * G, rel=1e-2), wall


# ------------------------------------------------------------------------------------
# sticking: the tangential spring

def _tangential_period(block_rotations, steps=6000, v0=1e-4):
    """A d grain at its equilibrium overlap on the plate z = 0 at rest, gravity into the
    plate, is given a tangential speed v0 along x, far below the slip threshold (the spring
    reaches ~30 % of μ F_n). Returns the measured period of the contact point's tangential
    oscillation, from zero crossings of its velocity, and the state arrays."""
    r = D / 2
    dt = 2e-6
    p = plate_only(params(block_rotations=block_rotations, dt=dt), (0.0, 0.0, -G))
    m = mass(r)
    delta = m * G / p.wall[1].kn
    sim = E.Simulation(p)
    sim.add_particles(np.array([[0.0, 0.0, r - delta]]), np.array([r]), np.array([0], np.uint8),
                      np.array([[v0, 0.0, 0.0]]))
    t, u, fts = [], [], []
    for _ in range(steps):
        sim.step(1)
        v = sim.velocities()[0]
        w = sim.angular_velocities()[0]
        # contact point at −r ẑ: u = v + ω × (−r ẑ) (x component)
        u.append(v[0] + (w[1] * -r))
        t.append(sim.time)
        fts.append(abs(sim.forces()[0][0]))
    t, u = np.array(t), np.array(u)
    s = np.sign(u)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    tz = t[idx] + (t[idx + 1] - t[idx]) * u[idx] / (u[idx] - u[idx + 1])
    half = np.diff(tz)
    return 2.0 * half.mean(), half, max(fts), p, m


@pytest.mark.parametrize("blocked", [True, False], ids=["rotations_blocked", "free_sphere"])
def test_tangential_spring_oscillates_at_the_analytic_frequency(blocked):
    period, half, ft_max, p, m = _tangential_period(blocked)
    kt = p.wall[1].kt
    assert kt == pytest.approx(2.0 / 7.0 * p.wall[1].kn, rel=1e-12)
    # effective tangential inertia at the contact point: 1/m_t = 1/m + r²/I, I = 2/5 m r²
    m_t = m if blocked else m / (1.0 + 2.5)
    expected = 2.0 * math.pi / math.sqrt(kt / m_t)
    assert period == pytest.approx(expected, rel=2e-3)
    assert np.std(half) / half.mean() < 5e-3           # a clean, undamped oscillation
    assert len(half) >= 6
    assert ft_max < 0.5 * p.wall[1].mu * m * G          # it never slid
    if not blocked:  # k_t = 2/7 k_n makes the tangential and normal frequencies equal
        assert period == pytest.approx(2.0 * math.pi / math.sqrt(p.wall[1].kn / m), rel=2e-3)


# ------------------------------------------------------------------------------------
# history across neighbour-list rebuilds

def _tilted_pile(law, rebuild_every=20, steps=20000, alpha_deg=10.0):
    """Three d grains on the plate z = 0 (just apart) and a fourth resting on them, rotations
    blocked, gravity tilted by α from the plate normal (tan α = 0.18 < μ = 0.3). Every grain–grain contact of
    the top grain lives in the Verlet list, whose slots are rebuilt (and the grains re-sorted)
    every `rebuild_every` steps. Returns the top grain's largest displacement from where it
    was after the spring loaded [m] and the number of list builds."""
    r = D / 2
    a = math.radians(alpha_deg)
    # rotations blocked: without rolling resistance a sphere on a tilted plane rolls away
    # whatever the tangential law
    p = plate_only(params(law, dt=2e-6, block_rotations=True),
                   (G * math.sin(a), 0.0, -G * math.cos(a)))
    p.skin = 0.05 * D
    # the top grain wedges the base apart (0.24 m g outwards per base grain) on top of the
    # tilt: a plate μ of 0.6 holds the base, the grain–grain contacts keep μ = 0.3
    ws = p.wall
    ws[1].mu = 0.6
    p.wall = ws
    sim = E.Simulation(p)
    s = 2 * r * 1.001                      # base triangle, side just above d
    base = np.array([[0.0, 0.0], [s, 0.0], [s / 2, s * math.sqrt(3) / 2]])
    c = base.mean(axis=0)
    h = math.sqrt((2 * r) ** 2 - (s / math.sqrt(3)) ** 2)
    pos = np.array([[x, y, r] for x, y in base] + [[c[0], c[1], r + h]])   # all just touching
    sim.add_particles(pos, np.full(4, r), np.zeros(4, np.uint8))
    sim.step(3000)                         # load the springs (and let the normal bounce damp)
    x0 = sim.positions()[3].copy()
    builds0 = sim.diagnostics()["rebuilds"]
    worst = 0.0
    for _ in range(steps // rebuild_every):
        sim.request_rebuild()
        sim.step(rebuild_every)
        worst = max(worst, float(np.linalg.norm(sim.positions()[3] - x0)))
    return worst, sim.diagnostics()["rebuilds"] - builds0, sim


def test_history_survives_neighbour_list_rebuilds():
    worst, builds, sim = _tilted_pile("spring_slider")
    assert builds >= 1000
    assert len(sim.contact_pairs()) == 3   # the top grain rests on the three base grains
    # elastic: the springs hold m g sin α at k_t ξ; ξ ~ 1e-8 m. A reset spring would slip
    # by about ξ at every rebuild: ~1e-5 m over 1000 rebuilds.
    assert worst < 2e-7


def test_history_free_law_creeps_on_the_same_tilted_pile():
    """The control: the paper's regularized Coulomb law has no static friction; the pile
    creeps, so the test above is sensitive to a lost history."""
    worst, builds, _ = _tilted_pile("regularized_coulomb", steps=10000)
    assert worst > 1e-6


# ------------------------------------------------------------------------------------
# determinism

def test_spring_slider_drum_is_bit_identical_on_1_and_2_threads():
    cfg = RunConfig({"drum": {"R_over_d": 6, "L_over_d": 3, "omega": 0.8},
                     "time": {"stiffness": 0.01},
                     "contact": {"tangential": "spring_slider"}})
    runs = []
    for threads in (1, 2):
        eng = NativeEngine(cfg, threads)
        eng.fill(3)
        eng.advance(0.1)
        eng.set_omega(0.8)
        eng.advance(0.1)   # short: 2 threads on a tiny drum are barrier-bound on a busy machine
        d = eng.diagnostics()
        runs.append((eng.positions(), eng.velocities(), d["rebuilds"], d["contacts"]))
    (p1, v1, b1, c1), (p2, v2, b2, c2) = runs
    assert b1 == b2 and b1 > 10 and c1 == c2 and c1 > len(p1)
    assert np.array_equal(p1, p2) and np.array_equal(v1, v2)


# ------------------------------------------------------------------------------------
# the native side of the YADE comparison uses validate's own set-ups

def test_native_checks_are_validates_setups():
    """yade_checks.native_collide / native_slide with the paper's law give validate's numbers
    bit for bit (the same set-ups); head-on, the spring–slider changes nothing (no
    tangential motion)."""
    from drumdem.backends.yade_checks import native_collide, native_slide

    for pair in ("dd", "swall"):
        ref = V.collide(pair, True)
        assert native_collide(pair, True, tangential="regularized_coulomb") == ref
        ss = native_collide(pair, True, tangential="spring_slider")
        assert ss["restitution"] == ref["restitution"] and ss["contact_time"] == ref["contact_time"]
    ref = V.slide("plate")
    assert native_slide("plate", tangential="regularized_coulomb")["accel"] == ref["accel"]
    assert V._params().tangential == E.TangentialLaw.regularized_coulomb   # restored
