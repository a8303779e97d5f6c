"""Huge pages for the engine's memory (drumdem/hugepages.py): the launcher asks for them
where the kernel gives them on request, they change no value, and every run says whether
it had them."""
import os
import subprocess
import sys

import pytest

from drumdem import hugepages
from drumdem.hugepages import TUNABLE, hugepage_env

from _shared import DRUMDEM, ROOT, run_cli

GIVES = hugepages.thp_mode() == "madvise" and hugepages._glibc_at_least(2, 35)


def test_the_environment_to_start_again_with(monkeypatch):
    monkeypatch.setattr(hugepages, "thp_mode", lambda: "madvise")
    monkeypatch.setattr(hugepages, "_glibc_at_least", lambda *v: True)
    assert hugepage_env({"PATH": "/bin"})["GLIBC_TUNABLES"] == TUNABLE
    # other tunables kept, the new one appended
    env = hugepage_env({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"})
    assert env["GLIBC_TUNABLES"] == f"glibc.malloc.arena_max=2:{TUNABLE}"
    assert hugepage_env(env) is None                                   # already set: no loop
    assert hugepage_env({"DRUMDEM_HUGEPAGES": "0"}) is None            # turned off
    for mode in ("always", "never", "unavailable"):                    # nothing to gain
        monkeypatch.setattr(hugepages, "thp_mode", lambda m=mode: m)
        assert hugepage_env({}) is None
    monkeypatch.setattr(hugepages, "thp_mode", lambda: "madvise")
    monkeypatch.setattr(hugepages, "_glibc_at_least", lambda *v: False)  # glibc < 2.35 ignores it
    assert hugepage_env({}) is None


@pytest.mark.skipif(not GIVES, reason="the kernel does not give huge pages on request here")
def test_the_launcher_starts_with_huge_pages_unless_told_not_to():
    r = run_cli("--version")
    assert r.returncode == 0 and "huge pages on (kernel: madvise)" in r.stdout, r.stdout + r.stderr
    off = subprocess.run([DRUMDEM, "--version"], capture_output=True, text=True,
                         env={**os.environ, "DRUMDEM_HUGEPAGES": "0"})
    assert off.returncode == 0 and "huge pages off" in off.stdout


_STEPS = """
import hashlib, sys
import numpy as np
from drumdem import stages
from drumdem.config import RunConfig
from drumdem.engine import NativeEngine
cfg = RunConfig({"run": {"seed": 5}, "drum": {"R_over_d": 6, "L_over_d": 4, "omega": 2.0},
                 "time": {"stiffness": 0.1}})
e = NativeEngine(cfg, 1)
stages.fill(e, cfg)
stages.spin(e, 2.0)
e.step(1500)
a = np.concatenate([e.positions().ravel(), e.velocities().ravel(), e.angular_velocities().ravel()])
from drumdem.hugepages import describe
print(describe()["engine_on_hugepages"], hashlib.sha256(a.tobytes()).hexdigest())
"""


@pytest.mark.skipif(not GIVES, reason="the kernel does not give huge pages on request here")
def test_huge_pages_change_no_value():
    # the same fill and 1500 steps with and without the tunable: the same bits
    out = []
    for tunable in (TUNABLE, None):
        env = {k: v for k, v in os.environ.items() if k != "GLIBC_TUNABLES"}
        if tunable:
            env["GLIBC_TUNABLES"] = tunable
        env["PYTHONPATH"] = str(ROOT / "python")
        r = subprocess.run([sys.executable, "-c", _STEPS], capture_output=True, text=True, env=env, timeout=600)
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.split())
    assert [o[0] for o in out] == ["True", "False"]     # they really differ in how memory is mapped
    assert out[0][1] == out[1][1]


def test_run_json_says_how_the_memory_was_mapped():
    from drumdem.protocol import machine_info

    info = machine_info()
    assert info["transparent_hugepages"] in ("always", "madvise", "never", "unavailable")
    assert isinstance(info["engine_on_hugepages"], bool)
