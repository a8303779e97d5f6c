"""The command line as a researcher meets it: progress that reads well in a log file (status
lines, steady_state.png), refusals of the wrong command or law in one line, result files
that honour the umask, quiet ends of pipes, --version, and bad paths reported in one line.
Every run here is the tiny drum (tests/data/tiny.toml) cut to a fifth of a rotation."""
import json
import os
import re
import stat
import subprocess
import importlib.util

import numpy as np
import pytest

from drumdem import checkpoint_file, protocol
from drumdem.config import RunConfig
from drumdem.errors import InputError

from _shared import one_line_error, DRUMDEM, ROOT, TINY_TOML, run_cli

TINY = str(TINY_TOML)
SHORT = ["--set", "protocol.transient_rotations=0.1", "--set", "protocol.window_rotations=0.1"]
SHORT_RAW = {"protocol": {"transient_rotations": 0.1, "window_rotations": 0.1}}


def drumdem(*args, **kw):
    return run_cli(*args, **kw)


def tiny_config(**sections):
    from drumdem.config import load_toml

    raw = load_toml(TINY)
    for sec, vals in {**SHORT_RAW, **sections}.items():
        raw.setdefault(sec, {}).update(vals)
    return RunConfig(raw)


# ---------------------------------------------------------------------------------------
# 1. watching a run

STATUS_ROW = re.compile(r"^(settle|spin|window)\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+$")


