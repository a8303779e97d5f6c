"""``drumdem compare``: finished runs against each other (docs/commands.md, compare).

Does a change of setting (stiffness, engine, time step, backend, a code version) move the
free surface by more than another fill of the drum does? The profiles are compared as RMS
differences of ỹ(x̃) over |x̃| ≤ x_max, with the seed-to-seed difference as the yardstick
when a group holds two runs or more; the shape numbers against the seed scatter and
against the runs' own block errors (drumdem.compare)."""
import json
import math

from ..errors import InputError

ROWS = (("S", "S"), ("mean_slope", "mean slope"), ("slope_foot", "foot slope"), ("slope_top", "top slope"),
        ("asymmetry", "asymmetry"), ("a3", "a3"), ("omega_bed_over_omega", "bed / Ω"),
        ("max_overlap_over_d", "max overlap / d"))


def register(subparsers):
    p = subparsers.add_parser(
        "compare", help="finished run folders against each other: profiles, shape numbers, configs",
        description="Compare finished run folders (run.json + profile.csv): the group given first "
                    "(the reference) against the runs after --against. Prints what differs in "
                    "their resolved configs, each run's shape numbers, the RMS difference of the "
                    "profiles against the seed-to-seed one, and each number's difference against "
                    "the seed scatter and the runs' block errors.")
    p.add_argument("runs", nargs="+", help="the reference run folder(s), e.g. two seeds of one setting")
    p.add_argument("--against", nargs="+", metavar="RUN", required=True, help="run folder(s) to compare")
    p.add_argument("--x-max", type=float, default=None,
                   help="compare profiles over |x̃| <= X (default 0.8, as the collapse test)")
    p.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    p.set_defaults(func=run)


def _fmt(v, err=math.nan):
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.4g}" + (f" ± {err:.2g}" if math.isfinite(err) else "")


def _value(v):
    return "(absent)" if v is None else json.dumps(v)


def run(args):
    from ..compare import COLLAPSE_X_MAX, REPRODUCES_RATIO, compare_runs, load_finished_run

    x_max = COLLAPSE_X_MAX if args.x_max is None else args.x_max
    if not (math.isfinite(x_max) and 0 < x_max <= 1):
        raise InputError("--x-max", args.x_max, "must lie in (0, 1]")
    ref = [load_finished_run(f) for f in args.runs]
    other = [load_finished_run(f) for f in args.against]
    res = compare_runs(ref, other, x_max=x_max)
    if args.json:
        print(json.dumps(res, default=str, allow_nan=True))
        return 0
    print(f"compare: {len(ref)} reference run(s) against {len(other)} (profiles over |x̃| <= {x_max:g})")
    diffs = res["config_differences"]
    if diffs:
        print("  config differs:")
        for k, vals in diffs.items():
            print(f"    {k}: " + " | ".join(_value(v) for v in vals))
    else:
        print("  config: the same in every run (but for run.name)")
    names = [f"{r['group']}: {r['folder']}" for r in res["runs"]]
    for i, r in enumerate(res["runs"]):
        print(f"  [{i}] {names[i]}")
    print("  " + f"{'':16s}" + "".join(f"[{i}]".rjust(20) for i in range(len(names)))
          + "  other − ref".rjust(22) + "  /seed sd  /block err")
    for k, title in ROWS:
        cells = "".join(_fmt(r["scalars"].get(k, math.nan), r["errors"].get(k, math.nan)).rjust(20)
                        for r in res["runs"])
        s = res["scalars"][k]
        print(f"  {title:16s}{cells}{_fmt(s['difference']).rjust(22)}"
              f"{_fmt(s['difference_over_sd']).rjust(10)}{_fmt(s['difference_over_block_error']).rjust(12)}")
    cross, within = res["cross_rms"], res["within_rms"]
    if math.isfinite(within) and within > 0:
        verdict = ("moves the surface no more than another fill does" if res["reproduces"]
                   else "moves the surface more than another fill does")
        print(f"  profiles: RMS of ỹ differences {cross:.3g} R between the groups, {within:.3g} R between "
              f"seeds: ratio {res['ratio']:.2f} (≤ {REPRODUCES_RATIO:g}: the same) — the change {verdict}")
    else:
        print(f"  profiles: RMS of ỹ differences {cross:.3g} R between the groups; no seed-to-seed "
              "yardstick (one run per group: give two seeds of a group for a verdict)")
    return 0
