"""Studies (docs/physics.md, the paper's cases; docs/commands.md): expansion of a study file into validated run configs and
hash-stable folders, the joint μ_i/μ_w fit, and real tiny studies run through
``./drumdem study``: complete runs skipped, a study killed with SIGKILL resumed, a failing
run reported while the figures are still written, and the same on a Dask cluster started
here on 127.0.0.1 (and stopped again: no listening socket left behind)."""
import contextlib
import csv
import glob
import json
import math
import os
import re
import signal
import socket
import subprocess
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drumdem.errors import InputError
from drumdem.fit import fit_profile
from drumdem.model import LambdaModel
from drumdem.study import Study, _sanitize, joint_fit, point_status

from _shared import DRUMDEM, ROOT, run_cli

# tests/data/tiny.toml, shortened: R = 8 d, L = 3 d, Ω = 1 rad/s, s = 0.01, N ≈ 460
TINY = {
    "run": {"seed": 1},
    "drum": {"R_over_d": 8, "L_over_d": 3, "omega": 1.0},
    "time": {"stiffness": 0.01},
    "protocol": {"transient_rotations": 0.1, "window_rotations": 0.1, "samples_per_rotation": 60},
    "output": {"snapshots": 0, "pictures": False},
}


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return repr(v)


def write_study(path, study, tables=None):
    """A study TOML: the [study] table (with grid/zip/labels sub-tables) plus run tables."""
    tables = TINY if tables is None else tables
    lines = ["[study]"]
    subs = {}
    for k, v in study.items():
        if isinstance(v, dict):
            subs[k] = v
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in subs.items():
        lines.append(f"[study.{k}]")
        lines += [f'"{kk}" = {_toml_value(vv)}' for kk, vv in v.items()]
    for sec, t in tables.items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in t.items()]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def drumdem(*args, **kw):
    return run_cli(*args, **kw)


def raw(study, tables=None):
    return {"study": study, **(TINY if tables is None else tables)}


# ------------------------------------------------------------------------------------------
# expansion

def test_grid_is_a_cartesian_product_last_key_fastest():
    s = Study(raw({"name": "g", "grid": {"drum.omega": [0.4, 0.8], "drum.L_over_d": [5, 10]}}))
    got = [(p.config["drum"]["omega"], p.config["drum"]["L_over_d"]) for p in s.points]
    assert got == [(0.4, 5), (0.4, 10), (0.8, 5), (0.8, 10)]
    assert [p.slug for p in s.points] == ["omega=0.4_L_over_d=05", "omega=0.4_L_over_d=10",
                                          "omega=0.8_L_over_d=05", "omega=0.8_L_over_d=10"]
    assert s.swept == ["drum.omega", "drum.L_over_d"]
    # the rest of the config is the study file's
    assert all(p.config["drum"]["R_over_d"] == 8 and p.config["time"]["stiffness"] == 0.01 for p in s.points)


def test_bare_dotted_keys_equal_quoted_ones():
    a = Study(raw({"name": "g", "grid": {"drum.omega": [0.4, 0.8]}}))
    b = Study(raw({"name": "g", "grid": {"drum": {"omega": [0.4, 0.8]}}}))  # drum.omega = [...] in TOML
    assert [p.folder_name for p in a.points] == [p.folder_name for p in b.points]


def test_zip_takes_lists_together():
    s = Study(raw({"name": "z", "zip": {"drum.R_over_d": [20, 10, 20], "drum.L_over_d": [5, 5, 10],
                                        "drum.omega": [0.2, 0.8, 0.8]}}))
    assert [(p.config["drum"]["R_over_d"], p.config["drum"]["L_over_d"], p.config["drum"]["omega"])
            for p in s.points] == [(20, 5, 0.2), (10, 5, 0.8), (20, 10, 0.8)]
    lams = [p.config.lam() for p in s.points]
    assert max(lams) - min(lams) < 1e-12  # Fig. 5: one Λ


def test_zip_lists_of_unequal_length_rejected():
    with pytest.raises(InputError) as e:
        Study(raw({"name": "z", "zip": {"drum.R_over_d": [20, 10], "drum.omega": [0.2]}}))
    assert "study.zip" in str(e.value) and "equal" in str(e.value)


def test_grid_times_zip_and_several_zip_groups():
    s = Study(raw({"name": "gz", "grid": {"walls.plates.mu": [0.3, 0.0]},
                   "zip": {"drum.L_over_d": [5, 10, 20], "drum.omega": [0.2, 0.4, 0.8]}}))
    combos = [(p.config.contact("plates")["mu"], p.config["drum"]["L_over_d"], p.config["drum"]["omega"])
              for p in s.points]
    assert len(combos) == 6 and len(set(combos)) == 6
    assert {(L, om) for _, L, om in combos} == {(5, 0.2), (10, 0.4), (20, 0.8)}
    assert s.points[0].slug == "plates.mu=0.3_L_over_d=05_omega=0.2"
    two = Study(raw({"name": "zz", "zip": [{"drum.L_over_d": [5, 10], "drum.omega": [0.2, 0.4]},
                                           {"run.seed": [1, 2]}]}))
    assert len(two.points) == 4
    assert {(p.config["drum"]["L_over_d"], p.config["run"]["seed"]) for p in two.points} == \
        {(5, 1), (5, 2), (10, 1), (10, 2)}