def test_status_lines_in_a_log_file_and_steady_state_png(tmp_path):
    """stderr to a file (not a terminal): thermo-style lines, no carriage-return frames;
    the run folder gets steady_state.png, and every file in it is 0644 under umask 022."""
    out = tmp_path / "run"
    r = subprocess.run([DRUMDEM, "run", TINY, "--out", str(out), "--threads", "1", "--quiet", *SHORT],
                       capture_output=True, text=True, preexec_fn=lambda: os.umask(0o022))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "\r" not in r.stderr
    lines = r.stderr.splitlines()
    headers = [ln for ln in lines if ln.split()[:2] == ["phase", "t_sim_s"]]
    rows = [ln for ln in lines if STATUS_ROW.match(ln)]
    assert len(headers) == 2                                     # settle, then the rotating phase
    phases = [ln.split()[0] for ln in rows]
    assert phases[0] == "settle" and "spin" in phases and phases[-1] == "window"
    last = rows[-1].split()
    assert float(last[2]) == pytest.approx(0.2, abs=0.01)         # rotations at the end
    assert int(last[4]) > 0 and 0 < float(last[5]) < 0.05         # contacts, overlap / d
    assert 0.0 < float(last[6]) < 1.5 and 0.5 < float(last[7]) < 1.1   # slope, Ω_bed/Ω
    assert float(last[8]) > 1e5                                   # particle-steps/s
    settled = [ln.split() for ln in rows if ln.startswith("settle")][-1]
    assert float(settled[3]) < 1e-4                               # KE/grain below settle_ke at the end
    rec = json.loads((out / "run.json").read_text())
    assert (out / "steady_state.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "steady_state.png" in rec["files"]
    for f in out.rglob("*"):
        if f.is_file() and f.name != ".lock":
            assert stat.S_IMODE(f.stat().st_mode) == 0o644, f


class _Recorder:
    """An engine that records every method called on it (name and arguments)."""

    def __init__(self, engine, calls):
        self._e, self._calls = engine, calls

    def __getattr__(self, name):
        v = getattr(self._e, name)
        if callable(v):
            def call(*a, **k):
                self._calls.append((name, repr(a), repr(k)))
                return v(*a, **k)
            return call
        return v


def test_status_lines_leave_the_engine_calls_and_results_unchanged(tmp_path, monkeypatch):
    """A line after every sample (the most the status code can do) makes the same engine
    calls as no status at all, so a resumed long run takes the same call sequence."""
    cfg = tiny_config(output={"pictures": False, "snapshots": 0})
    real = protocol.make_engine
    results = {}
    for every in (None, 1e-9):
        calls, lines = [], []
        monkeypatch.setattr(protocol, "make_engine", lambda c, t=None, **kw: _Recorder(real(c, t, **kw), calls))
        out = tmp_path / f"run-{every}"
        protocol.DrumRun(cfg, out, threads=1, progress=False, log=lines.append, status_every=every).run()
        results[every] = (calls, (out / "timeseries.csv").read_text(), (out / "profile.csv").read_text(), lines)
    off, on = results[None], results[1e-9]
    assert off[0] == on[0] and len(on[0]) > 10
    assert off[1] == on[1] and off[2] == on[2]
    assert not any(STATUS_ROW.match(ln) for ln in off[3])
    n_rows = sum(bool(STATUS_ROW.match(ln)) for ln in on[3])
    assert n_rows >= round(0.2 * 60)                              # one per sample at least


@pytest.mark.parametrize("periodic", [False, True])
def test_contact_stats_from_positions_match_the_engine(periodic):
    from drumdem.engine import NativeEngine
    from drumdem.status import contact_stats

    cfg = tiny_config(drum={"periodic": periodic})
    e = NativeEngine(cfg, 1)
    e.fill(1)
    e.advance(0.3)
    d = e.diagnostics()
    n, worst = contact_stats(e.positions(), e.radii(), cfg.R, cfg.L, periodic=periodic)
    assert n == d["contacts"] and n > 100
    assert worst == pytest.approx(d["max_overlap"], rel=1e-9)


def test_a_study_point_logs_status_lines_in_its_study_log(tmp_path):
    from drumdem.study import RUN_LOG, run_point

    cfg = tiny_config(output={"pictures": False, "snapshots": 0})
    res = run_point(cfg.to_dict(), str(tmp_path / "point"), 1)
    assert res["status"] == "done", res
    log = (tmp_path / "point" / RUN_LOG).read_text()
    assert "phase  " in log and re.search(r"\] window\s+\S+\s+0\.20\s", log), log[-2000:]


# ---------------------------------------------------------------------------------------
# 2. the wrong command, the wrong law

def test_run_refuses_a_study_file_naming_the_study_command(tmp_path):
    r = drumdem("run", "studies/fig2.toml", "--out", str(tmp_path / "x"), cwd=ROOT)
    one_line_error(r, "[study]", "./drumdem study studies/fig2.toml")
    assert not (tmp_path / "x").exists()


def test_yade_backend_refuses_the_paper_law_in_one_line(tmp_path):
    r = drumdem("run", TINY, "--backend", "yade", "--out", str(tmp_path / "x"))
    one_line_error(r, "contact.tangential", "spring_slider")
    assert not (tmp_path / "x").exists()
    study = tmp_path / "s.toml"
    study.write_text('[study]\nname = "s"\n[study.grid]\n"walls.plates.mu" = [0.3, 0.0]\n'
                     '[run]\nbackend = "yade"\n')
    one_line_error(drumdem("study", str(study), "--out", str(tmp_path / "st")), "contact.tangential=spring_slider")
    from drumdem.backends.yade import require_spring_slider

    with pytest.raises(InputError, match="contact.tangential"):
        require_spring_slider(RunConfig({}))
    require_spring_slider(RunConfig({"contact": {"tangential": "spring_slider"}}))


# ---------------------------------------------------------------------------------------
# 3. scripts/yade_drum.py and a finished folder of another config

def _yade_drum():
    spec = importlib.util.spec_from_file_location("yade_drum", ROOT / "scripts" / "yade_drum.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_yade_drum_refuses_a_finished_folder_of_another_config(tmp_path, capsys):
    yd = _yade_drum()
    out = tmp_path / "out"
    out.mkdir()
    args = [TINY, str(out), "contact.tangential='spring_slider'"]
    kind, cfg, folder = yd.plan(*yd._parse_cli(args))
    (out / "run.json").write_text(json.dumps({"derived": {"config_hash": "0123456789"}}))
    assert yd.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another config" in err[0] and "0123456789" in err[0]
    # a different parameter on the command line is another config too
    (out / "run.json").write_text(json.dumps({"derived": {"config_hash": cfg.hash()}}))
    assert yd.main(args + ["drum.omega=0.5"]) == 2
    capsys.readouterr()
    # the same config: complete already, left as it is
    assert yd.main(args) == 0
    assert "complete already" in capsys.readouterr().out
    with pytest.raises(InputError, match="OUTDIR"):
        yd.check_finished(out, RunConfig({}))


# ---------------------------------------------------------------------------------------
# 4. result files honour the umask

@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600)])
def test_result_files_honour_the_umask(tmp_path, mask, mode):
    from drumdem.output import atomic_open, current_umask

    old = os.umask(mask)
    try:
        assert current_umask() == mask
        with atomic_open(tmp_path / "a.csv") as f:
            f.write("x\n")
        with atomic_open(tmp_path / "b.png", "wb") as f:
            f.write(b"x")
        checkpoint_file.write(tmp_path / "c.npz", {"a": np.zeros(3)})
    finally:
        os.umask(old)
    for name in ("a.csv", "b.png", "c.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode, name


# ---------------------------------------------------------------------------------------
# 5. pipes, bench, --version

def _into_closed_pipe(*args):
    r, w = os.pipe()
    os.close(r)                      # the reader is gone before the first write, as after `| head`
    try:
        return subprocess.run([DRUMDEM, *args], stdout=w, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    finally:
        os.close(w)


@pytest.mark.parametrize("args", [("model", "--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.5"),
                                  ("study", "studies/fig2.toml", "--dry-run", "--out", "/nonexistent/x"),
                                  ("--help",)])
def test_a_closed_pipe_ends_quietly(args):
    r = _into_closed_pipe(*args)
    assert r.stderr == "" and r.returncode == 141, r.stderr[-2000:]


def test_bench_says_what_n_does_and_how_long_the_first_preparation_takes(tmp_path, monkeypatch, capsys):
    from drumdem import bench, cli

    one_line_error(drumdem("bench", "--n", "500"), "--n", "must be > 952", "L_over_d")

    class Stop(Exception):
        pass

    def stop(*a, **k):
        raise Stop
    monkeypatch.setattr(bench, "CACHE", tmp_path)                 # nothing prepared yet
    monkeypatch.setattr(bench, "prepared_state", stop)             # and nothing prepared here
    with pytest.raises(Stop):
        cli.main(["bench", "--n", "1500", "--threads", "1"])
    err = capsys.readouterr().err
    L = bench.case_config(10.0, 1.0, 1500)["drum"]["L_over_d"]
    assert f"L = {L:.3g} d" in err and "--n 1500" in err
    with pytest.raises(Stop):
        cli.main(["bench", "--threads", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "5 case" not in err[0] and "4 case(s)" in err[0] and "min" in err[0]
    a, b = bench.preparation_estimate(5.0), bench.preparation_estimate(40.0)
    assert 0 < a["seconds"] < b["seconds"] < b["seconds_max"] and b["n"] > 7 * a["n"]


def test_version():
    r = drumdem("--version")
    assert r.returncode == 0, r.stderr
    from drumdem import __version__

    line = r.stdout.strip()
    assert line.startswith(f"drumdem {__version__}") and "git " in line and "built with" in line


# ---------------------------------------------------------------------------------------
# 6. bad paths: one line naming the path and the cause, exit 2

def test_bad_config_paths_are_one_line(tmp_path):
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe" * 10)
    one_line_error(drumdem("run", str(binary)), str(binary), "not UTF-8")
    one_line_error(drumdem("run", str(tmp_path)), str(tmp_path), "Is a directory")
    one_line_error(drumdem("study", str(tmp_path), "--dry-run"), str(tmp_path), "Is a directory")
    one_line_error(drumdem("fit", str(binary), "--lambda", "0.5"), str(binary), "not UTF-8")
    one_line_error(drumdem("model", "--mu-i", "0.5", "--mu-w", "0.3", "--lambda", "0.5", "--out", str(tmp_path)),
                   str(tmp_path), "Is a directory")


def test_bad_out_paths_are_one_line(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    one_line_error(drumdem("run", TINY, "--out", str(afile)), str(afile), "is a file")
    one_line_error(drumdem("run", TINY, "--out", str(afile / "sub")), str(afile / "sub"), "Not a directory")
    one_line_error(drumdem("study", "studies/fig2.toml", "--out", str(afile), cwd=ROOT), str(afile), "File exists")
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        one_line_error(drumdem("run", TINY, "--out", str(ro / "run")), str(ro / "run"), "Permission denied")
    elif os.path.isdir("/sys/kernel"):      # root writes anywhere but in sysfs
        one_line_error(drumdem("run", TINY, "--out", "/sys/kernel/drumdem-test"), "/sys/kernel/drumdem-test",
                       "cannot be used as a run folder")
