"""One large drum on many MPI ranks (a cluster): write the deck here, submit it there, read
its dumps back here into an ordinary run folder.

    ./drumdem lammps deck CONFIG.toml --out DIR [--set k=v]... [--ranks N] [--threads M]
    (copy DIR to the cluster; in DIR/lammps-cluster: mpirun -np N lmp -in in.rotate -log log.rotate)
    ./drumdem lammps finish DIR

``deck`` (:func:`prepare`) runs the fill and the settling of the protocol (docs/physics.md, protocol) here with
the LAMMPS backend on M local ranks, recording the settling checks, then writes
``DIR/lammps-cluster/``:

- ``settled.data``: the settled bed (positions, velocities, spins, %.17g);
- ``in.rotate``: the deck of the rotating phase for N ranks: the backend's set-up
  (:func:`drumdem.backends.lammps.setup_commands`), the bed, the walls turning at Ω from the
  first step, one dump per sample of the protocol (every k = round(period/samples/dt)
  steps, ``frames/frame.<step>.txt.gz``: id, position, velocity, spin, %.9g) over the transient
  and the window: exactly the chunks :class:`~drumdem.protocol.DrumRun` advances by;
- ``settle.json``: the settling checks (the protocol's loop, replayed by ``finish``), the
  frame schedule, the config;
- ``submit.sh``: the command (edit for the cluster's scheduler).

``finish`` (:func:`finish`) runs :class:`~drumdem.protocol.DrumRun` on DIR with
:class:`ReplayEngine`, which plays back the recorded settling checks and then one frame per
``advance``: the protocol and measurement code are the same as for any run, so DIR becomes a
complete run folder (run.json last). A missing frame stops it with one line (exit 2) naming
the frame and the LAMMPS log.

Size: a frame is about 130 bytes per grain gzipped to ~60 (the R = 40 d, L = 50 d drum,
190 k grains, 300 frames: ~3.5 GB).
"""
from __future__ import annotations

import gzip
import json
import math
import os
from pathlib import Path

import numpy as np

from ..config import G, RunConfig
from ..errors import InputError
from ..engine import Engine
from .lammps import DUMP_COLUMNS, DumpArrays, LammpsEngine, _f, box_bounds, diagnostics_of, setup_commands, write_data

__all__ = ["CLUSTER", "FRAME_COLUMNS", "schedule", "rotate_commands", "prepare", "ReplayEngine", "finish"]

