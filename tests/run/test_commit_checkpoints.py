"""scripts/commit_checkpoints.py on a scratch repository: it commits the latest checkpoint of
each run in flight with where the run is, a finished run's folder in place of its deleted
checkpoint, nothing else of the tree, and refuses bad input in one line."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "commit_checkpoints.py"
ENV = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
       "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}


def _git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True,
                          env=ENV).stdout


def _script(repo, *args):
    return subprocess.run([sys.executable, str(SCRIPT), "--root", str(repo), *args], capture_output=True,
                          text=True, env=ENV)


def _repo(tmp_path):
    """A scratch repository with one commit."""
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "README.md").write_text("x\n")
    _git(repo, "add", "README.md")
    _git(repo, "commit", "-q", "-m", "start")
    return repo


def _run_folder(repo, name, chunk):
    folder = repo / "results" / "study" / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps({"config": {"protocol": {
        "transient_rotations": 1, "window_rotations": 1, "samples_per_rotation": 100}}}))
    meta = {"phase": "spin", "chunk": chunk}
    np.savez(folder / "checkpoint.npz", meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    return folder


def test_commits_checkpoints_and_finished_runs_only(tmp_path):
    repo = _repo(tmp_path)
    a = _run_folder(repo, "a", 71)
    _run_folder(repo, "b", 13)
    (repo / "README.md").write_text("an edit that is not a checkpoint\n")

    dry = _script(repo, "--dry-run")
    assert dry.returncode == 0, dry.stderr
    assert "study/a at 0.71 of 2 rotations" in dry.stdout and "study/b at 0.13 of 2 rotations" in dry.stdout
    assert _git(repo, "rev-list", "--count", "HEAD").strip() == "1"          # nothing committed

    r = _script(repo)
    assert r.returncode == 0, r.stderr
    assert _git(repo, "rev-list", "--count", "HEAD").strip() == "2"
    assert "study/a at 0.71 of 2 rotations" in _git(repo, "log", "-1", "--format=%B")
    assert sorted(_git(repo, "show", "--name-only", "--format=", "HEAD").split()) == sorted(
        f"results/study/{n}/{f}" for n in "ab" for f in ("checkpoint.npz", "config.json"))
    assert " M README.md" in _git(repo, "status", "--short")                 # left alone

    # unchanged: no empty commit
    assert "nothing changed" in _script(repo).stdout
    # run a finishes: its checkpoint goes, its results come; committed as one folder
    (a / "checkpoint.npz").unlink()
    (a / "run.json").write_text("{}")
    (a / "profile.csv").write_text("x\n")
    r = _script(repo)
    assert r.returncode == 0, r.stderr
    assert "study/a complete" in _git(repo, "log", "-1", "--format=%B")
    changed = _git(repo, "show", "--name-status", "--format=", "HEAD")
    assert "D\tresults/study/a/checkpoint.npz" in changed and "A\tresults/study/a/run.json" in changed
    assert "A\tresults/study/a/profile.csv" in changed and "README.md" not in changed
    # a run that began and ended between two commits: its run.json is new
    c = repo / "results" / "study" / "c"
    c.mkdir()
    (c / "config.json").write_text("{}")
    (c / "run.json").write_text("{}")
    r = _script(repo)
    assert r.returncode == 0 and "study/c complete" in _git(repo, "log", "-1", "--format=%B")
    assert sorted(_git(repo, "show", "--name-only", "--format=", "HEAD").split()) == [
        "results/study/c/config.json", "results/study/c/run.json"]


def test_bad_timeout_is_one_line_exit_2(tmp_path):
    r = _script(tmp_path, "--timeout", "-1")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--timeout" in r.stderr


def test_a_commit_that_would_pass_the_budget_leaves_the_largest_checkpoints_out(tmp_path):
    """With --budget below what the history plus the changed checkpoints would take, the
    largest changed checkpoint stays out of the commit (said in one line, left in the working
    tree) and the rest is committed; with room for all, all are."""
    repo = _repo(tmp_path)
    big = _run_folder(repo, "big", 40)
    _run_folder(repo, "small", 20)
    rng = np.random.default_rng(0)   # incompressible, as a checkpoint's low mantissa bytes are
    meta = np.frombuffer(json.dumps({"phase": "spin", "chunk": 40}).encode(), np.uint8)
    np.savez(big / "checkpoint.npz", meta=meta, engine_x=rng.random(400_000))   # ~3 MiB
    r = _script(repo, "--budget", "2")
    assert r.returncode == 0, r.stderr
    assert "not committed: results/study/big (3.1 MiB)" in r.stdout
    assert _git(repo, "show", "--name-only", "--format=", "HEAD").split() == [
        "results/study/small/checkpoint.npz", "results/study/small/config.json"]
    assert "?? results/study/big/" in _git(repo, "status", "--short")
    r = _script(repo, "--budget", "100")
    assert r.returncode == 0 and "not committed" not in r.stdout
    assert "results/study/big/checkpoint.npz" in _git(repo, "show", "--name-only", "--format=", "HEAD")
    assert _script(repo, "--budget", "0").returncode == 2
