"""Transparent huge pages for the engine's arrays (README, Performance).

The pair pass reads each grain's partners and its incoming pair results at scattered places
in a ~40 MB state (a 38 000-grain drum): with 4 KiB pages nearly every such read also walks
the page table (in a virtual machine, the host's too). Where the kernel offers huge pages on
request (`/sys/kernel/mm/transparent_hugepage/enabled` = madvise, Debian's default), glibc
(≥ 2.35) asks for them for every malloc'd block when the process starts with
GLIBC_TUNABLES=glibc.malloc.hugetlb=1. Only the mapping changes, never a value: results are
bit-identical with or without. The `./drumdem` launcher starts itself again with the tunable
set (hugepage_env); DRUMDEM_HUGEPAGES=0 turns that off. Standard library only: the launcher
reads this before anything heavy is imported."""
from __future__ import annotations

import os

__all__ = ["TUNABLE", "thp_mode", "malloc_hugepages", "hugepage_env", "describe"]

TUNABLE = "glibc.malloc.hugetlb=1"
_THP = "/sys/kernel/mm/transparent_hugepage/enabled"


def thp_mode() -> str:
    """The kernel's transparent-huge-page mode ('always', 'madvise', 'never'), or
    'unavailable' where the kernel has none."""
    try:
        with open(_THP) as fh:
            text = fh.read()
    except OSError:
        return "unavailable"
    start, end = text.find("["), text.find("]")
    return text[start + 1:end] if 0 <= start < end else "unavailable"


def _glibc_at_least(major: int, minor: int) -> bool:
    try:
        name, version = os.confstr("CS_GNU_LIBC_VERSION").split()
        have = tuple(int(x) for x in version.split(".")[:2])
    except (ValueError, OSError, AttributeError):
        return False
    return name == "glibc" and have >= (major, minor)


def malloc_hugepages(env=None) -> bool:
    """Whether this process's malloc asks for huge pages (the tunable set at its start)."""
    env = os.environ if env is None else env
    return TUNABLE in env.get("GLIBC_TUNABLES", "").split(":")


def hugepage_env(env=None) -> dict | None:
    """The environment to start this program again with, so malloc asks for huge pages; None
    when that would change nothing (already set, the kernel gives them to everyone or to
    no one, glibc too old to read the tunable) or DRUMDEM_HUGEPAGES=0 says not to."""
    env = dict(os.environ if env is None else env)
    if env.get("DRUMDEM_HUGEPAGES", "1") == "0" or malloc_hugepages(env):
        return None
    if thp_mode() != "madvise" or not _glibc_at_least(2, 35):
        return None
    env["GLIBC_TUNABLES"] = ":".join(t for t in (env.get("GLIBC_TUNABLES"), TUNABLE) if t)
    return env


def describe() -> dict:
    """What run.json and the bench record: the kernel's mode and whether malloc asks."""
    mode = thp_mode()
    return {"transparent_hugepages": mode,
            "engine_on_hugepages": mode == "always" or (mode == "madvise" and malloc_hugepages())}
