"""Hostile input and a hostile machine: no silent wrong result, no crash, nothing computed lost.

Every case asserts the exit status, the one-line message and what is left in the run folder:
  - a broken physical state during a run (soft contacts, runaway friction, a blow-up while
    rotating) stops it, exit 1, one line with the step, the simulated time and the cause;
    the last good checkpoint is kept, no run.json (the guard is read-only: the trajectory
    of a guarded run is the one of an unguarded run);
  - configs that would run and report nonsense, hang or crash are refused up front, exit 2,
    one line naming the key, the value and the rule, before any folder exists: the
    spring–slider's k_t in the dt rule, a sample interval below dt, bounds on every number,
    threads beyond the machine, a drum beyond its memory, measurement grids;
  - a full disk while checkpointing or writing outputs: exit 1, one line naming the path and
    the cause, no temporary file left, the previous checkpoint kept, and --resume finishes;
  - a resume with another thread count warns and run.json records it.
Tiny drums only (tests/data/tiny.toml, N = 457)."""
import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from drumdem import checkpoint_file
from drumdem.config import RunConfig, max_threads
from drumdem.engine import NativeEngine
from drumdem.errors import InputError, RunError
from drumdem.protocol import CHECKPOINT, MAX_OVERLAP_D, DrumRun, engine_health

from _shared import PYTHON as PY, ROOT, TINY_TOML, run_cli

TINY = str(TINY_TOML)


def drumdem(*args):
    return run_cli(*args, timeout=600)


def run_tiny(out, *sets, extra=()):
    args = ["run", TINY, "--out", str(out), "--quiet", "--threads", "1", *extra]
    for s in sets:
        args += ["--set", s]
    return drumdem(*args)


