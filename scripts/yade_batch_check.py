#!/usr/bin/python3.11
"""Run a yade-batch table of drumdem runs, then check every job; exit 1 if any failed.

``yade-batch`` (YADE 2023.02a) exits 0 even when jobs fail, so this wrapper runs it and then
checks, for every table line it ran: the job's exit status (from yade-batch's own report
line), its log (no traceback, ends with ``yade_drum: complete <folder>``), and the run folder
(``run.json`` present, made by the YADE backend from the same config: its config hash is the
one ``scripts/yade_drum.py`` derives from the table line, no grain outside the drum). It
prints one line per job and exits 0 only when every job passed.

    scripts/yade_batch_check.py TABLE [--jobs N] [--lines 2,3-5] [--logdir DIR]
                                [--script scripts/yade_drum.py] [--stock-jobs] [--http]
                                [--check-only] [--dry-run]

Run it from the repository root (the tables' paths and the run folders are relative to it).

Ports. By default nothing listens: jobs run through ``scripts/yade_headless.py`` (Debian's
python3.11 with YADE imported headless) instead of the ``yade`` launcher, which would start
its telnet and XML-RPC servers for each job, and yade-batch's own HTTP status page
(port 9080+) is not started. ``--stock-jobs`` runs the jobs with ``yade`` itself and
``--http`` keeps the status page, as plain ``yade-batch`` does.
"""
import argparse
import importlib.util
import json
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "python"))
PY311 = "/usr/bin/python3.11"
YADE_BATCH = "/usr/bin/yade-batch"

# yade-batch run in-process with http.server.HTTPServer failing to bind: its
# runHttpStatsServer then prints "No free port ..., not starting HTTP stats server".
# (exec'd in the real __main__: YADE's import runs PyRunner commands there that need
# __builtins__ to be the module, which runpy's fresh namespace does not give)
NO_HTTP = r"""
import http.server, sys, __main__
class _NoHTTP:
    def __init__(self, *a, **k):
        raise OSError("HTTP status server disabled by scripts/yade_batch_check.py")
http.server.HTTPServer = _NoHTTP
sys.argv = [sys.argv[1]] + sys.argv[2:]
__main__.__file__ = sys.argv[0]
exec(compile(open(sys.argv[0]).read(), sys.argv[0], "exec"), __main__.__dict__)
"""

REPORT = re.compile(r"^#(\d+) \((.*?)\) (done|FAILED)\s+\(exit status (-?\d+)\), duration (\S+), log (.+?)(, plot .*)?$")


