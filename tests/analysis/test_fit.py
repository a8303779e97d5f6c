"""Fits of Eq. 7 to synthetic profiles (docs/physics.md, the Lambda model): known parameters come back within their
stated errors, pulls are standard normal, and the non-identifiable combination is refused."""
import glob
import json
import os
import shutil

import numpy as np
import pytest

from _shared import ROOT, run_cli

REPO = str(ROOT)

from drumdem.errors import InputError  # noqa: E402
from drumdem.fit import fit_profile, read_profile_csv  # noqa: E402
from drumdem.model import LambdaModel  # noqa: E402

X = np.arange(-0.975, 1.0, 0.05)    # bin centres of width 0.05 R across the drum
SIG = 0.01


def synthetic(mu_i, mu_w, lam, a=1.0, y0=0.0, sigma=SIG, seed=0):
    y = LambdaModel(mu_i, mu_w, lam, a)(X, 0.0, y0, follow_wall=True)
    return y + np.random.default_rng(seed).normal(0.0, sigma, X.size)


def test_noise_free_profile_is_recovered_exactly():
    y = synthetic(0.35, 0.8, 0.43, sigma=0.0)
    r = fit_profile(X, y, lam=0.43)
    assert r.values["mu_i"] == pytest.approx(0.35, abs=1e-7)
    assert r.values["mu_w"] == pytest.approx(0.8, abs=1e-7)
    assert r.residual_rms < 1e-9
    assert r.errors_scaled            # no σ given: errors from the scatter


def test_noisy_fit_within_stated_uncertainty_and_pulls_are_normal():
    truth = {"mu_i": 0.3, "mu_w": 1.0}
    pulls = []
    for seed in range(40):
        y = synthetic(truth["mu_i"], truth["mu_w"], 1.0, seed=seed)
        r = fit_profile(X, y, np.full(X.size, SIG), lam=1.0, scale_errors=False)
        assert r.n_points == int(np.sum(np.abs(X) <= 0.9)) and r.dof == r.n_points - 2
        pulls.append([(r.values[k] - truth[k]) / r.errors[k] for k in ("mu_i", "mu_w")])
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls) < 3.5)
    # 40 draws: the mean of a unit normal is within ±0.5, its std within 0.7–1.4 (>3σ bands).
    assert np.all(np.abs(pulls.mean(axis=0)) < 0.5), pulls.mean(axis=0)
    assert np.all((pulls.std(axis=0) > 0.7) & (pulls.std(axis=0) < 1.4)), pulls.std(axis=0)


def test_single_noisy_fit_with_offset():
    y = synthetic(0.35, 0.8, 0.43, y0=0.03, seed=7)
    r = fit_profile(X, y, np.full(X.size, SIG), lam=0.43, offset=True)
    for k, v in {"mu_i": 0.35, "mu_w": 0.8, "y0": 0.03}.items():
        assert abs(r.values[k] - v) < 3 * r.errors[k], (k, r.values[k], r.errors[k])
    assert r.reduced_chi2 == pytest.approx(1.0, abs=0.6)
    # The S index of the data and of the fitted model agree within the data's error.
    assert abs(r.s_index_data.value - r.s_index_model) < 3 * r.s_index_data.error


def test_fit_a_with_mu_w_fixed():
    # Truth a = 2: β = μ_w Λ/sqrt(2). With μ_w known, a is identifiable.
    y = synthetic(0.3, 1.0, 1.0, a=2.0, sigma=0.0)
    r = fit_profile(X, y, lam=1.0, mu_w=1.0, fit_a=True)
    assert r.names == ["mu_i", "a"]
    assert r.values["a"] == pytest.approx(2.0, rel=1e-6)
    assert r.beta == pytest.approx(1.0 / np.sqrt(2.0), rel=1e-6)
    y = synthetic(0.3, 1.0, 1.0, a=2.0, seed=3)
    r = fit_profile(X, y, np.full(X.size, SIG), lam=1.0, mu_w=1.0, fit_a=True)
    assert abs(r.values["a"] - 2.0) < 3 * r.errors["a"]
    assert abs(r.values["mu_i"] - 0.3) < 3 * r.errors["mu_i"]


def test_fit_mu_i_only_with_mu_w_fixed():
    y = synthetic(0.3, 1.0, 1.0, sigma=0.0)
    r = fit_profile(X, y, lam=1.0, mu_w=1.0)
    assert r.names == ["mu_i"] and r.values["mu_i"] == pytest.approx(0.3, abs=1e-8)


