"""Free-surface and flow measurements of a drum run (docs/physics.md, measurements), thin over the C++ accumulators.

Frame (docs/physics.md, frame): drum axis z, gravity −y, x horizontal; the side view is the x–y plane seen
from +z. Rotation Ω > 0 is counter-clockwise: the bed rises on the x > 0 side, the free
surface slopes up with x and the flowing layer runs downslope, towards −x.

Analysis objects in the freud style: configure, then ``compute(frame)`` (which returns
``self``) or ``accumulate(frame)`` frame after frame; results are read-only properties that
raise ``AttributeError`` before the first frame. Lengths in metres, velocities in m/s.

- :class:`FreeSurfaceProfile`: ``y_top(x) = max(y_i + r_i)`` over the grains whose centre
  lies in a bin of width ≈ d across [−R, R] ("the highest grain located at x"). Per frame:
  the maximum per axial slice of width ≈ d, ``y_surf(x, z)``; the *slice profile*, the mean
  of those maxima over the non-empty slices of the bin; the *side-view profile*, the maximum
  over the whole length. Each is averaged over frames; the standard deviation is the sample
  standard deviation over frames (ddof = 1, NaN with fewer than 2 frames) and the count is
  the number of frames in which the bin held a grain.
- :class:`FlowField`: per-cell sums over grain-samples of vx, vy, vx², vy² (cells of ≈ d over
  [−R, R]², averaged over z and frames); means, std (ddof = 1) and counts.
- Derived quantities (:func:`flowing_layer`): the local slope φ(x), the flowing-layer
  thickness h(x) and the surface shear rate; :func:`eq1_pairs` and :func:`fit_eq1` test
  Eq. 1 ``tan φ = μ_i + μ_w h/L``. :func:`measured_fill_fraction` reports the fill fraction
  of a settled bed (docs/physics.md, protocol).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _drumdem, physics
from .metrics import shape_metrics
from .profile_csv import ProfileData

__all__ = ["D", "FreeSurfaceProfile", "FlowField", "FlowingLayer", "Eq1Fit", "FillFraction",
           "local_slope", "flowing_layer", "eq1_pairs", "fit_eq1", "measured_fill_fraction",
           "bed_rotation_rate", "bed_rotation_rate_field", "frame_metrics", "contact_sums"]

D = physics.D  # reference grain diameter d [m] (docs/physics.md): the default bin, slice and cell size


def _frame(positions, radii, velocities=None):
    p = np.ascontiguousarray(positions, dtype=float)
    r = np.ascontiguousarray(radii, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions: expected shape (N, 3), got {p.shape}")
    if r.shape != (p.shape[0],):
        raise ValueError(f"radii: expected shape ({p.shape[0]},), got {r.shape}")
    if velocities is None:
        return p, r
    v = np.ascontiguousarray(velocities, dtype=float)
    if v.shape != p.shape:
        raise ValueError(f"velocities: expected shape {p.shape}, got {v.shape}")
    return p, r, v


class _Computed:
    """Mixin over a C++ accumulator ``self._acc``: reset, merge, and results that raise
    AttributeError until a frame was accumulated (freud style)."""

    def reset(self):
        """Forget every frame accumulated. Returns self."""
        self._acc.reset()
        return self

    def merge(self, other):
        """Add the frames of another measurement of the same geometry. Returns self."""
        self._acc.merge(other._acc)
        return self

    def _need(self, name):
        if self._acc.frames == 0:
            raise AttributeError(f"{type(self).__name__}.{name} cannot be accessed until a "
                                 f"frame was computed (call compute/accumulate first)")

    def _get(self, name, attr):
        self._need(name)
        return getattr(self._acc, attr)


class FreeSurfaceProfile(_Computed):
    """The free surface of the bed, "the top of the highest grain located at x" (docs/physics.md, measurements).

    R, L [m]: drum radius and length (the period when ``periodic``). bin_width [m]: bin width
    Δx across [−R, R] (default d; bins = max(1, round(2R/Δx)), actual width 2R/bins).
    slice_width [m]: axial slice width (default: bin_width; slices = max(1, round(L/width))).
    periodic: axially periodic drum (z wrapped into [0, L)).

    Results (arrays over the bins, NaN where no grain was ever seen):
    ``y``, ``y_std``, ``n`` (slice profile); ``side_y``, ``side_y_std``, ``side_n``
    (side-view profile); ``y_xz``, ``y_xz_std``, ``n_xz`` (shape (bins, slices)).
    """

    def __init__(self, R, L, bin_width=D, slice_width=None, periodic=False):
        if slice_width is None:
            slice_width = bin_width
        self._acc = _drumdem.SurfaceProfileAccumulator(float(R), float(L), float(bin_width),
                                                       float(slice_width), bool(periodic))

    # configuration ---------------------------------------------------------------------
    R = property(lambda self: self._acc.R, doc="drum radius [m]")
    L = property(lambda self: self._acc.L, doc="drum length (period) [m]")
    periodic = property(lambda self: self._acc.periodic)
    bin_width = property(lambda self: self._acc.bin_width, doc="actual bin width [m]")
    slice_width = property(lambda self: self._acc.slice_width, doc="actual slice width [m]")
    x = property(lambda self: self._acc.bin_centers, doc="bin centres [m]")
    x_over_R = property(lambda self: self._acc.bin_centers / self._acc.R)
    z = property(lambda self: self._acc.slice_centers, doc="slice centres [m]")
    n_frames = property(lambda self: self._acc.frames, doc="frames accumulated")

    # frames ----------------------------------------------------------------------------
    def compute(self, positions, radii, reset=True):
        """Measure one frame (positions (N, 3) [m], radii (N,) [m]); with reset=False it is
        added to the frames already accumulated. Returns self."""
        if reset:
            self._acc.reset()
        self._acc.accumulate(*_frame(positions, radii))
        return self

    def accumulate(self, positions, radii):
        """Add one frame to the running averages. Returns self."""
        return self.compute(positions, radii, reset=False)

    # results ---------------------------------------------------------------------------
    y = property(lambda self: self._get("y", "slice_mean"),
                 doc="slice profile: mean over frames of the slice-averaged y_top [m]")
    y_std = property(lambda self: self._get("y_std", "slice_std"),
                     doc="std over frames of the slice-averaged y_top (ddof = 1) [m]")
    n = property(lambda self: self._get("n", "slice_count"),
                 doc="frames in which the bin held a grain")
    side_y = property(lambda self: self._get("side_y", "side_mean"),
                      doc="side-view profile: mean over frames of max over all z [m]")
    side_y_std = property(lambda self: self._get("side_y_std", "side_std"))
    side_n = property(lambda self: self._get("side_n", "side_count"))
    y_xz = property(lambda self: self._get("y_xz", "xz_mean"),
                    doc="axially resolved surface y_surf(x, z), shape (bins, slices) [m]")
    y_xz_std = property(lambda self: self._get("y_xz_std", "xz_std"))
    n_xz = property(lambda self: self._get("n_xz", "xz_count"))
    last_y = property(lambda self: self._get("last_y", "last_slice"),
                      doc="slice profile of the last frame alone [m]")
    last_side_y = property(lambda self: self._get("last_side_y", "last_side"))
    last_y_xz = property(lambda self: self._get("last_y_xz", "last_xz"))

    def sums(self, which="slice"):
        """(count, Σy, Σy²) per bin of 'slice', 'side' or 'xz' (exact running sums)."""
        return self._acc.sums(which)

    def profile_data(self, kind="slice"):
        """The profile in reduced units as :class:`drumdem.fit.ProfileData` (bins with at
        least one sample only): kind 'slice' or 'side'."""
        if kind == "slice":
            y, s, n = self.y, self.y_std, self.n
        elif kind == "side":
            y, s, n = self.side_y, self.side_y_std, self.side_n
        else:
            raise ValueError(f"kind = {kind!r}: must be 'slice' or 'side'")
        keep = n > 0
        R = self.R
        return ProfileData(self.x[keep] / R, y[keep] / R, s[keep] / R, n[keep].astype(float))


class FlowField(_Computed):
    """Velocity field in the x–y plane averaged over z and frames (docs/physics.md, measurements).

    R, L [m]; cell_size [m] (default d): square cells over [−R, R]², n = max(1, round(2R/c))
    per side. A grain belongs to the cell of its centre; means are over grain-samples.
    Arrays have shape (ny, nx), index [iy, ix]; ``x``, ``y`` are the cell centres.
    """

    def __init__(self, R, L, cell_size=D):
        self._acc = _drumdem.VelocityFieldAccumulator(float(R), float(L), float(cell_size))

    R = property(lambda self: self._acc.R)
    L = property(lambda self: self._acc.L)
    cell_size = property(lambda self: self._acc.cell_size, doc="actual cell size [m]")
    x = property(lambda self: self._acc.x_centers, doc="cell centres in x [m]")
    y = property(lambda self: self._acc.y_centers, doc="cell centres in y [m]")
    n_frames = property(lambda self: self._acc.frames)

    def compute(self, positions, radii, velocities, reset=True):
        """Measure one frame (positions, velocities (N, 3), radii (N,)); with reset=False it
        is added to the frames already accumulated. Returns self."""
        if reset:
            self._acc.reset()
        self._acc.accumulate(*_frame(positions, radii, velocities))
        return self

    def accumulate(self, positions, radii, velocities):
        return self.compute(positions, radii, velocities, reset=False)

    count = property(lambda self: self._get("count", "count"), doc="grain-samples per cell")
    vx = property(lambda self: self._get("vx", "mean_vx"), doc="mean vx per cell [m/s]")
    vy = property(lambda self: self._get("vy", "mean_vy"), doc="mean vy per cell [m/s]")
    vx_std = property(lambda self: self._get("vx_std", "std_vx"), doc="std of vx (ddof=1)")
    vy_std = property(lambda self: self._get("vy_std", "std_vy"), doc="std of vy (ddof=1)")
    solid_fraction = property(lambda self: self._get("solid_fraction", "solid_fraction"),
                              doc="grain volume / (cell area × L × frames) [-]")

    def sums(self):
        """Exact running sums per cell: dict of count, vx, vy, vx2, vy2, vxvy, volume."""
        a = self._acc
        return {"count": a.count, "vx": a.sum_vx, "vy": a.sum_vy, "vx2": a.sum_vx2,
                "vy2": a.sum_vy2, "vxvy": a.sum_vxvy, "volume": a.sum_volume}

    def sample(self, px, py, min_count=1):
        """Bilinear interpolation of the mean velocity between cell centres at points
        (px, py) [m]. Cells with fewer than ``min_count`` grain-samples are missing; the
        weights of the present corners are renormalised when they sum to at least 1/2,
        otherwise (or outside the grid of centres) the result is NaN. Returns (vx, vy)."""
        self._need("sample")
        return _bilinear(self.x, self.y, self.vx, self.vy, self.count >= min_count,
                         np.asarray(px, float), np.asarray(py, float))

    def layer(self, x, y_surf, **kwargs):
        """:func:`flowing_layer` on this field."""
        return flowing_layer(self, x, y_surf, **kwargs)


def _bilinear(xc, yc, fx, fy, valid, px, py):
    w = xc[1] - xc[0] if xc.size > 1 else 1.0
    h = yc[1] - yc[0] if yc.size > 1 else 1.0
    px, py = np.broadcast_arrays(px, py)
    tx = (px - xc[0]) / w
    ty = (py - yc[0]) / h
    i0 = np.floor(tx).astype(int)
    j0 = np.floor(ty).astype(int)
    ax, ay = tx - i0, ty - j0
    num_x = np.zeros(px.shape)
    num_y = np.zeros(px.shape)
    wsum = np.zeros(px.shape)
    nx, ny = xc.size, yc.size
    for di, dj in ((0, 0), (1, 0), (0, 1), (1, 1)):
        i, j = i0 + di, j0 + dj
        wt = (ax if di else 1 - ax) * (ay if dj else 1 - ay)
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & np.isfinite(wt)
        ii, jj = np.where(inside, i, 0), np.where(inside, j, 0)
        ok = inside & valid[jj, ii]
        wt = np.where(ok, wt, 0.0)
        num_x += wt * np.where(ok, fx[jj, ii], 0.0)
        num_y += wt * np.where(ok, fy[jj, ii], 0.0)
        wsum += wt
    good = wsum >= 0.5 - 1e-12
    with np.errstate(invalid="ignore", divide="ignore"):
        vx = np.where(good, num_x / wsum, np.nan)
        vy = np.where(good, num_y / wsum, np.nan)
    return vx, vy


def local_slope(x, y, window=5):
    """tan φ(x) of a profile: slope of a least-squares line through the ``window`` bins
    centred on each bin (window odd ≥ 3; window = 3 on a uniform grid is the centred
    difference). Needs at least 3 finite points in the window, else NaN."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    window = int(window)
    if window < 3 or window % 2 == 0:
        raise ValueError(f"window = {window}: must be an odd integer >= 3")
    half = window // 2
    out = np.full(x.shape, np.nan)
    for i in range(x.size):
        sl = slice(max(0, i - half), min(x.size, i + half + 1))
        xs, ys = x[sl], y[sl]
        ok = np.isfinite(xs) & np.isfinite(ys)
        if ok.sum() < 3 or not np.isfinite(y[i]):
            continue
        xs, ys = xs[ok], ys[ok]
        dx = xs - xs.mean()
        sxx = (dx * dx).sum()
        if sxx > 0:
            out[i] = (dx * (ys - ys.mean())).sum() / sxx
    return out


