"""The run's bag as the world records it: the very bytes it publishes and takes."""

from __future__ import annotations

import os

from platoon_ros import bag as bagio


class StepRecorder:
    """The run's bag: ``add`` queues a record, ``flush`` writes the queue (once per step).

    Chunks end every second of simulated time (``bagio.CHUNK_NS`` of log time) and are handed
    to the OS at once, so a world killed hard loses at most the last second. A failed write
    (a full disk) raises ``bagio.BagWriteFailed`` once; the bag then keeps its complete chunks.
    """

    def __init__(self, directory: str, compression: str | None, topics: list[tuple[str, str, dict]]):
        self.writer = bagio.BagWriter(directory, compression)
        for name, msgtype, qos_fields in topics:
            self.writer.add_topic(name, msgtype, bagio.Qos(**qos_fields))
        # the run's states, under whatever namespace the world resolved them in
        self.states_topic = next((t for t, m, _q in topics if m == bagio.PLATOON_STATE), bagio.STATES_TOPIC)
        self._queue: list[tuple[str, int, bytes]] = []
        # test hook (no real trigger for an unexpected world exception exists): raise at this flush
        hook = os.environ.get("PLATOON_TEST_WORLD_RAISE_AT_FLUSH", "")
        self._raise_at = int(hook) if hook.isdigit() else -1
        self._flushes = 0

    def add(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._queue.append((topic, log_time_ns, data))

    def flush(self) -> None:
        self._flushes += 1
        if self._flushes == self._raise_at:
            raise ZeroDivisionError(f"PLATOON_TEST_WORLD_RAISE_AT_FLUSH={self._raise_at}: injected")
        self._write_queue()

    def _write_queue(self) -> None:
        write = self.writer.write
        queue, self._queue = self._queue, []
        for topic, log_time_ns, data in queue:
            write(topic, log_time_ns, data)

    def sync(self) -> None:
        """End the open chunk now (the scenario, before step 0)."""
        self.writer.flush()

    def states_durable(self) -> int:
        """States in complete chunks: what the bag keeps whatever happens next."""
        return self.writer.durable.get(self.states_topic, 0)

    def close(self, custom_data: dict[str, str]) -> str | None:
        """Write what is queued and finalize; the one-line reason if the bag could not be written."""
        if self.writer.failed is None:
            try:
                self._write_queue()
            except bagio.BagWriteFailed:
                pass
        self.writer.close(custom_data)
        return self.writer.failed
