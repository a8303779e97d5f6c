"""Measurements as objects (drumdem.measurements): the default ones keep checkpoint format 2's
keys; a new one (PlateMobilisation, the friction mobilisation |F_t|/(μ F_n) of grain–plate
contacts per x bin) is one class, checkpointed and written like the others."""
import io

import numpy as np
import pytest

from drumdem.config import RunConfig
from drumdem.measurements import (SERIES_KEYS, CheckpointFieldError, PlateMobilisation, Sample,
                                  SeriesMeasurement)
from drumdem.protocol import DrumRun

from _shared import TINY_TOML

TINY = str(TINY_TOML)


def _contacts(rows):
    """Rows of Simulation.contacts(): id_i, id_j, F_n, F_t[3], v_t[3], sliding."""
    return np.array(rows, dtype=float).reshape(-1, 10)


def test_plate_mobilisation_bins_grain_plate_contacts_only():
    m = PlateMobilisation(R=1.0, mu_plate=0.5, bin_width=0.5)   # bins [-1,-.5) [-.5,0) [0,.5) [.5,1]
    pos = np.array([[-0.8, 0, 0], [0.2, 0, 0], [0.3, 0, 0], [0.9, 0, 0]])
    c = _contacts([
        [0, -2, 2.0, 0.5, 0.0, 0.0, 0, 0, 0, 0],   # plate z=0: |F_t|/(μ F_n) = 0.5
        [1, -3, 1.0, 0.0, 0.3, 0.4, 0, 0, 0, 1],   # plate z=L, sliding: 0.5/0.5 = 1
        [2, -2, 1.0, 0.0, 0.0, 0.25, 0, 0, 0, 0],  # 0.5
        [2, -1, 1.0, 0.5, 0.0, 0.0, 0, 0, 0, 1],   # cylinder: not counted
        [1, 3, 1.0, 0.5, 0.0, 0.0, 0, 0, 0, 1],    # grain–grain: not counted
        [3, -2, 0.0, 0.0, 0.0, 0.0, 0, 0, 0, 0],   # F_n = 0 (clipped): no mobilisation
    ])
    m.add(c, pos)
    assert m.frames == 1
    assert m.count.tolist() == [1, 0, 2, 0]
    assert m.mean[0] == pytest.approx(0.5) and m.mean[2] == pytest.approx(0.75)
    assert np.isnan(m.mean[1]) and np.isnan(m.std[0])
    assert m.std[2] == pytest.approx(np.std([1.0, 0.5], ddof=1))
    assert m.sliding_fraction[2] == pytest.approx(0.5) and m.sliding_fraction[0] == 0.0


def test_measurement_state_goes_through_a_checkpoint_unchanged(tmp_path):
    m = PlateMobilisation(R=1.0, mu_plate=0.3, bin_width=0.25)
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1, 1, (20, 3))
    rows = [[i, -2 - (i % 2), 1 + rng.random(), *rng.normal(0, 0.1, 3), 0, 0, 0, i % 3 == 0] for i in range(20)]
    m.add(_contacts(rows), pos)
    s = SeriesMeasurement(period=2.0)
    s.accumulate(Sample(None, -1, 0.5, pos, None, None, {k: 1.0 for k in SERIES_KEYS[1:]}))
    arrays = {}
    m.save(arrays)
    s.save(arrays)
    assert set(arrays) >= {"measure_plate_mobilisation.n", "measure_plate_mobilisation.1", "series"}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    buf.seek(0)
    m2, s2 = PlateMobilisation(R=1.0, mu_plate=0.3, bin_width=0.25), SeriesMeasurement(period=2.0)
    with np.load(buf, allow_pickle=False) as z:
        m2.load(z)
        s2.load(z)
    for a, b in zip(m.state(), m2.state()):
        assert np.array_equal(a, b)
    assert np.array_equal(s.array(), s2.array())
    with pytest.raises(CheckpointFieldError):
        PlateMobilisation(R=1.0, mu_plate=0.3, bin_width=0.5).restore(m.state())


def test_a_run_with_the_plate_mobilisation_writes_it_and_keeps_the_default_outputs(tmp_path):
    """A tiny run with the extra measurement: plate_mobilisation.csv beside the usual files;
    the mobilisation is at most 1 (|F_t| ≤ μ F_n, Coulomb), sliding contacts are at 1, and
    the profile is the same as without it (a measurement only reads the state)."""
    cfg = RunConfig.from_file(TINY, [("protocol.window_rotations", 0.1), ("output.pictures", False),
                                     ("output.snapshots", 0)])
    rec = DrumRun(cfg, tmp_path / "with", threads=1, progress=False, log=lambda m: None,
                  measurements=lambda c: [PlateMobilisation.of(c)]).run()
    assert "plate_mobilisation.csv" in rec["files"]
    t = np.genfromtxt(tmp_path / "with" / "plate_mobilisation.csv", delimiter=",", names=True)
    assert t.dtype.names == ("x_over_R", "mobilisation", "mobilisation_std", "contacts", "sliding_fraction")
    has = t["contacts"] > 0
    assert has.sum() >= 5
    assert np.all(t["mobilisation"][has] <= 1 + 1e-9) and np.all(t["mobilisation"][has] >= 0)
    assert np.all((t["sliding_fraction"][has] >= 0) & (t["sliding_fraction"][has] <= 1))
    DrumRun(cfg, tmp_path / "without", threads=1, progress=False, log=lambda m: None).run()
    assert (tmp_path / "with" / "profile.csv").read_bytes() == (tmp_path / "without" / "profile.csv").read_bytes()
    assert not (tmp_path / "without" / "plate_mobilisation.csv").exists()
