"""Engines behind a run: the native C++ engine, and (drumdem.backends) stock YADE and LAMMPS.

:class:`Engine` is the interface, an abstract base class every engine derives from; it is all
the protocol stages (drumdem.stages), the run (drumdem.protocol), the measurements
(drumdem.measurements), the cross-checks and the bench use, so the engine is the only
difference between two backends:

    Engine(config, threads)            build an empty drum from a RunConfig
    .fill(seed, pour=None) -> int      random non-overlapping insertion of N grains, in
                                       batches (written once here: :meth:`Engine.fill`)
    .advance(t) / .step(n)             integrate for t seconds (whole steps) / n steps
    .set_omega(omega)                  drum rotation rate [rad/s]
    .time, .dt, .n, .steps             simulated time [s], time step [s], grain count, steps
    .positions() .velocities() .angular_velocities() .radii() .kinds()   numpy arrays, id order
    .masses() (optional)               numpy array [kg], id order (snapshots; else from the config)
    .contact_forces() (optional, native)  net contact force per grain [N]: the last step's
                                       force minus m g (snapshots)
    .diagnostics() -> dict             kinetic_energy, max_overlap, max_overlap_seen,
                                       contacts, outside (grain centres out of the drum)
    .health() -> dict                  read-only: non_finite, outside, max_overlap_seen (the
                                       run guard); default: from the arrays (health_from_arrays)
    .reset_max_overlap()               start a new "largest overlap seen"
    .state() -> dict / .restore(dict)  checkpoint (native: bit-for-bit continuation);
                                       NotImplementedError where an engine cannot
    .contacts() -> array               touching contacts (native; others NotImplementedError)
    .info() -> dict                    what the engine is (recorded in run.json)
    .fingerprint(state=None) -> str | None
                                       hash of a short fixed computation (native), as this
                                       engine would continue `state` (a checkpoint's engine
                                       arrays) or start a fresh run: a resumed run continues
                                       only on an engine that computes alike
    .close()                           release what the engine holds (a process, files);
                                       always present, also as a context manager
"""
from __future__ import annotations

import abc
import math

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



def health_from_arrays(engine, config, tracked=None) -> dict:
    """The run guard's reading of an engine's state from its arrays alone (no engine call
    that could change the trajectory): grains with a NaN/inf state, centres outside the drum,
    the largest grain–wall overlap now or ``tracked`` (the largest the engine tracked), if
    larger, steps and time. ``engine``: anything with positions(), velocities(), radii(),
    n, time (and steps)."""
    pos, vel, rad = engine.positions(), engine.velocities(), engine.radii()
    bad = ~(np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1))
    R, L = config.R, config.L
    rho = np.hypot(pos[:, 0], pos[:, 1])
    with np.errstate(invalid="ignore"):
        out = rho > R
        wall = rho + rad - R
        if not config["drum"]["periodic"]:
            out |= (pos[:, 2] < 0) | (pos[:, 2] > L)
            wall = np.maximum(wall, np.maximum(rad - pos[:, 2], pos[:, 2] + rad - L))
    out &= ~bad
    seen = float(np.nanmax(wall, initial=0.0))
    if isinstance(tracked, float):
        seen = max(seen, tracked)
    first = lambda m: int(np.flatnonzero(m)[0]) if m.any() else -1  # noqa: E731
    return {"non_finite": int(bad.sum()), "first_non_finite": first(bad), "outside": int(out.sum()),
            "first_outside": first(out), "max_overlap_seen": seen,
            "steps": getattr(engine, "steps", None), "time": engine.time}


