"""Group comparisons (drumdem.compare): a setting that moves the surface no more than another
realisation does gives cross/within ≈ 1; a systematic shift gives a large ratio."""
import numpy as np
import pytest

from drumdem.compare import REPRODUCES_RATIO, RunSummary, group_difference

X = np.linspace(-0.975, 0.975, 40)


def member(rng, shift=0.0, noise=0.005):
    y = 0.5 * X + shift + rng.normal(0, noise, X.size)
    return RunSummary("r", X, y, {"S": float(rng.normal(0.2, 0.01)), "mean_slope": 0.5})


def test_same_distribution_reproduces():
    rng = np.random.default_rng(3)
    ratios = [group_difference([member(rng) for _ in range(2)], [member(rng) for _ in range(2)])["ratio"]
              for _ in range(50)]
    # pairs from one distribution: the ratio scatters around 1 and mostly stays below the bar
    assert np.median(ratios) == pytest.approx(1.0, abs=0.15)
    assert np.mean(np.array(ratios) <= REPRODUCES_RATIO) > 0.9


def test_systematic_shift_is_found():
    rng = np.random.default_rng(4)
    res = group_difference([member(rng) for _ in range(2)], [member(rng, shift=0.02) for _ in range(2)])
    assert res["ratio"] > 2.5 and not res["reproduces"]
    assert res["cross_rms"] == pytest.approx(np.hypot(0.02, 0.005 * np.sqrt(2)), rel=0.2)
    assert res["scalars"]["mean_slope"]["difference"] == 0.0


# ./drumdem compare on run folders (synthetic records: the command reads only run.json and
# profile.csv, so a folder of known profiles tests it exactly)

def write_run(folder, rng, *, slope=0.5, shift=0.0, noise=0.002, stiffness=0.1, seed=1):
    import json
    folder.mkdir(parents=True)
    y = slope * X + shift + rng.normal(0, noise, X.size)
    rows = ["x_over_R,y_over_R,y_std_over_R,n_samples"] + [f"{a},{b},0.01,100" for a, b in zip(X, y)]
    (folder / "profile.csv").write_text("\n".join(rows) + "\n")
    record = {"config": {"run": {"name": folder.name, "seed": seed}, "time": {"stiffness": stiffness}},
              "derived": {"R": 0.16},
              "results": {"shape": {k: {"value": 0.0, "error": 0.004} for k in ("S", "mean_slope", "slope_foot")},
                          "bed_rotation": {"over_omega": 0.98, "over_omega_error": 0.001}},
              "diagnostics": {"max_overlap_over_d": 0.01}}
    (folder / "run.json").write_text(json.dumps(record))
    return folder


def test_compare_command_finds_a_change_of_slope_against_seeds(tmp_path):
    import json
    from _shared import run_cli
    rng = np.random.default_rng(5)
    ref = [write_run(tmp_path / f"a{s}", rng, seed=s, stiffness=0.01) for s in (1, 2)]
    other = [write_run(tmp_path / f"b{s}", rng, seed=s, slope=0.55) for s in (1, 2)]
    r = run_cli("compare", *ref, "--against", *other, "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["config_differences"] == {"run.seed": [1, 2, 1, 2], "time.stiffness": [0.01, 0.01, 0.1, 0.1]}
    assert res["scalars"]["mean_slope"]["difference"] == pytest.approx(0.05, abs=0.003)
    # the block error of a difference of two 2-run means: sqrt(2 · (sqrt(2) 0.004 / 2)²) = 0.004
    assert res["scalars"]["mean_slope"]["block_error"] == pytest.approx(0.004)
    assert not res["reproduces"] and res["ratio"] > 5
    # the profiles differ by 0.05 x̃ over |x̃| ≤ 0.8: RMS 0.05 · sqrt(mean x̃²) ≈ 0.023
    assert res["cross_rms"] == pytest.approx(0.05 * np.sqrt(np.mean(X[np.abs(X) <= 0.8] ** 2)), rel=0.15)
    text = run_cli("compare", *ref, "--against", *other)
    assert "time.stiffness: 0.01 | 0.01 | 0.1 | 0.1" in text.stdout
    assert "moves the surface more than another fill does" in text.stdout


def test_compare_command_one_run_each_has_no_verdict(tmp_path):
    from _shared import run_cli
    rng = np.random.default_rng(6)
    a, b = write_run(tmp_path / "a", rng), write_run(tmp_path / "b", rng)
    r = run_cli("compare", a, "--against", b)
    assert r.returncode == 0, r.stderr
    assert "config: the same in every run" in r.stdout
    assert "no seed-to-seed yardstick" in r.stdout


def test_compare_command_refuses_what_is_not_a_finished_run(tmp_path):
    from _shared import one_line_error, run_cli
    rng = np.random.default_rng(7)
    good = write_run(tmp_path / "good", rng)
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "checkpoint.npz").write_bytes(b"")
    one_line_error(run_cli("compare", good, "--against", unfinished), "unfinished", "run.json")
    one_line_error(run_cli("compare", good, "--against", tmp_path / "nowhere"), "not a folder")
    broken = write_run(tmp_path / "broken", rng)
    (broken / "run.json").write_text("{not json")
    one_line_error(run_cli("compare", good, "--against", broken), "not a JSON record")
    one_line_error(run_cli("compare", good, "--against", good, "--x-max", "2"), "--x-max", "(0, 1]")
