"""The protocol of one run (docs/physics.md, protocol) and its outputs (docs/run_folder.md).

    fill      N grains at random non-overlapping positions, drum at rest (seeded)
    settle    until the kinetic energy per grain < settle_ke · m g d
    spin      rotate at Ω from t = 0; discard `transient_rotations`
    window    `window_rotations`, sampled `samples_per_rotation` times per rotation:
              free surface (slice, side view, y_surf(x, z)) and velocity field
    outputs   run.json, profile.csv, surface_xz.csv, flow.csv (+ flow_layer.csv),
              snapshots/*.vtu + snapshots.pvd, side_view.png, profile.png

The stages are drumdem.stages' functions over the run's Engine (drumdem.engine), the
measurements drumdem.measurements' objects (accumulated every sample, checkpointed, then
written); the outputs are made in four steps: analysis (DrumRun._analyse), the
measurements' writers, pictures (DrumRun._pictures) and provenance (DrumRun._provenance,
run.json, written last).

Every stage advances in whole chunks of one sampling interval, so the schedule is a
function of the config alone. A checkpoint (engine state + protocol state + measurement
sums) is written atomically between chunks every `output.checkpoint_interval` wall
seconds; `resume=True` continues from it and, with the same thread count, gives the same
result bit for bit as a run never interrupted (checkpoints do not touch the state).
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import platform
import socket
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .config import G, RunConfig, check_threads
from . import checkpoint_file, stages
from .engine import Engine, health_from_arrays
from .errors import InputError, RunError
from .measure import frame_metrics
from .measurements import (SERIES_KEYS, CheckpointFieldError, FlowMeasurement, ProfileMeasurement,
                           Sample, SeriesMeasurement)
from .measurements import flatten as _flatten  # noqa: F401  (checkpoint helpers, kept importable here)
from .measurements import unflatten as _unflatten  # noqa: F401
from .output import atomic_open
from .fileio import jsonable as _jsonable
from .fileio import write_json
from .hugepages import describe as describe_hugepages

PHASES = ("fill", "settle", "spin", "window", "done")
CHECKPOINT = "checkpoint.npz"
# plain arrays + JSON, no pickle (drumdem.checkpoint_file). 4: format 3's arrays, the engine's
# stored losslessly packed (0.845 of format 3 on the Fig. 4a drum); 3: while the drum turns, the native engine's
# compact state (half a kick into the next step, no forces or torques: 0.68 of format 2's
# size); 2: the end-of-step state with forces (read as ever: runs started before continue
# through it); 1 was the pickled measurement state
CHECKPOINT_VERSION = 4
CHECKPOINT_VERSIONS_READ = (2, 3, 4)
LOCK = ".lock"
RUN_FILES = ("config.json", "run.json", CHECKPOINT)  # a folder holding one of these is a run folder
# The run guard (DrumRun._guard) stops a run whose state is broken: a NaN/inf, a grain centre
# outside the drum, or an overlap above this many grain diameters d (since the last reset:
# fill and settle, then the rotating phase). The committed runs stay below 0.14 d at fill and
# 0.09 d while rotating (s = 0.01); a linear spring past 0.2 d is no longer a contact model.
MAX_OVERLAP_D = 0.2


def engine_health(engine, config) -> dict:
    """The run guard's reading of the state, read-only (never ``diagnostics()``, which may
    rebuild the native engine's neighbour list): grains with a NaN/inf state, centres outside
    the drum, the largest overlap since the last reset [m], steps and time. An Engine answers
    itself (:meth:`Engine.health`: the native engine every step's overlap, grain–grain
    included; the others from their arrays and the overlap they track); any other object
    with the arrays is read by :func:`drumdem.engine.health_from_arrays`."""
    if isinstance(engine, Engine):
        return dict(engine.health())
    return health_from_arrays(engine, config)


def make_engine(config: RunConfig, threads=None, workdir=None):
    """The engine of ``run.backend``. ``workdir``: a run folder; the LAMMPS backend keeps its
    deck and log in ``workdir/lammps`` (the others ignore it)."""
    backend = config["run"]["backend"]
    if backend == "native":
        from .engine import NativeEngine

        return NativeEngine(config, threads)
    if backend == "lammps":
        from .backends.lammps import LammpsEngine

        return LammpsEngine(config, threads, workdir=None if workdir is None else Path(workdir) / "lammps")
    from .backends.yade import YadeEngine

    return YadeEngine(config, threads)


# ----------------------------------------------------------------------------------------
# provenance

# What a run writes into the tree while it goes (checkpoints, logs): data, not code, so a
# change there does not make the code version "dirty".
_DATA_PATHS = ("results", "logs")


def code_version(root=None) -> dict:
    """The source the run was made with: the drumdem version, the commit (`git describe`),
    and, when tracked code differs from that commit, "-dirty" with the changed files and a
    hash of their diff (so two dirty trees that ran the same code say so). Changes under
    results/ and logs/ — the checkpoints of runs in flight — are data and do not count."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    info = {"drumdem": __version__}

    def git(*args):
        r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, timeout=10)
        return r.stdout if r.returncode == 0 else None

    try:
        desc = git("describe", "--always", "--abbrev=12")
        if desc is None:
            return info
        info["git"] = desc.decode().strip()
        code = ["--", ".", *(f":(exclude){d}" for d in _DATA_PATHS)]
        files = (git("diff", "HEAD", "--name-only", "-z", *code) or b"").decode(errors="replace").split("\0")
        new = (git("ls-files", "--others", "--exclude-standard", "-z", *code) or b"").decode(errors="replace").split("\0")
        files, new = [f for f in files if f], [f for f in new if f]
        if files or new:
            h = hashlib.sha256(git("diff", "HEAD", "--binary", *code) or b"")
            for f in new:  # untracked source files: their names and contents
                h.update(f.encode() + b"\0")
                with contextlib.suppress(OSError):
                    h.update((root / f).read_bytes())
            listed = files + [f"{f} (untracked)" for f in new]
            info["git"] += "-dirty"
            info["modified"] = listed[:20] + ([f"... {len(listed) - 20} more"] if len(listed) > 20 else [])
            info["diff_sha256"] = h.hexdigest()[:16]
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo), else what platform says."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def machine_info() -> dict:
    return {
        "hostname": socket.gethostname(),
        "cpu": cpu_name(),
        "cores": len(os.sched_getaffinity(0)),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        **describe_hugepages(),  # how the engine's memory was mapped (speed only, never a value)
    }


