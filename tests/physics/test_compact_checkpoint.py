"""The compact checkpoint (NativeEngine.state(compact=True), Simulation::saveState): the state
half a kick into the next step — velocities v + (dt/2) F/m and spins ω + (dt/2) T/I computed
as that step's first half kick computes them — without forces and torques. Restored, the
next step drifts, evaluates the forces and kicks: the trajectory is the uninterrupted one bit
for bit, whenever the checkpoint is taken (also on the step of a list rebuild), at any thread
count, with plates or periodic, and again through a second checkpoint taken before a step."""
import numpy as np
import pytest

from drumdem.engine import NativeEngine

from _shared import turning_drum

FORCE_KEYS = {"fx", "fy", "fz", "tx", "ty", "tz"}


def _turning_drum(periodic=False):
    cfg, eng = turning_drum("compact", 5, periodic, flow_steps=1500)
    return cfg, eng.state()


@pytest.fixture(scope="module", params=["plates", "periodic"])
def drum(request):
    return _turning_drum(periodic=request.param == "periodic")


def _engine(cfg, state, threads=1):
    e = NativeEngine(cfg, threads)
    e.set_omega(cfg["drum"]["omega"])
    e.restore(state)
    e.set_omega(cfg["drum"]["omega"])
    return e


def _stepped(cfg, state, n, threads=1):
    """A new engine on ``state``, ``n`` steps on."""
    e = _engine(cfg, state, threads)
    e.step(n)
    return e


def _same(a, b):
    return (np.array_equal(a.positions(), b.positions()) and np.array_equal(a.velocities(), b.velocities())
            and np.array_equal(a.angular_velocities(), b.angular_velocities()))


def test_compact_state_has_no_forces_and_is_smaller(drum):
    cfg, st = drum
    e = _engine(cfg, st)
    full, compact = e.state(), e.state(compact=True)
    assert FORCE_KEYS <= set(full) and not FORCE_KEYS & set(compact)
    assert compact["half_kicked"][0] == 1.0 and "half_kicked" not in full
    per_grain = sum(v.size for k, v in compact.items() if v.size == len(e.positions()))
    full_per_grain = sum(v.size for k, v in full.items() if v.size == len(e.positions()))
    assert full_per_grain - per_grain == 6 * len(e.positions())   # the forces and torques
    assert not np.array_equal(compact["vx"], full["vx"])          # half a kick ahead
    assert np.array_equal(compact["x"], full["x"])


@pytest.mark.parametrize("k", [1, 17, 50, 51, 99])
def test_resumed_from_a_compact_checkpoint_continues_bit_for_bit(drum, k):
    cfg, st = drum
    straight = _stepped(cfg, st, k + 120)
    a = _stepped(cfg, st, k)
    b = _engine(cfg, a.state(compact=True))
    for _ in range(10):      # in chunks, as a run samples: each step() call continues the last
        b.step(12)
    assert _same(straight, b)


def test_two_threads_and_a_second_checkpoint_before_stepping(drum):
    cfg, st = drum
    straight = _stepped(cfg, st, 200)
    a = _stepped(cfg, st, 60, threads=2)
    b = _engine(cfg, a.state(compact=True), threads=2)
    b.diagnostics()                      # read-only for the trajectory, even half a kick ahead
    c = _engine(cfg, b.state(compact=True))   # saved again before any step: the same state
    assert all(np.array_equal(v, b.state(compact=True)[k]) for k, v in c.state(compact=True).items())
    c.step(40)
    d = _engine(cfg, c.state(compact=True))   # a second compact checkpoint, after steps
    d.step(50)
    d.step(50)
    assert _same(straight, d)


def test_full_checkpoints_still_continue_bit_for_bit(drum):
    """The end-of-step state with forces (format 2, the runs started before): unchanged."""
    cfg, st = drum
    straight = _stepped(cfg, st, 150)
    a = _stepped(cfg, st, 40)
    b = _engine(cfg, a.state())
    b.step(110)
    assert _same(straight, b)


def test_a_bad_half_kicked_flag_is_refused(drum):
    cfg, st = drum
    e = _engine(cfg, st)
    bad = {**e.state(compact=True), "half_kicked": np.array([0.5])}
    with pytest.raises(ValueError, match="half_kicked"):
        _engine(cfg, bad)



def test_a_chunk_ending_on_a_rebuild_stores_its_list_for_free_and_continues_bit_for_bit(drum, tmp_path):
    """advance_with_final_rebuild (a run's chunk when its state says rebuild_at_samples): the
    same number of steps as advance, the last one rebuilding the list, so the compact state
    at its end has list-build positions equal to its positions (x0 XOR x: zero bytes, which
    the packed checkpoint stores in next to nothing) and a checkpoint taken there resumes bit
    for bit. The list is complete either way: only the order of the force sums changes, so
    the positions stay within round-off of the plain chunk's."""
    from drumdem import checkpoint_file

    cfg, st = drum
    a, plain = _engine(cfg, st), _engine(cfg, st)
    sample_dt = 37.4 * a.dt
    n0 = a.steps
    a.advance_with_final_rebuild(sample_dt)
    plain.advance(sample_dt)
    assert a.steps - n0 == plain.steps - n0 == 37        # llround(37.4), as advance counts
    compact = a.state(compact=True)
    for c in "xyz":
        assert np.array_equal(compact[c + "0"], compact[c]), c
    assert np.allclose(a.positions(), plain.positions(), rtol=0, atol=1e-9 * cfg.d)
    # the checkpoint with its list-build positions is hardly larger than one without them
    arrays = {f"engine_{k}": v for k, v in compact.items()}
    checkpoint_file.write(tmp_path / "with.npz", arrays)
    checkpoint_file.write(tmp_path / "without.npz", {k: v for k, v in arrays.items()
                                                      if k not in ("engine_x0", "engine_y0", "engine_z0")})
    grew = (tmp_path / "with.npz").stat().st_size - (tmp_path / "without.npz").stat().st_size
    assert grew < 0.01 * (tmp_path / "without.npz").stat().st_size + 1000, grew
    # and the checkpoint continues bit for bit, chunk by chunk as the run advances
    b = _engine(cfg, compact)
    for _ in range(3):
        a.advance_with_final_rebuild(sample_dt)
        b.advance_with_final_rebuild(sample_dt)
    assert _same(a, b)
