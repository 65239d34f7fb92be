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
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

# Longest single wait, so that stop flags and a dead parent are noticed promptly.
POLL_NS = 200_000_000
PARENT_ENV = "PLATOON_PARENT_PID"
SCHED_ENV = "PLATOON_SCHED"
SCHED_POLICIES = ("batch", "normal", "fifo")
# SCHED_FIFO priorities (1..99): the world above its vehicles, so that a step's publications go out
# before the readers they wake run; low, so that the kernel's own real-time threads stay above both
FIFO_PRIORITY = {"world_node": 2, "vehicle_node": 1}
_PR_SET_PDEATHSIG = 1
# consume an iterator in C (runs map() without a Python loop)
_drain: Callable[[Iterable[Any]], None] = deque(maxlen=0).extend


class StopFlag:
    """Set by SIGINT/SIGTERM (and by the death of the launcher that started us)."""

    def __init__(self):
        self.signal: int | None = None
        self._parent = int(os.environ.get(PARENT_ENV, "0") or 0)

    def install(self) -> StopFlag:
        from platoon_ros.ros.entry import EARLY

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        if EARLY:  # a stop request that came while the process was still importing
            self.signal = EARLY[0]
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


def init_rclpy(argv: list[str], prog: str) -> bool:
    """rclpy.init without its signal handlers; bad ROS arguments print one line and give False."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as err:  # rclpy raises its RCLError for unparsable --ros-args
        reason = str(err).split(", at ")[0].replace("failed to initialize rcl: ", "")
        print(f"{prog}: error: bad ROS arguments: {reason}", file=sys.stderr)
        return False
    return True


def sim_time(node, time_mode: str) -> str | None:
    """Sim time for the node: ``use_sim_time`` true unless the user gave it. A lockstep run has
    no wall-clock time to follow: a ``use_sim_time`` other than true is refused (the reason)."""
    from rclpy.parameter import Parameter

    given = getattr(node, "_parameter_overrides", {}).get("use_sim_time")  # what -p/--params-file said
    if given is None:
        node.set_parameters([Parameter("use_sim_time", value=True)])
        return None
    if given.value is not True and time_mode == "lockstep":
        return (
            f"parameter use_sim_time = {given.value!r}: a lockstep run is in sim time only (give true or leave it out)"
        )
    return None


def set_scheduling(prog: str) -> bool:
    """Put this process under ``$PLATOON_SCHED``: ``batch`` (the default), ``normal`` or ``fifo``;
    False, after one line on stderr, for any other value.

    It covers the threads there are and, called before rclpy creates a node, the DDS threads
    created later, which inherit it.
    Why ``batch`` for lockstep: a step is a burst of many small deliveries between 13 processes on
    2 cores. Under the default policy every delivery wakes its reader, which preempts the sender
    mid-burst (the world's publish loop, a vehicle's command); ``SCHED_BATCH`` lets a woken
    thread wait for the running one to block, so a burst is sent, then read (bench/RESULTS.md:
    up to 1.6x fewer milliseconds per step). It needs no privileges and changes no result.
    Why ``fifo`` for realtime (the launcher's choice for a realtime run unless the variable is set):
    a deadline is missed when a vehicle waits behind other work on the machine; ``SCHED_FIFO``
    (priority ``FIFO_PRIORITY``) runs it as soon as its input arrives. It needs CAP_SYS_NICE or an
    rtprio limit; without them the process stays under the default policy, and the world says so
    in one line (the vehicles silently). The kernel's real-time throttling (95 % of each second by
    default) keeps the machine responsive if a process spins.
    """
    policy = os.environ.get(SCHED_ENV, "batch")
    if policy not in SCHED_POLICIES:
        print(f"{prog}: error: {SCHED_ENV} = {policy!r}: must be one of {', '.join(SCHED_POLICIES)}", file=sys.stderr)
        return False
    if policy == "normal" or not hasattr(os, "SCHED_BATCH"):
        return True
    try:  # every thread there is (numpy's start at import), and so every later one
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    kind, param = os.SCHED_BATCH, os.sched_param(0)
    if policy == "fifo":
        kind, param = os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY.get(prog, 1))
        try:
            os.sched_setscheduler(0, kind, param)  # this thread first: is it permitted?
        except OSError as err:
            if prog == "world_node":
                print(f"{prog}: SCHED_FIFO not permitted ({err.strerror}): the default policy", file=sys.stderr)
            return True
    for tid in tids:
        try:
            os.sched_setscheduler(tid, kind, param)
        except OSError:  # a thread that just ended, or a sandbox that forbids batch: only slower
            pass
    return True


@contextmanager
def tool_node(name: str, domain_id: int | None, namespace: str | None = None) -> Iterator[tuple]:
    """For the tools (record, replay, live analysis): an rclpy context of their own, a node
    named ``name`` and a single-threaded executor, as ``(node, executor)``; the context is
    shut down on the way out, whatever happened."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    # args=[]: the tool's own flags (replay's OLD:=NEW) are not rcl remap rules
    rclpy.init(args=[], context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(name, context=context, namespace=namespace or "/")
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        yield node, executor
    finally:
        context.try_shutdown()


def stop_on_signals(target) -> None:
    """SIGINT and SIGTERM set ``target.stopping``: the tool's loop ends and it finalizes."""

    def stop(_signum, _frame):
        target.stopping = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)


