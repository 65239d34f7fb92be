"""Fast DDS shared-memory ports of a domain that nobody listens on, removed when a run takes the domain.

Why: the Fast DDS of the Kilted wheels (3.2.3) reopens a port file it finds in ``/dev/shm`` when
no listener holds its lock, and walks the allocator inside it (``check_sanity``) before trusting it.
A port left inconsistent by a participant that was killed makes that walk read unmapped memory:
the next participant of the domain dies with SIGSEGV while it starts (eProsima/Fast-DDS#6501,
fixed upstream in August 2026, after every release the wheels carry). Runs kill processes on
purpose (a fault plan's ``kill``, supervision, a bounded teardown), so a domain's next run would
inherit the ports they leave. ``test/test_shm_ports.py`` shows a bare participant crash on such a port.

What is removed: for a port id of the domain's block (``7400 + 250 * domain`` and the next 249,
Fast DDS's default port mapping), the port file ``fastdds_port<id>``, its named mutex and its
listener lock files, when no process holds a listener lock (``_el`` exclusive, ``_sl`` shared,
both ``flock``), which is the state in which Fast DDS itself reopens the file. A port some process
listens on is never touched, so runs sharing a domain under namespaces, or another ROS program
on the domain, keep theirs. The participants' own segments (``fastdds_<hex>``) are not ports and
are left alone.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PORT_BASE, DOMAIN_GAIN = 7400, 250  # Fast DDS's default port mapping (the RTPS well-known ports)
PREFIX = "fastdds_port"


def domain_ports(domain_id: int) -> range:
    """The port ids Fast DDS gives the participants of ``domain_id``."""
    first = PORT_BASE + DOMAIN_GAIN * domain_id
    return range(first, first + DOMAIN_GAIN)


def _held(lock: Path) -> bool:
    """Whether a process holds ``lock`` (Fast DDS's listener lock, taken with flock)."""
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False  # no lock file: no listener
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def unheard_ports(domain_id: int, shm_dir: Path = SHM_DIR) -> list[int]:
    """Port ids of the domain with a port file and no listener, ascending."""
    ids = domain_ports(domain_id)
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return []
    found = sorted(int(n[len(PREFIX) :]) for n in names if n.startswith(PREFIX) and n[len(PREFIX) :].isdigit())
    out = []
    for port in found:
        if port in ids:
            base = shm_dir / f"{PREFIX}{port}"
            if not _held(base.with_name(base.name + "_el")) and not _held(base.with_name(base.name + "_sl")):
                out.append(port)
    return out


def remove_unheard_ports(domain_id: int, shm_dir: Path = SHM_DIR) -> list[int]:
    """Remove the files of every port of the domain that nobody listens on; the port ids removed.
    Files that vanish meanwhile, or that cannot be removed, are skipped (a run still starts)."""
    removed = []
    for port in unheard_ports(domain_id, shm_dir):
        name = f"{PREFIX}{port}"
        for f in (name, f"{name}_el", f"{name}_sl", f"sem.{name}_mutex"):
            try:
                (shm_dir / f).unlink()
            except OSError:
                pass
        removed.append(port)
    return removed
