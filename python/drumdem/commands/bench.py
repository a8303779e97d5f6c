"""./drumdem bench [--case NAME] [--R R --L L --omega W] [--n N] [--steps S] [--threads T]
[--backend ...] [--copies K,...] [--dry-run] [--json] (docs/commands.md, bench): particle-steps
per second in a dense flowing drum, at 1 and 2 threads and as N grows."""
import json
import math
import shutil
import sys


def register(sub):
    p = sub.add_parser("bench", help="particle-steps per second (docs/commands.md, bench)", description=__doc__)
    p.add_argument("--case", choices=("bench", "paper40"), default="bench",
                   help="the drum: 'bench' R=20d, L=10d, Ω=0.4 rad/s, s=1, dt=5e-6 s (N≈9.5k); 'paper40' the "
                        "paper's Fig. 4a drum as studies/paper40.toml runs it, R=40d, L=10d, Ω=0.2 rad/s, s=0.1 at "
                        "its automatic dt (N≈38k)")
    p.add_argument("--R", type=float, metavar="R_OVER_D", help="drum radius in grain diameters (default: the case's)")
    p.add_argument("--L", type=float, metavar="L_OVER_D", help="drum length in grain diameters (default: the case's)")
    p.add_argument("--omega", type=float, help="rotation rate [rad/s] (default: the case's)")
    p.add_argument("--n", type=int, help="grain count of the main case: sets its length L (said on stderr; "
                                         "refused with --L)")
    p.add_argument("--steps", type=int, default=2000, help="timed steps per measurement (default 2000)")
    p.add_argument("--threads", type=int, action="append",
                   help="thread count (repeatable; default: 1 and every core)")
    p.add_argument("--backend", choices=("native", "yade", "both", "lammps", "all"), default="native",
                   help="engine(s) to time; 'both' adds stock YADE beside the native engine; 'lammps' times "
                        "the native main case and LAMMPS (MPI ranks = --threads) in one invocation, "
                        "with their ratio; 'all': native, YADE and LAMMPS")
    p.add_argument("--lengths", default=None,
                   help="L/d of the N-scaling series (each length prepared once), comma-separated ('' to skip); "
                        "default 5,10,20,40 for the default case, none otherwise")
    p.add_argument("--copies", default=None,
                   help="N-scaling series without new preparations: the main case's state stacked K times "
                        "along the axis (L = K × L, N = K × N), comma-separated K, one thread; e.g. 1,2,4,8,16,32")
    p.add_argument("--repeat", type=int, default=1,
                   help="time each --copies point this many times, round robin over the series, and keep the "
                        "one of least CPU time (the least disturbed by other processes on a shared machine); default 1")
    p.add_argument("--from", dest="from_run", metavar="RUN_FOLDER",
                   help="time the engine on a run's own state, from its checkpoint (its drum, stiffness, dt "
                        "and grain order; nothing to prepare), e.g. a long run in flight; native only")
    p.add_argument("--dry-run", action="store_true",
                   help="print the cases, their N, whether their flowing state is cached and what preparing "
                        "it costs, then stop")
    p.add_argument("--json", action="store_true", help='print one JSON object {"runs": [...], "machine": {...}} on stdout')
    p.set_defaults(func=main)


# bounds of the drum flags: the config schema's (drum.R_over_d, drum.L_over_d, drum.omega), and
# a bench needs a turning drum
_FLAGS = (("--R", "R", "drum.R_over_d"), ("--L", "L", "drum.L_over_d"), ("--omega", "omega", "drum.omega"))


def _case_from(args):
    """The main case of the flags (InputError naming the flag on a bad value)."""
    from dataclasses import replace

    from ..bench import CASES
    from ..config import RunConfig
    from ..errors import InputError

    case = CASES[args.case]
    changes = {}
    for flag, attr, key in _FLAGS:
        v = getattr(args, attr)
        if v is None:
            continue
        if not math.isfinite(v):
            raise InputError(flag, v, "must be a finite number")
        if flag == "--omega" and v <= 0:
            raise InputError(flag, v, "must be > 0 rad/s: the bench times a flowing (turning) drum")
        try:
            sec, k = key.split(".")
            RunConfig({sec: {k: v}})
        except InputError as err:
            raise InputError(flag, v, f"{err.rule} ({key}; in grain diameters)" if flag != "--omega"
                             else f"{err.rule} ({key})") from None
        changes[{"R": "R_over_d", "L": "L_over_d", "omega": "omega"}[attr]] = v
    if changes:
        case = replace(case, **changes)
    return case


