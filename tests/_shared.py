"""What several test files share: the repo's paths, the CLI runner, the tiny configs and the
SimParams set-ups of a few grains. Imported by name (``from _shared import ROOT``): conftest.py
puts tests/ on sys.path; conftest.py also offers each as a fixture."""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]          # the repository
PYTHON = "/usr/bin/python3"                          # Debian's, the one ./drumdem runs on
DRUMDEM = str(ROOT / "drumdem")                      # the CLI
DATA = ROOT / "tests" / "data"
TINY_TOML = DATA / "tiny.toml"                       # the tiny drum (N ≈ 460)
REGRESSION = DATA / "regression"                     # committed references (scripts/make_regression_refs.py)
# the latest checkpoint of every long run in flight (results/<study>/<run>/checkpoint.npz),
# and their test ids as a list (an ids function would be called on pytest's placeholder when
# no run is in flight)
COMMITTED_CHECKPOINTS = sorted((ROOT / "results").glob("*/*/checkpoint.npz"))
CHECKPOINT_IDS = [p.parent.name[-10:] for p in COMMITTED_CHECKPOINTS]


def cli_env(env=None):
    """os.environ with python/ first on PYTHONPATH, plus `env` (a dict of overrides)."""
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT / "python"), e.get("PYTHONPATH")) if p)
    e.update(env or {})
    return e


def run_cli(*args, env=None, **kw):
    """./drumdem with `args`: the CompletedProcess (returncode, stdout, stderr as text).
    `env` overrides variables of cli_env(); other keywords (timeout, cwd, ...) go to
    subprocess.run."""
    return subprocess.run([DRUMDEM, *map(str, args)], capture_output=True, text=True, env=cli_env(env), **kw)


def sim_params(**attrs):
    """A native SimParams with `attrs` set in order (defaults otherwise)."""
    from drumdem import _drumdem

    p = _drumdem.SimParams()
    for k, v in attrs.items():
        setattr(p, k, v)
    return p


def free_params(**attrs):
    """SimParams of grains in free space: no cylinder, no plates, no gravity; then `attrs`."""
    return sim_params(cylinder=False, plates=False, gravity=[0.0, 0.0, 0.0], **attrs)


def one_line_error(r, *needles):
    """A refused command: exit 2, one line on stderr (no traceback) holding every needle."""
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def kill_at_checkpoint(proc, out, min_chunk=1, timeout=300.0, poll=0.05):
    """SIGKILL the run `proc` (a Popen writing the run folder `out`) once its checkpoint is
    of the rotating phase with at least `min_chunk` samples. Returns that checkpoint's
    metadata, or None if the run ended first (or `timeout` s passed: then it is killed
    anyway); waits for `proc`."""
    import numpy as np

    ckpt = Path(out) / "checkpoint.npz"
    deadline = time.time() + timeout
    meta = None
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists():
            try:
                with np.load(ckpt) as z:
                    m = json.loads(bytes(z["meta"]).decode())
            except Exception:   # being written: the next poll reads the finished file
                m = {}
            if m.get("phase") in ("spin", "window") and m.get("chunk", 0) >= min_chunk:
                os.kill(proc.pid, signal.SIGKILL)
                meta = m
                break
        time.sleep(poll)
    if proc.poll() is None and meta is None:   # timed out: leave no run behind
        proc.kill()
    proc.wait()
    return meta


def turning_drum(name, seed, periodic=False, flow_steps=2000):
    """(config, engine) of a small drum (R = 6 d, L = 4 d, Ω = 2 rad/s, s = 0.1) filled,
    settled, turned and run ``flow_steps`` steps into its flow: grains move against each
    other, contacts slide and stick (one thread)."""
    from drumdem import stages
    from drumdem.config import RunConfig
    from drumdem.engine import NativeEngine

    cfg = RunConfig({"run": {"name": name, "seed": seed},
                     "drum": {"R_over_d": 6, "L_over_d": 4, "omega": 2.0, "periodic": periodic},
                     "time": {"stiffness": 0.1}})
    eng = NativeEngine(cfg, 1)
    stages.fill(eng, cfg)
    stages.settle(eng, stages.settle_limit(cfg), 0.02, 0.2)
    stages.spin(eng, cfg["drum"]["omega"])
    eng.step(flow_steps)
    return cfg, eng
