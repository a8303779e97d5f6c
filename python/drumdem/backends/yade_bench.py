"""Particle-steps per second of the stock-YADE drum, beside the native engine (docs/commands.md, bench).

``bench_yade(n_target_or_config, steps, threads)`` times ``steps`` YADE steps in the same
dense flowing state the native bench uses (:func:`drumdem.bench.prepared_state`: R = 20 d,
L = 10 d unless ``n`` asks for another length, Ω = 0.4 rad/s, s = 1, dt = 5e-6 s): the
native state's grains (positions, velocities, spins, radii, kinds) are handed to a fresh
YADE drum (:class:`~drumdem.backends.yade.YadeEngine`, spring–slider: the closest stock
law), which first takes ``warmup`` untimed steps (YADE builds its interactions and their
shear history there) and then ``steps`` timed ones (wall clock, ``O.step()`` loop).

Each measurement runs in its own process (``/usr/bin/python3 -m drumdem.backends.yade_bench
--worker ...``) with ``OMP_NUM_THREADS`` set before YADE is imported: YADE fixes its thread
count at import, and the bench process stays free of YADE. Nothing listens (headless
import, README, the stock-YADE backend).

Default steps: ``./drumdem bench --backend both`` passes min(steps, 500); YADE at
~1e6 particle-steps/s takes ~5 s for 500 steps of the 9.5k-grain case.

Command line (until ``./drumdem bench --backend both`` is at hand, and for the README)::

    /usr/bin/python3 -m drumdem.backends.yade_bench [--n N] [--steps S] [--threads 1,2] [--json]
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..config import RunConfig
from .base import bench_main, bench_record, grains_of_native_state

PYTHON = "/usr/bin/python3"
PYDIR = Path(__file__).resolve().parents[2]  # python/

__all__ = ["bench_yade", "yade_state_from_native"]


def _prepared(n_target_or_config, L_over_d=None, log=None):
    from ..bench import prepared_state

    log = log or (lambda m: print(m, file=sys.stderr))
    if isinstance(n_target_or_config, RunConfig):
        cfg = n_target_or_config
        return prepared_state(cfg["drum"]["L_over_d"], None, log=log)
    return prepared_state(10.0 if L_over_d is None else float(L_over_d), n_target_or_config, log=log)


def yade_state_from_native(cfg: RunConfig, state: dict) -> dict:
    """The grains of a native checkpoint in id order (:func:`.base.grains_of_native_state`)."""
    return grains_of_native_state(cfg, state)


def bench_yade(n_target_or_config=None, steps: int = 500, threads: int = 1, *, warmup: int = 200,
               L_over_d=None, log=None, timeout=3600) -> dict:
    """Time ``steps`` steps of the YADE drum in the bench's flowing state (see the module
    doc). ``n_target_or_config``: None (N ≈ 9.5k, L = 10 d), a grain count (the length that
    holds it) or a bench-case RunConfig. Returns ``{"backend": "yade", "threads", "n",
    "steps", "seconds", "particle_steps_per_s", ...}``."""
    from ..bench import DT

    cfg, state = _prepared(n_target_or_config, L_over_d, log)
    grains = yade_state_from_native(cfg, state)
    raw = cfg.to_dict()
    raw["contact"]["tangential"] = "spring_slider"
    raw["time"]["dt"] = DT
    with tempfile.TemporaryDirectory(prefix="drumdem-yade-bench-") as tmp:
        path = Path(tmp) / "state.npz"
        np.savez(path, config=np.frombuffer(json.dumps(raw).encode(), np.uint8),
                 omega=np.array([0.4]), **grains)
        env = dict(os.environ, OMP_NUM_THREADS=str(int(threads)),
                   PYTHONPATH=str(PYDIR) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        cmd = [PYTHON, "-m", "drumdem.backends.yade_bench", "--worker", str(path),
               "--steps", str(int(steps)), "--threads", str(int(threads)), "--warmup", str(int(warmup))]
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"YADE bench worker failed (exit {res.returncode}):\n{res.stderr[-3000:]}")
    rec = json.loads(res.stdout.strip().splitlines()[-1])
    rec["L_over_d"] = cfg["drum"]["L_over_d"]
    return rec


def _worker(path, steps, threads, warmup):
    from ..bench import time_steps
    from .yade import YadeEngine

    with np.load(path) as z:
        raw = json.loads(bytes(z["config"]).decode())
        g = {k: z[k] for k in ("positions", "velocities", "angular_velocities", "radii", "kinds")}
        omega = float(z["omega"][0])
    cfg = RunConfig(raw)
    t_build = time.perf_counter()
    eng = YadeEngine(cfg, threads)
    eng.add_grains(g["positions"], g["radii"], g["kinds"], velocities=g["velocities"],
                   angular_velocities=g["angular_velocities"])
    eng.set_omega(omega)
    t_build = time.perf_counter() - t_build
    sec, d0, d1 = time_steps(eng, steps, warmup)
    info = eng.info()
    n = eng.n
    return bench_record("yade", threads, n, steps, sec, d0, d1, cfg.d, warmup, eng.dt,
                        openmp_threads=info["openmp_threads_at_import"], yade_version=info["yade_version"],
                        law="spring_slider (Law2_ScGeom_ViscElPhys_Basic)", shell_segments=info["shell"],
                        build_seconds=t_build)

def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(prog="python3 -m drumdem.backends.yade_bench", description=__doc__.splitlines()[0])
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--n", type=int, help="grain count (default: R=20d, L=10d, N≈9.5k)")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts (default 1,2)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.worker:
        rec = _worker(a.worker, a.steps, int(a.threads), a.warmup)
        print(json.dumps(rec, default=float))
        return 0
    threads = [int(t) for t in a.threads.split(",") if t.strip()]
    return bench_main(a, [(threads, threads)], lambda log: _prepared(a.n, log=log),
                      lambda t, log: bench_yade(a.n, a.steps, t, warmup=a.warmup, log=log))


if __name__ == "__main__":
    sys.exit(main())
