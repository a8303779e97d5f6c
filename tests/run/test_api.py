"""The Python API as a user meets it (docs/api.md): ``import drumdem`` from /usr/bin/python3
in another directory with no sys.path edit (the drumdem.pth that scripts/setup.sh writes),
a config from a file with overrides, ``drumdem.run`` of the tiny drum, the RunResult and
``drumdem.load`` of its folder, the model, the fit, a study and its summary. One tiny run
(~20 s). The run folder it writes also checks docs/run_folder.md: every file and every key
of run.json is documented."""
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from _shared import PYTHON, ROOT, TINY_TOML as TINY


def user_env():
    """The environment of a user's shell: no PYTHONPATH; pictures without a display."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    return env


def installed_drumdem(cwd):
    """Where /usr/bin/python3 finds drumdem from ``cwd`` with no sys.path edit, or None."""
    r = subprocess.run([PYTHON, "-I", "-c", "import drumdem, os; print(os.path.dirname(drumdem.__file__))"],
                       cwd=cwd, env=user_env(), capture_output=True, text=True)
    return Path(r.stdout.strip()).resolve() if r.returncode == 0 else None


USER_SCRIPT = textwrap.dedent('''
    import json, sys
    from pathlib import Path
    import numpy as np
    import drumdem

    tiny, study_file, root = sys.argv[1], sys.argv[2], Path(sys.argv[3])
    out = {"file": drumdem.__file__, "version": drumdem.__version__}

    study = drumdem.Study.from_file(study_file)
    point = study.points[0]
    cfg = drumdem.RunConfig.from_file(tiny, overrides={"output.snapshots": 1, "run.seed": 1})
    out["same_hash"] = cfg.hash() == point.hash
    folder = study.folder(point, root)
    res = drumdem.run(cfg, folder, threads=1)
    out["repr"] = repr(res)
    out["N"] = res.derived["N"]
    out["n_grains"] = res.record["diagnostics"]["n"]
    out["s_index"] = res.s_index
    out["s_index_record"] = res.record["results"]["s_index"]["value"]
    p = res.profile
    out["profile"] = {"len": len(p), "x": p.x.tolist(), "y": p.y.tolist(), "std": p.std.tolist(),
                      "n": p.n.tolist(), "n_dtype": str(p.n.dtype), "valid": int(p.valid.sum())}
    out["side_valid"] = int(res.side_profile.valid.sum())
    ts = res.timeseries
    out["timeseries"] = {"columns": list(ts.columns), "rows": ts.n_rows,
                         "rotations_last": float(ts.rotations[-1]), "mean_slope": float(ts["mean_slope"][-1])}
    out["flow_columns"] = list(res.flow.columns)
    out["flow_count_dtype"] = str(res.flow.count.dtype)
    out["layer_columns"] = list(res.flow_layer.columns)
    out["xz_rows"] = res.surface_xz.n_rows
    m = res.model
    out["model"] = None if m is None else {"mu_i": m.mu_i, "mu_w": m.mu_w, "lam": m.lam, "a": m.a}
    out["plot"] = str(res.plot(root / "api_profile.png"))
    fig = res.plot(model=drumdem.LambdaModel(0.5, 0.3, res.derived["Lambda"]))
    out["figure"] = type(fig).__name__

    again = drumdem.load(folder)
    out["load_same"] = again.record == res.record and np.array_equal(again.profile.y, p.y, equal_nan=True)
    out["rerun_same"] = drumdem.run(cfg, folder, resume=True).record == res.record   # complete: returned as is

    fr = drumdem.fit_profile(p.x, p.y, p.std, lam=res.derived["Lambda"], offset=True)
    out["fit"] = {"values": fr.values, "record": res.fit["values"]}
    out["model_half"] = drumdem.LambdaModel(0.4, 0.3, 0.43).filling_fraction()

    summary = drumdem.summarize(study, root, log=lambda m: None)
    out["summary_status"] = [r["status"] for r in summary["runs"]]
    out["summary_csv"] = (root / "summary.csv").is_file()
    try:
        drumdem.RunConfig.from_file(tiny, overrides={"drum.omegaa": 1})
    except drumdem.InputError as err:
        out["bad_key"] = err.key
    print("RESULT " + json.dumps(out))
''')


@pytest.fixture(scope="module")
def api_run(tmp_path_factory):
    """The user script run once with /usr/bin/python3, outside the repository."""
    tmp = tmp_path_factory.mktemp("api")
    found = installed_drumdem(tmp)
    want = (ROOT / "python" / "drumdem").resolve()
    if found != want:
        why = (f"import drumdem from {PYTHON} finds {found or 'nothing'}, not this checkout's {want}: "
               "run scripts/setup.sh from this checkout (it writes drumdem.pth)")
        if os.environ.get("CI"):
            pytest.fail(why)  # CI runs setup.sh first: the import must work there
        pytest.skip(why)
    study = tmp / "tiny_study.toml"
    # the tiny drum with two seeds; its point 0 is the run the user script makes
    study.write_text(TINY.read_text() + '\n[study]\nname = "api"\ngrid = {"run.seed" = [1, 2]}\n'
                     'figures = ["side_views"]\n')
    script = tmp / "user_script.py"
    script.write_text(USER_SCRIPT)
    root = tmp / "study"
    r = subprocess.run([PYTHON, str(script), str(TINY), str(study), str(root)], cwd=tmp, env=user_env(),
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):]), root


def test_import_without_path_edits(api_run):
    out, _ = api_run
    assert Path(out["file"]).resolve() == (ROOT / "python" / "drumdem" / "__init__.py").resolve()
    import drumdem

    assert out["version"] == drumdem.__version__


def test_run_and_result(api_run):
    out, _ = api_run
    assert out["same_hash"]
    assert out["N"] == out["n_grains"] > 400
    assert out["s_index"] == out["s_index_record"]
    assert "RunResult" in out["repr"] and "S =" in out["repr"]
    p = out["profile"]
    assert p["len"] == len(p["x"]) == 16 and p["n_dtype"] == "int64"
    assert 10 <= p["valid"] <= 16 and out["side_valid"] >= p["valid"] - 2
    x = np.array(p["x"])
    assert np.all(np.diff(x) > 0) and -1 < x[0] < x[-1] < 1
    y, n = np.array(p["y"]), np.array(p["n"])
    assert np.all(np.isnan(y[n == 0])) and np.all(np.isfinite(y[n > 0]))
    ts = out["timeseries"]
    assert ts["columns"][:3] == ["t", "rotations", "mean_slope"] and ts["columns"][-1] == "omega_bed"
    assert ts["rows"] == 36 and ts["rotations_last"] == pytest.approx(0.6, abs=1e-4)
    assert out["flow_columns"][:4] == ["x_over_R", "y_over_R", "vx", "vy"] and out["flow_count_dtype"] == "int64"
    assert "h" in out["layer_columns"] and out["xz_rows"] == 16 * 3
    assert out["load_same"] and out["rerun_same"]


def test_model_fit_and_plot(api_run):
    out, root = api_run
    m = out["model"]
    assert m is not None and m["a"] == 1.0 and m["lam"] > 0
    for k in ("mu_i", "mu_w", "y0"):
        assert out["fit"]["values"][k] == pytest.approx(out["fit"]["record"][k], rel=1e-5, abs=1e-6)
    assert out["model"]["mu_i"] == pytest.approx(out["fit"]["record"]["mu_i"])
    assert out["model_half"] == pytest.approx(0.5, abs=1e-9)
    png = Path(out["plot"])
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out["figure"] == "Figure"


def test_study_and_summary(api_run):
    out, root = api_run
    assert out["summary_status"] == ["done", "todo"]
    assert out["summary_csv"] and (root / "summary.json").is_file()
    assert out["bad_key"] == "drum.omegaa"


# -- in process, on the folder the user script wrote --------------------------------------------------
@pytest.fixture(scope="module")
def folder(api_run):
    _, root = api_run
    return next(p.parent for p in root.glob("*/run.json"))


def test_load_in_process(folder):
    import drumdem

    res = drumdem.load(folder)
    assert isinstance(res.config, drumdem.RunConfig)
    assert res.timeseries is res.timeseries  # read once
    assert set(res.timeseries) == set(res.timeseries.columns)
    with pytest.raises(AttributeError, match="no column"):
        res.timeseries.no_such_column  # noqa: B018
    xs, ys = res.model_curve()
    assert xs.shape == ys.shape == (401,) and np.isfinite(ys[200])
    fig = res.plot(side=False, model=False, title="")
    assert len(fig.axes) == 1
    assert res.files and "profile.csv" in res.files


def test_load_refuses_incomplete_folder(tmp_path):
    import drumdem

    with pytest.raises(drumdem.InputError, match="no run.json"):
        drumdem.load(tmp_path)
    (tmp_path / "checkpoint.npz").write_bytes(b"")
    with pytest.raises(drumdem.InputError, match="resume=True"):
        drumdem.load(tmp_path)


def test_run_refuses_bad_input_before_anything(tmp_path):
    import drumdem

    with pytest.raises(drumdem.InputError) as err:
        drumdem.run(str(TINY), tmp_path / "out", overrides=["drum.fill=1.5"])
    assert err.value.key == "drum.fill"
    with pytest.raises(drumdem.InputError, match="study file"):
        study = tmp_path / "s.toml"
        study.write_text('[study]\nname = "s"\n')
        drumdem.run(study, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_overrides_forms():
    import drumdem

    forms = [{"drum.omega": 0.5}, [("drum.omega", 0.5)], ["drum.omega=0.5"]]
    hashes = {drumdem.RunConfig.from_file(TINY, f).hash() for f in forms}
    assert len(hashes) == 1
    cfg = drumdem.RunConfig.from_file(TINY, {"drum.omega": 0.5})
    assert cfg["drum"]["omega"] == 0.5 and "R = 8 d" in repr(cfg)


# -- the run folder against docs/run_folder.md ---------------------------------------------------------
def _run_folder_doc():
    return (ROOT / "docs" / "run_folder.md").read_text(encoding="utf-8")


def _section(text, heading):
    m = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert m, heading
    return m.group(1)


def test_every_file_of_the_run_folder_documented(folder):
    doc = _section(_run_folder_doc(), "Files")
    names = set(re.findall(r"`([^`\n]+)`", doc))
    for f in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = re.sub(r"\d{4}", "NNNN", f.relative_to(folder).as_posix())
        assert rel in names, f"{rel} (a file of a run folder) not in docs/run_folder.md, Files"


def test_every_run_json_key_documented(folder):
    rec = json.loads((folder / "run.json").read_text())
    doc = _section(_run_folder_doc(), "run.json")
    names = set(re.findall(r"`([^`\n]+)`", doc))
    missing = [k for k in rec if k not in names]
    for sub in ("derived", "timings", "protocol", "fill_fraction", "diagnostics", "results", "steady_state"):
        missing += [f"{sub}.{k}" for k in rec[sub] if k not in names]
    for sub in ("s_index", "fit", "shape", "bed_rotation"):
        missing += [f"results.{sub}.{k}" for k in (rec["results"][sub] or {})
                    if k not in names and sub != "shape"]
    missing += [f"segments.{k}" for k in rec["segments"][0] if k not in names]
    assert not missing, f"run.json keys not in docs/run_folder.md: {missing}"
