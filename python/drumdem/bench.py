"""Benchmark protocol (docs/commands.md, bench).

Case: a settled, half-filled drum rotating in the flowing regime, R = 20 d, L = 10 d,
Ω = 0.4 rad/s (N ≈ 9.5k), paper stiffness s = 1, dt = 5e-6 s. Only steps taken in that
dense flowing state are timed (wall clock, after a warm-up), at each thread count, from
the same saved state so every thread count does the same work. Figure: particle-steps per
second, N × steps / seconds. The series over L = 5 d … 40 d shows the cost per grain
staying flat as N grows.

Preparing the flowing state at s = 1 from scratch is slow, so it is made at s = 0.01
(10× larger dt), rotated until the bed flows, then brought to s = 1 by raising the
stiffness geometrically over `ramp_time` (≫ t_c, so grains relax quasi-statically), then
rotated again at s = 1. The state is cached under build/bench-cache/ keyed by the case.
"""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from . import stages
from .config import RunConfig
from .engine import NativeEngine
from .physics import G, scale_gamma_n, scale_kn

CACHE = Path(__file__).resolve().parents[2] / "build" / "bench-cache"
DT = 5e-6


def case_config(L_over_d=10.0, stiffness=1.0, n_target=None) -> RunConfig:
    raw = {"run": {"name": "bench", "seed": 7},
           "drum": {"R_over_d": 20.0, "L_over_d": L_over_d, "omega": 0.4},
           "time": {"stiffness": stiffness}}
    cfg = RunConfig(raw)
    if n_target:  # the length that holds n_target grains
        L = L_over_d * n_target / cfg.grain_count()
        raw["drum"]["L_over_d"] = L
        cfg = RunConfig(raw)
    return cfg


def _set_stiffness(engine: NativeEngine, stiff: list, s: float, dt: float):
    """Scale every contact of the running engine to stiffness factor s (docs/physics.md, stiffness factor:
    k_n → s k_n, γ_n → √s γ_n, k_t with k_n) from the s = 1 constants `stiff`."""
    from . import _drumdem as E

    def scaled(c):
        return E.ContactParams(scale_kn(s, c.kn), scale_gamma_n(s, c.gamma_n), c.gamma_t, c.mu, scale_kn(s, c.kt))

    engine.set_contacts([scaled(c) for c in stiff[0]], [scaled(c) for c in stiff[1]], dt)


# the preparation below: settle (checks every 0.02 s, at most 400), 1.5 s of rotation at
# s = 0.01, then RAMP_STEPS + 0.1 s at DT
SETTLE_CHECK, SETTLE_CHECKS, SPIN_SOFT, RAMP_STEPS, SETTLE_HARD = 0.02, 400, 1.5, 20000, 0.1
SETTLE_TYPICAL = 0.5      # [s] simulated settling of these drums (results/fig4: 0.41–0.48 s)
PREPARE_RATE = 1.0e7      # particle-steps/s assumed for the estimate (settling checks, a loaded machine)


def cache_path(L_over_d: float, n_target=None) -> Path:
    """Where prepared_state keeps the flowing state of this case."""
    cfg = case_config(L_over_d, 1.0, n_target)
    key = hashlib.sha256(json.dumps([cfg.hash(), DT, "v1"]).encode()).hexdigest()[:12]
    return CACHE / f"flowing-{key}.npz"


def preparation_estimate(L_over_d: float, n_target=None, rate=PREPARE_RATE) -> dict:
    """What preparing a case costs: N, particle-steps and wall seconds at ``rate``, for a
    typical settling time and for the longest the preparation allows."""
    cfg = case_config(L_over_d, 1.0, n_target)
    soft = case_config(cfg["drum"]["L_over_d"], 0.01)
    n = cfg.grain_count()
    hard = RAMP_STEPS + round(SETTLE_HARD / DT)

    def steps(settle):
        return (settle + SPIN_SOFT) / soft.dt() + hard
    return {"n": n, "particle_steps": n * steps(SETTLE_TYPICAL), "seconds": n * steps(SETTLE_TYPICAL) / rate,
            "seconds_max": n * steps(SETTLE_CHECK * SETTLE_CHECKS) / rate, "rate": rate}


def prepared_state(L_over_d: float, n_target=None, log=print, threads=None) -> tuple[RunConfig, dict]:
    """A flowing s = 1 state of the bench case (cached)."""
    cfg = case_config(L_over_d, 1.0, n_target)
    path = cache_path(L_over_d, n_target)
    if path.exists():
        with np.load(path) as z:
            return cfg, {k: z[k] for k in z.files}
    t0 = time.monotonic()
    soft = case_config(cfg["drum"]["L_over_d"], 0.01)
    est = preparation_estimate(L_over_d, n_target)
    log(f"bench: preparing a flowing drum, N = {cfg.grain_count()} (once; cached in {CACHE}): "
        f"about {est['seconds'] / 60:.0f} min")
    eng = NativeEngine(soft, threads=threads)
    stages.fill(eng, soft)
    stages.settle(eng, stages.settle_limit(soft, 1e-4), SETTLE_CHECK, math.inf, max_checks=SETTLE_CHECKS)
    stages.spin(eng, 0.4, reset_overlap=False)
    eng.advance(SPIN_SOFT)  # rotate until the surface reaches the dynamic angle and flows
    # ramp to s = 1 at the s = 1 time step: s_k = 0.01^(1 - k/K)
    ramp_steps, chunks = RAMP_STEPS, 100
    hard = cfg.sim_params(1)
    stiff = (hard.grain, hard.wall)
    for k in range(1, chunks + 1):
        _set_stiffness(eng, stiff, 0.01 ** (1 - k / chunks), DT)
        eng.step(ramp_steps // chunks)
    eng.advance(SETTLE_HARD)  # settle into the s = 1 flow
    state = eng.state()
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **state)
    tmp.replace(path)
    log(f"bench: prepared in {time.monotonic() - t0:.0f} s")
    return cfg, state


def time_steps(engine, steps: int, warmup: int):
    """``warmup`` untimed steps, then ``steps`` timed ones on any engine of the common
    interface (drumdem.engine). Returns (seconds, diagnostics before, diagnostics after)."""
    engine.step(warmup)
    d0 = engine.diagnostics()
    t0 = time.perf_counter()
    engine.step(steps)
    sec = time.perf_counter() - t0
    return sec, d0, engine.diagnostics()


def bench_native(cfg: RunConfig, state: dict, steps: int, threads: int, warmup: int = 200) -> dict:
    eng = NativeEngine(cfg, threads=threads)
    eng.set_dt(DT)
    eng.set_omega(0.4)
    eng.restore(state)
    eng.set_omega(0.4)
    sec, d0, d1 = time_steps(eng, steps, warmup)
    n = eng.n
    return {"backend": "native", "threads": threads, "n": n, "steps": steps, "seconds": sec,
            "particle_steps_per_s": n * steps / sec,
            "L_over_d": cfg["drum"]["L_over_d"],
            "rebuild_every": steps / max(1, d1["rebuilds"] - d0["rebuilds"]),
            "contacts_per_grain": 2 * d1["grain_contacts"] / n,
            "kinetic_energy_per_grain": d1["kinetic_energy"] / n}


def machine() -> dict:
    from .protocol import code_version, machine_info

    info = dict(machine_info(), code=code_version())
    try:
        from . import _drumdem as E

        info["native_build_isa"], info["native_kernel_isa"] = E.build_isa(), E.kernel_isa()
    except (ImportError, AttributeError):
        pass
    return info
