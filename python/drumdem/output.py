"""Writers of a run folder (docs/run_folder.md): profile and flow CSVs, ParaView snapshots, pictures.

Every writer is atomic: it writes a temporary file in the destination's directory
(``.<name>.<random>.tmp``), flushes and fsyncs it, then ``os.replace``s it onto the final
name (and fsyncs the directory where the platform allows). A reader therefore sees either
no file, the previous complete file or the new complete file, never a half-written one; on
an error the temporary file is removed.

Conventions: lengths in metres unless the column says ``_over_R``/``_over_L``; velocities in
m/s; NaN (written ``nan``) where a bin or cell is empty; CSVs are plain (one header line,
no comments).
"""
from __future__ import annotations

import base64
import io
import math
import os
import xml.sax.saxutils as _sax

import numpy as np

from .fileio import atomic_open, atomic_path, current_umask  # noqa: F401 (re-exported)
from .fileio import fmt_number as _num
from .fileio import write_rows
from .profile_csv import PROFILE_CSV_COLUMNS, write_profile_csv  # noqa: F401 (the run folder's writers)

__all__ = ["atomic_open", "PROFILE_CSV_COLUMNS", "SURFACE_XZ_CSV_COLUMNS", "FLOW_CSV_COLUMNS",
           "LAYER_CSV_COLUMNS", "write_profile_csv", "write_surface_xz_csv", "write_flow_csv",
           "write_vtu", "write_drum_vtu", "write_pvd", "side_view_png", "profile_png",
           "GRAIN_ARRAYS", "SNAPSHOT_FIELDS", "DRUM_ARRAYS", "vtk_available",
           "steady_state_png", "current_umask"]

SURFACE_XZ_CSV_COLUMNS = ("x_over_R", "z_over_L", "y_over_R", "y_std_over_R", "n_samples")
FLOW_CSV_COLUMNS = ("x_over_R", "y_over_R", "vx", "vy", "vx_std", "vy_std", "count",
                    "solid_fraction")
LAYER_CSV_COLUMNS = ("x_over_R", "y_surf_over_R", "phi", "tan_phi", "h", "h_over_L",
                     "shear_rate", "surface_velocity")


_write_rows = write_rows


def write_surface_xz_csv(path, profile):
    """The axially resolved surface y_surf(x, z), long format, one row per (bin, slice),
    columns SURFACE_XZ_CSV_COLUMNS (x/R, z/L of the slice centre, mean y/R, std/R, count)."""
    R, L = profile.R, profile.L
    x, z = profile.x / R, profile.z / L
    y, s, n = profile.y_xz / R, profile.y_xz_std / R, profile.n_xz
    rows = ((x[i], z[j], y[i, j], s[i, j], int(n[i, j]))
            for i in range(x.size) for j in range(z.size))
    _write_rows(path, SURFACE_XZ_CSV_COLUMNS, rows)


def write_series_csv(path, series, keys, period):
    """The per-sample time series of a run since the drum started (transient included):
    time [s], time in rotations, then the frame metrics ``keys[1:]`` (surface shape of the
    sample's slice profile, bed rotation rate [rad/s])."""
    series = np.asarray(series, dtype=float).reshape(-1, len(keys))
    cols = ("t", "rotations") + tuple(keys[1:])
    rows = ((r[0], r[0] / period, *r[1:]) for r in series)
    _write_rows(path, cols, rows)


def write_flow_csv(path, field, derived=None, layer_path=None):
    """The averaged velocity field, one row per cell: FLOW_CSV_COLUMNS (cell centre x/R,
    y/R, mean vx, vy [m/s], their std (ddof = 1), grain-samples, solid fraction).

    With ``derived`` (a :class:`drumdem.measure.FlowingLayer`), also the per-x flow
    quantities in a second file (default: ``<stem>_layer.csv`` beside ``path``), columns
    LAYER_CSV_COLUMNS: x/R, y_surf/R, φ [rad], tan φ, h [m], h/L, shear rate [1/s],
    surface velocity [m/s]. Returns the list of paths written."""
    R = field.R
    xs, ys = field.x / R, field.y / R
    vx, vy, sx, sy = field.vx, field.vy, field.vx_std, field.vy_std
    cnt, phi = field.count, field.solid_fraction
    rows = ((xs[i], ys[j], vx[j, i], vy[j, i], sx[j, i], sy[j, i], int(cnt[j, i]), phi[j, i])
            for j in range(ys.size) for i in range(xs.size))
    _write_rows(path, FLOW_CSV_COLUMNS, rows)
    written = [os.fspath(path)]
    if derived is not None:
        if layer_path is None:
            stem, ext = os.path.splitext(os.fspath(path))
            layer_path = stem + "_layer" + (ext or ".csv")
        d = derived
        _write_rows(layer_path, LAYER_CSV_COLUMNS,
                    zip(d.x / R, d.y_surf / R, d.phi, d.tan_phi, d.h, d.h_over_L,
                        d.shear_rate, d.surface_velocity))
        written.append(os.fspath(layer_path))
    return written


