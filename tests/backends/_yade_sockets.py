"""Listening TCP sockets, and which process holds them (for the YADE tests: nothing of
ours may listen). Other jobs on a shared machine open and close ports of their own (a Dask
cluster, another user's YADE session, say) while a test runs, so neither a bare before/after
comparison of the machine's ports nor "any process whose command line names yade" is a test
of *our* processes: `yade_listeners()` reports only sockets held by processes this test run
started: this process, its descendants, and any process that inherited this run's tag in its
environment (TAG_VAR, set when this module is imported), which also finds a launcher's child
that outlived its parent and was re-parented to init."""
import os
import uuid

TAG_VAR = "DRUMDEM_TEST_RUN"
TAG = os.environ.setdefault(TAG_VAR, f"{os.getpid()}-{uuid.uuid4().hex}")
_TAG_BYTES = f"{TAG_VAR}={TAG}".encode()


def listening_inodes_of(pid="self"):
    """Inodes of the TCP sockets in LISTEN state that process `pid` holds."""
    fds = set()
    try:
        names = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return set()
    for fd in names:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            fds.add(link[8:-1])
    return fds & set(_listening())


def _listening():
    out = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as fh:
                next(fh)
                for line in fh:
                    f = line.split()
                    if f[3] == "0A":
                        out[f[9]] = int(f[1].split(":")[1], 16)
        except FileNotFoundError:
            pass
    return out


def listening_ports():
    """All listening TCP ports on the machine."""
    return set(_listening().values())


def _cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _children(root):
    kids = {root}
    changed = True
    stats = {}
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                with open(f"/proc/{p}/stat") as fh:
                    stats[int(p)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    while changed:
        changed = False
        for p, pp in stats.items():
            if pp in kids and p not in kids:
                kids.add(p)
                changed = True
    return kids


def _tagged(pid):
    """Whether process `pid` was started by this test run (it carries TAG in its environment)."""
    try:
        with open(f"/proc/{pid}/environ", "rb") as fh:
            return _TAG_BYTES in fh.read().split(b"\0")
    except OSError:
        return False


def our_processes():
    """This process, its descendants, and every process carrying this run's tag."""
    ours = _children(os.getpid())
    for p in os.listdir("/proc"):
        if p.isdigit() and int(p) not in ours and _tagged(p):
            ours.add(int(p))
    return ours


def yade_listeners():
    """{(port, pid, command line)} of the listening sockets held by processes this test run
    started (our_processes()); another job's sockets, YADE or not, are not counted."""
    listening = _listening()
    if not listening:
        return set()
    found = set()
    for pid in our_processes():
        for inode in listening_inodes_of(pid):
            found.add((listening[inode], pid, _cmdline(pid)[:200]))
    return found
