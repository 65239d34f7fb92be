"""The world's liveness and identity: vehicle processes (pids, pidfds), kills, stalls, restarts and
rejoins, and which publisher speaks for each vehicle."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import time
from pathlib import Path

from platoon_ros.errors import show_ids
from platoon_ros.ros.interface import FAULT, INFO, REACTION, UNKNOWN_NODE, node_of
from platoon_ros.ros.world.intake import cmd_budget_key
from platoon_ros.ros.world.outcome import KILL_WAIT_S, VERDICT_WAIT_S, Interrupted
from platoon_ros.ros.world.state import WorldState


class Liveness(WorldState):
    """Vehicle processes, kills, stalls, restarts and command identity. (Part of ``WorldNode``.)"""

    def read_pids(self) -> bool:
        """(Re)read ``pids_file``; True if it exists. A dead vehicle with a new pid is rejoining.
        The first time, the vehicles on other hosts too (``remote``), and a client of their agents
        if a kill_vehicle fault is planned for one of them."""
        try:
            mtime = os.stat(self.pids_file).st_mtime
        except OSError:
            return False
        if not self.pids_mtime:
            self._read_remote()
        if mtime == self.pids_mtime:
            return True
        self.pids_mtime = mtime
        try:
            pids = {int(k): int(v) for k, v in json.loads(Path(self.pids_file).read_text()).items()}
        except (OSError, ValueError):
            return False
        for vid, pid in pids.items():
            i = vid - 1
            if not 0 <= i < self.n or self.pids.get(vid) == pid:
                continue
            self.pids[vid] = pid
            old = self.pidfds.pop(i, None)
            if old is not None:
                os.close(old)
            try:
                self.pidfds[i] = os.pidfd_open(pid)
            except OSError:
                continue
            if self.dead[i]:
                self.rejoining[i] = pid
        return True

    def _read_remote(self) -> None:
        from platoon_ros.ros.world.remote import HostClient, read_remote

        run, self.remote = read_remote(self.pids_file)
        killed = {vid for vids in self.kills.values() for vid in vids if vid in self.remote}
        if killed and self.host_client is None:
            self.host_client = HostClient(self.node.context, run)
            for vid in killed:
                self.host_client.client(self.remote[vid][0])

    def exited(self) -> list[int]:
        """Indices of live vehicles whose process has exited (a pidfd turns readable)."""
        fds = {fd: i for i, fd in self.pidfds.items() if not self.dead[i]}
        if not fds:
            return []
        poller = select.poll()
        for fd in fds:
            poller.register(fd, select.POLLIN)
        return sorted(fds[fd] for fd, _ev in poller.poll(0))

    def await_verdict(self) -> float:
        """A vehicle process exited on its own (not a planned kill, not supervised): give the
        launcher, which knows its exit status, up to VERDICT_WAIT_S to stop the run as failed (it
        writes ``stop_reason_file``, then its SIGINT); else the run goes on under the policy.
        The seconds waited."""
        if self.supervised or not self.stop_reason_file:
            return 0.0
        t0 = time.monotonic()
        while time.monotonic() < t0 + VERDICT_WAIT_S:
            if self.stop.stopped or os.path.exists(self.stop_reason_file):
                raise Interrupted()  # world/main reads the reason: failed
            time.sleep(0.02)  # the commands wait in their readers' histories meanwhile
        return time.monotonic() - t0

    def vehicle_node(self, i: int) -> str | None:
        """The fully qualified name of vehicle i+1's node: the one node that both publishes its
        cmd topic and subscribes to its ego state (what a vehicle node whose ``vehicle_id`` is
        i+1 does, whatever it is called); None while there is no such node, or more than one."""
        pubs = {node_of(e) for e in self.node.get_publishers_info_by_topic(self.cmd_topics[i])}
        subs = {node_of(e) for e in self.node.get_subscriptions_info_by_topic(self.ego_topics[i])}
        both = (pubs & subs) - {UNKNOWN_NODE}
        return both.pop() if len(both) == 1 else None

    def vehicle_gids(self, i: int) -> list[bytes]:
        """Gids of the publishers on vehicle i+1's cmd topic that belong to its node (``vehicle_node``),
        which is then the node its events are taken from (``vehicle_index``)."""
        name = self.vehicle_node(i)
        if name is None:
            return []
        for other in [k for k, v in self.vehicle_index.items() if v == i and k != name]:
            del self.vehicle_index[other]
        self.vehicle_index[name] = i
        self.vehicle_names[i] = name
        return [
            bytes(e.endpoint_gid)
            for e in self.node.get_publishers_info_by_topic(self.cmd_topics[i])
            if node_of(e) == name
        ]

    def bind_commands(self, i: int, old: bytes | None = None) -> bool:
        """Bind vehicle i+1's commands to the gid of its node's cmd publisher (one other than
        ``old``, after a restart). True once bound; only then are its commands applied."""
        gids = [g for g in self.vehicle_gids(i) if g != old]
        if gids:
            self.cmd_gid[i] = gids[-1]
            self.budgets["cmd"].reserve(cmd_budget_key(gids[-1], i))
        return bool(gids)

    def mark_dead(self, j: int, i: int, kind: str, detail: str) -> None:
        vid = i + 1
        self.dead[i] = True
        self.event(j, FAULT, kind, vid, math.nan, detail)
        self.event(
            j,
            REACTION,
            "timeout_policy",
            vid,
            self.brake if self.policy == "brake" else math.nan,
            f"vehicle {vid} does not answer: the world applies '{self.policy}' from step {j}",
        )

    def kill(self, j: int, vid: int) -> None:
        """A ``kill_vehicle`` fault: SIGKILL the vehicle's process (pid from the launcher) and wait
        until it is gone, before step j is published; from step j the policy answers for it."""
        i = vid - 1
        pid = self.pids.get(vid)
        how = "no pid known (run without the launcher): its commands are ignored from now on"
        if vid in self.remote and self.host_client is not None:  # on another host: its agent kills it
            how = self.host_client.kill(*self.remote[vid], KILL_WAIT_S)[1]
        elif pid is not None and i in self.pidfds:
            how = (
                f"process {pid} killed"
                if self._sigkill(i, pid)
                else f"process {pid} sent SIGKILL but still there after {KILL_WAIT_S:g} s"
            )
        self.dead[i] = True
        if self.supervised and pid is not None and self.time_mode == "lockstep":
            self.restart_due.add(i)
        self.event(
            j,
            REACTION,
            "timeout_policy",
            vid,
            self.brake if self.policy == "brake" else math.nan,
            f"vehicle {vid} killed ({how}): the world applies '{self.policy}' from step {j}",
        )

    def _sigkill(self, i: int, pid: int) -> bool:
        """SIGKILL vehicle i+1's process and wait (up to KILL_WAIT_S) until its pidfd says it is gone."""
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        gone = select.poll()
        gone.register(self.pidfds[i], select.POLLIN)
        return bool(gone.poll(KILL_WAIT_S * 1000))

    def await_rejoin(self, j: int) -> None:
        """A restarted vehicle process (new pid): wait (up to graph_timeout) until its node is in the
        graph again, then wait for it from step j on."""
        for i, pid in list(self.rejoining.items()):
            deadline = time.monotonic() + self.graph_timeout
            self.event(
                j,
                REACTION,
                "restarted",
                i + 1,
                float(pid),
                f"vehicle {i + 1}'s process was restarted as pid {pid}: waiting for it to rejoin",
            )
            old = self.cmd_gid[i]
            old_events = {g for g, k in self.event_vehicle.items() if k == i}
            # both of its new node's publishers: an event the world cannot name would be foreign
            while not (self.bind_commands(i, old) and self.bind_events(i, old_events)):
                if self.stop.stopped:
                    raise Interrupted()
                if time.monotonic() > deadline or self.pidfds.get(i) is None or self._gone(i):
                    break
                self._idle(20_000_000)
            else:
                self.dead[i] = False
                self.rejoin_step = j  # its first answer may take longer: graph_timeout, not step_timeout
                self.event(
                    j,
                    REACTION,
                    "rejoined",
                    i + 1,
                    float(pid),
                    f"vehicle {i + 1} restarted (pid {pid}) and rejoins at step {j}",
                )
            del self.rejoining[i]

    def await_restart(self) -> None:
        """Supervised lockstep: before the next step, wait (up to graph_timeout) until the launcher
        has restarted the dead processes, so a vehicle misses exactly the step at which it died."""
        deadline = time.monotonic() + self.graph_timeout
        while not self.restart_due <= set(self.rejoining) and time.monotonic() < deadline:
            if self.stop.stopped:
                raise Interrupted()
            self.read_pids()
            self._idle(20_000_000)
        self.restart_due.clear()

    def _gone(self, i: int) -> bool:
        poller = select.poll()
        poller.register(self.pidfds[i], select.POLLIN)
        return bool(poller.poll(0))

    def on_step_timeout(self, j: int, missing: list[int]) -> None:
        """A missed lockstep deadline: each missing vehicle is marked dead (later steps do not
        wait for it) and falls under ``safety.timeout_policy`` from step j on. Supervised, a
        vehicle whose process is alive but silent (stalled) is killed, so the launcher restarts it."""
        for vid in missing:
            self.mark_dead(
                j, vid - 1, "step_timeout", f"vehicle {vid} sent no command for step {j} within {self.step_timeout:g} s"
            )
            if self.supervised and self.time_mode == "lockstep":
                self._kill_stalled(j, vid)

    def _kill_stalled(self, j: int, vid: int) -> None:
        i, pid = vid - 1, self.pids.get(vid)
        if pid is None or i not in self.pidfds or self._gone(i):
            return  # no pid known, or it is dying anyway: the pidfd path restarts it
        others = sorted(v for v, p in self.pids.items() if p == pid and v != vid)
        if others:  # killing it would kill healthy vehicles too
            self.event(
                j,
                INFO,
                "stalled_kept",
                vid,
                float(pid),
                f"vehicle {vid}'s process {pid} is silent but "
                f"also runs vehicle(s) {show_ids(others)}: not killed, so not restarted",
            )
            return
        self._sigkill(i, pid)
        self.restart_due.add(i)
        self.event(
            j,
            REACTION,
            "stalled_killed",
            vid,
            float(pid),
            f"vehicle {vid}'s process {pid} is alive but silent: killed, so that the supervising launcher restarts it",
        )
