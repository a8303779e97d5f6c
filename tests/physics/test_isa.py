"""The portable build's run-time kernel choice (yade-ext/include/drumdem/Kernel.h).

The module says what it was built for and which pair-kernel path it runs, and run.json's
engine record carries both. Every path this CPU runs computes bit for bit alike: the
engine fingerprint (drumdem.engine.NativeEngine.fingerprint, the check a resumed run makes)
and a short run's state are identical whichever path is forced.
"""
import os
import subprocess
import sys

import numpy as np
import pytest

from drumdem import _drumdem as E
from drumdem.config import RunConfig
from drumdem.engine import NativeEngine

from _shared import ROOT as _ROOT

ROOT = str(_ROOT)


def test_module_reports_its_isa():
    assert E.build_isa() in ("x86-64", "native")
    isas = E.available_isas()
    assert isas and E.kernel_isa() in isas
    if E.build_isa() == "x86-64":
        assert isas[-1] == "default"  # the baseline path always runs
        assert set(isas) <= {"avx512", "avx2", "default"}
    info = NativeEngine(RunConfig({}), threads=1).info()
    assert info["kernel_isa"] == E.kernel_isa() and info["build_isa"] == E.build_isa()


def test_unknown_or_unrunnable_isa_is_refused():
    with pytest.raises(ValueError, match="unknown kernel ISA"):
        E.set_kernel_isa("sse9")


CONFIGS = [
    {},                                                    # closed drum, frictional plates
    {"drum": {"periodic": True, "omega": 0.2}},            # the periodic kernel
    {"drum": {"omega": 1.2}, "walls": {"plates": {"mu": 0.0}}},
    {"time": {"stiffness": 0.1}},                          # the slip cap active
]


@pytest.mark.parametrize("raw", CONFIGS, ids=["closed", "periodic", "frictionless_plates", "s0.1"])
def test_fingerprint_identical_on_every_isa_path(raw):
    before = E.kernel_isa()
    try:
        prints = {}
        for isa in E.available_isas():
            E.set_kernel_isa(isa)
            prints[isa] = NativeEngine(RunConfig(raw), threads=1).fingerprint()
        assert len(set(prints.values())) == 1, prints
    finally:
        E.set_kernel_isa(before)


def _small_run(threads, periodic):
    """~300 grains thrown at each other in a small drum (the fingerprint's set-up), 1000 steps."""
    cfg = RunConfig({"drum": {"periodic": periodic, "omega": 0.5}})
    p = cfg.sim_params(threads=threads)
    p.radius, p.length = 5 * cfg.d, 4 * cfg.d
    sim = E.Simulation(p)
    kinds = (np.arange(300) % 2).astype(np.uint8)
    D, Ds = cfg.diameters()
    n = sim.insert_random(np.where(kinds == 0, D / 2, Ds / 2), kinds, 7, 2000, 0.0)
    sim.set_velocities(np.random.default_rng(7).normal(0.0, 0.3, (n, 3)))
    sim.step(1000)
    return np.concatenate([sim.positions().ravel(), sim.velocities().ravel(),
                           sim.angular_velocities().ravel(), sim.forces().ravel()])


@pytest.mark.parametrize("periodic", [False, True])
def test_two_threads_identical_on_every_isa_path(periodic):
    before = E.kernel_isa()
    states = {}
    try:
        for isa in E.available_isas():
            E.set_kernel_isa(isa)
            states[isa] = _small_run(2, periodic)
    finally:
        E.set_kernel_isa(before)
    ref = _small_run(1, periodic)
    for isa, s in states.items():
        assert np.array_equal(s.view(np.int64), ref.view(np.int64)), isa


@pytest.mark.skipif(E.build_isa() != "x86-64", reason="a -march=native build has one path")
def test_environment_variable_forces_the_path():
    code = "from drumdem import _drumdem as E; print(E.kernel_isa())"
    env = dict(os.environ, DRUMDEM_ISA="default", PYTHONPATH=os.path.join(ROOT, "python"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "default"
