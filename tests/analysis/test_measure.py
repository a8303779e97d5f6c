"""Measurements (docs/physics.md, measurements) and run-folder writers against analytic geometry (no simulation)."""
import base64
import csv
import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from drumdem import measure, output
from drumdem.fit import PROFILE_COLUMNS, read_profile_csv
from drumdem.measure import FlowField, FreeSurfaceProfile

d = 0.008
R = 20 * d
L = 5 * d


def lattice_below(a, b, spacing, R=R, L=L, zs=None):
    """Points of a square lattice (in x–y, several z layers) inside the disc and on or below
    the plane y = a x + b; x and y at cell-symmetric offsets (k + 1/2) spacing − R."""
    g = -R + (np.arange(int(round(2 * R / spacing))) + 0.5) * spacing
    X, Y = np.meshgrid(g, g, indexing="ij")
    keep = (X**2 + Y**2 <= (R - spacing) ** 2) & (Y <= a * X + b)
    X, Y = X[keep], Y[keep]
    zs = np.array([0.5 * L]) if zs is None else np.asarray(zs)
    pts = np.column_stack([np.repeat(X, zs.size), np.repeat(Y, zs.size), np.tile(zs, X.size)])
    return pts


# --------------------------------------------------------------------------------------------
# surface profile
def test_flat_bed_profile_is_plane_plus_top_radius():
    a, b, r = 0.3, 0.01, 0.4 * d
    rng = np.random.default_rng(1)
    # random centres below the plane, dense enough that every bin has grains near the top;
    # plus one grain exactly on the plane at every bin centre and slice
    n = 60000
    pts = np.column_stack([rng.uniform(-R, R, n), rng.uniform(-R, R, n), rng.uniform(0, L, n)])
    pts = pts[(pts[:, 0] ** 2 + pts[:, 1] ** 2 <= R**2) & (pts[:, 1] <= a * pts[:, 0] + b)]
    prof = FreeSurfaceProfile(R, L, d)
    xc = prof.x
    zc = prof.z
    top = np.array([[x, a * x + b, z] for x in xc for z in zc if x * x + (a * x + b) ** 2 < R**2])
    pts = np.vstack([pts, top])
    prof.compute(pts, np.full(len(pts), r))
    inside = np.abs(xc) < 0.8 * R
    expected = a * xc + b + r
    # the top grain sits at the bin centre; a random one can be higher by at most a Δx/2 slope
    err = prof.y[inside] - expected[inside]
    assert np.all(err >= -1e-12)
    assert np.all(err <= a * prof.bin_width / 2 + 1e-12)
    assert prof.n_frames == 1 and np.all(prof.n[inside] == 1)
    assert np.all(np.isnan(prof.y_std))  # ddof = 1: undefined from one frame


def test_bins_and_slices_geometry():
    prof = FreeSurfaceProfile(R, L, d, 1.1 * d)
    assert prof.x.size == 40 and prof.z.size == round(L / (1.1 * d))
    assert prof.bin_width == pytest.approx(2 * R / 40)
    assert prof.x[0] == pytest.approx(-R + d / 2) and prof.x[-1] == pytest.approx(R - d / 2)
    assert FreeSurfaceProfile(R, 0.1 * d, d).z.size == 1  # max(1, round(L/w))


def test_slice_max_averaged_versus_side_view_max():
    # one bin (x = bin centre), five slices with tops at known heights: slice profile is
    # their mean, side view the highest; y_surf(x, z) resolves them
    prof = FreeSurfaceProfile(R, L, d, d)
    x0 = prof.x[25]
    tops = np.array([0.010, 0.012, 0.020, 0.011, 0.013])
    r = np.full(10, 0.003)
    pts = []
    for s, (zc, t) in enumerate(zip(prof.z, tops)):
        pts.append([x0, t - 0.003, zc])          # the top grain of the slice
        pts.append([x0 + 0.3 * d, t - 0.01, zc + 0.4 * d])  # a lower one, same bin and slice
    prof.compute(np.array(pts), r)
    assert prof.y[25] == pytest.approx(tops.mean())
    assert prof.side_y[25] == pytest.approx(tops.max())
    np.testing.assert_allclose(prof.y_xz[25], tops)
    assert np.isnan(prof.y[24]) and prof.n[24] == 0 and prof.side_n[24] == 0
    assert np.all(prof.n_xz[25] == 1) and prof.n_xz.shape == (40, 5)


