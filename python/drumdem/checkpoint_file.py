"""The checkpoint file: one .npz of plain arrays and JSON (read with allow_pickle=False:
nothing in it can execute), written atomically, its engine arrays packed losslessly.

Why the packing: a long run's checkpoint is committed once per sitting and every version
stays in the repository's history, so its size is the repository's budget. The engine's
per-grain float64 arrays (positions, velocities, spins) are mostly mantissa noise, which
deflate hardly shrinks (0.91-0.97 of the raw bytes). Two reversible transforms give it the
structure it can use:

  * byte shuffle: the array's 8-byte values stored byte plane by byte plane (all first
    bytes, then all second bytes, ...), so the slowly varying sign/exponent bytes of
    neighbouring grains sit together;
  * XOR with a reference: the positions at the last Verlet-list build (x0, y0, z0) differ
    from the current ones (x, y, z) by less than half the skin, so the IEEE bit patterns
    share their sign, exponent and leading mantissa bits; x0 XOR x is mostly zero bytes.

Each array is stored in whichever of the plain and the packed layouts deflate makes
smaller (the grain radii and kinds, a few distinct values, compress best plain). The
`packing` record (JSON) lists each packed array: its dtype, its length and its reference;
an array not listed is stored as it is. Unpacking restores the identical bytes, so a run
resumed from a packed checkpoint continues bit for bit
(tests/run/test_checkpoint_file.py). Measured on the paper's 38 095-grain Fig. 4a drum
while it turns: 3.06 MB against 3.62 MB for the same arrays deflated as they are (0.845;
the lower mantissa bytes of velocities and positions are incompressible: deflate at level 9,
LZMA or bzip2 over the packed arrays give 0.98-1.01 of this).
"""
from __future__ import annotations

import io
import json
import os
import zlib
from pathlib import Path
from typing import Mapping

import numpy as np

from .errors import WriteError, os_cause

__all__ = ["PACKING", "pack", "unpack", "engine_arrays", "write", "read"]

PACKING = "packing"   # the key of the packing record
ENGINE = "engine_"    # only the engine's arrays are packed: they are the bulk of the file
# the reference of each array that is stored XOR its reference (positions at the last list
# build against the current positions: see the module's docstring)
XOR_REFERENCE = {"engine_x0": "engine_x", "engine_y0": "engine_y", "engine_z0": "engine_z"}
MIN_PACKED = 256      # shorter arrays (scalars, the grain order) are not worth a record
_PACKABLE = ("<f8", "<i8")   # the dtypes packed (and the only ones the reader accepts packed)
_LEVEL = 6            # the level np.savez_compressed deflates with (zlib's default)


def _bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.uint64)


def _shuffle(a: np.ndarray) -> np.ndarray:
    """(8, n) uint8: byte plane k holds byte k of every value."""
    return np.ascontiguousarray(a.view(np.uint8).reshape(-1, a.itemsize).T)


def _deflated(a: np.ndarray) -> int:
    return len(zlib.compress(np.ascontiguousarray(a).data, _LEVEL))


def pack(arrays: Mapping[str, np.ndarray]) -> dict:
    """The arrays to write: each 1-D engine array of 8-byte numbers with at least
    MIN_PACKED entries in the layout deflate makes smallest (as it is; byte-shuffled;
    XOR its reference, plain or byte-shuffled), plus the `packing` record of those not
    stored as they are; every other array as it is."""
    out, record = {}, {}
    for key, a in arrays.items():
        a = np.ascontiguousarray(a) if np.ndim(a) == 1 else np.asarray(a)
        if key == PACKING:
            raise ValueError(f"'{PACKING}' is the packing record's key, not an array's")
        if not key.startswith(ENGINE) or a.ndim != 1 or a.size < MIN_PACKED or a.dtype.str not in _PACKABLE:
            out[key] = a
            continue
        ref = XOR_REFERENCE.get(key)
        base = np.asarray(arrays[ref]) if ref in arrays else None
        layouts = {(None, "shuffle"): _shuffle(a)}
        if base is not None and base.dtype == a.dtype and base.shape == a.shape:
            coded = (_bits(a) ^ _bits(base)).view(a.dtype)
            layouts[(ref, "plain")] = coded.view(np.uint8)
            layouts[(ref, "shuffle")] = _shuffle(coded)
        size = {k: _deflated(v) for k, v in layouts.items()}
        best = min(size, key=size.get)
        if size[best] >= _deflated(a):
            out[key] = a
            continue
        out[key] = layouts[best]
        record[key] = {"dtype": a.dtype.str, "n": int(a.size), "xor": best[0], "layout": best[1]}
    if record:
        out[PACKING] = np.frombuffer(json.dumps(record, sort_keys=True).encode(), dtype=np.uint8)
    return out


