"""scripts/long_runs.sh refuses to start a second chain while the first still runs (a second
chain would take a run the first does not hold yet: two two-thread runs on two cores)."""
import os
import shutil
import subprocess
import time

from _shared import ROOT


def _copy_script(tmp_path):
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "long_runs.sh", tmp_path / "scripts" / "long_runs.sh")
    (tmp_path / "logs").mkdir()
    return tmp_path / "scripts" / "long_runs.sh"


def test_a_second_start_is_refused_while_the_chain_lives(tmp_path):
    script = _copy_script(tmp_path)
    # a stand-in chain: a process whose command line is a drumdem study chain's
    chain = subprocess.Popen(["sh", "-c", "sleep 60; : ./drumdem study studies/x.toml"])
    try:
        (tmp_path / "logs" / "long_runs.pids").write_text(f"{chain.pid}\n")
        r = subprocess.run(["sh", str(script)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert f"still runs (pid {chain.pid}" in r.stdout and f"kill -- -{chain.pid}" in r.stdout
        assert (tmp_path / "logs" / "long_runs.pids").read_text() == f"{chain.pid}\n"   # untouched
        assert not (tmp_path / "logs" / "long_runs.log").exists()                       # nothing started
    finally:
        chain.kill()
        chain.wait()


def test_a_stale_pid_file_does_not_block(tmp_path):
    script = _copy_script(tmp_path)
    gone = subprocess.Popen(["true"])
    gone.wait()
    (tmp_path / "logs" / "long_runs.pids").write_text(f"{gone.pid}\n")
    # no drumdem in this folder: the chain it starts ends at once; what matters is that it starts it
    r = subprocess.run(["sh", str(script)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "paper40, then Fig. 4b: pid" in r.stdout
    pids = (tmp_path / "logs" / "long_runs.pids").read_text().split()
    assert len(pids) == 1 and str(gone.pid) not in pids
    deadline = time.time() + 30
    while any(os.path.exists(f"/proc/{p}") for p in pids) and time.time() < deadline:
        time.sleep(0.2)
