"""Particle-steps per second of the LAMMPS drum, beside the native engine (docs/commands.md, bench).

``bench_lammps(n_target, steps, ranks)`` times ``steps`` LAMMPS steps in the same dense
flowing state the native bench uses (:func:`drumdem.bench.prepared_state`: R = 20 d, L = 10 d
unless ``n`` asks for another length, Ω = 0.4 rad/s, s = 1, dt = 5e-6 s, the paper's law):
the native state's grains (positions, velocities, spins, radii, kinds) are read into a fresh
:class:`~drumdem.backends.lammps.LammpsEngine` (``mpirun -np ranks`` for more than one rank),
which takes ``warmup`` untimed steps (the first run does LAMMPS's set-up) and then ``steps``
timed ones: wall clock of one ``run steps pre no post no`` and its sync, nothing else.

    /usr/bin/python3 -m drumdem.backends.lammps_bench [--n N] [--steps S] [--ranks 1,2] [--json]
"""
from __future__ import annotations

import sys

from ..config import RunConfig

__all__ = ["bench_lammps"]


def bench_lammps(n_target=None, steps: int = 2000, ranks: int = 1, *, warmup: int = 200, L_over_d=None,
                 log=None) -> dict:
    from ..bench import DT, prepared_state, time_steps
    from .base import bench_record, grains_of_native_state
    from .lammps import LammpsEngine

    log = log or (lambda m: print(m, file=sys.stderr))
    cfg, state = prepared_state(10.0 if L_over_d is None else float(L_over_d), n_target, log=log)
    g = grains_of_native_state(cfg, state)
    raw = cfg.to_dict()
    raw["time"]["dt"] = DT
    raw["run"]["backend"] = "lammps"
    lcfg = RunConfig(raw)
    with LammpsEngine(lcfg, ranks) as eng:
        eng.add_grains(g["positions"], g["radii"], g["kinds"], velocities=g["velocities"],
                       angular_velocities=g["angular_velocities"])
        eng.set_omega(0.4)
        sec, d0, d1 = time_steps(eng, steps, warmup)
        info = eng.info()
        n = eng.n
    return bench_record("lammps", ranks, n, steps, sec, d0, d1, cfg.d, warmup, DT, ranks=ranks,
                        L_over_d=cfg["drum"]["L_over_d"], lammps_version=info["lammps_version"],
                        command=" ".join(info["command"]),
                        law="pair granular hooke/linear_nohistory, limit_damping; region walls")

def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(prog="python3 -m drumdem.backends.lammps_bench", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from ..bench import prepared_state
    from .base import bench_main

    ranks = [int(v) for v in a.ranks.split(",") if v.strip()]
    return bench_main(a, [([r], [r]) for r in ranks], lambda log: prepared_state(10.0, a.n, log=log),
                      lambda r, log: bench_lammps(a.n, a.steps, r, log=log))


if __name__ == "__main__":
    sys.exit(main())
