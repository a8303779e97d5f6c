"""The Verlet list finds every contact (docs/physics.md, walls; docs/physics.md, time integration): ``contact_pairs()`` against a
brute-force O(N²) search for pairs with |x_i − x_j| < r_i + r_j, on random dense clouds
(overlaps allowed), in a closed drum and in an axially periodic one (minimum image along z,
period L), before and after motion."""
import numpy as np
import pytest

from drumdem import _drumdem
from drumdem import validate as V

N = 2000
D = V.D


def brute_force_pairs(x, r, period=None):
    """Set of (i, j), i < j, with distance < r_i + r_j (minimum image along z if periodic)."""
    pairs = set()
    n = len(r)
    for i in range(n - 1):
        d = x[i + 1:] - x[i]
        if period is not None:
            dz = d[:, 2]
            dz = np.where(dz > 0.5 * period, dz - period, dz)
            dz = np.where(dz < -0.5 * period, dz + period, dz)
            d[:, 2] = dz
        d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
        rs = r[i] + r[i + 1:]
        for j in np.nonzero(d2 < rs * rs)[0]:
            pairs.add((i, i + 1 + int(j)))
    return pairs


def engine_pairs(sim):
    cp = sim.contact_pairs()
    assert cp.ndim == 2 and cp.shape[1] == 2
    assert np.all(cp[:, 0] < cp[:, 1])
    pairs = {(int(a), int(b)) for a, b in cp}
    assert len(pairs) == len(cp)            # each contact once
    return pairs


def random_cloud(seed, radius, length, periodic, soft=False):
    rng = np.random.default_rng(seed)
    kinds = (rng.uniform(size=N) < 0.5).astype(np.uint8)
    radii = np.where(kinds == 0, D / 2, 0.4 * D)
    rho = (radius - radii) * np.sqrt(rng.uniform(size=N))
    th = rng.uniform(0, 2 * np.pi, N)
    z = rng.uniform(0, length, N) if periodic else rng.uniform(radii, length - radii)
    pos = np.column_stack([rho * np.cos(th), rho * np.sin(th), z])
    p = _drumdem.SimParams()
    p.radius, p.length = radius, length
    p.plates, p.periodic = (False, True) if periodic else (True, False)
    p.omega = 1.5
    if soft:  # softened so random overlaps do not explode
        for which in ("grain", "wall"):
            cs = getattr(p, which)
            for c in cs:
                c.kn = 400.0
            setattr(p, which, cs)
        p.dt = 1e-5
    sim = _drumdem.Simulation(p)
    sim.add_particles(pos, radii, kinds, rng.normal(0, 0.3, (N, 3)) if soft else None)
    return sim, radii


# (R, L) in d: a roomy drum (many cells along z) and short periodic ones with 2 and 3 cells
# along z, where the periodic neighbour scan must not visit a cell twice or miss one.
GEOMETRIES = [(8.0, 8.0), (14.0, 2.5), (12.0, 3.5)]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("periodic", [False, True], ids=["closed", "periodic"])
@pytest.mark.parametrize("geometry", GEOMETRIES, ids=lambda g: f"R{g[0]:g}d_L{g[1]:g}d")
def test_contact_pairs_match_brute_force(geometry, periodic, seed):
    radius, length = geometry[0] * D, geometry[1] * D
    sim, radii = random_cloud(seed, radius, length, periodic)
    expected = brute_force_pairs(sim.positions(), radii, length if periodic else None)
    assert len(expected) > N                 # dense: more contacts than grains
    if periodic:                             # and some contacts really cross z = 0 / z = L
        x = sim.positions()
        assert any(abs(x[i, 2] - x[j, 2]) > 0.5 * length for i, j in expected)
    assert engine_pairs(sim) == expected


@pytest.mark.parametrize("periodic", [False, True], ids=["closed", "periodic"])
def test_contact_pairs_match_brute_force_after_motion(periodic):
    radius, length = (8 * D, 8 * D) if not periodic else (14 * D, 2.5 * D)
    sim, radii = random_cloud(11, radius, length, periodic, soft=True)
    rebuilds = []
    for steps in (1, 9, 40, 150, 300):
        sim.step(steps)
        x = sim.positions()
        if periodic:
            assert np.all((x[:, 2] >= 0) & (x[:, 2] < length))
        assert engine_pairs(sim) == brute_force_pairs(x, radii, length if periodic else None)
        rebuilds.append(sim.diagnostics()["rebuilds"])
    # the checks fell both between and after list rebuilds, and grains really moved
    assert rebuilds[-1] > rebuilds[0] + 2
