"""Reader for MJPEG over HTTP (``multipart/x-mixed-replace``), with per-frame headers.

It reads the stub's camera stream (``X-Frame-Seq``, ``X-Capture-Monotonic-S``, ``X-Sim-Time-S``,
``X-Truth``) and any plain MJPEG camera (then the arrival time stands in for the capture time and
frames are numbered on arrival). Only the socket is async; JPEG decoding runs in a worker thread.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from urllib.parse import urlsplit

import cv2
import numpy as np

from flightapp.vision.frames import Frame

MAX_PART_BYTES = 8 * 1024 * 1024
"""A JPEG part larger than this is treated as a corrupt stream rather than buffered."""


class StreamError(ConnectionError):
    """The MJPEG stream could not be opened or was malformed; the message names the URL."""


def _parse_headers(block: bytes) -> dict[str, str]:
    headers: dict[str, str] = {}
    for line in block.decode("latin-1").split("\r\n"):
        if ":" in line:
            k, v = line.split(":", 1)
            headers[k.strip().lower()] = v.strip()
    return headers


async def _open(
    url: str, timeout_s: float
) -> tuple[asyncio.StreamReader, asyncio.StreamWriter, bytes]:
    parts = urlsplit(url)
    if parts.scheme != "http" or not parts.hostname:
        raise StreamError(f"{url}: only http:// MJPEG URLs are supported here")
    port = parts.port or 80
    try:
        async with asyncio.timeout(timeout_s):  # not wait_for: it can drop a cancel on 3.11
            reader, writer = await asyncio.open_connection(parts.hostname, port)
    except (OSError, TimeoutError) as e:
        raise StreamError(f"{url}: cannot connect: {e}") from e
    path = parts.path or "/"
    if parts.query:
        path += "?" + parts.query
    writer.write(f"GET {path} HTTP/1.0\r\nHost: {parts.hostname}\r\n\r\n".encode())
    await writer.drain()
    async with asyncio.timeout(timeout_s):
        head = await reader.readuntil(b"\r\n\r\n")
    status = head.split(b"\r\n", 1)[0]
    if b" 200 " not in status + b" ":
        writer.close()
        raise StreamError(f"{url}: HTTP status {status.decode(errors='replace')}")
    ctype = _parse_headers(head).get("content-type", "")
    if "multipart" not in ctype or "boundary=" not in ctype:
        writer.close()
        raise StreamError(f"{url}: not an MJPEG stream (Content-Type {ctype!r})")
    boundary = ctype.split("boundary=", 1)[1].strip().strip('"')
    return reader, writer, ("--" + boundary.removeprefix("--")).encode()


class MjpegConnection:
    """One open MJPEG stream: ``await MjpegConnection.open(url)``, then ``await read()`` per
    frame (``StreamError`` on a stall longer than ``timeout_s``, a closed or malformed stream),
    then ``close()``."""

    def __init__(
        self,
        url: str,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        boundary: bytes,
        timeout_s: float,
    ) -> None:
        self.url, self.timeout_s = url, timeout_s
        self._reader, self._writer, self._boundary = reader, writer, boundary
        self.arrival_seq = 0
        """Number of the next frame of a stream without ``X-Frame-Seq``."""

    @classmethod
    async def open(cls, url: str, timeout_s: float = 5.0) -> MjpegConnection:
        reader, writer, boundary = await _open(url, timeout_s)
        return cls(url, reader, writer, boundary, timeout_s)

    async def read(self) -> Frame:
        url, timeout_s = self.url, self.timeout_s
        while True:
            try:
                async with asyncio.timeout(timeout_s):
                    block = await self._reader.readuntil(b"\r\n\r\n")
            except TimeoutError as e:
                raise StreamError(f"{url}: no frame for {timeout_s} s") from e
            except asyncio.IncompleteReadError as e:
                raise StreamError(f"{url}: stream closed") from e
            except (OSError, asyncio.LimitOverrunError) as e:
                raise StreamError(f"{url}: {e}") from e
            boundary = self._boundary
            block = block[block.find(boundary) :] if boundary in block else block
            headers = _parse_headers(block)
            length = int(headers.get("content-length", "0"))
            if not 0 < length <= MAX_PART_BYTES:
                raise StreamError(f"{url}: bad part length {length}")
            try:
                async with asyncio.timeout(timeout_s):
                    jpeg = await self._reader.readexactly(length)
            except TimeoutError as e:
                raise StreamError(f"{url}: no frame for {timeout_s} s") from e
            except asyncio.IncompleteReadError as e:
                raise StreamError(f"{url}: stream closed") from e
            arrived = time.monotonic()
            image = await asyncio.to_thread(
                cv2.imdecode, np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_COLOR
            )
            if image is None:
                continue
            seq = int(headers.get("x-frame-seq", self.arrival_seq))
            self.arrival_seq += 1
            truth = json.loads(headers["x-truth"]) if "x-truth" in headers else None
            sim_t = float(headers["x-sim-time-s"]) if "x-sim-time-s" in headers else None
            return Frame(
                np.asarray(image, dtype=np.uint8),
                seq,
                float(headers.get("x-capture-monotonic-s", arrived)),
                truth,
                sim_t,
            )

    def close(self) -> None:
        self._writer.close()


async def mjpeg_frames(url: str, *, timeout_s: float = 5.0) -> AsyncIterator[Frame]:
    """Yield frames from an MJPEG stream as they arrive; raises ``StreamError`` on a stall
    longer than ``timeout_s`` or a malformed stream."""
    conn = await MjpegConnection.open(url, timeout_s)
    try:
        while True:
            yield await conn.read()
    finally:
        conn.close()
