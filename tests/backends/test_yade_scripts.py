"""The YADE-user scripts: scripts/yade_drum.py under ``yade -n -x`` and under
``/usr/bin/python3.11`` writes the run folder ``./drumdem run --backend yade`` writes; the
yade-batch tables give the run folders of ``./drumdem study ... --set run.backend=yade``;
scripts/yade_batch_check.py fails loudly when a job fails although yade-batch exits 0; and
nothing is left listening."""
import importlib.util
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from drumdem.backends import yade as Y
from drumdem.study import Study

from _yade_sockets import yade_listeners

from _shared import ROOT
SCRIPTS = ROOT / "scripts"
PY311 = "/usr/bin/python3.11"

pytestmark = pytest.mark.skipif(not (os.path.isdir(Y.YADE_PY) and shutil.which("yade-batch")),
                                reason="stock YADE not installed")

TINY = """[run]
name = "yade-tiny"
[drum]
R_over_d = 5
L_over_d = 2
omega = 2.0
[time]
stiffness = 0.01
dt_divisor = 25
[contact]
tangential = "spring_slider"
[protocol]
transient_rotations = 0.02
window_rotations = 0.05
samples_per_rotation = 100
[output]
snapshots = 1
pictures = false
"""


def load(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def test_yade_drum_under_python311_and_yade_x_writes_the_drumdem_run_folder(tiny, tmp_path):
    out_py = tmp_path / "py"
    r = subprocess.run([PY311, str(SCRIPTS / "yade_drum.py"), str(tiny), str(out_py)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().splitlines()[-1] == f"yade_drum: complete {out_py}"
    # the user script check: the yade launcher itself (it opens its servers while it runs)
    out_yx = tmp_path / "yx"
    r = subprocess.run(["yade", "-n", "-x", str(SCRIPTS / "yade_drum.py"), str(tiny), str(out_yx)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"yade_drum: complete {out_yx}" in r.stdout
    a = json.loads((out_py / "run.json").read_text())
    b = json.loads((out_yx / "run.json").read_text())
    for rec in (a, b):
        assert rec["engine"]["backend"] == "yade" and rec["config"]["run"]["backend"] == "yade"
        assert rec["diagnostics"]["outside"] == 0
    # the same run, and YADE is deterministic: the same profile to the last digit
    assert a["derived"]["config_hash"] == b["derived"]["config_hash"]
    assert (out_py / "profile.csv").read_text() == (out_yx / "profile.csv").read_text()
    # the default folder is ./drumdem run's: runs/<name>-<hash>, the hash of --backend yade
    from drumdem.config import RunConfig

    cfg = RunConfig.from_file(tiny, [("run.backend", "yade")])
    assert a["derived"]["config_hash"] == cfg.hash()
    yd = load("yade_drum")
    kind, c2, folder = yd.plan(str(tiny), None, {})
    assert kind == "run" and folder == Path("runs") / f"yade-tiny-{cfg.hash()}"
    assert yade_listeners() == set()


@pytest.mark.parametrize("table, study", [("fig2", "fig2"), ("fig4", "fig4")])
def test_batch_tables_give_the_study_run_folders(table, study):
    yd, ybc = load("yade_drum"), load("yade_batch_check")
    st = Study.from_file(ROOT / "studies" / f"{study}.toml", [("run.backend", "yade"), ("contact.tangential", "spring_slider")])
    want = {(str(st.folder(p, st.default_root())), p.hash) for p in st.points}
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        tpath = f"studies/yade/{table}.table"
        got = {(str(f), h) for f, h in (ybc.expected(tpath, ln, yd) for ln in ybc.table_lines(tpath))}
    finally:
        os.chdir(cwd)
    assert got == want
    heads = (ROOT / "studies" / "yade" / f"{table}.table").read_text()
    assert "!" not in "".join(l.split("#")[0] for l in heads.splitlines())   # no !NAME column


def test_batch_check_runs_the_jobs_and_fails_loudly_on_a_failed_job(tmp_path):
    study = tmp_path / "tiny_study.toml"
    study.write_text('[study]\nname = "tinyyade"\n[study.grid]\n"walls.plates.mu" = [0.3, 0.0]\n'
                     + TINY.replace('[run]\nname = "yade-tiny"\n', ""))
    good = tmp_path / "good.table"
    good.write_text(f"description  study  walls.plates.mu\nt_mu0.3  '{study}'  0.3\nt_mu0  =  0.0\n")
    bad = tmp_path / "bad.table"
    bad.write_text(f"description  study  walls.plates.mu\nt_mu0.3  '{study}'  0.3\nt_mu0.5  =  0.5\n")
    r = subprocess.run([PY311, str(SCRIPTS / "yade_batch_check.py"), str(good), "--logdir", str(tmp_path / "lg")],
                       capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "all 2 job(s) passed" in r.stdout
    st = Study.from_file(study, [("run.backend", "yade")])
    for p in st.points:
        rec = json.loads((tmp_path / st.folder(p, st.default_root()) / "run.json").read_text())
        assert rec["engine"]["backend"] == "yade" and rec["derived"]["config_hash"] == p.hash
    # a failing line: yade-batch itself still exits 0, the check exits 1 and names the job
    r = subprocess.run([PY311, str(SCRIPTS / "yade_batch_check.py"), str(bad), "--logdir", str(tmp_path / "lb")],
                       capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert r.returncode == 1, r.stdout[-3000:]
    assert "yade-batch exited 0" in r.stdout
    assert "t_mu0.5" in r.stdout and "FAILED" in r.stdout
    check = json.loads((tmp_path / "lb" / "check.json").read_text())
    assert check["batch_exit"] == 0
    assert [j["ok"] for j in check["jobs"]] == [True, False]
    assert yade_listeners() == set()


def test_yade_batch_crashes_on_a_foreign_bang_column_and_the_check_refuses_it(tmp_path):
    """README, the stock-YADE backend, re-tested: a !NAME column other than yade-batch's own crashes it
    (NameError in 2023.02a); yade_batch_check.py refuses such a table up front."""
    t = tmp_path / "bang.table"
    t.write_text("description  walls.plates.mu  !FOO\nx  0.3  1\n")
    ybc = load("yade_batch_check")
    r = subprocess.run([PY311, "-c", ybc.NO_HTTP, ybc.YADE_BATCH, "--dry-run", "--disable-pynotify", str(t),
                        str(SCRIPTS / "yade_drum.py")], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode != 0 and "NameError" in r.stderr
    r = subprocess.run([PY311, str(SCRIPTS / "yade_batch_check.py"), str(t)], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert r.returncode == 2 and "!FOO" in r.stderr
    ok = tmp_path / "threads.table"
    ok.write_text("description  walls.plates.mu  !THREADS\nx  0.3  1\n")
    r = subprocess.run([PY311, "-c", ybc.NO_HTTP, ybc.YADE_BATCH, "--dry-run", "--disable-pynotify", str(ok),
                        str(SCRIPTS / "yade_drum.py")], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]


def test_headless_launcher_passes_threads_and_exit_status(tmp_path):
    s = tmp_path / "s.py"
    s.write_text("import os, sys\nprint('threads', os.environ['OMP_NUM_THREADS'], sys.argv[1:])\n"
                 "sys.exit(int(sys.argv[1]))\n")
    for code in (0, 3):
        r = subprocess.run([PY311, str(SCRIPTS / "yade_headless.py"), "--threads=2", "--nice=1", "-x", str(s),
                            str(code)], capture_output=True, text=True, timeout=60)
        assert r.returncode == code
        assert f"threads 2 ['{code}']" in r.stdout
        assert ("Yade: normal exit." in r.stdout) == (code == 0)
