"""Shape metrics of a free-surface profile (docs/physics.md, shape metrics), all in reduced units x̃ = x/R, ỹ = y/R.

- S index: ``S = s_c/s_e − 1``, where ``s_c`` is the slope of a straight-line fit of ỹ(x̃) over
  the centre ``|x̃| ≤ 0.25`` and ``s_e`` over the two edges together ``0.5 ≤ |x̃| ≤ 0.8``. A flat
  surface gives 0; the S shape of the paper (steep centre, Eq. 7's slope is largest at the
  centre and falls to μ_i at the wall) gives S > 0.
- Collapse (Fig. 5): runs at equal Λ should give one curve. ``collapse_spread`` is the RMS of
  pairwise differences of ỹ(x̃) on ``|x̃| ≤ 0.8`` within one group; ``collapse_separation`` the
  RMS difference to runs at another Λ. A collapse holds when spread ≪ separation.

Profiles are given as ``(x, y)`` pairs or objects with ``.x`` and ``.y`` (e.g.
:class:`drumdem.model.SurfaceProfile`, :class:`drumdem.fit.ProfileData`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .physics import G

__all__ = ["SIndex", "line_slope", "s_index", "shape_metrics", "SHAPE_KEYS", "block_mean", "steady_state", "model_s_index",
           "collapse_spread", "collapse_separation", "collapse", "pairwise_rms", "MeasuredShear", "measured_shear"]

CENTER = 0.25       # |x̃| ≤ CENTER: the window of s_c
EDGE = (0.5, 0.8)   # EDGE[0] ≤ |x̃| ≤ EDGE[1]: the window of s_e
COLLAPSE_X_MAX = 0.8


@dataclass(frozen=True)
class SIndex:
    """S = s_c/s_e − 1 with its parts. Errors are NaN when no σ was given.

    The two windows hold disjoint points, so σ_S = |s_c/s_e| sqrt((σ_c/s_c)² + (σ_e/s_e)²).
    """

    value: float
    error: float
    s_c: float
    s_c_error: float
    s_e: float
    s_e_error: float
    n_c: int
    n_e: int


def _xy(profile):
    if hasattr(profile, "x") and hasattr(profile, "y"):
        return np.asarray(profile.x, float), np.asarray(profile.y, float)
    x, y = profile
    return np.asarray(x, float), np.asarray(y, float)


def _weighted_slope(x, y, w):
    """Slope of the weighted least-squares line and 1/sqrt(Σw (x − x̄)²) (its σ when w = 1/σ²).

    Centred sums so a straight line returns its own slope to rounding."""
    sw = w.sum()
    xm = (w * x).sum() / sw
    ym = (w * y).sum() / sw
    sxx = (w * (x - xm) ** 2).sum()
    if not sxx > 0.0:
        raise ValueError("a straight-line fit needs at least two distinct abscissae")
    return (w * (x - xm) * (y - ym)).sum() / sxx, 1.0 / math.sqrt(sxx)


def line_slope(x, y, sigma=None):
    """Slope of a straight-line fit ỹ ≈ c + s x̃ and its standard error.

    sigma: per-point σ of ỹ [R] (weights 1/σ²); None: unweighted, error NaN.
    Returns (s, σ_s)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if sigma is None:
        s, _ = _weighted_slope(x, y, np.ones_like(x))
        return s, math.nan
    sigma = np.asarray(sigma, float)
    if np.any(~(sigma > 0.0)):
        raise ValueError("sigma must be > 0 everywhere it is given")
    return _weighted_slope(x, y, 1.0 / sigma**2)


def _window_masks(x, center, edge):
    ax = np.abs(x)
    return ax <= center, (ax >= edge[0]) & (ax <= edge[1])


