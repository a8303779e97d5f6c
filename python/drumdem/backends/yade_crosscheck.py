"""Cross-check of the two backends on one small drum: the same RunConfig, the
spring–slider law, the same protocol (docs/physics.md, protocol) and the same measurement code
(:class:`drumdem.measure.FreeSurfaceProfile`), native engine vs stock YADE.

The sampled window is cut into ``blocks`` consecutive blocks; each block gives a slice
profile ``y_b(x)`` (the mean over its samples). Per bin and per engine the block means give
the mean ``ȳ`` and its standard error ``s = std_b(y_b)/sqrt(B)`` (ddof = 1): blocks much
longer than the surface's correlation time are nearly independent, whereas the samples
inside a block are not. The test statistic per bin is Welch's

    t(x) = (ȳ_native − ȳ_yade) / sqrt(s_native² + s_yade²)

over the bins with |x/R| ≤ 0.8 that hold grains in every block of both runs. If the two
engines sample the same statistical state, t is t-distributed with about 2(B − 1) degrees
of freedom: mean t² = ν/(ν − 2) (1.17 for B = 8) and |t| < 3 in ≈ 99 % of the bins.

    /usr/bin/python3 -m drumdem.backends.yade_crosscheck [quick|slow] [--json]
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from ..config import RunConfig

__all__ = ["QUICK", "SLOW", "crosscheck_config", "profile_blocks", "compare_blocks", "crosscheck"]

# The default-suite case: 457 grains, a fast drum (Fr = 0.017) so a rotation is cheap.
QUICK = {"run": {"name": "crosscheck-quick", "seed": 1},
         "drum": {"R_over_d": 8, "L_over_d": 3, "omega": 1.6},
         "time": {"stiffness": 0.01, "dt_divisor": 25},
         "contact": {"tangential": "spring_slider"},
         "protocol": {"transient_rotations": 0.3, "window_rotations": 1.0, "samples_per_rotation": 80}}
# The slow case (pytest -m slow): the reference R = 10 d, L = 4 d drum, 952 grains.
SLOW = {"run": {"name": "crosscheck-slow", "seed": 1},
        "drum": {"R_over_d": 10, "L_over_d": 4, "omega": 0.8},
        "time": {"stiffness": 0.01},
        "contact": {"tangential": "spring_slider"},
        "protocol": {"transient_rotations": 1.0, "window_rotations": 2.0, "samples_per_rotation": 80}}


def crosscheck_config(case="quick", backend="native") -> RunConfig:
    raw = json.loads(json.dumps(QUICK if case == "quick" else SLOW))
    raw["run"]["backend"] = backend
    return RunConfig(raw)


def profile_blocks(config: RunConfig, blocks: int, threads: int = 1, log=None) -> dict:
    """Run the protocol of docs/physics.md, protocol (as drumdem.protocol does: fill, settle to KE/grain <
    settle_ke m g d checked every settle_check, rotate, discard the transient, sample every
    period/samples_per_rotation) and return the window's slice profile per block:
    ``{"x_over_R", "y_over_R" (blocks, bins), "diagnostics", "info", "seconds", ...}``."""
    from .. import stages
    from ..measure import FreeSurfaceProfile
    from ..protocol import make_engine

    log = log or (lambda m: None)
    cfg, pr, ms = config, config["protocol"], config["measure"]
    t0 = time.monotonic()
    sch = stages.Schedule.of(cfg)
    per_block = sch.n_window // blocks
    if per_block < 2:
        raise ValueError(f"{sch.n_window} samples cannot make {blocks} blocks of >= 2")
    with make_engine(cfg, threads) as eng:
        stages.fill(eng, cfg)
        _, settle = stages.settle(eng, stages.settle_limit(cfg), pr["settle_check"], pr["settle_max_time"])
        settled_diag = eng.diagnostics()
        log(f"{cfg['run']['backend']}: settled after {settle:.2f} s ({time.monotonic() - t0:.0f} s wall)")
        stages.spin(eng, cfg["drum"]["omega"])
        profiles = [FreeSurfaceProfile(cfg.R, cfg.L, bin_width=ms["bin_width_d"] * cfg.d,
                                       slice_width=ms["slice_width_d"] * cfg.d, periodic=cfg["drum"]["periodic"])
                    for _ in range(blocks)]

        def each(chunk):
            k = chunk - sch.n_transient
            if k >= 0:
                profiles[k // per_block].accumulate(eng.positions(), eng.radii())

        stages.rotate(eng, sch.sample_dt, 0, sch.n_transient + blocks * per_block, each)
        ys = [prof.y / cfg.R for prof in profiles]
        x = profiles[-1].x_over_R
        d = eng.diagnostics()
        out = {"x_over_R": np.asarray(x), "y_over_R": np.array(ys), "diagnostics": d, "info": eng.info(),
               "settle_time": settle, "settled_kinetic_energy": settled_diag["kinetic_energy"],
               "seconds": time.monotonic() - t0, "n": eng.n, "samples_per_block": per_block,
               "max_overlap_over_d": d["max_overlap_seen"] / cfg.d}
    log(f"{cfg['run']['backend']}: done in {out['seconds']:.0f} s")
    return out


def _slope(x, y):
    return float(np.polyfit(x, y, 1)[0])


def compare_blocks(a: dict, b: dict, x_max=0.8) -> dict:
    """Welch t per bin (see the module doc) and summary numbers."""
    x = a["x_over_R"]
    ya, yb = a["y_over_R"], b["y_over_R"]
    B = ya.shape[0]
    ok = (np.abs(x) <= x_max) & np.all(np.isfinite(ya), axis=0) & np.all(np.isfinite(yb), axis=0)
    ma, mb = ya[:, ok].mean(axis=0), yb[:, ok].mean(axis=0)
    sa = ya[:, ok].std(axis=0, ddof=1) / math.sqrt(B)
    sb = yb[:, ok].std(axis=0, ddof=1) / math.sqrt(yb.shape[0])
    t = (ma - mb) / np.sqrt(sa**2 + sb**2)
    nu = (B - 1) + (yb.shape[0] - 1)
    sl_a = [_slope(x[ok], row) for row in ya[:, ok]]
    sl_b = [_slope(x[ok], row) for row in yb[:, ok]]
    return {"bins": int(ok.sum()), "blocks": B, "t": t.tolist(), "x_over_R": x[ok].tolist(),
            "mean_t2": float(np.mean(t**2)), "expected_mean_t2": nu / (nu - 2),
            "fraction_abs_t_below_3": float(np.mean(np.abs(t) < 3)),
            "max_abs_t": float(np.max(np.abs(t))),
            "mean_difference_over_R": float(np.mean(ma - mb)),
            "rms_difference_over_R": float(np.sqrt(np.mean((ma - mb) ** 2))),
            "rms_standard_error_over_R": float(np.sqrt(np.mean(sa**2 + sb**2))),
            "y_native": ma.tolist(), "y_yade": mb.tolist(), "se_native": sa.tolist(), "se_yade": sb.tolist(),
            "slope_native": float(np.mean(sl_a)), "slope_native_se": float(np.std(sl_a, ddof=1) / math.sqrt(B)),
            "slope_yade": float(np.mean(sl_b)), "slope_yade_se": float(np.std(sl_b, ddof=1) / math.sqrt(len(sl_b)))}


def crosscheck(case="quick", blocks=8, threads=1, log=None) -> dict:
    """Both backends on the case; returns {"native": ..., "yade": ..., "compare": ...}."""
    res = {}
    for backend in ("native", "yade"):
        res[backend] = profile_blocks(crosscheck_config(case, backend), blocks, threads, log)
    res["compare"] = compare_blocks(res["native"], res["yade"])
    return res


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return str(v)


if __name__ == "__main__":
    case = sys.argv[1] if len(sys.argv) > 1 and not sys.argv[1].startswith("-") else "quick"
    r = crosscheck(case, log=lambda m: print(m, file=sys.stderr))
    c = r["compare"]
    print(f"{case}: bins {c['bins']}, blocks {c['blocks']}: mean t² {c['mean_t2']:.2f} "
          f"(expected {c['expected_mean_t2']:.2f}), |t| < 3 in {c['fraction_abs_t_below_3']:.0%}, "
          f"max |t| {c['max_abs_t']:.2f}; rms Δy/R {c['rms_difference_over_R']:.4f} vs rms s.e. "
          f"{c['rms_standard_error_over_R']:.4f}; slopes native {c['slope_native']:.4f} ± {c['slope_native_se']:.4f}, "
          f"yade {c['slope_yade']:.4f} ± {c['slope_yade_se']:.4f}; wall native {r['native']['seconds']:.0f} s, "
          f"yade {r['yade']['seconds']:.0f} s", file=sys.stderr)
    if "--json" in sys.argv:
        print(json.dumps(r, default=_jsonable))
