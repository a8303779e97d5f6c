"""./drumdem bench [--n N] [--steps S] [--threads T] [--backend ...] [--json] (SPEC §12):
particle-steps per second in a dense flowing drum, at 1 and 2 threads and as N grows."""
import json
import shutil


def register(sub):
    p = sub.add_parser("bench", help="particle-steps per second (SPEC §12)", description=__doc__)
    p.add_argument("--n", type=int, help="grain count of the main case (default: R=20d, L=10d, N≈9.5k)")
    p.add_argument("--steps", type=int, default=2000, help="timed steps per measurement (default 2000)")
    p.add_argument("--threads", type=int, action="append",
                   help="thread count (repeatable; default: 1 and every core)")
    p.add_argument("--backend", choices=("native", "yade", "both"), default="native",
                   help="engine(s) to time; 'both' adds stock YADE beside the native engine")
    p.add_argument("--lengths", default="5,10,20,40",
                   help="L/d of the N-scaling series, comma-separated ('' to skip); default 5,10,20,40")
    p.add_argument("--json", action="store_true", help="print one JSON object (SPEC §11)")
    p.set_defaults(func=main)


def main(args):
    import os

    from ..bench import bench_native, machine, prepared_state
    from ..errors import InputError

    if args.steps < 1:
        raise InputError("--steps", args.steps, "must be >= 1")
    if args.n is not None and args.n < 100:
        raise InputError("--n", args.n, "must be >= 100")
    cores = len(os.sched_getaffinity(0))
    threads = args.threads or sorted({1, cores})
    for t in threads:
        if t < 1:
            raise InputError("--threads", t, "must be >= 1")
    try:
        lengths = [float(v) for v in args.lengths.split(",") if v.strip()]
    except ValueError:
        raise InputError("--lengths", args.lengths, "must be comma-separated numbers") from None
    log = (lambda m: None) if args.json else print
    runs = []

    def show(r):
        runs.append(r)
        log(f"  {r['backend']:7s} threads={r['threads']}  N={r['n']:6d}  steps={r['steps']}  "
            f"{r['seconds']:8.2f} s  {r['particle_steps_per_s']:.3e} particle-steps/s")

    if args.backend in ("native", "both"):
        cfg, state = prepared_state(10.0, args.n, log=log)
        log(f"main case (R=20d, L={cfg['drum']['L_over_d']:.3g}d, Ω=0.4, s=1, dt=5e-6):")
        for t in threads:
            show(bench_native(cfg, state, args.steps, t))
        if lengths and args.n is None:
            log("N scaling (1 thread):")
            for L in lengths:
                c, st = prepared_state(L, log=log)
                show(dict(bench_native(c, st, args.steps, 1), series="scaling"))
    if args.backend in ("yade", "both"):
        from ..backends.yade_bench import bench_yade

        log("stock YADE 2023.02a (Law2_ScGeom_ViscElPhys_Basic spring–slider, facet shell):")
        for t in threads:
            show(bench_yade(args.n, min(args.steps, 500), t))
    lammps = shutil.which("lmp") or shutil.which("lmp_serial")
    out = {"runs": runs, "machine": machine(),
           "lammps": lammps or "not installed (SPEC §12: compared where installed)"}
    if args.json:
        print(json.dumps(out, default=float))
    return 0
