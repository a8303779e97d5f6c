"""Listening TCP sockets, and which process holds them (for the YADE tests: nothing of
ours may listen). Other jobs on a shared machine open and close ports of their own (a Dask
cluster, say) while a test runs, so a bare before/after comparison of the machine's ports
is not a test of *our* processes: `yade_listeners()` reports only sockets held by a process
whose command line names YADE (the launcher, yade-batch, scripts/yade_*.py) or by this
process and its children."""
import os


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


def yade_listeners():
    """{(port, pid, command line)} of the listening sockets held by YADE processes or by
    this process and its descendants."""
    listening = _listening()
    if not listening:
        return set()
    ours = _children(os.getpid())
    found = set()
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        pid = int(p)
        cmd = _cmdline(pid)
        if pid not in ours and "yade" not in cmd:
            continue
        for inode in listening_inodes_of(pid):
            found.add((listening[inode], pid, cmd[:200]))
    return found