TEARDOWN_S = 10.0  # how long a process's DDS teardown may take once its work is written


@contextmanager
def bounded_teardown(program: str, code: Callable[[], int], seconds: float = TEARDOWN_S) -> Iterator[None]:
    """Around a process's DDS teardown (``destroy_node``, shutdown), once its bag, summary or last
    command is out: seen under load, Fast DDS can block there for ever on an interprocess mutex
    (``rcl_service_fini`` -> its shared-memory port), and a world whose launcher had died stayed
    behind as an orphan. Past ``seconds`` the process says so in one line and exits with ``code()``."""
    done = threading.Event()

    def watch() -> None:
        if not done.wait(seconds):
            sys.stderr.write(f"{program}: the DDS teardown did not end within {seconds:g} s: exiting without it\n")
            sys.stderr.flush()
            os._exit(code())

    threading.Thread(target=watch, name="teardown-watch", daemon=True).start()
    try:
        yield
    finally:
        done.set()


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """For ``preexec_fn``: the kernel sends ``sig`` to this process when its parent dies."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0)


class Waiter:
    """Wait on a fixed set of subscriptions; ``wait`` returns those that have data.

    Take the data with :func:`take_all`.

    The wait set cannot stay populated between waits: ``rcl_wait`` sets every entry that was
    not ready to NULL, and rclpy offers no way to restore them, so each wait clears it and adds
    every subscription again (measured here: about 1 us per subscription, 100 us a wake-up at
    100 subscriptions; ``rcl_wait`` itself costs more). The refill runs as ``map`` over the
    bound ``add_subscription`` methods, drained in C, with no Python loop and no attribute
    look-ups per wake-up.
    """

    def __init__(self, context, subscriptions: Iterable):
        self._subs = list(subscriptions)
        self._sub_by_ptr = {s.handle.pointer: s for s in self._subs}
        self._sub_handles = [s.handle for s in self._subs]
        self._ws = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0, context.handle)
        ws = self._ws
        self._clear, self._add, self._wait = ws.clear_entities, ws.add_subscription, ws.wait
        self._ready = ws.get_ready_entities

    def wait(self, timeout_ns: int = POLL_NS) -> list:
        self._clear()
        _drain(map(self._add, self._sub_handles))
        self._wait(timeout_ns)
        by_ptr = self._sub_by_ptr
        return [by_ptr[ptr] for ptr in self._ready("subscription")]


class ServiceThread:
    """Answers the nodes' parameter services on a thread of its own, off the hot path.

    It spends its life blocked in ``wait`` (which releases the GIL), so it costs the step
    loop nothing; ``ros2 param get``-style clients can inspect a live run.
    """

    def __init__(self, context, nodes: Iterable):
        self._srvs = [srv for node in nodes for srv in node.services]
        self._by_ptr = {s.handle.pointer: s for s in self._srvs}
        self._wake = _rclpy.GuardCondition(context.handle)  # stop() ends the wait at once
        self._ws = _rclpy.WaitSet(0, 1, 0, 0, len(self._srvs), 0, context.handle)
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="parameter-services", daemon=True)

    def start(self) -> ServiceThread:
        if self._srvs:
            self._thread.start()
        return self

    def _loop(self) -> None:
        while self._running:
            ws = self._ws
            ws.clear_entities()
            ws.add_guard_condition(self._wake)
            for s in self._srvs:
                ws.add_service(s.handle)
            ws.wait(POLL_NS)
            if not self._running:
                return
            for ptr in ws.get_ready_entities("service"):
                _serve(self._by_ptr[ptr])

    def stop(self) -> None:
        """Returns only once the thread has left its wait: the caller destroys the nodes next, and
        a wait on destroyed services crashes the process (SIGSEGV, seen under load when a bounded
        join gave up; docs/design/testing.md)."""
        self._running = False
        if self._thread.is_alive():
            self._wake.trigger_guard_condition()
            self._thread.join()
        self._wake.destroy_when_not_in_use()


def take_all(sub) -> list:
    """Every message waiting on a subscription: raw bytes (``raw=True``) or messages."""
    handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
    out: list[Any] = []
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
