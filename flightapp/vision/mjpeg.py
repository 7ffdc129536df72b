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
        reader, writer = await asyncio.wait_for(
            asyncio.open_connection(parts.hostname, port), timeout_s
        )
    except (OSError, TimeoutError) as e:
        raise StreamError(f"{url}: cannot connect: {e}") from e
    path = parts.path or "/"
    if parts.query:
        path += "?" + parts.query
    writer.write(f"GET {path} HTTP/1.0\r\nHost: {parts.hostname}\r\n\r\n".encode())
    await writer.drain()
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), timeout_s)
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


async def mjpeg_frames(url: str, *, timeout_s: float = 5.0) -> AsyncIterator[Frame]:
    """Yield frames from an MJPEG stream as they arrive; raises ``StreamError`` on a stall
    longer than ``timeout_s`` or a malformed stream."""
    reader, writer, boundary = await _open(url, timeout_s)
    arrival_seq = 0
    try:
        while True:
            try:
                block = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), timeout_s)
            except TimeoutError as e:
                raise StreamError(f"{url}: no frame for {timeout_s} s") from e
            except asyncio.IncompleteReadError as e:
                raise StreamError(f"{url}: stream closed") from e
            block = block[block.find(boundary) :] if boundary in block else block
            headers = _parse_headers(block)
            length = int(headers.get("content-length", "0"))
            if not 0 < length <= MAX_PART_BYTES:
                raise StreamError(f"{url}: bad part length {length}")
            jpeg = await asyncio.wait_for(reader.readexactly(length), timeout_s)
            arrived = time.monotonic()
            image = await asyncio.to_thread(
                cv2.imdecode, np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_COLOR
            )
            if image is None:
                continue
            seq = int(headers.get("x-frame-seq", arrival_seq))
            arrival_seq += 1
            truth = json.loads(headers["x-truth"]) if "x-truth" in headers else None
            sim_t = float(headers["x-sim-time-s"]) if "x-sim-time-s" in headers else None
            yield Frame(
                np.asarray(image, dtype=np.uint8),
                seq,
                float(headers.get("x-capture-monotonic-s", arrived)),
                truth,
                sim_t,
            )
    finally:
        writer.close()
