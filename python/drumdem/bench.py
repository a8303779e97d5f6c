"""Benchmark protocol (docs/commands.md, bench).

Cases (``CASES``, ``Case``): the default one, a settled, half-filled drum rotating in the
flowing regime, R = 20 d, L = 10 d, Ω = 0.4 rad/s (N ≈ 9.5k), paper stiffness s = 1,
dt = 5e-6 s; ``paper40``, the paper's Fig. 4a drum as studies/paper40.toml runs it (R = 40 d,
L = 10 d, Ω = 0.2 rad/s, s = 0.1 at its automatic dt; N ≈ 38k); any other drum of the
command line's --R/--L/--omega. Only steps taken in that dense flowing state are timed
(wall clock, after a warm-up), at each thread count, from the same saved state so every
thread count does the same work. Figure: particle-steps per second, N × steps / seconds.
The series over L = 5 d … 40 d, or over K axially stacked copies of the main state
(``stacked``), shows how the cost per grain changes as N grows.

Preparing the flowing state at the case's stiffness from scratch is slow, so it is made at
s = 0.01 (a larger dt), rotated until the bed flows, then brought to the case's s by raising
the stiffness geometrically over RAMP_STEPS (≫ t_c, so grains relax quasi-statically), then
rotated again at that s. The state is cached under build/bench-cache/ keyed by the case.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import stages
from .config import RunConfig
from .engine import NativeEngine
from .physics import G, scale_gamma_n, scale_kn

CACHE = Path(__file__).resolve().parents[2] / "build" / "bench-cache"
DT = 5e-6


@dataclass(frozen=True)
class Case:
    """A bench case: a half-filled drum R × L (in grain diameters) turning at Ω [rad/s],
    timed at stiffness factor s with time step dt (0: the config's automatic dt,
    t_c,min/50). The paper's constants otherwise (frictional plates, μ = 0.3)."""
    name: str = "bench"
    R_over_d: float = 20.0
    L_over_d: float = 10.0
    omega: float = 0.4
    stiffness: float = 1.0
    dt: float = DT

    def config(self, stiffness=None, n_target=None) -> RunConfig:
        return case_config(self.L_over_d, self.stiffness if stiffness is None else stiffness, n_target,
                           R_over_d=self.R_over_d, omega=self.omega, name=self.name)

    def run_dt(self, cfg: RunConfig | None = None) -> float:
        """The time step the case is timed at."""
        return self.dt or (cfg or self.config()).dt()

    def describe(self, n_target=None) -> str:
        cfg = self.config(n_target=n_target)
        return (f"R={self.R_over_d:g}d, L={cfg['drum']['L_over_d']:.3g}d, Ω={self.omega:g}, "
                f"s={self.stiffness:g}, dt={self.run_dt(cfg):.3g}")


# the default case and the paper's Fig. 4a drum as run by studies/paper40.toml (s = 0.1 at its
# automatic dt, 6.48e-6 s)
CASES = {"bench": Case(),
         "paper40": Case("paper40", R_over_d=40.0, L_over_d=10.0, omega=0.2, stiffness=0.1, dt=0.0)}


def case_config(L_over_d=10.0, stiffness=1.0, n_target=None, *, R_over_d=20.0, omega=0.4,
                name="bench") -> RunConfig:
    raw = {"run": {"name": name, "seed": 7},
           "drum": {"R_over_d": R_over_d, "L_over_d": L_over_d, "omega": omega},
           "time": {"stiffness": stiffness}}
    cfg = RunConfig(raw)
    if n_target:  # the length that holds n_target grains
        L = L_over_d * n_target / cfg.grain_count()
        raw["drum"]["L_over_d"] = L
        cfg = RunConfig(raw)
    return cfg


def _case(L_over_d, case: Case | None) -> Case:
    """The case of the functions below: ``case`` if given, else the default case at length
    ``L_over_d`` (their historic first argument)."""
    if case is not None:
        return case
    return replace(CASES["bench"], L_over_d=float(L_over_d))


def _set_stiffness(engine: NativeEngine, stiff: list, s: float, dt: float):
    """Scale every contact of the running engine to stiffness factor s (docs/physics.md, stiffness factor:
    k_n → s k_n, γ_n → √s γ_n, k_t with k_n) from the s = 1 constants `stiff`."""
    from . import _drumdem as E

    def scaled(c):
        return E.ContactParams(scale_kn(s, c.kn), scale_gamma_n(s, c.gamma_n), c.gamma_t, c.mu, scale_kn(s, c.kt))

    engine.set_contacts([scaled(c) for c in stiff[0]], [scaled(c) for c in stiff[1]], dt)


