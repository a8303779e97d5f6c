"""One drum run end to end: bad configs stop with exit 2 and one line naming the
key, the value and the rule; a run writes every output; a run killed with SIGKILL and
resumed gives the same result, bit for bit, as one never interrupted."""
import json
import subprocess
import time

import numpy as np
import pytest

from drumdem.config import RunConfig
from drumdem.errors import InputError

from _shared import DRUMDEM, TINY_TOML, kill_at_checkpoint, one_line_error, run_cli

TINY = str(TINY_TOML)


def drumdem(*args, **kw):
    return run_cli(*args, **kw)


@pytest.mark.parametrize("override, key", [
    ("drum.omegaa=0.2", "drum.omegaa"),                 # unknown key
    ("drumm.omega=0.2", "drumm"),                       # unknown section
    ("drum.omega='fast'", "drum.omega"),                # wrong type
    ("drum.fill=1.5", "drum.fill"),                     # out of range
    ("time.dt=1e-3", "time.dt"),                        # dt above t_c/10
    ("contact.tangential='glue'", "contact.tangential"),
    ("walls.plates.mu=-1", "walls.plates.mu"),
    ("contact.dd.kn=0", "contact.dd.kn"),
])
def test_bad_config_exit_2_one_line(tmp_path, override, key):
    r = drumdem("run", TINY, "--set", override, "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert key in lines[0]
    assert not (tmp_path / "o").exists()  # nothing started


def test_dt_rule_says_why():
    with pytest.raises(InputError) as e:
        RunConfig({"time": {"stiffness": 1.0, "dt": 2e-5}})
    assert "t_c,min/10" in str(e.value)


def test_missing_config_file(tmp_path):
    r = drumdem("run", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "file not found" in r.stderr


def test_derived_quantities():
    cfg = RunConfig.from_file(TINY)
    d = cfg.derived()
    # docs/physics.md, frame and units: Λ⁴ = Fr (d/R) (R/L)⁴
    assert d["Lambda"] ** 4 == pytest.approx(d["Fr"] * (cfg.d / cfg.R) * (cfg.R / cfg.L) ** 4, rel=1e-12)
    # docs/physics.md, contact law and time integration: e_n(dd) = 0.642, t_c(dd) = 1.42e-4 s at s = 1 (here s = 0.01: t_c × 10)
    assert d["contacts"]["dd"]["e_n"] == pytest.approx(0.6418, abs=1e-4)
    assert d["contacts"]["dd"]["t_c"] == pytest.approx(1.419e-3, rel=1e-3)
    assert d["dt"] == pytest.approx(d["contacts"]["ss"]["t_c"] / 50, rel=1e-12)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    r = drumdem("run", TINY, "--out", str(out), "--threads", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    return out


def test_run_writes_every_output(reference_run):
    out = reference_run
    for f in ("run.json", "config.json", "profile.csv", "surface_xz.csv", "flow.csv", "flow_layer.csv",
              "snapshots.pvd", "drum.pvd", "side_view.png", "profile.png"):
        assert (out / f).is_file(), f
    assert len(list((out / "snapshots").glob("grains_*.vtu"))) == 2
    try:  # the snapshots as VTK reads them: every documented array, the time of the .pvd
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader
    except ImportError:
        pass
    else:
        import xml.etree.ElementTree as ET

        from drumdem.output import GRAIN_ARRAYS
        for ds in ET.parse(out / "snapshots.pvd").getroot().iter("DataSet"):
            r = vtkXMLUnstructuredGridReader()
            r.SetFileName(str(out / ds.get("file")))
            r.Update()
            g = r.GetOutput()
            pd = g.GetPointData()
            assert [pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())] == [a for a, *_ in GRAIN_ARRAYS]
            t = vtk_to_numpy(g.GetFieldData().GetArray("TimeValue"))[0]
            assert float(ds.get("timestep")) == pytest.approx(t, rel=1e-9)
            assert vtk_to_numpy(pd.GetArray("contact_count")).mean() > 2   # a settled, flowing bed
    assert not (out / "checkpoint.npz").exists()
    rec = json.loads((out / "run.json").read_text())
    for k in ("config", "derived", "code", "engine", "machine", "timings", "diagnostics", "fill_fraction"):
        assert k in rec
    assert rec["diagnostics"]["outside"] == 0
    assert rec["protocol"]["samples"] == round(0.3 * 60)
    # a 3 d long drum packs looser than φ_b = 0.6 next to its plates, so its surface-based
    # fill fraction sits a little above the request (test_settled_bed checks 0.05 at L = 4 d)
    assert abs(rec["fill_fraction"]["value"] - 0.5) < 0.08
    assert rec["derived"]["N"] == rec["diagnostics"]["n"]


def test_finished_run_is_not_overwritten(reference_run):
    before = (reference_run / "run.json").read_bytes()
    r = drumdem("run", TINY, "--out", str(reference_run), "--quiet")
    assert r.returncode == 2 and "already holds a finished run" in r.stderr
    assert (reference_run / "run.json").read_bytes() == before


def test_resume_after_kill9_is_bit_identical(tmp_path, reference_run):
    out = tmp_path / "killed"
    cmd = [DRUMDEM, "run", TINY, "--out", str(out), "--threads", "1", "--quiet",
           "--set", "output.checkpoint_interval=0.5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # kill once a checkpoint of the rotating phase exists
    killed_meta = kill_at_checkpoint(proc, out, min_chunk=3)
    assert killed_meta, "the run finished before a rotating-phase checkpoint could be killed"
    assert not (out / "run.json").exists()
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for f in ("profile.csv", "surface_xz.csv", "flow.csv", "timeseries.csv"):
        assert (out / f).read_bytes() == (reference_run / f).read_bytes(), f
    rec = json.loads((out / "run.json").read_text())
    assert rec["protocol"]["resumed"] >= 1
    # every segment records what ran it; the resumed one continued on the same engine
    segs = rec["segments"]
    assert len(segs) == rec["protocol"]["resumed"] + 1
    assert all(s["code"]["drumdem"] and s["fingerprint"] == segs[0]["fingerprint"] for s in segs)
    assert all(s["cpu"] == rec["machine"]["cpu"] and s["cores"] == rec["machine"]["cores"] for s in segs)
    assert rec["code"] == segs[-1]["code"]  # the outputs name the code that wrote them
    assert segs[-1]["simulated_time"] > 0
    assert "saved_at" not in rec["protocol"] and "saved_at" not in json.dumps(rec)  # checkpoint-only fields
    # the timings hold every segment: the rotating time of the killed one was checkpointed
    before_kill = killed_meta["timings"]["rotate"]
    assert before_kill > 0 and rec["timings"]["rotate"] > before_kill
    assert rec["timings"]["total"] == pytest.approx(sum(rec["timings"][k] for k in
                                                        ("fill", "settle", "rotate", "outputs")))


def test_resume_refuses_other_config(tmp_path):
    out = tmp_path / "x"
    cmd = [DRUMDEM, "run", TINY, "--out", str(out), "--quiet", "--set", "output.checkpoint_interval=0.2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "checkpoint.npz").exists():
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    r = drumdem("run", TINY, "--out", str(out), "--resume", "--set", "drum.omega=0.5")
    assert r.returncode == 2 and "different config" in r.stderr
    assert (out / "checkpoint.npz").exists()  # nothing lost


def test_dry_run_checks_prices_and_reads_the_folder_without_running(tmp_path):
    """./drumdem run --dry-run: the derived numbers and cost of the resolved config, the
    state of its folder (a checkpoint's progress when it is this config's), nothing run."""
    import numpy as np

    out = tmp_path / "tiny"
    r = run_cli("run", TINY_TOML, "--out", out, "--dry-run", "--rate", "1e6")
    assert r.returncode == 0, r.stderr
    assert "config hash" in r.stdout and "tangential bound cap" in r.stdout and "e_n per pair: dd " in r.stdout
    assert "at 1e+06/s" in r.stdout and f"folder {out}: new" in r.stdout
    assert not out.exists()                                      # nothing made, nothing run
    # an interrupted run of this config: how far it is
    from drumdem.config import load_toml
    cfg = RunConfig(load_toml(TINY_TOML), [])
    out.mkdir()
    meta = {"phase": "spin", "chunk": 18, "omega": 1.0, "config_hash": cfg.hash(),
            "timings": {"fill": 5.0, "rotate": 90.0}}
    np.savez(out / "checkpoint.npz", meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    r = run_cli("run", TINY_TOML, "--out", out, "--dry-run")
    assert r.returncode == 0, r.stderr
    assert "interrupted: `--resume` continues it" in r.stdout
    assert "checkpoint: phase spin, 0.30 of 0.60 rotations" in r.stdout   # 18 of 36 samples
    assert "left: " in r.stdout
    # a checkpoint of another config in that folder: said so, not read as this run's
    r = run_cli("run", TINY_TOML, "--out", out, "--dry-run", "--set", "drum.omega=0.5")
    assert r.returncode == 0 and "holds the checkpoint of another config" in r.stdout
    assert "checkpoint: phase" not in r.stdout
    # --rate belongs to --dry-run, and is a positive rate
    one_line_error(run_cli("run", TINY_TOML, "--out", out, "--rate", "1e6"), "--rate", "--dry-run only")
    one_line_error(run_cli("run", TINY_TOML, "--dry-run", "--rate", "0"), "--rate", "positive")
    one_line_error(run_cli("run", TINY_TOML, "--dry-run", "--set", "time.stiffness=-1"), "time.stiffness")


def test_peek_draws_a_run_in_flight_from_its_checkpoint_without_touching_it(tmp_path, inflight_run):
    """./drumdem peek: the checkpointed frame's shape numbers are the series' last sample
    (the checkpoint is written at a sample), the pictures and snapshot go to --out, and the
    run folder is left byte for byte as it was."""
    import csv

    import numpy as np

    out = inflight_run
    with np.load(out / "checkpoint.npz", allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    look = tmp_path / "look"
    r = run_cli("peek", out, "--out", look, "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before   # untouched
    for name in ("side_view.png", "steady_state.png", "timeseries.csv", "snapshot.vtu"):
        assert (look / name).stat().st_size > 0, name
    with open(look / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == meta["chunk"]
    for k in ("mean_slope", "S", "slope_foot", "slope_top"):
        assert res["shape"][k] == pytest.approx(float(rows[-1][k]), rel=1e-9, abs=1e-12), k
    assert res["rotations"] == pytest.approx(meta["chunk"] / 60)
    # refused in one line: a folder without a checkpoint, --out the run folder itself
    one_line_error(run_cli("peek", tmp_path / "look"), "no config.json")
    one_line_error(run_cli("peek", out, "--out", out), "--out", "never writes into a run")


def test_a_new_run_checkpoints_right_after_a_list_build(inflight_run):
    """A run started by this code rebuilds its list at the end of every sampling interval
    (meta rebuild_at_samples), so its rotating-phase checkpoint's list-build positions are
    its positions, which the packed file stores in next to nothing."""
    from drumdem import checkpoint_file

    z = checkpoint_file.read(inflight_run / "checkpoint.npz")
    meta = json.loads(bytes(z["meta"]).decode())
    assert meta["phase"] in ("spin", "window") and meta["rebuild_at_samples"] is True
    arrays = checkpoint_file.engine_arrays(z)
    for c in "xyz":
        assert np.array_equal(arrays[c + "0"], arrays[c]), c
