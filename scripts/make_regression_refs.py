#!/usr/bin/python3
"""Regenerate the committed reference surface profile of the regression test
(tests/analysis/test_regression.py): the tiny case run with REFERENCE_SEEDS, averaged.

    scripts/make_regression_refs.py            # writes tests/data/regression/

The reference holds, per bin, the mean slice profile over the seeds, the seed-to-seed
standard deviation of a run's mean profile (the scatter a fresh run is compared with) and
the mean within-run standard deviation over samples. Re-run it (and commit the result)
when a change of the physics is intended to move the profiles.
"""
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))
from drumdem.fit import read_profile_csv  # noqa: E402
from drumdem.output import atomic_open  # noqa: E402
from drumdem.protocol import code_version  # noqa: E402

CASE = ROOT / "tests" / "data" / "tiny.toml"
REFERENCE_SEEDS = (1, 2, 3, 4, 5, 6)
OUT = ROOT / "tests" / "data" / "regression"


def main():
    profiles = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in REFERENCE_SEEDS:
            out = Path(tmp) / f"seed{seed}"
            subprocess.run([str(ROOT / "drumdem"), "run", str(CASE), "--out", str(out), "--quiet",
                            "--threads", "1", "--set", f"run.seed={seed}"], check=True)
            profiles.append(np.genfromtxt(out / "profile.csv", delimiter=",", names=True))
    x = profiles[0]["x_over_R"]
    y = np.array([p["y_over_R"] for p in profiles])
    s = np.array([p["y_std_over_R"] for p in profiles])
    n = np.isfinite(y).sum(axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(np.where(n >= 3, y, np.nan), axis=0)
        seed_std = np.nanstd(np.where(n >= 3, y, np.nan), axis=0, ddof=1)
        sample_std = np.nanmean(np.where(n >= 3, s, np.nan), axis=0)
    OUT.mkdir(parents=True, exist_ok=True)
    with atomic_open(OUT / "tiny_reference.csv") as fh:
        fh.write("x_over_R,y_over_R,y_seed_std_over_R,n_runs,y_sample_std_over_R\n")
        for row in zip(x, mean, seed_std, n, sample_std):
            fh.write(",".join(f"{v:.10g}" for v in row) + "\n")
    with atomic_open(OUT / "tiny_reference.json") as fh:
        json.dump({"case": str(CASE.relative_to(ROOT)), "seeds": REFERENCE_SEEDS,
                   "code": code_version()}, fh, indent=2)
    print(f"wrote {OUT / 'tiny_reference.csv'}")


if __name__ == "__main__":
    main()
