"""A study's summary and figures from run folders made here (no run): every number of the
summary is there whether or not the figures are drawn, and the side views are drawn from the
runs' data (flow.csv, profile.csv) on one shared colour scale, not from their pictures."""
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from drumdem.fit import ProfileData
from drumdem.model import LambdaModel
from drumdem.study import Study, summarize
from drumdem.study.figures import side_view_fields, side_views_figure

TABLES = {"drum": {"R_over_d": 8, "L_over_d": 3}, "time": {"stiffness": 0.01}}


def _write_profile(folder, lam, mu_w=0.3, mu_i=0.5, noise=0.0, seed=0):
    x = np.linspace(-0.95, 0.95, 39)
    y = LambdaModel(mu_i, mu_w, lam)(x, 0.0, 0.0, follow_wall=True)
    y = y + noise * np.random.default_rng(seed).standard_normal(x.size)
    with open(folder / "profile.csv", "w") as f:
        f.write("x_over_R,y_over_R,y_std_over_R,n_samples,side_y_over_R,side_y_std_over_R,side_n_samples\n")
        for xi, yi in zip(x, y):
            f.write(f"{xi:.10g},{yi:.10g},0.01,40,{yi:.10g},0.01,40\n")
    return x, y


def _write_flow(folder, top_speed):
    with open(folder / "flow.csv", "w") as f:
        f.write("x_over_R,y_over_R,vx,vy,vx_std,vy_std,count,solid_fraction\n")
        cells = np.linspace(-0.9, 0.9, 10)
        for yc in cells:
            for xc in cells:
                inside = xc * xc + yc * yc < 1 and yc < 0.5 * xc
                v = top_speed * (0.5 + 0.5 * xc) if inside else float("nan")
                f.write(f"{xc:.10g},{yc:.10g},{v},0,0,0,{5 if inside else 0},0.5\n")


def _fake_study(tmp_path, omegas=(0.4, 0.4, 0.8)):
    """A study of three points (two at equal Λ: a collapse group) whose run folders hold a
    run.json, profile.csv and flow.csv written here, as a finished run leaves them."""
    study = Study({"study": {"name": "fake", "zip": {"drum.omega": list(omegas), "run.seed": [1, 2, 3]},
                             "figures": ["side_views", "fig5_collapse", "s_vs_lambda", "stiffness"]},
                   **TABLES})
    root = tmp_path / "fake"
    for k, p in enumerate(study.points):
        folder = root / p.folder_name
        folder.mkdir(parents=True)
        lam = p.config.lam()
        _write_profile(folder, lam, noise=0.002, seed=k)
        _write_flow(folder, top_speed=0.1 * (k + 1))
        (folder / "side_view.png").write_bytes(b"not a picture: the side views must not read it")
        rec = {"derived": {"config_hash": p.hash, "Lambda": lam},
               "results": {"s_index": {"value": 0.1 * k, "error": 0.01}}}
        (folder / "run.json").write_text(json.dumps(rec))
    return study, root


def _without_files(obj):
    if isinstance(obj, dict):
        return {k: _without_files(v) for k, v in obj.items() if k != "file"}
    if isinstance(obj, list):
        return [_without_files(v) for v in obj]
    return obj


def test_summary_numbers_do_not_depend_on_the_figures(tmp_path):
    study, root = _fake_study(tmp_path)
    quiet = lambda *_: None  # noqa: E731
    bare = summarize(study, root, log=quiet, figures=False)
    assert not any(root.glob("*.png"))
    assert bare["complete"] == 3
    # the collapse and stiffness numbers exist without any figure
    assert bare["collapse"][0]["points"] == [0, 1] and bare["collapse"][0]["spread"] >= 0
    assert {r["other"] for r in bare["stiffness"]} == {1, 2}
    assert bare["figures"]["s_vs_lambda"]["model_curves"]
    bare_csv = (root / "summary.csv").read_bytes()
    full = summarize(study, root, log=quiet)
    for name in ("side_views", "fig5_collapse", "s_vs_lambda", "stiffness"):
        assert (root / full["figures"][name]["file"]).is_file(), name
    assert _without_files(full["figures"]) == _without_files(bare["figures"])
    for key in ("collapse", "stiffness", "joint_fit", "runs"):
        assert full[key] == bare[key], key
    assert (root / "summary.csv").read_bytes() == bare_csv


