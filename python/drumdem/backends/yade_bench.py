"""Particle-steps per second of the stock-YADE drum, beside the native engine (SPEC §12).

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
import, SPEC §13).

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
    """The grains of a native checkpoint in id order: positions, velocities, angular
    velocities (N, 3), radii, kinds."""
    from ..engine import NativeEngine

    eng = NativeEngine(cfg, threads=1)
    eng.restore(state)
    return {"positions": eng.positions(), "velocities": eng.velocities(),
            "angular_velocities": eng.sim.angular_velocities(), "radii": eng.radii(),
            "kinds": eng.kinds().astype(np.uint8)}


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
    return {"backend": "yade", "threads": threads, "n": n, "steps": steps, "seconds": sec,
            "particle_steps_per_s": n * steps / sec,
            "openmp_threads": info["openmp_threads_at_import"], "yade_version": info["yade_version"],
            "law": "spring_slider (Law2_ScGeom_ViscElPhys_Basic)", "shell_segments": info["shell"],
            "warmup_steps": warmup, "build_seconds": t_build, "dt": eng.dt,
            "contacts_per_grain": 2 * d1["grain_contacts"] / n,
            "kinetic_energy_per_grain": d1["kinetic_energy"] / n,
            "kinetic_energy_per_grain_before": d0["kinetic_energy"] / n,
            "max_overlap_over_d": d1["max_overlap"] / cfg.d, "outside": d1["outside"]}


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
    from ..bench import bench_native, machine

    log = (lambda m: print(m, file=sys.stderr)) if a.json else print
    runs = []
    threads = [int(t) for t in a.threads.split(",") if t.strip()]
    cfg, state = _prepared(a.n, log=log)
    for t in threads:
        runs.append(bench_native(cfg, state, a.steps, t))
    for t in threads:
        runs.append(bench_yade(a.n, a.steps, t, warmup=a.warmup, log=log))
    for r in runs:
        log(f"  {r['backend']:7s} threads={r['threads']}  N={r['n']:6d}  steps={r['steps']}  "
            f"{r['seconds']:8.2f} s  {r['particle_steps_per_s']:.3e} particle-steps/s")
    if a.json:
        print(json.dumps({"runs": runs, "machine": machine()}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
