"""The Engine interface (drumdem.engine.Engine): every backend implements it, the same way.

One conformance test parametrised over the native, YADE and LAMMPS engines on a tiny drum
(the YADE and LAMMPS cases skip where the program is not installed): the engine is an
Engine, fills the config's grains, advances in whole steps, turns, answers diagnostics()
and health() with the keys the run uses, round-trips its state, tells what it is, and
closes (twice, and as a context manager)."""
import os
import re

import numpy as np
import pytest

from drumdem import stages
from drumdem.config import RunConfig
from drumdem.engine import Engine, NativeEngine

from _shared import ROOT


def _have_yade():
    from drumdem.backends.yade import YADE_PY

    return os.path.isdir(YADE_PY)


def _have_lammps():
    try:
        from drumdem.backends.lammps import find_lmp

        find_lmp()
        return True
    except Exception:  # noqa: BLE001 - any reason: the program is not usable here
        return False


def tiny(backend):
    raw = {"run": {"name": f"conformance-{backend}", "seed": 2, "backend": backend},
           "drum": {"R_over_d": 5, "L_over_d": 2, "omega": 1.0},
           "time": {"stiffness": 0.01}}
    if backend == "yade":
        raw["contact"] = {"tangential": "spring_slider"}
    return RunConfig(raw)


def make(backend, cfg, tmp_path):
    if backend == "native":
        return NativeEngine(cfg, 1)
    if backend == "yade":
        from drumdem.backends.yade import YadeEngine

        return YadeEngine(cfg, 1)
    from drumdem.backends.lammps import LammpsEngine

    return LammpsEngine(cfg, 1, workdir=tmp_path / "lammps")


BACKENDS = [
    "native",
    pytest.param("yade", marks=pytest.mark.skipif(not _have_yade(), reason="stock YADE not installed")),
    pytest.param("lammps", marks=pytest.mark.skipif(not _have_lammps(), reason="LAMMPS (lmp) not installed")),
]


@pytest.mark.parametrize("backend", BACKENDS)
def test_engine_conformance(backend, tmp_path):
    cfg = tiny(backend)
    with make(backend, cfg, tmp_path) as eng:
        assert isinstance(eng, Engine)
        assert eng.n == 0 and eng.time == 0.0
        n = stages.fill(eng, cfg)
        assert n == eng.n == cfg.grain_count()
        for a in (eng.positions(), eng.velocities(), eng.angular_velocities()):
            assert a.shape == (n, 3) and np.isfinite(a).all()
        assert eng.radii().shape == (n,) and set(np.unique(eng.kinds())) <= {0, 1}
        assert eng.dt == pytest.approx(cfg.dt())
        # whole steps
        t0, s0 = eng.time, eng.steps
        eng.advance(10.4 * eng.dt)
        assert eng.steps - s0 == 10 and eng.time == pytest.approx(t0 + 10 * eng.dt)
        eng.step(3)
        assert eng.steps - s0 == 13
        # the settling stage and the drum turning
        settled, elapsed = stages.settle(eng, stages.settle_limit(cfg), 0.01, 0.03)
        assert elapsed <= 0.03 + 1e-12
        stages.spin(eng, cfg["drum"]["omega"])
        stages.rotate(eng, 0.002, 0, 2)
        d = eng.diagnostics()
        for k in ("kinetic_energy", "max_overlap", "max_overlap_seen", "contacts", "outside"):
            assert k in d, k
        assert d["outside"] == 0 and d["contacts"] > 0 and d["kinetic_energy"] > 0
        h = eng.health()
        for k in ("non_finite", "first_non_finite", "outside", "first_outside", "max_overlap_seen", "steps", "time"):
            assert k in h, k
        assert h["non_finite"] == 0 and h["outside"] == 0 and 0 <= h["max_overlap_seen"] < 0.2 * cfg.d
        eng.reset_max_overlap()
        info = eng.info()
        assert info["backend"] == backend and "threads" in info
        fp = eng.fingerprint()
        assert fp is None or isinstance(fp, str)
        # state round trip: a second engine restored from it holds the same grains
        st = eng.state()
        assert all(isinstance(v, np.ndarray) for v in st.values())
        with make(backend, cfg, tmp_path / "b") as other:
            other.restore(st)
            assert other.n == n
            assert np.allclose(other.positions(), eng.positions(), rtol=0, atol=1e-12)
            assert np.allclose(other.velocities(), eng.velocities(), rtol=0, atol=1e-12)
            assert other.time == pytest.approx(eng.time)
        if backend == "native":
            c = eng.contacts()
            assert c.ndim == 2 and c.shape[1] == 10 and len(c) > 0
        else:
            with pytest.raises(NotImplementedError):
                eng.contacts()
    eng.close()  # closing again is harmless


def test_an_incomplete_engine_cannot_be_made():
    class Half(Engine):
        def advance(self, t):
            pass

    with pytest.raises(TypeError):
        Half()


def test_no_caller_reaches_into_the_native_simulation():
    """Only drumdem/engine.py touches NativeEngine.sim; nothing probes for close()."""
    pkg = ROOT / "python" / "drumdem"
    for path in pkg.rglob("*.py"):
        if path.name == "engine.py":
            continue
        text = path.read_text()
        assert not re.search(r"\.sim\.\w|\.sim\b(?!\w)", text), path
        assert 'hasattr(eng, "close")' not in text and "hasattr(engine" not in text, path


def test_lammps_and_yade_share_the_external_engine_base():
    from drumdem.backends.base import ExternalEngine
    from drumdem.backends.lammps import LammpsEngine
    from drumdem.backends.lammps_cluster import ReplayEngine
    from drumdem.backends.yade import YadeEngine

    assert issubclass(YadeEngine, ExternalEngine) and issubclass(LammpsEngine, ExternalEngine)
    assert issubclass(ReplayEngine, Engine)
    # the fill loop is written once: no backend defines its own
    for cls in (YadeEngine, LammpsEngine, NativeEngine):
        assert "fill" not in vars(cls), cls
