"""The drum in stock YADE 2023.02a (Debian's ``yade``), behind drumdem's Engine interface.

``YadeEngine(config, threads)`` builds the same drum as :class:`drumdem.engine.NativeEngine`
from the same :class:`~drumdem.config.RunConfig`, so ``drumdem.protocol`` can drive it and the
same measurement code can read it: the engine is the only difference (README, the stock-YADE backend).

What the YADE drum is (an ordered engine list, as YADE scripts spell out the algorithm)::

    ForceResetter
    InsertionSortCollider   [Bo1_Sphere_Aabb, Bo1_Facet_Aabb, Bo1_Wall_Aabb]
    InteractionLoop         [Ig2_Sphere_Sphere_ScGeom, Ig2_Facet_Sphere_ScGeom, Ig2_Wall_Sphere_ScGeom]
                            [Ip2_ViscElMat_ViscElMat_ViscElPhys(frictAngle=MatchMaker(algo='val'))]
                            [Law2_ScGeom_ViscElPhys_Basic]
    RotationEngine          all walls, about z through the origin (rotateAroundZero)
    NewtonIntegrator        damping = 0 (YADE's default is 0.2!), gravity (0, −g, 0)

- Contact law: ``Law2_ScGeom_ViscElPhys_Basic`` with explicit ``kn, cn, ks, cs`` per material:
  normal ``F_n = k_n δ + c_n δ̇`` clipped at zero (always: YADE has no unclipped mode),
  tangential Cundall–Strack spring ``k_s`` with history, capped at ``μ F_n``, ``cs = 0``.
  That is drumdem's ``spring_slider`` law (docs/physics.md, contact law). No stock YADE law is the paper's
  regularized Coulomb: with ``ks = 0, cs > 0`` YADE's viscous shear force is never capped
  (README, the stock-YADE backend), so a config asking for ``regularized_coulomb`` is refused
  (:func:`require_spring_slider`, ``InputError`` naming ``contact.tangential``): running the
  spring–slider under a config, hash and run folder that name another law would mislabel
  the run everywhere but ``engine.info``.
- Per-contact constants: YADE combines material values as ``a1 a2/(a1 + a2)`` (its
  docstring's factor 2 is wrong, README, the stock-YADE backend), so every material carries twice the per-contact
  target and walls get the value that gives their own target with each grain material
  (:func:`material_values`); configs YADE cannot represent raise ``InputError``.
  Friction per material pair comes from a ``MatchMaker`` with ``algo='val'`` (a pair missing
  from a MatchMaker without it aborts the whole process, uncatchably).
- Shell: facets (:func:`shell_facets`, what ``geom.facetCylinder`` builds; ``shell_segments(R,
  d)`` ≥ 128 segments) with vertices at ``R/cos(π/N)``, so the flats sit at ``R`` (fewer
  segments: the corners act as lifters).
  End plates: two ``Wall`` bodies on the axis. The ViscEl law sees the wall velocity
  ``Ω ẑ × c`` at the contact point on both (rotateAroundZero sets v = Ω × pos, ω = Ω ẑ).
- Axially periodic drum: a periodic cell ``W × W × L`` (W = 4 R + 4 d, no image of the
  drum interacts with another); the shell is then built in 3 rows of facets along z (a
  facet as long as the period lets grains escape where it crosses the cell boundary).
- Insertion: the same kinds, radii and random positions as the native engine. Each batch is
  placed by a native ``Simulation.insert_random`` seeded as :meth:`NativeEngine.fill` seeds
  it, told where the grains already in the YADE drum are; YADE then lets them fall for
  ``protocol.pour_interval`` between batches. The first batch is bit-identical to the
  native engine's; later ones differ because the grains fell in a different engine.

Import: YADE is imported headless (:func:`import_yade`): from ``/usr/bin/python3`` with the
yade-double ``py`` folder on ``sys.path`` and ``OMP_NUM_THREADS`` set *before* the import
(YADE reads it once). No TCP/XML-RPC server starts that way; only the ``yade`` launcher
starts them. Inside ``yade -n -x script.py`` the running YADE is used as it is.

Every engine owns its own YADE scene (``O.addScene``), so several engines (and a user's own
scene under ``yade -x``) coexist in one process; each method switches to it and back.

Differences from the native engine that stay (see results/yade/README.md): the shell is a
128-gon, not an analytic cylinder; YADE's lever arm is ``r − δ/2``, not ``r``; YADE rotates
the stored shear force with the pair's mean spin about the normal and does not keep its
length when projecting it on the new tangent plane; ``max_overlap_seen`` is sampled at the
end of every ``advance``/``step`` call and at every ``diagnostics()``, not every step.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import sys

import numpy as np

from ..config import G, PAIR_KINDS, RunConfig
from ..errors import InputError
from .base import ExternalEngine

YADE_PY = "/usr/lib/x86_64-linux-gnu/yade-double/py"
MIN_SEGMENTS = 128

__all__ = ["YADE_PY", "require_spring_slider", "import_yade", "yade_threads", "material_values", "combine",
           "shell_segments", "shell_facets", "YadeEngine"]


def require_spring_slider(config: RunConfig):
    """Refuse a config for the YADE backend whose tangential law is not the spring–slider:
    stock YADE has no other (README, the stock-YADE backend), and a silent substitution would leave config.json,
    the config hash and the run folder naming a law the run did not use."""
    law = config["contact"]["tangential"]
    if law != "spring_slider":
        raise InputError("contact.tangential", law, "stock YADE has only the spring-slider law (README, the stock-YADE backend): "
                         "set contact.tangential=spring_slider for the yade backend "
                         "(--set contact.tangential=spring_slider)")


# ----------------------------------------------------------------------------------------
# importing YADE

def import_yade(threads: int | None = None):
    """Import stock YADE headless and return the ``yade`` module.

    ``threads`` sets ``OMP_NUM_THREADS`` before the first import (YADE reads it once; later
    calls cannot change it, see :func:`yade_threads`). Nothing listens: the TCP and XML-RPC
    servers are started only by the ``yade`` launcher (``yade.remote.runServers``), never by
    the import. YADE's banner goes to stderr, so ``--json`` outputs stay clean, and the
    ``RTLD_GLOBAL`` dlopen flag its ``__init__`` sets is undone after the import."""
    mod = sys.modules.get("yade")
    if mod is not None and hasattr(mod, "Omega"):
        return mod
    if threads is not None and threads > 0:
        os.environ["OMP_NUM_THREADS"] = str(int(threads))
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
    if not os.path.isdir(YADE_PY):
        raise RuntimeError(f"stock YADE not found: no {YADE_PY} (install Debian's yade and "
                           "python3-yade, see scripts/setup.sh)")
    if YADE_PY not in sys.path:
        sys.path.insert(0, YADE_PY)
    # libgomp reads OMP_NUM_THREADS once, when it is loaded: if drumdem's native module (or
    # anything else using OpenMP) came first, the variable set above is ignored and YADE
    # would run every parallel region on all cores (measured: 2 threads spinning against
    # each other and other jobs on a loaded 2-core machine, 20× slower). Set the
    # default explicitly; the native engine passes its own thread count to every region.
    want = int(os.environ["OMP_NUM_THREADS"])
    with contextlib.suppress(OSError, AttributeError, ValueError):
        import ctypes

        ctypes.CDLL("libgomp.so.1").omp_set_num_threads(want)
    flags = sys.getdlopenflags()
    try:
        with contextlib.redirect_stdout(sys.stderr):
            import yade  # noqa: F401  (loads every plugin; O = yade.Omega())
    finally:
        sys.setdlopenflags(flags)
    return sys.modules["yade"]


def yade_threads() -> int:
    """OpenMP threads of the imported YADE (fixed at import)."""
    yade = import_yade()
    return int(yade.Omega().numThreads)


def yade_version() -> str:
    import_yade()
    import yade.config as yc

    return str(yc.version)


# ----------------------------------------------------------------------------------------
# constants

def combine(a: float, b: float) -> float:
    """YADE's rule for a contact's kn, cn, ks, cs from the two materials' values
    (``contactParameterCalculation``): ``1/(1/a + 1/b)`` with a zero value left out, i.e.
    ``a b/(a + b)`` when both are non-zero, the other value when one is zero."""
    s = (1.0 / a if a else 0.0) + (1.0 / b if b else 0.0)
    return 1.0 / s if s else 0.0


def _close(a, b, rtol=1e-9):
    return abs(a - b) <= rtol * max(abs(a), abs(b), 1e-300)


def material_values(config: RunConfig, field: str, walls=("cylinder", "plates")) -> dict:
    """Per-material values of one constant (``kn``, ``gamma_n`` or ``kt``) such that YADE's
    :func:`combine` gives every contact the config's per-contact value (stiffness-scaled).

    Grain materials carry twice the per-contact target of their like pair (``dd`` for the
    large grains, ``ss`` for the small ones); the mixed pair ``ds`` is then fixed at their
    combination, and a wall's value ``a_w = t a_L/(a_L − t)`` is fixed by the large grains:
    configs that need other values raise :class:`~drumdem.errors.InputError` naming the key.
    Returns ``{"large", "small", <wall>...}``."""
    t = {k: config.contact(k)[field] for k in PAIR_KINDS + tuple(walls)}
    key = {"kn": "kn", "gamma_n": "gamma_n", "kt": "kt_ratio"}[field]
    a_l, a_s = 2.0 * t["dd"], 2.0 * t["ss"]
    out = {"large": a_l, "small": a_s}
    if not _close(combine(a_l, a_s), t["ds"]):
        raise InputError(f"contact.ds.{key}", config["contact"]["ds"].get(key, config["contact"][key]),
                         f"stock YADE combines material values as a1 a2/(a1 + a2): with dd and ss "
                         f"as given, the ds contact gets {field} = {combine(a_l, a_s):.6g}, "
                         f"not {t['ds']:.6g} (use the native backend)")
    for w in walls:
        tw = t[w]
        if tw == 0.0:
            a_w = 0.0
        elif a_l == 0.0:
            a_w = tw
        elif a_l > tw:
            a_w = tw * a_l / (a_l - tw)
        elif a_l == tw:
            a_w = 1e300  # rigid wall: the contact takes the grain's value
        else:
            a_w = math.nan
        ok = math.isfinite(a_w) and all(_close(combine(a_w, a), tw) for a in (a_l, a_s) if a or tw)
        if not ok:
            raise InputError(f"walls.{w}.{key}", config["walls"][w].get(key, config["contact"][key]),
                             f"stock YADE cannot give this wall {field} = {tw:.6g} against both "
                             f"grain materials ({a_l:.6g}, {a_s:.6g}) with its a1 a2/(a1 + a2) rule "
                             "(use the native backend)")
        out[w] = a_w
    return out


def shell_segments(R: float, d: float) -> int:
    """Facets around the shell: at least 128 (README, the stock-YADE backend), more for big drums so a flat is
    never wider than about d; a multiple of 4."""
    n = max(MIN_SEGMENTS, math.ceil(2.0 * math.pi * R / d))
    return 4 * math.ceil(n / 4)


def shell_facets(R: float, L: float, segments: int, rows: int = 1, material=-1, phase=0.0):
    """The cylinder wall as ``segments`` × ``rows`` rectangles of two facets each, vertices
    at ``R/cos(π/N)`` from the z axis so the flats sit at ``R``, z from 0 to L, vertices at
    the angles ``phase + 2πi/N`` (what ``geom.facetCylinder(..., wallMask=4)`` builds for one
    row with phase 0; its reference axis is z, whatever its docstring says)."""
    from yade import utils

    rv = R / math.cos(math.pi / segments)
    out = []
    for row in range(rows):
        z0, z1 = row * L / rows, (row + 1) * L / rows
        for i in range(segments):
            a0 = phase + 2 * math.pi * i / segments
            a1 = phase + 2 * math.pi * (i + 1) / segments
            x0, y0 = rv * math.cos(a0), rv * math.sin(a0)
            x1, y1 = rv * math.cos(a1), rv * math.sin(a1)
            out.append(utils.facet(((x0, y0, z0), (x1, y1, z0), (x1, y1, z1)), material=material))
            out.append(utils.facet(((x0, y0, z0), (x1, y1, z1), (x0, y0, z1)), material=material))
    return out


# ----------------------------------------------------------------------------------------

class YadeEngine(ExternalEngine):
    """The drum of a :class:`~drumdem.config.RunConfig` in stock YADE (see the module doc).

    ``threads``: OpenMP threads. YADE fixes its thread count at import: the first engine
    of a process imports YADE with ``threads`` (default: ``engine.threads``, 0 → 1, since
    two threads are no faster here, README, the stock-YADE backend); a later engine asking for fewer threads sets
    the engines' ``ompThreads``, more than the import's raises ``ValueError`` (start a new
    process). ``scene``: ``"new"`` (default) builds in a scene of its own, ``"current"``
    resets and uses the current scene (for ``yade -x`` scripts that want ``O`` to be the
    drum)."""

    name = "yade"

    def __init__(self, config: RunConfig, threads: int | None = None, scene: str = "new"):
        self.config = config
        n = threads if threads is not None else config["engine"]["threads"]
        n = int(n) if n and n > 0 else 1
        self.yade = import_yade(n)
        import yade.config as yc

        self._O = self.yade.Omega()
        self._yade_version = str(yc.version)
        have = int(self._O.numThreads)
        if n > have:
            raise ValueError(f"YADE was imported with {have} OpenMP thread(s) in this process; it "
                             f"cannot use {n}: start a new process with OMP_NUM_THREADS={n}")
        self.threads = n
        if not config["contact"]["clip"]:
            raise InputError("contact.clip", False, "stock YADE's ViscEl law always clips the normal "
                             "force at zero (README, the stock-YADE backend): use the native backend for clip = false")
        require_spring_slider(config)
        self.law_substituted = False   # kept in info(): older run folders recorded True
        self.periodic = bool(config["drum"]["periodic"])
        self.R, self.L, self.d = config.R, config.L, config.d
        self.segments = shell_segments(self.R, self.d)
        self._omega = 0.0
        self._max_overlap_seen = 0.0
        self._diag_cache = None
        O = self._O
        if scene == "new":
            self._scene = O.addScene()
        elif scene == "current":
            self._scene = O.thisScene
        else:
            raise ValueError(f"scene must be 'new' or 'current', not {scene!r}")
        with self._active():
            O.resetThisScene()
            self._build()

    # -- scene handling ------------------------------------------------------------------
    @contextlib.contextmanager
    def _active(self):
        O = self._O
        prev = O.thisScene
        if prev != self._scene:
            O.switchToScene(self._scene)
        try:
            yield O
        finally:
            if prev != self._scene:
                O.switchToScene(prev)

    # fill: ExternalEngine.fill (the native batches, YADE does the falling)

    def close(self):
        """Free the scene's bodies (the scene slot itself stays; YADE cannot remove it)."""
        with self._active() as O:
            O.resetThisScene()
        self._gids = []

    # -- building --------------------------------------------------------------------------
    def _build(self):
        W = self.yade.wrapper
        from yade import utils

        cfg, O = self.config, self._O
        rho = cfg.density
        walls = ("cylinder",) if self.periodic else ("cylinder", "plates")
        kn = material_values(cfg, "kn", walls)
        cn = material_values(cfg, "gamma_n", walls)
        ks = material_values(cfg, "kt", walls)
        self.material_constants = {k: {"kn": kn[k], "cn": cn[k], "ks": ks[k], "cs": 0.0} for k in kn}

        def material(key, label):
            c = self.material_constants[key]
            return O.materials.append(W.ViscElMat(kn=c["kn"], cn=c["cn"], ks=c["ks"], cs=0.0,
                                                  frictionAngle=math.atan(cfg.contact("dd")["mu"]),
                                                  density=rho, label=label))

        self._mat = {"large": material("large", "grain_d"), "small": material("small", "grain_small")}
        self._mat["cylinder"] = material("cylinder", "cylinder")
        if not self.periodic:
            self._mat["plates"] = material("plates", "plates")
        phi = lambda which: math.atan(cfg.contact(which)["mu"])  # noqa: E731
        m = self._mat
        pairs = [("large", "large", phi("dd")), ("large", "small", phi("ds")), ("small", "small", phi("ss")),
                 ("large", "cylinder", phi("cylinder")), ("small", "cylinder", phi("cylinder"))]
        if not self.periodic:
            pairs += [("large", "plates", phi("plates")), ("small", "plates", phi("plates")),
                      ("cylinder", "plates", 0.0)]
        self.friction_angles = {f"{a}-{b}": v for a, b, v in pairs}
        # algo='val': a pair missing from the list gets `val` instead of aborting the process
        frict = W.MatchMaker(matches=[(m[a], m[b], v) for a, b, v in pairs], algo="val", val=phi("dd"))

        if self.periodic:
            O.periodic = True
            side = 4.0 * self.R + 4.0 * self.d
            O.cell.setBox(side, side, self.L)
        # shell: N flats at distance R from the axis, side only; in a periodic cell in
        # rows shorter than half the period (a facet spanning the whole period lets grains
        # through where it crosses the cell boundary: measured, see results/yade/README.md)
        shell = shell_facets(self.R, self.L, self.segments, 3 if self.periodic else 1,
                             m["cylinder"])
        wall_ids = list(O.bodies.append(shell))
        if not self.periodic:
            wall_ids.append(O.bodies.append(utils.wall((0, 0, 0), axis=2, sense=1, material=m["plates"])))
            wall_ids.append(O.bodies.append(utils.wall((0, 0, self.L), axis=2, sense=-1, material=m["plates"])))
        self._wall_ids = wall_ids
        self._n_walls = len(wall_ids)
        self._gids: list[int] = []
        self._radii = np.zeros(0)
        self._kinds = np.zeros(0, np.uint8)
        self._masses = np.zeros(0)

        skin = cfg["time"]["skin_d"] * self.d
        self._rot = W.RotationEngine(ids=wall_ids, rotationAxis=(0, 0, 1), rotateAroundZero=True,
                                     zeroPoint=(0, 0, 0), angularVelocity=0.0, label="drum_rotation")
        self._newton = W.NewtonIntegrator(damping=0.0, gravity=(0.0, -G, 0.0), label="newton")
        self._collider = W.InsertionSortCollider(
            [W.Bo1_Sphere_Aabb(), W.Bo1_Facet_Aabb(), W.Bo1_Wall_Aabb()], verletDist=skin,
            label="collider")
        self._loop = W.InteractionLoop(
            [W.Ig2_Sphere_Sphere_ScGeom(), W.Ig2_Facet_Sphere_ScGeom(), W.Ig2_Wall_Sphere_ScGeom()],
            [W.Ip2_ViscElMat_ViscElMat_ViscElPhys(frictAngle=frict)],
            [W.Law2_ScGeom_ViscElPhys_Basic()], label="interactions")
        O.engines = [W.ForceResetter(), self._collider, self._loop, self._rot, self._newton]
        if self.threads < int(O.numThreads):
            for e in O.engines:
                e.ompThreads = self.threads
        O.dt = cfg.dt()

    def _find_engines(self):
        """Re-bind the engine handles after a scene was replaced (restore)."""
        W = self.yade.wrapper
        for e in self._O.engines:
            if isinstance(e, W.RotationEngine):
                self._rot = e
            elif isinstance(e, W.NewtonIntegrator):
                self._newton = e

    def add_grains(self, positions, radii, kinds, velocities=None, angular_velocities=None):
        """Append grains (positions (n, 3) [m], radii [m], kinds 0 = d / 1 = small, optional
        velocities [m/s] and angular velocities [rad/s]) in id order."""
        from yade import utils

        positions = np.asarray(positions, float).reshape(-1, 3)
        radii = np.asarray(radii, float).reshape(-1)
        kinds = np.asarray(kinds, np.uint8).reshape(-1)
        with self._active() as O:
            ids = []
            for k, (p, r, kd) in enumerate(zip(positions, radii, kinds)):
                b = utils.sphere(tuple(float(c) for c in p), float(r),
                                 material=self._mat["large" if kd == 0 else "small"])
                if velocities is not None:
                    b.state.vel = tuple(float(c) for c in velocities[k])
                if angular_velocities is not None:
                    b.state.angVel = tuple(float(c) for c in angular_velocities[k])
                ids.append(O.bodies.append(b))
            self._gids.extend(ids)
            self._radii = np.concatenate([self._radii, radii])
            self._kinds = np.concatenate([self._kinds, kinds])
            self._masses = np.concatenate([self._masses, [O.bodies[i].state.mass for i in ids]])
        self._diag_cache = None
        return ids

    # -- time --------------------------------------------------------------------------
    def step(self, n: int):
        n = int(n)
        if n <= 0:
            return
        with self._active() as O:
            # O.step() in a loop: O.run(n, True) polls for the end with a ~40 ms sleep per
            # call (measured), which would dominate short advances; the physics is the same
            step = O.step
            for _ in range(n):
                step()
        self._diag_cache = None
        self._track_overlap()

    def advance(self, t: float) -> int:
        """Advance by round(t/dt) steps (as the native engine does); returns the steps."""
        n = int(round(t / self.dt))
        self.step(n)
        return n

    def set_omega(self, omega: float):
        self._omega = float(omega)
        with self._active():
            self._rot.angularVelocity = self._omega

    @property
    def omega(self):
        return self._omega

    @property
    def time(self):
        with self._active() as O:
            return float(O.time)

    @property
    def dt(self):
        with self._active() as O:
            return float(O.dt)

    @property
    def steps(self):
        with self._active() as O:
            return int(O.iter)

    @property
    def n(self):
        return len(self._gids)

    # -- state, id order ---------------------------------------------------------------
    def _vec(self, attr):
        if not self._gids:
            return np.zeros((0, 3))
        with self._active() as O:
            bodies = O.bodies
            return np.array([getattr(bodies[i].state, attr) for i in self._gids], dtype=float)

    def positions(self):
        """Grain centres (N, 3) [m], id order; z wrapped into [0, L) in a periodic drum."""
        p = self._vec("pos")
        if self.periodic and len(p):
            p[:, 2] = np.mod(p[:, 2], self.L)
        return p

    def velocities(self):
        return self._vec("vel")

    def angular_velocities(self):
        return self._vec("angVel")

    def _contacts(self):
        """(max overlap, grain contacts, wall contacts, elastic energy) over real interactions."""
        deepest, grain, wall, elastic = 0.0, 0, 0, 0.0
        nw = self._n_walls
        for i in self._O.interactions:
            if not i.isReal:
                continue
            delta = i.geom.penetrationDepth
            if delta <= 0.0:
                continue
            deepest = max(deepest, delta)
            elastic += 0.5 * i.phys.kn * delta * delta
            if i.id1 < nw or i.id2 < nw:
                wall += 1
            else:
                grain += 1
        return deepest, grain, wall, elastic

    def _track_overlap(self):
        with self._active():
            deepest = self._contacts()[0]
        self._max_overlap_seen = max(self._max_overlap_seen, deepest)

    def diagnostics(self) -> dict:
        with self._active() as O:
            key = (O.iter, self.n)
            if self._diag_cache and self._diag_cache[0] == key:
                return dict(self._diag_cache[1])
            deepest, grain, wall, elastic = self._contacts()
            time_, steps = float(O.time), int(O.iter)
        self._max_overlap_seen = max(self._max_overlap_seen, deepest)
        x, v, w = self.positions(), self.velocities(), self.angular_velocities()
        m, r = self._masses, self._radii
        trans = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v))) if self.n else 0.0
        rot = 0.5 * float(np.sum(0.4 * m * r * r * np.einsum("ij,ij->i", w, w))) if self.n else 0.0
        rho = np.hypot(x[:, 0], x[:, 1]) if self.n else np.zeros(0)
        out_mask = rho > self.R
        if not self.periodic:
            out_mask |= (x[:, 2] < 0.0) | (x[:, 2] > self.L)
        d = {
            "time": time_, "steps": steps, "n": self.n,
            "kinetic_energy": trans + rot, "translational_energy": trans, "rotational_energy": rot,
            "elastic_energy": elastic,
            "gravity_energy": float(np.sum(m * G * x[:, 1])) if self.n else 0.0,
            "grain_contacts": grain, "wall_contacts": wall, "contacts": grain + wall,
            "max_overlap": deepest, "max_overlap_seen": self._max_overlap_seen,
            "outside": int(np.count_nonzero(out_mask)),
            "momentum": (m[:, None] * v).sum(axis=0).tolist() if self.n else [0.0, 0.0, 0.0],
        }
        self._diag_cache = (key, d)
        return dict(d)

    def reset_max_overlap(self):
        """Start a new "largest overlap seen" (the protocol does it when the drum starts)."""
        self._max_overlap_seen = 0.0

    # -- checkpoints -----------------------------------------------------------------------
    def state(self, compact: bool = False) -> dict:
        """The whole YADE scene (``O.sceneToString``, YADE's binary serialization: bodies,
        interactions with their shear-force history, engines, time) plus this wrapper's
        bookkeeping, as numpy arrays (the protocol stores them in its .npz checkpoint);
        ``compact`` is ignored (the scene is what YADE gives)."""
        with self._active() as O:
            blob = O.sceneToString()
        meta = {"gids": self._gids, "n_walls": self._n_walls, "wall_ids": self._wall_ids,
                "omega": self._omega, "max_overlap_seen": self._max_overlap_seen,
                "mat": self._mat, "segments": self.segments}
        return {"yade_scene": np.frombuffer(blob, dtype=np.uint8).copy(),
                "yade_meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8).copy(),
                "radii": self._radii.copy(), "kinds": self._kinds.astype(float),
                "masses": self._masses.copy(), "omega": np.array([self._omega])}

    def restore(self, state: dict):
        """Continue from :meth:`state`. See results/yade/README.md for how exactly a restored
        YADE scene continues (its collider rebuilds its sorted lists)."""
        meta = json.loads(bytes(np.asarray(state["yade_meta"], dtype=np.uint8)).decode())
        blob = bytes(np.asarray(state["yade_scene"], dtype=np.uint8))
        with self._active() as O:
            O.stringToScene(blob)
            self._find_engines()
        self._gids = [int(i) for i in meta["gids"]]
        self._n_walls = int(meta["n_walls"])
        self._wall_ids = [int(i) for i in meta["wall_ids"]]
        self._mat = {k: int(v) for k, v in meta["mat"].items()}
        self._max_overlap_seen = float(meta["max_overlap_seen"])
        self._radii = np.asarray(state["radii"], float).copy()
        self._kinds = np.asarray(state["kinds"]).astype(np.uint8)
        self._masses = np.asarray(state["masses"], float).copy()
        self._diag_cache = None
        self.set_omega(float(np.asarray(state.get("omega", [meta["omega"]])).reshape(-1)[0]))

    def save(self, path):
        """YADE's own scene file (``O.save``; ``.yade.gz``/``.xml.bz2``… by extension), which a
        YADE user can open with ``yade FILE``."""
        with self._active() as O:
            O.save(os.fspath(path))

    # -- provenance ------------------------------------------------------------------------
    def fingerprint(self, state=None):
        """None: a YADE scene is not checked on resume (YADE's build is Debian's, fixed)."""
        return None

    def info(self) -> dict:
        with self._active() as O:
            omp = int(O.numThreads)
        return {
            "backend": "yade",
            "yade_version": self._yade_version,
            "yade_py": YADE_PY,
            "threads": self.threads,
            "openmp_threads_at_import": omp,
            "law": "Law2_ScGeom_ViscElPhys_Basic (Cundall–Strack spring–slider, cs = 0, "
                   "normal force clipped at zero)",
            "tangential": "spring_slider",
            "tangential_requested": self.config["contact"]["tangential"],
            "law_substituted": self.law_substituted,
            "shell": f"{self.segments} facet segments, radius R/cos(pi/N) (flats at R)",
            "plates": None if self.periodic else "Wall bodies z = 0, z = L",
            "periodic": self.periodic,
            "material_constants": self.material_constants,
            "friction_angles": self.friction_angles,
            "collider_verlet_dist": self.config["time"]["skin_d"] * self.d,
            "max_overlap_seen_sampling": "end of every advance/step call and every diagnostics()",
        }