@dataclass(frozen=True)
class FlowingLayer:
    """Derived flow quantities per surface bin (docs/physics.md, measurements); NaN where not defined.

    x [m]: bin centres; y_surf [m]: the surface used; tan_phi, phi [rad]: local slope;
    h [m]: flowing-layer thickness; h_over_L = h/L; shear_rate [1/s]: surface shear rate;
    surface_velocity [m/s]: downslope velocity at the top of the sampled field; L [m];
    cell_size [m] of the field.
    """

    x: np.ndarray
    y_surf: np.ndarray
    tan_phi: np.ndarray
    phi: np.ndarray
    h: np.ndarray
    h_over_L: np.ndarray
    shear_rate: np.ndarray
    surface_velocity: np.ndarray
    L: float
    cell_size: float


def flowing_layer(field, x, y_surf, *, L=None, slope_window=5, step=None, max_depth=None,
                  min_count=10, shear_fraction=0.5, skip=None):
    """Local slope, flowing-layer thickness and surface shear rate from an averaged field.

    Definitions (at each bin x with a finite surface y_s = y_surf(x)):

    - slope: tan φ = :func:`local_slope` of (x, y_surf) over ``slope_window`` bins;
    - along the inward surface normal from P = (x, y_s), the points
      Q(s) = P − s n with n = (−sin φ, cos φ) (the upward unit normal) and s = 0, step, …,
      max_depth (default step = cell/4, max_depth = R) sample the averaged velocity field
      bilinearly (:meth:`FlowField.sample`, cells with ≥ ``min_count`` grain-samples);
      the downslope velocity is u(s) = v(Q(s)) · t with t = −(cos φ, sin φ) (towards −x and
      downward, the flow direction for Ω > 0);
    - h is the depth, measured from the surface y_top along the normal, where u first
      crosses zero going down: starting at the first sampled point s0 (the topmost one where
      the field is defined), u(s0) must be > 0 (otherwise no layer: NaN), then the first
      s with u(s) ≤ 0 is located by linear interpolation between samples. A gap in the field
      or no crossing before max_depth gives NaN;
    - the surface shear rate is −du/ds of a straight-line fit of u(s) over the upper part
      of the layer below the top cell: s1 ≤ s ≤ s1 + shear_fraction·(h − s1), with
      s1 = s0 + skip (default skip = one cell: the cells cut by the surface are partly
      empty, their grains sit below the cell centre and bias the top samples low); at least
      2 samples, else NaN;
    - surface_velocity = u(s0).

    field: a computed :class:`FlowField`; x, y_surf [m] (e.g. ``profile.x``, ``profile.y``);
    L [m]: for h/L (default field.L). Returns :class:`FlowingLayer`.
    """
    x = np.asarray(x, float)
    ys = np.asarray(y_surf, float)
    if x.shape != ys.shape or x.ndim != 1:
        raise ValueError("x and y_surf must be 1-D arrays of the same length")
    if not 0 < shear_fraction <= 1:
        raise ValueError(f"shear_fraction = {shear_fraction}: must be in (0, 1]")
    L = field.L if L is None else float(L)
    cell = field.cell_size
    step = cell / 4 if step is None else float(step)
    skip = cell if skip is None else float(skip)
    max_depth = field.R if max_depth is None else float(max_depth)
    if not (step > 0 and max_depth > step):
        raise ValueError("need step > 0 and max_depth > step")
    tan_phi = local_slope(x, ys, slope_window)
    phi = np.arctan(tan_phi)
    s = np.arange(0.0, max_depth + 0.5 * step, step)
    nb = x.size
    h = np.full(nb, np.nan)
    gamma = np.full(nb, np.nan)
    u_top = np.full(nb, np.nan)
    good = np.isfinite(phi) & np.isfinite(ys)
    if good.any():
        c, sn = np.cos(phi[good]), np.sin(phi[good])
        # Q(s) = P − s n, n = (−sin φ, cos φ)
        qx = x[good][:, None] + s[None, :] * sn[:, None]
        qy = ys[good][:, None] - s[None, :] * c[:, None]
        vx, vy = field.sample(qx, qy, min_count=min_count)
        u = -(vx * c[:, None] + vy * sn[:, None])
        for row, b in enumerate(np.flatnonzero(good)):
            hb, gb, ub = _layer_from_profile(s, u[row], shear_fraction, skip)
            h[b], gamma[b], u_top[b] = hb, gb, ub
    return FlowingLayer(x=x, y_surf=ys, tan_phi=tan_phi, phi=phi, h=h, h_over_L=h / L,
                        shear_rate=gamma, surface_velocity=u_top, L=L, cell_size=cell)


