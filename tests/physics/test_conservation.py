"""Conservation and determinism (docs/physics.md, time integration; docs/commands.md; STYLE: the result must not depend on the
thread count)."""
import numpy as np
import pytest

from drumdem import _drumdem
from drumdem import validate as V

from _shared import free_params


def test_energy_drift_of_a_frictionless_undamped_packing():
    # 1e5 steps at dt = t_c,min/50 (about 4 s here, so it stays in the default set).
    rec = V.check_energy_drift(steps=100_000)
    assert rec["name"] == "energy_drift" and rec["steps"] == 100_000
    ss = _drumdem.ContactParams()
    assert rec["dt"] == pytest.approx(ss.contact_time(V.pair_mass("ss")) / 50, rel=1e-12)
    assert rec["contacts_kept"] > 0.9          # the packing stayed dense
    assert rec["measured"] < 1e-5
    # velocity Verlet: E fluctuates at O((ω dt)²) of the vibrational energy (≈ 2 K0 at
    # equipartition), with ω dt ≤ π/50 for the stiffest pair (small–small)
    assert rec["peak_to_peak"] < (np.pi / 50) ** 2 * 2 * rec["kinetic_fraction"]
    assert rec["pass"]


@pytest.mark.slow
def test_energy_error_is_the_integrators_and_shrinks_with_dt():
    # Same physical time at dt/2: a secular change from a missed or wrong force would stay,
    # an integration error falls (as dt², or faster).
    coarse = V.energy_run(steps=100_000, dt_fraction=50, packing_seed=2)
    fine = V.energy_run(steps=200_000, dt_fraction=100, packing_seed=2)
    assert coarse["drift"] < 1e-5
    assert fine["drift"] < 0.5 * coarse["drift"] or fine["drift"] < 1e-7
    assert fine["peak_to_peak"] < 0.5 * coarse["peak_to_peak"]


def _cluster_sim(law="regularized_coulomb", threads=1, seed=1):
    """The dense packing with its walls removed, friction and damping on (paper constants),
    no gravity, random velocities and spins: it expands, with many frictional contacts."""
    radius, length, pos, radii, kinds = V.dense_packing()
    p = free_params(threads=threads, tangential=getattr(_drumdem.TangentialLaw, law))
    sim = _drumdem.Simulation(p)
    rng = np.random.default_rng(seed)
    sim.add_particles(pos, radii, kinds, rng.normal(0, 0.1, pos.shape))
    sim.set_angular_velocities(rng.normal(0, 30.0, pos.shape))
    return sim


@pytest.mark.parametrize("law", ["regularized_coulomb", "spring_slider"])
def test_linear_momentum_is_conserved_without_walls_and_gravity(law):
    sim = _cluster_sim(law)
    m = sim.masses()[:, None]
    scale = float(np.sum(m * np.linalg.norm(sim.velocities(), axis=1)[:, None]))
    p0 = np.sum(m * sim.velocities(), axis=0)
    w0 = sim.angular_velocities().copy()
    assert sim.diagnostics()["grain_contacts"] > len(sim)
    for _ in range(4):
        sim.step(500)
        p = np.sum(m * sim.velocities(), axis=0)
        assert np.linalg.norm(p - p0) < 1e-12 * scale
        np.testing.assert_allclose(sim.diagnostics()["momentum"], p, rtol=0, atol=1e-14 * scale)
    assert np.abs(sim.angular_velocities() - w0).max() > 1.0   # friction did act


def _drum_sim(law, threads, n=2000, seed=4):
    """A rotating closed drum with gravity and a random, overlapping cloud of grains at a
    softened stiffness: many contacts, wall contacts, rebuilds and re-sorts within a few
    hundred steps."""
    rng = np.random.default_rng(seed)
    p = _drumdem.SimParams()
    p.radius, p.length = 10 * V.D, 6 * V.D
    p.omega = 2.0
    p.threads = threads
    p.tangential = getattr(_drumdem.TangentialLaw, law)
    for which in ("grain", "wall"):
        cs = getattr(p, which)
        for c in cs:
            c.kn, c.kt = 400.0, 400.0 * 2 / 7
        setattr(p, which, cs)
    p.dt = 1e-5
    kinds = (np.arange(n) % 2).astype(np.uint8)
    radii = np.where(kinds == 0, V.D / 2, 0.4 * V.D)
    rho = (p.radius - radii) * np.sqrt(rng.uniform(size=n))
    th = rng.uniform(0, 2 * np.pi, n)
    pos = np.column_stack([rho * np.cos(th), rho * np.sin(th), rng.uniform(radii, p.length - radii)])
    sim = _drumdem.Simulation(p)
    sim.add_particles(pos, radii, kinds, rng.normal(0, 0.2, (n, 3)))
    sim.set_angular_velocities(rng.normal(0, 20.0, (n, 3)))
    return sim


def _run(law, threads, steps=300):
    sim = _drum_sim(law, threads)
    sim.step(steps)
    return sim


@pytest.mark.parametrize("law", ["regularized_coulomb", "spring_slider"])
def test_same_input_gives_bit_identical_results(law):
    a, b = _run(law, 1), _run(law, 1)
    assert a.diagnostics()["rebuilds"] > 2 and a.diagnostics()["contacts"] > 1000
    for get in ("positions", "velocities", "angular_velocities"):
        assert np.array_equal(getattr(a, get)(), getattr(b, get)())


@pytest.mark.parametrize("law", ["regularized_coulomb", "spring_slider"])
def test_one_and_two_threads_give_bit_identical_results(law):
    a, b = _run(law, 1), _run(law, 2)
    for get in ("positions", "velocities", "angular_velocities", "forces", "torques"):
        assert np.array_equal(getattr(a, get)(), getattr(b, get)())
    da, db = a.diagnostics(), b.diagnostics()
    for k in ("kinetic_energy", "elastic_energy", "contacts", "rebuilds", "momentum"):
        assert da[k] == db[k]