# the preparation below: settle (checks every 0.02 s, at most 400), 1.5 s of rotation at
# s = 0.01 (at Ω = 0.4 rad/s: 0.6 rad, the surface reaches its dynamic angle; another Ω turns
# the same angle, SPIN_SOFT × 0.4/Ω), then RAMP_STEPS + 0.1 s at the case's dt
SETTLE_CHECK, SETTLE_CHECKS, SPIN_SOFT, RAMP_STEPS, SETTLE_HARD = 0.02, 400, 1.5, 20000, 0.1
SOFT = 0.01               # stiffness factor of the fill, settling and first rotation
SETTLE_TYPICAL = 0.5      # [s] simulated settling of these drums (results/fig4: 0.41–0.48 s)
PREPARE_RATE = 1.0e7      # particle-steps/s assumed for the estimate (settling checks, a loaded machine)


def spin_soft(case: Case) -> float:
    """Simulated seconds of the first rotation (at SOFT): the angle 0.4 rad/s × SPIN_SOFT."""
    return SPIN_SOFT * 0.4 / case.omega


def cache_path(L_over_d: float = 10.0, n_target=None, *, case: Case | None = None) -> Path:
    """Where prepared_state keeps the flowing state of this case."""
    case = _case(L_over_d, case)
    cfg = case.config(n_target=n_target)
    key = hashlib.sha256(json.dumps([cfg.hash(), case.run_dt(cfg), "v1"]).encode()).hexdigest()[:12]
    return CACHE / f"flowing-{key}.npz"


def preparation_estimate(L_over_d: float = 10.0, n_target=None, rate=PREPARE_RATE, *,
                         case: Case | None = None) -> dict:
    """What preparing a case costs: N, particle-steps and wall seconds at ``rate``, for a
    typical settling time and for the longest the preparation allows."""
    case = _case(L_over_d, case)
    cfg = case.config(n_target=n_target)
    soft = case.config(SOFT, n_target)
    n = cfg.grain_count()
    hard = RAMP_STEPS + round(SETTLE_HARD / case.run_dt(cfg))

    def steps(settle):
        return (settle + spin_soft(case)) / soft.dt() + hard
    return {"n": n, "particle_steps": n * steps(SETTLE_TYPICAL), "seconds": n * steps(SETTLE_TYPICAL) / rate,
            "seconds_max": n * steps(SETTLE_CHECK * SETTLE_CHECKS) / rate, "rate": rate}


def prepared_state(L_over_d: float = 10.0, n_target=None, log=print, threads=None, *,
                   case: Case | None = None) -> tuple[RunConfig, dict]:
    """A flowing state of the bench case at its stiffness (cached)."""
    case = _case(L_over_d, case)
    cfg = case.config(n_target=n_target)
    path = cache_path(n_target=n_target, case=case)
    if path.exists():
        with np.load(path) as z:
            return cfg, {k: z[k] for k in z.files}
    t0 = time.monotonic()
    soft = case.config(SOFT, n_target)
    est = preparation_estimate(n_target=n_target, case=case)
    log(f"bench: preparing a flowing drum, N = {cfg.grain_count()} (once; cached in {CACHE}): "
        f"about {est['seconds'] / 60:.0f} min")
    eng = NativeEngine(soft, threads=threads)
    stages.fill(eng, soft)
    stages.settle(eng, stages.settle_limit(soft, 1e-4), SETTLE_CHECK, math.inf, max_checks=SETTLE_CHECKS)
    stages.spin(eng, case.omega, reset_overlap=False)
    eng.advance(spin_soft(case))  # rotate until the surface reaches the dynamic angle and flows
    # ramp to the case's s at its time step: s_k = SOFT (s/SOFT)^(k/K)
    ramp_steps, chunks = RAMP_STEPS, 100
    one = case_config(cfg["drum"]["L_over_d"], 1.0, R_over_d=case.R_over_d, omega=case.omega).sim_params(1)
    stiff = (one.grain, one.wall)
    for k in range(1, chunks + 1):
        _set_stiffness(eng, stiff, SOFT * (case.stiffness / SOFT) ** (k / chunks), case.run_dt(cfg))
        eng.step(ramp_steps // chunks)
    eng.advance(SETTLE_HARD)  # settle into the s = 1 flow
    state = eng.state()
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **state)
    tmp.replace(path)
    log(f"bench: prepared in {time.monotonic() - t0:.0f} s")
    return cfg, state


def time_steps(engine, steps: int, warmup: int, cpu: bool = False):
    """``warmup`` untimed steps, then ``steps`` timed ones on any engine of the common
    interface (drumdem.engine). Returns (seconds, diagnostics before, diagnostics after), and
    with ``cpu`` also this process's CPU seconds over the timed steps (an in-process engine:
    on a loaded machine the wall clock also counts the time other processes held the core)."""
    engine.step(warmup)
    d0 = engine.diagnostics()
    c0 = time.process_time()
    t0 = time.perf_counter()
    engine.step(steps)
    sec = time.perf_counter() - t0
    cpu_sec = time.process_time() - c0
    return (sec, d0, engine.diagnostics(), cpu_sec) if cpu else (sec, d0, engine.diagnostics())


