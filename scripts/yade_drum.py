#!/usr/bin/python3.11
"""One drumdem run on the stock-YADE backend, for YADE users (README, the stock-YADE backend).

The drum is built by drumdem's config in stock YADE (``drumdem.backends.yade.YadeEngine``)
and driven by drumdem's protocol and measurements, so the run folder is the one drumdem
writes (run.json, profile.csv, flow.csv, snapshots, pictures). Run it from the repository
root, in any of these ways:

    /usr/bin/python3.11 scripts/yade_drum.py CONFIG.toml [OUTDIR] [key=value ...]   (headless: no port)
    yade -n -x scripts/yade_drum.py CONFIG.toml [OUTDIR] [key=value ...]   (the stock launcher: it
        listens on 0.0.0.0:9000 and 0.0.0.0:21000, XML-RPC without authentication; README)
    yade-batch -j 2 studies/yade/fig2.table scripts/yade_drum.py
    scripts/yade_batch_check.py studies/yade/fig2.table        (yade-batch, then checks)

CONFIG.toml is a run config (as ``./drumdem run`` takes) or a study file (as ``./drumdem
study`` takes). ``key=value`` overrides a config key (value read as TOML, e.g.
``walls.plates.mu=0``); ``run.backend`` is always ``yade``.

- A run config: the folder is OUTDIR, else ``runs/<run.name>-<config hash>``: the folder of
  ``./drumdem run CONFIG.toml --backend yade --set key=value ...``.
- A study file: the ``key=value`` of the study's swept keys pick the point (``point=K``
  picks it by index), the others override every point; the folder is the point's
  ``<slug>-<hash>`` under OUTDIR, else under ``results/<study name>``: the folder of
  ``./drumdem study STUDY.toml --set run.backend=yade [--set key=value ...]``, so that
  command's ``--only-summary`` summarises the runs the batch made.
- Under ``yade-batch`` (``YADE_BATCH`` set), the parameters come from the table line through
  ``yade.utils.readParamsFromTable``: a ``study`` or ``config`` column (a quoted path), an
  optional ``out`` column, and config keys as columns (values are Python literals: 0.3,
  True, 'text'). No ``!NAME`` column other than yade-batch's own (``!THREADS``, ...): any
  other crashes yade-batch 2023.02a.

Threads: ``yade -j N`` / ``OMP_NUM_THREADS`` (default 1; README, the stock-YADE backend: two threads are no faster,
run separate jobs instead). A finished folder of the same config is left as it is; one of
another config (run.json's ``derived.config_hash``, as ``./drumdem run`` checks) is refused,
exit 2; an interrupted one resumes. The config must set ``contact.tangential =
"spring_slider"`` (stock YADE has no other law; else exit 2). Where stderr is not a terminal
(yade-batch logs), progress comes as status lines (drumdem.status) every 30 s.
The last line on success is ``yade_drum: complete <folder>``; on failure the exit status is 1.
"""
import os
import sys

# under `yade -x` the script is exec'd with the launcher's globals, where __file__ is the
# launcher's own path; sys.argv[0] is the script there (and everywhere else)
_ME = sys.argv[0] if os.path.basename(sys.argv[0]) == "yade_drum.py" else __file__
HERE = os.path.dirname(os.path.realpath(_ME))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "python"))


def _threads():
    yade = sys.modules.get("yade")
    if yade is not None and hasattr(yade, "Omega"):   # under `yade -x`: its -j
        return int(yade.Omega().numThreads)
    return int(os.environ.get("OMP_NUM_THREADS") or 1)


def _table_params():
    """The yade-batch table line's parameters (``readParamsFromTable``), or None."""
    if not os.environ.get("YADE_BATCH"):
        return None
    from drumdem.backends.yade import import_yade

    yade = import_yade(_threads())
    from yade import utils

    utils.readParamsFromTable(noTableOk=False, unknownOk=True)
    import yade.params.table as table

    params = {k: v for k, v in vars(table).items() if not k.startswith("__")}
    params["description"] = yade.Omega().tags["description"]
    return params


def _resolve(path):
    """A path as given, else relative to the repository root."""
    if os.path.isabs(path) or os.path.exists(path):
        return path
    alt = os.path.join(ROOT, path)
    return alt if os.path.exists(alt) else path


def _parse_cli(argv):
    from drumdem.config import parse_override

    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        raise SystemExit(0 if argv else 2)
    source, out, params = argv[0], None, {}
    for a in argv[1:]:
        if "=" in a:
            k, v = parse_override(a)
            params[k] = v
        elif out is None:
            out = a
        else:
            raise SystemExit(f"yade_drum: unexpected argument {a!r} (OUTDIR given twice?)")
    return source, out, params