def test_empty_slice_is_skipped_in_the_slice_average():
    prof = FreeSurfaceProfile(R, L, d, d)
    x0 = prof.x[10]
    pts = np.array([[x0, 0.0, prof.z[0]], [x0, 0.01, prof.z[3]]])
    prof.compute(pts, np.array([0.001, 0.001]))
    assert prof.y[10] == pytest.approx(0.006)  # mean of 0.001 and 0.011 over the 2 slices
    assert np.isnan(prof.y_xz[10, 1])


def test_two_frames_mean_std_count_exact():
    prof = FreeSurfaceProfile(R, L, d)
    h1, h2 = 0.02, 0.035
    xs = prof.x
    zs = prof.z
    X, Z = np.meshgrid(xs, zs, indexing="ij")

    def frame(h):
        return np.column_stack([X.ravel(), np.full(X.size, h), Z.ravel()])

    r = np.full(X.size, 0.002)
    prof.accumulate(frame(h1), r)
    prof.accumulate(frame(h2), r)
    assert prof.n_frames == 2
    np.testing.assert_allclose(prof.y, (h1 + h2) / 2 + 0.002)
    # sample std, ddof = 1: |h1 − h2|/sqrt(2)  (ddof = 0 would give |h1 − h2|/2)
    np.testing.assert_allclose(prof.y_std, abs(h1 - h2) / math.sqrt(2), rtol=1e-9)
    np.testing.assert_allclose(prof.side_y_std, abs(h1 - h2) / math.sqrt(2), rtol=1e-9)
    assert np.all(prof.n == 2) and np.all(prof.n_xz == 2)
    cnt, s, s2 = prof.sums("slice")
    np.testing.assert_allclose(s, h1 + h2 + 0.004)
    # merge = the same frames accumulated in one object
    a = FreeSurfaceProfile(R, L, d).compute(frame(h1), r)
    b = FreeSurfaceProfile(R, L, d).compute(frame(h2), r)
    np.testing.assert_allclose(a.merge(b).y_std, prof.y_std)
    # compute() resets, accumulate() adds
    prof.compute(frame(h1), r)
    assert prof.n_frames == 1 and np.all(prof.n == 1)


def test_periodic_wraps_z():
    prof = FreeSurfaceProfile(R, L, d, d, periodic=True)
    x0 = prof.x[5]
    pts = np.array([[x0, 0.0, -0.5 * d], [x0, 0.001, L + 1.5 * d]])
    prof.compute(pts, np.array([0.001, 0.001]))
    assert prof.n_xz[5, 4] == 1 and prof.n_xz[5, 1] == 1  # −d/2 → last slice, L+1.5d → 2nd


def test_results_raise_before_compute_and_bad_config_raises():
    prof = FreeSurfaceProfile(R, L)
    with pytest.raises(AttributeError):
        prof.y
    with pytest.raises(ValueError):
        FreeSurfaceProfile(-1.0, L)
    with pytest.raises(ValueError):
        FlowField(R, L, 0.0)
    with pytest.raises(ValueError):
        prof.compute(np.zeros((3, 2)), np.zeros(3))


def test_ignores_grains_outside_and_nonfinite():
    prof = FreeSurfaceProfile(R, L)
    pts = np.array([[2 * R, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, np.nan, 0.0], [0.001, 0.0, 0.0]])
    prof.compute(pts, np.full(4, 0.001))
    assert prof.n.sum() == 1


