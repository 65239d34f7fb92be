"""Both names of the Foxglove WebSocket protocol on one port: ``foxglove.websocket.v1`` and ``foxglove.sdk.v1``.

foxglove-sdk's server accepts only the subprotocol ``foxglove.sdk.v1`` (the protocol's new name);
Foxglove Studio, Lichtblick and other ws-protocol clients offer ``foxglove.websocket.v1``, the
same protocol under its old name. :class:`SubprotocolProxy` listens on the public address,
accepts a client offering either, and relays every frame, both ways and unchanged, to the SDK
server on a private loopback port, which it reaches as ``foxglove.sdk.v1``. A client offering
neither is refused in the handshake (HTTP 400). Frames from a client are bounded
(``MAX_CLIENT_FRAME``), as anything from the network is.
"""

from __future__ import annotations

import asyncio
import threading

from platoon_ros.errors import PlatoonError

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
UPSTREAM_SUBPROTOCOL = "foxglove.sdk.v1"
MAX_CLIENT_FRAME = 1 << 20  # a client sends subscribe/unsubscribe and the like: small JSON


class ProxyError(PlatoonError):
    """The proxy could not listen (``str(err)`` says why)."""


class SubprotocolProxy:
    """Serve ``host:port`` (0 picks one) and relay to ``ws://127.0.0.1:upstream_port``, in a thread."""

    def __init__(self, host: str, port: int, upstream_port: int):
        self.upstream = f"ws://127.0.0.1:{upstream_port}"
        self.port: int | None = None
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, args=(host, port), name="foxglove-proxy", daemon=True)
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise ProxyError(str(self._error) or type(self._error).__name__)
        if self.port is None:
            raise ProxyError("the proxy did not start within 10 s")

    def _run(self, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve(host, port))
        except BaseException as err:  # reported to the constructor (or lost after a stop)
            self._error = err
            self._ready.set()
        finally:
            self._loop.close()

    async def _serve(self, host: str, port: int) -> None:
        from websockets.asyncio.server import serve
        from websockets.typing import Subprotocol

        self._stop = asyncio.Event()
        async with serve(
            self._relay,
            host,
            port,
            subprotocols=[Subprotocol(s) for s in SUBPROTOCOLS],
            max_size=MAX_CLIENT_FRAME,
            compression=None,
        ) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop.wait()

    async def _relay(self, client) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed
        from websockets.typing import Subprotocol

        if client.subprotocol not in SUBPROTOCOLS:  # websockets lets a client that offers none through
            await client.close(1002, f"offer one of the subprotocols {', '.join(SUBPROTOCOLS)}")
            return
        try:
            # our own server's frames (a scenario, a platoon's state) may be large: no limit upstream
            async with connect(
                self.upstream, subprotocols=[Subprotocol(UPSTREAM_SUBPROTOCOL)], max_size=None, compression=None
            ) as server:

                async def pipe(src, dst) -> None:
                    async for frame in src:
                        await dst.send(frame)

                tasks = [asyncio.create_task(pipe(client, server)), asyncio.create_task(pipe(server, client))]
                _done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for task in pending:
                    task.cancel()
                for task in tasks:
                    try:
                        await task
                    except (asyncio.CancelledError, ConnectionClosed):
                        pass
        except (OSError, ConnectionClosed):
            pass  # either side went away: the other is closed on the way out

    def close(self) -> None:
        if self._stop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=5)