def test_side_views_are_drawn_from_the_runs_data_on_one_colour_scale(tmp_path):
    import matplotlib.collections as mcoll
    import matplotlib.image as mimage

    study, root = _fake_study(tmp_path)
    runs = []
    for p in study.points:
        folder = root / p.folder_name
        raw = np.loadtxt(folder / "profile.csv", delimiter=",", skiprows=1)
        runs.append(SimpleNamespace(point=p, folder=folder, label=p.label, lam=p.config.lam(),
                                    profile=ProfileData(raw[:, 0], raw[:, 1], raw[:, 2], raw[:, 3])))
    ctx = SimpleNamespace(study=study, root=root, runs=runs, jf=None, rows=[{"status": "done"}] * 3)
    fields, (vmin, vmax) = side_view_fields(runs)
    assert set(fields) == {0, 1, 2}
    tops = [np.nanpercentile(f[2], 99) for f in fields.values()]
    assert vmin == 0.0 and vmax == pytest.approx(max(tops)) and max(tops) > 2 * min(tops)

    fig, norm = side_views_figure(ctx)
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    meshes = [c for ax in panels for c in ax.collections if isinstance(c, mcoll.QuadMesh)]
    assert len(meshes) == 3                               # one speed field per run, from flow.csv
    assert all(m.norm is norm for m in meshes)            # one colour scale for every panel
    assert (norm.vmin, norm.vmax) == (vmin, vmax)
    for m, f in zip(meshes, fields.values()):
        assert np.allclose(np.ma.filled(m.get_array(), np.nan).ravel(), f[2].ravel(), equal_nan=True)
    assert not any(isinstance(a, mimage.AxesImage) for ax in fig.axes for a in ax.get_images())
    colour_bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(colour_bars) == 1