def _int_list(flag, text):
    from ..errors import InputError

    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(flag, text, "must be comma-separated integers") from None
    for v in vals:
        if not 1 <= v <= 1024:
            raise InputError(flag, text, f"every K must be in [1, 1024] (got {v})")
    return vals


def measured_rate(seconds=0.3) -> float:
    """Particle-steps per second of this machine now, one thread: a cubic lattice of 2 000-odd
    touching grains in a small drum at s = 0.01, stepped for ``seconds`` of wall clock (so a
    machine shared with other processes shows as slower); scales the preparation estimate."""
    import time

    import numpy as np

    from ..bench import SOFT, case_config
    from ..engine import NativeEngine

    cfg = case_config(6.0, SOFT, R_over_d=12.0, omega=0.4)
    d = cfg.d
    g = np.arange(-cfg.R + d, cfg.R - d, d)
    x, y, z = np.meshgrid(g, g[g < 0], np.arange(d / 2, cfg.L - d / 2 + 1e-12, d), indexing="ij")
    pos = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < cfg.R - d]
    eng = NativeEngine(cfg, threads=1)
    eng.add_grains(pos, np.full(len(pos), d / 2), np.zeros(len(pos), np.uint8))
    eng.step(20)
    n, t0 = 0, time.perf_counter()
    while True:
        eng.step(20)
        n += 20
        sec = time.perf_counter() - t0
        if sec >= seconds:
            return eng.n * n / sec


def _thread_counts(args):
    """--threads (each >= 1), default 1 and every core."""
    import os

    from ..errors import InputError

    threads = args.threads or sorted({1, len(os.sched_getaffinity(0))})
    for t in threads:
        if t < 1:
            raise InputError("--threads", t, "must be >= 1")
    return threads


def _bench_from_run(args):
    """--from RUN_FOLDER: the native engine on that run's checkpointed state, at each thread count."""
    from ..bench import bench_native, checkpoint_state, machine
    from ..errors import InputError
    from ..progress import rotations_done

    clash = [f for f, v in (("--case", args.case != "bench"), ("--R", args.R is not None), ("--L", args.L is not None),
                            ("--omega", args.omega is not None), ("--n", args.n is not None),
                            ("--lengths", bool(args.lengths)), ("--copies", bool(args.copies)),
                            ("--backend", args.backend != "native")) if v]
    if clash:
        raise InputError("--from", args.from_run, f"times the run's own drum: not with {', '.join(clash)}")
    threads = _thread_counts(args)
    cfg, state, meta = checkpoint_state(args.from_run)
    d = cfg.derived()
    rot = rotations_done(meta, cfg)
    head = (f"run {args.from_run} at {rot:.2f} rotation ({meta.get('phase')}): N = {d['N']}, R = "
            f"{cfg['drum']['R_over_d']:g} d, L = {cfg['drum']['L_over_d']:g} d, Ω = {cfg['drum']['omega']:g} rad/s, "
            f"s = {cfg['time']['stiffness']:g}, dt = {d['dt']:.3g} s, its own grain order, {args.steps} steps after 200")
    if args.dry_run:
        print(head)
        return 0
    if not args.json:
        print(head)
    runs = []
    for t in threads:
        r = dict(bench_native(cfg, state, args.steps, t, dt=d["dt"], own_order=True), case="from_run",
                 run_folder=str(args.from_run))
        spr = cfg.cost()["steps_per_rotation"]   # the run's pace at this rate
        r["rotations_per_hour"] = r["particle_steps_per_s"] / (r["n"] * spr) * 3600 if spr else None
        runs.append(r)
        if not args.json:
            print(f"  native  threads={t}  N={r['n']:6d}  steps={r['steps']}  {r['seconds']:8.2f} s  "
                  f"{r['particle_steps_per_s']:.3e} particle-steps/s  {r['ns_per_particle_step']:.1f} ns/particle-step "
                  f"({r['cpu_ns_per_particle_step']:.1f} ns of CPU per thread)"
                  + (f"  {r['rotations_per_hour']:.3f} rotation/h" if r["rotations_per_hour"] else ""))
    if args.json:
        print(json.dumps({"runs": runs, "machine": machine()}, default=float))
    return 0