def plan(source, out, params):
    """(kind, RunConfig, folder) of the run that `source` + `params` describe."""
    from pathlib import Path

    from drumdem.config import RunConfig, load_toml
    from drumdem.errors import InputError

    params = dict(params)
    params.pop("description", None)
    point_index = params.pop("point", None)
    source = _resolve(source)
    raw = load_toml(source)
    if "study" not in raw:
        overrides = list(params.items()) + [("run.backend", "yade")]
        cfg = RunConfig(raw, overrides)
        folder = Path(out) if out else Path("runs") / f"{cfg['run']['name']}-{cfg.hash()}"
        return "run", cfg, folder
    from drumdem.study import Study

    probe = Study(raw, source, [("run.backend", "yade")])
    swept = {k: v for k, v in params.items() if k in probe.swept}
    fixed = [(k, v) for k, v in params.items() if k not in probe.swept]
    study = Study(raw, source, fixed + [("run.backend", "yade")])

    def same(a, b):
        if isinstance(a, bool) or isinstance(b, bool):
            return a is b
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            return float(a) == float(b)
        return a == b

    if point_index is not None:
        points = [p for p in study.points if p.index == int(point_index)]
    else:
        points = [p for p in study.points if all(same(dict(p.values)[k], v) for k, v in swept.items())]
    if len(points) != 1:
        raise InputError("study point", {**swept, **({"point": point_index} if point_index is not None else {})},
                         f"must pick exactly one of the {len(study.points)} points of {source} "
                         f"(swept: {', '.join(study.swept)}; {len(points)} matched)")
    point = points[0]
    root = Path(out) if out else study.default_root()
    return "study", point.config, study.folder(point, root)


def check_finished(folder, cfg):
    """Refuse (InputError) a folder holding a finished run of another config: the check of
    ``./drumdem run`` (run.json's ``derived.config_hash`` against ``RunConfig.hash()``)."""
    import json
    from pathlib import Path

    from drumdem.errors import InputError

    done = Path(folder) / "run.json"
    if not done.exists():
        return
    try:
        with open(done, encoding="utf-8") as fh:
            old = json.load(fh).get("derived", {}).get("config_hash")
    except (OSError, ValueError, AttributeError) as err:
        raise InputError("OUTDIR", str(folder), f"holds a run.json that cannot be read ({err}): choose "
                         "another folder") from None
    if old != cfg.hash():
        raise InputError("OUTDIR", str(folder), f"holds a finished run of another config (hash {old} vs "
                         f"{cfg.hash()}): choose another folder")


def main(argv):
    from drumdem.backends.yade import require_spring_slider
    from drumdem.errors import InputError

    params = _table_params()
    try:
        if params is not None:
            source = params.pop("study", None) or params.pop("config", None) or os.environ.get("DRUMDEM_CONFIG")
            if not source:
                raise InputError("table", os.environ["YADE_BATCH"], "needs a 'study' or 'config' column "
                                 "(a quoted path, e.g. 'studies/fig2.toml')")
            out = params.pop("out", None)
            params.pop("config", None)
            params.pop("study", None)
        else:
            source, out, params = _parse_cli(argv)
        kind, cfg, folder = plan(source, out, params)
        require_spring_slider(cfg)
        check_finished(folder, cfg)
    except InputError as err:
        print(f"yade_drum: error: {err}", file=sys.stderr)
        return 2
    threads = _threads()
    d = cfg.derived()
    print(f"yade_drum: {kind} -> {folder}  N={d['N']}  Λ={d['Lambda']:.3f}  dt={d['dt']:.3g} s  "
          f"threads={threads}", flush=True)
    if kind == "study":
        from drumdem.study import run_point

        res = run_point(cfg.to_dict(), str(folder), threads)
        if res["status"] != "done":
            print(res.get("traceback", ""), file=sys.stderr)
            print(f"yade_drum: failed: {res.get('error')}", file=sys.stderr)
            return 1
    else:
        from drumdem.protocol import run
        from drumdem.status import DEFAULT_EVERY

        if (folder / "run.json").exists():
            print(f"yade_drum: {folder} is complete already")
        else:
            tty = not os.environ.get("YADE_BATCH") and sys.stderr.isatty()
            try:
                run(cfg, folder, threads=threads, resume=(folder / "checkpoint.npz").exists(),
                    progress=tty, status_every=None if tty else DEFAULT_EVERY)
            except InputError as err:
                print(f"yade_drum: error: {err}", file=sys.stderr)
                return 2
    print(f"yade_drum: complete {folder}", flush=True)
    return 0


if __name__ == "__main__":
    code = main(sys.argv[1:])
    if code:
        sys.exit(code)
