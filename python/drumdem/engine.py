"""Engines behind a run: the native C++ engine, and (drumdem.backends.yade) stock YADE.

Both expose the same small interface, which is all the protocol (drumdem.protocol) and the
measurements use, so the engine is the only difference between two backends:

    Engine(config, threads)            build an empty drum from a RunConfig
    .fill(seed) -> int                 random non-overlapping insertion of N grains
    .advance(t)                        integrate for t seconds (whole steps)
    .set_omega(omega)                  drum rotation rate [rad/s]
    .time, .dt, .n                     simulated time [s], time step [s], grain count
    .positions() .velocities() .radii() .kinds()      numpy arrays, id order
    .angular_velocities() .masses() (optional)        numpy arrays, id order (snapshots)
    .contacts() (optional, native)     touching contacts now: rows id_i, id_j (−1−wall), F_n,
                                       F_t[3], v_t[3], sliding (snapshots: contact count and
                                       net contact force per grain)
    .contact_forces() (optional, native)  net contact force per grain [N]: the last step's
                                       force minus m g
    .diagnostics() -> dict             kinetic_energy, max_overlap, max_overlap_seen,
                                       contacts, outside (grain centres out of the drum)
    .health() -> dict (optional)       read-only: non_finite, outside, max_overlap_seen (the
                                       run guard; without it the protocol reads the arrays)
    .reset_max_overlap()               start a new "largest overlap seen"
    .state() -> dict / .restore(dict)  checkpoint (native: bit-for-bit continuation)
    .info() -> dict                    what the engine is (recorded in run.json)
    .fingerprint() -> str | None       hash of a short fixed computation (native): a resumed
                                       run continues only on an engine that computes alike
"""
from __future__ import annotations

import numpy as np

from .config import RunConfig


def kinds_and_radii(config: RunConfig, rng: np.random.Generator):
    """The bidisperse mixture (docs/physics.md, grains) in a random order: N grains, a fraction
    `small_fraction` of diameter `small_ratio · d`."""
    n = config.grain_count()
    n_small = round(n * config["grains"]["small_fraction"])
    kinds = np.array([1] * n_small + [0] * (n - n_small), dtype=np.uint8)
    rng.shuffle(kinds)
    D, Ds = config.diameters()
    radii = np.where(kinds == 0, D / 2, Ds / 2)
    return kinds, radii


class NativeEngine:
    """The C++ engine of yade-ext/ (drumdem._drumdem.Simulation)."""

    name = "native"

    def __init__(self, config: RunConfig, threads: int | None = None):
        from . import _drumdem as E

        self.config = config
        self.params = config.sim_params(threads)
        self.sim = E.Simulation(self.params)

    # -- set-up ------------------------------------------------------------------------
    def fill(self, seed: int, pour=None) -> int:
        """Insert the config's N grains at random non-overlapping positions (docs/physics.md, protocol, step 1).
        A drum too full to take them all at once is filled in batches: the grains placed
        fall for `protocol.pour_interval` seconds, then the next batch is placed in the room
        they left. `pour(done, total)` is called after each batch."""
        cfg = self.config
        rng = np.random.default_rng(seed)
        kinds, radii = kinds_and_radii(cfg, rng)
        done, batch = 0, 0
        gap = 1e-3 * cfg.d
        while done < len(kinds):
            placed = self.sim.insert_random(radii[done:], kinds[done:], seed * 1000003 + batch, 2000, gap)
            done += placed
            batch += 1
            if pour:
                pour(done, len(kinds))
            if done < len(kinds):
                if batch > 200:
                    raise RuntimeError(f"could not insert {len(kinds) - done} of {len(kinds)} grains")
                self.sim.advance(cfg["protocol"]["pour_interval"])
        return done

    # -- time --------------------------------------------------------------------------
    def advance(self, t: float):
        self.sim.advance(t)

    def step(self, n: int):
        self.sim.step(n)

    def set_omega(self, omega: float):
        p = self.sim.params
        p.omega = omega
        self.sim.params = p

    @property
    def time(self):
        return self.sim.time

    @property
    def dt(self):
        return self.params.dt

    @property
    def n(self):
        return len(self.sim)

    # -- state -------------------------------------------------------------------------
    def positions(self):
        return self.sim.positions()

    def velocities(self):
        return self.sim.velocities()

    def radii(self):
        return self.sim.radii()

    def kinds(self):
        return self.sim.kinds()

    def angular_velocities(self):
        return self.sim.angular_velocities()

    def masses(self):
        return self.sim.masses()

    def contact_forces(self):
        """Net contact force per grain [N] (id order): the force of the last step minus
        gravity, m g — grains and walls, as the step integrated it (its dashpots saw the
        half-step velocities of velocity Verlet)."""
        p = self.sim.params
        return self.sim.forces() - self.sim.masses()[:, None] * np.asarray(p.gravity, dtype=float)

    def contacts(self):
        """Every touching contact now, recomputed from the state with the contact law. Read
        only after a step: the step leaves the Verlet list valid for the state it ends in, so
        no rebuild (nor re-sort) happens here and the trajectory is untouched."""
        return self.sim.contacts()

    def diagnostics(self) -> dict:
        return dict(self.sim.diagnostics())

    def reset_max_overlap(self):
        self.sim.reset_max_overlap_seen()

    def health(self) -> dict:
        """Read-only state check for the run guard (no list rebuild, no force evaluation: the
        trajectory is untouched): non_finite, outside (counts, first grain id), the largest
        overlap since the last reset [m] as the force passes record it every step, steps, time."""
        return dict(self.sim.health())

    @property
    def steps(self):
        return self.sim.steps

    def state(self) -> dict:
        return {k: np.asarray(v) for k, v in self.sim.save_state().items()}

    def restore(self, state: dict):
        self.sim.load_state({k: np.asarray(v, dtype=float) for k, v in state.items()})

    def info(self) -> dict:
        from . import _drumdem as E

        return {"backend": "native", "compiler": E.build_compiler(), "threads": self.params.threads}

    def fingerprint(self) -> str:
        """A hash of what this build computes with these parameters: ~300 grains thrown at
        each other in a small drum of the same walls, law, constants and dt, 0.01 s of
        collisions on one thread. Two engines with the same fingerprint integrate this run
        bit for bit alike (the engine's results do not depend on the thread count), so a
        resumed long run can check that it continues on the engine that started it."""
        import hashlib

        from . import _drumdem as E

        p = self.config.sim_params(threads=1)
        d = self.config.d
        p.radius, p.length = 5 * d, 4 * d
        p.omega = max(self.config["drum"]["omega"], 0.5)
        sim = E.Simulation(p)
        kinds = (np.arange(300) % 2).astype(np.uint8)
        D, Ds = self.config.diameters()
        radii = np.where(kinds == 0, D / 2, Ds / 2)
        n = sim.insert_random(radii, kinds, 20061, 2000, 0.0)
        rng = np.random.default_rng(20061)
        sim.set_velocities(rng.normal(0.0, 0.3, (n, 3)))
        sim.step(max(2000, round(0.01 / p.dt)))
        h = hashlib.sha256()
        for a in (sim.positions(), sim.velocities(), sim.angular_velocities()):
            h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
        return h.hexdigest()[:16]
