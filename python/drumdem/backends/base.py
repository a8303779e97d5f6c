"""What the engines of other programs (stock YADE, LAMMPS) share behind :class:`drumdem.engine.Engine`.

- :class:`ExternalEngine`: an engine whose grains are handed to another program batch by
  batch (:meth:`ExternalEngine.add_grains`). Its fill is the native one (the same kinds,
  radii, RNG seeds and batches, :meth:`drumdem.engine.Engine.fill`): a native helper
  ``Simulation`` is told where the grains already in the drum are and places the next batch;
  the other program does the falling between batches. It tracks the largest overlap it saw
  (``_max_overlap_seen``), which the run guard reads (:meth:`Engine.health`).
- :func:`grains_of_native_state`: the grains of a native engine state (the bench's flowing
  drum) as arrays, to hand to another program.
- :func:`bench_main`: the command line of ``drumdem.backends.<program>_bench``: the native
  engine and the program side by side at each thread / rank count, a table or JSON.
"""
from __future__ import annotations

import abc
import json
import sys

import numpy as np

from ..engine import Engine

__all__ = ["GrainArrays", "ExternalEngine", "grains_of_native_state", "bench_record", "bench_main"]


class GrainArrays:
    """radii(), kinds(), masses() of an engine that keeps ``_radii``, ``_kinds``, ``_masses``
    (id order) itself."""

    def radii(self):
        return self._radii.copy()

    def kinds(self):
        return self._kinds.copy()

    def masses(self):
        return self._masses.copy()


class ExternalEngine(GrainArrays, Engine):
    """An engine driving another program (see the module doc)."""

    _max_overlap_seen = 0.0

    @abc.abstractmethod
    def add_grains(self, positions, radii, kinds, velocities=None, angular_velocities=None):
        """Append grains (positions (n, 3) [m], radii [m], kinds 0 = d / 1 = small, optional
        velocities [m/s] and angular velocities [rad/s]) in id order."""

    def _place(self, radii, kinds, done, seed, gap) -> int:
        from .. import _drumdem as E

        helper = E.Simulation(self.config.sim_params(1))
        if done:
            helper.add_particles(self.positions(), self.radii(), self.kinds())
        placed = helper.insert_random(radii[done:], kinds[done:], seed, 2000, gap)
        if placed:
            self.add_grains(helper.positions()[done:done + placed], radii[done:done + placed],
                            kinds[done:done + placed])
        return placed

    def max_overlap_tracked(self) -> float | None:
        return self._max_overlap_seen


def grains_of_native_state(cfg, state: dict) -> dict:
    """The grains of a native engine state in id order: positions, velocities, angular
    velocities (N, 3), radii, kinds (uint8)."""
    from ..engine import NativeEngine

    eng = NativeEngine(cfg, threads=1)
    eng.restore(state)
    return {"positions": eng.positions(), "velocities": eng.velocities(),
            "angular_velocities": eng.angular_velocities(), "radii": eng.radii(),
            "kinds": eng.kinds().astype(np.uint8)}


def bench_record(backend: str, threads: int, n: int, steps: int, seconds: float, d0: dict, d1: dict,
                 d: float, warmup: int, dt: float, **extra) -> dict:
    """A bench run's record for a backend (``d0``, ``d1``: diagnostics before and after the
    timed steps, ``d``: the grain diameter [m]): the common keys, then ``extra``."""
    rec = {"backend": backend, "threads": threads, "n": n, "steps": steps, "seconds": seconds,
           "particle_steps_per_s": n * steps / seconds}
    rec.update(extra)
    rec.update({"warmup_steps": warmup, "dt": dt,
                "contacts_per_grain": 2 * d1["grain_contacts"] / n,
                "kinetic_energy_per_grain": d1["kinetic_energy"] / n,
                "kinetic_energy_per_grain_before": d0["kinetic_energy"] / n,
                "max_overlap_over_d": d1["max_overlap"] / d, "outside": d1["outside"]})
    return rec


def bench_main(a, counts, prepare, bench_other):
    """The bench loop of a backend's command line (``a``: its parsed arguments, ``a.steps``,
    ``a.json``): ``prepare(log) -> (cfg, state)``, then for each ``(native_counts,
    other_counts)`` of ``counts`` the native runs (:func:`drumdem.bench.bench_native`) at
    those thread counts, then ``bench_other(count, log)`` at the others; the runs as a table
    (through log) and, with ``a.json``, as JSON on stdout."""
    from ..bench import bench_native, machine

    log = (lambda m: print(m, file=sys.stderr)) if a.json else print
    cfg, state = prepare(log)
    runs = []
    for first, second in counts:
        for c in first:
            runs.append(bench_native(cfg, state, a.steps, c))
        for c in second:
            runs.append(bench_other(c, log))
    for r in runs:
        log(f"  {r['backend']:7s} threads={r['threads']}  N={r['n']:6d}  steps={r['steps']}  "
            f"{r['seconds']:8.2f} s  {r['particle_steps_per_s']:.3e} particle-steps/s")
    if a.json:
        print(json.dumps({"runs": runs, "machine": machine()}, default=float))
    return 0