def test_labels_name_the_points():
    s = Study(raw({"name": "l", "grid": {"walls.plates.mu": [0.3, 0.0], "drum.L_over_d": [5, 10]},
                   "labels": {"walls.plates.mu": ["frictional", "frictionless"], "drum.L_over_d": "L/d"}}))
    assert [p.label for p in s.points] == ["frictional, L/d=5", "frictional, L/d=10",
                                           "frictionless, L/d=5", "frictionless, L/d=10"]
    with pytest.raises(InputError, match="one label per value"):
        Study(raw({"name": "l", "grid": {"drum.L_over_d": [5, 10]}, "labels": {"drum.L_over_d": ["a"]}}))
    with pytest.raises(InputError, match="not a swept key"):
        Study(raw({"name": "l", "grid": {"drum.L_over_d": [5, 10]}, "labels": {"drum.omega": "Ω"}}))


def test_folders_are_slug_plus_config_hash_and_stable(tmp_path):
    spec = {"name": "h", "grid": {"drum.L_over_d": [5, 10, 20]}}
    a, b = Study(raw(spec)), Study(raw(spec))
    assert [p.folder_name for p in a.points] == [p.folder_name for p in b.points]
    for p in a.points:
        assert p.folder_name == f"{p.slug}-{p.config.hash()}" and len(p.hash) == 10
        assert a.folder(p, tmp_path) == tmp_path / p.folder_name
    assert sorted(p.folder_name for p in a.points) == [p.folder_name for p in a.points]  # 05 < 10 < 20
    # the hash is the physics: not the study name, nor output settings; a physics change moves it
    other = Study(raw(dict(spec, name="renamed"), dict(TINY, output={"snapshots": 3, "pictures": True})))
    assert [p.hash for p in other.points] == [p.hash for p in a.points]
    faster = Study(raw(spec, dict(TINY, drum=dict(TINY["drum"], omega=0.9))))
    assert not {p.hash for p in faster.points} & {p.hash for p in a.points}
    # a complete folder under another slug with the same hash is reused, not rerun
    old = tmp_path / f"old-name-{a.points[1].hash}"
    old.mkdir()
    (old / "run.json").write_text("{}")
    assert a.folder(a.points[1], tmp_path) == old
    assert a.folder(a.points[0], tmp_path) == tmp_path / a.points[0].folder_name