def main(args):
    from dataclasses import replace

    from ..bench import (CACHE, CASES, bench_native, cache_path, machine, preparation_estimate, prepared_state,
                         stacked)
    from ..errors import InputError

    def note(msg):  # stderr: --json keeps stdout one JSON object
        print(msg, file=sys.stderr, flush=True)

    if args.steps < 1:
        raise InputError("--steps", args.steps, "must be >= 1")
    if args.n is not None and args.n < 100:
        raise InputError("--n", args.n, "must be >= 100")
    if args.n is not None and args.L is not None:
        raise InputError("--n", args.n, f"and --L {args.L:g} both set the drum length: give one of them")
    if args.from_run is not None:
        return _bench_from_run(args)
    case = _case_from(args)
    custom = case != CASES["bench"]
    if custom and args.backend != "native":
        raise InputError("--backend", args.backend, "the YADE and LAMMPS benches time the default case only: "
                         "--case, --R, --L and --omega need --backend native")
    threads = _thread_counts(args)
    lengths_text = args.lengths if args.lengths is not None else ("" if custom else "5,10,20,40")
    try:
        lengths = [float(v) for v in lengths_text.split(",") if v.strip()]
    except ValueError:
        raise InputError("--lengths", lengths_text, "must be comma-separated numbers") from None
    for L in lengths:
        try:
            replace(case, L_over_d=L).config()
        except InputError as err:
            raise InputError("--lengths", lengths_text, f"L = {L:g}: {err.rule}") from None
    copies = _int_list("--copies", args.copies or "")
    if not 1 <= args.repeat <= 100:
        raise InputError("--repeat", args.repeat, "must be in [1, 100]")
    try:
        base = case.config().grain_count()
    except InputError as err:  # the drum the flags make is no drum drumdem can run
        raise InputError("--R, --L (R/d, L/d)", (case.R_over_d, case.L_over_d), f"{err.key} = {err.value!r}: "
                         f"{err.rule}") from None
    if args.n is not None:
        try:
            cfg_n = case.config(n_target=args.n)
        except InputError as err:
            raise InputError("--n", args.n, f"must be > {base // 10}: the main case keeps R = {case.R_over_d:g} d and "
                             f"sets its length to L = {case.L_over_d:g} d × N/{base}, and {err.key} {err.rule}") from None
        note(f"bench: --n {args.n}: the main case keeps R = {case.R_over_d:g} d, Ω = {case.omega:g} rad/s, "
             f"s = {case.stiffness:g} and sets the drum length to L = {cfg_n['drum']['L_over_d']:.3g} d "
             f"(N = {cfg_n.grain_count()}; L = {case.L_over_d:g} d holds {base})"
             + ("; no N-scaling series" if args.backend in ("native", "both", "all") and lengths else ""))
    cfg_main = case.config(n_target=args.n)

    def fits(c, what):  # a drum that does not fit: one line naming the flags, before anything is prepared
        try:
            c.check_memory()
        except InputError as err:
            raise InputError(what, (c["drum"]["R_over_d"], c["drum"]["L_over_d"]), err.rule) from None
    fits(cfg_main, "--R, --L (R/d, L/d)")
    if copies:
        fits(replace(case, L_over_d=cfg_main["drum"]["L_over_d"] * max(copies)).config(), "--copies (R/d, L/d)")
    cases = [(case, args.n)]
    if args.backend in ("native", "both", "all") and lengths and args.n is None:
        cases += [(replace(case, L_over_d=L), None) for L in lengths]
    todo = {}
    rate = None
    for c, n in cases:
        path = cache_path(n_target=n, case=c)
        if not path.exists():
            if rate is None:  # this machine's speed now, for the estimate (a fraction of a second)
                rate = measured_rate()
            todo.setdefault(path, preparation_estimate(n_target=n, case=c, rate=rate))
    if args.dry_run:
        for c, n in cases:
            path = cache_path(n_target=n, case=c)
            est = preparation_estimate(n_target=n, case=c, rate=rate or measured_rate())
            state = "cached" if path.exists() else (f"to prepare: about {est['seconds'] / 60:.0f} min "
                                                    f"(up to {est['seconds_max'] / 60:.0f} min)")
            print(f"bench: {c.name} {c.describe(n)}  N = {est['n']}  {state}  ({path})")
        for k in copies:
            print(f"bench: copies {k}: N = {k * base if args.n is None else k * cfg_main.grain_count()}, "
                  f"L = {k * cfg_main['drum']['L_over_d']:.3g} d (stacked from the main case)")
        return 0
    if todo:
        ests = list(todo.values())
        note(f"bench: first run of {len(ests)} case(s): preparing their flowing states (N = "
             f"{', '.join(str(e['n']) for e in ests)}; kept in {CACHE} for later runs) takes about "
             f"{sum(e['seconds'] for e in ests) / 60:.0f} min (up to {sum(e['seconds_max'] for e in ests) / 60:.0f} "
             f"min if settling is slow; at {ests[0]['rate']:.2g} particle-steps/s, this machine's speed measured now)")
    log = (lambda m: None) if args.json else print
    runs = []

    def show(r):
        runs.append(r)
        mem = r.get("rss_bytes_per_grain")
        log(f"  {r['backend']:7s} threads={r['threads']}  N={r['n']:6d}  steps={r['steps']}  "
            f"{r['seconds']:8.2f} s  {r['particle_steps_per_s']:.3e} particle-steps/s"
            + (f"  {r['ns_per_particle_step']:.1f} ns/particle-step" if "ns_per_particle_step" in r else "")
            + (f" ({r['cpu_ns_per_particle_step']:.1f} ns of CPU per thread)" if "cpu_ns_per_particle_step" in r else "")
            + (f"  {mem:.0f} B/grain (RSS delta)" if mem else ""))

    if args.backend in ("lammps", "all"):  # fail before the native timings if LAMMPS cannot run
        from ..backends.lammps import find_lmp, find_mpirun

        find_lmp()
        if max(threads) > 1:
            find_mpirun()
    if args.backend in ("native", "both", "lammps", "all"):
        cfg, state = prepared_state(n_target=args.n, log=log, case=case, threads=min(threads))
        dt = case.run_dt(cfg)
        log(f"main case ({case.describe(args.n)}):")
        for t in threads:
            show(dict(bench_native(cfg, state, args.steps, t, dt=dt), case=case.name))
        if lengths and args.n is None and args.backend != "lammps":
            log("N scaling (1 thread):")
            for L in lengths:
                c = replace(case, L_over_d=L)
                cl, st = prepared_state(log=log, case=c, threads=min(threads))
                show(dict(bench_native(cl, st, args.steps, 1, dt=c.run_dt(cl)), series="scaling", case=c.name))
        if copies:
            log(f"N scaling by stacked copies of the main case (1 thread, {args.steps} steps each"
                + (f", fastest of {args.repeat} rounds" if args.repeat > 1 else "") + "):")
            states = {k: stacked(cfg, state, k) for k in copies}
            best = {}
            for _ in range(args.repeat):
                for k in copies:
                    ck, st = states[k]
                    r = dict(bench_native(ck, st, args.steps, 1, dt=dt), series="copies", copies=k, case=case.name)
                    if k not in best or r["cpu_seconds"] < best[k]["cpu_seconds"]:
                        best[k] = dict(r, rounds=args.repeat,
                                       rss_bytes_per_grain=max(r["rss_bytes_per_grain"] or 0,
                                                               best.get(k, {}).get("rss_bytes_per_grain") or 0) or None)
            for k in copies:
                show(best[k])
    if args.backend in ("yade", "both", "all"):
        from ..backends.yade_bench import bench_yade

        log("stock YADE 2023.02a (Law2_ScGeom_ViscElPhys_Basic spring–slider, facet shell):")
        for t in threads:
            show(bench_yade(args.n, min(args.steps, 500), t))
    if args.backend in ("lammps", "all"):
        from ..backends.lammps_bench import bench_lammps

        log("LAMMPS 29Sep2021 (pair granular hooke + linear_nohistory, region walls; threads = MPI ranks):")
        for t in threads:
            show(bench_lammps(args.n, args.steps, t, log=log))
        native = {r["threads"]: r for r in runs if r["backend"] == "native" and "series" not in r}
        for r in [r for r in runs if r["backend"] == "lammps"]:
            if r["threads"] in native:
                ratio = native[r["threads"]]["particle_steps_per_s"] / r["particle_steps_per_s"]
                r["native_over_lammps"] = ratio
                log(f"  native/LAMMPS at {r['threads']} thread(s)/rank(s): {ratio:.2f}")
    lammps = shutil.which("lmp") or shutil.which("lmp_serial")
    out = {"runs": runs, "machine": machine(),
           "lammps": lammps or "not installed (LAMMPS is compared where installed)"}
    if args.json:
        print(json.dumps(out, default=float))
    return 0