# --------------------------------------------------------------------------------------------
# VTK XML (UnstructuredGrid, PolyData-free): ParaView opens these directly.
_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
              np.dtype(np.int32): "Int32", np.dtype(np.int64): "Int64",
              np.dtype(np.uint8): "UInt8"}
VTK_VERTEX, VTK_POLYGON, VTK_QUAD = 1, 7, 9

# The arrays of the snapshots (docs/run_folder.md, Snapshots, is generated from these):
# name, unit, meaning. Point data of snapshots/grains_NNNN.vtu, in this order; the last four
# are written when the engine gives them (angular velocity and contacts: the native engine;
# angular velocity: YADE and LAMMPS too; mass: from the config's density otherwise).
GRAIN_ARRAYS = (
    ("radius", "m", "grain radius"),
    ("diameter", "m", "grain diameter (the Glyph filter's scale array)"),
    ("velocity", "m/s", "velocity (3 components)"),
    ("speed", "m/s", "\\|velocity\\|"),
    ("kind", "–", "0: d grain, 1: small grain (Int32)"),
    ("id", "–", "grain index (Int64), the order of every per-grain array of the engine"),
    ("angular_velocity", "rad/s", "angular velocity ω (3 components)"),
    ("mass", "kg", "grain mass"),
    ("contact_count", "–", "touching contacts of the grain (Int32): grains and walls (cylinder, plates) "
                           "with a positive overlap; native engine only"),
    ("contact_force", "N", "net contact force on the grain (3 components), grains and walls: the force "
                           "the last step integrated minus gravity (its dashpots saw velocity Verlet's "
                           "half-step velocities), i.e. Σ over its contacts of −F_n n + F_t with n towards "
                           "the partner; at rest it balances −m g; native engine only"),
)
# Field data of every snapshot .vtu (grains and drum): one value each. ``TimeValue`` is the
# name VTK's XML readers (and ParaView opening a .vtu series without the .pvd) take as the
# data set's time.
SNAPSHOT_FIELDS = (
    ("TimeValue", "s", "simulated time of the snapshot (the engine's clock, from the start of the fill)"),
    ("drum_angle", "rad", "drum angle Ω (t − t_start) since the rotation started"),
    ("rotations", "–", "drum_angle / 2π"),
    ("sample", "–", "index of the rotating phase's sample (0: the first; the window starts at "
                    "transient_rotations × samples_per_rotation)"),
)
DRUM_ARRAYS = (
    ("theta0", "rad", "point data: the material angle of each vertex (so the rotation shows when coloured by it)"),
    ("part", "–", "cell data: 0 cylinder, 1 plate z = 0, 2 plate z = L"),
)
VTK_COMPRESSION = "zlib"   # the VTK writer's compressor for binary snapshots (measured: README, ParaView snapshots)


def _data_array(name, data, binary, components=1, tuples=False):
    data = np.ascontiguousarray(data)
    if data.dtype.byteorder == ">":
        data = data.astype(data.dtype.newbyteorder("<"))
    vtype = _VTK_TYPES[np.dtype(data.dtype.type)]
    extra = f' NumberOfTuples="{data.size // components}"' if tuples else ""
    head = (f'<DataArray type="{vtype}" Name="{_sax.escape(name)}" '
            f'NumberOfComponents="{components}"{extra} format="{"binary" if binary else "ascii"}">')
    if binary:
        # inline binary, uncompressed: base64 of (UInt32 byte count + raw little-endian data)
        raw = data.tobytes()
        body = base64.b64encode(np.uint32(len(raw)).tobytes() + raw).decode("ascii")
    else:
        flat = data.reshape(-1)
        if data.dtype.kind == "f":
            body = " ".join(_num(v) for v in flat)
        else:
            body = " ".join(str(int(v)) for v in flat)
    return f"{head}\n{body}\n</DataArray>\n"


