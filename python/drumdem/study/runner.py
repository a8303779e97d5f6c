"""Running a study's points: each point's run folder locked while it runs, the points run
in local worker processes or on a Dask cluster, resumable (docs/commands.md, study).

A folder with run.json is complete and skipped; one with checkpoint.npz is resumed. While a
run is in progress its process holds an exclusive ``flock`` on ``<folder>/.lock``: a second
study process started on the same tree leaves that point to it and runs the others, so
several processes (on one machine or on hosts sharing the filesystem) share one study's
points without running any twice; the last one to finish writes the full summary.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import time
import traceback
from pathlib import Path

from ..config import RunConfig
from ..errors import InputError
from .expansion import CHECKPOINT, RUN_JSON, Study

__all__ = ["run_point", "run_study", "point_status", "lock_holder", "LOCK", "RUN_LOG", "STATUS_EVERY"]

LOCK = ".lock"
RUN_LOG = "study.log"
STATUS_EVERY = 30.0  # wall seconds between a running point's status lines in its study.log

def _held_elsewhere(lock_path: Path) -> bool:
    """Whether another process holds the run's lock (shared test lock, released at once)."""
    if not lock_path.exists():
        return False
    with open(lock_path, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


def lock_holder(folder) -> str:
    """Who holds a run folder's lock, as its lock file says ("pid N on host")."""
    try:
        return (Path(folder) / LOCK).read_text(encoding="utf-8", errors="replace").strip() or "another process"
    except OSError:
        return "another process"


def point_status(folder, config_hash=None) -> str:
    """'done' (run.json of this config), 'conflict' (run.json of another config), 'running'
    (another process holds the lock), 'partial' (a checkpoint to resume) or 'todo'."""
    folder = Path(folder)
    rj = folder / RUN_JSON
    if rj.exists():
        if config_hash is not None:
            try:
                with open(rj) as fh:
                    h = json.load(fh).get("derived", {}).get("config_hash")
            except (OSError, ValueError):
                return "conflict"
            if h != config_hash:
                return "conflict"
        return "done"
    if _held_elsewhere(folder / LOCK):
        return "running"
    if (folder / CHECKPOINT).exists():
        return "partial"
    return "todo"


def run_point(config_dict: dict, folder: str, threads: int | None = None) -> dict:
    """Run (or resume, or skip if complete) one point in ``folder``. Returns a small dict:
    status 'done' (with seconds, resumed), 'running' (another process holds the folder: it
    is left to that process, not waited for, so several study processes share one study's
    points) or 'failed' (with error, traceback). Never raises for a failing run, so one bad
    point does not stop the others."""
    t0 = time.time()
    folder = Path(folder)
    host = os.uname().nodename
    def elsewhere():
        return {"status": "running", "seconds": time.time() - t0, "host": host, "holder": lock_holder(folder)}

    if _held_elsewhere(folder / LOCK):
        return elsewhere()
    try:
        from ..protocol import run  # the engine, loaded in the worker only

        cfg = RunConfig(config_dict)
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / RUN_LOG, "a", encoding="utf-8") as logf:
            def log(msg):
                logf.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} [{host}:{os.getpid()}] {msg}\n")
                logf.flush()
            was = ("done" if (folder / RUN_JSON).exists() else
                   "partial" if (folder / CHECKPOINT).exists() else "todo")
            log(f"start ({was}), threads={threads}")
            # the run locks its folder (<folder>/.lock); status lines (drumdem.status) go into
            # this point's study.log, as a run's stderr gets them
            rec = run(cfg, folder, threads=threads, resume=True, progress=False, log=log,
                      status_every=STATUS_EVERY)
            log(f"complete, {rec['timings'].get('total', float('nan')):.1f} s of run time")
        return {"status": "done", "seconds": time.time() - t0, "host": host,
                "resumed": rec.get("protocol", {}).get("resumed", 0), "was": was}
    except Exception as err:  # noqa: BLE001 - reported, the study carries on
        if isinstance(err, InputError) and _held_elsewhere(folder / LOCK):
            return elsewhere()  # another process claimed the folder between the check and the run
        return {"status": "failed", "seconds": time.time() - t0, "host": host,
                "error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}


def _init_worker(parent_pid: int, threads):
    """Local worker process: die with the study process (so a `kill -9` of the study leaves
    no orphan that keeps writing; its checkpoint is resumed on restart) and pin OpenMP."""
    if threads:
        os.environ["OMP_NUM_THREADS"] = str(threads)
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _portable_task(python_dir: str):
    """The Dask task: a closure (so cloudpickle ships it by value) that finds drumdem on
    the worker through the shared filesystem, then calls :func:`run_point`."""
    def drumdem_run_point(config_dict, folder, threads):
        import sys as _sys

        if python_dir not in _sys.path:
            _sys.path.insert(0, python_dir)
        from drumdem.study import run_point as _run_point

        return _run_point(config_dict, folder, threads)
    return drumdem_run_point


def _default_threads(jobs):
    return max(1, len(os.sched_getaffinity(0)) // max(jobs, 1))


def run_study(study: Study, root, *, jobs=None, threads=None, scheduler=None, log=print) -> dict:
    """Run every point not yet complete. Returns {index: outcome dict}; outcome status is
    'done' (now or before: 'skipped' is True then) or 'failed'."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    limit = jobs                      # with a scheduler: only --jobs limits the tasks in flight
    jobs = jobs or study.jobs or 1
    if threads is None:
        threads = study.threads if study.threads is not None else (1 if scheduler else _default_threads(jobs))
    outcomes: dict[int, dict] = {}
    todo = []
    for p in study.points:
        folder = study.folder(p, root)
        st = point_status(folder, p.hash)
        if st == "done":
            outcomes[p.index] = {"status": "done", "skipped": True}
        elif study.reused(folder, root):  # another study's run: it is resumed there, not here
            outcomes[p.index] = {"status": st, "skipped": True, "elsewhere": str(folder)}
            log(f"point {p.index}: {st} in {folder} (study.reuse); it is run by its own study, not this one")
        elif st == "running":  # another study process (or a plain `drumdem run`) has it
            outcomes[p.index] = {"status": "running", "skipped": True, "holder": lock_holder(folder)}
            log(f"point {p.index}: running in another process ({outcomes[p.index]['holder']}); left to it")
        elif st == "conflict":
            outcomes[p.index] = {"status": "failed", "error": f"{folder}/run.json was made by another config "
                                 "(hash differs): move it away"}
        else:
            todo.append((p, folder, st))
    n_skip = sum(1 for o in outcomes.values() if o.get("skipped") and o["status"] == "done")
    where = (f"Dask scheduler {scheduler}" + (f", at most {limit} at a time" if limit else "")
             if scheduler else f"{jobs} local job(s)")
    log(f"study {study.name}: {len(study.points)} run(s), {n_skip} complete, {len(todo)} to run "
        f"({sum(1 for t in todo if t[2] == 'partial')} to resume) on {where}, "
        f"{threads or 'auto'} thread(s) each -> {root}")
    if not todo:
        return outcomes
    total = len(todo)
    done_count = [0]

    def report(p, folder, res):
        done_count[0] += 1
        outcomes[p.index] = dict(res, skipped=False)
        if res["status"] == "done":
            extra = f", resumed x{res['resumed']}" if res.get("resumed") else ""
            log(f"[{done_count[0]}/{total}] {folder.name}: done in {res['seconds']:.0f} s{extra}")
        elif res["status"] == "running":
            log(f"[{done_count[0]}/{total}] {folder.name}: running in another process ({res['holder']}); left to it")
        else:
            log(f"[{done_count[0]}/{total}] {folder.name}: FAILED: {res['error']}")

    if scheduler:
        _run_dask(scheduler, todo, threads, limit, report)
    else:
        _run_local(todo, threads, jobs, report)
    return outcomes


def _run_local(todo, threads, jobs, report):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")  # no fork of a process that may hold OpenMP threads
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx,
                             initializer=_init_worker, initargs=(os.getpid(), threads)) as ex:
        futs = {ex.submit(run_point, p.config.to_dict(), str(folder), threads): (p, folder)
                for p, folder, _ in todo}
        try:
            for fut in as_completed(futs):
                p, folder = futs[fut]
                try:
                    res = fut.result()
                except BrokenProcessPool as err:
                    res = {"status": "failed", "seconds": 0.0,
                           "error": f"worker process died ({err}); rerun the study to resume"}
                report(p, folder, res)
        except KeyboardInterrupt:
            for f in futs:
                f.cancel()
            raise


def _run_dask(address, todo, threads, limit, report):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError("--scheduler", address, "needs the dask distributed package "
                         "(Debian: python3-distributed)") from None
    python_dir = str(Path(__file__).resolve().parents[2])
    task = _portable_task(python_dir)
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as err:
        raise InputError("--scheduler", address, f"cannot connect ({err})") from None
    with client:
        pending = list(todo)
        futs = {}

        def submit_next(ac=None):
            p, folder, _ = pending.pop(0)
            fut = client.submit(task, p.config.to_dict(), str(folder.resolve()), threads,
                                key=f"drumdem-{folder.name}-{os.getpid()}-{time.time_ns()}", pure=False)
            futs[fut.key] = (p, folder)
            if ac is not None:
                ac.add(fut)
            return fut

        first = [submit_next() for _ in range(min(len(pending), limit or len(pending)))]
        ac = as_completed(first)
        for fut in ac:
            p, folder = futs[fut.key]
            try:
                res = fut.result()
            except Exception as err:  # noqa: BLE001 - e.g. KilledWorker
                res = {"status": "failed", "seconds": 0.0, "error": f"Dask task: {type(err).__name__}: {err}"}
            report(p, folder, res)
            if pending:
                submit_next(ac)


