"""A new wall type is one class plus its test: the core (a coaxial inner cylinder turning with
the drum, yade-ext/include/drumdem/Walls.h `CylinderOutside`, SimParams.core_radius).

Off by default (core_radius = 0: not in the wall list, nothing evaluated; the engine
fingerprints of the runs in flight are unchanged, scripts/check_fingerprints.py). Its physics
against analytic values, from the same contact law as every wall:
- a grain at rest on top of the core carries its weight: F_n = m g, overlap δ = m g / k_n;
- on a spinning core (Ω ẑ, surface speed Ω a ≫ the grain's) with the grain's rotation blocked,
  the contact slides and drags the grain along the tangent at μ g: v_x = −μ g t at the top;
- a grain centre inside the core counts as outside the drum (the run guard's rule).
"""
import math

import numpy as np
import pytest

from drumdem import _drumdem as E
from drumdem.config import RunConfig


def core_drum(core_over_d=3.0, omega=0.0):
    cfg = RunConfig({})
    p = cfg.sim_params(threads=1)
    d = cfg.d
    p.radius, p.length, p.omega = 10 * d, 4 * d, omega
    p.core_radius = core_over_d * d
    return cfg, p


def test_core_is_off_by_default():
    assert E.SimParams().core_radius == 0.0
    assert RunConfig({}).sim_params(threads=1).core_radius == 0.0


def test_core_radius_is_checked():
    _, p = core_drum()
    p.core_radius = p.radius
    with pytest.raises(ValueError, match="core radius"):
        E.Simulation(p)
    _, p = core_drum()
    p.tangential = E.TangentialLaw.spring_slider
    with pytest.raises(ValueError, match="regularized Coulomb"):
        E.Simulation(p)


def resting_grain():
    cfg, p = core_drum()
    sim = E.Simulation(p)
    r = cfg.d / 2
    a = p.core_radius
    sim.add_particles(np.array([[0.0, a + r, p.length / 2]]), np.array([r]), np.array([0], np.uint8), None)
    sim.advance(0.1)  # the contact's damping settles it in a few ms
    return cfg, p, sim, r, a


def test_grain_resting_on_the_core_carries_its_weight():
    cfg, p, sim, r, a = resting_grain()
    m = cfg.masses()[0]
    g = -p.gravity[1]
    kn = p.wall[0].kn
    rows = sim.contacts()
    assert rows.shape[0] == 1 and rows[0, 1] == -1  # one contact, on the core (cylinder's constants)
    assert rows[0, 2] == pytest.approx(m * g, rel=1e-9)
    x, y, _ = sim.positions()[0]
    assert abs(x) < 1e-15
    delta = a + r - math.hypot(x, y)
    assert delta == pytest.approx(m * g / kn, rel=1e-6)
    assert np.abs(sim.velocities()).max() < 1e-9


def test_spinning_core_drags_a_sliding_grain_at_mu_g():
    cfg, p, sim, r, a = resting_grain()
    omega = 10.0  # surface speed Ω a ≈ 0.12 m/s, the grain reaches ~3e-3 m/s: sliding all along
    p.omega = omega
    p.block_rotations = True
    sim.params = p
    t = 1e-3
    sim.advance(t)
    mu, g = p.wall[0].mu, -p.gravity[1]
    vx = sim.velocities()[0, 0]
    # the core's surface at the top moves along −x (Ω ẑ × (0, a)): friction pulls the grain that way
    assert vx == pytest.approx(-mu * g * t, rel=2e-3)
    rows = sim.contacts()
    assert rows[0, 9] == 1.0  # on the Coulomb cap


def test_centre_inside_the_core_is_outside_the_drum():
    cfg, p = core_drum()
    sim = E.Simulation(p)
    r = cfg.d / 2
    sim.add_particles(np.array([[0.5 * p.core_radius, 0.0, p.length / 2], [0.0, p.core_radius + 2 * r, p.length / 2]]),
                      np.array([r, r]), np.array([0, 0], np.uint8), None)
    h = sim.health()
    assert h["outside"] == 1 and h["first_outside"] == 0
    assert sim.diagnostics()["outside"] == 1
