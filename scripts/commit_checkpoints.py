#!/usr/bin/python3
"""Commit the latest checkpoint of every long run of results/ at a stopping point.

For every run folder under results/ that holds a checkpoint.npz (a run in flight or
interrupted), stage the checkpoint and the folder's config.json; for every run that finished
since the last commit (its tracked checkpoint deleted, or an untracked run.json), stage the
whole folder as the study wrote it (.gitignore keeps the snapshots out). Then one commit whose message says
where each run is ("<study>/<run> at 0.71 of 2 rotations"). Only one checkpoint per run is
ever in the tree: the file is rewritten in place, so the history gains one version per
commit (~80 bytes per grain: 3.1 MB for 38 000 grains) — commit once per sitting.

--wait first waits until every run that is running (its folder's lock held) has written a
fresh checkpoint, so the commit loses as little as possible of a run that is about to be
stopped; at most --timeout seconds (then it commits what is there). Nothing is run or
changed in the run folders; git is called with explicit paths only.

    /usr/bin/python3 scripts/commit_checkpoints.py [--wait] [--timeout S] [--dry-run] [--root DIR]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE / "python"))
ROOT = HERE  # the repository whose results/ are committed (--root)

import numpy as np  # noqa: E402

from drumdem.study.runner import point_status  # noqa: E402


def git(*args: str, check: bool = True) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, check=check, capture_output=True, text=True).stdout


def progress(ckpt: Path) -> str:
    """'at X of Y rotations' (or the phase before the drum turns) from a checkpoint's metadata."""
    try:
        with np.load(ckpt, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
        with open(ckpt.parent / "config.json") as fh:
            pr = json.load(fh)["config"]["protocol"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as err:
        return f"(checkpoint unreadable: {type(err).__name__})"
    if meta.get("phase") not in ("spin", "window"):
        return f"in phase {meta.get('phase')}"
    total = pr["transient_rotations"] + pr["window_rotations"]
    return f"at {meta.get('chunk', 0) / pr['samples_per_rotation']:.2f} of {total:g} rotations"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wait", action="store_true", help="wait for a fresh checkpoint of every running run")
    ap.add_argument("--timeout", type=float, default=1800.0, help="longest wait in seconds (default 1800)")
    ap.add_argument("--dry-run", action="store_true", help="say what would be committed; commit nothing")
    ap.add_argument("--root", default=str(HERE), help="the repository (default: this checkout)")
    args = ap.parse_args(argv)
    global ROOT
    ROOT = Path(args.root).resolve()
    if not (args.timeout >= 0):
        print(f"--timeout = {args.timeout}: must be >= 0 seconds", file=sys.stderr)
        return 2

    ckpts = sorted(ROOT.glob("results/*/*/checkpoint.npz"))
    if args.wait:
        running = {c: c.stat().st_mtime_ns for c in ckpts if point_status(c.parent) == "running"}
        deadline = time.time() + args.timeout
        while running and time.time() < deadline:
            for c, m0 in list(running.items()):
                # a fresh checkpoint, or the run finished (checkpoint gone, run.json written)
                if not c.exists() or c.stat().st_mtime_ns != m0:
                    print(f"fresh: {c.parent.relative_to(ROOT)}", flush=True)
                    del running[c]
            if running:
                time.sleep(5)
        for c in running:
            print(f"no fresh checkpoint within {args.timeout:g} s: {c.parent.relative_to(ROOT)} "
                  "(committing its last one)", flush=True)
        time.sleep(2)  # let a rename that was just made settle before git reads the files
        ckpts = sorted(ROOT.glob("results/*/*/checkpoint.npz"))

    paths, lines = [], []
    for c in ckpts:
        paths += [str(c.relative_to(ROOT)), str((c.parent / "config.json").relative_to(ROOT))]
        lines.append(f"{c.parent.relative_to(ROOT / 'results')} {progress(c)}")
    # runs that finished since the last commit: a tracked checkpoint that is gone, or a
    # run.json not yet tracked (a run that began and ended between two commits)
    done = {Path(f).parent for f in git("ls-files", "--deleted", "--", "results").splitlines()
            if f.endswith("/checkpoint.npz")}
    done |= {Path(f).parent for f in git("ls-files", "--others", "--exclude-standard", "--", "results").splitlines()
             if f.endswith("/run.json")}
    for folder in sorted(done):
        paths.append(str(folder))
        lines.append(f"{folder.relative_to('results')} complete")
    if not paths:
        print("no checkpoints under results/ and no run finished: nothing to commit")
        return 0
    print("\n".join(lines))
    if args.dry_run:
        return 0
    git("add", "-A", "--", *paths)
    if not git("diff", "--cached", "--name-only"):
        print("nothing changed since the last commit")
        return 0
    msg = "latest checkpoints: " + "; ".join(lines)
    git("commit", "-q", "-m", msg if len(msg) < 200 else "latest checkpoints", "-m", "\n".join(lines))
    print(git("log", "--oneline", "-1").strip())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
