"""Cross-check of the native engine against LAMMPS on one small drum: the same RunConfig with
the paper's law (regularized Coulomb, absolute constants, the slip cap), the same protocol
(docs/physics.md, protocol) and the same measurement code, native vs ``--backend lammps``.

The statistic is :mod:`drumdem.backends.yade_crosscheck`'s: the window is cut into ``blocks``
consecutive blocks; per bin Welch's ``t = (ȳ_native − ȳ_lammps)/sqrt(s_native² + s_lammps²)``
with s the standard error of the block means, over the bins with |x/R| ≤ 0.8 that hold
grains in every block (``compare_blocks``' keys ``*_yade`` hold the LAMMPS numbers here).

    /usr/bin/python3 -m drumdem.backends.lammps_crosscheck [quick|slow] [--ranks N] [--json]
"""
from __future__ import annotations

import json
import sys

from ..config import RunConfig
from .yade_crosscheck import compare_blocks, profile_blocks

__all__ = ["QUICK", "SLOW", "crosscheck_config", "crosscheck"]

# default suite: 457 grains, a fast drum (Fr = 0.017), the paper's law at s = 0.01
QUICK = {"run": {"name": "lammps-crosscheck-quick", "seed": 1},
         "drum": {"R_over_d": 8, "L_over_d": 3, "omega": 1.6},
         "time": {"stiffness": 0.01, "dt_divisor": 25},
         "protocol": {"transient_rotations": 0.3, "window_rotations": 1.0, "samples_per_rotation": 80}}
# pytest -m slow: R = 10 d, L = 4 d, 952 grains, 1 + 2 rotations
SLOW = {"run": {"name": "lammps-crosscheck-slow", "seed": 1},
        "drum": {"R_over_d": 10, "L_over_d": 4, "omega": 0.8},
        "time": {"stiffness": 0.01},
        "protocol": {"transient_rotations": 1.0, "window_rotations": 2.0, "samples_per_rotation": 80}}


def crosscheck_config(case="quick", backend="native") -> RunConfig:
    raw = json.loads(json.dumps(QUICK if case == "quick" else SLOW))
    raw["run"]["backend"] = backend
    return RunConfig(raw)


def crosscheck(case="quick", blocks=8, ranks=1, log=None) -> dict:
    """Both engines on the case: {"native": ..., "lammps": ..., "compare": ...}."""
    res = {"native": profile_blocks(crosscheck_config(case, "native"), blocks, 1, log),
           "lammps": profile_blocks(crosscheck_config(case, "lammps"), blocks, ranks, log)}
    c = compare_blocks(res["native"], res["lammps"])
    for k in ("y", "se", "slope"):
        c[f"{k}_lammps"] = c.pop(f"{k}_yade")
    c["slope_lammps_se"] = c.pop("slope_yade_se")
    res["compare"] = c
    return res


if __name__ == "__main__":
    args = sys.argv[1:]
    case = args[0] if args and not args[0].startswith("-") else "quick"
    ranks = int(args[args.index("--ranks") + 1]) if "--ranks" in args else 1
    r = crosscheck(case, ranks=ranks, log=lambda m: print(m, file=sys.stderr))
    c = r["compare"]
    print(f"{case}: bins {c['bins']}, blocks {c['blocks']}: mean t² {c['mean_t2']:.2f} "
          f"(expected {c['expected_mean_t2']:.2f}), |t| < 3 in {c['fraction_abs_t_below_3']:.0%}, "
          f"max |t| {c['max_abs_t']:.2f}; rms Δy/R {c['rms_difference_over_R']:.4f} vs rms s.e. "
          f"{c['rms_standard_error_over_R']:.4f}; slopes native {c['slope_native']:.4f} ± {c['slope_native_se']:.4f}, "
          f"lammps {c['slope_lammps']:.4f} ± {c['slope_lammps_se']:.4f}; wall native {r['native']['seconds']:.0f} s, "
          f"lammps {r['lammps']['seconds']:.0f} s", file=sys.stderr)
    if "--json" in args:
        from .yade_crosscheck import _jsonable

        print(json.dumps(r, default=_jsonable))
