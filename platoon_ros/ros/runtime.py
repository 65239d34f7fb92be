"""What every runtime process shares: rclpy start-up, stop signals, and a lean wait loop.

The hot path avoids rclpy's executors (about 300 us per ``spin_once`` here): each
process waits on one ``WaitSet`` over all its subscriptions and takes raw CDR bytes
itself. Signals only set a flag (rclpy's own handlers are off), which the loops check
between waits, so a process always gets to its shutdown path (a bag is finalized).
"""

from __future__ import annotations

import ctypes
import os
import signal
from collections.abc import Iterable

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

# Longest single wait, so that stop flags and a dead parent are noticed promptly.
POLL_NS = 200_000_000
PARENT_ENV = "PLATOON_PARENT_PID"
_PR_SET_PDEATHSIG = 1


class StopFlag:
    """Set by SIGINT/SIGTERM (and by the death of the launcher that started us)."""

    def __init__(self):
        self.signal: int | None = None
        self._parent = int(os.environ.get(PARENT_ENV, "0") or 0)

    def install(self) -> "StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, _frame) -> None:
        self.signal = signum

    @property
    def stopped(self) -> bool:
        if self.signal is not None:
            return True
        if self._parent and os.getppid() != self._parent:  # the launcher died: we were re-parented
            self.signal = signal.SIGTERM
            return True
        return False


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """For ``preexec_fn``: the kernel sends ``sig`` to this process when its parent dies."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0)


class Waiter:
    """Wait on a fixed set of subscriptions (and services, which it answers itself).

    ``wait`` returns the subscriptions that have data; take it with :func:`take_all`.
    Services are the nodes' parameter services, answered inline so that parameters can
    be inspected on a live run.
    """

    def __init__(self, context, subscriptions: Iterable, services: Iterable = ()):
        self._context = context
        self._subs = list(subscriptions)
        self._srvs = list(services)
        self._sub_by_ptr = {s.handle.pointer: s for s in self._subs}
        self._srv_by_ptr = {s.handle.pointer: s for s in self._srvs}
        self._sub_handles = [s.handle for s in self._subs]
        self._srv_handles = [s.handle for s in self._srvs]
        self._ws = _rclpy.WaitSet(len(self._subs), 0, 0, 0, len(self._srvs), 0, context.handle)

    def wait(self, timeout_ns: int = POLL_NS) -> list:
        ws = self._ws
        ws.clear_entities()
        for h in self._sub_handles:
            ws.add_subscription(h)
        for h in self._srv_handles:
            ws.add_service(h)
        ws.wait(timeout_ns)
        if self._srvs:
            for ptr in ws.get_ready_entities("service"):
                _serve(self._srv_by_ptr[ptr])
        return [self._sub_by_ptr[ptr] for ptr in ws.get_ready_entities("subscription")]


def take_all(sub) -> list:
    """Every message waiting on a subscription: raw bytes (``raw=True``) or messages."""
    out = []
    handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
    while True:
        got = handle.take_message(msg_type, raw)
        if got is None:
            return out
        out.append(got[0])


def _serve(srv) -> None:
    got = srv.handle.service_take_request(srv.srv_type.Request)
    if got is None:
        return
    request, header = got
    if header is None:
        return
    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)


def node_services(node) -> list:
    return list(node.services)