class Engine(abc.ABC):
    """The interface of every engine (module doc). Subclasses implement the abstract
    methods; :meth:`fill` (the batch loop), :meth:`health`, :meth:`close` and the context
    manager are shared."""

    name = "engine"
    config: RunConfig
    # True where the results do not depend on the thread count, so a run may resume on
    # another count and still continue bit for bit
    thread_count_invariant = False

    # -- set-up ------------------------------------------------------------------------
    def fill(self, seed: int, pour=None) -> int:
        """Insert the config's N grains at random non-overlapping positions (docs/physics.md,
        protocol, step 1), the same kinds, radii, RNG seeds and batches on every engine.
        A drum too full to take them all at once is filled in batches: the grains placed
        fall for `protocol.pour_interval` seconds, then the next batch is placed in the room
        they left (:meth:`_place`). `pour(done, total)` is called after each batch."""
        cfg = self.config
        rng = np.random.default_rng(seed)
        kinds, radii = kinds_and_radii(cfg, rng)
        done, batch = 0, 0
        gap = 1e-3 * cfg.d
        while done < len(kinds):
            done += self._place(radii, kinds, done, seed * 1000003 + batch, gap)
            batch += 1
            if pour:
                pour(done, len(kinds))
            if done < len(kinds):
                if batch > 200:
                    raise RuntimeError(f"could not insert {len(kinds) - done} of {len(kinds)} grains")
                self.advance(cfg["protocol"]["pour_interval"])
        return done

    @abc.abstractmethod
    def _place(self, radii, kinds, done: int, seed: int, gap: float) -> int:
        """Place as many of the grains ``radii[done:], kinds[done:]`` as fit at random
        non-overlapping positions (``Simulation.insert_random`` with ``seed``, 2000 tries,
        ``gap``) into the drum that holds the first ``done``; return how many."""

    # -- time --------------------------------------------------------------------------
    @abc.abstractmethod
    def advance(self, t: float):
        """Integrate for round(t/dt) whole steps."""

    def advance_with_final_rebuild(self, t: float):
        """``advance(t)``, its last step rebuilding the neighbour list whether or not it is
        due: the state at the end then holds list-build positions equal to its positions,
        which a checkpoint packs to almost nothing (``checkpoint_file``, x0 XOR x). The list
        is complete either way; only the order of the force sums changes. An engine
        without such a list just advances."""
        return self.advance(t)

    @abc.abstractmethod
    def step(self, n: int):
        """Integrate n steps."""

    @abc.abstractmethod
    def set_omega(self, omega: float):
        """The drum's rotation rate [rad/s]."""

    @property
    @abc.abstractmethod
    def time(self) -> float: ...

    @property
    @abc.abstractmethod
    def dt(self) -> float: ...

    @property
    @abc.abstractmethod
    def n(self) -> int: ...

    @property
    @abc.abstractmethod
    def steps(self) -> int: ...

    # -- state -------------------------------------------------------------------------
    @abc.abstractmethod
    def positions(self) -> np.ndarray: ...

    @abc.abstractmethod
    def velocities(self) -> np.ndarray: ...

    @abc.abstractmethod
    def angular_velocities(self) -> np.ndarray: ...

    @abc.abstractmethod
    def radii(self) -> np.ndarray: ...

    @abc.abstractmethod
    def kinds(self) -> np.ndarray: ...

    @abc.abstractmethod
    def diagnostics(self) -> dict: ...

    @abc.abstractmethod
    def reset_max_overlap(self): ...

    def max_overlap_tracked(self) -> float | None:
        """The largest overlap [m] this engine tracked since the last reset (None: not
        tracked); read by the default :meth:`health`."""
        return None

    def health(self) -> dict:
        """Read-only state check for the run guard (see :func:`health_from_arrays`)."""
        return health_from_arrays(self, self.config, self.max_overlap_tracked())

    def contacts(self) -> np.ndarray:
        """Touching contacts now, one row each: id_i, id_j (−1−wall for a wall: −1 cylinder,
        −2 plate z = 0, −3 plate z = L), F_n, F_t[3] (on i), v_t[3] (slip of i), sliding."""
        raise NotImplementedError(f"the {self.name} engine does not list its contacts")

    def masses(self) -> np.ndarray:
        """Grain masses [kg], id order (snapshots; where an engine has none, the snapshot
        takes them from the config's density)."""
        raise NotImplementedError(f"the {self.name} engine does not give its masses")

    def contact_forces(self) -> np.ndarray:
        """Net contact force per grain [N], id order, as the last step integrated it."""
        raise NotImplementedError(f"the {self.name} engine does not give its contact forces")

    @abc.abstractmethod
    def state(self, compact: bool = False) -> dict:
        """The whole dynamical state as numpy arrays, enough to continue bit for bit.
        ``compact``: a smaller state where the engine has one (the native engine: half a
        kick into the next step, without forces and torques); an engine without one ignores it."""

    @abc.abstractmethod
    def restore(self, state: dict): ...

    # -- provenance --------------------------------------------------------------------
    @abc.abstractmethod
    def info(self) -> dict: ...

    def fingerprint(self, state: dict | None = None) -> str | None:
        return None

    # -- end ---------------------------------------------------------------------------
    def close(self):
        """Release what the engine holds (nothing by default)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def grain_order_of(state: dict) -> int:
    """The grain memory order a native checkpoint's engine arrays continue in: their
    `grain_order`, or 0 (cells z-major) for checkpoints written before it was recorded."""
    a = state.get("grain_order")
    return 0 if a is None else int(np.asarray(a).ravel()[0])


class NativeEngine(Engine):
    """The C++ engine of yade-ext/ (drumdem._drumdem.Simulation)."""

    name = "native"
    # every force, torque and diagnostic is summed per grain in a fixed order, whatever the
    # threads (tests/physics/test_conservation.py, 1 against 2 threads)
    thread_count_invariant = True

    def __init__(self, config: RunConfig, threads: int | None = None):
        from . import _drumdem as E

        self.config = config
        self.params = config.sim_params(threads)
        self.sim = E.Simulation(self.params)

    # -- set-up ------------------------------------------------------------------------
    def _place(self, radii, kinds, done, seed, gap) -> int:
        return self.sim.insert_random(radii[done:], kinds[done:], seed, 2000, gap)

    # -- time --------------------------------------------------------------------------
    def advance(self, t: float):
        self.sim.advance(t)

    def advance_with_final_rebuild(self, t: float):
        # the step count of Simulation::advance (llround(t / dt), t > 0): q − floor(q) is exact
        q = t / self.params.dt
        n = math.floor(q)
        n += q - n >= 0.5
        if n <= 0:
            return
        self.sim.step(n - 1)   # two calls continue as one: the loop keeps no state between steps
        self.sim.request_rebuild()
        self.sim.step(1)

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

    def set_velocities(self, v):
        self.sim.set_velocities(v)

    def add_grains(self, positions, radii, kinds, velocities=None, angular_velocities=None) -> int:
        """Add grains as given (no overlap check): the bench's stacked copies and calibration
        lattice. Returns the number added."""
        n = self.sim.add_particles(np.asarray(positions, float), np.asarray(radii, float),
                                   np.asarray(kinds, np.uint8), velocities)
        if angular_velocities is not None:
            w = self.sim.angular_velocities()
            w[-len(radii):] = angular_velocities
            self.sim.set_angular_velocities(w)
        return n

    def contacts(self) -> np.ndarray:
        return np.asarray(self.sim.contacts())

    def set_contacts(self, grain, wall, dt: float | None = None):
        """Replace the contact constants of the running engine (``grain``: the three grain
        pair kinds' ContactParams, ``wall``: the walls'), and dt if given (the bench's
        stiffness ramp)."""
        p = self.sim.params
        p.grain = list(grain)
        p.wall = list(wall)
        if dt is not None:
            p.dt = dt
        self.sim.params = p

    def set_dt(self, dt: float):
        p = self.sim.params
        p.dt = dt
        self.sim.params = p

    def masses(self):
        return self.sim.masses()

    def contact_forces(self):
        """Net contact force per grain [N] (id order): the force of the last step minus
        gravity, m g — grains and walls, as the step integrated it (its dashpots saw the
        half-step velocities of velocity Verlet)."""
        p = self.sim.params
        return self.sim.forces() - self.sim.masses()[:, None] * np.asarray(p.gravity, dtype=float)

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

    def state(self, compact: bool = False) -> dict:
        # compact (while the drum turns): velocities half a kick into the next step and no
        # forces or torques, 12 of the 18 per-grain arrays; the next step drifts, evaluates
        # the forces and kicks, bit for bit as without the checkpoint (Simulation::saveState)
        return {k: np.asarray(v) for k, v in self.sim.save_state(compact).items()}

    def restore(self, state: dict):
        self.sim.load_state({k: np.asarray(v, dtype=float) for k, v in state.items()})

    def info(self) -> dict:
        from . import _drumdem as E

        return {"backend": "native", "compiler": E.build_compiler(), "build_isa": E.build_isa(),
                "kernel_isa": E.kernel_isa(), "threads": self.params.threads,
                "grain_order": self.sim.grain_order}

    def fingerprint(self, state: dict | None = None) -> str:
        """A hash of what this build computes with these parameters: ~300 grains thrown at
        each other in a small drum of the same walls, law, constants and dt, 0.01 s of
        collisions on one thread. Two engines with the same fingerprint integrate this run
        bit for bit alike (the engine's results do not depend on the thread count), so a
        resumed long run can check that it continues on the engine that started it.

        The grains' memory order sets the order of the force sums, so it is part of what is
        hashed: a fresh run's (this engine's) or, given a checkpoint's engine arrays
        `state`, the order that state continues in (order 0 when it records none)."""
        import hashlib

        from . import _drumdem as E

        order = self.sim.grain_order if state is None else grain_order_of(state)
        p = self.config.sim_params(threads=1)
        d = self.config.d
        p.radius, p.length = 5 * d, 4 * d
        p.omega = max(self.config["drum"]["omega"], 0.5)
        sim = E.Simulation(p)
        sim.grain_order = order
        kinds = (np.arange(300) % 2).astype(np.uint8)
        D, Ds = self.config.diameters()
        radii = np.where(kinds == 0, D / 2, Ds / 2)
        n = sim.insert_random(radii, kinds, 20061, 2000, 0.0)
        rng = np.random.default_rng(20061)
        sim.set_velocities(rng.normal(0.0, 0.3, (n, 3)))
        sim.step(max(2000, round(0.01 / p.dt)))
        h = hashlib.sha256()
        if order != 0:
            # this dilute test run seldom sums three forces on a grain, so it hardly feels the
            # order; name it (order 0 hashes as before the order existed: runs in flight match)
            h.update(f"grain_order={order};".encode())
        for a in (sim.positions(), sim.velocities(), sim.angular_velocities()):
            h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
        return h.hexdigest()[:16]
