"""The drum in Debian's LAMMPS (29 Sep 2021, ``lmp``, with MPI), behind drumdem's Engine
interface.

``LammpsEngine(config, threads, workdir=None)`` builds the drum of a
:class:`~drumdem.config.RunConfig` in LAMMPS, so :mod:`drumdem.protocol` drives it and the same
measurement code reads it: the engine is the only difference from a native run. ``threads``
is the number of MPI ranks (``engine.lammps_ranks`` when set, else ``--threads`` /
``engine.threads``, 0 → 1).

How it runs: one persistent LAMMPS process per engine (``stdbuf -oL lmp`` for one rank,
``mpirun -np N stdbuf -oL lmp`` for more; ``--allow-run-as-root`` as root) reads its input from
a pipe. Each engine call sends a few commands and a ``print "@@SYNC k"``; the engine reads
LAMMPS's screen output up to that line. Grain states come back through ``write_dump ... custom
... format float %.17g`` (exact doubles) into a hidden folder of the workdir, read once per state (cached
until the next step). Measured here: a LAMMPS process starts in 0.4–1 s; a sync alone
takes 0.06 ms, one step + dump + read of a 457-grain drum 7 ms, against seconds of stepping
per sample. A subprocess per advance would pay the start-up and the set-up every chunk. The
Python module (python3-lammps) does not load here without liblammps-dev's unversioned
``liblammps.so``, runs one rank in-process (more need mpi4py and Python under mpirun), and a
LAMMPS error there ends the Python process. The pipe keeps one code path for 1 and N ranks, and a LAMMPS error or a killed rank
ends only the LAMMPS process: the engine raises :class:`LammpsError` naming the cause and the
log.

Who fills and settles: the native engine only *places* the grains (the same kinds, radii and
random non-overlapping positions as :meth:`NativeEngine.fill`, batch by batch, seeded alike,
told where the grains already in the LAMMPS drum are: the first batch is bit-identical to the
native one), LAMMPS reads each batch (``read_data ... add append``) and does all the falling
and settling, under the same protocol loop (settle until KE/grain < settle_ke m g d). So the
settled bed, like everything after it, is LAMMPS's own; insertion is geometry, not physics,
and LAMMPS 2021's own pouring (``fix pour``) assumes gravity along −z in 3-d.

The LAMMPS drum (the deck, :func:`setup_commands`; written to ``<workdir>/in.lammps`` with
every command sent, the log to ``<workdir>/log.lammps``):

- ``atom_style sphere``, two atom types: 1 = d grains, 2 = small grains, so the three pair
  kinds dd/ds/ss are the type pairs 1-1, 1-2, 2-2. Masses from the config's density (docs/physics.md, grains,
  the data file's density column), gravity −y (``fix gravity``), ``fix nve/sphere``
  (velocity Verlet with rotations), ``timestep`` = RunConfig.dt().
- The paper's law with absolute constants, per type pair:
  ``pair_coeff i j hooke k_n γ_n tangential linear_nohistory x_γt μ damping velocity
  [limit_damping]``. Measured (tests/backends/test_lammps_backend.py): ``damping velocity`` gives a
  dashpot of exactly γ_n [kg/s]; ``linear_nohistory`` gives γ_t = x_γt · γ_n (x_γt = 10 → 5
  kg/s with γ_n = 0.5), capped at μ|F_n|; without ``limit_damping`` the normal force is NOT
  clipped (head-on e_n = 0.6418, the analytic unclipped value), with it e_n = 0.6679 (the
  clipped ODE). Stiffness scaling: k_n → s k_n, γ_n → √s γ_n, x_γt = γ_t,used/(√s γ_n).
  ``contact.tangential = "spring_slider"``: ``tangential linear_history k_t 0 μ`` (no
  tangential dashpot, as the native spring–slider).
- Slip cap (``time.tangential_bound = "cap"``): γ_t,used = min(γ_t, m_eff/(3.5 dt)) per pair
  kind (one pair_coeff each) and per wall × grain kind: every wall is one ``fix
  wall/gran/region granular`` per grain type group (``large``, ``small``), each with its own
  x_γt, so no difference remains there.
- Walls: regions ``cylinder z 0 0 R INF INF side in`` and ``plane`` z = 0 (normal +z) and
  z = L (normal −z), each ``rotate v_theta 0 0 0 0 0 1`` about the z axis, theta an
  equal-style variable Ω(t − t0) + θ0, with ``fix wall/gran/region granular ...`` (one per
  wall and grain kind: the plates' own constants give the plate friction switch). Measured:
  these walls drag (a grain on the spinning plate or cylinder accelerates at μ g along Ω ẑ ×
  r, and a grain at rest is carried at exactly Ω r). LAMMPS's own moving cylinder, ``fix
  wall/gran ... zcylinder R shear <dim> v``, cannot rotate: ``shear x`` (or y) gives no wall
  velocity at all (a grain at the bottom stays at rest), ``shear z`` slides the cylinder
  along its axis (the grain accelerates at μ g along z).
- The region's velocity is a finite difference of its angle between steps, and LAMMPS redoes
  it at every run set-up at the same step (so it is 0): the set-up's force pass of each
  ``run`` with ``pre yes`` sees the walls at rest (measured: a grain sliding on the spinning
  plate loses one step of μ g per such run; in 1-step runs it keeps only ~15 % of its drag).
  So every run is ``run N pre no post no`` except the first after a change of the atoms: a
  batch read during the fill (drum at rest), or a restore, where LAMMPS's step is set to ours
  (``reset_timestep``) and the angle restarted at Ω dt, so that the set-up, whose previous
  angle is 0 in a new process, sees the walls turning at Ω. The angle is θ0 + Ω dt (step −
  s0) on LAMMPS's ``step``; the walls are axisymmetric, only dθ/dt matters.
- Axially periodic drum: ``boundary f f p``, box z from 0 to L, no plates.
- Two or more ranks: ``processors * 1 1`` (slabs along x: the bed fills the lower half, so
  slabs along y would idle) and ``fix balance ... shift x``.
- Diagnostics from the dumped state in Python (kinetic energy with rotations, overlaps by a
  k-d tree, wall overlaps analytic, contacts, grains outside): ``max_overlap_seen`` is the
  largest overlap of the states fetched (every sample and settling check of the protocol),
  not of every step.

Differences from the native engine that stay: LAMMPS's torque lever arm on a grain–grain
contact is r − δ/2 (measured; native: r; on a wall r, as native), the contact-point velocity
uses r (as native); the neighbour list is LAMMPS's
(skin = time.skin_d d, binned); the largest overlap is sampled, not per step; a checkpoint
keeps positions, velocities and spins exactly (%.17g), so a resumed run continues the same
physical state, but not bit for bit (LAMMPS evaluates forces with half-step velocities: the
restart's first force pass takes the damping with the full-step ones; lists and sums are
rebuilt in another order);
the spring–slider's shear history is not checkpointed (state() refuses).
"""
from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import tempfile
import weakref
from pathlib import Path