def error_line(r, status):
    """The run's one error line: exactly one stderr line says 'error', and it is the last
    (status lines and warnings may precede it)."""
    assert r.returncode == status, r.stderr[-3000:]
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("drumdem run: error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    return errors[0]


def no_temp_files(folder):
    return [p.name for p in Path(folder).rglob("*") if ".tmp" in p.name] == []


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def checkpoint_meta(path):
    arrays = checkpoint_file.read(path)
    return json.loads(bytes(arrays["meta"]).decode()), {k: v for k, v in arrays.items() if k.startswith("engine_")}


# ------------------------------------------------------------------------------------------
# 1. the physics guard

def test_very_soft_contacts_stop_the_run(tmp_path):
    """k_n = 1 N/m without damping at Ω = 5 rad/s used to put most grains outside the drum
    and exit 0 with a fitted profile."""
    out = tmp_path / "soft"
    r = run_tiny(out, "contact.kn=1", "contact.gamma_n=0", "drum.omega=5")
    line = error_line(r, 1)
    for words in ("stopped at step ", "t = ", "grain centres are outside the drum", "past the limit 0.2 d",
                  "no checkpoint was written", "no run.json"):
        assert words in line, line
    assert not (out / "run.json").exists() and not (out / "profile.csv").exists()
    assert not (out / CHECKPOINT).exists() and no_temp_files(out)


def test_runaway_friction_stops_the_run(tmp_path):
    """γ_t = 1000 kg/s with μ = 1e9 used to blow the bed up (NaN or grains thrown through the
    wall) and still write results."""
    out = tmp_path / "friction"
    r = run_tiny(out, "contact.gamma_t=1000", "contact.mu=1e9")
    line = error_line(r, 1)
    assert "stopped at step " in line and "no run.json" in line
    assert any(w in line for w in ("NaN/inf", "outside the drum", "past the limit"))
    assert not (out / "run.json").exists() and no_temp_files(out)


def test_blow_up_while_rotating_keeps_the_last_good_checkpoint(tmp_path):
    """Contacts soft enough to settle (overlaps ~0.1 d) but not to carry Fr = 65 (Ω = 100
    rad/s): the guard stops the rotating phase; the checkpoint left is one the guard passed."""
    out = tmp_path / "spin"
    sets = ("contact.kn=4000", "drum.omega=100", "output.checkpoint_interval=0.01")
    r = run_tiny(out, *sets)
    line = error_line(r, 1)
    assert "(phase spin)" in line or "(phase window)" in line, line
    assert "the largest overlap" in line and "the last good checkpoint is kept" in line
    assert not (out / "run.json").exists() and no_temp_files(out)
    meta, eng = checkpoint_meta(out / CHECKPOINT)
    assert meta["phase"] in ("spin", "window") and meta["chunk"] > 0
    cfg = RunConfig.from_file(TINY, [("contact.kn", 4000.0), ("drum.omega", 100.0)])
    t_ckpt, overlap = eng["engine_scalars"][0], eng["engine_scalars"][5]
    assert f"t = {t_ckpt:.6g} s)" in line           # the message names the checkpoint kept
    assert overlap <= MAX_OVERLAP_D * cfg.d         # a good state: the guard passed it
    pos = np.column_stack([eng["engine_x"], eng["engine_y"], eng["engine_z"]])
    assert np.isfinite(pos).all() and (np.hypot(pos[:, 0], pos[:, 1]) <= cfg.R).all()
    # resuming from it reproduces the stop, step for step, and writes no bad state over it
    before = line.split(": the largest")[0]
    r2 = run_tiny(out, *sets, extra=("--resume",))
    assert error_line(r2, 1).split(": the largest")[0] == before
    assert not (out / "run.json").exists()
    meta2, eng2 = checkpoint_meta(out / CHECKPOINT)
    assert eng2["engine_scalars"][5] <= MAX_OVERLAP_D * cfg.d


def test_the_guard_sees_nan_and_reads_without_touching_the_trajectory(tmp_path):
    cfg = RunConfig.from_file(TINY)
    a, b = NativeEngine(cfg, 1), NativeEngine(cfg, 1)
    a.fill(1)
    b.fill(1)
    for _ in range(20):                              # the same samples; the guard reads only a's
        a.advance(0.005)
        h = a.health()
        assert h["non_finite"] == 0 and h["outside"] == 0 and 0 < h["max_overlap_seen"] < 0.1 * cfg.d
        b.advance(0.005)
    assert np.array_equal(a.positions(), b.positions()) and np.array_equal(a.velocities(), b.velocities())
    assert a.steps == b.steps == h["steps"]
    # a NaN in the state: the engine, the array fallback of other backends and the guard see it
    v = a.velocities()
    v[17, 1] = np.nan
    a.set_velocities(v)
    h = a.health()
    assert h["non_finite"] == 1 and h["first_non_finite"] == 17

    class Arrays:  # a backend without health(): the protocol reads its arrays
        def __init__(self, e):
            self.e, self.n, self.time, self.steps = e, e.n, e.time, e.steps

        def __getattr__(self, name):
            if name in ("positions", "velocities", "radii"):
                return getattr(self.e, name)
            raise AttributeError(name)

    g = engine_health(Arrays(a), cfg)
    assert g["non_finite"] == 1 and g["first_non_finite"] == 17 and g["outside"] == 0
    run = DrumRun(cfg, tmp_path / "never")
    run._last_good = None
    with pytest.raises(RunError, match=r"stopped at step \d+, t = .*1 of 457 grains have a NaN/inf"):
        run._guard(a, {"phase": "window"})
    assert not (tmp_path / "never").exists()


# ------------------------------------------------------------------------------------------
# 2–4. refused up front: exit 2, one line naming key, value and rule, no folder made

CORES = len(os.sched_getaffinity(0))


@pytest.mark.parametrize("sets, extra, words", [
    # 2. the spring–slider's tangential spring is in the dt rule
    (["contact.tangential=spring_slider", "contact.kt_ratio=1000"], [], ["contact.kt_ratio = 1000.0", "10 steps"]),
    (["contact.tangential=spring_slider", "contact.ss.kt_ratio=1000"], [], ["contact.ss.kt_ratio", "10 steps"]),
    # 3. a sample interval below dt (advance() would do no step at all)
    (["drum.omega=100", "protocol.samples_per_rotation=100000"], [], ["protocol.samples_per_rotation", ">= dt"]),
    (["protocol.settle_check=1e-7"], [], ["protocol.settle_check", ">= dt"]),
    (["drum.omega=1e5"], [], ["drum.omega = 100000.0", "[0, 100]"]),
    # 4. bounds on every number
    (["engine.threads=100000"], [], ["engine.threads = 100000", "must be in"]),
    ([f"engine.threads={4 * CORES + 1}"], [], ["engine.threads", "cores of this machine"]),
    ([], ["--threads", "100000"], ["--threads = 100000", "cores of this machine"]),
    (["protocol.samples_per_rotation=1000000000000"], [], ["protocol.samples_per_rotation", "must be in"]),
    (["drum.R_over_d=1e300"], [], ["drum.R_over_d = 1e+300", "must be in"]),
    (["grains.d=1e300"], [], ["grains.d = 1e+300", "must be in"]),
    (["grains.d=1e-300"], [], ["grains.d = 1e-300", "must be in"]),
    (["run.seed=1e30"], [], ["run.seed", "2**32 - 1"]),
    (["measure.bin_width_d=1e-9"], [], ["measure.bin_width_d = 1e-09", "must be in"]),
    (["measure.grid_d=1e-3"], [], ["measure.grid_d = 0.001", "must be in"]),
    (["measure.grid_d=1e-300"], [], ["measure.grid_d = 1e-300", "must be in"]),
    (["measure.grid_d=5"], [], ["measure.grid_d = 5.0", "R_over_d/2"]),
    (["output.snapshots=1000000000"], [], ["output.snapshots", "must be in"]),
    (["drum.R_over_d=1000", "drum.L_over_d=100"], [], ["drum.R_over_d, drum.L_over_d", "GiB of memory",
                                                        "this machine has"]),
])
def test_refused_up_front(tmp_path, sets, extra, words):
    out = tmp_path / "o"
    args = ["run", TINY, "--out", str(out), "--quiet", *extra]
    for s in sets:
        args += ["--set", s]
    r = drumdem(*args)
    assert r.returncode == 2, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("drumdem run: error:"), r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists()                          # nothing started, nothing written


def test_the_rules_accept_what_they_should():
    # the default spring–slider (k_t = 2/7 k_n) at the automatic dt; the regularized law
    # ignores k_t; the largest threads this machine allows; every study of the repository
    RunConfig.from_file(TINY, [("contact.tangential", "spring_slider")])
    RunConfig.from_file(TINY, [("contact.kt_ratio", 1000.0)])
    cfg = RunConfig.from_file(TINY, [("engine.threads", max_threads())])
    assert cfg.sim_params().threads == max_threads() == 4 * CORES
    from drumdem.study import Study

    for f in sorted((ROOT / "studies").rglob("*.toml")):
        if "[study]" in f.read_text():
            try:
                st = Study.from_file(f)
            except InputError as err:     # the study file's own tables (figures, ...): not a bound
                if ": study." in err.key:
                    continue
                raise
            for p in st.points:
                p.config.check_memory()


def test_measurements_are_built_before_anything_runs(tmp_path, monkeypatch):
    cfg = RunConfig.from_file(TINY)
    run = DrumRun(cfg, tmp_path / "a")
    prof, flow = run._measures                       # built in __init__, used by run()
    assert prof.x.size == 16 and flow.x.size == 16 and not (tmp_path / "a").exists()
    import drumdem.measure as M

    def no_memory(*a, **k):
        raise MemoryError("std::bad_alloc")
    monkeypatch.setattr(M, "FlowField", no_memory)
    with pytest.raises(InputError, match="measurement grids cannot be built"):
        DrumRun(cfg, tmp_path / "b")
    assert not (tmp_path / "b").exists()


# ------------------------------------------------------------------------------------------
# 5–6. a full disk, and a resume with another thread count

FULL_DISK = r"""
import errno, hashlib, io, os, sys
sys.path.insert(0, sys.argv[1])
mode, n_fail, out = sys.argv[2], int(sys.argv[3]), sys.argv[4]
import drumdem.checkpoint_file as C

def enospc():
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

if mode == "checkpoint":        # the n-th checkpoint meets a disk that fills up after 4 kB
    class FullDisk(io.FileIO):
        def write(self, b):
            if self.tell() + memoryview(b).nbytes > 4096:
                raise enospc()
            return super().write(b)
    count, real_open = [0], open
    def fake_open(path, mode="r", *a, **k):
        name = os.path.basename(str(path))
        if name.startswith(".checkpoint.npz.tmp"):
            count[0] += 1
            if count[0] == n_fail:
                ck = os.path.join(out, "checkpoint.npz")
                with real_open(os.path.join(os.path.dirname(out), "before.sha"), "w") as f:
                    f.write(hashlib.sha256(real_open(ck, "rb").read()).hexdigest() if os.path.exists(ck) else "")
                return FullDisk(path, "w")
        return real_open(path, mode, *a, **k)
    C.open = fake_open          # the module global shadows the builtin in drumdem.checkpoint_file
elif mode == "runjson":         # writing run.json: the data do not reach the disk (fsync)
    real_fsync = os.fsync
    def fsync(fd):
        if os.path.basename(os.readlink(f"/proc/self/fd/{fd}")).startswith(".run.json."):
            raise enospc()
        return real_fsync(fd)
    os.fsync = fsync
from drumdem.cli import main
sys.exit(main(sys.argv[5:]))
"""


def run_full_disk(mode, n_fail, out, *extra):
    cmd = [PY, "-c", FULL_DISK, str(ROOT / "python"), mode, str(n_fail), str(out),
           "run", TINY, "--out", str(out), "--quiet", "--threads", "1", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def disk_full_at_second_checkpoint(tmp_path_factory):
    """A run whose second checkpoint (after settling) met a full disk."""
    out = tmp_path_factory.mktemp("full") / "run"
    r = run_full_disk("checkpoint", 2, out)
    return out, r


def test_full_disk_while_checkpointing(disk_full_at_second_checkpoint, tmp_path):
    src, r = disk_full_at_second_checkpoint
    line = error_line(r, 1)
    assert f"cannot write {src / CHECKPOINT}: No space left on device (errno 28)" in line, line
    assert "the previous checkpoint.npz is kept unchanged" in line and "seek of closed file" not in line
    assert no_temp_files(src) and not (src / "run.json").exists()
    # the checkpoint is the previous one, byte for byte (the fill's: phase settle)
    assert sha(src / CHECKPOINT) == (src.parent / "before.sha").read_text()
    assert checkpoint_meta(src / CHECKPOINT)[0]["phase"] == "settle"
    # nothing lost: the run resumes from it and completes
    out = tmp_path / "run"
    shutil.copytree(src, out)
    r2 = run_tiny(out, extra=("--resume",))
    assert r2.returncode == 0, r2.stderr[-3000:]
    rec = json.loads((out / "run.json").read_text())
    assert rec["protocol"]["resumed"] == 1 and rec["protocol"]["threads_per_segment"] == [1, 1]
    assert "warning: resuming with" not in r2.stderr and not (out / CHECKPOINT).exists()


@pytest.fixture(scope="module")
def disk_full_at_run_json(tmp_path_factory):
    """A run that computed everything and met a full disk writing run.json."""
    out = tmp_path_factory.mktemp("full") / "run"
    r = run_full_disk("runjson", 0, out)
    return out, r


def test_full_disk_while_writing_run_json(disk_full_at_run_json, tmp_path):
    src, r = disk_full_at_run_json
    line = error_line(r, 1)
    assert f"cannot write {src / 'run.json'}: No space left on device (errno 28); nothing was written" in line
    assert not (src / "run.json").exists() and no_temp_files(src)
    # everything computed is in the last checkpoint, taken when the rotation ended
    assert checkpoint_meta(src / CHECKPOINT)[0]["phase"] == "done"
    out = tmp_path / "run"
    shutil.copytree(src, out)
    r2 = run_tiny(out, extra=("--resume",))
    assert r2.returncode == 0, r2.stderr[-3000:]
    assert (out / "profile.csv").read_bytes() == (src / "profile.csv").read_bytes()  # the same result
    rec = json.loads((out / "run.json").read_text())
    assert rec["protocol"]["resumed"] == 1 and not (out / CHECKPOINT).exists()
    assert rec["protocol"]["threads_per_segment"] == [1, 1] and "warning: resuming with" not in r2.stderr


def test_resume_with_another_thread_count_is_recorded_and_bit_identical(disk_full_at_run_json, tmp_path):
    """The native engine's results do not depend on the thread count: a resume on another
    count continues bit for bit, without a warning, and run.json records each segment's.
    (Resumed where only the outputs remain to be written: two threads on a busy machine are slow.)"""
    src, _ = disk_full_at_run_json
    out = tmp_path / "run"
    shutil.copytree(src, out)
    r = drumdem("run", TINY, "--out", str(out), "--quiet", "--threads", "2", "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning: resuming with" not in r.stderr, r.stderr
    assert (out / "profile.csv").read_bytes() == (src / "profile.csv").read_bytes()
    rec = json.loads((out / "run.json").read_text())
    assert [s["engine"]["threads"] for s in rec["segments"]] == [1, 2]
    assert rec["protocol"]["threads_per_segment"] == [1, 2]
    assert not any("threads" in w for w in rec.get("warnings", []))


def test_resume_with_another_thread_count_warns_where_the_engine_depends_on_it(
        disk_full_at_run_json, tmp_path, monkeypatch):
    """An engine whose results may change with the thread count (thread_count_invariant
    False: the YADE and LAMMPS backends) gets a one-line warning and a run.json warning."""
    src, _ = disk_full_at_run_json
    out = tmp_path / "run"
    shutil.copytree(src, out)
    monkeypatch.setattr(NativeEngine, "thread_count_invariant", False)
    lines = []
    DrumRun(RunConfig.from_file(TINY), out, threads=2, resume=True, progress=False,
            log=lines.append).run()
    warn = [ln for ln in lines if ln.startswith("warning: resuming with")]
    assert len(warn) == 1 and "with 2 thread(s), the previous segment ran 1" in warn[0], lines
    rec = json.loads((out / "run.json").read_text())
    assert any("[1, 2] threads" in w for w in rec["warnings"])
