"""``drumdem validate``: the engine's physics checks, measured against expected (docs/commands.md,
validate)."""
import json
import sys

from ..errors import InputError
from ..fileio import nonfinite_to_none


def register(subparsers):
    p = subparsers.add_parser(
        "validate", help="run the physics checks (restitution, contact time, sliding, energy)",
        description="Run the physics checks of the native engine (docs/commands.md, validate): head-on "
                    "restitution of every pair kind with and without clipping, the contact "
                    "time, a grain sliding on a moving end plate and cylinder, and the energy "
                    "drift of a frictionless undamped packing. Exit status 0 when all pass, "
                    "1 when any fails.")
    p.add_argument("--json", action="store_true",
                   help='print one JSON object {"checks": [...]} on stdout')
    p.add_argument("--threads", type=int, default=1, help="OpenMP threads per simulation (default 1)")
    p.set_defaults(func=run)


def _fmt(v):
    if isinstance(v, float) and (v == 0.0 or 1e-3 <= abs(v) < 1e4):
        return f"{v:.6f}"
    return f"{v:.4e}" if isinstance(v, float) else str(v)


_clean = nonfinite_to_none


def run(args):
    if args.threads < 1:
        raise InputError("--threads", args.threads, "must be >= 1")
    from .. import validate

    progress = None
    if not args.json:
        def progress(name):
            print(f"  running {name} ...", file=sys.stderr, flush=True)
    records = validate.run_all(threads=args.threads, progress=progress)
    ok = all(r["pass"] for r in records)
    if args.json:
        print(json.dumps({"checks": _clean(records)}))
        return 0 if ok else 1
    rows = [("check", "measured", "expected", "rel. error", "tolerance", "unit", "pass")]
    for r in records:
        err = r.get("relative_error")
        rows.append((r["name"], _fmt(r["measured"]), _fmt(r["expected"]),
                     "-" if err is None else f"{err:.2e}", f"{r['tolerance']:.0e}",
                     r.get("unit", "") or "-", "PASS" if r["pass"] else "FAIL"))
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    for i, row in enumerate(rows):
        print("  ".join(c.ljust(w) if k == 0 else c.rjust(w)
                        for k, (c, w) in enumerate(zip(row, widths))))
        if i == 0:
            print("  ".join("-" * w for w in widths))
    energy = next((r for r in records if r["name"] == "energy_drift"), None)
    if energy is not None and "error" not in energy:
        print(f"energy_drift: |<E>_last 1% - <E>_first 1%| / E0 over {energy['steps']} steps, "
              f"N = {energy['n']}, dt = {energy['dt']:.4g} s; peak-to-peak "
              f"{energy['peak_to_peak']:.2e}; the same change over the kinetic energy "
              f"{energy['drift_over_kinetic']:.2e} (kinetic fraction of E0 "
              f"{energy['kinetic_fraction']:.3g}, contacts kept {energy['contacts_kept']:.1%})")
    for r in records:
        if "error" in r:
            print(f"{r['name']}: {r['error']}")
    failed = [r["name"] for r in records if not r["pass"]]
    print(f"{len(records) - len(failed)}/{len(records)} checks passed"
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 0 if ok else 1