def _layer_from_profile(s, u, shear_fraction, skip):
    """(h, shear rate, u(s0)) from the downslope velocity u sampled at depths s."""
    ok = np.isfinite(u)
    if not ok.any():
        return np.nan, np.nan, np.nan
    k0 = int(np.argmax(ok))
    if not u[k0] > 0:
        return np.nan, np.nan, float(u[k0])
    k = k0
    while k + 1 < s.size and ok[k + 1] and u[k + 1] > 0:
        k += 1
    if k + 1 >= s.size or not ok[k + 1]:
        return np.nan, np.nan, float(u[k0])
    h = s[k] + u[k] / (u[k] - u[k + 1]) * (s[k + 1] - s[k])
    s1 = s[k0] + skip
    sel = np.arange(k0, k + 2)
    tol = 1e-9 * (s[1] - s[0])
    sel = sel[(s[sel] >= s1 - tol) & (s[sel] <= s1 + shear_fraction * (h - s1) + tol)]
    gamma = np.nan
    if sel.size >= 2:
        gamma = -np.polyfit(s[sel], u[sel], 1)[0]
    return float(h), float(gamma), float(u[k0])


def eq1_pairs(layer, *, x_max=0.8, h_min=None):
    """The (tan φ, h/L) pairs that test Eq. 1 ``tan φ = μ_i + μ_w h/L``.

    Only bins where the layer is well defined: finite tan φ and h, |x/R| ≤ x_max (away from
    the wall, where the layer thins to nothing and the surface meets the cylinder; R is taken
    as max |x| + half a bin), h ≥ h_min (default: 2 cells of the field, about 2d) and a
    positive shear rate. Returns (tan_phi, h_over_L, x) arrays.
    """
    x = np.asarray(layer.x, float)
    half_bin = 0.5 * (x[1] - x[0]) if x.size > 1 else 0.0
    R = np.nanmax(np.abs(x)) + half_bin
    h_min = 2.0 * layer.cell_size if h_min is None else float(h_min)
    keep = (np.isfinite(layer.tan_phi) & np.isfinite(layer.h) & (np.abs(x) <= x_max * R)
            & (layer.h >= h_min) & (np.nan_to_num(layer.shear_rate, nan=-1.0) > 0))
    return layer.tan_phi[keep], layer.h_over_L[keep], x[keep]


