"""The SIMD pair kernel against the one statement of the law (ContactLaw.h), bit for bit.

The flat pair pass (yade-ext/src/ForcesFlat.inc) writes normalForce and regularizedCoulomb
out by hand so that GCC vectorizes it; Simulation.check_kernel_against_law() evaluates the
forces with the kernel the CPU runs, then again slot by slot and grain by grain with the
ContactLaw.h inlines (and the walls stated plainly), and counts every per-slot result and
every grain's force and torque that differs in a single bit. The states here are random
overlapping grains of both kinds against the cylinder and both plates, with random
velocities and spins spanning the sticking (viscous) and sliding (Coulomb cap) branches, with
the slip cap lowering γ_t and without it, clipped and unclipped, closed and periodic; every
kernel path this CPU runs is checked.
"""
import numpy as np
import pytest

from drumdem import _drumdem as E
from drumdem.config import RunConfig


def random_state(seed, *, periodic=False, clip=True, slip_cap=True, dt_factor=1.0, n=400, core=0.0):
    cfg = RunConfig({"drum": {"periodic": periodic, "omega": 1.3}})
    p = cfg.sim_params(threads=1)
    d = cfg.d
    p.radius, p.length = 4 * d, 3 * d
    p.clip, p.slip_cap = clip, slip_cap
    p.core_radius = core * p.radius
    p.dt *= dt_factor   # a large dt makes the slip cap bind (γ_t,used < γ_t); forces only, no step
    # three walls of different constants, so a mix-up between them shows
    walls = []
    for k, w in enumerate(p.wall):
        walls.append(E.ContactParams(w.kn * (1 + 0.1 * k), w.gamma_n * (1 + 0.2 * k), w.gamma_t * (1 + 0.3 * k),
                                     0.2 + 0.15 * k, w.kt))
    p.wall = walls
    sim = E.Simulation(p)
    rng = np.random.default_rng(seed)
    kinds = rng.integers(0, 2, n).astype(np.uint8)
    D, Ds = cfg.diameters()
    radii = np.where(kinds == 0, D / 2, Ds / 2)
    # centres anywhere in the drum, some past the wall by up to 0.3 r: dense, overlapping
    rho = (p.radius) * np.sqrt(rng.uniform(0, 1, n)) + 0.3 * radii * rng.uniform(-1, 1, n)
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-0.3, 1.3, n) * radii + rng.uniform(0, 1, n) * (p.length - radii)
    xyz = np.stack([rho * np.cos(th), rho * np.sin(th), np.clip(z, 1e-9, p.length - 1e-9)], axis=1)
    # speeds from creeping to fast, so both branches of the law occur
    scale = 10.0 ** rng.uniform(-5, 1.5, (n, 1))
    vel = rng.normal(0, 1, (n, 3)) * scale
    sim.add_particles(xyz, radii, kinds, vel)
    sim.set_angular_velocities(rng.normal(0, 1, (n, 3)) * scale / radii[:, None])
    return sim


CASES = {
    "closed": {},
    "closed_slipcap_binding": {"dt_factor": 30.0},
    "closed_no_slipcap": {"slip_cap": False, "dt_factor": 30.0},
    "unclipped": {"clip": False},
    "periodic": {"periodic": True},
    "periodic_slipcap_binding": {"periodic": True, "dt_factor": 30.0},
    "core": {"core": 0.3},   # the inner cylinder (Walls.h CylinderOutside), counted with the cylinder
}


@pytest.mark.parametrize("name", list(CASES))
def test_kernel_is_contact_law_bit_for_bit(name):
    kw = CASES[name]
    before = E.kernel_isa()
    try:
        for isa in E.available_isas():
            E.set_kernel_isa(isa)
            for seed in (1, 2):
                sim = random_state(seed, **kw)
                r = sim.check_kernel_against_law()
                assert r["kernel_isa"] == isa
                assert r["mismatches"] == 0, (isa, seed, r["first_mismatch"])
                # coverage: every pair kind and every wall, sliding and sticking
                assert min(r["pair_sliding"]) > 0 and min(r["pair_sticking"]) > 0, r
                walls = (0,) if kw.get("periodic") else (0, 1, 2)
                for w in walls:
                    assert r["wall_sliding"][w] > 0 and r["wall_sticking"][w] > 0, (w, r)
                if not kw.get("clip", True):
                    assert r["pair_tensile"] > 0
    finally:
        E.set_kernel_isa(before)


def test_slip_cap_binds_in_the_binding_cases():
    sim = random_state(1, dt_factor=30.0)
    gt = sim.effective_gamma_t()
    p = sim.params
    assert gt["ss"] < p.grain[2].gamma_t and gt["s_cylinder"] < p.wall[0].gamma_t
    free = random_state(1, dt_factor=30.0, slip_cap=False).effective_gamma_t()
    assert free["ss"] == p.grain[2].gamma_t


def test_kernel_law_check_refuses_the_spring_slider():
    sim = random_state(1, n=50)
    p = sim.params
    p.tangential = E.TangentialLaw.spring_slider
    sim.params = p
    with pytest.raises(ValueError, match="regularized Coulomb"):
        sim.check_kernel_against_law()