# ----------------------------------------------------------------------------------------
# atomic files

_atomic_json = write_json


# ----------------------------------------------------------------------------------------

def snapshot_arrays(engine, config, positions) -> dict:
    """The per-grain arrays of a snapshot beyond positions, radii, velocities, kinds and ids
    (keyword arguments of output.write_vtu): angular velocity and mass where the engine gives
    them (mass from the config's density otherwise), and, from an engine that lists its
    contacts (native: ``contacts()``, recomputed from the state with the contact law, read
    only: no list rebuild after a step, no force evaluation), each grain's contact count and
    net contact force: the engine's ``contact_forces()`` (the last step's force minus m g)
    where it has it, else the sum over its contact list (measure.contact_sums)."""
    from .measure import contact_sums

    def optional(method):
        try:
            return method()
        except (NotImplementedError, AttributeError):
            return None

    out = {"angular_velocities": engine.angular_velocities()}
    masses = optional(engine.masses)
    out["masses"] = masses if masses is not None else \
        np.asarray(config.masses())[np.asarray(engine.kinds(), dtype=np.intp)]
    rows = optional(engine.contacts)
    if rows is not None:
        # the force the last step integrated where the engine gives it (the contact list's is
        # recomputed with the end-of-step velocities: under the slip cap's critically damped
        # viscous branch, the two differ by up to the whole tangential force)
        own = optional(engine.contact_forces)
        count, force = contact_sums(rows, positions, config.L, config["drum"]["periodic"], forces=own is None)
        out["contact_count"] = count
        out["contact_force"] = own if own is not None else force
    return out