@dataclass(frozen=True)
class Eq1Fit:
    """Straight-line fit tan φ = μ_i + μ_w h/L. Errors are the standard errors of ordinary
    least squares, from the residual variance RSS/(n − 2) (NaN when n = 2)."""

    mu_i: float
    mu_w: float
    mu_i_error: float
    mu_w_error: float
    n: int
    rms_residual: float

    @property
    def unphysical(self) -> str | None:
        """None when both coefficients are >= 0, else the sentence printed beside them: a
        negative μ_w means tan φ falls where the layer thickens, which no wall friction gives."""
        bad = [f"{k} = {v:.3g}" for k, v in (("mu_i", self.mu_i), ("mu_w", self.mu_w)) if v < 0]
        if not bad:
            return None
        return (f"unphysical ({', '.join(bad)} < 0): tan φ does not rise with h/L across these "
                "surfaces, so Eq. 1's wall term is not what sets their local slope")

    def as_dict(self):
        out = {k: getattr(self, k) for k in ("mu_i", "mu_w", "mu_i_error", "mu_w_error",
                                             "n", "rms_residual")}
        if self.unphysical:
            out["unphysical"] = self.unphysical
        return out


def fit_eq1(tan_phi, h_over_L):
    """Fit Eq. 1 ``tan φ = μ_i + μ_w h/L`` to pairs by ordinary least squares.

    Raises ValueError with fewer than 2 finite pairs or no spread in h/L."""
    t = np.asarray(tan_phi, float).ravel()
    q = np.asarray(h_over_L, float).ravel()
    if t.shape != q.shape:
        raise ValueError("tan_phi and h_over_L differ in length")
    ok = np.isfinite(t) & np.isfinite(q)
    t, q = t[ok], q[ok]
    n = int(t.size)
    if n < 2:
        raise ValueError(f"Eq. 1 fit: {n} usable (tan φ, h/L) pair(s), need at least 2")
    qm, tm = q.mean(), t.mean()
    sxx = float(((q - qm) ** 2).sum())
    if not sxx > 0:
        raise ValueError("Eq. 1 fit: h/L has no spread; μ_w is not identifiable")
    mu_w = float(((q - qm) * (t - tm)).sum() / sxx)
    mu_i = float(tm - mu_w * qm)
    res = t - (mu_i + mu_w * q)
    rss = float((res ** 2).sum())
    if n > 2:
        s2 = rss / (n - 2)
        mu_w_err = math.sqrt(s2 / sxx)
        mu_i_err = math.sqrt(s2 * (1.0 / n + qm * qm / sxx))
    else:
        mu_w_err = mu_i_err = math.nan
    return Eq1Fit(mu_i, mu_w, mu_i_err, mu_w_err, n, math.sqrt(rss / n))


