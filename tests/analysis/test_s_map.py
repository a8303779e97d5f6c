"""scripts/s_map.py on committed runs: calibration from drums other than the predicted ones,
Eq. 7's straight line for frictionless plates, a table with every column."""
import csv
import importlib.util
import json
import math

import pytest

from _shared import ROOT as REPO

STUDY = REPO / "results" / "stiffness_s"


def _s_map():
    spec = importlib.util.spec_from_file_location("s_map", REPO / "scripts" / "s_map.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not STUDY.is_dir(), reason="results/stiffness_s not present")
def test_s_map_on_the_stiffness_runs(tmp_path):
    mod = _s_map()
    mod.main([str(STUDY), "--out", str(tmp_path)])
    record = json.loads((tmp_path / "calibration.json").read_text())
    cal = record["calibration"]
    # μ_i from a frictionless drum, μ_w from a frictional one: two different runs, both s >= 0.1
    assert "plates.mu=0_" in cal["mu_i_from"] and "plates.mu=0.3" in cal["mu_w_from"]
    for model in ("eq7", "inertial"):
        assert 0.3 < cal[model]["mu_i"] < 0.8          # a friction coefficient of glass-like grains
        assert cal[model]["mu_i_err"] > 0
    rows = list(csv.DictReader(open(tmp_path / "runs.csv")))
    assert len(rows) == record["n_runs"] == 8          # s = 0.01 left out: 12 runs, 8 kept
    assert set(mod.COLUMNS) == set(rows[0])
    assert sum(r["calibration"] == "true" for r in rows) == 2
    for r in rows:
        assert float(r["stiffness"]) >= mod.MIN_STIFFNESS
        if float(r["plates_mu"]) == 0:
            # Eq. 7 with μ_w = 0 is the straight line ỹ = ỹ0 + μ_i x̃: no S at all
            assert abs(float(r["eq7_S"])) < 1e-9
            assert math.isclose(float(r["eq7_mean_slope"]), cal["eq7"]["mu_i"], rel_tol=1e-6)
    assert (tmp_path / "s_map.png").stat().st_size > 10_000
