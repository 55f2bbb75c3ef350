"""A small asyncio HTTP server for the dashboard: the page, a JSON snapshot, and server-sent events.

Routes: ``GET /`` (page), ``GET /app.js``, ``GET /api/state?display=ID`` (one snapshot),
``GET /events?display=ID`` (SSE: a snapshot whenever the state changed, at most ``push_hz``).
Only GET is served; anything else gets 405, unknown paths 404, oversized request heads 431.
"""

from __future__ import annotations

import asyncio
import json
import logging
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from locar_server.dashboard.state import DashboardState

log = logging.getLogger(__name__)

MAX_HEAD_BYTES = 8192
_STATIC = {"/": ("index.html", "text/html; charset=utf-8"), "/app.js": ("app.js", "text/javascript; charset=utf-8")}


def _static(name: str) -> bytes:
    return resources.files("locar_server.dashboard").joinpath("static", name).read_bytes()


class DashboardServer:
    def __init__(self, state: DashboardState, *, push_hz: float = 5.0) -> None:
        self.state = state
        self.push_interval_s = 1.0 / push_hz
        self._server: asyncio.base_events.Server | None = None
        self.port: int | None = None
        self.clients = 0
        self._handlers: set[asyncio.Task] = set()

    async def start(self, host: str = "127.0.0.1", port: int = 0) -> int:
        self._server = await asyncio.start_server(self._handle, host, port)
        self.port = self._server.sockets[0].getsockname()[1]
        log.info("dashboard on http://%s:%d/", host, self.port)
        return self.port

    async def stop(self) -> None:
        """Stop listening and end every open connection (SSE streams never end on their own)."""
        if self._server is not None:
            self._server.close()
            for task in list(self._handlers):
                task.cancel()
            await asyncio.gather(*self._handlers, return_exceptions=True)
            await self._server.wait_closed()
            self._server = None

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._handlers.add(task)
        try:
            await self._serve_one(reader, writer)
        except asyncio.CancelledError:
            pass
        finally:
            self._handlers.discard(task)
            if not writer.is_closing():
                writer.close()

    async def _serve_one(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), timeout=10)
        except asyncio.LimitOverrunError:
            await self._respond(writer, 431, b"request head too large", "text/plain")
            return
        except (asyncio.IncompleteReadError, asyncio.TimeoutError, ConnectionError):
            writer.close()
            return
        if len(head) > MAX_HEAD_BYTES:
            await self._respond(writer, 431, b"request head too large", "text/plain")
            return
        try:
            method, target, _version = head.split(b"\r\n", 1)[0].decode("latin-1").split(" ", 2)
        except ValueError:
            await self._respond(writer, 400, b"malformed request line", "text/plain")
            return
        if method != "GET":
            await self._respond(writer, 405, b"only GET is served", "text/plain")
            return
        try:
            url = urlsplit(target)
        except ValueError:  # e.g. "http://[::1/": not a URL a browser sends
            await self._respond(writer, 400, b"malformed request target", "text/plain")
            return
        display = parse_qs(url.query).get("display", [None])[0] or None
        try:
            if url.path in _STATIC:
                name, ctype = _STATIC[url.path]
                await self._respond(writer, 200, _static(name), ctype)
            elif url.path == "/api/state":
                await self._respond(writer, 200, json.dumps(self.state.snapshot(display)).encode(), "application/json")
            elif url.path == "/events":
                await self._stream(writer, display)
            else:
                await self._respond(writer, 404, b"not found", "text/plain")
        except ConnectionError:
            pass
        finally:
            if not writer.is_closing():
                writer.close()

    async def _respond(self, writer, status: int, body: bytes, ctype: str) -> None:
        reason = {200: "OK", 400: "Bad Request", 404: "Not Found", 405: "Method Not Allowed", 431: "Request Header Fields Too Large"}[status]
        writer.write(
            f"HTTP/1.1 {status} {reason}\r\nContent-Type: {ctype}\r\nContent-Length: {len(body)}\r\n"
            f"Cache-Control: no-store\r\nConnection: close\r\n\r\n".encode() + body
        )
        await writer.drain()
        writer.close()

    async def _stream(self, writer, display: str | None) -> None:
        writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\nConnection: keep-alive\r\n\r\n")
        await writer.drain()
        self.clients += 1
        last_version = -1
        idle_s = 0.0
        try:
            while True:
                if self.state.version != last_version:
                    last_version = self.state.version
                    data = json.dumps(self.state.snapshot(display))
                    writer.write(f"event: state\ndata: {data}\n\n".encode())
                    await writer.drain()
                    idle_s = 0.0
                elif idle_s >= 15.0:
                    # a comment line keeps proxies from closing an idle stream
                    writer.write(b": keep-alive\n\n")
                    await writer.drain()
                    idle_s = 0.0
                await asyncio.sleep(self.push_interval_s)
                idle_s += self.push_interval_s
        finally:
            self.clients -= 1
