"""The world's bag, written by a child process, so that recording costs the step loop one
pipe write per step instead of 2N + 2 calls into the ``mcap`` Python writer.

The world (:class:`PipeRecorder`) starts ``python -m platoon_ros.ros.bag_pipe`` with a pipe
on its stdin and sends: one config record (the bag directory, compression, topics), then
records of (topic index, log time, CDR bytes) exactly as published or taken, then a close
record with the bag's custom_data. The child writes them with ``platoon_ros.bag.BagWriter``
in order. It ignores SIGINT/SIGTERM and finishes on end of input: if the world dies without
closing, the bag is still finalized (custom_data ``status: world_lost``). Each side checks
the other: the child reports the bag open (or the one-line error) on its stdout.
"""

from __future__ import annotations

if __name__ == "__main__":  # the world ends us by closing the pipe, from the first instant on
    import signal

    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, signal.SIG_IGN)

import json
import os
import struct
import subprocess
import sys

_RECORD = struct.Struct("<HqI")  # topic index, log time ns, payload length
_CONFIG, _CLOSE = 0xFFFE, 0xFFFF
_PIPE_SIZE = 1 << 20  # F_SETPIPE_SZ: room for many steps before the world ever waits
_F_SETPIPE_SZ = 1031


class RecorderError(Exception):
    """The recording child failed; ``str(err)`` is one line."""


class PipeRecorder:
    """World side. ``add`` queues a record; ``flush`` sends the queue in one write."""

    def __init__(self, directory: str, compression: str | None, topics: list[tuple[str, str, dict]]):
        from platoon_ros.ros.runtime import die_with_parent

        self.index = {name: n for n, (name, _type, _qos) in enumerate(topics)}
        self.proc = subprocess.Popen([sys.executable, "-m", "platoon_ros.ros.bag_pipe"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, preexec_fn=die_with_parent)
        self._fd = self.proc.stdin.fileno()
        try:
            import fcntl

            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, _PIPE_SIZE)
        except OSError:
            pass  # the default 64 KiB works too, with more waiting
        self._queue: list[bytes] = []
        self.closed = False
        config = json.dumps({"directory": directory, "compression": compression, "topics": topics}).encode()
        self._send([_RECORD.pack(_CONFIG, 0, len(config)), config])
        answer = self.proc.stdout.readline().decode().strip()
        if answer != "open":
            self.proc.wait()
            raise RecorderError(answer.removeprefix("error: ") or "the bag writer process failed to start")

    def add(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._queue.append(_RECORD.pack(self.index[topic], log_time_ns, len(data)))
        self._queue.append(data)

    def flush(self) -> None:
        if self._queue:
            queue, self._queue = self._queue, []
            self._send(queue)

    def _send(self, parts: list[bytes]) -> None:
        buf = memoryview(b"".join(parts))
        while buf:
            buf = buf[os.write(self._fd, buf):]

    def close(self, custom_data: dict[str, str], timeout: float = 60.0) -> None:
        """Send the rest and the close record; wait until the bag is finalized."""
        if self.closed:
            return
        self.closed = True
        text = json.dumps(custom_data).encode()
        self._queue += [_RECORD.pack(_CLOSE, 0, len(text)), text]
        try:
            self.flush()
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        if code != 0:
            raise RecorderError(f"the bag writer process ended with status {code}")


def _read_exact(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if len(data) == n else None


def child() -> int:
    from platoon_ros.bag import BagError, BagWriter, Qos

    stream = sys.stdin.buffer
    head = _read_exact(stream, _RECORD.size)
    if head is None:
        return 1
    kind, _t, n = _RECORD.unpack(head)
    config = json.loads(_read_exact(stream, n))
    try:
        writer = BagWriter(config["directory"], config["compression"])
        names = []
        for name, msgtype, qos in config["topics"]:
            writer.add_topic(name, msgtype, Qos(**qos))
            names.append(name)
    except BagError as err:
        sys.stdout.write(f"error: {err}\n")
        sys.stdout.flush()
        return 2
    sys.stdout.write("open\n")
    sys.stdout.flush()
    write = writer.write
    custom = {"status": "world_lost"}
    unpack, size = _RECORD.unpack, _RECORD.size
    read = stream.read
    try:
        while True:
            head = read(size)
            if len(head) < size:
                break  # the world went away without closing
            index, log_time, n = unpack(head)
            data = read(n)
            if len(data) < n:
                break
            if index == _CLOSE:
                custom = json.loads(data)
                break
            write(names[index], log_time, data)
    finally:
        writer.close(custom)
    return 0


if __name__ == "__main__":
    sys.exit(child())
