"""./drumdem run CONFIG.toml [--set key=value]... [--out DIR] [--backend native|yade|lammps]
[--threads N] [--resume] [--log-every SECONDS]: one run of the protocol (docs/physics.md,
protocol), written to a run folder (docs/run_folder.md); every option: docs/commands.md.

Progress: bars on a terminal; where stderr is not a terminal (a log file, a pipe, a batch
job), thermo-style status lines instead, one per line, every 30 s of wall time (the
columns: docs/commands.md, run)."""
import sys
from pathlib import Path

from ..status import DEFAULT_EVERY


def register(sub):
    p = sub.add_parser("run", help="one drum run: fill, settle, rotate, measure, write outputs",
                       description=__doc__)
    p.add_argument("config", help="run config (TOML); the keys: docs/config.md")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set drum.omega=0.2 (repeatable)")
    p.add_argument("--out", help="run folder (default: runs/<name>-<config hash>)")
    p.add_argument("--backend", choices=("native", "yade", "lammps"),
                   help="engine (default: run.backend); lammps: Debian's LAMMPS, --threads = MPI ranks")
    p.add_argument("--threads", type=int, help="threads (default: engine.threads, 0 = all cores)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (status lines still go to a stderr that is not a terminal; "
                        "--log-every 0 silences them)")
    p.add_argument("--log-every", type=float, metavar="SECONDS",
                   help="a status line (phase, simulated time, rotations, KE, contacts, overlap, slope, "
                        "bed rotation, particle-steps/s) every SECONDS of wall time, instead of bars; "
                        f"default {DEFAULT_EVERY:g} when stderr is not a terminal, none on a terminal; 0: none")
    p.set_defaults(func=main)


def main(args):
    from ..config import RunConfig, load_toml, parse_override
    from ..errors import InputError
    from ..protocol import run

    overrides = [parse_override(s) for s in args.overrides]
    if args.backend:
        overrides.append(("run.backend", args.backend))
    if args.threads is not None and args.threads < 0:
        raise InputError("--threads", args.threads, "must be >= 0")
    if args.log_every is not None and not args.log_every >= 0:
        raise InputError("--log-every", args.log_every, "must be >= 0 (seconds; 0: no status lines)")
    raw = load_toml(args.config)
    if "study" in raw:
        raise InputError("config", args.config, "is a study file (it has a [study] table): run it "
                         f"with ./drumdem study {args.config}")
    config = RunConfig(raw, overrides)
    if config["run"]["backend"] == "yade":
        from ..backends.yade import require_spring_slider

        require_spring_slider(config)
    elif config["run"]["backend"] == "lammps":  # lmp, mpirun, constants LAMMPS can take: before any folder
        from ..backends.lammps import check_lammps

        check_lammps(config, args.threads)
    out = Path(args.out) if args.out else Path("runs") / f"{config['run']['name']}-{config.hash()}"
    d = config.derived()
    print(f"drumdem run: {out}  N={d['N']}  Λ={d['Lambda']:.3f}  Fr={d['Fr']:.2e}  dt={d['dt']:.3g} s"
          f"  backend={config['run']['backend']}")
    if d["Fr_flag"]:
        print(f"warning: Fr = {d['Fr']:.3g} > 0.1: {d['regime']}")
    every = args.log_every if args.log_every is not None else (None if sys.stderr.isatty() else DEFAULT_EVERY)
    rec = run(config, out, threads=args.threads, resume=args.resume,
              progress=not args.quiet and sys.stderr.isatty(), status_every=every or None)
    r = rec["results"]
    si = r.get("s_index") or {}
    fit = (r.get("fit") or {}).get("values", {})
    print(f"done in {rec['timings']['total']:.1f} s: S index {si.get('value', float('nan')):.3f}"
          + (f", fit μ_i={fit.get('mu_i', float('nan')):.3f} μ_w={fit.get('mu_w', float('nan')):.3f}" if fit else "")
          + f", largest overlap {rec['diagnostics']['max_overlap_over_d']:.2%} of d -> {out}/run.json")
    note = (r.get("fit") or {}).get("unphysical")
    if note:
        print(f"  fit: {note}")
    elif fit and not config["drum"]["periodic"]:
        from ..fit import beyond_plates
        note = beyond_plates(fit, config.contact("plates")["mu"], d["Fr"])
        if note:
            print(f"  fit: {note}")
    return 0