def _field_arrays(field):
    """Field data as (name, 1-element array): floats as Float64, integers as Int64."""
    out = []
    for name, v in (field or {}).items():
        a = np.asarray([v])
        out.append((name, a.astype(np.int64 if a.dtype.kind in "iub" else np.float64)))
    return out


def _vtu_document(points, cells_conn, cells_offsets, cells_types, point_data, cell_data,
                  binary, field_data=()):
    out = io.StringIO()
    out.write('<?xml version="1.0"?>\n')
    out.write('<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian">\n'
              '<UnstructuredGrid>\n')
    if field_data:
        out.write("<FieldData>\n")
        for name, arr in field_data:
            out.write(_data_array(name, arr, binary, tuples=True))
        out.write("</FieldData>\n")
    out.write(f'<Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(cells_types)}">\n')
    out.write("<PointData>\n")
    for name, arr in point_data:
        arr = np.asarray(arr)
        out.write(_data_array(name, arr, binary, arr.shape[1] if arr.ndim == 2 else 1))
    out.write("</PointData>\n<CellData>\n")
    for name, arr in cell_data:
        out.write(_data_array(name, np.asarray(arr), binary))
    out.write("</CellData>\n<Points>\n")
    out.write(_data_array("Points", np.asarray(points, np.float64), binary, 3))
    out.write("</Points>\n<Cells>\n")
    out.write(_data_array("connectivity", np.asarray(cells_conn, np.int64), binary))
    out.write(_data_array("offsets", np.asarray(cells_offsets, np.int64), binary))
    out.write(_data_array("types", np.asarray(cells_types, np.uint8), binary))
    out.write("</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")
    return out.getvalue()


def vtk_available() -> bool:
    """Whether VTK's Python module (Debian: python3-vtk9) imports."""
    try:
        import vtkmodules.vtkIOXML  # noqa: F401
    except ImportError:
        return False
    return True


def _vtk_write(path, points, cells_conn, cells_offsets, cells_types, point_data, cell_data, binary,
               field_data=(), compression=None):
    """The data set written to ``path`` by VTK's own vtkXMLUnstructuredGridWriter: binary =
    appended raw data, compressed (``compression``: zlib, lz4, lzma or none; default
    VTK_COMPRESSION), UInt64 headers; else ASCII. Atomic (atomic_path): VTK writes a
    temporary file (to a file: writing to VTK's output string costs 0.3 s more for a
    38 000-grain snapshot), which is fsynced and renamed."""
    import errno

    from vtkmodules.util import numpy_support as ns
    from vtkmodules.vtkCommonCore import vtkObject, vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkUnstructuredGrid
    from vtkmodules.vtkCommonMisc import vtkErrorCode
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridWriter

    def arr(name, a):
        a = np.ascontiguousarray(a)
        v = ns.numpy_to_vtk(a, deep=True)
        v.SetName(name)
        return v

    g = vtkUnstructuredGrid()
    pts = vtkPoints()
    pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(points, np.float64), deep=True))
    g.SetPoints(pts)
    cells = vtkCellArray()
    offsets = np.concatenate([[0], np.asarray(cells_offsets, np.int64)])
    cells.SetData(ns.numpy_to_vtkIdTypeArray(offsets.astype(ns.ID_TYPE_CODE), deep=True),
                  ns.numpy_to_vtkIdTypeArray(np.asarray(cells_conn).astype(ns.ID_TYPE_CODE), deep=True))
    types = ns.numpy_to_vtk(np.asarray(cells_types, np.uint8), deep=True,
                            array_type=ns.get_vtk_array_type(np.uint8))
    g.SetCells(types, cells)
    for name, a in point_data:
        g.GetPointData().AddArray(arr(name, a))
    for name, a in cell_data:
        g.GetCellData().AddArray(arr(name, a))
    for name, a in field_data:
        g.GetFieldData().AddArray(arr(name, a))
    w = vtkXMLUnstructuredGridWriter()
    w.SetInputData(g)
    w.SetHeaderTypeToUInt64()
    if binary:
        w.SetDataModeToAppended()
        w.EncodeAppendedDataOff()
        comp = (compression or VTK_COMPRESSION).lower()
        {"zlib": w.SetCompressorTypeToZLib, "lz4": w.SetCompressorTypeToLZ4,
         "lzma": w.SetCompressorTypeToLZMA, "none": w.SetCompressorTypeToNone}[comp]()
    else:
        w.SetDataModeToAscii()
    with atomic_path(path) as tmp:
        w.SetFileName(tmp)
        shown = vtkObject.GetGlobalWarningDisplay()
        vtkObject.GlobalWarningDisplayOff()  # VTK's multi-line report: the error below says it in one
        try:
            ok = w.Write()
        finally:
            vtkObject.SetGlobalWarningDisplay(shown)
        code = w.GetErrorCode()
        if ok != 1 or code:
            if code == vtkErrorCode.OutOfDiskSpaceError:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            raise OSError(errno.EIO, f"VTK's XML writer failed ({vtkErrorCode.GetStringFromErrorCode(code)})")


