"""A run folder is data, and it is one run's: checkpoints never execute code and are checked
before use, a folder is locked while a run writes it, and a run never writes over files that
are not its own (docs/commands.md). Every refusal is one line, exit 2, with nothing changed."""
import json
import os
import pickle
import shutil
import subprocess
import time

import numpy as np
import pytest

from drumdem import checkpoint_file
from drumdem.config import RunConfig
from drumdem.errors import InputError
from drumdem.protocol import DrumRun

from _shared import DRUMDEM, TINY_TOML, kill_at_checkpoint, run_cli

TINY = str(TINY_TOML)


def drumdem(*args):
    return run_cli(*args)


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A run killed after its first rotating-phase checkpoint."""
    out = tmp_path_factory.mktemp("int") / "run"
    cmd = [DRUMDEM, "run", TINY, "--out", str(out), "--quiet", "--threads", "1",
           "--set", "output.checkpoint_interval=0.2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_at_checkpoint(proc, out, timeout=200)
    assert (out / "checkpoint.npz").exists() and not (out / "run.json").exists()
    return out


def _copy(src, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst


def _rewrite(path, change):
    arrays = checkpoint_file.read(path)      # the arrays as the engine gave them (unpacked)
    change(arrays)
    checkpoint_file.write(path, arrays)


def _resume(out):
    return drumdem("run", TINY, "--out", str(out), "--resume", "--quiet", "--threads", "1")


def _refused(r, *words):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for w in words:
        assert w in lines[0], lines[0]


class Boom:
    """Unpickling this creates a file: the proof that code ran."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def test_checkpoint_holds_no_pickle(interrupted):
    with np.load(interrupted / "checkpoint.npz", allow_pickle=False) as z:
        for k in z.files:
            assert z[k].dtype != object, k       # loads without pickle: plain arrays only
        meta = json.loads(bytes(z["meta"]).decode())
    assert meta["checkpoint_version"] == 4 and meta["fingerprint"]
    # taken while the drum turns: the compact state (half a kick ahead, no forces or torques)
    assert meta["phase"] in ("spin", "window")
    with np.load(interrupted / "checkpoint.npz", allow_pickle=False) as z:
        assert "engine_half_kicked" in z.files and not {"engine_fx", "engine_tz"} & set(z.files)
    # when and at which simulated time it was written (the latest segment's rate)
    assert abs(meta["saved_at"] - time.time()) < 3600 and meta["saved_time"] >= meta["spin_start"]


