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
    p.add_argument("--rate", type=float, metavar="PSTEPS",
                   help="with --dry-run: price the runs at this many particle-steps per second "
                        "(default: 2.5e7, two cores of the reference machine; `./drumdem bench` "
                        "measures yours)")
    p.add_argument("--only-summary", action="store_true",
                   help="run nothing; rewrite summary and figures from the complete runs")
    p.add_argument("--no-figures", action="store_true",
                   help="write summary.csv and summary.json only (the same numbers), no PNG")
    p.set_defaults(func=main)


def main(args):
    from ..config import REFERENCE_RATE, parse_override
    from ..errors import InputError
    from ..study import Study, lock_holder, point_status, run_study, summarize

    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs", args.jobs, "must be >= 1")
    if args.threads is not None and args.threads < 0:
        raise InputError("--threads", args.threads, "must be >= 0 (0: the engine's choice)")
    if args.rate is not None and not (args.rate > 0 and args.rate < float("inf")):
        raise InputError("--rate", args.rate, "must be a positive number of particle-steps per second")
    if args.rate is not None and not args.dry_run:
        raise InputError("--rate", args.rate, "prices runs for --dry-run only")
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
            if st in ("done", "conflict"):
                continue
            frac, seg, at = progress_numbers(folder, p.config, loaded)
            left += (1 - frac) * c["particle_steps"]
            if seg:
                measured.append((at or 0.0, seg, p.index))
        print(f"  cost: rotating phase, hours at {rate:.2g} particle-steps/s"
              + (" (two cores of the reference machine)" if args.rate is None else "")
              + f"; total {total:.1f} h")
        if left:
            line = f"  left: {left / 1e9:.1f} 1e9 particle-steps ({left / rate / 3600:.1f} h at {rate:.2g}/s)"
            if measured:   # the most recently written: the machine the study runs on now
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


def read_checkpoint(folder):
    """(meta, per-sample series or None) of a point's checkpoint.npz, read once for all the
    --dry-run lines; None without one, the error's text when it cannot be read (data only:
    no pickles)."""
    import json

    import numpy as np

    ckpt = folder / "checkpoint.npz"
    if not ckpt.is_file():
        return None
    try:
        with np.load(ckpt, allow_pickle=False) as z:
            return json.loads(bytes(z["meta"]).decode()), (z["series"] if "series" in z.files else None)
    except (OSError, ValueError, KeyError) as err:
        return str(err)


def run_progress(folder, config, loaded=None) -> str | None:
    """Lines on an interrupted or running point: how far its checkpoint is (rotations of the
    rotating phase), the wall time it took, the remaining hours at its own rate, and how the
    surface looks over the last quarter rotation sampled (so_far). ``loaded``: what
    read_checkpoint gave, when the caller read it already."""
    loaded = read_checkpoint(folder) if loaded is None else loaded
    if loaded is None:
        return None
    if isinstance(loaded, str):
        return f"checkpoint unreadable ({loaded})"
    meta, series = loaded
    pr = config["protocol"]
    total = round(pr["transient_rotations"] * pr["samples_per_rotation"]) + \
        max(1, round(pr["window_rotations"] * pr["samples_per_rotation"]))
    done = meta.get("chunk", 0) if meta.get("phase") in ("spin", "window") else 0
    rot = done / pr["samples_per_rotation"]
    wall = sum(v for v in (meta.get("timings") or {}).values() if isinstance(v, (int, float)))
    spin = (meta.get("timings") or {}).get("rotate", 0.0)
    left = (total - done) * spin / done / 3600 if done else None
    now = segment_rate(meta, config)
    line = (f"checkpoint: phase {meta.get('phase')}, {rot:.2f} of {total / pr['samples_per_rotation']:.2f} "
            f"rotations, {wall / 3600:.2f} h of wall time so far"
            + (f", ~{left:.1f} h left at its own rate" if left is not None else "")
            + (f" (~{(total / pr['samples_per_rotation'] - now[1]) / now[0]:.1f} h at its latest segment's "
               f"{now[0]:.3f} rotation/h)" if now else ""))
    look = so_far(series, config, meta.get("omega")) if done else None
    return line + (f"\n         {look}" if look else "")