@dataclass(frozen=True)
class FillFraction:
    """Fill fraction of a settled bed (docs/physics.md, measurements).

    value: area of the disc below the measured surface / (π R²) — the same definition as
    the Λ model's filling fraction; the surface is the frame's slice (or side-view) profile,
    y_top per bin, clipped to the disc, empty bins linearly interpolated.
    from_volume: Σ grain volume / (φ_b π R² L), the fill implied by the grains at the
    nominal bulk solid fraction φ_b (the formula for N of docs/physics.md, protocol, read backwards).
    solid_fraction: Σ grain volume / (value · π R² · L), the bed's measured bulk solid
    fraction. kind: 'slice' or 'side'.
    """

    value: float
    from_volume: float
    solid_fraction: float
    bulk_solid_fraction: float
    kind: str

    def as_dict(self):
        return {k: getattr(self, k) for k in ("value", "from_volume", "solid_fraction",
                                              "bulk_solid_fraction", "kind")}


def _area_below(xc, width, y, R, sub=64):
    """∫ over the bins of the height of the disc below min(max(y, −c), c), c = sqrt(R² − x²)."""
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    xs = (xc[:, None] + offs[None, :] * width)
    c = np.sqrt(np.maximum(0.0, R * R - xs * xs))
    filled = np.clip(y[:, None], -c, c) + c
    return float(filled.sum() * width / sub)


