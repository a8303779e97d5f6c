"""./drumdem run CONFIG.toml [--set key=value]... [--out DIR] [--backend native|yade]
[--threads N] [--resume] (SPEC §11): one run of the protocol (SPEC §6)."""
from pathlib import Path


def register(sub):
    p = sub.add_parser("run", help="one drum run: fill, settle, rotate, measure, write outputs",
                       description=__doc__)
    p.add_argument("config", help="run config (TOML); see README for the schema")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set drum.omega=0.2 (repeatable)")
    p.add_argument("--out", help="run folder (default: runs/<name>-<config hash>)")
    p.add_argument("--backend", choices=("native", "yade"), help="engine (default: run.backend)")
    p.add_argument("--threads", type=int, help="threads (default: engine.threads, 0 = all cores)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args):
    from ..config import RunConfig, parse_override
    from ..errors import InputError
    from ..protocol import run

    overrides = [parse_override(s) for s in args.overrides]
    if args.backend:
        overrides.append(("run.backend", args.backend))
    if args.threads is not None and args.threads < 0:
        raise InputError("--threads", args.threads, "must be >= 0")
    config = RunConfig.from_file(args.config, overrides)
    out = Path(args.out) if args.out else Path("runs") / f"{config['run']['name']}-{config.hash()}"
    d = config.derived()
    print(f"drumdem run: {out}  N={d['N']}  Λ={d['Lambda']:.3f}  Fr={d['Fr']:.2e}  dt={d['dt']:.3g} s"
          f"  backend={config['run']['backend']}")
    if d["Fr_flag"]:
        print(f"warning: Fr = {d['Fr']:.3g} > 0.1: {d['regime']}")
    rec = run(config, out, threads=args.threads, resume=args.resume, progress=not args.quiet)
    r = rec["results"]
    si = r.get("s_index") or {}
    fit = (r.get("fit") or {}).get("values", {})
    print(f"done in {rec['timings']['total']:.1f} s: S index {si.get('value', float('nan')):.3f}"
          + (f", fit μ_i={fit.get('mu_i', float('nan')):.3f} μ_w={fit.get('mu_w', float('nan')):.3f}" if fit else "")
          + f", largest overlap {rec['diagnostics']['max_overlap_over_d']:.2%} of d -> {out}/run.json")
    return 0