def s_index(x, y, sigma=None, *, center=CENTER, edge=EDGE):
    """S index of a measured or sampled profile: S = s_c/s_e − 1 (docs/physics.md, shape metrics).

    x, y: x/R and y/R [-]; sigma: σ of y/R per point (optional; gives the errors).
    center: s_c window |x̃| ≤ center; edge: s_e window edge[0] ≤ |x̃| ≤ edge[1], both sides.
    NaN points are ignored. Returns :class:`SIndex`.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    sig = None if sigma is None else np.asarray(sigma, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if sig is not None:
        ok &= np.isfinite(sig)
    x, y = x[ok], y[ok]
    sig = None if sig is None else sig[ok]
    mc, me = _window_masks(x, center, edge)
    if mc.sum() < 2 or me.sum() < 2:
        raise ValueError(f"S index needs >= 2 points in |x| <= {center} and in "
                         f"{edge[0]} <= |x| <= {edge[1]} (got {mc.sum()}, {me.sum()})")
    sc, sc_err = line_slope(x[mc], y[mc], None if sig is None else sig[mc])
    se, se_err = line_slope(x[me], y[me], None if sig is None else sig[me])
    ratio = sc / se
    err = abs(ratio) * math.hypot(sc_err / sc, se_err / se) if sig is not None else math.nan
    return SIndex(ratio - 1.0, err, sc, sc_err, se, se_err, int(mc.sum()), int(me.sum()))


FOOT = (-0.8, -0.5)   # x̃ window of the foot end (the flow ends there, Ω > 0: x̃ < 0)
TOP = (0.5, 0.8)      # x̃ window of the top end (the flow starts there)
SHAPE_KEYS = ("mean_slope", "s_c", "s_e", "S", "slope_foot", "slope_top", "asymmetry", "a2", "a3")


def shape_metrics(x, y, *, x_max=COLLAPSE_X_MAX) -> dict:
    """Shape of one profile beyond the S index, which pools both ends (docs/physics.md, shape metrics):

    - ``mean_slope``: straight-line slope over |x̃| ≤ x_max;
    - ``s_c``, ``s_e``, ``S``: the S index and its two slopes;
    - ``slope_foot`` (x̃ in [−0.8, −0.5]) and ``slope_top`` (x̃ in [0.5, 0.8]): each end alone;
      ``asymmetry = (slope_top − slope_foot)/mean_slope``;
    - ``a2``, ``a3``: the cubic ỹ ≈ a0 + a1 x̃ + a2 x̃² + a3 x̃³ over |x̃| ≤ x_max: a3 < 0 is an S
      (slope falling towards both walls, as Eq. 7), a2 ≠ 0 bends it one way (convex/concave).

    NaN points are ignored; a window with fewer than 2 points gives NaN for its numbers."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    out = dict.fromkeys(SHAPE_KEYS, math.nan)

    def slope(mask):
        return line_slope(x[mask], y[mask])[0] if mask.sum() >= 2 else math.nan

    inner = np.abs(x) <= x_max
    out["mean_slope"] = slope(inner)
    out["slope_foot"] = slope((x >= FOOT[0]) & (x <= FOOT[1]))
    out["slope_top"] = slope((x >= TOP[0]) & (x <= TOP[1]))
    try:
        si = s_index(x, y)
        out.update(s_c=si.s_c, s_e=si.s_e, S=si.value)
    except ValueError:
        pass
    if out["mean_slope"] and math.isfinite(out["mean_slope"]):
        out["asymmetry"] = (out["slope_top"] - out["slope_foot"]) / out["mean_slope"]
    if inner.sum() >= 4:
        c = np.polynomial.polynomial.polyfit(x[inner], y[inner], 3)
        out["a2"], out["a3"] = float(c[2]), float(c[3])
    return {k: float(v) for k, v in out.items()}