def measured_fill_fraction(positions, radii, R, L, *, bin_width=D, slice_width=None,
                           periodic=False, bulk_solid_fraction=0.60, kind="slice"):
    """Measured fill fraction of one (settled) frame; see :class:`FillFraction`.

    positions (N, 3) [m], radii (N,) [m]; R, L [m]; bin_width, slice_width [m] as in
    :class:`FreeSurfaceProfile`; bulk_solid_fraction φ_b (docs/physics.md, protocol; default 0.60);
    kind: 'slice' (default) or 'side' profile as the surface."""
    if kind not in ("slice", "side"):
        raise ValueError(f"kind = {kind!r}: must be 'slice' or 'side'")
    if not bulk_solid_fraction > 0:
        raise ValueError(f"bulk_solid_fraction = {bulk_solid_fraction}: must be > 0")
    p, r = _frame(positions, radii)
    prof = FreeSurfaceProfile(R, L, bin_width, slice_width, periodic).compute(p, r)
    y = prof.last_y if kind == "slice" else prof.last_side_y
    xc = prof.x
    ok = np.isfinite(y)
    if ok.sum() < 2:
        raise ValueError("measured_fill_fraction: fewer than 2 bins hold a grain")
    y = np.interp(xc, xc[ok], y[ok])
    area = _area_below(xc, prof.bin_width, y, float(R))
    disc = math.pi * R * R
    volume = float((4.0 / 3.0 * math.pi * r ** 3).sum())
    value = area / disc
    return FillFraction(value=value, from_volume=volume / (bulk_solid_fraction * disc * L),
                        solid_fraction=volume / (area * L) if area > 0 else math.nan,
                        bulk_solid_fraction=float(bulk_solid_fraction), kind=kind)