def _write_document(path, writer, binary, compression, *parts, field_data=()):
    if writer is None:
        writer = "vtk" if vtk_available() else "xml"
    if writer == "vtk":
        _vtk_write(path, *parts, binary, field_data=field_data, compression=compression)
    elif writer == "xml":
        doc = _vtu_document(*parts, binary, field_data=field_data)
        with atomic_open(path) as f:
            f.write(doc)
    else:
        raise ValueError(f"writer = {writer!r}: must be 'vtk', 'xml' or None")


def write_vtu(path, positions, radii, velocities, kinds=None, ids=None, *, angular_velocities=None,
              masses=None, contact_count=None, contact_force=None, field=None, binary=True,
              writer=None, compression=None):
    """A grain snapshot for ParaView: VTK XML UnstructuredGrid of vertices, one per grain.

    Point data (GRAIN_ARRAYS): radius [m], diameter [m], velocity [m/s], speed [m/s], kind
    (Int32), id (Int64), and, when given, angular_velocity [rad/s], mass [kg], contact_count
    (Int32), contact_force [N]. ``field``: name → number, written as field data (one value
    each; SNAPSHOT_FIELDS: ``TimeValue`` is the time VTK's readers report). In ParaView:
    Glyph filter, Glyph Type Sphere, Scale Array "diameter", Scale Factor 1 (the default
    sphere glyph has radius 0.5, i.e. diameter 1), colour by speed.

    writer: "vtk" (VTK's vtkXMLUnstructuredGridWriter; binary: appended raw data compressed
    with ``compression``, default zlib), "xml" (this module's own writer; binary: inline
    base64, uncompressed, UInt32 headers) or None (vtk when it imports, else xml).
    binary=False writes ASCII. kinds, ids default to 0 and 0..N−1."""
    p = np.ascontiguousarray(positions, np.float64)
    n = p.shape[0]
    if p.shape != (n, 3):
        raise ValueError(f"positions: expected shape (N, 3), got {p.shape}")
    r = np.ascontiguousarray(radii, np.float64).reshape(n)
    v = np.ascontiguousarray(velocities, np.float64).reshape(n, 3)
    kinds = np.zeros(n, np.int32) if kinds is None else np.asarray(kinds).astype(np.int32).reshape(n)
    ids = np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids).astype(np.int64).reshape(n)
    data = [("radius", r), ("diameter", 2 * r), ("velocity", v),
            ("speed", np.sqrt((v * v).sum(axis=1))), ("kind", kinds), ("id", ids)]
    if angular_velocities is not None:
        data.append(("angular_velocity", np.ascontiguousarray(angular_velocities, np.float64).reshape(n, 3)))
    if masses is not None:
        data.append(("mass", np.ascontiguousarray(masses, np.float64).reshape(n)))
    if contact_count is not None:
        data.append(("contact_count", np.asarray(contact_count).astype(np.int32).reshape(n)))
    if contact_force is not None:
        data.append(("contact_force", np.ascontiguousarray(contact_force, np.float64).reshape(n, 3)))
    _write_document(path, writer, binary, compression, p, np.arange(n), np.arange(1, n + 1),
                    np.full(n, VTK_VERTEX, np.uint8), data, [], field_data=_field_arrays(field))