def unpack(z) -> dict:
    """Every array of an opened .npz (or a dict of arrays) with the packed ones restored,
    bit for bit. A malformed record raises ValueError: the file is then not a checkpoint."""
    files = list(z.files) if hasattr(z, "files") else list(z)
    arrays = {k: z[k] for k in files if k != PACKING}
    if PACKING not in files:
        return arrays
    try:
        record = json.loads(bytes(z[PACKING]).decode())
    except (UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"packing record: not JSON ({err})") from None
    if not isinstance(record, dict) or not all(isinstance(v, dict) for v in record.values()):
        raise ValueError("packing record: not a JSON object of objects")
    for key, spec in record.items():
        dtype, n, ref, layout = (spec.get(f) for f in ("dtype", "n", "xor", "layout"))
        if key not in arrays or dtype not in _PACKABLE or type(n) is not int or n < 0 \
                or layout not in ("shuffle", "plain"):
            raise ValueError(f"packing record: '{key}' {spec} not understood")
        if ref is not None and (XOR_REFERENCE.get(key) != ref or ref not in arrays):
            raise ValueError(f"packing record: '{key}' is coded against '{ref}', which is not its reference")
        item = np.dtype(dtype).itemsize
        stored = arrays[key]
        if stored.dtype != np.uint8 or stored.size != n * item:
            raise ValueError(f"packing record: '{key}' has {stored.size} stored bytes, not {n} values of {dtype}")
        raw = stored.reshape(item, n).T if layout == "shuffle" else stored.reshape(n, item)
        arrays[key] = np.ascontiguousarray(raw).view(dtype).reshape(n)
    # the references (x, y, z: never coded against another array) are decoded now
    for key, spec in record.items():
        ref = spec["xor"]
        if ref is not None:
            a, base = arrays[key], arrays[ref]
            if base.dtype != a.dtype or base.shape != a.shape:
                raise ValueError(f"packing record: '{key}' and its reference '{ref}' differ in dtype or length")
            arrays[key] = (_bits(a) ^ _bits(base)).view(a.dtype)
    return arrays


def engine_arrays(z) -> dict:
    """The engine's state in a checkpoint: ``engine_<name>`` -> name, unpacked."""
    return {k[len(ENGINE):]: v for k, v in unpack(z).items() if k.startswith(ENGINE)}


def read(path) -> dict:
    """Every array of a checkpoint file, unpacked (data only: no pickles)."""
    with np.load(path, allow_pickle=False) as z:
        return unpack(z)


def write(path, arrays: Mapping[str, np.ndarray], *, packed: bool = True):
    """Write a checkpoint atomically (a temporary file beside it, fsynced, renamed over it).
    Whatever fails (a full disk: ENOSPC), the temporary file is removed and the previous
    checkpoint is left as it was: WriteError, one line naming the path and the cause."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    # the archive is made in memory (its size: the file's), then written in one go: zipfile
    # never holds the file, so a failed write leaves no half-closed ZipFile behind to print
    # 'I/O operation on closed file' at exit
    buf = io.BytesIO()
    np.savez_compressed(buf, **(pack(arrays) if packed else dict(arrays)))
    try:
        with open(tmp, "wb") as fh:
            fh.write(buf.getbuffer())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        cause = os_cause(err)
        if cause is not None:
            raise WriteError(path, cause, kept=path.exists()) from err
        raise