BED_DEPTH = 0.7  # grains with y < −BED_DEPTH·R: the bed's bottom, far below any surface here


def bed_rotation_rate(positions, velocities, radii, R, *, depth=BED_DEPTH):
    """Solid-body rotation rate of the bed [rad/s], from one frame.

    The least-squares ω of v ≈ ω ẑ × r over the grains of the bed's bottom (y < −depth·R,
    well below the free surface and the flowing layer, whose surface meets the wall above
    y = −R sin φ ≈ −0.5 R here), not touching the cylinder (ρ < R − 2 r): ω = Σ (x v_y − y v_x)
    / Σ (x² + y²). A smooth cylinder lets the bed slip, so ω_bed < Ω; the feed rate of the
    flowing layer is ω_bed, not Ω. NaN when no grain qualifies."""
    p, r, v = _frame(positions, radii, velocities)
    rho = np.hypot(p[:, 0], p[:, 1])
    sel = (p[:, 1] < -depth * R) & (rho < R - 2 * r)
    if not sel.any():
        return math.nan
    x, y = p[sel, 0], p[sel, 1]
    return float(np.sum(x * v[sel, 1] - y * v[sel, 0]) / np.sum(x * x + y * y))


def frame_metrics(positions, radii, velocities, R, L, *, bin_width=D, slice_width=None,
                  periodic=False) -> dict:
    """One frame's surface shape (:func:`drumdem.metrics.shape_metrics` of its slice profile)
    and bed rotation rate ``omega_bed``: the time series that shows when a run is steady."""
    prof = FreeSurfaceProfile(R, L, bin_width=bin_width, slice_width=slice_width,
                              periodic=periodic).compute(positions, radii)
    y = prof.y
    out = shape_metrics(prof.x / R, y / R)
    out["omega_bed"] = bed_rotation_rate(positions, velocities, radii, R)
    return out


