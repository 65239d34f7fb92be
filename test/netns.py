"""A private test network of Linux network namespaces: hosts on one bridge, nothing else.

:class:`Lab` creates a bridge namespace and one namespace per host, each host with a veth
(``eth0``, 10.200.<net>.<i>/24) whose peer is enslaved to the bridge. Every link is created
directly inside the namespaces (``ip -n NS link add ... peer ... netns BR``), so nothing is
ever added to, or routed through, the machine's own interfaces. :meth:`Lab.close` deletes
the namespaces, which deletes their veths; it is idempotent and runs on any failure.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess


class Unavailable(Exception):
    """The machine does not allow network namespaces here; ``str(err)`` says why."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def probe() -> None:
    """Raise :class:`Unavailable` unless namespaces, veths and bridges can be made here."""
    if shutil.which("ip") is None:
        raise Unavailable("no 'ip' command (iproute2)")
    if os.geteuid() != 0:
        raise Unavailable("network namespaces need root (CAP_NET_ADMIN, CAP_SYS_ADMIN)")
    with Lab(hosts=1) as lab:
        proc = subprocess.run([*lab.prefix(lab.hosts[0]), "true"], capture_output=True, text=True, timeout=30)
        if proc.returncode != 0:  # e.g. no CAP_SYS_ADMIN for the mount namespace 'ip netns exec' makes
            raise Unavailable(f"'ip netns exec' fails: {proc.stderr.strip() or proc.returncode}")


class Lab:
    """``hosts`` namespaces on a private bridge. Use as a context manager."""

    def __init__(self, hosts: int, isolated: int = 0):
        self.tag = f"pt{os.getpid() % 100000}x{random.randrange(1 << 20):05x}"
        self.net = random.randrange(1, 250)
        self.bridge = f"{self.tag}br"
        self.hosts: list[str] = []
        self.isolated: list[str] = []  # namespaces with only loopback: a control that must hear nothing
        self._created: list[str] = []
        try:
            self._create(hosts, isolated)
        except subprocess.CalledProcessError as err:
            self.close()
            raise Unavailable(f"'{' '.join(err.cmd)}' failed: {err.stderr.strip()}") from None

    def _add(self, name: str) -> None:
        _ip("netns", "add", name)
        self._created.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _create(self, hosts: int, isolated: int) -> None:
        self._add(self.bridge)
        _ip("-n", self.bridge, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.bridge, "link", "set", "br0", "up")
        for i in range(1, hosts + 1):
            ns = f"{self.tag}h{i}"
            self._add(ns)
            peer = f"v{i}"
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", peer, "netns", self.bridge)
            _ip("-n", ns, "addr", "add", f"{self.address(i)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            # multicast (DDS discovery) leaves through eth0: the namespace has no other route
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
            _ip("-n", self.bridge, "link", "set", peer, "master", "br0")
            _ip("-n", self.bridge, "link", "set", peer, "up")
            self.hosts.append(ns)
        for i in range(1, isolated + 1):
            ns = f"{self.tag}i{i}"
            self._add(ns)
            self.isolated.append(ns)

    def address(self, i: int) -> str:
        """The IPv4 address of host i (1-based)."""
        return f"10.200.{self.net}.{i}"

    @property
    def subnet(self) -> str:
        return f"10.200.{self.net}.0/24"

    def prefix(self, ns: str) -> list[str]:
        """The command prefix that runs a program inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns]

    def tx_bytes(self, ns: str) -> int:
        """Bytes sent on host ``ns``'s eth0 so far."""
        out = subprocess.run(
            ["ip", "netns", "exec", ns, "cat", "/sys/class/net/eth0/statistics/tx_bytes"],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        ).stdout
        return int(out.strip())

    def netem(self, ns: str, delay_ms: float, loss_percent: float = 0.0) -> str | None:
        """Put a netem delay (and loss) on host ``ns``'s eth0; the kernel's refusal as text, or None."""
        args = ["tc", "-n", ns, "qdisc", "add", "dev", "eth0", "root", "netem", "delay", f"{delay_ms}ms"]
        if loss_percent:
            args += ["loss", f"{loss_percent}%"]
        proc = subprocess.run(args, capture_output=True, text=True, timeout=30)
        return None if proc.returncode == 0 else (proc.stderr.strip() or f"tc exit status {proc.returncode}")

    def close(self) -> None:
        for ns in reversed(self._created):
            _ip("netns", "del", ns, check=False)
        self._created.clear()

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def namespaces() -> set[str]:
    """The names of every network namespace on the machine (to check that a test left none)."""
    out = _ip("netns", "list", check=False).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}