def load_yade_drum():
    spec = importlib.util.spec_from_file_location("yade_drum", HERE / "yade_drum.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def table_lines(table):
    """{line number: {column: raw text}} as yade-batch reads the table."""
    from drumdem.backends.yade import import_yade

    import_yade(1)
    from yade import utils

    return utils.TableParamReader(table).paramDict()


def expected(table, line, yd):
    """(folder, config hash) that yade_drum.py derives from the table line."""
    import math

    raw = table_lines(table)[line]
    params = {k: eval(v, math.__dict__) for k, v in raw.items()
              if k != "description" and not k.startswith("!")}
    source = params.pop("study", None) or params.pop("config", None)
    out = params.pop("out", None)
    kind, cfg, folder = yd.plan(source, out, params)
    return folder, cfg.hash()


def wanted_lines(spec, available):
    if not spec:
        return sorted(available)
    out = []
    for part in spec.split(","):
        if "-" in part:
            a, b = (int(x) for x in part.split("-"))
            out += list(range(a, b + 1))
        elif part.strip():
            out.append(int(part))
    return [l for l in out if l in available]


def run_batch(args, logdir):
    cmd = [PY311, "-c", NO_HTTP, YADE_BATCH] if not args.http else [YADE_BATCH]
    cmd += ["-j", str(args.jobs), "--job-threads", "1", "--log", str(logdir / "@.log"),
            "--disable-pynotify", "--plot-update", "0"]
    if not args.stock_jobs:
        cmd += ["--executable", str(HERE / "yade_headless.py")]
    if args.lines:
        cmd += ["-l", args.lines]
    if args.dry_run:
        cmd += ["--dry-run"]
    cmd += [args.table, args.script]
    print("yade_batch_check: " + " ".join(cmd[:1] + (["-c", "<no-http shim>"] + cmd[3:] if not args.http else cmd[1:])),
          flush=True)
    t0 = time.monotonic()
    with open(logdir / "yade-batch.log", "w") as fh:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines = []
        for line in proc.stdout:
            fh.write(line)
            fh.flush()
            lines.append(line.rstrip("\n"))
            if line.startswith("#") or "FAILED" in line or "Traceback" in line or line.startswith("All jobs"):
                print("  yade-batch: " + line.rstrip(), flush=True)
        code = proc.wait()
    return code, lines, time.monotonic() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(prog="scripts/yade_batch_check.py", description=__doc__.splitlines()[0])
    ap.add_argument("table")
    ap.add_argument("--jobs", "-j", type=int, default=2, help="parallel jobs (default 2)")
    ap.add_argument("--lines", "-l", help="table lines to run, e.g. 3,5-6 (default: all)")
    ap.add_argument("--logdir", help="job logs (default: runs/yade-batch/<table name>)")
    ap.add_argument("--script", default=str(HERE / "yade_drum.py"))
    ap.add_argument("--stock-jobs", action="store_true", help="run jobs with the yade launcher (opens its servers)")
    ap.add_argument("--http", action="store_true", help="keep yade-batch's HTTP status page (port 9080+)")
    ap.add_argument("--check-only", action="store_true", help="do not run yade-batch; check logs and folders")
    ap.add_argument("--dry-run", action="store_true", help="yade-batch --dry-run (composes the jobs only)")
    args = ap.parse_args(argv)
    table = Path(args.table)
    if not table.is_file():
        print(f"yade_batch_check: error: table {table} not found", file=sys.stderr)
        return 2
    own = {"!OMP_NUM_THREADS", "!THREADS", "!EXEC", "!SCRIPT", "!AFFINITY", "!COUNT"}
    heads = [h for line in table.read_text().splitlines() for h in [line.split("#")[0].split()] if h][0]
    bad = [h for h in heads if h.startswith("!") and h not in own]
    if bad:
        print(f"yade_batch_check: error: table {table}: column(s) {', '.join(bad)}: yade-batch 2023.02a "
              f"crashes on a !NAME column other than its own ({', '.join(sorted(own))})", file=sys.stderr)
        return 2
    logdir = Path(args.logdir) if args.logdir else Path("runs") / "yade-batch" / table.stem
    logdir.mkdir(parents=True, exist_ok=True)
    yd = load_yade_drum()

    batch_code, lines = 0, []
    if not args.check_only:
        batch_code, lines, seconds = run_batch(args, logdir)
        print(f"yade_batch_check: yade-batch exited {batch_code} after {seconds:.0f} s", flush=True)
        if args.dry_run:
            return 0 if batch_code == 0 else 1
    reports = {}
    for line in lines:
        m = REPORT.match(line)
        if m:
            reports[m.group(2)] = {"exit": int(m.group(4)), "log": m.group(6), "status": m.group(3)}

    params = table_lines(str(table))
    failures = 0
    results = []
    for ln in wanted_lines(args.lines, params):
        desc = params[ln]["description"]
        problems = []
        rep = reports.get(desc)
        log = Path(rep["log"]) if rep else logdir / f"{desc}.log"
        if not args.check_only:
            if rep is None:
                problems.append("no report line from yade-batch (job not run?)")
            elif rep["exit"] != 0:
                problems.append(f"exit status {rep['exit']}")
        text = log.read_text(errors="replace") if log.exists() else ""
        if not text:
            problems.append(f"no log {log}")
        if "Traceback (most recent call last)" in text:
            problems.append("traceback in the log")
        done = re.findall(r"^yade_drum: complete (.+)$", text, re.M)
        try:
            folder, chash = expected(str(table), ln, yd)
        except Exception as err:  # noqa: BLE001 - a bad line is a failed job
            folder, chash = None, None
            problems.append(f"table line does not make a run: {err}")
        if folder is not None:
            if not done:
                problems.append("log lacks 'yade_drum: complete'")
            elif Path(done[-1]).resolve() != folder.resolve():
                problems.append(f"log names folder {done[-1]}, expected {folder}")
            rj = folder / "run.json"
            if not rj.exists():
                problems.append(f"no {rj}")
            else:
                rec = json.loads(rj.read_text())
                if rec.get("derived", {}).get("config_hash") != chash:
                    problems.append(f"run.json config hash {rec.get('derived', {}).get('config_hash')} != {chash}")
                if rec.get("engine", {}).get("backend") != "yade":
                    problems.append(f"engine {rec.get('engine', {}).get('backend')!r}, not yade")
                if rec.get("diagnostics", {}).get("outside", 1) != 0:
                    problems.append(f"{rec['diagnostics']['outside']} grains outside the drum")
        ok = not problems
        failures += not ok
        results.append({"line": ln, "description": desc, "ok": ok, "folder": str(folder), "log": str(log),
                        "problems": problems})
        print(f"  line {ln:3d} {desc:24s} {'ok    ' if ok else 'FAILED'} {folder}"
              + ("" if ok else "\n      " + "\n      ".join(problems)), flush=True)
    with open(logdir / "check.json", "w") as fh:
        json.dump({"table": str(table), "batch_exit": batch_code, "jobs": results}, fh, indent=1)
    if failures:
        print(f"yade_batch_check: {failures} of {len(results)} job(s) FAILED "
              f"(yade-batch itself exited {batch_code}); logs in {logdir}", file=sys.stderr)
        return 1
    print(f"yade_batch_check: all {len(results)} job(s) passed; logs in {logdir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