def write_drum_vtu(path, R, L, angle=0.0, n_segments=128, *, plates=True, binary=True, time=None,
                   writer=None):
    """The drum for ParaView: the cylinder r = R, 0 ≤ z ≤ L as ``n_segments`` quads and (with
    plates) the end plates z = 0 and z = L as two polygons, all rotated by the drum angle
    [rad] about z. Cell data ``part``: 0 cylinder, 1 plate z = 0, 2 plate z = L. Point data
    ``theta0``: the material angle of each vertex (angle − drum angle), so the rotation shows
    when coloured by it. Field data: ``TimeValue`` [s] when ``time`` is given, and
    ``drum_angle``. ``writer``, ``binary``: as write_vtu."""
    n = int(n_segments)
    if n < 3:
        raise ValueError(f"n_segments = {n_segments}: must be >= 3")
    th0 = 2 * np.pi * np.arange(n) / n
    th = th0 + float(angle)
    ring = np.column_stack([R * np.cos(th), R * np.sin(th)])
    pts = np.vstack([np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.full(n, L)])])
    k = np.arange(n)
    k1 = (k + 1) % n
    quads = np.column_stack([k, k1, n + k1, n + k]).reshape(-1)
    conn = [quads]
    types = [np.full(n, VTK_QUAD, np.uint8)]
    sizes = [np.full(n, 4)]
    part = [np.zeros(n, np.int32)]
    if plates:
        conn += [k[::-1], n + k]  # outward normals: −z at z = 0, +z at z = L
        types += [np.array([VTK_POLYGON, VTK_POLYGON], np.uint8)]
        sizes += [np.array([n, n])]
        part += [np.array([1, 2], np.int32)]
    field = ({} if time is None else {"TimeValue": float(time)}) | {"drum_angle": float(angle)}
    _write_document(path, writer, binary, None, pts, np.concatenate(conn), np.cumsum(np.concatenate(sizes)),
                    np.concatenate(types), [("theta0", np.concatenate([th0, th0]))],
                    [("part", np.concatenate(part))], field_data=_field_arrays(field))


def write_pvd(path, entries):
    """A ParaView collection (.pvd) of a time series: entries of (time [s], file) or
    (time, file, part). File names are written as given (use paths relative to the .pvd)."""
    out = ['<?xml version="1.0"?>',
           '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "<Collection>"]
    for e in entries:
        t, fname = e[0], e[1]
        part = e[2] if len(e) > 2 else 0
        out.append(f'<DataSet timestep="{_num(t)}" group="" part="{int(part)}" '
                   f'file={_sax.quoteattr(os.fspath(fname))}/>')
    out += ["</Collection>", "</VTKFile>", ""]
    with atomic_open(path) as f:
        f.write("\n".join(out))


# --------------------------------------------------------------------------------------------
def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (runs have no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path, **savefig):
    """Write ``fig`` to ``path`` atomically (a reader never sees half a PNG), then close it."""
    plt = pyplot()
    try:
        with atomic_open(path, "wb") as f:
            fig.savefig(f, format="png", dpi=fig.dpi, **savefig)
    finally:
        plt.close(fig)


def side_view_png(path, positions, radii, velocities, R, profile=None, title=None, *,
                  slab=None, max_speed=None, dpi=150):
    """A side view like the paper's Figs. 2 and 4: grains projected on the x–y plane as
    disks of their own radius, coloured by speed (colour bar), the drum circle, and the
    measured surface over them.

    Depth order: the view is from +z, so grains are drawn sorted by z, larger z last: the
    front grains cover the back ones, as in a photograph through a transparent front plate.
    slab: optional (z_min, z_max) [m] to draw only the grains in that slab (e.g. near the
    back plate of a long drum). profile: a computed FreeSurfaceProfile (slice profile drawn
    solid, side-view profile dashed) or an (x, y) pair [m]. max_speed [m/s]: colour scale top
    (default: the 99th percentile of the speeds)."""
    from matplotlib.collections import EllipseCollection

    plt = pyplot()
    p = np.asarray(positions, float)
    r = np.asarray(radii, float)
    v = np.asarray(velocities, float)
    speed = np.sqrt((v * v).sum(axis=1))
    sel = np.ones(len(p), bool) if slab is None else (p[:, 2] >= slab[0]) & (p[:, 2] <= slab[1])
    order = np.flatnonzero(sel)[np.argsort(p[sel, 2], kind="stable")]
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=dpi)
    vmax = max_speed if max_speed is not None else (
        float(np.percentile(speed, 99)) if speed.size else 1.0)
    vmax = vmax if vmax > 0 else 1.0
    if order.size:
        d = 2 * r[order]
        coll = EllipseCollection(d, d, np.zeros(order.size), units="xy",
                                 offsets=p[order, :2], offset_transform=ax.transData,
                                 cmap="viridis", edgecolors="none")
        coll.set_array(speed[order])
        coll.set_clim(0.0, vmax)
        ax.add_collection(coll)
        fig.colorbar(coll, ax=ax, label="speed [m/s]", shrink=0.85)
    t = np.linspace(0, 2 * np.pi, 721)
    ax.plot(R * np.cos(t), R * np.sin(t), color="k", lw=1.0)
    if profile is not None:
        if hasattr(profile, "side_y"):
            ax.plot(profile.x, profile.y, color="tab:red", lw=1.4, label="surface (slice)")
            ax.plot(profile.x, profile.side_y, color="tab:orange", lw=1.0, ls="--",
                    label="surface (side view)")
        else:
            px, py = profile
            ax.plot(px, py, color="tab:red", lw=1.4, label="surface")
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xlim(-1.05 * R, 1.05 * R)
    ax.set_ylim(-1.05 * R, 1.05 * R)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=10)
    save_png(fig, path)