def block_mean(values, n_blocks=10):
    """Mean of a time series and its standard error from ``n_blocks`` consecutive blocks
    (the blocks' means scatter as independent realisations when a block is longer than the
    correlation time; the spread of the samples themselves would understate the error).
    NaN samples are dropped. Returns (mean, sem, blocks used); sem NaN with < 2 blocks."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, 0
    nb = max(1, min(int(n_blocks), v.size))
    means = np.array([b.mean() for b in np.array_split(v, nb)])
    sem = float(means.std(ddof=1) / math.sqrt(nb)) if nb >= 2 else math.nan
    return float(v.mean()), sem, nb


def steady_state(rotations, values, window_start, *, block=None, floor=0.005) -> dict:
    """When a run became steady, from the time series of one quantity (e.g. the mean slope).

    rotations: time since the drum started, in rotations; values: the quantity per sample;
    window_start: the rotation at which the measured window began. The series is cut into
    blocks of ``block`` rotations (default: 1 rotation when the run is at least 3 rotations
    long, else 1/4). A straight line through the window's block means gives the steady mean
    m, the drift over the window and the scatter σ_b about the line (with fewer than three
    window blocks, σ_b is the scatter of the second half of the series); tol = max(2.5 σ_b,
    floor). The run is steady from the first block after which every block mean stays within
    tol of m, provided the window's drift is below 2.5 times its standard error (and floor).
    ``steady_in_window`` is False when the window drifts or the series settles only after
    the window began: the transient was too short and the window is biased."""
    t, v = np.asarray(rotations, float), np.asarray(values, float)
    ok = np.isfinite(t) & np.isfinite(v)
    t, v = t[ok], v[ok]
    if t.size < 4:
        return {"blocks": [], "steady_from_rotations": None, "steady_in_window": None}
    if block is None:
        block = 1.0 if t[-1] >= 3.0 else 0.25
    edges = np.arange(0.0, t[-1] + block, block)
    rows = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (t > a) & (t <= b + 1e-9)
        if m.any():
            rows.append((float(a), float(b), float(v[m].mean()), int(m.sum())))
    # the last sample can land just past a block edge (t = 2.00004 rotations after a window
    # ending at 2): a trailing block with under half the typical samples is no block of its
    # own, and as one its lone sample would swing the window's drift; fold it into the last
    if len(rows) >= 2 and rows[-1][3] < 0.5 * np.median([r[3] for r in rows[:-1]]):
        (a, _, m1, n1), (_, _, m2, n2) = rows[-2], rows[-1]
        rows[-2:] = [(a, float(t[-1]), (m1 * n1 + m2 * n2) / (n1 + n2), n1 + n2)]
    win = [r for r in rows if r[0] >= window_start - 1e-9]
    if not win:
        win = rows[-1:]
    wm = np.array([r[2] for r in win])
    wc = np.array([0.5 * (r[0] + r[1]) for r in win])
    mean = float(wm.mean())
    drift, sigma, drift_tol = 0.0, math.nan, floor
    if wm.size >= 3:      # scatter about the window's own line
        resid = wm - np.polyval(np.polyfit(wc, wm, 1), wc)
        sigma = float(math.sqrt(np.sum(resid**2) / (wm.size - 2)))
    else:                 # too few window blocks: the scatter of the second half of the series
        late = np.array([r[2] for r in rows[len(rows) // 2:]])
        if late.size >= 3:
            sigma = float(late.std(ddof=1))
    if wm.size >= 2:
        span = win[-1][1] - win[0][0]
        drift = float(np.polyfit(wc, wm, 1)[0] * span)
        if math.isfinite(sigma):   # the drift a flat series shows by chance: its standard error
            drift_tol = max(2.5 * sigma * span / math.sqrt(np.sum((wc - wc.mean()) ** 2)), floor)
    tol = max(2.5 * sigma if math.isfinite(sigma) else 0.0, floor)
    start = None
    if abs(drift) <= drift_tol:
        for k in range(len(rows)):
            if all(abs(r[2] - mean) <= tol for r in rows[k:]):
                start = rows[k][0]
                break
    return {"block_rotations": block,
            "blocks": [{"from": a, "to": b, "mean": m, "samples": n} for a, b, m, n in rows],
            "window_mean": mean, "window_drift": drift, "window_block_sigma": sigma, "tolerance": tol,
            "steady_from_rotations": start,
            "steady_in_window": bool(start is not None and start <= window_start + 1e-9)}


def _gauss_nodes(intervals, n_nodes):
    """Gauss–Legendre nodes and weights over a union of intervals."""
    t, w = np.polynomial.legendre.leggauss(n_nodes)
    xs, ws = [], []
    for lo, hi in intervals:
        if hi > lo:
            xs.append(0.5 * (hi - lo) * t + 0.5 * (hi + lo))
            ws.append(0.5 * (hi - lo) * w)
    return np.concatenate(xs), np.concatenate(ws)


def model_s_index(model, x0=0.0, y0=0.0, *, center=CENTER, edge=EDGE, n_nodes=48):
    """The S index a model surface predicts: the continuum version of :func:`s_index`.

    s_c, s_e are the slopes of the least-squares lines minimising ∫(ỹ − c − s x̃)² dx̃ over
    each window (Gauss–Legendre quadrature on the dense output of the accurate solution
    through (x0, y0)). Where the surface has met the wall inside a window, the wall itself
    (ỹ = ±sqrt(1 − x̃²)) stands in for it, as in a measured profile; the windows are split at
    the crossings so the kink does not spoil the quadrature.
    model: a :class:`drumdem.model.LambdaModel`. Returns S (float).
    """
    left, right = model.wall_crossings(x0, y0)
    cuts = sorted(c for c in (left[0], right[0]))

    def split(lo, hi):
        pts = [lo] + [c for c in cuts if lo < c < hi] + [hi]
        return list(zip(pts[:-1], pts[1:]))

    xc, wc = _gauss_nodes(split(-center, center), n_nodes)
    xe, we = _gauss_nodes(split(-edge[1], -edge[0]) + split(edge[0], edge[1]), n_nodes)
    yc = model.profile(xc, x0, y0, follow_wall=True).y
    ye = model.profile(xe, x0, y0, follow_wall=True).y
    sc, _ = _weighted_slope(xc, yc, wc)
    se, _ = _weighted_slope(xe, ye, we)
    return sc / se - 1.0


def _common_grid(profiles, x_max, n_grid):
    lo, hi = -x_max, x_max
    for p in profiles:
        x, y = _xy(p)
        x = x[np.isfinite(y)]
        if x.size < 2:
            raise ValueError("a profile has fewer than two finite points")
        lo, hi = max(lo, x.min()), min(hi, x.max())
    if not hi > lo:
        raise ValueError("the profiles share no abscissa range")
    return np.linspace(lo, hi, n_grid)


def _on_grid(profile, grid):
    x, y = _xy(profile)
    ok = np.isfinite(x) & np.isfinite(y)
    order = np.argsort(x[ok])
    return np.interp(grid, x[ok][order], y[ok][order])


def collapse_spread(profiles, *, x_max=COLLAPSE_X_MAX, n_grid=161):
    """RMS [R] of the pairwise differences ỹ_i − ỹ_j over all pairs i < j of runs at equal Λ,
    on a common grid of n_grid points spanning |x̃| ≤ x_max (limited to the range every
    profile covers; linear interpolation)."""
    profiles = list(profiles)
    if len(profiles) < 2:
        raise ValueError("collapse spread needs at least two profiles")
    m = pairwise_rms(profiles, x_max=x_max, n_grid=n_grid)
    return math.sqrt(float(np.mean(m[np.triu_indices(len(profiles), 1)] ** 2)))


def _profile_list(others) -> list:
    """`others` as a list of profiles: a single profile ((x, y) pair or object with .x) is accepted."""
    if hasattr(others, "x") or (isinstance(others, tuple) and len(others) == 2
                                and np.ndim(others[0]) == 1):
        return [others]
    return list(others)


def collapse_separation(profiles, others, *, x_max=COLLAPSE_X_MAX, n_grid=161):
    """RMS [R] of the differences between each run of `profiles` (one Λ) and each run of
    `others` (another Λ; a single profile is accepted) on the common grid of all of them."""
    profiles, others = list(profiles), _profile_list(others)
    if not profiles or not others:
        raise ValueError("collapse separation needs profiles on both sides")
    grid = _common_grid(profiles + others, x_max, n_grid)
    ys = [_on_grid(p, grid) for p in profiles]
    zs = [_on_grid(p, grid) for p in others]
    return math.sqrt(float(np.mean([np.mean((a - b) ** 2) for a in ys for b in zs])))


def pairwise_rms(profiles, *, x_max=COLLAPSE_X_MAX, n_grid=161) -> np.ndarray:
    """Matrix [R] of the RMS differences between every two profiles on their common grid
    (as :func:`collapse_spread`): which member of a group breaks a collapse."""
    profiles = list(profiles)
    grid = _common_grid(profiles, x_max, n_grid)
    ys = np.array([_on_grid(p, grid) for p in profiles])
    return np.sqrt(np.mean((ys[:, None, :] - ys[None, :, :]) ** 2, axis=2))


def collapse(profiles, others, *, x_max=COLLAPSE_X_MAX, n_grid=161):
    """Fig. 5's test in numbers: {"spread", "separation", "ratio" = spread/separation,
    "pairs": RMS matrix within the group, "to_others": RMS of each member to each other run}."""
    profiles, others = list(profiles), _profile_list(others)
    spread = collapse_spread(profiles, x_max=x_max, n_grid=n_grid)
    sep = collapse_separation(profiles, others, x_max=x_max, n_grid=n_grid)
    both = pairwise_rms(profiles + others, x_max=x_max, n_grid=n_grid)
    n = len(profiles)
    return {"spread": spread, "separation": sep,
            "ratio": spread / sep if sep > 0 else math.inf,
            "pairs": both[:n, :n].tolist(), "to_others": both[:n, n:].tolist()}


SHEAR_X_MAX = 0.5   # |x̃| ≤ SHEAR_X_MAX: where the measured shear rate and h are taken


@dataclass(frozen=True)
class MeasuredShear:
    """The model's one free kinematic assumption measured (docs/physics.md, the Lambda model): the surface shear rate
    γ̇ = a sqrt(g/d) with a constant ``a`` (paper: a = 1). From a run's flowing layer:
    the medians of γ̇ and h over |x̃| ≤ :data:`SHEAR_X_MAX`, ``a = γ̇ / sqrt(g/d)`` and the
    model's parameter with that ``a``, Λ_a = Λ / sqrt(a). Runs at equal Λ collapse in the
    model only if they also share ``a``; NaN where the layer was not measured."""

    shear_rate: float
    h: float
    n_bins: int
    a: float
    lambda_a: float


def measured_shear(x_over_R, h, shear_rate, *, d, lam, g=G, x_max=SHEAR_X_MAX) -> MeasuredShear:
    """:class:`MeasuredShear` from flowing-layer columns (flow_layer.csv: x/R, h [m], γ̇ [1/s])."""
    x, hh, gd = (np.asarray(v, float) for v in (x_over_R, h, shear_rate))
    ok = (np.abs(x) <= x_max) & np.isfinite(hh) & np.isfinite(gd) & (gd > 0)
    if not ok.any():
        return MeasuredShear(math.nan, math.nan, 0, math.nan, math.nan)
    gm = float(np.median(gd[ok]))
    a = gm / math.sqrt(g / d)
    return MeasuredShear(gm, float(np.median(hh[ok])), int(ok.sum()), a, lam / math.sqrt(a))