class DrumRun:
    """One run of the protocol in a folder. ``run()`` does everything; ``resume=True``
    continues from the folder's checkpoint."""

    def __init__(self, config: RunConfig, out, *, threads=None, resume=False, progress=True,
                 log=None, status_every=None, engine_factory=None,
                 measurements=None):
        # engine_factory(config, threads, workdir=out) -> engine; default make_engine (the
        # LAMMPS cluster path passes an engine that replays a finished LAMMPS job's dumps)
        self.engine_factory = engine_factory
        # measurements(config) -> [Measurement, ...]: measured beside the default ones
        # (drumdem.measurements; e.g. PlateMobilisation.of), checkpointed and written alike
        self.extra_measurements = measurements
        self.status_every = status_every  # wall s between status lines through log (drumdem.status); None: none
        self.config = config
        self.out = Path(out)
        self.threads = threads
        self.resume = resume
        self.progress = progress
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        cfg = config
        om = cfg["drum"]["omega"]
        if om <= 0:
            raise InputError("drum.omega", om, "must be > 0 for a run (the drum has to rotate)")
        self.schedule = stages.Schedule.of(cfg)
        self.period = self.schedule.period
        self.sample_dt = self.schedule.sample_dt
        self.n_transient = self.schedule.n_transient
        self.n_window = self.schedule.n_window
        # snapshots at evenly spaced samples (indices of the rotating phase's samples, 0 the
        # first): of the window, its last sample included (output.snapshots_from = "window"), or
        # of the whole rotation, from its first sample to its last ("start")
        k = cfg["output"]["snapshots"]
        total = self.n_transient + self.n_window
        if not k:
            self.snapshot_chunks = []
        elif cfg["output"]["snapshots_from"] == "start":
            self.snapshot_chunks = sorted({total - 1} if k == 1 else
                                          {round(i * (total - 1) / (k - 1)) for i in range(k)})
        else:
            self.snapshot_chunks = sorted({self.n_transient + round((i + 1) * self.n_window / k) - 1
                                           for i in range(k)})
        # refused up front, before a folder is made or anything computed: threads beyond
        # this machine, a drum that does not fit in its memory, measurement grids that
        # cannot be built (they are built here, and used by run())
        check_threads(threads, "--threads")
        check_threads(cfg["engine"]["threads"], "engine.threads")
        cfg.check_memory()
        try:
            self._measures = self._measurements()
        except (ValueError, MemoryError, RuntimeError, OverflowError) as err:
            ms = cfg["measure"]
            raise InputError("measure", {k: ms[k] for k in ("bin_width_d", "slice_width_d", "grid_d")},
                             f"the measurement grids cannot be built ({type(err).__name__}: {err})") from None

    # -- state that a checkpoint carries ------------------------------------------------
    def _fresh_state(self):
        # rebuild_at_samples: a run started by this code rebuilds its neighbour list at the
        # end of every sampling interval, where its checkpoints are taken, so they store no
        # list-build positions (x0 XOR x packs to zeros: 0.81 of the size on the Fig. 4a drum). A checkpoint
        # without the key was started before it and continues without it, bit for bit.
        return {"phase": "fill", "chunk": 0, "settle_time": 0.0, "settled": False,
                "fill_fraction": None, "snapshots": [], "timings": {}, "steps": 0,
                "started": time.time(), "resumed": 0, "rebuild_at_samples": True}

    def _measurements(self):
        from .measure import FlowField, FreeSurfaceProfile

        cfg, ms = self.config, self.config["measure"]
        prof = FreeSurfaceProfile(cfg.R, cfg.L, bin_width=ms["bin_width_d"] * cfg.d,
                                  slice_width=ms["slice_width_d"] * cfg.d,
                                  periodic=cfg["drum"]["periodic"])
        flow = FlowField(cfg.R, cfg.L, cell_size=ms["grid_d"] * cfg.d)
        return prof, flow

    def _measurement_list(self, prof, flow) -> list:
        """The run's measurements: profile, flow, the time series (the checkpoint's order),
        then the extra ones."""
        extra = list(self.extra_measurements(self.config)) if self.extra_measurements else []
        return [ProfileMeasurement(prof), FlowMeasurement(flow), SeriesMeasurement(self.period)] + extra

    def _guard(self, engine, state):
        """The physics guard, read-only: stop the run (RunError, exit 1, one line) at the
        first NaN/inf, grain centre outside the drum, or overlap above MAX_OVERLAP_D · d.
        Called at every settling check and every sample of the rotating phase, and before
        every checkpoint, so a bad state is never saved over a good one."""
        h = engine_health(engine, self.config)
        d = self.config.d
        causes = []
        if h["non_finite"]:
            causes.append(f"{h['non_finite']} of {engine.n} grains have a NaN/inf position, velocity or "
                          f"force (first: grain {h['first_non_finite']})")
        if h["outside"]:
            causes.append(f"{h['outside']} of {engine.n} grain centres are outside the drum "
                          f"(first: grain {h['first_outside']})")
        seen = h["max_overlap_seen"]
        if not math.isfinite(seen) or seen > MAX_OVERLAP_D * d:
            causes.append(f"the largest overlap {seen / d:.3g} d is past the limit {MAX_OVERLAP_D:g} d")
        if not causes:
            return
        steps = h.get("steps")
        where = f"step {steps}, " if steps is not None else ""
        good = self._last_good
        kept = (f"the last good checkpoint is kept ({self.out / CHECKPOINT}: phase {good[0]}, "
                f"t = {good[1]:.6g} s)" if good and (self.out / CHECKPOINT).exists()
                else "no checkpoint was written")
        raise RunError(f"stopped at {where}t = {h['time']:.6g} s (phase {state['phase']}): "
                       + "; ".join(causes) + f"; {kept}; no run.json. These constants do not make a "
                       "sound contact at this time step: stiffer or more damped contacts "
                       "(contact.kn, contact.gamma_n, time.stiffness) or a smaller time.dt")

    def _tick(self, timings):
        """Add the wall time since the last tick to the running phase's entry of timings."""
        if self._clock is not None:
            phase, last = self._clock
            now = time.monotonic()
            timings[phase] = timings.get(phase, 0.0) + now - last
            self._clock = (phase, now)

    def _checkpoint(self, engine, state, measurements, force=False):
        now = time.monotonic()
        if not force and now - self._last_ckpt < self.config["output"]["checkpoint_interval"]:
            return
        self._guard(engine, state)  # never a bad state over a good checkpoint
        self._tick(state["timings"])  # a resumed run's timings then hold every segment
        try:
            arrays = {f"engine_{k}": v for k, v in engine.state(compact=state["phase"] in ("spin", "window")).items()}
        except NotImplementedError as err:
            if not getattr(self, "_warned_ckpt", False):
                self.log(f"checkpoints disabled: {err}")
                self._warned_ckpt = True
            return
        # saved_at / saved_time: when and at which simulated time it was written (how fast the
        # current segment goes: `study --dry-run`); not run state, dropped on load
        meta = dict(state, config_hash=self.config.hash(), omega=self._omega,
                    checkpoint_version=CHECKPOINT_VERSION, fingerprint=self._fingerprint,
                    saved_at=time.time(), saved_time=engine.time)
        arrays["meta"] = np.frombuffer(json.dumps(meta, default=_jsonable).encode(), dtype=np.uint8)
        for m in measurements:
            m.save(arrays)
        checkpoint_file.write(self.out / CHECKPOINT, arrays)
        self._last_ckpt = now
        self._last_good = (state["phase"], engine.time)

    def _load_checkpoint(self, engine, measurements):
        """Restore a checkpoint, or refuse it with one line (InputError): a checkpoint is
        data from disk — plain arrays and JSON, read with allow_pickle=False, every field
        checked before use (the engine checks its own arrays again)."""
        path = self.out / CHECKPOINT

        def refuse(why):
            return InputError("--resume", str(path), f"is not a usable checkpoint: {why}; nothing "
                              "was changed (delete the folder to start again)")
        import zipfile

        try:
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                if "meta" not in files:
                    raise refuse("no 'meta' record")
                meta = json.loads(bytes(z["meta"]).decode())
                if not isinstance(meta, dict):
                    raise refuse("'meta' is not a JSON object")
                version = meta.get("checkpoint_version", 1)
                if version not in CHECKPOINT_VERSIONS_READ:
                    raise refuse(f"format version {version}, this drumdem reads "
                                 f"{', '.join(map(str, CHECKPOINT_VERSIONS_READ))}")
                want = {"phase": str, "chunk": int, "settle_time": (int, float), "settled": bool,
                        "timings": dict, "config_hash": str, "omega": (int, float)}
                for k, kind in want.items():
                    if not isinstance(meta.get(k), kind):
                        raise refuse(f"'{k}' missing or not {getattr(kind, '__name__', kind)}")
                if not isinstance(meta.get("rebuild_at_samples", False), bool):
                    raise refuse("'rebuild_at_samples' not bool")
                if meta["phase"] not in PHASES or meta["chunk"] < 0 or not math.isfinite(meta["omega"]):
                    raise refuse("phase, chunk or omega out of range")
                if meta["config_hash"] != self.config.hash():
                    raise InputError("--resume", str(self.out),
                                     "the checkpoint was made by a different config (hash "
                                     f"{meta['config_hash']} vs {self.config.hash()})")
                engine_state = checkpoint_file.engine_arrays(z)   # packed arrays restored bit for bit
                for k, a in engine_state.items():
                    if not np.issubdtype(a.dtype, np.number):
                        raise refuse(f"engine array '{k}' is not numeric")
                # what this engine computes continuing this state (the state's grain order)
                self._fingerprint = engine.fingerprint(engine_state)
                if meta.get("fingerprint") and self._fingerprint and meta["fingerprint"] != self._fingerprint:
                    raise InputError("--resume", str(self.out),
                                     f"this engine computes differently from the one that started the "
                                     f"run (fingerprint {self._fingerprint} vs {meta['fingerprint']}): "
                                     "resuming would not continue the same trajectory; rebuild the "
                                     "code version in run segments, or start a new run")
                try:  # every measurement's arrays read (and checked) before anything is restored
                    loaded = [(m, m.read(z)) for m in measurements]
                except CheckpointFieldError as err:
                    raise refuse(str(err)) from None
                # Ω first: a parameter change invalidates the engine's cached forces, and the
                # restored state must keep the checkpoint's own (bit-for-bit continuation)
                self._omega = float(meta.pop("omega"))
                meta.pop("saved_at", None)
                meta.pop("saved_time", None)
                engine.set_omega(self._omega)
                engine.restore(engine_state)
            for m, st in loaded:
                m.restore(st)
        except InputError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, KeyError, ValueError, TypeError, IndexError,
                RuntimeError, UnicodeDecodeError) as err:
            raise refuse(f"{type(err).__name__}: {err}") from None
        for k in ("config_hash", "checkpoint_version", "fingerprint"):
            meta.pop(k, None)
        meta["resumed"] = meta.get("resumed", 0) + 1
        return meta

    # -- the run folder ------------------------------------------------------------------
    def _claim_folder(self):
        """Lock the run folder for this process (a second run into it is refused), and
        refuse a folder that is neither empty nor a run folder (never overwrite a user's
        files), or a finished run of another config."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise InputError("--out", str(out), "is a file, not a folder")
        # a lock or a study's log alone does not make a folder someone else's
        foreign = [f for f in out.iterdir() if not f.name.startswith(".") and f.name != "study.log"] \
            if out.is_dir() else []
        if foreign and not any((out / f).exists() for f in RUN_FILES):
            raise InputError("--out", str(out), "is not empty and not a run folder (no config.json, "
                             "run.json or checkpoint): choose an empty or new folder")
        out.mkdir(parents=True, exist_ok=True)
        fh = open(out / LOCK, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            who = fh.read().strip() or "another process"
            fh.close()
            raise InputError("--out", str(out), f"is in use by a running run ({who}): wait for it "
                             "or choose another folder") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        fh.flush()
        self._lock = fh  # held until this object is collected or the process ends
        done = out / "run.json"
        if done.exists():
            try:
                with open(done) as f:
                    old = json.load(f).get("derived", {}).get("config_hash")
            except (OSError, ValueError, AttributeError):
                old = None
            if old != self.config.hash():
                raise InputError("--out", str(out), f"holds a finished run of another config (hash "
                                 f"{old} vs {self.config.hash()}): choose another folder")

    def _release_folder(self):
        fh = getattr(self, "_lock", None)
        if fh is not None:
            try:
                fcntl.flock(fh, fcntl.LOCK_UN)
            finally:
                fh.close()
            self._lock = None

    # -- the protocol --------------------------------------------------------------------
    def run(self) -> dict:
        try:
            self._claim_folder()
        except OSError as err:  # unreadable, read-only, under a file, ...: one line, exit 2
            where = f" ({err.filename})" if err.filename and str(err.filename) != str(self.out) else ""
            raise InputError("--out", str(self.out), f"cannot be used as a run folder: "
                             f"{err.strerror or err}{where}") from None
        try:
            return self._run()
        finally:
            for bar in getattr(self, "_bars", ()):  # a stopped run leaves no half-drawn bar
                bar.close()
            engine = self.__dict__.pop("_engine", None)
            # the engine's process, scene or files go, whatever ended the run; a failing close
            # is not the run's error and never hides it
            try:
                if engine is not None:
                    engine.close()
            except Exception:  # noqa: BLE001
                pass
            finally:
                self._release_folder()

    def _run(self) -> dict:
        cfg = self.config
        ckpt = self.out / CHECKPOINT
        if (self.out / "run.json").exists() and not self.resume:
            raise InputError("--out", str(self.out), "already holds a finished run (use another --out, "
                             "or delete it to run again)")
        if ckpt.exists() and not self.resume:
            raise InputError("--out", str(self.out), "holds an interrupted run: continue it with --resume "
                             "(or choose another --out)")
        if (self.out / "run.json").exists() and self.resume:
            self.log(f"{self.out}: already complete")
            with open(self.out / "run.json") as fh:
                return json.load(fh)

        engine = (self.engine_factory or make_engine)(cfg, self.threads, workdir=self.out)
        self._engine = engine  # closed by run()
        prof, flow = self.__dict__.pop("_measures", None) or self._measurements()
        measurements = self._measurement_list(prof, flow)
        self._last_good = None        # (phase, simulated time) of the last checkpoint written
        self._fingerprint = None      # a fresh run's below, a resumed one's from its checkpoint
        self._omega = 0.0
        self._clock = None            # (phase, last tick) while a timed phase runs
        self._last_ckpt = time.monotonic()
        if self.resume and ckpt.exists():
            state = self._load_checkpoint(engine, measurements)
            self._last_good = (state["phase"], engine.time)
            self.log(f"resuming {self.out} at phase {state['phase']}, t = {engine.time:.4g} s")
            before = (state.get("segments") or [{}])[-1].get("engine", {}).get("threads")
            now = engine.info().get("threads")
            if before is not None and now is not None and before != now and not engine.thread_count_invariant:
                self.log(f"warning: resuming with {now} thread(s), the previous segment ran {before}: the "
                         "result may differ bit-wise from an uninterrupted run (bit for bit needs the same "
                         "thread count); run.json records the threads of every segment")
        else:
            self._fingerprint = engine.fingerprint()
            state = self._fresh_state()
        # each segment of a run (the first and every resume) records what ran it
        state.setdefault("segments", []).append({
            "code": code_version(), "engine": engine.info(), "fingerprint": self._fingerprint,
            "hostname": socket.gethostname(), "cpu": cpu_name(), "cores": len(os.sched_getaffinity(0)),
            "started": time.time(), "phase": state["phase"],
            "simulated_time": engine.time})
        _atomic_json(self.out / "config.json", {"config": cfg.to_dict(), "derived": cfg.derived()})

        timings = state["timings"]
        m_d = cfg.masses()[0]
        ke_limit = stages.settle_limit(cfg)
        status = None
        if self.status_every:
            from .status import StatusLog

            status = StatusLog(self.log, self.status_every, dt=engine.dt, mgd=m_d * G * cfg.d)
        self._status = status

        def timed(phase, fn):
            # the phase clock: checkpoints taken inside fn tick it (see _checkpoint)
            self._clock = (phase, time.monotonic())
            fn()
            self._tick(timings)
            self._clock = None

        # 1. fill
        if state["phase"] == "fill":
            def fill():
                try:
                    stages.fill(engine, cfg)
                except RunError:
                    raise
                except RuntimeError as err:  # the drum would not take its grains: one line, exit 1
                    raise RunError(f"fill: {err}; no checkpoint was written, no run.json") from None
            timed("fill", fill)
            self._guard(engine, state)
            state["phase"] = "settle"
            self._checkpoint(engine, state, measurements, force=True)

        # 2. settle
        if state["phase"] == "settle":
            def settle():
                pr = cfg["protocol"]
                bar = self._bar(pr["settle_max_time"], "settle")
                if status:
                    status.start(engine.n)

                def observe(d, ke, elapsed):
                    self._guard(engine, state)
                    if status and (status.due() or ke < ke_limit or elapsed >= pr["settle_max_time"]):
                        status.line("settle", engine.time, None, ke, d.get("contacts"),
                                    d.get("max_overlap", float("nan")) / cfg.d)
                    if ke >= ke_limit and elapsed >= pr["settle_max_time"]:
                        self.log(f"warning: not settled after {pr['settle_max_time']} s "
                                 f"(KE/grain = {ke / (m_d * G * cfg.d):.3g} m g d); rotating anyway")

                def after(elapsed, ke):
                    state["settle_time"] = elapsed
                    if bar:
                        bar.update(min(pr["settle_check"], bar.total - bar.n))
                        bar.set_postfix_str(f"KE/grain {ke / (m_d * G * cfg.d):.2e} m g d")
                    self._checkpoint(engine, state, measurements)

                settled, _ = stages.settle(engine, ke_limit, pr["settle_check"], pr["settle_max_time"],
                                           state["settle_time"], observe=observe, after=after)
                if settled:
                    state["settled"] = True
                if bar:
                    bar.close()
            timed("settle", settle)
            self._record_fill(engine, state)
            self._omega = cfg["drum"]["omega"]
            stages.spin(engine, self._omega)  # from here on: the largest overlap while rotating
            state["phase"] = "spin"
            state["spin_start"] = engine.time
            self._checkpoint(engine, state, measurements, force=True)

        # 3–4. rotate: transient chunks, then the sampled window
        if state["phase"] in ("spin", "window"):
            total = self.schedule.total

            def rotate():
                bar = self._bar(total * self.sample_dt, "rotate", initial=state["chunk"] * self.sample_dt)
                snaps = self.out / "snapshots"
                ms = cfg["measure"]
                if status:
                    status.start(engine.n)

                def each(chunk):
                    self._guard(engine, state)  # read-only (no diagnostics(): the trajectory stays)
                    k = chunk - self.n_transient
                    pos, rad, vel = engine.positions(), engine.radii(), engine.velocities()
                    fm = frame_metrics(pos, rad, vel, cfg.R, cfg.L, bin_width=ms["bin_width_d"] * cfg.d,
                                       slice_width=ms["slice_width_d"] * cfg.d,
                                       periodic=cfg["drum"]["periodic"])
                    sample = Sample(engine, k, engine.time - state["spin_start"], pos, rad, vel, fm)
                    if k >= 0:
                        state["phase"] = "window"
                    for m in measurements:
                        if k >= 0 or not m.window_only:
                            m.accumulate(sample)
                    if chunk in self.snapshot_chunks:
                        self._snapshot(engine, snaps, state, pos, rad, vel)
                    state["chunk"] = chunk + 1
                    if status and (status.due() or state["chunk"] >= total):  # read-only: no diagnostics()
                        status.rotate_line(state["phase"], engine.time, sample.t / self.period,
                                           pos, rad, vel, fm, cfg)
                    if bar:
                        bar.update(min(self.sample_dt, bar.total - bar.n))  # no round-off past 100 %
                        bar.set_postfix_str(f"Ω t = {(engine.time - state['spin_start']) / self.period:.2f} rot")
                    if state["chunk"] < total:
                        self._checkpoint(engine, state, measurements)

                stages.rotate(engine, self.sample_dt, state["chunk"], total, each,
                              rebuild_at_samples=bool(state.get("rebuild_at_samples")))
                if bar:
                    bar.close()
            timed("rotate", rotate)
            state["phase"] = "done"
            # what was computed survives a failure while writing the outputs (a full disk):
            # --resume then only writes them
            self._checkpoint(engine, state, measurements, force=True)

        return self._finish(engine, state, measurements)

    def _bar(self, total, desc, initial=0.0):
        if not self.progress or getattr(self, "_status", None):
            return None
        try:
            from tqdm import tqdm
        except ImportError:
            return None
        bar = tqdm(total=total, initial=initial, desc=desc, unit="s sim", file=sys.stderr,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated "
                              "[{elapsed}<{remaining}] {postfix}", dynamic_ncols=True)
        self.__dict__.setdefault("_bars", []).append(bar)
        return bar

    def _record_fill(self, engine, state):
        from .measure import measured_fill_fraction

        cfg = self.config
        ff = measured_fill_fraction(engine.positions(), engine.radii(), cfg.R, cfg.L,
                                    bin_width=cfg["measure"]["bin_width_d"] * cfg.d,
                                    slice_width=cfg["measure"]["slice_width_d"] * cfg.d,
                                    periodic=cfg["drum"]["periodic"],
                                    bulk_solid_fraction=cfg["drum"]["bulk_fraction"])
        state["fill_fraction"] = ff.as_dict()
        d = engine.diagnostics()
        state["settled_diagnostics"] = {k: d[k] for k in ("kinetic_energy", "max_overlap", "contacts", "outside")
                                        if k in d}
        state["settled_diagnostics"]["max_overlap_fill_settle_over_d"] = d["max_overlap_seen"] / cfg.d
        state["settled_at"] = engine.time

    def _snapshot(self, engine, snaps, state, pos, rad, vel):
        from .output import write_drum_vtu, write_pvd, write_vtu

        snaps.mkdir(exist_ok=True)
        i = len(state["snapshots"])
        name = f"grains_{i:04d}.vtu"
        angle = self._omega * (engine.time - state["spin_start"])
        write_vtu(snaps / name, pos, rad, vel, kinds=engine.kinds(), ids=np.arange(len(rad)),
                  **snapshot_arrays(engine, self.config, pos),
                  field={"TimeValue": engine.time, "drum_angle": angle,
                         "rotations": angle / (2 * math.pi), "sample": state["chunk"]})
        drum = f"drum_{i:04d}.vtu"
        write_drum_vtu(snaps / drum, self.config.R, self.config.L, angle=angle,
                       plates=not self.config["drum"]["periodic"], time=engine.time)
        state["snapshots"].append([engine.time, f"snapshots/{name}", f"snapshots/{drum}"])
        entries = [(t, g) for t, g, _ in state["snapshots"]]
        write_pvd(self.out / "snapshots.pvd", entries)
        write_pvd(self.out / "drum.pvd", [(t, d) for t, _, d in state["snapshots"]])

    # -- the outputs: analysis, writers, pictures, provenance ------------------------------
    def _finish(self, engine, state, measurements) -> dict:
        t0 = time.monotonic()
        analysis = self._analyse(measurements)
        for m in measurements:
            m.write(self.out, analysis)
        if self.config["output"]["pictures"]:
            self._pictures(engine, analysis)
        state["timings"]["outputs"] = time.monotonic() - t0
        record = self._provenance(engine, state, analysis)
        _atomic_json(self.out / "run.json", record)  # written last: its presence means complete
        try:
            (self.out / CHECKPOINT).unlink()
        except FileNotFoundError:
            pass
        return record

    def _analyse(self, measurements) -> "Analysis":
        """What the run's measurements say: the flowing layer, the S index, the model fit
        with its curve, the Eq. 1 fit, the shape with errors from blocks of the window (not
        from the spread of the instantaneous surface), the bed's rotation rate, the steady
        state. A part that cannot be measured is logged and left None; the rest is kept."""
        from . import metrics
        from .fit import headline_fit, headline_s_index
        from .measure import eq1_pairs, fit_eq1, flowing_layer

        cfg = self.config
        prof = _measurement(measurements, ProfileMeasurement).profile
        flow = _measurement(measurements, FlowMeasurement).field
        layer = None
        try:
            layer = flowing_layer(flow, prof.x, prof.y, L=None if cfg["drum"]["periodic"] else cfg.L)
        except Exception as err:  # a bed that did not flow has no layer; say so, keep the rest
            self.log(f"warning: no flowing layer measured ({err})")

        x, y, sd = prof.x / cfg.R, prof.y / cfg.R, prof.y_std / cfg.R
        ok = np.isfinite(y)
        summary = {"s_index": None, "fit": None, "eq1": None}
        # the headline S and fit: the same computation as ./drumdem fit RUNFOLDER
        summary["s_index"] = headline_s_index(x, y, sd)
        lam = cfg.lam()
        model_curve = None
        try:
            fr = headline_fit(x, y, sd, lam)
            summary["fit"] = fr.as_dict()
            if lam > 0:
                xs = np.linspace(-1, 1, 401)
                model_curve = (xs, fr.model(xs, y0=fr.y0 or 0.0, follow_wall=True))
        except Exception as err:
            self.log(f"warning: model fit failed ({err})")
        if layer is not None and not cfg["drum"]["periodic"]:
            try:
                tp, hl, _ = eq1_pairs(layer)
                if len(tp) >= 3:
                    summary["eq1"] = fit_eq1(tp, hl).as_dict()
            except Exception as err:
                self.log(f"warning: Eq. 1 fit failed ({err})")

        series = _measurement(measurements, SeriesMeasurement).array()
        rot = series[:, 0] / self.period
        win0 = self.n_transient * self.sample_dt / self.period
        in_win = rot > win0 + 1e-9
        shape = metrics.shape_metrics(x[ok], y[ok])
        summary["shape"] = {k: {"value": v, "error": metrics.block_mean(series[in_win, 1 + SERIES_KEYS[1:].index(k)])[1]}
                            for k, v in shape.items()}
        om_bed, om_err, _ = metrics.block_mean(series[in_win, SERIES_KEYS.index("omega_bed")])
        om = cfg["drum"]["omega"]
        summary["bed_rotation"] = {"omega_bed": om_bed, "error": om_err, "over_omega": om_bed / om,
                                   "over_omega_error": om_err / om,
                                   "definition": "least-squares solid-body rate of the grains with "
                                                 "y < -0.7 R not touching the cylinder, block SEM"}
        steady = metrics.steady_state(rot, series[:, SERIES_KEYS.index("mean_slope")], win0)
        if steady["blocks"] and not steady["steady_in_window"]:
            when = steady["steady_from_rotations"]
            self.log("warning: the mean slope was not steady when the window began at "
                     f"{win0:.2f} rotations ({'settled at ' + format(when, '.2f') if when is not None else 'still drifting by ' + format(steady['window_drift'], '.3f')}): "
                     "raise protocol.transient_rotations")
        title = (f"R={cfg['drum']['R_over_d']:g}d L={cfg['drum']['L_over_d']:g}d "
                 f"Ω={cfg['drum']['omega']:g} rad/s Λ={lam:.3f} μ_plate={cfg.contact('plates')['mu']:g}")
        return Analysis(summary=summary, layer=layer, model_curve=model_curve, steady=steady, series=series,
                        rotations=rot, window_start=win0, title=title, profile=prof)

    def _pictures(self, engine, analysis):
        """side_view.png, profile.png, steady_state.png (output.pictures)."""
        from .output import profile_png, side_view_png, steady_state_png

        cfg, out, a = self.config, self.out, analysis
        side_view_png(out / "side_view.png", engine.positions(), engine.radii(), engine.velocities(),
                      cfg.R, profile=a.profile, title=a.title)
        profile_png(out / "profile.png", a.profile, model_curve=a.model_curve, title=a.title)
        om = cfg["drum"]["omega"]
        steady_state_png(out / "steady_state.png", a.rotations, a.series[:, SERIES_KEYS.index("mean_slope")],
                         a.series[:, SERIES_KEYS.index("omega_bed")] / om, a.window_start, steady=a.steady,
                         title=a.title)

    def _provenance(self, engine, state, analysis) -> dict:
        """run.json's record: config, derived quantities, code, engine, machine, timings,
        protocol, diagnostics, results, steady state, segments, files, warnings."""
        cfg, out = self.config, self.out
        timings = state["timings"]
        diag = engine.diagnostics()
        steps = diag.get("steps", 0)
        rotate_steps = round((self.n_transient + self.n_window) * self.sample_dt / engine.dt)
        record = {
            "config": cfg.to_dict(),
            "derived": cfg.derived(),
            # the source this process loaded when its segment started, not the tree as it is
            # now: a long run's tree may move on while the run goes
            "code": (state.get("segments") or [{}])[-1].get("code") or code_version(),
            "engine": engine.info(),
            "machine": machine_info(),
            "timings": dict(timings, total=sum(v for k, v in timings.items()),
                            steps=steps,
                            rotate_particle_steps_per_s=(engine.n * rotate_steps / timings["rotate"]
                                                         if timings.get("rotate") else None)),
            "protocol": {"settled": state["settled"], "settle_time": state["settle_time"],
                         "settled_at": state.get("settled_at"), "samples": analysis.profile.n_frames,
                         "sample_interval": self.sample_dt, "transient_samples": self.n_transient,
                         "resumed": state.get("resumed", 0)},
            "fill_fraction": state["fill_fraction"],
            "diagnostics": {
                "max_overlap_over_d": diag["max_overlap_seen"] / cfg.d,  # while rotating
                "max_overlap_now_over_d": diag["max_overlap"] / cfg.d,
                "kinetic_energy": diag["kinetic_energy"],
                "contacts": diag["contacts"],
                "outside": diag["outside"],
                "n": engine.n,
                "settled": state.get("settled_diagnostics"),
            },
            "results": analysis.summary,
            "steady_state": {"quantity": "mean_slope", **analysis.steady},
            "segments": state.get("segments", []),
            "files": sorted(str(p.relative_to(out)) for p in out.rglob("*")
                            if p.is_file() and not p.name.startswith(".") and p.name != CHECKPOINT),
        }
        if record["diagnostics"]["max_overlap_over_d"] > 0.02:
            msg = (f"largest overlap {record['diagnostics']['max_overlap_over_d']:.3%} of d exceeds 2 %: "
                   "raise time.stiffness")
            record["warnings"] = [msg]
            self.log("warning: " + msg)
        threads = [(s.get("engine") or {}).get("threads") for s in record["segments"]]
        record["protocol"]["threads_per_segment"] = threads
        if len(set(threads)) > 1 and not engine.thread_count_invariant:
            record.setdefault("warnings", []).append(
                f"the segments of this run ran with {threads} threads: the result may differ bit-wise "
                "from an uninterrupted run")
        return record


@dataclass
class Analysis:
    """What DrumRun._analyse derives from the measurements, for the writers and pictures."""
    summary: dict
    layer: object
    model_curve: object
    steady: dict
    series: np.ndarray
    rotations: np.ndarray
    window_start: float
    title: str
    profile: object


def _measurement(measurements, kind):
    return next(m for m in measurements if isinstance(m, kind))

def run(config: RunConfig, out, **kwargs) -> dict:
    return DrumRun(config, out, **kwargs).run()