def profile_png(path, profile, model_curve=None, *, title=None, dpi=150):
    """ỹ = y/R against x̃ = x/R with error bars (± std over samples): the slice profile and
    the side-view profile; optional model curve, an (x/R, y/R) pair or an object with .x,
    .y in reduced units (e.g. a solved LambdaModel profile)."""
    plt = pyplot()
    R = profile.R
    x = profile.x / R
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=dpi)
    ax.errorbar(x, profile.y / R, yerr=np.nan_to_num(profile.y_std / R), fmt="o", ms=3,
                lw=0.8, capsize=1.5, label="slice profile")
    ax.errorbar(x, profile.side_y / R, yerr=np.nan_to_num(profile.side_y_std / R), fmt="s",
                ms=2.5, lw=0.6, capsize=1.5, mfc="none", alpha=0.7, label="side-view profile")
    if model_curve is not None:
        mx, my = (model_curve.x, model_curve.y) if hasattr(model_curve, "x") else model_curve
        ax.plot(mx, my, "k-", lw=1.2, label="model")
    t = np.linspace(0, 2 * np.pi, 721)
    ax.plot(np.cos(t), np.sin(t), color="0.6", lw=0.8)
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$\tilde x = x/R$")
    ax.set_ylabel(r"$\tilde y = y/R$")
    ax.legend(fontsize=8, loc="upper left")
    if title:
        ax.set_title(title, fontsize=10)
    save_png(fig, path)


def steady_state_png(path, rotations, mean_slope, omega_ratio, window_start, *, steady=None,
                     title=None, dpi=120):
    """When the run was steady: the per-sample mean surface slope and the bed's rotation rate
    Ω_bed/Ω against rotations since the drum started, the measured window shaded, and from
    ``steady`` (:func:`drumdem.metrics.steady_state` of the mean slope) its block means, the
    steady mean ± tolerance and the rotation it was steady from."""
    plt = pyplot()
    rot = np.asarray(rotations, float)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.2), dpi=dpi)
    a1.plot(rot, np.asarray(mean_slope, float), lw=0.8, color="tab:blue", label="per sample")
    a2.plot(rot, np.asarray(omega_ratio, float), lw=0.8, color="tab:green")
    end = float(rot[-1]) if rot.size else window_start
    for ax in (a1, a2):
        ax.axvspan(window_start, max(end, window_start), color="0.85", zorder=0,
                   label="window" if ax is a1 else None)
        ax.axvline(window_start, color="0.4", lw=0.8)
    if steady and steady.get("blocks"):
        for b in steady["blocks"]:
            a1.plot([b["from"], b["to"]], [b["mean"]] * 2, color="k", lw=1.4)
        a1.plot([], [], color="k", lw=1.4, label="block means")
        m, tol = steady.get("window_mean"), steady.get("tolerance")
        if m is not None and tol is not None and math.isfinite(m):
            a1.axhspan(m - tol, m + tol, color="tab:orange", alpha=0.2, zorder=0, label="window mean ± tol")
        start = steady.get("steady_from_rotations")
        if start is not None:
            a1.axvline(start, color="tab:red", ls="--", lw=1.0, label=f"steady from {start:.2f} rot")
    a2.set_xlim(0.0, max(end, window_start) or 1.0)   # blocks may reach past the last sample
    a1.set_ylabel("mean surface slope")
    a2.set_ylabel(r"$\Omega_{bed}/\Omega$")
    a2.set_xlabel("rotations since the drum started")
    a1.legend(fontsize=7, loc="best")
    if title:
        a1.set_title(title, fontsize=9)
    fig.tight_layout()
    save_png(fig, path)
