#!/usr/bin/python3
"""Check that the current build computes what the runs in flight were started with.

For every run folder given (default: every results/*/*/ of this checkout that holds a
checkpoint.npz — the runs in flight — and the finished runs of results/paper40/ and
results/s_vs_froude/), compute the engine fingerprint of its config
(drumdem.engine.NativeEngine.fingerprint), in the grains' memory order the run continues
in, with the build that `import drumdem` finds, and compare it with every fingerprint the
run recorded: the checkpoint's metadata (`fingerprint`, and `segments[].fingerprint`) and run.json's `segments[].fingerprint`.
Read-only: nothing is written anywhere. One line per run; exit status 1 on any mismatch
(or a run with no recorded fingerprint), 0 when all match.

    /usr/bin/python3 scripts/check_fingerprints.py [RUN_FOLDER ...]
    DRUMDEM_ISA=default /usr/bin/python3 scripts/check_fingerprints.py   # force the baseline kernel
"""
from __future__ import annotations

import glob
import json
import os
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "python"))

import numpy as np  # noqa: E402

from drumdem.config import RunConfig  # noqa: E402
from drumdem.engine import NativeEngine, grain_order_of  # noqa: E402


def recorded(folder: str) -> tuple[dict | None, set[str], int]:
    """(the run's config dict, the set of fingerprints it recorded, the grain memory order
    it ran in: the checkpoint's, else the last segment's in run.json; 0 where none is
    recorded, as for every run made before the order was)."""
    prints: set[str] = set()
    cfg = None
    order = None
    ck = os.path.join(folder, "checkpoint.npz")
    if os.path.exists(ck):
        try:
            with np.load(ck, allow_pickle=False) as z:
                meta = json.loads(bytes(z["meta"]).decode())
                order = grain_order_of({"grain_order": z["engine_grain_order"]}
                                       if "engine_grain_order" in z.files else {})
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as err:
            print(f"{folder}: cannot read checkpoint ({type(err).__name__}: {err})", file=sys.stderr)
            meta = {}
        if meta.get("fingerprint"):
            prints.add(meta["fingerprint"])
        for seg in meta.get("segments") or []:
            if seg.get("fingerprint"):
                prints.add(seg["fingerprint"])
    rj = os.path.join(folder, "run.json")
    if os.path.exists(rj):
        with open(rj) as fh:
            run = json.load(fh)
        cfg = run.get("config")
        for seg in run.get("segments") or []:
            if seg.get("fingerprint"):
                prints.add(seg["fingerprint"])
        if order is None and run.get("segments"):
            order = int((run["segments"][-1].get("engine") or {}).get("grain_order", 0))
    if cfg is None and os.path.exists(os.path.join(folder, "config.json")):
        with open(os.path.join(folder, "config.json")) as fh:
            cfg = json.load(fh).get("config")
    return cfg, prints, order or 0


def main(argv: list[str]) -> int:
    folders = argv or sorted(
        {f.rstrip("/") for f in glob.glob(os.path.join(ROOT, "results/*/*/"))
         if os.path.exists(os.path.join(f, "checkpoint.npz"))}      # every run in flight
        | {f.rstrip("/") for pat in ("results/paper40/*/", "results/s_vs_froude/*/")
           for f in glob.glob(os.path.join(ROOT, pat)) if os.path.exists(os.path.join(f, "run.json"))})
    if not folders:
        print("no run folders found", file=sys.stderr)
        return 1
    from drumdem import _drumdem as E

    isa = E.kernel_isa() if hasattr(E, "kernel_isa") else "?"
    print(f"# module {E.__file__}, kernel ISA {isa}")
    bad = 0
    for folder in folders:
        name = os.path.relpath(folder, ROOT) if folder.startswith(ROOT) else folder
        cfg, prints, order = recorded(folder)
        if cfg is None:
            print(f"MISMATCH {name}: no config found")
            bad += 1
            continue
        now = NativeEngine(RunConfig(cfg), threads=1).fingerprint({"grain_order": [order]})
        if not prints:
            print(f"MISMATCH {name}: now {now}, no fingerprint recorded")
            bad += 1
        elif prints == {now}:
            print(f"OK       {name}: {now}")
        elif now in prints:
            # a run resumed on several engines that all computed alike cannot record two
            # values; if it does, the older segments ran another build
            print(f"MISMATCH {name}: now {now}, recorded {sorted(prints)} (several)")
            bad += 1
        else:
            print(f"MISMATCH {name}: now {now}, recorded {sorted(prints)}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