import numpy as np

from ..config import G, PAIR_KINDS, RunConfig
from ..errors import InputError, RunError
from .base import ExternalEngine, GrainArrays

__all__ = ["LammpsError", "check_lammps", "lammps_ranks", "find_lmp", "find_mpirun", "launcher", "pair_constants",
           "wall_constants", "setup_commands", "write_data", "read_dump", "contacts_of", "diagnostics_of",
           "LammpsEngine"]

SYNC = "@@SYNC"
# Open MPI, on this machine only (each set unless the caller's environment sets it): a
# serial lmp runs as an isolated singleton (no orted: by default one starts, and it and lmp
# hold listening TCP sockets, the orted's on 0.0.0.0), ranks talk through shared memory (no TCP BTL: its listeners go),
# mpirun's out-of-band wiring on loopback. Measured: one rank, no listening socket at all;
# two ranks, none in the lmp ranks, but mpirun itself keeps TCP listeners (0.0.0.0, [::],
# 127.0.0.1) that no MCA setting tried removed (README: LAMMPS).
MPI_LOCAL_ENV = {"OMPI_MCA_ess_singleton_isolated": "1", "OMPI_MCA_btl": "self,vader",
                 "OMPI_MCA_oob_tcp_if_include": "lo"}
DUMP_COLUMNS = ("id", "type", "radius", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")
TYPE_OF_KIND = (1, 2)                  # kind 0 (d) → type 1, kind 1 (small) → type 2
GROUPS = ("large", "small")
WALL_FIX_PREFIX = "wall_"


class LammpsError(RunError):
    """LAMMPS failed while running (an ERROR, a killed rank, a crash): one line naming the
    cause and the log. The command line prints it and exits with status 1."""

    def __init__(self, cause: str, log=None):
        self.cause, self.log = cause, log
        super().__init__(f"LAMMPS failed: {cause}" + (f" (LAMMPS log: {log})" if log else ""))


# ----------------------------------------------------------------------------------------
# where LAMMPS is

def find_lmp() -> str:
    """The ``lmp`` executable: ``$DRUMDEM_LMP`` if set, else ``lmp`` on PATH. A missing one
    is bad input for this backend (exit 2)."""
    want = os.environ.get("DRUMDEM_LMP")
    path = shutil.which(want) if want else shutil.which("lmp")
    if not path:
        raise InputError("run.backend", "lammps", f"needs LAMMPS: no {want or 'lmp'!r} found "
                         "(install Debian's lammps, e.g. scripts/setup.sh, or set DRUMDEM_LMP)")
    return path


def find_mpirun() -> str:
    want = os.environ.get("DRUMDEM_MPIRUN")
    path = shutil.which(want) if want else shutil.which("mpirun")
    if not path:
        raise InputError("engine.lammps_ranks", "> 1", f"needs MPI: no {want or 'mpirun'!r} found "
                         "(install Debian's openmpi-bin, e.g. scripts/setup.sh, set DRUMDEM_MPIRUN, "
                         "or run one rank)")
    return path


def lammps_ranks(config: RunConfig, threads=None) -> int:
    """MPI ranks of a LAMMPS engine: ``engine.lammps_ranks`` if > 0, else ``threads`` (the
    command line's --threads), else ``engine.threads``; 0 → 1."""
    n = config["engine"].get("lammps_ranks", 0)
    if not n:
        n = threads if threads is not None else config["engine"]["threads"]
    return int(n) if n and n > 0 else 1


def launcher(ranks: int, lmp=None, mpirun=None) -> list:
    """The command that starts LAMMPS reading commands from stdin, line-buffered (``stdbuf
    -oL``: with a pipe for stdout, ``lmp`` alone buffers its screen output in blocks)."""
    lmp = lmp or find_lmp()
    stdbuf = shutil.which("stdbuf")
    core = ([stdbuf, "-oL"] if stdbuf else []) + [lmp, "-nocite", "-log", "none", "-echo", "none"]
    if ranks <= 1:
        return core
    mpirun = mpirun or find_mpirun()
    root = ["--allow-run-as-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else []
    return [mpirun, *root, "-np", str(int(ranks)), "--bind-to", "none", *core]


def check_lammps(config: RunConfig, threads=None) -> dict:
    """Everything a LAMMPS run needs that can be checked before it starts (InputError, exit 2):
    ``lmp`` (and ``mpirun`` for more than one rank) found, constants LAMMPS can represent."""
    ranks = lammps_ranks(config, threads)
    out = {"lmp": find_lmp(), "ranks": ranks, "mpirun": find_mpirun() if ranks > 1 else None}
    pair_constants(config)
    wall_constants(config)
    return out


# ----------------------------------------------------------------------------------------
# constants

def _f(v: float) -> str:
    """A float as LAMMPS reads it back exactly."""
    return repr(float(v))


def _x_gamma_t(gamma_t_used, gamma_n, where):
    if gamma_t_used == 0.0:
        return 0.0
    if gamma_n <= 0.0:
        raise InputError(where, gamma_n, "LAMMPS's linear_nohistory sets γ_t = x_γt · γ_n: γ_n = 0 "
                         "cannot carry γ_t > 0 (use the native backend)")
    return gamma_t_used / gamma_n


def pair_constants(config: RunConfig) -> dict:
    """Per pair kind (dd, ds, ss): the LAMMPS types, k_n, γ_n, γ_t (used, after the slip cap),
    x_γt, μ, k_t (stiffness-scaled, absolute units)."""
    table = config.tangential_table()
    viscous = config["contact"]["tangential"] == "regularized_coulomb"
    types = {"dd": (1, 1), "ds": (1, 2), "ss": (2, 2)}
    out = {}
    for k in PAIR_KINDS:
        c = config.contact(k)
        g = table[k]["gamma_t_used"] if viscous else 0.0
        key = f"contact.{k}.gamma_n" if "gamma_n" in config["contact"][k] else "contact.gamma_n"
        out[k] = {"types": types[k], "kn": c["kn"], "gamma_n": c["gamma_n"], "gamma_t": g,
                  "x_gamma_t": _x_gamma_t(g, c["gamma_n"], key) if viscous else 0.0,
                  "mu": c["mu"], "kt": c["kt"]}
    return out


def wall_constants(config: RunConfig) -> dict:
    """Per wall (cylinder, plates) and grain kind (d, s): the constants of its fix."""
    table = config.tangential_table()
    viscous = config["contact"]["tangential"] == "regularized_coulomb"
    out = {}
    for w in ("cylinder", "plates"):
        c = config.contact(w)
        for g in ("d", "s"):
            gt = table[f"{g}_{w}"]["gamma_t_used"] if viscous else 0.0
            key = f"walls.{w}.gamma_n" if "gamma_n" in config["walls"][w] else "contact.gamma_n"
            out[f"{g}_{w}"] = {"kn": c["kn"], "gamma_n": c["gamma_n"], "gamma_t": gt,
                               "x_gamma_t": _x_gamma_t(gt, c["gamma_n"], key) if viscous else 0.0,
                               "mu": c["mu"], "kt": c["kt"]}
    return out


def _model(c: dict, tangential: str, clip: bool) -> str:
    """The granular model words of a pair_coeff or a wall fix."""
    if tangential == "regularized_coulomb":
        tang = f"tangential linear_nohistory {_f(c['x_gamma_t'])} {_f(c['mu'])}"
    else:  # Cundall–Strack spring, capped at μ F_n, no tangential dashpot
        tang = f"tangential linear_history {_f(c['kt'])} 0.0 {_f(c['mu'])}"
    return (f"hooke {_f(c['kn'])} {_f(c['gamma_n'])} {tang} damping velocity"
            + (" limit_damping" if clip else ""))


def box_bounds(config: RunConfig):
    R, L, d = config.R, config.L, config.d
    half = R + 2.0 * d
    if config["drum"]["periodic"]:
        return (-half, half, -half, half, 0.0, L)
    return (-half, half, -half, half, -2.0 * d, L + 2.0 * d)


def setup_commands(config: RunConfig, ranks: int = 1) -> list:
    """The deck up to the atoms: box, law, walls, gravity, integrator (see the module doc).
    The walls' angle is ``v_theta`` (0 until :meth:`LammpsEngine.set_omega`)."""
    cfg = config
    periodic = bool(cfg["drum"]["periodic"])
    law, clip = cfg["contact"]["tangential"], bool(cfg["contact"]["clip"])
    x0, x1, y0, y1, z0, z1 = box_bounds(cfg)
    R, L = cfg.R, cfg.L
    lines = [
        "# drumdem: the drum of one RunConfig (drumdem.backends.lammps)",
        f"# config hash {cfg.hash()}, N = {cfg.grain_count()}, dt = {cfg.dt()!r} s",
        "units si",
        "atom_style sphere",
        "dimension 3",
        f"boundary f f {'p' if periodic else 'f'}",
        "newton off",
        "comm_modify vel yes",
    ]
    if ranks > 1:
        lines.append("processors * 1 1")
    lines += [
        f"region box block {_f(x0)} {_f(x1)} {_f(y0)} {_f(y1)} {_f(z0)} {_f(z1)} units box",
        "create_box 2 box",
        "pair_style granular",
    ]
    for k, c in pair_constants(cfg).items():
        i, j = c["types"]
        lines.append(f"pair_coeff {i} {j} {_model(c, law, clip)}   # {k}")
    lines += [
        f"neighbor {_f(cfg['time']['skin_d'] * cfg.d)} bin",
        "neigh_modify delay 0 every 1 check yes",
        f"timestep {_f(cfg.dt())}",
        "group large type 1",
        "group small type 2",
        "variable theta equal 0.0",
        f"region cyl cylinder z 0.0 0.0 {_f(R)} INF INF side in units box rotate v_theta 0 0 0 0 0 1",
    ]
    walls = [("cylinder", "cyl")]
    if not periodic:
        lines += ["region plate0 plane 0.0 0.0 0.0 0 0 1 side in units box rotate v_theta 0 0 0 0 0 1",
                  f"region plate1 plane 0.0 0.0 {_f(L)} 0 0 -1 side in units box rotate v_theta 0 0 0 0 0 1"]
        walls += [("plates", "plate0"), ("plates", "plate1")]
    wc = wall_constants(cfg)
    for wall, region in walls:
        for g, group in zip(("d", "s"), GROUPS):
            lines.append(f"fix {WALL_FIX_PREFIX}{region}_{g} {group} wall/gran/region granular "
                         f"{_model(wc[f'{g}_{wall}'], law, clip)} region {region}")
    lines += [
        f"fix gravity all gravity {_f(G)} vector 0 -1 0",
        "fix integrate all nve/sphere",
    ]
    if ranks > 1:
        lines.append("fix balance all balance 2000 1.05 shift x 10 1.05")
    lines += [
        "thermo_style custom step atoms",
        "thermo 0",
        "thermo_modify lost error norm no",
    ]
    return lines


def write_data(path, positions, radii, kinds, density, bounds, velocities=None, spins=None):
    """A LAMMPS data file (atom_style sphere) of these grains, ids 1..n in this order,
    velocities and spins (a Velocities section) if given; %.17g (exact doubles)."""
    positions = np.asarray(positions, float).reshape(-1, 3)
    radii = np.asarray(radii, float).reshape(-1)
    kinds = np.asarray(kinds).reshape(-1).astype(int)
    n = len(radii)
    x0, x1, y0, y1, z0, z1 = bounds
    g = "%.17g"
    with open(path, "w") as fh:
        fh.write("LAMMPS data file: drumdem grains\n\n")
        fh.write(f"{n} atoms\n2 atom types\n\n")
        fh.write(f"{x0!r} {x1!r} xlo xhi\n{y0!r} {y1!r} ylo yhi\n{z0!r} {z1!r} zlo zhi\n\n")
        if n:
            fh.write("Atoms # sphere\n\n")
            ids = np.arange(1, n + 1)
            types = np.where(kinds == 0, TYPE_OF_KIND[0], TYPE_OF_KIND[1])
            table = np.column_stack([ids, types, 2.0 * radii, np.full(n, float(density)), positions])
            np.savetxt(fh, table, fmt=["%d", "%d", g, g, g, g, g])
            if velocities is not None:
                v = np.asarray(velocities, float).reshape(-1, 3)
                w = np.zeros((n, 3)) if spins is None else np.asarray(spins, float).reshape(-1, 3)
                fh.write("\nVelocities\n\n")
                np.savetxt(fh, np.column_stack([ids, v, w]), fmt=["%d"] + [g] * 6)


def read_dump(path) -> np.ndarray:
    """The atoms of a ``write_dump ... custom`` text file as an (n, 12) array in DUMP_COLUMNS
    order, sorted by id."""
    with open(path, "rb") as fh:
        text = fh.read()
    head, sep, body = text.partition(b"ITEM: ATOMS")
    if not sep:
        raise ValueError(f"{path}: not a LAMMPS dump (no ITEM: ATOMS)")
    cols = body.split(b"\n", 1)
    names = cols[0].split()
    want = [c.encode() for c in DUMP_COLUMNS]
    if names != want:
        raise ValueError(f"{path}: columns {names}, expected {want}")
    data = np.array(cols[1].split(), dtype=float) if len(cols) > 1 else np.zeros(0)
    data = data.reshape(-1, len(DUMP_COLUMNS))
    return data[np.argsort(data[:, 0], kind="stable")]


# ----------------------------------------------------------------------------------------
# the LAMMPS process

class _Process:
    """One LAMMPS process reading commands from a pipe; every command sent is also appended
    to ``transcript`` (a replayable deck). ``sync()`` waits for the process to reach the
    commands sent so far."""

    def __init__(self, cmd, workdir: Path, log: Path, transcript: Path, append=False):
        self.cmd, self.log, self.transcript = list(cmd), log, transcript
        self.stderr_path = workdir / "lammps.stderr"
        self._stderr = open(self.stderr_path, "ab" if append else "wb")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        # idle ranks spin in MPI_Bcast while rank 0 waits for our next command; yielding
        # keeps that spin from starving the other processes of a loaded machine (measured:
        # a 2-rank advance of a tiny drum 3.6x faster on a busy 2-core machine)
        env.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")
        env.update({k: v for k, v in MPI_LOCAL_ENV.items() if k not in os.environ})
        try:
            self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=self._stderr, cwd=str(workdir), env=env, text=True,
                                         bufsize=1, start_new_session=True)
        except OSError as err:
            self._stderr.close()
            raise LammpsError(f"cannot start {self.cmd[0]}: {err.strerror or err}", log) from None
        self._tx = open(transcript, "a" if append else "w")
        self._n = 0
        self.banner = []
        self.errors, self.warnings = [], []
        self.version = None
        self.send([f"log {log} append" if append else f"log {log}", "echo log"])

    def send(self, lines):
        text = "".join(line + "\n" for line in lines)
        self._tx.write(text)
        self._tx.flush()
        try:
            self.proc.stdin.write(text)
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            self._fail()

    def sync(self):
        """Wait until LAMMPS has executed everything sent; returns the screen lines since the
        last sync."""
        self._n += 1
        tag = f"{SYNC} {self._n}"
        self.send([f'print "{tag}"'])
        out = []
        while True:
            line = self.proc.stdout.readline()
            if not line:
                self._fail()
            line = line.rstrip("\n")
            if line == tag:
                return out
            out.append(line)
            if line.startswith("ERROR"):
                self.errors.append(line)
            elif line.startswith("WARNING"):
                if len(self.warnings) < 50:
                    self.warnings.append(line)
            elif line.startswith("LAMMPS (") and self.version is None:
                self.version = line[len("LAMMPS ("):].rstrip(")")

    def _fail(self):
        """The process ended (or its pipe broke) before reaching a sync: raise LammpsError
        with the first ERROR line, or how it ended (a signal: a killed rank)."""
        try:
            rest = self.proc.stdout.read() or ""
        except (OSError, ValueError):
            rest = ""
        for line in rest.splitlines():
            if line.startswith("ERROR"):
                self.errors.append(line)
        try:
            rc = self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.kill()
            rc = self.proc.returncode
        cause = self.errors[0] if self.errors else None
        if cause is None:
            cause = _stderr_cause(self.stderr_path)
        if cause is None:
            if rc is not None and rc < 0:
                try:
                    name = signal.Signals(-rc).name
                except ValueError:
                    name = f"signal {-rc}"
                cause = f"the LAMMPS process was killed ({name})"
            else:
                cause = f"the LAMMPS process ended unexpectedly (exit status {rc})"
        self.close_files()
        raise LammpsError(cause.strip(), self.log)

    def close(self, timeout=30):
        """End LAMMPS: close its input (it reaches the end of the deck and exits)."""
        if self.proc.poll() is None:
            try:
                self.send(["# end of input"])
                self.proc.stdin.close()
            except (LammpsError, OSError, ValueError):
                pass
            try:
                self.proc.communicate(timeout=timeout)
            except (subprocess.TimeoutExpired, ValueError, OSError):
                self.kill()
        self.close_files()

    def kill(self):
        """Kill this LAMMPS process (its own session: mpirun and its ranks, by id)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass

    def close_files(self):
        for fh in (self._tx, self._stderr):
            try:
                fh.close()
            except (OSError, ValueError, AttributeError):
                pass


def _stderr_cause(path):
    """What mpirun's stderr says about a rank that died, if anything."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return None
    m = re.search(r"process rank (\d+) with PID (\d+) on node \S+ exited on signal (\d+)( \(([^)]*)\))?", text)
    if m:
        pid = f" (PID {m.group(2)})" if m.group(2) != "0" else ""
        how = f" ({m.group(5)})" if m.group(5) else ""
        return f"MPI rank {m.group(1)}{pid} was killed by signal {m.group(3)}{how}"
    for line in text.splitlines():
        if line.startswith("ERROR") or "MPI_ABORT" in line:
            return line.strip()
    return None


def contacts_of(a, R, L, periodic):
    """(deepest overlap, grain contacts, wall contacts) of a state array in DUMP_COLUMNS order
    (k-d tree for the pairs, with images across z = 0 / L in a periodic drum; walls analytic)."""
    if not len(a):
        return 0.0, 0, 0
    from scipy.spatial import cKDTree

    x, r = a[:, 3:6], a[:, 2]
    rmax = float(r.max())
    pts, idx = x, np.arange(len(x))
    if periodic:  # images across z = 0 / L of the grains near them
        lo, hi = x[:, 2] < 2 * rmax, x[:, 2] > L - 2 * rmax
        pts = np.concatenate([x, x[lo] + [0, 0, L], x[hi] - [0, 0, L]])
        idx = np.concatenate([idx, idx[lo], idx[hi]])
    pairs = cKDTree(pts).query_pairs(2 * rmax, output_type="ndarray")
    deepest, grain = 0.0, 0
    if len(pairs):
        i, j = idx[pairs[:, 0]], idx[pairs[:, 1]]
        keep = i < j          # each pair once (an image pair appears with i > j too)
        i, j, pp = i[keep], j[keep], pairs[keep]
        dist = np.linalg.norm(pts[pp[:, 0]] - pts[pp[:, 1]], axis=1)
        ov = r[i] + r[j] - dist
        ov = ov[ov > 0]
        grain = len(ov)
        if grain:
            deepest = float(ov.max())
    rho = np.hypot(x[:, 0], x[:, 1])
    walls = [rho + r - R]
    if not periodic:
        walls += [r - x[:, 2], x[:, 2] + r - L]
    wall = 0
    for ov in walls:
        hit = ov > 0
        wall += int(np.count_nonzero(hit))
        if hit.any():
            deepest = max(deepest, float(ov[hit].max()))
    return deepest, grain, wall


def diagnostics_of(a, masses, R, L, periodic) -> dict:
    """The engine interface's diagnostics of a state array (kinetic energy with rotations,
    I = 2/5 m r²; overlaps, contacts, grains outside, momentum)."""
    n = len(a)
    deepest, grain, wall = contacts_of(a, R, L, periodic)
    r, x, v, w = a[:, 2], a[:, 3:6], a[:, 6:9], a[:, 9:12]
    m = np.asarray(masses, float)
    trans = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v))) if n else 0.0
    rot = 0.5 * float(np.sum(0.4 * m * r * r * np.einsum("ij,ij->i", w, w))) if n else 0.0
    out_mask = np.hypot(x[:, 0], x[:, 1]) > R
    if not periodic:
        out_mask |= (x[:, 2] < 0.0) | (x[:, 2] > L)
    return {
        "n": n, "kinetic_energy": trans + rot, "translational_energy": trans, "rotational_energy": rot,
        "gravity_energy": float(np.sum(m * G * x[:, 1])) if n else 0.0,
        "grain_contacts": grain, "wall_contacts": wall, "contacts": grain + wall,
        "max_overlap": deepest, "max_overlap_seen": deepest,
        "outside": int(np.count_nonzero(out_mask)),
        "momentum": (m[:, None] * v).sum(axis=0).tolist() if n else [0.0, 0.0, 0.0],
    }