CLUSTER = "lammps-cluster"
FRAME_COLUMNS = ("id", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")


def schedule(config: RunConfig) -> dict:
    """The protocol's rotating chunks (drumdem.protocol.DrumRun): steps per sample (what
    ``advance(sample_dt)`` takes), transient and window samples."""
    pr = config["protocol"]
    period = config.rotation_period()
    sample_dt = period / pr["samples_per_rotation"]
    n_transient = round(pr["transient_rotations"] * pr["samples_per_rotation"])
    n_window = max(1, round(pr["window_rotations"] * pr["samples_per_rotation"]))
    k = int(math.floor(sample_dt / config.dt() + 0.5))
    return {"sample_dt": sample_dt, "steps_per_sample": k, "n_transient": n_transient,
            "n_window": n_window, "frames": n_transient + n_window, "dt": config.dt()}


def rotate_commands(config: RunConfig, ranks: int, data="settled.data", frames="frames") -> list:
    """The deck of the rotating phase (see the module doc)."""
    sch = schedule(config)
    k, total = sch["steps_per_sample"], sch["frames"]
    om = config["drum"]["omega"]
    lines = setup_commands(config, max(ranks, 2))   # slabs along x and fix balance on any count
    lines += [
        f"read_data {data} add append",
        "group large type 1",
        "group small type 2",
        # the walls turn from the first step: a new region's previous angle is 0 and a region
        # has no velocity at step 0, so start at step k with the angle Ω dt there: the set-up
        # sees the walls turning at Ω (README: LAMMPS). Frame i (1..) is step (i + 1) k; the
        # set-up writes the settled bed as step k.
        f"reset_timestep {k}",
        f"variable theta equal {_f(om * config.dt())}+{_f(om * config.dt())}*(step-{k})",
        f"dump frames all custom {k} {frames}/frame.*.txt.gz {' '.join(FRAME_COLUMNS)}",
        "dump_modify frames sort id format float %.9g",
        f"run {k * total}",
        f'print "drumdem: {total} frames of {k} steps written"',
    ]
    return lines


def prepare(config: RunConfig, out, ranks: int = 1, local_ranks: int = 1, log=print) -> dict:
    """Fill and settle here (LAMMPS, ``local_ranks``), write ``out/lammps-cluster`` for
    ``ranks`` ranks. Returns the schedule."""
    from ..protocol import _atomic_json

    cfg = config
    out = Path(out)
    if not cfg["drum"]["omega"] > 0:
        raise InputError("drum.omega", cfg["drum"]["omega"], "must be > 0 for a run (the drum has to rotate)")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("--out", str(out), "must be a new or empty folder for a LAMMPS cluster deck")
    out.mkdir(parents=True, exist_ok=True)
    here = out / CLUSTER
    (here / "frames").mkdir(parents=True)
    pr = cfg["protocol"]
    ke_limit = pr["settle_ke"] * cfg.masses()[0] * G * cfg.d
    checks = []
    with LammpsEngine(cfg, local_ranks, workdir=out / "lammps") as eng:
        log(f"lammps deck: filling and settling {cfg.grain_count()} grains here ({local_ranks} rank(s))")
        eng.fill(cfg["run"]["seed"])
        settle_time = 0.0
        while True:   # the protocol's settling loop (drumdem.protocol.DrumRun), recorded
            d = eng.diagnostics()
            checks.append({k: d[k] for k in ("time", "steps", "kinetic_energy", "contacts",
                                             "max_overlap", "max_overlap_seen", "outside")})
            if d["kinetic_energy"] / max(eng.n, 1) < ke_limit or settle_time >= pr["settle_max_time"]:
                break
            eng.advance(pr["settle_check"])
            settle_time += pr["settle_check"]
        write_data(here / "settled.data", eng.positions(), eng.radii(), eng.kinds(), cfg.density,
                   box_bounds(cfg), eng.velocities(), eng.angular_velocities())
        settled = {"time": eng.time, "steps": eng.steps, "n": eng.n,
                   "radii": eng.radii().tolist(), "kinds": eng.kinds().tolist()}
    sch = schedule(cfg)
    (here / "in.rotate").write_text("\n".join(rotate_commands(cfg, ranks)) + "\n")
    cmd = (f"mpirun -np {ranks} " if ranks > 1 else "") + "lmp -nocite -in in.rotate -log log.rotate"
    (here / "submit.sh").write_text(
        "#!/bin/sh\n# the rotating phase of one drumdem run; then, with the frames beside this file:\n"
        "#   ./drumdem lammps finish DIR\n"
        f"# {sch['frames']} frames of {sch['steps_per_sample']} steps, N = {settled['n']} grains, "
        f"{ranks} MPI rank(s) (a batch system: its own launcher, e.g. srun, in place of mpirun;\n"
        "# as root, Open MPI wants --allow-run-as-root)\n"
        f'cd "$(dirname "$0")"\nexec {cmd}\n')
    (here / "submit.sh").chmod(0o755)
    _atomic_json(here / "settle.json", {"config": cfg.to_dict(), "config_hash": cfg.hash(),
                                        "schedule": sch, "checks": checks, "settled": settled,
                                        "ranks": ranks, "frame_columns": FRAME_COLUMNS})
    # a run folder from here on (config.json), so finish's DrumRun takes it
    _atomic_json(out / "config.json", {"config": cfg.to_dict(), "derived": cfg.derived()})
    log(f"lammps deck: {here}/in.rotate for {ranks} ranks ({sch['frames']} frames); "
        f"run {here}/submit.sh there, then ./drumdem lammps finish {out}")
    return sch


def _read_frame(path) -> np.ndarray:
    with gzip.open(path, "rb") as fh:
        text = fh.read()
    head, sep, body = text.partition(b"ITEM: ATOMS")
    cols = body.split(b"\n", 1)
    if not sep or cols[0].split() != [c.encode() for c in FRAME_COLUMNS]:
        raise ValueError(f"{path}: not a frame of {', '.join(FRAME_COLUMNS)}")
    a = np.array(cols[1].split(), dtype=float).reshape(-1, len(FRAME_COLUMNS))
    return a[np.argsort(a[:, 0], kind="stable")]


class ReplayEngine(DumpArrays, Engine):
    """Plays a finished cluster job back through the Engine interface: fill → the settled
    bed; diagnostics/advance → the recorded settling checks, then (once the drum turns) one
    frame per advance. Not checkpointed (state() refuses: finish reads the frames again)."""

    name = "lammps"

    def __init__(self, config: RunConfig, threads=None, workdir=None):
        self.config = config
        self.dir = Path(workdir) / CLUSTER
        meta_path = self.dir / "settle.json"
        try:
            self.meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as err:
            raise InputError("DIR", str(workdir), f"holds no LAMMPS cluster deck ({meta_path}: {err})") from None
        if self.meta["config_hash"] != config.hash():
            raise InputError("DIR", str(workdir), "its deck was written for another config")
        self.sch = self.meta["schedule"]
        s = self.meta["settled"]
        self._radii = np.asarray(s["radii"], float)
        self._kinds = np.asarray(s["kinds"], np.uint8)
        self._masses = config.density * 4.0 / 3.0 * math.pi * self._radii**3
        self._dt = float(self.sch["dt"])
        self.periodic = bool(config["drum"]["periodic"])
        self._check = 0          # settling check
        self._frame = None       # rotating: frames advanced
        self._omega = 0.0
        self._seen = 0.0
        self._settled = None
        self._cache = None
        missing = [i for i in range(1, self.sch["frames"] + 1) if not self._frame_path(i).exists()]
        if missing:
            log = self.dir / "log.rotate"
            raise InputError("DIR", str(workdir), f"frame {self._frame_path(missing[0]).name} and "
                             f"{len(missing) - 1} more of {self.sch['frames']} missing: the LAMMPS job "
                             f"did not finish (see {log if log.exists() else 'its LAMMPS log'})")

    def _frame_path(self, i):
        return self.dir / "frames" / f"frame.{(i + 1) * self.sch['steps_per_sample']}.txt.gz"

    def _settled_array(self):
        if self._settled is None:
            text = (self.dir / "settled.data").read_text()
            atoms = text.split("Atoms # sphere")[1].split("Velocities")[0].split()
            vel = text.split("Velocities")[1].split()
            a = np.array(atoms, float).reshape(-1, 7)
            v = np.array(vel, float).reshape(-1, 7)
            arr = np.zeros((len(a), len(DUMP_COLUMNS)))
            arr[:, 0], arr[:, 1], arr[:, 2] = a[:, 0], a[:, 1], a[:, 2] / 2
            arr[:, 3:6], arr[:, 6:12] = a[:, 4:7], v[:, 1:7]
            self._settled = arr
        return self._settled

    def _state_array(self):
        if not self._frame:
            return self._settled_array()
        if self._cache is None or self._cache[0] != self._frame:
            f = _read_frame(self._frame_path(self._frame))
            a = np.zeros((len(f), len(DUMP_COLUMNS)))
            a[:, 0], a[:, 2] = f[:, 0], self._radii
            a[:, 1] = np.where(self._kinds == 0, 1, 2)
            a[:, 3:12] = f[:, 1:10]
            if self.periodic:
                a[:, 5] = np.mod(a[:, 5], self.config.L)
            self._cache = (self._frame, a)
            d = diagnostics_of(a, self._masses, self.config.R, self.config.L, self.periodic)
            self._seen = max(self._seen, d["max_overlap"])
        return self._cache[1]

    # -- the interface ---------------------------------------------------------------------
    def fill(self, seed, pour=None):
        return len(self._radii)

    def _place(self, radii, kinds, done, seed, gap):
        raise NotImplementedError("a replayed LAMMPS cluster job places no grains")

    def step(self, n):
        raise NotImplementedError("a replayed LAMMPS cluster job advances by whole samples (advance)")

    def advance(self, t):
        if self._frame is None:
            self._check = min(self._check + 1, len(self.meta["checks"]) - 1)
        else:
            if self._frame >= self.sch["frames"]:
                raise InputError("DIR", str(self.dir), "the protocol asked for more frames than the deck wrote")
            self._frame += 1

    def set_omega(self, omega):
        self._omega = float(omega)
        if omega and self._frame is None:
            self._frame = 0

    @property
    def time(self):
        s = self.meta["settled"]
        if self._frame is None:
            return self.meta["checks"][self._check]["time"]
        return s["time"] + self._frame * self.sch["steps_per_sample"] * self._dt

    @property
    def steps(self):
        s = self.meta["settled"]
        if self._frame is None:
            return self.meta["checks"][self._check]["steps"]
        return s["steps"] + self._frame * self.sch["steps_per_sample"]

    @property
    def dt(self):
        return self._dt

    @property
    def n(self):
        return len(self._radii)

    def diagnostics(self):
        if self._frame is None:
            c = dict(self.meta["checks"][self._check])
            return dict(c, n=self.n)
        d = diagnostics_of(self._state_array(), self._masses, self.config.R, self.config.L, self.periodic)
        d.update(time=self.time, steps=self.steps, max_overlap_seen=max(self._seen, d["max_overlap"]))
        return d

    def reset_max_overlap(self):
        self._seen = 0.0

    def state(self, compact=False):
        raise NotImplementedError("a replayed LAMMPS cluster job is not checkpointed (finish reads its frames again)")

    def restore(self, state):
        raise NotImplementedError("a replayed LAMMPS cluster job has no checkpoint")

    def fingerprint(self, state=None):
        return None

    def info(self):
        log = self.dir / "log.rotate"
        version = None
        if log.exists():
            first = log.read_text(errors="replace").splitlines()[:1]
            if first and first[0].startswith("LAMMPS ("):
                version = first[0][len("LAMMPS ("):].rstrip(")")
        return {"backend": "lammps", "mode": "cluster deck, replayed from its frames",
                "deck": str(self.dir / "in.rotate"), "log": str(log) if log.exists() else None,
                "lammps_version": version, "ranks": self.meta["ranks"],
                "fill_settle_log": str(self.dir.parent / "lammps" / "log.lammps"),
                "frames": self.sch["frames"], "steps_per_frame": self.sch["steps_per_sample"],
                "max_overlap_seen_sampling": "every frame (sample) and settling check",
                "frame_precision": "%.9g"}


def finish(out, log=print, progress=False) -> dict:
    """The run folder from a finished cluster job (see the module doc)."""
    from ..protocol import DrumRun

    out = Path(out)
    meta_path = out / CLUSTER / "settle.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise InputError("DIR", str(out), f"holds no LAMMPS cluster deck ({meta_path}: {err})") from None
    cfg = RunConfig(meta["config"])
    return DrumRun(cfg, out, progress=progress, log=lambda m: log(m),
                   engine_factory=lambda c, threads, workdir: ReplayEngine(c, threads, workdir)).run()


def run_here(out, ranks=1, timeout=None):
    """Run the deck on this machine (tests, small cases): ``submit.sh``'s command."""
    import subprocess

    from .lammps import MPI_LOCAL_ENV, LammpsError, find_lmp, find_mpirun

    here = Path(out) / CLUSTER
    meta = json.loads((here / "settle.json").read_text())
    cmd = [find_lmp(), "-nocite", "-in", "in.rotate", "-log", "log.rotate"]
    if ranks > 1:
        root = ["--allow-run-as-root"] if os.geteuid() == 0 else []
        cmd = [find_mpirun(), *root, "-np", str(int(ranks)), "--bind-to", "none", *cmd]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")
    env.update({k: v for k, v in MPI_LOCAL_ENV.items() if k not in os.environ})
    r = subprocess.run(cmd, cwd=here, env=env, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        err = [line for line in r.stdout.splitlines() if line.startswith("ERROR")]
        raise LammpsError(err[0] if err else f"exit status {r.returncode}", here / "log.rotate")
    return meta["schedule"]
