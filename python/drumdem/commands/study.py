"""./drumdem study STUDY.toml [--jobs N] [--threads T] [--scheduler ADDRESS] [--out DIR]
[--set key=value]... [--dry-run] [--only-summary] (docs/commands.md, study): a series of
runs expanded from a study file, resumable; a summary table and figures comparing the runs
and the model.

Runs go to DIR/<slug>-<hash> (default DIR: results/<study name>); complete runs are
skipped, interrupted ones resumed, so the same command continues a killed study; a run
another process holds is left to it, so several processes share a study. Exit 0 when every
run is complete, 1 when some failed or still run elsewhere (listed), 2 for bad input."""
import time
from pathlib import Path

from .pricing import add_rate_option, check_rate


def register(sub):
    p = sub.add_parser("study", help="a series of runs from a study file, with summary and figures",
                       description=__doc__)
    p.add_argument("study", help="study file (TOML): run-config tables plus a [study] table")
    p.add_argument("--jobs", type=int, help="runs in parallel (default: study.jobs, else 1; with "
                                            "--scheduler: at most this many tasks in flight)")
    p.add_argument("--threads", type=int, help="threads per run (default: study.threads, else "
                                               "cores / jobs; 0: the engine's choice)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask distributed cluster (e.g. tcp://host:8786); the workers "
                        "must see the run folders and this source tree at the same paths")
    p.add_argument("--out", help="study folder (default: results/<study name>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key in every run (not a swept key), repeatable")
    p.add_argument("--dry-run", action="store_true", help="list the expanded runs and their state; run nothing")
    add_rate_option(p, "the runs")
    p.add_argument("--peek", action="store_true",
                   help="with --dry-run: also draw each run in flight from its checkpoint into "
                        "<study folder>/peek/<run folder>/ (./drumdem peek: side view, series so far)")
    p.add_argument("--only-summary", action="store_true",
                   help="run nothing; rewrite summary and figures from the complete runs (without "
                        "it a summary whose runs and study did not change is left as it is)")
    p.add_argument("--no-figures", action="store_true",
                   help="write summary.csv and summary.json only (the same numbers), no PNG")
    p.set_defaults(func=main)


