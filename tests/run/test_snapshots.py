"""ParaView snapshots (docs/run_folder.md, Snapshots): the per-grain arrays against the engine
state, read back with VTK's own reader; both writers alike; the time as field data; where
output.snapshots_from puts the snapshots; its validation. Fast: a few grains, no run."""
import subprocess

import numpy as np
import pytest

from drumdem import output
from drumdem.config import RunConfig
from drumdem.engine import NativeEngine
from drumdem.measure import contact_sums
from drumdem.protocol import DrumRun, snapshot_arrays

vtk = pytest.importorskip("vtkmodules.vtkIOXML")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline  # noqa: E402

from _shared import ROOT, TINY_TOML as TINY  # noqa: E402


def read_vtu(path):
    """(point arrays, field arrays, the pipeline's TIME_STEPS, points) of a .vtu, by VTK."""
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    steps = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    r.Update()
    g = r.GetOutput()
    pd, fd = g.GetPointData(), g.GetFieldData()
    points = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)) for i in range(pd.GetNumberOfArrays())}
    fields = {fd.GetArrayName(i): vtk_to_numpy(fd.GetArray(i)) for i in range(fd.GetNumberOfArrays())}
    return points, fields, steps, vtk_to_numpy(g.GetPoints().GetData())


@pytest.fixture(scope="module")
def three_grains():
    """Two d grains overlapping by 0.01 d side by side in the bed's middle height, clear of
    the walls, and a third one resting into the bottom of the cylinder by 0.01 d; one step."""
    cfg = RunConfig({"drum": {"R_over_d": 8, "L_over_d": 3, "omega": 0.5}, "time": {"stiffness": 0.01}})
    d, R, L = cfg.d, cfg.R, cfg.L
    eng = NativeEngine(cfg, threads=1)
    pos = np.array([[-0.495 * d, -R / 2, L / 2], [0.495 * d, -R / 2, L / 2],
                    [2 * d, -np.sqrt((R - 0.49 * d) ** 2 - (2 * d) ** 2), L / 2]])
    eng.sim.add_particles(pos, np.full(3, d / 2), np.zeros(3, np.uint8))
    eng.sim.set_angular_velocities(np.array([[0.0, 0.0, 1.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0]]))
    eng.set_omega(0.5)
    eng.step(1)
    return cfg, eng


def test_snapshot_arrays_against_the_engine(three_grains, tmp_path):
    cfg, eng = three_grains
    pos = eng.positions()
    extra = snapshot_arrays(eng, cfg, pos)
    path = tmp_path / "grains_0000.vtu"
    output.write_vtu(path, pos, eng.radii(), eng.velocities(), kinds=eng.kinds(), ids=np.arange(3), **extra,
                     field={"TimeValue": eng.time, "drum_angle": 0.25, "rotations": 0.25 / (2 * np.pi), "sample": 7})
    pts, fields, steps, points = read_vtu(path)
    assert [a for a, *_ in output.GRAIN_ARRAYS] == list(pts)     # every array, in the documented order
    np.testing.assert_array_equal(points, pos)
    np.testing.assert_array_equal(pts["angular_velocity"], eng.sim.angular_velocities())
    np.testing.assert_array_equal(pts["mass"], cfg.masses()[0])
    np.testing.assert_array_equal(pts["contact_count"], [1, 1, 1])
    f = pts["contact_force"]
    # the pair: equal and opposite, along the line of centres, repulsive (≈ k_n δ)
    np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-12 * np.abs(f[0]).max())
    kn = cfg.contact("dd")["kn"]
    assert f[0, 0] < 0 < f[1, 0] and f[1, 0] == pytest.approx(kn * 0.01 * cfg.d, rel=0.05)
    # the grain on the cylinder: pushed inwards along the radius, by ≈ k_n,wall δ
    rho = np.hypot(*pos[2, :2])
    inward = -pos[2, :2] / rho
    overlap = rho + cfg.d / 2 - cfg.R
    assert f[2, :2] @ inward == pytest.approx(cfg.contact("cylinder")["kn"] * overlap, rel=0.05)
    # the time: field data, and what VTK's reader gives the pipeline
    assert fields["TimeValue"][0] == eng.time and steps == (eng.time,)
    assert fields["sample"][0] == 7 and fields["drum_angle"][0] == 0.25
    assert not list(tmp_path.glob(".*.tmp"))
    # the force the step integrated (forces − m g: its dashpots saw half-step velocities) is
    # the sum over the contact list when both see the same velocities
    eng.sim.set_velocities(eng.velocities())   # forces recomputed at these velocities
    eng.diagnostics()
    _, from_list = contact_sums(eng.contacts(), pos, cfg.L)
    np.testing.assert_allclose(eng.contact_forces(), from_list, rtol=0, atol=1e-12 * np.abs(from_list).max())