# ----------------------------------------------------------------------------------------

class DumpArrays(GrainArrays):
    """The grain arrays of an engine that reads LAMMPS's per-atom rows (DUMP_COLUMNS, id
    order) from ``_state_array()`` and keeps ``_radii``, ``_kinds``, ``_masses`` itself: the
    live LAMMPS engine and the replay of a cluster job (lammps_cluster.ReplayEngine)."""

    def positions(self):
        return self._state_array()[:, 3:6].copy()

    def velocities(self):
        return self._state_array()[:, 6:9].copy()

    def angular_velocities(self):
        return self._state_array()[:, 9:12].copy()



class LammpsEngine(DumpArrays, ExternalEngine):
    """The drum of a :class:`~drumdem.config.RunConfig` in LAMMPS (see the module doc).

    ``threads``: MPI ranks (see :func:`lammps_ranks`). ``workdir``: where the deck
    (``in.lammps``), the log (``log.lammps``) and the batches of grains go; the protocol
    passes ``<run folder>/lammps``. Without one, a temporary folder is used and removed on
    :meth:`close` (kept, and named in the error, when LAMMPS failed)."""

    name = "lammps"

    def __init__(self, config: RunConfig, threads: int | None = None, workdir=None):
        self.config = config
        self.ranks = lammps_ranks(config, threads)
        self.lmp = find_lmp()
        self.mpirun = find_mpirun() if self.ranks > 1 else None
        self._pairs = pair_constants(config)      # InputError for what LAMMPS cannot take
        self._walls = wall_constants(config)
        self.periodic = bool(config["drum"]["periodic"])
        self.R, self.L, self.d = config.R, config.L, config.d
        self._dt = float(config.dt())
        self._own_workdir = workdir is None
        if workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix="drumdem-lammps-"))
        else:
            self.workdir = Path(workdir)
            self.workdir.mkdir(parents=True, exist_ok=True)
        # the dumps LAMMPS writes for us, inside the workdir (a hidden folder: not listed in
        # run.json; a killed run leaves it in its own folder, not in the system's tmp)
        self._scratch = Path(tempfile.mkdtemp(prefix=".dump-", dir=self.workdir))
        # removed however the engine ends (close, garbage collection, interpreter exit)
        self._cleanup = weakref.finalize(self, shutil.rmtree, str(self._scratch), True)
        self.log_path = self.workdir / "log.lammps"
        self.deck_path = self.workdir / "in.lammps"
        self._failed = False
        self._batches = 0
        self._radii = np.zeros(0)
        self._kinds = np.zeros(0, np.uint8)
        self._masses = np.zeros(0)
        self._cache = None            # (steps, array) of the last dump read
        self._max_overlap_seen = 0.0
        self._steps = 0               # steps so far = LAMMPS's own step number (reset_timestep on restore)
        self._omega = 0.0
        self._theta0, self._s0 = 0.0, 0     # walls' angle: θ0 + Ω dt (step − s0)
        self._needs_setup = True
        self._proc = None
        self._start(append=self.log_path.exists())   # a resumed run folder keeps its log

    # -- process ---------------------------------------------------------------------------
    def _start(self, append):
        cmd = launcher(self.ranks, self.lmp, self.mpirun)
        self._proc = _Process(cmd, self.workdir, self.log_path, self.deck_path, append=append)
        self._call(setup_commands(self.config, self.ranks))
        self._needs_setup = True

    def _call(self, lines):
        if self._proc is None:
            raise LammpsError("the engine was closed", self.log_path)
        try:
            self._proc.send(lines)
            return self._proc.sync()
        except LammpsError:
            self._failed = True
            self._proc = None
            raise

    def close(self):
        """End the LAMMPS process; remove the scratch (and an own workdir unless it failed)."""
        if self._proc is not None:
            self._proc.close()
            self._proc = None
        self._cleanup()
        if self._own_workdir and not self._failed:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def kill(self):
        """Kill the LAMMPS process (tests: a dying engine)."""
        if self._proc is not None:
            self._proc.kill()

    @property
    def pid(self):
        return self._proc.proc.pid if self._proc is not None else None

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    # -- grains --------------------------------------------------------------------------
    def add_grains(self, positions, radii, kinds, velocities=None, angular_velocities=None, name=None,
                   spins=None):
        """Append grains (id order) with optional velocities and angular velocities (``spins``:
        another name for them) [rad/s], through a data file ``<workdir>/<name>.data``
        (default: the next ``grains_NNN``). The fill is ExternalEngine.fill (the native
        batches; LAMMPS does the falling)."""
        if spins is None:
            spins = angular_velocities
        positions = np.asarray(positions, float).reshape(-1, 3)
        radii = np.asarray(radii, float).reshape(-1)
        kinds = np.asarray(kinds, np.uint8).reshape(-1)
        if not len(radii):
            return
        if name is None:
            name = f"grains_{self._batches:03d}"
            self._batches += 1
        path = self.workdir / f"{name}.data"
        write_data(path, positions, radii, kinds, self.config.density, box_bounds(self.config),
                   velocities, spins)
        self._call([f"read_data {path} add append", "group large type 1", "group small type 2"])
        self._needs_setup = True
        rho = self.config.density
        self._radii = np.concatenate([self._radii, radii])
        self._kinds = np.concatenate([self._kinds, kinds])
        self._masses = np.concatenate([self._masses, rho * 4.0 / 3.0 * math.pi * radii**3])
        self._cache = None

    # -- time --------------------------------------------------------------------------
    def step(self, n: int):
        n = int(n)
        if n <= 0:
            return
        pre = "yes" if self._needs_setup else "no"
        self._call([f"run {n} pre {pre} post no"])
        self._needs_setup = False
        self._steps += n
        self._cache = None

    def advance(self, t: float) -> int:
        """Advance by round(t/dt) whole steps (as the native engine); returns the steps."""
        n = int(math.floor(t / self._dt + 0.5))
        self.step(n)
        return n

    def _angle(self):
        return self._theta0 + self._omega * self._dt * (self._steps - self._s0)

    def _send_theta(self):
        self._call([f"variable theta equal {_f(self._theta0)}+{_f(self._omega * self._dt)}*(step-{self._s0})"])

    def set_omega(self, omega: float):
        theta = self._angle()
        self._omega = float(omega)
        self._theta0, self._s0 = theta, self._steps
        self._send_theta()

    @property
    def omega(self):
        return self._omega

    @property
    def time(self):
        """Simulated time: steps × dt (the same clock across restores)."""
        return self._steps * self._dt

    @property
    def dt(self):
        return self._dt

    @property
    def steps(self):
        return self._steps

    @property
    def n(self):
        return len(self._radii)

    # -- state, id order ---------------------------------------------------------------
    def _state_array(self):
        if self._cache is not None and self._cache[0] == self.steps:
            return self._cache[1]
        if not self.n:
            a = np.zeros((0, len(DUMP_COLUMNS)))
        else:
            path = self._scratch / ".state.dump"   # hidden: never in run.json's file list
            self._call([f"write_dump all custom {path} {' '.join(DUMP_COLUMNS)} "
                        "modify sort id format float %.17g"])
            a = read_dump(path)
            if len(a) != self.n:
                self._failed = True
                raise LammpsError(f"LAMMPS holds {len(a)} grains, the engine {self.n}", self.log_path)
            if self.periodic:
                a[:, 5] = np.mod(a[:, 5], self.L)
        self._cache = (self.steps, a)
        self._max_overlap_seen = max(self._max_overlap_seen, self._contacts(a)[0])
        return a

    def _contacts(self, a):
        return contacts_of(a, self.R, self.L, self.periodic)

    def diagnostics(self) -> dict:
        d = diagnostics_of(self._state_array(), self._masses, self.R, self.L, self.periodic)
        d.update(time=self.time, steps=self.steps, max_overlap_seen=max(self._max_overlap_seen, d["max_overlap"]))
        return d

    def reset_max_overlap(self):
        self._max_overlap_seen = 0.0

    # -- checkpoints -----------------------------------------------------------------------
    def state(self, compact: bool = False) -> dict:
        """Positions, velocities, spins (exact), radii, kinds and the clock: with the paper's
        history-free law that is the whole dynamical state (already compact: ``compact`` is
        ignored)."""
        if self.config["contact"]["tangential"] != "regularized_coulomb":
            raise NotImplementedError("the LAMMPS backend does not checkpoint the spring–slider's "
                                      "shear history")
        a = self._state_array()
        return {"lammps_x": a[:, 3:6].copy(), "lammps_v": a[:, 6:9].copy(), "lammps_w": a[:, 9:12].copy(),
                "radii": self._radii.copy(), "kinds": self._kinds.astype(float),
                "clock": np.array([self.time, float(self.steps), self._omega, self._angle(),
                                   self._max_overlap_seen])}

    def restore(self, state: dict):
        """Continue from :meth:`state` in a new LAMMPS process (same deck, the grains read
        back with their velocities and spins)."""
        x = np.asarray(state["lammps_x"], float).reshape(-1, 3)
        v = np.asarray(state["lammps_v"], float).reshape(-1, 3)
        w = np.asarray(state["lammps_w"], float).reshape(-1, 3)
        radii = np.asarray(state["radii"], float).reshape(-1)
        kinds = np.asarray(state["kinds"]).reshape(-1)
        clock = np.asarray(state["clock"], float).reshape(-1)
        n = len(radii)
        if not (len(x) == len(v) == len(w) == len(kinds) == n) or clock.size != 5:
            raise ValueError("LAMMPS checkpoint arrays disagree in length")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(np.isfinite(w))
                and np.all(radii > 0) and np.all(np.isin(kinds, (0, 1)))):
            raise ValueError("LAMMPS checkpoint holds non-finite or invalid grains")
        if self._proc is not None:
            self._proc.close()
            self._proc = None
        self._radii = np.zeros(0)
        self._kinds = np.zeros(0, np.uint8)
        self._masses = np.zeros(0)
        self._omega = float(clock[2])
        self._steps = int(round(clock[1]))
        self._start(append=True)
        self.add_grains(x, radii, kinds.astype(np.uint8), velocities=v, spins=w,
                        name=f"restart_{self._steps:012d}")
        # LAMMPS's step = ours; the walls' angle restarts so that the first run's set-up sees
        # them turning: a new region's previous angle is 0 and its set-up velocity is
        # (θ(step) − 0)/dt, so θ(step) = Ω dt (the walls are axisymmetric: only dθ/dt matters)
        if self._steps > 0:
            self._call([f"reset_timestep {self._steps}"])
            self._theta0, self._s0 = self._omega * self._dt, self._steps
        else:
            self._theta0, self._s0 = 0.0, 0
        self._send_theta()
        self._max_overlap_seen = float(clock[4])
        self._cache = None

    # -- provenance ------------------------------------------------------------------------
    def fingerprint(self, state=None):
        """None: a LAMMPS run is not checked on resume (Debian's build, fixed)."""
        return None

    def info(self) -> dict:
        cfg = self.config
        p = self._proc
        return {
            "backend": "lammps",
            "lammps_version": p.version if p else None,
            "lmp": self.lmp,
            "ranks": self.ranks,
            "threads": self.ranks,
            "command": launcher(self.ranks, self.lmp, self.mpirun),
            "deck": str(self.deck_path),
            "log": str(self.log_path),
            "pair_style": "granular",
            "pair_coeff": {k: {kk: vv for kk, vv in c.items() if kk != "types"} | {"types": list(c["types"])}
                           for k, c in self._pairs.items()},
            "wall_fixes": self._walls,
            "tangential": cfg["contact"]["tangential"],
            "law": ("hooke + damping velocity + tangential linear_nohistory (γ_t = x_γt γ_n)"
                    if cfg["contact"]["tangential"] == "regularized_coulomb"
                    else "hooke + damping velocity + tangential linear_history k_t, 0, μ (spring–slider)"),
            "clip": bool(cfg["contact"]["clip"]),
            "clip_keyword": "limit_damping" if cfg["contact"]["clip"] else None,
            "walls": ("region cylinder (INF) " + ("" if self.periodic else "+ planes z = 0, L ")
                      + "rotate v_theta, fix wall/gran/region granular per wall and grain kind"),
            "periodic": self.periodic,
            "differences": [
                "grain-grain torque lever arm r - δ/2 (native: r; walls: r as native); contact-point "
                "velocity with r (as native)",
                "max_overlap_seen sampled at every state read (each sample / settling check), not every step",
                "resume continues the exact positions, velocities and spins, not bit for bit: the "
                "restart's first force pass takes the damping with full-step velocities (LAMMPS's "
                "Verlet evaluates forces with the half-step ones)",
            ],
            "warnings": list(p.warnings) if p else [],
        }