def progress_numbers(folder, config, loaded=None) -> tuple[float, float | None, float | None]:
    """(fraction of the rotating phase done, particle-steps per second of the latest
    segment — or of the whole rotating phase while the run has had one sitting — or None,
    the checkpoint's write time `saved_at` or None) of a point's checkpoint; (0, None, None)
    without one. For the "left" line of --dry-run: the work still to do, priced at what the
    machine did most recently."""
    loaded = read_checkpoint(folder) if loaded is None else loaded
    if loaded is None or isinstance(loaded, str):
        return 0.0, None, None
    meta = loaded[0]
    pr = config["protocol"]
    rotations = pr["transient_rotations"] + pr["window_rotations"]
    done = meta.get("chunk", 0) / pr["samples_per_rotation"] if meta.get("phase") in ("spin", "window") else 0.0
    now = segment_rate(meta, config)
    steps_per_rot = config.cost()["steps_per_rotation"]
    per_s = None
    if now and steps_per_rot:
        per_s = now[0] / 3600 * steps_per_rot * config.grain_count()
    elif done and steps_per_rot and len(meta.get("segments") or []) <= 2:
        # one sitting so far (fill, or fill then a resume before the drum turned): its own
        # average over the rotating phase is this machine's rate
        spin = (meta.get("timings") or {}).get("rotate", 0.0)
        if spin >= 600:
            per_s = done * steps_per_rot * config.grain_count() / spin
    return (min(done / rotations, 1.0) if rotations else 0.0), per_s, meta.get("saved_at")


def segment_rate(meta, config) -> tuple[float, float] | None:
    """(rotations per wall hour, rotations done) of the latest segment of a run in its
    rotating phase, from the segment's start and the checkpoint's write (saved_at,
    saved_time); None before 10 minutes of it, or for a checkpoint without those fields. The
    machine's speed can change between segments: this is the rate to plan with."""
    import math

    segs = meta.get("segments") or []
    seg = segs[-1] if segs else {}
    omega, t0 = meta.get("omega"), meta.get("spin_start")
    at, t = meta.get("saved_at"), meta.get("saved_time")
    if not (seg.get("phase") in ("spin", "window") and omega and t0 is not None and at and t is not None
            and seg.get("started") and seg.get("simulated_time") is not None):
        return None
    per_rot = 2 * math.pi / abs(omega)
    rot, rot0, wall = (t - t0) / per_rot, (seg["simulated_time"] - t0) / per_rot, at - seg["started"]
    if wall < 600 or rot <= rot0:
        return None
    return (rot - rot0) / wall * 3600, rot


def so_far(series, config, omega) -> str | None:
    """The surface over the last quarter rotation of a run's per-sample series (the columns of
    timeseries.csv, SERIES_KEYS), as block means ± their standard error over 4 blocks: a
    look at a long run while it goes, said to be from the transient when it is. None with
    fewer than 8 samples."""
    import math

    import numpy as np

    from ..measurements import SERIES_KEYS
    from ..metrics import block_mean, steady_state

    pr = config["protocol"]
    per_rot = pr["samples_per_rotation"]
    if series is None or series.ndim != 2 or series.shape[1] != len(SERIES_KEYS) or len(series) < 8:
        return None
    last = series[-max(8, round(per_rot / 4)):]
    col = {k: last[:, i] for i, k in enumerate(SERIES_KEYS)}
    m = {k: block_mean(col[k], 4)[:2] for k in ("mean_slope", "S", "slope_foot", "slope_top")}
    bed = block_mean(col["omega_bed"], 4)[0] / omega if omega else math.nan
    r0, r1 = len(series) - len(last), len(series)
    part = "transient" if r1 <= round(pr["transient_rotations"] * per_rot) else "partly measured window"
    # the steady-state test of the finished run (metrics.steady_state, quarter-rotation
    # blocks), judged against the latest block while the window has not begun
    rot = (np.arange(len(series)) + 1) / per_rot
    steady = steady_state(rot, series[:, SERIES_KEYS.index("mean_slope")], pr["transient_rotations"], block=0.25)
    when = steady.get("steady_from_rotations")
    return (f"so far ({r0 / per_rot:.2f}-{r1 / per_rot:.2f} rotation, {part}; ± over 4 blocks): "
            f"mean slope {m['mean_slope'][0]:.3f} ± {m['mean_slope'][1]:.3f}, S {m['S'][0]:.3f} ± {m['S'][1]:.3f}, "
            f"foot {m['slope_foot'][0]:.3f} ± {m['slope_foot'][1]:.3f}, top {m['slope_top'][0]:.3f} ± "
            f"{m['slope_top'][1]:.3f}, bed {bed:.3f} Ω"
            + (f"; mean slope steady from {when:.2f} rotation" if when is not None and r1 >= 2 * per_rot / 4 else ""))