def test_bad_value_in_one_point_names_file_point_and_key(tmp_path):
    path = write_study(tmp_path / "bad.toml", {"name": "bad", "zip": {"drum.fill": [0.5, 1.5]}})
    with pytest.raises(InputError) as e:
        Study.from_file(path)
    msg = str(e.value)
    assert str(path) in msg and "point 1" in msg and "drum.fill" in msg and "1.5" in msg
    with pytest.raises(InputError) as e:
        Study(raw({"name": "bad", "grid": {"drum.omegaa": [0.2, 0.4]}}), path)
    assert "point 0" in str(e.value) and "drum.omegaa" in str(e.value) and "unknown key" in str(e.value)
    # a bad key of the study file's own tables is not blamed on a point
    with pytest.raises(InputError) as e:
        Study(raw({"name": "bad", "grid": {"drum.omega": [0.2]}}, dict(TINY, time={"stiffnes": 1})), path)
    assert "time.stiffnes" in str(e.value) and ": point " not in str(e.value)
    # and the command line says it on one line, exit 2, nothing written
    r = drumdem("study", str(path), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "point 1" in lines[0] and "drum.fill" in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("study, match", [
    ({"name": "x", "grd": {"drum.omega": [1]}}, "study.grd"),
    ({"name": "x y", "grid": {"drum.omega": [1]}}, "study.name"),
    ({"name": "x", "grid": {"drum.omega": 1.0}}, "non-empty list"),
    ({"name": "x", "grid": {"drum.omega": []}}, "non-empty list"),
    ({"name": "x", "figures": ["fig9"]}, "unknown figure"),
    ({"name": "x", "figures": [{"name": "fig4_series", "colour": "L"}]}, "unknown option"),
    ({"name": "x", "figures": [{"name": "fig4_series", "series": "drum.nope"}]}, "series"),
    ({"name": "x", "jobs": 0}, "study.jobs"),
    ({"name": "x", "grid": {"output.snapshots": [0, 1]}}, "same physics"),
    ({"name": "x", "base": "missing.toml"}, "study.base"),
])
def test_bad_study_tables(study, match):
    with pytest.raises(InputError, match=match):
        Study(raw(study))


def test_base_config_relative_to_the_study_file(tmp_path):
    (tmp_path / "base.toml").write_text("[drum]\nR_over_d = 12\nL_over_d = 4\nomega = 0.5\n[time]\nstiffness = 0.01\n")
    (tmp_path / "sub").mkdir()
    path = write_study(tmp_path / "sub" / "s.toml", {"name": "b", "base": "../base.toml",
                                                     "grid": {"drum.L_over_d": [4, 6]}},
                       {"drum": {"omega": 0.7}})
    s = Study.from_file(path)
    assert [(p.config["drum"]["R_over_d"], p.config["drum"]["L_over_d"], p.config["drum"]["omega"])
            for p in s.points] == [(12, 4, 0.7), (12, 6, 0.7)]  # base ← study tables ← point


def test_set_applies_to_every_point_but_not_to_a_swept_key():
    s = Study(raw({"name": "o", "grid": {"drum.L_over_d": [4, 6]}}), overrides=[("drum.omega", 0.3)])
    assert all(p.config["drum"]["omega"] == 0.3 for p in s.points)
    with pytest.raises(InputError, match="swept"):
        Study(raw({"name": "o", "grid": {"drum.L_over_d": [4, 6]}}), overrides=[("drum.L_over_d", 3)])


def test_sanitize():
    assert _sanitize("a b/c=1") == "a-b-c=1"
    s = Study(raw({"name": "t", "grid": {"contact.tangential": ["regularized_coulomb", "spring_slider"]}}))
    assert [p.slug for p in s.points] == ["tangential=regularized_coulomb", "tangential=spring_slider"]


STUDY_FILES = sorted(f for f in glob.glob(str(ROOT / "studies" / "**" / "*.toml"), recursive=True)
                     if "study" in tomllib.loads(Path(f).read_text()))


def test_the_study_files_exist():
    names = {os.path.relpath(f, ROOT / "studies") for f in STUDY_FILES}
    assert {"fig2.toml", "fig4.toml", "fig5.toml", "stiffness.toml",
            "paper/fig2.toml", "paper/fig4.toml", "paper/fig5.toml"} <= names


@pytest.mark.parametrize("path", STUDY_FILES, ids=lambda f: os.path.relpath(f, ROOT / "studies"))
def test_every_study_file_expands(path, monkeypatch):
    monkeypatch.chdir(ROOT)  # study.reuse names folders from the repository root
    s = Study.from_file(path)
    assert s.points and len({p.folder_name for p in s.points}) == len(s.points)
    for p in s.points:
        p.config.derived()
    if "/paper/" in path:
        assert "bigger machines" in s.description
    if s.name.startswith("paper-fig"):   # the paper's own settings: s = 1, two rotations discarded
        assert all(p.config["time"]["stiffness"] == 1.0 and p.config["protocol"]["transient_rotations"] == 2
                   for p in s.points)
    else:
        assert all(p.config["time"]["stiffness"] in (0.01, 0.1, 1.0) for p in s.points)
    lams = {round(p.config.lam(), 3) for p in s.points}
    expected = {"fig2": {0.428}, "fig2_fast": {0.855}, "fig4": {0.428, 0.214, 0.107, 0.053, 0.0}, "fig5": {0.302},
                "fig5_fast": {0.855, 0.428},
                "stiffness": {0.302}, "paper-fig2": {0.428}, "paper-fig4": {0.302, 0.06, 0.01},
                "paper-fig5": {0.302}, "stiffness_s": {0.855}, "paper40": {0.302, 0.0, 0.214, 0.06},
                "paper-large": {0.06, 0.428, 0.302}, "s_vs_froude": {0.428, 1.047, 0.605, 0.74},
                "s_vs_lambda": {0.428, 0.214, 0.0}, "fig5_circles": {0.302}, "fig4b": {0.06}}[s.name]
    assert lams == expected


# ------------------------------------------------------------------------------------------
# the joint fit

X = np.linspace(-0.975, 0.975, 40)  # bin centres of a drum 40 d across


def synthetic(mu_i, mu_w, lam, y0, sigma, rng):
    y = LambdaModel(mu_i, mu_w, lam)(X, 0.0, y0, follow_wall=True)
    return X.copy(), y + rng.normal(0.0, sigma, X.size), np.full(X.size, sigma)


def test_joint_fit_recovers_mu_i_mu_w_from_profiles_at_several_lambda():
    rng = np.random.default_rng(7)
    mu_i, mu_w, sig = 0.40, 1.3, 0.002
    lams, y0s = [0.08, 0.2, 0.35, 0.5, 0.0], [0.01, -0.02, 0.0, 0.015, 0.005]
    data = [synthetic(mu_i, mu_w, lam, y0, sig, rng) for lam, y0 in zip(lams, y0s)]
    jf = joint_fit([(x, y) for x, y, _ in data], lams, [s for *_, s in data])
    mw, mwe = jf.single_mu_w
    assert jf.mu_i == pytest.approx(mu_i, abs=max(4 * jf.mu_i_error, 1e-3))
    assert mw == pytest.approx(mu_w, abs=max(4 * mwe, 1e-3))
    assert abs(mw - mu_w) < 0.03 and abs(jf.mu_i - mu_i) < 0.005
    assert np.allclose(jf.y0, y0s, atol=0.003)
    assert 0.5 < jf.reduced_chi2 < 1.6 and jf.success
    assert len(jf.names) == 2 + len(lams)


def test_joint_fit_of_one_profile_is_the_single_fit():
    rng = np.random.default_rng(3)
    x, y, s = synthetic(0.35, 1.0, 0.3, 0.01, 0.003, rng)
    jf = joint_fit([(x, y)], [0.3], [s])
    fr = fit_profile(x, y, s, lam=0.3, offset=True)
    assert jf.mu_i == pytest.approx(fr.values["mu_i"], abs=1e-6)
    assert jf.single_mu_w[0] == pytest.approx(fr.values["mu_w"], abs=1e-5)
    assert jf.mu_i_error == pytest.approx(fr.errors["mu_i"], rel=1e-3)


def test_joint_fit_frictionless_plates_have_no_mu_w():
    rng = np.random.default_rng(11)
    a = synthetic(0.4, 1.2, 0.43, 0.0, 0.002, rng)
    b = synthetic(0.4, 0.0, 0.43, 0.01, 0.002, rng)   # μ_plate = 0: a flat surface
    jf = joint_fit([a[:2], b[:2]], [0.43, 0.43], [a[2], b[2]], groups=["mu_plate=0.3", None])
    assert list(jf.mu_w) == ["mu_plate=0.3"]
    assert jf.mu_w["mu_plate=0.3"] == pytest.approx(1.2, abs=0.05)
    assert jf.mu_w_of(1) == 0.0 and jf.mu_i == pytest.approx(0.4, abs=0.005)


def test_joint_fit_identified_counts_independent_conditions():
    """μ_i and each μ_w are identified only by as many independent (group, Λ) conditions as
    constants: one profile, or several of one group at one Λ, leave them degenerate."""
    from drumdem.fit import joint_fit_identified
    assert joint_fit_identified([0.3]) is not None                       # one profile
    assert joint_fit_identified([0.3, 0.3, 0.3]) is not None             # seeds, or drums at one Λ
    assert joint_fit_identified([0.3, 0.15]) is None                     # two Λ
    assert joint_fit_identified([0.43, 0.43], ["mu_plate=0.3", None]) is None   # plates and none
    assert joint_fit_identified([0.43, 0.0], ["g", None]) is None        # beside a periodic drum
    assert joint_fit_identified([0.0], [None]) is None                   # μ_i alone: one condition
    # two groups at one Λ each and nothing else: three constants, two conditions
    why = joint_fit_identified([0.3, 0.3], ["mu_plate=0.3", "mu_plate=0.6"])
    assert why and "2 independent condition(s)" in why and "3 constants" in why
    assert joint_fit_identified([0.3, 0.3, 0.3], ["mu_plate=0.3", "mu_plate=0.6", None]) is None


def test_a_study_of_drums_at_one_lambda_makes_no_joint_fit(tmp_path):
    """Two drums of one Λ (two seeds): the summary says why it has no joint fit, the figures
    are drawn without the model, and each run's β is still given."""
    from drumdem.model import LambdaModel
    from drumdem.study import summarize
    tables = {"drum": {"R_over_d": 8, "L_over_d": 3}, "time": {"stiffness": 0.01}}
    study = Study({"study": {"name": "one", "zip": {"run.seed": [1, 2]},
                             "figures": ["side_views", "fig4_series"]}, **tables})
    root = tmp_path / "one"
    x = np.linspace(-0.95, 0.95, 39)
    for p in study.points:
        folder = root / p.folder_name
        folder.mkdir(parents=True)
        y = LambdaModel(0.45, 0.3, p.config.lam())(x, 0.0, 0.0, follow_wall=True)
        with open(folder / "profile.csv", "w") as fh:
            fh.write("x_over_R,y_over_R,y_std_over_R,n_samples\n")
            fh.writelines(f"{a!r},{b!r},0.002,50\n" for a, b in zip(x, y))
        (folder / "run.json").write_text(json.dumps({"derived": {"config_hash": p.hash, "Lambda": p.config.lam()}}))
    logged = []
    summary = summarize(study, root, log=logged.append, figures=True)
    assert summary["joint_fit"] is None
    assert any(n.startswith("joint fit not made: 1 independent condition(s)") for n in summary["notes"])
    assert any("joint fit not made over 2 run(s)" in line for line in logged)
    assert (root / "side_views.png").stat().st_size > 1000 and (root / "fig4_series.png").is_file()


def test_joint_fit_bad_input():
    with pytest.raises(InputError):
        joint_fit([(X, X)], [0.3, 0.4])
    with pytest.raises(InputError):
        joint_fit([(X, X)], [-1.0])


# ------------------------------------------------------------------------------------------
# real tiny studies through ./drumdem study

def summary_rows(root):
    with open(root / "summary.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_study_runs_skips_complete_and_reports_a_failed_run(tmp_path):
    # Ω = 0 is a valid config but no run (the protocol refuses a drum that does not turn)
    path = write_study(tmp_path / "s.toml", {"name": "skip", "jobs": 2, "threads": 1,
                                             "figures": ["side_views", "fig4_series", "s_vs_lambda", "eq1",
                                                         {"name": "stiffness", "reference": 0}],
                                             "grid": {"drum.omega": [1.0, 0.6, 0.0]}})
    out = tmp_path / "out"
    r = drumdem("study", str(path), "--out", str(out))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "omega=0-" in r.stdout and "not complete" in r.stdout
    s = Study.from_file(path)
    folders = [out / p.folder_name for p in s.points]
    assert all((f / "run.json").is_file() for f in folders[:2]) and not (folders[2] / "run.json").exists()
    rows = summary_rows(out)
    assert [row["status"] for row in rows] == ["done", "done", "failed"]
    assert "drum.omega" in rows[0] and rows[2]["error"]
    for col in ("N", "Lambda", "Fr", "S", "S_err", "fit_mu_i", "fit_mu_w", "fit_mu_w_err", "eq1_mu_i",
                "eq1_mu_w", "max_overlap_over_d", "fill_fraction", "wall_time_s", "folder"):
        assert rows[0][col] != "", col
    assert float(rows[0]["Lambda"]) == pytest.approx(s.points[0].config.lam())
    for row in rows[:2]:  # S = s_c / s_e - 1 (docs/physics.md, shape metrics), from the two slopes reported beside it
        # (the cells carry 10 significant digits: each slope ±5e-11 of ~0.5, so S to ~2e-10
        # absolute, however small S is)
        assert float(row["S"]) == pytest.approx(float(row["slope_centre"]) / float(row["slope_edge"]) - 1,
                                                rel=1e-9, abs=1e-9)
        # the measured shear constant: Λ_a = Λ/√a with a = γ̇/√(g/d) (docs/physics.md, the Lambda model)
        a = float(row["shear_rate"]) / math.sqrt(9.81 / s.points[0].config.d)
        assert float(row["a_measured"]) == pytest.approx(a, rel=1e-9)
        assert float(row["Lambda_a"]) == pytest.approx(float(row["Lambda"]) / math.sqrt(a), rel=1e-9)
    summ = json.loads((out / "summary.json").read_text())
    assert summ["complete"] == 2 and [f["point"] for f in summ["failed"]] == [2]
    assert summ["joint_fit"]["mu_i"] is not None
    for name in ("side_views", "fig4_series", "s_vs_lambda", "eq1", "stiffness"):  # despite the failure
        assert (out / f"{name}.png").stat().st_size > 1000, name
    assert summ["stiffness"][0]["n_bins"] > 5

    # again: the complete runs are not rerun (run.json untouched), the failing one is retried
    mtimes = [(f / "run.json").stat().st_mtime_ns for f in folders[:2]]
    r2 = drumdem("study", str(path), "--out", str(out))
    assert r2.returncode == 1
    assert "2 complete, 1 to run" in r2.stdout
    assert [(f / "run.json").stat().st_mtime_ns for f in folders[:2]] == mtimes
    dry = drumdem("study", str(path), "--out", str(out), "--dry-run")
    assert dry.returncode == 0
    listed = [ln.split() for ln in dry.stdout.splitlines() if ln.split() and ln.split()[0].isdigit()]
    assert [ln[1] for ln in listed] == ["done", "done", "todo"]
    assert [ln[7] for ln in listed] == [f.name for f in folders]
    assert "cost:" in dry.stdout and all(float(ln[6]) >= 0 for ln in listed)   # hours per run
    only = drumdem("study", str(path), "--out", str(out), "--only-summary")
    assert only.returncode == 1 and [(f / "run.json").stat().st_mtime_ns for f in folders[:2]] == mtimes
    # in a fresh folder every run is left: their rotating phases, priced at --rate
    priced = drumdem("study", str(path), "--out", str(tmp_path / "fresh"), "--dry-run", "--rate", "1000")
    assert [ln.split()[1] for ln in priced.stdout.splitlines() if ln.split() and ln.split()[0].isdigit()] == ["todo"] * 3
    steps = sum(p.config.cost()["particle_steps"] for p in s.points)
    assert steps > 0 and f"left: {steps / 1e9:.1f} 1e9 particle-steps ({steps / 1000 / 3600:.1f} h at 1e+03/s)" in priced.stdout
    assert "left:" not in dry.stdout or "left: 0.0" in dry.stdout   # only the omega = 0 run: nothing to rotate
    bad = drumdem("study", str(path), "--jobs", "0")
    assert bad.returncode == 2 and "--jobs" in bad.stderr
    for rate in ("0", "-3", "inf"):
        bad = drumdem("study", str(path), "--dry-run", "--rate", rate)
        assert bad.returncode == 2 and "--rate" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def _group_alive(pgid):
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def test_kill9_of_the_study_then_resume(tmp_path):
    tables = dict(TINY, protocol={"transient_rotations": 0.2, "window_rotations": 0.2, "samples_per_rotation": 60},
                  output={"snapshots": 0, "pictures": False, "checkpoint_interval": 0.2})
    # two seeds at one Λ: the resumed study also draws the collapse (Fig. 5) of the pair
    path = write_study(tmp_path / "k.toml", {"name": "kill", "jobs": 1, "threads": 1,
                                             "figures": ["fig5_collapse"],
                                             "grid": {"run.seed": [1, 2]}}, tables)
    out = tmp_path / "out"
    s = Study.from_file(path)
    first, second = (out / p.folder_name for p in s.points)
    proc = subprocess.Popen([DRUMDEM, "study", str(path), "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        # the first run complete, the second one mid-run (a checkpoint, no run.json)
        while not ((first / "run.json").exists() and (second / "checkpoint.npz").exists()
                   and not (second / "run.json").exists()):
            assert proc.poll() is None, "the study ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        t = time.monotonic()
        while _session_pids({proc.pid}) and time.monotonic() - t < 10:
            time.sleep(0.05)
        assert not _session_pids({proc.pid}), "a worker outlived the kill"
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert not (second / "run.json").exists()
    assert point_status(first, s.points[0].hash) == "done"
    assert point_status(second, s.points[1].hash) == "partial"
    before = (first / "run.json").stat().st_mtime_ns

    r = drumdem("study", str(path), "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 complete, 1 to run (1 to resume)" in r.stdout
    assert (first / "run.json").stat().st_mtime_ns == before   # untouched
    rec = json.loads((second / "run.json").read_text())
    assert rec["protocol"]["resumed"] >= 1                    # continued from its checkpoint
    assert not (second / "checkpoint.npz").exists()
    assert [row["status"] for row in summary_rows(out)] == ["done", "done"]
    collapse = json.loads((out / "summary.json").read_text())["collapse"]
    assert len(collapse) == 1 and collapse[0]["points"] == [0, 1]
    assert 0 < collapse[0]["spread"] and 0 < collapse[0]["separation"]
    assert "best flat surface" in collapse[0]["separation_reference"]
    assert "collapse at" in r.stdout and (out / "fig5_collapse.png").is_file()


def test_a_run_held_by_another_process_is_left_to_it_and_the_others_run(tmp_path):
    # two study processes on one tree share its runs: a point whose folder lock is held (here
    # by this test, as a second `drumdem study` or a `drumdem run` would hold it) is not
    # waited for and not run twice; the study runs the others and says who has the held one
    import fcntl

    path = write_study(tmp_path / "h.toml", {"name": "held", "jobs": 1, "threads": 1,
                                             "figures": [], "grid": {"run.seed": [1, 2]}})
    out = tmp_path / "out"
    s = Study.from_file(path)
    held, free = (out / p.folder_name for p in s.points)
    held.mkdir(parents=True)
    with open(held / ".lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fh.write("pid 4242 on elsewhere\n")
        fh.flush()
        assert point_status(held, s.points[0].hash) == "running"
        r = drumdem("study", str(path), "--out", str(out))
        assert r.returncode == 1, r.stdout + r.stderr        # not complete: one run is elsewhere
        assert "point 0: running in another process (pid 4242 on elsewhere); left to it" in r.stdout
        assert "1 of 2 run(s) not complete" in r.stdout
        assert "running in another process (pid 4242 on elsewhere)" in r.stdout.split("not complete")[1]
        assert (free / "run.json").is_file()
        assert not (held / "run.json").exists() and not (held / "checkpoint.npz").exists()
        assert [row["status"] for row in summary_rows(out)] == ["running", "done"]
        # a worker that finds the folder claimed after the study looked is left too
        from drumdem.study import run_point

        res = run_point(s.points[0].config.to_dict(), str(held), 1)
        assert res["status"] == "running" and res["holder"] == "pid 4242 on elsewhere"
    # the holder gone, the point is there to run (the same command then runs it, as any
    # interrupted point: test_study_runs_skips_complete_and_reports_a_failed_run)
    assert point_status(held, s.points[0].hash) == "todo"


# -- Dask ----------------------------------------------------------------------------------

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session_pids(sids, *, zombies=False):
    """Processes whose session id is one of `sids` (each Popen below starts a session)."""
    pids = []
    for st in glob.glob("/proc/[0-9]*/stat"):
        try:
            fields = Path(st).read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) in sids and (zombies or fields[0] != "Z"):  # fields: state, ppid, pgrp, session
            pids.append(int(st.split("/")[2]))
    return pids


def _listening():
    """{socket inode: port} of every TCP socket in LISTEN state."""
    out = {}
    for f in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if parts[3] == "0A":
                out[parts[9]] = int(parts[1].rsplit(":", 1)[1], 16)
    return out


def _ports_of(pids):
    inodes = set()
    for pid in pids:
        for fd in glob.glob(f"/proc/{pid}/fd/*"):
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    return {port for ino, port in _listening().items() if ino in inodes}


def _stop(procs):
    """SIGTERM each process group (Dask closes cleanly), then SIGKILL whatever is left (the
    multiprocessing resource tracker ignores SIGTERM)."""
    sids = {p.pid for p in procs}
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
    for pid in _session_pids(sids):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    t = time.monotonic()
    while _session_pids(sids) and time.monotonic() - t < 15:
        time.sleep(0.1)
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_study_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT / "python"))
    logs = [open(tmp_path / n, "w") for n in ("scheduler.log", "workers.log")]
    procs = []
    try:
        procs.append(subprocess.Popen(["dask-scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
                                      cwd=tmp_path, env=env, stdout=logs[0], stderr=subprocess.STDOUT,
                                      start_new_session=True))
        procs.append(subprocess.Popen(["dask-worker", addr, "--nthreads", "1", "--nworkers", "2",
                                       "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--host", "127.0.0.1",
                                       "--local-directory", str(tmp_path / "dask-work")],
                                      cwd=tmp_path, env=env, stdout=logs[1], stderr=subprocess.STDOUT,
                                      start_new_session=True))
        with distributed.Client(addr, timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
            assert len(client.scheduler_info()["workers"]) == 2
        path = write_study(tmp_path / "d.toml", {"name": "dask", "threads": 1, "figures": ["fig4_series"],
                                                 "grid": {"drum.omega": [1.0, 0.8]}})
        out = tmp_path / "out"
        r = drumdem("study", str(path), "--scheduler", addr, "--out", str(out), cwd=tmp_path)
        assert r.returncode == 0, r.stdout + r.stderr + (tmp_path / "workers.log").read_text()[-3000:]
        assert "Dask scheduler" in r.stdout
        s = Study.from_file(path)
        for p in s.points:
            rec = json.loads((out / p.folder_name / "run.json").read_text())
            assert rec["derived"]["config_hash"] == p.hash
        assert [row["status"] for row in summary_rows(out)] == ["done", "done"]
        assert (out / "summary.json").is_file() and (out / "fig4_series.png").is_file()
        # the same skip logic on the cluster: nothing to run a second time
        r2 = drumdem("study", str(path), "--scheduler", addr, "--out", str(out), cwd=tmp_path)
        assert r2.returncode == 0 and "2 complete, 0 to run" in r2.stdout

        ports = _ports_of(_session_pids({p.pid for p in procs}))
        assert port in ports and len(ports) >= 3  # scheduler, 2 workers (and their nannies)
    finally:
        _stop(procs)
        for f in logs:
            f.close()
    assert not _session_pids({p.pid for p in procs}), "a Dask process is still running"
    still = ports & set(_listening().values())
    assert not still, f"ports still listening: {sorted(still)}"


def test_dry_run_prices_a_run_not_started_at_the_nearest_sized_run_measured_on_this_machine(
        tmp_path, monkeypatch, capsys):
    """A run with no rate of its own is priced at the in-run rate of the nearest-sized run
    the results tree holds from a machine like this one (same CPU name, all its cores on the
    run, same backend): complete runs (run.json) and runs in flight (their latest segment);
    the median over the runs of that size; bounds said when the sizes differ."""
    from drumdem import cli, protocol
    from drumdem.progress import measured_rates, nearest_price, nearest_rate
    from drumdem.config import RunConfig

    cores = len(os.sched_getaffinity(0))
    results = tmp_path / "results"

    def complete(name, n, rate, cpu="Test CPU", threads=cores, backend="native"):
        f = results / "old" / name
        f.mkdir(parents=True)
        eng = {"backend": backend, "threads": threads}
        (f / "run.json").write_text(json.dumps({
            "machine": {"cpu": cpu, "cores": cores}, "engine": eng, "derived": {"N": n},
            "segments": [{"engine": eng}], "timings": {"rotate_particle_steps_per_s": rate}}))

    complete("a", 10000, 3.0e7)
    complete("b", 10500, 2.0e7)
    complete("c", 10200, 2.6e7)               # the median of a, b, c: 2.6e7
    complete("d", 40000, 9.0e9, cpu="Other")  # another machine: not counted
    complete("e", 40000, 9.0e9, threads=cores + 1)   # not on all the machine's cores
    complete("f", 40000, 9.0e9, backend="yade")      # another backend
    (results / "old" / "g").mkdir()
    (results / "old" / "g" / "run.json").write_text("not json")   # unreadable: prices nothing
    # a run in flight with 200 000-odd grains: 0.25 rotation in its latest two hours
    big = RunConfig({"drum": {"R_over_d": 40, "L_over_d": 50, "omega": 0.2},
                     "protocol": {"transient_rotations": 1, "window_rotations": 1, "samples_per_rotation": 40}})
    fl = results / "big" / "flight"
    fl.mkdir(parents=True)
    (fl / "config.json").write_text(json.dumps({"config": big.to_dict()}))
    T = 2 * math.pi / 0.2
    seg = {"phase": "spin", "started": 1000.0, "simulated_time": 3.0 + 0.25 * T, "cpu": "Test CPU",
           "engine": {"backend": "native", "threads": cores}}
    meta = {"phase": "spin", "chunk": 30, "omega": 0.2, "spin_start": 3.0, "segments": [seg],
            "saved_at": 1000.0 + 7200.0, "saved_time": 3.0 + 0.5 * T, "timings": {"rotate": 9000.0}}
    np.savez(fl / "checkpoint.npz", meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    big_rate = 0.25 / 7200 * big.cost()["steps_per_rotation"] * big.grain_count()

    rates = measured_rates(results, "Test CPU", cores)
    assert sorted((r["N"], r["backend"]) for r in rates) == [
        (10000, "native"), (10200, "native"), (10500, "native"), (40000, "yade"), (big.grain_count(), "native")]
    assert [r["rate"] for r in rates if not r["done"]] == [pytest.approx(big_rate)]
    assert measured_rates(results, "Elsewhere", cores) == [] and measured_rates(tmp_path / "none", "x", 1) == []
    near = nearest_rate(rates, 9000)
    assert near["rate"] == pytest.approx(2.6e7) and near["runs"] == 3 and near["N"] == 10000
    assert nearest_rate(rates, 150000)["rate"] == pytest.approx(big_rate)     # the nearest in ratio
    assert nearest_rate(rates, 150000, backend="yade")["rate"] == 9.0e9     # its own backend's only
    assert nearest_rate(rates, 150000, backend="lammps") is None and nearest_rate([], 5) is None

    # the study's --dry-run: each todo run priced by it, and the total at those rates (the
    # results tree here is the study folder's and the default one, results/ under the cwd)
    monkeypatch.setattr(protocol, "cpu_name", lambda: "Test CPU")
    monkeypatch.chdir(tmp_path)
    path = write_study(tmp_path / "s.toml", {"name": "priced", "zip": {"drum.R_over_d": [8, 80], "drum.L_over_d": [3, 10]}})
    assert cli.main(["study", str(path), "--out", str(results / "priced"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    s = Study.from_file(path)
    small, large = (p.config for p in s.points)
    at = [ln for ln in lines if "nearest-sized run measured on this machine" in ln]
    assert len(at) == 2, out
    h_small = small.cost()["particle_steps"] / 2.6e7 / 3600
    h_large = large.cost()["particle_steps"] / big_rate / 3600

    def hours(h):
        return f"~{h:.0f} h" if h >= 10 else f"~{h:.1f} h" if h >= 1 else f"~{h * 60:.0f} min"

    assert "median of 3 runs: 2.6e+07/s" in at[0] and hours(h_small) in at[0]
    assert f"measured on a drum of {10000 / small.grain_count():.2g}× its grains" in at[0]
    # 152 381 grains against the 190 476 in flight: the nearest, 1.25× the size
    assert str(Path("results/big/flight")) in at[1] and hours(h_large) in at[1]
    assert "measured on a drum of 1.2× its grains" in at[1]
    # a drum larger than any measured: the price is a lower bound
    near = nearest_rate(rates, 2 * big.grain_count())
    assert "a drum of 2× its grains: read it as a lower bound" in nearest_price(near, 2 * big.grain_count(), 1e12, "x")
    # ./drumdem run --dry-run prices a new run the same way
    one_toml = tmp_path / "one.toml"
    one_toml.write_text("".join(f"[{sec}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in t.items())
                                for sec, t in TINY.items()))
    assert cli.main(["run", str(one_toml), "--dry-run", "--out", str(tmp_path / "runs" / "one")]) == 0
    one = capsys.readouterr().out
    assert "nearest-sized run measured on this machine" in one and "median of 3 runs" in one
    assert f"{hours(h_small + h_large)} of one run at a time" in lines[-1]
    assert "~2 min" in nearest_price({"N": 10, "rate": 1e3, "runs": 1}, 10, 1.2e5, "x")
    # on another machine nothing is priced this way: the reference rate alone
    monkeypatch.setattr(protocol, "cpu_name", lambda: "Elsewhere")
    assert cli.main(["study", str(path), "--out", str(results / "priced"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "nearest-sized" not in out and "of one run at a time" not in out


def test_dry_run_tells_how_far_a_run_is_and_how_its_surface_looks_so_far(tmp_path):
    """run_progress reads a checkpoint's metadata and per-sample series (nothing else): the
    rotations done, the hours, and block means of the last quarter rotation sampled."""
    from drumdem.progress import progress_numbers, run_progress
    from drumdem.config import RunConfig
    from drumdem.measurements import SERIES_KEYS

    cfg = RunConfig({"drum": {"omega": 0.5}, "protocol": {"transient_rotations": 1, "window_rotations": 1,
                                                          "samples_per_rotation": 40}})
    rng = np.random.default_rng(1)
    n = 30  # 0.75 rotation: still the transient
    series = np.zeros((n, len(SERIES_KEYS)))
    want = {"mean_slope": 0.5, "S": 0.2, "slope_foot": 0.6, "slope_top": 0.4, "omega_bed": 0.45}
    for k, v in want.items():
        series[:, SERIES_KEYS.index(k)] = v + 0.01 * rng.standard_normal(n)
    meta = {"phase": "spin", "chunk": n, "omega": 0.5, "timings": {"fill": 60.0, "rotate": 3600.0}}
    folder = tmp_path / "run"
    folder.mkdir()
    np.savez(folder / "checkpoint.npz", meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), series=series)
    text = run_progress(folder, cfg)
    assert "0.75 of 2.00 rotations" in text and "1.02 h of wall time" in text
    assert "~1.7 h left at its own rate" in text  # 50 samples more at 120 s each
    assert "latest segment" not in text            # a checkpoint without saved_at / saved_time
    look = text.splitlines()[1]
    assert "0.50-0.75 rotation, transient" in look  # the last quarter rotation: 10 samples
    last = series[-10:]
    for label, k in (("mean slope", "mean_slope"), ("S", "S"), ("foot", "slope_foot"), ("top", "slope_top")):
        assert f"{label} {last[:, SERIES_KEYS.index(k)].mean():.3f} ± " in look, (label, look)
    assert f"bed {last[:, SERIES_KEYS.index('omega_bed')].mean() / 0.5:.3f} Ω" in look
    assert look.endswith("mean slope steady from 0.00 rotation")   # flat from the start
    # a surface still forming over the first quarter rotation: steady from the next block
    forming = series.copy()
    forming[:10, SERIES_KEYS.index("mean_slope")] -= 0.1
    np.savez(folder / "checkpoint.npz", meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), series=forming)
    assert run_progress(folder, cfg).endswith("mean slope steady from 0.25 rotation")
    # the latest segment's own rate, for a machine whose speed changed: resumed at 0.25
    # rotation (t0 + 0.25 T), written at 0.75 rotation two hours later → 0.25 rotation/h,
    # 1.25 rotations left → 5 h
    T = 2 * math.pi / 0.5
    seg = {"phase": "spin", "started": 1000.0, "simulated_time": 3.0 + 0.25 * T}
    slow = {**meta, "spin_start": 3.0, "segments": [{"phase": "settle"}, seg],
            "saved_at": 1000.0 + 7200.0, "saved_time": 3.0 + 0.75 * T}
    np.savez(folder / "checkpoint.npz", meta=np.frombuffer(json.dumps(slow).encode(), np.uint8), series=series)
    assert "(~5.0 h at its latest segment's 0.250 rotation/h)" in run_progress(folder, cfg)
    # the same in particle-steps per second, for pricing what is left: 0.25 rotation per hour
    frac, pps, at = progress_numbers(folder, cfg)
    assert at == 1000.0 + 7200.0
    assert frac == pytest.approx(0.75 / 2)
    assert pps == pytest.approx(0.25 / 3600 * cfg.cost()["steps_per_rotation"] * cfg.grain_count())
    assert progress_numbers(tmp_path, cfg) == (0.0, None, None)    # no checkpoint
    # one sitting so far (no resumed segment): its own average, 0.75 rotation in an hour
    np.savez(tmp_path / "checkpoint.npz", meta=np.frombuffer(json.dumps({**meta, "segments": [{"phase": "fill"}]}).encode(),
                                                               np.uint8))
    assert progress_numbers(tmp_path, cfg)[1] == pytest.approx(
        0.75 / 3600 * cfg.cost()["steps_per_rotation"] * cfg.grain_count())
    (tmp_path / "checkpoint.npz").unlink()
    for short in ({"saved_at": 1000.0 + 300.0}, {"segments": [{**seg, "phase": "settle"}]}):
        np.savez(folder / "checkpoint.npz", meta=np.frombuffer(json.dumps({**slow, **short}).encode(), np.uint8),
                 series=series)
        assert "latest segment" not in run_progress(folder, cfg)   # < 10 min of it, or not rotating
    # too few samples for blocks: the first line alone
    np.savez(folder / "checkpoint.npz", meta=np.frombuffer(json.dumps({**meta, "chunk": 5}).encode(), np.uint8),
             series=series[:5])
    assert "\n" not in run_progress(folder, cfg)


def test_dry_run_peek_draws_the_runs_in_flight(tmp_path):
    """study --dry-run --peek: a point's run killed at a checkpoint is drawn into
    <study folder>/peek/<run folder>/ (./drumdem peek), its folder untouched; --peek alone is refused."""
    import subprocess

    from _shared import DRUMDEM, kill_at_checkpoint
    from drumdem.study import Study

    path = write_study(tmp_path / "s.toml", {"name": "peeky", "grid": {"drum.omega": [1.0]}})
    root = tmp_path / "out"
    s = Study.from_file(path)
    (p,) = s.points
    folder = s.folder(p, root)
    # the point's own config as a run file: the same hash, so the study sees its run
    run_toml = tmp_path / "point.toml"
    lines = []
    for sec, table in p.config.to_dict().items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    run_toml.write_text("\n".join(lines) + "\n")
    proc = subprocess.Popen([DRUMDEM, "run", str(run_toml), "--out", str(folder), "--quiet",
                             "--set", "output.checkpoint_interval=0.5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert kill_at_checkpoint(proc, folder, min_chunk=2), "the run ended before a checkpoint could be killed"
    before = sorted(f.name for f in folder.iterdir())
    r = drumdem("study", str(path), "--out", str(root), "--dry-run", "--peek")
    assert r.returncode == 0, r.stderr
    assert "partial" in r.stdout and "peek: " in r.stdout
    look = root / "peek" / folder.name
    assert (look / "side_view.png").stat().st_size > 0 and (look / "steady_state.png").stat().st_size > 0
    assert sorted(f.name for f in folder.iterdir()) == before
    bad = drumdem("study", str(path), "--out", str(root), "--peek")
    assert bad.returncode == 2 and "--peek" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