def test_non_identifiable_fits_raise():
    y = synthetic(0.3, 1.0, 1.0)
    with pytest.raises(InputError, match="cannot both be fitted"):
        fit_profile(X, y, lam=1.0, fit_a=True)
    with pytest.raises(InputError, match="not identifiable"):
        fit_profile(X, y, lam=0.0)
    with pytest.raises(InputError):
        fit_profile(X, y, lam=-0.5)
    with pytest.raises(InputError):
        fit_profile(X, y, lam=1.0, mu_w=0.0, fit_a=True)


def test_x_max_restricts_the_bins():
    y = synthetic(0.3, 1.0, 1.0)
    r = fit_profile(X, y, lam=1.0, x_max=0.6)
    assert r.n_points == int(np.sum(np.abs(X) <= 0.6))


def write_csv(path, x, y, sigma, header="x_over_R,y_over_R,y_std_over_R,n_samples,extra"):
    with open(path, "w") as f:
        f.write(header + "\n")
        for xi, yi in zip(x, y):
            f.write(f"{xi:.10g},{yi:.12g},{sigma:g},50,1\n")
        f.write("0.999,nan,nan,0,9\n")      # an empty bin: skipped
        f.write("0.998,0.1,0.01,0,9\n")     # zero samples: skipped


def test_read_profile_csv(tmp_path):
    p = tmp_path / "profile.csv"
    write_csv(p, X[::-1], 2 * X[::-1], 0.01)
    d = read_profile_csv(p)
    assert np.allclose(d.x, X, atol=1e-12, rtol=0) and np.allclose(d.y, 2 * X)
    assert np.all(d.sigma == 0.01) and np.all(d.n == 50)
    assert np.allclose(d.sem(), 0.01 / np.sqrt(50))
    bad = tmp_path / "bad.csv"
    bad.write_text("x_over_R,y_over_R,n_samples\n0,0,1\n")
    with pytest.raises(InputError, match="y_std_over_R"):
        read_profile_csv(bad)
    with pytest.raises(InputError, match="file not found"):
        read_profile_csv(tmp_path / "missing.csv")


# ---- command line, end to end ---------------------------------------------------------


def cli(*args):
    return run_cli(*args, timeout=60)


