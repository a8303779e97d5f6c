#!/usr/bin/python3.11
"""A stand-in for the ``yade`` launcher in ``yade-batch`` jobs that opens no port.

``yade-batch`` starts every job as ``EXECUTABLE --threads=N --nice=K -x SCRIPT`` (or
``--cores=a,b`` with affinity), and the real ``yade`` launcher then starts its telnet and
XML-RPC servers (``yade.remote.runServers``: ports 9000+ and 21000+) for the job's
lifetime. Given as ``yade-batch --executable scripts/yade_headless.py``, this runs SCRIPT in
Debian's ``/usr/bin/python3.11`` instead, with ``OMP_NUM_THREADS`` set from the thread
options before anything imports YADE (drumdem imports it headless: nothing listens), at the
requested nice level, with ``sys.argv = [SCRIPT, args...]`` as ``yade -x`` sets it. Its exit
status is the script's (1 on an uncaught exception), and a clean end prints
``Yade: normal exit.`` as the real launcher does (yade-batch looks for that line).

    scripts/yade_headless.py [-j N | --threads=N | --cores=a,b] [--nice=K] [-x] [-n] SCRIPT [args...]
"""
import os
import sys
import traceback


def main(argv):
    threads, nice, cores = 1, None, None
    rest = list(argv)
    while rest and rest[0].startswith("-"):
        a = rest.pop(0)
        if a in ("-x", "-n"):
            continue
        if a in ("-j", "--threads") and rest:
            threads = int(rest.pop(0))
        elif a.startswith("--threads="):
            threads = int(a.split("=", 1)[1])
        elif a.startswith("--cores="):
            cores = [int(c) for c in a.split("=", 1)[1].split(",") if c]
            threads = len(cores)
        elif a == "--nice" and rest:
            nice = int(rest.pop(0))
        elif a.startswith("--nice="):
            nice = int(a.split("=", 1)[1])
        else:
            print(f"yade_headless: unknown option {a}", file=sys.stderr)
            return 2
    if not rest:
        print(__doc__, file=sys.stderr)
        return 2
    os.environ["OMP_NUM_THREADS"] = str(threads)
    if cores:
        os.environ["GOMP_CPU_AFFINITY"] = " ".join(str(c) for c in cores)
    if nice:
        os.nice(nice)
    script = rest[0]
    sys.argv = rest
    print(f"yade_headless: running {script} in {sys.executable} with OMP_NUM_THREADS={threads} "
          "(no YADE servers)", file=sys.stderr, flush=True)
    try:
        # in the real __main__ (as `yade -x` and `python3 script.py` do): YADE's import runs
        # PyRunner commands there that need __builtins__ to be the module, which
        # runpy.run_path's fresh namespace does not give
        import __main__

        __main__.__file__ = script
        with open(script) as fh:
            code = compile(fh.read(), script, "exec")
        exec(code, __main__.__dict__)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        if code == 0:
            print("Yade: normal exit.", flush=True)
        return code
    except BaseException:  # noqa: BLE001 - as `yade -x`: print, exit 1
        traceback.print_exc()
        return 1
    print("Yade: normal exit.", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