@pytest.mark.parametrize("how", ["pickled_measure", "object_array"])
def test_malicious_checkpoint_runs_nothing(interrupted, tmp_path, how):
    out = _copy(interrupted, tmp_path)
    marker = tmp_path / "pwned"
    payload = pickle.dumps(Boom(marker))

    def change(a):
        if how == "pickled_measure":       # the old format's pickled measurement state
            meta = json.loads(bytes(a["meta"]).decode())
            meta["checkpoint_version"] = 1
            a["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
            a["measure"] = np.frombuffer(payload, np.uint8)
        else:                              # an object array that np.load would unpickle
            a["measure_profile.0"] = np.array([Boom(marker)], dtype=object)
    _rewrite(out / "checkpoint.npz", change)
    before = (out / "checkpoint.npz").read_bytes()
    r = _resume(out)
    _refused(r, "--resume", "checkpoint")
    assert not marker.exists()
    assert (out / "checkpoint.npz").read_bytes() == before and not (out / "run.json").exists()


@pytest.mark.parametrize("damage, word", [
    ("truncate", "checkpoint"),
    ("short_array", "entries"),
    ("nan_position", "non-finite"),
    ("huge_id", "permutation"),
    ("short_scalars", "scalars"),
    ("meta_not_object", "JSON object"),
    ("packing_lies", "packing record"),
])
def test_corrupt_checkpoint_refused_in_one_line(interrupted, tmp_path, damage, word):
    out = _copy(interrupted, tmp_path)
    path = out / "checkpoint.npz"
    if damage == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif damage == "packing_lies":   # the packing record names a length the stored bytes do not have
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        record = json.loads(bytes(arrays["packing"]).decode())
        record["engine_vx"]["n"] += 1
        arrays["packing"] = np.frombuffer(json.dumps(record).encode(), np.uint8)
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
    else:
        def change(a):
            if damage == "short_array":
                a["engine_vx"] = a["engine_vx"][:-3]
            elif damage == "nan_position":
                a["engine_x"] = a["engine_x"].copy()
                a["engine_x"][5] = np.nan
            elif damage == "huge_id":
                a["engine_id"] = a["engine_id"].copy()
                a["engine_id"][0] = 1e12
            elif damage == "short_scalars":
                a["engine_scalars"] = a["engine_scalars"][:4]
            elif damage == "meta_not_object":
                a["meta"] = np.frombuffer(b"[1, 2]", np.uint8)
        _rewrite(path, change)
    before = path.read_bytes()
    r = _resume(out)
    _refused(r, word)
    assert path.read_bytes() == before and not (out / "run.json").exists()


def test_resume_refuses_another_engine(interrupted, tmp_path):
    out = _copy(interrupted, tmp_path)

    def change(a):
        meta = json.loads(bytes(a["meta"]).decode())
        meta["fingerprint"] = "0" * 16
        a["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    _rewrite(out / "checkpoint.npz", change)
    _refused(_resume(out), "computes differently")


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path):
    cfg = RunConfig.from_file(TINY)
    first = DrumRun(cfg, tmp_path / "run", progress=False)
    first._claim_folder()
    try:
        r = drumdem("run", TINY, "--out", str(tmp_path / "run"), "--set", "drum.omega=1.3", "--quiet")
        _refused(r, "in use")
        with pytest.raises(InputError, match="in use"):
            DrumRun(cfg, tmp_path / "run", progress=False)._claim_folder()
    finally:
        first._release_folder()
    DrumRun(cfg, tmp_path / "run", progress=False)._claim_folder()  # free again


def test_a_folder_that_is_not_a_run_is_not_written(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "profile.csv").write_text("my data\n")
    r = drumdem("run", TINY, "--out", str(out), "--quiet")
    _refused(r, "not a run folder")
    assert (out / "profile.csv").read_text() == "my data\n" and len(list(out.iterdir())) == 1


def test_resume_into_a_finished_run_of_another_config(tmp_path):
    out = tmp_path / "done"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"derived": {"config_hash": "abcdef0123"}}))
    r = drumdem("run", TINY, "--out", str(out), "--resume", "--quiet")
    _refused(r, "another config")


def test_code_version_is_dirty_for_code_changes_only(tmp_path):
    # a run records the commit it ran; "-dirty" (with the changed files and a hash of the
    # diff) only when code differs from it, not when results/ or logs/ change, as they do
    # while runs in flight overwrite their checkpoints
    from drumdem.protocol import code_version

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "src.py").write_text("x = 1\n")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "checkpoint.npz").write_bytes(b"a")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    clean = code_version(tmp_path)
    assert clean["git"] and not clean["git"].endswith("-dirty") and "modified" not in clean
    (tmp_path / "results" / "checkpoint.npz").write_bytes(b"b")     # a run's data moved on
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "run.log").write_text("...")
    assert code_version(tmp_path) == clean
    (tmp_path / "src.py").write_text("x = 2\n")                      # the code changed
    dirty = code_version(tmp_path)
    assert dirty["git"] == clean["git"] + "-dirty" and dirty["modified"] == ["src.py"]
    assert len(dirty["diff_sha256"]) == 16 and code_version(tmp_path) == dirty   # the same diff, the same hash
    (tmp_path / "src.py").write_text("x = 3\n")
    assert code_version(tmp_path)["diff_sha256"] != dirty["diff_sha256"]
    (tmp_path / "src.py").write_text("x = 1\n")
    (tmp_path / "new.py").write_text("y = 1\n")                      # a new, untracked source file
    new = code_version(tmp_path)
    assert new["git"].endswith("-dirty") and new["modified"] == ["new.py (untracked)"]
    assert code_version(tmp_path / "nowhere") == {"drumdem": clean["drumdem"]}   # not a checkout