def main(args):
    from ..config import REFERENCE_RATE, parse_override
    from ..errors import InputError
    from ..progress import hours_text, nearest_price, nearest_rate, progress_numbers, rates_here, read_checkpoint, run_progress
    from ..protocol import code_version
    from ..study import Study, current_summary, lock_holder, point_status, run_study, summarize

    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs", args.jobs, "must be >= 1")
    if args.threads is not None and args.threads < 0:
        raise InputError("--threads", args.threads, "must be >= 0 (0: the engine's choice)")
    check_rate(args, "the runs")
    if args.peek and not args.dry_run:
        raise InputError("--peek", True, "draws the runs in flight for --dry-run only")
    if args.dry_run and args.only_summary:
        raise InputError("--dry-run", True, "cannot be combined with --only-summary")
    overrides = [parse_override(s) for s in args.overrides]
    study = Study.from_file(args.study, overrides)
    root = Path(args.out) if args.out else study.default_root()
    if not args.dry_run:
        if not args.only_summary:
            for p in study.points:
                if p.config["run"]["backend"] == "yade":
                    from ..backends.yade import require_spring_slider

                    require_spring_slider(p.config)
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError("--out", str(root), f"cannot be used as a study folder: {err.strerror or err}") from None

    if args.dry_run:
        print(f"study {study.name}: {len(study.points)} run(s) -> {root}"
              + (f"\n  {study.description.strip().splitlines()[0]}" if study.description.strip() else ""))
        print(f"  {'#':>3}  {'state':8} {'N':>7} {'Λ':>6} {'Fr':>8} {'1e9 p-steps':>11} {'hours':>7}  folder  [label]")
        rate = args.rate or REFERENCE_RATE
        total = left = 0.0
        measured = []   # (when its checkpoint was written, particle-steps/s of its latest segment, point)
        unpriced = []   # (particle-steps left, nearest_rate or None) of the runs with no rate of their own yet
        own_hours = 0.0
        rates = None    # in-run rates of the results tree's runs on this machine, read when needed
        for p in study.points:
            folder = study.folder(p, root)
            st = point_status(folder, p.hash)
            d = p.config.derived()
            c = p.config.cost(rate)
            total += c["hours"]
            print(f"  {p.index:>3}  {st:8} {d['N']:>7} {d['Lambda']:>6.3f} {d['Fr']:>8.2e} "
                  f"{c['particle_steps'] / 1e9:>11.1f} {c['hours']:>7.2f}  {study.folder_label(folder, root)}  [{p.label}]")
            loaded = read_checkpoint(folder)
            prog = run_progress(folder, p.config, loaded)
            if prog:
                print(f"         {prog}")
            if args.peek and st in ("partial", "running") and isinstance(loaded, tuple) \
                    and loaded[0].get("config_hash") in (None, p.hash):
                from .peek import peek_run

                _, look, _ = peek_run(folder, root / "peek" / folder.name, key="--peek", loaded=loaded)
                print(f"         peek: {root / 'peek' / folder.name}/ "
                      f"({', '.join(Path(f).name for f in look['files'].values())})")
            if st in ("done", "conflict"):
                continue
            frac, seg, at = progress_numbers(folder, p.config, loaded)
            steps_left = (1 - frac) * c["particle_steps"]
            left += steps_left
            if seg:
                measured.append((at or 0.0, seg, p.index))
                own_hours += steps_left / seg / 3600
            elif steps_left:
                if rates is None:   # the results tree the study folder is in, and the default one
                    rates = rates_here(study.default_root().parent, root.parent)
                near = nearest_rate(rates, d["N"], p.config["run"]["backend"])
                unpriced.append((steps_left, near))
                if near:
                    print("         " + nearest_price(near, d["N"], steps_left,
                                                      study.folder_label(near["where"], root)))
        print(f"  cost: rotating phase, hours at {rate:.2g} particle-steps/s"
              + (" (two cores of the reference machine)" if args.rate is None else "")
              + f"; total {total:.1f} h")
        if left:
            line = f"  left: {left / 1e9:.1f} 1e9 particle-steps ({left / rate / 3600:.1f} h at {rate:.2g}/s)"
            if unpriced and all(near for _, near in unpriced):
                # each run at its own latest segment's rate, the others at the nearest-sized run's
                hours = own_hours + sum(n / near["rate"] / 3600 for n, near in unpriced)
                line += (f"; at the rates measured on this machine (a run's own latest segment, else the "
                         f"nearest-sized run's), {hours_text(hours)} of one run at a time")
            elif measured:   # the most recently written: the machine the study runs on now
                at, seg, i = max(measured)
                when = time.strftime(" (written %Y-%m-%d %H:%M)", time.localtime(at)) if at else ""
                line += (f"; at the in-run rate of #{i}'s latest segment{when}, {seg:.2g} per run, "
                         f"~{left / seg / 3600:.0f} h of one run at a time")
            print(line)
        return 0

    def log(msg):
        print(msg, flush=True)

    outcomes = None
    if not args.only_summary:
        outcomes = run_study(study, root, jobs=args.jobs, threads=args.threads,
                             scheduler=args.scheduler, log=log)
    # nothing run, nothing changed since the summary was written: keep it as it is (a complete
    # study run again, e.g. a chain of studies resumed, leaves its committed results alone)
    summary = None if args.only_summary else current_summary(study, root, outcomes, figures=not args.no_figures)
    if summary is not None:
        log(f"summary up to date (its runs and study unchanged since {summary.get('written')}); "
            f"--only-summary writes it again")
        made_by, now = (summary.get("code") or {}).get("git"), code_version().get("git")
        if made_by != now:
            log(f"  written by code {made_by}, this is {now}: --only-summary recomputes it with this code")
    else:
        summary = summarize(study, root, outcomes, log=log, figures=not args.no_figures)
    figs = [f"{k}: {v['file']}" if "file" in v else
            f"{k}: {v.get('skipped') or v.get('error') or 'numbers only (--no-figures)'}"
            for k, v in summary["figures"].items()]
    print(f"summary: {root}/summary.csv, {root}/summary.json" + ("".join(f"\n  {f}" for f in figs)))
    bad = summary["failed"] + summary["incomplete"]
    if bad:
        print(f"{len(bad)} of {summary['total']} run(s) not complete:")
        points = {p.index: p for p in study.points}
        for b in bad:
            why = (f": {b['error']}" if b.get("error") else
                   f" in another process ({lock_holder(study.folder(points[b['point']], root))})"
                   if b["status"] == "running" else "")
            print(f"  point {b['point']} {b['folder']}: {b['status']}{why}")
        return 1
    print(f"all {summary['total']} run(s) complete")
    return 0