def _release_freed_memory():
    """Hand the memory freed so far back to the system (glibc malloc_trim), so that an RSS
    difference measures what is allocated after it, not what reused freed pages."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def rss_bytes() -> int:
    """This process's resident set size now [bytes] (Linux /proc/self/statm), 0 elsewhere."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def stacked(cfg: RunConfig, state: dict, copies: int) -> tuple[RunConfig, dict]:
    """``copies`` copies of a prepared state stacked along the axis: the drum of length
    copies × L holding the grains of copy k in [k L, (k+1) L], every other copy mirrored
    (z → (k+1) L − (z − k L), v_z → −v_z, ω → (−ω_x, −ω_y, ω_z): the reflection is a symmetry
    of the drum), so that each seam joins a plate layer to its own mirror image and keeps
    the axial confinement the plates gave (translated copies would meet two unmatched
    layers there and the bed, at s = 1 held by overlaps of ~1e-4 d, would relax and lose
    most of its contacts). Returns the config and the engine state (internal order: the
    first step sorts it), for an N-scaling series that needs no new preparation."""
    if copies == 1:
        return cfg, state
    one = NativeEngine(cfg, threads=1)
    one.restore(state)
    pos, vel, spin = one.positions(), one.velocities(), one.angular_velocities()
    rad, kinds = one.radii(), one.kinds()
    L = cfg.L
    big_cfg = case_config(cfg["drum"]["L_over_d"] * copies, cfg["time"]["stiffness"],
                          R_over_d=cfg["drum"]["R_over_d"], omega=cfg["drum"]["omega"],
                          name=cfg["run"]["name"])
    P, V, W = [], [], []
    for k in range(copies):
        p, v, w = pos.copy(), vel.copy(), spin.copy()
        if k % 2:
            p[:, 2] = L - p[:, 2]
            v[:, 2] *= -1
            w[:, :2] *= -1
        p[:, 2] += k * L
        P.append(p), V.append(v), W.append(w)
    big = NativeEngine(big_cfg, threads=1)
    big.add_grains(np.vstack(P), np.tile(rad, copies), np.tile(kinds, copies), np.vstack(V), np.vstack(W))
    return big_cfg, big.state()


def bench_native(cfg: RunConfig, state: dict, steps: int, threads: int, warmup: int = 200,
                 dt: float = DT, own_order: bool = False) -> dict:
    """Time ``steps`` steps of the state at ``threads`` threads, after ``warmup``; records the
    memory per grain as the growth of this process's RSS from before the engine was made
    (freed memory handed back first) to after the timed steps, divided by N (engine arrays,
    Verlet list, pair buffers). ``own_order``: keep the state's grain order (a run's own
    checkpoint, timed as that run goes on) instead of the order a new run sorts in."""
    _release_freed_memory()
    rss0 = rss_bytes()
    eng = NativeEngine(cfg, threads=threads)
    eng.set_dt(dt)
    eng.set_omega(cfg["drum"]["omega"])
    # time the grain order a new run sorts in, whichever order the cached state was made in
    eng.restore(state if own_order else {**state, "grain_order": np.array([float(eng.info()["grain_order"])])})
    eng.set_omega(cfg["drum"]["omega"])
    sec, d0, d1, cpu = time_steps(eng, steps, warmup, cpu=True)
    n = eng.n
    rss = rss_bytes() - rss0
    return {"backend": "native", "threads": threads, "n": n, "steps": steps, "seconds": sec,
            "particle_steps_per_s": n * steps / sec, "ns_per_particle_step": 1e9 * sec / (n * steps),
            "cpu_seconds": cpu, "cpu_ns_per_particle_step": 1e9 * cpu / (n * steps * threads),
            "rss_bytes_per_grain": rss / n if rss0 else None, "dt": dt,
            "R_over_d": cfg["drum"]["R_over_d"], "omega": cfg["drum"]["omega"],
            "stiffness": cfg["time"]["stiffness"],
            "L_over_d": cfg["drum"]["L_over_d"],
            "rebuild_every": steps / max(1, d1["rebuilds"] - d0["rebuilds"]),
            "contacts_per_grain": 2 * d1["grain_contacts"] / n,
            "kinetic_energy_per_grain": d1["kinetic_energy"] / n}


def checkpoint_state(folder) -> tuple[RunConfig, dict, dict]:
    """(config, engine state, checkpoint metadata) of a run folder's checkpoint, to time the
    engine on that run's own state (``./drumdem bench --from``). Read as data only; InputError
    naming the folder for a folder that is not a checkpointed run of its config.json."""
    from .progress import checkpointed_run, engine_state

    cfg, meta, _ = checkpointed_run(folder, "--from")
    return cfg, engine_state(folder, "--from"), meta


def machine() -> dict:
    from .protocol import code_version, machine_info

    info = dict(machine_info(), code=code_version())
    try:
        from . import _drumdem as E

        info["native_build_isa"], info["native_kernel_isa"] = E.build_isa(), E.kernel_isa()
    except (ImportError, AttributeError):
        pass
    return info
