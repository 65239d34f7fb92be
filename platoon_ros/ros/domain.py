"""ROS_DOMAIN_ID allocation, so that two runs on one machine never see each other.

A run holds an exclusive ``fcntl.flock`` on ``<lock dir>/<id>.lock`` for its whole
lifetime; the kernel drops the lock when the process dies, however it dies, so a
crashed run never leaks its id. Ids are tried from a random start over ``DOMAIN_IDS``.
Runs under a ROS namespace (``platoon run --namespace NS``) may share a domain they are given:
each holds ``<id>.lock`` shared and ``<id>@NS.lock`` exclusively, so two platoons under
different namespaces run at once, while a run that wants the whole domain is refused.
The lock directory is ``$PLATOON_DOMAIN_LOCK_DIR`` or ``/tmp/platoon_ros-domains``.

Taking a domain nobody holds, and giving back one nobody else holds, both remove the Fast DDS
shared-memory ports of the domain that nobody listens on (``shm_ports``: a port a killed
participant left can crash the next one).
"""

from __future__ import annotations

import fcntl
import os
import random
from pathlib import Path

from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.ros.interface import namespace_of, namespace_problem
from platoon_ros.ros.shm_ports import remove_unheard_ports

# 0..101 are valid for Fast DDS on Linux with the default port mapping (ROS 2 docs);
# the allocator itself picks from 1..101 and leaves 0 (everyone's default) alone.
MIN_DOMAIN_ID, MAX_DOMAIN_ID = 0, 101
DOMAIN_IDS = range(1, MAX_DOMAIN_ID + 1)


class DomainUnavailable(PlatoonError):
    """No domain id could be locked (not bad input: exit 1); ``str(err)`` is one line."""


def lock_dir() -> Path:
    return Path(os.environ.get("PLATOON_DOMAIN_LOCK_DIR", "/tmp/platoon_ros-domains"))


def validate_domain_id(domain_id: int) -> int:
    """The id itself, or :class:`InputError` (a ValueError) with a one-line reason."""
    if (
        isinstance(domain_id, bool)
        or not isinstance(domain_id, int)
        or not (MIN_DOMAIN_ID <= domain_id <= MAX_DOMAIN_ID)
    ):
        raise InputError(f"--domain-id {domain_id!r}: must be an integer in {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID}")
    return domain_id


class DomainLease:
    """A held ROS domain id (exclusively, or shared by namespaced runs); release with ``close()``
    or a ``with`` block."""

    def __init__(self, domain_id: int, fd: int, path: Path, more: tuple[int, ...] = ()):
        self.domain_id = domain_id
        self._fds = [fd, *more]
        self.path = path

    def close(self) -> None:
        # the run's processes are gone: their ports go too, unless another run shares the domain
        # (namespaces: it may be starting a participant right now); a shared lock that becomes
        # exclusive says nobody else holds it
        if self._fds and _flock(self._fds[0], fcntl.LOCK_EX):
            remove_unheard_ports(self.domain_id)
        for fd in self._fds:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
        self._fds = []

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _lock_file(name: str) -> int:
    d = lock_dir()
    d.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(d, 0o1777)  # shared by every user's runs, like /tmp
    except OSError:
        pass
    return os.open(d / name, os.O_RDWR | os.O_CREAT, 0o666)


def _flock(fd: int, how: int) -> bool:
    try:
        fcntl.flock(fd, how | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _try_lock(domain_id: int, namespace: str = "/", fresh: bool = True) -> DomainLease | None:
    """The domain exclusively (``namespace`` "/": a run that owns the whole domain), or shared
    with other namespaced runs plus ``namespace`` exclusively (two platoons in one domain, each
    under its own namespace). ``fresh``: only a domain nobody holds (the allocator's pick)."""
    path = lock_dir() / f"{domain_id}.lock"
    fd = _lock_file(path.name)
    shared = namespace != "/"
    if shared and not fresh and _flock(fd, fcntl.LOCK_EX):  # nobody holds it yet: leftovers only
        remove_unheard_ports(domain_id)
        if not _flock(fd, fcntl.LOCK_SH):  # a whole-domain run took it in between
            os.close(fd)
            return None
    elif not _flock(fd, fcntl.LOCK_EX if fresh or not shared else fcntl.LOCK_SH):
        os.close(fd)
        return None
    if not shared:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        remove_unheard_ports(domain_id)
        return DomainLease(domain_id, fd, path)
    if fresh:
        remove_unheard_ports(domain_id)  # while nobody else holds it: a namespaced run joining later keeps its ports
        fcntl.flock(fd, fcntl.LOCK_SH)  # taken while free; now others' namespaces may join
    ns_fd = _lock_file(f"{domain_id}{namespace.replace('/', '@')}.lock")
    if not _flock(ns_fd, fcntl.LOCK_EX):
        os.close(ns_fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
        return None
    return DomainLease(domain_id, fd, path, (ns_fd,))


def requested(domain_id: int | None = None, environ: dict[str, str] | None = None) -> tuple[int | None, str]:
    """(the domain a run asks for, how it was asked): ``--domain-id`` wins, else an exported
    ``ROS_DOMAIN_ID``, else (None, ""): a free one. A bad exported value is an InputError."""
    if domain_id is not None:
        return validate_domain_id(domain_id), f"--domain-id {domain_id}"
    text = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return None, ""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not MIN_DOMAIN_ID <= value <= MAX_DOMAIN_ID:
        raise InputError(
            f"ROS_DOMAIN_ID={text[:20]!r} (exported): must be an integer in {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID} "
            f"(unset it, or give --domain-id)"
        )
    return value, f"ROS_DOMAIN_ID={value} (exported; --domain-id chooses another)"


def acquire(
    domain_id: int | None = None, ids: range = DOMAIN_IDS, asked: str = "", namespace: str | None = None
) -> DomainLease:
    """Lock ``domain_id`` (forced; ``asked`` says how, for the message), or the first free id
    from a random start in ``ids``. With a ``namespace`` other than "/", a forced domain is
    shared with runs under other namespaces (each namespace held by one run at a time)."""
    if problem := namespace_problem(namespace or ""):
        raise InputError(problem)
    ns = namespace_of(namespace or "")
    if domain_id is not None:
        validate_domain_id(domain_id)
        lease = _try_lock(domain_id, ns, fresh=False)
        if lease is None:
            who = "another platoon run on this machine holds it"
            if ns != "/":
                who += f" (whole, or under namespace {ns})"
            raise DomainUnavailable(f"{asked or f'--domain-id {domain_id}'}: {who}")
        return lease
    ordered = list(ids)
    start = random.randrange(len(ordered))
    for domain in ordered[start:] + ordered[:start]:
        lease = _try_lock(domain, ns)
        if lease is not None:
            return lease
    raise DomainUnavailable(
        f"no free ROS domain id in {ids.start}..{ids.stop - 1}: every one is held by a run on this machine"
    )


def ros_environment(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a run's processes: its domain, discovery on loopback by default.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` and ``ROS_STATIC_PEERS`` pass through when the user
    set them (a multi-host run in network namespaces sets ``SUBNET`` and its peers);
    otherwise discovery is ``LOCALHOST``. On loopback, Fast DDS is told to use only its
    shared-memory transport (``FASTDDS_BUILTIN_TRANSPORTS=SHM``, unless set): about 15 %
    faster per step here and quicker to discover. Other processes with the default
    transports (UDP + SHM) on the same machine still see the run.
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and not env.get("ROS_STATIC_PEERS"):
        env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    return env
