"""How far a run folder is: its checkpoint's phase, rotations done, wall time, the rate of
its latest segment, and how its surface looks so far (the per-sample series a checkpoint
carries). Read by ``./drumdem run --dry-run`` and ``./drumdem study --dry-run``; the
checkpoint is read as data only (no pickles)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .checkpoint_file import engine_arrays
from .measurements import SERIES_KEYS
from .metrics import block_mean, steady_state

__all__ = ["read_checkpoint", "checkpointed_run", "engine_state", "samples_done", "rotations_done",
           "run_progress", "progress_numbers", "segment_rate", "so_far"]

ROTATING = ("spin", "window")


def samples_done(meta) -> int:
    """Samples (chunks) of the rotating phase a checkpoint's metadata has done (0 before it)."""
    return meta.get("chunk", 0) if meta.get("phase") in ROTATING else 0


def rotations_done(meta, config) -> float:
    """Rotations of the rotating phase done at a checkpoint."""
    return samples_done(meta) / config["protocol"]["samples_per_rotation"]


def read_checkpoint(folder):
    """(meta, per-sample series or None) of a point's checkpoint.npz, read once for all the
    --dry-run lines; None without one, the error's text when it cannot be read (data only:
    no pickles)."""
    ckpt = folder / "checkpoint.npz"
    if not ckpt.is_file():
        return None
    try:
        with np.load(ckpt, allow_pickle=False) as z:
            return json.loads(bytes(z["meta"]).decode()), (z["series"] if "series" in z.files else None)
    except (OSError, ValueError, KeyError) as err:
        return str(err)


def checkpointed_run(folder, key, loaded=None):
    """(config, meta, series) of a run folder with a checkpoint of its own config.json (the
    folder of a run in flight or interrupted); InputError under ``key`` (the option naming
    the folder) for anything else: no folder, no or another config, no or an unreadable
    checkpoint. ``loaded``: what read_checkpoint gave, when the caller read it already."""
    from .config import RunConfig
    from .errors import InputError

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(key, str(folder), "not a folder")
    cj = folder / "config.json"
    if not cj.is_file():
        raise InputError(key, str(folder), "no config.json: not a run folder")
    try:
        config = RunConfig(json.loads(cj.read_text(encoding="utf-8"))["config"])
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(key, str(cj), f"not a run's config.json ({err})") from None
    loaded = read_checkpoint(folder) if loaded is None else loaded
    if loaded is None:
        raise InputError(key, str(folder), "no checkpoint.npz" + (" (a finished run: run.json holds its results)"
                                                                  if (folder / "run.json").is_file() else " yet"))
    if isinstance(loaded, str):
        raise InputError(key, str(folder / "checkpoint.npz"), f"unreadable checkpoint ({loaded})")
    meta, series = loaded
    if meta.get("config_hash") not in (None, config.hash()):
        raise InputError(key, str(folder), f"its checkpoint (hash {meta['config_hash']}) is not of its "
                                           f"config.json (hash {config.hash()})")
    return config, meta, series


def engine_state(folder, key) -> dict:
    """The engine's arrays of a run folder's checkpoint (``engine_<name>`` → name), read as
    data; InputError under ``key`` when it holds none or cannot be read."""
    from .errors import InputError

    path = Path(folder) / "checkpoint.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            state = engine_arrays(z)
    except (OSError, ValueError, KeyError) as err:
        raise InputError(key, str(path), f"unreadable checkpoint ({err})") from None
    if not state:
        raise InputError(key, str(path), "its checkpoint holds no engine state")
    return state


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
    done = samples_done(meta)
    rot = rotations_done(meta, config)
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
    done = rotations_done(meta, config)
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
