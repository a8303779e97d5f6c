"""The checkpoint file's lossless packing (drumdem.checkpoint_file): every array comes back
with the identical bytes, a record that lies is refused, and on a real drum's state it
saves what it is there for. (A run resumed from a packed checkpoint continuing bit for bit
is the kill-and-resume tests' business: every checkpoint is written packed.)"""
from __future__ import annotations

import io
import json
import zlib

import numpy as np
import pytest

from drumdem import checkpoint_file as cf

from _shared import CHECKPOINT_IDS, COMMITTED_CHECKPOINTS


def drum_like_state(n=4000, seed=3) -> dict:
    """Arrays shaped like the engine's compact state: positions in a drum of radius 0.1 m,
    the list-build positions within half a 0.05 d skin of them, velocities, spins, radii of
    two sizes, ids (a permutation), and the odd values IEEE allows."""
    rng = np.random.default_rng(seed)
    d = 0.003
    x, y, z = rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.0, n), rng.uniform(0, 10 * d, n)
    arrays = {f"engine_{c}": v for c, v in zip("xyz", (x, y, z))}
    for c, v in zip("xyz", (x, y, z)):
        arrays[f"engine_{c}0"] = v + rng.uniform(-0.025 * d, 0.025 * d, n)
    for c in ("vx", "vy", "vz", "wx", "wy", "wz"):
        arrays[f"engine_{c}"] = rng.normal(0, 0.05, n)
    arrays["engine_vx"][:6] = [np.nan, -0.0, np.inf, -np.inf, 5e-324, np.frombuffer(
        np.uint64(0x7FF0000000000123).tobytes(), np.float64)[0]]   # a NaN with a payload
    arrays["engine_r"] = np.where(rng.random(n) < 0.5, d / 2, 0.4 * d)
    arrays["engine_id"] = rng.permutation(n).astype(np.float64)
    arrays["engine_count"] = np.arange(n, dtype=np.int64) * 3
    arrays["engine_wz"] = rng.normal(0, 0.05, 2 * n)[::2]         # a strided view, as a caller may pass
    arrays["engine_scalars"] = rng.random(9)                       # short: stored as it is
    arrays["engine_block"] = rng.random((40, 8))                   # 2-D: stored as it is
    arrays["meta"] = np.frombuffer(json.dumps({"phase": "spin"}).encode(), np.uint8)
    arrays["series"] = rng.random((30, 11))                        # not the engine's
    return arrays


def same(a, b) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def roundtrip(arrays, path):
    cf.write(path, arrays)
    return cf.read(path)


def test_every_array_comes_back_bit_for_bit(tmp_path):
    arrays = drum_like_state()
    back = roundtrip(arrays, tmp_path / "c.npz")
    assert set(back) == set(arrays)
    for k in arrays:
        assert same(arrays[k], back[k]), k
    with np.load(tmp_path / "c.npz", allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)      # data only
        record = json.loads(bytes(z["packing"]).decode())
    # the bulk is packed, the list-build positions against the current ones; the rest as it is
    assert {"engine_x", "engine_vy", "engine_x0", "engine_z0"} <= set(record)
    assert record["engine_x0"]["xor"] == "engine_x" and record["engine_vy"]["xor"] is None
    assert not {"engine_scalars", "engine_block", "meta", "series"} & set(record)
    assert cf.engine_arrays(cf.pack(arrays)).keys() == {k[len("engine_"):] for k in arrays if k.startswith("engine_")}


def test_packing_shrinks_the_engine_arrays(tmp_path):
    """Deflate over the packed arrays against deflate over the raw ones, on the synthetic
    state (whose positions are uniform noise: the gain is the shuffled exponents and the
    XOR'd list-build positions)."""
    arrays = drum_like_state(n=20000)
    packed, plain = tmp_path / "p.npz", tmp_path / "u.npz"
    cf.write(packed, arrays)
    cf.write(plain, arrays, packed=False)
    ratio = packed.stat().st_size / plain.stat().st_size
    assert ratio < 0.9, ratio


@pytest.mark.skipif(not COMMITTED_CHECKPOINTS, reason="no committed checkpoint")
@pytest.mark.parametrize("path", COMMITTED_CHECKPOINTS, ids=CHECKPOINT_IDS)
def test_committed_checkpoints_pack_losslessly_and_smaller(path):
    """Each checkpoint of a run in flight: pack -> unpack restores every array, and the
    packed archive deflates to at most 0.92 of the unpacked one (0.83-0.89 measured)."""
    try:
        arrays = cf.read(path)
    except FileNotFoundError:
        pytest.skip("the run completed since collection")
    unpacked = {k: v for k, v in arrays.items()}
    back = cf.unpack(cf.pack(unpacked))
    for k in unpacked:
        assert same(unpacked[k], back[k]), k
    sizes = []
    for packed in (True, False):
        buf = io.BytesIO()
        np.savez_compressed(buf, **(cf.pack(unpacked) if packed else unpacked))
        sizes.append(buf.tell())
    assert sizes[0] <= 0.92 * sizes[1], sizes


def _lie(arrays, key, **change):
    packed = cf.pack(arrays)
    record = json.loads(bytes(packed["packing"]).decode())
    if change.pop("drop", False):
        del packed[key]
    else:
        record[key].update(change)
    packed["packing"] = np.frombuffer(json.dumps(record).encode(), np.uint8)
    return packed


@pytest.mark.parametrize("key, change, word", [
    ("engine_vx", {"n": 3999}, "stored bytes"),
    ("engine_vx", {"dtype": "|O"}, "not understood"),
    ("engine_vx", {"layout": "zigzag"}, "not understood"),
    ("engine_vx", {"n": True}, "not understood"),
    ("engine_vx", {"drop": True}, "not understood"),
    ("engine_vx", {"xor": "engine_x"}, "not its reference"),
    ("engine_x0", {"xor": "engine_y"}, "not its reference"),
])
def test_a_record_that_lies_is_refused(key, change, word):
    with pytest.raises(ValueError, match=word):
        cf.unpack(_lie(drum_like_state(n=500), key, **change))


def test_a_record_that_is_not_json_is_refused():
    packed = cf.pack(drum_like_state(n=500))
    packed["packing"] = np.frombuffer(b"\xff\xfe[", np.uint8)
    with pytest.raises(ValueError, match="not JSON"):
        cf.unpack(packed)
    packed["packing"] = np.frombuffer(b"[1, 2]", np.uint8)
    with pytest.raises(ValueError, match="JSON object"):
        cf.unpack(packed)


def test_a_file_without_a_record_reads_as_it_is(tmp_path):
    """Checkpoints written before the packing (formats 2 and 3) are plain arrays."""
    arrays = drum_like_state(n=500)
    cf.write(tmp_path / "old.npz", arrays, packed=False)
    back = cf.read(tmp_path / "old.npz")
    assert all(same(arrays[k], back[k]) for k in arrays)
    with np.load(tmp_path / "old.npz") as z:
        assert "packing" not in z.files


def test_deflate_level_is_numpys():
    """pack() picks layouts with the level np.savez_compressed writes with (zlib's default):
    the sizes it compares are the sizes written."""
    data = np.random.default_rng(0).random(1000).tobytes()
    assert len(zlib.compress(data, cf._LEVEL)) == len(zlib.compress(data))