def bed_rotation_rate_field(x_over_R, y_over_R, vx, vy, count, R, *, depth=BED_DEPTH, margin=D):
    """:func:`bed_rotation_rate` from a time-averaged velocity field (flow.csv): cells of the
    bed's bottom (y < −depth·R) whose centre is more than ``margin`` [m] inside the cylinder,
    weighted by their grain-sample counts. For runs that recorded no per-sample series."""
    x, y = np.asarray(x_over_R, float) * R, np.asarray(y_over_R, float) * R
    vx, vy, w = np.asarray(vx, float), np.asarray(vy, float), np.asarray(count, float)
    sel = (y < -depth * R) & (np.hypot(x, y) < R - margin) & (w > 0) & np.isfinite(vx) & np.isfinite(vy)
    if not sel.any():
        return math.nan
    x, y, vx, vy, w = x[sel], y[sel], vx[sel], vy[sel], w[sel]
    return float(np.sum(w * (x * vy - y * vx)) / np.sum(w * (x * x + y * y)))


def contact_sums(rows, positions, L, periodic=False, *, forces=True):
    """Per grain, from a contact list (engine ``contacts()`` rows: id_i, id_j (−1 − wall: −1
    cylinder, −2 plate z = 0, −3 plate z = L), F_n, F_t[3] on i, v_t[3], sliding), and the
    grains' positions in id order: the number of touching contacts (grains and walls) and
    the net contact force [N], Σ (−F_n n + F_t) with n the unit normal from the grain towards
    its partner (the partner's centre, axially wrapped in a periodic drum; the cylinder's
    outward radial direction; −z and +z for the plates). A grain pair adds the opposite
    force to j. Returns (count (N,) int32, force (N, 3) float64; None with forces=False)."""
    pos = np.asarray(positions, dtype=np.float64)
    n = len(pos)
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 10)
    count = np.zeros(n, np.int32)
    force = np.zeros((n, 3))
    if not len(rows):
        return count, (force if forces else None)
    i = rows[:, 0].astype(np.intp)
    j = rows[:, 1].astype(np.intp)
    if not forces:
        jp = j[j >= 0]
        return (np.bincount(i, minlength=n) + np.bincount(jp, minlength=n)).astype(np.int32), None
    fn, ft = rows[:, 2], rows[:, 3:6]
    nrm = np.zeros((len(rows), 3))
    pair = j >= 0
    d = pos[j[pair]] - pos[i[pair]]
    if periodic:
        d[:, 2] -= L * np.round(d[:, 2] / L)
    nrm[pair] = d / np.linalg.norm(d, axis=1)[:, None]
    cyl = j == -1
    rho = np.hypot(pos[i[cyl], 0], pos[i[cyl], 1])
    nrm[cyl, 0], nrm[cyl, 1] = pos[i[cyl], 0] / rho, pos[i[cyl], 1] / rho
    nrm[j == -2, 2] = -1.0
    nrm[j == -3, 2] = 1.0
    f = ft - fn[:, None] * nrm
    jp = j[pair]
    count = (np.bincount(i, minlength=n) + np.bincount(jp, minlength=n)).astype(np.int32)
    for c in range(3):
        force[:, c] = np.bincount(i, weights=f[:, c], minlength=n) - np.bincount(jp, weights=f[pair, c], minlength=n)
    return count, force
