"""The grains' memory order (Simulation.grain_order) changes only the order of the force sums.

Two orders started from one state agree to round-off step by step (they then drift apart
as any two round-offs of a chaotic flow do, which is why a checkpoint carries its order);
a checkpoint written before the order was recorded continues, bit for bit, in the z-major
order it was made in; the fingerprint that guards a resume depends on the order."""
import numpy as np
import pytest

from drumdem.engine import NativeEngine

from _shared import turning_drum


def _turning_drum(periodic=False):
    return turning_drum("order", 3, periodic)


@pytest.fixture(scope="module")
def drum():
    return _turning_drum()


def _copy(cfg, state, order=None, threads=1):
    e = NativeEngine(cfg, threads)
    e.set_omega(cfg["drum"]["omega"])
    e.restore(state)
    if order is not None:
        e.sim.grain_order = order
    return e


@pytest.fixture(scope="module")
def periodic_drum():
    return _turning_drum(periodic=True)


@pytest.mark.parametrize("which", ["plates", "periodic"])
def test_two_orders_agree_to_round_off(which, request):
    cfg, eng = request.getfixturevalue("drum" if which == "plates" else "periodic_drum")
    st = eng.state()
    a, b = _copy(cfg, st, 0), _copy(cfg, st, 1)
    a.step(1)
    b.step(1)
    # the memory order really differs (else the test compares a run with itself) ...
    assert not np.array_equal(a.state()["id"], b.state()["id"])
    d = cfg.d
    for n in (1, 20, 200):
        if n > 1:
            a.step(n - 1)
            b.step(n - 1)
        dx = np.abs(a.positions() - b.positions()).max()
        dv = np.abs(a.velocities() - b.velocities()).max()
        # ... and the grains are where round-off puts them: 1e-15 of the drum's size per step,
        # amplified at most a few-fold per step by the contacts, far below any physical scale
        assert dx < 1e-10 * d, (n, dx)
        assert dv < 1e-7 * np.sqrt(9.81 * d), (n, dv)
    assert a.steps == b.steps and a.time == b.time


def test_the_order_is_kept_through_a_checkpoint(drum):
    cfg, eng = drum
    st = eng.state()
    assert int(st["grain_order"][0]) == eng.sim.grain_order == 1  # a fresh engine's order
    for order in (0, 1):
        a = _copy(cfg, st, order)
        a.step(30)
        b = _copy(cfg, a.state())
        assert b.sim.grain_order == order
        a.step(300)
        b.step(300)
        assert np.array_equal(a.positions(), b.positions()) and np.array_equal(a.velocities(), b.velocities())


def test_a_checkpoint_without_an_order_continues_z_major(drum):
    cfg, eng = drum
    a = _copy(cfg, eng.state(), 0)
    a.step(30)
    old = {k: v for k, v in a.state().items() if k != "grain_order"}  # as written before
    b = _copy(cfg, old)
    assert b.sim.grain_order == 0
    a.step(300)
    b.step(300)
    assert np.array_equal(a.positions(), b.positions())


@pytest.mark.parametrize("bad", [[2.0], [-1.0], [0.5], [0.0, 1.0], [np.nan]])
def test_a_bad_order_in_a_checkpoint_is_refused(drum, bad):
    cfg, eng = drum
    st = eng.state()
    st["grain_order"] = np.array(bad)
    with pytest.raises(ValueError, match="grain_order"):
        _copy(cfg, st)
    with pytest.raises(ValueError, match="grain order"):
        eng.sim.grain_order = 2


def test_the_fingerprint_depends_on_the_order(drum):
    cfg, eng = drum
    st = eng.state()
    fresh = eng.fingerprint()
    assert eng.fingerprint(st) == fresh                       # this state continues in order 1
    legacy = {k: v for k, v in st.items() if k != "grain_order"}
    assert eng.fingerprint(legacy) == eng.fingerprint({"grain_order": [0]}) != fresh