def test_cli_fit_end_to_end(tmp_path):
    p = tmp_path / "profile.csv"
    write_csv(p, X, synthetic(0.35, 0.8, 0.43, seed=11), SIG)
    r = cli("fit", str(p), "--lambda", "0.43", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for k, v in {"mu_i": 0.35, "mu_w": 0.8}.items():
        assert abs(out["values"][k] - v) < 3 * out["errors"][k]
    r = cli("fit", str(p), "--lambda", "0.43", "--fit-a", "--mu-w", "0.8", "--offset")
    assert r.returncode == 0, r.stderr
    assert "a     =" in r.stdout and "S index: measured" in r.stdout


@pytest.mark.parametrize("extra", [
    ("--lambda", "0.43", "--fit-a"),          # μ_w and a both free
    ("--lambda", "-1"),                       # negative Λ
    ("--lambda", "0"),                        # μ_w not identifiable at Λ = 0
    ("--lambda", "0.43", "--x-max", "0"),
])
def test_cli_fit_bad_input(tmp_path, extra):
    p = tmp_path / "profile.csv"
    write_csv(p, X, synthetic(0.35, 0.8, 0.43), SIG)
    r = cli("fit", str(p), *extra)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_cli_fit_bad_files(tmp_path):
    r = cli("fit", str(tmp_path / "nope.csv"), "--lambda", "0.4")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "nope.csv" in r.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("x_over_R,y_over_R\n0,0\n")
    r = cli("fit", str(bad), "--lambda", "0.4")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "missing column" in r.stderr


# ---- one computation: the run's headline fit and ./drumdem fit RUNFOLDER ------------------
RUN_FOLDERS = sorted(glob.glob(os.path.join(REPO, "results", "stiffness_s", "*", "run.json")))


@pytest.mark.skipif(not RUN_FOLDERS, reason="no committed run folder")
@pytest.mark.parametrize("which", [0, 1])       # frictional (Λ > 0) and frictionless plates
def test_fit_of_a_run_folder_is_the_runs_own_fit(tmp_path, which):
    src = os.path.dirname([p for p in RUN_FOLDERS if ("mu=0.3" in p) == (which == 0)][0])
    run = tmp_path / "run"
    run.mkdir()
    for f in ("run.json", "profile.csv"):
        shutil.copy(os.path.join(src, f), run / f)
    with open(run / "run.json") as fh:
        rec = json.load(fh)
    head = rec["results"]
    for target in (run, run / "profile.csv"):       # the folder, or its profile.csv
        r = cli("fit", str(target), "--json")     # Λ from run.json
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["lambda"] == rec["derived"]["Lambda"] and out["as_run"] is True
        assert set(out["values"]) == set(head["fit"]["values"])
        for k, v in head["fit"]["values"].items():   # equal but for profile.csv's 10 digits
            assert out["values"][k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
            assert out["errors"][k] == pytest.approx(head["fit"]["errors"][k], rel=1e-5, abs=1e-9), k
        assert out["chi2"] == pytest.approx(head["fit"]["chi2"], rel=1e-6)
        for k in ("value", "error", "s_c", "s_e"):  # S over the same bins as the run's
            assert out["s_index"][k] == pytest.approx(head["s_index"][k], rel=1e-6, abs=1e-12), k
    # an explicit option is an explicit fit, no longer the run's own
    r = cli("fit", str(run), "--no-offset", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["as_run"] is False and "y0" not in out["values"]


def test_fit_needs_lambda_outside_a_run_folder_and_takes_model_csvs(tmp_path):
    p = tmp_path / "profile.csv"
    write_csv(p, X, synthetic(0.35, 0.8, 0.43, seed=3), SIG)
    r = cli("fit", str(p))
    assert r.returncode == 2 and "--lambda" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    model = tmp_path / "model.csv"
    r = cli("model", "--mu-i", "0.35", "--mu-w", "0.8", "--lambda", "0.43", "--out", str(model))
    assert r.returncode == 0, r.stderr
    r = cli("fit", str(model), "--lambda", "0.43", "--sigma", "none", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["values"]["mu_i"] == pytest.approx(0.35, abs=1e-6)
    assert out["values"]["mu_w"] == pytest.approx(0.8, abs=1e-5)
    r = cli("fit", str(model), "--lambda", "0.43")   # no σ column: say how to fit it
    assert r.returncode == 2 and "missing column" in r.stderr and "--sigma none" in r.stderr


def test_fit_profile_and_joint_fit_share_one_least_squares_core(monkeypatch):
    from drumdem import fit as F

    calls = []
    core = F.least_squares_fit

    def counted(*args, **kw):
        calls.append(kw["unit_weights"])
        return core(*args, **kw)

    monkeypatch.setattr(F, "least_squares_fit", counted)
    y = synthetic(0.35, 0.8, 0.43, seed=5)
    single = F.fit_profile(X, y, np.full_like(X, SIG), lam=0.43, offset=True)
    assert calls == [False]
    calls.clear()
    joint = F.joint_fit([(X, y)], [0.43], [np.full_like(X, SIG)])
    assert calls[-1] is False and len(calls) == 2     # the start value (a single fit), then the joint fit
    assert joint.mu_i == pytest.approx(single.values["mu_i"], abs=1e-6)


def test_a_wall_term_beyond_the_plates_friction_is_said():
    from drumdem.fit import beyond_plates

    assert beyond_plates({"mu_i": 0.3, "mu_w": 0.2}, 0.3, 0.01) is None
    assert beyond_plates({"mu_i": 0.3}, 0.3, 0.01) is None
    note = beyond_plates({"mu_i": 0.307, "mu_w": 1.138}, 0.3, 0.0052)
    assert "exceeds the plates' friction coefficient 0.3" in note and "β" in note
    # with its standard error: within two of them of the plates' μ is no excess
    assert beyond_plates({"mu_w": 0.304}, 0.3, 0.042, error=0.035) is None
    assert beyond_plates({"mu_w": 0.347}, 0.3, 0.094, error=0.012) is not None


def test_a_study_says_when_its_joint_fit_puts_mu_w_beyond_the_plates(tmp_path):
    """The joint fit of a study beside its note: μ_w far above the plates' μ is read as β."""
    from drumdem.model import LambdaModel
    from drumdem.study import Study, summarize

    tables = {"drum": {"R_over_d": 8, "L_over_d": 3}, "time": {"stiffness": 0.01}}
    study = Study({"study": {"name": "j", "zip": {"drum.omega": [0.4, 0.8]}, "figures": []}, **tables})
    root = tmp_path / "j"
    x = np.linspace(-0.95, 0.95, 39)
    for p in study.points:
        folder = root / p.folder_name
        folder.mkdir(parents=True)
        y = LambdaModel(0.4, 1.2, p.config.lam())(x, 0.0, 0.0, follow_wall=True)  # μ_w = 1.2 ≫ 0.3
        write_csv(folder / "profile.csv", x, y, 0.002)
        (folder / "run.json").write_text(json.dumps({"derived": {"config_hash": p.hash, "Lambda": p.config.lam()}}))
    logged = []
    summary = summarize(study, root, log=logged.append, figures=False)
    assert summary["joint_fit"]["mu_w"]["mu_plate=0.3"] == pytest.approx(1.2, rel=1e-3)
    assert "exceeds the plates' friction coefficient 0.3" in summary["joint_fit"]["beyond_plates"]
    assert any("exceeds the plates'" in line for line in logged)
