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


def load_state(folder: Path):
    """(config, meta, series, arrays) of a run folder's checkpoint, or InputError naming
    what is missing. ``arrays``: positions, velocities, radii, kinds, ids of the grains."""
    from ..progress import checkpointed_run

    config, meta, series = checkpointed_run(folder, "folder")
    try:
        with np.load(folder / "checkpoint.npz", allow_pickle=False) as z:
            col = {k: np.asarray(z[f"engine_{k}"], float) for k in ("x", "y", "z", "vx", "vy", "vz", "r")}
            kinds = np.asarray(z["engine_kind"]).astype(np.int32) if "engine_kind" in z.files else None
            ids = np.asarray(z["engine_id"]).astype(np.int64) if "engine_id" in z.files else None
    except (OSError, ValueError, KeyError) as err:
        raise InputError("folder", str(folder / "checkpoint.npz"), f"no grain state in it ({err})") from None
    arrays = {"positions": np.column_stack([col["x"], col["y"], col["z"]]),
              "velocities": np.column_stack([col["vx"], col["vy"], col["vz"]]),
              "radii": col["r"], "kinds": kinds, "ids": ids}
    return config, meta, series, arrays


def peek_run(folder: Path, out: Path, key="--out") -> tuple:
    """Draw a run folder's checkpoint into ``out`` (side_view.png, snapshot.vtu, and with a
    series timeseries.csv, steady_state.png). Returns (config, result): the phase, rotations,
    the checkpointed frame's shape numbers and bed rate, the steady-state rotation, the files."""
    from ..measure import FreeSurfaceProfile, bed_rotation_rate
    from ..measurements import SERIES_KEYS
    from ..metrics import shape_metrics, steady_state
    from ..output import side_view_png, steady_state_png, write_series_csv, write_vtu

    config, meta, series, g = load_state(folder)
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
    done = meta.get("chunk", 0) / pr["samples_per_rotation"] if meta.get("phase") in ("spin", "window") else 0.0
    part = ("settling" if meta.get("phase") not in ("spin", "window") else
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
    return config, result


def run(args):
    from ..progress import run_progress

    folder = Path(args.folder)
    out = Path(args.out) if args.out else Path("peek") / folder.resolve().name
    config, result = peek_run(folder, out)
    if args.json:
        print(json.dumps(result, allow_nan=True))
        return 0
    shape = result["shape"]
    print(f"peek {folder}: checkpoint at {result['rotations']:.2f} rotation ({result['part']})")
    prog = run_progress(folder, config)
    if prog:
        print("  " + prog.replace("\n         ", "\n  "))
    print(f"  the checkpointed state (one frame, not a mean): mean slope {shape['mean_slope']:.3f}, "
          f"S {shape['S']:.3f}, foot {shape['slope_foot']:.3f}, top {shape['slope_top']:.3f}, "
          f"bed {result['omega_bed_over_omega']:.3f} Ω")
    print("  wrote " + ", ".join(result["files"].values()))
    return 0
