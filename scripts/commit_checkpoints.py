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

--budget keeps the history under a size (default 480 MiB, below the 512 MiB a submission
may reach): the history's size now (git count-objects: packs plus loose objects) plus the
checkpoints to commit (compressed already: git does not shrink them). Over it, the largest
changed checkpoints are left out of the commit — each named in one line, still in the
working tree, the run unharmed — until the rest fits; finished runs are always committed.

    /usr/bin/python3 scripts/commit_checkpoints.py [--wait] [--timeout S] [--budget MIB] [--dry-run] [--root DIR]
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


def history_mib() -> float:
    """The repository's objects on disk [MiB]: packs plus loose objects (an upper bound of
    the packed history: loose objects are compressed one by one, not yet deltified)."""
    kib = {k: float(v) for k, _, v in (line.partition(": ") for line in git("count-objects", "-v").splitlines())
           if k in ("size", "size-pack")}
    return (kib.get("size", 0.0) + kib.get("size-pack", 0.0)) / 1024


def within_budget(ckpts: list[Path], budget_mib: float) -> list[Path]:
    """The checkpoints to commit: all of them, unless the changed ones would take the history
    past ``budget_mib``; then the largest changed ones are left out until the rest fits."""
    changed = set(git("ls-files", "--modified", "--others", "--exclude-standard", "--", "results").splitlines())
    new = {c: c.stat().st_size / 2**20 for c in ckpts if str(c.relative_to(ROOT)) in changed}
    total = history_mib() + sum(new.values())
    kept = list(ckpts)
    for c in sorted(new, key=new.get, reverse=True):
        if total <= budget_mib:
            break
        total -= new[c]
        kept.remove(c)
        print(f"not committed: {c.parent.relative_to(ROOT)} ({new[c]:.1f} MiB): the history would pass "
              f"--budget {budget_mib:g} MiB; its checkpoint stays in the working tree", flush=True)
    return kept


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wait", action="store_true", help="wait for a fresh checkpoint of every running run")
    ap.add_argument("--timeout", type=float, default=1800.0, help="longest wait in seconds (default 1800)")
    ap.add_argument("--budget", type=float, default=480.0,
                    help="largest history in MiB after the commit (default 480); larger checkpoints are left out")
    ap.add_argument("--dry-run", action="store_true", help="say what would be committed; commit nothing")
    ap.add_argument("--root", default=str(HERE), help="the repository (default: this checkout)")
    args = ap.parse_args(argv)
    global ROOT
    ROOT = Path(args.root).resolve()
    if not (args.timeout >= 0):
        print(f"--timeout = {args.timeout}: must be >= 0 seconds", file=sys.stderr)
        return 2
    if not (args.budget > 0):
        print(f"--budget = {args.budget}: must be > 0 MiB", file=sys.stderr)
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

    ckpts = within_budget(ckpts, args.budget)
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
