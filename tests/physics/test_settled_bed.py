"""A settled half-filled bed at the paper's stiffness (docs/physics.md, protocol): every grain
inside the drum, the measured fill fraction within 0.05 of the request, and no overlap
above 1 % of d at s = 1."""
import numpy as np
import pytest

from drumdem.config import G, RunConfig
from drumdem.engine import NativeEngine
from drumdem.measure import measured_fill_fraction


@pytest.fixture(scope="module")
def settled():
    cfg = RunConfig({"drum": {"R_over_d": 8, "L_over_d": 4, "omega": 0.0}, "time": {"stiffness": 1.0}})
    eng = NativeEngine(cfg, threads=1)
    eng.fill(seed=3)
    limit = cfg["protocol"]["settle_ke"] * cfg.masses()[0] * G * cfg.d
    t = 0.0
    while eng.diagnostics()["kinetic_energy"] / eng.n >= limit:
        assert t < 5.0, "the bed did not settle within 5 s"
        eng.advance(0.02)
        t += 0.02
    return cfg, eng


def test_every_grain_inside(settled):
    cfg, eng = settled
    p, r = eng.positions(), eng.radii()
    rho = np.hypot(p[:, 0], p[:, 1])
    assert eng.diagnostics()["outside"] == 0
    # centres inside, and no grain deeper into a wall than 1 % of d
    assert np.all(rho + r - cfg.R < 0.01 * cfg.d)
    assert np.all(p[:, 2] - r > -0.01 * cfg.d) and np.all(p[:, 2] + r - cfg.L < 0.01 * cfg.d)


def test_fill_fraction(settled):
    cfg, eng = settled
    ff = measured_fill_fraction(eng.positions(), eng.radii(), cfg.R, cfg.L,
                                bulk_solid_fraction=cfg["drum"]["bulk_fraction"])
    assert abs(ff.value - cfg["drum"]["fill"]) < 0.05, ff
    assert eng.n == cfg.grain_count()


def test_overlaps_small_at_paper_stiffness(settled):
    cfg, eng = settled
    d = eng.diagnostics()
    assert d["max_overlap"] < 0.01 * cfg.d