def test_cli_only_summary_without_figures(tmp_path):
    import subprocess
    import sys

    study, root = _fake_study(tmp_path)
    path = tmp_path / "fake.toml"
    path.write_text('[study]\nname = "fake"\nfigures = ["side_views", "fig5_collapse", "s_vs_lambda", "stiffness"]\n'
                    '[study.zip]\n"drum.omega" = [0.4, 0.4, 0.8]\n"run.seed" = [1, 2, 3]\n'
                    '[drum]\nR_over_d = 8\nL_over_d = 3\n[time]\nstiffness = 0.01\n')
    from _shared import DRUMDEM as drumdem

    r = subprocess.run([sys.executable, drumdem, "study", str(path), "--only-summary", "--no-figures",
                        "--out", str(root)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "numbers only" in r.stdout and not any(root.glob("*.png"))
    summary = json.loads((root / "summary.json").read_text())
    assert summary["complete"] == 3 and summary["collapse"] and summary["stiffness"]


def _paper_study(tmp_path, figure):
    study, root = _fake_study(tmp_path)
    paper = Study({"study": {"name": "fake", "zip": {"drum.omega": [0.4, 0.4, 0.8], "run.seed": [1, 2, 3]},
                             "figures": [figure]}, **TABLES})
    assert [p.folder_name for p in paper.points] == [p.folder_name for p in study.points]
    return paper, root


def test_paper_panels_lay_the_runs_out_as_the_paper_with_their_shape_numbers(tmp_path):
    figure = {"name": "paper_panels", "file": "paper_fig2.png", "title": "Fig. 2",
              "panels": [2, "L = 50 d: not run (its cost)", 0],
              "captions": ["frictional plates: S shape", "longer drum", "frictionless plates: flat"]}
    study, root = _paper_study(tmp_path, figure)
    quiet = lambda *_: None  # noqa: E731
    summary = summarize(study, root, log=quiet)
    numbers = summary["figures"]["paper_panels:paper_fig2.png"]
    assert numbers["file"] == "paper_fig2.png" and (root / "paper_fig2.png").is_file()
    a, b, c = numbers["panels"]
    assert [a["panel"], b["panel"], c["panel"]] == ["a", "b", "c"]
    assert a["point"] == 2 and a["caption"] == "frictional plates: S shape"
    assert a["S"] == pytest.approx(0.2) and c["S"] == pytest.approx(0.0)   # each run's own row
    assert {k: a[k] for k in ("slope_foot", "slope_top")} == {
        k: summary["runs"][2][k] for k in ("slope_foot", "slope_top")}
    assert b == {"panel": "b", "caption": "longer drum", "point": None, "status": "not run",
                 "text": "L = 50 d: not run (its cost)"}
    assert {k: a[k] for k in ("S_blocks", "S_blocks_err")} == {
        k: summary["runs"][2][k] for k in ("S_blocks", "S_blocks_err")}
    bare = summarize(study, root, log=quiet, figures=False)
    assert _without_files(bare["figures"]) == _without_files(summary["figures"])


def test_paper_panels_print_the_s_index_with_its_block_error_not_the_surface_spread():
    from drumdem.study.figures import _shape_text
    row = {"S": 0.0027, "S_err": 0.013, "S_blocks": 0.0016, "S_blocks_err": 0.0025,
           "slope_foot": 0.537, "slope_foot_err": 0.002, "slope_top": 0.470, "slope_top_err": 0.002}
    assert _shape_text(row).splitlines()[0] == "S = 0.002 ± 0.003"
    older = {k: v for k, v in row.items() if not k.startswith("S_blocks")}   # a run recorded without results.shape
    assert _shape_text(older).splitlines()[0] == "S = 0.003 ± 0.013"


@pytest.mark.parametrize("change, key", [
    ({"file": "../up.png"}, "file"),
    ({"file": "fig.svg"}, "file"),
    ({"panels": []}, "panels"),
    ({"panels": [0, 7]}, "panels[1]"),
    ({"panels": [0, True]}, "panels[1]"),
    ({"captions": ["only one"]}, "captions"),
])
def test_paper_panels_refuse_a_bad_layout_in_one_line(tmp_path, change, key):
    from drumdem.errors import InputError

    figure = {"name": "paper_panels", "file": "p.png", "panels": [0, 1], "captions": ["a", "b"], **change}
    with pytest.raises(InputError) as err:
        Study({"study": {"name": "fake", "zip": {"drum.omega": [0.4, 0.8]}, "figures": [figure]}, **TABLES})
    assert f"study.figures[0].{key}" in str(err.value) and "\n" not in str(err.value)


def test_reuse_reads_another_studys_runs_where_they_are_and_never_runs_them(tmp_path, monkeypatch):
    """study.reuse: a point whose config hash matches a run of another study is read from
    there (complete) or left to that study (in flight); only the rest would run here."""
    from drumdem.study import run_study

    study, root = _fake_study(tmp_path)          # three complete runs in tmp/fake
    partial = root / study.points[2].folder_name
    (partial / "run.json").unlink()              # point 2: in flight there (a checkpoint only)
    (partial / "checkpoint.npz").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    other = Study({"study": {"name": "other", "zip": {"drum.omega": [0.4, 0.8], "run.seed": [2, 3]},
                             "reuse": ["fake"], "figures": ["s_vs_lambda"]}, **TABLES})
    here = tmp_path / "results" / "other"
    folders = [other.folder(p, here) for p in other.points]
    assert folders == [Path("fake") / study.points[1].folder_name, Path("fake") / study.points[2].folder_name]
    ran, log = [], []
    monkeypatch.setattr("drumdem.study.runner._run_local", lambda todo, *a: ran.extend(todo))
    outcomes = run_study(other, here, jobs=1, log=log.append)
    assert ran == []                              # nothing of another study is run here
    assert outcomes[0] == {"status": "done", "skipped": True}
    assert outcomes[1]["status"] == "partial" and outcomes[1]["elsewhere"] == str(folders[1])
    summary = summarize(other, here, outcomes, log=lambda *_: None, figures=False)
    assert summary["complete"] == 1 and summary["runs"][0]["S"] == pytest.approx(0.1)
    assert summary["runs"][0]["folder"] == str(folders[0])
    assert summary["incomplete"] == [{"point": 1, "slug": other.points[1].slug, "folder": str(folders[1]),
                                      "status": "partial", "error": None}]


def test_reuse_refuses_a_folder_that_is_not_there(tmp_path, monkeypatch):
    from drumdem.errors import InputError

    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError) as err:
        Study({"study": {"name": "x", "zip": {"drum.omega": [0.4]}, "reuse": ["results/nowhere"]}, **TABLES})
    assert "study.reuse[0]" in str(err.value) and "results/nowhere" in str(err.value)
    with pytest.raises(InputError) as err:
        Study({"study": {"name": "x", "zip": {"drum.omega": [0.4]}, "reuse": "results"}, **TABLES})
    assert "study.reuse" in str(err.value)


def test_fit_legends_say_unphysical_beside_a_negative_friction():
    from drumdem.study.figures import _frictions

    assert _frictions(0.45, 0.3) == "μ_i=0.450, μ_w=0.30"
    for mu_i, mu_w in ((-0.61, 1.92), (0.4, -0.2)):
        assert _frictions(mu_i, mu_w).endswith("(unphysical: μ < 0)")


def test_a_summary_whose_runs_did_not_change_is_current_and_any_change_makes_it_stale(tmp_path):
    """A complete study run again must leave its committed summary alone (same numbers, and
    no new timestamp or last-digit churn from another CPU's BLAS); any change to what the
    summary is computed from — a run made again, a run missing, a figure file gone, the
    figures switched on — makes it stale, so the next summary is written afresh."""
    from drumdem.study import current_summary

    study, root = _fake_study(tmp_path)
    quiet = lambda *_: None  # noqa: E731
    written = summarize(study, root, log=quiet)
    assert written["inputs"] and written["code"]["drumdem"]
    assert current_summary(study, root) == json.loads((root / "summary.json").read_text())
    assert current_summary(study, root, figures=False) is None       # asked without figures: another summary
    run_json = root / study.points[1].folder_name / "run.json"
    rec = json.loads(run_json.read_text())
    run_json.write_text(json.dumps(dict(rec, results={"s_index": {"value": 0.5, "error": 0.01}})))
    assert current_summary(study, root) is None                      # a run made again
    summarize(study, root, log=quiet)
    assert current_summary(study, root) is not None
    (root / written["figures"]["side_views"]["file"]).unlink()
    assert current_summary(study, root) is None                      # a figure gone
    summarize(study, root, log=quiet)
    run_json.unlink()
    assert current_summary(study, root) is None                      # a run no longer complete


def test_the_study_command_leaves_an_up_to_date_summary_alone(tmp_path, capsys):
    """`drumdem study` on a study whose runs are all complete and unchanged keeps
    summary.json byte for byte and says so; --only-summary writes it again."""
    from drumdem.cli import main

    study, root = _fake_study(tmp_path)
    toml = tmp_path / "fake.toml"
    toml.write_text('[study]\nname = "fake"\nfigures = ["s_vs_lambda"]\n'
                    '[study.zip]\n"drum.omega" = [0.4, 0.4, 0.8]\n"run.seed" = [1, 2, 3]\n'
                    '[drum]\nR_over_d = 8\nL_over_d = 3\n[time]\nstiffness = 0.01\n')
    args = ["study", str(toml), "--out", str(root), "--no-figures"]
    assert Study.from_file(toml).points[0].hash == study.points[0].hash
    assert main(args) == 0
    first = (root / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(args) == 0
    assert "summary up to date" in capsys.readouterr().out
    assert (root / "summary.json").read_bytes() == first
    assert main(args + ["--only-summary"]) == 0
    assert json.loads((root / "summary.json").read_text())["inputs"] == json.loads(first)["inputs"]


def test_summary_flags_a_single_profile_mu_w_above_the_plates_friction(tmp_path):
    """fit_beyond_plates: a one-profile Eq. 7 fit whose μ_w exceeds the plates' μ by more than
    two standard errors is no wall friction (on frictionless plates, any such μ_w is the fit's
    degeneracy); within two errors, below the plates' μ, or without plates it is not flagged."""
    import csv

    cases = [  # (plates' μ, periodic, fitted μ_w, its error, expected flag)
        (0.0, False, 0.76, 0.28, "true"),     # frictionless plates: 0.76 > 2 × 0.28
        (0.0, False, 0.40, 0.28, "false"),    # ... within two errors of 0
        (0.3, False, 0.76, 0.28, "false"),    # 0.46 above 0.3: within two errors
        (0.3, False, 0.95, 0.20, "true"),
        (0.3, False, 0.20, 0.05, "false"),    # below the plates' μ: a wall friction
        (0.3, True, 0.90, 0.01, ""),          # periodic: no plates, no flag
    ]
    study = Study({"study": {"name": "flag", "zip": {
        "walls.plates.mu": [c[0] for c in cases], "drum.periodic": [c[1] for c in cases],
        "run.seed": list(range(1, len(cases) + 1))}}, **TABLES})
    root = tmp_path / "flag"
    for p, (_, _, mu_w, err, _) in zip(study.points, cases):
        folder = root / p.folder_name
        folder.mkdir(parents=True)
        _write_profile(folder, p.config.lam(), noise=0.002)
        fit = {"values": {"mu_i": 0.3, "mu_w": mu_w, "y0": 0.0}, "errors": {"mu_i": 0.01, "mu_w": err}}
        (folder / "run.json").write_text(json.dumps(
            {"derived": {"config_hash": p.hash}, "results": {"fit": fit}}))
    summarize(study, root, log=lambda *a: None, figures=False)
    with open(root / "summary.csv", newline="") as fh:
        flags = [row["fit_beyond_plates"] for row in csv.DictReader(fh)]
    assert flags == [c[4] for c in cases]
