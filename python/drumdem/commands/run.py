"""./drumdem run CONFIG.toml [--set key=value]... [--out DIR] [--backend native|yade|lammps]
[--threads N] [--resume] [--log-every SECONDS] [--dry-run [--rate PSTEPS]]: one run of the
protocol (docs/physics.md, protocol), written to a run folder (docs/run_folder.md); every
option: docs/commands.md. --dry-run checks the config and prints what the run would be and
cost, and where its folder stands, and runs nothing.

Progress: bars on a terminal; where stderr is not a terminal (a log file, a pipe, a batch
job), thermo-style status lines instead, one per line, every 30 s of wall time (the
columns: docs/commands.md, run)."""
import sys
from pathlib import Path

from ..status import DEFAULT_EVERY
from .pricing import add_rate_option, check_rate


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
    p.add_argument("--dry-run", action="store_true",
                   help="check the config, print the run's derived numbers (N, dt, t_c, the tangential "
                        "bound, Λ, Fr), its cost and its folder's state (how far a checkpoint is); run nothing")
    add_rate_option(p, "the run")
    p.set_defaults(func=main)


def dry_run_text(config, out, rate) -> str:
    """What ``--dry-run`` prints: the resolved run's derived numbers and cost, and the state
    of its folder (drumdem.progress)."""
    from ..progress import nearest_price, nearest_rate, progress_numbers, rates_here, read_checkpoint, run_progress
    from ..study import point_status

    d, c, pr = config.derived(), config.cost(rate), config["protocol"]
    lines = [f"  config hash {config.hash()}, backend {config['run']['backend']}, seed {config['run']['seed']}",
             f"  drum R = {config['drum']['R_over_d']:g} d, L = {config['drum']['L_over_d']:g} d"
             + (" (axially periodic)" if config["drum"]["periodic"] else "")
             + f", Ω = {config['drum']['omega']:g} rad/s: N = {d['N']}, Λ = {d['Lambda']:.4g}, Fr = {d['Fr']:.3g} "
             f"({d['regime']})",
             f"  stiffness s = {config['time']['stiffness']:g}: t_c,min = {d['t_c_min']:.3g} s, dt = {d['dt']:.3g} s "
             f"(t_c,min/{1 / d['dt_over_t_c_min']:.3g}); tangential bound {d['tangential_bound']}"
             + (f" (γ_t capped on {', '.join(k for k, v in d['tangential'].items() if v['capped'])})"
                if any(v["capped"] for v in d["tangential"].values()) else ""),
             "  e_n per pair: " + ", ".join(f"{k} {v['e_n']:.3f}" for k, v in d["contacts"].items())]
    if c["steps_per_rotation"]:
        rot = pr["transient_rotations"] + pr["window_rotations"]
        lines.append(f"  rotating phase: {pr['transient_rotations']:g} rotation(s) discarded + "
                     f"{pr['window_rotations']:g} measured, {c['steps_per_rotation']} steps per rotation, "
                     f"{c['particle_steps'] / 1e9:.3g} 1e9 particle-steps: {c['hours']:.2f} h at {rate:.2g}/s "
                     "(filling and settling add a few per cent)")
    else:
        rot = 0
        lines.append("  the drum does not turn (Ω = 0): fill and settle only")
    state = point_status(out, config.hash())
    loaded = read_checkpoint(out)
    words = {"done": "complete (run.json of this config): nothing left to run",
             "conflict": "holds a run.json of another config: use another --out",
             "running": "held by another process (its lock)",
             "partial": "interrupted: `--resume` continues it from its checkpoint",
             "todo": "new" if not out.exists() else "no run in it yet"}
    other = (isinstance(loaded, tuple) and isinstance(loaded[0].get("config_hash"), str)
             and loaded[0]["config_hash"] != config.hash())
    if other and state in ("partial", "running"):
        words[state] = (f"holds the checkpoint of another config (hash {loaded[0]['config_hash']})"
                        + (", run by another process" if state == "running" else "") + ": use another --out")
    lines.append(f"  folder {out}: {words[state]}")
    prog = run_progress(out, config, loaded) if state in ("partial", "running") and not other else None
    frac, seg = 0.0, None
    if prog:
        lines.append("    " + prog.replace("\n         ", "\n    "))
        if rot:
            frac, seg, _ = progress_numbers(out, config, loaded)
            left = (1 - frac) * c["particle_steps"]
            lines.append(f"    left: {left / 1e9:.3g} 1e9 particle-steps ({left / rate / 3600:.2f} h at {rate:.2g}/s"
                         + (f"; {left / seg / 3600:.1f} h at its latest segment's {seg:.2g}/s" if seg else "") + ")")
    if rot and not seg and state not in ("done", "conflict") and not other:
        # no rate of its own yet: the nearest-sized run measured on this machine (results/, and
        # the tree the run folder is in)
        near = nearest_rate(rates_here(Path("results"), out.parent.parent), d["N"], config["run"]["backend"])
        if near:
            lines.append("    " + nearest_price(near, d["N"], (1 - frac) * c["particle_steps"], str(near["where"])))
    return "\n".join(lines)


def main(args):
    from ..config import RunConfig, load_toml, parse_override
    from ..errors import InputError
    from ..protocol import run

    overrides = [parse_override(s) for s in args.overrides]
    if args.backend:
        overrides.append(("run.backend", args.backend))
    if args.threads is not None and args.threads < 0:
        raise InputError("--threads", args.threads, "must be >= 0")
    check_rate(args, "the run")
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
    if args.dry_run:
        from ..config import REFERENCE_RATE
        print(dry_run_text(config, out, args.rate or REFERENCE_RATE))
        return 0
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
