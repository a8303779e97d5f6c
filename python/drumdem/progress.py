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
           "run_progress", "progress_numbers", "segment_rate", "so_far", "measured_rates", "nearest_rate",
           "rates_here", "nearest_price", "hours_text"]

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


def measured_rates(results, cpu, cores) -> list[dict]:
    """The in-run rates of the runs under ``results/<study>/<run>/`` that ran alone on a
    machine like this one (the CPU named ``cpu``, all its ``cores`` threads on the run):
    particle-steps per second of the rotating phase, from a complete run's run.json
    (``timings.rotate_particle_steps_per_s``) or a run in flight's latest segment
    (progress_numbers). Each a dict: N, rate, where (the run folder), done, backend. They price a run
    not started yet by the nearest-sized one measured (nearest_rate): the cost of a grain grows
    with the drum once its state outgrows the cache, several-fold between 10 000 and 190 000
    grains, so one reference rate misprices the large drums. A checkpoint whose segments do
    not name their CPU (written before they did) counts when its thread count matches."""
    from .config import RunConfig

    out = []
    root = Path(results)
    if not root.is_dir():
        return out
    for folder in sorted(root.glob("*/*/")):
        try:
            rj = folder / "run.json"
            if rj.is_file():
                rec = json.loads(rj.read_text(encoding="utf-8"))
                m, eng = rec.get("machine") or {}, rec.get("engine") or {}
                rate = (rec.get("timings") or {}).get("rotate_particle_steps_per_s")
                threads = {(sg.get("engine") or {}).get("threads") for sg in rec.get("segments") or []} \
                    or {eng.get("threads")}
                if m.get("cpu") == cpu and m.get("cores") == cores and threads == {cores} \
                        and isinstance(rate, (int, float)) and rate > 0:
                    out.append({"N": int(rec["derived"]["N"]), "rate": float(rate), "where": folder, "done": True,
                                "backend": eng.get("backend", "native")})
                continue
            if not (folder / "checkpoint.npz").is_file() or not (folder / "config.json").is_file():
                continue
            loaded = read_checkpoint(folder)
            if not isinstance(loaded, tuple):
                continue
            seg = (loaded[0].get("segments") or [{}])[-1]
            if seg.get("cpu", cpu) != cpu or (seg.get("engine") or {}).get("threads") != cores:
                continue
            config = RunConfig(json.loads((folder / "config.json").read_text(encoding="utf-8"))["config"])
            _, rate, _ = progress_numbers(folder, config, loaded)
            if rate:
                out.append({"N": config.grain_count(), "rate": float(rate), "where": folder, "done": False,
                            "backend": (seg.get("engine") or {}).get("backend", "native")})
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue   # not a run folder, or one this cannot read: it prices nothing
    return out


def nearest_rate(rates, n, backend="native") -> dict | None:
    """The rate to price an ``n``-grain run of ``backend`` at from measured_rates: the median
    of that backend's runs within 10 % of the grain count nearest to ``n`` (in ratio); None
    without any. A dict: rate, N (the nearest grain count), runs (how many the median is
    over), where (a folder of that size, a run in flight before a complete one)."""
    rates = [r for r in rates if r.get("backend", "native") == backend]
    if not rates or n <= 0:
        return None
    best = min(rates, key=lambda r: (abs(math.log(r["N"] / n)), r["done"]))
    near = [r for r in rates if abs(math.log(r["N"] / best["N"])) <= math.log(1.1)]
    return {"rate": float(np.median([r["rate"] for r in near])), "N": best["N"], "runs": len(near),
            "where": best["where"]}


def rates_here(*trees) -> list[dict]:
    """measured_rates of each results tree (deduplicated) for this machine: its CPU name and
    the cores this process may use."""
    import os

    from .protocol import cpu_name

    cpu, cores = cpu_name(), len(os.sched_getaffinity(0))
    unique = {}
    for t in trees:   # each tree once, named as first given
        unique.setdefault(Path(t).resolve(), Path(t))
    return [r for t in unique.values() for r in measured_rates(t, cpu, cores)]


def hours_text(hours) -> str:
    """A duration for the dry-runs' price lines: ~12 h, ~2.5 h, ~40 min."""
    return f"~{hours:.0f} h" if hours >= 10 else f"~{hours:.1f} h" if hours >= 1 else f"~{hours * 60:.0f} min"


def nearest_price(near, n, steps_left, where) -> str:
    """The line pricing ``steps_left`` particle-steps of an ``n``-grain run at nearest_rate's
    ``near`` (``where``: how to name its folder), with the bound it is when the sizes differ."""
    ratio, hours = n / near["N"], steps_left / near["rate"] / 3600
    # a larger drum's state outgrows the cache further: its grains cost more, never less; a
    # smaller one's may cost more or less (less cache traffic, more of the per-step overhead)
    return (f"at the in-run rate of the nearest-sized run measured on this machine ({where}, {near['N']} grains"
            + (f", median of {near['runs']} runs" if near["runs"] > 1 else "")
            + f": {near['rate']:.2g}/s): " + hours_text(hours)
            + (f" (a drum of {ratio:.2g}× its grains: read it as a lower bound)" if ratio > 1.1 else
               f" (measured on a drum of {1 / ratio:.2g}× its grains)" if ratio < 1 / 1.1 else ""))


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
