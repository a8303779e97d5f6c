"""``drumdem peek``: look into a run in flight from its last checkpoint (docs/commands.md, peek).

A run of a paper-size drum takes days; its checkpoint holds the grains' state and the
per-sample series so far. ``peek`` draws them without touching the run: the side view of the
checkpointed state with its free surface (as side_view.png at the end of a run), the series so
far (as steady_state.png), the series as CSV and a snapshot for ParaView, into a folder of
its own. The checkpoint is read as data only (no pickles); the run folder is not written."""
import json
from pathlib import Path

import numpy as np

from ..errors import InputError


def register(subparsers):
    p = subparsers.add_parser(
        "peek", help="look into a run in flight: side view, series and snapshot from its last checkpoint",
        description="Draw a run's last checkpoint without touching the run: side_view.png (the "
                    "state with its free surface), steady_state.png (the series so far), "
                    "timeseries.csv and snapshot.vtu, written to --out; prints how far the run is "
                    "and the checkpointed surface's shape numbers.")
    p.add_argument("folder", help="a run folder with a checkpoint.npz (and its config.json)")
    p.add_argument("--out", help="where to write the pictures (default: peek/<run folder's name>)")
    p.add_argument("--json", action="store_true", help="print the numbers as one JSON object")
    p.set_defaults(func=run)


def load_state(folder: Path, loaded=None):
    """(config, meta, series, arrays) of a run folder's checkpoint, or InputError naming
    what is missing. ``arrays``: positions, velocities, radii, kinds, ids of the grains (the
    velocities of a compact checkpoint are half a kick ahead: ~1e-6 of a flowing grain's).
    ``loaded``: what read_checkpoint gave, when the caller read it already."""
    from ..progress import checkpointed_run, engine_state

    config, meta, series = checkpointed_run(folder, "folder", loaded)
    st = engine_state(folder, "folder")
    try:
        arrays = {"positions": np.column_stack([st["x"], st["y"], st["z"]]).astype(float),
                  "velocities": np.column_stack([st["vx"], st["vy"], st["vz"]]).astype(float),
                  "radii": np.asarray(st["r"], float),
                  "kinds": st["kind"].astype(np.int32) if "kind" in st else None,
                  "ids": st["id"].astype(np.int64) if "id" in st else None}
    except KeyError as err:
        raise InputError("folder", str(folder / "checkpoint.npz"), f"no grain state in it ({err})") from None
    return config, meta, series, arrays


def peek_run(folder: Path, out: Path, key="--out", loaded=None) -> tuple:
    """Draw a run folder's checkpoint into ``out`` (side_view.png, snapshot.vtu, and with a
    series timeseries.csv, steady_state.png). Returns (config, result, (meta, series)):
    result holds the phase, rotations, the checkpointed frame's shape numbers and bed rate,
    the steady-state rotation, the files. ``loaded``: as read_checkpoint gives it, if read."""
    from ..measure import FreeSurfaceProfile, bed_rotation_rate
    from ..measurements import SERIES_KEYS
    from ..metrics import shape_metrics, steady_state
    from ..output import side_view_png, steady_state_png, write_series_csv, write_vtu

    from ..progress import ROTATING, rotations_done

    config, meta, series, g = load_state(folder, loaded)
    if out.resolve() == folder.resolve():
        raise InputError(key, str(out), "is the run folder itself: peek never writes into a run")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(key, str(out), f"cannot be used as a folder: {err.strerror or err}") from None
    R, L, d = config.R, config.L, config.d
    ms = config["measure"]
    prof = FreeSurfaceProfile(R, L, bin_width=ms["bin_width_d"] * d, slice_width=ms["slice_width_d"] * d,
                              periodic=config["drum"]["periodic"]).compute(g["positions"], g["radii"])
    shape = shape_metrics(prof.x / R, prof.y / R)
    omega = meta.get("omega") or config["drum"]["omega"]
    bed = bed_rotation_rate(g["positions"], g["velocities"], g["radii"], R)
    pr = config["protocol"]
    done = rotations_done(meta, config)
    part = ("settling" if meta.get("phase") not in ROTATING else
            "transient" if done <= pr["transient_rotations"] else "measured window")
    title = f"{config['run']['name']}\ncheckpoint at {done:.2f} rotation ({part})"
    files = {}
    side_view_png(out / "side_view.png", g["positions"], g["radii"], g["velocities"], R, profile=prof, title=title)
    files["side_view"] = str(out / "side_view.png")
    write_vtu(out / "snapshot.vtu", g["positions"], g["radii"], g["velocities"], g["kinds"], g["ids"])
    files["snapshot"] = str(out / "snapshot.vtu")
    steady = None
    if series is not None and len(series):
        period = config.rotation_period()
        rot = series[:, 0] / period
        write_series_csv(out / "timeseries.csv", series, SERIES_KEYS, period)
        files["timeseries"] = str(out / "timeseries.csv")
        slope = series[:, SERIES_KEYS.index("mean_slope")]
        if len(series) >= 8:
            steady = steady_state(rot, slope, pr["transient_rotations"], block=0.25)
        steady_state_png(out / "steady_state.png", rot, slope, series[:, SERIES_KEYS.index("omega_bed")] / omega,
                         pr["transient_rotations"], steady=steady, title=title)
        files["steady_state"] = str(out / "steady_state.png")
    result = {"folder": str(folder), "phase": meta.get("phase"), "rotations": done, "part": part,
              "shape": shape, "omega_bed_over_omega": bed / omega if omega else None,
              "steady_from_rotations": (steady or {}).get("steady_from_rotations"), "files": files}
    return config, result, (meta, series)


def run(args):
    from ..progress import run_progress

    folder = Path(args.folder)
    out = Path(args.out) if args.out else Path("peek") / folder.resolve().name
    config, result, loaded = peek_run(folder, out)
    if args.json:
        print(json.dumps(result, allow_nan=True))
        return 0
    shape = result["shape"]
    print(f"peek {folder}: checkpoint at {result['rotations']:.2f} rotation ({result['part']})")
    prog = run_progress(folder, config, loaded)
    if prog:
        print("  " + prog.replace("\n         ", "\n  "))
    print(f"  the checkpointed state (one frame, not a mean): mean slope {shape['mean_slope']:.3f}, "
          f"S {shape['S']:.3f}, foot {shape['slope_foot']:.3f}, top {shape['slope_top']:.3f}, "
          f"bed {result['omega_bed_over_omega']:.3f} Ω")
    print("  wrote " + ", ".join(result["files"].values()))
    return 0