@pytest.mark.parametrize("binary", [True, False])
def test_both_writers_write_the_same_data(tmp_path, binary):
    rng = np.random.default_rng(5)
    n = 50
    pos, vel, w = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    kw = dict(kinds=np.arange(n) % 2, ids=np.arange(n)[::-1], angular_velocities=w, masses=rng.random(n),
              contact_count=np.arange(n) % 5, contact_force=rng.normal(size=(n, 3)),
              field={"TimeValue": 1.25, "sample": 3}, binary=binary)
    got = {}
    for writer in ("vtk", "xml"):
        output.write_vtu(tmp_path / f"{writer}.vtu", pos, np.full(n, 0.004), vel, writer=writer, **kw)
        got[writer] = read_vtu(tmp_path / f"{writer}.vtu")
    (pa, fa, sa, xa), (pb, fb, sb, xb) = got["vtk"], got["xml"]
    assert list(pa) == list(pb) and sa == sb == (1.25,)
    rtol = 0 if binary else 1e-9   # ASCII: 17 significant digits (VTK), 10 (ours)
    for k in pa:
        np.testing.assert_allclose(pa[k], pb[k], rtol=rtol, atol=0)
    np.testing.assert_allclose(xa, xb, rtol=rtol)
    assert fa["sample"][0] == fb["sample"][0] == 3


def test_drum_vtu_carries_the_time(tmp_path):
    output.write_drum_vtu(tmp_path / "drum.vtu", 0.1, 0.05, angle=0.3, time=2.5)
    _, fields, steps, points = read_vtu(tmp_path / "drum.vtu")
    assert steps == (2.5,) and fields["drum_angle"][0] == 0.3 and points.shape == (256, 3)


@pytest.mark.parametrize("where,expected", [("window", [23, 29, 35]), ("start", [0, 18, 35])])
def test_snapshots_from(tmp_path, where, expected):
    # tiny.toml: 0.3 + 0.3 rotations at 60 samples a rotation: samples 0..35, window 18..35
    cfg = RunConfig.from_file(TINY, [("output.snapshots", 3), ("output.snapshots_from", where)])
    assert DrumRun(cfg, tmp_path / "run", progress=False).snapshot_chunks == expected
    one = RunConfig.from_file(TINY, [("output.snapshots", 1), ("output.snapshots_from", where)])
    assert DrumRun(one, tmp_path / "run", progress=False).snapshot_chunks == [35]


@pytest.mark.parametrize("value,rule", [('"transient"', "one of window, start"), ("1", "must be a string")])
def test_bad_snapshots_from_is_one_line(tmp_path, value, rule):
    r = subprocess.run([str(ROOT / "drumdem"), "run", str(TINY), "--out", str(tmp_path / "x"),
                        "--set", f"output.snapshots_from={value}"], capture_output=True, text=True)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "output.snapshots_from" in lines[0] and rule in lines[0] and value.strip('"') in lines[0]
    assert not (tmp_path / "x").exists()


def test_snapshots_leave_the_trajectory_untouched():
    """A snapshot reads the engine (contacts(), forces) between steps: the trajectory is bit
    for bit the one without it, through list rebuilds (grains falling after the fill)."""
    cfg = RunConfig.from_file(TINY)
    runs = []
    for snap in (False, True):
        eng = NativeEngine(cfg, threads=1)
        eng.fill(cfg["run"]["seed"])
        eng.set_omega(1.0)
        for _ in range(8):
            eng.step(150)
            if snap:
                snapshot_arrays(eng, cfg, eng.positions())
        runs.append((eng.positions(), eng.velocities(), eng.sim.angular_velocities(), eng.diagnostics()["rebuilds"]))
    (a, va, wa, ra), (b, vb, wb, rb) = runs
    assert ra == rb and ra > 1
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(va, vb)
    np.testing.assert_array_equal(wa, wb)