def test_large_frame_in_chunks():
    # a frame of several chunks (parallel part of the C++ loop): order-independent maxima,
    # every grain counted once, sums exact
    rng = np.random.default_rng(3)
    n = 50000
    p = np.column_stack([rng.uniform(-R, R, n), rng.uniform(-R, R, n), rng.uniform(0, L, n)])
    r = rng.uniform(0.3 * d, 0.5 * d, n)
    v = rng.normal(size=(n, 3))
    one = FreeSurfaceProfile(R, L).compute(p, r)
    np.testing.assert_array_equal(one.side_y, FreeSurfaceProfile(R, L).compute(p[::-1], r[::-1]).side_y)
    f = FlowField(R, L).compute(p, r, v)
    assert f.count.sum() == n
    np.testing.assert_allclose(np.nansum(f.vx * f.count), v[:, 0].sum(), rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------------------------
# velocity field
def test_rigid_rotation_recovered():
    omega = 0.4
    pts = lattice_below(0.0, 10.0, d / 4, zs=[0.5 * d, 2.5 * d])  # a full disc
    v = np.column_stack([-omega * pts[:, 1], omega * pts[:, 0], np.zeros(len(pts))])
    f = FlowField(R, L, d).compute(pts, np.full(len(pts), 0.4 * d), v)
    X, Y = np.meshgrid(f.x, f.y)  # (ny, nx), as the field
    full = f.count == f.count.max()
    assert full.sum() > 500
    # full cells: the grain centroid is the cell centre, so the mean is Ω ẑ × centre exactly
    np.testing.assert_allclose(f.vx[full], -omega * Y[full], atol=1e-12)
    np.testing.assert_allclose(f.vy[full], omega * X[full], atol=1e-12)
    some = f.count > 0
    assert np.all(np.abs(f.vx[some] + omega * Y[some]) <= omega * f.cell_size)
    assert np.all(np.abs(f.vy[some] - omega * X[some]) <= omega * f.cell_size)
    # std over the 16 lattice points × 2 layers of a full cell: exact, ddof = 1
    offs = (np.arange(4) + 0.5) * d / 4 - d / 2
    expect = omega * np.std(np.repeat(offs, 8), ddof=1)
    np.testing.assert_allclose(f.vy_std[full], expect, rtol=1e-6)
    # accumulating the same frame twice doubles counts, keeps the means
    f2 = FlowField(R, L, d).accumulate(pts, np.full(len(pts), 0.4 * d), v)
    f2.accumulate(pts, np.full(len(pts), 0.4 * d), v)
    assert np.array_equal(f2.count, 2 * f.count)
    np.testing.assert_allclose(f2.vx[some], f.vx[some])
    # bilinear sampling of a linear field is exact between full cells
    qx, qy = np.array([0.01, -0.03]), np.array([0.02, 0.05])
    svx, svy = f.sample(qx, qy)
    np.testing.assert_allclose(svx, -omega * qy, atol=1e-12)
    np.testing.assert_allclose(svy, omega * qx, atol=1e-12)


def test_solid_fraction():
    pts = lattice_below(0.0, 10.0, d / 2)
    r = 0.2 * d
    f = FlowField(R, L, d).compute(pts, np.full(len(pts), r), np.zeros_like(pts))
    full = f.count == 4
    np.testing.assert_allclose(f.solid_fraction[full], 4 * (4 / 3 * np.pi * r**3) / (d * d * L))


# --------------------------------------------------------------------------------------------
# derived quantities
def shear_layer(a, b, h0, gamma, omega=None, spacing=d / 4):
    """A bed below y = a x + b with top grains of radius r, downslope velocity
    u = γ̇ (h0 − s), s the depth below the surface y_top (the plane + r) along the normal."""
    r = 0.4 * d
    pts = lattice_below(a, b, spacing, zs=[0.5 * L])
    phi = math.atan(a)
    n = np.array([-math.sin(phi), math.cos(phi)])
    t = -np.array([math.cos(phi), math.sin(phi)])
    # signed distance below the grain-top plane y = a x + b + r
    s = ((np.array([0.0, b + r]) - pts[:, :2]) @ n)
    u = gamma * (h0 - s)
    v = np.zeros_like(pts)
    v[:, :2] = u[:, None] * t[None, :]
    return pts, np.full(len(pts), r), v


def test_local_slope_of_a_parabola():
    x = np.linspace(-1, 1, 41)
    y = 0.5 * x**2 + 0.2 * x
    np.testing.assert_allclose(measure.local_slope(x, y, 3)[1:-1], (x + 0.2)[1:-1], atol=1e-12)
    np.testing.assert_allclose(measure.local_slope(x, y, 5)[2:-2], (x + 0.2)[2:-2], atol=1e-12)
    with pytest.raises(ValueError):
        measure.local_slope(x, y, 4)


def test_flowing_layer_thickness_and_shear_rate():
    a, b, h0, gamma = 0.4, 0.0, 5 * d, 30.0
    pts, r, v = shear_layer(a, b, h0, gamma)
    prof = FreeSurfaceProfile(R, L, d).compute(pts, r)
    field = FlowField(R, L, d).compute(pts, r, v)
    layer = measure.flowing_layer(field, prof.x, prof.y, min_count=1)
    mid = np.abs(prof.x) < 0.5 * R
    np.testing.assert_allclose(layer.tan_phi[mid], a, atol=0.03)  # lattice staircase
    # bin discretisation of the top (≤ a Δx/2 in height) and the lattice: within d/2
    np.testing.assert_allclose(layer.h[mid], h0, atol=0.5 * d)
    assert np.nanmedian(np.abs(layer.h[mid] - h0)) < 0.25 * d
    np.testing.assert_allclose(layer.shear_rate[mid], gamma, rtol=0.1)
    np.testing.assert_allclose(layer.h_over_L[mid], layer.h[mid] / L)
    # rigid rotation: u = Ω (Q·n) is upslope wherever the surface lies below the line through
    # the axis parallel to it; a surface 3d below that line has no layer at all (NaN)
    omega = 0.4
    vrot = np.column_stack([-omega * pts[:, 1], omega * pts[:, 0], 0 * pts[:, 0]])
    rot = measure.flowing_layer(FlowField(R, L, d).compute(pts, r, vrot), prof.x,
                                prof.y - 3 * d, min_count=1)
    assert np.all(np.isnan(rot.h[mid]))
    assert np.all(rot.surface_velocity[mid] < 0)


def test_flowing_layer_on_rotation_plus_layer_of_known_thickness():
    # the drum's own picture: solid rotation below, a linear layer of thickness h0 on top,
    # surface through the origin, so u = −Ω s in the bed and u crosses zero at h0
    a, h0, omega = 0.5, 4 * d, 0.4
    pts, r, v = shear_layer(a, 0.0, h0, omega * 2.0)  # γ̇ in the layer: 2Ω
    phi = math.atan(a)
    n = np.array([-math.sin(phi), math.cos(phi)])
    s = (np.array([0.0, r[0]]) - pts[:, :2]) @ n
    below = s > h0
    v[below, 0] = -omega * pts[below, 1]
    v[below, 1] = omega * pts[below, 0]
    prof = FreeSurfaceProfile(R, L, d).compute(pts, r)
    layer = FlowField(R, L, d).compute(pts, r, v).layer(prof.x, prof.y, min_count=1)
    mid = np.abs(prof.x) < 0.4 * R
    np.testing.assert_allclose(layer.h[mid], h0, atol=0.5 * d)


def test_eq1_fit_recovers_known_coefficients():
    rng = np.random.default_rng(7)
    mu_i, mu_w = 0.35, 0.6
    q = rng.uniform(0.05, 1.2, 40)
    fit = measure.fit_eq1(mu_i + mu_w * q, q)
    assert fit.mu_i == pytest.approx(mu_i, abs=1e-12)
    assert fit.mu_w == pytest.approx(mu_w, abs=1e-12)
    assert fit.mu_i_error < 1e-10 and fit.n == 40
    noisy = measure.fit_eq1(mu_i + mu_w * q + rng.normal(0, 0.01, q.size), q)
    assert abs(noisy.mu_w - mu_w) < 4 * noisy.mu_w_error
    assert abs(noisy.mu_i - mu_i) < 4 * noisy.mu_i_error
    sq = np.sqrt(((q - q.mean()) ** 2).sum())
    assert 0.5 * 0.01 / sq < noisy.mu_w_error < 2 * 0.01 / sq  # σ/sqrt(Σ(q − q̄)²)
    with pytest.raises(ValueError):
        measure.fit_eq1([0.3], [0.1])
    with pytest.raises(ValueError):
        measure.fit_eq1([0.3, 0.4], [0.1, 0.1])
    assert fit.unphysical is None and "unphysical" not in fit.as_dict()


def test_eq1_fit_says_unphysical_beside_a_negative_coefficient():
    q = np.linspace(0.1, 1.0, 12)
    fit = measure.fit_eq1(0.6 - 0.2 * q, q)           # the slope falls as the layer thickens
    assert fit.mu_w == pytest.approx(-0.2)
    assert fit.unphysical.startswith("unphysical (mu_w = -0.2 < 0)")
    assert fit.as_dict()["unphysical"] == fit.unphysical


def test_eq1_pairs_select_well_defined_bins():
    x = np.linspace(-R + d / 2, R - d / 2, 40)
    h = np.full(40, 3 * d)
    h[5] = np.nan
    h[20] = 0.5 * d          # too thin
    tan_phi = 0.3 + 0.5 * h / L
    gamma = np.full(40, 20.0)
    layer = measure.FlowingLayer(x=x, y_surf=0.3 * x, tan_phi=tan_phi, phi=np.arctan(tan_phi),
                                 h=h, h_over_L=h / L, shear_rate=gamma,
                                 surface_velocity=gamma * h, L=L, cell_size=d)
    t, q, xs = measure.eq1_pairs(layer, x_max=0.8)
    assert np.all(np.abs(xs) <= 0.8 * R)
    assert 20 not in np.searchsorted(x, xs) and xs.size == np.sum(np.abs(x) <= 0.8 * R) - 2  # h[5] NaN, h[20] thin
    np.testing.assert_allclose(t, 0.3 + 0.5 * q)


def test_measured_fill_fraction_of_a_half_disc():
    # bed below y = 0 (a flat half fill), grains on a lattice reaching y_top = 0
    sp = d / 2
    r = sp / 2
    pts = lattice_below(0.0, -r, sp, zs=[L / 2])
    ff = measure.measured_fill_fraction(pts, np.full(len(pts), r), R, L)
    assert ff.value == pytest.approx(0.5, abs=0.02)
    # a tilted plane through the centre is still half
    pts = lattice_below(0.3, -r, sp, zs=[L / 2])
    ff = measure.measured_fill_fraction(pts, np.full(len(pts), r), R, L)
    assert ff.value == pytest.approx(0.5, abs=0.03)
    vol = len(pts) * 4 / 3 * np.pi * r**3
    assert ff.from_volume == pytest.approx(vol / (0.6 * np.pi * R**2 * L))
    assert ff.solid_fraction == pytest.approx(vol / (ff.value * np.pi * R**2 * L))


# --------------------------------------------------------------------------------------------
# writers
@pytest.fixture
def computed(tmp_path):
    pts, r, v = shear_layer(0.4, 0.0, 4 * d, 20.0, spacing=d / 2)
    prof = FreeSurfaceProfile(R, L, d).accumulate(pts, r)
    prof.accumulate(pts + [0, 0.001, 0], r)
    field = FlowField(R, L, d).compute(pts, r, v)
    layer = field.layer(prof.x, prof.y, min_count=1)
    return pts, r, v, prof, field, layer


def no_temp_files(folder):
    return [f for f in os.listdir(folder) if f.endswith(".tmp")] == []


def test_profile_csv_roundtrip(tmp_path, computed):
    *_, prof, field, layer = computed
    path = tmp_path / "profile.csv"
    output.write_profile_csv(path, prof)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(output.PROFILE_CSV_COLUMNS)
    assert tuple(rows[0][:4]) == PROFILE_COLUMNS  # what the fitter reads
    assert len(rows) == 1 + prof.x.size
    data = np.array([[float(v) for v in row] for row in rows[1:]])
    np.testing.assert_allclose(data[:, 0], prof.x / R, rtol=1e-9)
    np.testing.assert_allclose(data[:, 1], prof.y / R, rtol=1e-9, equal_nan=True)
    np.testing.assert_array_equal(data[:, 3], prof.n)
    empty = prof.n == 0
    assert np.all(np.isnan(data[empty, 1]))
    back = read_profile_csv(str(path))
    assert back.x.size == np.sum(prof.n > 0)
    pd = prof.profile_data()
    np.testing.assert_allclose(back.y, pd.y, rtol=1e-9)
    np.testing.assert_allclose(back.sigma, pd.sigma, rtol=1e-9)
    assert no_temp_files(tmp_path)


def test_surface_xz_and_flow_csv(tmp_path, computed):
    *_, prof, field, layer = computed
    output.write_surface_xz_csv(tmp_path / "surface_xz.csv", prof)
    with open(tmp_path / "surface_xz.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0].keys()) == list(output.SURFACE_XZ_CSV_COLUMNS)
    assert len(rows) == prof.x.size * prof.z.size
    written = output.write_flow_csv(tmp_path / "flow.csv", field, layer)
    assert [os.path.basename(p) for p in written] == ["flow.csv", "flow_layer.csv"]
    with open(tmp_path / "flow.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0].keys()) == list(output.FLOW_CSV_COLUMNS)
    assert len(rows) == field.count.size
    assert sum(int(r_["count"]) for r_ in rows) == field.count.sum()
    with open(tmp_path / "flow_layer.csv", newline="") as f:
        lrows = list(csv.DictReader(f))
    assert list(lrows[0].keys()) == list(output.LAYER_CSV_COLUMNS)
    hs = np.array([float(r_["h"]) for r_ in lrows])
    np.testing.assert_allclose(hs, layer.h, rtol=1e-9, equal_nan=True)
    assert no_temp_files(tmp_path)


def _read_array(da):
    vtype = da.get("type")
    dt = {"Float64": "<f8", "Float32": "<f4", "Int32": "<i4", "Int64": "<i8", "UInt8": "u1"}[vtype]
    if da.get("format") == "binary":
        raw = base64.b64decode(da.text.strip())
        nbytes = int(np.frombuffer(raw[:4], "<u4")[0])
        assert nbytes == len(raw) - 4
        return np.frombuffer(raw[4:], dt)
    return np.array(da.text.split(), dtype=dt)


@pytest.mark.parametrize("binary", [True, False])
def test_vtu_parses_back(tmp_path, computed, binary):
    pts, r, v, *_ = computed
    kinds = (np.arange(len(pts)) % 2).astype(np.int32)
    ids = np.arange(len(pts))[::-1]
    path = tmp_path / "grains_000.vtu"
    output.write_vtu(path, pts, r, v, kinds, ids, binary=binary, writer="xml")  # our writer, read by ElementTree (VTK's: test_snapshots)
    root = ET.parse(path).getroot()
    assert root.get("type") == "UnstructuredGrid"
    piece = root.find("UnstructuredGrid/Piece")
    assert int(piece.get("NumberOfPoints")) == len(pts) == int(piece.get("NumberOfCells"))
    arrays = {da.get("Name"): da for da in piece.iter("DataArray")}
    assert {"radius", "diameter", "velocity", "speed", "kind", "id", "Points",
            "connectivity", "offsets", "types"} <= set(arrays)
    np.testing.assert_allclose(_read_array(arrays["Points"]).reshape(-1, 3), pts, rtol=1e-9)
    np.testing.assert_allclose(_read_array(arrays["diameter"]), 2 * r, rtol=1e-9)
    np.testing.assert_allclose(_read_array(arrays["speed"]), np.linalg.norm(v, axis=1), rtol=1e-9,
                               atol=1e-15)
    np.testing.assert_array_equal(_read_array(arrays["id"]), ids)
    np.testing.assert_array_equal(_read_array(arrays["types"]), 1)
    assert arrays["velocity"].get("NumberOfComponents") == "3"
    assert no_temp_files(tmp_path)


def test_drum_vtu_and_pvd(tmp_path):
    n = 16
    output.write_drum_vtu(tmp_path / "drum_000.vtu", R, L, angle=0.3, n_segments=n, writer="xml")
    piece = ET.parse(tmp_path / "drum_000.vtu").getroot().find("UnstructuredGrid/Piece")
    assert piece.get("NumberOfPoints") == str(2 * n) and piece.get("NumberOfCells") == str(n + 2)
    arrays = {da.get("Name"): da for da in piece.iter("DataArray")}
    p = _read_array(arrays["Points"]).reshape(-1, 3)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), R)
    assert math.atan2(p[0, 1], p[0, 0]) == pytest.approx(0.3)
    off = _read_array(arrays["offsets"])
    assert off[-1] == 4 * n + 2 * n == _read_array(arrays["connectivity"]).size
    np.testing.assert_array_equal(_read_array(arrays["part"]), [0] * n + [1, 2])
    output.write_pvd(tmp_path / "grains.pvd", [(0.0, "grains_000.vtu"), (0.5, "grains_001.vtu")])
    sets = ET.parse(tmp_path / "grains.pvd").getroot().findall("Collection/DataSet")
    assert [(float(s.get("timestep")), s.get("file")) for s in sets] == \
        [(0.0, "grains_000.vtu"), (0.5, "grains_001.vtu")]
    assert no_temp_files(tmp_path)


def test_pngs(tmp_path, computed):
    pts, r, v, prof, *_ = computed
    output.side_view_png(tmp_path / "side.png", pts, r, v, R, profile=prof, title="test")
    output.side_view_png(tmp_path / "side_slab.png", pts, r, v, R, slab=(0, d))
    output.profile_png(tmp_path / "profile.png", prof, model_curve=(prof.x / R, 0.4 * prof.x / R))
    for name in ("side.png", "side_slab.png", "profile.png"):
        with open(tmp_path / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert no_temp_files(tmp_path)


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    path = tmp_path / "out.csv"
    output.write_pvd(path, [(0.0, "a.vtu")])
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with output.atomic_open(path) as f:
            f.write("half a fi")
            raise RuntimeError("crash mid-write")
    assert path.read_bytes() == before  # the old complete file, untouched
    assert no_temp_files(tmp_path)
    with pytest.raises(RuntimeError):
        with output.atomic_open(tmp_path / "new.csv") as f:
            f.write("x")
            raise RuntimeError
    assert not (tmp_path / "new.csv").exists() and no_temp_files(tmp_path)
    # while writing, the final name does not exist yet
    with output.atomic_open(tmp_path / "late.csv") as f:
        f.write("a,b\n")
        assert not (tmp_path / "late.csv").exists()
    assert (tmp_path / "late.csv").read_text() == "a,b\n"


def test_summary_flags_an_old_run_record_of_a_negative_eq1_fit():
    # a run.json written before the flag existed carries the numbers only
    from drumdem.study.summary import _eq1_record
    old = {"mu_i": 1.1, "mu_w": -0.37, "mu_i_error": 0.1, "mu_w_error": 0.08, "n": 31, "rms_residual": 0.2}
    assert _eq1_record(old)["unphysical"].startswith("unphysical (mu_w = -0.37 < 0)")
    good = {**old, "mu_w": 0.37}
    assert "unphysical" not in _eq1_record(good)
    assert _eq1_record(None) is None and _eq1_record({"error": "x"}) == {"error": "x"}
